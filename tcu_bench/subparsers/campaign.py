"""``tcu-bench campaign``: many shifts over an operating envelope on Dask (docs/CAMPAIGNS.md).

The options and the run live in :mod:`tcu_bench.campaign.command`; this module only registers the
command, so ``tcu-bench --help`` does not import Dask.
"""

from __future__ import annotations

import argparse

from . import common


def add_subparser(subparsers) -> argparse.ArgumentParser:
    from tcu_bench.campaign.command import add_parser

    p = add_parser(subparsers)
    p.epilog = common.EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    return p
