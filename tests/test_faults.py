"""Fault injection: each kind changes exactly what it says on the bus, for exactly its window.

Method: the emulator is deterministic, so a run with one fault is compared frame by frame with
the same run without it (same scenario, same seed, no TCU)."""

from __future__ import annotations

import dataclasses
import math

import can
import pytest

from hevcan.codec import CanCodec
from hevcan.supervision import FrameVerdict, RxSupervisor
from plant_emulator import plantcan
from plant_emulator.emulator import Emulator
from plant_emulator.faults import (
    FAULT_KINDS,
    Fault,
    FaultError,
    FaultKind,
    FaultSchedule,
    TxFrame,
    describe_kinds,
    register,
)
from plant_emulator.scenario import load_scenario

MS = 0.001
START, DUR = 0.300, 0.200  # window [0.3, 0.5)
N_MS = 800


@pytest.fixture(scope="module")
def coast():
    return load_scenario("coastdown")


def frames_of(codec: CanCodec, scenario, faults=(), n_ms: int = N_MS) -> list[tuple[int, str, can.Message]]:
    emu = Emulator(dataclasses.replace(scenario, faults=tuple(faults)), codec)
    out = []
    for k in range(n_ms):
        for msg in emu.step(k * MS):
            out.append((k, codec.spec_by_id(msg.arbitration_id).name, msg))
    return out


def in_window(k: int) -> bool:
    return START - 1e-9 <= k * MS < START + DUR - 1e-9


def key(entry):
    k, name, msg = entry
    return (k, name, bytes(msg.data))


@pytest.fixture(scope="module")
def baseline(codec: CanCodec, coast):
    return frames_of(codec, coast)


def split(entries, names=None):
    inside = [e for e in entries if in_window(e[0]) and (names is None or e[1] in names)]
    outside = [e for e in entries if not in_window(e[0]) or (names is not None and e[1] not in names)]
    return inside, outside


def fault(kind: str, target: str, **params) -> Fault:
    return Fault(kind, target, START, DUR, params)


def test_drop_removes_exactly_the_target_frames_in_the_window(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("drop", "EMS_Engine")])
    expected = [key(e) for e in baseline if not (e[1] == "EMS_Engine" and in_window(e[0]))]
    assert [key(e) for e in got] == expected
    assert len(baseline) - len(got) == 20


def test_silence_node_removes_all_its_messages_in_the_window(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("silence_node", "CAS")])
    expected = [key(e) for e in baseline if not (e[1] in ("CAS_Clutch",) and in_window(e[0]))]
    assert [key(e) for e in got] == expected
    with pytest.raises(FaultError, match="unknown node 'XYZ'.*HCU"):
        FaultSchedule([fault("silence_node", "XYZ")], codec)


def test_delay_holds_frames_by_delay_ms_bytes_unchanged(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("delay", "MCU_Motor", delay_ms=25.0)])
    base_mcu = [(k, bytes(m.data)) for k, n, m in baseline if n == "MCU_Motor"]
    got_mcu = [(k, bytes(m.data)) for k, n, m in got if n == "MCU_Motor"]
    expected = sorted([(k + 25 if in_window(k) else k, d) for k, d in base_mcu], key=lambda x: x[0])
    assert sorted(got_mcu, key=lambda x: x[0]) == expected
    assert all(m.timestamp == pytest.approx(k * MS) for k, n, m in got if n == "MCU_Motor")
    others = lambda es: [key(e) for e in es if e[1] != "MCU_Motor"]  # noqa: E731
    assert others(got) == others(baseline)


def test_duplicate_sends_identical_copies_in_the_window(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("duplicate", "TSS_Shafts", copies=2)])
    expected = []
    for e in baseline:
        expected.append(key(e))
        if e[1] == "TSS_Shafts" and in_window(e[0]):
            expected += [key(e), key(e)]
    assert [key(e) for e in got] == expected


def test_freeze_counter_gives_repeated_at_the_receiver_only_in_the_window(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("freeze_counter", "ESC_WheelSpeeds")])
    sup = RxSupervisor(codec, ["ESC_WheelSpeeds"])
    verdicts = []
    for k, name, msg in got:
        if name == "ESC_WheelSpeeds":
            verdicts.append((k, sup.on_message(msg, k * MS), msg.data[1] & 0x0F))
    frozen = [c for k, v, c in verdicts if in_window(k)]
    before = [c for k, v, c in verdicts if k * MS < START][-1]
    assert set(frozen) == {before} and len(frozen) == 20
    for k, v, _ in verdicts:
        if in_window(k):
            assert v is FrameVerdict.REPEATED, k
        elif k * MS < START:
            assert v is FrameVerdict.OK, k
    after = [v for k, v, _ in verdicts if k * MS >= START + DUR]
    assert after[0] is FrameVerdict.WRONG_SEQUENCE and set(after[1:]) == {FrameVerdict.OK}
    # payload signals identical to the baseline; other messages untouched
    dec = lambda es: [(k, codec.decode(m.arbitration_id, m.data)) for k, n, m in es if n == "ESC_WheelSpeeds"]  # noqa: E731
    strip = lambda d: {s: v for s, v in d.items() if s not in ("CHECKSUM", "COUNTER")}  # noqa: E731
    assert [(k, strip(d)) for k, d in dec(got)] == [(k, strip(d)) for k, d in dec(baseline)]
    assert [key(e) for e in got if e[1] != "ESC_WheelSpeeds"] == [key(e) for e in baseline if e[1] != "ESC_WheelSpeeds"]


def test_corrupt_crc_fails_e2e_only_in_the_window(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("corrupt_crc", "HCU_Request")])
    assert len(got) == len(baseline)
    spec = codec.spec("HCU_Request")
    for g, b in zip(got, baseline):
        assert g[0] == b[0] and g[1] == b[1]
        if g[1] == "HCU_Request" and in_window(g[0]):
            assert not codec.check_crc(spec, bytes(g[2].data))
            assert bytes(g[2].data[1:]) == bytes(b[2].data[1:])
        else:
            assert key(g) == key(b)


def test_sensor_stuck_freezes_the_reading_in_the_window(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("sensor_stuck", "wheel_speed_fl_kmh")])
    sig = lambda es, s: [(k, codec.decode(m.arbitration_id, m.data)[s]) for k, n, m in es if n == "ESC_WheelSpeeds"]  # noqa: E731
    g, b = sig(got, "WheelSpeedFL"), sig(baseline, "WheelSpeedFL")
    inside = [v for k, v in g if in_window(k)]
    assert len(set(inside)) == 1 and len({v for k, v in b if in_window(k)}) > 1  # coast-down: speed falls
    assert [x for x in g if not in_window(x[0])] == [x for x in b if not in_window(x[0])]
    assert sig(got, "WheelSpeedFR") == sig(baseline, "WheelSpeedFR")
    assert [key(e) for e in got if e[1] != "ESC_WheelSpeeds"] == [key(e) for e in baseline if e[1] != "ESC_WheelSpeeds"]


def test_sensor_stuck_at_value_and_offset(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("sensor_stuck", "clutch2_position_mm", value=4.0),
                                   fault("sensor_offset", "engine_speed_rpm", value=100.0)])
    for (k, n, m), (_, _, mb) in zip(got, baseline):
        d, db = codec.decode(m.arbitration_id, m.data), codec.decode(mb.arbitration_id, mb.data)
        if n == "CAS_Clutch":
            assert d["Clutch2Position"] == pytest.approx(4.0 if in_window(k) else db["Clutch2Position"])
        elif n == "EMS_Engine":
            assert d["EngineSpeed"] == pytest.approx(db["EngineSpeed"] + (100.0 if in_window(k) else 0.0))
        else:
            assert bytes(m.data) == bytes(mb.data)


def test_actuator_fault_sets_the_cas_flag_and_sticks_the_position(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [fault("actuator_fault", "clutch1", stuck_at_mm=3.0)])
    for k, n, m in got:
        if n == "CAS_Clutch":
            d = codec.decode(m.arbitration_id, m.data)
            assert d["Clutch1Fault"] == (1 if in_window(k) else 0), k
            assert d["Clutch2Fault"] == 0
            if in_window(k):
                assert d["Clutch1Position"] == pytest.approx(3.0)
    before = [key(e) for e in got if e[0] * MS < START]
    assert before == [key(e) for e in baseline if e[0] * MS < START]


def test_friction_step_scales_the_true_capacity_in_the_window(codec) -> None:
    # upshift start: clutch 1 held at full stroke for the first 100 ms (no TCU yet)
    sc = load_scenario("upshift_1_2")
    f = Fault("friction_step", "clutch1", 0.020, 0.040, {"scale": 0.5})
    emu_b = Emulator(sc, codec)
    emu_f = Emulator(dataclasses.replace(sc, faults=(f,)), codec)
    for k in range(90):
        emu_b.step(k * MS)
        emu_f.step(k * MS)
        ratio = emu_f.truth.clutch1_capacity_nm / emu_b.truth.clutch1_capacity_nm
        if 20 <= k < 60:
            assert ratio == pytest.approx(0.5, rel=1e-3), k
        elif k < 20:
            assert ratio == pytest.approx(1.0, rel=1e-9), k
        else:
            assert ratio == pytest.approx(1.0, rel=1e-3), k


def test_plant_fault_hooks_called_exactly_at_window_edges(codec, coast) -> None:
    calls = []

    class Recorder:
        def __init__(self, plant):
            self._p = plant

        def __getattr__(self, name):
            attr = getattr(self._p, name)
            if name.startswith(("set_", "clear_")):
                def wrapped(*a, **kw):
                    calls.append((round(self._t * 1000), name, a))
                    return attr(*a, **kw)
                return wrapped
            return attr

        def step(self, t, u):
            self._t = t + MS
            return self._p.step(t, u)

    from plant_emulator.driveline import Plant

    faults = (fault("friction_step", "both", scale=0.8), fault("sensor_offset", "motor_speed_rpm", value=-50))
    emu = Emulator(dataclasses.replace(coast, faults=faults), codec,
                   plant_factory=lambda p, i, s: Recorder(Plant(p, i, s)))
    emu.plant._t = 0.0
    for k in range(N_MS):
        emu.step(k * MS)
    # hooks run before the step of the first / first-after millisecond (time noted = step start)
    assert calls == [
        (300, "set_friction_scale", (1, 0.8)), (300, "set_friction_scale", (2, 0.8)),
        (300, "set_sensor_fault", ("motor_speed_rpm", "offset", -50.0)),
        (500, "set_friction_scale", (1, 1.0)), (500, "set_friction_scale", (2, 1.0)),
        (500, "clear_sensor_fault", ("motor_speed_rpm",)),
    ]


def test_open_ended_fault_lasts_to_the_end(codec, coast, baseline) -> None:
    got = frames_of(codec, coast, [Fault("drop", "PLANT_Truth", START)])
    assert not [e for e in got if e[1] == "PLANT_Truth" and e[0] * MS >= START]


@pytest.mark.parametrize(
    "entry, match",
    [
        ({"kind": "explode", "target": "EMS_Engine", "start_s": 1}, "valid kinds: .*drop"),
        ({"kind": "drop", "target": "TCU_Status", "start_s": 1}, "unknown message 'TCU_Status'"),
        ({"kind": "delay", "target": "EMS_Engine", "start_s": 1}, "needs parameter 'delay_ms'"),
        ({"kind": "delay", "target": "EMS_Engine", "start_s": 1, "delay_ms": "x"}, "expects float"),
        ({"kind": "drop", "target": "EMS_Engine", "start_s": 1, "foo": 2}, "unknown parameter"),
        ({"kind": "sensor_stuck", "target": "speedo", "start_s": 1}, "wheel_speed_fl_kmh"),
        ({"kind": "friction_step", "target": "clutch3", "start_s": 1, "scale": 1}, "clutch1"),
        ({"kind": "drop", "target": "EMS_Engine"}, "lacks start_s"),
        ({"kind": "drop", "target": "EMS_Engine", "start_s": 1, "duration_s": 0}, "duration_s"),
    ],
)
def test_malformed_faults_are_clear_errors(entry, match) -> None:
    with pytest.raises(FaultError, match=match):
        Fault.from_dict(entry)


def test_vocabulary_is_extensible(codec, coast, baseline) -> None:
    """A new kind (here a payload bit flip without CRC repair) plugs in with @register."""

    @register("test_bitflip")
    class BitFlip(FaultKind):
        params = {"byte": (int, 2), "mask": (int, 0x01)}

        def on_frame(self, frame: TxFrame, t_s: float):
            if not self.targets_frame(frame):
                return None
            data = bytearray(frame.msg.data)
            data[self.p["byte"]] ^= self.p["mask"]
            frame.msg = can.Message(arbitration_id=frame.msg.arbitration_id, data=bytes(data),
                                    is_extended_id=False, dlc=frame.msg.dlc, timestamp=frame.msg.timestamp)
            return [frame]

    try:
        assert "test_bitflip" in describe_kinds()
        f = Fault.from_dict({"kind": "test_bitflip", "target": "EMS_Engine", "start_s": START,
                             "duration_s": DUR, "mask": 0x80})
        got = frames_of(codec, coast, [f])
        flipped = [g for g, b in zip(got, baseline) if key(g) != key(b)]
        assert len(flipped) == 20 and all(e[1] == "EMS_Engine" and in_window(e[0]) for e in flipped)
    finally:
        FAULT_KINDS.pop("test_bitflip")


def test_send_error_hook_defaults_to_none(codec) -> None:
    sched = FaultSchedule([fault("drop", "EMS_Engine")], codec)
    assert sched.send_error(can.Message(arbitration_id=0xB0), 0.35) is None
    assert sched.active(0.35)[0].kind == "drop" and not sched.active(0.5)
    assert not math.isinf(sched.faults[0].end_s)
    assert plantcan.EMS_ENGINE in sched.ctx.tx_messages
