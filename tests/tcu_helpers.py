"""Test helpers for the TCU tests: a tiny kinematic "car" that publishes plausible sensor frames.

Not a plant model: speeds follow the engaged gears rigidly, the synchronizer engages after a fixed
delay and clutch positions follow the commands with a first-order lag. Enough to walk the TCU
through its phases and to exercise supervision, never to judge control quality.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import can

from tcu_service.calibration import NOMINAL
from hevcan.codec import CanCodec, E2ETransmitter
from hevcan.messages import GEAR_TARGET_HOLD
from tcu_service.types import InputValidity, TcuInputs

RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
VALID = InputValidity(valid=True, ever_valid=True, stale_s=0.0)


def valid_inputs(**kw) -> TcuInputs:
    """``TcuInputs`` with every message valid and a car cruising in 1st at ≈ 21 km/h."""
    cal = NOMINAL
    v = kw.pop("vehicle_speed_m_s", 21.0 / 3.6)
    w_w = v / cal.wheel_radius_m
    gear1 = kw.pop("gear", 1)
    base = dict(
        target_gear=gear1, driver_torque_nm=100.0,
        engine_speed_rad_s=w_w * cal.overall_ratio(gear1), engine_torque_nm=70.0,
        motor_speed_rad_s=w_w * cal.overall_ratio(gear1), motor_torque_nm=30.0, motor_torque_limit_nm=170.0,
        wheel_speed_rad_s=w_w, vehicle_speed_m_s=v,
        clutch1_position_mm=8.0 if gear1 % 2 else 0.0, clutch2_position_mm=0.0 if gear1 % 2 else 8.0,
        shaft1_speed_rad_s=w_w * cal.overall_ratio(gear1 if gear1 % 2 else gear1 - 1 or 1),
        shaft2_speed_rad_s=w_w * cal.overall_ratio(gear1 + 1 if gear1 % 2 else gear1),
        shaft1_gear=gear1 if gear1 % 2 else 0, shaft2_gear=0 if gear1 % 2 else gear1,
        hcu_validity=VALID, engine_validity=VALID, motor_validity=VALID, wheels_validity=VALID,
        clutch_validity=VALID, shafts_validity=VALID,
    )
    base.update(kw)
    return TcuInputs(**base)


@dataclass
class KinematicCar:
    """State of the fake car in CAN-friendly units; ``frames()`` encodes one cycle of sensor frames."""

    codec: CanCodec
    speed_kmh: float = 21.0
    target_gear: int = 1
    driver_torque_nm: float = 100.0
    engine_torque_nm: float = 70.0
    motor_torque_nm: float = 30.0
    motor_limit_nm: float = 170.0
    shaft1_gear: int = 1
    shaft2_gear: int = 0
    clutch1_mm: float = 8.0
    clutch2_mm: float = 0.0
    engine_gear: int = 1  # gear whose shaft the engine turns with
    engine_slip_rad_s: float | None = None  # inertia phase: engine = on-coming shaft + this slip
    sync_delay_s: float = 0.05
    tx: E2ETransmitter = field(init=False)
    _sync_pending: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.tx = E2ETransmitter(self.codec)

    # -- react to TCU commands (very roughly)
    def apply(self, out, t_s: float, dt: float = 0.01) -> None:
        if out is None:
            return
        a = 1.0 - math.exp(-dt / 0.025)
        self.clutch1_mm += a * (out.clutch1_target_mm - self.clutch1_mm)
        self.clutch2_mm += a * (out.clutch2_target_mm - self.clutch2_mm)
        for shaft, tgt in ((1, out.shaft1_gear_target), (2, out.shaft2_gear_target)):
            cur = self.shaft1_gear if shaft == 1 else self.shaft2_gear
            if tgt != cur:
                t0 = self._sync_pending.setdefault(shaft, (tgt, t_s))
                if t0[0] != tgt:
                    self._sync_pending[shaft] = (tgt, t_s)
                elif t_s - t0[1] >= self.sync_delay_s:
                    setattr(self, f"shaft{shaft}_gear", tgt)
                    self._sync_pending.pop(shaft, None)
            else:
                self._sync_pending.pop(shaft, None)
        if out.torque_intervention:
            self.motor_torque_nm = out.motor_torque_request_nm
        if out.phase.name == "INERTIA_PHASE":  # perfect slip tracking
            self.engine_gear = out.target_gear
            self.engine_slip_rad_s = out.slip_reference_rad_s
        elif out.phase.name in ("LOCKUP", "FIXED_GEAR") and out.current_gear:
            self.engine_gear = out.current_gear
            self.engine_slip_rad_s = None

    def speeds_rpm(self) -> dict[str, float]:
        cal = NOMINAL
        w_w = self.speed_kmh / 3.6 / cal.wheel_radius_m
        s1 = w_w * cal.overall_ratio(self.shaft1_gear) if self.shaft1_gear else 0.0
        s2 = w_w * cal.overall_ratio(self.shaft2_gear) if self.shaft2_gear else 0.0
        eng = w_w * cal.overall_ratio(self.engine_gear) + (self.engine_slip_rad_s or 0.0)
        return {"engine": eng * RAD_S_TO_RPM, "s1": s1 * RAD_S_TO_RPM, "s2": s2 * RAD_S_TO_RPM}

    def values(self) -> dict[str, dict[str, float]]:
        sp = self.speeds_rpm()
        return {
            "HCU_Request": {"TargetGear": self.target_gear, "DriverTorqueDemand": self.driver_torque_nm,
                            "InertiaPhaseTimeTarget": 400},
            "EMS_Engine": {"EngineSpeed": sp["engine"], "EngineTorqueActual": self.engine_torque_nm},
            "MCU_Motor": {"MotorSpeed": sp["engine"], "MotorTorqueActual": self.motor_torque_nm,
                          "MotorTorqueLimit": self.motor_limit_nm},
            "ESC_WheelSpeeds": {k: self.speed_kmh for k in ("WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR")},
            "CAS_Clutch": {"Clutch1Position": min(max(self.clutch1_mm, 0.0), 15.0),
                           "Clutch2Position": min(max(self.clutch2_mm, 0.0), 15.0),
                           "Clutch1Fault": 0, "Clutch2Fault": 0},
            "TSS_Shafts": {"InputShaft1Speed": sp["s1"], "InputShaft2Speed": sp["s2"],
                           "Shaft1Gear": self.shaft1_gear, "Shaft2Gear": self.shaft2_gear},
        }

    def frames(self, t_s: float = 0.0, skip: frozenset[str] = frozenset()) -> list[can.Message]:
        return [self.tx.frame(name, vals, t_s) for name, vals in self.values().items() if name not in skip]


def corrupt_crc(msg: can.Message) -> can.Message:
    data = bytearray(msg.data)
    data[0] ^= 0xFF
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False, dlc=msg.dlc,
                       timestamp=msg.timestamp)


def decode_frames(codec: CanCodec, frames) -> dict[str, dict[str, float]]:
    out = {}
    for f in frames:
        spec = codec.spec_by_id(f.arbitration_id)
        if spec is not None:
            out[spec.name] = codec.decode(f.arbitration_id, f.data)
    return out


# ------------------------------------------------------------------------------ on a real bus
class DecodedTcu:
    """The TCU's last received outputs, decoded from its frames (attribute names of TcuOutputs)."""

    def __init__(self) -> None:
        from tcu_service.types import ShiftPhase

        self.phase = ShiftPhase.FIXED_GEAR
        self.current_gear = 0
        self.target_gear = 0
        self.clutch1_target_mm = 0.0
        self.clutch2_target_mm = 0.0
        self.shaft1_gear_target = 0
        self.shaft2_gear_target = 0
        self.motor_torque_request_nm = 0.0
        self.torque_intervention = False
        self.slip_reference_rad_s = 0.0
        self.status: dict[str, float] = {}

    def update(self, name: str, v: dict[str, float]) -> None:
        from tcu_service.types import ShiftPhase

        if name == "TCU_Status":
            self.status = v
            self.phase = ShiftPhase(int(v["ShiftPhase"]))
            self.current_gear = int(v["CurrentGear"])
            self.target_gear = int(v["TargetGear"])
        elif name == "TCU_ClutchCmd":
            self.clutch1_target_mm = v["Clutch1PositionTarget"]
            self.clutch2_target_mm = v["Clutch2PositionTarget"]
        elif name == "TCU_GearCmd":  # GEAR_TARGET_HOLD (7): no request, keep the present target
            if int(v["Shaft1GearTarget"]) != GEAR_TARGET_HOLD:
                self.shaft1_gear_target = int(v["Shaft1GearTarget"])
            if int(v["Shaft2GearTarget"]) != GEAR_TARGET_HOLD:
                self.shaft2_gear_target = int(v["Shaft2GearTarget"])
        elif name == "TCU_MotorTorqueReq":
            self.motor_torque_request_nm = v["MotorTorqueRequest"]
            self.torque_intervention = bool(v["TorqueInterventionActive"])
        elif name == "TCU_ControlDebug":
            self.slip_reference_rad_s = v["SlipSpeedReference"]


class CarOnBus:
    """Runs a :class:`KinematicCar` on its own bus object: sends its six sensor frames every
    10 ms (absolute deadlines), reacts to the TCU's decoded commands and records every TCU frame
    as ``(t_s, name, values)`` with loop-clock receive times. Fault hooks: ``skip`` (names not
    sent), ``corrupt`` (names whose next frame gets a bad CRC)."""

    def __init__(self, bus, codec: CanCodec, car: KinematicCar | None = None) -> None:
        self.bus = bus
        self.codec = codec
        self.car = car or KinematicCar(codec)
        self.tcu = DecodedTcu()
        self.records: list[tuple[float, str, dict[str, float]]] = []
        self.sent: dict[str, list[float]] = {}
        self.skip: set[str] = set()
        self.corrupt: set[str] = set()
        self.t0 = 0.0
        self.wall0 = 0.0
        self._stop = False

    def now(self) -> float:
        """Time since start on the wall clock (the clock of the virtual bus timestamps)."""
        return time.time() - self.wall0

    def statuses(self, since: float = 0.0):
        return [(t, v) for t, n, v in self.records if n == "TCU_Status" and t >= since]

    def _drain(self) -> None:
        t = self.now()
        while True:
            m = self.bus.recv(timeout=0)
            if m is None:
                return
            spec = self.codec.spec_by_id(m.arbitration_id)
            if spec is None or "TCU" not in spec.senders:
                continue
            v = self.codec.decode(m.arbitration_id, m.data)
            # virtual bus: the timestamp is the wall time of send(); on our loop clock:
            t_sent = m.timestamp - self.wall0 if m.timestamp else t
            self.records.append((t_sent, spec.name, v))
            self.tcu.update(spec.name, v)

    async def run(self, phase_s: float = 0.003) -> None:
        import asyncio

        loop = asyncio.get_running_loop()
        self.t0 = loop.time()
        self.wall0 = time.time() - (loop.time() - self.t0)
        k = 0
        while not self._stop:
            deadline = self.t0 + k * 0.01 + phase_s
            await asyncio.sleep(max(0.0, deadline - loop.time()))
            self._drain()
            t = self.now()
            self.car.apply(self.tcu, t)
            for f in self.car.frames(t):
                name = self.codec.spec_by_id(f.arbitration_id).name
                if name in self.skip:
                    continue
                if name in self.corrupt:
                    self.corrupt.discard(name)
                    f = corrupt_crc(f)
                self.bus.send(f)
                self.sent.setdefault(name, []).append(time.time() - self.wall0)
            k += 1

    def stop(self) -> None:
        self._stop = True

    async def wait_for(self, predicate, timeout: float, what: str = "condition") -> float:
        """Poll ``predicate()`` every 2 ms (bounded by ``timeout``); returns the time it held."""
        import asyncio

        async def _poll():
            while not predicate():
                await asyncio.sleep(0.002)
            return self.now()

        try:
            return await asyncio.wait_for(_poll(), timeout)
        except asyncio.TimeoutError:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}; last TCU status "
                                 f"{self.tcu.status}") from None
