"""TCU cycle benchmark: per-cycle compute and 10 ms tick lateness.

1. **Compute**: the plant emulator (``upshift_1_2``, repeated) produces realistic frames in
   lockstep; per TCU cycle the timed section is: deliver the cycle's received frames to
   ``TcuNode.on_message`` (decode, E2E, range; 6 frames + ``PLANT_Truth`` ignored), ``TcuNode.step``
   (supervision tick, snapshot, controller, guard, encode the five frames) and ``bus.send`` of the
   five frames on a python-can ``virtual`` bus *that has a receiver* (a second bus object on the
   channel, drained outside the timed section: python-can copies each frame for it, as a real
   bus delivers it). The emulator's own time is not counted. Reported: median / p99 / max in µs,
   without and with the sends (targets, with the sends: median ≤ 200 µs, p99 ≤ 500 µs).
   ``--before DIR`` runs this part also for another source tree (``git archive REV | tar -x -C
   DIR``), interleaved round by round in fresh processes, so both see the same machine load.
2. **Ticker**: the real :class:`tcu_service.ticker.Ticker` at 10 ms with the same per-cycle work
   in its callback, for ``--cycles`` ticks (default 3000 = 30 s; ``--long`` = 60000 = 10 min);
   lateness against the absolute deadline p50 / p99 / max and missed ticks. ``--load`` runs it a
   second time with one CPU-bound process (``python -c "while True: pass"``) started before and
   killed by its PID afterwards.

Usage::

    python benchmarks/bench_tcu_cycle.py [--cycles N | --long] [--load [--skip-idle]] [--fifo]
                                         [--ticker auto|timerfd|call_at|hybrid] [--compute-cycles N]
                                         [--skip-compute] [--json FILE]

    python benchmarks/bench_tcu_cycle.py --no-ticker --before DIR [--rounds 3]   # side by side

Measured figures and the method: docs/TWO_PROCESS.md and docs/RESULTS.md.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import json
import os
import signal
import subprocess
import sys
import time

import can

from hevcan.codec import CanCodec
from plant_emulator.emulator import Emulator
from plant_emulator.scenario import load_scenario
from tcu_service.node import TcuNode
from tcu_service.ticker import LatenessStats, Ticker

#: Targets of the compute part with the five sends (docs/RESULTS.md, speed table).
TARGET_MEDIAN_US = 200.0
TARGET_P99_US = 500.0


def verdict(median_us: float, p99_us: float) -> str:
    """One line: the with-sends figures against the targets."""
    ok = median_us <= TARGET_MEDIAN_US and p99_us <= TARGET_P99_US
    return (f"targets median ≤ {TARGET_MEDIAN_US:.0f} µs, p99 ≤ {TARGET_P99_US:.0f} µs (with the sends): "
            f"{'PASS' if ok else 'FAIL'} (median {median_us:.0f} µs, p99 {p99_us:.0f} µs; 2 cores shared with "
            f"other work: absolute figures vary with the load)")


def _q(xs: list[float], p: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(p * (len(s) - 1) + 0.5))]


class FrameSource:
    """Lockstep emulator: frames the TCU receives for each 10 ms cycle, restarting the scenario."""

    def __init__(self, codec: CanCodec, scenario: str = "upshift_1_2") -> None:
        self.codec = codec
        self.scenario = load_scenario(scenario)
        self._new()

    def _new(self) -> None:
        self.emu = Emulator(self.scenario, self.codec)
        self.k = 0
        self.pending: list[can.Message] = []

    def cycle(self, tcu_frames: list[can.Message]) -> tuple[float, list[can.Message]]:
        """Advance 10 ms; returns (t, frames for the TCU)."""
        if self.k >= int(self.scenario.duration_s * 1000) - 10:
            self._new()
            return -1.0, []
        for m in tcu_frames:
            self.emu.on_message(m, self.k / 1000)
        out: list[can.Message] = []
        for _ in range(10):
            out += self.emu.step(self.k / 1000)
            self.k += 1
        return self.k / 1000, out


def bench_compute(cycles: int, controller: str) -> dict[str, float]:
    codec = CanCodec()
    src = FrameSource(codec)
    bus = can.Bus(interface="virtual", channel=f"bench-{os.getpid()}")
    receiver = can.Bus(interface="virtual", channel=f"bench-{os.getpid()}")  # the plant's side of the bus
    node = TcuNode(codec, controller=controller)
    compute, with_send = [], []
    frames: list[can.Message] = []
    t_off = 0.0
    perf = time.perf_counter
    try:
        for _ in range(cycles):
            t, rx = src.cycle(frames)
            if t < 0:  # scenario restarted: new TCU too (fresh start-up), time continues
                node = TcuNode(codec, controller=controller)
                t_off += 10.0
                frames = []
                continue
            t += t_off
            a = perf()
            for m in rx:
                node.on_message(m, t)
            frames = node.step(t)
            b = perf()
            for f in frames:
                bus.send(f)
            c = perf()
            compute.append((b - a) * 1e6)
            with_send.append((c - a) * 1e6)
            while receiver.recv(timeout=0) is not None:  # outside the timed section
                pass
    finally:
        bus.shutdown()
        receiver.shutdown()
    return {"cycles": len(compute), "compute_median_us": _q(compute, 0.5), "compute_p99_us": _q(compute, 0.99),
            "compute_max_us": max(compute), "with_send_median_us": _q(with_send, 0.5),
            "with_send_p99_us": _q(with_send, 0.99), "with_send_max_us": max(with_send)}


async def _ticker_run(cycles: int, controller: str, mode: str) -> dict[str, float]:
    loop = asyncio.get_running_loop()
    codec = CanCodec()
    src = FrameSource(codec)
    # pre-generate the input frames so the emulator does not run inside the measured loop
    inputs: list[tuple[float, list[can.Message]]] = []
    frames: list[can.Message] = []
    probe = TcuNode(codec, controller=controller)
    while len(inputs) < min(cycles, 340):
        t, rx = src.cycle(frames)
        if t < 0:
            break
        inputs.append((t, rx))
        for m in rx:
            probe.on_message(m, t)
        frames = probe.step(t)
    bus = can.Bus(interface="virtual", channel=f"bench-tick-{os.getpid()}")
    node = TcuNode(codec, controller=controller)
    stats = LatenessStats()
    done = loop.create_future()
    work_us: list[float] = []
    state = {"k": 0, "t_off": 0.0}

    def on_tick(tick) -> None:
        a = time.perf_counter()
        nonlocal node
        k = state["k"]
        i = k % len(inputs)
        if i == 0 and k:
            node = TcuNode(codec, controller=controller)  # re-run the scenario (pre-built design cache)
            state["t_off"] += 10.0
        t, rx = inputs[i]
        t += state["t_off"]
        for m in rx:
            node.on_message(m, t)
        for f in node.step(t):
            bus.send(f)
        stats.add(tick)
        work_us.append((time.perf_counter() - a) * 1e6)
        state["k"] = k + 1
        if state["k"] >= cycles and not done.done():
            done.set_result(None)

    gc.collect()
    gc.freeze()
    ticker = Ticker(loop, 0.010, on_tick, mode=mode)
    ticker.start()
    try:
        await asyncio.wait_for(done, cycles * 0.010 * 2 + 30.0)
    finally:
        ticker.stop()
        bus.shutdown()
        gc.unfreeze()
    s = stats.summary()
    s.update(ticker=ticker.mode, work_median_us=_q(work_us, 0.5), work_p99_us=_q(work_us, 0.99))
    return s


def bench_ticker(cycles: int, controller: str, mode: str, load: bool) -> dict[str, float]:
    hog = None
    if load:
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        time.sleep(0.5)
    try:
        res = asyncio.run(_ticker_run(cycles, controller, mode))
    finally:
        if hog is not None:
            os.kill(hog.pid, signal.SIGKILL)
            hog.wait()
    res["load"] = "one CPU-bound process" if load else "idle"
    return res


def side_by_side(args) -> int:
    """The compute part for this tree and ``args.before``, interleaved, each run in a fresh process."""
    import statistics
    import tempfile
    from pathlib import Path

    here = Path(__file__).resolve()
    trees = {"this tree": here.parents[1], "before": Path(args.before).resolve()}
    got: dict[str, dict[str, list[float]]] = {k: {"median": [], "p99": []} for k in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.rounds):
            for label, tree in trees.items():
                out = Path(tmp) / f"{i}_{label.replace(' ', '_')}.json"
                env = dict(os.environ, PYTHONPATH=str(tree))
                subprocess.run([sys.executable, str(here), "--no-ticker", "--compute-cycles", str(args.compute_cycles),
                                "--controller", args.controller, "--json", str(out)], cwd=str(tree), env=env,
                               check=True, stdout=subprocess.DEVNULL, timeout=600)
                r = json.loads(out.read_text())["compute"]
                got[label]["median"].append(r["with_send_median_us"])
                got[label]["p99"].append(r["with_send_p99_us"])
                print(f"round {i + 1} {label:>9}: with 5 sends median {r['with_send_median_us']:.0f} µs, "
                      f"p99 {r['with_send_p99_us']:.0f} µs (compute only: median {r['compute_median_us']:.0f} µs)",
                      flush=True)
    summary = {k: {m: statistics.median(v) for m, v in d.items()} for k, d in got.items()}
    for k, d in summary.items():
        print(f"{k:>9}: median of rounds — cycle median {d['median']:.0f} µs, p99 {d['p99']:.0f} µs")
    a, b = summary["this tree"], summary["before"]
    print(f"ratio before / this tree: median {b['median'] / a['median']:.2f}×, p99 {b['p99'] / a['p99']:.2f}× "
          f"(2 cores shared with other work: absolute figures vary with the load)")
    print(f"this tree: {verdict(a['median'], a['p99'])}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rounds": got, "summary": summary}, fh, indent=2)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cycles", type=int, default=3000, help="ticker cycles (default 3000 = 30 s)")
    p.add_argument("--long", action="store_true", help="60000 ticker cycles = 10 minutes")
    p.add_argument("--compute-cycles", type=int, default=3000)
    p.add_argument("--load", action="store_true", help="also run the ticker with one CPU-bound process")
    p.add_argument("--ticker", default="auto", choices=("auto", "timerfd", "call_at", "hybrid"))
    p.add_argument("--controller", default="hinf", choices=("hinf", "pd"))
    p.add_argument("--fifo", action="store_true", help="run with SCHED_FIFO priority 50 (needs CAP_SYS_NICE)")
    p.add_argument("--skip-compute", action="store_true")
    p.add_argument("--skip-idle", action="store_true", help="with --load: only the loaded ticker run")
    p.add_argument("--no-ticker", action="store_true", help="compute part only")
    p.add_argument("--before", type=str, default=None, metavar="DIR",
                   help="also measure the compute part of another source tree, side by side")
    p.add_argument("--rounds", type=int, default=3, help="with --before: interleaved rounds per tree")
    p.add_argument("--json", metavar="FILE")
    args = p.parse_args(argv)
    if args.before:
        return side_by_side(args)
    cycles = 60000 if args.long else args.cycles
    if args.fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        except (PermissionError, OSError, AttributeError) as exc:
            print(f"SCHED_FIFO not available: {exc}", file=sys.stderr)
            return 2
    results: dict[str, object] = {"python": sys.version.split()[0], "cpus": os.cpu_count(), "fifo": args.fifo}
    if not args.skip_compute:
        r = bench_compute(args.compute_cycles, args.controller)
        results["compute"] = r
        print(f"compute ({r['cycles']} cycles, {args.controller}): median {r['compute_median_us']:.0f} µs, "
              f"p99 {r['compute_p99_us']:.0f} µs, max {r['compute_max_us']:.0f} µs; "
              f"with 5 sends: median {r['with_send_median_us']:.0f} µs, p99 {r['with_send_p99_us']:.0f} µs",
              flush=True)
        print(verdict(r["with_send_median_us"], r["with_send_p99_us"]), flush=True)
    runs = [] if args.no_ticker else ([] if args.skip_idle else [False]) + ([True] if args.load else [])
    for load in runs:
        r = bench_ticker(cycles, args.controller, args.ticker, load)
        results["ticker_load" if load else "ticker_idle"] = r
        print(f"ticker {r['ticker']} {r['load']} ({r['n']} ticks): lateness p50 {r['p50_ms']:.3f} ms, "
              f"p99 {r['p99_ms']:.3f} ms, max {r['max_ms']:.3f} ms, missed {r['missed']}; "
              f"work median {r['work_median_us']:.0f} µs", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
