"""AUTOSAR E2E Profile 22 known answers (docs/DESIGN.md §4.1), codec round trips and encode errors."""

from __future__ import annotations

import itertools

import pytest
from e2e.crc import calculate_crc8_h2f
from e2e.p02 import e2e_p02_protect

from hevcan.codec import CanCodec, E2ETransmitter, EncodeRangeError


def _p2_crc(data: bytes, data_id_list: bytes) -> int:
    buf = bytearray(data)
    e2e_p02_protect(buf, data_id_list, length=len(buf), increment_counter=False)
    return buf[0]


def test_crc8h2f_check_value() -> None:
    assert calculate_crc8_h2f(b"123456789") == 0xDF


@pytest.mark.parametrize(
    ("data", "data_id_list", "expected"),
    [
        (bytes([0, 1, 0, 0, 0, 0, 0, 0]), bytes(16), 0x45),
        (bytes([0, 2, 2, 3, 4, 5, 6, 7]), bytes(range(16)), 0xBC),
        (bytes([0, 1, 0, 0, 0, 0, 0, 0]), bytes(range(1, 17)), 0x1B),
    ],
)
def test_profile2_known_answers(data: bytes, data_id_list: bytes, expected: int) -> None:
    assert _p2_crc(data, data_id_list) == expected


def test_profile2_is_crc_over_payload_then_data_id() -> None:
    """Independent check of the algorithm: CRC8H2F(bytes 1..7 + DataIDList[counter])."""
    ids = bytes(range(0x40, 0x50))
    for counter in range(16):
        data = bytes([0, counter, 9, 8, 7, 6, 5, 4])
        assert _p2_crc(data, ids) == calculate_crc8_h2f(data[1:] + bytes([ids[counter]]))


def test_round_trip_every_message(codec: CanCodec, nominal_values) -> None:
    tx = E2ETransmitter(codec)
    for spec in codec.specs:
        for counter in range(17):
            msg = tx.frame(spec.name, nominal_values[spec.name])
            assert msg.arbitration_id == spec.frame_id and msg.dlc == 8
            assert codec.check_crc(spec, msg.data)
            if spec.protected:
                assert codec.counter_of(msg.data) == counter % 16
            decoded = codec.decode(spec.frame_id, msg.data)
            for key, value in nominal_values[spec.name].items():
                assert decoded[key] == pytest.approx(value)


def test_encode_out_of_range_names_message_signal_value(codec: CanCodec, nominal_values) -> None:
    values = dict(nominal_values["ESC_WheelSpeeds"], WheelSpeedRR=251.0)
    with pytest.raises(EncodeRangeError, match=r"ESC_WheelSpeeds\.WheelSpeedRR = 251\.0.*\[0, 250\]"):
        codec.encode("ESC_WheelSpeeds", values)
    with pytest.raises(EncodeRangeError, match="missing signals"):
        codec.encode("ESC_WheelSpeeds", {"WheelSpeedFL": 1.0})
    with pytest.raises(EncodeRangeError, match="nan"):
        codec.encode("ESC_WheelSpeeds", dict(values, WheelSpeedRR=float("nan")))


def test_counter_advances_per_message(codec: CanCodec, nominal_values) -> None:
    tx = E2ETransmitter(codec)
    counters = [codec.counter_of(tx.frame("EMS_Engine", nominal_values["EMS_Engine"]).data) for _ in range(20)]
    assert counters == [i % 16 for i in range(20)]
    assert codec.counter_of(tx.frame("MCU_Motor", nominal_values["MCU_Motor"]).data) == 0


def test_data_id_lists_protect_against_masquerading(codec: CanCodec, nominal_values) -> None:
    """A frame of one message does not pass the CRC of another (distinct DataIDLists)."""
    tx = E2ETransmitter(codec)
    protected = [s for s in codec.specs if s.protected]
    for a, b in itertools.permutations(protected, 2):
        frame = tx.frame(a.name, nominal_values[a.name])
        assert not codec.check_crc(b, frame.data) or a.data_id_list[codec.counter_of(frame.data)] == b.data_id_list[codec.counter_of(frame.data)]


def test_fast_layout_is_byte_identical_to_cantools(codec: CanCodec) -> None:
    """The shift-and-mask packer gives exactly cantools' bytes and values for every message."""
    import random

    rng = random.Random(7)
    for spec in codec.specs:
        message = codec.db.get_message_by_name(spec.name)
        for _ in range(300):
            values = {}
            for sig in message.signals:
                raw = rng.randint(0, (1 << sig.length) - 1)
                if sig.is_signed and raw >= 1 << (sig.length - 1):
                    raw -= 1 << sig.length
                values[sig.name] = sig.conversion.raw_to_scaled(raw, False)
            data = bytes(codec._layouts[spec.name].encode(values))
            assert data == codec.encode_reference(spec.name, values), spec.name
            assert codec.decode(spec.frame_id, data) == message.decode(data, decode_choices=False), spec.name
            payload = {k: v for k, v in values.items() if k not in ("CHECKSUM", "COUNTER")}
            if all(s.minimum <= payload[s.name] <= s.maximum for s in spec.signals):
                framed = codec.encode(spec.name, payload, counter=3)
                expected = bytearray(codec.encode_reference(spec.name, dict(payload, CHECKSUM=0, COUNTER=3)))
                assert framed[1:] == bytes(expected[1:])


def test_decode_checked_is_decode_plus_the_dbc_range_check(codec: CanCodec) -> None:
    """The generated unpacker with the range check inlined: None exactly when a signal outside the
    E2E header is outside its DBC range, else the same values as ``decode``."""
    import random

    rng = random.Random(11)
    seen_none = seen_ok = 0
    for spec in codec.specs:
        for _ in range(300):
            data = rng.randbytes(spec.length)
            values = codec.decode(spec.frame_id, data)
            in_range = all(s.minimum <= values[s.name] <= s.maximum for s in spec.signals)
            got = codec.decode_checked(spec.frame_id, data)
            if in_range:
                assert got == values, spec.name
                seen_ok += 1
            else:
                assert got is None, spec.name
                seen_none += 1
    assert seen_ok > 100 and seen_none > 100


def test_frames_deep_copy_to_plain_equal_payloads_on_a_virtual_bus(codec: CanCodec, nominal_values) -> None:
    """A transmitted frame's payload is a bytearray whose deep copy (what python-can's ``virtual``
    bus makes for each receiver) is a plain bytearray with the same bytes; the sender's frame
    keeps its own payload."""
    import copy
    import uuid

    import can

    from hevcan.codec import FrameData

    tx = E2ETransmitter(codec)
    name = "TCU_ClutchCmd"
    msg = tx.frame(name, nominal_values[name], 0.5)
    assert isinstance(msg.data, bytearray) and isinstance(msg.data, FrameData)
    dup = copy.deepcopy(msg.data)
    assert type(dup) is bytearray and dup == msg.data and dup is not msg.data
    channel = f"test_{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as sender, \
            can.Bus(interface="virtual", channel=channel) as receiver:
        sender.send(msg)
        got = receiver.recv(timeout=1.0)
    assert got is not None and type(got.data) is bytearray
    assert bytes(got.data) == bytes(msg.data) == codec.encode(name, nominal_values[name], 0)
    got.data[2] ^= 0xFF  # the receiver's copy is its own
    assert bytes(msg.data) == codec.encode(name, nominal_values[name], 0)


def test_frames_deep_copy_like_python_can(codec: CanCodec, nominal_values) -> None:
    """A transmitted frame's deep copy (made slot by slot) equals what python-can's own
    ``Message.__deepcopy__`` makes, attribute for attribute: a plain ``can.Message`` with its own
    payload; frames it does not cover (another channel type, a remote frame) take python-can's."""
    import copy
    import uuid

    import can

    from hevcan.codec import FrameMessage

    slots = [s for s in can.Message.__slots__ if s != "__weakref__"]
    tx = E2ETransmitter(codec)
    for name in ("TCU_ClutchCmd", "TCU_Status", "EMS_Engine"):
        msg = tx.frame(name, nominal_values[name], 0.25)
        assert isinstance(msg, FrameMessage) and isinstance(msg, can.Message)
        for channel in (None, "vcan0", 3, ("a", 1)):
            msg.channel = channel
            mine = copy.deepcopy(msg)
            ref = can.Message.__deepcopy__(msg, {})
            assert type(mine) is can.Message and type(ref) is can.Message
            assert {s: getattr(mine, s) for s in slots} == {s: getattr(ref, s) for s in slots}
            assert type(mine.data) is bytearray and mine.data is not msg.data
            assert mine.equals(msg, timestamp_delta=0.0)
        msg.channel = None
    remote = tx.frame("TCU_ClutchCmd", nominal_values["TCU_ClutchCmd"], 0.5)
    remote.is_remote_frame = True
    dup = copy.deepcopy(remote)
    assert dup.is_remote_frame and len(dup.data) == 0  # python-can's constructor empties it
    channel = f"test_{uuid.uuid4().hex}"
    msg = tx.frame("TCU_ClutchCmd", nominal_values["TCU_ClutchCmd"], 0.75)
    with can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as sender, \
            can.Bus(interface="virtual", channel=channel) as receiver:
        sender.send(msg)
        got = receiver.recv(timeout=1.0)
    assert got is not None and type(got) is can.Message
    assert got.equals(msg, timestamp_delta=0.0, check_channel=False) and got.channel == channel
