"""Closed-loop bench: plant emulator + TCU on one bus, in simulated (lockstep) or real time.

Lockstep (default): :mod:`tcu_bench.lockstep` — one simulated clock, frames over an in-process
exchange (or python-can ``virtual`` bus objects), deterministic to the byte.

Real time (``realtime=True``): the emulator's and the TCU's own asyncio services run together on
a virtual channel in one event loop; a third bus object records the frames.

This module keeps the bench's public names in one place (``RunConfig``, ``RunResult``,
``run``, the writers) for the CLI and the tests.
"""

from __future__ import annotations

import asyncio
import time
import uuid
from pathlib import Path

import can

from . import kpis as K
from .lockstep import (
    CONTRACT_COLUMNS,
    PLANT_DT_S,
    TCU_COLUMNS,
    RunConfig,
    RunResult,
    compute_run_kpis,
    gears_of,
    load_scenario,
    make_tcu_node,
    run_config,
    trace_columns,
)
from .records import (
    LOG_FORMATS,
    BenchError,
    LoggedFrame,
    Trace,
    check_log_format,
    write_can_log,
    write_trace_csv,
)

__all__ = [
    "CONTRACT_COLUMNS",
    "LOG_FORMATS",
    "PLANT_DT_S",
    "TCU_COLUMNS",
    "BenchError",
    "LoggedFrame",
    "RunConfig",
    "RunResult",
    "check_log_format",
    "compute_run_kpis",
    "gears_of",
    "load_scenario",
    "make_tcu_node",
    "run",
    "run_lockstep",
    "run_realtime",
    "trace_columns",
    "write_can_log",
    "write_trace",
]


def _drain(bus: can.BusABC) -> list[can.Message]:
    msgs: list[can.Message] = []
    while True:
        m = bus.recv(timeout=0)
        if m is None:
            return msgs
        msgs.append(m)


def run_lockstep(config: RunConfig, *, scenario=None, progress=None) -> RunResult:
    """Run plant and TCU in lockstep on one simulated clock (deterministic)."""
    return run_config(config, scenario=scenario, progress=progress)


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
        csv_columns = K.read_trace_csv(trace_path)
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
    trace = Trace({c: csv_columns[c] for c in TRACE_COLUMNS})
    # wall time of the emulated run = span of the plant's frames (wall-clock stamps of the virtual
    # bus): excludes the TCU's start-up and the services' shutdown (run_emulator's Notifier.stop()
    # blocks the shared loop for up to its 1 s receive timeout)
    plant_ts = [m.timestamp for m in raw if m.arbitration_id in names and m.arbitration_id not in tcu_ids]
    span = (plant_ts[-1] - plant_ts[0] + PLANT_DT_S) if len(plant_ts) > 1 else emu_result.wall_time_s
    result = RunResult(config, scenario, {}, trace, frames, emu_result.sim_time_s, span)
    result.info["emulator_commands_rejected"] = emulator.counters.commands_rejected
    result.info["emulator_intrusions"] = emulator.counters.intrusions
    out = node.last_outputs
    result.info["tcu_cycle_overruns"] = stats.overruns
    result.info["e2e_errors"] = out.e2e_error_count if out is not None else None
    result.info["observer_bound_faults"] = node.controller.observer_fault_count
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


def write_trace(result: RunResult, path: str | Path) -> None:
    write_trace_csv(path, result.trace)
