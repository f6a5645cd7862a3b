"""``tcu-service run``: the asyncio TCU on a CAN bus, 10 ms cycle, until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import os

from hevcan.cliutil import (
    EXIT_CODES_EPILOG,
    UsageError,
    check_can_log_file,
    check_output_file,
    ff_error_arg,
    positive_float_arg,
)
from tcu_service.config import CONTROLLERS, GC_MODES, TICKER_MODES, ServiceConfig

_ff_error = ff_error_arg
_positive = positive_float_arg


def _vin(text: str) -> str:
    from hevcan.diag.ids import valid_vin

    if not valid_vin(text):
        raise argparse.ArgumentTypeError(f"not a VIN (17 characters 0-9, A-Z without I, O, Q): {text!r}")
    return text


def add_subparser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "run", help="run the TCU on a CAN bus (10 ms cycle)",
        description="Run the TCU on a CAN bus until SIGINT/SIGTERM (or --duration). Interface and channel "
                    "may also come from python-can's configuration (can.rc, CAN_INTERFACE, CAN_CHANNEL).",
        epilog=EXIT_CODES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--interface", help="python-can interface: virtual | udp_multicast | socketcan | … "
                                       "(default: python-can configuration / CAN_INTERFACE)")
    p.add_argument("--channel", help="channel (virtual name, ff11:: multicast group, vcan0, …)")
    p.add_argument("--controller", choices=CONTROLLERS, default="hinf", help="inertia-phase controller (default hinf)")
    p.add_argument("--ff-error", type=_ff_error, default=0.0, metavar="F",
                   help="feed-forward error, feed-forward scaled by 1 − F (default 0)")
    p.add_argument("--log", metavar="FILE", help="CAN log of all frames (format by extension: .asc .blf .log .csv …)")
    p.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds")
    p.add_argument("--ticker", choices=TICKER_MODES, default="auto", help="10 ms timer back-end (default auto)")
    p.add_argument("--rt-priority", type=int, metavar="N", choices=range(1, 100),
                   help="run under SCHED_FIFO priority N (1..99; needs CAP_SYS_NICE) for tighter timing under load")
    p.add_argument("--gc", choices=GC_MODES, default="freeze",
                   help="garbage collector while running: freeze (default: start-up objects frozen), "
                        "off (also disabled), on (stock)")
    p.add_argument("--timing-log", metavar="FILE",
                   help="write the TCU's own timestamps (deadline, wake-up, step, each send, GC pauses) "
                        "as CSV on exit (timing analysis, tcu_bench.twoproc)")
    diag = p.add_argument_group("diagnostics (UDS over ISO-TP on the same bus; docs/DIAGNOSTICS.md)")
    diag.add_argument("--dtc-store", metavar="PATH",
                      help="persistent fault memory (default $XDG_STATE_HOME/hev-dct-tcu/dtc.json, "
                           "else ~/.local/state/hev-dct-tcu/dtc.json)")
    diag.add_argument("--vin", type=_vin, default=None, help="configured VIN (17 characters; a VIN written "
                                                            "with 0x2E WriteDataByIdentifier takes precedence)")
    diag.add_argument("--diag-secret", metavar="TEXT", default=None,
                      help="SecurityAccess secret (default: the documented development secret)")
    diag.add_argument("--no-diag", action="store_true", help="no diagnostics (no UDS server, no fault memory)")
    p.set_defaults(func=run)
    return p


def config_from_args(args: argparse.Namespace) -> ServiceConfig:
    """The frozen run configuration of parsed arguments, output paths checked first."""
    if args.log:
        check_can_log_file(args.log, "--log")
    if args.timing_log:
        check_output_file(args.timing_log, "--timing-log", suffixes=(".csv",))
    return ServiceConfig(interface=args.interface, channel=args.channel, controller=args.controller,
                         ff_error=args.ff_error, log=args.log, duration_s=args.duration,
                         ticker_mode=args.ticker, gc_mode=args.gc, timing_log=args.timing_log,
                         rt_priority=args.rt_priority, diagnostics=not args.no_diag, dtc_store=args.dtc_store,
                         vin=args.vin, diag_secret=args.diag_secret)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if config.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(config.rt_priority))
        except (AttributeError, OSError) as exc:
            raise UsageError(f"cannot set SCHED_FIFO priority {config.rt_priority}: {exc} "
                             "(needs root or CAP_SYS_NICE; leave out --rt-priority)") from None
    import asyncio

    from tcu_service.service import run_configured

    node = None
    if config.diagnostics:
        from hevcan.codec import CanCodec
        from hevcan.diag.ids import DEFAULT_SECRET
        from tcu_service.control.designfile import DesignFileError
        from tcu_service.diag.hook import DiagHook
        from tcu_service.node import TcuNode

        codec = CanCodec()  # the node and its diagnostics share one DBC load
        try:
            secret = config.diag_secret.encode("utf-8") if config.diag_secret else DEFAULT_SECRET
            hook = DiagHook(config.dtc_store, vin=config.vin or "", secret=secret, codec=codec)
        except OSError as exc:
            raise UsageError(f"cannot use the diagnostic store: {exc}; choose another --dtc-store") from None
        try:
            node = TcuNode(codec, controller=config.controller, ff_error=config.ff_error, diag=hook)
        except DesignFileError as exc:  # missing or stale design files: the message names the fix
            raise UsageError(str(exc)) from None
    return asyncio.run(run_configured(config, node=node))
