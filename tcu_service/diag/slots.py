"""``TickSlots``: diagnostic work runs only where it cannot delay a 10 ms tick.

Every piece of diagnostic work on the TCU's event loop — running the ISO-TP state machine over
received frames, handling a UDS request, sending response frames, the 0x78 responsePending
checks — is *submitted* here instead of being run where it arose (a frame's reception, a timer).
It runs only in a *slot*:

* right after a tick's frames are sent (:meth:`TickSlots.after_tick`, called by the asyncio
  shell): a new period's budget starts and the queued work runs;
* at any other moment as long as the next tick is at least ``guard_s`` away and this period's
  diagnostic work has not used up ``budget_s``.

Work that would start inside the guard window before a deadline waits for the slot after that
tick, so no diagnostic work is ever running when a tick is due (unless a single unit outlasts
``guard_s``: counted in :attr:`TickSlots.overlaps`). One unit runs per event-loop iteration, so
received frames are read in between. The ticker tells the next deadline
(:meth:`tcu_service.ticker.Ticker.next_deadline_s`); the decision itself is the pure
:func:`slot_open`.

Latency cost for the tester: a request that arrives inside the guard window is answered after
the next tick, at most ``guard_s`` plus one tick later — far below P2 = 50 ms.
"""

from __future__ import annotations

import asyncio
import collections
import time
from collections.abc import Callable

from tcu_service.ticker import LatenessStats

#: no diagnostic work starts less than this before the next tick (≫ one unit: p99 ≈ 0.3 ms loaded)
GUARD_S = 0.002
#: diagnostic work per 10 ms period at most (the rest of the period stays for the TCU and the host)
BUDGET_S = 0.003


def slot_open(until_tick_s: float, spent_s: float, guard_s: float = GUARD_S, budget_s: float = BUDGET_S) -> bool:
    """May a unit of diagnostic work start now?

    Parameters
    ----------
    until_tick_s : time to the next tick's deadline (negative: the tick is due or late).
    spent_s : diagnostic work already done in this period.
    guard_s, budget_s : see the module docstring.
    """
    return until_tick_s >= guard_s and spent_s < budget_s


class TickSlots:
    """Queue of diagnostic work run in the slots between ticks (see the module docstring).

    Parameters
    ----------
    loop : the TCU's event loop (every method is called in its thread).
    next_deadline_s : the next tick's deadline on the ``time.monotonic()`` clock (``inf`` before
        the ticker runs).
    guard_s, budget_s : see :func:`slot_open`.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, next_deadline_s: Callable[[], float],
                 guard_s: float = GUARD_S, budget_s: float = BUDGET_S) -> None:
        self.loop = loop
        self.next_deadline_s = next_deadline_s
        self.guard_s = guard_s
        self.budget_s = budget_s
        self._queue: collections.deque[Callable[[], None]] = collections.deque()
        self._scheduled = False
        self._closed = False
        self.spent_s = 0.0
        self.units = 0  # units of work run
        self.deferred = 0  # units that had to wait for a slot (guard window or budget)
        self.overlaps = 0  # units still running when a tick was due (should stay 0)
        self.work = LatenessStats(range_s=0.010)  # duration of each unit

    def submit(self, fn: Callable[[], None]) -> None:
        """Run ``fn()`` in the next slot (now-ish if one is open)."""
        if self._closed:
            return
        self._queue.append(fn)
        if not self._kick():
            self.deferred += 1

    def is_open(self) -> bool:
        return slot_open(self.next_deadline_s() - time.monotonic(), self.spent_s, self.guard_s, self.budget_s)

    def _kick(self) -> bool:
        if self._scheduled:
            return True
        if not self._queue or not self.is_open():
            return False
        self._scheduled = True
        self.loop.call_soon(self._run)
        return True

    def _run(self) -> None:
        self._scheduled = False
        if self._closed or not self._queue or not self.is_open():
            return  # the window closed meanwhile: after_tick picks the work up
        fn = self._queue.popleft()
        t = time.monotonic()
        try:
            fn()
        finally:
            end = time.monotonic()
            self.units += 1
            self.spent_s += end - t
            self.work.add_s(end - t)
            if end > self.next_deadline_s():
                self.overlaps += 1
            self._kick()  # the next unit in the next loop iteration (frames are read in between)

    def after_tick(self) -> None:
        """A tick's frames are sent: a new period's budget, and the queued work may run."""
        self.spent_s = 0.0
        self._kick()

    def pending(self) -> int:
        return len(self._queue)

    def close(self) -> None:
        self._closed = True
        self._queue.clear()

    def summary(self) -> dict[str, float]:
        w = self.work.summary()
        return {"units": self.units, "deferred": self.deferred, "overlaps": self.overlaps,
                "work_p50_ms": w.get("p50_ms", 0.0), "work_p99_ms": w.get("p99_ms", 0.0),
                "work_max_ms": w.get("max_ms", 0.0)}
