"""``tcu-bench``: the closed-loop bench (docs/DESIGN.md §6.1).

::

    tcu-bench simulate [--scenario NAME|FILE] [--controller hinf|pd] [--ff-error F]
                       [--set KEY=VALUE ...] [--out DIR] [--log-format blf|asc|log|mf4]
                       [--realtime] [--transport inprocess|virtual] [--seed N]
    tcu-bench compare  [--scenario NAME|FILE] [--set KEY=VALUE ...] [--out DIR] [--seed N]
    tcu-bench attack   [--case NAME ...] [--json FILE] [--list]
    tcu-bench campaign SPEC.toml [--out DIR] [--workers N] [--scheduler tcp://HOST:PORT] [--resume]
                       [--keep CASE_IDS] [--keep-failed]

``simulate`` writes ``DIR/kpis.json``, ``DIR/trace.csv``, ``DIR/can.<fmt>`` and ``DIR/shift.png``
and prints a KPI table. ``compare`` runs H∞ and PD with feed-forward error 0 and 0.3 and writes
``DIR/compare.json`` (the four KPI sets), ``DIR/compare.md`` and ``DIR/compare.png``, plus each
run's ``kpis.json``/``trace.csv`` in ``DIR/<controller>_ff<F>/``. The folder is written under a
temporary name and renamed at the end.

One module per command in :mod:`tcu_bench.subparsers`; exit codes as in every program of the
project (:mod:`hevcan.cliutil`, shown in ``--help``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hevcan.cliutil import EXIT_CODES_EPILOG, EXIT_FAILED, EXIT_OK, EXIT_USAGE, run_main
from hevcan.errors import BusOpenError

from .subparsers import attack, campaign, compare, simulate
from .subparsers.common import default_out, scenario_label  # noqa: F401  (public helpers)
from .subparsers.compare import COMPARE_RUNS, compare_markdown  # noqa: F401
from .subparsers.simulate import write_run_outputs  # noqa: F401

PROG = "tcu-bench"
#: the command modules, in ``--help`` order
COMMANDS = (simulate, compare, attack, campaign)

__all__ = ["COMMANDS", "EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]  # and SUMMARY_KEYS (lazy)

def __getattr__(name: str):
    if name == "SUMMARY_KEYS":  # needs tcu_bench.kpis (numpy): computed on first use
        from . import kpis as K

        value = K.KPI_KEYS + ("torque_rms_error_second_half_nm", "torque_rms_error_second_half_pct",
                              "pre_shift_output_torque_nm")
        globals()[name] = value
        return value
    raise AttributeError(f"module 'tcu_bench.cli' has no attribute {name!r}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Closed-loop bench: plant emulator + TCU on a virtual CAN bus, in deterministic "
                    "simulated time (default) or real time; shift KPIs, trace, CAN log and plots.",
        epilog=EXIT_CODES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for command in COMMANDS:
        command.add_subparser(sub)
    return parser


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "passthrough", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.extra = extra
    try:
        return int(args.func(args))
    except (KeyboardInterrupt, BrokenPipeError, SystemExit):
        raise
    except Exception as exc:  # a run failed: one line, exit 1 (CliError keeps its code)
        from hevcan.cliutil import CliError

        if isinstance(exc, (CliError, BusOpenError)):
            raise
        raise CliError(f"{type(exc).__name__}: {exc}", EXIT_FAILED) from exc


def main(argv: Sequence[str] | None = None) -> int:
    return run_main(PROG, _main, argv, bus_errors=(BusOpenError,))

    parser = build_parser()
    args = parser.parse_args(argv)  # exits 2 on bad usage
    try:
        if args.command == "simulate":
            return cmd_simulate(args)
        if args.command in ("attack", "campaign"):
            return args.func(args)
        return cmd_compare(args)
    except UsageError as exc:
        print(f"tcu-bench: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("tcu-bench: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a run failed: one line, non-zero
        print(f"tcu-bench: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAIL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
