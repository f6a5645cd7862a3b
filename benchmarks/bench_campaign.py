"""Benchmark of ``tcu-bench campaign``: cases per second, wall time and scheduling overhead of the
``campaigns/envelope.toml`` campaign with 1 and 2 local Dask workers.

For each worker count the campaign runs in a fresh ``LocalCluster`` (single-threaded worker
processes on 127.0.0.1) with the automatic batch size, and reports

- ``wall_s``: first task submitted → last row received (the cluster start and the per-worker
  warm-up — imports, controller design — are ``startup_s``, excluded);
- ``cases_per_s`` = cases / ``wall_s``; ``projected_1000_s`` = 1000 / ``cases_per_s``;
- ``case_s``: mean in-worker run time of one case (load, lockstep run, KPIs);
- ``overhead`` = 1 − Σ case run time / (workers × ``wall_s``): everything that is not a case
  running on a worker (dispatch, transfer of the rows, the idle tail at the end).

Usage: ``python benchmarks/bench_campaign.py [--cases N] [--workers 1,2] [--json PATH]``
(default N = 1000, the whole envelope; a smaller N runs the first N cases, which cycle through
every gear pair). Absolute figures depend on the machine's load: measure side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SPEC = REPO / "campaigns" / "envelope.toml"


def run(n_cases: int, workers: int) -> dict:
    from tcu_bench.campaign.draw import draw_case
    from tcu_bench.campaign.run import execute
    from tcu_bench.campaign.spec import load_spec

    spec = load_spec(SPEC).with_cases(n_cases)
    cases = [draw_case(spec, i) for i in range(n_cases)]
    rows: list[dict] = []
    t0 = time.perf_counter()
    stats = execute(cases, spec.limits, lambda batch: rows.extend(r for r, _ in batch), workers=workers,
                    progress=False, key_prefix=f"bench-{workers}")
    total = time.perf_counter() - t0
    assert len(rows) == n_cases and not stats.interrupted and not stats.lost_case_ids
    errors = sum(1 for r in rows if r["error"])
    return {
        "workers": workers, "cases": n_cases, "batch_size": stats.batch_size, "errors": errors,
        "startup_s": round(stats.startup_s, 2), "wall_s": round(stats.wall_s, 2), "total_s": round(total, 2),
        "cases_per_s": round(stats.cases_per_s, 3),
        "projected_1000_s": round(1000.0 / stats.cases_per_s, 1) if stats.cases_per_s else None,
        "case_s": round(stats.busy_s / max(1, stats.cases_run), 4),
        "overhead": round(stats.overhead_fraction, 4),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",")]
    load = os.getloadavg()
    print(f"envelope campaign, {args.cases} cases; {os.cpu_count()} CPUs, load average {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f} at the start")
    results = []
    for w in counts:
        r = run(args.cases, w)
        results.append(r)
        print(f"workers={w}: wall {r['wall_s']:.1f} s (+ {r['startup_s']:.1f} s start-up), "
              f"{r['cases_per_s']:.2f} cases/s (1000 cases ≈ {r['projected_1000_s']} s), "
              f"{r['case_s'] * 1000:.0f} ms per case in the worker, overhead {100 * r['overhead']:.2f} %, "
              f"batches of {r['batch_size']}, {r['errors']} error rows", flush=True)
    if len(results) > 1:
        print(f"speed-up {results[-1]['workers']} vs {results[0]['workers']} workers: "
              f"{results[-1]['cases_per_s'] / results[0]['cases_per_s']:.2f}x")
    end = os.getloadavg()
    print(f"load average at the end {end[0]:.2f} {end[1]:.2f} {end[2]:.2f}")
    if args.json:
        args.json.write_text(json.dumps({"load_start": load, "load_end": end, "runs": results}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
