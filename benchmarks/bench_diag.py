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
lateness p50/p99/max and the diagnostic work (units, duration, units overlapping a tick). Four
phases per round: ``idle``; ``tester``; ``burn_matched`` — a CPU-burning dummy process that takes
the same CPU share as the tester did (busy a fraction of every 2 ms), but sends nothing; and
``burn_full`` — a ``while True: pass`` process. The load process starts (imports done) before the
TCU, so it is there for the whole run. If the tester phase is as late as the matched dummy, the
lateness comes from the CPU the tester process takes on a shared host, not from the TCU's
diagnostic handling. ``summary``: medians over the rounds, ratios to idle (target: tester p99 and
max within 10 % of idle) and tester / matched dummy.

``--rt-priority N`` runs the TCU under SCHED_FIFO: the load processes then cannot delay its
wake-ups, so idle vs tester compares only what the TCU itself does (its diagnostic handling).
``--tcu-tree DIR`` runs the TCU from another source tree (an older commit) for before/after.
``--hook-cost N``: the per-cycle cost of ``DiagHook.on_cycle`` and ``TcuNode.step`` over N
lockstep cycles with the kinematic car (``PYTHONPATH=DIR`` measures another tree).

Usage::

    python benchmarks/bench_diag.py [--phase-s 10] [--rounds 2] [--processes [--rt-priority N]
                                    [--tcu-tree DIR]] [--json FILE]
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

from tcu_helpers import CarOnBus  # noqa: E402

from hevcan.codec import CanCodec  # noqa: E402
from hevcan.diag import ids  # noqa: E402
from tcu_diag.client import DiagClient  # noqa: E402
from tcu_service.diag.hook import DiagHook  # noqa: E402
from tcu_service.node import TcuNode  # noqa: E402
from tcu_service.service import ServiceStats, run_service  # noqa: E402
from tcu_service.ticker import LatenessStats  # noqa: E402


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
import signal, sys, time, can
from hevcan.diag import ids
from tcu_diag.client import DiagClient
group = sys.argv[1]
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
bus = can.Bus(interface="udp_multicast", channel=group)
n = errors = 0
kinds = {}
with DiagClient(bus, timeout_s=1.0) as c:
    print("READY", flush=True)
    w0, c0 = time.monotonic(), time.process_time()
    while not stop:
        try:
            c.read_data_by_identifier(list(ids.IDENTIFICATION_DIDS)); c.get_supported_dtc()
            c.get_dtc_by_status_mask(0x2F); c.tester_present(); n += 4
        except Exception as exc:
            errors += 1  # no TCU yet (it starts after this READY) or a late answer on a loaded host
            kinds[type(exc).__name__] = kinds.get(type(exc).__name__, 0) + 1
    wall, cpu = time.monotonic() - w0, time.process_time() - c0
bus.shutdown()
print(f"TESTER {n} {errors} {cpu:.3f} {wall:.3f} " + ",".join(f"{k}={v}" for k, v in sorted(kinds.items())), flush=True)
"""

#: a CPU-burning dummy: busy for ``fraction`` of every 2 ms, asleep the rest (1.0: ``while True``)
BURNER = r"""
import signal, sys, time
fraction = float(sys.argv[1])
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
print("READY", flush=True)
w0, c0 = time.monotonic(), time.process_time()
while not stop:
    t = time.monotonic()
    end = t + 0.002 * fraction
    while time.monotonic() < end:
        pass
    if fraction < 1.0:
        time.sleep(max(0.0, t + 0.002 - time.monotonic()))
print(f"BURNER {time.process_time() - c0:.3f} {time.monotonic() - w0:.3f}", flush=True)
"""

DRIVER = r"""
import json, os, re, resource, signal, subprocess, sys, tempfile, time
group, phase_s, rounds, tester_code, burner_code = (sys.argv[1], float(sys.argv[2]), int(sys.argv[3]),
                                                    sys.argv[4], sys.argv[5])
rt_priority, tcu_tree = int(sys.argv[6]), sys.argv[7]
tcu_env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=tcu_tree) if tcu_tree else None
rt_args = ["--rt-priority", str(rt_priority)] if rt_priority else []
store = os.path.join(tempfile.mkdtemp(), "dtc.json")
PHASES = ("idle", "tester", "burn_matched", "burn_full")
res = {p: [] for p in PHASES}
tester_fraction = [0.5]  # CPU share of the last tester phase (the matched burner copies it)

def load_proc(name):
    if name == "tester":
        argv = [sys.executable, "-c", tester_code, group]
    elif name == "burn_matched":
        argv = [sys.executable, "-c", burner_code, f"{min(1.0, tester_fraction[0]):.3f}"]
    elif name == "burn_full":
        argv = [sys.executable, "-c", burner_code, "1.0"]
    else:
        return None
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line, deadline = "", time.monotonic() + 120
    while "READY" not in line and proc.poll() is None and time.monotonic() < deadline:
        line = proc.stdout.readline()  # imports done: the load is there before the TCU starts
    return proc

def finish(proc):
    if proc is None:
        return ""
    os.kill(proc.pid, signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL); out, _ = proc.communicate()
    return out.strip().splitlines()[-1] if out.strip() else ""

for r in range(rounds):
    order = PHASES if r % 2 == 0 else ("idle", "burn_full", "tester", "burn_matched")
    for name in order:
        load = load_proc(name)
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.monotonic()
        tcu = subprocess.Popen([sys.executable, "-m", "tcu_service", "run", "--interface", "udp_multicast",
                                "--channel", group, "--dtc-store", store, "--duration", str(phase_s), *rt_args],
                               stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=tcu_env,
                               cwd=tcu_tree or None)  # -m puts the cwd first on sys.path
        try:
            _, err = tcu.communicate(timeout=phase_s + 120)
        except subprocess.TimeoutExpired:
            os.kill(tcu.pid, signal.SIGKILL); _, err = tcu.communicate()
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        entry = {"round": r, "line": err.strip().splitlines()[-1] if err.strip() else "",
                 "warnings": [ln for ln in err.strip().splitlines()[:-1] if ": warning:" in ln or ": error:" in ln][-5:],
                 "tcu_cpu_s": round(ru1.ru_utime + ru1.ru_stime - ru0.ru_utime - ru0.ru_stime, 3),
                 "tcu_wall_s": round(time.monotonic() - t0, 3)}
        m = re.search(r"p50 ([0-9.]+) p99 ([0-9.]+) max ([0-9.]+) ms", entry["line"])
        m2 = re.search(r"(\d+) overruns", entry["line"])
        m3 = re.search(r"diagnostic work (\d+) units p99 ([0-9.]+) max ([0-9.]+) ms \((\d+) deferred to after a "
                       r"tick, (\d+) overlapping", entry["line"])
        if m:
            entry.update(p50_ms=float(m.group(1)), p99_ms=float(m.group(2)), max_ms=float(m.group(3)),
                         overruns=int(m2.group(1)) if m2 else None)
        if m3:
            entry["diag_work"] = {"units": int(m3.group(1)), "p99_ms": float(m3.group(2)),
                                  "max_ms": float(m3.group(3)), "deferred": int(m3.group(4)),
                                  "overlapping_a_tick": int(m3.group(5))}
        last = finish(load)
        if last.startswith("TESTER"):
            n, errors, cpu, wall, *kinds = last.split()[1:]
            entry["tester"] = {"requests": int(n), "errors": int(errors), "cpu_fraction": float(cpu) / float(wall),
                               "requests_per_s": int(n) / float(wall), "error_kinds": kinds[0] if kinds else ""}
            tester_fraction[0] = float(cpu) / float(wall)
        elif last.startswith("BURNER"):
            cpu, wall = last.split()[1:]
            entry["burner_cpu_fraction"] = float(cpu) / float(wall)
        res[name].append(entry)
print("RESULT " + json.dumps(res))
"""


def hook_cost(cycles: int) -> dict:
    """The per-cycle cost of the diagnostic hook (``DiagHook.on_cycle``: 27 DTC tests, memory,
    measurements) and of the whole ``TcuNode.step``, with the kinematic car's frames fed each cycle
    (lockstep, no bus, no clock). Run it under ``PYTHONPATH=DIR`` to measure another tree."""
    import tcu_service

    codec = CanCodec()
    from tcu_helpers import KinematicCar

    car = KinematicCar(codec)
    node = TcuNode(diag=DiagHook(Path(tempfile.mkdtemp()) / "dtc.json", log=io.StringIO()))
    on_cycle = node.diag.on_cycle
    hook_s: list[float] = []

    def timed(*a):
        t = time.perf_counter()
        r = on_cycle(*a)
        hook_s.append(time.perf_counter() - t)
        return r

    node.diag.on_cycle = timed
    step_s: list[float] = []
    for k in range(cycles):
        t_s = k * 0.01
        for f in car.frames(t_s):
            node.on_message(f, t_s)
        t = time.perf_counter()
        node.step(t_s)
        step_s.append(time.perf_counter() - t)
        car.apply(node.last_outputs, t_s)
    node.diag.close()

    def q(xs: list[float]) -> dict:
        xs = sorted(xs[100:])  # start-up cycles left out
        return {"p50_us": xs[len(xs) // 2] * 1e6, "p99_us": xs[int(0.99 * (len(xs) - 1))] * 1e6}

    return {"tree": str(Path(tcu_service.__file__).parents[1]), "cycles": cycles, "on_cycle": q(hook_s),
            "node_step": q(step_s)}


def _load_average() -> list[float]:
    try:
        return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return []


def summarize(res: dict) -> dict:
    """Median over the rounds of each phase's p99 and max, and their ratios to idle (target: the
    tester phase within 10 % of idle) and to the CPU-burning dummies (is it the diagnostics or the
    CPU the tester takes?)."""
    import statistics

    med = {}
    for name, entries in res.items():
        xs = [e for e in entries if "p99_ms" in e]
        if xs:
            med[name] = {k: statistics.median(e[k] for e in xs) for k in ("p50_ms", "p99_ms", "max_ms")}
    out: dict = {"median": med}
    if "idle" in med:
        out["ratio_to_idle"] = {n: {k: m[k] / med["idle"][k] if med["idle"][k] else None for k in ("p99_ms", "max_ms")}
                                for n, m in med.items() if n != "idle"}
        if "tester" in med:
            t, i = med["tester"], med["idle"]
            out["target_met"] = t["p99_ms"] <= 1.1 * i["p99_ms"] and t["max_ms"] <= 1.1 * i["max_ms"]
    if "tester" in med and "burn_matched" in med:
        out["tester_to_burn_matched"] = {k: med["tester"][k] / med["burn_matched"][k] if med["burn_matched"][k] else None
                                         for k in ("p99_ms", "max_ms")}
    overlaps = [e["diag_work"]["overlapping_a_tick"] for e in res.get("tester", []) if "diag_work" in e]
    out["diag_units_overlapping_a_tick"] = sum(overlaps) if overlaps else None
    return out


def main_processes(args: argparse.Namespace) -> dict:
    import subprocess

    from tcu_bench.netns import netns_command, netns_unavailable_reason

    reason = netns_unavailable_reason()
    if reason:
        raise SystemExit(f"bench_diag: cannot make a private network namespace: {reason}")
    load0 = _load_average()
    r = subprocess.run(netns_command([sys.executable, "-c", DRIVER, "ff11::4843:5532", str(args.phase_s),
                                      str(args.rounds), TESTER_LOOP, BURNER, str(args.rt_priority or 0),
                                      str(Path(args.tcu_tree).resolve()) if args.tcu_tree else ""]),
                       capture_output=True, text=True, timeout=args.rounds * 4 * (args.phase_s + 300), cwd=REPO)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    if not lines:
        raise SystemExit(f"bench_diag: no result ({r.returncode}): {r.stderr[-2000:]}")
    res = json.loads(lines[-1][len("RESULT "):])
    return {"phase_s": args.phase_s, "rounds": args.rounds, "rt_priority": args.rt_priority,
            "tcu_tree": args.tcu_tree, "load_average_before_after": [load0, _load_average()],
            "phases": res, "summary": summarize(res)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phase-s", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--json", metavar="FILE")
    ap.add_argument("--processes", action="store_true", help="TCU and tester as processes over udp_multicast "
                                                              "in a private network namespace")
    ap.add_argument("--rt-priority", type=int, metavar="N", help="--processes: the TCU under SCHED_FIFO N "
                    "(tcu-service run --rt-priority; needs CAP_SYS_NICE): the host's other processes then "
                    "cannot delay its wake-ups, what remains is the TCU's own work")
    ap.add_argument("--tcu-tree", metavar="DIR", help="--processes: run the TCU from "
                    "this source tree (e.g. `git archive COMMIT | tar -x -C DIR`) for a before/after comparison")
    ap.add_argument("--hook-cost", type=int, metavar="CYCLES", help="instead: the per-cycle cost of the "
                    "diagnostic hook over CYCLES lockstep cycles (no bus)")
    a = ap.parse_args()
    if a.hook_cost:
        res = hook_cost(a.hook_cost)
    else:
        res = main_processes(a) if a.processes else asyncio.run(main(a))
    text = json.dumps(res, indent=2)
    print(text)
    if a.json:
        Path(a.json).write_text(text)
