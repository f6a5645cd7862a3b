"""Soak: closed loop with 1 % random loss and 1 % reordering, two processes on ``udp_multicast``.

    python benchmarks/bench_soak.py --duration 3600 --out /tmp/soak_1h     # the benchmark (1 h)
    python benchmarks/bench_soak.py --duration 60 --out /tmp/soak_60s      # CI-sized version
    python benchmarks/bench_soak.py --duration 60 --load 1                 # … with a CPU-bound process
    python benchmarks/bench_soak.py --duration 60 --lockstep               # same faults, one process
    python benchmarks/bench_soak.py --duration 360 --model                 # receive side only (fast model)

The implementation lives in :mod:`tcu_bench.soak` (shared with the CI test ``tests/test_soak.py``,
which runs the 60 s version); see its docstring for what is measured and reported.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    from tcu_bench.soak import main

    raise SystemExit(main())
