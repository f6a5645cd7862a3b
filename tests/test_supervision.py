"""Receive supervision: per-frame checks, the AUTOSAR E2E state machine, robustness."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcu_service.codec import CanCodec, E2ETransmitter
from tcu_service.supervision import FrameVerdict, RxSupervisor, SmState

RX = ["HCU_Request", "EMS_Engine", "MCU_Motor", "ESC_WheelSpeeds", "CAS_Clutch", "TSS_Shafts"]
CYCLE = 0.010


@pytest.fixture
def sup(codec: CanCodec) -> RxSupervisor:
    return RxSupervisor(codec, RX, own_tx_ids=codec.ids_sent_by("TCU"))


def _run_cycles(sup, make_frame, name, n, t0=0.0, skip=()):
    """Send ``n`` cycles of ``name`` (skipping cycle indices in ``skip``) and tick each cycle."""
    t = t0
    states = []
    for k in range(n):
        t = t0 + k * CYCLE
        if k not in skip:
            sup.on_message(make_frame(name), t)
        sup.tick(t + 0.005)
        states.append(sup.status(name).state)
    return states, t


def test_becomes_valid_after_two_good_frames(sup, make_frame) -> None:
    states, _ = _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 3)
    assert states == [SmState.INIT, SmState.VALID, SmState.VALID]
    status = sup.status("ESC_WheelSpeeds")
    assert status.valid and status.values["WheelSpeedFL"] == pytest.approx(21.0)
    assert status.rx_time_s == pytest.approx(0.02)


@pytest.mark.parametrize(("missing", "expected"), [(1, SmState.VALID), (2, SmState.VALID), (3, SmState.INVALID)])
def test_consecutive_missing_frames(sup, make_frame, missing, expected) -> None:
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 10)
    states, _ = _run_cycles(sup, make_frame, "ESC_WheelSpeeds", missing, t0=0.1, skip=range(missing))
    assert states[-1] is expected
    assert all(s is SmState.VALID for s in states[:-1])


def test_repeated_counter_three_times_is_invalid(codec, sup, make_frame) -> None:
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 10)
    frame = make_frame("ESC_WheelSpeeds")
    sup.on_message(frame, 0.1)
    sup.tick(0.105)
    verdicts = []
    for k in range(3):
        verdicts.append(sup.on_message(frame, 0.11 + k * CYCLE))
        sup.tick(0.115 + k * CYCLE)
    assert verdicts == [FrameVerdict.REPEATED] * 3
    assert sup.status("ESC_WheelSpeeds").state is SmState.INVALID


def test_counter_jump_is_wrong_sequence_and_not_used(codec, sup, make_frame, transmitter) -> None:
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 10)
    before = sup.status("ESC_WheelSpeeds").values
    make_frame("ESC_WheelSpeeds")  # built but never delivered: the counter skips one value
    jumped = make_frame("ESC_WheelSpeeds", WheelSpeedFL=55.0)
    assert sup.on_message(jumped, 0.2) is FrameVerdict.WRONG_SEQUENCE
    assert sup.status("ESC_WheelSpeeds").values == before
    assert sup.on_message(make_frame("ESC_WheelSpeeds", WheelSpeedFL=56.0), 0.21) is FrameVerdict.OK
    assert sup.status("ESC_WheelSpeeds").values["WheelSpeedFL"] == pytest.approx(56.0)


def test_recovery_after_exactly_five_good_frames(sup, make_frame) -> None:
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 10)
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 3, t0=0.1, skip=range(3))
    assert sup.status("ESC_WheelSpeeds").state is SmState.INVALID
    states, _ = _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 5, t0=0.13)
    assert states == [SmState.INVALID] * 4 + [SmState.VALID]


def test_two_crc_errors_in_window_invalidate(sup, make_frame) -> None:
    _run_cycles(sup, make_frame, "CAS_Clutch", 10)
    good_values = sup.status("CAS_Clutch").values
    for k in range(2):
        frame = make_frame("CAS_Clutch", Clutch1Position=3.0)
        frame.data[0] ^= 0xFF
        assert sup.on_message(frame, 0.1 + k * CYCLE) is FrameVerdict.CRC_ERROR
        sup.tick(0.105 + k * CYCLE)
    status = sup.status("CAS_Clutch")
    assert status.state is SmState.INVALID
    assert status.values == good_values  # invalid frames never overwrite the last valid value
    assert sup.counters().e2e_errors == 2


def test_single_crc_error_keeps_valid(sup, make_frame) -> None:
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 10)
    frame = make_frame("ESC_WheelSpeeds")
    frame.data[3] ^= 0x10
    assert sup.on_message(frame, 0.1) is FrameVerdict.CRC_ERROR
    sup.tick(0.105)
    # the next frame is 2 counts ahead of the last CRC-valid one: WRONGSEQUENCE (MaxDeltaCounter=1)
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 5, t0=0.11)
    assert sup.status("ESC_WheelSpeeds").state is SmState.VALID
    assert sup.counters().e2e_errors == 1


def test_range_max_plus_one_lsb_rejected(codec, sup, transmitter) -> None:
    spec = codec.spec("CAS_Clutch")
    msg = codec.db.get_message_by_name("CAS_Clutch")
    sig = msg.get_signal_by_name("Clutch1Position")
    over = sig.maximum + sig.scale
    assert over <= sig.scale * (2**sig.length - 1)  # representable in the bits, just above the range
    data = bytearray(msg.encode({"CHECKSUM": 0, "COUNTER": 0, "Clutch1Position": over, "Clutch2Position": 0.0,
                                 "Clutch1Fault": 0, "Clutch2Fault": 0}, strict=False))
    from e2e.p02 import e2e_p02_protect
    e2e_p02_protect(data, spec.data_id_list, length=8, increment_counter=False)
    assert codec.check_crc(spec, bytes(data))
    assert sup.on_frame(spec.frame_id, bytes(data), 0.0, dlc=8) is FrameVerdict.RANGE_ERROR
    assert sup.status("CAS_Clutch").values is None


def test_length_unknown_and_intrusion(codec, sup, make_frame) -> None:
    frame = make_frame("EMS_Engine")
    assert sup.on_frame(frame.arbitration_id, frame.data[:7], 0.0, dlc=7) is FrameVerdict.LENGTH_ERROR
    assert sup.on_frame(0x555, bytes(8), 0.0) is FrameVerdict.UNKNOWN_ID
    assert sup.on_frame(0x0D0, bytes(8), 0.0, is_extended=True) is FrameVerdict.UNKNOWN_ID
    own = make_frame("TCU_ClutchCmd")
    assert sup.on_message(own, 0.0) is FrameVerdict.INTRUSION
    sup.note_sent(own.arbitration_id, own.data)
    assert sup.on_message(own, 0.01) is FrameVerdict.ECHO
    c = sup.counters()
    assert (c.e2e_errors, c.unknown_frames, c.intrusions, c.echoes) == (1, 2, 1, 1)


def test_timeout_counter_and_invalid_duration(sup, make_frame) -> None:
    _run_cycles(sup, make_frame, "TSS_Shafts", 10)
    assert sup.status("TSS_Shafts").invalid_for_s(0.1) == 0.0
    _, t = _run_cycles(sup, make_frame, "TSS_Shafts", 12, t0=0.1, skip=range(12))
    status = sup.status("TSS_Shafts")
    assert status.state is SmState.INVALID
    assert status.invalid_for_s(t + 0.005) == pytest.approx(t + 0.005 - 0.09)  # since the last good frame
    assert sup.counters().timeouts == 1


def _flip_rejections(codec: CanCodec, nominal_values, bits: int) -> tuple[int, int]:
    tested = rejected = 0
    for spec in codec.specs:
        if not spec.protected:
            continue
        sup = RxSupervisor(codec, [spec.name])
        rx = sup._rx[spec.frame_id]
        tx = E2ETransmitter(codec)
        for counter in range(16):
            good = tx.frame(spec.name, nominal_values[spec.name]).data
            for positions in itertools.combinations(range(64), bits):
                data = bytearray(good)
                for p in positions:
                    data[p // 8] ^= 1 << (p % 8)
                rx.last_counter = (counter - 1) % 16
                verdict = sup.on_frame(spec.frame_id, bytes(data), 0.0, dlc=8)
                tested += 1
                rejected += verdict is not FrameVerdict.OK
    return tested, rejected


@pytest.mark.parametrize("bits", [1, 2])
def test_every_one_and_two_bit_flip_is_rejected(codec, nominal_values, bits, capsys) -> None:
    tested, rejected = _flip_rejections(codec, nominal_values, bits)
    with capsys.disabled():
        print(f"\n{bits}-bit flips: {tested} frames tested, {rejected} rejected")
    assert tested == 11 * 16 * (64 if bits == 1 else 64 * 63 // 2)
    assert rejected == tested


@settings(max_examples=300, deadline=None)
@given(
    frame_id=st.integers(min_value=0, max_value=0x7FF) | st.sampled_from([0x0A0, 0x0B0, 0x0C0, 0x0D0, 0x0E0, 0x0F0, 0x110]),
    data=st.binary(min_size=0, max_size=64),
    dlc=st.integers(min_value=0, max_value=64),
    t=st.floats(allow_nan=False, allow_infinity=False, min_value=-1e9, max_value=1e9),
)
def test_any_payload_never_raises(codec, frame_id, data, dlc, t) -> None:
    sup = RxSupervisor(codec, RX, own_tx_ids=codec.ids_sent_by("TCU"))
    verdict = sup.on_frame(frame_id, data, t, dlc=dlc)
    assert isinstance(verdict, FrameVerdict)
    sup.tick(t)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0x0A0, 0x0B0, 0x0C0, 0x0D0, 0x0E0, 0x0F0]), st.binary(min_size=8, max_size=8)), max_size=50))
def test_random_byte_sequences_never_raise_and_never_validate(codec, frames) -> None:
    sup = RxSupervisor(codec, RX)
    for k, (fid, data) in enumerate(frames):
        sup.on_frame(fid, data, k * 0.001, dlc=8)
        if k % 10 == 9:
            sup.tick(k * 0.001)
    # random bytes pass the 8-bit CRC with p = 1/256; a message can only become VALID with two
    # consecutive-counter CRC-valid frames in range, so with ≤ 50 random frames this stays rare:
    assert sum(1 for s in sup.statuses().values() if s.valid) <= 1


def test_frame_just_after_the_tick_is_not_missing(sup, make_frame) -> None:
    """A sender in phase with our tick: frames alternate just before / just after it (jitter).
    No NONEWDATA is fed, so recovery from INVALID after 5 good frames still works."""
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 10)
    _run_cycles(sup, make_frame, "ESC_WheelSpeeds", 3, t0=0.1, skip=range(3))
    assert sup.status("ESC_WheelSpeeds").state is SmState.INVALID
    states = []
    for k in range(6):
        tick = 0.14 + k * CYCLE
        sup.on_message(make_frame("ESC_WheelSpeeds"), tick + (0.0005 if k % 2 else -0.0005))
        sup.tick(tick)
        states.append(sup.status("ESC_WheelSpeeds").state)
    assert states[-1] is SmState.VALID
    assert sup._by_name["ESC_WheelSpeeds"].missing_cycles == 3  # only the three real gaps
