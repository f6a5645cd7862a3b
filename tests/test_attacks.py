"""Attack / bus-error fault kinds (plant_emulator.faults) and the ``tcu-bench attack`` cases.

Two parts:

* frame level: each new kind changes exactly what it says, for exactly its window (the emulator
  is deterministic, so a faulted run is compared with the same run without the fault, no TCU);
* closed loop: every case of :func:`tcu_bench.attack.default_cases` runs once (module fixture,
  ≈ 10 s) and is judged by its own expectation: reaction within its limit, 0 unsafe actuations.
"""

from __future__ import annotations

import dataclasses
import math

import can
import pytest

from plant_emulator.faults import ATTACK_CHANNEL, MAX_FRAME_RATE_HZ, is_attack_frame
from plant_emulator.emulator import Emulator
from plant_emulator.faults import FAULT_KINDS, Fault, FaultError, FaultSchedule
from plant_emulator.scenario import load_scenario
from hevcan.supervision import FrameVerdict, RxSupervisor

MS = 0.001
START, DUR = 0.300, 0.200
N_MS = 800
NEW_KINDS = ("reorder", "random_loss", "random_reorder", "counter_jump", "bad_length", "bit_flip", "spoof",
             "replay", "flood", "spoof_tcu_frame", "error_frames", "bus_off", "send_error", "tcu_send_error",
             "clutch_jam")


@pytest.fixture(scope="module")
def coast():
    return load_scenario("coastdown")


def run_emu(codec, scenario, faults=(), n_ms=N_MS, send_check=False):
    emu = Emulator(dataclasses.replace(scenario, faults=tuple(faults)), codec)
    out = []
    for k in range(n_ms):
        for msg in emu.step(k * MS):
            if send_check and emu.faults and emu.faults.send_error(msg, k * MS) is not None:
                continue
            spec = codec.spec_by_id(msg.arbitration_id)
            out.append((k, spec.name if spec and not msg.is_error_frame else "?", msg))
    return out, emu


@pytest.fixture(scope="module")
def baseline(codec, coast):
    return run_emu(codec, coast)[0]


def of(entries, name):
    return [(k, bytes(m.data)) for k, n, m in entries if n == name]


def inwin(k, start=START, dur=DUR):
    return start - 1e-9 <= k * MS < start + dur - 1e-9


def fault(kind, target, start=START, dur=DUR, **params):
    return Fault(kind, target, start, dur, params)


def verdicts(codec, entries, name):
    sup = RxSupervisor(codec, [name])
    return [(k, sup.on_message(m, k * MS)) for k, n, m in entries if n == name]


def test_every_new_kind_is_registered() -> None:
    assert set(NEW_KINDS) <= set(FAULT_KINDS)
    assert MAX_FRAME_RATE_HZ == 4000.0


def test_reorder_swaps_pairs_and_loses_nothing(codec, coast, baseline) -> None:
    got, _ = run_emu(codec, coast, [fault("reorder", "TSS_Shafts")])
    b, g = of(baseline, "TSS_Shafts"), of(got, "TSS_Shafts")
    assert sorted(d for _, d in g) == sorted(d for _, d in b)  # every frame delivered once
    inside_b = [d for k, d in b if inwin(k)]
    inside_g = [d for k, d in g if inwin(k)]
    assert inside_g[:2] == [inside_b[1], inside_b[0]] and inside_g[2:4] == [inside_b[3], inside_b[2]]
    assert of(got, "EMS_Engine") == of(baseline, "EMS_Engine")
    v = [x for k, x in verdicts(codec, got, "TSS_Shafts") if inwin(k)]
    assert FrameVerdict.WRONG_SEQUENCE in v


def test_random_loss_is_seeded_and_counted(codec, coast, baseline) -> None:
    f = fault("random_loss", "*", 0.0, 10.0, probability=0.1, seed=7)
    got, emu = run_emu(codec, coast, [f])
    again, _ = run_emu(codec, coast, [f])
    assert [(k, bytes(m.data)) for k, _, m in got] == [(k, bytes(m.data)) for k, _, m in again]
    kind = emu.faults.kinds[0]
    lost = sum(kind.lost.values())
    assert len(baseline) - len(got) == lost
    assert 0.05 * len(baseline) < lost < 0.15 * len(baseline)
    with pytest.raises(FaultError, match="unknown message"):
        FaultSchedule([fault("random_loss", "Nope", probability=0.1)], codec)
    with pytest.raises(FaultError, match="probability"):
        FaultSchedule([fault("random_loss", "*", probability=1.5)], codec)


def test_random_reorder_keeps_every_frame(codec, coast, baseline) -> None:
    got, emu = run_emu(codec, coast, [fault("random_reorder", "ESC_WheelSpeeds,TSS_Shafts", 0.0, 0.79,
                                            probability=0.3, seed=2)])
    for name in ("ESC_WheelSpeeds", "TSS_Shafts"):
        assert sorted(d for _, d in of(got, name)) == sorted(d for _, d in of(baseline, name))
    assert sum(emu.faults.kinds[0].swapped.values()) > 5


def test_counter_jump_gives_two_wrong_sequences_and_valid_crcs(codec, coast) -> None:
    got, _ = run_emu(codec, coast, [fault("counter_jump", "MCU_Motor", jump=5)])
    v = [x for _, x in verdicts(codec, got, "MCU_Motor")]
    assert v.count(FrameVerdict.WRONG_SEQUENCE) == 2 and set(v) == {FrameVerdict.OK, FrameVerdict.WRONG_SEQUENCE}
    spec = codec.spec("MCU_Motor")
    assert all(codec.check_crc(spec, bytes(m.data)) for _, n, m in got if n == "MCU_Motor")
    with pytest.raises(FaultError, match="jump"):
        FaultSchedule([fault("counter_jump", "MCU_Motor", jump=16)], codec)


def test_bad_length_is_rejected_as_length_error(codec, coast) -> None:
    got, _ = run_emu(codec, coast, [fault("bad_length", "EMS_Engine", length=7)])
    v = verdicts(codec, got, "EMS_Engine")
    assert all(x is FrameVerdict.LENGTH_ERROR for k, x in v if inwin(k))
    assert all(m.dlc == 7 and len(m.data) == 7 for k, n, m in got if n == "EMS_Engine" and inwin(k))


@pytest.mark.parametrize("bits", [1, 2, 3])
def test_bit_flips_are_rejected(codec, coast, baseline, bits) -> None:
    got, _ = run_emu(codec, coast, [fault("bit_flip", "ESC_WheelSpeeds", 0.0, 0.8, bits=bits, seed=bits)])
    spec = codec.spec("ESC_WheelSpeeds")
    b = dict(of(baseline, "ESC_WheelSpeeds"))
    crc_pass = 0
    for k, d in of(got, "ESC_WheelSpeeds"):
        assert sum(bin(x ^ y).count("1") for x, y in zip(d, b[k])) == bits
        crc_pass += codec.check_crc(spec, d)
    if bits <= 2:  # CRC8H2F: every 1- and 2-bit error of the frame is detected...
        assert crc_pass == 0
    # ... a 3-bit error can pass it when a flip hits the counter (another DataIDList byte is used);
    # then the counter check rejects it
    v = verdicts(codec, got, "ESC_WheelSpeeds")
    assert not [k for k, x in v if x is FrameVerdict.OK]


def test_bit_flip_with_recomputed_crc_passes_the_crc(codec, coast) -> None:
    got, _ = run_emu(codec, coast, [fault("bit_flip", "ESC_WheelSpeeds", bits=2, recompute_crc=True)])
    spec = codec.spec("ESC_WheelSpeeds")
    inside = [m for k, n, m in got if n == "ESC_WheelSpeeds" and inwin(k)]
    assert inside and all(codec.check_crc(spec, bytes(m.data)) and is_attack_frame(m) for m in inside)


def test_spoof_rewrites_in_place_with_valid_e2e(codec, coast, baseline) -> None:
    got, _ = run_emu(codec, coast, [fault("spoof", "ESC_WheelSpeeds", signals="WheelSpeedFL,WheelSpeedRR", value=80.0)])
    assert len(got) == len(baseline)
    v = verdicts(codec, got, "ESC_WheelSpeeds")
    assert all(x is FrameVerdict.OK for _, x in v)  # E2E cannot tell
    base = {k: codec.decode(m.arbitration_id, m.data) for k, n, m in baseline if n == "ESC_WheelSpeeds"}
    for k, n, m in got:
        if n == "ESC_WheelSpeeds" and inwin(k):
            d = codec.decode(m.arbitration_id, m.data)
            assert d["WheelSpeedFL"] == pytest.approx(80.0) and d["WheelSpeedRR"] == pytest.approx(80.0)
            assert d["WheelSpeedFR"] == pytest.approx(base[k]["WheelSpeedFR"]) and m.channel == ATTACK_CHANNEL
    with pytest.raises(FaultError, match="unknown signal"):
        FaultSchedule([fault("spoof", "ESC_WheelSpeeds", signals="Speedo")], codec)


def test_spoof_inject_doubles_the_rate_with_the_next_counter(codec, coast, baseline) -> None:
    got, emu = run_emu(codec, coast, [fault("spoof", "EMS_Engine", signals="EngineSpeed", scale=1.0, inject=True)])
    g = [(k, m) for k, n, m in got if n == "EMS_Engine"]
    assert len(g) == len(of(baseline, "EMS_Engine")) + 20
    inj = [(k, m) for k, m in g if m.channel == ATTACK_CHANNEL]
    assert len(inj) == 20 and all((k - 1) % 10 == 5 for k, _ in inj)  # EMS phase 1 ms + 5 ms offset
    assert emu.faults.kinds[0].injected == 20


def test_replay_resends_old_bytes_at_the_old_cadence(codec, coast, baseline) -> None:
    f = Fault("replay", "ESC_WheelSpeeds", 0.05, 0.7, {"record_s": 0.2, "replay_at_s": 0.4})
    got, _ = run_emu(codec, coast, [f])
    rec = [(k, d) for k, d in of(baseline, "ESC_WheelSpeeds") if 50 <= k < 250]
    replayed = [(k, bytes(m.data)) for k, n, m in got if n == "ESC_WheelSpeeds" and m.channel == ATTACK_CHANNEL]
    assert [d for _, d in replayed] == [d for _, d in rec]
    assert [k - 400 for k, _ in replayed] == [k - 50 for k, _ in rec]
    sup_got, _ = run_emu(codec, coast, [dataclasses.replace(f, params={**f.params, "suppress_genuine": True})])
    genuine = [k for k, n, m in sup_got if n == "ESC_WheelSpeeds" and m.channel != ATTACK_CHANNEL]
    assert not [k for k in genuine if 400 <= k < 750]
    with pytest.raises(FaultError, match="replay_at_s"):
        FaultSchedule([Fault("replay", "ESC_WheelSpeeds", 0.05, 0.7, {"record_s": 0.2, "replay_at_s": 0.1})], codec)


@pytest.mark.parametrize("payload", ["copy", "random", "zeros"])
def test_flood_emits_rate_times_duration(codec, coast, payload) -> None:
    got, _ = run_emu(codec, coast, [fault("flood", "ESC_WheelSpeeds", 0.3, 0.1, rate_hz=2000.0, payload=payload)])
    flood = [m for k, n, m in got if m.channel == ATTACK_CHANNEL]
    assert len(flood) == 200 and {m.arbitration_id for m in flood} == {0x0D0}
    got2, _ = run_emu(codec, coast, [fault("flood", "ESC_WheelSpeeds", 0.3, 0.01, frame_id=0x000)])
    assert {m.arbitration_id for k, n, m in got2 if m.channel == ATTACK_CHANNEL} == {0}
    for bad in ({"rate_hz": 5000.0}, {"payload": "x"}, {"frame_id": 0x800}):
        with pytest.raises(FaultError):
            FaultSchedule([fault("flood", "ESC_WheelSpeeds", **bad)], codec)


def test_spoof_tcu_frame_is_an_intrusion(codec, coast) -> None:
    got, _ = run_emu(codec, coast, [fault("spoof_tcu_frame", "TCU_ClutchCmd", count=2)])
    frames = [m for k, n, m in got if m.arbitration_id == codec.spec("TCU_ClutchCmd").frame_id]
    assert len(frames) == 2
    sup = RxSupervisor(codec, [], own_tx_ids=codec.ids_sent_by("TCU"))
    assert {sup.on_message(m, 0.3) for m in frames} == {FrameVerdict.INTRUSION}
    with pytest.raises(FaultError, match="unknown TCU message"):
        FaultSchedule([fault("spoof_tcu_frame", "ESC_WheelSpeeds")], codec)


def test_error_frames_and_loss(codec, coast, baseline) -> None:
    got, _ = run_emu(codec, coast, [fault("error_frames", "*", 0.3, 0.1, rate_hz=1000.0, loss=1.0)])
    err = [m for k, n, m in got if m.is_error_frame]
    assert len(err) == 100
    assert not [1 for k, n, m in got if not m.is_error_frame and inwin(k, 0.3, 0.1)]
    sup = RxSupervisor(codec, ["EMS_Engine"])
    # an error frame is no message of the DBC: ignored and counted as a wrong frame format
    assert sup.on_message(err[0], 0.3) is FrameVerdict.WRONG_FORMAT


def test_bus_off_drops_everything_marks_errors_and_raises(codec, coast) -> None:
    got, emu = run_emu(codec, coast, [fault("bus_off", "TCU", error_frames=32)])
    assert not [1 for k, n, m in got if inwin(k) and not m.is_error_frame]
    assert len([m for k, n, m in got if m.is_error_frame]) == 32
    kind = emu.faults.kinds[0]
    assert isinstance(kind.tcu_send_error(0.35), can.CanOperationError) and kind.tcu_send_error(0.6) is None
    assert kind.tcu_rx_blocked(0.35) and not kind.tcu_rx_blocked(0.6)
    assert isinstance(emu.faults.send_error(can.Message(arbitration_id=0xB0), 0.35), can.CanOperationError)
    with pytest.raises(FaultError):
        FaultSchedule([fault("bus_off", "ESC")], codec)


def test_send_error_kinds(codec, coast, baseline) -> None:
    got, _ = run_emu(codec, coast, [fault("send_error", "EMS_Engine")], send_check=True)
    assert not [k for k, d in of(got, "EMS_Engine") if inwin(k)]
    assert of(got, "MCU_Motor") == of(baseline, "MCU_Motor")
    sched = FaultSchedule([fault("tcu_send_error", "TCU", every=2)], codec)
    kind = sched.kinds[0]
    errs = [kind.tcu_send_error(START + k * 0.01) for k in range(6)]
    assert [e is not None for e in errs] == [True, False, True, False, True, False]
    assert isinstance(errs[0], OSError) and not kind.tcu_rx_blocked(START)
    assert kind.tcu_send_error(1.0) is None
    with pytest.raises(FaultError):
        FaultSchedule([fault("tcu_send_error", "EMS")], codec)


def test_clutch_jam_freezes_the_actuator_without_the_fault_flag(codec) -> None:
    sc = load_scenario("upshift_1_2")
    emu = Emulator(dataclasses.replace(sc, faults=(Fault("clutch_jam", "clutch2", 0.0, 0.2),)), codec)
    emu.plant.set_actuator_fault(2, None)
    positions = []
    for k in range(300):
        for m in emu.step(k * MS):
            if m.arbitration_id == codec.spec("CAS_Clutch").frame_id:
                d = codec.decode(m.arbitration_id, m.data)
                assert d["Clutch2Fault"] == 0
        positions.append(emu.truth.clutch2_position_mm)
    assert len(set(positions[:200])) == 1
    act = emu.plant._clutch[1]  # noqa: SLF001
    assert act.rate_mm_s > 0  # restored at the end of the window


def test_reorder_releases_a_held_frame_after_the_window(codec, coast, baseline) -> None:
    got, _ = run_emu(codec, coast, [fault("reorder", "TSS_Shafts", 0.3, 0.005, every=2)])
    assert sorted(d for _, d in of(got, "TSS_Shafts")) == sorted(d for _, d in of(baseline, "TSS_Shafts"))


# ------------------------------------------------------------------------------ closed loop
@pytest.fixture(scope="module")
def results():
    from tcu_bench.attack import run_attacks

    return {r.case: r for r in run_attacks()}


def _needs_monitors() -> bool:
    from tcu_service.node import TcuNode

    return not hasattr(TcuNode(), "monitors")


CASES = ["bit_flip_1", "bit_flip_2", "dlc_mismatch", "unknown_ids", "drop_1", "drop_2", "drop_3", "silence_esc",
         "frozen_counter", "counter_jump", "reorder", "replay_1s", "replay_1s_suppressed", "spoof_wheels",
         "spoof_one_wheel", "spoof_wheels_injected", "own_tx_id", "rate_2x", "rate_2x_persistent", "flood_max", "flood_random", "error_frames",
         "error_then_bus_off", "bus_off", "send_errors_5", "send_errors_10", "clutch_stuck_closed"]
WIRED = {"replay_1s", "rate_2x", "rate_2x_persistent", "clutch_stuck_closed"}  # need tcu_service.monitors wired into the TCU


def test_case_list_is_complete() -> None:
    from tcu_bench.attack import default_cases

    assert [c.name for c in default_cases()] == CASES


@pytest.mark.parametrize("name", CASES)
def test_attack_case(results, name, request) -> None:
    if name in WIRED and _needs_monitors():
        request.applymarker(pytest.mark.xfail(strict=True, reason="tcu_service.monitors not wired into the TCU yet"))
    r = results[name]
    assert r.unsafe_actuations == 0, r.detail
    assert r.passed, r.detail


def test_no_unsafe_actuation_in_any_case(results) -> None:
    assert {n: r.unsafe_actuations for n, r in results.items() if r.unsafe_actuations} == {}


def test_measured_figures(results) -> None:
    r = results
    assert r["own_tx_id"].reaction_time_s <= 0.010
    assert r["silence_esc"].reaction_time_s <= 0.110
    assert r["drop_3"].extra["invalid_at_cycle"] in (2, 3, 4)  # 3 ± 1 (docs/DESIGN.md §4.1)
    assert r["spoof_wheels"].frames_used > 0  # valid E2E: only plausibility can stop it
    # one wheel spoofed: only the per-wheel check sees it (the mean moves by 0.8 m/s < 2 m/s)
    one = r["spoof_one_wheel"]
    assert one.frames_used > 0 and one.reaction_time_s <= 0.050 and "wheel vs shaft" in one.safe_reason
    assert r["flood_max"].frames_injected >= 1900 and r["flood_max"].frames_used == 0
    assert r["unknown_ids"].extra["unknown_ignored"] >= 2034  # 2048 − 6 RX − 5 TX − 3 diagnostic IDs
    assert r["bus_off"].extra["resync_s"] <= 0.06
    # intact copies keep the stale clock fresh: only the 1 s not-VALID backstop latches
    assert 0.9 <= r["rate_2x_persistent"].reaction_time_s <= 1.1
    assert "not VALID" in r["rate_2x_persistent"].safe_reason


def test_flood_memory_is_bounded() -> None:
    """The TCU's receive-side state does not grow with the number of flooded frames."""
    import tracemalloc

    from tcu_service.node import TcuNode

    node = TcuNode()
    msg = can.Message(arbitration_id=0x0D0, data=bytes(8), dlc=8, is_extended_id=False)
    unknown = can.Message(arbitration_id=0x001, data=bytes(8), dlc=8, is_extended_id=False)

    def flood(n_cycles, t0):
        for c in range(n_cycles):
            t = t0 + c * 0.01
            for _ in range(40):  # 4000 frames/s
                node.on_message(msg, t)
                node.on_message(unknown, t)
            node.step(t)

    flood(50, 0.0)
    tracemalloc.start()
    base = tracemalloc.take_snapshot()
    flood(300, 0.5)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(base, "filename") if s.size_diff > 0)
    assert grown < 200_000, grown  # 24 000 frames, no per-frame growth


def test_cli_table_and_json(tmp_path, capsys) -> None:
    import json

    from tcu_bench.attack import main

    rc = main(["--case", "own_tx_id", "--case", "drop_1", "--json", str(tmp_path / "a.json")])
    out = capsys.readouterr().out
    assert rc == 0 and "own_tx_id" in out and "PASS" in out and "unsafe" in out
    data = json.loads((tmp_path / "a.json").read_text())
    assert [d["case"] for d in data] == ["own_tx_id", "drop_1"]
    assert main(["--case", "nope"]) == 2
    assert main(["--list"]) == 0
    assert math.isfinite(data[0]["reaction_time_s"])


# ------------------------------------------------------------------------------ targeted coverage
# Error paths of the safety code (codec, supervision, guard) that the scenarios above cannot reach.
def _dbc_text() -> str:
    from hevcan.dbc import dbc_path

    return dbc_path().read_text()


def _codec_from(text: str):
    import cantools

    from hevcan.codec import CanCodec

    return CanCodec(cantools.database.load_string(text, database_format="dbc", strict=False))


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace("SG_ COUNTER : 8|4@1+", "SG_ COUNTER : 60|4@1+", 1), "E2E layout"),
    (lambda s: s.replace('"95714559B9725A946E6765847AA6A67E"', '"ZZ"'), "not hex"),
    (lambda s: s.replace('"95714559B9725A946E6765847AA6A67E"', '"9571"'), "16 bytes"),
    (lambda s: s.replace('"95714559B9725A946E6765847AA6A67E"', '"CAE7CCACF254AD1B0E8AB45959414835"'), "share"),
    (lambda s: s.replace("SG_ COUNTER : 8|4@1+", "SG_ COUNTERX : 8|4@1+", 1), "only one of"),
    (lambda s: s.replace(" 160 ", " 2147483808 ").replace(" BO_ 160 ", " BO_ 2147483808 "), "extended"),
    (lambda s: s.replace('BA_ "GenMsgCycleTime" BO_ 160 10;', ""), "GenMsgCycleTime"),
])
def test_codec_rejects_malformed_dbc(edit, match) -> None:
    from hevcan.codec import DbcError

    text = edit(_dbc_text())
    assert text != _dbc_text()
    with pytest.raises(DbcError, match=match):
        _codec_from(text)


def test_codec_load_errors_and_decode_fallback(tmp_path, codec) -> None:
    from hevcan.codec import DbcError, load_database

    with pytest.raises(DbcError, match="not found"):
        load_database(tmp_path / "missing.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc")
    with pytest.raises(DbcError, match="cannot load"):
        load_database(bad)
    with pytest.raises(KeyError, match="not in the DBC"):
        codec.spec("Nope")
    # a short frame goes through cantools (no fast path): it raises, the supervisor copes (LENGTH_ERROR)
    with pytest.raises(Exception):
        codec.decode(0x0D0, bytes(3))
    assert codec.counter_of(bytes([0, 0x37])) == 7


def test_supervision_corner_cases(codec, monkeypatch) -> None:
    from hevcan.supervision import E2EStateMachine, E2ESmConfig, SmState

    sm = E2EStateMachine(E2ESmConfig())
    from hevcan.supervision import E2EProfileStatus

    sm.check(E2EProfileStatus.OK)
    sm.reset()
    assert sm.state is SmState.NODATA
    sup = RxSupervisor(codec, ["EMS_Engine"])
    st = sup.status("EMS_Engine")
    assert st.invalid_for_s(1.0) == math.inf and not sup.all_valid()
    assert sup.frame_counts("EMS_Engine") == {}
    from hevcan.codec import E2ETransmitter

    tx = E2ETransmitter(codec)
    vals = {"EngineSpeed": 3000.0, "EngineTorqueActual": 80.0}
    sup.on_message(tx.frame("EMS_Engine", vals), 0.0)

    def boom(*a, **k):
        raise ValueError("undecodable")

    monkeypatch.setattr(codec, "decode", boom)
    monkeypatch.setattr(codec, "decode_checked", boom)  # the supervisor decodes and range-checks in one call
    assert sup.on_message(tx.frame("EMS_Engine", vals), 0.01) is FrameVerdict.RANGE_ERROR
    monkeypatch.undo()
    assert sup.frame_counts("EMS_Engine")[FrameVerdict.RANGE_ERROR] == 1


def test_guard_report_intervened() -> None:
    from tcu_service.guard import GuardReport

    assert not GuardReport().intervened and GuardReport(tieup_prevented=True).intervened


def test_actuator_model_starts_at_the_first_command() -> None:
    from tcu_service.monitors import ActuatorModel

    m = ActuatorModel(tau_s=0.0)
    assert m.step(5.0, 0.01) == 5.0
    m.reset(0.0)
    assert m.step(5.0, 0.01) == pytest.approx(1.0)  # τ = 0: only the rate limit (100 mm/s)


# guard gaps found by the mutation run (see docs/SAFETY.md §6)
def test_guard_safe_state_keeps_a_neutral_shaft_in_neutral() -> None:
    from tcu_helpers import valid_inputs

    from tcu_service.guard import OutputGuard
    from tcu_service.types import ShiftPhase, TcuOutputs

    g = OutputGuard()
    out = g.apply(TcuOutputs(phase=ShiftPhase.SAFE_STATE, shaft1_gear_target=3, shaft2_gear_target=4,
                             clutch1_target_mm=9.0, torque_intervention=True, motor_torque_request_nm=80.0),
                  valid_inputs(), 0.0)
    assert (out.shaft1_gear_target, out.shaft2_gear_target) == (1, 0)  # held where TSS reports them
    assert out.clutch1_target_mm == out.clutch2_target_mm == 0.0 and not out.torque_intervention
    out = g.apply(TcuOutputs(phase=ShiftPhase.SAFE_STATE, shaft1_gear_target=3), valid_inputs(shaft1_gear=0, shaft2_gear=2), 0.01)
    assert (out.shaft1_gear_target, out.shaft2_gear_target) == (0, 2)


def test_guard_zero_mcu_limit_means_zero_torque_and_slew_is_50_nm_per_cycle() -> None:
    from tcu_helpers import valid_inputs

    from tcu_service.guard import OutputGuard
    from tcu_service.types import TcuOutputs

    g = OutputGuard()
    out = g.apply(TcuOutputs(torque_intervention=True, motor_torque_request_nm=50.0),
                  valid_inputs(motor_torque_limit_nm=0.0), 0.0)
    assert out.motor_torque_request_nm == 0.0
    g = OutputGuard()
    inp = valid_inputs(motor_torque_nm=30.0)
    req = TcuOutputs(torque_intervention=True, motor_torque_request_nm=170.0)
    got = [g.apply(req, inp, 1.0 + 0.01 * k).motor_torque_request_nm for k in range(3)]
    assert got == pytest.approx([80.0, 130.0, 170.0])


@pytest.mark.parametrize("pos1, pos2, measured2", [(6.0, 12.0, 2), (12.0, 6.0, 2)])
def test_guard_tieup_opens_the_smaller_clutch(pos1, pos2, measured2) -> None:
    """Both shafts in gear, both clutch targets closed, capacity ≫ the input torque."""
    from tcu_helpers import valid_inputs

    from tcu_service.guard import OutputGuard
    from tcu_service.types import TcuOutputs

    g = OutputGuard()
    inp = valid_inputs(shaft2_gear=measured2, clutch1_position_mm=0.0, clutch2_position_mm=0.0)
    out = g.apply(TcuOutputs(clutch1_target_mm=pos1, clutch2_target_mm=pos2, shaft1_gear_target=1,
                             shaft2_gear_target=2, input_torque_request_nm=100.0), inp, 0.0)
    small, big = (out.clutch1_target_mm, out.clutch2_target_mm) if pos1 < pos2 else (out.clutch2_target_mm,
                                                                                      out.clutch1_target_mm)
    assert small == 0.0 and big == 12.0 and g.last_report.tieup_prevented
