"""Monitors beyond E2E (tcu_service.monitors): each detector, its debounce and its thresholds.

Pure unit tests (no bus, no clock) plus one closed-loop check that the monitors raise nothing on
the nominal scenarios (no false positives), with the monitors in the TCU or in shadow mode.
"""

from __future__ import annotations

import math

import pytest
from tcu_helpers import valid_inputs

from plant_emulator.actuators import ClutchActuator
from plant_emulator.params import PlantParams
from tcu_service import monitors as M
from tcu_service.calibration import NOMINAL
from tcu_service.types import TcuOutputs

CYCLE = 0.010
RATIOS = [NOMINAL.overall_ratio(g) for g in range(1, 7)]
R_W = NOMINAL.wheel_radius_m


# ----------------------------------------------------------------------------------- debounce
def test_debounce_sets_after_n_and_clears_after_m() -> None:
    d = M.Debounce(3, 2)
    assert [d.update(b) for b in (True, True, False, True, True, True)] == [False, False, False, False, False, True]
    assert d.update(False) is True and d.update(False) is False
    latched = M.Debounce(1)
    assert latched.update(True) and all(latched.update(False) for _ in range(10))
    latched.reset()
    assert not latched.fault and latched.bad == 0
    with pytest.raises(ValueError):
        M.Debounce(0)


# ----------------------------------------------------------------------------------- inter-arrival
def _stream(mon, fid, times):
    out = []
    cycle_end = None
    for t in times:
        k = math.floor(t / CYCLE + 1e-9)
        if cycle_end is None or k != cycle_end:
            mon.tick(t)
            cycle_end = k
        out.append(mon.on_frame(fid, t))
    return out


def test_interarrival_genuine_jittered_stream_never_flags() -> None:
    import random

    rng = random.Random(5)
    mon = M.InterArrivalMonitor([0xD0])
    # 10 ms ± 2.5 ms uniform jitter (beyond the measured p99 of 2.2 ms), 10 s
    times = [k * CYCLE + rng.uniform(-0.0025, 0.0025) for k in range(1000)]
    res = _stream(mon, 0xD0, sorted(times))
    assert not any(r.fault for r in res)
    assert mon.counts(0xD0) == (0, 0)


def test_interarrival_halved_interval_flags_within_three_injected_frames() -> None:
    mon = M.InterArrivalMonitor([0xD0])
    genuine = [k * CYCLE for k in range(20)]
    injected = [k * CYCLE + 0.005 for k in range(10, 20)]  # a copy half-way between two genuine frames
    times = sorted(genuine + injected)
    res = _stream(mon, 0xD0, times)
    first = next(t for t, r in zip(times, res) if r.fault)
    assert 0.1 <= first <= 0.1 + 3 * CYCLE
    assert mon.last_detection[1] == "injection"
    assert mon.fault(first + M.TIMING_HOLD_S - 0.001)
    assert not mon.fault(first + M.TIMING_HOLD_S + 0.001 + 0.2)


def test_interarrival_flood_flags_on_the_third_frame_of_a_cycle() -> None:
    mon = M.InterArrivalMonitor([0xD0, 0xB0])
    mon.tick(0.0)
    assert not mon.on_frame(0xD0, 0.001).fault
    assert not mon.on_frame(0xD0, 0.009).fault  # two in one cycle: a late tick can do that
    r = mon.on_frame(0xD0, 0.0091)
    assert r.fault and "flood on 0x0D0" in r.detail
    assert mon.counts(0xD0)[0] == 1
    assert not mon.on_frame(0x123, 0.0092).fault  # unmonitored IDs are ignored
    assert mon.tick(0.01).fault  # held


def test_interarrival_rejects_bad_configuration() -> None:
    with pytest.raises(ValueError):
        M.InterArrivalMonitor([1], short_fraction=1.5)
    with pytest.raises(ValueError):
        M.InterArrivalMonitor([1], short_to_flag=5, window=3)
    with pytest.raises(ValueError, match="0x002"):
        M.InterArrivalMonitor([1, 2], {1: 0.01})  # no cycle for ID 2
    with pytest.raises(ValueError):
        M.InterArrivalMonitor([1], {1: 0.0})


def test_interarrival_judges_each_id_against_its_own_cycle() -> None:
    """With per-ID cycles, a 10 ms stream is genuine for a 10 ms message and a 2x-rate injection
    for a 20 ms one (0.6 x 20 ms = 12 ms > 10 ms)."""
    mon = M.InterArrivalMonitor([0xD0, 0xB0], {0xD0: 0.010, 0xB0: 0.020})
    times = [k * CYCLE for k in range(12)]
    assert not any(r.fault for r in _stream(mon, 0xD0, times))
    assert any(r.fault for r in _stream(mon, 0xB0, times))
    assert mon.counts(0xD0) == (0, 0) and mon.counts(0xB0)[1] >= 1


def test_tcu_node_monitors_rx_intervals_against_the_dbc_cycle_times() -> None:
    from tcu_service.node import TcuNode

    node = TcuNode()
    arrivals = node.monitors.interarrival._ids
    assert set(arrivals) == set(node._rx_names)
    for frame_id, name in node._rx_names.items():
        expected = M.SHORT_INTERVAL_FRACTION * node.codec.spec(name).cycle_time_s
        assert arrivals[frame_id].min_interval_s == pytest.approx(expected)


# ----------------------------------------------------------------------------------- wheel / shaft
def _v_o(speed, gear):
    return R_W * speed / RATIOS[gear - 1]


def test_wheel_shaft_consistent_speeds_pass_and_three_cycles_beyond_2_m_s_fault() -> None:
    mon = M.WheelShaftPlausibility(R_W, RATIOS)
    w1 = 5.8 / R_W * RATIOS[0]  # shaft speed for 5.8 m/s in 1st
    shafts = ((w1, 1), (w1 * 0.6, 0))  # shaft 2 in neutral: not checked
    assert not mon.check([5.8, 5.9, 5.7, 5.8], shafts).raw
    # 2.0 m/s is within tolerance, 2.1 is not
    assert not mon.check([5.8 + 2.0] * 4, shafts).raw
    res = [mon.check([5.8, 5.8, 5.8, 5.8 + 2.1], shafts) for _ in range(3)]
    assert [r.raw for r in res] == [True] * 3 and [r.fault for r in res] == [False, False, True]
    assert "wheel vs shaft" in res[-1].detail
    assert mon.check([5.8] * 4, shafts).fault  # latched


def test_wheel_shaft_two_bad_cycles_do_not_fault_and_invalid_inputs_are_skipped() -> None:
    mon = M.WheelShaftPlausibility(R_W, RATIOS, latched=False)
    w1 = 5.8 / R_W * RATIOS[0]
    shafts = ((w1, 1),)
    for _ in range(5):
        mon.check([9.0] * 4, shafts)
        mon.check([9.0] * 4, shafts)
        assert not mon.check([5.8] * 4, shafts).fault
    assert not mon.check([20.0] * 4, shafts, valid=False).raw
    assert not mon.check([20.0] * 4, ((0.1, 1),)).raw  # shaft below the trusted speed
    assert mon.check([math.nan] * 4, shafts).raw  # NaN is implausible


def test_wheel_shaft_checks_every_engaged_shaft() -> None:
    mon = M.WheelShaftPlausibility(R_W, RATIOS, cycles=1)
    v = 6.0
    shafts_ok = ((v / R_W * RATIOS[0], 1), (v / R_W * RATIOS[1], 2))
    assert not mon.check([v] * 4, shafts_ok).raw
    shafts_bad = ((v / R_W * RATIOS[0], 1), (v / R_W * RATIOS[1] * 1.6, 2))
    assert mon.check([v] * 4, shafts_bad).fault


# ----------------------------------------------------------------------------------- motor / engine
def test_motor_engine_parallel_mode_tolerance_and_debounce() -> None:
    mon = M.MotorEnginePlausibility()
    assert not mon.check(300.0, 300.0 + M.MOTOR_ENGINE_TOL_RAD_S).raw
    assert not mon.check(300.0, 300.0 + 25.0, parallel=False).raw
    assert not mon.check(300.0, 330.0, valid=False).raw
    res = [mon.check(300.0, 330.0).fault for _ in range(3)]
    assert res == [False, False, True]
    assert M.MotorEnginePlausibility(cycles=1).check(math.nan, 300.0).fault


# ----------------------------------------------------------------------------------- actuators
def _plant_actuator_trace(commands_10ms, x0=0.0):
    act = ClutchActuator(PlantParams(), x0)
    out = []
    for cmd in commands_10ms:
        for _ in range(10):
            act.step(cmd, 0.001)
        out.append(act.position_mm)
    return out


def test_actuator_model_matches_the_plant_actuator_within_tolerance() -> None:
    cmds = [0.0] * 5 + [8.0] * 15 + [3.0] * 10 + [12.0] * 20 + [0.0] * 20
    plant = _plant_actuator_trace(cmds)
    mon = M.ClutchTrackingMonitor()
    prev_cmd = 0.0
    for k, (cmd, meas) in enumerate(zip(cmds, plant)):
        r = mon.check(k * CYCLE, prev_cmd, meas)  # command of the previous cycle (one CAN delay)
        prev_cmd = cmd
        assert not r.raw, (k, r.detail)


def test_tracking_monitor_detects_a_jammed_actuator_within_five_cycles_of_the_open_command() -> None:
    mon = M.ClutchTrackingMonitor()
    t = 0.0
    for _ in range(10):
        assert not mon.check(t, 8.0, 8.0).fault
        t += CYCLE
    cycles = 0
    while not mon.check(t, 0.0, 8.0).fault:
        t += CYCLE
        cycles += 1
        assert cycles < 10
    assert cycles <= 5
    assert "tracking error" in mon.check(t, 0.0, 8.0).detail


def test_tracking_monitor_resynchronises_after_invalid_measurements() -> None:
    mon = M.ClutchTrackingMonitor()
    assert not mon.check(0.0, 8.0, 8.0).fault
    for k in range(1, 20):  # CAS invalid while the clutch moves to 0
        mon.check(k * CYCLE, 0.0, 8.0 - 0.4 * k, valid=False)
    for k in range(20, 30):
        assert not mon.check(k * CYCLE, 0.0, 0.0).raw
    assert not mon.check(0.3, math.nan, 0.0).raw


def test_stuck_closed_and_stuck_open() -> None:
    mon = M.ClutchStuckMonitor()
    t = 0.0
    for _ in range(5):
        assert not mon.check(t, 8.0, 8.0).fault
        t += CYCLE
    opened = t
    while not mon.check(t, 0.0, 7.9).fault:
        t += CYCLE
    assert t - opened == pytest.approx(M.STUCK_CLOSED_SETTLE_S, abs=1e-9)
    assert mon.kind == "stuck closed"
    # a normal opening is never flagged
    ok = M.ClutchStuckMonitor()
    pos = 8.0
    for k in range(40):
        pos = max(0.0, pos - 1.0)
        assert not ok.check(k * CYCLE, 0.0, pos).raw
    # stuck open: commanded closed, slip stays high
    so = M.ClutchStuckMonitor()
    t = 0.0
    while not so.check(t, 8.0, 8.0, slip_rad_s=50.0).fault:
        t += CYCLE
    assert t == pytest.approx(M.STUCK_OPEN_ENGAGE_S, abs=1e-9) and so.kind == "stuck open"
    skip = M.ClutchStuckMonitor()
    assert not skip.check(1.0, 0.0, 8.0, valid=False).raw
    half = M.ClutchStuckMonitor()
    for k in range(200):  # commanded just above the kiss point (not a clamp): no stuck-open check
        assert not half.check(k * CYCLE, 3.0, 3.0, slip_rad_s=100.0).raw


# ----------------------------------------------------------------------------------- the bundle
def _bundle():
    return M.TcuMonitors([0xA0, 0xB0, 0xC0, 0xD0, 0xE0, 0xF0], R_W, RATIOS, kiss_mm=NOMINAL.clutch.kiss_point_mm)


def test_bundle_quiet_on_valid_inputs_then_flags_each_kind() -> None:
    mon = _bundle()
    inputs = valid_inputs()
    out = TcuOutputs(clutch1_target_mm=8.0, clutch2_target_mm=0.0)
    for k in range(10):
        assert not mon.cycle(inputs, k * CYCLE, out).any
    bad = valid_inputs(motor_speed_rad_s=inputs.motor_speed_rad_s + 100.0)
    flags = [mon.cycle(bad, (10 + k) * CYCLE, out) for k in range(3)]
    assert not flags[1].plausibility and flags[2].plausibility and "motor vs engine" in flags[2].reason
    mon2 = _bundle()
    n0 = M.ACTUATOR_GRACE_CYCLES + 2
    for k in range(n0):
        mon2.cycle(inputs, k * CYCLE, out)
    opened = TcuOutputs(clutch1_target_mm=0.0, clutch2_target_mm=0.0)
    flags = [mon2.cycle(inputs, (n0 + k) * CYCLE, opened) for k in range(15)]  # clutch 1 stays at 8 mm
    first = next(i for i, f in enumerate(flags) if f.actuator)
    assert first <= 5 and "clutch" in flags[first].reason
    # during the grace period after (re)start a mismatch is not judged
    mon4 = _bundle()
    assert not any(mon4.cycle(inputs, k * CYCLE, opened).actuator for k in range(M.ACTUATOR_GRACE_CYCLES))
    mon3 = _bundle()
    mon3.cycle(inputs, 0.0)
    for k in range(3):
        mon3.on_frame(0xD0, 0.001 + k * 0.001)
    f = mon3.cycle(inputs, 0.01)
    assert f.timing and f.reason == "flood on 0x0D0"


@pytest.mark.parametrize("scenario", ["upshift_1_2", "upshift_2_3", "coastdown"])
def test_no_false_positive_on_nominal_closed_loop_runs(scenario) -> None:
    from tcu_bench.attack import AttackCase, run_case

    case = AttackCase(f"nominal_{scenario}", "no fault", (), "nothing", lambda v: False, 0.0, None,
                      duration_s=3.0, scenario=scenario)
    res = run_case(case)
    assert not res.safe_state, res.safe_reason
    assert res.extra.get("shadow_monitor_s") is None, res.extra.get("shadow_reason")
    assert res.unsafe_actuations == 0
    assert res.extra["monitor_flags"] == {"timing": 0, "plausibility": 0, "actuator": 0}


def test_bundle_stuck_open_check_is_opt_in() -> None:
    inputs = valid_inputs(engine_speed_rad_s=valid_inputs().engine_speed_rad_s + 100.0,
                          motor_speed_rad_s=valid_inputs().engine_speed_rad_s + 100.0)  # clutch 1 slips
    out = TcuOutputs(clutch1_target_mm=8.0, clutch2_target_mm=0.0)
    for opt, expect in ((False, False), (True, True)):
        mon = M.TcuMonitors([0xD0], R_W, RATIOS, stuck_open_check=opt)
        flags = [mon.cycle(inputs, k * CYCLE, out) for k in range(150)]
        assert any(f.actuator for f in flags) is expect
        if expect:
            assert "stuck open" in next(f.reason for f in flags if f.actuator)


# ----------------------------------------------------------------------------------- per wheel
def test_carstate_delivers_all_four_wheels(codec, transmitter) -> None:
    """``TcuInputs.wheel_speeds_m_s`` carries FL, FR, RL, RR individually; the mean is unchanged."""
    from hevcan.supervision import RxSupervisor
    from tcu_service import carstate

    sup = RxSupervisor(codec, carstate.RX_MESSAGES)
    speeds = {"WheelSpeedFL": 36.0, "WheelSpeedFR": 18.0, "WheelSpeedRL": 9.0, "WheelSpeedRR": 0.0}
    for k in range(3):
        sup.on_message(transmitter.frame("ESC_WheelSpeeds", speeds), k * CYCLE)
        sup.tick(k * CYCLE + 0.005)
    inp = carstate.read_inputs(sup, 0.025)
    assert inp.wheels_validity.valid
    assert inp.wheel_speeds_m_s == pytest.approx((10.0, 5.0, 2.5, 0.0))
    assert inp.vehicle_speed_m_s == pytest.approx(17.5 / 4)


def test_bundle_catches_one_spoofed_wheel_the_mean_would_miss() -> None:
    """One wheel 3.3 m/s off (valid E2E): the mean moves by 0.8 m/s (< 2 m/s), the per-wheel check
    faults on the 3rd cycle (30 ms ≤ 50 ms); without per-wheel speeds the bundle falls back to the mean."""
    base = valid_inputs()
    v = base.vehicle_speed_m_s
    spoofed = (v + 3.3, v, v, v)
    import dataclasses

    one = dataclasses.replace(base, wheel_speeds_m_s=spoofed, vehicle_speed_m_s=sum(spoofed) / 4)
    mon = _bundle()
    assert not mon.cycle(dataclasses.replace(base, wheel_speeds_m_s=(v,) * 4), 0.0).any
    flags = [mon.cycle(one, (1 + k) * CYCLE) for k in range(3)]
    assert [f.plausibility for f in flags] == [False, False, True]
    assert "wheel vs shaft 3.30 m/s" in flags[2].reason
    mean_only = _bundle()  # no per-wheel speeds supplied: the mean alone does not fault
    mean = dataclasses.replace(one, wheel_speeds_m_s=None)
    assert not any(mean_only.cycle(mean, k * CYCLE).plausibility for k in range(5))
