"""Benchmark: simulated-time speed of the lockstep loop (plant 1 ms + TCU 10 ms, one engine).

    python benchmarks/bench_closed_loop.py [--scenario upshift_1_2] [--controller hinf] [--repeat 5]
                                           [--before DIR] [--json FILE]

Reports the speed factor ``kpis.json`` shows (``sim_time_s / wall_time_s``, the loop only: set-up
and the KPI computation are excluded; target ≥ 20×) and a breakdown of where the wall time goes
(emulator step, TCU step and receive, E2E encoding, trace recording), measured in a separate
instrumented run. Next to each wall-clock factor it prints simulated time / the loop's CPU time
(``time.thread_time``): the same runs, less moved by other processes on a loaded machine (the
target is the wall-clock figure).

``--before DIR`` also runs the lockstep bench of another source tree (e.g. an older commit
unpacked with ``git archive REV | tar -x -C DIR``) in the same benchmark run, interleaved with this
one, each run in a fresh process, so that a loaded machine slows both alike; the ratio of the
medians is the figure to quote.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

TARGET_FACTOR = 20.0
ROOT = Path(__file__).resolve().parents[1]

#: Runs in a fresh interpreter with the tree under test first on ``sys.path``: one warm-up run
#: (H∞ design, caches), then the timed ones; prints the loop's speed factors as JSON.
_DRIVER = """
import json, sys, time
from tcu_bench import harness as H
from tcu_bench import lockstep as L
cpu = []
run = L.Lockstep.run
def timed_run(self, *a, **kw):  # the loop's CPU time of this thread, next to its wall time
    t0 = time.thread_time()
    try:
        return run(self, *a, **kw)
    finally:
        cpu.append(time.thread_time() - t0)
L.Lockstep.run = timed_run
cfg = H.RunConfig(scenario=sys.argv[1], controller=sys.argv[2])
sc = H.load_scenario(cfg.scenario, cfg.all_overrides())
H.run_lockstep(cfg, scenario=sc)
out, out_cpu = [], []
for _ in range(int(sys.argv[3])):
    r = H.run_lockstep(cfg, scenario=sc)
    out.append(r.sim_time_s / r.wall_time_s)
    out_cpu.append(r.sim_time_s / cpu[-1])
print(json.dumps([out, out_cpu]))
"""


def tree_factors(tree: Path, scenario: str, controller: str, runs: int) -> tuple[list[float], list[float]]:
    """(wall-clock speed factors as ``kpis.json`` has them, CPU-time factors of the same runs)."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    res = subprocess.run([sys.executable, "-c", _DRIVER, scenario, controller, str(runs)], cwd=str(tree), env=env,
                         capture_output=True, text=True, timeout=600, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"run in {tree} failed: {res.stderr.strip().splitlines()[-1:]}")
    wall, cpu = json.loads(res.stdout.strip().splitlines()[-1])
    return wall, cpu


def breakdown(scenario: str, controller: str) -> dict[str, float]:
    """Wall time per component (s) in one instrumented run (wrappers add a little overhead)."""
    import plant_emulator.emulator as E
    import tcu_service.node as N
    from hevcan.codec import E2ETransmitter
    from tcu_bench import lockstep as L

    acc: dict[str, float] = defaultdict(float)
    saved = []

    def wrap(owner, name, label):
        fn = getattr(owner, name)

        def timed(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                acc[label] += time.perf_counter() - t0

        setattr(owner, name, timed)
        saved.append((owner, name, fn))

    sc = L.load_scenario(scenario)
    L.run_case(sc, controller, duration_s=0.1)  # warm-up
    wrap(E.Emulator, "step", "emulator.step (incl. its encoding)")
    wrap(E.Emulator, "on_message", "emulator.on_message")
    wrap(N.TcuNode, "step", "tcu.step (incl. its encoding)")
    wrap(N.TcuNode, "on_message", "tcu.on_message")
    wrap(E2ETransmitter, "frame", "  of which E2E encoding (both)")
    wrap(L.TraceRecorder, "on_step", "trace recording")
    try:
        res = L.run_case(sc, controller)
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    loop = res.wall_time_s
    acc["engine (rest)"] = loop - sum(v for k, v in acc.items() if not k.startswith("  "))
    acc["total"] = loop
    return dict(acc)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="upshift_1_2")
    p.add_argument("--controller", default="hinf", choices=("hinf", "pd"))
    p.add_argument("--repeat", type=int, default=5, help="fresh processes per tree (3 timed runs each)")
    p.add_argument("--before", type=Path, default=None, metavar="DIR", help="another source tree to compare with")
    p.add_argument("--json", default=None, help="write the results as JSON to this file")
    args = p.parse_args(argv)

    trees = {"this tree": ROOT} | ({"before": args.before.resolve()} if args.before else {})
    factors: dict[str, list[float]] = {k: [] for k in trees}
    cpu_factors: dict[str, list[float]] = {k: [] for k in trees}
    for i in range(args.repeat):
        for label, tree in trees.items():
            f, fc = tree_factors(tree, args.scenario, args.controller, 3)
            factors[label] += f
            cpu_factors[label] += fc
            print(f"round {i + 1} {label:>9}: " + ", ".join(f"{x:.1f}×" for x in f)
                  + "  (CPU time: " + ", ".join(f"{x:.1f}×" for x in fc) + ")", flush=True)
    med = {k: statistics.median(v) for k, v in factors.items()}
    best = {k: max(v) for k, v in factors.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu_factors.items()}
    parts = breakdown(args.scenario, args.controller)
    total = parts["total"]
    print(f"\nbreakdown of one instrumented run of this tree ({total:.3f} s wall):")
    for k, v in sorted(parts.items(), key=lambda kv: -kv[1]):
        if k != "total":
            print(f"  {k:<38} {v:7.3f} s  {100 * v / total:5.1f} %")
    for k in trees:
        print(f"{k:>9}: speed factor median {med[k]:.1f}×, best {best[k]:.1f}× "
              f"(sim time / the loop's CPU time: median {med_cpu[k]:.1f}×)")
    if args.before:
        print(f"ratio this tree / before (medians): {med['this tree'] / med['before']:.2f}× "
              f"(CPU time: {med_cpu['this tree'] / med_cpu['before']:.2f}×)")
    verdict = "PASS" if med["this tree"] >= TARGET_FACTOR else "FAIL"
    print(f"target ≥ {TARGET_FACTOR:.0f}× (median of this tree): {verdict} "
          f"(2 cores shared with other work: absolute figures vary with the load)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"scenario": args.scenario, "controller": args.controller, "speed_factors": factors,
                       "cpu_speed_factors": cpu_factors, "median": med, "best": best, "median_cpu": med_cpu, "target": TARGET_FACTOR, "breakdown_s": parts}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
