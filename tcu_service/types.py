"""Value types of the TCU data flow (docs/DESIGN.md §1.2): ``TcuInputs`` → controller → ``TcuOutputs``.

All quantities are SI (rad/s, N·m, m/s, s) except actuator strokes in mm, which is what the CAN
matrix carries. Both dataclasses are frozen: a snapshot is taken once per 10 ms cycle and never
mutated. ``ShiftPhase`` and ``ControllerMode`` mirror the DBC value tables of ``TCU_Status``
(``VAL_ 304 ShiftPhase …``, ``VAL_ 304 ControllerMode …``); ``tests/test_tcu_core.py`` checks that
names and numbers match the DBC.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, Literal, TypeVar, overload

from hevcan.fastinit import fast_init


class ShiftPhase(enum.IntEnum):
    """Shift sequencer state (DBC ``TCU_Status.ShiftPhase``)."""

    FIXED_GEAR = 0
    PRESELECT = 1
    TORQUE_PHASE = 2
    INERTIA_PHASE = 3
    LOCKUP = 4
    SAFE_STATE = 5


class ControllerMode(enum.IntEnum):
    """Inertia-phase feedback law (DBC ``TCU_Status.ControllerMode``)."""

    HINF = 0
    PD = 1

    @classmethod
    def from_kind(cls, kind: str) -> ControllerMode:
        """``"hinf"`` / ``"pd"`` (the CLI and ``InertiaPhaseControl`` spelling) → mode."""
        try:
            return {"hinf": cls.HINF, "pd": cls.PD}[kind]
        except KeyError:
            raise ValueError(f"controller must be 'hinf' or 'pd', got {kind!r}") from None

    @property
    def kind(self) -> Literal["hinf", "pd"]:
        return "hinf" if self is ControllerMode.HINF else "pd"


@fast_init
@dataclass(frozen=True)
class InputValidity:
    """Validity of one input message (all its signals share it) at the snapshot time.

    Attributes
    ----------
    valid : bool
        E2E state machine VALID and a value received.
    ever_valid : bool
        The message has been VALID at least once since start.
    stale_s : float
        0 while valid; otherwise the time since the last *good* frame of the message — one that
        passed the length, CRC and range checks and whose counter was not REPEATED
        (:meth:`hevcan.supervision.MessageStatus.invalid_for_s`; ∞ if none ever arrived).
        The 100 ms rule of docs/DESIGN.md §4.2 compares this value: it runs while the message is silent,
        corrupted or frozen, not while intact frames arrive and the E2E_SM is still recovering.
    e2e_fault : bool
        Invalid although frames keep arriving (CRC / sequence / length / range errors), as
        opposed to a timeout (no frames).
    not_valid_s : float
        0 while valid; otherwise the time since the E2E_SM was last VALID (0 if it never was).
        The backstop of the 100 ms rule: intact frames whose counter never settles (a replay, an
        interleaved second sender) keep ``stale_s`` small, but not this.
    """

    valid: bool = False
    ever_valid: bool = False
    stale_s: float = math.inf
    e2e_fault: bool = False
    not_valid_s: float = 0.0


INVALID = InputValidity()
VALID = InputValidity(valid=True, ever_valid=True, stale_s=0.0, e2e_fault=False)


_T = TypeVar("_T")


class _once(Generic[_T]):
    """``functools.cached_property`` without its lock (Python 3.11 takes an RLock on every first
    access, the cost of the computation itself here): computed on first access, then stored in
    the instance ``__dict__``, which shadows this non-data descriptor from then on."""

    def __init__(self, fn: Callable[[Any], _T]) -> None:
        self.fn = fn
        self.name = fn.__name__
        self.__doc__ = fn.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, cls: type | None = None) -> _once[_T]: ...

    @overload
    def __get__(self, obj: object, cls: type | None = None) -> _T: ...

    def __get__(self, obj: object | None, cls: type | None = None) -> _once[_T] | _T:
        if obj is None:
            return self
        value = self.fn(obj)
        obj.__dict__[self.name] = value
        return value


@fast_init
@dataclass(frozen=True)
class TcuInputs:
    """Snapshot of everything the TCU reads from the bus, in SI units (one per 10 ms cycle).

    Values of a message that is not valid are the last valid ones (held), or 0 if none was ever
    received; look at the matching ``*_validity`` field before trusting them.
    """

    # HCU_Request
    target_gear: int = 0
    driver_torque_nm: float = 0.0
    inertia_time_target_s: float = 0.0  # 0 = TCU default
    # EMS_Engine
    engine_speed_rad_s: float = 0.0
    engine_torque_nm: float = 0.0
    # MCU_Motor
    motor_speed_rad_s: float = 0.0
    motor_torque_nm: float = 0.0
    motor_torque_limit_nm: float = 0.0
    # ESC_WheelSpeeds (mean of the four wheels)
    wheel_speed_rad_s: float = 0.0
    vehicle_speed_m_s: float = 0.0
    # CAS_Clutch
    clutch1_position_mm: float = 0.0
    clutch2_position_mm: float = 0.0
    clutch1_fault: bool = False
    clutch2_fault: bool = False
    # TSS_Shafts
    shaft1_speed_rad_s: float = 0.0
    shaft2_speed_rad_s: float = 0.0
    shaft1_gear: int = 0
    shaft2_gear: int = 0
    # validity per message
    hcu_validity: InputValidity = INVALID
    engine_validity: InputValidity = INVALID
    motor_validity: InputValidity = INVALID
    wheels_validity: InputValidity = INVALID
    clutch_validity: InputValidity = INVALID
    shafts_validity: InputValidity = INVALID
    # supervision counters (for TCU_Status)
    e2e_error_count: int = 0
    #: ESC_WheelSpeeds per wheel (FL, FR, RL, RR) in m/s, for the per-wheel plausibility check
    #: (:class:`tcu_service.monitors.WheelShaftPlausibility`); ``None`` = not supplied (then the
    #: monitors use ``vehicle_speed_m_s`` for all four)
    wheel_speeds_m_s: tuple[float, float, float, float] | None = None
    #: receive time (s, the snapshot's clock) of the ``EMS_Engine`` and ``TSS_Shafts`` frames
    #: whose values these are; NaN = not known (a snapshot built without a bus). Frames of one
    #: sender cycle arrive back to back, so two values are of the same instant only if these are
    #: close (the torque-phase flare detection compares only such, docs/DESIGN.md §3.3)
    engine_rx_s: float = math.nan
    shafts_rx_s: float = math.nan

    # derived views, computed once per snapshot (cached_property writes the instance __dict__
    # directly, which a frozen dataclass allows)
    @_once
    def validities(self) -> tuple[InputValidity, ...]:
        return (self.hcu_validity, self.engine_validity, self.motor_validity,
                self.wheels_validity, self.clutch_validity, self.shafts_validity)

    # (the six fields are written out: a generator over ``validities`` costs more than the test
    # itself, and these are read every cycle)
    @_once
    def all_valid(self) -> bool:
        return (self.hcu_validity.valid and self.engine_validity.valid and self.motor_validity.valid
                and self.wheels_validity.valid and self.clutch_validity.valid and self.shafts_validity.valid)

    @_once
    def any_e2e_fault(self) -> bool:
        """Some required input is invalid because its frames fail the E2E checks."""
        return (self.hcu_validity.e2e_fault or self.engine_validity.e2e_fault or self.motor_validity.e2e_fault
                or self.wheels_validity.e2e_fault or self.clutch_validity.e2e_fault
                or self.shafts_validity.e2e_fault)

    @_once
    def max_stale_s(self) -> float:
        """Largest ``stale_s`` over all required inputs (0 if all valid)."""
        return max(self.hcu_validity.stale_s, self.engine_validity.stale_s, self.motor_validity.stale_s,
                   self.wheels_validity.stale_s, self.clutch_validity.stale_s, self.shafts_validity.stale_s)

    @_once
    def max_not_valid_s(self) -> float:
        """Largest ``not_valid_s`` over all required inputs (0 if all valid)."""
        return max(self.hcu_validity.not_valid_s, self.engine_validity.not_valid_s,
                   self.motor_validity.not_valid_s, self.wheels_validity.not_valid_s,
                   self.clutch_validity.not_valid_s, self.shafts_validity.not_valid_s)

    @property
    def input_speed_rad_s(self) -> float:
        """Speed of the power-source side (engine clutch closed: engine = motor = clutch housings)."""
        return self.engine_speed_rad_s

    @property
    def input_torque_nm(self) -> float:
        """Actual total input torque ``T_e + T_m``."""
        return self.engine_torque_nm + self.motor_torque_nm

    def shaft_speed_rad_s(self, shaft: int) -> float:
        return self.shaft1_speed_rad_s if shaft == 1 else self.shaft2_speed_rad_s

    def shaft_gear(self, shaft: int) -> int:
        return self.shaft1_gear if shaft == 1 else self.shaft2_gear

    def clutch_position_mm(self, clutch: int) -> float:
        return self.clutch1_position_mm if clutch == 1 else self.clutch2_position_mm


@fast_init
@dataclass(frozen=True)
class FaultFlags:
    """One-bit faults of ``TCU_Status`` (docs/DESIGN.md §4.2)."""

    rx_timeout: bool = False
    e2e: bool = False
    plausibility: bool = False
    overrun: bool = False
    bus: bool = False
    actuator: bool = False
    shift_refused: bool = False
    timing: bool = False


@fast_init
@dataclass(frozen=True)
class TcuOutputs:
    """Everything the TCU writes in one cycle (commands, status, debug), SI units / mm."""

    phase: ShiftPhase = ShiftPhase.FIXED_GEAR
    controller_mode: ControllerMode = ControllerMode.HINF
    current_gear: int = 0
    target_gear: int = 0
    # TCU_MotorTorqueReq
    motor_torque_request_nm: float = 0.0
    torque_intervention: bool = False
    # TCU_ClutchCmd
    clutch1_target_mm: float = 0.0
    clutch2_target_mm: float = 0.0
    # TCU_GearCmd
    shaft1_gear_target: int = 0
    shaft2_gear_target: int = 0
    #: False while the engaged gears are unknown (TSS not valid during start-up waiting): then
    #: TCU_GearCmd carries the DBC's HOLD value on both shafts (no request: keep the present
    #: engagement) — any gear value would move the synchronizers of a car that is already
    #: driving (N/N would drop it out of gear)
    gear_command_known: bool = True
    # TCU_Status
    faults: FaultFlags = field(default_factory=FaultFlags)
    cycle_overruns: int = 0
    e2e_error_count: int = 0
    dtc_event_count: int = 0  # DTC events since start (the fault memory, tcu_service.diag)
    # TCU_ControlDebug
    slip_estimate_rad_s: float = 0.0
    slip_reference_rad_s: float = 0.0
    output_torque_estimate_nm: float = 0.0
    output_torque_reference_nm: float = 0.0
    # internal (not on the bus): requested total input torque and clutch torques, for tracing
    input_torque_request_nm: float = 0.0
    clutch1_torque_cmd_nm: float = 0.0
    clutch2_torque_cmd_nm: float = 0.0
    #: feed-forward parts of the input-torque and on-coming clutch-torque commands (N·m), valid
    #: while ``feedforward_active`` (inertia phase); feedback = command − feed-forward
    feedforward_active: bool = False
    input_torque_ff_nm: float = 0.0
    oncoming_clutch_torque_ff_nm: float = 0.0
    safe_reason: str = ""

    @property
    def safe_state(self) -> bool:
        return self.phase is ShiftPhase.SAFE_STATE

    def clutch_target_mm(self, clutch: int) -> float:
        return self.clutch1_target_mm if clutch == 1 else self.clutch2_target_mm

    def shaft_gear_target(self, shaft: int) -> int:
        return self.shaft1_gear_target if shaft == 1 else self.shaft2_gear_target
