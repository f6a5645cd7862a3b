"""The fault schedule of a scenario: every kind instance, applied in schedule order by layer."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import can

from hevcan.codec import CanCodec

from .base import (
    _REQUIRED,
    FAULT_KINDS,
    LAYER_PLANT,
    AttackKind,
    Fault,
    FaultContext,
    FaultKind,
    PlantFaultHooks,
    TcuSideFault,
    TxFrame,
    validate_fault,
)
from .plant import ClutchJamFault


class FaultSchedule:
    """All faults of a scenario, applied in schedule order."""

    def __init__(self, faults: Iterable[Fault], codec: CanCodec) -> None:
        self.ctx = FaultContext(codec)
        self.faults = tuple(faults)
        self.kinds: list[FaultKind] = []
        for f in self.faults:
            cls = validate_fault(f, self.ctx)
            self.kinds.append(cls(f, self.ctx))
        self._bus = [k for k in self.kinds if k.layer != LAYER_PLANT]  # TCU-side kinds may act on frames too
        self._plant = [k for k in self.kinds if k.layer == LAYER_PLANT]
        self.applied: dict[str, int] = {}  # frames affected per kind name

    def __bool__(self) -> bool:
        return bool(self.kinds)

    @property
    def tcu_side(self) -> list[Any]:
        """Kinds that also act on the TCU's side of the boundary (``tcu_rx_blocked`` /
        ``tcu_send_error``, applied by the lockstep engine)."""
        return [k for k in self.kinds if isinstance(k, TcuSideFault)]

    def update_plant(self, plant: PlantFaultHooks, t_s: float) -> None:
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


def attack_kinds(schedule: Any) -> list[FaultKind]:
    """The attack and bus-error kinds of a schedule (those counting the frames they inject) and
    ``clutch_jam``."""
    return [k for k in schedule.kinds if isinstance(k, (AttackKind, ClutchJamFault))]


def tcu_side_kinds(schedule: Any) -> list[TcuSideFault]:
    """The kinds of a schedule acting on the TCU's side of the boundary."""
    return [k for k in schedule.kinds if isinstance(k, TcuSideFault)]

