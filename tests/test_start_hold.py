"""The emulator's start-up hold in process (no clock, no bus): the car waits at scenario time 0
for the TCU while the ECUs' actuators follow its valid commands.

The realtime counterpart (two processes, emulator first, TCU 2 s later) is
``tests/test_start_order.py``; here the same situation is stepped by hand, one millisecond at a
time, with the release held off for longer than the TCU's actuator-check grace — what a loaded
machine does to the real-time release — so the TCU's clutch-tracking monitor is armed while the
scenario clock still stands.
"""

from __future__ import annotations

import dataclasses

import pytest

from plant_emulator.driveline import InitialState, Plant, PlantInputs
from plant_emulator.emulator import Emulator, transmitting_gear
from plant_emulator.params import PlantParams
from plant_emulator.scenario import load_scenario
from tcu_service.monitors import ACTUATOR_GRACE_CYCLES, ACTUATOR_TRACKING_TOL_MM
from tcu_service.node import TcuNode

TCU_START_MS = 1000
#: release this long after the TCU's commands are VALID: past the monitor's grace (10 ms cycles)
RELEASE_LATE_MS = (ACTUATOR_GRACE_CYCLES + 10) * 10


def _held_run(tcu_start_ms: int | None, release_late_ms: int, hold_limit_ms: int = 5000) -> dict:
    """Step a held emulator and (from ``tcu_start_ms``) a TCU in lockstep; release the hold
    ``release_late_ms`` after the TCU's commands are VALID, then run the scenario to its end."""
    sc = load_scenario("upshift_1_2")
    emu = Emulator(sc)
    emu.holding = True
    truth0 = emu.truth
    tcu = TcuNode() if tcu_start_ms is not None else None
    to_emu: list = []
    valid_ms = release_ms = None
    at_release = None
    phases: set[str] = set()
    end_ms = hold_limit_ms
    k = 0
    while k < end_ms:
        t = k / 1000.0
        for msg in to_emu:
            emu.on_message(msg, t)
        to_emu = []
        if emu.holding and emu.tcu_commands_valid():
            valid_ms = k if valid_ms is None else valid_ms
            if k >= valid_ms + release_late_ms:
                at_release = (emu.truth, emu.last_commands)
                emu.release(t)
                release_ms = k
                end_ms = k + round(sc.duration_s * 1000)
        out = emu.step(t)
        if tcu is not None and k >= tcu_start_ms:
            for msg in out:
                tcu.on_message(msg, t)
            if (k - tcu_start_ms) % 10 == 0:
                to_emu = list(tcu.step(t))
                phases.add(tcu.last_outputs.phase.name)
        k += 1
    return {"emu": emu, "tcu": tcu, "truth0": truth0, "valid_ms": valid_ms, "release_ms": release_ms,
            "at_release": at_release, "phases": phases}


def test_held_clutch_actuators_follow_the_tcu_and_the_shift_completes_after_a_late_release() -> None:
    r = _held_run(TCU_START_MS, RELEASE_LATE_MS)
    assert r["release_ms"] == r["valid_ms"] + RELEASE_LATE_MS, r
    emu, tcu = r["emu"], r["tcu"]
    assert "SAFE_STATE" not in r["phases"], tcu.monitors.first_reason
    truth, cmd = r["at_release"]
    truth0 = r["truth0"]
    # the TCU asked for a clamp position the car did not start with ...
    assert abs(cmd.clutch1_position_cmd_mm - truth0.clutch1_position_mm) > ACTUATOR_TRACKING_TOL_MM, cmd
    # ... and the CAS got there while the driveline stood still at scenario time 0
    assert truth.clutch1_position_mm == pytest.approx(cmd.clutch1_position_cmd_mm, abs=0.05)
    assert truth.clutch2_position_mm == pytest.approx(cmd.clutch2_position_cmd_mm, abs=0.05)
    for name in ("time_s", "engine_speed_rad_s", "input_shaft1_speed_rad_s", "input_shaft2_speed_rad_s",
                 "vehicle_speed_m_s", "shaft1_gear", "shaft2_gear", "clutch1_locked", "clutch_energy_j"):
        assert getattr(truth, name) == getattr(truth0, name), name
    assert not tcu.monitors.first_reason
    assert transmitting_gear(emu.truth) == 2
    assert emu.safe_state_seen_s is None
    assert emu.counters.fallback_entries == {"MCU": 0, "CAS": 0, "TSS": 0}


def test_hold_without_a_tcu_keeps_the_initial_state_and_starts_no_fallback() -> None:
    r = _held_run(None, 0, hold_limit_ms=1000)
    emu = r["emu"]
    assert emu.holding and r["valid_ms"] is None
    assert dataclasses.asdict(emu.truth) == dataclasses.asdict(r["truth0"])
    assert emu.counters.fallback_entries == {"MCU": 0, "CAS": 0, "TSS": 0}
    assert not any(emu.fallbacks_active.values())


def test_step_actuators_moves_the_actuators_only() -> None:
    p = PlantParams()
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=20.0, engine_torque_nm=80.0, motor_torque_nm=20.0))
    before = plant.truth()
    u = PlantInputs(100.0, 40.0, 9.0, 0.0, 1, 0)
    for _ in range(5):
        plant.step_actuators(u)
    after = plant.truth()
    moved = {"clutch1_position_mm", "engine_torque_nm", "motor_torque_nm", "clutch1_capacity_nm",
             "motor_torque_limit_nm"}
    changed = {f for f, v in dataclasses.asdict(after).items() if v != dataclasses.asdict(before)[f]}
    assert {"clutch1_position_mm", "engine_torque_nm", "motor_torque_nm"} <= changed <= moved
    # 5 ms at the rate limit from the full stroke
    assert after.clutch1_position_mm == pytest.approx(p.clutch_full_stroke_mm - 5e-3 * p.clutch_actuator_rate_mm_s)
