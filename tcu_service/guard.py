"""Output guard: the last check between the controller and the bus, independent of the controller.

It only sees the controller's :class:`TcuOutputs` and the input snapshot, keeps its own tiny state
(the previous motor request, for the slew limit) and enforces:

1. **SAFE_STATE outputs** (docs/DESIGN.md §4.2): both clutch targets 0 mm (dry DCT clutches are normally
   open), torque intervention off (request 0), synchronizers held where TSS reports them.
2. **Motor torque**: request within ``±min(MotorTorqueLimit, calibrated motor maximum)`` and
   slew-limited to ``motor_slew_nm_s`` while the intervention is active; an intervention starts
   from the actual motor torque. A non-finite request switches the intervention off.
3. **Clutch targets** within ``[0, full stroke]``; non-finite → 0 (open).
4. **Synchronizers**: a shaft's gear may only change (target ≠ engaged gear) while its clutch is
   open (target and measured position at or below the kiss point); otherwise the engaged gear is
   held.
5. **Tie-up prevention.** In a DCT the torque phase *is* an overlap: the off-going clutch stays
   locked while the on-coming one slips and takes over the input torque, so "both clutches beyond
   the kiss point" alone is legitimate. A tie-up is the slipping clutch carrying more torque than
   the input supplies, so that the other (locked) clutch has to carry a negative, circulating
   torque that brakes the driveline (ultimately both clutches locked on two different ratios). The
   guard therefore defines:

       tie-up risk  ⇔  both shafts have a gear engaged (TSS or commanded)
                        ∧ both clutch targets beyond the kiss point
                        ∧ C(x1) + C(x2) > tieup_factor · T_need + tieup_margin

   with ``C(x)`` the calibrated capacity at the target position and ``T_need`` the larger of the
   driver demand, the requested and the actual input torque. Under that bound the slipping clutch
   can never take much more than the input torque, so no circulating torque can build up, while a
   normal handover (off-going capacity ``(1−r)·1.5 T``, on-coming ``r·1.3 T``) stays below it. When
   the bound is exceeded the clutch with the smaller target (the one being handed over / taken
   over) is reduced until the sum meets the bound, down to open.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from hevcan.fastinit import fast_init
from tcu_service.calibration import GEAR_COUNT, NOMINAL, Calibration
from tcu_service.control.clutchmap import ClutchMap
from tcu_service.types import ShiftPhase, TcuInputs, TcuOutputs


@dataclass(frozen=True)
class GuardConfig:
    motor_slew_nm_s: float = 5000.0  # 50 N·m per 10 ms cycle
    tieup_factor: float = 1.6
    tieup_margin_nm: float = 60.0
    period_s: float = 0.01  # nominal cycle (slew budget of the first cycle)
    max_dt_s: float = 0.02  # slew budget never grows beyond two cycles after a late tick


@fast_init
@dataclass(frozen=True)
class GuardReport:
    """What the guard changed in the last cycle (for tracing and tests)."""

    motor_limited: bool = False
    motor_slewed: bool = False
    clutch_limited: bool = False
    gear_held: bool = False
    tieup_prevented: bool = False
    non_finite: bool = False

    @property
    def intervened(self) -> bool:
        return any((self.motor_limited, self.motor_slewed, self.clutch_limited, self.gear_held,
                    self.tieup_prevented, self.non_finite))


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class OutputGuard:
    """Limits, slew and tie-up prevention on the controller's outputs (see module docstring)."""

    def __init__(self, cal: Calibration = NOMINAL, config: GuardConfig | None = None) -> None:
        self.cal = cal
        self.config = config or GuardConfig()
        self.map = ClutchMap(cal.clutch)
        self.stroke_mm = cal.clutch.full_stroke_mm
        self.kiss_mm = cal.clutch.kiss_point_mm
        self._prev_request: float | None = None  # None while no intervention is active
        self._t_prev: float | None = None
        self.last_report = GuardReport()

    def motor_limit_nm(self, inputs: TcuInputs) -> float:
        return max(0.0, min(inputs.motor_torque_limit_nm, self.cal.motor_torque_max_nm))

    def safe_outputs(self, out: TcuOutputs, inputs: TcuInputs) -> TcuOutputs:
        """docs/DESIGN.md §4.2 SAFE_STATE: clutches open, intervention off, gears held."""
        self._prev_request = None
        return replace(out, phase=ShiftPhase.SAFE_STATE, motor_torque_request_nm=0.0, torque_intervention=False,
                       gear_command_known=inputs.shafts_validity.ever_valid,
                       clutch1_target_mm=0.0, clutch2_target_mm=0.0,
                       shaft1_gear_target=_clip(int(inputs.shaft1_gear), 0, GEAR_COUNT),
                       shaft2_gear_target=_clip(int(inputs.shaft2_gear), 0, GEAR_COUNT),
                       target_gear=out.current_gear, clutch1_torque_cmd_nm=0.0, clutch2_torque_cmd_nm=0.0)

    def apply(self, out: TcuOutputs, inputs: TcuInputs, t_s: float) -> TcuOutputs:
        """Guarded copy of ``out`` for the cycle at ``t_s``."""
        dt = self.config.period_s if self._t_prev is None else _clip(t_s - self._t_prev, 0.0, self.config.max_dt_s)
        self._t_prev = t_s
        if out.phase is ShiftPhase.SAFE_STATE:
            self.last_report = GuardReport()
            return self.safe_outputs(out, inputs)
        non_finite = False
        # --- clutches: finite, within the stroke
        pos = {1: out.clutch1_target_mm, 2: out.clutch2_target_mm}
        clutch_limited = False
        for k, x in pos.items():
            if not math.isfinite(x):
                non_finite, x = True, 0.0
            y = _clip(x, 0.0, self.stroke_mm)
            clutch_limited |= y != x
            pos[k] = y
        # --- synchronizers: change only with the clutch open
        measured = {1: inputs.shaft1_gear, 2: inputs.shaft2_gear}
        gears = {1: out.shaft1_gear_target, 2: out.shaft2_gear_target}
        gear_held = False
        for s in (1, 2):
            g = _clip(int(gears[s]), 0, GEAR_COUNT)
            if g != measured[s] and (pos[s] > self.kiss_mm or inputs.clutch_position_mm(s) > self.kiss_mm):
                g, gear_held = measured[s], True
            gears[s] = g
        # --- tie-up prevention
        tieup = False
        engaged = all(measured[s] != 0 or gears[s] != 0 for s in (1, 2))
        if engaged and pos[1] > self.kiss_mm and pos[2] > self.kiss_mm:
            need = max(abs(inputs.driver_torque_nm), abs(out.input_torque_request_nm), abs(inputs.input_torque_nm))
            allowed = self.config.tieup_factor * need + self.config.tieup_margin_nm
            cap = {k: self.map.torque_nm(x) for k, x in pos.items()}
            if cap[1] + cap[2] > allowed:
                tieup = True
                small = 1 if pos[1] < pos[2] else 2
                big = 3 - small
                rest = allowed - cap[big]
                pos[small] = min(pos[small], self.map.position_mm(rest)) if rest > 0.0 else 0.0
        # --- motor torque: limit, slew, bumpless start
        limit = self.motor_limit_nm(inputs)
        active = out.torque_intervention
        request = out.motor_torque_request_nm
        if not math.isfinite(request):
            non_finite, active, request = True, False, inputs.motor_torque_nm
        motor_limited = motor_slewed = False
        if active:
            lim = _clip(request, -limit, limit)
            motor_limited = lim != request
            prev = self._prev_request if self._prev_request is not None else _clip(inputs.motor_torque_nm, -limit, limit)
            step = self.config.motor_slew_nm_s * dt
            slewed = _clip(lim, prev - step, prev + step)
            motor_slewed = slewed != lim
            request = _clip(slewed, -limit, limit)
            self._prev_request = request
        else:
            request = _clip(request if math.isfinite(request) else 0.0, -limit, limit)
            self._prev_request = None
        self.last_report = GuardReport(motor_limited, motor_slewed, clutch_limited, gear_held, tieup, non_finite)
        if (request == out.motor_torque_request_nm and active == out.torque_intervention
                and pos[1] == out.clutch1_target_mm and pos[2] == out.clutch2_target_mm
                and gears[1] == out.shaft1_gear_target and gears[2] == out.shaft2_gear_target):
            return out  # nothing to change (the common case)
        return replace(out, motor_torque_request_nm=request, torque_intervention=active,
                       clutch1_target_mm=pos[1], clutch2_target_mm=pos[2],
                       shaft1_gear_target=gears[1], shaft2_gear_target=gears[2])
