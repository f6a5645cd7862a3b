"""Start-up backlog over ``udp_multicast``: does the TCU take its own echoes for intrusions?

A plant thread sends the six sensor messages every 10 ms on an interface-local ``ff11::`` group
inside a private network namespace (``tcu_bench.netns``); the TCU's bus object is open for
``--hold`` seconds before ``run_service`` starts (start-up work: frames queue, nobody reads), then
the service runs ``--duration`` seconds. ``--slow`` sleeps that long in every received frame's
delivery: a stand-in for a loaded CPU that burns nothing. Each run prints the frames discarded at
start, echoes, intrusions and the first SAFE_STATE reason; the table compares the service as
shipped (start-up drain + echo window) with the drain disabled (echo window alone).

Usage: ``python benchmarks/bench_startup_backlog.py [--runs 4] [--hold 0.25] [--slow 0.0005]``
(needs ``unshare -n``: root). Figures depend on the machine's load: compare side by side.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import subprocess
import sys
import threading
import time

CHANNEL = "ff11::4843:5599"
SENSORS = ("HCU_Request", "EMS_Engine", "MCU_Motor", "ESC_WheelSpeeds", "CAS_Clutch", "TSS_Shafts")


def child(hold_s: float, slow_s: float, duration_s: float, drain: bool) -> dict:
    import can

    from hevcan.codec import CanCodec, E2ETransmitter
    from tcu_service import service as svc
    from tcu_service.node import TcuNode

    codec = CanCodec()
    node = TcuNode(codec)
    on_message = node.on_message

    def slow_on_message(msg, t_s):
        time.sleep(slow_s)
        return on_message(msg, t_s)

    node.on_message = slow_on_message  # type: ignore[method-assign]
    first_trip: list[tuple[str, float]] = []
    trip = node.ladder.trip

    def record_trip(reason: str, t_s: float) -> None:
        if not first_trip:
            first_trip.append((reason, round(t_s, 3)))
        trip(reason, t_s)

    node.ladder.trip = record_trip  # type: ignore[method-assign]
    if not drain:
        svc.drain_backlog = lambda bus, budget_s=0.0: 0  # type: ignore[assignment]
    tcu_bus = can.Bus(interface="udp_multicast", channel=CHANNEL)
    plant_bus = can.Bus(interface="udp_multicast", channel=CHANNEL)
    stop = threading.Event()

    def plant() -> None:
        tx = E2ETransmitter(codec)
        values = {n: {s.name: min(max(0.0, s.minimum), s.maximum) for s in codec.spec(n).signals} for n in SENSORS}
        t = time.monotonic()
        while not stop.is_set():
            for n in SENSORS:
                plant_bus.send(tx.frame(n, values[n]))
            t += 0.010
            time.sleep(max(0.0, t - time.monotonic()))

    thread = threading.Thread(target=plant, daemon=True)
    thread.start()
    try:
        time.sleep(hold_s)
        stats = svc.ServiceStats()
        rc = asyncio.run(svc.run_service(None, None, bus=tcu_bus, node=node, stats=stats, duration_s=duration_s,
                                         install_signal_handlers=False, out=io.StringIO()))
    finally:
        stop.set()
        thread.join(1.0)
        plant_bus.shutdown()
    c = node.supervisor.counters()
    return {"rc": rc, "discarded": stats.rx_discarded_at_start, "echoes": c.echoes, "intrusions": c.intrusions,
            "first_trip": first_trip[0] if first_trip else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--hold", type=float, default=0.25)
    ap.add_argument("--slow", type=float, default=0.0005)
    ap.add_argument("--duration", type=float, default=0.6)
    ap.add_argument("--child", choices=("drain", "nodrain"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(child(a.hold, a.slow, a.duration, a.child == "drain")))
        return 0
    from tcu_bench.netns import netns_command, netns_unavailable_reason

    reason = netns_unavailable_reason()
    if reason:
        print(f"bench_startup_backlog: error: {reason}", file=sys.stderr)
        return 2
    for mode in ("drain", "nodrain"):
        tripped = 0
        for _ in range(a.runs):
            cmd = [sys.executable, __file__, "--child", mode, "--hold", str(a.hold), "--slow", str(a.slow),
                   "--duration", str(a.duration)]
            p = subprocess.run(netns_command(cmd), capture_output=True, text=True, timeout=60 + a.duration)
            if p.returncode != 0:
                print(f"bench_startup_backlog: error: run failed: {p.stderr.strip()[-300:]}", file=sys.stderr)
                return 1
            r = json.loads(p.stdout.strip().splitlines()[-1])
            tripped += r["intrusions"] > 0
            print(f"{mode:8s} discarded={r['discarded']:4d} echoes={r['echoes']:4d} "
                  f"intrusions={r['intrusions']:4d} first_trip={r['first_trip']}")
        print(f"{mode:8s} runs with an intrusion: {tripped}/{a.runs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
