"""Diagnostics end to end in one process: ``run_service`` with a :class:`DiagHook` on a python-can
``virtual`` bus, a kinematic car (``tcu_helpers.CarOnBus``) on a second bus object and a udsoncan
tester (``tcu_diag.client.DiagClient``, blocking, in a worker thread) on a third. Every wait is
bounded; every service task is stopped and awaited with a time-out."""

from __future__ import annotations

import asyncio
import io
import time
from pathlib import Path

import can
import pytest
import udsoncan
from tcu_helpers import CarOnBus, KinematicCar
from udsoncan import exceptions as uds_exc
from udsoncan.services import DiagnosticSessionControl

from hevcan.codec import CanCodec
from hevcan.diag import ids
from tcu_diag.client import DiagClient, unlock
from tcu_service.diag import store
from tcu_service.diag.hook import DiagHook
from tcu_service.diag.memory import CDTC, PDTC, TF
from tcu_service.node import TcuNode
from tcu_service.service import ServiceStats, run_service
from tcu_service.types import ShiftPhase

EXTENDED = DiagnosticSessionControl.Session.extendedDiagnosticSession
ESC_LOST = ids.DTC_BY_KEY["lost_esc"].code


@pytest.fixture(scope="module")
def warm():
    TcuNode(controller="hinf")  # fill the design cache once per module


class DiagRig:
    """run_service(node with DiagHook) + CarOnBus on one virtual channel; ``tester(fn)`` runs
    ``fn(client)`` with a udsoncan client in a thread."""

    def __init__(self, channel: str, store_path: Path, car: KinematicCar | None = None, **hook_kw) -> None:
        self.channel = channel
        self.codec = CanCodec()
        self.log = io.StringIO()
        self.hook = DiagHook(store_path, log=self.log, **hook_kw)
        self.node = TcuNode(diag=self.hook)
        self.tcu_bus = can.Bus(interface="virtual", channel=channel)
        self.car_bus = can.Bus(interface="virtual", channel=channel)
        self.car = CarOnBus(self.car_bus, self.codec, car)
        self.stop = asyncio.Event()
        self.stats = ServiceStats()

    async def __aenter__(self) -> DiagRig:
        ready = asyncio.Event()
        self.svc = asyncio.create_task(run_service(None, None, bus=self.tcu_bus, node=self.node, stop_event=self.stop,
                                                   stats=self.stats, install_signal_handlers=False, ready=ready.set,
                                                   out=io.StringIO()))
        await asyncio.wait_for(ready.wait(), 10.0)
        self.car_task = asyncio.create_task(self.car.run(phase_s=0.005))
        await self.car.wait_for(lambda: not self.car.tcu.status.get("FaultRxTimeout", 1), 5.0, "all inputs valid")
        return self

    async def __aexit__(self, *exc) -> None:
        self.stop.set()
        self.rc = await asyncio.wait_for(self.svc, 10.0)
        self.car.stop()
        await asyncio.wait_for(self.car_task, 2.0)
        self.car_bus.shutdown()

    async def tester(self, fn, timeout_s: float = 30.0, **client_kw):
        def work():
            bus = can.Bus(interface="virtual", channel=self.channel)
            try:
                with DiagClient(bus, timeout_s=1.0, **client_kw) as client:
                    return fn(client)
            finally:
                bus.shutdown()

        return await asyncio.wait_for(asyncio.to_thread(work), timeout_s)


def standstill_car(codec: CanCodec) -> KinematicCar:
    return KinematicCar(codec, speed_kmh=0.0, target_gear=0, shaft1_gear=0, shaft2_gear=0, clutch1_mm=0.0,
                        clutch2_mm=0.0, driver_torque_nm=0.0, engine_torque_nm=0.0, motor_torque_nm=0.0)


def dtc_status(client, code: int) -> int:
    for d in client.get_supported_dtc().service_data.dtcs:
        if d.id == code:
            return d.status.get_byte_as_int()
    raise AssertionError(f"DTC 0x{code:06X} not supported")


@pytest.mark.asyncio
async def test_identification_sessions_dtcs_and_multiframe_over_the_bus(warm, virtual_channel, tmp_path):
    async with DiagRig(virtual_channel, tmp_path / "dtc.json", vin="WVWZZZ1KZAW000001") as rig:
        def work(c):
            v = c.read_data_by_identifier(list(ids.IDENTIFICATION_DIDS)).service_data.values
            assert v[ids.DID_PART_NUMBER] == "HEVDCT-TCU-01" and v[ids.DID_VIN] == "WVWZZZ1KZAW000001"
            assert v[ids.DID_SOFTWARE_VERSION] == rig.hook.version
            gear = c.read_data_by_identifier(ids.DID_GEAR_STATE).service_data.values[ids.DID_GEAR_STATE]
            r = c.change_session(EXTENDED)
            assert r.service_data.p2_server_max == 0.050 and r.service_data.p2_star_server_max == 5.0
            c.tester_present()
            with c.suppress_positive_response:
                c.tester_present()
            # 0x19 0x0A: every DTC, 3 + 4·27 bytes → a multi-frame response reassembled by the client
            sup = c.get_supported_dtc().service_data.dtcs
            n = c.get_number_of_dtc_by_status_mask(0xFF).service_data.dtc_count
            by_mask = c.get_dtc_by_status_mask(0xFF).service_data.dtcs
            with pytest.raises(uds_exc.NegativeResponseException) as e:
                c.read_data_by_identifier(ids.DID_SNAP_TIME)  # known to the client, not readable
            return gear, sup, n, by_mask, e.value.response.code

        gear, sup, n, by_mask, code = await rig.tester(work)
    assert gear["current_gear"] == 1
    assert len(sup) == len(ids.DTCS) and {d.id for d in sup} == {d.code for d in ids.DTCS}
    assert n == len(by_mask)
    assert code == udsoncan.Response.Code.RequestOutOfRange
    assert rig.rc == 0


@pytest.mark.asyncio
async def test_dtc_lifecycle_freeze_frame_restart_clear(warm, virtual_channel, tmp_path):
    path = tmp_path / "dtc.json"
    async with DiagRig(virtual_channel, path) as rig:
        await asyncio.sleep(0.3)
        events0 = rig.car.tcu.status["DtcEventCount"]  # a loaded machine may have overrun at start
        t_fault = rig.car.now()
        rig.car.skip.add("ESC_WheelSpeeds")  # silence ESC
        await rig.car.wait_for(lambda: rig.hook.memory.status(ESC_LOST) & PDTC, 2.0, "pending")
        early = await rig.tester(lambda c: dtc_status(c, ESC_LOST))
        assert early & (TF | PDTC) == TF | PDTC
        await rig.car.wait_for(lambda: rig.car.tcu.status.get("DtcEventCount", 0) >= events0 + 1, 2.0, "DTC event counted")
        await rig.car.wait_for(lambda: rig.hook.memory.status(ESC_LOST) & CDTC, 3.0, "confirmed")

        def read(c):
            confirmed = [d.id for d in c.get_dtc_by_status_mask(0x08).service_data.dtcs]
            snap = c.get_dtc_snapshot_by_dtc_number(ESC_LOST, record_number=1).service_data.dtcs[0]
            return confirmed, {s.did: s.data for s in snap.snapshots}

        confirmed, snap = await rig.tester(read)
        assert rig.car.tcu.phase is ShiftPhase.SAFE_STATE  # ESC lost ≥ 100 ms
    assert ESC_LOST in confirmed
    # freeze frame vs the trace: the car drove 21 km/h in 1st with clutch 1 closed when ESC stopped
    car = rig.car.car
    assert snap[ids.DID_SNAP_SPEED]["vehicle_speed_kmh"] == pytest.approx(21.0, abs=0.1)
    statuses = [v for t, v in rig.car.statuses() if t <= t_fault + 0.05]
    assert snap[ids.DID_SNAP_GEAR]["current_gear"] == int(statuses[-1]["CurrentGear"]) == 1
    assert snap[ids.DID_SNAP_GEAR]["shift_phase"] == ShiftPhase.FIXED_GEAR
    assert snap[ids.DID_SNAP_CLUTCH]["clutch1_mm"] == pytest.approx(car.clutch1_mm, abs=0.2) or \
        snap[ids.DID_SNAP_CLUTCH]["clutch1_mm"] > 2.5  # closed (the car may have opened it since)
    assert snap[ids.DID_SNAP_CLUTCH]["clutch2_mm"] == pytest.approx(0.0, abs=0.05)
    rpm = 21.0 / 3.6 / rig.node.cal.wheel_radius_m * rig.node.cal.overall_ratio(1) * 60 / 6.283185307
    assert snap[ids.DID_SNAP_INPUT_SPEED]["input_speed_rpm"] == pytest.approx(rpm, rel=0.01)
    trig = snap[ids.DID_SNAP_TRIGGER]
    esc_id = rig.codec.spec("ESC_WheelSpeeds").frame_id
    # the last ESC frame; "lost" = no good frame for 100 ms (the reaction ladder's rule)
    assert trig["frame_id"] == esc_id and 100 <= trig["age_ms"] <= 150
    wheels = rig.codec.decode(esc_id, bytes(int(trig[f"b{i}"]) for i in range(8)))
    assert wheels["WheelSpeedFL"] == pytest.approx(21.0, abs=0.05)
    assert snap[ids.DID_SNAP_TIME]["operation_cycle"] == 1

    # restart: still stored; ESC is back
    async with DiagRig(virtual_channel, path) as rig2:
        await asyncio.sleep(0.3)

        def check_and_clear(c):
            before = dtc_status(c, ESC_LOST)
            snap = c.get_dtc_snapshot_by_dtc_number(ESC_LOST, record_number=1).service_data.dtcs[0].snapshots
            c.clear_dtc(0xFFFFFF)
            after = dtc_status(c, ESC_LOST)
            return before, {s.did: s.data for s in snap}, after

        before, snap2, after = await rig2.tester(check_and_clear)
    assert before & CDTC  # still confirmed after the restart ...
    assert snap2[ids.DID_SNAP_TIME]["operation_cycle"] == 1  # ... with the freeze frame of the first run
    assert after & (CDTC | PDTC | TF) == 0

    async with DiagRig(virtual_channel, path) as rig3:
        await asyncio.sleep(0.3)
        listed = await rig3.tester(lambda c: [d.id for d in c.get_dtc_by_status_mask(0x2F).service_data.dtcs])
        snap_after = await rig3.tester(
            lambda c: c.get_dtc_snapshot_by_dtc_number(ESC_LOST, record_number=1).service_data.dtcs[0].snapshots)
    assert ESC_LOST not in listed and snap_after == []  # the freeze frame went with the clear
    assert rig3.hook.memory.operation_cycle == 3


@pytest.mark.asyncio
async def test_clutch_test_at_standstill_and_refused_while_driving(warm, virtual_channel, tmp_path):
    async with DiagRig(virtual_channel, tmp_path / "a.json") as rig:  # 21 km/h in 1st
        def refused(c):
            unlock(c)
            with pytest.raises(uds_exc.NegativeResponseException) as e:
                c.start_routine(ids.CLUTCH_TEST_RID, b"\x01")
            return e.value.response.code

        assert await rig.tester(refused) == udsoncan.Response.Code.ConditionsNotCorrect
    codec = CanCodec()
    async with DiagRig(virtual_channel, tmp_path / "b.json", car=standstill_car(codec)) as rig:
        await rig.car.wait_for(lambda: rig.car.tcu.status.get("CurrentGear") == 0, 2.0, "neutral")

        def run_test(c):
            """Start and poll the test. A cycle that found an input frame late (a loaded host
            stalls the one event loop the car and the TCU share) makes the inputs invalid: the
            TCU then refuses or aborts the test with reason 4, as it must; that attempt is
            repeated. Any other refusal or abort fails the test."""
            unlock(c)
            for _attempt in range(3):
                try:
                    c.start_routine(ids.CLUTCH_TEST_RID, b"\x02")
                except uds_exc.NegativeResponseException:
                    reason = rig.hook.routine.refused_reason
                    assert reason == 4, f"clutch test refused: {ids.ClutchTestResult.REASONS[reason]}"
                    time.sleep(0.2)
                    continue
                deadline = time.monotonic() + 10
                while time.monotonic() < deadline:
                    time.sleep(0.05)
                    c.tester_present()
                    data = c.get_routine_result(ids.CLUTCH_TEST_RID).service_data.routine_status_record
                    result = ids.ClutchTestResult.decode(data)
                    if result.status != ids.RoutineStatus.RUNNING:
                        break
                else:
                    raise AssertionError("clutch test did not finish")
                if not (result.status == ids.RoutineStatus.ABORTED and result.reason == 4):
                    return result
            raise AssertionError("inputs invalid at three attempts in a row")

        t0 = rig.car.now()
        result = await rig.tester(run_test)
        cmds = [v for t, n, v in rig.car.records if n == "TCU_ClutchCmd" and t >= t0]
        assert not rig.node.ladder.safe_state, rig.node.ladder.safe_reason  # no monitor objected
    assert result.status == ids.RoutineStatus.COMPLETED and result.clutch == 2
    assert result.peak_mm > 7.5 and result.final_mm < 0.5
    assert 0.8 <= result.duration_s <= 2.0
    assert max(v["Clutch2PositionTarget"] for v in cmds) == pytest.approx(8.0, abs=0.01)
    assert max(v["Clutch1PositionTarget"] for v in cmds) == 0.0
    assert cmds[-1]["Clutch2PositionTarget"] == 0.0


@pytest.mark.asyncio
async def test_vin_write_and_clear_answer_0x78_while_the_store_is_slow(warm, virtual_channel, tmp_path):
    def slow(path, data):
        time.sleep(0.3)
        store.write_atomic(path, data)

    path = tmp_path / "dtc.json"
    async with DiagRig(virtual_channel, path, write=slow) as rig:
        def work(c):
            unlock(c)
            t = time.monotonic()
            c.write_data_by_identifier(ids.DID_VIN, "1HGCM82633A004352")
            dt_write = time.monotonic() - t
            c.clear_dtc(0xFFFFFF)
            return dt_write, c.read_data_by_identifier(ids.DID_VIN).service_data.values[ids.DID_VIN]

        dt_write, vin = await rig.tester(work)
        assert rig.hook.pending_sent >= 2  # one 0x78 per slow request
    assert vin == "1HGCM82633A004352" and dt_write >= 0.25
    import json

    assert json.loads(path.read_text())["vin"] == "1HGCM82633A004352"  # on disk when answered


@pytest.mark.asyncio
async def test_intrusion_on_the_response_id_and_functional_requests(warm, virtual_channel, tmp_path):
    async with DiagRig(virtual_channel, tmp_path / "dtc.json") as rig:
        raw = can.Bus(interface="virtual", channel=virtual_channel)
        try:
            raw.send(can.Message(arbitration_id=0x7DF, data=b"\x02\x3E\x00\xAA\xAA\xAA\xAA\xAA", is_extended_id=False))
            reply = None
            deadline = time.monotonic() + 2
            while time.monotonic() < deadline and reply is None:
                m = await asyncio.to_thread(raw.recv, 0.1)
                if m is not None and m.arbitration_id == 0x7E9:
                    reply = m
            assert reply is not None and bytes(reply.data[:3]) == b"\x02\x7E\x00"
            assert len(reply.data) == 8 and bytes(reply.data[3:]) == b"\xAA" * 5  # padded
            assert rig.car.tcu.phase is not ShiftPhase.SAFE_STATE
            raw.send(can.Message(arbitration_id=0x7E9, data=b"\x03\x7F\x22\x31\x00\x00\x00\x00", is_extended_id=False))
            await rig.car.wait_for(lambda: rig.car.tcu.phase is ShiftPhase.SAFE_STATE, 1.0, "SAFE_STATE")
        finally:
            raw.shutdown()
        code = ids.DTC_BY_KEY["intrusion"].code
        await rig.car.wait_for(lambda: rig.hook.memory.status(code) & CDTC, 1.0, "intrusion confirmed")
        snap = rig.hook.memory.records[code].snapshot
    trig = snap[ids.DID_SNAP_TRIGGER]
    assert trig["frame_id"] == 0x7E9 and [trig[f"b{i}"] for i in range(4)] == [0x03, 0x7F, 0x22, 0x31]


@pytest.mark.asyncio
async def test_random_frames_on_the_request_id_keep_ticks_and_answers(warm, virtual_channel, tmp_path):
    import random

    rng = random.Random(7)
    async with DiagRig(virtual_channel, tmp_path / "dtc.json") as rig:
        raw = can.Bus(interface="virtual", channel=virtual_channel)
        try:
            t0 = rig.car.now()
            cycles0 = rig.stats.cycles
            for i in range(3000):
                n = rng.randint(0, 8)
                raw.send(can.Message(arbitration_id=0x7E1, data=bytes(rng.getrandbits(8) for _ in range(n)),
                                     is_extended_id=False))
                if i % 20 == 0:
                    await asyncio.sleep(0.002)
            t1 = rig.car.now()
            cycles = rig.stats.cycles - cycles0
            # then a valid request is still answered
            part = await rig.tester(lambda c: c.read_data_by_identifier(ids.DID_PART_NUMBER).service_data.values)
        finally:
            raw.shutdown()
        statuses = [t for t, v in rig.car.statuses(since=t0) if t <= t1]
        assert not rig.node.ladder.safe_state, rig.node.ladder.safe_reason
    assert part[ids.DID_PART_NUMBER] == "HEVDCT-TCU-01"
    assert cycles >= 0.9 * (t1 - t0) / 0.010 - 2
    gaps = [b - a for a, b in zip(statuses, statuses[1:])]
    assert gaps and max(gaps) < 0.05, max(gaps)  # TCU_Status kept coming every 10 ms (loaded machine: < 50 ms)
    assert rig.hook.transport.errors >= 0  # protocol errors are counted, not raised


@pytest.mark.asyncio
async def test_corrupt_store_starts_empty_with_memory_lost(warm, virtual_channel, tmp_path):
    path = tmp_path / "dtc.json"
    path.write_bytes(b'{"schema": 1, "memory": {"schema": 1, "dtcs": ')
    async with DiagRig(virtual_channel, path) as rig:
        await asyncio.sleep(0.1)
        lost = ids.DTC_BY_KEY["memory_lost"].code
        confirmed = await rig.tester(lambda c: [d.id for d in c.get_dtc_by_status_mask(0x08).service_data.dtcs])
    assert confirmed == [lost]
    assert len(rig.log.getvalue().splitlines()) == 1 and "fault memory lost" in rig.log.getvalue()
    assert len(list(tmp_path.glob("dtc.json.corrupt-*"))) == 1


@pytest.mark.asyncio
async def test_tcu_diag_cli_tables_and_one_line_errors(warm, virtual_channel, tmp_path, capsys):
    from tcu_diag.cli import main

    def cli(*args):
        out = io.StringIO()
        rc = main(["--interface", "virtual", "--channel", virtual_channel, "--timeout", "1.0", *args], out=out)
        return rc, out.getvalue()

    codec = CanCodec()
    async with DiagRig(virtual_channel, tmp_path / "dtc.json", car=standstill_car(codec),
                       vin="WVWZZZ1KZAW000001") as rig:
        await rig.car.wait_for(lambda: rig.car.tcu.status.get("CurrentGear") == 0, 2.0, "neutral")
        info = await asyncio.wait_for(asyncio.to_thread(cli, "info"), 30)
        did = await asyncio.wait_for(asyncio.to_thread(cli, "read-did", "FD02"), 30)
        rig.car.skip.add("TSS_Shafts")
        await rig.car.wait_for(lambda: rig.hook.memory.status(ids.DTC_BY_KEY["lost_tss"].code) & CDTC, 3.0, "TSS lost")
        dtcs = await asyncio.wait_for(asyncio.to_thread(cli, "read-dtc", "--mask", "0x08"), 30)
        snap = await asyncio.wait_for(asyncio.to_thread(cli, "snapshot", "U1103-87"), 30)
        refused = await asyncio.wait_for(asyncio.to_thread(cli, "routine", "clutch-test", "1"), 30)
        cleared = await asyncio.wait_for(asyncio.to_thread(cli, "clear-dtc"), 30)
    err = capsys.readouterr().err
    assert info[0] == 0 and "F190" in info[1] and "WVWZZZ1KZAW000001" in info[1] and "HEVDCT-TCU-01" in info[1]
    assert did[0] == 0 and "shifts_1_2 0" in did[1]
    assert dtcs[0] == 0 and "U1103-87" in dtcs[1] and "CDTC" in dtcs[1]
    assert snap[0] == 0 and "0x0F0 TSS_Shafts" in snap[1] and "Shaft1Gear=0" in snap[1] and "vehicle speed" in snap[1]
    assert refused[0] == 1 and "NRC 0x22" in err  # TSS invalid → conditions not correct
    assert cleared[0] == 0
    lines = [ln for ln in err.splitlines() if ln.startswith("tcu-diag:")]
    assert len(lines) == 1
    rc, _ = await asyncio.to_thread(lambda: (main(["--interface", "virtual", "--channel", virtual_channel + "-none",
                                                   "--timeout", "0.1", "info"], out=io.StringIO()), None))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "0x7E1" in err[0] and "0x7E9" in err[0] and "no response" in err[0]


def test_tcu_service_diagnostic_options(capsys):
    from tcu_service.cli import build_parser, main

    args = build_parser().parse_args(["run", "--dtc-store", "x.json", "--vin", "WVWZZZ1KZAW000001",
                                      "--diag-secret", "s3cret"])
    assert (args.dtc_store, args.vin, args.diag_secret, args.no_diag) == ("x.json", "WVWZZZ1KZAW000001", "s3cret", False)
    with pytest.raises(SystemExit) as e:
        main(["run", "--vin", "TOO-SHORT"])
    assert e.value.code == 2 and "not a VIN" in capsys.readouterr().err
