"""Fault injection: a schedule of faults applied at the bus boundary and in the plant.

Vocabulary
----------
A :class:`Fault` is data (``kind``, ``target``, ``start_s``, ``duration_s``, ``params``), e.g. from
a scenario's ``[[faults]]`` tables. Its behaviour is a :class:`FaultKind` subclass registered
under the kind's name with :func:`register`; :data:`FAULT_KINDS` is the registry. A fault is
active for ``start_s <= t < start_s + duration_s`` (``duration_s`` omitted = until the end).

Two layers:

* ``bus`` kinds see every frame the emulator is about to send (:class:`TxFrame`: message name,
  physical values, E2E counter and the encoded ``can.Message``) through :meth:`FaultKind.on_frame`
  and may drop, change, multiply or hold it; :meth:`FaultKind.poll` releases held frames or
  injects new ones each millisecond; :meth:`FaultKind.send_error` lets a kind make the real-time
  shell's ``send()`` fail. Frames are judged by the millisecond they are produced in.
* ``plant`` kinds call the plant's fault hooks when their window opens (:meth:`FaultKind.start`)
  and undo them when it closes (:meth:`FaultKind.end`).

Kinds shipped here: ``drop``, ``delay`` (``delay_ms``), ``duplicate`` (``copies``),
``freeze_counter``, ``corrupt_crc``, ``silence_node`` (target = DBC node), ``sensor_stuck``
(``value``, default = the reading when the fault starts), ``sensor_offset`` (``value``),
``friction_step`` (``scale`` of the true μ; target ``clutch1``/``clutch2``/``both``),
``actuator_fault`` (``stuck_at_mm``, default = current position; sets the CAS fault flag).

Extending (reorder, counter jump, bit flips, spoofing, replay, flood, error frames, bus-off,
``send()`` raising): subclass :class:`FaultKind`, declare ``layer``, ``target_type`` and
``params``, override the hooks you need and decorate with ``@register("name")``. Everything a
kind needs (codec, transmit names, node map) is on the :class:`FaultContext`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, ClassVar, Iterable, Mapping

import can

from hevcan.codec import CanCodec, MessageSpec

from .plantcan import TX_MESSAGES, TX_MESSAGES_BY_NODE
from .sensors import SENSOR_NAMES

_EPS = 1e-9
_REQUIRED = object()


class FaultError(ValueError):
    """A fault entry is malformed (unknown kind, target or parameter, wrong type)."""


# ----------------------------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Fault:
    """One scheduled fault (pure data)."""

    kind: str
    target: str
    start_s: float
    duration_s: float = math.inf
    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def active(self, t_s: float) -> bool:
        return self.start_s - _EPS <= t_s < self.end_s - _EPS

    @classmethod
    def from_dict(cls, entry: Mapping[str, Any]) -> "Fault":
        """Build from a scenario table: ``kind``, ``target``, ``start_s``, optional ``duration_s``,
        every other key is a kind parameter. Validates kind, target and parameters."""
        if not isinstance(entry, Mapping):
            raise FaultError(f"a fault must be a table, got {entry!r}")
        data = dict(entry)
        missing = [k for k in ("kind", "target", "start_s") if k not in data]
        if missing:
            raise FaultError(f"fault {entry!r} lacks {', '.join(missing)}")
        kind = data.pop("kind")
        target = data.pop("target")
        if not isinstance(kind, str) or not isinstance(target, str):
            raise FaultError(f"fault kind and target must be strings, got {kind!r}, {target!r}")
        try:
            start = _as_float(data.pop("start_s"), "start_s")
            duration = _as_float(data.pop("duration_s", math.inf), "duration_s")
        except FaultError as exc:
            raise FaultError(f"fault {kind!r}: {exc}") from None
        if start < 0 or not duration > 0:
            raise FaultError(f"fault {kind!r}: start_s must be ≥ 0 and duration_s > 0")
        fault = cls(kind, target, start, duration, data)
        validate_fault(fault)
        return fault


def _as_float(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FaultError(f"{name} expects a number, got {value!r}")
    return float(value)


@dataclass
class TxFrame:
    """A frame on its way out: what the bus-layer faults operate on."""

    name: str
    spec: MessageSpec
    values: dict[str, float]
    counter: int
    msg: can.Message

    def copy(self) -> "TxFrame":
        return TxFrame(self.name, self.spec, dict(self.values), self.counter, _copy_msg(self.msg))


def _copy_msg(msg: can.Message, data: bytes | None = None, timestamp: float | None = None) -> can.Message:
    return can.Message(
        arbitration_id=msg.arbitration_id,
        data=msg.data if data is None else data,
        is_extended_id=msg.is_extended_id,
        dlc=msg.dlc,
        timestamp=msg.timestamp if timestamp is None else timestamp,
        is_error_frame=msg.is_error_frame,
    )


@dataclass
class FaultContext:
    """What fault kinds may use: the codec and the emulator's transmit vocabulary."""

    codec: CanCodec
    tx_messages: tuple[str, ...] = TX_MESSAGES
    nodes: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: dict(TX_MESSAGES_BY_NODE))
    sensors: tuple[str, ...] = SENSOR_NAMES
    last_counter: dict[str, int] = field(default_factory=dict)  # last counter sent per message

    def reencode(self, frame: TxFrame, counter: int) -> TxFrame:
        """A copy of ``frame`` with a valid E2E CRC for ``counter``."""
        data = self.codec.encode(frame.name, frame.values, counter)
        return TxFrame(frame.name, frame.spec, dict(frame.values), counter, _copy_msg(frame.msg, data))


# ----------------------------------------------------------------------------------------------
# kinds
# ----------------------------------------------------------------------------------------------
TARGET_MESSAGE = "message"
TARGET_NODE = "node"
TARGET_SENSOR = "sensor"
TARGET_CLUTCH = "clutch"
CLUTCH_TARGETS = {"clutch1": (1,), "clutch2": (2,), "both": (1, 2)}


class FaultKind:
    """Behaviour of one fault kind; one instance per scheduled :class:`Fault`."""

    name: ClassVar[str] = ""
    layer: ClassVar[str] = "bus"  # "bus" or "plant"
    target_type: ClassVar[str] = TARGET_MESSAGE
    #: parameter name → (type, default); default ``_REQUIRED`` = mandatory; ``None`` = optional
    params: ClassVar[dict[str, tuple[type, Any]]] = {}
    description: ClassVar[str] = ""

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        self.fault = fault
        self.ctx = ctx
        self.p = resolve_params(type(self), fault)
        self.started = False
        self.ended = False

    # -- bus layer --
    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        """Called for each outgoing frame produced while the fault is active.
        Return ``None`` to leave it, or the list of frames to send instead (``[]`` drops it)."""
        return None

    def poll(self, t_s: float) -> list[TxFrame]:
        """Called every millisecond (active or not): frames to send now (held or injected)."""
        return []

    def send_error(self, msg: can.Message, t_s: float) -> BaseException | None:
        """Real-time shell hook: an exception ``send()`` should raise for ``msg`` (None = send)."""
        return None

    # -- plant layer --
    def start(self, plant: Any, t_s: float) -> None:
        """The window opens (plant faults call the plant's fault hooks here)."""

    def end(self, plant: Any, t_s: float) -> None:
        """The window closes: undo :meth:`start`."""

    # -- helpers --
    def targets_frame(self, frame: TxFrame) -> bool:
        return frame.name == self.fault.target


FAULT_KINDS: dict[str, type[FaultKind]] = {}


def register(name: str) -> Callable[[type[FaultKind]], type[FaultKind]]:
    """Class decorator adding a :class:`FaultKind` to :data:`FAULT_KINDS` under ``name``."""

    def deco(cls: type[FaultKind]) -> type[FaultKind]:
        if name in FAULT_KINDS:
            raise ValueError(f"fault kind {name!r} registered twice")
        cls.name = name
        FAULT_KINDS[name] = cls
        return cls

    return deco


def resolve_params(cls: type[FaultKind], fault: Fault) -> dict[str, Any]:
    unknown = sorted(set(fault.params) - set(cls.params))
    if unknown:
        valid = ", ".join(sorted(cls.params)) or "none"
        raise FaultError(f"fault {fault.kind!r}: unknown parameter(s) {', '.join(unknown)}; valid: {valid}")
    out: dict[str, Any] = {}
    for pname, (ptype, default) in cls.params.items():
        if pname not in fault.params:
            if default is _REQUIRED:
                raise FaultError(f"fault {fault.kind!r} needs parameter {pname!r} ({ptype.__name__})")
            out[pname] = default
            continue
        value = fault.params[pname]
        if ptype is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            out[pname] = float(value)
        elif ptype is int and isinstance(value, int) and not isinstance(value, bool):
            out[pname] = value
        elif ptype is int and isinstance(value, float) and value.is_integer():
            out[pname] = int(value)
        elif isinstance(value, ptype) and not (ptype is not bool and isinstance(value, bool)):
            out[pname] = value
        else:
            raise FaultError(
                f"fault {fault.kind!r}: parameter {pname!r} expects {ptype.__name__}, got {value!r}"
            )
    return out


def _validate_target(cls: type[FaultKind], fault: Fault, ctx: FaultContext | None) -> None:
    tt = cls.target_type
    if tt == TARGET_MESSAGE:
        choices: Iterable[str] = ctx.tx_messages if ctx else TX_MESSAGES
    elif tt == TARGET_NODE:
        choices = ctx.nodes if ctx else TX_MESSAGES_BY_NODE
    elif tt == TARGET_SENSOR:
        choices = ctx.sensors if ctx else SENSOR_NAMES
    elif tt == TARGET_CLUTCH:
        choices = CLUTCH_TARGETS
    else:
        return
    choices = list(choices)
    if fault.target not in choices:
        raise FaultError(
            f"fault {fault.kind!r}: unknown {tt} {fault.target!r}; valid: {', '.join(choices)}"
        )


def validate_fault(fault: Fault, ctx: FaultContext | None = None) -> type[FaultKind]:
    """Check kind, target and parameters; return the kind class."""
    cls = FAULT_KINDS.get(fault.kind)
    if cls is None:
        raise FaultError(f"unknown fault kind {fault.kind!r}; valid kinds: {', '.join(sorted(FAULT_KINDS))}")
    _validate_target(cls, fault, ctx)
    resolve_params(cls, fault)
    return cls


# ---------------------------------------------------------------------------------- bus kinds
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
    params = {"delay_ms": (float, _REQUIRED)}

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
    params = {"copies": (int, 1)}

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
    params = {"xor": (int, 0xFF)}

    def on_frame(self, frame: TxFrame, t_s: float) -> list[TxFrame] | None:
        if not self.targets_frame(frame):
            return None
        mask = self.p["xor"] & 0xFF or 0xFF
        data = bytearray(frame.msg.data)
        data[0] ^= mask
        frame.msg = _copy_msg(frame.msg, bytes(data))
        return [frame]


# -------------------------------------------------------------------------------- plant kinds
class PlantFaultKind(FaultKind):
    layer = "plant"


@register("sensor_stuck")
class SensorStuckFault(PlantFaultKind):
    description = "a sensor reading (SensorReadings field) freezes at value, default its current reading"
    target_type = TARGET_SENSOR
    params = {"value": (float, None)}

    def start(self, plant: Any, t_s: float) -> None:
        plant.set_sensor_fault(self.fault.target, "stuck", self.p["value"])

    def end(self, plant: Any, t_s: float) -> None:
        plant.clear_sensor_fault(self.fault.target)


@register("sensor_offset")
class SensorOffsetFault(PlantFaultKind):
    description = "a sensor reading (CAN units) is offset by value"
    target_type = TARGET_SENSOR
    params = {"value": (float, _REQUIRED)}

    def start(self, plant: Any, t_s: float) -> None:
        plant.set_sensor_fault(self.fault.target, "offset", self.p["value"])

    def end(self, plant: Any, t_s: float) -> None:
        plant.clear_sensor_fault(self.fault.target)


@register("friction_step")
class FrictionStepFault(PlantFaultKind):
    description = "the true friction coefficient of the clutch(es) is multiplied by scale"
    target_type = TARGET_CLUTCH
    params = {"scale": (float, _REQUIRED)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if not self.p["scale"] >= 0:
            raise FaultError("fault 'friction_step': scale must be ≥ 0")

    def start(self, plant: Any, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            plant.set_friction_scale(c, self.p["scale"])

    def end(self, plant: Any, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            plant.set_friction_scale(c, 1.0)


@register("actuator_fault")
class ActuatorFault(PlantFaultKind):
    description = "the clutch actuator sticks at stuck_at_mm (default: where it is) and flags a fault"
    target_type = TARGET_CLUTCH
    params = {"stuck_at_mm": (float, None)}

    def start(self, plant: Any, t_s: float) -> None:
        truth = plant.truth()
        for c in CLUTCH_TARGETS[self.fault.target]:
            pos = self.p["stuck_at_mm"]
            if pos is None:
                pos = truth.clutch1_position_mm if c == 1 else truth.clutch2_position_mm
            plant.set_actuator_fault(c, pos)

    def end(self, plant: Any, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            plant.set_actuator_fault(c, None)


# ----------------------------------------------------------------------------------------------
# schedule
# ----------------------------------------------------------------------------------------------
class FaultSchedule:
    """All faults of a scenario, applied in schedule order."""

    def __init__(self, faults: Iterable[Fault], codec: CanCodec) -> None:
        self.ctx = FaultContext(codec)
        self.faults = tuple(faults)
        self.kinds: list[FaultKind] = []
        for f in self.faults:
            cls = validate_fault(f, self.ctx)
            self.kinds.append(cls(f, self.ctx))
        self._bus = [k for k in self.kinds if k.layer == "bus"]
        self._plant = [k for k in self.kinds if k.layer == "plant"]
        self.applied: dict[str, int] = {}  # frames affected per kind name

    def __bool__(self) -> bool:
        return bool(self.kinds)

    @property
    def tcu_side(self) -> list[Any]:
        """Kinds that also act on the TCU's side of the boundary (``tcu_rx_blocked`` /
        ``tcu_send_error``, applied by the lockstep engine)."""
        return [k for k in self.kinds if hasattr(k, "tcu_rx_blocked")]

    def update_plant(self, plant: Any, t_s: float) -> None:
        """Open/close the windows of plant faults at ``t_s`` (before the plant step)."""
        for k in self._plant:
            if not k.started and k.fault.active(t_s):
                k.start(plant, t_s)
                k.started = True
            elif k.started and not k.ended and not k.fault.active(t_s):
                k.end(plant, t_s)
                k.ended = True

    def process(self, frames: list[TxFrame], t_s: float) -> list[TxFrame]:
        """Pass frames produced at ``t_s`` through the active bus faults; add polled frames."""
        if not self._bus:
            return frames
        for k in self._bus:
            if not k.fault.active(t_s):
                continue
            out: list[TxFrame] = []
            for fr in frames:
                res = k.on_frame(fr, t_s)
                if res is None:
                    out.append(fr)
                else:
                    out.extend(res)
                    self.applied[k.name] = self.applied.get(k.name, 0) + 1
            frames = out
        for k in self._bus:
            frames.extend(k.poll(t_s))
        return frames

    def note_sent(self, frame: TxFrame) -> None:
        self.ctx.last_counter[frame.name] = frame.msg.data[1] & 0x0F if frame.spec.protected else 0

    def send_error(self, msg: can.Message, t_s: float) -> BaseException | None:
        for k in self._bus:
            if k.fault.active(t_s):
                err = k.send_error(msg, t_s)
                if err is not None:
                    return err
        return None

    def active(self, t_s: float) -> list[Fault]:
        return [k.fault for k in self.kinds if k.fault.active(t_s)]


def describe_kinds() -> str:
    """One line per registered kind (for ``--help`` / error messages)."""
    lines = []
    for name in sorted(FAULT_KINDS):
        cls = FAULT_KINDS[name]
        ps = ", ".join(
            f"{p}" + ("" if d is _REQUIRED else f"={d!r}") for p, (_t, d) in cls.params.items()
        )
        lines.append(f"{name} [{cls.layer}, target={cls.target_type}{', ' + ps if ps else ''}]: {cls.description}")
    return "\n".join(lines)


from . import attacks as _attacks  # noqa: E402,F401 - registers the attack / bus-error kinds (issue 8)
