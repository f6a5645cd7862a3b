"""The plant side's only module that names DBC signals (docs/DESIGN.md §1.2, docs/ARCHITECTURE.md).

TX: one ``create_<message>()`` per message the emulated ECUs send. Each returns the physical
signal values of one frame (a ``dict`` for :meth:`hevcan.codec.CanCodec.encode`), saturated
to the DBC ``[min|max]`` range so that encoding never fails on a physically extreme value (a
sensor saturates, it does not crash the ECU). E2E header signals are added by the codec.

RX: ``parse_<message>()`` turns the decoded values of a TCU frame (as published by
:class:`hevcan.supervision.RxSupervisor`) into a small frozen dataclass in SI units.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from hevcan.codec import CanCodec
from hevcan.fastinit import fast_init
from hevcan.messages import GEAR_TARGET_HOLD as GEAR_TARGET_HOLD  # re-exported for the ECUs

from .driveline import PlantTruth
from .sensors import SensorReadings

# message names (DBC) -------------------------------------------------------------------------
HCU_REQUEST = "HCU_Request"
EMS_ENGINE = "EMS_Engine"
MCU_MOTOR = "MCU_Motor"
ESC_WHEEL_SPEEDS = "ESC_WheelSpeeds"
CAS_CLUTCH = "CAS_Clutch"
TSS_SHAFTS = "TSS_Shafts"
PLANT_TRUTH = "PLANT_Truth"
TCU_MOTOR_TORQUE_REQ = "TCU_MotorTorqueReq"
TCU_CLUTCH_CMD = "TCU_ClutchCmd"
TCU_GEAR_CMD = "TCU_GearCmd"
TCU_STATUS = "TCU_Status"
TCU_CONTROL_DEBUG = "TCU_ControlDebug"

#: Messages the plant emulator sends, keyed by the virtual ECU (DBC node) that sends them.
TX_MESSAGES_BY_NODE: dict[str, tuple[str, ...]] = {
    "HCU": (HCU_REQUEST,),
    "EMS": (EMS_ENGINE,),
    "MCU": (MCU_MOTOR,),
    "ESC": (ESC_WHEEL_SPEEDS,),
    "CAS": (CAS_CLUTCH,),
    "TSS": (TSS_SHAFTS,),
    "PLANT": (PLANT_TRUTH,),
}
TX_MESSAGES: tuple[str, ...] = tuple(m for ms in TX_MESSAGES_BY_NODE.values() for m in ms)
#: TCU messages the plant consumes (commands, and status/debug for the trace).
RX_MESSAGES: tuple[str, ...] = (
    TCU_MOTOR_TORQUE_REQ, TCU_CLUTCH_CMD, TCU_GEAR_CMD, TCU_STATUS, TCU_CONTROL_DEBUG,
)
#: The command messages whose validity the MCU / CAS / TSS supervise.
COMMAND_MESSAGES: tuple[str, ...] = (TCU_MOTOR_TORQUE_REQ, TCU_CLUTCH_CMD, TCU_GEAR_CMD)


class Saturator:
    """Clip physical values to each signal's DBC range (NaN → range minimum).

    Per message a straight-line clipper is generated once (one test per signal, the bounds as
    literals) for a dict that holds as many values as the message has signals (what the
    ``create_*`` builders give); any other dict takes the generic loop (same clipping)."""

    def __init__(self, codec: CanCodec) -> None:
        self._ranges = {
            spec.name: {s.name: (s.minimum, s.maximum) for s in spec.signals} for spec in codec.specs
        }
        self._clip = {name: _clipper(name, ranges) for name, ranges in self._ranges.items()}

    def __call__(self, name: str, values: dict[str, float]) -> dict[str, float]:
        n, clip = self._clip[name]
        if len(values) == n:
            clip(values)
            return values
        ranges = self._ranges[name]
        for key, v in values.items():
            lo, hi = ranges[key]
            if v < lo or v != v:
                values[key] = lo
            elif v > hi:
                values[key] = hi
        return values

    def sensor_builder(self, name: str, read: Callable[[], tuple],
                       tap: Callable[[float], object] | None = None) -> Callable[[], dict[str, float]]:
        """``build()`` → the saturated values of sensor message ``name`` (:data:`SENSOR_FRAMES`):
        what ``self(name, create_<message>(readings))`` gives, from ``read()``'s readings of the
        message's fields in :data:`SENSOR_FRAMES` order, written out once. ``tap`` (optional) is
        called with the first reading before it is saturated (the EMS's own engine-speed
        measurement)."""
        return self.builder(name, [(signal, as_int) for signal, _field, as_int in SENSOR_FRAMES[name]], read, tap)

    def builder(self, name: str, signals: Sequence[tuple[str, bool]], read: Callable[[], tuple],
                tap: Callable[[float], object] | None = None) -> Callable[[], dict[str, float]]:
        """``build()`` → ``self(name, {signal: value, …})`` for the values ``read()`` returns, in
        the order of ``signals`` (``(signal, as_int)``: ``as_int`` converts the value with
        ``int()`` first, as the ``create_*`` builders do), the dict built and saturated in one
        written-out function; ``tap`` as in :meth:`sensor_builder`."""
        ranges = self._ranges[name]
        ns: dict[str, object] = {"read": read, "tap": tap, "int": int}
        names = [f"a{k}" for k in range(len(signals))]
        lines = ["def build():", f"    {', '.join(names)}, = read()"]
        if tap is not None:
            lines.append("    tap(a0)")
        for k, (signal, as_int) in enumerate(signals):
            lo, hi = ranges[signal]
            ns[f"lo{k}"], ns[f"hi{k}"] = lo, hi
            if as_int:
                lines.append(f"    a{k} = int(a{k})")
            lines += [f"    if a{k} < lo{k} or a{k} != a{k}:", f"        a{k} = lo{k}",
                      f"    elif a{k} > hi{k}:", f"        a{k} = hi{k}"]
        lines.append("    return {" + ", ".join(f"{sig!r}: a{k}" for k, (sig, _i) in enumerate(signals)) + "}")
        exec(compile("\n".join(lines), f"<frame builder {name}>", "exec"), ns)  # noqa: S102 - generated from the DBC
        return ns["build"]  # type: ignore[return-value]


def _clipper(name: str, ranges: Mapping[str, tuple[float, float]]):
    """``(number of signals, clip(values))`` of one message: :class:`Saturator`'s loop written out
    in signal order (a missing key raises ``KeyError`` as the loop does for an unknown one)."""
    ns: dict[str, object] = {}
    lines = ["def clip(values):"]
    for i, (key, (lo, hi)) in enumerate(ranges.items()):
        ns[f"lo{i}"], ns[f"hi{i}"] = lo, hi
        lines += [f"    v = values[{key!r}]", f"    if v < lo{i} or v != v:", f"        values[{key!r}] = lo{i}",
                  f"    elif v > hi{i}:", f"        values[{key!r}] = hi{i}"]
    if len(lines) == 1:
        lines.append("    pass")
    exec(compile("\n".join(lines), f"<saturator {name}>", "exec"), ns)  # noqa: S102 - generated from the DBC
    return len(ranges), ns["clip"]


# ------------------------------------------------------------------------------ TX (plant → TCU)
#: The messages carrying sensor readings: per signal, in frame order, the ``SensorReadings``
#: field it carries and whether it goes as an ``int``; the ``create_*`` builders below and the
#: emulator's written-out sensor frames are both made from it.
SENSOR_FRAMES: dict[str, tuple[tuple[str, str, bool], ...]] = {
    EMS_ENGINE: (("EngineSpeed", "engine_speed_rpm", False), ("EngineTorqueActual", "engine_torque_actual_nm", False)),
    MCU_MOTOR: (("MotorSpeed", "motor_speed_rpm", False), ("MotorTorqueActual", "motor_torque_actual_nm", False),
                ("MotorTorqueLimit", "motor_torque_limit_nm", False)),
    ESC_WHEEL_SPEEDS: (("WheelSpeedFL", "wheel_speed_fl_kmh", False), ("WheelSpeedFR", "wheel_speed_fr_kmh", False),
                       ("WheelSpeedRL", "wheel_speed_rl_kmh", False), ("WheelSpeedRR", "wheel_speed_rr_kmh", False)),
    CAS_CLUTCH: (("Clutch1Position", "clutch1_position_mm", False), ("Clutch2Position", "clutch2_position_mm", False),
                 ("Clutch1Fault", "clutch1_fault", True), ("Clutch2Fault", "clutch2_fault", True)),
    TSS_SHAFTS: (("InputShaft1Speed", "input_shaft1_speed_rpm", False),
                 ("InputShaft2Speed", "input_shaft2_speed_rpm", False),
                 ("Shaft1Gear", "shaft1_gear", True), ("Shaft2Gear", "shaft2_gear", True)),
}


def create_hcu_request(target_gear: int, driver_torque_demand_nm: float, inertia_phase_time_ms: float) -> dict[str, float]:
    return {
        "TargetGear": int(target_gear),
        "DriverTorqueDemand": driver_torque_demand_nm,
        "InertiaPhaseTimeTarget": inertia_phase_time_ms,
    }


def _sensor_frame(name: str, s: SensorReadings) -> dict[str, float]:
    """The values of sensor message ``name`` from the readings, as :data:`SENSOR_FRAMES` maps them."""
    return {signal: int(getattr(s, field)) if as_int else getattr(s, field)
            for signal, field, as_int in SENSOR_FRAMES[name]}


def create_ems_engine(s: SensorReadings) -> dict[str, float]:
    return _sensor_frame(EMS_ENGINE, s)


def create_mcu_motor(s: SensorReadings) -> dict[str, float]:
    return _sensor_frame(MCU_MOTOR, s)


def create_esc_wheel_speeds(s: SensorReadings) -> dict[str, float]:
    return _sensor_frame(ESC_WHEEL_SPEEDS, s)


def create_cas_clutch(s: SensorReadings) -> dict[str, float]:
    return _sensor_frame(CAS_CLUTCH, s)


def create_tss_shafts(s: SensorReadings) -> dict[str, float]:
    return _sensor_frame(TSS_SHAFTS, s)


#: :func:`create_hcu_request`'s signals in argument order (``(signal, as_int)``)
HCU_REQUEST_SIGNALS = (("TargetGear", True), ("DriverTorqueDemand", False), ("InertiaPhaseTimeTarget", False))
#: PLANT_Truth's signals in the order of ``Plant.truth_frame_values`` (``(signal, as_int)``)
PLANT_TRUTH_SIGNALS = (("OutputShaftTorque", False), ("Clutch2Slip", False), ("VehicleAccel", False),
                       ("ClutchEnergy", False))


def create_plant_truth(truth: PlantTruth) -> dict[str, float]:
    return {
        "OutputShaftTorque": truth.output_torque_nm,
        "Clutch2Slip": truth.slip2_rad_s,
        "VehicleAccel": truth.vehicle_accel_m_s2,
        "ClutchEnergy": truth.clutch_energy_j,
    }


# ------------------------------------------------------------------------------ RX (TCU → plant)
@fast_init
@dataclass(frozen=True)
class MotorTorqueCommand:
    motor_torque_nm: float
    intervention_active: bool


@fast_init
@dataclass(frozen=True)
class ClutchCommand:
    clutch1_position_mm: float
    clutch2_position_mm: float


@fast_init
@dataclass(frozen=True)
class GearCommand:
    shaft1_gear: int  # GEAR_TARGET_HOLD = no request, keep the present engagement
    shaft2_gear: int


@fast_init
@dataclass(frozen=True)
class TcuStatusInfo:
    current_gear: int
    target_gear: int
    shift_phase: str  # the ShiftPhase value-table name, e.g. "INERTIA_PHASE"
    safe_state: bool


@fast_init
@dataclass(frozen=True)
class ControlDebugInfo:
    slip_speed_estimate_rad_s: float
    slip_speed_reference_rad_s: float
    output_torque_estimate_nm: float
    output_torque_reference_nm: float


_SHIFT_PHASES = ("FIXED_GEAR", "PRESELECT", "TORQUE_PHASE", "INERTIA_PHASE", "LOCKUP", "SAFE_STATE")


def shift_phase_names(codec: CanCodec) -> dict[int, str]:
    """The ``ShiftPhase`` value table from the DBC (falls back to docs/DESIGN.md §4's list)."""
    try:
        signal = codec.db.get_message_by_name(TCU_STATUS).get_signal_by_name("ShiftPhase")
        if signal.choices:
            return {int(k): str(v) for k, v in signal.choices.items()}
    except KeyError:
        pass
    return dict(enumerate(_SHIFT_PHASES))


def parse_tcu_motor_torque_req(v: Mapping[str, float]) -> MotorTorqueCommand:
    return MotorTorqueCommand(float(v["MotorTorqueRequest"]), bool(v["TorqueInterventionActive"]))


def parse_tcu_clutch_cmd(v: Mapping[str, float]) -> ClutchCommand:
    return ClutchCommand(float(v["Clutch1PositionTarget"]), float(v["Clutch2PositionTarget"]))


def parse_tcu_gear_cmd(v: Mapping[str, float]) -> GearCommand:
    return GearCommand(int(v["Shaft1GearTarget"]), int(v["Shaft2GearTarget"]))


def parse_tcu_status(v: Mapping[str, float], phase_names: Mapping[int, str] | None = None) -> TcuStatusInfo:
    names = phase_names if phase_names is not None else dict(enumerate(_SHIFT_PHASES))
    raw = int(v["ShiftPhase"])
    phase = names.get(raw, str(raw))
    return TcuStatusInfo(int(v["CurrentGear"]), int(v["TargetGear"]), phase, phase == "SAFE_STATE")


def tcu_status_safe_state(v: Mapping[str, float], phase_names: Mapping[int, str]) -> bool:
    """``parse_tcu_status(v, phase_names).safe_state`` without building the record (the emulator
    asks it of every TCU_Status frame)."""
    return phase_names.get(int(v["ShiftPhase"])) == "SAFE_STATE"


_NAN = float("nan")
_NO_COMMANDS = (_NAN, False, _NAN, _NAN, None, None, "NONE", None, None, _NAN, _NAN, _NAN, _NAN)


def received_commands(motor: Mapping[str, float] | None, clutch: Mapping[str, float] | None,
                      gear: Mapping[str, float] | None, status: Mapping[str, float] | None,
                      debug: Mapping[str, float] | None, phase_names: Mapping[int, str]) -> tuple:
    """What the plant last received of the TCU, from the decoded values of its five messages
    (``None``: none received yet), as one tuple: motor torque (N·m), intervention active, clutch 1
    and 2 targets (mm), shaft 1 and 2 gear targets (``None`` for none or ``GEAR_TARGET_HOLD``),
    shift phase name, current and target gear, slip estimate and reference (rad/s), output
    torque estimate and reference (N·m); NaN / ``None`` / ``"NONE"`` where nothing was received.

    The ``parse_tcu_*`` functions' conversions written out (the emulator asks for this every
    10 ms for its trace; the five records would be built and dropped)."""
    if motor is None and clutch is None and gear is None and status is None and debug is None:
        return _NO_COMMANDS
    m_tq, active, c1, c2, g1, g2, phase, cur, tgt, s_est, s_ref, t_est, t_ref = _NO_COMMANDS
    if motor is not None:  # parse_tcu_motor_torque_req
        m_tq, active = float(motor["MotorTorqueRequest"]), bool(motor["TorqueInterventionActive"])
    if clutch is not None:  # parse_tcu_clutch_cmd
        c1, c2 = float(clutch["Clutch1PositionTarget"]), float(clutch["Clutch2PositionTarget"])
    if gear is not None:  # parse_tcu_gear_cmd
        g1, g2 = int(gear["Shaft1GearTarget"]), int(gear["Shaft2GearTarget"])
        if g1 == GEAR_TARGET_HOLD:
            g1 = None
        if g2 == GEAR_TARGET_HOLD:
            g2 = None
    if status is not None:  # parse_tcu_status
        cur, tgt = int(status["CurrentGear"]), int(status["TargetGear"])
        raw = int(status["ShiftPhase"])
        phase = phase_names.get(raw, str(raw))
    if debug is not None:  # parse_tcu_control_debug
        s_est, s_ref = float(debug["SlipSpeedEstimate"]), float(debug["SlipSpeedReference"])
        t_est, t_ref = float(debug["OutputTorqueEstimate"]), float(debug["OutputTorqueReference"])
    return m_tq, active, c1, c2, g1, g2, phase, cur, tgt, s_est, s_ref, t_est, t_ref


def parse_tcu_control_debug(v: Mapping[str, float]) -> ControlDebugInfo:
    return ControlDebugInfo(
        float(v["SlipSpeedEstimate"]),
        float(v["SlipSpeedReference"]),
        float(v["OutputTorqueEstimate"]),
        float(v["OutputTorqueReference"]),
    )

