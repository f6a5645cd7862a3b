"""Closed loop in real time: ``tcu-service``'s shell and the plant emulator's shell on one virtual
bus in one event loop, scenario ``upshift_1_2``.

Checks: the shift completes, no SAFE_STATE, ``TCU_Status`` walks through the phases in order,
every TCU message is seen every 10 ms (mean, p99 and max period are printed for the report).
"""

from __future__ import annotations

import asyncio
import statistics

import can
import pytest

from tcu_service import tcucan
from tcu_service.node import TcuNode
from tcu_service.service import ServiceStats, run_service
from tcu_service.types import ShiftPhase

emulator_mod = pytest.importorskip("plant_emulator.emulator")
scenario_mod = pytest.importorskip("plant_emulator.scenario")
plant_service = pytest.importorskip("plant_emulator.service")


def _percentile(xs, p):
    s = sorted(xs)
    return s[min(len(s) - 1, int(p * (len(s) - 1) + 0.5))]


@pytest.mark.asyncio
@pytest.mark.parametrize("controller", ["hinf"])
async def test_upshift_1_2_closed_loop_real_time(codec, virtual_channel, controller):
    scenario = scenario_mod.load_scenario("upshift_1_2")
    emu = emulator_mod.Emulator(scenario, codec)
    node = TcuNode(codec, controller=controller)
    tcu_bus = can.Bus(interface="virtual", channel=virtual_channel)
    plant_bus = can.Bus(interface="virtual", channel=virtual_channel)
    rec_bus = can.Bus(interface="virtual", channel=virtual_channel)
    stop = asyncio.Event()
    ready = asyncio.Event()
    stats = ServiceStats()
    records: list[tuple[float, int, bytes]] = []
    recording = True

    async def record():
        while recording:
            while (m := rec_bus.recv(timeout=0)) is not None:
                records.append((m.timestamp, m.arbitration_id, bytes(m.data)))
            await asyncio.sleep(0.005)

    rec_task = asyncio.create_task(record())
    svc = asyncio.create_task(run_service(None, None, bus=tcu_bus, node=node, stop_event=stop, stats=stats,
                                          ready=ready.set, install_signal_handlers=False))
    try:
        await asyncio.wait_for(ready.wait(), 20.0)
        result = await asyncio.wait_for(plant_service.run_emulator(plant_bus, scenario, emulator=emu),
                                        scenario.duration_s + 20.0)
    finally:
        stop.set()
        rc = await asyncio.wait_for(svc, 5.0)
        recording = False
        await asyncio.wait_for(rec_task, 2.0)
        plant_bus.shutdown()
        rec_bus.shutdown()
    assert rc == 0
    status_id = codec.spec("TCU_Status").frame_id
    t_end = max(t for t, i, _ in records if i == status_id) - 0.05  # exclude the shutdown frames
    statuses = [(t, codec.decode(i, d)) for t, i, d in records if i == status_id and t <= t_end]
    phases = [int(v["ShiftPhase"]) for _, v in statuses]
    order = [p for k, p in enumerate(phases) if k == 0 or p != phases[k - 1]]
    assert ShiftPhase.SAFE_STATE not in phases
    assert order == [ShiftPhase.FIXED_GEAR, ShiftPhase.PRESELECT, ShiftPhase.TORQUE_PHASE,
                     ShiftPhase.INERTIA_PHASE, ShiftPhase.LOCKUP, ShiftPhase.FIXED_GEAR]
    assert statuses[-1][1]["CurrentGear"] == 2
    assert emulator_mod.transmitting_gear(emu.truth) == 2
    # every TCU message every 10 ms
    report = {}
    for name in tcucan.TX_MESSAGES:
        fid = codec.spec(name).frame_id
        times = [t for t, i, _ in records if i == fid and t <= t_end]
        periods = [(b - a) * 1e3 for a, b in zip(times, times[1:])]
        report[name] = (statistics.mean(periods), _percentile(periods, 0.99), max(periods), len(periods))
        assert statistics.mean(periods) == pytest.approx(10.0, abs=0.5), name
        assert max(periods) < 50.0, name
    print("\nTCU message periods (ms): mean / p99 / max / n")
    for name, (mean, p99, mx, n) in report.items():
        print(f"  {name:20s} {mean:6.2f} {p99:6.2f} {mx:6.2f} {n}")
    print(f"  TCU overruns {stats.overruns}, lateness {stats.lateness.summary()}")
    print(f"  plant: {result.summary_line()}")
