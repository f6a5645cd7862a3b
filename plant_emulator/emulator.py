"""The plant emulator as a bus node (docs/ARCHITECTURE.md "Node protocol").

``Emulator`` owns no bus and no clock: ``on_message(msg, t_s)`` takes a frame received at
``t_s``; ``step(t_s)`` is called once per millisecond and

1. ticks the command supervision every 10 ms (AUTOSAR E2E_SM NONEWDATA for missing frames),
2. lets the virtual ECUs decide the plant inputs (HCU scenario demand and split, MCU/CAS/TSS
   commands while valid, fallbacks after 100 ms without valid commands),
3. opens/closes plant fault windows and advances the plant exactly 1 ms,
4. encodes (E2E) every message whose DBC cycle (``GenMsgCycleTime``) and phase
   (``GenMsgStartDelayTime``) fall on this millisecond — ``t_ms ≥ delay`` and
   ``(t_ms − delay) mod cycle = 0`` — passes them through the bus-layer faults and returns them.

Same scenario and seed → the same frames, byte for byte.

Start-up hold (``holding=True``, used by ``plant-emulator run --wait-tcu``): the scenario clock is
held at 0 — the driveline is not advanced (speeds, gears, lock states), the scenario's events and
faults do not run, the car stays in its initial state — while the supervision runs and every
cyclic frame is sent, until :meth:`release` (the service calls it once the TCU's command frames are
VALID). The actuators are ECU hardware, not scenario: while held, the CAS clutch actuators and the
MCU follow every *valid* TCU command as they would at any other time (no fallback: before the first
valid command they keep the initial positions), so what the CAS reports is what it was told — the
TCU's clutch-tracking monitor (docs/DESIGN.md §4.2) checks exactly that and must not see a frozen
actuator that the car would not have. From the release on the scenario time is the bus time minus
the release time; the frames keep their cycle and counters.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from hevcan.codec import CanCodec, E2ETransmitter
from hevcan.fastinit import fast_init
from hevcan.supervision import FrameVerdict, RxSupervisor

from . import plantcan
from .driveline import InitialState, Plant, PlantInputs, PlantTruth
from .ecus import Cas, Ems, Hcu, Mcu, Tss
from .faults import FaultSchedule, TxFrame
from .scenario import Scenario

SUPERVISION_CYCLE_MS = 10
_NAN = math.nan
_OK = FrameVerdict.OK


@fast_init
@dataclass(frozen=True)
class ReceivedCommands:
    """The TCU frames as last received with a correct E2E check (SI units; NaN / None if never)."""

    motor_torque_cmd_nm: float = _NAN
    torque_intervention_active: bool = False
    clutch1_position_cmd_mm: float = _NAN
    clutch2_position_cmd_mm: float = _NAN
    shaft1_gear_target: int | None = None
    shaft2_gear_target: int | None = None
    shift_phase: str = "NONE"
    current_gear: int | None = None
    target_gear: int | None = None
    slip_speed_estimate_rad_s: float = _NAN
    slip_ref_rad_s: float = _NAN
    output_torque_est_nm: float = _NAN
    output_torque_ref_nm: float = _NAN


@dataclass
class EmulatorCounters:
    frames_sent: dict[str, int] = field(default_factory=dict)
    frames_received: int = 0  # from other nodes (echoes of our own frames not counted)
    echoes: int = 0  # our own frames looped back by the bus (udp_multicast)
    commands_rejected: int = 0  # TCU frames failing E2E / length / range / sequence
    intrusions: int = 0  # one of our IDs sent by someone else
    format_errors: int = 0  # FD/extended/remote/error frames: not the DBC message of their ID
    fallbacks_active: dict[str, bool] = field(default_factory=dict)
    fallback_entries: dict[str, int] = field(default_factory=dict)
    fault_frames: dict[str, int] = field(default_factory=dict)


class Emulator:
    """Rest-bus simulation of every ECU but the TCU, plus the driveline (1 ms steps)."""

    def __init__(
        self,
        scenario: Scenario,
        codec: CanCodec | None = None,
        *,
        plant_factory: Callable[..., Any] | None = None,
    ) -> None:
        self.scenario = scenario
        self.codec = codec if codec is not None else CanCodec()
        self.tx = E2ETransmitter(self.codec)
        self._saturate = plantcan.Saturator(self.codec)
        self._phase_names = plantcan.shift_phase_names(self.codec)
        own_ids = [self.codec.spec(n).frame_id for n in plantcan.TX_MESSAGES]
        self.rx = RxSupervisor(self.codec, plantcan.RX_MESSAGES, own_ids)
        self._cmd_ids = frozenset(self.codec.spec(n).frame_id for n in plantcan.COMMAND_MESSAGES)
        self._name_by_id = {s.frame_id: s.name for s in self.codec.specs}

        hcu = Hcu(scenario)
        engine0, motor0 = hcu.split(scenario.driver_demand_at(0.0))
        initial = InitialState(
            gear=scenario.initial_gear or 1,
            vehicle_speed_kmh=scenario.start_speed_kmh(),
            engine_torque_nm=engine0,
            motor_torque_nm=motor0,
            coast=scenario.coast,
        )
        factory = plant_factory if plant_factory is not None else Plant
        self.plant = factory(scenario.plant, initial, scenario.seed)
        truth0 = self.plant.truth()
        self.hcu = hcu
        self.ems = Ems(engine_speed_rpm=truth0.engine_speed_rad_s * 30.0 / math.pi)
        self.mcu = Mcu()
        self.cas = Cas((truth0.clutch1_position_mm, truth0.clutch2_position_mm))
        self.tss = Tss((truth0.shaft1_gear, truth0.shaft2_gear))
        self.faults = FaultSchedule(scenario.faults, self.codec)
        self._has_faults = bool(self.faults)  # the schedule's kinds are fixed when it is built

        builders: dict[str, Callable[[], dict[str, float]]] = {
            plantcan.HCU_REQUEST: self.hcu.frame_values,
            plantcan.EMS_ENGINE: self._ems_values,
            plantcan.MCU_MOTOR: lambda: plantcan.create_mcu_motor(self._sensors()),
            plantcan.ESC_WHEEL_SPEEDS: lambda: plantcan.create_esc_wheel_speeds(self._sensors()),
            plantcan.CAS_CLUTCH: lambda: plantcan.create_cas_clutch(self._sensors()),
            plantcan.TSS_SHAFTS: lambda: plantcan.create_tss_shafts(self._sensors()),
            plantcan.PLANT_TRUTH: lambda: plantcan.create_plant_truth(self.plant.truth()),
        }
        # builders written out with the saturation (one generated function per message, no
        # intermediate dict or record): the HCU request, the plant's four truth values without
        # the whole snapshot, and the sensor frames from only the 2-4 of the 17 readings they
        # carry (without sensor noise a reading is a function of the plant state alone, so each
        # frame reads its own)
        sat = self._saturate
        builders[plantcan.HCU_REQUEST] = sat.builder(plantcan.HCU_REQUEST, plantcan.HCU_REQUEST_SIGNALS,
                                                     self.hcu.frame_args)
        saturated = {plantcan.HCU_REQUEST}
        if hasattr(self.plant, "truth_frame_values"):
            builders[plantcan.PLANT_TRUTH] = sat.builder(plantcan.PLANT_TRUTH, plantcan.PLANT_TRUTH_SIGNALS,
                                                         self.plant.truth_frame_values)
            saturated.add(plantcan.PLANT_TRUTH)
        reader = getattr(self.plant, "sensor_reader", None)
        if reader is not None:
            for name, items in plantcan.SENSOR_FRAMES.items():
                read = reader(tuple(field for _signal, field, _as_int in items))
                if read is None:  # noisy sensors: the builders above (one measurement per millisecond)
                    break
                tap = self.ems.measure if name == plantcan.EMS_ENGINE else None
                builders[name] = sat.sensor_builder(name, read, tap)
                saturated.add(name)
        self._schedule = []
        for name in plantcan.TX_MESSAGES:
            spec = self.codec.spec(name)
            cycle_ms = max(1, round(spec.cycle_time_s * 1000))
            delay_ms = round(spec.start_delay_s * 1000)
            self._schedule.append((name, spec, cycle_ms, delay_ms, builders[name], name in saturated))
        # due table over the common period of all cycles: only candidates are checked per ms
        self._period = math.lcm(*(e[2] for e in self._schedule))
        self._due = [
            [e for e in self._schedule if (k - e[3]) % e[2] == 0] for k in range(self._period)
        ]
        self._counters = EmulatorCounters(frames_sent={n: 0 for n in plantcan.TX_MESSAGES})
        self._sensor_cache = None
        self._last_tick_ms: int | None = None
        self.time_s = 0.0
        self.steps = 0
        self.inputs: PlantInputs | None = None
        self._cmd_dirty = True
        self._cmd_recheck_s = 0.0
        self._commands: ReceivedCommands | None = None

        self.holding = False  # start-up hold: scenario clock at 0 until release()
        self.scenario_start_s = 0.0  # bus time at which the scenario time is 0
        self.safe_state_seen_s: float | None = None  # first TCU_Status with SHIFT_PHASE SAFE_STATE
        self._status_id = self.codec.spec(plantcan.TCU_STATUS).frame_id
        #: the supervisor's live states of the TCU messages (read every cycle)
        self._rx_states = tuple(self.rx.rx_state(n) for n in (
            plantcan.TCU_MOTOR_TORQUE_REQ, plantcan.TCU_CLUTCH_CMD, plantcan.TCU_GEAR_CMD, plantcan.TCU_STATUS,
            plantcan.TCU_CONTROL_DEBUG))

    # ------------------------------------------------------------------ start-up hold
    def tcu_commands_valid(self) -> bool:
        """All TCU command messages are E2E VALID with values (the TCU is there)."""
        return all(self.rx.status(n).valid for n in plantcan.COMMAND_MESSAGES)

    def release(self, t_s: float) -> None:
        """End the start-up hold: bus time ``t_s`` becomes scenario time 0. The command guards
        start their 100 ms rule here, as they would have at a start without hold."""
        self.holding = False
        self.scenario_start_s = t_s
        for guard in (self.mcu.guard, self.cas.guard, self.tss.guard):
            guard.last_valid_s = max(guard.last_valid_s, t_s)
        self._cmd_dirty = True

    # ------------------------------------------------------------------ node protocol
    def on_message(self, msg: can.Message, t_s: float) -> FrameVerdict:
        """A frame received from the bus at ``t_s`` (TCU commands go through E2E supervision)."""
        verdict = self.rx.on_message(msg, t_s)
        self._commands = None  # a received frame may change what last_commands reports
        if msg.arbitration_id in self._cmd_ids:
            self._cmd_dirty = True
        elif (msg.arbitration_id == self._status_id and verdict is _OK
              and self.safe_state_seen_s is None and not self.holding):
            values = self.rx.rx_state(plantcan.TCU_STATUS).values
            if values is not None and plantcan.tcu_status_safe_state(values, self._phase_names):
                self.safe_state_seen_s = t_s - self.scenario_start_s
        c = self._counters
        if verdict is _OK:  # the common case
            c.frames_received += 1
            return verdict
        if verdict is FrameVerdict.ECHO:
            c.echoes += 1
            return verdict
        c.frames_received += 1
        if verdict is FrameVerdict.WRONG_FORMAT:
            c.format_errors += 1
        elif verdict is FrameVerdict.INTRUSION:
            c.intrusions += 1
        elif verdict not in (FrameVerdict.OK, FrameVerdict.UNKNOWN_ID, FrameVerdict.ECHO):
            c.commands_rejected += 1
        return verdict

    def step(self, t_s: float) -> list[can.Message]:
        """Advance the plant 1 ms from bus time ``t_s``; return the frames due in this millisecond.

        While :attr:`holding`, the supervision runs, the actuators follow valid commands and the
        frames are sent (driveline, scenario and faults wait at scenario time 0)."""
        k = round(t_s * 1000.0)  # (an int: round() of a float without ndigits)
        rx = self.rx
        if k % SUPERVISION_CYCLE_MS == 0 and k != self._last_tick_ms:
            rx.tick(t_s)
            self._last_tick_ms = k
            self._cmd_dirty = True
        if self.holding:
            self._hold_actuators(t_s)
            return self._hold_frames(k, t_s)
        ts = t_s - self.scenario_start_s  # scenario time (= t_s unless there was a start-up hold)
        self.time_s = ts
        if self._cmd_dirty or t_s >= self._cmd_recheck_s:
            self._update_commands(t_s)
        hcu = self.hcu.update(ts)
        engine = self.ems.update(hcu)
        motor = self.mcu.request(hcu)
        c1, c2 = self.cas.targets_mm
        g1, g2 = self.tss.targets
        faults = self.faults
        has_faults = self._has_faults
        if has_faults:
            faults.update_plant(self.plant, ts)
        u = self.inputs
        if u is None or u.engine_torque_request_nm != engine or u.motor_torque_request_nm != motor \
                or u.clutch1_position_cmd_mm != c1 or u.clutch2_position_cmd_mm != c2 \
                or u.shaft1_gear_target != g1 or u.shaft2_gear_target != g2:
            self.inputs = u = PlantInputs(engine, motor, c1, c2, g1, g2)
        self.plant.step(ts, u)
        self.steps += 1
        self._sensor_cache = None

        due = self._due[k % self._period]
        if not due and not has_faults:  # (a bus fault may send frames in any millisecond)
            return []
        tx = self.tx
        saturate = self._saturate
        out: list[can.Message] = []
        sent = self._counters.frames_sent
        if not has_faults:
            note_sent = rx.note_sent
            for name, _spec, cycle_ms, delay_ms, build, clipped in due:
                if k < delay_ms or (k - delay_ms) % cycle_ms:
                    continue
                msg = tx.frame(name, build() if clipped else saturate(name, build()), t_s)
                note_sent(msg.arbitration_id, msg.data, t_s)
                sent[name] = sent.get(name, 0) + 1
                out.append(msg)
            return out
        pending: list[TxFrame] = []
        for name, spec, cycle_ms, delay_ms, build, clipped in due:
            if k < delay_ms or (k - delay_ms) % cycle_ms:
                continue
            values = build() if clipped else saturate(name, build())
            counter = tx.next_counter(name)
            pending.append(TxFrame(name, spec, values, counter, tx.frame(name, values, t_s)))
        for fr in faults.process(pending, ts):
            faults.note_sent(fr)
            out.append(fr.msg)
        self._counters.fault_frames = dict(faults.applied)
        names = self._name_by_id
        for msg in out:
            rx.note_sent(msg.arbitration_id, msg.data, t_s)
            sent_name = names.get(msg.arbitration_id)
            if sent_name is not None:
                sent[sent_name] = sent.get(sent_name, 0) + 1
        return out

    def _hold_actuators(self, t_s: float) -> None:
        """While held: the CAS and the MCU take every valid TCU command (a missing one keeps the
        last, no fallback starts), and only the actuators move one step (see the module docstring)."""
        rx = self.rx
        st_c = rx.status(plantcan.TCU_CLUTCH_CMD)
        if st_c.valid:
            self.cas.update(st_c, t_s)
        st_m = rx.status(plantcan.TCU_MOTOR_TORQUE_REQ)
        if st_m.valid:
            self.mcu.update_command(st_m, t_s)
        hcu = self.hcu.update(0.0)
        c1, c2 = self.cas.targets_mm
        g1, g2 = self.tss.targets
        u = PlantInputs(self.ems.update(hcu), self.mcu.request(hcu), c1, c2, g1, g2)
        self.plant.step_actuators(u)
        self._sensor_cache = None

    def _hold_frames(self, k: int, t_s: float) -> list[can.Message]:
        """The frames due at bus millisecond ``k`` while held: the initial driveline state and the
        actuators where they are, no faults."""
        out: list[can.Message] = []
        sent = self._counters.frames_sent
        for name, _spec, cycle_ms, delay_ms, build, clipped in self._due[k % self._period]:
            if k < delay_ms or (k - delay_ms) % cycle_ms:
                continue
            msg = self.tx.frame(name, build() if clipped else self._saturate(name, build()), t_s)
            self.rx.note_sent(msg.arbitration_id, msg.data, t_s)
            sent[name] = sent.get(name, 0) + 1
            out.append(msg)
        return out

    def _update_commands(self, t_s: float) -> None:
        # the live supervision state, read now (the guards read valid / values / rx_time_s)
        st_m, st_c, st_g = self._rx_states[:3]
        self.mcu.update_command(st_m, t_s)
        self.cas.update(st_c, t_s)
        self.tss.update(st_g, self._engaged_gears, t_s)
        self._cmd_dirty = False
        self._cmd_recheck_s = min(
            self.mcu.guard.next_change_s(st_m.valid),
            self.cas.guard.next_change_s(st_c.valid),
            self.tss.guard.next_change_s(st_g.valid),
        )

    def _ems_values(self) -> dict[str, float]:
        s = self._sensors()
        self.ems.measure(s.engine_speed_rpm)
        return plantcan.create_ems_engine(s)

    def _engaged_gears(self) -> tuple[int, int]:
        truth = self.plant.truth()
        return truth.shaft1_gear, truth.shaft2_gear

    def _sensors(self):
        s = self._sensor_cache
        if s is None:
            s = self._sensor_cache = self.plant.sensors()
        return s

    # ------------------------------------------------------------------ read side
    @property
    def truth(self) -> PlantTruth:
        return self.plant.truth()

    @property
    def last_commands(self) -> ReceivedCommands:
        """The TCU frames as last received (cached until the next received frame)."""
        cmd = self._commands
        if cmd is None:
            cmd = self._commands = self._parse_commands()
        return cmd

    def _parse_commands(self) -> ReceivedCommands:
        # only the published values are read: no snapshot needed
        st_m, st_c, st_g, st_s, st_d = self._rx_states
        return ReceivedCommands(*plantcan.received_commands(st_m.values, st_c.values, st_g.values, st_s.values,
                                                            st_d.values, self._phase_names))

    @property
    def fallbacks_active(self) -> dict[str, bool]:
        return {"MCU": self.mcu.guard.fallback, "CAS": self.cas.guard.fallback, "TSS": self.tss.guard.fallback}

    @property
    def counters(self) -> EmulatorCounters:
        """Frames sent per message, frames received, rejected commands, fallbacks (live object)."""
        c = self._counters
        c.fallbacks_active = self.fallbacks_active
        c.fallback_entries = {
            "MCU": self.mcu.guard.fallback_entries,
            "CAS": self.cas.guard.fallback_entries,
            "TSS": self.tss.guard.fallback_entries,
        }
        return c

    def finished(self, t_s: float) -> bool:
        """True once ``t_s`` has reached the scenario duration."""
        return t_s >= self.scenario.duration_s - 1e-9

    def kpi_summary(self) -> str:
        """One line: scenario, simulated time, speed, gear, energy, frames, rejections, fallbacks."""
        tr = self.truth
        c = self.counters
        fb = ",".join(f"{k}={n}" for k, n in c.fallback_entries.items())
        return (
            f"{self.scenario.name}: t={tr.time_s:.3f} s v={tr.vehicle_speed_m_s * 3.6:.2f} km/h "
            f"gear={transmitting_gear(tr)} engine={tr.engine_speed_rad_s * 30 / math.pi:.0f} rpm "
            f"clutch_energy={tr.clutch_energy_j:.0f} J frames_sent={sum(c.frames_sent.values())} "
            f"frames_received={c.frames_received} echoes={c.echoes} commands_rejected={c.commands_rejected} "
            f"wrong_format={c.format_errors} "
            f"fallback_entries[{fb}] shift_phase={self.last_commands.shift_phase}"
        )


def transmitting_gear(truth: PlantTruth) -> int:
    """Gear carrying the torque: the engaged gear behind a locked clutch, else behind the clutch
    transmitting more torque, else 0."""
    return transmitting_gear_of(truth.clutch1_locked, truth.shaft1_gear, truth.clutch1_torque_nm,
                                truth.clutch2_locked, truth.shaft2_gear, truth.clutch2_torque_nm)


def transmitting_gear_of(locked1: bool, gear1: int, torque1_nm: float,
                         locked2: bool, gear2: int, torque2_nm: float) -> int:
    """:func:`transmitting_gear` on plain values (per clutch: locked, engaged gear, torque)."""
    if locked1 and gear1:
        return gear1
    if locked2 and gear2:
        return gear2
    a1, a2 = abs(torque1_nm), abs(torque2_nm)
    if a1 >= a2 and a1 > 0 and gear1:
        return gear1
    if a2 > 0 and gear2:
        return gear2
    return 0
