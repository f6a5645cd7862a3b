"""Every power-on upshift at the nominal point and on a spread of perturbed cars (lockstep).

    python benchmarks/every_upshift.py nominal [--controller hinf|pd]
    python benchmarks/every_upshift.py ff                      # H∞ and PD, feed-forward error 0.3
    python benchmarks/every_upshift.py perturbed [N] [--seed S] # N cars over the envelope
    ... [--jobs 2] [--json FILE]

Nominal point: :func:`tcu_bench.nominal_point.nominal_point_scenario` (request at 2800 rpm,
100 N·m). Perturbed cars: gear pairs in turn; vehicle mass 1250–1900 kg, input inertia ±25 %, shaft
stiffness ±30 %, shaft damping ±50 %, clutch μ 0.24–0.36, grade −5…+8 %, driver torque 40–180 N·m,
sensor-noise seed random (uniform draws from ``random.Random(seed)``); the TCU keeps its nominal
calibration. Prints one Markdown table row per case with the ``--set`` overrides, so any row can
be re-run with ``tcu-bench simulate``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import random
import sys

KEYS = ("shift_completed", "safe_state", "inertia_phase_s", "peak_jerk_m_s3", "lockup_slip_accel_rad_s2",
        "post_lock_oscillation_pct", "torque_rms_error_second_half_pct", "lockup_shock_pct",
        "lockup_declare_delay_s")


def _one(case: tuple) -> dict:
    from plant_emulator.scenario import apply_overrides
    from tcu_bench.lockstep import run_case
    from tcu_bench.nominal_point import nominal_point_scenario

    name, gear, controller, ff, overrides = case
    sc = apply_overrides(nominal_point_scenario(gear), overrides)
    try:
        k = dict(run_case(sc, controller, ff).kpis)
    except Exception as exc:  # a failing case is a result, not the end of the sweep
        k = {"error": f"{type(exc).__name__}: {exc}"}
    k.update(case=name, gear=gear, controller=controller, ff_error=ff, overrides=list(overrides))
    return k


def cases(kind: str, n: int, controller: str, seed: int) -> list[tuple]:
    pairs = (1, 2, 3, 4, 5)
    if kind == "nominal":
        return [(f"{g}-{g + 1}", g, controller, 0.0, ()) for g in pairs]
    if kind == "ff":
        return [(f"{g}-{g + 1} {c} ff 0.3", g, c, 0.3, ()) for g in pairs for c in ("hinf", "pd")]
    rng = random.Random(seed)
    out = []
    for i in range(n):
        g = pairs[i % len(pairs)]
        ov = (f"plant.vehicle_mass_kg={rng.uniform(1250, 1900):.0f}",
              f"plant.input_inertia_kg_m2={0.22 * rng.uniform(0.75, 1.25):.4f}",
              f"plant.shaft_stiffness_nm_rad={10000 * rng.uniform(0.7, 1.3):.0f}",
              f"plant.shaft_damping_nm_s_rad={120 * rng.uniform(0.5, 1.5):.1f}",
              f"plant.clutch_friction_coefficient={rng.uniform(0.24, 0.36):.3f}",
              f"plant.road_grade_pct={rng.uniform(-5, 8):.2f}",
              f"scenario.driver_torque_nm={rng.uniform(40, 180):.0f}",
              f"seed={rng.randrange(1000)}")
        out.append((f"{g}-{g + 1} #{i}", g, controller, 0.0, ov))
    return out


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=("nominal", "ff", "perturbed"))
    ap.add_argument("n", nargs="?", type=int, default=30, help="perturbed cars (default 30)")
    ap.add_argument("--controller", choices=("hinf", "pd"), default="hinf")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    todo = cases(a.kind, a.n, a.controller, a.seed)
    with mp.get_context("spawn").Pool(a.jobs) as pool:
        res = pool.map(_one, todo, chunksize=1)
    print("| case | " + " | ".join(KEYS) + " | overrides |")
    print("|" + "---|" * (len(KEYS) + 2))
    for k in res:
        cells = [_fmt(k.get(x)) for x in KEYS]
        print(f"| {k['case']} | " + " | ".join(cells) + f" | {' '.join(k['overrides'])} {k.get('error', '')}|")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
