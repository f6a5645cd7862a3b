"""Diagnostic work vs the 10 ms tick: :class:`tcu_service.diag.slots.TickSlots` (work only where
it cannot delay a tick), the cheap per-cycle path of the fault memory (``report_many`` ≡
``report``) and the ticker's next deadline."""

from __future__ import annotations

import asyncio
import io
import random
import time

import pytest

from hevcan.diag import ids
from tcu_service.diag.hook import DiagHook
from tcu_service.diag.memory import FaultMemory
from tcu_service.diag.slots import BUDGET_S, GUARD_S, TickSlots, slot_open
from tcu_service.ticker import Ticker, timerfd_available


def test_slot_open_needs_the_guard_before_the_tick_and_budget_left() -> None:
    assert slot_open(0.009, 0.0)
    assert slot_open(GUARD_S, 0.0)
    assert not slot_open(GUARD_S - 1e-6, 0.0)
    assert not slot_open(-0.001, 0.0)  # the tick is due / late
    assert not slot_open(0.009, BUDGET_S)


def test_report_many_is_report_for_every_result() -> None:
    rng = random.Random(7)
    a, b = FaultMemory(), FaultMemory()
    keys = [d.key for d in ids.DTCS]
    snap = {ids.DID_SNAP_SPEED: {"vehicle_speed_kmh": 1.0}}
    for cycle in range(30):
        for _ in range(rng.randrange(1, 120)):
            # runs of the same result per key (steady states) with changes in between
            results = {k: rng.choice((True, False, None)) if rng.random() < 0.1 else
                       (True if k.startswith("lost") and cycle % 3 == 0 else False) for k in keys}
            changed_a = False
            for k, r in results.items():
                changed_a = a.report(k, r, lambda d: dict(snap)) or changed_a
            assert b.report_many(results, lambda d: dict(snap)) == changed_a
            assert a.revision == b.revision and a.events == b.events
        if cycle % 10 == 9:
            a.clear()
            b.clear()
        a.start_operation_cycle()
        b.start_operation_cycle()
        assert a.to_json() == b.to_json()
        assert [r.fdc for r in a.records.values()] == [r.fdc for r in b.records.values()]


class _Clock:
    """The next tick's deadline, always ``until_s`` from now (so a loaded host that runs the test
    slowly cannot close or open a slot behind its back)."""

    def __init__(self, until_s: float) -> None:
        self.until_s = until_s

    def __call__(self) -> float:
        return time.monotonic() + self.until_s


@pytest.mark.asyncio
async def test_work_waits_for_the_slot_after_the_tick_when_the_tick_is_near() -> None:
    loop = asyncio.get_running_loop()
    near = _Clock(GUARD_S / 2)  # inside the guard window
    slots = TickSlots(loop, near)
    ran: list[str] = []
    slots.submit(lambda: ran.append("a"))
    slots.submit(lambda: ran.append("b"))
    await asyncio.sleep(0.005)
    assert ran == [] and slots.deferred == 2 and slots.pending() == 2
    near.until_s = 0.009  # the tick ran: the next one is a period away
    slots.after_tick()
    for _ in range(10):
        await asyncio.sleep(0)
    assert ran == ["a", "b"] and slots.pending() == 0 and slots.overlaps == 0 and slots.units == 2


@pytest.mark.asyncio
async def test_budget_per_period_defers_the_rest_to_the_next_tick() -> None:
    loop = asyncio.get_running_loop()
    clock = _Clock(0.009)
    slots = TickSlots(loop, clock, budget_s=0.002)

    def busy() -> None:
        end = time.monotonic() + 0.0015
        while time.monotonic() < end:
            pass

    for _ in range(3):
        slots.submit(busy)
    for _ in range(10):
        await asyncio.sleep(0)
    # 1 or 2 units (a loaded host stretches one past the budget), never all 3 × 1.5 ms in 2 ms
    assert 1 <= slots.units <= 2 and slots.pending() == 3 - slots.units
    assert slots.spent_s >= 0.002
    for _ in range(3):  # each tick opens a new period's budget
        slots.after_tick()
        for _ in range(10):
            await asyncio.sleep(0)
    assert slots.units == 3 and slots.pending() == 0


@pytest.mark.asyncio
async def test_ticker_next_deadline_is_the_following_tick_during_the_callback() -> None:
    loop = asyncio.get_running_loop()
    seen: list[tuple[float, float]] = []
    ticker: Ticker

    def on_tick(tick) -> None:
        seen.append((tick.deadline_s, ticker.next_deadline_s()))
        if len(seen) >= 3:
            ticker.stop()

    for mode in ("call_at", "timerfd") if timerfd_available() else ("call_at",):
        seen.clear()
        ticker = Ticker(loop, 0.01, on_tick, mode=mode)
        ticker.start()
        assert ticker.next_deadline_s() == ticker.t0
        for _ in range(100):
            if not ticker.running:
                break
            await asyncio.sleep(0.01)
        assert len(seen) >= 3, mode
        for deadline, nxt in seen:
            assert nxt == pytest.approx(deadline + 0.01), mode
        assert ticker.next_deadline_s() == float("inf")


@pytest.mark.asyncio
async def test_queued_consecutive_frames_keep_the_peers_stmin_on_the_bus() -> None:
    import can

    from hevcan.diag.transport import AsyncIsoTp, IsoTpConfig

    loop = asyncio.get_running_loop()
    rng = random.Random(3)
    sent: list[tuple[float, can.Message]] = []

    def gate(fn) -> None:  # every unit waits 0–4 ms for its slot, as TickSlots may make it
        loop.call_later(rng.uniform(0.0, 0.004), fn)

    tp = AsyncIsoTp(loop, IsoTpConfig(), lambda m: sent.append((time.monotonic(), m)), lambda p, f: None,
                    run_soon=gate)
    payload = bytes(range(100))  # first frame + 14 consecutive frames
    tp.send(payload)
    for _ in range(100):
        if sent:
            break
        await asyncio.sleep(0.001)
    assert sent and sent[0][1].data[0] >> 4 == 0x1  # the first frame
    stmin_ms = 5
    tp.feed(can.Message(arbitration_id=0x7E1, is_extended_id=False,
                        data=bytes((0x30, 0x00, stmin_ms, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA))))  # CTS, BS 0
    for _ in range(400):
        if len(sent) >= 15:
            break
        await asyncio.sleep(0.002)
    tp.close()
    cfs = [(t, m) for t, m in sent if m.data[0] >> 4 == 0x2]
    assert len(cfs) == 14
    assert b"".join(bytes(m.data[1:]) for _, m in cfs)[:94] == payload[6:]
    gaps = [b[0] - a[0] for a, b in zip(cfs, cfs[1:])]
    assert min(gaps) >= stmin_ms / 1000 - 2e-4, gaps


@pytest.mark.asyncio
async def test_store_snapshot_is_encoded_in_a_slot_and_flushed_on_close(tmp_path) -> None:
    import io
    import json

    loop = asyncio.get_running_loop()
    path = tmp_path / "dtc.json"
    hook = DiagHook(path, log=io.StringIO())
    clock = _Clock(GUARD_S / 2)  # a tick is due: no slot
    hook.attach(loop, lambda m: None, lambda: 0.0, next_tick_s=clock)
    done = hook.write_vin("WVWZZZ1KZAW000001")
    await asyncio.sleep(0.05)
    assert not done() and hook.slots is not None and hook.slots.pending() == 1  # waits for its slot
    clock.until_s = 0.009
    hook.after_tick()
    for _ in range(200):
        if done():
            break
        await asyncio.sleep(0.005)
    assert done() and json.loads(path.read_text())["vin"] == "WVWZZZ1KZAW000001"
    clock.until_s = GUARD_S / 2
    hook.write_vin("WVWZZZ1KZAW000002")  # still waiting for a slot when the TCU stops
    hook.close()
    assert json.loads(path.read_text())["vin"] == "WVWZZZ1KZAW000002"


@pytest.mark.asyncio
async def test_hook_summary_line_reports_the_slot_work(tmp_path) -> None:
    hook = DiagHook(tmp_path / "dtc.json", log=io.StringIO())
    assert hook.summary_line() == ""  # no slot scheduler: nothing to report
    loop = asyncio.get_running_loop()
    hook.slots = TickSlots(loop, _Clock(0.009))
    assert hook.summary_line() == ""  # attached but idle
    hook.slots.submit(lambda: None)
    for _ in range(10):
        await asyncio.sleep(0)
    line = hook.summary_line()
    assert line.startswith("diagnostic work 1 units p99 ") and "0 overlapping a tick" in line
