"""Micro-benchmark of the inertia-phase controller.

Prints the offline design time (cold, uncached), the runtime's design-file load time and µs per :meth:`InertiaPhaseControl.step` (median and
p99) for the H∞ and PD variants, stepping the 1→2 reference shift on the linear model.

Usage: ``python benchmarks/bench_controller.py [--steps N]``
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time

import numpy as np

from tcu_service.calibration import NOMINAL
from tcu_design.design import design_inertia_controller
from tcu_service.control.designfile import load_design
from tcu_service.control.inertia import InertiaPhaseControl
from tcu_service.control.observer import OutputTorqueObserver


def bench_step(kind: str, steps: int) -> list[float]:
    ctrl = InertiaPhaseControl(NOMINAL, 1, 2, kind, 0.3)
    times: list[float] = []
    rng = np.random.default_rng(0)
    slips = 134.0 * (1.0 - np.linspace(0.0, 1.0, 40))
    done = 0
    while len(times) < steps:
        ctrl.start(0.0, 134.0, 917.0, 100.0, 100.0)
        for k, s in enumerate(slips):
            t = 0.01 * k
            to = 917.0 + 50.0 * rng.standard_normal()
            t0 = time.perf_counter_ns()
            ctrl.step(t, float(s), to, 270.0, -70.0, 300.0)
            times.append((time.perf_counter_ns() - t0) / 1e3)
        done += 1
    return times[:steps]


def bench_observer(steps: int) -> list[float]:
    obs = OutputTorqueObserver.from_design(load_design(1, 2))
    obs.reset(30.0, 30.0, 900.0)
    times = []
    for k in range(steps):
        t0 = time.perf_counter_ns()
        obs.update(30.0 + 1e-3 * k, 30.0, 930.0, 50.0)
        times.append((time.perf_counter_ns() - t0) / 1e3)
    return times


def _p(times: list[float], q: float) -> float:
    return float(np.percentile(times, q))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20_000)
    args = ap.parse_args(argv)
    design_inertia_controller.cache_clear()
    t0 = time.perf_counter()
    d = design_inertia_controller(NOMINAL, 1, 2)
    t_design = time.perf_counter() - t0
    print(f"design 1->2 (synthesis + 81 corners), cold: {t_design * 1e3:.1f} ms; "
          f"gamma={d.gamma:.3f}, K has {d.K.nstates} states")
    t0 = time.perf_counter()
    design_inertia_controller(NOMINAL, 1, 2)
    print(f"design, cached: {(time.perf_counter() - t0) * 1e6:.1f} µs")
    from tcu_service.control.designfile import _load_checked

    _load_checked.cache_clear()
    t0 = time.perf_counter()
    load_design(1, 2)
    print(f"runtime: load + check the 1->2 design file: {(time.perf_counter() - t0) * 1e3:.2f} ms")
    gc.collect()
    gc.disable()
    try:
        for kind in ("hinf", "pd"):
            ts = bench_step(kind, args.steps)
            print(f"InertiaPhaseControl.step [{kind}]: median {statistics.median(ts):.1f} µs, "
                  f"p99 {_p(ts, 99):.1f} µs, max {max(ts):.1f} µs  ({len(ts)} steps)")
        ts = bench_observer(args.steps)
        print(f"OutputTorqueObserver.update: median {statistics.median(ts):.1f} µs, p99 {_p(ts, 99):.1f} µs")
    finally:
        gc.enable()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
