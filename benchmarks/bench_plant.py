"""Benchmark of the plant model alone (driveline + actuators + sensors), simulated time.

Prints µs per 1 ms physics step and the real-time factor (simulated / wall time) for:

- ``fixed_gear``: 1st gear, clutch 1 locked, constant torque (the fixed-gear fast path);
- ``upshift_1_2``: an open-loop scripted power-on 1→2 shift (preselect, torque handover,
  inertia phase with clutch 2 slipping, lock-up), repeated (general stick-slip path);
- ``coastdown``: both shafts neutral, clutches open (general path);
- ``fixed_gear+io``: as ``fixed_gear`` plus ``truth_values()`` every step (a 1 ms trace row) and
  ``sensors()`` every 10 ms (what the virtual ECUs read).

Usage: ``python benchmarks/bench_plant.py [--seconds S] [--repeat N]``. Not a timed test.
"""

from __future__ import annotations

import argparse
import gc
import time

from plant_emulator.driveline import InitialState, Plant, PlantInputs
from plant_emulator.params import PlantParams


def _upshift_inputs(p: PlantParams):
    mu_n_r = p.clutch_friction_coefficient * p.clutch_friction_faces * p.clutch_mean_radius_m
    x_slip = p.clutch_position_for_force_mm(130.0 / mu_n_r)
    x_kiss = p.clutch_kiss_point_mm
    table = []
    for n in range(1600):
        t = n * p.dt_s
        te, tm, g1, g2, c1, c2 = 60.0, 40.0, 1, 0, 12.0, 0.0
        if t >= 0.05:
            g2 = 2
        if t >= 0.30:
            s = min(1.0, (t - 0.30) / 0.15)
            c2 = x_kiss + s * (x_slip - x_kiss)
            c1 = 12.0 * (1.0 - s)
        if t >= 0.45:
            tm = -10.0
        if t >= 0.85:  # clutch 2 has locked (≈0.79 s): clamp it, release gear 1
            tm, c2, g1 = 40.0, 12.0, 0
        table.append(PlantInputs(te, tm, c1, c2, g1, g2))
    return table


def bench(name: str, seconds: float, repeat: int) -> tuple[float, float]:
    p = PlantParams()
    n_steps = int(round(seconds / p.dt_s))
    best = float("inf")
    for _ in range(repeat):
        if name == "coastdown":
            plant = Plant(p, InitialState(coast=True, vehicle_speed_kmh=120.0))
            inputs = [PlantInputs(0.0, 0.0, 0.0, 0.0, 0, 0)]
        elif name == "upshift_1_2":
            plant = None
            inputs = _upshift_inputs(p)
        else:
            plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0, engine_torque_nm=60.0, motor_torque_nm=40.0))
            inputs = [PlantInputs(60.0, 40.0, 12.0, 0.0, 1, 0)]
        io = name.endswith("+io")
        gc.collect()
        gc.disable()
        t0 = time.perf_counter()
        t = 0.0
        m = len(inputs)
        for n in range(n_steps):
            if name == "upshift_1_2" and n % m == 0:
                plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0, engine_torque_nm=60.0,
                                              motor_torque_nm=40.0))
                t = 0.0
            plant.step(t, inputs[n % m])
            t += p.dt_s
            if io:
                plant.truth_values()
                if n % 10 == 0:
                    plant.sensors()
        wall = time.perf_counter() - t0
        gc.enable()
        best = min(best, wall)
    us_per_step = best / n_steps * 1e6
    return us_per_step, seconds / best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="simulated seconds per run (default 8)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the best is reported (default 3)")
    args = ap.parse_args(argv)
    print(f"{'case':16s} {'µs/1ms step':>12s} {'real-time factor':>17s}")
    for name in ("fixed_gear", "upshift_1_2", "coastdown", "fixed_gear+io"):
        us, rtf = bench(name, args.seconds, args.repeat)
        print(f"{name:16s} {us:12.2f} {rtf:16.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
