"""The lockstep engine: plant emulator and TCU on one simulated clock, frames over an exchange.

One loop, ``t = k · 1 ms`` (docs/ARCHITECTURE.md "Lockstep engine"):

1. the plant's port is drained into ``Emulator.on_message(msg, t)`` (frames the TCU sent);
2. ``Emulator.step(t)`` (1 ms of physics) returns the frames due in this millisecond; each is
   stamped ``t`` and sent on the plant's port unless a plant fault makes its ``send()`` fail;
3. an optional *injector* (a third node on the same bus) sends raw frames on its own port;
4. every TCU period (the DBC's ``GenMsgCycleTime`` of the TCU's frames, 10 ms) the TCU's port is
   drained into ``TcuNode.on_message(msg, t)`` — unless a TCU-side fault has the controller
   bus-off —, ``TcuNode.step(t)`` runs, and its frames are sent on the TCU's port (or the send
   fails, reported to the node, when a TCU-side fault says so);
5. the observers' per-step hook runs (trace rows are recorded here).

The frames are real encoded python-can ``Message`` objects with E2E, carried by a
:mod:`hevcan.exchange` transport: ``"inprocess"`` (default) or ``"virtual"`` (python-can
``virtual`` bus objects); both deliver the same frames at the same drain calls, so logs are
byte-identical. Listeners (python-can's :class:`can.Listener` protocol — its BLF/ASC/log/MF4
writers included) see every frame on the bus once. Observers (:class:`Observer`) get
``on_tcu_frame`` (a frame delivered to the TCU and its supervisor's verdict), ``on_tcu_cycle``
(after each TCU cycle, with the frames it actually sent) and ``on_step`` (after every millisecond).
Nothing depends on the wall clock or on threads: the same scenario and seed give the same frames
and trace, byte for byte.

The bench run (:func:`run_case`, ``tcu-bench simulate``/``compare``), the attack cases
(:mod:`tcu_bench.attack`) and the lockstep soak (:mod:`tcu_bench.soak`) are configurations of
:class:`Lockstep`.

Public API for callers that run many cases in memory (campaigns)::

    from tcu_bench.lockstep import run_case
    res = run_case("upshift_1_2", "hinf", 0.3)       # no file written
    res.kpis["torque_rms_error_nm"]; res.trace["slip1_rad_s"]   # KPI dict, numpy columns
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from hevcan import messages as M
from hevcan.exchange import TRANSPORTS, MessageListener, open_exchange
from hevcan.supervision import FrameVerdict

from . import kpis as K
from .records import FrameRecorder, LoggedFrame, Trace

PLANT_DT_S = 0.001

#: docs/DESIGN.md §6.3 columns, in contract order.
CONTRACT_COLUMNS: tuple[str, ...] = (
    "time_s",
    "shift_phase",
    "gear",
    "engine_speed_rad_s",
    "input_shaft1_speed_rad_s",
    "input_shaft2_speed_rad_s",
    "wheel_speed_rad_s",
    "vehicle_speed_m_s",
    "vehicle_accel_m_s2",
    "engine_torque_nm",
    "motor_torque_nm",
    "clutch1_torque_nm",
    "clutch2_torque_nm",
    "clutch1_position_mm",
    "clutch2_position_mm",
    "slip1_rad_s",
    "slip2_rad_s",
    "output_torque_nm",
    "slip_ref_rad_s",
    "output_torque_ref_nm",
    "output_torque_est_nm",
    "motor_torque_cmd_nm",
    "clutch1_position_cmd_mm",
    "clutch2_position_cmd_mm",
)

#: TCU-side columns filled from ``TcuNode.last_outputs`` (full resolution, not the quantised
#: debug frame), held between the TCU cycles; they replace the plant's view of the same value.
TCU_COLUMNS: tuple[str, ...] = (
    "shift_phase",
    "slip_ref_rad_s",
    "output_torque_ref_nm",
    "output_torque_est_nm",
    "motor_torque_cmd_nm",
    "clutch1_position_cmd_mm",
    "clutch2_position_cmd_mm",
    "slip_est_rad_s",
    "input_torque_cmd_nm",
    "clutch1_torque_cmd_nm",
    "clutch2_torque_cmd_nm",
    "tcu_current_gear",
    "tcu_target_gear",
    "tcu_cycle_overruns",
    "tcu_e2e_errors",
    "motor_torque_ff_nm",
    "motor_torque_fb_nm",
    "clutch_on_torque_cmd_nm",
    "clutch_on_torque_ff_nm",
    "clutch_on_torque_fb_nm",
)

_NO_SPLIT = (math.nan,) * 5


def tcu_values(out) -> tuple:
    """The :data:`TCU_COLUMNS` values of a ``TcuOutputs``, in that order."""
    return (
        out.phase.name,
        out.slip_reference_rad_s,
        out.output_torque_reference_nm,
        out.output_torque_estimate_nm,
        out.motor_torque_request_nm,
        out.clutch1_target_mm,
        out.clutch2_target_mm,
        out.slip_estimate_rad_s,
        out.input_torque_request_nm,
        out.clutch1_torque_cmd_nm,
        out.clutch2_torque_cmd_nm,
        out.current_gear,
        out.target_gear,
        out.cycle_overruns,
        out.e2e_error_count,
    ) + ff_fb_values(out)


def ff_fb_values(out) -> tuple:
    """Feed-forward / feedback split of the motor and on-coming clutch commands (the seed's
    Figs 8–9), NaN outside the inertia phase: ``motor_torque_ff/fb_nm``, ``clutch_on_torque_cmd/
    ff/fb_nm``. Motor FF = input-torque FF − the engine torque the TCU worked with."""
    if not out.feedforward_active:
        return _NO_SPLIT
    clutch_cmd = out.clutch1_torque_cmd_nm if out.target_gear % 2 else out.clutch2_torque_cmd_nm
    engine = out.input_torque_request_nm - out.motor_torque_request_nm
    return (out.input_torque_ff_nm - engine, out.input_torque_request_nm - out.input_torque_ff_nm,
            clutch_cmd, out.oncoming_clutch_torque_ff_nm, clutch_cmd - out.oncoming_clutch_torque_ff_nm)


def trace_columns(plant_columns: Sequence[str]) -> list[str]:
    cols = list(CONTRACT_COLUMNS)
    for c in list(plant_columns) + list(TCU_COLUMNS):
        if c not in cols:
            cols.append(c)
    return cols


# ---------------------------------------------------------------------------------------------
# observers
# ---------------------------------------------------------------------------------------------
class Observer:
    """Base of lockstep observers (all hooks optional; override what you need)."""

    def on_tcu_frame(self, msg: can.Message, t_s: float, verdict: FrameVerdict | None) -> None:
        """A frame was delivered to the TCU at ``t_s``; ``verdict`` = its supervisor's verdict."""

    def on_tcu_cycle(self, engine: Lockstep, t_s: float, sent: Sequence[can.Message]) -> None:
        """The TCU's cycle at ``t_s`` ran; ``sent`` = the frames that reached the bus."""

    def on_step(self, engine: Lockstep, k: int, t_s: float) -> None:
        """Millisecond ``k`` (``t_s``) is complete."""


class TraceRecorder(Observer):
    """The docs/DESIGN.md §6.3 trace, one row per millisecond: plant truth after the step, the commands
    the plant received, and the TCU's values held between its cycles.

    Per step it keeps references to plain values (the plant's truth values, the cached received
    commands, the HCU output, the fallback flags, the TCU's value tuple), laid end to end in flat
    lists: no container object survives a step, so the run leaves the garbage collector's young
    generation as empty as it found it (a tuple per row kept would trigger a collection every
    few hundred milliseconds, each traversing the rows not yet promoted). The columns are built
    once at the end (:meth:`trace`). The values equal ``plant_emulator.service.trace_row`` merged
    with :func:`tcu_values`, cell for cell (a test checks it).
    """

    def __init__(self) -> None:
        from plant_emulator.driveline import TRACE_TRUTH_FIELDS
        from plant_emulator.service import TRACE_COLUMNS

        self.plant_columns = tuple(TRACE_COLUMNS)
        self.columns = trace_columns(self.plant_columns)
        self._fields = {f: i for i, f in enumerate(TRACE_TRUTH_FIELDS)}
        #: per step, the plant's truth values (len(_fields) of them) ...
        self._truth: list[Any] = []
        #: ... and six read of the emulator and the TCU: received commands, HCU output, the MCU /
        #: CAS / TSS fallback flags, the TCU's values
        self._rest: list[Any] = []
        self._tcu: tuple | None = None
        self._bound: tuple | None = None

    def on_tcu_cycle(self, engine: Lockstep, t_s: float, sent: Sequence[can.Message]) -> None:
        out = engine.tcu.last_outputs
        if out is not None:
            self._tcu = tcu_values(out)

    def on_step(self, engine: Lockstep, k: int, t_s: float) -> None:
        bound = self._bound
        if bound is None or bound[0] is not engine.emulator:
            bound = self._bind(engine.emulator)
        emu, values, hcu, mcu, cas, tss, truth_extend, rest_extend = bound
        truth_extend(values())
        rest_extend((emu.last_commands, hcu.output, mcu.fallback, cas.fallback, tss.fallback, self._tcu))

    def _bind(self, emu) -> tuple:
        """The emulator's parts read every millisecond (looked up once per run)."""
        plant = emu.plant
        values = plant.trace_values if hasattr(plant, "trace_values") else (
            lambda: _truth_tuple(plant.truth(), self._fields))
        self._bound = (emu, values, emu.hcu, emu.mcu.guard, emu.cas.guard, emu.tss.guard, self._truth.extend,
                       self._rest.extend)
        return self._bound

    def trace(self) -> Trace:
        from plant_emulator.emulator import transmitting_gear_of

        f = self._fields
        width = len(f)
        flat = self._truth
        n = len(flat) // width
        if len(flat) != n * width:
            raise RuntimeError(f"the plant's truth values are not {width} per step")

        def truth(name: str) -> list[Any]:
            return flat[f[name]::width]

        rest = self._rest
        cmds, hcu, tcu = rest[0::6], rest[1::6], rest[5::6]
        truth_cols = {name: truth(name) for name in _TRUTH_TRACE_COLUMNS}
        locked1, locked2 = truth("clutch1_locked"), truth("clutch2_locked")
        plant: dict[str, list[Any]] = {
            "time_s": [round(t, 6) for t in truth("time_s")],
            "shift_phase": [c.shift_phase for c in cmds],
            "gear": list(map(transmitting_gear_of, locked1, truth("shaft1_gear"), truth("clutch1_torque_nm"),
                             locked2, truth("shaft2_gear"), truth("clutch2_torque_nm"))),
            **truth_cols,
            "slip_ref_rad_s": [c.slip_ref_rad_s for c in cmds],
            "output_torque_ref_nm": [c.output_torque_ref_nm for c in cmds],
            "output_torque_est_nm": [c.output_torque_est_nm for c in cmds],
            "motor_torque_cmd_nm": [c.motor_torque_cmd_nm for c in cmds],
            "clutch1_position_cmd_mm": [c.clutch1_position_cmd_mm for c in cmds],
            "clutch2_position_cmd_mm": [c.clutch2_position_cmd_mm for c in cmds],
            "clutch1_locked": [int(v) for v in locked1],
            "clutch2_locked": [int(v) for v in locked2],
            "torque_intervention_active": [int(c.torque_intervention_active) for c in cmds],
            "shaft1_gear_target": [_or_blank(c.shaft1_gear_target) for c in cmds],
            "shaft2_gear_target": [_or_blank(c.shaft2_gear_target) for c in cmds],
            "tcu_current_gear": [_or_blank(c.current_gear) for c in cmds],
            "hcu_target_gear": [h.target_gear for h in hcu],
            "driver_torque_demand_nm": [h.driver_demand_nm for h in hcu],
            "mcu_fallback": [int(v) for v in rest[2::6]],
            "cas_fallback": [int(v) for v in rest[3::6]],
            "tss_fallback": [int(v) for v in rest[4::6]],
        }
        missing = [c for c in self.plant_columns if c not in plant]
        if missing:  # the plant's trace contract grew: this recorder must learn the new columns
            raise RuntimeError(f"TraceRecorder does not know the plant trace column(s) {', '.join(missing)}")
        cols: dict[str, list[Any]] = {}
        tcu_index = {c: i for i, c in enumerate(TCU_COLUMNS)}
        for c in self.columns:
            i = tcu_index.get(c)
            base = plant.get(c)
            if i is None:
                cols[c] = base  # type: ignore[assignment]
            elif base is None:
                cols[c] = [None if v is None else v[i] for v in tcu]
            else:
                cols[c] = [b if v is None else v[i] for b, v in zip(base, tcu)]
        return Trace.from_lists(cols)


_TRUTH_TRACE_COLUMNS = (
    "engine_speed_rad_s", "input_shaft1_speed_rad_s", "input_shaft2_speed_rad_s", "wheel_speed_rad_s",
    "vehicle_speed_m_s", "vehicle_accel_m_s2", "engine_torque_nm", "motor_torque_nm",
    "clutch1_torque_nm", "clutch2_torque_nm", "clutch1_position_mm", "clutch2_position_mm",
    "slip1_rad_s", "slip2_rad_s", "output_torque_nm", "shaft1_gear", "shaft2_gear",
    "clutch_energy_j", "clutch1_temp_c", "clutch2_temp_c",
)


def _or_blank(v):
    return "" if v is None else v


def _truth_tuple(truth, fields: dict[str, int]) -> tuple:
    return tuple(getattr(truth, name) for name in fields)


# ---------------------------------------------------------------------------------------------
# the engine
# ---------------------------------------------------------------------------------------------
#: An injector: raw frames a third node sends at ``t_s`` (delivered to the TCU and the plant).
Injector = Callable[[float], list[can.Message]]


class Lockstep:
    """Plant emulator + TCU node on one simulated clock (see the module docstring).

    Parameters
    ----------
    emulator : plant_emulator.emulator.Emulator
    tcu : tcu_service.node.TcuNode
    transport : {"inprocess", "virtual"}
    listeners : python-can listeners; each sees every frame on the bus once, when it is sent
    observers : :class:`Observer` objects (hooks in the order given)
    injector : optional third node (see :data:`Injector`); its frames carry ``channel =
        injector_channel`` when that is set
    cycle_clock : clock for :attr:`cycle_times_s` (``time.perf_counter``; attack cases use
        ``time.thread_time``)
    """

    def __init__(self, emulator, tcu, *, transport: str = "inprocess", listeners: Iterable[MessageListener] = (),
                 observers: Iterable[Observer] = (), injector: Injector | None = None,
                 injector_channel: str | None = None,
                 cycle_clock: Callable[[], float] = time.perf_counter) -> None:
        if transport not in TRANSPORTS:
            raise ValueError(f"unknown transport {transport!r}; choose one of {', '.join(TRANSPORTS)}")
        self.emulator = emulator
        self.tcu = tcu
        self.transport = transport
        self.listeners = list(listeners)
        self.observers = list(observers)
        self.injector = injector
        self.injector_channel = injector_channel
        self.cycle_clock = cycle_clock
        self.tcu_period_ms = max(1, round(tcu.codec.spec(M.TCU_STATUS).cycle_time_s * 1000))
        schedule = emulator.faults
        self._plant_faults = schedule if schedule else None
        self._tcu_side = list(schedule.tcu_side) if schedule else []
        self.cycle_times_s: list[float] = []
        self.steps_done = 0
        self.wall_time_s = 0.0

    @property
    def sim_time_s(self) -> float:
        return self.steps_done * PLANT_DT_S

    def run(self, n_steps: int, progress: Callable[[float], None] | None = None) -> Lockstep:
        emulator, tcu = self.emulator, self.tcu
        exchange = open_exchange(self.transport, self.listeners)
        plant_port = exchange.port("plant")
        tcu_port = exchange.port("tcu")
        inj_port = exchange.port("injector") if self.injector is not None else None
        observers = self.observers
        frame_obs = [o for o in observers if type(o).on_tcu_frame is not Observer.on_tcu_frame]
        cycle_obs = [o for o in observers if type(o).on_tcu_cycle is not Observer.on_tcu_cycle]
        step_hooks = [o.on_step for o in observers if type(o).on_step is not Observer.on_step]
        # the one step observer of a bench run (the trace) called directly, without the loop
        step_hook = step_hooks[0] if len(step_hooks) == 1 else None
        faults = self._plant_faults
        tcu_side = self._tcu_side
        period = self.tcu_period_ms
        clock = self.cycle_clock
        cycle_times = self.cycle_times_s
        # bound once per run: the loop body is the hot path (3 µs of lookups per millisecond)
        plant_drain, plant_send = plant_port.drain, plant_port.send
        tcu_drain, tcu_send = tcu_port.drain, tcu_port.send
        emu_rx, emu_step = emulator.on_message, emulator.step
        tcu_rx, tcu_step = tcu.on_message, tcu.step
        cycle_add = cycle_times.append
        plant_pending = False  # a frame may wait on the plant's port (drained only then)
        wall0 = time.perf_counter()
        k0 = self.steps_done
        try:
            for k in range(k0, k0 + n_steps):
                t = k / 1000.0
                if plant_pending:  # only the TCU's and the injector's sends reach the plant's port
                    plant_pending = False
                    for msg in plant_drain():
                        emu_rx(msg, t)
                for msg in emu_step(t):
                    if faults is not None and not msg.is_error_frame and faults.send_error(msg, t) is not None:
                        continue  # the plant's send() raised: the frame never reached the bus
                    msg.timestamp = t
                    plant_send(msg)
                if inj_port is not None:
                    for msg in self.injector(t):  # type: ignore[misc]
                        if self.injector_channel is not None:
                            msg.channel = self.injector_channel
                        msg.timestamp = t
                        inj_port.send(msg)
                        plant_pending = True
                if k % period == 0:
                    rx_blocked = any(ks.tcu_rx_blocked(t) for ks in tcu_side) if tcu_side else False
                    c0 = clock()
                    received = tcu_drain()
                    if not rx_blocked:
                        for msg in received:
                            v = tcu_rx(msg, t)
                            for o in frame_obs:
                                o.on_tcu_frame(msg, t, v)
                    tx = tcu_step(t)
                    cycle_add(clock() - c0)
                    err = next((e for e in (ks.tcu_send_error(t) for ks in tcu_side) if e is not None), None) \
                        if tcu_side else None
                    if err is not None:
                        tcu.report_send_error(t)
                        tx = []
                    else:
                        tcu.report_send_ok()
                        for msg in tx:
                            msg.timestamp = t
                            tcu_send(msg)
                            plant_pending = True
                    for o in cycle_obs:
                        o.on_tcu_cycle(self, t, tx)
                if step_hook is not None:
                    step_hook(self, k, t)
                else:
                    for hook in step_hooks:
                        hook(self, k, t)
                self.steps_done = k + 1
                if progress is not None and k % 500 == 0:
                    progress(t)
        finally:
            self.wall_time_s += time.perf_counter() - wall0
            exchange.shutdown()
        return self

    def cycle_percentile_ms(self, q: float) -> float:
        st = sorted(self.cycle_times_s)
        return 1e3 * st[min(len(st) - 1, int(q * len(st)))] if st else 0.0


# ---------------------------------------------------------------------------------------------
# the bench configuration: one closed-loop shift
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunConfig:
    scenario: str = "upshift_1_2"
    controller: str = "hinf"
    ff_error: float = 0.0
    overrides: tuple[str, ...] = ()
    seed: int | None = None
    realtime: bool = False
    duration_s: float | None = None  # default: the scenario's duration_s
    transport: str = "inprocess"

    def all_overrides(self) -> tuple[str, ...]:
        extra = (f"seed={self.seed}",) if self.seed is not None else ()
        return tuple(self.overrides) + extra


@dataclass
class RunResult:
    """One run: ``kpis`` (the ``kpis.json`` content), ``trace`` (numpy columns, contract order),
    ``frames`` (every frame on the bus), simulated and wall time (the loop only)."""

    config: RunConfig
    scenario: Any  # plant_emulator.scenario.Scenario
    kpis: dict[str, Any]
    trace: Trace
    frames: list[LoggedFrame]
    sim_time_s: float
    wall_time_s: float
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def columns(self) -> list[str]:
        return self.trace.columns

    @property
    def speed_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf


def load_scenario(name_or_path: str, overrides: Iterable[str] = ()):
    """``plant_emulator.scenario.load_scenario`` (raises its ``ScenarioError``)."""
    from plant_emulator.scenario import load_scenario as _load

    return _load(name_or_path, list(overrides))


def gears_of(scenario) -> tuple[int, int]:
    """(from_gear, to_gear) of the scenario's first gear change."""
    g0 = scenario.initial_gear
    for ev in scenario.events:
        if ev.target_gear != g0:
            return g0, ev.target_gear
    return g0, g0


def make_tcu_node(controller: str, ff_error: float):
    """The TCU's pure node (``tcu_service.node.TcuNode``) for ``controller`` and ``ff_error``."""
    from tcu_service.node import TcuNode

    return TcuNode(controller=controller, ff_error=ff_error)


def compute_run_kpis(result: RunResult) -> dict[str, Any]:
    sc = result.scenario
    from_gear, to_gear = gears_of(sc)
    out = K.compute_kpis(
        result.trace,
        scenario=sc.name,
        controller=result.config.controller,
        ff_error=result.config.ff_error,
        inertia_phase_target_s=sc.inertia_phase_time_ms / 1000.0,
        from_gear=from_gear,
        to_gear=to_gear,
        sim_time_s=result.sim_time_s,
        wall_time_s=result.wall_time_s,
        tcu_cycle_overruns=result.info.get("tcu_cycle_overruns"),
        e2e_errors=result.info.get("e2e_errors"),
    )
    out["emulator_commands_rejected"] = result.info.get("emulator_commands_rejected")
    # cycles whose output-torque estimate lay outside what the clutches and the motor can produce
    # (the TCU raises FaultPlausibility and re-initialises the observer): 0 in a healthy run
    out["observer_bound_faults"] = result.info.get("observer_bound_faults")
    out["realtime"] = result.config.realtime
    out["overrides"] = list(result.config.all_overrides())
    return out


def run_config(config: RunConfig, *, scenario=None, listeners: Iterable[MessageListener] = (),
               progress: Callable[[float], None] | None = None) -> RunResult:
    """Run ``config`` in lockstep (``config.realtime`` is ignored here: see ``harness.run``)."""
    if scenario is None:
        scenario = load_scenario(config.scenario, config.all_overrides())
    from plant_emulator.emulator import Emulator

    emulator = Emulator(scenario)
    tcu = make_tcu_node(config.controller, config.ff_error)
    duration = config.duration_s if config.duration_s is not None else scenario.duration_s
    n_steps = round(duration / PLANT_DT_S)
    recorder = FrameRecorder(tcu.codec.ids_sent_by("TCU"))
    tracer = TraceRecorder()
    engine = Lockstep(emulator, tcu, transport=config.transport, listeners=[recorder, *listeners],
                      observers=[tracer])
    engine.run(n_steps, progress)
    result = RunResult(config, scenario, {}, tracer.trace(), recorder.frames(), engine.sim_time_s,
                       engine.wall_time_s)
    result.info["emulator_commands_rejected"] = emulator.counters.commands_rejected
    result.info["emulator_intrusions"] = emulator.counters.intrusions
    result.info["observer_bound_faults"] = tcu.controller.observer_fault_count
    result.kpis = compute_run_kpis(result)
    if engine.cycle_times_s:
        result.kpis["tcu_step_p99_ms"] = round(engine.cycle_percentile_ms(0.99), 3)
        result.kpis["tcu_step_max_ms"] = round(1e3 * max(engine.cycle_times_s), 3)
    return result


def run_case(scenario, controller: str = "hinf", ff_error: float = 0.0, *,
             listeners: Iterable[MessageListener] = (), overrides: Sequence[str] = (), seed: int | None = None,
             duration_s: float | None = None, transport: str = "inprocess") -> RunResult:
    """Run one closed-loop case in lockstep, in memory (no file is written).

    Parameters
    ----------
    scenario : str or plant_emulator.scenario.Scenario
        A packaged scenario name, a ``.toml`` path, or a loaded scenario (``overrides`` and
        ``seed`` then do not apply: load it with them).
    controller : {"hinf", "pd"}
    ff_error : float
        Feed-forward error in [0, 1): the TCU's feed-forward terms are scaled by ``1 − ff_error``.
    listeners : python-can listeners (e.g. ``can.BLFWriter``) that see every frame on the bus.
    overrides : ``KEY=VALUE`` scenario/plant overrides (``--set``); the TCU calibration stays nominal.
    seed : sensor-noise seed (same as the override ``seed=N``).
    duration_s : default the scenario's.
    transport : ``"inprocess"`` (default) or ``"virtual"``.

    Returns
    -------
    RunResult
        ``kpis`` is the ``kpis.json`` content; ``trace`` maps each trace column to a numpy array.
    """
    if isinstance(scenario, str):
        cfg = RunConfig(scenario=scenario, controller=controller, ff_error=ff_error, overrides=tuple(overrides),
                        seed=seed, duration_s=duration_s, transport=transport)
        return run_config(cfg, listeners=listeners)
    if overrides or seed is not None:
        raise ValueError("overrides/seed apply when the scenario is loaded; pass a scenario name or path")
    cfg = RunConfig(scenario=scenario.name, controller=controller, ff_error=ff_error, duration_s=duration_s,
                    transport=transport)
    return run_config(cfg, scenario=scenario, listeners=listeners)
