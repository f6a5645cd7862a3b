"""``tcu-service design``: the inertia-phase H∞ loop-shaping design report (docs/DESIGN.md §6.4),
or with ``--all`` the design files the runtime TCU loads at start-up.

``tcu-service design [--shift N-M] [--json FILE] [--plot FILE]`` prints the design summary of one
upshift (:mod:`tcu_design.report`); ``tcu-service design --all [--out-dir DIR]`` designs every
upshift and writes the files (default: the ``tcu_service/designs/`` package folder). The output
paths are checked before the design work (several seconds), not after. The offline design package
is imported only inside this command: the running TCU never imports it.
"""

from __future__ import annotations

import argparse
import re

from hevcan.cliutil import EXIT_CODES_EPILOG, UsageError, check_output_file
from tcu_service.config import SHIFT_CHOICES, DesignConfig


def parse_shift(text: str) -> tuple[int, int]:
    """``"1-2"`` → ``(1, 2)``; raises ``argparse.ArgumentTypeError`` for anything else."""
    m = re.fullmatch(r"\s*([1-6])\s*-\s*([1-6])\s*", text or "")
    if not m or int(m.group(2)) != int(m.group(1)) + 1:
        raise argparse.ArgumentTypeError(
            f"invalid shift {text!r}: expected an upshift n-(n+1), one of {', '.join(SHIFT_CHOICES)}")
    return int(m.group(1)), int(m.group(2))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``design`` report options (also used by ``python -m tcu_design.report``)."""
    parser.add_argument("--shift", type=parse_shift, default=(1, 2), metavar="N-M",
                        help=f"upshift to design ({'|'.join(SHIFT_CHOICES)}; default 1-2)")
    parser.add_argument("--json", dest="json_file", metavar="FILE", help="write design.json here")
    parser.add_argument("--plot", dest="plot_file", metavar="FILE",
                        help="write the design plot here (format by extension: .png .pdf .svg …)")
    parser.add_argument("--ts", type=float, default=0.01, help=argparse.SUPPRESS)


def add_subparser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "design", help="H∞ loop-shaping design report; --all regenerates the design files",
        description="Inertia-phase H∞ loop-shaping design report: γ, ε, robustness corners, crossovers; "
                    "--json writes design.json (docs/DESIGN.md §6.4), --plot the singular values and steps.",
        epilog=EXIT_CODES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.add_argument("--all", dest="all_pairs", action="store_true",
                   help="design every upshift and write the design files the TCU loads (default: into the package)")
    p.add_argument("--out-dir", metavar="DIR", help="with --all: write the design files here instead")
    p.set_defaults(func=run)
    return p


def plot_suffixes() -> tuple[str, ...]:
    """File types matplotlib can write (its own list; matplotlib itself, not pyplot, is imported)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(f".{k}" for k in FigureCanvasBase.get_supported_filetypes())


def config_from_args(args: argparse.Namespace) -> DesignConfig:
    if args.json_file:
        check_output_file(args.json_file, "--json", suffixes=(".json",))
    if args.plot_file:
        check_output_file(args.plot_file, "--plot", suffixes=plot_suffixes())
    from tcu_service.errors import ConfigError

    try:
        return DesignConfig(from_gear=args.shift[0], to_gear=args.shift[1], json_file=args.json_file,
                            plot_file=args.plot_file, ts_s=float(args.ts))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    if args.all_pairs:
        if args.json_file or args.plot_file or args.shift != (1, 2):
            raise UsageError("--all writes the design files of every upshift; it takes no --shift/--json/--plot")
        from tcu_design.designfiles import write_design_files

        try:
            paths = write_design_files(args.out_dir, ts_s=float(args.ts))
        except OSError as exc:
            raise UsageError(f"cannot write the design files: {exc.strerror or exc}; choose another --out-dir") from None
        for path in paths:
            print(f"wrote {path}")
        return 0
    if args.out_dir is not None:
        raise UsageError("--out-dir only goes with --all")
    config = config_from_args(args)
    from tcu_design.report import report

    return report((config.from_gear, config.to_gear), config.json_file, config.plot_file, config.ts_s)
