"""Every power-on upshift 1→2 … 5→6 at the nominal point, H∞ and PD, feed-forward error 0 / 30 %.

Nominal point: nominal car, 100 N·m driver torque, the HCU asks for the next gear at 0.5 s when the
engine turns ≈ 2800 rpm, 0.40 s inertia-phase target. Each case is one lockstep run of 3.5 s,
made once per module (``runs``) and shared by the checks. Targets (per gear pair):

* nominal, H∞: inertia phase 0.40 ± 0.02 s, peak jerk ≤ 5 m/s³, lock-up slip acceleration
  ≤ 50 rad/s², post-lock oscillation ≤ 2 %; shift completed, no SAFE_STATE, no overrun, the
  observer inside its physical bound; also the envelope's lock-up shock ≤ 5 % and the TCU
  declaring LOCKUP no later than the clutch sticks;
* 30 % FF error: H∞ second-half output-torque RMS ≤ 5 % and inertia phase 0.36–0.44 s; PD's
  second-half RMS at least twice H∞'s.

Unmet targets are strict xfails with the figure measured on this tree.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcu_bench.lockstep import run_case
from tcu_bench.nominal_point import nominal_point_scenario

PAIRS = (1, 2, 3, 4, 5)
REQUEST_RPM = 2800.0


class _Runs:
    """Lockstep runs made on first use and kept for the module."""

    def __init__(self) -> None:
        self._kpis: dict[tuple[int, str, float], dict] = {}

    def __call__(self, gear: int, controller: str = "hinf", ff_error: float = 0.0) -> dict:
        key = (gear, controller, ff_error)
        if key not in self._kpis:
            res = run_case(nominal_point_scenario(gear), controller, ff_error)
            k = dict(res.kpis)
            k["_output_torque_est_nm"] = res.trace["output_torque_est_nm"]  # against the physical bound
            t = res.trace["time_s"]
            i_req = int(np.searchsorted(t, 0.5))
            k["_engine_rpm_at_request"] = float(res.trace["engine_speed_rad_s"][i_req]) * 60.0 / (2.0 * math.pi)
            self._kpis[key] = k
        return self._kpis[key]


@pytest.fixture(scope="module")
def runs() -> _Runs:
    return _Runs()


def _xfail(cases: dict[int, str]):
    """Parametrize over the gear pairs, strict xfail with the measured figure where unmet."""
    return pytest.mark.parametrize("gear", [
        pytest.param(g, id=f"{g}-{g + 1}", marks=pytest.mark.xfail(strict=True, reason=cases[g]))
        if g in cases else pytest.param(g, id=f"{g}-{g + 1}") for g in PAIRS])


@_xfail({})
def test_nominal_point_requests_the_shift_near_2800_rpm(runs, gear):
    assert runs(gear)["_engine_rpm_at_request"] == pytest.approx(REQUEST_RPM, abs=100.0)


# ------------------------------------------------------------------------------ nominal, H∞
@_xfail({})
def test_nominal_shift_completes_cleanly(runs, gear):
    k = runs(gear)
    assert k["shift_completed"] is True and k["safe_state"] is False
    assert k["tcu_cycle_overruns"] == 0 and k["e2e_errors"] == 0
    assert k["emulator_commands_rejected"] == 0


@_xfail({})
def test_nominal_observer_within_physical_bound(runs, gear):
    from tcu_service.core import TcuController

    est = np.asarray(runs(gear)["_output_torque_est_nm"], dtype=float)
    bound = TcuController().output_torque_bound_nm(gear)
    est = est[np.isfinite(est)]
    assert est.size and float(np.max(np.abs(est))) < bound
    assert runs(gear)["observer_bound_faults"] == 0  # the TCU's own count agrees


@_xfail({})
def test_nominal_inertia_phase(runs, gear):
    assert runs(gear)["inertia_phase_s"] == pytest.approx(0.40, abs=0.02)


@_xfail({})
def test_nominal_peak_jerk(runs, gear):
    assert runs(gear)["peak_jerk_m_s3"] <= 5.0


@_xfail({})
def test_nominal_lockup_slip_acceleration(runs, gear):
    assert runs(gear)["lockup_slip_accel_rad_s2"] <= 50.0


@_xfail({})
def test_nominal_post_lock_oscillation(runs, gear):
    assert runs(gear)["post_lock_oscillation_pct"] <= 2.0


@_xfail({})
def test_nominal_lockup_shock(runs, gear):
    """Largest |T_o − T_post| in the 300 ms after the clutch sticks, within the envelope's 5 %."""
    assert runs(gear)["lockup_shock_pct"] <= 5.0


@_xfail({})
def test_nominal_tcu_declares_lockup_before_the_clutch_sticks(runs, gear):
    assert runs(gear)["lockup_declare_delay_s"] <= 0.0


# ------------------------------------------------------------------------------ 30 % FF error
@_xfail({})
def test_ff_error_hinf_torque_tracking(runs, gear):
    assert runs(gear, "hinf", 0.3)["torque_rms_error_second_half_pct"] <= 5.0


@_xfail({})
def test_ff_error_hinf_inertia_phase(runs, gear):
    assert 0.36 <= runs(gear, "hinf", 0.3)["inertia_phase_s"] <= 0.44


@_xfail({})
def test_ff_error_pd_at_least_twice_hinf(runs, gear):
    h = runs(gear, "hinf", 0.3)["torque_rms_error_second_half_pct"]
    p = runs(gear, "pd", 0.3)["torque_rms_error_second_half_pct"]
    assert p >= 2.0 * h
