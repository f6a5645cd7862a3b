"""The real-time shell (``run_emulator``) on python-can virtual buses, and the CLI as a process."""

from __future__ import annotations

import asyncio
import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from plant_emulator import plantcan
from plant_emulator.emulator import Emulator
from plant_emulator.scenario import load_scenario
from plant_emulator.service import TRACE_COLUMNS, run_emulator, trace_row
from hevcan.codec import CanCodec, E2ETransmitter
from hevcan.supervision import FrameVerdict, RxSupervisor

DESIGN_6_3 = (
    "time_s shift_phase gear engine_speed_rad_s input_shaft1_speed_rad_s input_shaft2_speed_rad_s "
    "wheel_speed_rad_s vehicle_speed_m_s vehicle_accel_m_s2 engine_torque_nm motor_torque_nm "
    "clutch1_torque_nm clutch2_torque_nm clutch1_position_mm clutch2_position_mm slip1_rad_s slip2_rad_s "
    "output_torque_nm slip_ref_rad_s output_torque_ref_nm output_torque_est_nm motor_torque_cmd_nm "
    "clutch1_position_cmd_mm clutch2_position_cmd_mm"
).split()


def test_trace_columns_cover_design_6_3_in_order(codec: CanCodec) -> None:
    assert list(TRACE_COLUMNS[: len(DESIGN_6_3)]) == DESIGN_6_3
    emu = Emulator(load_scenario("upshift_1_2"), codec)
    emu.step(0.0)
    row = trace_row(emu)
    assert set(row) == set(TRACE_COLUMNS)
    assert row["shift_phase"] == "NONE" and row["gear"] == 1 and math.isnan(row["output_torque_est_nm"])
    assert row["time_s"] == pytest.approx(0.001)


async def _fake_tcu(bus: can.BusABC, codec: CanCodec, stop: asyncio.Event) -> int:
    """Sends the five TCU frames every 10 ms (absolute deadlines) until ``stop``."""
    tx = E2ETransmitter(codec)
    values = {
        "TCU_MotorTorqueReq": {"MotorTorqueRequest": -12.5, "TorqueInterventionActive": 1},
        "TCU_ClutchCmd": {"Clutch1PositionTarget": 0.0, "Clutch2PositionTarget": 0.0},
        "TCU_GearCmd": {"Shaft1GearTarget": 0, "Shaft2GearTarget": 0},
        "TCU_Status": {"CurrentGear": 0, "TargetGear": 0, "ShiftPhase": 3, "ControllerMode": 0,
                       "FaultRxTimeout": 0, "FaultE2E": 0, "FaultPlausibility": 0, "FaultOverrun": 0,
                       "FaultBus": 0, "FaultActuator": 0, "ShiftRefused": 0, "FaultTiming": 0,
                       "CycleOverruns": 0, "E2EErrorCount": 0, "DtcEventCount": 0},
        "TCU_ControlDebug": {"SlipSpeedEstimate": 10.0, "SlipSpeedReference": 12.0,
                             "OutputTorqueEstimate": 900.0, "OutputTorqueReference": 950.0},
    }
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    n = 0
    while not stop.is_set():
        for name, v in values.items():
            bus.send(tx.frame(name, v))
        n += 1
        await asyncio.sleep(max(0.0, t0 + n * 0.010 - loop.time()))
    return n


@pytest.mark.asyncio
async def test_run_emulator_real_time_on_a_virtual_bus(codec: CanCodec, virtual_channel: str, tmp_path: Path) -> None:
    plant_bus = can.Bus(interface="virtual", channel=virtual_channel)
    tcu_bus = can.Bus(interface="virtual", channel=virtual_channel)
    received: list[can.Message] = []
    listener = can.Notifier(tcu_bus, [received.append])
    stop_tcu = asyncio.Event()
    trace, log = tmp_path / "trace.csv", tmp_path / "can.blf"
    try:
        tcu_task = asyncio.create_task(_fake_tcu(tcu_bus, codec, stop_tcu))
        scenario = load_scenario("coastdown")
        emu = Emulator(scenario, codec)
        result = await asyncio.wait_for(
            run_emulator(plant_bus, scenario, duration_s=1.2, trace_path=trace, log_path=log, emulator=emu),
            timeout=15,
        )
        stop_tcu.set()
        n_tcu = await asyncio.wait_for(tcu_task, 5)
    finally:
        listener.stop()
        plant_bus.shutdown()
        tcu_bus.shutdown()
    assert result.stopped_by == "duration" and result.steps == 1200
    assert 1.15 < result.wall_time_s < 3.0
    # frames as the TCU sees them: every plant message ~every 10 ms, all E2E-valid
    sup = RxSupervisor(codec, plantcan.TX_MESSAGES)
    by_id: dict[int, list[float]] = {}
    for m in received:
        assert sup.on_message(m, m.timestamp) is FrameVerdict.OK
        by_id.setdefault(m.arbitration_id, []).append(m.timestamp)
    assert {codec.spec_by_id(i).name for i in by_id} == set(plantcan.TX_MESSAGES)
    for name in plantcan.TX_MESSAGES:
        stamps = by_id[codec.spec(name).frame_id]
        assert len(stamps) == 120, name
        period = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
        assert period == pytest.approx(0.010, rel=0.15), name
    assert result.frames_sent == 7 * 120 and result.send_errors == 0
    # the TCU's commands reached the ECUs
    assert result.frames_received >= 5 * (n_tcu - 5)
    assert emu.counters.commands_rejected == 0
    cmd = emu.last_commands
    assert cmd.shift_phase == "INERTIA_PHASE" and cmd.motor_torque_cmd_nm == pytest.approx(-12.5)
    assert emu.mcu.intervention and emu.inputs.motor_torque_request_nm == pytest.approx(-12.5)
    # trace: 1 ms rows, §6.3 header
    with open(trace, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[: len(DESIGN_6_3)] == DESIGN_6_3 and len(rows) == 1200
    assert rows[-1]["shift_phase"] == "INERTIA_PHASE" and float(rows[-1]["output_torque_est_nm"]) == 900.0
    assert float(rows[-1]["vehicle_speed_m_s"]) < float(rows[0]["vehicle_speed_m_s"])
    # log: every frame sent and received
    logged = list(can.LogReader(str(log)))
    tx_ids = {codec.spec(n).frame_id for n in plantcan.TX_MESSAGES}
    assert sum(1 for m in logged if m.arbitration_id in tx_ids) == result.frames_sent
    assert sum(1 for m in logged if m.arbitration_id not in tx_ids) == result.frames_received


@pytest.mark.asyncio
async def test_run_emulator_stops_on_event_and_on_cancel(codec: CanCodec, virtual_channel: str, tmp_path: Path) -> None:
    bus = can.Bus(interface="virtual", channel=virtual_channel)
    try:
        stop = asyncio.Event()
        scenario = load_scenario("coastdown")
        task = asyncio.create_task(run_emulator(bus, scenario, trace_path=tmp_path / "a.csv", stop_event=stop))
        await asyncio.sleep(0.3)
        stop.set()
        result = await asyncio.wait_for(task, 5)
        assert result.stopped_by == "stop_event" and 0.2 < result.sim_time_s < 1.0
        assert (tmp_path / "a.csv").read_text().count("\n") == result.steps + 1

        task = asyncio.create_task(run_emulator(bus, scenario, trace_path=tmp_path / "b.csv", log_path=tmp_path / "b.asc"))
        await asyncio.sleep(0.3)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await asyncio.wait_for(task, 5)
        lines = (tmp_path / "b.csv").read_text().splitlines()
        assert len(lines) > 100 and lines[-1].count(",") == len(TRACE_COLUMNS) - 1  # complete rows, flushed
        assert "end of measurement" in (tmp_path / "b.asc").read_text().lower() or (tmp_path / "b.asc").stat().st_size > 0
    finally:
        bus.shutdown()


# ------------------------------------------------------------------------------ CLI processes
def _cli(args: list[str], cwd: Path, timeout: float = 30.0, sig_after: float | None = None):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "plant_emulator", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if sig_after is not None:
            time.sleep(sig_after)
            proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()  # by PID: only the process this test started
        proc.communicate()
        raise
    return proc.returncode, out, err


def test_cli_coastdown_writes_trace_and_log(tmp_path: Path) -> None:
    channel = f"cli-{os.getpid()}"
    rc, out, err = _cli(["run", "--interface", "virtual", "--channel", channel, "--scenario", "coastdown",
                         "--duration", "2", "--trace", "t.csv", "--log", "t.blf"], tmp_path)
    assert rc == 0, err
    assert "coastdown" in out and "stopped_by=duration" in out and len(out.strip().splitlines()) == 1
    with open(tmp_path / "t.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2000
    v = [float(r["vehicle_speed_m_s"]) for r in rows]
    assert v[0] == pytest.approx(80 / 3.6, rel=1e-3)
    assert all(b <= a + 1e-9 for a, b in zip(v, v[1:]))  # coasting: never speeds up
    # road-load deceleration at 80 km/h: (m g f_r + ½ ρ C_d A v²) / (m + J_w / r²)
    p = load_scenario("coastdown").plant
    v0 = v[0]
    decel = (p.vehicle_mass_kg * 9.81 * p.rolling_resistance + 0.5 * p.air_density_kg_m3 * p.drag_coefficient
             * p.frontal_area_m2 * v0 * v0) / (p.vehicle_mass_kg + p.wheels_inertia_kg_m2 / p.wheel_radius_m**2)
    assert (v[0] - v[999]) / 1.0 == pytest.approx(decel, rel=0.05)
    assert all(r["gear"] == "0" and float(r["clutch1_position_mm"]) == 0.0 for r in rows[::100])
    logged = list(can.LogReader(str(tmp_path / "t.blf")))
    assert len(logged) == 7 * 200


@pytest.mark.realtime
def test_cli_sigint_stops_cleanly_with_exit_0(tmp_path: Path) -> None:
    channel = f"cli-int-{os.getpid()}"
    rc, out, err = _cli(["run", "-i", "virtual", "-c", channel, "--scenario", "coastdown", "--trace", "t.csv"],
                        tmp_path, sig_after=2.5)
    assert rc == 0, err
    assert "stopped_by=stop_event" in out and "Traceback" not in err
    lines = (tmp_path / "t.csv").read_text().splitlines()
    assert len(lines) > 10 and lines[-1].count(",") == len(TRACE_COLUMNS) - 1


@pytest.mark.parametrize(
    "args, code, text",
    [
        (["run", "-i", "virtual", "-c", "x", "--set", "plant.vehicle_mass=1"], 2, "plant.vehicle_mass_kg"),
        (["run", "-i", "virtual", "-c", "x", "--set", "plant.vehicle_mass_kg=abc"], 2, "expects float"),
        (["run", "-i", "virtual", "-c", "x", "--scenario", "nope"], 2, "packaged scenarios"),
        (["run", "-i", "nosuchbus", "-c", "x", "--duration", "1"], 3, "unknown CAN interface"),
        (["run", "--duration", "x"], 2, "invalid float"),
        ([], 2, "command is required"),
        (["run", "-i", "socketcan", "-c", "nosuchcan0", "--duration", "1"], 3, "cannot open socketcan"),
    ],
)
def test_cli_bad_input_or_bus_failure_is_one_clear_line(capsys, args, code, text) -> None:
    from plant_emulator.cli import main

    try:
        rc = main(args)
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == code
    assert text in err and "Traceback" not in err and err.count("error:") == 1


def test_cli_bad_key_as_a_process_exits_2_without_traceback(tmp_path: Path) -> None:
    rc, out, err = _cli(["run", "-i", "virtual", "-c", "x", "--set", "plant.vehicle_mass=1"], tmp_path)
    assert rc == 2 and "plant.vehicle_mass_kg" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_cli_lists_scenarios_and_keys(capsys) -> None:
    from plant_emulator.cli import main

    assert main(["run", "--list-scenarios"]) == 0
    out = capsys.readouterr().out
    assert "upshift_1_2:" in out and "coastdown:" in out
    assert main(["run", "--list-keys"]) == 0
    assert "plant.vehicle_mass_kg" in capsys.readouterr().out


@pytest.mark.netns
def test_cli_over_udp_multicast_in_a_private_namespace(tmp_path: Path) -> None:
    from tcu_bench.netns import netns_command, netns_unavailable_reason

    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    argv = [sys.executable, "-m", "plant_emulator", "run", "--interface", "udp_multicast", "--channel",
            "ff11::4843:5531", "--scenario", "coastdown", "--duration", "1", "--trace", "t.csv", "--log", "t.asc"]
    proc = subprocess.Popen(netns_command(argv), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    assert proc.returncode == 0, err
    assert "frames_sent=700" in out and "echoes=0" not in out  # multicast loop-back delivered, discounted
    assert "frames_received=0" in out  # no other node: echoes are not taken for foreign frames
    assert (tmp_path / "t.csv").read_text().count("\n") == 1001


def test_cli_rt_priority_option():
    from plant_emulator.cli import build_parser

    assert build_parser().parse_args(["run", "--rt-priority", "40"]).rt_priority == 40
    assert build_parser().parse_args(["run"]).rt_priority is None
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--rt-priority", "0"])
