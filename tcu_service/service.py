"""Asyncio shell of the TCU (``tcu-service run``): bus + clock around the pure :class:`TcuNode`.

* The bus comes from :func:`tcu_service.busfactory.open_bus`; a failure to open is one clear line
  and exit code 2, never a hang.
* Reception: one ``can.Notifier`` per bus, with ``loop=`` (``udp_multicast``/``socketcan`` use
  ``loop.add_reader``; ``virtual`` has no fileno, so python-can uses a thread). Frames reach
  ``node.on_message`` in the loop thread with a ``loop.time()``-relative receive time (for the
  thread case the time is taken on reception and the delivery is ``call_soon_threadsafe``).
* Transmission: an absolute-deadline 10 ms :class:`tcu_service.ticker.Ticker`; each tick is
  ``node.step(t)`` then every frame ``bus.send()`` — synchronous, no ``await`` in between. A
  ``send()`` that raises ends the cycle's sending (retried next cycle with fresh frames) and is
  reported once (``node.report_send_error``); a tick later than ``overrun_s`` or with skipped
  deadlines is an overrun (``node.report_overrun``).
* SIGINT/SIGTERM (or ``--duration``): the SAFE_STATE frames are sent first, then the Notifier
  is stopped, then the bus shut down; exit 0. A bus failing while running (receive error, or
  sending failing for ``fatal_send_errors`` consecutive cycles) ends with a clear message, exit 1;
  so does an exception inside the 10 ms cycle (SAFE_STATE frames are still sent first).
"""

from __future__ import annotations

import asyncio
import gc
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, TextIO

import can

from tcu_service.busfactory import BusOpenError, open_bus
from tcu_service.node import TcuNode
from tcu_service.ticker import LatenessStats, Tick, Ticker

PERIOD_S = 0.010
EXIT_OK, EXIT_FAILED, EXIT_BUS_OPEN = 0, 1, 2


@dataclass
class ServiceStats:
    cycles: int = 0
    overruns: int = 0
    send_errors: int = 0
    rx_frames: int = 0
    lateness: LatenessStats = field(default_factory=LatenessStats)
    exit_reason: str = ""


#: A frame's own timestamp is used as its receive time if it lies this far before "now" at most
#: (it excludes the Notifier's thread/loop hand-over latency from the 100 ms input rule).
RX_TIMESTAMP_WINDOW_S = 0.020


class _Receiver(can.Listener):
    """Delivers frames to the node in the loop thread, with loop-clock receive times."""

    def __init__(self, loop: asyncio.AbstractEventLoop, t0: float, deliver: Callable[[can.Message, float], None],
                 on_fail: Callable[[Exception], None]) -> None:
        self.loop = loop
        self.t0 = t0
        self.deliver = deliver
        self.on_fail = on_fail
        self._loop_thread = threading.get_ident()
        self.wall_minus_mono = time.time() - time.monotonic()

    def on_message_received(self, msg: can.Message) -> None:
        now = time.monotonic()  # same clock as loop.time()
        t = now
        if msg.timestamp:
            # the bus's own receive timestamp (kernel for socketcan, send time for virtual), on the
            # monotonic clock; trusted only within RX_TIMESTAMP_WINDOW_S before now
            ts = msg.timestamp - self.wall_minus_mono
            if now - RX_TIMESTAMP_WINDOW_S <= ts <= now:
                t = ts
        t -= self.t0
        if threading.get_ident() == self._loop_thread:
            self.deliver(msg, t)
        else:
            try:
                self.loop.call_soon_threadsafe(self.deliver, msg, t)
            except RuntimeError:  # loop closed during shutdown
                pass

    def on_error(self, exc: Exception) -> None:
        try:
            self.loop.call_soon_threadsafe(self.on_fail, exc)
        except RuntimeError:
            pass


def _writer(path: str | None) -> can.Listener | None:
    if not path:
        return None
    return can.Logger(path)


async def run_service(interface: str | None, channel: str | None, *, controller: str = "hinf",
                      ff_error: float = 0.0, log: str | None = None, duration_s: float | None = None,
                      ticker_mode: str = "auto", overrun_s: float = 0.005, fatal_send_errors: int = 100,
                      stop_event: asyncio.Event | None = None, bus: can.BusABC | None = None,
                      node: TcuNode | None = None, stats: ServiceStats | None = None,
                      ready: Callable[[], None] | None = None, out: TextIO | None = None,
                      install_signal_handlers: bool = True) -> int:
    """Run the TCU on a bus until a signal, ``stop_event`` or ``duration_s``; returns the exit code.

    Parameters
    ----------
    interface, channel : python-can interface/channel (``None`` → python-can configuration).
    controller, ff_error : inertia-phase controller (``"hinf"``/``"pd"``) and feed-forward error.
    log : CAN log file (python-can writer chosen by extension: .asc, .blf, .log, .csv, …).
    duration_s : stop after this long (None = until a signal).
    ticker_mode : see :class:`tcu_service.ticker.Ticker`.
    overrun_s : a tick whose work ends later than deadline + period, or that starts later than
        this, is an overrun.
    fatal_send_errors : consecutive failing cycles after which the service gives up (exit 1).
    stop_event : set it to stop (tests).
    bus, node : inject an open bus / a node (tests); the bus is then still shut down on exit.
    stats : filled with cycle statistics.
    ready : called once the ticker runs.
    """
    loop = asyncio.get_running_loop()
    out = out if out is not None else sys.stderr
    stats = stats if stats is not None else ServiceStats()
    if bus is None:
        try:
            bus = open_bus(interface, channel)
        except BusOpenError as exc:
            print(f"tcu-service: error: {exc}", file=out)
            return EXIT_BUS_OPEN
    node = node or TcuNode(controller=controller, ff_error=ff_error)
    stop = stop_event or asyncio.Event()
    failure: list[str] = []
    writer = None
    notifier: can.Notifier | None = None
    ticker: Ticker | None = None
    t0 = loop.time()
    last_send_error: list[BaseException] = []

    def fail(message: str) -> None:
        if not failure:
            failure.append(message)
        stop.set()

    def deliver(msg: can.Message, t_s: float) -> None:
        stats.rx_frames += 1
        node.on_message(msg, t_s)
        if writer is not None:
            writer.on_message_received(msg)

    def send_all(frames: list[can.Message], t_s: float) -> bool:
        for f in frames:
            try:
                bus.send(f)
            except (can.CanError, OSError) as exc:
                last_send_error[:] = [exc]
                stats.send_errors += 1
                node.report_send_error(t_s)
                return False
            if writer is not None:
                f.timestamp = time.time()
                writer.on_message_received(f)
        node.report_send_ok()
        return True

    consecutive_failed = [0]

    def on_tick(tick: Tick) -> None:
        try:
            cycle(tick)
        except Exception as exc:  # noqa: BLE001 - a software fault: safe outputs, then exit 1
            if not failure:
                node.ladder.trip(f"internal error: {exc!r}", tick.now_s - t0)
            fail(f"internal error in the 10 ms cycle: {exc!r}")

    def cycle(tick: Tick) -> None:
        t = tick.now_s - t0
        stats.lateness.add(tick)
        late = tick.missed > 0 or tick.lateness_s > overrun_s
        if late:
            stats.overruns += max(1, tick.missed)
            for _ in range(max(1, tick.missed)):
                node.report_overrun(t, tick.lateness_s)
        frames = node.step(t)
        ok = send_all(frames, t)
        stats.cycles += 1
        consecutive_failed[0] = 0 if ok else consecutive_failed[0] + 1
        if consecutive_failed[0] >= fatal_send_errors:
            fail(f"CAN bus failed: {fatal_send_errors} consecutive cycles could not send "
                 f"({last_send_error[0] if last_send_error else 'unknown error'})")
        finished_late = time.monotonic() - tick.deadline_s
        if not late and finished_late > PERIOD_S:  # the work itself ran past the next deadline
            stats.overruns += 1
            node.report_overrun(t, finished_late)
        if duration_s is not None and ticker is not None and tick.deadline_s - ticker.t0 >= duration_s - 1e-9:
            stop.set()  # duration counted from the first tick

    handlers: list[int] = []
    previous_handler = loop.get_exception_handler()
    try:
        writer = _writer(log)

        def exception_handler(lp: asyncio.AbstractEventLoop, context: dict) -> None:
            # add_reader-based Notifiers (udp_multicast, socketcan) raise recv() errors here
            exc = context.get("exception")
            if isinstance(exc, (can.CanError, OSError)):
                fail(f"CAN bus failed while receiving: {exc}")
            elif previous_handler is not None:
                previous_handler(lp, context)
            else:
                lp.default_exception_handler(context)

        loop.set_exception_handler(exception_handler)
        receiver = _Receiver(loop, t0, deliver, lambda exc: fail(f"CAN bus failed while receiving: {exc}"))
        notifier = can.Notifier(bus, [receiver], timeout=0.05, loop=loop)
        if install_signal_handlers:
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.add_signal_handler(sig, stop.set)
                    handlers.append(sig)
                except (NotImplementedError, RuntimeError, ValueError):  # not main thread / Windows
                    pass
        gc.collect()
        gc.freeze()  # keep the start-up objects out of the collector's way
        ticker = Ticker(loop, PERIOD_S, on_tick, mode=ticker_mode)
        ticker.start()
        print(f"tcu-service: running on {bus.channel_info} ({node.controller.mode.kind}, "
              f"ff_error={node.controller.ff_error:g}, "
              f"ticker={ticker.mode})", file=out, flush=True)
        if ready is not None:
            ready()
        await stop.wait()
    finally:
        if ticker is not None:
            ticker.stop()
        # safe outputs first (unless the bus itself is what failed)
        try:
            frames = node.safe_frames(loop.time() - t0, reason=failure[0] if failure else "shutdown")
            for f in frames:
                bus.send(f)
                if writer is not None:
                    f.timestamp = time.time()
                    writer.on_message_received(f)
        except (can.CanError, OSError) as exc:
            if not failure:
                failure.append(f"CAN bus failed: could not send the safe-state frames: {exc}")
        for sig in handlers:
            loop.remove_signal_handler(sig)
        if notifier is not None:
            notifier.stop(timeout=1.0)
        try:
            bus.shutdown()
        except Exception as exc:  # noqa: BLE001 - report, still exit
            print(f"tcu-service: warning: bus shutdown failed: {exc}", file=out)
        if writer is not None:
            writer.stop()
        loop.set_exception_handler(previous_handler)
        gc.unfreeze()
    if failure:
        stats.exit_reason = failure[0]
        print(f"tcu-service: error: {failure[0]}", file=out, flush=True)
        return EXIT_FAILED
    stats.exit_reason = "stopped"
    print(f"tcu-service: stopped after {stats.cycles} cycles, {stats.overruns} overruns, "
          f"{stats.send_errors} send errors; safe-state frames sent", file=out, flush=True)
    return EXIT_OK
