"""Virtual ECUs: cycle time and phase of every message, E2E on every frame, HCU content,
command application only while valid, and the command-loss fallbacks (docs/DESIGN.md §4, §4.2)."""

from __future__ import annotations

import dataclasses

import can
import pytest

from hevcan.codec import CanCodec, E2ETransmitter
from hevcan.supervision import FrameVerdict, RxSupervisor
from plant_emulator import plantcan
from plant_emulator.ecus import COMMAND_TIMEOUT_S
from plant_emulator.emulator import Emulator
from plant_emulator.scenario import apply_overrides, load_scenario

MS = 0.001


def run_frames(emu: Emulator, n_ms: int, start_ms: int = 0) -> list[tuple[int, can.Message]]:
    out = []
    for k in range(start_ms, start_ms + n_ms):
        for msg in emu.step(k * MS):
            out.append((k, msg))
    return out


@pytest.fixture(scope="module")
def upshift():
    return load_scenario("upshift_1_2")


@pytest.fixture(scope="module")
def coastdown():
    return load_scenario("coastdown")


def test_every_message_on_its_dbc_cycle_and_phase(codec: CanCodec, coastdown) -> None:
    emu = Emulator(coastdown, codec)
    frames = run_frames(emu, 1000)
    by_name: dict[str, list[tuple[int, can.Message]]] = {}
    for k, msg in frames:
        by_name.setdefault(codec.spec_by_id(msg.arbitration_id).name, []).append((k, msg))
    assert set(by_name) == set(plantcan.TX_MESSAGES)
    for name, entries in by_name.items():
        spec = codec.spec(name)
        cycle = round(spec.cycle_time_s * 1000)
        delay = round(spec.start_delay_s * 1000)
        ks = [k for k, _ in entries]
        assert ks[0] == delay, name
        assert all(b - a == cycle for a, b in zip(ks, ks[1:])), name
        assert len(ks) == (1000 - delay + cycle - 1) // cycle
        # the frame's timestamp is the simulated time of its millisecond
        assert all(msg.timestamp == pytest.approx(k * MS) for k, msg in entries)
        assert all(msg.dlc == spec.length and not msg.is_extended_id for _, msg in entries)
    assert emu.counters.frames_sent == {n: len(v) for n, v in by_name.items()}


def test_phases_are_distinct_per_ecu(codec: CanCodec) -> None:
    delays = {codec.spec(n).start_delay_s for n in plantcan.TX_MESSAGES if n != plantcan.PLANT_TRUTH}
    assert len(delays) == 6  # HCU, EMS, MCU, ESC, CAS, TSS each on its own millisecond


@pytest.mark.parametrize("name", ["upshift_1_2", "coastdown"])
def test_every_sent_frame_passes_e2e_and_range_checks(codec: CanCodec, name: str) -> None:
    emu = Emulator(load_scenario(name), codec)
    sup = RxSupervisor(codec, plantcan.TX_MESSAGES)
    for k in range(1000):
        if k % 10 == 0:
            sup.tick(k * MS)
        for msg in emu.step(k * MS):
            assert sup.on_message(msg, k * MS) is FrameVerdict.OK, (k, msg)
    assert sup.all_valid()
    assert sup.counters().e2e_errors == 0 and sup.counters().sequence_errors == 0


def test_same_scenario_and_seed_give_the_same_bytes(codec: CanCodec, upshift) -> None:
    noisy = apply_overrides(upshift, ["plant.speed_noise_std_rpm=2", "seed=7"])
    a = [(k, m.arbitration_id, bytes(m.data)) for k, m in run_frames(Emulator(noisy, codec), 300)]
    b = [(k, m.arbitration_id, bytes(m.data)) for k, m in run_frames(Emulator(noisy, codec), 300)]
    assert a == b
    other = apply_overrides(noisy, ["seed=8"])
    c = [(k, m.arbitration_id, bytes(m.data)) for k, m in run_frames(Emulator(other, codec), 300)]
    assert c != a


def test_hcu_sends_scenario_target_gear_demand_and_inertia_time(codec: CanCodec, upshift) -> None:
    emu = Emulator(upshift, codec)
    hcu_id = codec.spec(plantcan.HCU_REQUEST).frame_id
    seen = [(k, codec.decode(m.arbitration_id, m.data)) for k, m in run_frames(emu, 700) if m.arbitration_id == hcu_id]
    for k, v in seen:
        assert v["TargetGear"] == (2 if k >= 500 else 1)
        assert v["DriverTorqueDemand"] == pytest.approx(100.0)
        assert v["InertiaPhaseTimeTarget"] == pytest.approx(400.0)


def test_hcu_frame_builder_equals_saturated_request(codec: CanCodec, upshift) -> None:
    """The emulator's written-out HCU_Request builder gives the saturated ``create_hcu_request``
    values (key order and types), over the scenario and for a demand beyond the DBC range."""
    emu = Emulator(upshift, codec)
    sat = plantcan.Saturator(codec)
    build = sat.builder(plantcan.HCU_REQUEST, plantcan.HCU_REQUEST_SIGNALS, emu.hcu.frame_args)
    for k in range(0, 3500, 7):
        emu.hcu.update(k / 1000.0)
        got, want = build(), sat(plantcan.HCU_REQUEST, emu.hcu.frame_values())
        assert list(got.items()) == list(want.items()) and [type(v) for v in got.values()] == [
            type(v) for v in want.values()], k
    far = dataclasses.replace(upshift, driver_torque_nm=1e9)
    emu = Emulator(far, codec)
    build = sat.builder(plantcan.HCU_REQUEST, plantcan.HCU_REQUEST_SIGNALS, emu.hcu.frame_args)
    got = build()
    assert got == sat(plantcan.HCU_REQUEST, emu.hcu.frame_values())
    assert got["DriverTorqueDemand"] < 1e9  # saturated at the DBC maximum


def test_reference_shift_initial_state(codec: CanCodec, upshift) -> None:
    # docs/DESIGN.md §2.4 conditions (≈ 21 km/h in 1st): upshift_1_2 itself starts at 14 km/h so that the
    # car reaches them when the speed change begins (after preselect and torque phase)
    emu = Emulator(apply_overrides(upshift, ["scenario.initial_speed_kmh=21"]), codec)
    emu.step(0.0)
    tr = emu.truth
    assert tr.engine_speed_rad_s * 30 / 3.141592653589793 == pytest.approx(3000, rel=0.03)
    assert tr.shaft1_gear == 1 and tr.clutch1_locked
    # docs/DESIGN.md §2.4: slip of clutch 2 once gear 2 is preselected ≈ 134 rad/s
    slip2_preselected = tr.engine_speed_rad_s - upshift.plant.overall_ratio(2) * tr.output_shaft_speed_rad_s
    assert slip2_preselected == pytest.approx(134, rel=0.05)


def test_driver_demand_split_engine_then_motor(codec: CanCodec, upshift) -> None:
    sc = apply_overrides(upshift, ["scenario.driver_torque_nm=180", "scenario.motor_base_torque_nm=20"])
    emu = Emulator(sc, codec)
    emu.step(0.0)
    assert emu.inputs.engine_torque_request_nm == pytest.approx(147.0)  # engine limit
    assert emu.inputs.motor_torque_request_nm == pytest.approx(33.0)


# ------------------------------------------------------------------------------ TCU commands
class FakeTcu:
    """Builds valid TCU command frames with E2ETransmitter (the TCU's own counters)."""

    def __init__(self, codec: CanCodec, motor_nm=-40.0, active=1, c1=6.0, c2=3.0, g1=1, g2=2) -> None:
        self.tx = E2ETransmitter(codec)
        self.values = {
            plantcan.TCU_MOTOR_TORQUE_REQ: {"MotorTorqueRequest": motor_nm, "TorqueInterventionActive": active},
            plantcan.TCU_CLUTCH_CMD: {"Clutch1PositionTarget": c1, "Clutch2PositionTarget": c2},
            plantcan.TCU_GEAR_CMD: {"Shaft1GearTarget": g1, "Shaft2GearTarget": g2},
        }

    def frames(self, t_s: float) -> list[can.Message]:
        return [self.tx.frame(n, v, t_s) for n, v in self.values.items()]


def drive(emu: Emulator, tcu: FakeTcu | None, stop_tcu_ms: int, end_ms: int, corrupt: bool = False):
    """Lockstep: TCU frames of ms 10n reach the plant before its step at 10n+1 (bench order).
    Returns {ms: (inputs, fallbacks)} and the time of the last delivered TCU frame."""
    log = {}
    pending: list[can.Message] = []
    last_rx = None
    for k in range(end_ms):
        t = k * MS
        for msg in pending:
            emu.on_message(msg, t)
            last_rx = t
        pending = []
        emu.step(t)
        log[k] = (emu.inputs, dict(emu.fallbacks_active))
        if tcu is not None and k % 10 == 0 and k < stop_tcu_ms:
            pending = tcu.frames(t)
            if corrupt:
                pending = [can.Message(arbitration_id=m.arbitration_id, data=bytes([m.data[0] ^ 1]) + bytes(m.data[1:]),
                                       is_extended_id=False, dlc=m.dlc) for m in pending]
    return log, last_rx


def test_valid_commands_are_applied(codec: CanCodec, upshift) -> None:
    emu = Emulator(upshift, codec)
    log, _ = drive(emu, FakeTcu(codec), stop_tcu_ms=400, end_ms=300)
    u, fb = log[250]
    assert u.motor_torque_request_nm == pytest.approx(-40.0)
    assert (u.clutch1_position_cmd_mm, u.clutch2_position_cmd_mm) == pytest.approx((6.0, 3.0))
    assert (u.shaft1_gear_target, u.shaft2_gear_target) == (1, 2)
    assert fb == {"MCU": False, "CAS": False, "TSS": False}
    cmd = emu.last_commands
    assert cmd.motor_torque_cmd_nm == pytest.approx(-40.0) and cmd.torque_intervention_active
    assert cmd.clutch1_position_cmd_mm == pytest.approx(6.0)
    assert emu.counters.commands_rejected == 0


def test_intervention_inactive_uses_hcu_split(codec: CanCodec, upshift) -> None:
    emu = Emulator(upshift, codec)
    log, _ = drive(emu, FakeTcu(codec, motor_nm=-40.0, active=0), stop_tcu_ms=400, end_ms=200)
    assert log[150][0].motor_torque_request_nm == pytest.approx(0.0)  # HCU split: engine 100, motor 0
    assert log[150][0].engine_torque_request_nm == pytest.approx(100.0)


def test_invalid_commands_are_never_applied(codec: CanCodec, upshift) -> None:
    emu = Emulator(upshift, codec)
    log, _ = drive(emu, FakeTcu(codec), stop_tcu_ms=400, end_ms=300, corrupt=True)
    for k in (50, 150, 250):
        assert log[k][0].motor_torque_request_nm == pytest.approx(0.0)
    assert emu.counters.commands_rejected == 3 * 30
    assert log[250][1] == {"MCU": True, "CAS": True, "TSS": True}


def test_command_loss_fallbacks_after_100_ms(codec: CanCodec, upshift) -> None:
    emu = Emulator(upshift, codec)
    log, last_rx = drive(emu, FakeTcu(codec), stop_tcu_ms=300, end_ms=700)
    last_ms = round(last_rx * 1000)
    assert last_ms == 291
    fallback_ms = last_ms + round(COMMAND_TIMEOUT_S * 1000)
    # until 100 ms after the last valid command: the last valid command is held
    for k in (last_ms + 10, last_ms + 50, fallback_ms - 1):
        u, fb = log[k]
        assert u.motor_torque_request_nm == pytest.approx(-40.0), k
        assert (u.clutch1_position_cmd_mm, u.clutch2_position_cmd_mm) == pytest.approx((6.0, 3.0)), k
        assert fb == {"MCU": False, "CAS": False, "TSS": False}, k
    # from then on: MCU ignores the intervention (HCU split), CAS opens both clutches
    for k in (fallback_ms, fallback_ms + 100, 699):
        u, fb = log[k]
        assert u.motor_torque_request_nm == pytest.approx(0.0), k
        assert (u.clutch1_position_cmd_mm, u.clutch2_position_cmd_mm) == (0.0, 0.0), k
        assert fb == {"MCU": True, "CAS": True, "TSS": True}, k
    # TSS keeps what is engaged when the fallback starts (no new synchronizer moves)
    tr = emu.truth
    assert (log[699][0].shaft1_gear_target, log[699][0].shaft2_gear_target) == (tr.shaft1_gear, tr.shaft2_gear)
    assert emu.counters.fallback_entries == {"MCU": 1, "CAS": 1, "TSS": 1}
    assert emu.truth.clutch1_position_mm < 0.5 and emu.truth.clutch2_position_mm < 0.5  # clutches opened


def test_commands_resume_after_fallback(codec: CanCodec, upshift) -> None:
    emu = Emulator(upshift, codec)
    tcu = FakeTcu(codec)
    pending: list[can.Message] = []
    for k in range(900):
        t = k * MS
        for m in pending:
            emu.on_message(m, t)
        pending = []
        emu.step(t)
        if k % 10 == 0 and (k < 200 or k >= 500):
            pending = tcu.frames(t)
        if k == 450:
            assert emu.fallbacks_active["CAS"]
    assert not any(emu.fallbacks_active.values())
    assert emu.inputs.clutch1_position_cmd_mm == pytest.approx(6.0)


def test_startup_without_tcu_holds_initial_state_then_opens(codec: CanCodec, upshift) -> None:
    emu = Emulator(upshift, codec)
    log, _ = drive(emu, None, stop_tcu_ms=0, end_ms=200)
    assert log[50][0].clutch1_position_cmd_mm == pytest.approx(upshift.plant.clutch_full_stroke_mm)
    assert log[50][0].shaft1_gear_target == 1
    assert log[99][1]["CAS"] is False and log[100][1]["CAS"] is True
    assert log[150][0].clutch1_position_cmd_mm == 0.0


def test_ems_rev_limiter_keeps_a_free_engine_below_the_limit(codec: CanCodec, upshift) -> None:
    emu = Emulator(upshift, codec)  # no TCU: clutches open after 100 ms, engine free with 100 N·m
    run_frames(emu, 2000)
    assert emu.truth.engine_speed_rad_s * 30 / 3.141592653589793 < 6300


def test_plant_tx_values_saturate_instead_of_failing(codec: CanCodec, coastdown) -> None:
    sat = plantcan.Saturator(codec)
    v = sat("EMS_Engine", {"EngineSpeed": -5.0, "EngineTorqueActual": 1e6})
    assert v == {"EngineSpeed": 0.0, "EngineTorqueActual": 200.0}
    assert dataclasses.is_dataclass(plantcan.parse_tcu_status(
        {"CurrentGear": 1, "TargetGear": 2, "ShiftPhase": 3}, plantcan.shift_phase_names(codec)))
    assert plantcan.parse_tcu_status({"CurrentGear": 1, "TargetGear": 2, "ShiftPhase": 3},
                                     plantcan.shift_phase_names(codec)).shift_phase == "INERTIA_PHASE"


def test_saturator_written_out_clips_like_the_loop(codec: CanCodec) -> None:
    """The generated per-message clipper gives what the generic loop gives (in range, out of
    range on either side, NaN), for every message the plant sends."""
    import math
    import random

    sat = plantcan.Saturator(codec)
    rng = random.Random(5)
    for name in plantcan.TX_MESSAGES:
        ranges = {s.name: (s.minimum, s.maximum) for s in codec.spec(name).signals}
        for _ in range(50):
            values = {}
            for key, (lo, hi) in ranges.items():
                span = (hi - lo) if math.isfinite(hi - lo) else 1e3
                values[key] = rng.choice([math.nan, lo - 1.0, hi + 1.0, lo + rng.random() * span, lo, hi])
            want = {k: (lo if (v < lo or v != v) else hi if v > hi else v)
                    for k, v in values.items() for lo, hi in [ranges[k]]}
            got = sat(name, dict(values))
            assert got == want, name


def test_hcu_output_follows_the_scenario_at_every_time(upshift) -> None:
    """The HCU's output (kept between events while the demand is constant) is the scenario's
    target gear and demand at every time: on the 1 ms grid, just around each event time, after
    time goes back, and with a demand profile."""
    from plant_emulator.ecus import Hcu
    from plant_emulator.scenario import GearEvent

    events = (GearEvent(0.5, 2), GearEvent(0.5, 3), GearEvent(1.2, 4))
    cases = [upshift, dataclasses.replace(upshift, events=events),
             dataclasses.replace(upshift, events=events, driver_demand_scale=((0.0, 1.0), (2.0, 0.5)))]
    for sc in cases:
        hcu = Hcu(sc)
        times = [k / 1000.0 for k in range(0, 2000, 3)]
        for ev in sc.events:
            times += [ev.t_s - 1e-9, ev.t_s - 2e-9, ev.t_s - 1e-9 + 1e-16, ev.t_s]
        times += [0.2, 0.7, 0.1, 1.5, 0.0]  # back and forth
        for t in times:
            out = hcu.update(t)
            assert (out.target_gear, out.driver_demand_nm) == (sc.target_gear_at(t), sc.driver_demand_at(t)), (sc.name, t)
            assert out is hcu.output


def test_received_commands_equal_the_parsers(codec: CanCodec) -> None:
    """``plantcan.received_commands`` (the emulator's trace view of the TCU frames) gives what the
    ``parse_tcu_*`` records hold, message by message, with HOLD gears as None and NaN / None /
    "NONE" for a message not received."""
    import math
    import random

    names = plantcan.shift_phase_names(codec)
    rng = random.Random(3)
    none = plantcan.received_commands(None, None, None, None, None, names)
    assert none[6] == "NONE" and none[4] is none[5] is none[7] is none[8] is None
    assert all(math.isnan(none[i]) for i in (0, 2, 3, 9, 10, 11, 12)) and none[1] is False
    for _ in range(200):
        m = {"MotorTorqueRequest": rng.uniform(-200, 200), "TorqueInterventionActive": rng.choice((0, 1))}
        c = {"Clutch1PositionTarget": rng.uniform(0, 12), "Clutch2PositionTarget": rng.uniform(0, 12)}
        g = {"Shaft1GearTarget": rng.choice((0, 1, 3, plantcan.GEAR_TARGET_HOLD)),
             "Shaft2GearTarget": rng.choice((0, 2, 4, plantcan.GEAR_TARGET_HOLD))}
        s = {"CurrentGear": rng.randint(0, 6), "TargetGear": rng.randint(0, 6), "ShiftPhase": rng.randint(0, 9)}
        d = {"SlipSpeedEstimate": rng.uniform(-50, 50), "SlipSpeedReference": rng.uniform(-50, 50),
             "OutputTorqueEstimate": rng.uniform(-900, 900), "OutputTorqueReference": rng.uniform(-900, 900)}
        got = plantcan.received_commands(m, c, g, s, d, names)
        pm, pc, pg = plantcan.parse_tcu_motor_torque_req(m), plantcan.parse_tcu_clutch_cmd(c), plantcan.parse_tcu_gear_cmd(g)
        ps, pd = plantcan.parse_tcu_status(s, names), plantcan.parse_tcu_control_debug(d)
        hold = plantcan.GEAR_TARGET_HOLD
        want = (pm.motor_torque_nm, pm.intervention_active, pc.clutch1_position_mm, pc.clutch2_position_mm,
                None if pg.shaft1_gear == hold else pg.shaft1_gear, None if pg.shaft2_gear == hold else pg.shaft2_gear,
                ps.shift_phase, ps.current_gear, ps.target_gear, pd.slip_speed_estimate_rad_s,
                pd.slip_speed_reference_rad_s, pd.output_torque_estimate_nm, pd.output_torque_reference_nm)
        assert got == want
        only_status = plantcan.received_commands(None, None, None, s, None, names)
        assert only_status[6:9] == want[6:9] and math.isnan(only_status[0]) and only_status[4] is None
