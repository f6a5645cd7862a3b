"""Absolute-deadline periodic ticker for asyncio (docs/DESIGN.md §5).

Deadlines are ``t0 + k·period`` on the monotonic clock (``loop.time()`` = ``time.monotonic()``),
never "sleep after the work", so the period does not drift with the work. Each tick calls a
*synchronous* callback with a :class:`Tick` (deadline, wake-up time, lateness, skipped deadlines);
the callback runs to completion with no ``await`` inside (snapshot → step → send in one go).

Back-ends (``mode``):

* ``"timerfd"`` (Linux): a kernel ``timerfd`` armed with an absolute, periodic CLOCK_MONOTONIC
  deadline, watched with ``loop.add_reader``. docs/DESIGN.md §5 measured p50 35–134 µs, p99 ≈ 0.45 ms.
  Python 3.13 has ``os.timerfd_create``; on 3.11/3.12 a ctypes binding of libc is used.
* ``"call_at"``: ``loop.call_at(deadline)``. Portable; late by ≈ 1 ms (epoll rounds timeouts up
  to whole milliseconds), p99 ≈ 2.2 ms.
* ``"hybrid"``: ``loop.call_at(deadline − spin_s)`` then a short busy-wait to the deadline —
  sub-100 µs lateness for ≈ ``spin_s/period`` extra CPU.
* ``"auto"`` (default): timerfd when available, else hybrid.

Missed deadlines are skipped, not caught up in a burst; ``Tick.missed`` says how many.
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import errno
import math
import os
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Tick", "Ticker", "timerfd_available", "LatenessStats"]

CLOCK_MONOTONIC = 1
TFD_NONBLOCK = os.O_NONBLOCK if hasattr(os, "O_NONBLOCK") else 0o4000
TFD_CLOEXEC = os.O_CLOEXEC if hasattr(os, "O_CLOEXEC") else 0o2000000
TFD_TIMER_ABSTIME = 1


@dataclass(frozen=True)
class Tick:
    """One tick of the ticker."""

    index: int  # deadline number k (deadline = t0 + k·period)
    deadline_s: float  # monotonic clock
    now_s: float  # when the callback started
    missed: int  # deadlines skipped since the previous tick

    @property
    def lateness_s(self) -> float:
        return self.now_s - self.deadline_s


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


_libc = None


def _load_libc():
    global _libc
    if _libc is None:
        name = ctypes.util.find_library("c") or "libc.so.6"
        lib = ctypes.CDLL(name, use_errno=True)
        lib.timerfd_create.argtypes = [ctypes.c_int, ctypes.c_int]
        lib.timerfd_create.restype = ctypes.c_int
        lib.timerfd_settime.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Itimerspec),
                                        ctypes.POINTER(_Itimerspec)]
        lib.timerfd_settime.restype = ctypes.c_int
        _libc = lib
    return _libc


def _timespec(t: float) -> _Timespec:
    sec = math.floor(t)
    return _Timespec(int(sec), int(round((t - sec) * 1e9)) % 1_000_000_000)


def timerfd_available() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        fd = _timerfd_create()
    except (OSError, AttributeError):
        return False
    os.close(fd)
    return True


def _timerfd_create() -> int:
    if hasattr(os, "timerfd_create"):  # Python ≥ 3.13
        return os.timerfd_create(time.CLOCK_MONOTONIC, flags=os.TFD_NONBLOCK | os.TFD_CLOEXEC)  # type: ignore[attr-defined]
    lib = _load_libc()
    fd = lib.timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC)
    if fd < 0:
        e = ctypes.get_errno()
        raise OSError(e, os.strerror(e))
    return fd


def _timerfd_arm(fd: int, first_deadline_s: float, period_s: float) -> None:
    if hasattr(os, "timerfd_settime"):  # Python ≥ 3.13
        os.timerfd_settime(fd, flags=os.TFD_TIMER_ABSTIME, initial=first_deadline_s, interval=period_s)  # type: ignore[attr-defined]
        return
    spec = _Itimerspec(_timespec(period_s), _timespec(first_deadline_s))
    if _load_libc().timerfd_settime(fd, TFD_TIMER_ABSTIME, ctypes.byref(spec), None) != 0:
        e = ctypes.get_errno()
        raise OSError(e, os.strerror(e))


class Ticker:
    """Calls ``callback(tick)`` at ``t0 + k·period`` on the running loop.

    Parameters
    ----------
    loop : asyncio.AbstractEventLoop
    period_s : float
    callback : callable(Tick) → None, synchronous
    mode : {"auto", "timerfd", "call_at", "hybrid"}
    spin_s : float
        Busy-wait budget of the hybrid mode.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, period_s: float, callback: Callable[[Tick], None],
                 mode: str = "auto", spin_s: float = 0.0015) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        if mode not in ("auto", "timerfd", "call_at", "hybrid"):
            raise ValueError(f"unknown ticker mode {mode!r}")
        if mode == "auto":
            mode = "timerfd" if timerfd_available() else "hybrid"
        self.loop = loop
        self.period_s = float(period_s)
        self.callback = callback
        self.mode = mode
        self.spin_s = float(spin_s)
        self.t0 = 0.0
        self.index = 0
        self.ticks = 0
        self.missed = 0
        self._fd: int | None = None
        self._handle: asyncio.TimerHandle | None = None
        self._running = False
        self._next_deadline_s = math.inf

    # ------------------------------------------------------------------ control
    def start(self, t0: float | None = None) -> None:
        """Start; the first deadline is ``t0`` (default: one period from now)."""
        if self._running:
            return
        self.t0 = self.loop.time() + self.period_s if t0 is None else float(t0)
        self.index = 0
        self._running = True
        self._next_deadline_s = self.t0
        if self.mode == "timerfd":
            self._fd = _timerfd_create()
            _timerfd_arm(self._fd, self.t0, self.period_s)
            self.loop.add_reader(self._fd, self._on_timerfd)
        else:
            self._schedule()

    def stop(self) -> None:
        self._running = False
        self._next_deadline_s = math.inf
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None
        if self._fd is not None:
            try:
                self.loop.remove_reader(self._fd)
            finally:
                os.close(self._fd)
                self._fd = None

    @property
    def running(self) -> bool:
        return self._running

    def deadline(self, index: int) -> float:
        return self.t0 + index * self.period_s

    def next_deadline_s(self) -> float:
        """The deadline of the next tick (monotonic clock; ``inf`` when stopped). During a tick's
        callback it is already the following one: work scheduled from there (diagnostics,
        :class:`tcu_service.diag.slots.TickSlots`) knows how much time it has."""
        return self._next_deadline_s

    # ------------------------------------------------------------------ back-ends
    def _fire(self, now: float, missed: int) -> None:
        self.ticks += 1
        self.missed += missed
        tick = Tick(self.index, self.deadline(self.index), now, missed)
        self._next_deadline_s = self.deadline(self.index + 1)
        self.callback(tick)

    def _on_timerfd(self) -> None:
        assert self._fd is not None
        try:
            raw = os.read(self._fd, 8)
        except BlockingIOError:
            return
        except OSError as exc:  # pragma: no cover - fd closed under us
            if exc.errno == errno.EBADF:
                return
            raise
        expirations = struct.unpack("=Q", raw)[0]
        now = time.monotonic()
        self.index += expirations if self.ticks else expirations - 1
        self._fire(now, max(0, expirations - 1))

    def _schedule(self) -> None:
        if not self._running:
            return
        when = self.deadline(self.index)
        if self.mode == "hybrid":
            when -= self.spin_s
        self._handle = self.loop.call_at(when, self._on_call_at)

    def _on_call_at(self) -> None:
        self._handle = None
        if not self._running:
            return
        deadline = self.deadline(self.index)
        now = time.monotonic()
        if self.mode == "hybrid":
            while now < deadline:
                now = time.monotonic()
        missed = 0
        # skip deadlines that already passed entirely (a whole period late or more)
        while now >= self.deadline(self.index + 1):
            self.index += 1
            missed += 1
        try:
            self._fire(now, missed)
        finally:  # a failing callback must not stop the clock
            self.index += 1
            self._schedule()


class LatenessStats:
    """Collects tick lateness (s) and reports percentiles, in bounded memory.

    A fixed histogram of 1 µs bins up to ``range_s`` (20 ms: two periods) holds the samples, so a
    TCU that runs for days keeps a constant footprint (the first version kept every sample in a
    list, ≈ 36 B a cycle: +6.5 % RSS over the 1 h soak). Percentiles are exact to the bin width;
    ``max`` and ``mean`` are exact; samples beyond the range count in the last bin.
    """

    BIN_S = 1e-6

    def __init__(self, range_s: float = 0.020) -> None:
        from array import array

        self._bins = array("q", bytes(8 * (int(round(range_s / self.BIN_S)) + 1)))
        self.n = 0
        self.missed = 0
        self._sum_s = 0.0
        self._max_s = -math.inf

    def add(self, tick: Tick) -> None:
        self.add_s(tick.lateness_s)
        self.missed += tick.missed

    def add_s(self, lateness_s: float) -> None:
        """Record one lateness value (s)."""
        self.n += 1
        self._sum_s += lateness_s
        if lateness_s > self._max_s:
            self._max_s = lateness_s
        self._bins[min(len(self._bins) - 1, max(0, int(lateness_s / self.BIN_S)))] += 1

    def _quantile_s(self, p: float) -> float:
        rank = min(self.n - 1, int(p * (self.n - 1) + 0.5))  # the same rank as a sorted list's index
        seen = 0
        for i, c in enumerate(self._bins):
            seen += c
            if seen > rank:
                return min((i + 0.5) * self.BIN_S, self._max_s)
        return self._max_s

    def summary(self) -> dict[str, float]:
        if not self.n:
            return {"n": 0, "missed": self.missed}
        return {"n": self.n, "missed": self.missed, "p50_ms": self._quantile_s(0.5) * 1e3,
                "p99_ms": self._quantile_s(0.99) * 1e3, "max_ms": self._max_s * 1e3,
                "mean_ms": self._sum_s / self.n * 1e3}
