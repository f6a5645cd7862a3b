"""Benchmark: simulated-time speed of the full closed loop (plant 1 ms + TCU 10 ms, lockstep).

    python benchmarks/bench_closed_loop.py [--scenario upshift_1_2] [--controller hinf] [--repeat 3]
                                           [--json FILE]

Reports the speed factor (simulated seconds per wall-clock second; target ≥ 100×) of the lockstep
loop of ``tcu_bench.harness.run_lockstep`` — plant and TCU steps, the virtual-bus exchange and the
trace rows; the one-off set-up (emulator and TCU construction, H∞ design cache) and the KPI
computation are reported separately / excluded — and a breakdown of where the wall time goes (emulator step, TCU step,
virtual bus send/recv, trace row, rest of the harness), measured in a separate instrumented run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import defaultdict

TARGET_FACTOR = 100.0


def _timed_run(cfg):
    from tcu_bench import harness as H

    scenario = H.load_scenario(cfg.scenario, cfg.all_overrides())
    # time only the lockstep loop: wrap compute_run_kpis out of the measurement
    orig = H.compute_run_kpis
    H.compute_run_kpis = lambda result: {}
    try:
        t0 = time.perf_counter()
        res = H.run_lockstep(cfg, scenario=scenario)
        wall = time.perf_counter() - t0
    finally:
        H.compute_run_kpis = orig
    return res, wall


def breakdown(cfg) -> dict[str, float]:
    """Wall time per component (s) in one instrumented run."""
    import can.interfaces.virtual as V
    import plant_emulator.emulator as E
    import plant_emulator.service as S
    import tcu_service.node as N

    acc: dict[str, float] = defaultdict(float)

    def wrap(owner, name, label):
        fn = getattr(owner, name)

        def timed(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                acc[label] += time.perf_counter() - t0

        setattr(owner, name, timed)
        return fn

    saved = [
        (E.Emulator, "step", wrap(E.Emulator, "step", "emulator.step")),
        (E.Emulator, "on_message", wrap(E.Emulator, "on_message", "emulator.on_message")),
        (N.TcuNode, "step", wrap(N.TcuNode, "step", "tcu.step")),
        (N.TcuNode, "on_message", wrap(N.TcuNode, "on_message", "tcu.on_message")),
        (S, "trace_row", wrap(S, "trace_row", "trace_row")),
        (V.VirtualBus, "send", wrap(V.VirtualBus, "send", "virtual bus send")),
        (V.VirtualBus, "recv", wrap(V.VirtualBus, "recv", "virtual bus recv")),
    ]
    try:
        _, wall = _timed_run(cfg)  # noqa: F841
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    # on_message runs inside the drain (recv is timed separately); send/recv do not nest
    loop = _.wall_time_s
    acc["harness (rest)"] = loop - sum(acc.values())
    acc["total"] = loop
    return dict(acc)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="upshift_1_2")
    p.add_argument("--controller", default="hinf", choices=("hinf", "pd"))
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", default=None, help="write the results as JSON to this file")
    args = p.parse_args(argv)

    from tcu_bench import harness as H

    cfg = H.RunConfig(scenario=args.scenario, controller=args.controller)
    factors = []
    sim = None
    for i in range(args.repeat):
        res, wall = _timed_run(cfg)
        sim, loop = res.sim_time_s, res.wall_time_s
        factors.append(sim / loop)
        print(f"run {i + 1}: simulated {sim:.3f} s in {loop:.3f} s wall (lockstep loop) → {sim / loop:.1f}× "
              f"real time; set-up (emulator + TCU construction) {wall - loop:.3f} s")
    best, med = max(factors), statistics.median(factors)
    parts = breakdown(cfg)
    total = parts["total"]
    print(f"\nbreakdown of one instrumented run ({total:.3f} s wall for {sim:.3f} s simulated):")
    for k, v in sorted(parts.items(), key=lambda kv: -kv[1]):
        if k != "total":
            print(f"  {k:<22} {v:7.3f} s  {100 * v / total:5.1f} %  {1e6 * v / (sim * 1000):7.1f} µs per simulated ms")
    verdict = "PASS" if best >= TARGET_FACTOR else "FAIL"
    print(f"\nspeed factor: best {best:.1f}×, median {med:.1f}× (target ≥ {TARGET_FACTOR:.0f}×): {verdict}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"scenario": args.scenario, "controller": args.controller, "sim_time_s": sim,
                       "speed_factors": factors, "best": best, "median": med, "target": TARGET_FACTOR,
                       "breakdown_s": parts}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
