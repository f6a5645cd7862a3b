"""The asyncio TCU service on a real python-can virtual bus: reaction ladder end to end.

Every test runs ``run_service`` (the same shell as ``tcu-service run``) on a unique virtual
channel against a kinematic car (``tcu_helpers.CarOnBus``) on a second bus object; every wait is
bounded with ``asyncio.wait_for``.
"""

from __future__ import annotations

import asyncio
import statistics
import time

import can
import pytest
from can.interfaces.virtual import VirtualBus
from tcu_helpers import CarOnBus

from hevcan.codec import E2ETransmitter
from tcu_service.node import TcuNode
from tcu_service.service import ServiceStats, drain_backlog, run_service
from tcu_service.types import ShiftPhase

SAFE = ShiftPhase.SAFE_STATE


class FlakyBus(VirtualBus):
    """A virtual bus whose ``send()`` raises for the next ``fail_next`` calls."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.fail_next = 0
        self.send_calls = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.send_calls += 1
        if self.fail_next > 0:
            self.fail_next -= 1
            raise can.CanOperationError("injected send failure")
        super().send(msg, timeout)


@pytest.fixture(scope="module")
def node_factory():
    TcuNode(controller="hinf")  # fill the design cache once per module
    return lambda kind="hinf": TcuNode(controller=kind)


class Rig:
    """run_service + CarOnBus on one virtual channel."""

    def __init__(self, channel: str, codec, node: TcuNode, tcu_bus: can.BusABC | None = None, **service_kw) -> None:
        self.channel = channel
        self.codec = codec
        self.node = node
        self.tcu_bus = tcu_bus or can.Bus(interface="virtual", channel=channel)
        self.car_bus = can.Bus(interface="virtual", channel=channel)
        self.car = CarOnBus(self.car_bus, codec)
        self.stop = asyncio.Event()
        self.stats = ServiceStats()
        self.service_kw = service_kw
        self.rc: int | None = None

    async def __aenter__(self) -> Rig:
        ready = asyncio.Event()
        self.svc_task = asyncio.create_task(run_service(
            None, None, bus=self.tcu_bus, node=self.node, stop_event=self.stop, stats=self.stats,
            install_signal_handlers=False, ready=ready.set, **self.service_kw))
        await asyncio.wait_for(ready.wait(), 10.0)
        # the TCU ticks at ready + 10 ms·k; the car sends half a cycle off that grid, so frames never
        # race the TCU's supervision tick (see the report on E2E_SM recovery and phase jitter)
        self.car_task = asyncio.create_task(self.car.run(phase_s=0.005))
        await self.car.wait_for(lambda: self.car.tcu.current_gear == 1 and not self.car.tcu.status.get("FaultRxTimeout", 1),
                                5.0, "TCU running in 1st with all inputs valid")
        return self

    async def __aexit__(self, *exc) -> None:
        self.stop.set()
        self.rc = await asyncio.wait_for(self.svc_task, 5.0)
        self.car.stop()
        await asyncio.wait_for(self.car_task, 2.0)
        self.car_bus.shutdown()


@pytest.mark.asyncio
async def test_frames_every_10ms_and_safe_frames_on_stop(codec, virtual_channel, node_factory):
    async with Rig(virtual_channel, codec, node_factory()) as rig:
        t_start = rig.car.now()
        await asyncio.sleep(0.6)
        t_end = rig.car.now()
    assert rig.rc == 0
    recs = [r for r in rig.car.records if t_start <= r[0] <= t_end]
    for name in ("TCU_MotorTorqueReq", "TCU_ClutchCmd", "TCU_GearCmd", "TCU_Status", "TCU_ControlDebug"):
        times = [t for t, n, _ in recs if n == name]
        periods = [b - a for a, b in zip(times, times[1:])]
        assert len(periods) > 40
        assert statistics.mean(periods) == pytest.approx(0.010, abs=0.001), name
        assert max(periods) < 0.040, name
    # the last frames (sent on stop) are the SAFE_STATE outputs
    last = {n: v for _, n, v in rig.car.records}
    assert last["TCU_Status"]["ShiftPhase"] == SAFE
    assert last["TCU_ClutchCmd"]["Clutch1PositionTarget"] == 0.0
    assert last["TCU_ClutchCmd"]["Clutch2PositionTarget"] == 0.0
    assert last["TCU_MotorTorqueReq"]["TorqueInterventionActive"] == 0
    assert rig.stats.send_errors == 0


@pytest.mark.asyncio
async def test_cas_silenced_in_inertia_phase_gives_safe_state_within_110ms(codec, virtual_channel, node_factory):
    node = node_factory()
    async with Rig(virtual_channel, codec, node) as rig:
        car = rig.car
        car.car.target_gear = 2
        await car.wait_for(lambda: car.tcu.phase is ShiftPhase.INERTIA_PHASE, 3.0, "inertia phase")
        car.skip.add("CAS_Clutch")
        t_last_sent = car.sent["CAS_Clutch"][-1]
        seen = {}

        def safe_seen() -> bool:
            seen["last_rx"] = node.supervisor.status("CAS_Clutch").rx_time_s  # CAS is silent here
            return car.tcu.phase is SAFE

        t_safe_bus = await car.wait_for(safe_seen, 1.0, "SAFE_STATE")
        last_rx = seen["last_rx"]
        safe_step_t = node.ladder.safe_since_s
        await asyncio.sleep(max(0.0, t_last_sent + 0.150 - car.now()))
        car.skip.clear()  # CAS comes back: SAFE_STATE is latched
        await asyncio.sleep(0.15)
        final = [v for _, v in car.statuses(since=car.now() - 0.05)]
    # TCU side: first SAFE_STATE cycle ≤ 110 ms after the last good CAS frame was received
    assert node.supervisor.status("CAS_Clutch").rx_time_s > last_rx  # it did come back
    assert 0.100 <= safe_step_t - last_rx <= 0.110 + 1e-9
    # bus side (includes delivery on both ends): same bound, small tolerance for loaded machines
    assert t_safe_bus - t_last_sent <= 0.115
    assert final and all(v["ShiftPhase"] == SAFE for v in final)
    assert car.tcu.clutch1_target_mm == 0.0 and car.tcu.clutch2_target_mm == 0.0
    assert not car.tcu.torque_intervention
    assert "CAS" in node.last_outputs.safe_reason


@pytest.mark.asyncio
async def test_one_bad_crc_counts_without_safe_state(codec, virtual_channel, node_factory):
    async with Rig(virtual_channel, codec, node_factory()) as rig:
        car = rig.car
        await asyncio.sleep(0.1)
        before = car.tcu.status["E2EErrorCount"]
        car.corrupt.add("ESC_WheelSpeeds")
        await car.wait_for(lambda: car.tcu.status["E2EErrorCount"] == before + 1, 1.0, "E2EErrorCount + 1")
        await asyncio.sleep(0.2)
        after = car.statuses(since=car.now() - 0.15)
    assert all(v["E2EErrorCount"] == before + 1 for _, v in after)
    assert all(v["ShiftPhase"] == ShiftPhase.FIXED_GEAR and not v["FaultRxTimeout"] and not v["FaultE2E"]
               for _, v in after)


@pytest.mark.asyncio
async def test_three_missing_frames_set_rx_timeout_and_block_new_shift(codec, virtual_channel, node_factory):
    async with Rig(virtual_channel, codec, node_factory()) as rig:
        car = rig.car
        await asyncio.sleep(0.05)
        n0 = len(car.sent["ESC_WheelSpeeds"])
        car.skip.add("ESC_WheelSpeeds")
        await car.wait_for(lambda: len(car.sent.get("TSS_Shafts", [])) >= n0 + 3, 1.0, "three cycles")
        car.skip.clear()  # exactly three ESC frames missing
        t_fault = await car.wait_for(lambda: car.tcu.status["FaultRxTimeout"] == 1, 0.5, "FaultRxTimeout")
        car.car.target_gear = 2  # request an upshift while the input is INVALID
        await car.wait_for(lambda: car.tcu.phase is ShiftPhase.PRESELECT, 2.0, "shift after recovery")
        sts = car.statuses(since=t_fault)
    faulted = [v for _, v in sts if v["FaultRxTimeout"]]
    assert faulted and all(v["ShiftPhase"] == ShiftPhase.FIXED_GEAR for v in faulted)
    first_shift = next(i for i, (_, v) in enumerate(sts) if v["ShiftPhase"] == ShiftPhase.PRESELECT)
    assert not sts[first_shift][1]["FaultRxTimeout"]  # the shift starts only once inputs are valid
    assert all(v["ShiftPhase"] != SAFE for _, v in sts)


@pytest.mark.asyncio
async def test_second_sender_of_clutch_cmd_gives_safe_state(codec, virtual_channel, node_factory):
    async with Rig(virtual_channel, codec, node_factory()) as rig:
        car = rig.car
        rogue = can.Bus(interface="virtual", channel=virtual_channel)
        try:
            tx = E2ETransmitter(codec)
            t_inj = car.now()
            rogue.send(tx.frame("TCU_ClutchCmd", {"Clutch1PositionTarget": 12.0, "Clutch2PositionTarget": 12.0}))
            t_safe = await car.wait_for(lambda: car.tcu.phase is SAFE, 1.0, "SAFE_STATE")
        finally:
            rogue.shutdown()
        await asyncio.sleep(0.05)
    assert t_safe - t_inj <= 0.100
    assert car.tcu.status["FaultBus"] == 1
    assert car.tcu.clutch1_target_mm == 0.0 and car.tcu.clutch2_target_mm == 0.0


@pytest.mark.asyncio
async def test_frames_queued_before_the_first_cycle_are_discarded(codec, virtual_channel, node_factory, capsys):
    """Reception starts with the communication: frames the bus queued between its opening and the
    TCU's first cycle are stale backlog, discarded unread; a frame after the start is read. The
    frames carry an own TCU ID with bytes the TCU never sent, so each one read is an intrusion."""
    node = node_factory("pd")
    bus = can.Bus(interface="virtual", channel=virtual_channel)
    rogue = can.Bus(interface="virtual", channel=virtual_channel)
    tx = E2ETransmitter(codec)

    def forged() -> can.Message:
        return tx.frame("TCU_ClutchCmd", {"Clutch1PositionTarget": 12.0, "Clutch2PositionTarget": 12.0})

    stats, stop, ready = ServiceStats(), asyncio.Event(), asyncio.Event()
    task = None
    try:
        for _ in range(25):
            rogue.send(forged())
        task = asyncio.create_task(run_service(None, None, bus=bus, node=node, stop_event=stop, stats=stats,
                                               ready=ready.set, install_signal_handlers=False))
        await asyncio.wait_for(ready.wait(), 10.0)
        await asyncio.sleep(0.05)
        assert stats.rx_discarded_at_start == 25
        assert node.supervisor.counters().intrusions == 0 and not node.ladder.safe_state
        assert stats.cycles >= 1
        rogue.send(forged())  # after the start: read, and an intrusion as ever
        deadline = time.monotonic() + 2.0
        while node.supervisor.counters().intrusions == 0 and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
        assert node.supervisor.counters().intrusions == 1
        assert "intrusion" in (node.ladder.safe_reason or "")
    finally:
        stop.set()
        rc = await asyncio.wait_for(task, 5.0) if task is not None else None
        rogue.shutdown()
    assert rc == 0
    capsys.readouterr()


def test_start_up_drain_is_bounded_on_a_bus_that_never_runs_dry() -> None:
    class Flooded:
        def recv(self, timeout=None):
            return can.Message(arbitration_id=0x123)

    t = time.monotonic()
    assert drain_backlog(Flooded(), 0.02) > 0  # type: ignore[arg-type]
    assert time.monotonic() - t < 1.0


@pytest.mark.asyncio
async def test_send_errors_counted_retried_and_ten_in_a_row_safe_state(codec, virtual_channel, node_factory):
    bus = FlakyBus(channel=virtual_channel)
    async with Rig(virtual_channel, codec, node_factory(), tcu_bus=bus) as rig:
        car = rig.car
        bus.fail_next = 3  # three cycles fail (each cycle stops at its first failing send)
        await car.wait_for(lambda: rig.stats.send_errors == 3, 1.0, "3 send errors")
        n = len(car.records)
        await car.wait_for(lambda: len(car.records) >= n + 10, 1.0, "frames again (retried)")
        assert car.tcu.phase is not SAFE and car.tcu.status["FaultBus"] == 1
        bus.fail_next = 10
        await car.wait_for(lambda: rig.stats.send_errors == 13, 1.0, "10 more send errors")
        await car.wait_for(lambda: car.tcu.phase is SAFE, 1.0, "SAFE_STATE after 10 in a row")
    assert rig.node.ladder.send_errors == 13
    assert "send" in rig.node.last_outputs.safe_reason
    assert rig.rc == 0


@pytest.mark.asyncio
async def test_bus_failing_later_exits_1_with_message(codec, virtual_channel, node_factory, capsys):
    bus = FlakyBus(channel=virtual_channel)
    stats = ServiceStats()
    task = asyncio.create_task(run_service(None, None, bus=bus, node=node_factory("pd"), stats=stats,
                                           install_signal_handlers=False, fatal_send_errors=20))
    await asyncio.sleep(0.1)
    bus.fail_next = 10**6
    rc = await asyncio.wait_for(task, 3.0)
    assert rc == 1
    assert "CAN bus failed" in capsys.readouterr().err
    assert stats.send_errors >= 20


@pytest.mark.asyncio
async def test_bus_that_cannot_open_returns_3(capsys):
    rc = await asyncio.wait_for(run_service("udp_multicast", "239.1.2.3", install_signal_handlers=False), 5.0)
    assert rc == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ff11" in err[0]


@pytest.mark.asyncio
async def test_exception_in_cycle_sends_safe_frames_and_exits_1(codec, virtual_channel, node_factory, capsys):
    node = node_factory("pd")
    calls = {"n": 0}
    real_step = node.controller.step

    def flaky_step(inputs, t_s):
        calls["n"] += 1
        if calls["n"] == 20:
            raise ZeroDivisionError("boom")
        return real_step(inputs, t_s)

    node.controller.step = flaky_step
    bus = can.Bus(interface="virtual", channel=virtual_channel)
    spy = can.Bus(interface="virtual", channel=virtual_channel)
    try:
        rc = await asyncio.wait_for(run_service(None, None, bus=bus, node=node, install_signal_handlers=False), 5.0)
        frames = []
        while (m := spy.recv(timeout=0)) is not None:
            frames.append(m)
    finally:
        spy.shutdown()
    assert rc == 1
    assert "internal error" in capsys.readouterr().err
    last_status = [codec.decode(m.arbitration_id, m.data) for m in frames
                   if m.arbitration_id == codec.spec("TCU_Status").frame_id][-1]
    assert last_status["ShiftPhase"] == SAFE


@pytest.mark.asyncio
@pytest.mark.parametrize("mode", ["timerfd", "call_at", "hybrid"])
async def test_ticker_absolute_deadlines(mode):
    from tcu_service.ticker import Ticker, timerfd_available

    if mode == "timerfd" and not timerfd_available():
        pytest.skip("no timerfd on this platform")
    loop = asyncio.get_running_loop()
    ticks = []
    done = loop.create_future()

    def cb(tick):
        ticks.append(tick)
        if len(ticks) == 3:
            raise RuntimeError("a failing callback must not stop the ticker")
        if len(ticks) >= 30 and not done.done():
            done.set_result(None)

    old = loop.get_exception_handler()
    loop.set_exception_handler(lambda lp, ctx: None)
    tk = Ticker(loop, 0.01, cb, mode=mode)
    tk.start()
    try:
        await asyncio.wait_for(done, 5.0)
    finally:
        tk.stop()
        loop.set_exception_handler(old)
    assert tk.mode == mode
    # deadlines are t0 + k·10 ms (no drift), ticks are never early
    assert all(abs(t.deadline_s - (tk.t0 + t.index * 0.01)) < 1e-9 for t in ticks)
    assert all(t.lateness_s >= -1e-4 for t in ticks)
    assert statistics.median(t.lateness_s for t in ticks) < 0.005
    assert ticks[-1].index + 1 >= len(ticks)


@pytest.mark.asyncio
async def test_other_side_restarting_in_fixed_gear_tcu_waits_then_resumes(codec, virtual_channel, node_factory):
    async with Rig(virtual_channel, codec, node_factory()) as rig:
        car = rig.car
        everything = {"HCU_Request", "EMS_Engine", "MCU_Motor", "ESC_WheelSpeeds", "CAS_Clutch", "TSS_Shafts"}
        car.skip |= everything  # the rest bus disappears
        t_gone = car.now()
        await asyncio.sleep(0.3)
        waiting = car.statuses(since=t_gone + 0.15)
        car.skip.clear()
        await car.wait_for(lambda: car.tcu.status["FaultRxTimeout"] == 0, 1.0, "inputs valid again")
        await asyncio.sleep(0.05)
        during = car.statuses(since=t_gone)  # before the shutdown's SAFE_STATE frames
        gear, clutch1 = car.tcu.current_gear, car.tcu.clutch1_target_mm
    assert waiting and all(v["ShiftPhase"] == ShiftPhase.FIXED_GEAR and v["FaultRxTimeout"] for _, v in waiting)
    assert all(v["ShiftPhase"] != SAFE for _, v in during)
    assert gear == 1 and clutch1 > 2.5  # back in 1st, clutch clamped again
    assert rig.node.ladder.rest_bus_losses == 1


@pytest.mark.asyncio
async def test_timing_log_and_frames_sent_counter(codec, virtual_channel, node_factory, tmp_path):
    """--timing-log: one deadline/wake/stepped row per cycle, one send row per frame (with its
    bytes), wake-up never before the deadline; frames_sent counts every accepted frame."""
    path = tmp_path / "tcu_timing.csv"
    async with Rig(virtual_channel, codec, node_factory(), timing_log=str(path)) as rig:
        await asyncio.sleep(0.3)
    assert rig.rc == 0
    lines = path.read_text().splitlines()
    assert lines[0] == "kind,cycle,arbitration_id,t_wall,data_hex"
    rows = [ln.split(",") for ln in lines[1:]]
    kinds = [r[0] for r in rows]
    cycles = rig.stats.cycles
    assert kinds.count("deadline") == kinds.count("wake") == kinds.count("stepped") == cycles
    sends = [r for r in rows if r[0] == "send"]
    assert len(sends) >= 4 * cycles and all(len(bytes.fromhex(r[4])) == 8 for r in sends)
    dl = [float(r[3]) for r in rows if r[0] == "deadline"]
    wk = [float(r[3]) for r in rows if r[0] == "wake"]
    assert all(w >= d - 1e-6 for d, w in zip(dl, wk))
    assert abs(dl[0] - time.time()) < 60  # wall clock
    n_safe = rig.stats.frames_sent - len(sends)
    assert n_safe in (4, 5)  # the safe-state frames (not in the timing log)


def test_cli_timing_and_gc_options_parse():
    from tcu_service.cli import build_parser

    a = build_parser().parse_args(["run", "--rt-priority", "50", "--gc", "off", "--timing-log", "t.csv"])
    assert (a.rt_priority, a.gc, a.timing_log) == (50, "off", "t.csv")
    a = build_parser().parse_args(["run"])
    assert (a.rt_priority, a.gc, a.timing_log) == (None, "freeze", None)


def test_lateness_stats_are_exact_to_a_microsecond_in_bounded_memory() -> None:
    """Percentiles from the fixed histogram match the sorted-list definition to the 1 µs bin;
    the footprint does not grow with the number of cycles (the 1 h soak leak)."""
    import random
    import sys

    from tcu_service.ticker import LatenessStats

    rng = random.Random(1)
    values = [rng.expovariate(1 / 0.0002) for _ in range(20_000)] + [0.035]  # one beyond the range
    st = LatenessStats()
    size0 = sys.getsizeof(st._bins)
    for v in values:
        st.add_s(v)
    s = sorted(values)

    def q(p: float) -> float:
        return s[min(len(s) - 1, int(p * (len(s) - 1) + 0.5))]

    out = st.summary()
    assert out["n"] == len(values) and out["max_ms"] == 35.0
    assert abs(out["p50_ms"] - q(0.5) * 1e3) <= 1e-3 and abs(out["p99_ms"] - q(0.99) * 1e3) <= 1e-3
    assert abs(out["mean_ms"] - sum(values) / len(values) * 1e3) < 1e-9
    assert sys.getsizeof(st._bins) == size0
