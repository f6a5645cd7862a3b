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

import sys
from collections.abc import Sequence

PROG = "tcu-bench"
#: the command modules (in :mod:`tcu_bench.subparsers`), in ``--help`` order
COMMANDS = ("simulate", "compare", "attack", "campaign")
EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2  # as in hevcan.cliutil

__all__ = ["COMMANDS", "EXIT_FAILED", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]  # + the lazy names below

#: helpers kept importable from here, loaded on first use (``tcu_bench.cli`` itself stays light)
_LAZY = {
    "default_out": "tcu_bench.subparsers.common",
    "scenario_label": "tcu_bench.subparsers.common",
    "COMPARE_RUNS": "tcu_bench.subparsers.compare",
    "compare_markdown": "tcu_bench.subparsers.compare",
    "write_run_outputs": "tcu_bench.subparsers.simulate",
}


def __getattr__(name: str) -> object:
    import importlib

    value: object
    if name == "SUMMARY_KEYS":  # needs tcu_bench.kpis (numpy): computed on first use
        from .subparsers.common import summary_keys

        value = summary_keys()
    elif name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    else:
        raise AttributeError(f"module 'tcu_bench.cli' has no attribute {name!r}")
    globals()[name] = value
    return value


def build_parser():
    import argparse
    import importlib

    from hevcan.cliutil import EXIT_CODES_EPILOG

    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Closed-loop bench: plant emulator + TCU on a virtual CAN bus, in deterministic "
                    "simulated time (default) or real time; shift KPIs, trace, CAN log and plots.",
        epilog=EXIT_CODES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for command in COMMANDS:
        importlib.import_module(f"tcu_bench.subparsers.{command}").add_subparser(sub)
    return parser


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "passthrough", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.extra = extra
    # python-can (every command uses it) may import asammdf, which swallows a Ctrl-C in its imports
    from hevcan.cliutil import import_deferring_interrupts

    import_deferring_interrupts("can")
    try:
        return int(args.func(args))
    except (KeyboardInterrupt, BrokenPipeError, SystemExit):
        raise
    except Exception as exc:  # a run failed: one line, exit 1 (CliError keeps its code)
        from hevcan.cliutil import CliError
        from hevcan.errors import BusOpenError

        if isinstance(exc, (CliError, BusOpenError)):
            raise
        raise CliError(f"{type(exc).__name__}: {exc}", EXIT_FAILED) from exc


def main(argv: Sequence[str] | None = None) -> int:
    try:  # even these small imports sit inside the Ctrl-C handling
        from hevcan.cliutil import run_main
        from hevcan.errors import BusOpenError
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return run_main(PROG, _main, argv, bus_errors=(BusOpenError,))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
