"""``tcu-bench compare``: H∞ vs PD × feed-forward error 0 / 0.3 → compare.json/.md/.png."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from . import common

COMPARE_RUNS: tuple[tuple[str, float], ...] = (("hinf", 0.0), ("hinf", 0.3), ("pd", 0.0), ("pd", 0.3))


def add_subparser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "compare", help="H∞ vs PD × feed-forward error 0 / 0.3 → compare.json/.md/.png",
        description="H∞ and PD with feed-forward error 0 and 0.3 on one scenario (the paper's Figs 6–9): "
                    "compare.json (the four KPI sets), compare.md, compare.png, and each run's kpis.json / "
                    "trace.csv in <controller>_ff<F>/.",
        epilog=common.EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    common.add_common(p)
    p.set_defaults(func=run)
    return p


def compare_markdown(scenario_name: str, overrides: Sequence[str], runs: Sequence[dict[str, Any]]) -> str:
    SUMMARY_KEYS = common.summary_keys()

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


def run(args: argparse.Namespace) -> int:
    if args.list_keys:
        return common.list_keys()
    from tcu_bench import harness as H
    from tcu_bench import plots
    from tcu_bench.subparsers.simulate import write_run_outputs

    scenario = common.load(args)
    out = common.check_out(args.out if args.out is not None else common.default_out(args))
    overrides = common.all_overrides(args)
    print(f"tcu-bench compare: scenario {scenario.name}; H∞ and PD × feed-forward error 0 / 0.3")
    if overrides:
        print(f"overrides (plant and scenario only; the TCU keeps its nominal calibration): {' '.join(overrides)}")
    print(f"output folder: {out}")
    kpi_sets: list[dict[str, Any]] = []
    figs: dict[tuple[str, float], tuple[Any, Any]] = {}
    loop_s = sim_s = 0.0
    with common.atomic_out(out) as tmp:
        for i, (ctrl, ff) in enumerate(COMPARE_RUNS, 1):
            print(f"[{i}/{len(COMPARE_RUNS)}] {ctrl} ff_error {ff:g} ...", end="", flush=True)
            cfg = H.RunConfig(scenario=args.scenario, controller=ctrl, ff_error=ff,
                              overrides=tuple(args.overrides), seed=args.seed)
            result = H.run(cfg, scenario=scenario)
            write_run_outputs(result, tmp / f"{ctrl}_ff{ff:g}", log_format=None, plot=False)
            k = result.kpis
            kpi_sets.append(k)
            figs[(ctrl, ff)] = (result.trace, k)
            loop_s += result.wall_time_s
            sim_s += result.sim_time_s
            print(f" done in {result.wall_time_s:.2f} s: completed={k['shift_completed']} "
                  f"inertia={k['inertia_phase_s']} s torque_rms_err={k['torque_rms_error_nm']} N·m "
                  f"peak_jerk={k['peak_jerk_m_s3']} m/s³")
        common.dump_json({"scenario": scenario.name, "overrides": overrides, "runs": kpi_sets}, tmp / "compare.json")
        (tmp / "compare.md").write_text(compare_markdown(scenario.name, overrides, kpi_sets))
        plots.plot_compare(figs, tmp / "compare.png",
                           title=f"{scenario.name}: H∞ vs PD, feed-forward error 0 (solid) / 0.3 (dashed)")
    print(compare_markdown(scenario.name, overrides, kpi_sets))
    print(f"wrote {out / 'compare.json'}, {out / 'compare.md'}, {out / 'compare.png'}")
    common.print_times(loop_s, sim_s)
    return 0
