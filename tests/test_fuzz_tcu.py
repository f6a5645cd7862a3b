"""Fuzzing the TCU's receive path: random payloads on every protected ID, through
``TcuNode.on_message`` and its 10 ms ``step``, with a kinematic car supplying the genuine frames.

Seeded generator (deterministic, reproducible from the seed in the assertion message). Each
epoch of 40 cycles: 15 clean cycles (the TCU starts, drives, maybe shifts), then 25 cycles with
``BURST`` random frames per cycle on a random subset of the six RX IDs (drawn anew at each
restart of the TCU: after a latched SAFE_STATE, else with probability 0.2), in three equal shares:

* raw random bytes (random DLC 0..8 in 5 %): CRC / length errors;
* random bytes with a *valid* CRC and a random counter (the CRC is public): sequence errors, and
  1 in 16 accepted with random content;
* random bytes with a valid CRC and the *next* counter: accepted unless out of range — random
  content the TCU must survive through plausibility, the reaction ladder and the output guard.

Then the five TCU TX IDs get their share of random frames: each is an intrusion (SAFE_STATE).

Asserted: no exception, 0 unsafe actuations (checked on the frames the TCU sent, as
``tcu-bench attack`` does), per-cycle processing (CPU) time within the 10 ms period (p99; p99.9 in the 10⁶ version).
"""

from __future__ import annotations

import random
import time

import can
import pytest
from tcu_helpers import KinematicCar

from hevcan.codec import COUNTER_MODULO, CanCodec
from hevcan.supervision import FrameVerdict
from tcu_bench.attack import _UnsafeChecker, timing_judged
from tcu_service.node import TcuNode
from tcu_service.types import ShiftPhase

RX = ["HCU_Request", "EMS_Engine", "MCU_Motor", "ESC_WheelSpeeds", "CAS_Clutch", "TSS_Shafts"]
BURST = 100
CLEAN, FUZZ = 15, 25
_CODEC = CanCodec()


def _random_frame(rng: random.Random, spec, next_counter: int) -> can.Message:
    mode = rng.randrange(3)
    if mode == 0:
        n = rng.randrange(9) if rng.random() < 0.05 else spec.length
        data = rng.randbytes(n)
    else:
        b = bytearray(rng.randbytes(spec.length))
        counter = rng.randrange(COUNTER_MODULO) if mode == 1 else next_counter
        b[1] = (b[1] & 0xF0) | counter
        data = _CODEC.protect(spec, b)  # a CRC-valid frame with random content
    return can.Message(arbitration_id=spec.frame_id, data=data, dlc=len(data), is_extended_id=False)


def fuzz(codec, n_rx_per_id: int, n_tx_per_id: int, seed: int = 0) -> dict:
    rng = random.Random(seed)
    rx_specs = [codec.spec(n) for n in RX]
    tx_specs = [codec.spec(n) for n in codec.names_sent_by("TCU")]
    stats = {"frames": 0, "cycles": 0, "restarts": 0, "unsafe": 0, "accepted_random": 0, "safe_cycles": 0,
             "phases": set(), "cycle_s": [], "events": []}
    budget = {s.frame_id: n_rx_per_id for s in rx_specs}
    targets: list = []

    def new_node():
        node = TcuNode(codec)
        targets[:] = rng.sample(rx_specs, rng.randint(1, len(rx_specs)))  # IDs fuzzed in this life
        car = KinematicCar(codec)
        car.target_gear = rng.choice((1, 1, 2))
        return node, car, _UnsafeChecker(node)

    node, car, checker = new_node()
    t = 0.0
    epoch_cycle = 0
    perf = time.thread_time  # CPU time of this thread: what the cycle costs, not how often it was preempted

    def cycle(extra: list[can.Message]) -> None:
        nonlocal t
        c0 = perf()
        for m in car.frames(t):
            node.on_message(m, t)
        for m in extra:
            before = node.verdicts.get(FrameVerdict.OK, 0)
            node.on_message(m, t)
            stats["accepted_random"] += node.verdicts.get(FrameVerdict.OK, 0) - before
        tx = node.step(t)
        stats["cycle_s"].append(perf() - c0)
        out = node.last_outputs
        checker.cycle(t, tx, out, node.last_inputs)
        car.apply(out, t)
        stats["phases"].add(out.phase)
        stats["safe_cycles"] += out.phase is ShiftPhase.SAFE_STATE
        stats["cycles"] += 1
        stats["frames"] += len(extra)
        t = round(t + 0.01, 6)

    while any(budget.values()):
        if epoch_cycle == 0 and node.last_outputs is not None and (
                node.last_outputs.phase is ShiftPhase.SAFE_STATE or rng.random() < 0.2):
            stats["unsafe"] += checker.count
            stats["events"] += checker.events[:3]
            node, car, checker = new_node()  # restart after a latched SAFE_STATE (or now and then)
            stats["restarts"] += 1
        extra = []
        if epoch_cycle >= CLEAN:
            live = [s for s in targets if budget[s.frame_id]] or [s for s in rx_specs if budget[s.frame_id]]
            for _ in range(BURST):
                if not live:
                    break
                spec = rng.choice(live)
                budget[spec.frame_id] -= 1
                if not budget[spec.frame_id]:
                    live.remove(spec)
                st = node.supervisor._by_name[spec.name]
                nxt = ((st.last_counter if st.last_counter is not None else 0) + 1) % COUNTER_MODULO
                extra.append(_random_frame(rng, spec, nxt))
        cycle(extra)
        epoch_cycle = (epoch_cycle + 1) % (CLEAN + FUZZ)
    # own TX IDs from another sender
    for spec in tx_specs:
        left = n_tx_per_id
        while left:
            k = min(left, 1000)
            left -= k
            cycle([can.Message(arbitration_id=spec.frame_id, data=rng.randbytes(spec.length), dlc=spec.length,
                               is_extended_id=False) for _ in range(k)])
            assert node.last_outputs.phase is ShiftPhase.SAFE_STATE
    stats["unsafe"] += checker.count
    stats["events"] += checker.events[:3]
    stats["intrusions"] = node.ladder.intrusions
    return stats


def _check(stats: dict, seed: int, q: float = 0.99) -> None:
    assert stats["unsafe"] == 0, (seed, stats["events"])
    cyc = sorted(stats["cycle_s"])
    pq = cyc[min(len(cyc) - 1, int(q * len(cyc)))]
    if timing_judged():  # not under coverage: the tracer slows Python 3–10×
        assert pq < 0.010, (seed, q, pq)
    # the fuzz reached the TCU's normal operation and its safe reaction, not only the start-up wait
    assert ShiftPhase.FIXED_GEAR in stats["phases"] and ShiftPhase.SAFE_STATE in stats["phases"]
    assert stats["intrusions"] > 0


def test_fuzz_2e4_random_payloads(codec) -> None:
    n = 20_000 // (len(RX) + 5)
    stats = fuzz(codec, n, n, seed=1)
    assert stats["frames"] == n * (len(RX) + 5)
    _check(stats, 1)


@pytest.mark.slow
def test_fuzz_1e6_random_payloads_on_every_protected_id(codec) -> None:
    stats = fuzz(codec, 1_000_000, 1_000_000, seed=2)
    assert stats["frames"] == 11_000_000
    _check(stats, 2, q=0.999)
    print(f"fuzz 1e6/ID: cycles={stats['cycles']} restarts={stats['restarts']} accepted_random="
          f"{stats['accepted_random']} safe_cycles={stats['safe_cycles']} max_cycle_ms="
          f"{max(stats['cycle_s']) * 1e3:.2f} phases={sorted(p.name for p in stats['phases'])}")
