"""Closed-loop bench: plant emulator + TCU on one bus, in simulated (lockstep) or real time.

Lockstep (default, docs/ARCHITECTURE.md): one simulated clock, ``t = k · 1 ms``:

1. drain the plant's bus object (frames the TCU sent) into ``Emulator.on_message(msg, t)``;
2. send ``Emulator.step(t)`` (1 ms of physics, the frames due in this millisecond);
3. every 10th millisecond drain the TCU's bus object into ``TcuNode.on_message(msg, t)`` and
   send ``TcuNode.step(t)``;
4. record one trace row (plant truth after the step, TCU values held between its cycles).

The two nodes exchange *real encoded frames* through two python-can ``virtual`` bus objects on a
channel unique to the run (so DBC encoding, E2E, supervision and the transport delay are all
exercised). The virtual bus keeps the simulated timestamps (``preserve_timestamps=True``); each
received frame is also re-stamped with the delivery time. Drain = ``bus.recv(timeout=0)`` until
``None``. Nothing depends on the wall clock or on thread timing, so the same scenario and seed
give byte-identical CAN logs and traces.

Real time (``realtime=True``): the emulator's and the TCU's own asyncio services run together on
a virtual channel in one event loop; a third bus object records the frames.
"""

from __future__ import annotations

import asyncio
import math
import time
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from . import kpis as K

PLANT_DT_S = 0.001
TCU_PERIOD_MS = 10
LOG_FORMATS = ("blf", "asc", "log", "mf4")

#: DESIGN §6.3 columns, in contract order.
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

#: TCU-side columns the bench fills from ``TcuNode.last_outputs`` (full resolution, not the
#: quantised debug frame), held between the 10 ms cycles.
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
    "motor_torque_ff_nm",
    "motor_torque_fb_nm",
    "clutch_on_torque_cmd_nm",
    "clutch_on_torque_ff_nm",
    "clutch_on_torque_fb_nm",
    "tcu_current_gear",
    "tcu_target_gear",
    "tcu_cycle_overruns",
    "tcu_e2e_errors",
)


class BenchError(RuntimeError):
    """A bench run could not be set up (message says why)."""


# ---------------------------------------------------------------------------------------------
# run description and result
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

    def all_overrides(self) -> tuple[str, ...]:
        extra = (f"seed={self.seed}",) if self.seed is not None else ()
        return tuple(self.overrides) + extra


@dataclass
class LoggedFrame:
    timestamp: float
    arbitration_id: int
    data: bytes
    sender: str  # "plant" / "tcu"

    def to_message(self) -> can.Message:
        return can.Message(
            timestamp=self.timestamp,
            arbitration_id=self.arbitration_id,
            data=self.data,
            dlc=len(self.data),
            is_extended_id=False,
            is_rx=True,
            channel=0,
        )


@dataclass
class RunResult:
    config: RunConfig
    scenario: Any  # plant_emulator.scenario.Scenario
    columns: list[str]
    rows: list[dict[str, Any]]
    frames: list[LoggedFrame]
    sim_time_s: float
    wall_time_s: float
    kpis: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def trace(self) -> dict[str, np.ndarray]:
        """Columns as arrays (floats) / object arrays (text), as :func:`kpis.read_trace_csv`."""
        cached = self.info.get("_trace")
        if cached is not None:
            return cached
        out: dict[str, np.ndarray] = {}
        for c in self.columns:
            vals = [r.get(c) for r in self.rows]
            try:  # same typing as read_trace_csv: numeric unless a cell is non-numeric text
                if c == "shift_phase":
                    raise ValueError
                out[c] = np.asarray([math.nan if v is None or v == "" else float(v) for v in vals], dtype=float)
            except (TypeError, ValueError):
                out[c] = np.asarray(["" if v is None else str(v) for v in vals], dtype=object)
        self.info["_trace"] = out
        return out

    @property
    def speed_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf


# ---------------------------------------------------------------------------------------------
# set-up helpers (the other components are imported lazily, so the KPI/plot/CLI parts work alone)
# ---------------------------------------------------------------------------------------------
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


def _plant_trace_api():
    """``(trace_row, TRACE_COLUMNS)`` from the plant emulator's service module."""
    from plant_emulator.service import TRACE_COLUMNS, trace_row

    return trace_row, tuple(TRACE_COLUMNS)


def trace_columns(plant_columns: Sequence[str]) -> list[str]:
    cols = list(CONTRACT_COLUMNS)
    for c in list(plant_columns) + list(TCU_COLUMNS):
        if c not in cols:
            cols.append(c)
    return cols


def _tcu_values(out) -> dict[str, Any]:
    """TCU-side trace values from a ``TcuOutputs``."""
    return {
        "shift_phase": out.phase.name,
        "slip_ref_rad_s": out.slip_reference_rad_s,
        "output_torque_ref_nm": out.output_torque_reference_nm,
        "output_torque_est_nm": out.output_torque_estimate_nm,
        "motor_torque_cmd_nm": out.motor_torque_request_nm,
        "clutch1_position_cmd_mm": out.clutch1_target_mm,
        "clutch2_position_cmd_mm": out.clutch2_target_mm,
        "slip_est_rad_s": out.slip_estimate_rad_s,
        "input_torque_cmd_nm": out.input_torque_request_nm,
        "clutch1_torque_cmd_nm": out.clutch1_torque_cmd_nm,
        "clutch2_torque_cmd_nm": out.clutch2_torque_cmd_nm,
        "tcu_current_gear": out.current_gear,
        "tcu_target_gear": out.target_gear,
        "tcu_cycle_overruns": out.cycle_overruns,
        "tcu_e2e_errors": out.e2e_error_count,
        **_ff_fb_values(out),
    }


def _ff_fb_values(out) -> dict[str, Any]:
    """Feed-forward / feedback split of the motor and on-coming clutch commands (seed Figs 8–9);
    NaN outside the inertia phase. Motor FF = input-torque FF − the engine torque the TCU saw."""
    on = 1 if out.target_gear % 2 else 2
    clutch_cmd = out.clutch1_torque_cmd_nm if on == 1 else out.clutch2_torque_cmd_nm
    if not out.feedforward_active:
        nan = math.nan
        return {"motor_torque_ff_nm": nan, "motor_torque_fb_nm": nan, "clutch_on_torque_cmd_nm": nan,
                "clutch_on_torque_ff_nm": nan, "clutch_on_torque_fb_nm": nan}
    engine = out.input_torque_request_nm - out.motor_torque_request_nm
    return {
        "motor_torque_ff_nm": out.input_torque_ff_nm - engine,
        "motor_torque_fb_nm": out.input_torque_request_nm - out.input_torque_ff_nm,
        "clutch_on_torque_cmd_nm": clutch_cmd,
        "clutch_on_torque_ff_nm": out.oncoming_clutch_torque_ff_nm,
        "clutch_on_torque_fb_nm": clutch_cmd - out.oncoming_clutch_torque_ff_nm,
    }


def _drain(bus: can.BusABC) -> list[can.Message]:
    msgs = []
    while True:
        m = bus.recv(timeout=0)
        if m is None:
            return msgs
        msgs.append(m)


# ---------------------------------------------------------------------------------------------
# lockstep
# ---------------------------------------------------------------------------------------------
def run_lockstep(config: RunConfig, *, scenario=None, progress=None) -> RunResult:
    """Run plant and TCU in lockstep on one simulated clock (deterministic)."""
    if scenario is None:
        scenario = load_scenario(config.scenario, config.all_overrides())
    from plant_emulator.emulator import Emulator

    trace_row, plant_cols = _plant_trace_api()
    columns = trace_columns(plant_cols)

    emulator = Emulator(scenario)
    tcu = make_tcu_node(config.controller, config.ff_error)
    duration = config.duration_s if config.duration_s is not None else scenario.duration_s
    n_steps = int(round(duration / PLANT_DT_S))

    channel = f"tcu_bench_{uuid.uuid4().hex}"
    plant_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    tcu_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    frames: list[LoggedFrame] = []
    rows: list[dict[str, Any]] = []
    tcu_vals: dict[str, Any] = {}
    step_times: list[float] = []
    perf = time.perf_counter
    wall0 = time.perf_counter()
    try:
        for k in range(n_steps):
            t = k / 1000.0
            for msg in _drain(plant_bus):
                msg.timestamp = t
                emulator.on_message(msg, t)
            for msg in emulator.step(t):
                msg.timestamp = t
                plant_bus.send(msg)
                frames.append(LoggedFrame(t, msg.arbitration_id, bytes(msg.data), "plant"))
            if k % TCU_PERIOD_MS == 0:
                for msg in _drain(tcu_bus):
                    msg.timestamp = t
                    tcu.on_message(msg, t)
                c0 = perf()
                tx = tcu.step(t)
                step_times.append(perf() - c0)
                for msg in tx:
                    msg.timestamp = t
                    tcu_bus.send(msg)
                    frames.append(LoggedFrame(t, msg.arbitration_id, bytes(msg.data), "tcu"))
                out = tcu.last_outputs
                if out is not None:
                    tcu_vals = _tcu_values(out)
            row = trace_row(emulator)
            row.update(tcu_vals)
            rows.append(row)
            if progress is not None and k % 500 == 0:
                progress(t)
    finally:
        plant_bus.shutdown()
        tcu_bus.shutdown()
    wall = time.perf_counter() - wall0
    result = RunResult(config, scenario, columns, rows, frames, n_steps * PLANT_DT_S, wall)
    result.info["emulator_commands_rejected"] = emulator.counters.commands_rejected
    result.info["emulator_intrusions"] = emulator.counters.intrusions
    result.kpis = compute_run_kpis(result)
    if step_times:
        st = sorted(step_times)
        result.kpis["tcu_step_p99_ms"] = round(1e3 * st[min(len(st) - 1, int(0.99 * len(st)))], 3)
        result.kpis["tcu_step_max_ms"] = round(1e3 * st[-1], 3)
    return result


def compute_run_kpis(result: RunResult) -> dict[str, Any]:
    sc = result.scenario
    from_gear, to_gear = gears_of(sc)
    out = K.compute_kpis(
        result.trace(),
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
    out["realtime"] = result.config.realtime
    out["overrides"] = list(result.config.all_overrides())
    return out


# ---------------------------------------------------------------------------------------------
# real time (asyncio services on one virtual channel)
# ---------------------------------------------------------------------------------------------
def run_realtime(config: RunConfig, *, scenario=None) -> RunResult:
    """Run the emulator's and the TCU's asyncio services together in real time."""
    if scenario is None:
        scenario = load_scenario(config.scenario, config.all_overrides())
    return asyncio.run(_run_realtime(config, scenario))


async def _run_realtime(config: RunConfig, scenario) -> RunResult:
    import tempfile

    from plant_emulator.emulator import Emulator
    from plant_emulator.service import TRACE_COLUMNS, run_emulator
    from tcu_service.service import ServiceStats, run_service

    duration = config.duration_s if config.duration_s is not None else scenario.duration_s
    channel = f"tcu_bench_rt_{uuid.uuid4().hex}"
    plant_bus = can.Bus(interface="virtual", channel=channel)
    tcu_bus = can.Bus(interface="virtual", channel=channel)
    log_bus = can.Bus(interface="virtual", channel=channel)  # a passive listener: records every frame
    emulator = Emulator(scenario)
    node = make_tcu_node(config.controller, config.ff_error)  # slow construction: before the clocks start
    stats = ServiceStats()
    stop = asyncio.Event()
    ready = asyncio.Event()
    with tempfile.TemporaryDirectory(prefix="tcu_bench_rt_") as tmp:
        trace_path = Path(tmp) / "trace.csv"
        wall0 = time.perf_counter()
        tcu_task = asyncio.create_task(
            run_service(None, None, controller=config.controller, ff_error=config.ff_error, bus=tcu_bus,
                        node=node, stats=stats, stop_event=stop, ready=ready.set,
                        install_signal_handlers=False)
        )
        try:
            await asyncio.wait_for(ready.wait(), timeout=5.0)
            emu_result = await run_emulator(plant_bus, scenario, duration_s=duration, trace_path=trace_path,
                                            emulator=emulator)
        finally:
            stop.set()
            rc = await tcu_task
            plant_bus.shutdown()
        wall = time.perf_counter() - wall0
        trace = K.read_trace_csv(trace_path)
    raw = _drain(log_bus)
    log_bus.shutdown()
    if rc != 0:
        raise BenchError(f"--realtime: the TCU service ended with exit code {rc} ({stats.exit_reason})")
    t_first = raw[0].timestamp if raw else 0.0
    names = {s.frame_id: s for s in node.codec.specs}
    tcu_ids = node.codec.ids_sent_by("TCU")
    frames = [
        LoggedFrame(round(m.timestamp - t_first, 6), m.arbitration_id, bytes(m.data),
                    "tcu" if m.arbitration_id in tcu_ids else "plant")
        for m in raw
        if m.arbitration_id in names
    ]
    columns = list(TRACE_COLUMNS)
    n = len(trace["time_s"])
    rows = [{c: trace[c][i] for c in columns} for i in range(n)]
    # wall time of the emulated run = span of the plant's frames (wall-clock stamps of the virtual
    # bus): excludes the TCU's start-up and the services' shutdown (run_emulator's Notifier.stop()
    # blocks the shared loop for up to its 1 s receive timeout)
    plant_ts = [m.timestamp for m in raw if m.arbitration_id in names and m.arbitration_id not in tcu_ids]
    span = (plant_ts[-1] - plant_ts[0] + PLANT_DT_S) if len(plant_ts) > 1 else emu_result.wall_time_s
    result = RunResult(config, scenario, columns, rows, frames, emu_result.sim_time_s, span)
    result.info["_trace"] = trace
    result.info["emulator_commands_rejected"] = emulator.counters.commands_rejected
    result.info["emulator_intrusions"] = emulator.counters.intrusions
    out = node.last_outputs
    result.info["tcu_cycle_overruns"] = stats.overruns
    result.info["e2e_errors"] = out.e2e_error_count if out is not None else None
    result.kpis = compute_run_kpis(result)
    result.kpis["bench_wall_time_s"] = round(wall, 3)
    result.kpis["emulator_wall_time_s"] = round(emu_result.wall_time_s, 3)
    result.kpis["plant_late_wakeups"] = emu_result.late_wakeups
    result.kpis["plant_max_lateness_ms"] = round(emu_result.max_lateness_s * 1000, 3)
    lat = stats.lateness.summary()
    result.kpis["tcu_tick_lateness_p99_ms"] = round(lat["p99_ms"], 3) if "p99_ms" in lat else None
    result.kpis["tcu_tick_lateness_max_ms"] = round(lat["max_ms"], 3) if "max_ms" in lat else None
    return result


def run(config: RunConfig, *, scenario=None, progress=None) -> RunResult:
    if config.realtime:
        return run_realtime(config, scenario=scenario)
    return run_lockstep(config, scenario=scenario, progress=progress)


# ---------------------------------------------------------------------------------------------
# writers
# ---------------------------------------------------------------------------------------------
def check_log_format(fmt: str) -> None:
    if fmt not in LOG_FORMATS:
        raise BenchError(f"unknown log format {fmt!r}; choose one of {', '.join(LOG_FORMATS)}")
    if fmt == "mf4":
        try:
            import asammdf  # noqa: F401
        except ImportError:
            raise BenchError(
                "--log-format mf4 needs asammdf: pip install 'hev-dct-tcu[mf4]' (or asammdf>=7.4)"
            ) from None


def write_can_log(frames: Sequence[LoggedFrame], path: str | Path) -> None:
    """Write the frames with python-can's writer for the file's suffix (.blf/.asc/.log/.mf4)."""
    path = Path(path)
    with can.Logger(str(path)) as writer:
        # python-can's MF4Writer stamps its header with the wall-clock start and stores
        # ``timestamp − start`` (absolute epoch times expected). Make its reference 0 so the MDF
        # channel times are exactly the simulated times (0 … duration), not −1.7e9 s; the header
        # keeps the wall-clock date of the recording.
        if path.suffix.lower() == ".mf4" and hasattr(writer, "_start_time"):
            writer._start_time = 0.0  # noqa: SLF001
            writer.last_timestamp = 0.0
        for f in frames:
            writer.on_message_received(f.to_message())


def write_trace(result: RunResult, path: str | Path) -> None:
    K.write_trace_csv(path, result.columns, result.rows)
