"""Soak: closed loop with 1 % random loss and 1 % reordering, two processes on ``udp_multicast``.

    python benchmarks/bench_soak.py --duration 3600 --out /tmp/soak_1h     # the benchmark (1 h)
    python benchmarks/bench_soak.py --duration 60 --out /tmp/soak_60s      # CI-sized version
    python benchmarks/bench_soak.py --duration 60 --lockstep               # same faults, one process
    python benchmarks/bench_soak.py --duration 360 --model                 # receive side only (fast model)

The car cruises in 2nd at ≈ 35 km/h (driver torque at the road-load equilibrium, so speed stays
put for an hour) while the emulator loses each of its frames with probability ``--loss`` and
swaps each with the next frame of its message with probability ``--reorder`` (fault kinds
``random_loss`` / ``random_reorder`` of :mod:`plant_emulator.attacks`, target ``*``; the TCU → plant
direction is not impaired). The two programs run through :mod:`tcu_bench.twoproc` inside a
private network namespace (``--netns``, :func:`tcu_bench.netns.netns_command`), with
``python -m can.logger`` as a third, passive process.

Reported (``OUT/soak.json``):

* false SAFE_STATEs: ``TCU_Status.ShiftPhase`` = SAFE_STATE on the bus before the emulator ended;
* FaultRxTimeout episodes (expected: two consecutive losses or a swap invalidate a message for
  ≈ 50 ms; none may reach the 100 ms SAFE_STATE rule);
* loss accounting, per direction: frames the emulator produced (from its step count and the DBC
  cycles/phases) − frames it sent (its ``frames_sent``) = frames lost by the fault injection;
  frames it sent − frames on the bus (logger) = frames lost in transport (must be 0); TCU frames
  sent (its cycle count) − on the bus − received by the emulator likewise;
* RSS of the TCU and emulator processes sampled every ``--rss-every`` s: growth from the first
  10 % to the last 10 % of the run (the issue asks < 5 % over 1 h).

``--lockstep`` runs the same scenario in simulated time in this process instead (fast, exact
per-message loss accounting from the fault kind's own counters vs. what the TCU received).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PLANT_MESSAGES = ("HCU_Request", "EMS_Engine", "MCU_Motor", "ESC_WheelSpeeds", "CAS_Clutch", "TSS_Shafts",
                  "PLANT_Truth")

SCENARIO = """# Soak (benchmarks/bench_soak.py): cruise in 2nd at the road-load equilibrium, lossy plant TX.
seed = 0

[scenario]
name = "soak_cruise"
description = "cruise in 2nd at 35 km/h for {duration} s, {loss} loss and {reorder} reordering of every plant frame"
duration_s = {duration}
initial_gear = 2
initial_speed_kmh = 35.0
driver_torque_nm = 5.8
motor_base_torque_nm = 0.0
inertia_phase_time_ms = 400.0
tcu_required = true
events = []

[[faults]]
kind = "random_loss"
target = "*"
start_s = 0.0
probability = {loss}
seed = 11

[[faults]]
kind = "random_reorder"
target = "*"
start_s = 0.0
probability = {reorder}
seed = 12
"""


def write_scenario(path: Path, duration: float, loss: float, reorder: float) -> Path:
    path.write_text(SCENARIO.format(duration=float(duration), loss=loss, reorder=reorder))
    return path


def expected_frames(duration_s: float) -> dict[str, int]:
    """Frames per plant message the emulator produces in ``duration_s`` (DBC cycle and phase)."""
    from tcu_service.codec import CanCodec

    codec = CanCodec()
    n_ms = int(round(duration_s * 1000))
    out = {}
    for name in PLANT_MESSAGES:
        s = codec.spec(name)
        cyc, delay = round(s.cycle_time_s * 1000), round(s.start_delay_s * 1000)
        out[name] = 0 if n_ms <= delay else (n_ms - 1 - delay) // cyc + 1
    return out


# ---------------------------------------------------------------------------------- RSS sampling
def _children(pid: int) -> list[int]:
    out = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as fh:
                out += [int(x) for x in fh.read().split()]
    except OSError:
        pass
    return out


def _tree(pid: int) -> list[int]:
    seen, todo = [], [pid]
    while todo:
        p = todo.pop()
        seen.append(p)
        todo += _children(p)
    return seen


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _rss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


class RssSampler(threading.Thread):
    """Samples VmRSS of the ``-m tcu_service run`` and ``-m plant_emulator run`` descendants of ``root_pid``."""

    ROLES = {"tcu": "-m tcu_service run", "emulator": "-m plant_emulator run"}

    def __init__(self, root_pid: int, every_s: float) -> None:
        super().__init__(daemon=True)
        self.root = root_pid
        self.every = every_s
        self.samples: dict[str, list[tuple[float, int]]] = {r: [] for r in self.ROLES}
        self.stop = threading.Event()
        self.t0 = time.monotonic()

    def run(self) -> None:
        while not self.stop.wait(self.every):
            for pid in _tree(self.root):
                cmd = _cmdline(pid)
                for role, mark in self.ROLES.items():
                    if mark in cmd and not cmd.startswith("timeout"):
                        rss = _rss_kb(pid)
                        if rss:
                            self.samples[role].append((round(time.monotonic() - self.t0, 2), rss))


def rss_growth(samples: list[tuple[float, int]], skip_s: float = 10.0) -> dict[str, float | int | None]:
    """Growth from the first to the last 10 % of the samples (after ``skip_s`` of warm-up)."""
    s = [x for x in samples if x[0] >= skip_s] or samples
    if len(s) < 4:
        return {"samples": len(s), "growth_pct": None}
    k = max(1, len(s) // 10)
    first = sum(v for _, v in s[:k]) / k
    last = sum(v for _, v in s[-k:]) / k
    return {"samples": len(s), "first_kb": round(first), "last_kb": round(last), "max_kb": max(v for _, v in s),
            "growth_pct": round(100.0 * (last / first - 1.0), 3)}


# ---------------------------------------------------------------------------------- two processes
def run_two_process(a: argparse.Namespace) -> dict:
    from tcu_bench.netns import netns_unavailable_reason

    reason = netns_unavailable_reason()
    if reason:
        return {"skipped": reason}
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    scen = write_scenario(out / "soak_cruise.toml", a.duration, a.loss, a.reorder)
    argv = [sys.executable, "-m", "tcu_bench.twoproc", "--netns", "--out", str(out), "--scenario", str(scen),
            "--logger", "--no-trace", "--no-service-logs", "--tail", "0.5"]
    wall0 = time.monotonic()
    proc = subprocess.Popen(argv, cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sampler = RssSampler(proc.pid, a.rss_every)
    sampler.start()
    try:
        stdout, _ = proc.communicate(timeout=a.duration + 300)
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, _ = proc.communicate()
    sampler.stop.set()
    sampler.join(5)
    wall = time.monotonic() - wall0
    summary_path = out / "summary.json"
    if not summary_path.exists():
        return {"error": "twoproc wrote no summary.json", "output": stdout[-3000:], "returncode": proc.returncode}
    s = json.loads(summary_path.read_text())
    return analyse(s, a, sampler.samples, wall, proc.returncode)


def _int_field(d: dict, key: str) -> int | None:
    try:
        return int(str(d.get(key)).rstrip(","))
    except (TypeError, ValueError):
        return None


def analyse(s: dict, a: argparse.Namespace, rss: dict, wall_s: float, rc: int | None) -> dict:
    timeline = s.get("status_timeline") or []
    emu = s.get("emulator_summary") or {}
    t_end = float(str(emu.get("t", a.duration)).rstrip("s")) if emu.get("t") else a.duration
    # entries into SAFE_STATE (latched until restart: normally 0 or 1) before the emulator ended
    safe = [e for prev, e in zip([{"phase": ""}] + timeline, timeline)
            if e["phase"] == "SAFE_STATE" and prev["phase"] != "SAFE_STATE" and e["t_s"] < t_end - 1e-3]
    rx_timeout_eps = sum(1 for prev, e in zip(timeline, timeline[1:]) if e["fault_rx_timeout"] and not prev["fault_rx_timeout"]
                         and 1.0 < e["t_s"] < t_end)
    counts = s.get("logger_counts") or {}
    from tcu_service.codec import CanCodec

    codec = CanCodec()
    on_bus_plant = sum(counts.get(f"0x{codec.spec(n).frame_id:03X}", 0) for n in PLANT_MESSAGES)
    tcu_ids = sorted(codec.ids_sent_by("TCU"))
    on_bus_tcu = sum(counts.get(f"0x{i:03X}", 0) for i in tcu_ids)
    produced = sum(expected_frames(t_end).values())
    sent = _int_field(emu, "frames_sent")
    received = _int_field(emu, "frames_received")
    tcu_sent = (s.get("tcu_sent_frames") or [None])[0]
    result = {
        "mode": "two_process udp_multicast in a private netns",
        "duration_s": a.duration, "emulator_end_s": t_end, "wall_s": round(wall_s, 1), "twoproc_ok": s.get("ok"),
        "twoproc_returncode": rc, "errors": s.get("errors"), "netns_private": s.get("netns_private"),
        "loss": a.loss, "reorder": a.reorder,
        "false_safe_states": len(safe), "safe_state_entries": safe[:5],
        "first_safe_state_s": safe[0]["t_s"] if safe else None,
        "fault_rx_timeout_episodes": rx_timeout_eps,
        "plant_to_tcu": {
            "produced": produced, "sent": sent,
            "lost_by_injection": None if sent is None else produced - sent,
            "expected_lost_by_injection": round(produced * a.loss),
            "on_bus": on_bus_plant,
            "lost_in_transport": None if sent is None else sent - on_bus_plant,
        },
        "tcu_to_plant": {
            "sent": tcu_sent, "on_bus": on_bus_tcu, "received_by_emulator": received,
            "lost_before_bus": None if tcu_sent is None else tcu_sent - on_bus_tcu,
        },
        "commands_rejected_by_emulator": _int_field(emu, "commands_rejected"),
        "rss": {role: rss_growth(v) for role, v in rss.items()},
        "kpi_line": s.get("kpi_line"),
        "timing": {k: (s.get("timing") or {}).get(k) for k in ("worst_dev_p99_ms", "worst_dev_max_ms")},
    }
    return result


# ---------------------------------------------------------------------------------- lockstep
def run_lockstep(a: argparse.Namespace) -> dict:
    import resource

    from plant_emulator.attacks import RandomLossFault, RandomReorderFault
    from tcu_bench.attack import AttackCase, run_case

    with tempfile.TemporaryDirectory() as tmp:
        scen = write_scenario(Path(tmp) / "soak_cruise.toml", a.duration, a.loss, a.reorder)
        captured = {}
        import plant_emulator.emulator as E

        orig = E.Emulator.__init__

        def init(self, *args, **kw):  # keep a handle on the emulator for the loss accounting
            orig(self, *args, **kw)
            captured["emu"] = self

        E.Emulator.__init__ = init
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        wall0 = time.monotonic()
        try:
            res = run_case(AttackCase("soak", "soak", (), "no SAFE_STATE", lambda v: v.safe, 0.0, None,
                                      duration_s=a.duration, scenario=str(scen)))
        finally:
            E.Emulator.__init__ = orig
        wall = time.monotonic() - wall0
    emu = captured["emu"]
    kinds = emu.faults.kinds
    lost = next(k for k in kinds if isinstance(k, RandomLossFault)).lost
    swapped = next(k for k in kinds if isinstance(k, RandomReorderFault)).swapped
    produced = expected_frames(a.duration)
    sent = emu.counters.frames_sent
    accounting = {n: {"produced": produced[n], "sent": sent.get(n, 0), "lost_injected": lost.get(n, 0),
                      "unaccounted": produced[n] - sent.get(n, 0) - lost.get(n, 0), "swapped": swapped.get(n, 0)}
                  for n in PLANT_MESSAGES}
    return {
        "mode": "lockstep (simulated time, one process)", "duration_s": a.duration, "wall_s": round(wall, 1),
        "false_safe_states": int(res.safe_state), "safe_reason": res.safe_reason,
        "unsafe_actuations": res.unsafe_actuations, "monitor_flags": res.extra.get("monitor_flags"),
        "shadow_monitor_s": res.extra.get("shadow_monitor_s"), "shadow_reason": res.extra.get("shadow_reason"),
        "verdicts": res.extra.get("verdicts"), "accounting": accounting,
        "unaccounted_total": sum(v["unaccounted"] for v in accounting.values()),
        "max_rss_growth_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0,
    }


# ---------------------------------------------------------------------------------- supervision model
def supervision_model(hours: float, loss: float, reorder: float, *, stale_from_ok: bool = False,
                      seed: int = 3) -> dict:
    """The TCU's receive side alone (RxSupervisor + carstate.validity + the 100 ms rule) on six
    10 ms messages with ``loss`` / ``reorder`` (swap with the next frame); the TCU is "restarted"
    (fresh supervisor) after each trip. ``stale_from_ok``: staleness = time since the last OK
    frame (``MessageStatus.invalid_for_s``) instead of ``carstate.validity``'s."""
    import random

    from tcu_service import carstate
    from tcu_service.codec import CanCodec, E2ETransmitter
    from tcu_service.supervision import RxSupervisor

    sys.path.insert(0, str(ROOT / "tests"))
    from conftest import NOMINAL_VALUES

    codec = CanCodec()
    rng = random.Random(seed)
    sup = RxSupervisor(codec, carstate.RX_MESSAGES)
    tx = E2ETransmitter(codec)
    held: dict = {}
    trips = episodes = 0
    max_stale = 0.0
    invalid_now: set = set()
    for k in range(int(hours * 3600 * 100)):
        t = k * 0.01
        for name in carstate.RX_MESSAGES:
            f = tx.frame(name, NOMINAL_VALUES[name], t)
            if name in held:
                out = [f, held.pop(name)]
            elif rng.random() < loss:
                out = []
            elif rng.random() < reorder:
                held[name], out = f, []
            else:
                out = [f]
            for m in out:
                sup.on_message(m, t)
        tick = t + 0.005
        sup.tick(tick)
        for name in carstate.RX_MESSAGES:
            st = sup.status(name)
            if st.valid or not st.ever_valid:
                invalid_now.discard(name)
                continue
            stale = st.invalid_for_s(tick) if stale_from_ok else carstate.validity(st, tick, None).stale_s
            max_stale = max(max_stale, stale)
            if name not in invalid_now:
                episodes += 1
                invalid_now.add(name)
            if stale >= 0.1 - 1e-9:
                trips += 1
                sup, invalid_now = RxSupervisor(codec, carstate.RX_MESSAGES), set()
                break
    return {"mode": "supervision model", "hours": hours, "loss": loss, "reorder": reorder,
            "stale_from_last_ok_frame": stale_from_ok, "would_be_safe_states": trips,
            "invalid_episodes": episodes, "max_stale_ms": round(max_stale * 1000, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=3600.0, help="seconds of scenario time (default 3600)")
    p.add_argument("--loss", type=float, default=0.01)
    p.add_argument("--reorder", type=float, default=0.01)
    p.add_argument("--out", default=None, help="output folder (default: a temporary one)")
    p.add_argument("--rss-every", type=float, default=2.0)
    p.add_argument("--lockstep", action="store_true", help="simulated time in this process instead")
    p.add_argument("--model", action="store_true",
                   help="receive-side model only (supervisor + 100 ms rule), both staleness definitions")
    a = p.parse_args(argv)
    if a.model:
        h = a.duration / 3600.0
        res = [supervision_model(h, a.loss, a.reorder), supervision_model(h, a.loss, a.reorder, stale_from_ok=True)]
        print(json.dumps(res, indent=2))
        return 0
    if a.out is None:
        a.out = tempfile.mkdtemp(prefix="soak_")
    res = run_lockstep(a) if a.lockstep else run_two_process(a)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / ("soak_lockstep.json" if a.lockstep else "soak.json")).write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))
    if "skipped" in res:
        return 0
    ok = res.get("false_safe_states") == 0 and not res.get("error")
    if not a.lockstep:
        ok = ok and res["plant_to_tcu"].get("lost_in_transport") == 0
    else:
        ok = ok and res["unaccounted_total"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
