"""Diagnostics vs the 10 ms tick: tick lateness idle and with a tester sending back to back.

One process, python-can ``virtual`` bus: ``run_service`` (the ``tcu-service run`` shell) with a
:class:`tcu_service.diag.hook.DiagHook`, the kinematic test car (``tests/tcu_helpers.CarOnBus``)
sending the six input frames every 10 ms, and a udsoncan tester in a thread
(``tcu_diag.client.DiagClient``) that, while active, sends requests back to back with no pause:
ReadDataByIdentifier of all identification DIDs (multi-frame response), ReadDTCInformation 0x0A
(every DTC: multi-frame), 0x19 0x02, TesterPresent. Phases alternate idle / tester
(``--phase-s`` each, ``--rounds`` pairs) so a drifting machine load hits both alike; the TCU's
own tick lateness (:class:`tcu_service.ticker.LatenessStats`) is collected per phase.

The tester shares the process (GIL) with the TCU here: a worst case compared with a tester on
another machine or process, where only the bus traffic and the server's work remain.

``--processes``: the realistic set-up instead — ``tcu-service run`` and a tester *process*
(a udsoncan loop, same requests, back to back) over ``udp_multicast`` inside a private network
namespace (:func:`tcu_bench.netns.netns_command`). Each phase is one ``tcu-service run
--duration S`` (no rest bus: the 10 ms tick runs all the same); its exit line reports the tick
lateness p50/p99/max; phases alternate without and with the tester.

Usage::

    python benchmarks/bench_diag.py [--phase-s 10] [--rounds 2] [--processes] [--json FILE]
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import can

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from hevcan.codec import CanCodec  # noqa: E402
from hevcan.diag import ids  # noqa: E402
from tcu_diag.client import DiagClient  # noqa: E402
from tcu_service.diag.hook import DiagHook  # noqa: E402
from tcu_service.node import TcuNode  # noqa: E402
from tcu_service.service import ServiceStats, run_service  # noqa: E402
from tcu_service.ticker import LatenessStats  # noqa: E402
from tcu_helpers import CarOnBus  # noqa: E402


def tester(channel: str, active: threading.Event, done: threading.Event, counts: dict) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        with DiagClient(bus, timeout_s=1.0) as c:
            while not done.is_set():
                if not active.wait(0.05):
                    continue
                try:
                    c.read_data_by_identifier(list(ids.IDENTIFICATION_DIDS))
                    c.get_supported_dtc()
                    c.get_dtc_by_status_mask(0x2F)
                    c.tester_present()
                    counts["requests"] += 4
                except Exception:  # noqa: BLE001 - a late answer on a loaded machine: count, go on
                    counts["errors"] += 1
    finally:
        bus.shutdown()


async def main(args: argparse.Namespace) -> dict:
    channel = "bench-diag"
    codec = CanCodec()
    store = Path(tempfile.mkdtemp()) / "dtc.json"
    node = TcuNode(diag=DiagHook(store, log=io.StringIO()))
    stats = ServiceStats()
    stop = asyncio.Event()
    ready = asyncio.Event()
    tcu_bus = can.Bus(interface="virtual", channel=channel)
    car_bus = can.Bus(interface="virtual", channel=channel)
    car = CarOnBus(car_bus, codec)
    svc = asyncio.create_task(run_service(None, None, bus=tcu_bus, node=node, stop_event=stop, stats=stats,
                                          install_signal_handlers=False, ready=ready.set, out=io.StringIO()))
    await asyncio.wait_for(ready.wait(), 30)
    car_task = asyncio.create_task(car.run(phase_s=0.005))
    active, done = threading.Event(), threading.Event()
    counts = {"requests": 0, "errors": 0}
    # the TCU's own diagnostic work: per request (ISO-TP reassembly → UDS → response frames) and
    # per cycle (fault tests, memory, store hand-over), timed where it runs (the loop thread)
    hook = node.diag
    work = {"request": [], "cycle": []}
    on_request, on_cycle = hook._on_request, hook.on_cycle

    def timed_request(payload, functional):
        t = time.perf_counter()
        on_request(payload, functional)
        work["request"].append(time.perf_counter() - t)

    def timed_cycle(*a):
        t = time.perf_counter()
        r = on_cycle(*a)
        work["cycle"].append(time.perf_counter() - t)
        return r

    hook._on_request = timed_request
    hook.on_cycle = timed_cycle
    if hook.transport is not None:
        hook.transport.on_request = timed_request
    th = threading.Thread(target=tester, args=(channel, active, done, counts), daemon=True)
    th.start()
    await asyncio.sleep(2.0)  # start-up settles
    phases: dict[str, list[LatenessStats]] = {"idle": [], "tester": []}
    requests = 0
    overruns = {"idle": 0, "tester": 0}
    try:
        for _ in range(args.rounds):
            for name in ("idle", "tester"):
                (active.set if name == "tester" else active.clear)()
                await asyncio.sleep(0.2)  # the tester's last request of the previous phase ends
                stats.lateness = LatenessStats()
                r0, o0 = counts["requests"], stats.overruns
                await asyncio.sleep(args.phase_s)
                phases[name].append(stats.lateness)
                overruns[name] += stats.overruns - o0
                if name == "tester":
                    requests += counts["requests"] - r0
    finally:
        done.set()
        active.clear()
        th.join(10)
        stop.set()
        await asyncio.wait_for(svc, 10)
        car.stop()
        await asyncio.wait_for(car_task, 5)
        car_bus.shutdown()

    result = {"phase_s": args.phase_s, "rounds": args.rounds,
              "requests_per_s": requests / (args.phase_s * args.rounds),
              "responses_sent": node.diag.responses_sent, "tester_errors": counts["errors"],
              "overruns": overruns}
    for key, xs in work.items():
        xs = sorted(xs)
        if xs:
            result[f"{key}_work_us"] = {"n": len(xs), "p50": xs[len(xs) // 2] * 1e6,
                                        "p99": xs[int(0.99 * (len(xs) - 1))] * 1e6, "max": xs[-1] * 1e6}
    for name, parts in phases.items():
        result[name] = [p.summary() for p in parts]
    return result


TESTER_LOOP = r"""
import sys, time, can
from hevcan.diag import ids
from tcu_diag.client import DiagClient
group, seconds = sys.argv[1], float(sys.argv[2])
bus = can.Bus(interface="udp_multicast", channel=group)
n = errors = 0
deadline = time.monotonic() + seconds
with DiagClient(bus, timeout_s=1.0) as c:
    while time.monotonic() < deadline:
        try:
            c.read_data_by_identifier(list(ids.IDENTIFICATION_DIDS)); c.get_supported_dtc()
            c.get_dtc_by_status_mask(0x2F); c.tester_present(); n += 4
        except Exception:
            errors += 1
bus.shutdown()
print(f"TESTER {n} {errors}")
"""

DRIVER = r"""
import re, subprocess, sys, time, json, os, signal, tempfile
group, phase_s, rounds, tester_code = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
store = os.path.join(tempfile.mkdtemp(), "dtc.json")
res = {"idle": [], "tester": []}
for _ in range(rounds):
    for name in ("idle", "tester"):
        tcu = subprocess.Popen([sys.executable, "-m", "tcu_service", "run", "--interface", "udp_multicast",
                                "--channel", group, "--dtc-store", store, "--duration", str(phase_s + 4)],
                               stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        line = ""
        while "running on" not in line and tcu.poll() is None:
            line = tcu.stderr.readline()
        tester = None
        if name == "tester":
            tester = subprocess.Popen([sys.executable, "-c", tester_code, group, str(phase_s + 8)],
                                      stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            _, err = tcu.communicate(timeout=phase_s + 120)
        except subprocess.TimeoutExpired:
            os.kill(tcu.pid, signal.SIGKILL); _, err = tcu.communicate()
        entry = {"line": err.strip().splitlines()[-1] if err.strip() else ""}
        m = re.search(r"p50 ([0-9.]+) p99 ([0-9.]+) max ([0-9.]+) ms", entry["line"])
        m2 = re.search(r"(\d+) overruns", entry["line"])
        if m:
            entry.update(p50_ms=float(m.group(1)), p99_ms=float(m.group(2)), max_ms=float(m.group(3)),
                         overruns=int(m2.group(1)) if m2 else None)
        if tester is not None:
            try:
                out, _ = tester.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                os.kill(tester.pid, signal.SIGKILL); out, _ = tester.communicate()
            entry["tester"] = out.strip()
        res[name].append(entry)
print("RESULT " + json.dumps(res))
"""


def main_processes(args: argparse.Namespace) -> dict:
    import subprocess

    from tcu_bench.netns import netns_command, netns_unavailable_reason

    reason = netns_unavailable_reason()
    if reason:
        raise SystemExit(f"bench_diag: cannot make a private network namespace: {reason}")
    r = subprocess.run(netns_command([sys.executable, "-c", DRIVER, "ff11::4843:5532", str(args.phase_s),
                                      str(args.rounds), TESTER_LOOP]),
                       capture_output=True, text=True, timeout=args.rounds * 2 * (args.phase_s + 200), cwd=REPO)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    if not lines:
        raise SystemExit(f"bench_diag: no result ({r.returncode}): {r.stderr[-2000:]}")
    return json.loads(lines[-1][len("RESULT "):])


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phase-s", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--processes", action="store_true", help="TCU and tester as processes over udp_multicast "
                                                              "in a private network namespace")
    a = ap.parse_args()
    res = main_processes(a) if a.processes else asyncio.run(main(a))
    text = json.dumps(res, indent=2)
    print(text)
    if a.json:
        Path(a.json).write_text(text)
