"""``tcu-bench simulate``: one closed-loop shift → kpis.json, trace.csv, can.<fmt>, shift.png."""

from __future__ import annotations

import argparse
from pathlib import Path

from hevcan.cliutil import UsageError

from . import common

LOG_FORMATS = ("blf", "asc", "log", "mf4")


def add_subparser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "simulate", help="one closed-loop shift → kpis.json, trace.csv, can.<fmt>, shift.png",
        description="One closed-loop shift: plant emulator and TCU in deterministic simulated time (or "
                    "--realtime). Prints the KPI table; writes kpis.json, trace.csv, can.<fmt> and shift.png.",
        epilog=common.EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_common(p)
    p.add_argument("--controller", choices=("hinf", "pd"), default="hinf", help="inertia-phase feedback (default hinf)")
    p.add_argument("--ff-error", type=common.ff_error, default=0.0, metavar="F",
                   help="feed-forward error: FF terms scaled to (1 − F) (default 0)")
    p.add_argument("--log-format", choices=LOG_FORMATS, default="blf",
                   help="CAN log format (default blf; mf4 needs asammdf)")
    p.add_argument("--realtime", action="store_true",
                   help="run the asyncio services on a virtual bus in real time instead of lockstep")
    p.add_argument("--transport", choices=("inprocess", "virtual"), default="inprocess",
                   help="lockstep frame transport: in-process exchange (default) or python-can virtual "
                        "bus objects; both give byte-identical logs")
    p.set_defaults(func=run)
    return p


def write_run_outputs(result, out: Path, log_format: str | None = "blf", plot: bool = True) -> None:
    from tcu_bench import harness as H
    from tcu_bench import plots

    out.mkdir(parents=True, exist_ok=True)
    common.dump_json(result.kpis, out / "kpis.json")
    H.write_trace(result, out / "trace.csv")
    if log_format:
        H.write_can_log(result.frames, out / f"can.{log_format}")
    if plot:
        title = f"{result.kpis['scenario']} — {result.config.controller.upper()}, ff_error {result.config.ff_error:g}"
        plots.plot_shift(result.trace, result.kpis, out / "shift.png", title)


def run(args: argparse.Namespace) -> int:
    if args.list_keys:
        return common.list_keys()
    from tcu_bench import harness as H
    from tcu_bench import kpis as K
    SUMMARY_KEYS = common.summary_keys()

    try:
        H.check_log_format(args.log_format)
    except H.BenchError as exc:
        raise UsageError(str(exc)) from None
    scenario = common.load(args)
    out = common.check_out(args.out if args.out is not None else common.default_out(args))
    print(f"tcu-bench simulate: scenario {scenario.name}, controller {args.controller}, "
          f"ff_error {args.ff_error:g}, {'real time' if args.realtime else 'simulated time'}")
    overrides = common.all_overrides(args)
    if overrides:
        print(f"overrides (plant and scenario only; the TCU keeps its nominal calibration): {' '.join(overrides)}")
    print(f"output folder: {out}")
    cfg = H.RunConfig(scenario=args.scenario, controller=args.controller, ff_error=args.ff_error,
                      overrides=tuple(args.overrides), seed=args.seed, realtime=args.realtime,
                      transport=args.transport)
    with common.atomic_out(out) as tmp:
        result = H.run(cfg, scenario=scenario)
        write_run_outputs(result, tmp, args.log_format)
    print("KPIs:")
    print(K.format_kpi_table(result.kpis, [k for k in SUMMARY_KEYS if k in result.kpis]))
    print(f"wrote {out / 'kpis.json'}, {out / 'trace.csv'}, {out / ('can.' + args.log_format)}, {out / 'shift.png'}")
    common.print_times(result.wall_time_s, result.sim_time_s)
    return 0
