"""``tcu-service`` command line: ``run`` (the asyncio TCU on a CAN bus) and ``design`` (report).

Exit codes: 0 success, 1 the bus failed while running, 2 bad usage or the bus could not be opened.
Interface and channel may also come from python-can's configuration (``can.rc``,
``CAN_INTERFACE``, ``CAN_CHANNEL``) when not given.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys

CONTROLLERS = ("hinf", "pd")
TICKER_MODES = ("auto", "timerfd", "call_at", "hybrid")
GC_MODES = ("freeze", "off", "on")


def _ff_error(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1) (0.3 = 30 % feed-forward error), got {value}")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def _vin(text: str) -> str:
    from hevcan.diag.ids import valid_vin

    if not valid_vin(text):
        raise argparse.ArgumentTypeError(f"not a VIN (17 characters 0-9, A-Z without I, O, Q): {text!r}")
    return text


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tcu-service", description="HEV dry-DCT gear-shift TCU over CAN")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{run,design}")

    run = sub.add_parser("run", help="run the TCU on a CAN bus (10 ms cycle)",
                         description="Run the TCU on a CAN bus until SIGINT/SIGTERM (or --duration).")
    run.add_argument("--interface", help="python-can interface: virtual | udp_multicast | socketcan | … "
                                         "(default: python-can configuration / CAN_INTERFACE)")
    run.add_argument("--channel", help="channel (virtual name, ff11:: multicast group, vcan0, …)")
    run.add_argument("--controller", choices=CONTROLLERS, default="hinf", help="inertia-phase controller (default hinf)")
    run.add_argument("--ff-error", type=_ff_error, default=0.0, metavar="F",
                     help="feed-forward error, feed-forward scaled by 1 − F (default 0)")
    run.add_argument("--log", metavar="FILE", help="CAN log of all frames (format by extension: .asc .blf .log .csv …)")
    run.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds")
    run.add_argument("--ticker", choices=TICKER_MODES, default="auto", help="10 ms timer back-end (default auto)")
    run.add_argument("--rt-priority", type=int, metavar="N", choices=range(1, 100),
                     help="run under SCHED_FIFO priority N (1..99; needs CAP_SYS_NICE) for tighter timing under load")
    run.add_argument("--gc", choices=GC_MODES, default="freeze",
                     help="garbage collector while running: freeze (default: start-up objects frozen), "
                          "off (also disabled), on (stock)")
    run.add_argument("--timing-log", metavar="FILE",
                     help="write the TCU's own timestamps (deadline, wake-up, step, each send, GC pauses) "
                          "as CSV on exit (timing analysis, tcu_bench.twoproc)")
    # --- diagnostics (UDS over ISO-TP on the same bus; docs/DIAGNOSTICS.md)
    diag = run.add_argument_group("diagnostics")
    diag.add_argument("--dtc-store", metavar="PATH",
                      help="persistent fault memory (default $XDG_STATE_HOME/hev-dct-tcu/dtc.json, "
                           "else ~/.local/state/hev-dct-tcu/dtc.json)")
    diag.add_argument("--vin", type=_vin, default=None, help="configured VIN (17 characters; a VIN written "
                                                            "with 0x2E WriteDataByIdentifier takes precedence)")
    diag.add_argument("--diag-secret", metavar="TEXT", default=None,
                      help="SecurityAccess secret (default: the documented development secret)")
    diag.add_argument("--no-diag", action="store_true", help="no diagnostics (no UDS server, no fault memory)")

    design = sub.add_parser("design", help="H∞ loop-shaping design report",
                            description="Inertia-phase H∞ loop-shaping design report (design.json, plot).")
    try:
        from tcu_service import design_report
    except ImportError as exc:  # pragma: no cover - the design report is another module's job
        design.set_defaults(_design_error=str(exc))
    else:
        design_report.add_arguments(design)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "design":
        if getattr(args, "_design_error", None):
            print(f"tcu-service design: unavailable: {args._design_error}", file=sys.stderr)
            return 2
        from tcu_service import design_report

        return int(design_report.run(args))
    if args.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (AttributeError, OSError) as exc:
            print(f"tcu-service: error: cannot set SCHED_FIFO priority {args.rt_priority}: {exc}", file=sys.stderr)
            return 2
    from tcu_service.service import run_service

    node = None
    if not args.no_diag:  # --- diagnostics
        from tcu_service.diag.hook import DiagHook
        from tcu_service.node import TcuNode

        secret = args.diag_secret.encode("utf-8") if args.diag_secret else None
        try:
            hook = DiagHook(args.dtc_store, vin=args.vin or "", **({"secret": secret} if secret else {}))
        except OSError as exc:
            print(f"tcu-service: error: cannot use the diagnostic store: {exc}", file=sys.stderr)
            return 2
        node = TcuNode(controller=args.controller, ff_error=args.ff_error, diag=hook)
    return asyncio.run(run_service(args.interface, args.channel, controller=args.controller,
                                   ff_error=args.ff_error, log=args.log, duration_s=args.duration,
                                   ticker_mode=args.ticker, timing_log=args.timing_log, gc_mode=args.gc,
                                   node=node))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
