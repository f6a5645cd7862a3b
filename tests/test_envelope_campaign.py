"""100 cases of the operating-envelope campaign (campaigns/envelope.toml), H∞, FF error 0.

Slow tier (``-m slow``): ≈ 4 min on 2 loaded cores. Every case must complete without SAFE_STATE
or overrun, and every ≥ 95 % limit must be met on these 100 cases (the campaign's case i is the
same whatever the case count). Measured: inertia phase 95 / 100 inside 0.32–0.48 s, peak jerk 96 / 100 ≤ 10 m/s³, lock-up slip
acceleration 99 / 100 ≤ 100 rad/s², post-lock oscillation 100 / 100, lock-up shock 96 / 100 ≤ 5 %.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tcu_bench import cli

ROOT = Path(__file__).resolve().parents[1]
CASES = 100

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def summary(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("envelope")
    rc = cli.main(["campaign", str(ROOT / "campaigns" / "envelope.toml"), "--cases", str(CASES),
                   "--workers", "2", "--out", str(out), "--no-report", "--quiet"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] == CASES and s["errors"] == 0
    return s


def _yield(s: dict, kpi: str) -> float:
    return next(lim["yield"] for lim in s["limits"] if lim["kpi"] == kpi)


@pytest.mark.parametrize("kpi", ["shift_completed", "safe_state", "tcu_cycle_overruns", "observer_bound_faults"])
def test_every_case(summary, kpi):
    assert _yield(summary, kpi) == 1.0


@pytest.mark.parametrize("kpi", [
    "inertia_phase_s",
    "peak_jerk_m_s3",
    "lockup_slip_accel_rad_s2",
    "post_lock_oscillation_pct",
    "lockup_shock_pct",
])
def test_95_percent(summary, kpi):
    assert _yield(summary, kpi) >= 0.95
