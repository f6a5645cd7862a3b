"""The closed-loop bench: plant emulator and TCU in lockstep simulated time (or real time), shift
KPIs, trace, CAN log and plots.

Public names are imported on first use (PEP 562): ``import tcu_bench`` — which the console script
does before it parses its arguments — stays as light as the standard library, and
``import tcu_bench.<module>`` pulls in only what that module needs.
"""

from __future__ import annotations

from hevcan.lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "RunConfig": "tcu_bench.harness",
    "RunResult": "tcu_bench.harness",
    "run": "tcu_bench.harness",
    "compute_kpis": "tcu_bench.kpis",
    "plot_shift": "tcu_bench.plots",
    "BenchError": "tcu_bench.errors",
}

__all__ = [
    "BenchError",
    "RunConfig",
    "RunResult",
    "compute_kpis",
    "plot_shift",
    "run",
]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
