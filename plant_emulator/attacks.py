"""Attack and bus-error fault kinds, registered into :data:`plant_emulator.faults.FAULT_KINDS`.

Imported at the end of :mod:`plant_emulator.faults`, so every kind below is usable from scenario
``[[faults]]`` tables, ``--set``-free tests and ``tcu-bench attack`` alike. They act at the bus
boundary of the emulator (the frames it is about to send); frames a kind *creates* or *rewrites*
carry ``msg.channel == ATTACK_CHANNEL`` so a bench can count injected / rejected / used frames.

Kinds (``target`` is a plant TX message unless stated):

``reorder`` (``every``)            one frame of every ``every`` is held back and sent after the next
                                   frame of the same message (the pair arrives swapped)
``random_loss`` (``probability``, ``seed``)      each frame lost with probability p; target a
                                   message, a comma list or ``*`` (all plant messages)
``random_reorder`` (``probability``, ``seed``)   each frame swapped with the next one of its
                                   message with probability p (same targets)
``counter_jump`` (``jump``)         the alive counter jumps by ``jump`` at the window start and keeps
                                   the offset (valid CRC): one WRONGSEQUENCE at the receiver
``bad_length`` (``length``)        frames truncated / padded to ``length`` bytes (DLC mismatch)
``bit_flip`` (``bits``, ``recompute_crc``, ``seed``)   ``bits`` random bit flips per frame; with
                                   ``recompute_crc`` the CRC is made valid again (a spoof: only the
                                   counter/range checks and plausibility can catch it)
``spoof`` (``signals``, ``value`` | ``scale``/``offset``, ``inject``, ``offset_ms``)  valid-E2E frames
                                   with implausible content: rewritten in place (compromised sender /
                                   gateway) or, with ``inject``, sent as an extra frame ``offset_ms``
                                   after each genuine one, with the next counter (a second sender:
                                   the interval halves)
``replay`` (``record_s``, ``replay_at_s``, ``suppress_genuine``)   frames of the first ``record_s``
                                   of the window are recorded and re-sent from ``replay_at_s`` with
                                   their old counters and CRCs, at their old cadence; with
                                   ``suppress_genuine`` the genuine sender is silenced meanwhile
``flood`` (``rate_hz``, ``frame_id``, ``payload``, ``seed``)  ``rate_hz`` extra frames per second
                                   of the target's ID (or ``frame_id``): ``copy`` of the last
                                   genuine frame, ``random`` or ``zeros`` payloads
``spoof_tcu_frame`` (``count``)    target = a *TCU* TX message: ``count`` frames with that ID
                                   (valid E2E) sent by the plant side — own TX ID from another sender
``error_frames`` (``rate_hz``, ``loss``, ``seed``)   error-frame markers at ``rate_hz``; each
                                   plant frame lost with probability ``loss`` (target ``*``)
``bus_off`` (``error_frames``)     the TCU's controller is bus-off for the window: every frame to
                                   and from the TCU is lost, ``error_frames`` error-frame markers
                                   open the window, ``send()`` raises (plant shell, and the TCU side
                                   through :meth:`TcuSideFault.tcu_send_error` / ``tcu_rx_blocked``)
``send_error``                     the plant shell's ``send()`` raises ``CanOperationError`` for the
                                   target's frames (``*`` = all)
``tcu_send_error`` (``every``)     target ``TCU``: the TCU's own ``send()`` raises in every
                                   ``every``-th cycle of the window (applied by the bench)
``clutch_jam`` (plant layer)       target ``clutch1``/``clutch2``/``both``: the actuator jams where
                                   it is *without* setting the CAS fault flag (silent stuck)

Maximum flood rate: an 8-byte standard frame is 111 bits + stuffing (≤ 24) + 3 bits interframe
space; at 500 kbit/s that is 3700–4300 frames/s, so :data:`MAX_FRAME_RATE_HZ` = 4000.
"""

from __future__ import annotations

import math
import random
from collections import deque
from typing import Any

import can
from e2e.p02 import e2e_p02_protect

from hevcan.codec import COUNTER_MODULO, MessageSpec

from .faults import (
    _REQUIRED,
    CLUTCH_TARGETS,
    TARGET_CLUTCH,
    Fault,
    FaultContext,
    FaultError,
    FaultKind,
    PlantFaultKind,
    TxFrame,
    register,
)

ATTACK_CHANNEL = "attack"
MAX_FRAME_RATE_HZ = 4000.0
TARGET_MESSAGES = "messages"  # a plant TX message, a comma-separated list of them, or "*"
TARGET_TCU_MESSAGE = "tcu_message"
TARGET_TCU = "tcu"
TARGET_BUS = "bus"
_EPS = 1e-9
POLL_STEP_S = 0.001  # FaultKind.poll is called once per emulator millisecond

#: Pseudo message spec for error-frame markers (unprotected, no signals).
ERROR_FRAME_SPEC = MessageSpec(name="ERROR_FRAME", frame_id=0, length=0, senders=(), receivers=(),
                               cycle_time_s=0.0, start_delay_s=0.0, data_id_list=None, signals=())


def _msg(frame_id: int, data: bytes, t_s: float, dlc: int | None = None, *, error: bool = False) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, dlc=len(data) if dlc is None else dlc,
                       is_extended_id=False, timestamp=t_s, is_error_frame=error, channel=ATTACK_CHANNEL)


def _marked(frame: TxFrame, data: bytes, t_s: float | None = None, dlc: int | None = None) -> TxFrame:
    m = frame.msg
    msg = _msg(m.arbitration_id, data, m.timestamp if t_s is None else t_s, dlc)
    return TxFrame(frame.name, frame.spec, dict(frame.values), frame.counter, msg)


def error_frame(t_s: float) -> TxFrame:
    """An error-frame marker (python-can ``is_error_frame``) as a bus-layer frame."""
    return TxFrame(ERROR_FRAME_SPEC.name, ERROR_FRAME_SPEC, {}, 0, _msg(0, b"", t_s, 0, error=True))


def _due(elapsed_s: float, rate_hz: float) -> int:
    """Frames of a ``rate_hz`` stream started at 0 that fall before the end of this poll step
    (``poll`` runs every millisecond: the step covers ``[elapsed, elapsed + 1 ms)``)."""
    return int(math.ceil((elapsed_s + POLL_STEP_S) * rate_hz - 1e-6))


def is_attack_frame(msg: can.Message) -> bool:
    return msg.channel == ATTACK_CHANNEL


def protect(spec: MessageSpec, data: bytearray) -> bytes:
    """Recompute the Profile 22 CRC of ``data`` in place (the CRC is public: anyone can)."""
    if spec.data_id_list is not None and len(data) == spec.length:
        e2e_p02_protect(data, spec.data_id_list, length=spec.length, increment_counter=False)
    return bytes(data)


def with_counter(spec: MessageSpec, data: bytes, counter: int) -> bytes:
    b = bytearray(data)
    b[1] = (b[1] & 0xF0) | (counter % COUNTER_MODULO)
    return protect(spec, b)


class AttackKind(FaultKind):
    """Base of the kinds here: counts the frames it created or rewrote (``injected``)."""

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        self.injected = 0

    def _mark(self, frame: TxFrame, data: bytes, t_s: float | None = None, dlc: int | None = None) -> TxFrame:
        self.injected += 1
        return _marked(frame, data, t_s, dlc)


class MessageSetKind(AttackKind):
    """Target: one plant message, a comma list, or ``*``."""

    target_type = TARGET_MESSAGES

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        t = fault.target.strip()
        names = list(ctx.tx_messages) if t == "*" else [n.strip() for n in t.split(",") if n.strip()]
        bad = [n for n in names if n not in ctx.tx_messages]
        if bad or not names:
            raise FaultError(f"fault {fault.kind!r}: unknown message(s) {', '.join(bad) or t!r}; "
                             f"valid: *, {', '.join(ctx.tx_messages)}")
        self.names = frozenset(names)

    def targets_frame(self, frame: TxFrame) -> bool:
        return frame.name in self.names


class TcuSideFault:
    """Mixin for kinds that also act on the TCU's side of the boundary (applied by the bench)."""

    def tcu_send_error(self, t_s: float) -> BaseException | None:  # pragma: no cover - interface
        return None

    def tcu_rx_blocked(self, t_s: float) -> bool:  # pragma: no cover - interface
        return False


# ---------------------------------------------------------------------------------- ordering
@register("reorder")
class ReorderFault(AttackKind):
    description = ("frames of the target are swapped pairwise: frame i (i mod every = 0) is held and sent right "
                   "after frame i+1 (every=2: every pair swapped)")
    params = {"every": (int, 2)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if self.p["every"] < 2:
            raise FaultError("fault 'reorder': every must be ≥ 2")
        self._i = 0
        self._held: TxFrame | None = None

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        i, self._i = self._i, self._i + 1
        if self._held is not None:
            held, self._held = self._held, None
            return [frame, self._mark(held, bytes(held.msg.data), t_s)]
        if i % self.p["every"] == 0:
            self._held = frame
            return []
        return None

    def poll(self, t_s: float) -> list[TxFrame]:
        if self._held is not None and not self.fault.active(t_s):
            held, self._held = self._held, None
            return [self._mark(held, bytes(held.msg.data), t_s)]
        return []


class _RandomFrameFault(MessageSetKind):
    """Base of the seeded per-frame random faults: validates ``probability``, owns the RNG."""

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if not 0.0 <= self.p["probability"] <= 1.0:
            raise FaultError(f"fault {fault.kind!r}: probability must be in [0, 1]")
        self.rng = random.Random(self.p["seed"])

    def hit(self) -> bool:
        """One seeded draw: True with the configured probability."""
        return self.rng.random() < self.p["probability"]


@register("random_loss")
class RandomLossFault(_RandomFrameFault):
    description = "each frame of the target message(s) (or *) is lost with probability p"
    params = {"probability": (float, _REQUIRED), "seed": (int, 0)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        self.lost: dict[str, int] = {}

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame) or not self.hit():
            return None
        self.lost[frame.name] = self.lost.get(frame.name, 0) + 1
        return []


@register("random_reorder")
class RandomReorderFault(_RandomFrameFault):
    description = "each frame of the target message(s) (or *) is swapped with its message's next frame with probability p"
    params = {"probability": (float, _REQUIRED), "seed": (int, 1)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        self._held: dict[str, TxFrame] = {}
        self.swapped: dict[str, int] = {}

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        held = self._held.pop(frame.name, None)
        if held is not None:
            self.swapped[frame.name] = self.swapped.get(frame.name, 0) + 1
            return [frame, self._mark(held, bytes(held.msg.data), t_s)]
        if self.hit():
            self._held[frame.name] = frame
            return []
        return None

    def poll(self, t_s: float) -> list[TxFrame]:
        if self._held and not self.fault.active(t_s):
            out = [self._mark(f, bytes(f.msg.data), t_s) for f in self._held.values()]
            self._held.clear()
            return out
        return []


# ---------------------------------------------------------------------------------- content
@register("counter_jump")
class CounterJumpFault(AttackKind):
    description = "the alive counter jumps by `jump` at the window start and keeps the offset (valid CRC)"
    params = {"jump": (int, 5)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if self.p["jump"] % COUNTER_MODULO in (0, 1):
            raise FaultError("fault 'counter_jump': jump mod 16 must not be 0 or 1 (that is no jump)")

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame) or not frame.spec.protected:
            return None
        counter = (frame.counter + self.p["jump"]) % COUNTER_MODULO
        return [self._mark(frame, with_counter(frame.spec, bytes(frame.msg.data), counter))]


@register("bad_length")
class BadLengthFault(AttackKind):
    description = "frames truncated or zero-padded to `length` bytes (DLC mismatch)"
    params = {"length": (int, 7)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if not 0 <= self.p["length"] <= 8:
            raise FaultError("fault 'bad_length': length must be 0..8")

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        n = self.p["length"]
        data = (bytes(frame.msg.data) + bytes(8))[:n]
        return [self._mark(frame, data, dlc=n)]


@register("bit_flip")
class BitFlipFault(AttackKind):
    description = "`bits` random bit flips per frame; recompute_crc=true makes the CRC valid again (spoof)"
    params = {"bits": (int, 1), "recompute_crc": (bool, False), "seed": (int, 0)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if not 1 <= self.p["bits"] <= 64:
            raise FaultError("fault 'bit_flip': bits must be 1..64")
        self.rng = random.Random(self.p["seed"])

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        data = bytearray(frame.msg.data)
        lo = 8 if self.p["recompute_crc"] else 0  # the CRC byte is overwritten anyway
        for pos in self.rng.sample(range(lo, 8 * len(data)), min(self.p["bits"], 8 * len(data) - lo)):
            data[pos // 8] ^= 1 << (pos % 8)
        out = protect(frame.spec, data) if self.p["recompute_crc"] else bytes(data)
        return [self._mark(frame, out)]


@register("spoof")
class SpoofFault(AttackKind):
    description = ("valid-E2E frames with changed signals (value, or scale*x+offset), rewritten in place or, "
                   "with inject=true, sent as an extra frame offset_ms after each genuine one (next counter)")
    params = {"signals": (str, _REQUIRED), "value": (float, None), "scale": (float, 1.0), "offset": (float, 0.0),
              "inject": (bool, False), "offset_ms": (int, 5)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        spec = ctx.codec.spec(fault.target) if fault.target in ctx.tx_messages else None
        self.signals = tuple(s.strip() for s in self.p["signals"].split(",") if s.strip())
        if spec is not None:
            names = spec.signal_names
            bad = [s for s in self.signals if s not in names]
            if bad or not self.signals:
                raise FaultError(f"fault 'spoof': unknown signal(s) {', '.join(bad)} of {fault.target}; "
                                 f"valid: {', '.join(sorted(names))}")
            self._ranges = {s.name: (s.minimum, s.maximum) for s in spec.signals}
        self._pending: deque[TxFrame] = deque()

    def spoofed_values(self, values: dict[str, float]) -> dict[str, float]:
        out = dict(values)
        for s in self.signals:
            v = self.p["value"] if self.p["value"] is not None else self.p["scale"] * out[s] + self.p["offset"]
            lo, hi = self._ranges[s]
            out[s] = min(max(v, lo), hi)
        return out

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        values = self.spoofed_values(frame.values)
        if self.p["inject"]:
            counter = (frame.counter + 1) % COUNTER_MODULO
            data = self.ctx.codec.encode(frame.name, values, counter)
            t_send = t_s + self.p["offset_ms"] / 1000.0
            fr = TxFrame(frame.name, frame.spec, values, counter, _msg(frame.msg.arbitration_id, data, t_send))
            self._pending.append(fr)
            return None
        data = self.ctx.codec.encode(frame.name, values, frame.counter)
        return [TxFrame(frame.name, frame.spec, values, frame.counter,
                        self._mark(frame, data).msg)]

    def poll(self, t_s: float) -> list[TxFrame]:
        out = []
        while self._pending and self._pending[0].msg.timestamp <= t_s + _EPS:
            fr = self._pending.popleft()
            fr.msg.timestamp = t_s
            self.injected += 1
            out.append(fr)
        return out


@register("replay")
class ReplayFault(AttackKind):
    description = ("record the target's frames for record_s from the window start, re-send them from replay_at_s "
                   "(old counters and CRCs, old cadence); suppress_genuine silences the real sender meanwhile")
    params = {"record_s": (float, 1.0), "replay_at_s": (float, _REQUIRED), "suppress_genuine": (bool, False)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if self.p["record_s"] <= 0 or self.p["replay_at_s"] < fault.start_s + self.p["record_s"] - _EPS:
            raise FaultError("fault 'replay': record_s must be > 0 and replay_at_s ≥ start_s + record_s")
        self._recorded: list[tuple[float, TxFrame]] = []
        self._next = 0

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        start = self.fault.start_s
        if t_s < start + self.p["record_s"] - _EPS:
            self._recorded.append((t_s - start, frame.copy()))
            return None
        if t_s >= self.p["replay_at_s"] - _EPS and self.p["suppress_genuine"]:
            return []
        return None

    def poll(self, t_s: float) -> list[TxFrame]:
        if not self.fault.active(t_s) or t_s < self.p["replay_at_s"] - _EPS:
            return []
        out = []
        rel = t_s - self.p["replay_at_s"]
        while self._next < len(self._recorded) and self._recorded[self._next][0] <= rel + _EPS:
            _, fr = self._recorded[self._next]
            self._next += 1
            out.append(TxFrame(fr.name, fr.spec, dict(fr.values), fr.counter,
                               self._mark(fr, bytes(fr.msg.data), t_s).msg))
        return out


@register("flood")
class FloodFault(AttackKind):
    description = f"rate_hz extra frames/s (≤ {MAX_FRAME_RATE_HZ:g}) on the target's ID or frame_id; payload copy|random|zeros"
    params = {"rate_hz": (float, MAX_FRAME_RATE_HZ), "frame_id": (int, None), "payload": (str, "copy"),
              "seed": (int, 0)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if not 0 < self.p["rate_hz"] <= MAX_FRAME_RATE_HZ:
            raise FaultError(f"fault 'flood': rate_hz must be in (0, {MAX_FRAME_RATE_HZ:g}]")
        if self.p["payload"] not in ("copy", "random", "zeros"):
            raise FaultError("fault 'flood': payload must be copy, random or zeros")
        fid = self.p["frame_id"]
        if fid is not None and not 0 <= fid <= 0x7FF:
            raise FaultError("fault 'flood': frame_id must be an 11-bit ID")
        self.spec = ctx.codec.spec(fault.target)
        self.frame_id = self.spec.frame_id if fid is None else fid
        self.rng = random.Random(self.p["seed"])
        self._last: bytes = bytes(self.spec.length)
        self._emitted = 0

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if self.targets_frame(frame):
            self._last = bytes(frame.msg.data)
        return None

    def poll(self, t_s: float) -> list[TxFrame]:
        if not self.fault.active(t_s):
            return []
        due = _due(t_s - self.fault.start_s, self.p["rate_hz"])
        out = []
        n = self.spec.length or 8
        while self._emitted < due:
            self._emitted += 1
            if self.p["payload"] == "copy":
                data = self._last
            elif self.p["payload"] == "random":
                data = self.rng.randbytes(n)
            else:
                data = bytes(n)
            self.injected += 1
            out.append(TxFrame(self.spec.name, self.spec, {}, 0, _msg(self.frame_id, data, t_s)))
        return out


@register("spoof_tcu_frame")
class SpoofTcuFrameFault(AttackKind):
    description = "target = a TCU TX message: `count` frames with that ID and valid E2E, sent from the plant side"
    target_type = TARGET_TCU_MESSAGE
    params = {"count": (int, 1)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        tcu = ctx.codec.names_sent_by("TCU")
        if fault.target not in tcu:
            raise FaultError(f"fault 'spoof_tcu_frame': unknown TCU message {fault.target!r}; valid: {', '.join(tcu)}")
        self.spec = ctx.codec.spec(fault.target)
        self._sent = 0

    def poll(self, t_s: float) -> list[TxFrame]:
        if not self.fault.active(t_s) or self._sent >= self.p["count"]:
            return []
        values = {s.name: min(max(0.0, s.minimum), s.maximum) for s in self.spec.signals}
        data = self.ctx.codec.encode(self.spec.name, values, self._sent)
        self._sent += 1
        self.injected += 1
        return [TxFrame(self.spec.name, self.spec, values, self._sent - 1, _msg(self.spec.frame_id, data, t_s))]


# ---------------------------------------------------------------------------------- bus errors
@register("error_frames")
class ErrorFramesFault(MessageSetKind):
    description = "error-frame markers at rate_hz; each target frame (or *) lost with probability `loss`"
    params = {"rate_hz": (float, 1000.0), "loss": (float, 0.0), "seed": (int, 0)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if not 0 < self.p["rate_hz"] <= MAX_FRAME_RATE_HZ or not 0 <= self.p["loss"] <= 1:
            raise FaultError(f"fault 'error_frames': rate_hz in (0, {MAX_FRAME_RATE_HZ:g}], loss in [0, 1]")
        self.rng = random.Random(self.p["seed"])
        self._emitted = 0

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if self.targets_frame(frame) and self.rng.random() < self.p["loss"]:
            return []
        return None

    def poll(self, t_s: float) -> list[TxFrame]:
        if not self.fault.active(t_s):
            return []
        due = _due(t_s - self.fault.start_s, self.p["rate_hz"])
        out = []
        while self._emitted < due:
            self._emitted += 1
            self.injected += 1
            out.append(error_frame(t_s))
        return out


@register("bus_off")
class BusOffFault(AttackKind, TcuSideFault):
    description = ("the TCU's CAN controller is bus-off for the window: no frame to or from the TCU, "
                   "error-frame markers at the start, send() raises CanOperationError")
    target_type = TARGET_TCU
    params = {"error_frames": (int, 32)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if fault.target != "TCU":
            raise FaultError("fault 'bus_off': target must be TCU")
        self._markers_sent = False
        self.dropped = 0

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        self.dropped += 1
        return []

    def poll(self, t_s: float) -> list[TxFrame]:
        if self._markers_sent or not self.fault.active(t_s):
            return []
        self._markers_sent = True
        self.injected += self.p["error_frames"]
        return [error_frame(t_s) for _ in range(self.p["error_frames"])]

    def send_error(self, msg: can.Message, t_s: float) -> BaseException | None:
        return can.CanOperationError("bus-off (emulated)")

    def tcu_send_error(self, t_s: float) -> BaseException | None:
        return can.CanOperationError("bus-off (emulated)") if self.fault.active(t_s) else None

    def tcu_rx_blocked(self, t_s: float) -> bool:
        return self.fault.active(t_s)


@register("send_error")
class SendErrorFault(MessageSetKind):
    description = "the plant shell's send() raises CanOperationError for the target message(s) (or *)"

    def send_error(self, msg: can.Message, t_s: float) -> BaseException | None:
        spec = self.ctx.codec.spec_by_id(msg.arbitration_id)
        if spec is not None and spec.name in self.names:
            self.injected += 1
            return can.CanOperationError("send() failed (injected)")
        return None


@register("tcu_send_error")
class TcuSendErrorFault(AttackKind, TcuSideFault):
    description = "target TCU: its send() raises OSError in every `every`-th cycle of the window (applied by the bench)"
    target_type = TARGET_TCU
    params = {"every": (int, 1)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if fault.target != "TCU" or self.p["every"] < 1:
            raise FaultError("fault 'tcu_send_error': target must be TCU and every ≥ 1")
        self._n = 0

    def tcu_send_error(self, t_s: float) -> BaseException | None:
        if not self.fault.active(t_s):
            return None
        self._n += 1
        if (self._n - 1) % self.p["every"]:
            return None
        self.injected += 1
        return OSError(105, "No buffer space available (injected)")

    def tcu_rx_blocked(self, t_s: float) -> bool:
        return False


# ---------------------------------------------------------------------------------- plant
@register("clutch_jam")
class ClutchJamFault(PlantFaultKind):
    description = "the clutch actuator jams where it is, without the CAS fault flag (silent stuck; rate limit 0)"
    target_type = TARGET_CLUTCH

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        self._saved: dict[int, float] = {}

    @staticmethod
    def _actuator(plant: Any, c: int) -> Any:
        return plant._clutch[c - 1]  # noqa: SLF001 - the emulator's own plant, no public hook for this

    def start(self, plant: Any, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            act = self._actuator(plant, c)
            self._saved[c] = act.rate_mm_s
            act.rate_mm_s = 0.0
            act._h = -1.0  # noqa: SLF001 - invalidate its cached step constants

    def end(self, plant: Any, t_s: float) -> None:
        for c, rate in self._saved.items():
            act = self._actuator(plant, c)
            act.rate_mm_s = rate
            act._h = -1.0  # noqa: SLF001


def attack_kinds(schedule: Any) -> list[FaultKind]:
    """The kinds of a :class:`~plant_emulator.faults.FaultSchedule` defined in this module."""
    return [k for k in schedule.kinds if isinstance(k, (AttackKind, ClutchJamFault))]


def tcu_side_kinds(schedule: Any) -> list[TcuSideFault]:
    return [k for k in schedule.kinds if isinstance(k, TcuSideFault)]
