"""``DiagHook``: the TCU's diagnostics — fault detection → fault memory → store, UDS over ISO-TP.

The node calls two methods (both cheap and non-blocking; nothing here ever waits on a file or
the bus inside a tick):

* ``on_rx(msg, verdict, t_s)`` for every received frame: remembers the last frame per ID (the
  "triggering input" of a freeze frame) and hands diagnostic request frames to ISO-TP;
* ``on_cycle(node, inputs, out, t_s) -> out`` once per 10 ms cycle, after the output guard:
  one test result per DTC (:func:`evaluate_tests`), the fault memory update, a store snapshot
  handed to the writer thread when the memory changed, the clutch-test override of the clutch
  targets, clutch temperatures, shift counters and KPIs, and ``dtc_event_count`` for
  ``TCU_Status``.

The asyncio shell calls ``attach(loop, send, clock, next_tick_s)`` once the bus runs (ISO-TP
stack, UDS server replies, 0x78 responsePending for answers that wait on the store),
``after_tick()`` once each tick's frames are sent, and ``close()`` on exit (pending writes
flushed). With ``next_tick_s`` every piece of that work — ISO-TP over the received frames, a UDS
request, each response frame, each 0x78 check — runs in :class:`~tcu_service.diag.slots.TickSlots`:
never when a tick is due. Without ``attach`` (lockstep bench, unit tests) the fault memory
and store work the same; the UDS server is reachable through ``server.handle`` directly.
"""

from __future__ import annotations

import asyncio
import hashlib
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import replace
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

import can

from hevcan.codec import CanCodec
from hevcan.diag import ids
from hevcan.diag.transport import P2_SERVER_S, AsyncIsoTp, IsoTpConfig
from hevcan.supervision import FrameVerdict
from tcu_service.diag import store as store_mod
from tcu_service.diag.memory import FaultMemory
from tcu_service.diag.server import Pending, UdsServer
from tcu_service.diag.slots import TickSlots
from tcu_service.types import ShiftPhase, TcuInputs, TcuOutputs

#: lost-communication tests start this long into an operation cycle (or once the message was valid)
STARTUP_GRACE_S = 1.0
#: a message counts as lost after this long without a good frame (the reaction ladder's 100 ms rule)
LOST_AFTER_S = 0.100
#: 0x78 is sent this long after a request whose answer is not ready (margin below P2 = 50 ms)
PENDING_AFTER_S = P2_SERVER_S - 0.015
#: while still pending, 0x78 is repeated at this interval (below P2* = 5 s)
PENDING_REPEAT_S = 2.0
RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)

_SENDER_VALIDITY = (("hcu", "hcu_validity"), ("ems", "engine_validity"), ("mcu", "motor_validity"),
                    ("esc", "wheels_validity"), ("cas", "clutch_validity"), ("tss", "shafts_validity"))
#: (lost key, E2E key, TcuInputs attribute) per sender, built once (no string formatting per cycle)
_SENDER_TESTS = tuple((f"lost_{k}", f"e2e_{k}", attr) for k, attr in _SENDER_VALIDITY)


def software_version() -> str:
    try:
        return metadata.version("hev-dct-tcu")
    except metadata.PackageNotFoundError:  # pragma: no cover - not installed
        return "0+unknown"


# ---------------------------------------------------------------------------------------------
# clutch actuator test routine (pure)
# ---------------------------------------------------------------------------------------------
class ClutchTest:
    """Stroke one clutch to ``stroke_mm`` and back, at standstill in neutral only.

    Profile: ramp up ``ramp_s``, hold ``hold_s``, ramp down ``ramp_s``; completed once the
    measured position is back below ``returned_mm`` (within ``return_timeout_s``). Aborted (target
    back to 0 at once) when the vehicle moves, a gear engages, SAFE_STATE or invalid inputs.
    """

    def __init__(self, stroke_mm: float = 8.0, ramp_s: float = 0.3, hold_s: float = 0.2,
                 returned_mm: float = 0.5, return_timeout_s: float = 1.0, standstill_m_s: float = 0.3) -> None:
        self.stroke_mm = stroke_mm
        self.ramp_s = ramp_s
        self.hold_s = hold_s
        self.returned_mm = returned_mm
        self.return_timeout_s = return_timeout_s
        self.standstill_m_s = standstill_m_s
        self.clutch = 0
        self.t0: float | None = None
        self.status: int | None = None  # None = never run
        self.reason = 0
        self.peak_mm = 0.0
        self.final_mm = 0.0
        self.duration_s = 0.0
        self.refused_reason = 0  # why the last start request was refused (0: it was not)
        self._stop_requested = False

    @property
    def running(self) -> bool:
        return self.status == ids.RoutineStatus.RUNNING

    def conditions(self, inputs: TcuInputs | None, out: TcuOutputs | None) -> int:
        """0 if the test may run, else the reason code (:class:`hevcan.diag.ids.ClutchTestResult`)."""
        if inputs is None or out is None:
            return 4
        if out.phase is ShiftPhase.SAFE_STATE:
            return 3
        if not (inputs.wheels_validity.valid and inputs.shafts_validity.valid and inputs.clutch_validity.valid):
            return 4
        if abs(inputs.vehicle_speed_m_s) > self.standstill_m_s:
            return 1
        if inputs.shaft1_gear or inputs.shaft2_gear or out.phase is not ShiftPhase.FIXED_GEAR:
            return 2
        return 0

    def start(self, clutch: int, t_s: float, inputs: TcuInputs | None, out: TcuOutputs | None) -> int:
        reason = self.refused_reason = self.conditions(inputs, out)
        if reason:
            return reason
        self.clutch, self.t0, self.status, self.reason = clutch, t_s, ids.RoutineStatus.RUNNING, 0
        self.peak_mm = self.final_mm = self.duration_s = 0.0
        self._stop_requested = False
        return 0

    def stop(self) -> None:
        self._stop_requested = True

    def target_mm(self, e: float) -> float:
        r, h = self.ramp_s, self.hold_s
        if e < r:
            return self.stroke_mm * e / r
        if e < r + h:
            return self.stroke_mm
        if e < 2 * r + h:
            return self.stroke_mm * (1.0 - (e - r - h) / r)
        return 0.0

    def step(self, inputs: TcuInputs, out: TcuOutputs, t_s: float) -> TcuOutputs:
        """The outputs with the tested clutch's target overridden while running."""
        if not self.running or self.t0 is None:
            return out
        e = t_s - self.t0
        meas = inputs.clutch_position_mm(self.clutch)
        self.peak_mm = max(self.peak_mm, meas)
        reason = 5 if self._stop_requested else self.conditions(inputs, out)
        self.duration_s = e
        if reason:
            self._end(ids.RoutineStatus.ABORTED, reason, meas)
            return out  # the normal outputs (both clutches open at standstill in neutral)
        if e >= 2 * self.ramp_s + self.hold_s:
            if meas < self.returned_mm:  # "below" (docs/DIAGNOSTICS.md §4)
                self._end(ids.RoutineStatus.COMPLETED, 0, meas)
            elif e >= 2 * self.ramp_s + self.hold_s + self.return_timeout_s:
                self._end(ids.RoutineStatus.ABORTED, 6, meas)
        target = self.target_mm(e) if self.running else 0.0
        if self.clutch == 1:
            return replace(out, clutch1_target_mm=target)
        return replace(out, clutch2_target_mm=target)

    def _end(self, status: int, reason: int, meas: float) -> None:
        self.status, self.reason, self.final_mm = status, reason, meas

    def result(self) -> bytes | None:
        if self.status is None:
            return None
        return ids.ClutchTestResult(self.status, self.clutch, self.peak_mm, self.final_mm, self.duration_s,
                                    self.reason).encode()


# ---------------------------------------------------------------------------------------------
# measurements (pure)
# ---------------------------------------------------------------------------------------------
class ClutchThermal:
    """Lumped clutch temperature estimate from the commanded torque and the measured slip.

    ``C dT/dt = |T_c · slip| − (T − T_amb)/R`` per clutch (``C`` J/K, ``R`` K/W).
    """

    def __init__(self, heat_capacity_j_k: float = 2300.0, resistance_k_w: float = 0.05,
                 ambient_c: float = 40.0) -> None:
        self.c, self.r, self.ambient = heat_capacity_j_k, resistance_k_w, ambient_c
        self.temp_c = {1: ambient_c, 2: ambient_c}

    def step(self, inputs: TcuInputs, out: TcuOutputs, dt_s: float) -> dict[int, float]:
        power = {1: 0.0, 2: 0.0}
        if inputs.engine_validity.valid and inputs.shafts_validity.valid:
            for k, torque in ((1, out.clutch1_torque_cmd_nm), (2, out.clutch2_torque_cmd_nm)):
                slip = inputs.input_speed_rad_s - inputs.shaft_speed_rad_s(k)
                power[k] = abs(torque * slip)
        for k in (1, 2):
            t = self.temp_c[k]
            self.temp_c[k] = t + dt_s * (power[k] - (t - self.ambient) / self.r) / self.c
        return power


class ShiftMeter:
    """Shift counters per gear pair and the last shift's KPIs, as the TCU measures them.

    * inertia-phase time: first INERTIA_PHASE cycle → on-coming slip estimate below 10 rpm;
    * peak jerk: |d²v/dt²| of the ESC vehicle speed, each derivative low-pass filtered (10 Hz);
    * clutch energy: ∫ Σ |T_c,cmd · slip| dt over the shift.
    """

    def __init__(self) -> None:
        self.counters = {p: 0 for p in ids.GEAR_PAIRS}
        self.last = {"from_gear": 0, "to_gear": 0, "inertia_phase_s": 0.0, "peak_jerk_m_s3": 0.0,
                     "clutch_energy_j": 0.0}
        self._phase = ShiftPhase.FIXED_GEAR
        self._from = 0
        self._t_ip: float | None = None
        self._ip_s: float | None = None
        self._energy = 0.0
        self._peak = 0.0
        self._v: float | None = None
        self._a = 0.0
        self._j = 0.0

    def step(self, inputs: TcuInputs, out: TcuOutputs, t_s: float, dt_s: float, power_w: float) -> bool:
        """Returns True when a shift completed in this cycle (counters changed)."""
        alpha = dt_s / (dt_s + 1.0 / (2 * math.pi * 10.0)) if dt_s > 0 else 0.0
        v = inputs.vehicle_speed_m_s
        if self._v is not None and dt_s > 0 and inputs.wheels_validity.valid:
            a_new = (v - self._v) / dt_s
            a_prev = self._a
            self._a += alpha * (a_new - self._a)
            self._j += alpha * ((self._a - a_prev) / dt_s - self._j)
        self._v = v
        phase = out.phase
        shifting = phase in (ShiftPhase.PRESELECT, ShiftPhase.TORQUE_PHASE, ShiftPhase.INERTIA_PHASE,
                             ShiftPhase.LOCKUP)
        completed = False
        if shifting and self._phase is ShiftPhase.FIXED_GEAR:
            self._from, self._t_ip, self._ip_s, self._energy, self._peak = out.current_gear, None, None, 0.0, 0.0
        if shifting:
            self._energy += power_w * dt_s
            if phase in (ShiftPhase.TORQUE_PHASE, ShiftPhase.INERTIA_PHASE, ShiftPhase.LOCKUP):
                self._peak = max(self._peak, abs(self._j))
            if phase is ShiftPhase.INERTIA_PHASE and self._t_ip is None:
                self._t_ip = t_s
            if (self._t_ip is not None and self._ip_s is None and phase is not ShiftPhase.INERTIA_PHASE
                    and abs(out.slip_estimate_rad_s) < 10.0 / RAD_S_TO_RPM):
                self._ip_s = t_s - self._t_ip
        elif self._phase in (ShiftPhase.LOCKUP,) and phase is ShiftPhase.FIXED_GEAR:
            pair = (self._from, out.current_gear)
            if pair in self.counters:
                self.counters[pair] += 1
                completed = True
            ip = self._ip_s if self._ip_s is not None else (t_s - self._t_ip if self._t_ip is not None else 0.0)
            self.last = {"from_gear": self._from, "to_gear": out.current_gear, "inertia_phase_s": ip,
                         "peak_jerk_m_s3": self._peak, "clutch_energy_j": self._energy}
        self._phase = phase
        return completed


# ---------------------------------------------------------------------------------------------
# fault detection → test results (pure)
# ---------------------------------------------------------------------------------------------
class TestState:
    """Counters of the previous cycle (event-type tests look at what changed)."""

    def __init__(self) -> None:
        self.intrusions = 0
        self.send_errors = 0
        self.overruns = 0


def evaluate_tests(node, inputs: TcuInputs, out: TcuOutputs, t_cycle_s: float, prev: TestState) -> dict[str, bool | None]:
    """One result per DTC key for this cycle (``None`` = not tested); see docs/DIAGNOSTICS.md."""
    res: dict[str, bool | None] = {}
    for lost_key, e2e_key, attr in _SENDER_TESTS:
        v = getattr(inputs, attr)
        if v.valid:
            res[lost_key] = False
            res[e2e_key] = False
        else:
            # lost: no good frame for the ladder's 100 ms (a 30 ms INVALID blip is not a loss)
            tested = v.ever_valid or t_cycle_s >= STARTUP_GRACE_S
            lost = v.stale_s >= LOST_AFTER_S and not v.e2e_fault
            res[lost_key] = True if tested and lost else None
            res[e2e_key] = True if v.e2e_fault else None
    ladder = node.ladder
    res["intrusion"] = ladder.intrusions > prev.intrusions
    res["send_error"] = ladder.send_errors > prev.send_errors if ladder.consecutive_send_errors else False
    res["overrun"] = ladder.cycle_overruns > prev.overruns
    prev.intrusions, prev.send_errors, prev.overruns = ladder.intrusions, ladder.send_errors, ladder.cycle_overruns
    res["timing"] = out.faults.timing
    mon = node.monitors
    # the ladder's own wheel/shaft check latches _plausibility_fault too (so do the monitors' reports)
    ladder_plaus = bool(getattr(ladder, "_plausibility_fault", False))
    res["plaus_wheel_shaft"] = bool(mon.wheel_shaft.debounce.fault
                                    or (ladder_plaus and not mon.motor_engine.debounce.fault))
    res["plaus_motor_engine"] = bool(mon.motor_engine.debounce.fault)
    for k in (1, 2):
        res[f"clutch{k}_tracking"] = bool(mon.tracking[k].debounce.fault)
        res[f"clutch{k}_stuck"] = bool(mon.stuck[k].fault)
        res[f"clutch{k}_reported"] = (bool(getattr(inputs, f"clutch{k}_fault")) if inputs.clutch_validity.valid
                                      else None)
    return res


# ---------------------------------------------------------------------------------------------
# the hook
# ---------------------------------------------------------------------------------------------
class DiagHook:
    """Diagnostics of one TCU (see the module docstring).

    Parameters
    ----------
    store_path : the persistent store (``None`` = :func:`tcu_service.diag.store.default_store_path`).
    vin : configured VIN (used until a VIN is written with 0x2E; that one is persisted).
    secret : seed/key secret.
    serial, part_number : identification.
    isotp : ISO-TP configuration (IDs from the DBC by default).
    design_files : name → path of the loaded design files (their SHA-256 is in DID 0xFD03).
    codec : the node's :class:`~hevcan.codec.CanCodec`, for the ISO-TP IDs and the DTC trigger frames
        (``None``: the packaged DBC is loaded once here).
    log : where the one-line store messages go (stderr).
    writer : a :class:`~tcu_service.diag.store.StoreWriter` (tests inject a slow one).
    """

    def __init__(self, store_path: str | Path | None = None, *, vin: str = "", secret: bytes = ids.DEFAULT_SECRET,
                 serial: str = "HDT-TCU-000001", part_number: str = "HEVDCT-TCU-01",
                 isotp: IsoTpConfig | None = None, design_files: Mapping[str, str | Path] | None = None,
                 log: TextIO | None = None, writer: store_mod.StoreWriter | None = None,
                 write: Callable[[Path, bytes], None] = store_mod.write_atomic,
                 codec: CanCodec | None = None) -> None:
        self.log = log if log is not None else sys.stderr
        self.store_path = Path(store_path) if store_path is not None else store_mod.default_store_path()
        codec = codec or CanCodec()  # one DBC load at start-up, never in a tick
        self.isotp_config = isotp or IsoTpConfig.from_dbc(codec)
        self._trigger_ids = _trigger_frame_ids(codec)
        self.memory = FaultMemory()
        self.security_attempts = 0
        self.vin_configured = vin
        self.vin_written: str | None = None
        self.serial = serial
        self.part_number = part_number
        self.version = software_version()
        self.design_hashes = {n: hashlib.sha256(Path(p).read_bytes()).hexdigest()
                              for n, p in (design_files or {}).items()}
        self.meter = ShiftMeter()
        self.thermal = ClutchThermal()
        self.routine = ClutchTest()
        self.load_message = ""
        result = store_mod.load(self.store_path)
        pending_events: list[str] = []
        if result.corrupt:
            self.load_message = result.message
            print(f"tcu-service: warning: {result.message}", file=self.log, flush=True)
            pending_events.append("memory_lost")
        elif result.data is not None:
            try:
                self._restore(result.data)
            except (KeyError, ValueError, TypeError, AttributeError) as exc:
                # parsed JSON of the right schema but inconsistent content: same as corrupt
                self.memory = FaultMemory()
                self._move_aside(f"inconsistent content ({exc})")
                pending_events.append("memory_lost")
        self.memory.start_operation_cycle()
        self.writer = writer or store_mod.StoreWriter(self.store_path, on_error=self._write_error, write=write)
        self._events = pending_events
        self._pending_events_applied = False
        self.server = UdsServer(self, secret)
        self.last_frames: dict[int, tuple[float, bytes]] = {}
        self.last_intrusion: tuple[float, int, bytes] | None = None
        self.tests = TestState()
        self.last_inputs: TcuInputs | None = None
        self.last_outputs: TcuOutputs | None = None
        self._prev_outputs: TcuOutputs | None = None
        self.t_start_s: float | None = None
        self._t_prev: float | None = None
        self._saved_revision = -1
        self.transport: AsyncIsoTp | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clock: Callable[[], float] | None = None
        self._pending_timers: list[asyncio.TimerHandle] = []
        self.slots: TickSlots | None = None
        self._to_encode: tuple[int, dict] | None = None
        self.responses_sent = 0
        self.pending_sent = 0
        self.server_errors = 0
        self._save()

    def summary_line(self) -> str:
        """One clause for the service's exit line: the diagnostic work done in tick-safe slots.

        Empty when no slot scheduler is attached or no work unit ran.
        """
        slots = self.slots
        if slots is None or not slots.units:
            return ""
        w = slots.summary()
        return (f"diagnostic work {w['units']} units p99 {w['work_p99_ms']:.3f} max {w['work_max_ms']:.3f} ms "
                f"({w['deferred']} deferred to after a tick, {w['overlaps']} overlapping a tick)")

    # ------------------------------------------------------------------ store
    def _restore(self, data: dict) -> None:
        self.memory.load_json(data["memory"])
        attempts = data.get("security_attempts", 0)
        if not isinstance(attempts, int) or attempts < 0:
            raise ValueError(f"bad security_attempts {attempts!r}")
        self.security_attempts = min(attempts, ids.MAX_KEY_ATTEMPTS)
        vin = data.get("vin")
        self.vin_written = vin if isinstance(vin, str) and ids.valid_vin(vin) else None
        counters = data.get("shift_counters", {})
        for a, b in ids.GEAR_PAIRS:
            self.meter.counters[(a, b)] = int(counters.get(f"{a}-{b}", 0))

    def _move_aside(self, why: str) -> None:
        import os
        import time

        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        backup = self.store_path.with_name(f"{self.store_path.name}.corrupt-{stamp}")
        try:
            os.replace(self.store_path, backup)
            where = f"kept as {backup}"
        except OSError as exc:
            where = f"could not keep it aside ({exc})"
        self.load_message = f"diagnostic store {self.store_path} unreadable ({why}); {where}; fault memory lost"
        print(f"tcu-service: warning: {self.load_message}", file=self.log, flush=True)

    def _write_error(self, message: str) -> None:
        print(f"tcu-service: warning: {message}", file=self.log, flush=True)

    def snapshot(self) -> dict:
        return {"memory": self.memory.to_json(), "security_attempts": self.security_attempts,
                "vin": self.vin_written, "shift_counters": {f"{a}-{b}": n for (a, b), n in self.meter.counters.items()}}

    def _save(self) -> int:
        self.memory.revision += 1
        rev = self.memory.revision
        snap = self.snapshot()
        if self.slots is None:
            self.writer.submit(rev, snap)  # the writer thread encodes it
        else:  # encoded in a slot between ticks (the writer thread then only does the file I/O)
            queued = self._to_encode is not None
            self._to_encode = (rev, snap)
            if not queued:
                self.slots.submit(self._encode_pending)
        self._saved_revision = rev
        return rev

    def _encode_pending(self) -> None:
        if self._to_encode is not None:
            rev, snap = self._to_encode
            self._to_encode = None
            self.writer.submit(rev, store_mod.encode(snap))

    def _written(self, revision: int) -> Callable[[], bool]:
        return lambda: self.writer.written(revision)

    # ------------------------------------------------------------------ DiagContext (server side)
    @property
    def vin(self) -> str:
        return self.vin_written or self.vin_configured

    def read_did(self, did: int) -> bytes | None:
        codec = ids.DID_CODECS.get(did)
        if codec is None or did not in ids.READABLE_DIDS:
            return None
        out = self.last_outputs
        value: Any
        if did == ids.DID_PART_NUMBER:
            value = self.part_number
        elif did == ids.DID_SOFTWARE_VERSION:
            value = self.version
        elif did == ids.DID_SERIAL_NUMBER:
            value = self.serial
        elif did == ids.DID_VIN:
            value = self.vin.ljust(ids.VIN_LENGTH)
        elif did == ids.DID_GEAR_STATE:
            value = {"current_gear": out.current_gear if out else 0, "target_gear": out.target_gear if out else 0,
                     "shift_phase": int(out.phase) if out else 0}
        elif did == ids.DID_CLUTCH_TEMPERATURES:
            value = {"clutch1_c": self.thermal.temp_c[1], "clutch2_c": self.thermal.temp_c[2]}
        elif did == ids.DID_SHIFT_COUNTERS:
            value = {f"shifts_{a}_{b}": n for (a, b), n in self.meter.counters.items()}
        elif did == ids.DID_DESIGN_HASHES:
            value = list(self.design_hashes.values())
        elif did == ids.DID_LAST_SHIFT_KPIS:
            value = self.meter.last
        else:  # DID_OPERATION
            t = 0.0 if self._t_prev is None or self.t_start_s is None else self._t_prev - self.t_start_s
            value = {"operation_cycle": self.memory.operation_cycle, "time_in_cycle_s": t}
        return codec.encode(value)

    def write_vin(self, vin: str) -> Callable[[], bool]:
        self.vin_written = vin
        return self._written(self._save())

    def clear_dtcs(self) -> Callable[[], bool]:
        self.memory.clear()
        return self._written(self._save())

    def save_security(self) -> None:
        self._save()

    def routine_start(self, clutch: int, t_s: float) -> int | None:
        from udsoncan import Response

        if self.routine.running:
            return Response.Code.RequestSequenceError
        reason = self.routine.start(clutch, t_s, self.last_inputs, self.last_outputs)
        if reason:
            print(f"tcu-service: clutch test refused: {ids.ClutchTestResult.REASONS[reason]}", file=self.log, flush=True)
            return Response.Code.ConditionsNotCorrect
        return None

    def routine_stop(self, t_s: float) -> int | None:
        from udsoncan import Response

        if not self.routine.running:
            return Response.Code.RequestSequenceError
        self.routine.stop()
        return None

    def routine_results(self) -> bytes | None:
        return self.routine.result()

    # ------------------------------------------------------------------ events from outside the cycle
    def report_event(self, key: str) -> None:
        """A fault detected outside the per-cycle tests (``design_invalid``, ``internal_error``)."""
        if key not in self.memory.by_key:
            raise KeyError(f"unknown DTC key {key!r}")
        self._events.append(key)
        if self.last_inputs is not None:  # apply now: the cycle may never run again
            self._apply_events(self._t_prev or 0.0)

    def _apply_events(self, t_s: float) -> None:
        while self._events:
            self.memory.report(self._events.pop(0), True, lambda d: self._freeze(d, t_s))
        self._save()

    # ------------------------------------------------------------------ node side
    def on_rx(self, msg: can.Message, verdict: FrameVerdict, t_s: float) -> None:
        if verdict is FrameVerdict.DIAGNOSTIC:
            if self.transport is not None:
                self.transport.feed(msg)
            return
        if verdict is FrameVerdict.INTRUSION:
            self.last_intrusion = (t_s, msg.arbitration_id, bytes(msg.data))
        self.last_frames[msg.arbitration_id] = (t_s, bytes(msg.data))

    def on_cycle(self, node, inputs: TcuInputs, out: TcuOutputs, t_s: float) -> TcuOutputs:
        if self.t_start_s is None:
            self.t_start_s = t_s
        dt = 0.0 if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        self.server.tick(t_s)
        out = self.routine.step(inputs, out, t_s)
        self._prev_outputs = self.last_outputs  # the state before this cycle's reaction (freeze frame)
        self.last_inputs, self.last_outputs = inputs, out
        revision = self.memory.revision
        if self._events:
            self._apply_events(t_s)
        self.memory.report_many(evaluate_tests(node, inputs, out, t_s - self.t_start_s, self.tests),
                                lambda d: self._freeze(d, t_s))
        power = self.thermal.step(inputs, out, dt)
        if self.meter.step(inputs, out, t_s, dt, power[1] + power[2]):
            self.memory.revision += 1
        if self.memory.revision != revision:
            self._save()
        if out.dtc_event_count == self.memory.events:
            return out
        return replace(out, dtc_event_count=self.memory.events)

    def _freeze(self, d: ids.DtcDef, t_s: float) -> dict[int, dict]:
        # inputs of the detecting cycle; gear and phase as before the TCU reacted to the fault
        inputs = self.last_inputs or TcuInputs()
        out = self._prev_outputs or self.last_outputs or TcuOutputs()
        frame_id, age_ms, data = 0xFFFF, 0.0, bytes(8)
        if d.trigger == "*" and self.last_intrusion is not None:
            t_f, frame_id, data = self.last_intrusion
            age_ms = (t_s - t_f) * 1000
        elif d.trigger and d.trigger != "*":
            frame_id = self._trigger_ids[d.trigger]
            seen = self.last_frames.get(frame_id)
            if seen is not None:
                age_ms = (t_s - seen[0]) * 1000
                data = seen[1]
            else:
                age_ms = 0xFFFF
        data = bytes(data[:8]).ljust(8, b"\x00")
        trig = {"frame_id": frame_id, "age_ms": max(0.0, min(0xFFFF, age_ms))}
        trig.update({f"b{i}": data[i] for i in range(8)})
        return {
            ids.DID_SNAP_TIME: {"operation_cycle": self.memory.operation_cycle,
                                "time_s": t_s - (self.t_start_s if self.t_start_s is not None else t_s)},
            ids.DID_SNAP_SPEED: {"vehicle_speed_kmh": max(0.0, inputs.vehicle_speed_m_s * 3.6)},
            ids.DID_SNAP_GEAR: {"current_gear": out.current_gear, "target_gear": out.target_gear,
                                "shift_phase": int(out.phase)},
            ids.DID_SNAP_INPUT_SPEED: {"input_speed_rpm": max(0.0, inputs.input_speed_rad_s * RAD_S_TO_RPM)},
            ids.DID_SNAP_CLUTCH: {"clutch1_mm": max(0.0, inputs.clutch1_position_mm),
                                  "clutch2_mm": max(0.0, inputs.clutch2_position_mm)},
            ids.DID_SNAP_TRIGGER: trig,
        }

    # ------------------------------------------------------------------ asyncio side
    def attach(self, loop: asyncio.AbstractEventLoop, send: Callable[[can.Message], None],
               clock: Callable[[], float], next_tick_s: Callable[[], float] | None = None) -> None:
        """Start answering on the bus: ``send`` one frame now, ``clock`` = the node's time.

        ``next_tick_s`` (the ticker's next deadline, monotonic clock): every piece of diagnostic
        work then runs in :class:`~tcu_service.diag.slots.TickSlots` (never when a tick is due;
        the shell calls :meth:`after_tick` once a tick's frames are sent). Without it the work
        runs where it arises (frame reception, timers).
        """
        self._loop = loop
        self._clock = clock
        self.slots = TickSlots(loop, next_tick_s) if next_tick_s is not None else None
        self.transport = AsyncIsoTp(loop, self.isotp_config, send, self._on_request,
                                    run_soon=self.slots.submit if self.slots is not None else None)

    def after_tick(self) -> None:
        """A tick's frames are sent: the slot for the queued diagnostic work (:class:`TickSlots`)."""
        if self.slots is not None:
            self.slots.after_tick()

    def _on_request(self, payload: bytes, functional: bool) -> None:
        assert self._clock is not None and self.transport is not None
        try:
            result = self.server.handle(payload, self._clock(), functional)
        except Exception as exc:  # noqa: BLE001 - a server bug must not reach the TCU's loop
            self.server_errors += 1
            print(f"tcu-service: warning: diagnostic request {payload[:8].hex()} failed: {exc!r}",
                  file=self.log, flush=True)
            result = bytes((0x7F, payload[0], 0x10)) if payload else None  # generalReject
        if result is None:
            return
        if isinstance(result, Pending):
            if result.ready():
                self._respond(result.response)
            else:
                self._wait(result, payload[0], first=True)
            return
        self._respond(result)

    def _respond(self, payload: bytes) -> None:
        if self.transport is not None:
            self.responses_sent += 1
            self.transport.send(payload)

    def _wait(self, pending: Pending, sid: int, first: bool = False, since: float | None = None) -> None:
        loop = self._loop
        assert loop is not None
        now = loop.time()
        since = now if since is None else since

        def due() -> None:  # timer → a unit of diagnostic work in the next slot
            if self.slots is not None:
                self.slots.submit(check)
            else:
                check()

        def check() -> None:
            if pending.ready():
                self._respond(pending.response)
                return
            t = loop.time()
            if first or t - since >= PENDING_REPEAT_S:
                self.pending_sent += 1
                self._respond(bytes((0x7F, sid, 0x78)))
                self._wait(pending, sid, since=t)
            else:
                self._wait(pending, sid, since=since)

        self._pending_timers = [h for h in self._pending_timers if not h.cancelled()]
        self._pending_timers.append(loop.call_later(PENDING_AFTER_S if first else 0.002, due))

    def close(self) -> None:
        """Stop answering, write what is pending (bounded)."""
        for h in self._pending_timers:
            h.cancel()
        if self.transport is not None:
            self.transport.close()
        if self.slots is not None:
            self.slots.close()
        self._encode_pending()  # a snapshot still waiting for its slot is written too
        self.writer.close()


def _trigger_frame_ids(codec: CanCodec) -> dict[str, int]:
    """Frame ID of every DTC's triggering message."""
    return {d.trigger: codec.spec(d.trigger).frame_id for d in ids.DTCS if d.trigger and d.trigger != "*"}
