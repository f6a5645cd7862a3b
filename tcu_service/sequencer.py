"""Shift sequencer: the ``ShiftPhase`` state machine of the TCU (pure; time is an argument).

FIXED_GEAR(n) → PRESELECT (gear n+1 on the idle shaft, wait for ``TSS_Shafts`` to confirm) →
TORQUE_PHASE (clutch torque handover by ramps) → INERTIA_PHASE (closed loop until lock-up) →
LOCKUP (clamp on-coming clutch, return motor torque, release the off-going gear) → FIXED_GEAR(n+1).
SAFE_STATE is entered from any phase and is latched.

The sequencer decides *when* phases change and which gears/shafts/clutches are involved; the
commands of each phase are computed by :class:`tcu_service.core.TcuController`. Phase timers run
on the *shift clock* the controller passes in, which stops while a shift holds on invalid inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

from tcu_service.calibration import GEAR_COUNT, Calibration
from tcu_service.types import ShiftPhase

#: The phases of a shift in progress (a constant: :attr:`ShiftSequencer.shifting` is read several
#: times per cycle)
_SHIFTING = frozenset({ShiftPhase.PRESELECT, ShiftPhase.TORQUE_PHASE, ShiftPhase.INERTIA_PHASE, ShiftPhase.LOCKUP})


@dataclass(frozen=True)
class ShiftPlan:
    """Gears, shafts and clutches of one upshift ``from_gear → to_gear`` (clutch k drives shaft k)."""

    from_gear: int
    to_gear: int

    @property
    def off_shaft(self) -> int:
        return Calibration.shaft_of_gear(self.from_gear)

    @property
    def on_shaft(self) -> int:
        return Calibration.shaft_of_gear(self.to_gear)


@dataclass(frozen=True)
class SequencerTiming:
    """Phase durations and time-outs (s)."""

    preselect_timeout_s: float = 1.0
    torque_phase_s: float = 0.10  # handover ramps
    release_settle_s: float = 0.06  # then wait (≤ this) for the off-going clutch to be measured open
    lockup_clamp_s: float = 0.05  # on-coming clutch position ramp to the clamp position
    # motor torque returned to the driver demand by a cosine blend over this time: ≈ 1.5 periods of
    # the ≈ 24 rad/s shuffle mode after lock-up, where that blend excites the mode least
    lockup_s: float = 0.40
    # the blend itself may be shorter than the LOCKUP phase: the core's active damping of the shuffle
    # (CoreConfig.active_damping_ratio) runs for all of ``lockup_s``; None = ``lockup_s``
    lockup_blend_s: float | None = 0.25


def refusal_reason(current_gear: int, target_gear: int) -> str | None:
    """Why a requested gear change is not supported (``None`` if it is an upshift n → n+1)."""
    if target_gear == current_gear:
        return None
    if current_gear == 0:
        return "no gear engaged (start from neutral is not supported)"
    if target_gear == 0:
        return "shift to neutral is not supported"
    if not 1 <= target_gear <= GEAR_COUNT:
        return f"gear {target_gear} does not exist"
    if target_gear < current_gear:
        return "downshifts are not supported"
    if target_gear != current_gear + 1:
        return "skip shifts are not supported (only n → n+1)"
    return None


class ShiftSequencer:
    """Holds the phase, the current gear and the running shift plan."""

    def __init__(self, timing: SequencerTiming | None = None) -> None:
        self.timing = timing or SequencerTiming()
        self.phase = ShiftPhase.FIXED_GEAR
        self.current_gear = 0
        self.plan: ShiftPlan | None = None
        self.phase_start_s = 0.0  # on the shift clock
        self.blocked_target: int | None = None  # target whose shift was aborted; retried on change
        self.aborts = 0

    # ------------------------------------------------------------------ queries
    @property
    def shifting(self) -> bool:
        return self.phase in _SHIFTING

    @property
    def target_gear(self) -> int:
        return self.plan.to_gear if self.plan is not None and self.shifting else self.current_gear

    def elapsed(self, clock_s: float) -> float:
        return clock_s - self.phase_start_s

    def wants_shift(self, requested_gear: int) -> bool:
        """A supported upshift is requested (and not the target of an aborted attempt)."""
        if requested_gear != self.blocked_target:
            self.blocked_target = None
        return (self.phase is ShiftPhase.FIXED_GEAR and requested_gear != self.current_gear
                and refusal_reason(self.current_gear, requested_gear) is None
                and requested_gear != self.blocked_target)

    # ------------------------------------------------------------------ transitions
    def _enter(self, phase: ShiftPhase, clock_s: float) -> None:
        self.phase = phase
        self.phase_start_s = clock_s

    def start_shift(self, to_gear: int, clock_s: float) -> ShiftPlan:
        self.plan = ShiftPlan(self.current_gear, to_gear)
        self._enter(ShiftPhase.PRESELECT, clock_s)
        return self.plan

    def preselect_confirmed(self, clock_s: float) -> None:
        self._enter(ShiftPhase.TORQUE_PHASE, clock_s)

    def preselect_timed_out(self, clock_s: float) -> bool:
        return self.phase is ShiftPhase.PRESELECT and self.elapsed(clock_s) >= self.timing.preselect_timeout_s

    def abort(self, clock_s: float) -> None:
        """Give up a shift before the torque handover (e.g. the synchronizer did not engage)."""
        assert self.plan is not None
        self.blocked_target = self.plan.to_gear
        self.aborts += 1
        self.plan = None
        self._enter(ShiftPhase.FIXED_GEAR, clock_s)

    def torque_phase_ratio(self, clock_s: float) -> float:
        return min(1.0, max(0.0, self.elapsed(clock_s) / self.timing.torque_phase_s))

    def torque_handover_done(self, clock_s: float) -> None:
        self._enter(ShiftPhase.INERTIA_PHASE, clock_s)

    def lockup(self, clock_s: float) -> None:
        assert self.plan is not None
        self.current_gear = self.plan.to_gear  # the on-coming gear now carries the torque
        self._enter(ShiftPhase.LOCKUP, clock_s)

    def lockup_done(self, clock_s: float) -> bool:
        return self.phase is ShiftPhase.LOCKUP and self.elapsed(clock_s) >= self.timing.lockup_s

    def finish(self, clock_s: float) -> None:
        self.plan = None
        self._enter(ShiftPhase.FIXED_GEAR, clock_s)

    def enter_safe_state(self, clock_s: float) -> None:
        self._enter(ShiftPhase.SAFE_STATE, clock_s)
