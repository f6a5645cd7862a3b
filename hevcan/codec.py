"""CAN codec: DBC encoding/decoding (cantools) with AUTOSAR E2E Profile 22 protection.

The DBC (``dbc/hev_dct.dbc``, shipped as ``hevcan.dbc``) is the single source of frame IDs,
lengths, scales, ranges, cycle times and E2E DataIDLists. This module knows *no* signal names
except the two E2E header signals ``CHECKSUM`` (bits 0|8) and ``COUNTER`` (bits 8|4) that every
protected message carries (opendbc / VW MQB ``Getriebe_11`` layout).

E2E Profile 22 on classic CAN is the Profile 2 algorithm (docs/DESIGN.md §4.1): CRC8H2F (poly 0x2F,
init/xor 0xFF) over bytes 1..7 followed by ``DataIDList[counter]``. The CRC itself comes from
the ``autosar-e2e`` package (C implementation); the counter handling and the receive state
machine are ours (``hevcan.supervision``).

Diagnostic messages (DBC message attribute ``DiagRequest`` or ``DiagResponse`` = ``Yes``: the UDS
request/response IDs) are raw ISO-TP frames: no signals, no E2E, no cycle time. They are kept out
of the signal matrix (``specs``, ``names_sent_by``, ``spec``) and listed in ``diagnostic_specs``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.can import Database, Message
from e2e.p02 import e2e_p02_check, e2e_p02_protect

from hevcan.dbc import dbc_path
from hevcan.errors import DbcError, EncodeRangeError

CHECKSUM_SIGNAL = "CHECKSUM"
COUNTER_SIGNAL = "COUNTER"
COUNTER_MODULO = 16
E2E_ATTRIBUTE = "E2E_DataIDList"
CYCLE_TIME_ATTRIBUTE = "GenMsgCycleTime"
START_DELAY_ATTRIBUTE = "GenMsgStartDelayTime"
DIAG_REQUEST_ATTRIBUTE = "DiagRequest"
DIAG_RESPONSE_ATTRIBUTE = "DiagResponse"
E2E_SIGNALS = frozenset({CHECKSUM_SIGNAL, COUNTER_SIGNAL})


@dataclass(frozen=True)
class SignalSpec:
    """Range of one decoded signal (physical units), used for the receive-side range check."""

    name: str
    minimum: float
    maximum: float
    unit: str


@dataclass(frozen=True)
class MessageSpec:
    """What the codec needs to know about one DBC message."""

    name: str
    frame_id: int
    length: int
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    cycle_time_s: float
    start_delay_s: float
    data_id_list: bytes | None  # 16 bytes, or None for unprotected messages (PLANT_Truth)
    signals: tuple[SignalSpec, ...]  # payload signals, E2E header excluded
    #: frame format from the DBC: 29-bit identifier / CAN FD frame (both False here: classical
    #: 11-bit frames); a received frame in another format is not this message
    is_extended: bool = False
    is_fd: bool = False

    @functools.cached_property
    def signal_names(self) -> frozenset[str]:
        return frozenset(s.name for s in self.signals)

    @property
    def protected(self) -> bool:
        return self.data_id_list is not None


class FrameData(bytearray):
    """A frame's payload as the transmitter builds it: a ``bytearray`` (what ``can.Message.data``
    holds) whose deep copy is a plain ``bytearray`` copy.

    python-can's ``virtual`` bus deep-copies every sent ``Message`` once per receiver; for a plain
    ``bytearray`` :func:`copy.deepcopy` goes through the generic ``__reduce_ex__`` protocol, about
    two thirds of the copy of a whole frame. The bytes of a ``bytearray`` are ints, so its deep
    copy is ``bytearray(self)``: the same value, made directly.
    """

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, object] | None) -> bytearray:
        return bytearray(self)


class FrameMessage(can.Message):
    """A frame as the transmitter builds it: a :class:`can.Message` whose deep copy is made
    slot by slot.

    python-can's ``virtual`` bus deep-copies every sent frame once per receiver, and
    ``Message.__deepcopy__`` rebuilds it through the keyword constructor: about 4 of the 6.6 µs a
    send costs. The copy made here is what python-can's gives — a plain :class:`can.Message` with
    every attribute equal, its own payload (a plain ``bytearray``, see :class:`FrameData`) and the
    same channel object (a ``str``, an ``int`` or ``None``, which deep copy returns as they are) —
    made without the constructor. Anything else (a remote frame, a payload or channel of another
    type) is copied by python-can's own ``__deepcopy__``.
    """

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any] | None) -> can.Message:
        data = self.data
        channel = self.channel
        if type(data) is not FrameData or self.is_remote_frame or not (
                channel is None or type(channel) is str or type(channel) is int):
            return can.Message.__deepcopy__(self, memo)
        msg = _new_message(can.Message)
        msg.timestamp = self.timestamp
        msg.arbitration_id = self.arbitration_id
        msg.is_extended_id = self.is_extended_id
        msg.is_remote_frame = False
        msg.is_error_frame = self.is_error_frame
        msg.channel = channel
        msg.is_fd = self.is_fd
        msg.is_rx = self.is_rx
        msg.bitrate_switch = self.bitrate_switch
        msg.error_state_indicator = self.error_state_indicator
        msg.data = bytearray(data)
        msg.dlc = self.dlc
        return msg


class _IntelLayout:
    """Bit packing of one message whose signals are all Intel (little-endian) byte order.

    cantools' generic ``Message.encode``/``decode`` cost ≈ 8 µs per frame here, most of it
    generic dispatch; with 7–12 frames per 10 ms on each side that alone eats the simulated-time
    speed budget. For Intel-order signals a frame is a little-endian 64-bit integer and each signal
    a contiguous bit field, so packing is a shift and a mask. The packer and unpacker of each
    message are generated once (straight-line code, one line per signal): linear and identity
    conversions are written out with cantools' own formulas and constants (``(v - offset) /
    scale`` rounded; ``raw * scale + offset``), any other conversion calls cantools'
    ``signal.conversion``. A test checks byte identity with ``Message.encode``/``decode`` over
    random values for every message.
    """

    def __init__(self, message: Message, spec: MessageSpec | None = None) -> None:
        self.length = message.length
        self.fields = tuple(
            (
                s.name,
                s.start,
                (1 << s.length) - 1,
                (1 << (s.length - 1)) if s.is_signed else 0,
                s.conversion.numeric_scaled_to_raw,
                s.conversion.raw_to_scaled,
            )
            for s in message.signals
        )
        # constants are literals in the generated code (finite numbers, strings: read as code
        # constants, not looked up per call); anything else is a global of the generated module
        ns: dict[str, object] = {}
        keys: list[str] = []

        def lit(name: str, value: object) -> str:
            if type(value) is str or (type(value) in (int, float) and math.isfinite(value)):  # type: ignore[arg-type]
                return repr(value)
            ns[name] = value
            return name

        enc_all: list[str] = []
        checks: list[str] = []  # encode_checked: read and range-check every value first ...
        terms: list[str] = []  # ... then pack them all in one expression
        dec: list[str] = []
        dec_checked: list[str] = []
        # range-checked signals: the spec's (every signal but the E2E header), with its bounds
        user = {x.name: x for x in spec.signals} if spec is not None else {}
        for i, s in enumerate(message.signals):
            conv = s.conversion
            inner = getattr(conv, "_conversion", conv)  # named-choice signals wrap a plain conversion
            n = lit(f"n{i}", s.name)
            keys.append(n)
            if s.name in user:
                lo, hi = lit(f"lo{i}", user[s.name].minimum), lit(f"hi{i}", user[s.name].maximum)
            sc, of = lit(f"sc{i}", getattr(inner, "scale", 1)), lit(f"of{i}", getattr(inner, "offset", 0))
            ns[f"r{i}"], ns[f"p{i}"] = conv.numeric_scaled_to_raw, conv.raw_to_scaled
            mask, start = (1 << s.length) - 1, s.start
            kind = type(inner).__name__ if not inner.is_float else "float"
            if kind == "LinearConversion":
                if of == "0" and getattr(inner, "scale", 1) > 0:
                    # an integer offset 0 changes neither value nor type (x − 0 is x; raw·scale
                    # with a positive scale is never −0.0, so + 0 is the identity): left out
                    to_raw, to_phys = f"round({{v}} / {sc})", f"raw * {sc}"
                else:
                    to_raw = f"round(({{v}} - {of}) / {sc})"
                    to_phys = f"raw * {sc} + {of}"
            elif kind == "IdentityConversion":
                to_raw, to_phys = "round({v})", "raw"
            else:
                to_raw, to_phys = f"int(r{i}({{v}}))", f"p{i}(raw, False)"
            enc_all += [f"    v = values[{n}]", f"    word |= ({to_raw.format(v='v')} & {mask}) << {start}"]
            if s.name in user:
                checks += [f"    v{i} = values[{n}]", f"    if not ({lo} <= v{i} <= {hi}):", "        return None"]
                terms.append(f"(({to_raw.format(v=f'v{i}')}) & {mask}) << {start}")
            elif s.name == COUNTER_SIGNAL:
                terms.append(f"(({to_raw.format(v='counter')}) & {mask}) << {start}")
            else:  # the checksum: 0 before protection
                terms.append(f"(({to_raw.format(v='0')}) & {mask}) << {start}")
            if to_phys == "raw" and not s.is_signed:
                one = [f"    v{i} = (word >> {start}) & {mask}"]
            else:
                one = [f"    raw = (word >> {start}) & {mask}"]
                if s.is_signed:
                    one += [f"    if raw & {1 << (s.length - 1)}:", f"        raw -= {mask + 1}"]
                one.append(f"    v{i} = {to_phys}")
            dec += one
            dec_checked += one
            if s.name in user:
                dec_checked += [f"    if not ({lo} <= v{i} <= {hi}):", "        return None"]
        # the decoded dict in signal order, built in one go
        out = "{" + ", ".join(f"{k}: v{i}" for i, k in enumerate(keys)) + "}"
        ns.update(round=round, bytearray=bytearray, frame_data=FrameData, from_bytes=int.from_bytes)
        src = ["def encode(values):", "    word = 0", *enc_all,
               f"    return bytearray(word.to_bytes({self.length}, 'little'))",
               "def encode_checked(values, counter):", *checks,
               f"    word = {' | '.join(terms) or '0'}",
               f"    return frame_data(word.to_bytes({self.length}, 'little'))",
               "def decode(data):", "    word = from_bytes(data, 'little')", *dec,
               f"    return {out}",
               "def decode_checked(data):", "    word = from_bytes(data, 'little')",
               *dec_checked, f"    return {out}"]
        exec(compile("\n".join(src), f"<hevcan layout {message.name}>", "exec"), ns)  # noqa: S102 - generated from the DBC
        #: ``encode(values)`` with every signal (E2E fields included), no range check.
        self.encode: Callable[[Mapping[str, float]], bytearray] = ns["encode"]  # type: ignore[assignment]
        #: ``encode_checked(values, counter)``: user signals range-checked (None if one is out of
        #: range or NaN), the alive counter from ``counter``, the checksum 0 (a :class:`FrameData`).
        self.encode_checked: Callable[[Mapping[str, float], int], bytearray | None] = ns["encode_checked"]  # type: ignore[assignment]
        self.decode: Callable[[bytes], dict[str, float]] = ns["decode"]  # type: ignore[assignment]
        #: ``decode`` that returns None when a range-checked signal is outside its DBC range.
        self.decode_checked: Callable[[bytes], dict[str, float] | None] = ns["decode_checked"]  # type: ignore[assignment]

    @staticmethod
    def supports(message: Message) -> bool:
        return all(
            s.byte_order == "little_endian" and not s.is_float and not s.is_multiplexer and s.multiplexer_ids is None
            for s in message.signals
        )


@dataclass(frozen=True)
class DiagnosticSpec:
    """A raw diagnostic (ISO-TP) message of the DBC: a UDS request or response ID."""

    name: str
    frame_id: int
    senders: tuple[str, ...]
    request: bool  # DiagRequest = Yes (else DiagResponse = Yes)


def _is_yes(value: object) -> bool:
    return value in (1, "Yes", "yes")


def _attribute(message: Message, name: str) -> object | None:
    dbc = message.dbc
    if dbc is None or name not in dbc.attributes:
        return None
    return dbc.attributes[name].value


def _message_spec(message: Message) -> MessageSpec:
    cycle = _attribute(message, CYCLE_TIME_ATTRIBUTE)
    if not isinstance(cycle, int) or cycle <= 0:
        raise DbcError(
            f"message {message.name}: {CYCLE_TIME_ATTRIBUTE} must be set explicitly (> 0 ms), "
            f"got {cycle!r}"
        )
    delay = _attribute(message, START_DELAY_ATTRIBUTE)
    names = {s.name for s in message.signals}
    data_id_list: bytes | None = None
    if E2E_SIGNALS <= names:
        checksum = message.get_signal_by_name(CHECKSUM_SIGNAL)
        counter = message.get_signal_by_name(COUNTER_SIGNAL)
        if (checksum.start, checksum.length, counter.start, counter.length) != (0, 8, 8, 4):
            raise DbcError(
                f"message {message.name}: E2E layout must be CHECKSUM at 0|8 and COUNTER at 8|4"
            )
        raw = _attribute(message, E2E_ATTRIBUTE)
        try:
            data_id_list = bytes.fromhex(str(raw))
        except ValueError as exc:
            raise DbcError(f"message {message.name}: {E2E_ATTRIBUTE} is not hex: {raw!r}") from exc
        if len(data_id_list) != 16:
            raise DbcError(
                f"message {message.name}: {E2E_ATTRIBUTE} must hold 16 bytes, got {len(data_id_list)}"
            )
    elif names & E2E_SIGNALS:
        raise DbcError(f"message {message.name}: has only one of CHECKSUM/COUNTER")
    signals = tuple(
        SignalSpec(
            s.name,
            float(s.minimum) if s.minimum is not None else float("-inf"),
            float(s.maximum) if s.maximum is not None else float("inf"),
            s.unit or "",
        )
        for s in message.signals
        if s.name not in E2E_SIGNALS
    )
    return MessageSpec(
        name=message.name,
        frame_id=message.frame_id,
        length=message.length,
        senders=tuple(message.senders),
        receivers=tuple(sorted({r for s in message.signals for r in s.receivers})),
        cycle_time_s=cycle / 1000.0,
        start_delay_s=(delay if isinstance(delay, int) else 0) / 1000.0,
        data_id_list=data_id_list,
        signals=signals,
        is_extended=bool(message.is_extended_frame),
        is_fd=bool(message.is_fd),
    )


def load_database(path: str | Path | None = None) -> Database:
    """Load the DBC strictly (overlapping signals, bad lengths are errors)."""
    path = Path(path) if path is not None else dbc_path()
    if not path.is_file():
        raise DbcError(f"DBC file not found: {path}")
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except Exception as exc:  # cantools raises several parser error types
        raise DbcError(f"cannot load DBC {path}: {exc}") from exc
    if not isinstance(db, Database):
        raise DbcError(f"{path} is not a CAN database")
    return db


class CanCodec:
    """Encode/decode the project's CAN matrix with E2E protection.

    Parameters
    ----------
    db : cantools Database, optional
        Defaults to the packaged ``hev_dct.dbc``.
    """

    def __init__(self, db: Database | None = None) -> None:
        self.db = db if db is not None else load_database()
        self._by_name: dict[str, tuple[Message, MessageSpec]] = {}
        self._by_id: dict[int, tuple[Message, MessageSpec]] = {}
        self._layouts: dict[str, _IntelLayout] = {}
        self._layouts_by_id: dict[int, _IntelLayout] = {}
        self._diag: dict[str, DiagnosticSpec] = {}
        seen_lists: dict[bytes, str] = {}
        for message in self.db.messages:
            if message.is_extended_frame:
                raise DbcError(f"message {message.name}: extended IDs are not used in this matrix")
            request = _is_yes(_attribute(message, DIAG_REQUEST_ATTRIBUTE))
            if request or _is_yes(_attribute(message, DIAG_RESPONSE_ATTRIBUTE)):
                if message.signals:
                    raise DbcError(f"diagnostic message {message.name}: raw ISO-TP frames carry no signals")
                self._diag[message.name] = DiagnosticSpec(message.name, message.frame_id,
                                                          tuple(message.senders), request)
                continue
            spec = _message_spec(message)
            if spec.data_id_list is not None:
                other = seen_lists.setdefault(spec.data_id_list, spec.name)
                if other != spec.name:
                    raise DbcError(f"messages {other} and {spec.name} share an E2E DataIDList")
            self._by_name[message.name] = (message, spec)
            self._by_id[message.frame_id] = (message, spec)
            if _IntelLayout.supports(message):
                self._layouts[message.name] = _IntelLayout(message, spec)
                self._layouts_by_id[message.frame_id] = self._layouts[message.name]

    # ------------------------------------------------------------------ lookup
    def spec(self, name: str) -> MessageSpec:
        try:
            return self._by_name[name][1]
        except KeyError:
            raise KeyError(f"message {name!r} is not in the DBC; known: {sorted(self._by_name)}") from None

    def spec_by_id(self, frame_id: int) -> MessageSpec | None:
        entry = self._by_id.get(frame_id)
        return entry[1] if entry else None

    @property
    def specs(self) -> tuple[MessageSpec, ...]:
        return tuple(spec for _, spec in self._by_name.values())

    @property
    def diagnostic_specs(self) -> tuple[DiagnosticSpec, ...]:
        """The raw diagnostic messages (UDS request/response IDs), not part of ``specs``."""
        return tuple(self._diag.values())

    def diagnostic(self, name: str) -> DiagnosticSpec:
        try:
            return self._diag[name]
        except KeyError:
            raise KeyError(f"diagnostic message {name!r} is not in the DBC; known: {sorted(self._diag)}") from None

    def ids_sent_by(self, node: str) -> frozenset[int]:
        return frozenset(s.frame_id for s in self.specs if node in s.senders)

    def names_sent_by(self, node: str) -> tuple[str, ...]:
        return tuple(s.name for s in self.specs if node in s.senders)

    # ------------------------------------------------------------------ encode
    def encode(self, name: str, values: Mapping[str, float], counter: int = 0) -> bytes:
        """Encode physical ``values`` of message ``name``; E2E-protect it with ``counter``.

        Raises
        ------
        EncodeRangeError
            A value is outside its DBC ``[min|max]`` range, not finite, missing or unknown.
        """
        message, spec = self._by_name[name]
        expected = spec.signal_names
        layout = self._layouts.get(name)
        if layout is not None and values.keys() == expected:
            data = layout.encode_checked(values, counter % COUNTER_MODULO)
            if data is not None:
                if spec.data_id_list is not None:
                    e2e_p02_protect(data, spec.data_id_list, length=spec.length, increment_counter=False)
                return bytes(data)
        # slow path: finds and reports the bad value, or encodes without a fast layout
        if values.keys() != expected:
            given = set(values)
            missing, extra = sorted(expected - given), sorted(given - expected)
            sig = (missing or extra)[0]
            raise EncodeRangeError(
                name, sig, values.get(sig), f"missing signals {missing}, unknown signals {extra}"
            )
        for s in spec.signals:
            v = values[s.name]
            if not (s.minimum <= v <= s.maximum):  # also rejects NaN
                raise EncodeRangeError(
                    name, s.name, v, f"outside DBC range [{s.minimum:g}, {s.maximum:g}] {s.unit}".rstrip()
                )
        full = dict(values)
        if spec.protected:
            full[CHECKSUM_SIGNAL] = 0
            full[COUNTER_SIGNAL] = counter % COUNTER_MODULO
        if layout is not None:
            data = layout.encode(full)
        else:
            data = bytearray(message.encode(full, scaling=True, padding=False, strict=False))
        if spec.data_id_list is not None:
            e2e_p02_protect(data, spec.data_id_list, length=spec.length, increment_counter=False)
        return bytes(data)

    def fast_encoder(self, name: str) -> tuple:
        """``(pack, signal_names, data_id_list, length, frame_id)`` of message ``name`` for
        :class:`E2ETransmitter`: ``pack(values, counter)`` is the generated range-checked packer
        (``None`` without a generated layout), returning the unprotected bytes or ``None``."""
        _, spec = self._by_name[name]
        layout = self._layouts.get(name)
        return (layout.encode_checked if layout is not None else None, spec.signal_names, spec.data_id_list,
                spec.length, spec.frame_id)

    # ------------------------------------------------------------------ decode
    def decode(self, frame_id: int, data: bytes) -> dict[str, float]:
        """Decode a frame to physical values (no range or E2E check; see supervision)."""
        layout = self._layouts_by_id.get(frame_id)
        if layout is not None and len(data) == layout.length:
            return layout.decode(data)
        message, _ = self._by_id[frame_id]
        return message.decode(data, decode_choices=False, scaling=True)  # type: ignore[return-value]

    def decode_checked(self, frame_id: int, data: bytes) -> dict[str, float] | None:
        """:meth:`decode`, or None if a signal (E2E header excluded) is outside its DBC range."""
        layout = self._layouts_by_id.get(frame_id)
        if layout is not None and len(data) == layout.length:
            return layout.decode_checked(data)
        values = self.decode(frame_id, data)
        for s in self._by_id[frame_id][1].signals:
            if not (s.minimum <= values[s.name] <= s.maximum):
                return None
        return values

    def encode_reference(self, name: str, values: Mapping[str, float]) -> bytes:
        """Plain cantools encoding of the full signal dict (E2E header included), for checks."""
        message, _ = self._by_name[name]
        return message.encode(dict(values), scaling=True, padding=False, strict=False)

    def check_crc(self, spec: MessageSpec, data: bytes) -> bool:
        """True if the E2E CRC of a frame of ``spec`` is correct (True for unprotected messages)."""
        if spec.data_id_list is None:
            return True
        return bool(e2e_p02_check(data, spec.data_id_list, length=spec.length))

    @staticmethod
    def counter_of(data: bytes) -> int:
        return data[1] & 0x0F

    def protect(self, spec: MessageSpec, data: bytes | bytearray) -> bytes:
        """``data`` with its E2E CRC recomputed for the counter it carries (the CRC is public:
        any sender can compute it). Unprotected messages and frames of another length than the
        DBC's come back unchanged."""
        buf = bytearray(data)
        if spec.data_id_list is not None and len(buf) == spec.length:
            e2e_p02_protect(buf, spec.data_id_list, length=spec.length, increment_counter=False)
        return bytes(buf)

    def with_counter(self, spec: MessageSpec, data: bytes | bytearray, counter: int) -> bytes:
        """``data`` with alive counter ``counter`` (mod 16) and the CRC made valid for it."""
        buf = bytearray(data)
        buf[1] = (buf[1] & 0xF0) | (counter % COUNTER_MODULO)
        return self.protect(spec, buf)


class E2ETransmitter:
    """TX side: builds ``can.Message`` frames with a per-message alive counter (0..15).

    The counter advances once per frame of each message, so a receiver sees delta 1 per cycle.

    Per message the generated packer, the DataIDList and the frame ID are looked up once
    (:meth:`CanCodec.fast_encoder`); a frame whose values are complete and in range is packed and
    protected here, anything else goes through :meth:`CanCodec.encode` (which raises the
    :class:`EncodeRangeError` or encodes without a generated layout). The bytes are the same.
    Each frame is a :class:`FrameMessage` and its ``data`` a :class:`FrameData` (a ``bytearray``):
    both cheap for python-can's ``virtual`` bus to copy for its receivers.
    """

    def __init__(self, codec: CanCodec) -> None:
        self.codec = codec
        self._counters: dict[str, int] = {}
        #: per message: [pack, signal names, DataIDList, length, frame ID, values of its last
        #: frame, that frame's payload packed with counter 0 and checksum 0, number of signals]
        #: (one lookup per frame)
        self._state: dict[str, list] = {}

    def frame(self, name: str, values: Mapping[str, float], timestamp_s: float = 0.0) -> can.Message:
        st = self._state.get(name)
        if st is None:
            pack, names, data_id_list, length, frame_id = self.codec.fast_encoder(name)
            st = self._state[name] = [pack, names, data_id_list, length, frame_id, None, b"", len(names)]
        counters = self._counters
        counter = counters.get(name, 0)
        data: bytearray | None
        if st[5] == values:  # equal values pack to equal bits: reuse them
            data = FrameData(st[6])
        else:
            pack = st[0]
            data = None
            if pack is not None and len(values) == st[7]:
                try:  # as many values as signals and every signal found: exactly the message's
                    data = pack(values, 0)
                except KeyError:
                    data = None
            if data is not None:
                st[5], st[6] = dict(values), bytes(data)
        if data is None:  # a bad value (raises) or no generated layout
            data = FrameData(self.codec.encode(name, values, counter))
        elif st[2] is not None:
            # the alive counter (bits 8..11, no other signal there) goes in after packing
            data[1] |= counter
            # (the packed payload is the DBC length: the CRC covers all of it, length=0)
            e2e_p02_protect(data, st[2], increment_counter=False)
        counters[name] = (counter + 1) % COUNTER_MODULO
        if not _PLAIN_MESSAGE_SLOTS:
            return FrameMessage(arbitration_id=st[4], data=data, is_extended_id=False, dlc=st[3],
                                timestamp=timestamp_s)
        # what can.Message(arbitration_id=…, data=bytearray, is_extended_id=False, dlc=…,
        # timestamp=…) sets, slot by slot (its __init__ is a third of the frame's cost)
        msg = _new_message(FrameMessage)
        msg.timestamp = timestamp_s
        msg.arbitration_id = st[4]
        msg.is_extended_id = False
        msg.is_remote_frame = False
        msg.is_error_frame = False
        msg.channel = None
        msg.is_fd = False
        msg.is_rx = True
        msg.bitrate_switch = False
        msg.error_state_indicator = False
        msg.data = data
        msg.dlc = st[3]
        return msg

    def next_counter(self, name: str) -> int:
        return self._counters.get(name, 0)


_new_message = object.__new__
#: The slots set above are all of can.Message's, with the values its constructor gives them
#: (checked once against a real constructor call; otherwise frames use the constructor).
_PLAIN_MESSAGE_SLOTS = (
    set(getattr(can.Message, "__slots__", ())) - {"__weakref__"} == {
        "arbitration_id", "bitrate_switch", "channel", "data", "dlc", "error_state_indicator", "is_error_frame",
        "is_extended_id", "is_fd", "is_remote_frame", "is_rx", "timestamp"}
    and can.Message.__new__ is object.__new__
)
if _PLAIN_MESSAGE_SLOTS:
    _ref = can.Message(arbitration_id=1, data=bytearray(2), is_extended_id=False, dlc=2, timestamp=0.5)
    _PLAIN_MESSAGE_SLOTS = {k: getattr(_ref, k) for k in can.Message.__slots__ if k != "__weakref__"} == {
        "arbitration_id": 1, "bitrate_switch": False, "channel": None, "data": bytearray(2), "dlc": 2,
        "error_state_indicator": False, "is_error_frame": False, "is_extended_id": False, "is_fd": False,
        "is_remote_frame": False, "is_rx": True, "timestamp": 0.5}
    del _ref
