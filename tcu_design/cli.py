"""The ``tcu-service design`` command: design report of one upshift, or regenerate the design files.

``tcu-service design [--shift N-M] [--json FILE] [--plot FILE]`` prints the H∞ design summary of
one upshift (:mod:`tcu_design.report`); ``tcu-service design --all [--out-dir DIR]`` designs every
upshift and writes the files the runtime loads (default: the ``tcu_service/designs/`` package
folder). Plain arguments, no ``argparse.Namespace``; exit codes 0 success, 2 bad usage.
"""

from __future__ import annotations

import argparse
import sys

from tcu_service.calibration import NOMINAL, Calibration

__all__ = ["PROG", "design_command"]

PROG = "tcu-service design"


def design_command(shift: str | None = None, json_file: str | None = None, plot_file: str | None = None,
                   all_pairs: bool = False, out_dir: str | None = None, ts_s: float = 0.01,
                   cal: Calibration = NOMINAL) -> int:
    """Run ``tcu-service design``.

    Parameters
    ----------
    shift : str, optional
        ``"1-2"`` … ``"5-6"`` (report; default 1-2).
    json_file, plot_file : str, optional
        Report outputs (``design.json``, plot).
    all_pairs : bool
        Regenerate the design files of every upshift instead of the report.
    out_dir : str, optional
        With ``all_pairs``: write there instead of the package's ``designs/`` folder.
    ts_s : float
        Controller sample time (s).
    cal : Calibration

    Returns
    -------
    int
        Exit code.
    """
    if all_pairs:
        if shift is not None or json_file or plot_file:
            print(f"{PROG}: error: --all writes the design files; it takes no --shift/--json/--plot",
                  file=sys.stderr)
            return 2
        from tcu_design.designfiles import write_design_files

        try:
            paths = write_design_files(out_dir, cal, ts_s)
        except (OSError, ValueError) as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            return 2
        for p in paths:
            print(f"wrote {p}")
        return 0
    if out_dir is not None:
        print(f"{PROG}: error: --out-dir only goes with --all", file=sys.stderr)
        return 2
    from tcu_design.report import parse_shift, report

    try:
        pair = parse_shift(shift) if shift is not None else (1, 2)
    except argparse.ArgumentTypeError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    return report(pair, json_file, plot_file, ts_s, cal)
