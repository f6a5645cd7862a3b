"""Receive supervision: per-frame E2E/length/range checks and the AUTOSAR E2E state machine.

Pure and clock-free: every entry point takes the time ``t_s`` as an argument. Used by the TCU
(for its sensor inputs) and by the plant emulator's virtual ECUs (for the TCU's commands).

Per frame (``on_frame``):

* a frame whose format differs from the DBC definition of its ID — CAN FD instead of classical
  (or the reverse), extended instead of standard identifier, a remote frame, an error frame — is
  *not* that message (python-can's filters and AUTOSAR CanIf's frame-type check do the same): it
  is ignored with verdict ``WRONG_FORMAT`` and counted (``RxCounters.format_errors``), so it never
  reaches the E2E state machine (an FD copy of a sensor frame would otherwise look REPEATED);
* unknown IDs are ignored and counted;
* the node's diagnostic request IDs (``diagnostic_ids``: raw ISO-TP, no E2E) are known:
  ``DIAGNOSTIC``, handed to the node's diagnostic server, never checked here; the diagnostic
  response ID is one of the node's own TX IDs like any other (another sender = intrusion);
* a frame carrying one of our own TX IDs is an *intrusion* unless it is the exact echo of a
  frame we sent recently (``udp_multicast`` loops our own datagrams back, docs/DESIGN.md §5):
  the same bytes as a frame of that ID sent at most ``echo_window_s`` (100 ms) before its receive
  time. The window is a time, not a number of frames, because what delays an echo is the
  receive path running late (a backlog, a loaded CPU), by a time; the memory of each ID is sized
  from its DBC cycle time to hold every frame of the window. 100 ms is the input-staleness
  budget (docs/DESIGN.md §4.2): a receive path later than that trips SAFE_STATE anyway. It is
  shorter than one E2E counter period of a 10 ms message (16 × 10 ms), so bytes that match are
  that very frame, not an older one with the same counter; a frame whose bytes were never sent,
  or were sent longer ago than the window (a replay), stays an intrusion;
* length must equal the DBC length, then the Profile 22 CRC, then the counter delta against the
  last CRC-valid counter (MaxDeltaCounter = 1): 1 → OK, 0 → REPEATED, >1 → WRONGSEQUENCE;
* every decoded signal is range-checked against the DBC (cantools checks ranges only on encode).

Only OK frames publish values (with their receive time ``rx_time_s``); any other verdict leaves
the last valid values untouched. Separately, ``good_time_s`` is the receive time of the last
*good* frame: one that passed the length, CRC and range checks and whose counter moved (OK or
WRONGSEQUENCE; not REPEATED, i.e. not a frozen counter). The TCU's 100 ms SAFE_STATE clock runs
from it (``MessageStatus.invalid_for_s``, docs/DESIGN.md §4.2): a swapped pair or
a lost frame makes the state machine INVALID for ≈ 50 ms, but frames that keep arriving intact
keep that clock from running; silence, CRC / length / range errors and a frozen counter do not
refresh it.

Per message, the AUTOSAR E2E_SM (window 5; MinOk/MaxErr Init 2/1, Valid 3/1, Invalid 5/0) is fed
one status per received frame and one NONEWDATA per supervision cycle (``tick``) in which no
frame arrived. At 10 ms that gives INVALID on the 3rd consecutive missing or repeated frame
and after 2 errors in 5, and VALID again after 5 clean frames (docs/DESIGN.md §4.1).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum

from e2e.p02 import e2e_p02_check

from hevcan.codec import COUNTER_MODULO, CanCodec, MessageSpec
from hevcan.fastinit import fast_init

#: how long after its send an own frame's loop-back is still recognised as its echo (see above)
ECHO_WINDOW_S = 0.100


class FrameVerdict(Enum):
    """Outcome of checking one received frame."""

    # members are singletons compared by identity: hash them by identity too (C speed; Enum's own
    # __hash__ is Python code, called several times per received frame)
    __hash__ = object.__hash__

    OK = "OK"
    REPEATED = "REPEATED"  # counter delta 0
    WRONG_SEQUENCE = "WRONGSEQUENCE"  # counter delta > MaxDeltaCounter
    CRC_ERROR = "CRC_ERROR"
    LENGTH_ERROR = "LENGTH_ERROR"
    RANGE_ERROR = "RANGE_ERROR"
    UNKNOWN_ID = "UNKNOWN_ID"  # not in our RX list
    WRONG_FORMAT = "WRONG_FORMAT"  # FD/extended/remote/error frame: not the DBC message of its ID
    INTRUSION = "INTRUSION"  # one of our own TX IDs, sent by someone else
    ECHO = "ECHO"  # our own frame looped back by the bus (udp_multicast)
    DIAGNOSTIC = "DIAGNOSTIC"  # a diagnostic request ID (raw ISO-TP frame for the UDS server)


class E2EProfileStatus(Enum):
    """Profile check status as seen by the state machine (AUTOSAR E2E_P_*)."""

    # members are singletons compared by identity: hash them by identity too (C speed; Enum's own
    # __hash__ is Python code, called several times per received frame)
    __hash__ = object.__hash__

    OK = "OK"
    REPEATED = "REPEATED"
    WRONGSEQUENCE = "WRONGSEQUENCE"
    ERROR = "ERROR"
    NONEWDATA = "NONEWDATA"


class SmState(Enum):
    """AUTOSAR E2E_SM state of one message."""

    # members are singletons compared by identity: hash them by identity too (C speed; Enum's own
    # __hash__ is Python code, called several times per received frame)
    __hash__ = object.__hash__

    NODATA = "NODATA"
    INIT = "INIT"
    VALID = "VALID"
    INVALID = "INVALID"


@dataclass(frozen=True)
class E2ESmConfig:
    """AUTOSAR E2E_SM configuration (docs/DESIGN.md §4.1)."""

    window_size: int = 5
    min_ok_init: int = 2
    max_err_init: int = 1
    min_ok_valid: int = 3
    max_err_valid: int = 1
    min_ok_invalid: int = 5
    max_err_invalid: int = 0
    max_delta_counter: int = 1


_VERDICT_TO_STATUS = {
    FrameVerdict.OK: E2EProfileStatus.OK,
    FrameVerdict.REPEATED: E2EProfileStatus.REPEATED,
    FrameVerdict.WRONG_SEQUENCE: E2EProfileStatus.WRONGSEQUENCE,
    FrameVerdict.CRC_ERROR: E2EProfileStatus.ERROR,
    FrameVerdict.LENGTH_ERROR: E2EProfileStatus.ERROR,
    FrameVerdict.RANGE_ERROR: E2EProfileStatus.ERROR,
}


class E2EStateMachine:
    """AUTOSAR E2E_SM over a sliding window of profile statuses."""

    def __init__(self, config: E2ESmConfig) -> None:
        self.config = config
        self.state = SmState.NODATA
        self._window: deque[E2EProfileStatus] = deque()
        self._ok = 0  # OK / ERROR statuses in the window (kept with it, not recounted per frame)
        self._err = 0
        # the (frozen) configuration as plain attributes: read on every frame
        self._size = config.window_size
        self._init = (config.max_err_init, config.min_ok_init)
        self._valid = (config.max_err_valid, config.min_ok_valid)
        self._invalid = (config.max_err_invalid, config.min_ok_invalid)
        #: OKs in a full window that keep a VALID machine VALID on one more OK (-1: never)
        self._steady_ok = config.window_size if (config.min_ok_valid <= config.window_size
                                                 and config.max_err_valid >= 0) else -1

    def reset(self) -> None:
        self.state = SmState.NODATA
        self._window.clear()
        self._ok = self._err = 0

    def check(self, status: E2EProfileStatus) -> SmState:
        state = self.state
        if state is _NODATA:
            if status is _ST_ERROR or status is _ST_NONEWDATA:
                return state
            self.state = state = _INIT
        window = self._window
        if len(window) == self._size:
            old = window.popleft()
            if old is _ST_OK:
                self._ok -= 1
            elif old is _ST_ERROR:
                self._err -= 1
        window.append(status)
        if status is _ST_OK:
            self._ok += 1
        elif status is _ST_ERROR:
            self._err += 1
        ok, err = self._ok, self._err
        if state is _VALID:
            max_err, min_ok = self._valid
            if not (err <= max_err and ok >= min_ok):
                self.state = state = _INVALID
        elif state is _INIT:
            max_err, min_ok = self._init
            if err <= max_err and ok >= min_ok:
                self.state = state = _VALID
            elif err > max_err:
                self.state = state = _INVALID
        elif state is _INVALID:
            max_err, min_ok = self._invalid
            if err <= max_err and ok >= min_ok:
                self.state = state = _VALID
        return state


_NODATA, _INIT, _VALID, _INVALID = SmState.NODATA, SmState.INIT, SmState.VALID, SmState.INVALID
#: enum members as module constants: a member read off its class (``SmState.VALID``) is an
#: ``EnumType`` attribute lookup, ≈ 0.15 µs, on paths run for every frame and every cycle
_OK, _REPEATED, _UNKNOWN_ID = FrameVerdict.OK, FrameVerdict.REPEATED, FrameVerdict.UNKNOWN_ID
_ST_OK, _ST_ERROR, _ST_NONEWDATA = E2EProfileStatus.OK, E2EProfileStatus.ERROR, E2EProfileStatus.NONEWDATA


@dataclass
class MessageRxState:
    """Supervision state of one RX message (mutable; read it through ``MessageStatus``)."""

    spec: MessageSpec
    sm: E2EStateMachine
    values: Mapping[str, float] | None = None
    rx_time_s: float | None = None  # receive time of the last OK frame (its values)
    good_time_s: float | None = None  # last frame that passed length/CRC/range, counter not repeated
    last_counter: int | None = None  # last counter of a CRC-valid frame
    frames_since_tick: int = 0
    last_frame_time_s: float | None = None  # any frame of this ID, good or bad
    valid_since_s: float | None = None
    last_valid_time_s: float | None = None  # last tick/frame time at which the SM was VALID
    ever_valid: bool = False
    last_error: FrameVerdict | None = None
    counts: dict[FrameVerdict, int] = field(default_factory=dict)
    missing_cycles: int = 0
    invalid_events: int = 0

    @property
    def valid(self) -> bool:
        """Same as :attr:`MessageStatus.valid` of its snapshot: E2E_SM VALID with values."""
        return self.sm.state is _VALID and self.values is not None


@fast_init
@dataclass(frozen=True)
class MessageStatus:
    """Immutable snapshot of one RX message for the consumer."""

    name: str
    state: SmState
    values: Mapping[str, float] | None
    rx_time_s: float | None
    last_valid_time_s: float | None
    ever_valid: bool
    last_error: FrameVerdict | None
    #: receive time of the last good frame: length, CRC and range passed, counter not repeated
    #: (verdict OK or WRONGSEQUENCE); ``None`` if there was none
    good_time_s: float | None = None

    @property
    def valid(self) -> bool:
        return self.state is _VALID and self.values is not None

    def invalid_for_s(self, t_s: float) -> float:
        """While not VALID: time since the last good frame was received (∞ if none ever was).

        *Good* = passed the length, CRC and range checks and its counter is not REPEATED (a
        WRONGSEQUENCE frame after a loss or a swap is good; its values are still not published).
        Measured from the last good frame, neither from the VALID→INVALID transition nor from
        the last VALID instant, so the TCU's 100 ms rule (docs/DESIGN.md §4.2) fires 100 ms after the
        message stopped delivering intact frames — not while intact frames keep arriving but the
        E2E_SM is still collecting its MinOkInvalid = 5 clean ones after a swap."""
        if self.valid:
            return 0.0
        if self.good_time_s is None:
            return float("inf")
        return t_s - self.good_time_s


@dataclass(frozen=True)
class RxCounters:
    """Counters the status frame and the reports need."""

    e2e_errors: int  # CRC, length and range failures
    sequence_errors: int  # WRONGSEQUENCE and REPEATED frames
    unknown_frames: int
    intrusions: int
    format_errors: int  # frames ignored because their format is not the DBC's (WRONG_FORMAT)
    echoes: int
    diagnostic_frames: int  # frames on the diagnostic request IDs
    timeouts: int  # transitions into INVALID caused by missing frames
    invalid_events: int  # all transitions into INVALID


class RxSupervisor:
    """Checks every received frame and keeps one E2E state machine per RX message.

    Parameters
    ----------
    codec : CanCodec
    rx_messages : names of the messages this node consumes.
    own_tx_ids : frame IDs this node sends; seeing them from the bus is an intrusion.
    config : E2E_SM configuration.
    echo_memory : least number of recently sent frames remembered per own ID (the whole memory
        of an ID without a DBC cycle time); a cyclic ID remembers every frame of the window.
    diagnostic_ids : diagnostic request IDs this node answers (verdict ``DIAGNOSTIC``).
    echo_memory_by_id : per-ID override of ``echo_memory`` (an ISO-TP response sends up to a
        block of consecutive frames back to back, all of which may loop back).
    echo_window_s : how long after its send a frame's loop-back is still taken for its echo.
    """

    def __init__(
        self,
        codec: CanCodec,
        rx_messages: Iterable[str],
        own_tx_ids: Iterable[int] = (),
        config: E2ESmConfig | None = None,
        echo_memory: int = 4,
        diagnostic_ids: Iterable[int] = (),
        echo_memory_by_id: Mapping[int, int] | None = None,
        echo_window_s: float = ECHO_WINDOW_S,
    ) -> None:
        self.codec = codec
        self.config = config or E2ESmConfig()
        self._rx: dict[int, MessageRxState] = {}
        for name in rx_messages:
            spec = codec.spec(name)
            self._rx[spec.frame_id] = MessageRxState(spec=spec, sm=E2EStateMachine(self.config))
        self._by_name = {s.spec.name: s for s in self._rx.values()}
        self.own_tx_ids = frozenset(own_tx_ids)
        #: RX messages whose frames take the one-pass path of :meth:`on_message`: classical
        #: 11-bit data frames in the DBC, not also one of our own TX IDs
        self._rx_plain = {i: s for i, s in self._rx.items()
                          if not s.spec.is_extended and not s.spec.is_fd and i not in self.own_tx_ids}
        self._max_delta = self.config.max_delta_counter
        by_id = {sp.frame_id: sp for sp in codec.specs}
        self._own_specs = {i: by_id[i] for i in self.own_tx_ids if i in by_id}
        self.nonewdata_after_cycles = 1.25
        sizes = echo_memory_by_id or {}
        self.echo_window_s = echo_window_s

        def capacity(frame_id: int) -> int:
            if frame_id in sizes:
                return sizes[frame_id]
            spec = self._own_specs.get(frame_id)
            if spec is None or spec.cycle_time_s <= 0.0:
                return echo_memory
            # every frame sent within the window, plus the extra ones of a shutdown (safe frames)
            return max(echo_memory, math.ceil(echo_window_s / spec.cycle_time_s) + 2)

        #: per own ID: (send time, bytes) of its recent frames, oldest first
        self._echoes: dict[int, deque[tuple[float, bytes]]] = {
            i: deque(maxlen=capacity(i)) for i in self.own_tx_ids}
        self.diagnostic_ids = frozenset(diagnostic_ids)
        #: IDs that are not simply unknown: consumed, sent by us, or diagnostic requests
        self._known_ids = frozenset(self._rx) | self.own_tx_ids | self.diagnostic_ids
        self._diagnostic = 0
        self._e2e_errors = 0
        self._sequence_errors = 0
        self._unknown = 0
        self._format_errors = 0
        self._intrusions = 0
        self._echo_count = 0
        self._timeouts = 0
        self._invalid_events = 0
        self.last_intrusion_time_s: float | None = None
        self.last_intrusion_id: int | None = None

    # ------------------------------------------------------------------ TX echo memory
    def note_sent(self, frame_id: int, data: bytes | bytearray, t_s: float) -> None:
        """Remember a frame this node sent at ``t_s``, so its loop-back echo is not taken for an
        intrusion while it arrives within ``echo_window_s``."""
        memory = self._echoes.get(frame_id)
        if memory is not None:
            oldest = t_s - self.echo_window_s
            while memory and memory[0][0] < oldest:
                memory.popleft()
            memory.append((t_s, bytes(data)))

    def _is_echo(self, frame_id: int, data: bytes, t_s: float) -> bool:
        oldest = t_s - self.echo_window_s
        return any(sent_s >= oldest and sent == data for sent_s, sent in self._echoes[frame_id])

    # ------------------------------------------------------------------ per frame
    def on_frame(
        self,
        frame_id: int,
        data: bytes | bytearray,
        t_s: float,
        *,
        dlc: int | None = None,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
        is_fd: bool = False,
    ) -> FrameVerdict:
        """Check one received frame at time ``t_s``; never raises on any payload."""
        rx = self._rx.get(frame_id)
        if is_error or is_remote or (
            (rx is not None or frame_id in self.own_tx_ids)
            and (is_extended, is_fd) != self._format_of(frame_id, rx)
        ):
            self._format_errors += 1
            if rx is not None:
                rx.counts[FrameVerdict.WRONG_FORMAT] = rx.counts.get(FrameVerdict.WRONG_FORMAT, 0) + 1
            return FrameVerdict.WRONG_FORMAT
        if is_extended:  # a 29-bit identifier is another ID than the 11-bit one of the same value
            self._unknown += 1
            return FrameVerdict.UNKNOWN_ID
        if frame_id in self.own_tx_ids:
            if self._is_echo(frame_id, bytes(data), t_s):
                self._echo_count += 1
                return FrameVerdict.ECHO
            self._intrusions += 1
            self.last_intrusion_time_s = t_s
            self.last_intrusion_id = frame_id
            return FrameVerdict.INTRUSION
        if rx is None:
            if frame_id in self.diagnostic_ids:
                self._diagnostic += 1
                return FrameVerdict.DIAGNOSTIC
            self._unknown += 1
            return FrameVerdict.UNKNOWN_ID
        return self._receive(rx, bytes(data), dlc, t_s)

    def on_message(self, msg: object, t_s: float) -> FrameVerdict:
        """:meth:`on_frame` for a ``can.Message``.

        The common cases are routed here without :meth:`on_frame`'s format checks: a classical
        11-bit data frame of one of our RX messages goes straight to the checks of that message
        (what :meth:`on_frame` does for it after its routing), an ID that is neither consumed,
        nor ours, nor diagnostic is UNKNOWN_ID; anything else goes through :meth:`on_frame`."""
        frame_id = msg.arbitration_id  # type: ignore[attr-defined]
        rx = self._rx_plain.get(frame_id)
        if (rx is None or msg.is_error_frame or msg.is_remote_frame  # type: ignore[attr-defined]
                or msg.is_extended_id or getattr(msg, "is_fd", False)):  # type: ignore[attr-defined]
            if (rx is None and frame_id not in self._known_ids and not msg.is_error_frame  # type: ignore[attr-defined]
                    and not msg.is_remote_frame):  # type: ignore[attr-defined]
                self._unknown += 1  # an ID that is neither ours, nor consumed, nor diagnostic
                return _UNKNOWN_ID
            return self.on_frame(
                frame_id,
                msg.data,  # type: ignore[attr-defined]
                t_s,
                dlc=msg.dlc,  # type: ignore[attr-defined]
                is_extended=msg.is_extended_id,  # type: ignore[attr-defined]
                is_remote=msg.is_remote_frame,  # type: ignore[attr-defined]
                is_error=msg.is_error_frame,  # type: ignore[attr-defined]
                is_fd=bool(getattr(msg, "is_fd", False)),
            )
        return self._receive(rx, bytes(msg.data), msg.dlc, t_s)  # type: ignore[attr-defined]

    def _format_of(self, frame_id: int, rx: MessageRxState | None) -> tuple[bool, bool]:
        """(is_extended, is_fd) of ``frame_id`` in the DBC (an own TX ID or an RX message)."""
        if rx is not None:
            return rx.spec.is_extended, rx.spec.is_fd
        spec = self._own_specs.get(frame_id)
        return (spec.is_extended, spec.is_fd) if spec is not None else (False, False)

    def _receive(self, rx: MessageRxState, data: bytes, dlc: int | None, t_s: float) -> FrameVerdict:
        """One frame of RX message ``rx``: length, then the Profile 22 CRC, then the counter delta
        against the last CRC-valid counter, then decode and the DBC range check (see the module
        docstring); the verdict goes into the counts and the E2E state machine. Only an OK frame
        publishes its values; *good* (length, CRC and range passed, counter moved) refreshes
        ``good_time_s``."""
        spec = rx.spec
        length = spec.length
        data_id_list = spec.data_id_list
        good = False
        values = None
        if len(data) != length or (dlc is not None and dlc != length):
            verdict = FrameVerdict.LENGTH_ERROR
        # (CanCodec.check_crc inlined; the length is the DBC's here, so the CRC covers all of data)
        elif data_id_list is not None and not e2e_p02_check(data, data_id_list):
            verdict = FrameVerdict.CRC_ERROR
        else:
            verdict = _OK
            if data_id_list is not None:
                counter = data[1] & 0x0F
                previous = rx.last_counter
                rx.last_counter = counter
                if previous is not None:
                    delta = (counter - previous) % COUNTER_MODULO
                    if delta == 0:
                        verdict = FrameVerdict.REPEATED
                    elif delta > self._max_delta:
                        verdict = FrameVerdict.WRONG_SEQUENCE
            if verdict is not _REPEATED:
                try:
                    values = self.codec.decode_checked(spec.frame_id, data)
                except Exception:  # a CRC-valid frame cantools cannot decode is still only a bad frame
                    values = None
                if values is None:
                    if verdict is not FrameVerdict.WRONG_SEQUENCE:
                        verdict = FrameVerdict.RANGE_ERROR
                else:
                    good = True
        counts = rx.counts
        counts[verdict] = counts.get(verdict, 0) + 1
        rx.frames_since_tick += 1
        rx.last_frame_time_s = t_s
        if verdict is _OK:
            rx.good_time_s = t_s
            rx.values = values
            rx.rx_time_s = t_s
            sm = rx.sm
            if sm.state is _VALID and sm._ok == sm._steady_ok:
                # VALID with a window of OKs: one more OK leaves window, counts and state as they
                # are (what check + _feed would do, without rotating identical entries)
                rx.ever_valid = True
                rx.last_valid_time_s = t_s
                return verdict
        else:
            if good:
                rx.good_time_s = t_s
            rx.last_error = verdict
            if verdict is FrameVerdict.CRC_ERROR or verdict is FrameVerdict.LENGTH_ERROR \
                    or verdict is FrameVerdict.RANGE_ERROR:
                self._e2e_errors += 1
            else:
                self._sequence_errors += 1
        self._feed(rx, _VERDICT_TO_STATUS[verdict], t_s)
        return verdict

    def _feed(self, rx: MessageRxState, status: E2EProfileStatus, t_s: float) -> None:
        before = rx.sm.state
        after = rx.sm.check(status)
        if after is _VALID:
            if before is not _VALID:
                rx.valid_since_s = t_s
            if rx.values is not None:
                rx.ever_valid = True
                rx.last_valid_time_s = t_s
        elif before is _VALID or (before is _INIT and after is _INVALID):
            rx.valid_since_s = None
            rx.invalid_events += 1
            self._invalid_events += 1
            if status is _ST_NONEWDATA:
                self._timeouts += 1

    # ------------------------------------------------------------------ per cycle
    def tick(self, t_s: float) -> None:
        """End of a supervision cycle at ``t_s``: a message with no frame since the last tick *and*
        none for more than ``nonewdata_after_cycles`` of its cycle time gets a NONEWDATA check
        (this is how a missing frame reaches the state machine).

        The time condition matters when a sender's phase is within jitter of our tick: a frame
        arriving just after the tick would otherwise count as missing and the next tick would see
        two frames — and one spurious NONEWDATA in the window of 5 blocks recovery from INVALID
        (MinOkInvalid = 5). The cost: a sender exactly in phase with the tick is declared
        missing one tick later."""
        for rx in self._rx.values():
            if rx.frames_since_tick == 0 and (
                rx.last_frame_time_s is None
                or t_s - rx.last_frame_time_s > self.nonewdata_after_cycles * rx.spec.cycle_time_s
            ):
                rx.missing_cycles += 1
                self._feed(rx, _ST_NONEWDATA, t_s)
            elif rx.sm.state is _VALID and rx.values is not None:
                rx.last_valid_time_s = t_s
            rx.frames_since_tick = 0

    # ------------------------------------------------------------------ read side
    def status(self, name: str) -> MessageStatus:
        rx = self._by_name[name]
        return MessageStatus(
            name=name,
            state=rx.sm.state,
            values=rx.values,
            rx_time_s=rx.rx_time_s,
            last_valid_time_s=rx.last_valid_time_s,
            ever_valid=rx.ever_valid,
            last_error=rx.last_error,
            good_time_s=rx.good_time_s,
        )

    def rx_state(self, name: str) -> MessageRxState:
        """The live supervision state of RX message ``name`` (read it, do not change it): what
        :meth:`status` snapshots, without building the snapshot (for a per-cycle reader)."""
        return self._by_name[name]

    @property
    def e2e_error_count(self) -> int:
        """``counters().e2e_errors`` without building the counters."""
        return self._e2e_errors

    def statuses(self) -> dict[str, MessageStatus]:
        return {name: self.status(name) for name in self._by_name}

    def frame_counts(self, name: str) -> dict[FrameVerdict, int]:
        return dict(self._by_name[name].counts)

    @property
    def rx_names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def all_valid(self) -> bool:
        return all(rx.sm.state is _VALID and rx.values is not None for rx in self._rx.values())

    def counters(self) -> RxCounters:
        return RxCounters(
            e2e_errors=self._e2e_errors,
            sequence_errors=self._sequence_errors,
            unknown_frames=self._unknown,
            format_errors=self._format_errors,
            intrusions=self._intrusions,
            echoes=self._echo_count,
            diagnostic_frames=self._diagnostic,
            timeouts=self._timeouts,
            invalid_events=self._invalid_events,
        )
