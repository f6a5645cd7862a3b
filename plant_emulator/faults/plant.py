"""Plant-level fault kinds: they change the physics or the sensors through the plant's public
fault hooks (:class:`~plant_emulator.faults.base.PlantFaultHooks`) when their window opens
(``start``) and undo it when it closes (``end``)."""

from __future__ import annotations

from typing import ClassVar

from .base import (
    _REQUIRED,
    CLUTCH_TARGETS,
    TARGET_CLUTCH,
    TARGET_SENSOR,
    Fault,
    FaultContext,
    FaultError,
    ParamSpec,
    PlantFaultHooks,
    PlantFaultKind,
    register,
)


@register("sensor_stuck")
class SensorStuckFault(PlantFaultKind):
    description = "a sensor reading (SensorReadings field) freezes at value, default its current reading"
    target_type = TARGET_SENSOR
    params: ClassVar[ParamSpec] = {"value": (float, None)}

    def start(self, plant: PlantFaultHooks, t_s: float) -> None:
        plant.set_sensor_fault(self.fault.target, "stuck", self.p["value"])

    def end(self, plant: PlantFaultHooks, t_s: float) -> None:
        plant.clear_sensor_fault(self.fault.target)


@register("sensor_offset")
class SensorOffsetFault(PlantFaultKind):
    description = "a sensor reading (CAN units) is offset by value"
    target_type = TARGET_SENSOR
    params: ClassVar[ParamSpec] = {"value": (float, _REQUIRED)}

    def start(self, plant: PlantFaultHooks, t_s: float) -> None:
        plant.set_sensor_fault(self.fault.target, "offset", self.p["value"])

    def end(self, plant: PlantFaultHooks, t_s: float) -> None:
        plant.clear_sensor_fault(self.fault.target)


@register("friction_step")
class FrictionStepFault(PlantFaultKind):
    description = "the true friction coefficient of the clutch(es) is multiplied by scale"
    target_type = TARGET_CLUTCH
    params: ClassVar[ParamSpec] = {"scale": (float, _REQUIRED)}

    def __init__(self, fault: Fault, ctx: FaultContext) -> None:
        super().__init__(fault, ctx)
        if not self.p["scale"] >= 0:
            raise FaultError("fault 'friction_step': scale must be ≥ 0")

    def start(self, plant: PlantFaultHooks, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            plant.set_friction_scale(c, self.p["scale"])

    def end(self, plant: PlantFaultHooks, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            plant.set_friction_scale(c, 1.0)


@register("actuator_fault")
class ActuatorFault(PlantFaultKind):
    description = "the clutch actuator sticks at stuck_at_mm (default: where it is) and flags a fault"
    target_type = TARGET_CLUTCH
    params: ClassVar[ParamSpec] = {"stuck_at_mm": (float, None)}

    def start(self, plant: PlantFaultHooks, t_s: float) -> None:
        truth = plant.truth()
        for c in CLUTCH_TARGETS[self.fault.target]:
            pos = self.p["stuck_at_mm"]
            if pos is None:
                pos = truth.clutch1_position_mm if c == 1 else truth.clutch2_position_mm
            plant.set_actuator_fault(c, pos)

    def end(self, plant: PlantFaultHooks, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            plant.set_actuator_fault(c, None)



@register("clutch_jam")
class ClutchJamFault(PlantFaultKind):
    description = "the clutch actuator jams where it is, without the CAS fault flag (silent stuck; rate limit 0)"
    target_type = TARGET_CLUTCH

    def start(self, plant: PlantFaultHooks, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            plant.set_actuator_jam(c, True)

    def end(self, plant: PlantFaultHooks, t_s: float) -> None:
        for c in CLUTCH_TARGETS[self.fault.target]:
            plant.set_actuator_jam(c, False)
