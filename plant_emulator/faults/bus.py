"""Bus-level fault kinds: they act on the frames the emulator is about to send.

Every kind here sees each outgoing frame (:class:`~plant_emulator.faults.base.TxFrame`: message
name, physical values, E2E counter and the encoded ``can.Message``) through ``on_frame`` and may
drop, change, multiply or hold it; ``poll`` releases held frames or injects new ones each
millisecond; ``send_error`` lets a kind make the real-time shell's ``send()`` fail. Frames are
judged by the millisecond they are produced in. Frames a kind *creates* or *rewrites* carry
``msg.channel == ATTACK_CHANNEL`` so a bench can count injected / rejected / used frames; E2E
protection of rewritten frames goes through the codec (the CRC is public: anyone can compute it).

Maximum flood rate: an 8-byte standard frame is 111 bits + stuffing (≤ 24) + 3 bits interframe
space; at 500 kbit/s that is 3700–4300 frames/s, so :data:`MAX_FRAME_RATE_HZ` = 4000.
"""

from __future__ import annotations

import random
from collections import deque
from typing import ClassVar

import can

from hevcan.codec import COUNTER_MODULO

from .base import (
    _EPS,
    _REQUIRED,
    MAX_FRAME_RATE_HZ,
    TARGET_NODE,
    TARGET_TCU_MESSAGE,
    AttackKind,
    Fault,
    FaultContext,
    FaultError,
    FaultKind,
    MessageSetKind,
    ParamSpec,
    TxFrame,
    _copy_msg,
    _due,
    _msg,
    error_frame,
    register,
)


@register("drop")
class DropFault(FaultKind):
    description = "frames of the target message are not sent"

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        return [] if self.targets_frame(frame) else None


@register("silence_node")
class SilenceNodeFault(FaultKind):
    description = "no frame of any message the target node sends"
    target_type = TARGET_NODE

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        self._names = frozenset(ctx.nodes[fault.target])

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        return [] if frame.name in self._names else None


@register("delay")
class DelayFault(FaultKind):
    description = "frames of the target message are held delay_ms before they are sent (order kept)"
    params: ClassVar[ParamSpec] = {"delay_ms": (float, _REQUIRED)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if self.p["delay_ms"] < 0:
            raise FaultError("fault 'delay': delay_ms must be ≥ 0")
        self._held: deque[tuple[float, TxFrame]] = deque()

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        self._held.append((t_s + self.p["delay_ms"] / 1000.0, frame))
        return []

    def poll(self, t_s: float) -> list[TxFrame]:
        out = []
        while self._held and self._held[0][0] <= t_s + _EPS:
            _, frame = self._held.popleft()
            frame.msg = _copy_msg(frame.msg, timestamp=t_s)
            out.append(frame)
        return out


@register("duplicate")
class DuplicateFault(FaultKind):
    description = "each frame of the target message is sent 1 + copies times (identical bytes)"
    params: ClassVar[ParamSpec] = {"copies": (int, 1)}

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        return [frame] + [frame.copy() for _ in range(max(0, self.p["copies"]))]


@register("freeze_counter")
class FreezeCounterFault(FaultKind):
    description = ("the alive counter stays at the last value sent before the window (valid CRC), "
                   "so the receiver sees REPEATED; the sender's sequence resumes afterwards")

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        self._frozen: int | None = None

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        if self._frozen is None:
            last = self.ctx.last_counter.get(frame.name)
            self._frozen = last if last is not None else frame.counter
        if frame.counter == self._frozen:
            return None
        return [self.ctx.reencode(frame, self._frozen)]


@register("corrupt_crc")
class CorruptCrcFault(FaultKind):
    description = "the E2E CHECKSUM byte of each frame of the target message is inverted"
    params: ClassVar[ParamSpec] = {"xor": (int, 0xFF)}

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        mask = self.p["xor"] & 0xFF or 0xFF
        data = bytearray(frame.msg.data)
        data[0] ^= mask
        frame.msg = _copy_msg(frame.msg, bytes(data))
        return [frame]


@register("reorder")
class ReorderFault(AttackKind):
    description = ("frames of the target are swapped pairwise: frame i (i mod every = 0) is held and sent right "
                   "after frame i+1 (every=2: every pair swapped)")
    params: ClassVar[ParamSpec] = {"every": (int, 2)}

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
    params: ClassVar[ParamSpec] = {"probability": (float, _REQUIRED), "seed": (int, 0)}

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
    params: ClassVar[ParamSpec] = {"probability": (float, _REQUIRED), "seed": (int, 1)}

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


@register("counter_jump")
class CounterJumpFault(AttackKind):
    description = "the alive counter jumps by `jump` at the window start and keeps the offset (valid CRC)"
    params: ClassVar[ParamSpec] = {"jump": (int, 5)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if self.p["jump"] % COUNTER_MODULO in (0, 1):
            raise FaultError("fault 'counter_jump': jump mod 16 must not be 0 or 1 (that is no jump)")

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame) or not frame.spec.protected:
            return None
        counter = (frame.counter + self.p["jump"]) % COUNTER_MODULO
        return [self._mark(frame, self.ctx.codec.with_counter(frame.spec, bytes(frame.msg.data), counter))]


@register("bad_length")
class BadLengthFault(AttackKind):
    description = "frames truncated or zero-padded to `length` bytes (DLC mismatch)"
    params: ClassVar[ParamSpec] = {"length": (int, 7)}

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
    params: ClassVar[ParamSpec] = {"bits": (int, 1), "recompute_crc": (bool, False), "seed": (int, 0)}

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
        out = self.ctx.codec.protect(frame.spec, data) if self.p["recompute_crc"] else bytes(data)
        return [self._mark(frame, out)]


@register("spoof")
class SpoofFault(AttackKind):
    description = ("valid-E2E frames with changed signals (value, or scale*x+offset), rewritten in place or, "
                   "with inject=true, sent as an extra frame offset_ms after each genuine one (next counter)")
    params: ClassVar[ParamSpec] = {"signals": (str, _REQUIRED), "value": (float, None), "scale": (float, 1.0), "offset": (float, 0.0),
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
    params: ClassVar[ParamSpec] = {"record_s": (float, 1.0), "replay_at_s": (float, _REQUIRED), "suppress_genuine": (bool, False)}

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
    params: ClassVar[ParamSpec] = {"rate_hz": (float, MAX_FRAME_RATE_HZ), "frame_id": (int, None), "payload": (str, "copy"),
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
    params: ClassVar[ParamSpec] = {"count": (int, 1)}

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
    params: ClassVar[ParamSpec] = {"rate_hz": (float, 1000.0), "loss": (float, 0.0), "seed": (int, 0)}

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


@register("send_error")
class SendErrorFault(MessageSetKind):
    description = "the plant shell's send() raises CanOperationError for the target message(s) (or *)"

    def send_error(self, msg: can.Message, t_s: float) -> BaseException | None:
        spec = self.ctx.codec.spec_by_id(msg.arbitration_id)
        if spec is not None and spec.name in self.names:
            self.injected += 1
            return can.CanOperationError("send() failed (injected)")
        return None

