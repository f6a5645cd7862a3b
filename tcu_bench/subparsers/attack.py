"""``tcu-bench attack``: the fault / attack cases against the TCU (lockstep).

Registered lazily: the options live with the cases in :mod:`tcu_bench.attack`, whose import is
heavy, so ``tcu-bench --help`` and the other commands do not pay for it. Everything after
``attack`` is handed to :func:`tcu_bench.attack.main`.
"""

from __future__ import annotations

import argparse

from . import common


def add_subparser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("attack", help="run the fault / attack cases against the TCU (lockstep)",
                              description="Fault and attack cases against the TCU; `tcu-bench attack --help` "
                                          "lists the options.", add_help=False,
                              epilog=common.EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(func=run, passthrough=True)
    return p


def run(args: argparse.Namespace) -> int:
    from tcu_bench import attack

    return int(attack.main(list(args.extra)))
