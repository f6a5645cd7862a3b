"""The TCU's only module that names TX signals (docs/DESIGN.md §1.2): ``create_<message>()`` → ``can.Message``.

Each function encodes one frame with E2E protection through an
:class:`hevcan.codec.E2ETransmitter` (the alive counter advances per frame).

* Commands (motor torque, clutch targets, gears) are **never** clamped here: the output guard
  (:mod:`tcu_service.guard`) guarantees their range, and a value outside the DBC range raises
  :class:`hevcan.codec.EncodeRangeError` rather than being silently changed.
* Status counters saturate at their DBC maximum (the DBC documents them as saturating).
* Debug values are clamped to the DBC range of their signal (taken from ``codec.spec``), NaN → 0:
  they are for logging and must never stop the command frames.
"""

from __future__ import annotations

import functools

import can

from hevcan.codec import CanCodec, E2ETransmitter
from hevcan.messages import GEAR_TARGET_HOLD
from tcu_service.types import TcuOutputs

TCU_MOTOR_TORQUE_REQ = "TCU_MotorTorqueReq"
TCU_CLUTCH_CMD = "TCU_ClutchCmd"
TCU_GEAR_CMD = "TCU_GearCmd"
TCU_STATUS = "TCU_Status"
TCU_CONTROL_DEBUG = "TCU_ControlDebug"

#: Messages the TCU sends every 10 ms, in sending order.
TX_MESSAGES: tuple[str, ...] = (TCU_MOTOR_TORQUE_REQ, TCU_CLUTCH_CMD, TCU_GEAR_CMD, TCU_STATUS, TCU_CONTROL_DEBUG)


@functools.lru_cache(maxsize=32)
def _ranges(codec: CanCodec, name: str) -> dict[str, tuple[float, float]]:
    """DBC ``[min|max]`` of every signal of ``name`` (cached per codec)."""
    return {s.name: (s.minimum, s.maximum) for s in codec.spec(name).signals}


@functools.lru_cache(maxsize=32)
def _status_caps(codec: CanCodec) -> tuple[float, float, float]:
    """DBC maxima of the saturating ``TCU_Status`` counters (cached per codec)."""
    r = _ranges(codec, TCU_STATUS)
    return r["CycleOverruns"][1], r["E2EErrorCount"][1], r["DtcEventCount"][1]


_DEBUG_SIGNALS = ("SlipSpeedEstimate", "SlipSpeedReference", "OutputTorqueEstimate", "OutputTorqueReference")


@functools.lru_cache(maxsize=32)
def _debug_ranges(codec: CanCodec) -> tuple[tuple[float, float], ...]:
    """DBC ``[min|max]`` of the ``TCU_ControlDebug`` signals in :data:`_DEBUG_SIGNALS` order."""
    r = _ranges(codec, TCU_CONTROL_DEBUG)
    return tuple(r[k] for k in _DEBUG_SIGNALS)


def _clamp(value: float, lo: float, hi: float) -> float:
    if value != value:  # NaN
        return 0.0 if lo <= 0.0 <= hi else lo
    return lo if value < lo else hi if value > hi else value


def create_motor_torque_req(tx: E2ETransmitter, torque_nm: float, active: bool, t_s: float = 0.0) -> can.Message:
    return tx.frame(TCU_MOTOR_TORQUE_REQ, {
        "MotorTorqueRequest": torque_nm,
        "TorqueInterventionActive": 1 if active else 0,
    }, t_s)


def create_clutch_cmd(tx: E2ETransmitter, clutch1_mm: float, clutch2_mm: float, t_s: float = 0.0) -> can.Message:
    return tx.frame(TCU_CLUTCH_CMD, {
        "Clutch1PositionTarget": clutch1_mm,
        "Clutch2PositionTarget": clutch2_mm,
    }, t_s)


def create_gear_cmd(tx: E2ETransmitter, shaft1_gear: int, shaft2_gear: int, t_s: float = 0.0) -> can.Message:
    return tx.frame(TCU_GEAR_CMD, {"Shaft1GearTarget": int(shaft1_gear), "Shaft2GearTarget": int(shaft2_gear)}, t_s)


def create_status(tx: E2ETransmitter, out: TcuOutputs, t_s: float = 0.0) -> can.Message:
    max_overruns, max_e2e, max_dtc = _status_caps(tx.codec)
    f = out.faults
    return tx.frame(TCU_STATUS, {
        "CurrentGear": int(out.current_gear),
        "TargetGear": int(out.target_gear),
        "ShiftPhase": int(out.phase),
        "ControllerMode": int(out.controller_mode),
        "FaultRxTimeout": int(f.rx_timeout),
        "FaultE2E": int(f.e2e),
        "FaultPlausibility": int(f.plausibility),
        "FaultOverrun": int(f.overrun),
        "FaultBus": int(f.bus),
        "FaultActuator": int(f.actuator),
        "ShiftRefused": int(f.shift_refused),
        "FaultTiming": int(f.timing),
        "CycleOverruns": int(min(out.cycle_overruns, max_overruns)),
        "E2EErrorCount": int(min(out.e2e_error_count, max_e2e)),
        "DtcEventCount": int(min(out.dtc_event_count, max_dtc)),
    }, t_s)


def create_control_debug(tx: E2ETransmitter, slip_est_rad_s: float, slip_ref_rad_s: float,
                         torque_est_nm: float, torque_ref_nm: float, t_s: float = 0.0) -> can.Message:
    (lo0, hi0), (lo1, hi1), (lo2, hi2), (lo3, hi3) = _debug_ranges(tx.codec)
    return tx.frame(TCU_CONTROL_DEBUG, {
        "SlipSpeedEstimate": _clamp(float(slip_est_rad_s), lo0, hi0),
        "SlipSpeedReference": _clamp(float(slip_ref_rad_s), lo1, hi1),
        "OutputTorqueEstimate": _clamp(float(torque_est_nm), lo2, hi2),
        "OutputTorqueReference": _clamp(float(torque_ref_nm), lo3, hi3),
    }, t_s)


def create_frames(tx: E2ETransmitter, out: TcuOutputs, t_s: float = 0.0) -> list[can.Message]:
    """The five TCU frames of one cycle from guarded outputs, in :data:`TX_MESSAGES` order.

    ``TCU_GearCmd`` is cyclic like the others: while ``out.gear_command_known`` is False
    (start-up, engaged gears unknown) it carries ``GEAR_TARGET_HOLD`` on both shafts — "no
    request, keep the present engagement" — rather than a guess or no frame at all."""
    frames = [
        create_motor_torque_req(tx, out.motor_torque_request_nm, out.torque_intervention, t_s),
        create_clutch_cmd(tx, out.clutch1_target_mm, out.clutch2_target_mm, t_s),
    ]
    if out.gear_command_known:
        frames.append(create_gear_cmd(tx, out.shaft1_gear_target, out.shaft2_gear_target, t_s))
    else:
        frames.append(create_gear_cmd(tx, GEAR_TARGET_HOLD, GEAR_TARGET_HOLD, t_s))
    frames.append(create_status(tx, out, t_s))
    frames.append(create_control_debug(tx, out.slip_estimate_rad_s, out.slip_reference_rad_s,
                                       out.output_torque_estimate_nm, out.output_torque_reference_nm, t_s))
    return frames

