"""Pure TCU core: enums vs DBC, carstate units, sequencer phases, reactions, bumpless entry."""

from __future__ import annotations

import dataclasses
import math

import pytest
from tcu_helpers import KinematicCar, corrupt_crc, valid_inputs

from hevcan.codec import CanCodec
from hevcan.supervision import RxSupervisor
from tcu_service import carstate
from tcu_service.calibration import NOMINAL
from tcu_service.control.clutchmap import ClutchMap
from tcu_service.core import TcuController
from tcu_service.reactions import ReactionLadder
from tcu_service.sequencer import refusal_reason
from tcu_service.types import INVALID, ControllerMode, InputValidity, ShiftPhase, TcuInputs

TS = 0.01


@pytest.fixture(scope="module")
def controller_factory():
    """Controllers are cheap after the first (design cache); build them per test."""
    return lambda kind="hinf", **kw: TcuController(NOMINAL, kind, **kw)


def _value_table(codec: CanCodec, message: str, signal: str) -> dict[int, str]:
    sig = codec.db.get_message_by_name(message).get_signal_by_name(signal)
    return {int(k): str(v) for k, v in sig.choices.items()}


def test_enums_match_dbc_value_tables(codec):
    assert {p.value: p.name for p in ShiftPhase} == _value_table(codec, "TCU_Status", "ShiftPhase")
    assert {m.value: m.name for m in ControllerMode} == _value_table(codec, "TCU_Status", "ControllerMode")


def test_carstate_converts_to_si(codec):
    sup = RxSupervisor(codec, carstate.RX_MESSAGES)
    car = KinematicCar(codec, speed_kmh=36.0)
    for k in range(3):
        for f in car.frames():
            sup.on_message(f, k * TS)
        sup.tick(k * TS)
    inp = carstate.read_inputs(sup, 2 * TS)
    assert inp.all_valid
    assert inp.vehicle_speed_m_s == pytest.approx(10.0, abs=0.01)
    assert inp.wheel_speed_rad_s == pytest.approx(10.0 / NOMINAL.wheel_radius_m, rel=1e-3)
    w_in = 10.0 / NOMINAL.wheel_radius_m * NOMINAL.overall_ratio(1)
    assert inp.engine_speed_rad_s == pytest.approx(w_in, rel=1e-3)
    assert inp.shaft1_speed_rad_s == pytest.approx(w_in, rel=1e-3)
    assert inp.driver_torque_nm == 100.0 and inp.target_gear == 1
    assert inp.inertia_time_target_s == pytest.approx(0.4)
    assert inp.motor_torque_limit_nm == 170.0
    assert inp.clutch1_position_mm == pytest.approx(8.0)


def test_carstate_before_any_frame_is_invalid(codec):
    sup = RxSupervisor(codec, carstate.RX_MESSAGES)
    inp = carstate.read_inputs(sup, 0.0)
    assert not inp.all_valid and inp.hcu_validity == INVALID
    assert math.isinf(inp.max_stale_s)


def test_only_carstate_and_tcucan_name_dbc_signals(codec):
    """docs/DESIGN.md §1.2: one module per side names RX signals, one names TX signals."""
    import pathlib

    import tcu_service

    root = pathlib.Path(tcu_service.__file__).parent
    names = {s.name for m in codec.db.messages for s in m.signals if s.name not in ("CHECKSUM", "COUNTER")}
    others = ("types.py", "sequencer.py", "core.py", "guard.py", "reactions.py", "node.py", "ticker.py",
              "service.py", "cli.py")
    offenders = []
    for name in others:
        text = (root / name).read_text()
        path = root / name
        offenders += [(path.name, n) for n in names if f'"{n}"' in text]
    assert not offenders


# ---------------------------------------------------------------------------- start-up
def test_startup_waits_with_clutches_open(controller_factory):
    c = controller_factory()
    inp = valid_inputs(engine_validity=INVALID)
    for k in range(20):
        out = c.step(inp, k * TS)
    assert out.phase is ShiftPhase.FIXED_GEAR
    assert out.faults.rx_timeout
    assert out.clutch1_target_mm == 0.0 and out.clutch2_target_mm == 0.0
    assert not out.torque_intervention
    # gears are held where TSS reports them, never moved at start-up
    assert (out.shaft1_gear_target, out.shaft2_gear_target) == (1, 0)
    # never SAFE_STATE before all inputs have been valid once (the 100 ms rule is off)
    assert not out.safe_state


def test_fixed_gear_clamps_engaged_clutch_with_margin(controller_factory):
    c = controller_factory()
    inp = valid_inputs()
    out = c.step(inp, 0.0)
    cmap = ClutchMap(NOMINAL.clutch)
    assert out.current_gear == 1 and not out.faults.rx_timeout
    assert cmap.torque_nm(out.clutch1_target_mm) >= 1.3 * inp.driver_torque_nm
    assert out.clutch2_target_mm <= NOMINAL.clutch.kiss_point_mm
    assert (out.shaft1_gear_target, out.shaft2_gear_target) == (1, 0)
    assert not out.torque_intervention


# ---------------------------------------------------------------------------- shift walk
class _Sim:
    """Closes the loop on the pure controller with kinematic inputs (synchronizer engages after
    50 ms, engine speed tracks the slip reference perfectly in the inertia phase)."""

    def __init__(self, controller, gear=1):
        self.c = controller
        self.inp = valid_inputs(gear=gear)
        self.t = 0.0
        self.sync_at = None
        self.log = []

    def step(self, **changes):
        if changes:
            self.inp = dataclasses.replace(self.inp, **changes)
        out = self.c.step(self.inp, self.t)
        self.log.append(out)
        self.t += TS
        self._react(out)
        return out

    def _react(self, out):
        cal = NOMINAL
        w_w = self.inp.wheel_speed_rad_s
        ch = {}
        for s in (1, 2):
            tgt = out.shaft_gear_target(s)
            if tgt != self.inp.shaft_gear(s):
                if self.sync_at is None:
                    self.sync_at = self.t + 0.05
                elif self.t >= self.sync_at:
                    ch[f"shaft{s}_gear"] = tgt
                    ch[f"shaft{s}_speed_rad_s"] = w_w * cal.overall_ratio(tgt) if tgt else 0.0
                    self.sync_at = None
        ch["clutch1_position_mm"] = out.clutch1_target_mm
        ch["clutch2_position_mm"] = out.clutch2_target_mm
        if out.phase is ShiftPhase.INERTIA_PHASE:
            ch["engine_speed_rad_s"] = w_w * cal.overall_ratio(out.target_gear) + out.slip_reference_rad_s
        elif out.current_gear:
            ch["engine_speed_rad_s"] = w_w * cal.overall_ratio(out.current_gear)
        if out.torque_intervention:
            ch["motor_torque_nm"] = out.motor_torque_request_nm
        self.inp = dataclasses.replace(self.inp, **ch)

    def run_until(self, phase, limit_s=3.0):
        while self.t < limit_s:
            out = self.step()
            if out.phase is phase:
                return out
        raise AssertionError(f"{phase.name} not reached; last {self.log[-1].phase.name}")


@pytest.mark.parametrize("kind", ["hinf", "pd"])
@pytest.mark.parametrize("gear", [1, 2, 5])
def test_upshift_walks_all_phases_in_order(controller_factory, kind, gear):
    sim = _Sim(controller_factory(kind), gear=gear)
    for _ in range(5):
        sim.step()
    sim.step(target_gear=gear + 1)
    for _ in range(300):
        out = sim.step()
        if out.phase is ShiftPhase.FIXED_GEAR and out.current_gear == gear + 1:
            break
    phases = [o.phase for o in sim.log]
    order = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert order == [ShiftPhase.FIXED_GEAR, ShiftPhase.PRESELECT, ShiftPhase.TORQUE_PHASE,
                     ShiftPhase.INERTIA_PHASE, ShiftPhase.LOCKUP, ShiftPhase.FIXED_GEAR]
    final = sim.log[-1]
    assert final.current_gear == gear + 1 and final.target_gear == gear + 1
    assert not final.torque_intervention
    on = NOMINAL.shaft_of_gear(gear + 1)
    off = 3 - on
    assert final.clutch_target_mm(off) == 0.0
    assert ClutchMap(NOMINAL.clutch).torque_nm(final.clutch_target_mm(on)) >= 1.3 * 100.0
    assert final.shaft_gear_target(on) == gear + 1 and final.shaft_gear_target(off) == 0
    # torque phase lasted 100–150 ms
    tp = sum(1 for p in phases if p is ShiftPhase.TORQUE_PHASE) * TS
    assert 0.09 <= tp <= 0.16
    # during the shift the intervention was active, and status gears stayed consistent
    assert all(o.torque_intervention for o in sim.log if o.phase in (ShiftPhase.TORQUE_PHASE, ShiftPhase.INERTIA_PHASE))
    assert all(o.target_gear == gear + 1 for o in sim.log if o.phase is ShiftPhase.INERTIA_PHASE)


def test_torque_phase_hands_over_with_motor_assist(controller_factory):
    sim = _Sim(controller_factory())
    sim.step()
    sim.step(target_gear=2)
    sim.run_until(ShiftPhase.TORQUE_PHASE)
    tp = [sim.step() for _ in range(20)]
    tp = [o for o in tp if o.phase is ShiftPhase.TORQUE_PHASE]
    on = [o.clutch2_torque_cmd_nm for o in tp]
    off = [o.clutch1_torque_cmd_nm for o in tp]
    assert on == sorted(on) and off == sorted(off, reverse=True)  # ramps
    t_in = [o.input_torque_request_nm for o in tp]
    assert max(t_in) > 100.0 * 1.1  # the motor lifts the input torque to limit the hole
    # the off-going clutch keeps capacity for what it still carries over the first half of the
    # ramp; towards r = 1 its real load is relieved by the accelerating engine's inertia torque
    # (see CoreConfig.handover_hold_margin), so only the ramp is checked there
    for o in tp[: len(tp) // 2]:
        assert o.clutch1_torque_cmd_nm + 1e-9 >= o.input_torque_request_nm - o.clutch2_torque_cmd_nm
    assert off[-1] < off[0]


def test_bumpless_entry_into_inertia_phase(controller_factory):
    sim = _Sim(controller_factory())
    sim.step()
    sim.step(target_gear=2)
    sim.run_until(ShiftPhase.TORQUE_PHASE)
    first = sim.run_until(ShiftPhase.INERTIA_PHASE)
    last_tp = sim.log[-2]
    assert last_tp.phase is ShiftPhase.TORQUE_PHASE
    tp = [o for o in sim.log if o.phase is ShiftPhase.TORQUE_PHASE]
    ramp_step = max(b.clutch2_torque_cmd_nm - a.clutch2_torque_cmd_nm for a, b in zip(tp, tp[1:]))
    # the first inertia command is exactly where the torque-phase ramps end: the on-coming clutch
    # carries the pre-shift output torque / i_2, the motor-assisted input torque a little more
    # (the engine keeps accelerating with the car until the speed change starts)
    assert first.input_torque_request_nm == pytest.approx(last_tp.input_torque_request_nm, abs=0.5)
    assert first.clutch2_torque_cmd_nm == pytest.approx(last_tp.clutch2_torque_cmd_nm, abs=0.5)
    i2 = NOMINAL.overall_ratio(2)
    assert first.clutch2_torque_cmd_nm * i2 == pytest.approx(tp[0].output_torque_estimate_nm, rel=0.05)
    assert first.input_torque_request_nm >= first.clutch2_torque_cmd_nm
    # so the transition is no bigger than one ramp increment (no bump)
    assert abs(first.clutch2_torque_cmd_nm - last_tp.clutch2_torque_cmd_nm) <= 1.05 * ramp_step
    assert abs(first.input_torque_request_nm - last_tp.input_torque_request_nm) <= 1.05 * ramp_step
    nxt = sim.step()
    assert abs(nxt.clutch2_torque_cmd_nm - first.clutch2_torque_cmd_nm) < 20.0
    # and starts the references at the measured slip
    assert first.slip_reference_rad_s == pytest.approx(first.slip_estimate_rad_s, rel=0.02)
    assert first.clutch1_target_mm == 0.0  # off-going released


def test_lockup_returns_motor_torque_to_driver_demand(controller_factory):
    sim = _Sim(controller_factory())
    sim.step()
    sim.step(target_gear=2)
    sim.run_until(ShiftPhase.LOCKUP)
    lock = [sim.step() for _ in range(40)]
    lu = [o for o in lock if o.phase is ShiftPhase.LOCKUP]
    after = [o for o in lock if o.phase is ShiftPhase.FIXED_GEAR]
    assert lu and after
    assert lu[-1].input_torque_request_nm == pytest.approx(100.0, abs=2.0)
    steps = [abs(b.input_torque_request_nm - a.input_torque_request_nm) for a, b in zip(lu, lu[1:])]
    assert max(steps) < 15.0  # smooth
    assert lu[0].shaft1_gear_target == 0  # off-going gear released
    assert not after[0].torque_intervention


@pytest.mark.parametrize("current,target", [(2, 1), (1, 3), (1, 0), (6, 7), (0, 1)])
def test_unsupported_gear_changes_are_refused(controller_factory, current, target):
    assert refusal_reason(current, target) is not None
    if current in (0, 6, 7) or target > 6:
        return
    sim = _Sim(controller_factory(), gear=current)
    sim.step()
    for _ in range(10):
        out = sim.step(target_gear=target)
    assert out.phase is ShiftPhase.FIXED_GEAR and out.current_gear == current
    assert out.faults.shift_refused
    out = sim.step(target_gear=current)
    assert not out.faults.shift_refused


def test_no_new_shift_while_an_input_is_invalid(controller_factory):
    sim = _Sim(controller_factory())
    sim.step()
    bad = InputValidity(valid=False, ever_valid=True, stale_s=0.03)
    for _ in range(5):
        out = sim.step(target_gear=2, wheels_validity=bad)
    assert out.phase is ShiftPhase.FIXED_GEAR and out.faults.rx_timeout and out.faults.shift_refused
    assert not out.safe_state
    sim.step(wheels_validity=InputValidity(True, True, 0.0))
    assert sim.log[-1].phase is ShiftPhase.PRESELECT


def test_shift_holds_on_invalid_inputs_then_safe_state_after_100ms(controller_factory):
    sim = _Sim(controller_factory())
    sim.step()
    sim.step(target_gear=2)
    sim.run_until(ShiftPhase.INERTIA_PHASE)
    sim.step()
    held = sim.log[-1]
    outs = []
    for k in range(1, 12):
        outs.append(sim.step(clutch_validity=InputValidity(False, True, stale_s=0.01 * k)))
    holding = [o for o in outs if not o.safe_state]
    assert holding and all(o.phase is ShiftPhase.INERTIA_PHASE for o in holding)
    assert all(o.clutch2_target_mm == held.clutch2_target_mm for o in holding)
    assert outs[-1].safe_state
    assert outs[-1].clutch1_target_mm == 0.0 and outs[-1].clutch2_target_mm == 0.0
    assert not outs[-1].torque_intervention
    # latched: valid inputs again do not leave SAFE_STATE
    for _ in range(10):
        out = sim.step(clutch_validity=InputValidity(True, True, 0.0))
    assert out.safe_state and "CAS" in out.safe_reason


def test_persistently_not_valid_input_with_fresh_frames_reaches_safe_state_after_1s(controller_factory):
    """Intact frames keep ``stale_s`` below one cycle (replay / interleaved sender): the E2E_SM
    stays INVALID, no shift starts, and after 1 s not VALID the backstop trips SAFE_STATE."""
    sim = _Sim(controller_factory())
    sim.step()
    outs = [sim.step(wheels_validity=InputValidity(False, True, stale_s=0.005, not_valid_s=0.01 * k))
            for k in range(1, 101)]
    assert not any(o.safe_state for o in outs[:99])
    assert all(o.faults.rx_timeout for o in outs)
    assert outs[-1].safe_state and "ESC" in outs[-1].safe_reason and "not VALID" in outs[-1].safe_reason


def test_plausibility_fault_is_debounced_3_cycles(controller_factory):
    c = controller_factory()
    good = valid_inputs()
    c.step(good, 0.0)
    off = dataclasses.replace(good, vehicle_speed_m_s=good.vehicle_speed_m_s + 2.5)
    out = c.step(off, TS)
    out = c.step(off, 2 * TS)
    assert not out.safe_state and out.faults.plausibility
    out = c.step(good, 3 * TS)
    assert not out.safe_state
    for k in range(3):
        out = c.step(off, (4 + k) * TS)
    assert out.safe_state and out.faults.plausibility


def test_reaction_ladder_send_errors_and_overruns():
    lad = ReactionLadder()
    inp = valid_inputs()
    for k in range(9):
        lad.report_send_error(k * TS)
    r = lad.evaluate(inp, 0.09)
    assert not r.safe_state and r.faults.bus
    lad.report_send_ok()
    for k in range(9):
        lad.report_send_error(0.1 + k * TS)
    assert not lad.evaluate(inp, 0.19).safe_state  # 9 in a row again: the counter was reset
    lad.report_send_error(0.2)
    assert lad.evaluate(inp, 0.2).safe_state
    lad2 = ReactionLadder()
    lad2.report_overrun(1.0, 0.012)
    assert lad2.evaluate(inp, 1.5).faults.overrun and lad2.evaluate(inp, 1.5).cycle_overruns == 1
    assert not lad2.evaluate(inp, 2.01).faults.overrun
    assert lad2.evaluate(inp, 2.01).cycle_overruns == 1


def test_intrusion_trips_safe_state(controller_factory):
    c = controller_factory("pd")
    c.step(valid_inputs(), 0.0)
    c.ladder.report_intrusion(0.005, 0x110)
    out = c.step(valid_inputs(), TS)
    assert out.safe_state and out.faults.bus and "0x110" in out.safe_reason
    assert out.controller_mode is ControllerMode.PD


def test_controller_rejects_bad_arguments():
    with pytest.raises(ValueError):
        TcuController(NOMINAL, "lqr")
    with pytest.raises(ValueError):
        TcuController(NOMINAL, "pd", ff_error=1.5)


def test_inputs_are_frozen():
    inp = TcuInputs()
    with pytest.raises(dataclasses.FrozenInstanceError):
        inp.target_gear = 3  # type: ignore[misc]


def test_e2e_fault_versus_timeout(codec):
    sup = RxSupervisor(codec, carstate.RX_MESSAGES)
    car = KinematicCar(codec)
    t = 0.0
    for k in range(6):
        t = k * TS
        for f in car.frames(t):
            sup.on_message(f, t)
        sup.tick(t)
    # ESC frames with bad CRC keep arriving: E2E fault, not timeout only
    errors = {}
    for k in range(6, 9):
        t = k * TS
        for f in car.frames(t):
            if f.arbitration_id == codec.spec("ESC_WheelSpeeds").frame_id:
                f = corrupt_crc(f)
                errors["ESC_WheelSpeeds"] = t
            sup.on_message(f, t)
        sup.tick(t)
    inp = carstate.read_inputs(sup, t, errors)
    assert not inp.wheels_validity.valid and inp.wheels_validity.e2e_fault
    assert inp.e2e_error_count == 3


def test_preselect_timeout_aborts_and_is_not_retried(controller_factory):
    c = controller_factory("pd")
    inp = valid_inputs(target_gear=2)  # the synchronizer never reports 2nd engaged
    outs = [c.step(inp, k * TS) for k in range(130)]
    pre = [o for o in outs if o.phase is ShiftPhase.PRESELECT]
    assert 0.95 <= len(pre) * TS <= 1.05
    last = outs[-1]
    assert last.phase is ShiftPhase.FIXED_GEAR and last.current_gear == 1
    assert last.faults.actuator and last.faults.shift_refused
    assert last.shaft2_gear_target == 0  # idle shaft back to neutral
    # a new request (target changes and comes back) retries
    c.step(dataclasses.replace(inp, target_gear=1), 1.31)
    assert c.step(inp, 1.32).phase is ShiftPhase.PRESELECT


def test_torque_phase_waits_for_measured_release(controller_factory):
    """The inertia phase starts when CAS measures the off-going clutch open (bounded wait)."""
    sim = _Sim(controller_factory("pd"))
    sim.step()
    sim.step(target_gear=2)
    sim.run_until(ShiftPhase.TORQUE_PHASE)
    n = 1
    while True:
        out = sim.step()
        sim.inp = dataclasses.replace(sim.inp, clutch1_position_mm=5.0)  # actuator stuck closed-ish
        if out.phase is not ShiftPhase.TORQUE_PHASE:
            break
        n += 1
    assert out.phase is ShiftPhase.INERTIA_PHASE
    assert n * TS == pytest.approx(0.10 + 0.06, abs=0.011)


def test_gear_command_holds_while_gears_are_unknown(controller_factory, codec):
    from tcu_service.node import TcuNode

    c = controller_factory("pd")
    out = c.step(valid_inputs(shafts_validity=INVALID, engine_validity=INVALID), 0.0)
    assert not out.gear_command_known
    out = c.step(valid_inputs(engine_validity=INVALID), TS)
    assert out.gear_command_known and (out.shaft1_gear_target, out.shaft2_gear_target) == (1, 0)
    # on the bus: all five frames every cycle; before any TSS frame TCU_GearCmd says HOLD
    from hevcan.messages import GEAR_TARGET_HOLD

    node = TcuNode(codec, controller="pd")
    for k in range(3):
        frames = {f.arbitration_id: f for f in node.step(k * TS)}
        gear_id = codec.spec("TCU_GearCmd").frame_id
        assert len(frames) == 5 and gear_id in frames
        v = codec.decode(gear_id, frames[gear_id].data)
        assert (v["Shaft1GearTarget"], v["Shaft2GearTarget"]) == (GEAR_TARGET_HOLD, GEAR_TARGET_HOLD)


def _lost(stale):
    return InputValidity(valid=False, ever_valid=True, stale_s=stale)


def test_rest_bus_lost_outside_a_shift_waits_instead_of_safe_state(controller_factory):
    """The other side restarts while the TCU is in a fixed gear."""
    sim = _Sim(controller_factory("pd"))
    for _ in range(3):
        sim.step()
    gone = {f"{n}_validity": _lost(0.11) for n in ("hcu", "engine", "motor", "wheels", "clutch", "shafts")}
    out = sim.step(**gone)
    assert not out.safe_state and out.phase is ShiftPhase.FIXED_GEAR and out.faults.rx_timeout
    assert out.clutch1_target_mm == 0.0 and not out.torque_intervention  # start-up wait again
    assert sim.c.ladder.started is False
    # the new plant comes up in 2nd: the TCU re-detects the gear and clamps that clutch
    fresh = valid_inputs(gear=2)
    sim.inp = fresh
    out = sim.step()
    assert out.current_gear == 2 and out.clutch2_target_mm > NOMINAL.clutch.kiss_point_mm


def test_partial_input_loss_outside_a_shift_is_still_safe_state(controller_factory):
    sim = _Sim(controller_factory("pd"))
    sim.step()
    out = sim.step(wheels_validity=_lost(0.11))
    assert out.safe_state


def test_rest_bus_lost_during_a_shift_is_safe_state(controller_factory):
    sim = _Sim(controller_factory("pd"))
    sim.step()
    sim.step(target_gear=2)
    sim.run_until(ShiftPhase.TORQUE_PHASE)
    gone = {f"{n}_validity": _lost(0.11) for n in ("hcu", "engine", "motor", "wheels", "clutch", "shafts")}
    assert sim.step(**gone).safe_state


def test_active_damping_gain_gives_the_configured_shuffle_damping():
    import math

    from tcu_service.calibration import NOMINAL
    from tcu_service.core import CoreConfig, TcuController

    ctl = TcuController(NOMINAL, "pd")
    cal = NOMINAL
    i = cal.overall_ratio(2)
    j1 = (cal.input_inertia_kg_m2 + cal.shaft_inertia_kg_m2) * i * i
    jv = cal.vehicle_inertia_kg_m2
    j_eq = j1 * jv / (j1 + jv)
    k = ctl.active_damping_gain(2)
    zeta = (cal.shaft_damping_nm_s_rad + i * k * j_eq / j1) / (2.0 * math.sqrt(cal.shaft_stiffness_nm_rad * j_eq))
    assert zeta == pytest.approx(ctl.config.active_damping_ratio)
    off = TcuController(NOMINAL, "pd", config=CoreConfig(active_damping_ratio=0.0))
    assert off.active_damping_gain(2) == 0.0


def test_observer_estimate_outside_physics_is_a_fault_not_an_input(controller_factory):
    c = controller_factory()
    inp = valid_inputs()
    out = c.step(inp, 0.0)
    assert not out.faults.plausibility
    bound = c.output_torque_bound_nm(1)
    # what no clutch and no power source can produce: 2 × i_1 × max(clutch capacity, T_e + T_m)
    assert bound == pytest.approx(2.0 * NOMINAL.overall_ratio(1)
                                  * max(ClutchMap(NOMINAL.clutch).capacity_nm * 0.4 / 0.3,
                                        NOMINAL.engine_torque_max_nm + NOMINAL.motor_torque_max_nm), rel=1e-9)
    obs = c._observers[1]  # noqa: SLF001 - make the observer diverge
    obs.update = lambda *a, **k: 5.0e5
    out = c.step(inp, TS)
    assert out.faults.plausibility
    assert abs(out.output_torque_estimate_nm) <= bound
    assert c.observer_fault_count == 1
