"""``tcu-service`` command line: ``run`` (the asyncio TCU on a CAN bus) and ``design`` (offline
design report / ``--all``: regenerate the design files).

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

    design = sub.add_parser("design", help="H∞ loop-shaping design report; --all regenerates the design files",
                            description="Inertia-phase H∞ loop-shaping design report (design.json, plot), "
                                        "or with --all: design every upshift and write the design files "
                                        "the TCU loads at start-up.")
    design.add_argument("--shift", metavar="N-M", help="upshift to report (1-2|2-3|3-4|4-5|5-6; default 1-2)")
    design.add_argument("--json", dest="json_file", metavar="FILE", help="write design.json here")
    design.add_argument("--plot", dest="plot_file", metavar="FILE", help="write the design plot (PNG/PDF/SVG) here")
    design.add_argument("--all", dest="all_pairs", action="store_true",
                        help="design every upshift and write the design files (default: into the package)")
    design.add_argument("--out-dir", metavar="DIR", help="with --all: write the design files here instead")
    design.add_argument("--ts", type=_positive, default=0.01, help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "design":  # the offline design package, imported only for this command
        from tcu_design.cli import design_command

        return design_command(args.shift, args.json_file, args.plot_file, args.all_pairs, args.out_dir, args.ts)
    if args.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (AttributeError, OSError) as exc:
            print(f"tcu-service: error: cannot set SCHED_FIFO priority {args.rt_priority}: {exc}", file=sys.stderr)
            return 2
    from tcu_service.service import run_service

    return asyncio.run(run_service(args.interface, args.channel, controller=args.controller,
                                   ff_error=args.ff_error, log=args.log, duration_s=args.duration,
                                   ticker_mode=args.ticker, timing_log=args.timing_log, gc_mode=args.gc))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
