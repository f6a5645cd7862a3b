"""Virtual ECUs of the rest-bus simulation: HCU, EMS, MCU, ESC, CAS, TSS (docs/DESIGN.md §4, §4.2).

Pure and clock-free (time is an argument). They turn the scenario and the TCU's commands (as
validated by :class:`hevcan.supervision.RxSupervisor`) into plant inputs, with their own
guards: a command is applied only while its message is E2E VALID; when valid commands stop,
the last valid command is held, and after :data:`COMMAND_TIMEOUT_S` the ECU falls back:

* MCU: ignores the torque intervention and follows the HCU's torque split;
* CAS: opens both clutches (dry DCT clutches are normally open), position target 0 mm;
* TSS: keeps the gears engaged when the fallback starts (no new synchronizer moves).

Before any valid command has been seen the same rule runs from the emulator's start: for the
first 100 ms the CAS and TSS hold the initial state, then the fallbacks apply.

The sending side (sensor values → frame values) is in :mod:`plant_emulator.plantcan`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from hevcan.fastinit import fast_init
from hevcan.supervision import MessageRxState, MessageStatus

from . import plantcan
from .scenario import Scenario

COMMAND_TIMEOUT_S = 0.100  # docs/DESIGN.md §4.2: fallback when valid commands stop for 100 ms
_INF = math.inf

#: What a command guard reads of a message's supervision: a snapshot (``MessageStatus``) or the
#: supervisor's live state (``MessageRxState``, what the emulator passes every cycle): ``valid``,
#: ``values`` and ``rx_time_s`` mean the same in both.
CommandStatus = MessageStatus | MessageRxState


class CommandGuard:
    """Tracks one TCU command message: valid → apply; invalid < timeout → hold; else fallback."""

    __slots__ = ("name", "timeout_s", "last_valid_s", "values", "fallback", "fallback_entries", "ever_valid",
                 "losses")

    def __init__(self, name: str, start_s: float = 0.0, timeout_s: float = COMMAND_TIMEOUT_S) -> None:
        self.name = name
        self.timeout_s = timeout_s
        self.last_valid_s = start_s  # receive time of the newest frame accepted while VALID
        self.values: Mapping[str, float] | None = None  # last valid command values
        self.fallback = False
        self.fallback_entries = 0
        self.ever_valid = False
        self.losses = 0  # fallback entries after a valid command had been seen (the TCU was lost)

    def update(self, status: CommandStatus, t_s: float) -> Mapping[str, float] | None:
        """Values to apply now, or ``None`` (no valid command yet / fallback active)."""
        if status.valid:
            self.values = status.values
            self.ever_valid = True
            if status.rx_time_s is not None:
                self.last_valid_s = status.rx_time_s
            self.fallback = False
            return self.values
        if t_s - self.last_valid_s >= self.timeout_s - 1e-9:
            if not self.fallback:
                self.fallback = True
                self.fallback_entries += 1
                if self.ever_valid:
                    self.losses += 1
            return None
        return self.values  # hold the last valid command (None before the first one)

    def next_change_s(self, status_valid: bool) -> float:
        """Earliest time the decision can change without a new frame or tick (∞ if none)."""
        if status_valid or self.fallback:
            return _INF
        return self.last_valid_s + self.timeout_s - 1e-9


@fast_init
@dataclass(frozen=True)
class HcuOutput:
    target_gear: int
    driver_demand_nm: float
    inertia_phase_time_ms: float
    engine_request_nm: float
    motor_split_nm: float


class Hcu:
    """Hybrid control unit: target gear and torque demand from the scenario; engine/motor split.

    Split: ``engine = clip(demand − motor_base, 0, T_e,max)``, motor the rest.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self._engine_max = scenario.plant.engine_torque_max_nm
        self._base = scenario.motor_base_torque_nm
        # the window [from, until) of times in which the output cannot change (see update)
        self._steady: tuple[Scenario, float, float] | None = None
        self.output = self.update(0.0)

    def split(self, demand_nm: float) -> tuple[float, float]:
        engine = min(max(demand_nm - self._base, 0.0), self._engine_max)
        return engine, demand_nm - engine

    def update(self, t_s: float) -> HcuOutput:
        sc = self.scenario
        steady = self._steady
        if steady is not None and steady[0] is sc and steady[1] <= t_s and t_s + 1e-9 < steady[2]:
            return self.output  # no event reached since the last evaluation, constant demand
        demand = sc.driver_demand_at(t_s)
        gear = sc.target_gear_at(t_s)
        out = getattr(self, "output", None)
        if out is None or out.driver_demand_nm != demand or out.target_gear != gear:
            engine, motor = self.split(demand)
            out = self.output = HcuOutput(gear, demand, sc.inertia_phase_time_ms, engine, motor)
        # Scenario.target_gear_at takes the leading events with t + 1e-9 ≥ t_event; from t_s on
        # that prefix only grows (float addition is monotonic), first when the next event is
        # reached: until then, with a constant demand (no profile), the output stays this one
        self._steady = None
        if not sc.driver_demand_scale:
            events = sc.events
            n = 0
            while n < len(events) and t_s + 1e-9 >= events[n].t_s:
                n += 1
            self._steady = (sc, t_s, events[n].t_s if n < len(events) else math.inf)
        return out

    def frame_values(self) -> dict[str, float]:
        o = self.output
        return plantcan.create_hcu_request(o.target_gear, o.driver_demand_nm, o.inertia_phase_time_ms)

    def frame_args(self) -> tuple[int, float, float]:
        """:func:`plantcan.create_hcu_request`'s arguments for :meth:`frame_values`."""
        o = self.output
        return o.target_gear, o.driver_demand_nm, o.inertia_phase_time_ms


class Ems:
    """Engine management: follows the HCU's engine torque request (lag/limit are in the plant),
    with a rev limiter fed by its own 10 ms engine-speed measurement (linear torque cut over
    ``band_rpm`` below ``rev_limit_rpm``), so a free-revving engine (clutches open) stays sane."""

    def __init__(self, rev_limit_rpm: float = 6000.0, band_rpm: float = 250.0, engine_speed_rpm: float = 0.0) -> None:
        self.rev_limit_rpm = rev_limit_rpm
        self.band_rpm = band_rpm
        self.engine_speed_rpm = engine_speed_rpm
        self.request_nm = 0.0

    def measure(self, engine_speed_rpm: float) -> None:
        self.engine_speed_rpm = engine_speed_rpm

    def update(self, hcu: HcuOutput) -> float:
        req = hcu.engine_request_nm
        over = self.engine_speed_rpm - (self.rev_limit_rpm - self.band_rpm)
        if over > 0.0 and req > 0.0:
            req *= max(0.0, 1.0 - over / self.band_rpm)
        self.request_nm = req
        return req


class Mcu:
    """Motor control unit: TCU intervention while valid and active, otherwise the HCU split."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.guard = CommandGuard(plantcan.TCU_MOTOR_TORQUE_REQ, start_s)
        self.command: plantcan.MotorTorqueCommand | None = None
        self.request_nm = 0.0
        self.intervention = False
        self._parsed: tuple[Mapping[str, float], plantcan.MotorTorqueCommand] | None = None  # (values, command)

    def update_command(self, status: CommandStatus, t_s: float) -> None:
        """Re-evaluate the TCU command (on a new frame, a supervision tick or a timeout)."""
        values = self.guard.update(status, t_s)
        if values is None:
            self.command = None
            return
        parsed = self._parsed
        if parsed is None or parsed[0] is not values:  # a newly received frame's values
            parsed = self._parsed = (values, plantcan.parse_tcu_motor_torque_req(values))
        self.command = parsed[1]

    def request(self, hcu: HcuOutput) -> float:
        cmd = self.command
        if cmd is not None and cmd.intervention_active:
            self.intervention = True
            self.request_nm = cmd.motor_torque_nm
        else:
            self.intervention = False
            self.request_nm = hcu.motor_split_nm
        return self.request_nm

    def update(self, status: CommandStatus, hcu: HcuOutput, t_s: float) -> float:
        self.update_command(status, t_s)
        return self.request(hcu)


class Cas:
    """Clutch actuation system: position targets from the TCU; opens both clutches on loss."""

    def __init__(self, initial_mm: tuple[float, float], start_s: float = 0.0) -> None:
        self.guard = CommandGuard(plantcan.TCU_CLUTCH_CMD, start_s)
        self.initial_mm = initial_mm
        self.targets_mm = initial_mm
        self._parsed: tuple[Mapping[str, float], tuple[float, float]] | None = None  # (values, targets)

    def update(self, status: CommandStatus, t_s: float) -> tuple[float, float]:
        values = self.guard.update(status, t_s)
        if values is not None:
            parsed = self._parsed
            if parsed is None or parsed[0] is not values:  # a newly received frame's values
                cmd = plantcan.parse_tcu_clutch_cmd(values)
                parsed = self._parsed = (values, (cmd.clutch1_position_mm, cmd.clutch2_position_mm))
            self.targets_mm = parsed[1]
        elif self.guard.fallback:
            self.targets_mm = (0.0, 0.0)
        else:
            self.targets_mm = self.initial_mm  # start-up, no command yet
        return self.targets_mm


class Tss:
    """Transmission sensors + synchronizer drive: gear targets from the TCU; keeps the current
    engagement when commands are missing."""

    def __init__(self, initial_gears: tuple[int, int], start_s: float = 0.0) -> None:
        self.guard = CommandGuard(plantcan.TCU_GEAR_CMD, start_s)
        self.targets = initial_gears
        self._was_fallback = False
        self._parsed: tuple[Mapping[str, float], plantcan.GearCommand] | None = None  # (values, command)

    def update(self, status: CommandStatus, engaged: Callable[[], tuple[int, int]], t_s: float) -> tuple[int, int]:
        """``engaged()`` gives the gears engaged now (read only when the fallback starts)."""
        values = self.guard.update(status, t_s)
        if values is not None:
            parsed = self._parsed
            if parsed is None or parsed[0] is not values:  # a newly received frame's values
                parsed = self._parsed = (values, plantcan.parse_tcu_gear_cmd(values))
            cmd = parsed[1]
            if cmd.shaft1_gear == plantcan.GEAR_TARGET_HOLD or cmd.shaft2_gear == plantcan.GEAR_TARGET_HOLD:
                now = engaged()  # HOLD: no request, keep the present engagement of that shaft
                self.targets = (now[0] if cmd.shaft1_gear == plantcan.GEAR_TARGET_HOLD else cmd.shaft1_gear,
                                now[1] if cmd.shaft2_gear == plantcan.GEAR_TARGET_HOLD else cmd.shaft2_gear)
            else:
                self.targets = (cmd.shaft1_gear, cmd.shaft2_gear)
        elif self.guard.fallback and not self._was_fallback:
            self.targets = engaged()  # freeze what is engaged now
        self._was_fallback = self.guard.fallback
        return self.targets


class Esc:
    """Electronic stability control: wheel speeds only (sent by the emulator from sensors)."""


def initial_plant_torques(scenario: Scenario) -> tuple[float, float]:
    """Engine and motor torque at t = 0 (the HCU split of the initial demand)."""
    return Hcu(scenario).split(scenario.driver_demand_at(0.0))
