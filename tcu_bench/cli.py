"""``tcu-bench``: the closed-loop bench (DESIGN §6.1).

::

    tcu-bench simulate [--scenario NAME|FILE] [--controller hinf|pd] [--ff-error F]
                       [--set KEY=VALUE ...] [--out DIR] [--log-format blf|asc|log|mf4]
                       [--realtime] [--transport inprocess|virtual] [--seed N]
    tcu-bench compare  [--scenario NAME|FILE] [--set KEY=VALUE ...] [--out DIR] [--seed N]

``simulate`` writes ``DIR/kpis.json``, ``DIR/trace.csv``, ``DIR/can.<fmt>`` and ``DIR/shift.png``
and prints a KPI table. ``compare`` runs H∞ and PD with feed-forward error 0 and 0.3 and writes
``DIR/compare.json`` (the four KPI sets), ``DIR/compare.md`` and ``DIR/compare.png``, plus each
run's ``kpis.json``/``trace.csv`` in ``DIR/<controller>_ff<F>/``.

Exit status: 0 success, 2 bad usage (unknown scenario, bad ``--set`` key or value, bad flag),
1 a run failed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

from . import kpis as K

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_USAGE = 2

COMPARE_RUNS: tuple[tuple[str, float], ...] = (("hinf", 0.0), ("hinf", 0.3), ("pd", 0.0), ("pd", 0.3))

SUMMARY_KEYS: tuple[str, ...] = K.KPI_KEYS + (
    "torque_rms_error_second_half_nm",
    "torque_rms_error_second_half_pct",
    "pre_shift_output_torque_nm",
)


class UsageError(Exception):
    """Bad usage detected after argparse (scenario / override / format)."""


def _ff_error(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1), got {text!r}") from None
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {v:g}")
    return v


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="upshift_1_2", metavar="NAME|FILE",
                   help="packaged scenario name or a .toml file (default: upshift_1_2)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario/plant value by dotted key (repeatable), e.g. "
                        "plant.vehicle_mass_kg=1800; the TCU calibration stays nominal")
    p.add_argument("--seed", type=int, default=None, help="sensor-noise seed (same as --set seed=N)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (created)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tcu-bench",
        description="Closed-loop bench: plant emulator + TCU on a virtual CAN bus, in deterministic "
                    "simulated time (default) or real time; shift KPIs, trace, CAN log and plots.",
    )
    sub = parser.add_subparsers(dest="command", metavar="{simulate,compare,attack}")
    sub.required = True
    sim = sub.add_parser("simulate", help="one closed-loop shift → kpis.json, trace.csv, can.<fmt>, shift.png")
    _common(sim)
    sim.add_argument("--controller", choices=("hinf", "pd"), default="hinf", help="inertia-phase feedback (default hinf)")
    sim.add_argument("--ff-error", type=_ff_error, default=0.0, metavar="F",
                     help="feed-forward error: FF terms scaled to (1 − F) (default 0)")
    sim.add_argument("--log-format", choices=("blf", "asc", "log", "mf4"), default="blf",
                     help="CAN log format (default blf; mf4 needs asammdf)")
    sim.add_argument("--realtime", action="store_true",
                     help="run the asyncio services on a virtual bus in real time instead of lockstep")
    sim.add_argument("--transport", choices=("inprocess", "virtual"), default="inprocess",
                     help="lockstep frame transport: in-process exchange (default) or python-can virtual "
                          "bus objects; both give byte-identical logs")
    cmp_ = sub.add_parser("compare", help="H∞ vs PD × feed-forward error 0 / 0.3 → compare.json/.md/.png")
    _common(cmp_)
    from tcu_bench.attack import add_subparser as add_attack_subparser

    add_attack_subparser(sub)
    return parser


def scenario_label(name_or_path: str) -> str:
    return Path(name_or_path).stem if ("/" in name_or_path or name_or_path.endswith(".toml")) else name_or_path


def default_out(args: argparse.Namespace) -> Path:
    label = scenario_label(args.scenario)
    if args.command == "compare":
        return Path("bench_out") / f"compare_{label}"
    return Path("bench_out") / f"{label}_{args.controller}_ff{args.ff_error:g}"


def _load(args: argparse.Namespace):
    from plant_emulator.scenario import ScenarioError

    from . import harness as H

    overrides = list(args.overrides) + ([f"seed={args.seed}"] if args.seed is not None else [])
    try:
        return H.load_scenario(args.scenario, overrides)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None


def _dump_json(obj: Any, path: Path) -> None:
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def write_run_outputs(result, out: Path, log_format: str | None = "blf", plot: bool = True) -> None:
    from . import harness as H
    from . import plots

    out.mkdir(parents=True, exist_ok=True)
    _dump_json(result.kpis, out / "kpis.json")
    H.write_trace(result, out / "trace.csv")
    if log_format:
        H.write_can_log(result.frames, out / f"can.{log_format}")
    if plot:
        title = f"{result.kpis['scenario']} — {result.config.controller.upper()}, ff_error {result.config.ff_error:g}"
        plots.plot_shift(result.trace, result.kpis, out / "shift.png", title)


def cmd_simulate(args: argparse.Namespace) -> int:
    from . import harness as H

    try:
        H.check_log_format(args.log_format)
    except H.BenchError as exc:
        raise UsageError(str(exc)) from None
    scenario = _load(args)
    out = args.out if args.out is not None else default_out(args)
    print(f"tcu-bench simulate: scenario {scenario.name}, controller {args.controller}, "
          f"ff_error {args.ff_error:g}, {'real time' if args.realtime else 'simulated time'}")
    print(f"output folder: {out}")
    cfg = H.RunConfig(scenario=args.scenario, controller=args.controller, ff_error=args.ff_error,
                      overrides=tuple(args.overrides), seed=args.seed, realtime=args.realtime,
                      transport=args.transport)
    result = H.run(cfg, scenario=scenario)
    write_run_outputs(result, out, args.log_format)
    print(f"simulated {result.sim_time_s:.3f} s in {result.wall_time_s:.3f} s wall "
          f"({result.speed_factor:.1f}x real time)")
    print("KPIs:")
    print(K.format_kpi_table(result.kpis, [k for k in SUMMARY_KEYS if k in result.kpis]))
    print(f"wrote {out / 'kpis.json'}, {out / 'trace.csv'}, {out / ('can.' + args.log_format)}, {out / 'shift.png'}")
    return EXIT_OK


def compare_markdown(scenario_name: str, overrides: Sequence[str], runs: Sequence[dict[str, Any]]) -> str:
    heads = [f"{r['controller'].upper()} ff {r['ff_error']:g}" for r in runs]
    lines = [f"# Controller comparison — {scenario_name}", ""]
    if overrides:
        lines += ["Overrides: " + ", ".join(f"`{o}`" for o in overrides), ""]
    lines += ["| KPI | " + " | ".join(heads) + " |", "|---|" + "---|" * len(runs)]
    for key in SUMMARY_KEYS:
        if key in ("scenario", "controller", "ff_error"):
            continue
        cells = []
        for r in runs:
            v = r.get(key)
            cells.append("—" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v)))
        lines.append(f"| `{key}` | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("KPI definitions: `tcu_bench/kpis.py` (module docstring).")
    return "\n".join(lines) + "\n"


def cmd_compare(args: argparse.Namespace) -> int:
    from . import harness as H
    from . import plots

    scenario = _load(args)
    out = args.out if args.out is not None else default_out(args)
    print(f"tcu-bench compare: scenario {scenario.name}; H∞ and PD × feed-forward error 0 / 0.3")
    print(f"output folder: {out}")
    out.mkdir(parents=True, exist_ok=True)
    kpi_sets: list[dict[str, Any]] = []
    figs: dict[tuple[str, float], tuple[Any, Any]] = {}
    for i, (ctrl, ff) in enumerate(COMPARE_RUNS, 1):
        print(f"[{i}/{len(COMPARE_RUNS)}] {ctrl} ff_error {ff:g} ...", end="", flush=True)
        cfg = H.RunConfig(scenario=args.scenario, controller=ctrl, ff_error=ff,
                          overrides=tuple(args.overrides), seed=args.seed)
        result = H.run(cfg, scenario=scenario)
        write_run_outputs(result, out / f"{ctrl}_ff{ff:g}", log_format=None, plot=False)
        k = result.kpis
        kpi_sets.append(k)
        figs[(ctrl, ff)] = (result.trace, k)
        print(f" done in {result.wall_time_s:.2f} s: completed={k['shift_completed']} "
              f"inertia={k['inertia_phase_s']} s torque_rms_err={k['torque_rms_error_nm']} N·m "
              f"peak_jerk={k['peak_jerk_m_s3']} m/s³")
    overrides = list(args.overrides) + ([f"seed={args.seed}"] if args.seed is not None else [])
    _dump_json({"scenario": scenario.name, "overrides": overrides, "runs": kpi_sets}, out / "compare.json")
    (out / "compare.md").write_text(compare_markdown(scenario.name, overrides, kpi_sets))
    plots.plot_compare(figs, out / "compare.png", title=f"{scenario.name}: H∞ vs PD, feed-forward error 0 (solid) / 0.3 (dashed)")
    print(compare_markdown(scenario.name, overrides, kpi_sets))
    print(f"wrote {out / 'compare.json'}, {out / 'compare.md'}, {out / 'compare.png'}")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # exits 2 on bad usage
    try:
        if args.command == "simulate":
            return cmd_simulate(args)
        if args.command == "attack":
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
