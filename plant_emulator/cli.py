"""``plant-emulator`` command line (docs/DESIGN.md §6.1, §7).

``plant-emulator run --interface virtual --channel sim0 --scenario coastdown --duration 5 \\
    --trace t.csv --log t.blf`` runs a scenario in real time against whatever TCU is on the bus.

One module per command in :mod:`plant_emulator.subparsers`; exit codes as in every program of the
project (:mod:`hevcan.cliutil`, shown in ``--help``). Importing this module is light.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

PROG = "plant-emulator"
#: the command modules (in :mod:`plant_emulator.subparsers`), in ``--help`` order
COMMANDS = ("run",)


def build_parser():
    import argparse
    import importlib

    from hevcan.cliutil import EXIT_CODES_EPILOG

    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Rest-bus simulation of the HEV dry-DCT car around a TCU (virtual HCU, EMS, MCU, ESC, CAS, TSS + driveline).",
        epilog=EXIT_CODES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        importlib.import_module(f"plant_emulator.subparsers.{command}").add_subparser(sub)
    return parser


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        from hevcan.cliutil import UsageError

        parser.print_usage(sys.stderr)
        raise UsageError("a command is required (run)")
    # python-can (every command uses it) may import asammdf, which swallows a Ctrl-C in its imports
    from hevcan.cliutil import import_deferring_interrupts

    import_deferring_interrupts("can")
    return int(args.func(args))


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
