"""The fault vocabulary: :class:`Fault` data, the :class:`FaultKind` base and its registry.

A :class:`Fault` is data (``kind``, ``target``, ``start_s``, ``duration_s``, ``params``), e.g. from
a scenario's ``[[faults]]`` tables. Its behaviour is a :class:`FaultKind` subclass registered
under the kind's name with :func:`register`; :data:`FAULT_KINDS` is the registry. A fault is
active for ``start_s <= t < start_s + duration_s`` (``duration_s`` omitted = until the end).

Everything a kind may use is on the :class:`FaultContext` (the codec — E2E protection goes
through it —, the emulator's transmit vocabulary, the last counters sent) and, for plant kinds,
the :class:`PlantFaultHooks` protocol (the public fault hooks of the plant).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar, Protocol

import can

from hevcan.codec import CanCodec, MessageSpec

from ..errors import FaultError
from ..plantcan import TX_MESSAGES, TX_MESSAGES_BY_NODE
from ..sensors import SENSOR_NAMES

_EPS = 1e-9
_REQUIRED = object()

#: A kind's parameters: name → (type, default); default ``_REQUIRED`` = mandatory, ``None`` = optional.
ParamSpec = dict[str, tuple[type, Any]]

ATTACK_CHANNEL = "attack"
MAX_FRAME_RATE_HZ = 4000.0
POLL_STEP_S = 0.001  # FaultKind.poll is called once per emulator millisecond

LAYER_BUS = "bus"
LAYER_PLANT = "plant"
LAYER_TCU = "tcu"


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
    def from_dict(cls, entry: Mapping[str, Any]) -> Fault:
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

    def copy(self) -> TxFrame:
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



class PlantFaultHooks(Protocol):
    """What plant-level kinds may do to the plant (``plant_emulator.driveline.Plant`` offers it)."""

    def truth(self) -> Any: ...

    def set_sensor_fault(self, name: str, kind: str = "stuck", value: float | None = None) -> None: ...

    def clear_sensor_fault(self, name: str) -> None: ...

    def set_friction_scale(self, clutch: int, scale: float) -> None: ...

    def set_actuator_fault(self, clutch: int, stuck_at_mm: float | None) -> None: ...

    def set_actuator_jam(self, clutch: int, jammed: bool) -> None: ...


# ----------------------------------------------------------------------------------------------
# kinds
# ----------------------------------------------------------------------------------------------
TARGET_MESSAGE = "message"
TARGET_NODE = "node"
TARGET_SENSOR = "sensor"
TARGET_CLUTCH = "clutch"
CLUTCH_TARGETS = {"clutch1": (1,), "clutch2": (2,), "both": (1, 2)}
TARGET_MESSAGES = "messages"  # a plant TX message, a comma-separated list of them, or "*"
TARGET_TCU_MESSAGE = "tcu_message"
TARGET_TCU = "tcu"


class FaultKind:
    """Behaviour of one fault kind; one instance per scheduled :class:`Fault`."""

    name: ClassVar[str] = ""
    layer: ClassVar[str] = LAYER_BUS  # LAYER_BUS, LAYER_PLANT or LAYER_TCU
    target_type: ClassVar[str] = TARGET_MESSAGE
    #: parameter name → (type, default); default ``_REQUIRED`` = mandatory; ``None`` = optional
    params: ClassVar[ParamSpec] = {}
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
    def start(self, plant: PlantFaultHooks, t_s: float) -> None:
        """The window opens (plant faults call the plant's fault hooks here)."""

    def end(self, plant: PlantFaultHooks, t_s: float) -> None:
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


class PlantFaultKind(FaultKind):
    layer = LAYER_PLANT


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
    return math.ceil((elapsed_s + POLL_STEP_S) * rate_hz - 1e-6)


def is_attack_frame(msg: can.Message) -> bool:
    return msg.channel == ATTACK_CHANNEL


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

