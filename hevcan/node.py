"""The node protocol: what a bus participant offers to an asyncio shell or a lockstep engine.

A node owns no bus and no clock. The shell (real time) or the lockstep engine (simulated time)
delivers received frames with their time and asks the node for the frames due at a time. The same
node object therefore runs on a wall-clock ticker and in deterministic simulated time.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import can

from hevcan.supervision import FrameVerdict


@runtime_checkable
class BusNode(Protocol):
    """A participant on the CAN bus (the TCU, the plant emulator)."""

    def on_message(self, msg: can.Message, t_s: float) -> FrameVerdict | None:
        """A frame was received at ``t_s`` (seconds on the node's clock); the node may return its
        receive supervision's verdict on it (observers of a lockstep run count them)."""
        ...

    def step(self, t_s: float) -> list[can.Message]:
        """Advance the node to ``t_s`` and return the frames it sends now."""
        ...
