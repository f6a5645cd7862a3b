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
                       shaft1_gear_target=int(_clip(int(inputs.shaft1_gear), 0, GEAR_COUNT)),
                       shaft2_gear_target=int(_clip(int(inputs.shaft2_gear), 0, GEAR_COUNT)),
                       target_gear=out.current_gear, clutch1_torque_cmd_nm=0.0, clutch2_torque_cmd_nm=0.0)

    def apply(self, out: TcuOutputs, inputs: TcuInputs, t_s: float) -> TcuOutputs:
        """Guarded copy of ``out`` for the cycle at ``t_s``."""
        cfg = self.config
        dt = cfg.period_s if self._t_prev is None else _clip(t_s - self._t_prev, 0.0, cfg.max_dt_s)
        self._t_prev = t_s
        if out.phase is ShiftPhase.SAFE_STATE:
            self.last_report = GuardReport()
            return self.safe_outputs(out, inputs)
        non_finite = False
        # --- clutches: finite, within the stroke
        stroke = self.stroke_mm
        x1, x2 = out.clutch1_target_mm, out.clutch2_target_mm
        if not math.isfinite(x1):
            non_finite, x1 = True, 0.0
        p1 = _clip(x1, 0.0, stroke)
        if not math.isfinite(x2):
            non_finite, x2 = True, 0.0
        p2 = _clip(x2, 0.0, stroke)
        clutch_limited = p1 != x1 or p2 != x2
        # --- synchronizers: change only with the clutch open
        kiss = self.kiss_mm
        m1, m2 = inputs.shaft1_gear, inputs.shaft2_gear
        gear_held = False
        g1 = int(_clip(int(out.shaft1_gear_target), 0, GEAR_COUNT))
        if g1 != m1 and (p1 > kiss or inputs.clutch1_position_mm > kiss):
            g1, gear_held = int(m1), True
        g2 = int(_clip(int(out.shaft2_gear_target), 0, GEAR_COUNT))
        if g2 != m2 and (p2 > kiss or inputs.clutch2_position_mm > kiss):
            g2, gear_held = int(m2), True
        # --- tie-up prevention
        tieup = False
        if (m1 != 0 or g1 != 0) and (m2 != 0 or g2 != 0) and p1 > kiss and p2 > kiss:
            need = max(abs(inputs.driver_torque_nm), abs(out.input_torque_request_nm), abs(inputs.input_torque_nm))
            allowed = cfg.tieup_factor * need + cfg.tieup_margin_nm
            cap1, cap2 = self.map.torque_nm(p1), self.map.torque_nm(p2)
            if cap1 + cap2 > allowed:
                tieup = True
                if p1 < p2:  # the smaller one gives way
                    rest = allowed - cap2
                    p1 = min(p1, self.map.position_mm(rest)) if rest > 0.0 else 0.0
                else:
                    rest = allowed - cap1
                    p2 = min(p2, self.map.position_mm(rest)) if rest > 0.0 else 0.0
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
            step = cfg.motor_slew_nm_s * dt
            slewed = _clip(lim, prev - step, prev + step)
            motor_slewed = slewed != lim
            request = _clip(slewed, -limit, limit)
            self._prev_request = request
        else:
            request = _clip(request if math.isfinite(request) else 0.0, -limit, limit)
            self._prev_request = None
        key = (motor_limited, motor_slewed, clutch_limited, gear_held, tieup, non_finite)
        report = _REPORTS.get(key)
        if report is None:  # at most 2^6 distinct reports: build each once (frozen, shared)
            report = _REPORTS[key] = GuardReport(*key)
        self.last_report = report
        if (request == out.motor_torque_request_nm and active == out.torque_intervention
                and p1 == out.clutch1_target_mm and p2 == out.clutch2_target_mm
                and g1 == out.shaft1_gear_target and g2 == out.shaft2_gear_target):
            return out  # nothing to change (the common case)
        return replace(out, motor_torque_request_nm=request, torque_intervention=active,
                       clutch1_target_mm=p1, clutch2_target_mm=p2,
                       shaft1_gear_target=g1, shaft2_gear_target=g2)


_REPORTS: dict[tuple[bool, ...], GuardReport] = {}
