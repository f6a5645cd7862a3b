"""Asyncio shell of the TCU (``tcu-service run``): bus + clock around the pure :class:`TcuNode`.

* The bus comes from :func:`hevcan.busfactory.open_bus`; a failure to open is one clear line
  and exit code 3 (:mod:`hevcan.cliutil`), never a hang.
* Reception starts with the communication: frames the bus queued between its opening and the
  first cycle (start-up takes a fraction of a second: design files, bus, collector) are stale
  backlog and discarded just before the ticker starts (:func:`drain_backlog`), as an ECU starts
  reception when its communication starts. Otherwise the receive path would begin that far
  behind, reading old sensor values as fresh and the loop-back of its own first frames
  (``udp_multicast``) only rounds later.
* Reception: one ``can.Notifier`` per bus, with ``loop=`` (``udp_multicast``/``socketcan`` use
  ``loop.add_reader``; ``virtual`` has no fileno, so python-can uses a thread). Frames reach
  ``node.on_message`` in the loop thread with a ``loop.time()``-relative receive time (for the
  thread case the time is taken on reception and the delivery is ``call_soon_threadsafe``).
* Transmission: an absolute-deadline 10 ms :class:`tcu_service.ticker.Ticker`; each tick is
  ``node.step(t)`` then every frame ``bus.send()`` — synchronous, no ``await`` in between. A
  ``send()`` that raises ends the cycle's sending (retried next cycle with fresh frames) and is
  reported once (``node.report_send_error``); a tick later than ``overrun_s`` or with skipped
  deadlines is an overrun (``node.report_overrun``).
* ``timing_log`` (``tcu-service run --timing-log FILE``): the TCU's own timestamps of every cycle
  and frame — deadline, wake-up, end of ``node.step``, and each ``bus.send()`` (wall clock, the
  clock of python-can's receive timestamps) — plus every garbage-collector pause, written as CSV
  on exit. It lets a benchmark separate the TCU's own timing (ticker lateness, send path, GC)
  from what a receiver sees.
* Diagnostics (``node.diag``, :class:`tcu_service.diag.hook.DiagHook`): attached before the
  Notifier runs (no frame reaches it earlier). A received request frame is only queued; ISO-TP,
  UDS and the response frames run in :class:`tcu_service.diag.slots.TickSlots` — right after a
  tick's frames are sent, or later while the next deadline (the ticker's) is at least 2 ms
  away, within 3 ms of diagnostic work per period — so no diagnostic work runs when a tick is
  due. Every response frame is noted as an own frame (echo discount) and logged; on exit the
  hook is closed after the safe-state frames (its store writes are flushed, bounded) and the
  exit line reports the diagnostic work (units, duration p99/max, units overlapping a tick).
* SIGINT/SIGTERM (or ``--duration``): the SAFE_STATE frames are sent first, then the Notifier
  is stopped, then the bus shut down; exit 0. A bus failing while running (receive error, or
  sending failing for ``fatal_send_errors`` consecutive cycles) ends with a clear message, exit 1;
  so does an exception inside the 10 ms cycle (SAFE_STATE frames are still sent first).
"""

from __future__ import annotations

import asyncio
import gc
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TextIO

import can

from hevcan import messages
from hevcan.busfactory import BusOpenError, open_bus, resolve_bus_config
from hevcan.cliutil import EXIT_BUS, EXIT_FAILED, EXIT_OK, EXIT_USAGE
from hevcan.supervision import FrameVerdict
from tcu_service import carstate
from tcu_service.config import ServiceConfig
from tcu_service.control.designfile import DesignFileError
from tcu_service.node import TcuNode
from tcu_service.ticker import LatenessStats, Tick, Ticker

EXIT_BUS_OPEN = EXIT_BUS  # the project-wide code for "the CAN bus could not be opened"


@dataclass
class ServiceStats:
    cycles: int = 0
    overruns: int = 0
    send_errors: int = 0
    rx_frames: int = 0
    rx_discarded_at_start: int = 0  # stale frames queued before the first cycle (drain_backlog)
    frames_sent: int = 0  # every frame bus.send() accepted, safe-state frames included
    lateness: LatenessStats = field(default_factory=LatenessStats)
    exit_reason: str = ""


#: A frame's own timestamp is used as its receive time if it lies this far before "now" at most
#: (it excludes the Notifier's thread/loop hand-over latency from the 100 ms input rule).
RX_TIMESTAMP_WINDOW_S = 0.020


#: the start-up drain stops after this long even if frames keep coming (a flooded bus); the
#: service passes one TCU cycle (the DBC's GenMsgCycleTime of its frames), this is the default
DRAIN_BUDGET_S = 0.010


def drain_backlog(bus: can.BusABC, budget_s: float = DRAIN_BUDGET_S) -> int:
    """Discard the frames ``bus`` has queued so far; return how many.

    Non-blocking reads until the queue is empty, or for ``budget_s`` at most; call it while
    nothing else reads the bus (before its ``can.Notifier`` exists). Errors propagate
    (``can.CanError``, ``OSError``).
    """
    end = time.monotonic() + budget_s
    n = 0
    while bus.recv(timeout=0) is not None:
        n += 1
        if time.monotonic() >= end:
            break
    return n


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


class TimingLog:
    """In-memory record of the TCU's own cycle/send/GC timestamps, written as CSV on close.

    Rows: ``kind,cycle,arbitration_id,t_wall,data_hex``; ``kind`` is ``deadline``, ``wake``,
    ``stepped`` (node.step done), ``send`` (bus.send returned; arbitration_id and data set),
    ``rx`` (a sensor frame of ``RX_MESSAGES`` handed to the node after cycle ``cycle``, so the next
    cycle uses it; ``t_wall`` is the frame's own bus timestamp — the kernel receive time on
    ``udp_multicast``/``socketcan``), ``gc_start`` / ``gc_stop`` (arbitration_id = generation).
    Wall times (``time.time()`` clock) are ``time.monotonic()`` plus one offset taken at start, so
    they are exact relative to each other and comparable to kernel receive timestamps to within
    the offset's drift (≈ µs). Kept compact (typed arrays, ~25 B a row: a 10-minute run is
    ≈ 600 k rows); one mark costs ≈ 1.6 µs (measured: 100 k marks).
    """

    #: sensor messages whose arrival is logged; IDs are looked up in the DBC by name
    RX_MESSAGES = (carstate.ESC_WHEEL_SPEEDS, carstate.TSS_SHAFTS)
    KINDS = ("deadline", "wake", "stepped", "send", "rx", "gc_start", "gc_stop")

    def __init__(self, path: str, rx_ids: frozenset[int] = frozenset()) -> None:
        from array import array

        self.path = path
        self.rx_ids = rx_ids
        self.offset = time.time() - time.monotonic()
        self.cycle = -1
        self._kind = array("b")
        self._cycle = array("q")
        self._id = array("i")
        self._t = array("d")
        self._data: list[bytes] = []  # frame bytes of the send rows, in order (a list: no rehash spikes)

    def _add(self, kind: int, arbitration_id: int, t_wall: float) -> None:
        self._kind.append(kind)
        self._cycle.append(self.cycle)
        self._id.append(arbitration_id)
        self._t.append(t_wall)

    def mark(self, kind: str, t_mono: float, arbitration_id: int = -1, data: bytes | bytearray | None = None) -> None:
        if data is not None:
            self._data.append(bytes(data))
        self._add(self.KINDS.index(kind), arbitration_id, t_mono + self.offset)

    def rx(self, msg: can.Message) -> None:
        if msg.arbitration_id in self.rx_ids:
            self._add(4, msg.arbitration_id, float(msg.timestamp))

    def gc_callback(self, phase: str, info: dict) -> None:
        self._add(5 if phase == "start" else 6, int(info.get("generation", -1)), time.monotonic() + self.offset)

    def __len__(self) -> int:
        return len(self._t)

    def close(self) -> None:
        kinds = self.KINDS
        with open(self.path, "w", encoding="utf-8") as fh:
            fh.write("kind,cycle,arbitration_id,t_wall,data_hex\n")
            data = iter(self._data)
            for i in range(len(self._t)):
                kind = kinds[self._kind[i]]
                hexdata = next(data).hex() if kind == "send" else ""
                fh.write(f"{kind},{self._cycle[i]},{self._id[i]},{self._t[i]:.7f},{hexdata}\n")


async def run_configured(config: ServiceConfig, **kwargs) -> int:
    """:func:`run_service` for a frozen :class:`tcu_service.config.ServiceConfig` (the CLI's path)."""
    return await run_service(config.interface, config.channel, controller=config.controller,
                             ff_error=config.ff_error, log=config.log, duration_s=config.duration_s,
                             ticker_mode=config.ticker_mode, timing_log=config.timing_log,
                             gc_mode=config.gc_mode, **kwargs)


def _sched_note() -> str:
    try:
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            return f", SCHED_FIFO {os.sched_getparam(0).sched_priority}"
    except (AttributeError, OSError):
        pass
    return ""


def _diag_note(node: TcuNode) -> str:
    line = node.diag.summary_line() if node.diag is not None else ""
    return f", {line}" if line else ""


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
                      install_signal_handlers: bool = True, timing_log: str | None = None,
                      gc_mode: str = "freeze") -> int:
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
    timing_log : write the TCU's own cycle/send/GC timestamps to this CSV on exit (:class:`TimingLog`).
    gc_mode : ``"freeze"`` (default: ``gc.freeze()`` after start-up, the collector still runs),
        ``"off"`` (also ``gc.disable()`` while running: no collector pause inside a cycle; any
        reference cycles made while running are only freed at exit) or ``"on"`` (stock).
    """
    loop = asyncio.get_running_loop()
    out = out if out is not None else sys.stderr
    stats = stats if stats is not None else ServiceStats()
    if node is None:
        try:
            node = TcuNode(controller=controller, ff_error=ff_error)
        except DesignFileError as exc:  # the design files are missing or stale: cannot start
            print(f"tcu-service: error: {exc}", file=out)
            if bus is not None:
                bus.shutdown()
            return EXIT_USAGE
    if bus is None:
        try:
            cfg = resolve_bus_config(interface, channel)
            bus = open_bus(interface, channel)
        except BusOpenError as exc:
            print(f"tcu-service: error: {exc}", file=out)
            if node is not None and getattr(node, "diag", None) is not None:
                node.diag.close()
            return EXIT_BUS_OPEN
        where = f"{cfg['interface']} channel {cfg['channel']}"
    else:
        where = str(bus.channel_info)
    stop = stop_event or asyncio.Event()
    failure: list[str] = []
    writer = None
    notifier: can.Notifier | None = None
    ticker: Ticker | None = None
    t0 = loop.time()
    last_send_error: list[BaseException] = []
    tlog = (TimingLog(timing_log, frozenset(node.codec.spec(n).frame_id for n in TimingLog.RX_MESSAGES))
            if timing_log else None)
    # the TCU's cycle: the DBC's GenMsgCycleTime of the frames it sends every tick
    period_s = node.codec.spec(messages.TCU_STATUS).cycle_time_s

    def fail(message: str) -> None:
        if not failure:
            failure.append(message)
        stop.set()

    def deliver(msg: can.Message, t_s: float) -> None:
        stats.rx_frames += 1
        if tlog is not None:
            tlog.rx(msg)
        verdict = node.on_message(msg, t_s)
        if writer is not None and verdict is not FrameVerdict.ECHO:  # own frames are logged as sent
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
            stats.frames_sent += 1
            if tlog is not None:
                tlog.mark("send", time.monotonic(), f.arbitration_id, f.data)
            if writer is not None:
                f.timestamp = time.time()
                f.is_rx = False
                writer.on_message_received(f)
        node.report_send_ok()
        return True

    consecutive_failed = [0]
    diag_after_tick: Callable[[], None] | None = None

    def on_tick(tick: Tick) -> None:
        try:
            cycle(tick)
        except Exception as exc:  # noqa: BLE001 - a software fault: safe outputs, then exit 1
            if not failure:
                node.ladder.trip(f"internal error: {exc!r}", tick.now_s - t0)
                if getattr(node, "diag", None) is not None:  # --- diagnostics
                    node.diag.report_event("internal_error")
            fail(f"internal error in the 10 ms cycle: {exc!r}")

    def cycle(tick: Tick) -> None:
        t = tick.now_s - t0
        stats.lateness.add(tick)
        if tlog is not None:
            tlog.cycle = tick.index
            tlog.mark("deadline", tick.deadline_s)
            tlog.mark("wake", tick.now_s)
        late = tick.missed > 0 or tick.lateness_s > overrun_s
        if late:
            stats.overruns += max(1, tick.missed)
            for _ in range(max(1, tick.missed)):
                node.report_overrun(t, tick.lateness_s)
        frames = node.step(t)
        if tlog is not None:
            tlog.mark("stepped", time.monotonic())
        ok = send_all(frames, t)
        if diag_after_tick is not None:  # --- diagnostics: their slot opens once the frames are out
            diag_after_tick()
        stats.cycles += 1
        consecutive_failed[0] = 0 if ok else consecutive_failed[0] + 1
        if consecutive_failed[0] >= fatal_send_errors:
            fail(f"CAN bus failed: {fatal_send_errors} consecutive cycles could not send "
                 f"({last_send_error[0] if last_send_error else 'unknown error'})")
        finished_late = time.monotonic() - tick.deadline_s
        if not late and finished_late > period_s:  # the work itself ran past the next deadline
            stats.overruns += 1
            node.report_overrun(t, finished_late)
        if duration_s is not None and ticker is not None and tick.deadline_s - ticker.t0 >= duration_s - 1e-9:
            stop.set()  # duration counted from the first tick

    handlers: list[signal.Signals] = []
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
        if getattr(node, "diag", None) is not None:  # --- diagnostics: UDS over ISO-TP, answered between ticks
            diag_id = node.codec.diagnostic("TCU_DiagResponse").frame_id

            def diag_send(f: can.Message) -> None:
                node.supervisor.note_sent(diag_id, f.data, loop.time() - t0)
                bus.send(f)
                stats.frames_sent += 1
                if writer is not None:
                    f.timestamp = time.time()
                    writer.on_message_received(f)

            node.diag.attach(loop, diag_send, lambda: loop.time() - t0,
                             next_tick_s=lambda: ticker.next_deadline_s() if ticker is not None else math.inf)
            diag_after_tick = node.diag.after_tick
        if install_signal_handlers:
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.add_signal_handler(sig, stop.set)
                    handlers.append(sig)
                except (NotImplementedError, RuntimeError, ValueError):  # not main thread / Windows
                    pass
        if gc_mode != "on":
            # keep the start-up objects out of the collector's way. No full collection first: it
            # traversed every imported module's objects (≈ 65 ms of the start-up, before the first
            # frame) to free about 60 of them, which now stay frozen instead
            gc.freeze()
        if gc_mode == "off":
            gc.disable()
        if tlog is not None:
            gc.callbacks.append(tlog.gc_callback)
        # reception starts with the communication: drop the start-up backlog, then the Notifier
        # (created only now, so that its thread on a virtual bus cannot queue backlog frames)
        try:
            stats.rx_discarded_at_start = drain_backlog(bus, period_s)
        except (can.CanError, OSError) as exc:
            fail(f"CAN bus failed while receiving: {exc}")
        receiver = _Receiver(loop, t0, deliver, lambda exc: fail(f"CAN bus failed while receiving: {exc}"))
        notifier = can.Notifier(bus, [receiver], timeout=0.05, loop=loop)
        ticker = Ticker(loop, period_s, on_tick, mode=ticker_mode)
        ticker.start()
        print(f"tcu-service: running on {where} ({node.controller.mode.kind}, "
              f"ff_error={node.controller.ff_error:g}, "
              f"ticker={ticker.mode}, gc={gc_mode}{_sched_note()})", file=out, flush=True)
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
                stats.frames_sent += 1
                if writer is not None:
                    f.timestamp = time.time()
                    f.is_rx = False
                    writer.on_message_received(f)
        except (can.CanError, OSError) as exc:
            if not failure:
                failure.append(f"CAN bus failed: could not send the safe-state frames: {exc}")
        if getattr(node, "diag", None) is not None:  # --- diagnostics: stop answering, flush the store
            node.diag.close()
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
        if tlog is not None:
            if tlog.gc_callback in gc.callbacks:
                gc.callbacks.remove(tlog.gc_callback)
            try:
                tlog.close()
            except OSError as exc:
                print(f"tcu-service: warning: cannot write the timing log {tlog.path}: {exc}", file=out)
        if gc_mode == "off":
            gc.enable()
        gc.unfreeze()
    if failure:
        stats.exit_reason = failure[0]
        print(f"tcu-service: error: {failure[0]}", file=out, flush=True)
        return EXIT_FAILED
    stats.exit_reason = "stopped"
    lat = stats.lateness.summary()
    lat_text = (f"tick lateness p50 {lat['p50_ms']:.3f} p99 {lat['p99_ms']:.3f} max {lat['max_ms']:.3f} ms"
                if lat.get("n") else "no ticks")
    rx = node.supervisor.counters()
    print(f"tcu-service: stopped after {stats.cycles} cycles, {stats.overruns} overruns, "
          f"{stats.send_errors} send errors, {stats.frames_sent} frames sent, {stats.rx_frames} received "
          f"({rx.e2e_errors} E2E errors, {rx.format_errors} in another format than the DBC's ignored), "
          f"{lat_text}{_diag_note(node)}; safe-state frames sent", file=out, flush=True)
    return EXIT_OK
