"""``tcu-service`` command line: ``run`` (the asyncio TCU on a CAN bus) and ``design`` (offline
design report / ``--all``: regenerate the design files).

One module per command in :mod:`tcu_service.subparsers`; exit codes as in every program of the
project (:mod:`hevcan.cliutil`, shown in ``--help``). Importing this module is light (standard
library only); the heavy imports happen inside the command, where Ctrl-C is one line.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

PROG = "tcu-service"
#: the command modules (in :mod:`tcu_service.subparsers`), in ``--help`` order
COMMANDS = ("run", "design")


def build_parser():
    import argparse
    import importlib

    from hevcan.cliutil import EXIT_CODES_EPILOG

    parser = argparse.ArgumentParser(prog=PROG, description="HEV dry-DCT gear-shift TCU over CAN",
                                     epilog=EXIT_CODES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        importlib.import_module(f"tcu_service.subparsers.{command}").add_subparser(sub)
    return parser


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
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
