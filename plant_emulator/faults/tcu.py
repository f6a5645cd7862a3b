"""TCU-side fault kinds: they act on the TCU's side of the bus boundary.

The emulator cannot reach the TCU; these kinds say what should happen there and the lockstep
engine applies it (:class:`~plant_emulator.faults.base.TcuSideFault`: ``tcu_rx_blocked`` — the
TCU receives nothing —, ``tcu_send_error`` — its ``send()`` raises). ``bus_off`` also acts on the
plant's frames (every frame to and from the TCU is lost, error-frame markers open the window).
"""

from __future__ import annotations

from typing import ClassVar

import can

from .base import (
    LAYER_TCU,
    TARGET_TCU,
    AttackKind,
    Fault,
    FaultContext,
    FaultError,
    ParamSpec,
    TcuSideFault,
    TxFrame,
    error_frame,
    register,
)


@register("bus_off")
class BusOffFault(AttackKind, TcuSideFault):
    description = ("the TCU's CAN controller is bus-off for the window: no frame to or from the TCU, "
                   "error-frame markers at the start, send() raises CanOperationError")
    layer = LAYER_TCU
    target_type = TARGET_TCU
    params: ClassVar[ParamSpec] = {"error_frames": (int, 32)}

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


@register("tcu_send_error")
class TcuSendErrorFault(AttackKind, TcuSideFault):
    description = "target TCU: its send() raises OSError in every `every`-th cycle of the window (applied by the bench)"
    layer = LAYER_TCU
    target_type = TARGET_TCU
    params: ClassVar[ParamSpec] = {"every": (int, 1)}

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

