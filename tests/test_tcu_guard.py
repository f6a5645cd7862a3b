"""Output guard: motor limit and slew, stroke limits, synchronizer interlock, tie-up prevention,
SAFE_STATE outputs; and the TX side: commands are never silently clamped, debug values are."""

from __future__ import annotations

import dataclasses
import math

import pytest

from tcu_service import tcucan
from tcu_service.calibration import NOMINAL
from hevcan.codec import E2ETransmitter, EncodeRangeError
from tcu_service.control.clutchmap import ClutchMap
from tcu_service.guard import OutputGuard
from tcu_service.types import ShiftPhase, TcuOutputs

from tcu_helpers import decode_frames, valid_inputs

TS = 0.01
CMAP = ClutchMap(NOMINAL.clutch)
KISS = NOMINAL.clutch.kiss_point_mm


def _out(**kw) -> TcuOutputs:
    base = dict(phase=ShiftPhase.FIXED_GEAR, current_gear=1, target_gear=1, clutch1_target_mm=8.0,
                shaft1_gear_target=1, input_torque_request_nm=100.0)
    base.update(kw)
    return TcuOutputs(**base)


def test_motor_request_within_mcu_limit_and_slew_limited():
    g = OutputGuard()
    inp = valid_inputs(motor_torque_nm=0.0, motor_torque_limit_nm=80.0)
    seen = []
    for k in range(6):
        o = g.apply(_out(phase=ShiftPhase.TORQUE_PHASE, torque_intervention=True, motor_torque_request_nm=200.0),
                    inp, k * TS)
        seen.append(o.motor_torque_request_nm)
    assert seen[0] == pytest.approx(50.0)  # starts at the actual torque (0), 50 N·m per cycle
    assert seen[1] == pytest.approx(80.0)  # then clipped to the MCU limit
    assert max(seen) <= 80.0 and g.last_report.motor_limited
    # a shrinking limit wins over the slew limit at once
    o = g.apply(_out(phase=ShiftPhase.TORQUE_PHASE, torque_intervention=True, motor_torque_request_nm=200.0),
                dataclasses.replace(inp, motor_torque_limit_nm=20.0), 6 * TS)
    assert o.motor_torque_request_nm == 20.0
    # negative side, and the calibrated motor maximum caps a silly MCU limit
    g2 = OutputGuard()
    big = valid_inputs(motor_torque_nm=-160.0, motor_torque_limit_nm=300.0)
    o = g2.apply(_out(torque_intervention=True, motor_torque_request_nm=-400.0), big, 0.0)
    assert o.motor_torque_request_nm == -NOMINAL.motor_torque_max_nm


def test_intervention_starts_bumpless_from_actual_motor_torque():
    g = OutputGuard()
    inp = valid_inputs(motor_torque_nm=30.0)
    g.apply(_out(motor_torque_request_nm=30.0), inp, 0.0)  # no intervention
    o = g.apply(_out(torque_intervention=True, motor_torque_request_nm=-100.0), inp, TS)
    assert o.motor_torque_request_nm == pytest.approx(30.0 - 50.0)
    assert g.last_report.motor_slewed


def test_non_finite_motor_request_switches_intervention_off():
    g = OutputGuard()
    o = g.apply(_out(torque_intervention=True, motor_torque_request_nm=math.nan), valid_inputs(), 0.0)
    assert not o.torque_intervention and math.isfinite(o.motor_torque_request_nm)
    assert g.last_report.non_finite


@pytest.mark.parametrize("x,expected", [(-3.0, 0.0), (20.0, NOMINAL.clutch.full_stroke_mm), (math.nan, 0.0),
                                        (math.inf, 0.0), (5.0, 5.0)])
def test_clutch_targets_within_stroke(x, expected):
    g = OutputGuard()
    o = g.apply(_out(clutch1_target_mm=x), valid_inputs(), 0.0)
    assert o.clutch1_target_mm == expected


def test_gear_change_only_with_open_clutch():
    g = OutputGuard()
    inp = valid_inputs()  # 1st engaged on shaft 1, clutch 1 at 8 mm
    o = g.apply(_out(shaft1_gear_target=3, clutch1_target_mm=8.0), inp, 0.0)
    assert o.shaft1_gear_target == 1 and g.last_report.gear_held
    # the idle shaft (clutch 2 open) may preselect
    o = g.apply(_out(shaft2_gear_target=2, clutch2_target_mm=0.0), inp, TS)
    assert o.shaft2_gear_target == 2
    # a closing clutch 2 blocks it
    o = g.apply(_out(shaft2_gear_target=2, clutch2_target_mm=5.0),
                dataclasses.replace(inp, clutch2_position_mm=0.0), 2 * TS)
    assert o.shaft2_gear_target == 0


def _both_engaged(**kw):
    return valid_inputs(shaft2_gear=2, **kw)


def test_torque_phase_overlap_is_not_a_tie_up():
    """The DCT torque phase: off-going locked (1.5·(1−r)·T), on-coming slipping (r·1.3·T)."""
    g = OutputGuard()
    t_d = 100.0
    for k in range(13):
        r = k / 12
        t_in = t_d * (1 + 0.3 * r)
        out = _out(phase=ShiftPhase.TORQUE_PHASE, shaft2_gear_target=2, input_torque_request_nm=t_in,
                   clutch1_target_mm=CMAP.position_mm((1 - r) * 1.5 * t_d),
                   clutch2_target_mm=CMAP.position_mm(r * t_in))
        o = g.apply(out, _both_engaged(driver_torque_nm=t_d), k * TS)
        assert not g.last_report.tieup_prevented, r
        assert (o.clutch1_target_mm, o.clutch2_target_mm) == (out.clutch1_target_mm, out.clutch2_target_mm)


def test_tie_up_is_prevented():
    g = OutputGuard()
    out = _out(shaft2_gear_target=2, clutch1_target_mm=9.0, clutch2_target_mm=8.0, input_torque_request_nm=100.0)
    o = g.apply(out, _both_engaged(driver_torque_nm=100.0), 0.0)
    assert g.last_report.tieup_prevented
    assert o.clutch1_target_mm == 9.0  # the main torque path is kept
    assert KISS < o.clutch2_target_mm < 8.0  # the other one reduced, not necessarily opened
    cap = CMAP.torque_nm(o.clutch1_target_mm) + CMAP.torque_nm(o.clutch2_target_mm)
    assert cap == pytest.approx(1.6 * 100.0 + 60.0, abs=0.5)
    # fully closing both is reduced to one clutch
    o = g.apply(_out(shaft2_gear_target=2, clutch1_target_mm=12.0, clutch2_target_mm=12.0,
                     input_torque_request_nm=20.0), _both_engaged(driver_torque_nm=20.0, engine_torque_nm=10.0,
                                                                 motor_torque_nm=10.0), TS)
    assert min(o.clutch1_target_mm, o.clutch2_target_mm) <= KISS


def test_no_tie_up_check_when_one_shaft_is_in_neutral():
    g = OutputGuard()
    inp = valid_inputs()  # shaft 2 in neutral
    o = g.apply(_out(shaft2_gear_target=0, clutch1_target_mm=12.0, clutch2_target_mm=12.0), inp, 0.0)
    assert (o.clutch1_target_mm, o.clutch2_target_mm) == (12.0, 12.0)


def test_safe_state_outputs():
    g = OutputGuard()
    inp = _both_engaged()
    o = g.apply(_out(phase=ShiftPhase.SAFE_STATE, clutch1_target_mm=9.0, clutch2_target_mm=4.0,
                     torque_intervention=True, motor_torque_request_nm=50.0, shaft1_gear_target=3), inp, 0.0)
    assert (o.clutch1_target_mm, o.clutch2_target_mm) == (0.0, 0.0)
    assert not o.torque_intervention and o.motor_torque_request_nm == 0.0
    assert (o.shaft1_gear_target, o.shaft2_gear_target) == (1, 2)  # synchronizers not moved


# ---------------------------------------------------------------------------- TX side
def test_commands_are_never_silently_clamped(codec):
    tx = E2ETransmitter(codec)
    with pytest.raises(EncodeRangeError):
        tcucan.create_clutch_cmd(tx, 16.0, 0.0)
    with pytest.raises(EncodeRangeError):
        tcucan.create_motor_torque_req(tx, 300.0, True)
    with pytest.raises(EncodeRangeError):
        tcucan.create_gear_cmd(tx, 8, 0)  # 7 is HOLD, 8 is outside the DBC range


def test_debug_values_are_clamped_to_dbc_range(codec):
    tx = E2ETransmitter(codec)
    f = tcucan.create_control_debug(tx, 1e6, math.nan, -1e9, 123.0)
    d = codec.decode(f.arbitration_id, f.data)
    assert d["SlipSpeedEstimate"] == pytest.approx(400.0, abs=0.2)
    assert d["SlipSpeedReference"] == 0.0
    assert d["OutputTorqueEstimate"] == -8000.0
    assert d["OutputTorqueReference"] == 123.0


def test_status_frame_carries_phase_faults_and_saturated_counters(codec):
    from tcu_service.types import FaultFlags

    tx = E2ETransmitter(codec)
    out = TcuOutputs(phase=ShiftPhase.SAFE_STATE, current_gear=2, target_gear=2,
                     faults=FaultFlags(bus=True, rx_timeout=True), cycle_overruns=70000, e2e_error_count=3,
                     dtc_event_count=300)
    frames = tcucan.create_frames(tx, out)
    assert [codec.spec_by_id(f.arbitration_id).name for f in frames] == list(tcucan.TX_MESSAGES)
    st = decode_frames(codec, frames)["TCU_Status"]
    assert st["ShiftPhase"] == ShiftPhase.SAFE_STATE and st["FaultBus"] == 1 and st["FaultRxTimeout"] == 1
    status = codec.spec("TCU_Status")
    top = {s.name: s.maximum for s in status.signals}
    assert st["CycleOverruns"] == top["CycleOverruns"] and st["E2EErrorCount"] == 3  # saturating
    assert st["DtcEventCount"] == top["DtcEventCount"]
    assert all(codec.check_crc(codec.spec_by_id(f.arbitration_id), f.data) for f in frames)


# --- kiss-point boundaries (docs/SAFETY.md §6: guard.py synchronizer rule and tie-up check)
STEP = 0.005  # one LSB of the clutch position signals (mm)


@pytest.mark.parametrize(("target_mm", "measured_mm", "held"), [
    (KISS, KISS, False),  # exactly at the kiss point: no torque, the synchronizer may move
    (KISS + STEP, KISS, True),  # target one LSB beyond it
    (KISS, KISS + STEP, True),  # measured one LSB beyond it
    (0.0, 0.0, False),
])
def test_synchronizer_move_at_exactly_the_kiss_point(target_mm, measured_mm, held):
    g = OutputGuard()
    inp = valid_inputs(clutch2_position_mm=measured_mm)  # shaft 2 in neutral
    o = g.apply(_out(shaft2_gear_target=2, clutch2_target_mm=target_mm), inp, 0.0)
    assert o.shaft2_gear_target == (0 if held else 2)
    assert g.last_report.gear_held is held


@pytest.mark.parametrize("low", [1, 2])
@pytest.mark.parametrize(("pos_low", "reduced"), [(KISS, False), (KISS + STEP, True)])
def test_tie_up_check_starts_just_beyond_the_kiss_point(low, pos_low, reduced):
    """Both shafts engaged, one clutch fully clamped: the other exactly at the kiss point transmits
    no torque (no tie-up); one LSB beyond it, the pair exceeds the allowed capacity."""
    g = OutputGuard()
    pos = {low: pos_low, 3 - low: 12.0}
    out = _out(shaft2_gear_target=2, clutch1_target_mm=pos[1], clutch2_target_mm=pos[2], input_torque_request_nm=20.0)
    inp = _both_engaged(driver_torque_nm=20.0, engine_torque_nm=10.0, motor_torque_nm=10.0,
                        clutch1_position_mm=pos[1], clutch2_position_mm=pos[2])
    g.apply(out, inp, 0.0)
    assert g.last_report.tieup_prevented is reduced


def test_neutral_target_with_the_clutch_open_stays_neutral():
    """A shaft commanded to neutral (0) with its clutch open is sent as neutral, not clipped up."""
    g = OutputGuard()
    inp = valid_inputs(shaft2_gear=2, clutch2_position_mm=0.0)  # 2nd preselected, clutch 2 open
    o = g.apply(_out(shaft2_gear_target=0, clutch2_target_mm=0.0), inp, 0.0)
    assert o.shaft2_gear_target == 0 and not g.last_report.gear_held


def test_no_tie_up_check_when_shaft_1_is_in_neutral():
    """Mirror of the shaft-2 case: shaft 1 neutral (measured and commanded), both clutches closed."""
    g = OutputGuard()
    inp = valid_inputs(gear=2)  # 2nd on shaft 2, shaft 1 in neutral
    o = g.apply(_out(current_gear=2, target_gear=2, shaft1_gear_target=0, shaft2_gear_target=2,
                     clutch1_target_mm=12.0, clutch2_target_mm=12.0), inp, 0.0)
    assert (o.clutch1_target_mm, o.clutch2_target_mm) == (12.0, 12.0) and not g.last_report.tieup_prevented
