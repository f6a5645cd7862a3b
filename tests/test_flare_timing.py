"""The torque-phase flare detection under frame-timing skew, in lockstep (deterministic).

In real time the latest engine-speed frame (``EMS_Engine``) and the latest shaft-speed frame
(``TSS_Shafts``) can be a cycle apart; in lockstep all frames of an instant arrive together. The
bus-level ``delay`` fault of the emulator holds every frame of one message by 10 ms, so the TCU
reads that message one cycle late all through the torque phase: on the nominal 1→2 (engine
accelerating at ≈ 140 rad/s²) a TSS frame one cycle old reads as a 1.2–1.5 rad/s flare that is not
there. The shift must go as without the fault — the torque phase not ended early — and a detector
that compares the latest frames as they come (one sample, no skew margin) fails this: it ends the
torque phase ≈ 50 ms early with a ≈ 38 m/s³ jerk, the figure seen once in the two-process run.
"""

from __future__ import annotations

import dataclasses

import pytest

import tcu_service.core as core
from plant_emulator.faults import Fault
from tcu_bench.lockstep import run_case
from tcu_bench.nominal_point import nominal_point_scenario
from tcu_service.control.flare import FlareConfig, FlareDetector

#: the shift is requested at 0.5 s; the delay covers the whole shift
DELAY_S = (0.3, 1.5)
#: compares the latest frames of each message as they come, one sample confirms
NAIVE = FlareConfig(confirm_samples=1, pair_window_s=1e9, min_growth_rad_s2=-1e9,
                    max_slip_accel_rad_s2=1e9, skew_margin_cycles=0.0)


def _run(faults=()):
    scn = nominal_point_scenario(1)
    return run_case(dataclasses.replace(scn, faults=tuple(faults)), "hinf", 0.0).kpis


def _delayed(message: str) -> list[Fault]:
    return [Fault("delay", message, DELAY_S[0], DELAY_S[1], {"delay_ms": 10.0})]


@pytest.fixture(scope="module")
def clean():
    return _run()


def test_shaft_frames_a_cycle_late_do_not_end_the_torque_phase_early(clean):
    k = _run(_delayed("TSS_Shafts"))
    assert k["shift_completed"] and not k["safe_state"]
    assert k["torque_phase_s"] == pytest.approx(clean["torque_phase_s"], abs=0.01)
    assert k["peak_jerk_m_s3"] <= 5.0  # the nominal-point target
    assert k["lockup_slip_accel_rad_s2"] <= 50.0


def test_engine_frames_a_cycle_late_do_not_end_the_torque_phase_early(clean):
    """The other way round: the engine read a cycle late looks pulled below its shaft."""
    k = _run(_delayed("EMS_Engine"))
    assert k["shift_completed"] and not k["safe_state"]
    assert k["torque_phase_s"] >= clean["torque_phase_s"] - 0.01


def test_the_check_fails_with_a_detector_that_compares_latest_frames(clean, monkeypatch):
    """The same run with the skew-blind comparison: the torque phase ends early (this test's
    bound is not vacuous)."""
    class Naive(FlareDetector):
        def __init__(self, config: FlareConfig, input_inertia_kg_m2: float) -> None:
            super().__init__(NAIVE, input_inertia_kg_m2)

    monkeypatch.setattr(core, "FlareDetector", Naive)
    k = _run(_delayed("TSS_Shafts"))
    assert k["torque_phase_s"] < clean["torque_phase_s"] - 0.03
    assert k["peak_jerk_m_s3"] > 10.0
