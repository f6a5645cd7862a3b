"""Reaction ladder of the TCU (docs/DESIGN.md §4.2): fault bits, SAFE_STATE latch, bus/timing events.

Pure and clock-free: input-based rules are evaluated once per cycle from a :class:`TcuInputs`
snapshot (``evaluate``); bus-side events are reported by the node (``report_*``) with their time.

====================================================  ==============================================
condition                                             reaction (see ``Reactions``)
====================================================  ==============================================
start-up: inputs not yet all valid                    ``started`` False → controller waits in
                                                      FIXED_GEAR, clutches open, no intervention;
                                                      ``FaultRxTimeout``; the 100 ms rule is off
frame fails E2E / length / range                      supervisor holds the last value, counts it
                                                      (``E2EErrorCount``)
a message not VALID (≈30 ms)                          ``FaultRxTimeout`` (+ ``FaultE2E`` if frames
                                                      keep arriving but fail checks);
                                                      ``new_shift_allowed`` False; a running shift
                                                      holds (``inputs_ok`` False)
a required input invalid ≥ 100 ms (after start-up)    SAFE_STATE (latched); but if *all* inputs
  — measured from its last *good* frame               are invalid and no shift runs (the other
  (``InputValidity.stale_s``, see below), or not      side restarts):       back to the
  VALID for ≥ 1 s although frames arrive             start-up wait, no SAFE_STATE
plausibility: |v_wheel − r_w·ω_shaft/i_gear| > 2 m/s  SAFE_STATE after 3 consecutive cycles,
  on a shaft with a gear engaged                      ``FaultPlausibility``
own TX ID from another sender (INTRUSION)             SAFE_STATE, ``FaultBus``
``send()`` raising                                    counted; ``FaultBus`` while any in the last
                                                      second; ≥ 10 consecutive → SAFE_STATE
cycle overrun                                         ``CycleOverruns`` +1; ``FaultOverrun`` while
                                                      any in the last second
flooded input ID (inter-arrival monitor)              ``FaultTiming`` for one second
clutch actuator fault bit (CAS)                       ``FaultActuator``; no new shift
====================================================  ==============================================

The 100 ms clock (docs/DESIGN.md §4.2 "a required input invalid ≥ 100 ms") runs
from the last *good* frame of the message: one that passed the length, CRC and range checks and
whose alive counter was not REPEATED (``MessageStatus.invalid_for_s``; a WRONGSEQUENCE frame after
a loss or a swap is good, though its values are not published). It does not run from the last
instant the E2E_SM was VALID: after a swapped pair the E2E_SM is INVALID until 5 clean frames
arrived, and repeated swaps would otherwise trip SAFE_STATE while intact frames keep arriving
(the false SAFE_STATE of the 1 %-loss/1 %-reordering soak). While a message is not VALID its
values are still not used (last OK value held) and no new shift starts; silence, CRC / length /
range errors and a frozen counter do not refresh the clock, so they reach SAFE_STATE 100 ms after
the last good frame as before. Consequence: a stream of intact frames whose counter never settles
(a second sender interleaving its own counters, a replay or a flood of copies alongside the
genuine sender) keeps the message INVALID — ``FaultE2E`` / ``FaultRxTimeout`` (+ ``FaultTiming``
from the inter-arrival monitor), no new shift — and, if it lasts, reaches SAFE_STATE through the
backstop: a required input continuously not VALID for ``persistent_invalid_safe_s`` (1 s;
``InputValidity.not_valid_s``) is SAFE_STATE as well.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from hevcan.fastinit import fast_init
from tcu_service.calibration import NOMINAL, Calibration
from tcu_service.types import FaultFlags, TcuInputs

_FAULTS: dict[tuple[bool, ...], FaultFlags] = {}


@dataclass(frozen=True)
class ReactionConfig:
    """Thresholds of the ladder (docs/DESIGN.md §4.2)."""

    stale_safe_s: float = 0.100
    # Backstop: a required input continuously not VALID this long → SAFE_STATE even though intact
    # frames keep arriving (counter never settles: replay, interleaved second sender). 1 %
    # loss + 1 % reordering kept a message not VALID for at most 245 ms (receive-path model,
    # 1 h, 20 792 INVALID episodes: `tcu_bench.soak.supervision_model`), so 1 s leaves a 4× margin.
    persistent_invalid_safe_s: float = 1.0
    plausibility_speed_m_s: float = 2.0
    plausibility_cycles: int = 3
    send_error_limit: int = 10
    overrun_window_s: float = 1.0
    bus_fault_window_s: float = 1.0
    timing_fault_window_s: float = 1.0


@fast_init
@dataclass(frozen=True)
class Reactions:
    """Result of one evaluation of the ladder."""

    safe_state: bool
    safe_reason: str
    started: bool  # all inputs have been valid at the same time at least once
    inputs_ok: bool  # all inputs valid now
    new_shift_allowed: bool
    faults: FaultFlags  # shift_refused is the controller's; always False here
    cycle_overruns: int


class ReactionLadder:
    """Stateful (latching) evaluation of docs/DESIGN.md §4.2; see the module docstring for the table."""

    def __init__(self, cal: Calibration = NOMINAL, config: ReactionConfig | None = None) -> None:
        self.cal = cal
        self.config = config or ReactionConfig()
        self.safe_state = False
        self.safe_reason = ""
        self.safe_since_s: float | None = None
        self.started = False
        self.cycle_overruns = 0
        self.send_errors = 0  # total
        self.consecutive_send_errors = 0
        self.intrusions = 0
        self.rest_bus_losses = 0  # all inputs lost outside a shift → back to the start-up wait
        self.max_lateness_s = 0.0
        self._overrun_times: deque[float] = deque()
        self._last_send_error_s: float | None = None
        self._last_timing_s: float | None = None
        self._implausible_cycles = 0
        self._plausibility_fault = False
        self._bus_fault_latched = False
        self._monitor_actuator = False

    # ------------------------------------------------------------------ latch
    def trip(self, reason: str, t_s: float) -> None:
        """Enter SAFE_STATE (latched until restart); the first reason is kept."""
        if not self.safe_state:
            self.safe_state = True
            self.safe_reason = reason
            self.safe_since_s = t_s

    # ------------------------------------------------------------------ bus-side events
    def report_intrusion(self, t_s: float, frame_id: int) -> None:
        """One of our own TX IDs was received from another sender (echoes already discounted)."""
        self.intrusions += 1
        self._bus_fault_latched = True
        self.trip(f"intrusion: own TX ID 0x{frame_id:03X} from another sender", t_s)

    def report_send_error(self, t_s: float) -> None:
        """A cycle's ``send()`` raised; the next cycle retries with fresh frames."""
        self.send_errors += 1
        self.consecutive_send_errors += 1
        self._last_send_error_s = t_s
        if self.consecutive_send_errors >= self.config.send_error_limit:
            self._bus_fault_latched = True
            self.trip(f"{self.consecutive_send_errors} consecutive CAN send errors", t_s)

    def report_send_ok(self) -> None:
        self.consecutive_send_errors = 0

    def report_overrun(self, t_s: float, lateness_s: float = 0.0) -> None:
        """A 10 ms cycle missed its deadline."""
        self.cycle_overruns += 1
        self.max_lateness_s = max(self.max_lateness_s, lateness_s)
        self._overrun_times.append(t_s)

    def report_monitor(self, plausibility: bool, actuator: bool, reason: str, t_s: float) -> None:
        """A debounced fault of :mod:`tcu_service.monitors` (motor vs engine speed, clutch position
        vs command, clutch stuck): ``FaultPlausibility`` / ``FaultActuator``, SAFE_STATE (latched)."""
        self._plausibility_fault |= plausibility
        self._monitor_actuator |= actuator
        self.trip(f"monitor: {reason}", t_s)

    def report_timing(self, t_s: float) -> None:
        """The inter-arrival monitor saw a flooded / injected input ID."""
        self._last_timing_s = t_s

    # ------------------------------------------------------------------ per cycle
    def _plausible(self, inputs: TcuInputs) -> bool:
        """Wheel speed vs output-shaft speed × ratio on every shaft with a gear engaged."""
        if not (inputs.wheels_validity.valid and inputs.shafts_validity.valid):
            return True
        cal = self.cal
        r_w = cal.wheel_radius_m
        v = inputs.vehicle_speed_m_s
        limit = self.config.plausibility_speed_m_s
        n_gears = len(cal.gear_ratios)
        for gear, speed in ((inputs.shaft1_gear, inputs.shaft1_speed_rad_s),
                            (inputs.shaft2_gear, inputs.shaft2_speed_rad_s)):
            if 1 <= gear <= n_gears:
                v_shaft = r_w * speed / cal.overall_ratio(gear)
                if abs(v_shaft - v) > limit:
                    return False
        return True

    def evaluate(self, inputs: TcuInputs, t_s: float, shifting: bool = True) -> Reactions:
        """Evaluate the input-based rules for the cycle at ``t_s``.

        ``shifting``: a shift is in progress. Only used for the rest-bus-lost case (a restart of
        the other side): when *every* input is invalid as the 100 ms rule fires and no
        shift is running, the TCU returns to the start-up wait instead of SAFE_STATE (everything
        else — one or some inputs lost, or anything during a shift — is SAFE_STATE).
        """
        c = self.config
        inputs_ok = inputs.all_valid
        if inputs_ok:
            self.started = True
        # 100 ms rule, only once all inputs have been valid
        if self.started and not inputs_ok:
            stale = inputs.max_stale_s
            persistent = inputs.max_not_valid_s >= c.persistent_invalid_safe_s
            if stale >= c.stale_safe_s or persistent:
                if not shifting and not any(v.valid for v in inputs.validities):
                    self.started = False  # the whole rest bus went away: wait for it again
                    self.rest_bus_losses += 1
                else:
                    names = ("HCU", "EMS", "MCU", "ESC", "CAS", "TSS")
                    which = [n for n, v in zip(names, inputs.validities) if v.stale_s >= c.stale_safe_s]
                    if which:
                        self.trip(f"input(s) {','.join(which)} invalid for {stale * 1000:.0f} ms", t_s)
                    else:
                        which = [n for n, v in zip(names, inputs.validities)
                                 if v.not_valid_s >= c.persistent_invalid_safe_s]
                        self.trip(f"input(s) {','.join(which)} not VALID for "
                                  f"{inputs.max_not_valid_s * 1000:.0f} ms although frames arrive", t_s)
        # debounced plausibility
        if self.started:
            if self._plausible(inputs):
                self._implausible_cycles = 0
            else:
                self._implausible_cycles += 1
                if self._implausible_cycles >= c.plausibility_cycles:
                    self._plausibility_fault = True
                    self.trip("wheel speed implausible vs output-shaft speed", t_s)
        while self._overrun_times and t_s - self._overrun_times[0] > c.overrun_window_s:
            self._overrun_times.popleft()
        recent_send_error = (self._last_send_error_s is not None
                             and t_s - self._last_send_error_s <= c.bus_fault_window_s)
        timing = self._last_timing_s is not None and t_s - self._last_timing_s <= c.timing_fault_window_s
        actuator = inputs.clutch_validity.valid and (inputs.clutch1_fault or inputs.clutch2_fault)
        key = (not inputs_ok, inputs.any_e2e_fault,
               self._plausibility_fault or self._implausible_cycles > 0, bool(self._overrun_times),
               self._bus_fault_latched or recent_send_error or self.consecutive_send_errors > 0,
               bool(actuator) or self._monitor_actuator, timing)
        faults = _FAULTS.get(key)
        if faults is None:  # at most 2^7 distinct values: build each once
            faults = _FAULTS[key] = FaultFlags(rx_timeout=key[0], e2e=key[1], plausibility=key[2], overrun=key[3],
                                               bus=key[4], actuator=key[5], timing=key[6])
        return Reactions(
            safe_state=self.safe_state,
            safe_reason=self.safe_reason,
            started=self.started,
            inputs_ok=inputs_ok,
            new_shift_allowed=(inputs_ok and not self.safe_state and not actuator
                               and not faults.plausibility and math.isfinite(inputs.max_stale_s)),
            faults=faults,
            cycle_overruns=self.cycle_overruns,
        )
