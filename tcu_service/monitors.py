"""Detection beyond E2E: inter-arrival, plausibility and actuator monitors.

Pure and clock-free like :mod:`hevcan.supervision`: every entry point takes the time (or
the cycle's values) as arguments; nothing here imports python-can, asyncio or a clock. Each
monitor keeps a tiny state, a :class:`Debounce`, and returns a :class:`MonitorResult` (fault flag
+ the raw per-cycle check) that the reaction ladder maps to a ``TCU_Status`` bit
(docs/DESIGN.md §4.2):

=====================================  ====================================  =================
monitor                                checks                                status bit
=====================================  ====================================  =================
:class:`InterArrivalMonitor`           per RX ID: short intervals (spoofed   ``FaultTiming``
                                       copies, replays) and floods
:class:`WheelShaftPlausibility`        each of the four wheel speeds vs      ``FaultPlausibility``
                                       ``r_w · ω_k / i_k`` of every engaged
                                       input shaft
:class:`MotorEnginePlausibility`       motor speed vs engine speed (parallel ``FaultPlausibility``
                                       mode: one rigid input side)
:class:`ClutchTrackingMonitor`         measured clutch position vs a         ``FaultActuator``
                                       reference model of the commanded one
:class:`ClutchStuckMonitor`            clutch commanded open but still       ``FaultActuator``
                                       closed, or commanded closed but the
                                       slip does not fall (stuck open)
=====================================  ====================================  =================

Thresholds are named constants below, each with its physical justification; every monitor
takes them as constructor arguments so tests (and calibration) can change them.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from hevcan.fastinit import fast_init

# ----------------------------------------------------------------------------------------------
# thresholds (physical justification in the comments)
# ----------------------------------------------------------------------------------------------
#: Nominal cycle of an RX message when no per-message cycle is given (the TCU node passes each
#: message's ``GenMsgCycleTime`` from the DBC; docs/DESIGN.md §4: all 10 ms today).
CYCLE_S = 0.010
#: An interval shorter than this fraction of the cycle is "short". A copy injected between two
#: genuine frames halves the interval (≤ 0.5 T on one side); a replayed or flooded stream gives
#: intervals near 0. Real-time jitter (docs/DESIGN.md §5: p99 late ≈ 2.2 ms on the stock loop, bursts of
#: at most one frame after a late plant wake-up) shrinks a genuine interval to ≈ 0.75 T at worst,
#: so 0.6 T separates the two with margin on both sides.
SHORT_INTERVAL_FRACTION = 0.6
#: Debounce of the injection check: this many short intervals among the last
#: ``INTERARRIVAL_WINDOW`` frames. One late-then-early genuine pair gives one short interval; a
#: 2× rate injection gives one per injected frame (≥ 3 within 30 ms).
SHORT_INTERVALS_TO_FLAG = 3
INTERARRIVAL_WINDOW = 8
#: Flood: more than this many frames of one ID within one cycle. A late TCU tick can deliver two
#: genuine frames in one cycle (one held over + the current one); a third is impossible without a
#: second sender. Detected at once (no debounce: it cannot be jitter).
FLOOD_FRAMES_PER_CYCLE = 2
#: A timing fault stays set this long after the last short interval / flood (so it is visible in
#: the 10 ms TCU_Status for at least 100 status frames; docs/DESIGN.md §4.2 uses 1 s windows alike).
TIMING_HOLD_S = 1.0

#: docs/DESIGN.md §4.2: wheel speed vs output-shaft speed × ratio > 2 m/s for 3 cycles. 2 m/s covers
#: drive-shaft shuffle (|ω_o − ω_w| ≈ 3 rad/s at the output shaft → ≈ 0.9 m/s at the wheel),
#: tyre slip at part load (< 5 % of 6 m/s) and the outer wheel in a tight corner (+10 %).
WHEEL_SHAFT_TOL_M_S = 2.0
WHEEL_SHAFT_CYCLES = 3
#: Below this input-shaft speed the shaft sensor (0.25 rpm steps, Hall pick-up) is not trusted
#: (creeping, stand-still): no wheel/shaft check.
MIN_SHAFT_SPEED_RAD_S = 5.0

#: Parallel mode (engine clutch closed): motor and engine sit on one input shaft (docs/DESIGN.md §2.1),
#: so their speeds differ only by the dual-mass flywheel's twist oscillation (a few rad/s at
#: 20–30 Hz) and quantisation (0.5 / 0.25 rpm). 20 rad/s (≈ 190 rpm) is ≫ both and ≪ any real
#: disagreement (a spoofed or stuck speed sensor during a shift moves by 100+ rad/s).
MOTOR_ENGINE_TOL_RAD_S = 20.0
MOTOR_ENGINE_CYCLES = 3

#: Reference model of the clutch actuator (docs/DESIGN.md §2.3: first order τ ≈ 25 ms + rate limit;
#: the plant uses 100 mm/s). The monitor predicts the position from the command history.
ACTUATOR_TAU_S = 0.025
ACTUATOR_RATE_MM_S = 100.0
#: Tracking tolerance: one cycle of timing uncertainty (frames are one cycle old, the command
#: reaches the CAS within the cycle) is 1 mm at the rate limit, plus calibration spread of τ
#: (±30 %) ≈ 0.5 mm; 2 mm leaves margin. Debounced over 3 cycles (docs/DESIGN.md §4.2 style).
ACTUATOR_TRACKING_TOL_MM = 2.0
ACTUATOR_TRACKING_CYCLES = 3
#: Kiss point (docs/DESIGN.md §2.3, ≈ 2.5 mm): at or below it the clutch transmits no torque.
KISS_POINT_MM = 2.5
#: Stuck closed: commanded at/below the kiss point but measured above it + margin for longer
#: than the worst normal opening (12 mm → 2.5 mm at 100 mm/s = 95 ms; from the usual clamp
#: position ≈ 8 mm: 55 ms + τ + one CAN cycle ≈ 90 ms). The tracking monitor catches a stuck
#: actuator earlier; this one is the model-free backstop.
STUCK_OPEN_MARGIN_MM = 0.5
STUCK_CLOSED_SETTLE_S = 0.12
#: Stuck open (does not engage): commanded beyond the kiss point by this much and the slip of
#: that clutch still above STUCK_OPEN_SLIP_RAD_S after STUCK_OPEN_ENGAGE_S. A commanded clamp
#: locks the clutch within the inertia phase (≤ 0.4 s target + 0.4 s lock-up): 1.0 s is beyond
#: any normal engagement.
STUCK_OPEN_CMD_MARGIN_MM = 1.0
STUCK_OPEN_SLIP_RAD_S = 10.0
STUCK_OPEN_ENGAGE_S = 1.0
#: After (re)start — commands not known, or the TCU just left its start-up wait — the actuator
#: checks wait this many cycles, following the measurement: a full stroke takes 12 mm / 100 mm/s
#: = 120 ms, plus τ and two CAN cycles ≈ 170 ms, so 20 cycles (200 ms) covers any travel the
#: start-up commands may have started.
ACTUATOR_GRACE_CYCLES = 20


# ----------------------------------------------------------------------------------------------
# building blocks
# ----------------------------------------------------------------------------------------------
@fast_init
@dataclass(frozen=True)
class MonitorResult:
    """Outcome of one monitor evaluation."""

    fault: bool  # debounced fault flag (what the reaction uses)
    raw: bool  # this evaluation's check failed (before debounce)
    detail: str = ""


OK_RESULT = MonitorResult(False, False)
#: the four results without a detail, shared (frozen): (fault, raw) → MonitorResult
_PLAIN = {(f, r): MonitorResult(f, r) for f in (False, True) for r in (False, True)}
_PLAIN[(False, False)] = OK_RESULT
#: the same, indexed [fault][raw]
_PLAIN_BY = ((_PLAIN[(False, False)], _PLAIN[(False, True)]), (_PLAIN[(True, False)], _PLAIN[(True, True)]))


class Debounce:
    """Counter debounce: ``fault`` after ``set_count`` consecutive bad samples; cleared after
    ``clear_count`` consecutive good ones (``clear_count = 0``: latched until :meth:`reset`)."""

    __slots__ = ("set_count", "clear_count", "bad", "good", "fault")

    def __init__(self, set_count: int, clear_count: int = 0) -> None:
        if set_count < 1 or clear_count < 0:
            raise ValueError("set_count must be ≥ 1 and clear_count ≥ 0")
        self.set_count = set_count
        self.clear_count = clear_count
        self.bad = 0
        self.good = 0
        self.fault = False

    def update(self, bad: bool) -> bool:
        if bad:
            self.bad += 1
            self.good = 0
            if self.bad >= self.set_count:
                self.fault = True
        else:
            self.bad = 0
            self.good += 1
            if self.fault and self.clear_count and self.good >= self.clear_count:
                self.fault = False
        return self.fault

    def reset(self) -> None:
        self.bad = self.good = 0
        self.fault = False


# ----------------------------------------------------------------------------------------------
# inter-arrival
# ----------------------------------------------------------------------------------------------
@dataclass(slots=True)
class _Arrivals:
    last_s: float | None = None
    this_cycle: int = 0
    short: deque = None  # type: ignore[assignment]  # 1 = short interval, per frame
    min_interval_s: float = 0.0  # an interval shorter than this is short (fraction × its cycle)
    last_fault_s: float | None = None
    floods: int = 0
    injections: int = 0


class InterArrivalMonitor:
    """Per-ID inter-arrival monitor: injection (short intervals) and flood (frames per cycle).

    ``on_frame(frame_id, t_s)`` for every received frame of a monitored ID (before or regardless
    of its E2E verdict: a spoofed copy with a valid CRC is exactly what it must see);
    ``tick(t_s)`` once per TCU cycle. ``fault(t_s)`` is true while any ID had a short-interval or
    flood detection within ``hold_s``. ``cycle_s`` is the nominal cycle of every ID, or a mapping
    ID → cycle (the DBC's ``GenMsgCycleTime`` of each message).
    """

    def __init__(
        self,
        frame_ids: Iterable[int],
        cycle_s: float | Mapping[int, float] = CYCLE_S,
        *,
        short_fraction: float = SHORT_INTERVAL_FRACTION,
        short_to_flag: int = SHORT_INTERVALS_TO_FLAG,
        window: int = INTERARRIVAL_WINDOW,
        flood_per_cycle: int = FLOOD_FRAMES_PER_CYCLE,
        hold_s: float = TIMING_HOLD_S,
    ) -> None:
        if not (0.0 < short_fraction < 1.0) or short_to_flag < 1 or window < short_to_flag:
            raise ValueError("bad inter-arrival monitor configuration")
        ids = list(frame_ids)
        cycles = dict(cycle_s) if isinstance(cycle_s, Mapping) else dict.fromkeys(ids, cycle_s)
        missing = [f"0x{i:03X}" for i in ids if i not in cycles]
        if missing or not all(c > 0.0 for c in cycles.values()):
            raise ValueError(f"inter-arrival monitor: a positive cycle time is needed for every ID "
                             f"(missing: {', '.join(missing) or 'none'})")
        self.short_to_flag = short_to_flag
        self.flood_per_cycle = flood_per_cycle
        self.hold_s = hold_s
        self._ids = {i: _Arrivals(short=deque(maxlen=window), min_interval_s=short_fraction * cycles[i])
                     for i in ids}
        self.last_detection: tuple[int, str, float] | None = None  # (id, "flood"/"injection", t)
        #: where a detection's reason is noted under "timing" (first one kept), if anywhere
        self.reasons: dict[str, str] | None = None

    def on_frame(self, frame_id: int, t_s: float) -> MonitorResult:
        a = self._ids.get(frame_id)
        if a is None:
            return OK_RESULT
        n = a.this_cycle = a.this_cycle + 1
        last = a.last_s
        short = last is not None and (t_s - last) < a.min_interval_s
        a.last_s = t_s
        a.short.append(1 if short else 0)
        if n > self.flood_per_cycle:
            a.floods += 1
            return self._detect(frame_id, a, "flood", t_s, short)
        if short and sum(a.short) >= self.short_to_flag:
            a.injections += 1
            return self._detect(frame_id, a, "injection", t_s, short)
        fault_s = a.last_fault_s
        return _PLAIN_BY[fault_s is not None and t_s - fault_s <= self.hold_s][short]

    def _detect(self, frame_id: int, a: _Arrivals, what: str, t_s: float, raw: bool) -> MonitorResult:
        a.last_fault_s = t_s
        self.last_detection = (frame_id, what, t_s)
        detail = f"{what} on 0x{frame_id:03X}"
        if self.reasons is not None:
            self.reasons.setdefault("timing", detail)
        return MonitorResult(True, raw, detail)

    def _active(self, a: _Arrivals, t_s: float) -> bool:
        return a.last_fault_s is not None and t_s - a.last_fault_s <= self.hold_s

    def tick(self, t_s: float) -> MonitorResult:
        """End of a TCU cycle: reset the per-cycle frame counts; the current (held) fault flag."""
        hold = self.hold_s
        fault = False
        for a in self._ids.values():  # (the loop of fault(), with the reset)
            a.this_cycle = 0
            fault_s = a.last_fault_s
            if fault_s is not None and t_s - fault_s <= hold:
                fault = True
        return _PLAIN[(fault, False)]

    def fault(self, t_s: float) -> bool:
        hold = self.hold_s
        for a in self._ids.values():
            fault_s = a.last_fault_s
            if fault_s is not None and t_s - fault_s <= hold:
                return True
        return False

    def counts(self, frame_id: int) -> tuple[int, int]:
        """(floods, injections) detected so far on ``frame_id``."""
        a = self._ids[frame_id]
        return a.floods, a.injections


# ----------------------------------------------------------------------------------------------
# plausibility
# ----------------------------------------------------------------------------------------------
class WheelShaftPlausibility:
    """Each wheel speed (m/s) vs the output-shaft speed from every engaged input shaft.

    ``ω_o = ω_k / i_k`` for each shaft k with a gear engaged (the synchronizer couples the shaft
    to the output whatever its clutch does), ``v_o = r_w ω_o``. Fault when any wheel differs
    from any engaged shaft's ``v_o`` by more than ``tol_m_s`` for ``cycles`` consecutive cycles.
    """

    def __init__(self, wheel_radius_m: float, overall_ratios: Sequence[float], *,
                 tol_m_s: float = WHEEL_SHAFT_TOL_M_S, cycles: int = WHEEL_SHAFT_CYCLES,
                 min_shaft_speed_rad_s: float = MIN_SHAFT_SPEED_RAD_S, latched: bool = True) -> None:
        self.r_w = wheel_radius_m
        self.ratios = tuple(overall_ratios)
        self.tol = tol_m_s
        self.min_shaft = min_shaft_speed_rad_s
        self.debounce = Debounce(cycles, 0 if latched else cycles)

    def check(self, wheel_speeds_m_s: Sequence[float], shafts: Sequence[tuple[float, int]],
              valid: bool = True) -> MonitorResult:
        """``shafts``: ``(speed_rad_s, engaged_gear)`` per input shaft (gear 0 = neutral).
        ``valid`` False (an input not valid) skips the check and keeps the debounce count."""
        if not valid:
            return _PLAIN[(self.debounce.fault, False)]
        worst = 0.0
        for speed, gear in shafts:
            if not (1 <= gear <= len(self.ratios)) or abs(speed) < self.min_shaft:
                continue
            v_o = self.r_w * speed / self.ratios[gear - 1]
            for v in wheel_speeds_m_s:
                d = abs(v - v_o)
                if not d <= worst:  # NaN counts as implausible
                    worst = d if math.isfinite(d) else math.inf
        bad = worst > self.tol
        fault = self.debounce.update(bad)
        return MonitorResult(fault, bad, f"wheel vs shaft {worst:.2f} m/s") if bad else _PLAIN[(fault, False)]


class MotorEnginePlausibility:
    """Motor speed vs engine speed in parallel mode (one rigid input side, docs/DESIGN.md §2.1)."""

    def __init__(self, *, tol_rad_s: float = MOTOR_ENGINE_TOL_RAD_S, cycles: int = MOTOR_ENGINE_CYCLES,
                 latched: bool = True) -> None:
        self.tol = tol_rad_s
        self.debounce = Debounce(cycles, 0 if latched else cycles)

    def check(self, motor_speed_rad_s: float, engine_speed_rad_s: float, parallel: bool = True,
              valid: bool = True) -> MonitorResult:
        if not (valid and parallel):
            return _PLAIN[(self.debounce.fault, False)]
        d = abs(motor_speed_rad_s - engine_speed_rad_s)
        bad = not d <= self.tol
        fault = self.debounce.update(bad)
        return MonitorResult(fault, bad, f"motor vs engine {d:.1f} rad/s") if bad else _PLAIN[(fault, False)]


# ----------------------------------------------------------------------------------------------
# clutch actuators
# ----------------------------------------------------------------------------------------------
class ActuatorModel:
    """Discrete reference model of one clutch actuator: first order τ with rate limit."""

    def __init__(self, tau_s: float = ACTUATOR_TAU_S, rate_mm_s: float = ACTUATOR_RATE_MM_S) -> None:
        self.tau_s = tau_s
        self.rate = rate_mm_s
        self.position_mm: float | None = None
        self._pole: tuple[float, float, float] | None = None  # (dt, τ, 1 − exp(−dt/τ)) of the last step

    def reset(self, position_mm: float) -> None:
        self.position_mm = position_mm

    def step(self, command_mm: float, dt_s: float) -> float:
        x = self.position_mm
        if x is None:
            x = command_mm
        pole = self._pole
        if pole is not None and pole[0] == dt_s and pole[1] == self.tau_s:
            a = pole[2]
        else:
            a = 1.0 - math.exp(-dt_s / self.tau_s) if self.tau_s > 0 else 1.0
            self._pole = (dt_s, self.tau_s, a)
        dx = a * (command_mm - x)
        dmax = self.rate * dt_s
        dx = max(-dmax, min(dmax, dx))
        self.position_mm = x + dx
        return self.position_mm


class ClutchTrackingMonitor:
    """Measured clutch position vs the reference model driven by the commanded position.

    Call ``check(t_s, command_mm, measured_mm)`` once per cycle with the command *sent in the
    previous cycle* (the one the measurement can reflect). The model starts at the first
    measurement, and is re-synchronised to the measurement while the check is skipped
    (``valid`` False), so a message outage does not produce a false fault afterwards.
    """

    def __init__(self, *, tol_mm: float = ACTUATOR_TRACKING_TOL_MM, cycles: int = ACTUATOR_TRACKING_CYCLES,
                 model: ActuatorModel | None = None) -> None:
        self.tol = tol_mm
        self.model = model or ActuatorModel()
        self.debounce = Debounce(cycles)
        self._t_prev: float | None = None

    def check(self, t_s: float, command_mm: float, measured_mm: float, valid: bool = True) -> MonitorResult:
        dt = 0.0 if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        if not (valid and math.isfinite(measured_mm) and math.isfinite(command_mm)):
            if math.isfinite(measured_mm):
                self.model.reset(measured_mm)
            return _PLAIN[(self.debounce.fault, False)]
        if self.model.position_mm is None:
            self.model.reset(measured_mm)
        predicted = self.model.step(command_mm, dt)
        err = measured_mm - predicted
        bad = abs(err) > self.tol
        fault = self.debounce.update(bad)
        return MonitorResult(fault, bad, f"clutch tracking error {err:+.2f} mm") if bad else _PLAIN[(fault, False)]


class ClutchStuckMonitor:
    """Model-free stuck checks of one clutch.

    * stuck closed: commanded at or below the kiss point, measured above kiss + margin, for
      longer than ``settle_s`` since the command went open;
    * stuck open (does not engage): commanded ``cmd_margin`` beyond the kiss point and the slip
      of that clutch still above ``slip_rad_s`` for longer than ``engage_s``.
    """

    def __init__(self, *, kiss_mm: float = KISS_POINT_MM, open_margin_mm: float = STUCK_OPEN_MARGIN_MM,
                 settle_s: float = STUCK_CLOSED_SETTLE_S, cmd_margin_mm: float = STUCK_OPEN_CMD_MARGIN_MM,
                 slip_rad_s: float = STUCK_OPEN_SLIP_RAD_S, engage_s: float = STUCK_OPEN_ENGAGE_S) -> None:
        self.kiss = kiss_mm
        self.open_margin = open_margin_mm
        self.settle_s = settle_s
        self.cmd_margin = cmd_margin_mm
        self.slip_tol = slip_rad_s
        self.engage_s = engage_s
        self._open_since: float | None = None
        self._closed_since: float | None = None
        self.fault = False
        self.kind = ""

    def check(self, t_s: float, command_mm: float, measured_mm: float, slip_rad_s: float | None = None,
              valid: bool = True) -> MonitorResult:
        if command_mm <= self.kiss:
            if self._open_since is None:
                self._open_since = t_s
            self._closed_since = None
        else:
            self._open_since = None
            if command_mm >= self.kiss + self.cmd_margin:
                if self._closed_since is None:
                    self._closed_since = t_s
            else:
                self._closed_since = None
        if not valid:
            return _PLAIN[(self.fault, False)]
        bad = False
        if self._open_since is not None and t_s - self._open_since >= self.settle_s - 1e-9:
            if not measured_mm <= self.kiss + self.open_margin:
                bad, kind = True, "stuck closed"
        if (self._closed_since is not None and slip_rad_s is not None
                and t_s - self._closed_since >= self.engage_s - 1e-9 and not abs(slip_rad_s) <= self.slip_tol):
            bad, kind = True, "stuck open"
        if bad and not self.fault:
            self.fault, self.kind = True, kind
        return MonitorResult(self.fault, bad, self.kind) if bad else _PLAIN[(self.fault, False)]


# ----------------------------------------------------------------------------------------------
# the TCU's bundle (what the node wires into the reaction ladder)
# ----------------------------------------------------------------------------------------------
@fast_init
@dataclass(frozen=True)
class MonitorFlags:
    """Debounced flags of one TCU cycle, with the first reason of each (empty when clear)."""

    timing: bool = False
    plausibility: bool = False
    actuator: bool = False
    reason: str = ""

    @property
    def any(self) -> bool:
        return self.timing or self.plausibility or self.actuator


class TcuMonitors:
    """All monitors of one TCU: ``on_frame`` per received RX frame, ``cycle`` once per 10 ms.

    ``cycle(inputs, t_s, last_outputs)`` takes the :class:`tcu_service.types.TcuInputs` snapshot
    and the outputs *sent in the previous cycle* (the commands the measurements can reflect).
    Plausibility and actuator faults are latched (they lead to SAFE_STATE, latched until
    restart, docs/DESIGN.md §4.2); the timing flag is held for ``TIMING_HOLD_S``.

    ``stuck_open_check`` (off by default): the slip-based "does not engage" check. It is right
    about the physics but not a SAFE_STATE reason on its own: when the TCU takes over a car whose
    engine raced with the clutches open (emulator started first, CAS fallback), the clamped clutch
    legitimately slips for seconds (``tests/test_two_process.py``, emulator-first).
    """

    def __init__(self, rx_frame_ids: Iterable[int], wheel_radius_m: float, overall_ratios: Sequence[float],
                 *, kiss_mm: float = KISS_POINT_MM, cycle_s: float | Mapping[int, float] = CYCLE_S,
                 stuck_open_check: bool = False) -> None:
        self.interarrival = InterArrivalMonitor(rx_frame_ids, cycle_s)
        self.wheel_shaft = WheelShaftPlausibility(wheel_radius_m, overall_ratios)
        self.motor_engine = MotorEnginePlausibility()
        self.tracking = {1: ClutchTrackingMonitor(), 2: ClutchTrackingMonitor()}
        engage_s = STUCK_OPEN_ENGAGE_S if stuck_open_check else math.inf
        self.stuck = {k: ClutchStuckMonitor(kiss_mm=kiss_mm, engage_s=engage_s) for k in (1, 2)}
        self.first_reason: dict[str, str] = {}
        self.interarrival.reasons = self.first_reason  # a detection notes its reason there
        self._commanded_cycles = 0  # consecutive cycles with known previous commands
        #: ``on_frame(frame_id, t_s)``: the inter-arrival monitor's, called directly (per frame)
        self.on_frame = self.interarrival.on_frame

    def _note(self, bit: str, r: MonitorResult) -> bool:
        if r.fault and bit not in self.first_reason:
            self.first_reason[bit] = r.detail or bit
        return r.fault

    def cycle(self, inputs, t_s: float, last_outputs=None) -> MonitorFlags:
        timing = self.interarrival.tick(t_s).fault
        v = inputs.vehicle_speed_m_s
        wheels = getattr(inputs, "wheel_speeds_m_s", None) or (v, v, v, v)  # per wheel (carstate)
        engine_ok = inputs.engine_validity.valid
        shafts_ok = inputs.shafts_validity.valid
        s1, s2 = inputs.shaft1_speed_rad_s, inputs.shaft2_speed_rad_s
        first = self.first_reason
        # (each result's fault is noted as _note does, in the same order)
        r = self.wheel_shaft.check(wheels, ((s1, inputs.shaft1_gear), (s2, inputs.shaft2_gear)),
                                   valid=inputs.wheels_validity.valid and shafts_ok)
        plaus = r.fault
        if plaus and "plausibility" not in first:
            first["plausibility"] = r.detail or "plausibility"
        r = self.motor_engine.check(inputs.motor_speed_rad_s, inputs.engine_speed_rad_s,
                                    valid=inputs.motor_validity.valid and engine_ok)
        if r.fault:
            plaus = True
            if "plausibility" not in first:
                first["plausibility"] = r.detail or "plausibility"
        actuator = False
        # without the previous cycle's commands (start-up), and for ACTUATOR_GRACE_CYCLES after
        # they become known, the checks are skipped and the reference models follow the
        # measurement, so they start from where the clutch is
        self._commanded_cycles = self._commanded_cycles + 1 if last_outputs is not None else 0
        clutch_ok = inputs.clutch_validity.valid and self._commanded_cycles > ACTUATOR_GRACE_CYCLES
        slip_known = engine_ok and shafts_ok
        w_in = inputs.input_speed_rad_s
        tracking, stuck = self.tracking, self.stuck
        for k, meas, shaft_speed in ((1, inputs.clutch1_position_mm, s1), (2, inputs.clutch2_position_mm, s2)):
            cmd = last_outputs.clutch_target_mm(k) if last_outputs is not None else meas
            r = tracking[k].check(t_s, cmd, meas, clutch_ok)
            if r.fault:
                actuator = True
                if "actuator" not in first:
                    first["actuator"] = r.detail or "actuator"
            r = stuck[k].check(t_s, cmd, meas, w_in - shaft_speed if slip_known else None, clutch_ok)
            if r.fault:
                actuator = True
                if "actuator" not in first:
                    first["actuator"] = r.detail or "actuator"
        if not (timing or plaus or actuator):
            return _CLEAR_FLAGS  # the common case (frozen, shared)
        reason = ""
        for bit, on in (("actuator", actuator), ("plausibility", plaus), ("timing", timing)):
            if on:
                reason = first.get(bit, bit)
                break
        return MonitorFlags(timing, plaus, actuator, reason)


_CLEAR_FLAGS = MonitorFlags()
