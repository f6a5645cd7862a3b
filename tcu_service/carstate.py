"""The TCU's only module that names RX signals (docs/DESIGN.md §1.2): supervisor snapshot → ``TcuInputs``.

Converts CAN units to SI (rpm → rad/s, km/h → m/s and wheel rad/s, ms → s; the four wheel
speeds individually and their mean) and attaches the per-message validity computed from the
:class:`hevcan.supervision.RxSupervisor` snapshot. Values of an invalid message are the last
OK ones (the supervisor only publishes OK frames).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from hevcan.supervision import MessageStatus, RxSupervisor, SmState
from tcu_service.calibration import NOMINAL, Calibration
from tcu_service.types import INVALID, VALID, InputValidity, TcuInputs

HCU_REQUEST = "HCU_Request"
EMS_ENGINE = "EMS_Engine"
MCU_MOTOR = "MCU_Motor"
ESC_WHEEL_SPEEDS = "ESC_WheelSpeeds"
CAS_CLUTCH = "CAS_Clutch"
TSS_SHAFTS = "TSS_Shafts"

#: Messages the TCU consumes; all of them are required inputs (docs/DESIGN.md §4.2).
RX_MESSAGES: tuple[str, ...] = (HCU_REQUEST, EMS_ENGINE, MCU_MOTOR, ESC_WHEEL_SPEEDS, CAS_CLUTCH, TSS_SHAFTS)

RPM_TO_RAD_S = 2.0 * math.pi / 60.0
KMH_TO_M_S = 1.0 / 3.6
#: An invalid message counts as an E2E fault (not a timeout) if a frame of it failed a check
#: (CRC, counter, length, range) within this window; the E2E_SM window is 5 frames = 50 ms.
E2E_ERROR_WINDOW_S = 0.05

_EMPTY: Mapping[str, float] = {}
_VALID = SmState.VALID  # (read per message per cycle: a module constant, not an enum lookup)


def validity(status: MessageStatus, t_s: float, last_error_s: float | None) -> InputValidity:
    """Validity of one message at ``t_s`` (see :class:`tcu_service.types.InputValidity`).

    ``stale_s`` is :meth:`MessageStatus.invalid_for_s`: the time since the last *good* frame of
    the message (length, CRC and range passed, counter not REPEATED), which is the clock of the
    100 ms SAFE_STATE rule (docs/DESIGN.md §4.2). A message that is INVALID only
    because its E2E_SM is still collecting clean frames after a swap or a loss keeps receiving
    good frames, so its clock stays below one cycle; silence, CRC / length / range errors and a
    frozen counter do not refresh it. ``valid`` stays False until the E2E_SM is VALID again
    (no new shift; the values are the last OK ones, see the module docstring).

    ``last_error_s`` is the arrival time of the last frame of the message that failed a check;
    it tells an E2E fault (frames arrive, but bad) from a timeout (no frames).
    """
    if status.valid:
        return VALID
    stale = status.invalid_for_s(t_s)
    e2e = last_error_s is not None and t_s - last_error_s < E2E_ERROR_WINDOW_S
    if not status.ever_valid and stale == math.inf and not e2e:
        return INVALID
    not_valid = t_s - status.last_valid_time_s if status.last_valid_time_s is not None else 0.0
    return InputValidity(valid=False, ever_valid=status.ever_valid, stale_s=max(stale, 0.0), e2e_fault=e2e,
                         not_valid_s=max(not_valid, 0.0))


def read_inputs(
    supervisor: RxSupervisor,
    t_s: float,
    last_error_s: Mapping[str, float] | None = None,
    cal: Calibration = NOMINAL,
) -> TcuInputs:
    """Snapshot the supervisor at ``t_s`` into a frozen :class:`TcuInputs` (SI units).

    ``last_error_s``: per RX message name, arrival time of its last frame that failed a check.
    """
    last_error_s = last_error_s or {}
    # the supervisor's live state; a snapshot (MessageStatus) only for a message that is not valid
    vals: list[Mapping[str, float]] = []
    v: list[InputValidity] = []
    rx_s: list[float | None] = []
    for name in RX_MESSAGES:
        rx = supervisor.rx_state(name)
        values = rx.values
        rx_s.append(rx.rx_time_s)  # receive time of the frame whose values these are
        if values is not None and rx.sm.state is _VALID:
            vals.append(values)
            v.append(VALID)
        else:
            status = supervisor.status(name)
            vals.append(status.values or _EMPTY)
            v.append(validity(status, t_s, last_error_s.get(name)))
    engine_rx, shafts_rx = rx_s[1], rx_s[5]
    hcu, ems, mcu, esc, cas, tss = vals
    fl, fr = float(esc.get("WheelSpeedFL", 0.0)), float(esc.get("WheelSpeedFR", 0.0))
    rl, rr = float(esc.get("WheelSpeedRL", 0.0)), float(esc.get("WheelSpeedRR", 0.0))
    vehicle_speed = 0.25 * (fl + fr + rl + rr) * KMH_TO_M_S
    wheels_m_s = (fl * KMH_TO_M_S, fr * KMH_TO_M_S, rl * KMH_TO_M_S, rr * KMH_TO_M_S)
    return TcuInputs(
        target_gear=int(hcu.get("TargetGear", 0)),
        driver_torque_nm=float(hcu.get("DriverTorqueDemand", 0.0)),
        inertia_time_target_s=float(hcu.get("InertiaPhaseTimeTarget", 0.0)) / 1000.0,
        engine_speed_rad_s=float(ems.get("EngineSpeed", 0.0)) * RPM_TO_RAD_S,
        engine_torque_nm=float(ems.get("EngineTorqueActual", 0.0)),
        motor_speed_rad_s=float(mcu.get("MotorSpeed", 0.0)) * RPM_TO_RAD_S,
        motor_torque_nm=float(mcu.get("MotorTorqueActual", 0.0)),
        motor_torque_limit_nm=float(mcu.get("MotorTorqueLimit", 0.0)),
        wheel_speed_rad_s=vehicle_speed / cal.wheel_radius_m,
        vehicle_speed_m_s=vehicle_speed,
        clutch1_position_mm=float(cas.get("Clutch1Position", 0.0)),
        clutch2_position_mm=float(cas.get("Clutch2Position", 0.0)),
        clutch1_fault=bool(cas.get("Clutch1Fault", 0)),
        clutch2_fault=bool(cas.get("Clutch2Fault", 0)),
        shaft1_speed_rad_s=float(tss.get("InputShaft1Speed", 0.0)) * RPM_TO_RAD_S,
        shaft2_speed_rad_s=float(tss.get("InputShaft2Speed", 0.0)) * RPM_TO_RAD_S,
        shaft1_gear=int(tss.get("Shaft1Gear", 0)),
        shaft2_gear=int(tss.get("Shaft2Gear", 0)),
        hcu_validity=v[0],
        engine_validity=v[1],
        motor_validity=v[2],
        wheels_validity=v[3],
        clutch_validity=v[4],
        shafts_validity=v[5],
        e2e_error_count=supervisor.e2e_error_count,
        wheel_speeds_m_s=wheels_m_s,
        engine_rx_s=math.nan if engine_rx is None else engine_rx,
        shafts_rx_s=math.nan if shafts_rx is None else shafts_rx,
    )
