"""Real-time asyncio shell around :class:`plant_emulator.emulator.Emulator` (docs/DESIGN.md §5).

Thin: the only code on the plant side that touches a bus or a clock. A python-can ``Notifier``
(bound to the running loop) feeds an ``AsyncBufferedReader``; an absolute-deadline 1 ms ticker
(``next += 1 ms``; ``sleep(max(0, next − now))``) drains the received frames into
``Emulator.on_message`` and calls ``Emulator.step`` once per due millisecond. When the loop wakes
late (the stock loop rounds timeouts up to whole ms) it catches up by stepping every missed
millisecond in one go — physics steps are cheap — and counts the lateness. One wake-up is
snapshot → step(s) → send, with no ``await`` in between.

Start-up order (``wait_tcu_s``): with ``tcu_required = true`` the scenario clock is held at 0
(:attr:`plant_emulator.emulator.Emulator.holding`: car in its initial state, cyclic frames sent,
the actuators following valid TCU commands)
until the TCU's command frames are VALID; after ``wait_tcu_s`` without them the run stops with
``stopped_by="no_tcu"``. At the end :meth:`EmulatorResult.problems` says whether the scenario's
events completed (target gear reached, no SAFE_STATE, TCU not lost, TCU seen at all).

``trace_row`` / ``TRACE_COLUMNS`` build the docs/DESIGN.md §6.3 trace rows (plant truth + the commands
received); the lockstep bench reuses them.
"""

from __future__ import annotations

import asyncio
import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from hevcan.codec import CanCodec
from hevcan.supervision import FrameVerdict

from .emulator import Emulator, EmulatorCounters, transmitting_gear
from .scenario import Scenario

STEP_S = 0.001

#: docs/DESIGN.md §6.3 columns the plant side knows (names exactly as §6.3), then extras.
TRACE_COLUMNS: tuple[str, ...] = (
    "time_s", "shift_phase", "gear", "engine_speed_rad_s", "input_shaft1_speed_rad_s",
    "input_shaft2_speed_rad_s", "wheel_speed_rad_s", "vehicle_speed_m_s", "vehicle_accel_m_s2",
    "engine_torque_nm", "motor_torque_nm", "clutch1_torque_nm", "clutch2_torque_nm",
    "clutch1_position_mm", "clutch2_position_mm", "slip1_rad_s", "slip2_rad_s", "output_torque_nm",
    "slip_ref_rad_s", "output_torque_ref_nm", "output_torque_est_nm", "motor_torque_cmd_nm",
    "clutch1_position_cmd_mm", "clutch2_position_cmd_mm",
    # extras (more columns may follow, docs/DESIGN.md §6.3)
    "shaft1_gear", "shaft2_gear", "clutch1_locked", "clutch2_locked", "clutch_energy_j",
    "clutch1_temp_c", "clutch2_temp_c", "torque_intervention_active", "shaft1_gear_target",
    "shaft2_gear_target", "tcu_current_gear", "hcu_target_gear", "driver_torque_demand_nm",
    "mcu_fallback", "cas_fallback", "tss_fallback",
)

_TRUTH_COLUMNS = (
    "engine_speed_rad_s", "input_shaft1_speed_rad_s", "input_shaft2_speed_rad_s", "wheel_speed_rad_s",
    "vehicle_speed_m_s", "vehicle_accel_m_s2", "engine_torque_nm", "motor_torque_nm",
    "clutch1_torque_nm", "clutch2_torque_nm", "clutch1_position_mm", "clutch2_position_mm",
    "slip1_rad_s", "slip2_rad_s", "output_torque_nm", "shaft1_gear", "shaft2_gear",
    "clutch_energy_j", "clutch1_temp_c", "clutch2_temp_c",
)


def trace_row(emulator: Emulator) -> dict[str, Any]:
    """One docs/DESIGN.md §6.3 trace row of the emulator's current state (SI; NaN where not received)."""
    tr = emulator.truth
    cmd = emulator.last_commands
    row: dict[str, Any] = {"time_s": round(tr.time_s, 6), "shift_phase": cmd.shift_phase,
                           "gear": transmitting_gear(tr)}
    for name in _TRUTH_COLUMNS:
        row[name] = getattr(tr, name)
    row.update(
        slip_ref_rad_s=cmd.slip_ref_rad_s,
        output_torque_ref_nm=cmd.output_torque_ref_nm,
        output_torque_est_nm=cmd.output_torque_est_nm,
        motor_torque_cmd_nm=cmd.motor_torque_cmd_nm,
        clutch1_position_cmd_mm=cmd.clutch1_position_cmd_mm,
        clutch2_position_cmd_mm=cmd.clutch2_position_cmd_mm,
        clutch1_locked=int(tr.clutch1_locked),
        clutch2_locked=int(tr.clutch2_locked),
        torque_intervention_active=int(cmd.torque_intervention_active),
        shaft1_gear_target=cmd.shaft1_gear_target if cmd.shaft1_gear_target is not None else "",
        shaft2_gear_target=cmd.shaft2_gear_target if cmd.shaft2_gear_target is not None else "",
        tcu_current_gear=cmd.current_gear if cmd.current_gear is not None else "",
        hcu_target_gear=emulator.hcu.output.target_gear,
        driver_torque_demand_nm=emulator.hcu.output.driver_demand_nm,
    )
    fb = emulator.fallbacks_active
    row.update(mcu_fallback=int(fb["MCU"]), cas_fallback=int(fb["CAS"]), tss_fallback=int(fb["TSS"]))
    return row


class TraceWriter:
    """CSV writer for trace rows (NaN written as an empty field)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fh = open(self.path, "w", newline="", encoding="utf-8")
        self._w = csv.writer(self._fh)
        self._w.writerow(TRACE_COLUMNS)
        self.rows = 0

    def write(self, row: dict[str, Any]) -> None:
        self._w.writerow(["" if isinstance(v, float) and math.isnan(v) else v for v in (row[c] for c in TRACE_COLUMNS)])
        self.rows += 1

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()


@dataclass
class EmulatorResult:
    scenario: str
    stopped_by: str  # "duration", "scenario_end", "stop_event", "cancelled", "no_tcu"
    sim_time_s: float
    wall_time_s: float
    steps: int
    frames_sent: int
    frames_received: int  # from other nodes (echoes of our own frames excluded)
    send_errors: int
    late_wakeups: int  # wake-ups that had to step more than one millisecond
    max_lateness_s: float
    kpi_summary: str
    counters: EmulatorCounters = field(default_factory=EmulatorCounters)
    wait_s: float = 0.0  # start-up hold: bus time until the TCU's commands were VALID
    problems: tuple[str, ...] = ()  # why the scenario did not complete (empty: it did)

    def summary_line(self) -> str:
        return (
            f"{self.kpi_summary} | stopped_by={self.stopped_by} waited_for_tcu={self.wait_s:.2f} s "
            f"wall={self.wall_time_s:.2f} s "
            f"send_errors={self.send_errors} late_wakeups={self.late_wakeups} "
            f"max_lateness={self.max_lateness_s * 1000:.1f} ms"
        )


async def run_emulator(
    bus: can.BusABC,
    scenario: Scenario,
    duration_s: float | None = None,
    trace_path: str | Path | None = None,
    log_path: str | Path | None = None,
    stop_event: asyncio.Event | None = None,
    *,
    codec: CanCodec | None = None,
    emulator: Emulator | None = None,
    wait_tcu_s: float | None = None,
) -> EmulatorResult:
    """Run ``scenario`` in real time on ``bus`` until ``duration_s`` of scenario time (default:
    the scenario's duration), ``stop_event`` or cancellation. The caller owns (and shuts down)
    the bus.

    ``wait_tcu_s``: if set (> 0) and the scenario has ``tcu_required``, hold the scenario clock at
    0 until the TCU's command frames are VALID, at most ``wait_tcu_s`` of bus time."""
    loop = asyncio.get_running_loop()
    emu = emulator if emulator is not None else Emulator(scenario, codec)
    end_s = duration_s if duration_s is not None else scenario.duration_s
    hold = bool(wait_tcu_s) and scenario.tcu_required
    emu.holding = hold
    wait_s = 0.0
    trace = TraceWriter(trace_path) if trace_path else None
    logger: can.Listener | None = None
    notifier: can.Notifier | None = None
    reader = can.AsyncBufferedReader()
    send_errors = frames_sent = frames_received = late = 0
    max_late = 0.0
    stopped_by = "cancelled"
    k = 0
    wall0 = time.perf_counter()
    try:
        logger = can.Logger(str(log_path)) if log_path else None
        # udp_multicast/socketcan: loop.add_reader (the timeout is unused); virtual: a thread whose
        # recv(timeout) bounds how long notifier.stop() waits at the end
        notifier = can.Notifier(bus, [reader], timeout=0.05, loop=loop)
        faults = emu.faults
        t0 = loop.time()
        while True:
            if stop_event is not None and stop_event.is_set():
                stopped_by = "stop_event"
                break
            now = loop.time() - t0
            due = int(now / STEP_S + 1e-9)  # last millisecond index that is due
            if due < k:
                await asyncio.sleep(max(0.0, t0 + k * STEP_S - loop.time()))
                continue
            lateness = now - k * STEP_S
            if due > k:
                late += 1
            if lateness > max_late:
                max_late = lateness
            # snapshot received frames → step(s) → send; no await in here
            t_rx = k * STEP_S
            buf = reader.buffer
            while not buf.empty():
                msg = buf.get_nowait()
                verdict = emu.on_message(msg, t_rx)
                if verdict is FrameVerdict.ECHO:
                    continue  # our own frame looped back (udp_multicast): already logged as sent
                frames_received += 1
                if logger is not None:
                    logger.on_message_received(msg)
            finished = False
            while k <= due:
                t = k * STEP_S
                if emu.holding:
                    if emu.tcu_commands_valid():
                        emu.release(t)
                        wait_s = t
                    elif t >= wait_tcu_s - 1e-9:  # type: ignore[operator]
                        stopped_by = "no_tcu"
                        break
                if not emu.holding and t - emu.scenario_start_s >= end_s - 1e-9:
                    finished = True
                    break
                held = emu.holding
                out = emu.step(t)
                k += 1
                if trace is not None and not held:
                    trace.write(trace_row(emu))
                ts = t - emu.scenario_start_s
                for msg in out:
                    msg.timestamp = time.time()
                    err = faults.send_error(msg, ts) if faults and not held else None
                    try:
                        if err is not None:
                            raise err
                        bus.send(msg)
                    except (can.CanError, OSError):
                        send_errors += 1
                        continue
                    frames_sent += 1
                    if logger is not None:
                        msg.is_rx = False
                        logger.on_message_received(msg)
            if finished:
                stopped_by = "duration" if duration_s is not None else "scenario_end"
                break
            if stopped_by == "no_tcu":
                break
            await asyncio.sleep(max(0.0, t0 + k * STEP_S - loop.time()))
    finally:
        if notifier is not None:
            notifier.stop()
        if trace is not None:
            trace.close()
        if logger is not None:
            logger.stop()
    sim_time_s = max(0.0, k * STEP_S - emu.scenario_start_s) if not emu.holding else 0.0
    return EmulatorResult(
        scenario=scenario.name,
        stopped_by=stopped_by,
        sim_time_s=sim_time_s,
        wall_time_s=time.perf_counter() - wall0,
        steps=k,
        frames_sent=frames_sent,
        frames_received=frames_received,
        send_errors=send_errors,
        late_wakeups=late,
        max_lateness_s=max_late,
        kpi_summary=emu.kpi_summary(),
        counters=emu.counters,
        wait_s=wait_s if not emu.holding else k * STEP_S,
        problems=scenario_problems(emu, stopped_by, wait_tcu_s),
    )


def scenario_problems(emu: Emulator, stopped_by: str, wait_tcu_s: float | None = None) -> tuple[str, ...]:
    """Why a run's scenario did not complete, one phrase each (empty: it completed).

    Checked only for runs that reached their end (``duration`` / ``scenario_end``) or found no
    TCU; a run stopped by the user is not judged. A scenario without ``tcu_required`` only
    needs to reach its end."""
    sc = emu.scenario
    if stopped_by == "no_tcu":
        return (f"no TCU: its command frames were not VALID within --wait-tcu {wait_tcu_s:g} s "
                "(start tcu-service on the same interface and channel)",)
    if stopped_by not in ("duration", "scenario_end") or not sc.tcu_required:
        return ()
    problems = []
    c = emu.counters
    guards = {"MCU": emu.mcu.guard, "CAS": emu.cas.guard, "TSS": emu.tss.guard}
    if not any(g.ever_valid for g in guards.values()):
        problems.append(f"no valid TCU command was received ({c.frames_received} frames received)")
    else:
        lost = [n for n, g in guards.items() if g.losses]
        if lost:
            problems.append(f"TCU lost mid-run: valid commands stopped for 100 ms ({', '.join(lost)} fell back)")
    if emu.safe_state_seen_s is not None:
        problems.append(f"the TCU entered SAFE_STATE at t = {emu.safe_state_seen_s:.3f} s")
    target = sc.target_gear_at(emu.time_s)
    gear = transmitting_gear(emu.truth)
    if gear != target:
        problems.append(f"target gear {target} not reached (transmitting gear {gear} at t = {emu.time_s:.3f} s)")
    return tuple(problems)
