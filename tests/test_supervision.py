"""Receive supervision: per-frame checks, the AUTOSAR E2E state machine, robustness."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hevcan.codec import CanCodec, E2ETransmitter
from hevcan.supervision import FrameVerdict, RxSupervisor, SmState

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
    assert sup.on_frame(0x0D0, bytes(8), 0.0, is_extended=True) is FrameVerdict.WRONG_FORMAT
    assert sup.on_frame(0x7FF0, bytes(8), 0.0, is_extended=True) is FrameVerdict.UNKNOWN_ID
    own = make_frame("TCU_ClutchCmd")
    assert sup.on_message(own, 0.0) is FrameVerdict.INTRUSION
    sup.note_sent(own.arbitration_id, own.data, 0.0)
    assert sup.on_message(own, 0.01) is FrameVerdict.ECHO
    c = sup.counters()
    assert (c.e2e_errors, c.unknown_frames, c.format_errors, c.intrusions, c.echoes) == (1, 2, 1, 1, 1)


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
def test_every_one_and_two_bit_flip_is_rejected(codec, nominal_values, bits) -> None:
    tested, rejected = _flip_rejections(codec, nominal_values, bits)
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


# ---------------------------------------------------------------------------------------------
# the 100 ms clock runs from the last good frame (docs/DESIGN.md §4.2)
# ---------------------------------------------------------------------------------------------
def _crc_valid_frame(codec, name, values, counter):
    """A CRC-valid frame of ``name`` with an explicit counter and possibly out-of-range values."""
    from e2e.p02 import e2e_p02_protect

    spec = codec.spec(name)
    msg = codec.db.get_message_by_name(name)
    data = bytearray(msg.encode({"CHECKSUM": 0, "COUNTER": counter, **values}, strict=False))
    e2e_p02_protect(data, spec.data_id_list, length=8, increment_counter=False)
    return spec.frame_id, bytes(data)


def test_swapped_pairs_keep_the_stale_clock_low_although_invalid(codec, sup, transmitter) -> None:
    """A pair swapped every 4th cycle for 2 s: the E2E_SM is INVALID most of the time (every swap
    costs 3 non-OK statuses, recovery needs 5 clean frames), yet intact frames arrive every
    cycle, so the SAFE_STATE clock never passes one cycle and a half; the old definition
    (time since the last VALID instant) would have passed 100 ms."""
    from tcu_service import carstate

    name = "TSS_Shafts"
    values = {"InputShaft1Speed": 3000.0, "InputShaft2Speed": 1720.0, "Shaft1Gear": 1, "Shaft2Gear": 0}
    for k in range(10):
        sup.on_message(transmitter.frame(name, values), k * CYCLE)
        sup.tick(k * CYCLE + 0.005)
    held = None
    states, worst, last_valid = [], 0.0, 0.0
    for k in range(10, 210):
        t = k * CYCLE
        f = transmitter.frame(name, values)
        if k % 4 == 0:
            held = f  # delivered after the next one
        else:
            sup.on_message(f, t)
            if held is not None:
                sup.on_message(held, t)
                held = None
        sup.tick(t + 0.005)
        st = sup.status(name)
        states.append(st.state)
        if st.valid:
            last_valid = t + 0.005
        v = carstate.validity(st, t + 0.005, None)
        worst = max(worst, v.stale_s)
        assert v.stale_s == pytest.approx(st.invalid_for_s(t + 0.005))
    assert states.count(SmState.INVALID) > 150
    assert worst <= 0.015 + 1e-9
    assert 2.1 - last_valid > 0.1  # what the old "since the last VALID instant" clock would say
    assert sup.status(name).good_time_s == pytest.approx(2.09)


@pytest.mark.parametrize("kind", ["crc", "frozen", "length", "dlc", "range_wrong_sequence", "silence"])
def test_bad_frames_do_not_refresh_the_stale_clock(codec, sup, make_frame, kind) -> None:
    """After 10 good cycles of EMS_Engine, 15 cycles of one kind of bad frame (or none): the clock
    keeps running from the last good frame (0.09 s) and passes 100 ms at 0.19 s."""
    from tcu_service import carstate

    name = "EMS_Engine"
    _run_cycles(sup, make_frame, name, 10)
    last = make_frame(name)  # counter 10, never delivered: used to build the bad frames
    for k in range(10, 25):
        t = k * CYCLE
        if kind == "crc":
            f = make_frame(name)
            f.data[4] ^= 0x01
            assert sup.on_message(f, t) is FrameVerdict.CRC_ERROR
        elif kind == "frozen":
            assert sup.on_message(last, t) in (FrameVerdict.REPEATED, FrameVerdict.OK)
        elif kind == "length":
            f = make_frame(name)
            assert sup.on_frame(f.arbitration_id, bytes(f.data[:7]), t, dlc=7) is FrameVerdict.LENGTH_ERROR
        elif kind == "dlc":
            f = make_frame(name)
            assert sup.on_frame(f.arbitration_id, bytes(f.data), t, dlc=7) is FrameVerdict.LENGTH_ERROR
        elif kind == "range_wrong_sequence":  # CRC-valid, counter jumps by 2, a signal out of range
            fid, data = _crc_valid_frame(codec, name, {"EngineSpeed": 9000.0, "EngineTorqueActual": 0.0},
                                         (2 * k) % 16)
            assert sup.on_frame(fid, data, t, dlc=8) is FrameVerdict.WRONG_SEQUENCE
        sup.tick(t + 0.005)
    st = sup.status(name)
    if kind == "frozen":  # the first copy of the undelivered frame was OK (counter 10)
        assert st.good_time_s == pytest.approx(0.10)
        assert st.invalid_for_s(0.2 + 0.005) == pytest.approx(0.105)
    else:
        assert st.good_time_s == pytest.approx(0.09)
        assert st.invalid_for_s(0.195) == pytest.approx(0.105)
    assert not st.valid
    v = carstate.validity(st, 0.245, None)
    assert not v.valid and v.ever_valid and v.stale_s >= 0.1


def test_wrong_sequence_frames_in_range_refresh_the_clock_but_publish_nothing(codec, sup, make_frame) -> None:
    """Counter always +2 (CRC valid, in range): WRONGSEQUENCE → INVALID, never used, but *good*:
    the 100 ms clock does not run (documented consequence of the decision; FaultE2E stays)."""
    name = "EMS_Engine"
    _run_cycles(sup, make_frame, name, 10)
    before = sup.status(name).values
    for k in range(10, 30):
        fid, data = _crc_valid_frame(codec, name, {"EngineSpeed": 1234.0, "EngineTorqueActual": 5.0}, (2 * k) % 16)
        assert sup.on_frame(fid, data, k * CYCLE, dlc=8) is FrameVerdict.WRONG_SEQUENCE
        sup.tick(k * CYCLE + 0.005)
    st = sup.status(name)
    assert st.state is SmState.INVALID and st.values == before
    assert st.rx_time_s == pytest.approx(0.09) and st.good_time_s == pytest.approx(0.29)
    assert st.invalid_for_s(0.295) == pytest.approx(0.005)


def test_never_received_is_infinitely_stale(sup) -> None:
    st = sup.status("HCU_Request")
    assert st.good_time_s is None and st.invalid_for_s(5.0) == float("inf")


# ---------------------------------------------------------------------------------------------
# boundaries that mutation testing found untested (docs/SAFETY.md §6)
# ---------------------------------------------------------------------------------------------
def test_e2e_sm_init_tolerates_exactly_one_error() -> None:
    """MaxErrInit = 1: OK, ERROR keeps INIT (1 error is allowed, 1 OK < MinOkInit), the next OK
    makes it VALID; a second ERROR in the window makes it INVALID."""
    from hevcan.supervision import E2EProfileStatus as S
    from hevcan.supervision import E2ESmConfig, E2EStateMachine

    sm = E2EStateMachine(E2ESmConfig())
    assert sm.check(S.OK) is SmState.INIT
    assert sm.check(S.ERROR) is SmState.INIT
    assert sm.check(S.OK) is SmState.VALID
    sm = E2EStateMachine(E2ESmConfig())
    assert [sm.check(s) for s in (S.OK, S.ERROR, S.ERROR)] == [SmState.INIT, SmState.INIT, SmState.INVALID]


def test_dlc_field_disagreeing_with_the_data_length_is_rejected(sup, make_frame) -> None:
    f = make_frame("MCU_Motor")
    assert len(f.data) == 8
    for dlc in (0, 7, 15):
        assert sup.on_frame(f.arbitration_id, bytes(f.data), 0.0, dlc=dlc) is FrameVerdict.LENGTH_ERROR
    assert sup.status("MCU_Motor").values is None
    assert sup.on_frame(f.arbitration_id, bytes(f.data), 0.0, dlc=8) is FrameVerdict.OK
    assert sup.on_frame(f.arbitration_id, bytes(make_frame("MCU_Motor").data), 0.01) is FrameVerdict.OK  # no DLC given


@pytest.mark.parametrize("end", ["minimum", "maximum"])
def test_signals_exactly_at_their_dbc_limits_are_accepted(codec, transmitter, end) -> None:
    """Every signal of every RX message at exactly its DBC minimum (maximum) passes the range check."""
    for name in RX:
        spec = codec.spec(name)
        sup = RxSupervisor(codec, RX)
        values = {s.name: getattr(s, end) for s in spec.signals}
        for k in range(2):
            f = transmitter.frame(name, values)
            assert sup.on_message(f, k * CYCLE) is FrameVerdict.OK, (name, end)
        got = sup.status(name).values
        for s in spec.signals:
            assert got[s.name] == pytest.approx(getattr(s, end)), (name, s.name)


def test_counters_and_frame_counts_are_exact(codec, sup, make_frame) -> None:
    """A scripted sequence with known outcomes: every counter and per-verdict count exactly."""
    name = "TSS_Shafts"
    _run_cycles(sup, make_frame, name, 5)  # 5 OK, VALID
    make_frame(name)  # one counter value skipped
    assert sup.on_message(make_frame(name), 0.05) is FrameVerdict.WRONG_SEQUENCE
    sup.tick(0.055)
    bad = make_frame(name)
    bad.data[3] ^= 0x01
    assert sup.on_message(bad, 0.06) is FrameVerdict.CRC_ERROR
    sup.tick(0.065)
    _run_cycles(sup, make_frame, name, 3, t0=0.07, skip=range(3))  # 3 missing → INVALID (timeout)
    assert sup.status(name).state is SmState.INVALID
    _run_cycles(sup, make_frame, name, 2, t0=0.10, skip=range(2))  # still missing: no new transition
    assert sup.frame_counts(name) == {FrameVerdict.OK: 5, FrameVerdict.WRONG_SEQUENCE: 1, FrameVerdict.CRC_ERROR: 1}
    c = sup.counters()
    assert (c.e2e_errors, c.sequence_errors, c.unknown_frames, c.intrusions, c.echoes) == (1, 1, 0, 0, 0)
    assert (c.timeouts, c.invalid_events) == (1, 1)
    assert sup.last_intrusion_time_s is None and sup.last_intrusion_id is None


def test_echo_is_recognised_for_the_window_after_its_send_and_no_longer(codec, make_frame) -> None:
    sup = RxSupervisor(codec, RX, own_tx_ids=codec.ids_sent_by("TCU"))
    window = sup.echo_window_s
    sent = [make_frame("TCU_ClutchCmd", Clutch1PositionTarget=float(k)) for k in range(12)]
    for k, f in enumerate(sent):  # one frame a cycle: 12 cycles, more than the window holds
        sup.note_sent(f.arbitration_id, f.data, k * CYCLE)
    t_last = (len(sent) - 1) * CYCLE
    # read when the last one was sent: every frame sent within the window is its own echo ...
    fresh = [f for k, f in enumerate(sent) if t_last - k * CYCLE <= window]
    assert len(fresh) == round(window / CYCLE) + 1
    assert [sup.on_message(f, t_last) for f in fresh] == [FrameVerdict.ECHO] * len(fresh)
    # ... one sent longer ago is a replay: an intrusion, although these very bytes were sent
    assert sup.on_message(sent[0], t_last) is FrameVerdict.INTRUSION
    assert sup.last_intrusion_id == sent[0].arbitration_id
    # a sent frame's echo read later than the window after its send is no longer one either
    assert sup.on_message(sent[-1], t_last + window + CYCLE) is FrameVerdict.INTRUSION
    assert (sup.counters().echoes, sup.counters().intrusions) == (len(fresh), 2)


def test_echo_memory_is_bounded_and_forgets_frames_older_than_the_window(codec, make_frame) -> None:
    sup = RxSupervisor(codec, RX, own_tx_ids=codec.ids_sent_by("TCU"))
    frame_id = codec.spec("TCU_ClutchCmd").frame_id
    for k in range(1000):
        f = make_frame("TCU_ClutchCmd", Clutch1PositionTarget=float(k % 10))
        sup.note_sent(f.arbitration_id, f.data, k * CYCLE)
    assert len(sup._echoes[frame_id]) == round(sup.echo_window_s / CYCLE) + 1
    for k in range(5):  # a burst at one instant (no cycle time known): the count bound holds
        sup.note_sent(frame_id, bytes([k]) * 8, 20.0)
    assert len(sup._echoes[frame_id]) == 5


def test_forged_frame_with_an_own_id_is_an_intrusion_among_echoes(codec, make_frame) -> None:
    sup = RxSupervisor(codec, RX, own_tx_ids=codec.ids_sent_by("TCU"))
    for k in range(6):
        f = make_frame("TCU_ClutchCmd", Clutch1PositionTarget=1.0)
        sup.note_sent(f.arbitration_id, f.data, k * CYCLE)
    forged = make_frame("TCU_ClutchCmd", Clutch1PositionTarget=7.0)  # valid E2E, never sent
    assert sup.on_message(forged, 6 * CYCLE) is FrameVerdict.INTRUSION
    assert sup.on_frame(0x110, bytes(8), 6 * CYCLE, dlc=8) is FrameVerdict.INTRUSION


def test_all_valid_needs_every_message_valid(sup, make_frame) -> None:
    assert not sup.all_valid()
    for k in range(2):
        for name in RX[:-1]:
            sup.on_message(make_frame(name), k * CYCLE)
        sup.tick(k * CYCLE + 0.005)
    assert not sup.all_valid()  # TSS_Shafts never received
    for k in range(2):
        sup.on_message(make_frame(RX[-1]), (2 + k) * CYCLE)
        for name in RX[:-1]:
            sup.on_message(make_frame(name), (2 + k) * CYCLE)
        sup.tick((2 + k) * CYCLE + 0.005)
    assert sup.all_valid()
    for k in range(4, 8):  # TSS_Shafts silent: INVALID with its last values still held
        for name in RX[:-1]:
            sup.on_message(make_frame(name), k * CYCLE)
        sup.tick(k * CYCLE + 0.005)
    assert sup.status(RX[-1]).values is not None and not sup.status(RX[-1]).valid
    assert not sup.all_valid()


def test_invalid_events_count_init_to_invalid_but_not_init_to_init(sup, make_frame) -> None:
    name = "CAS_Clutch"
    sup.on_message(make_frame(name), 0.0)
    bad = make_frame(name)
    bad.data[2] ^= 0x01
    assert sup.on_message(bad, 0.01) is FrameVerdict.CRC_ERROR
    assert sup.status(name).state is SmState.INIT
    assert sup.counters().invalid_events == 0  # INIT → INIT is no transition into INVALID
    bad2 = make_frame(name)
    bad2.data[2] ^= 0x01
    sup.on_message(bad2, 0.02)
    assert sup.status(name).state is SmState.INVALID
    assert sup.counters().invalid_events == 1 and sup.counters().timeouts == 0


def test_undecodable_wrong_sequence_frame_is_not_good(codec, sup, make_frame, monkeypatch) -> None:
    """A CRC-valid frame cantools cannot decode never refreshes the 100 ms clock, in sequence or not."""
    name = "EMS_Engine"
    _run_cycles(sup, make_frame, name, 3)
    make_frame(name)  # skipped counter: the next frame is WRONGSEQUENCE
    jumped = make_frame(name)

    def boom(*a, **k):
        raise ValueError("undecodable")

    monkeypatch.setattr(codec, "decode", boom)
    monkeypatch.setattr(codec, "decode_checked", boom)  # the supervisor decodes and range-checks in one call
    assert sup.on_message(jumped, 0.03) is FrameVerdict.WRONG_SEQUENCE
    assert sup.on_message(make_frame(name), 0.04) is FrameVerdict.RANGE_ERROR
    monkeypatch.undo()
    assert sup.status(name).good_time_s == pytest.approx(0.02)


def test_tcu_reading_its_first_echoes_five_cycles_late_stays_out_of_safe_state(codec, make_frame) -> None:
    """The start-up race over ``udp_multicast``: the receive path runs behind, so the TCU sends
    6 rounds of its frames before it reads the loop-back of its first round. Those are echoes;
    a frame with an own ID and bytes the TCU never sent is still an intrusion → SAFE_STATE."""
    from tcu_service.node import TcuNode

    node = TcuNode(codec)
    rounds = [node.step(k * CYCLE) for k in range(6)]
    assert all(rounds)
    t_read = 6 * CYCLE
    for frames in rounds:  # every echo read once the 6th round is out: ≥ 5 cycles late for the 1st
        assert [node.on_message(f, t_read) for f in frames] == [FrameVerdict.ECHO] * len(frames)
    assert not node.ladder.safe_state
    forged = make_frame("TCU_ClutchCmd", Clutch1PositionTarget=7.0)
    assert all(forged.data != f.data for r in rounds for f in r)
    assert node.on_message(forged, t_read) is FrameVerdict.INTRUSION
    assert node.ladder.safe_state and "intrusion" in node.ladder.safe_reason
