"""Soak: closed loop with 1 % random loss and 1 % reordering, two processes on ``udp_multicast``.

The reusable part of ``benchmarks/bench_soak.py`` (which is a thin wrapper around :func:`main`)
and of the CI test ``tests/test_soak.py``::

    python benchmarks/bench_soak.py --duration 3600 --out /tmp/soak_1h     # the benchmark (1 h)
    python benchmarks/bench_soak.py --duration 60 --out /tmp/soak_60s      # CI-sized version
    python benchmarks/bench_soak.py --duration 60 --load 1                 # … with a CPU-bound process
    python benchmarks/bench_soak.py --duration 60 --lockstep               # same faults, one process
    python benchmarks/bench_soak.py --duration 360 --model                 # receive side only (fast model)

The car cruises in 2nd at ≈ 35 km/h (driver torque at the road-load equilibrium, so speed stays
put for an hour) while the emulator loses each of its frames with probability ``--loss`` and
swaps each with the next frame of its message with probability ``--reorder`` (fault kinds
``random_loss`` / ``random_reorder`` of :mod:`plant_emulator.faults.bus`, target ``*``; the TCU → plant
direction is not impaired). The two programs run through :mod:`tcu_bench.twoproc` inside a
private network namespace (``--netns``, :func:`tcu_bench.netns.netns_command`), with
``python -m can.logger`` as a third, passive process.

Reported (``OUT/soak.json``; :func:`failures` lists what violates the soak criteria):

* false SAFE_STATEs: ``TCU_Status.ShiftPhase`` = SAFE_STATE on the bus before the emulator ended;
* FaultRxTimeout episodes (expected: two consecutive losses or a swap invalidate a message for
  ≈ 50 ms; the 100 ms SAFE_STATE clock runs from the last *good* frame, so they do not trip it);
* loss accounting, per direction: frames the emulator produced (from its step count and the DBC
  cycles/phases) − frames it sent (its ``frames_sent``) = frames lost by the fault injection;
  frames it sent − frames on the bus (logger) = frames lost in transport (must be 0); the TCU's
  sent frames (its own count) − on the bus (must be 0); TCU frames on the bus while the emulator
  ran − frames the emulator received (must be 0 up to one cycle at each end); the largest
  ``E2EErrorCount`` the TCU reported (loss and reordering corrupt nothing: must be 0);
* RSS of the TCU and emulator processes sampled every ``--rss-every`` s: growth from the first
  10 % to the last 10 % of the run (the criterion: < 5 %);
* the TCU's tick lateness and overruns (its stop line) and the bus timing from the logger.

``--lockstep`` runs the same scenario in simulated time in this process instead (fast, exact
per-message loss accounting from the fault kinds' own counters vs what the TCU received).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hevcan import messages as M
from tcu_bench.procstat import RSS_WARMUP_S, RssSampler, rss_growth
from tcu_bench.soak_model import CLOCKS, supervision_model

__all__ = ["CLOCKS", "RssSampler", "analyse", "expected_frames", "failures", "main", "rss_growth",
           "run_lockstep", "run_two_process", "soak_args", "supervision_model", "write_scenario"]

ROOT = Path(__file__).resolve().parents[1]
PLANT_MESSAGES = M.PLANT_TO_TCU + (M.PLANT_TRUTH,)
#: TCU frames on the bus while the emulator ran (its first to its last frame) − frames it received
#: may be up to this many: the TCU frames of the last cycle(s) before the emulator stopped reading.
#: (It may also be negative: the emulator counts frames queued between opening its bus and its
#: first frame.)
EDGE_FRAMES = 10
RSS_GROWTH_LIMIT_PCT = 5.0

SCENARIO = """# Soak (tcu_bench/soak.py): cruise in 2nd at the road-load equilibrium, lossy plant TX.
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
    from hevcan.codec import CanCodec

    codec = CanCodec()
    n_ms = int(round(duration_s * 1000))
    out = {}
    for name in PLANT_MESSAGES:
        s = codec.spec(name)
        cyc, delay = round(s.cycle_time_s * 1000), round(s.start_delay_s * 1000)
        out[name] = 0 if n_ms <= delay else (n_ms - 1 - delay) // cyc + 1
    return out


# ---------------------------------------------------------------------------------- two processes
def soak_args(duration: float = 60.0, out: str | None = None, **kw) -> argparse.Namespace:
    """The options of :func:`main` as a namespace (for callers other than the command line)."""
    a = build_parser().parse_args(["--duration", str(duration)] + (["--out", out] if out else []))
    for k, v in kw.items():
        if not hasattr(a, k):
            raise TypeError(f"unknown soak option {k!r}")
        setattr(a, k, v)
    return a


def run_two_process(a: argparse.Namespace) -> dict:
    """Run the soak through ``tcu_bench.twoproc --netns``; bounded (duration + 300 s), killed by PID."""
    from tcu_bench.netns import netns_unavailable_reason

    reason = netns_unavailable_reason()
    if reason:
        return {"skipped": reason}
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    scen = write_scenario(out / "soak_cruise.toml", a.duration, a.loss, a.reorder)
    argv = [sys.executable, "-m", "tcu_bench.twoproc", "--netns", "--out", str(out), "--scenario", str(scen),
            "--logger", "--no-trace", "--no-service-logs", "--tail", "0.5"]
    if a.load:
        argv += ["--load", str(a.load)]
    if a.tcu_rt_priority:
        argv += ["--tcu-rt-priority", str(a.tcu_rt_priority)]
    if a.emulator_rt_priority:
        argv += ["--emulator-rt-priority", str(a.emulator_rt_priority)]
    if a.tcu_timing:
        argv += ["--tcu-timing"]
    wall0 = time.monotonic()
    # own session: on a timeout the whole tree (unshare → twoproc → its children) is killed by its PGID
    proc = subprocess.Popen(argv, cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    sampler = RssSampler(proc.pid, a.rss_every)
    sampler.start()
    try:
        stdout, _ = proc.communicate(timeout=a.duration + 300)
    except subprocess.TimeoutExpired:
        import signal

        os.killpg(proc.pid, signal.SIGKILL)
        stdout, _ = proc.communicate()
    sampler.stop.set()
    sampler.join(5)
    wall = time.monotonic() - wall0
    summary_path = out / "summary.json"
    if not summary_path.exists():
        return {"error": "twoproc wrote no summary.json", "output": stdout[-3000:], "returncode": proc.returncode}
    s = json.loads(summary_path.read_text())
    return analyse(s, a, sampler.samples, wall, proc.returncode, rss_wall0=sampler.wall0)


def _int_field(d: dict, key: str) -> int | None:
    try:
        return int(str(d.get(key)).rstrip(","))
    except (TypeError, ValueError):
        return None


def _tcu_stop_line(s: dict) -> dict:
    """Figures of tcu-service's stop line (cycles, overruns, tick lateness) from the summary."""
    line = next((x for p in s.get("processes") or [] if p.get("role") == "tcu"
                 for x in p.get("stderr_tail") or [] if "stopped after" in x), "")
    out: dict = {"line": line or None}
    for key, pat in (("cycles", r"after (\d+) cycles"), ("overruns", r"(\d+) overruns"),
                     ("send_errors", r"(\d+) send errors")):
        m = re.search(pat, line)
        out[key] = int(m.group(1)) if m else None
    m = re.search(r"p50 ([\d.]+) p99 ([\d.]+) max ([\d.]+) ms", line)
    if m:
        out["lateness_p50_ms"], out["lateness_p99_ms"], out["lateness_max_ms"] = (float(x) for x in m.groups())
    return out


def _bus_log_figures(s: dict, t_end: float) -> dict:
    """From the logger's file: TCU frames while the emulator ran (its first to its last frame) and
    the largest ``E2EErrorCount`` / ``CycleOverruns`` in ``TCU_Status``."""
    path = s.get("logger_file")
    if not path or not Path(path).exists():
        return {}
    from hevcan.codec import CanCodec
    from tcu_bench.twoproc import PLANT_IDS, TCU_IDS, read_bus_log

    codec = CanCodec()
    frames = read_bus_log(path)
    plant = [f[0] for f in frames if f[1] in PLANT_IDS]
    if not plant:
        return {}
    t0, t1 = plant[0], plant[-1]
    in_window = sum(1 for f in frames if f[1] in TCU_IDS and t0 <= f[0] <= t1)
    e2e = overruns = 0
    status_id = codec.spec(M.TCU_STATUS).frame_id
    for t, fid, data in frames:
        if fid == status_id and t0 <= t <= t1:
            try:
                v = codec.decode(fid, data)
            except Exception:  # noqa: BLE001 - a frame the logger kept but cantools rejects
                continue
            e2e = max(e2e, int(v.get("E2EErrorCount", 0)))
            overruns = max(overruns, int(v.get("CycleOverruns", 0)))
    return {"tcu_frames_while_emulator_ran": in_window, "max_e2e_error_count": e2e,
            "max_cycle_overruns_reported": overruns}


def analyse(s: dict, a: argparse.Namespace, rss: dict, wall_s: float, rc: int | None,
            rss_wall0: float | None = None) -> dict:
    # RSS samples are seconds since the sampler started; the closed loop starts at the emulator's
    # first frame (wall clock, from the runner)
    emu_t0 = s.get("emulator_t0_wall")
    rss_skip = (emu_t0 - rss_wall0 + RSS_WARMUP_S) if (emu_t0 and rss_wall0) else 10.0
    timeline = s.get("status_timeline") or []
    emu = s.get("emulator_summary") or {}
    t_end = float(str(emu.get("t", a.duration)).rstrip("s")) if emu.get("t") else a.duration
    # entries into SAFE_STATE (latched until restart: normally 0 or 1) before the emulator ended
    safe = [e for prev, e in zip([{"phase": ""}] + timeline, timeline)
            if e["phase"] == "SAFE_STATE" and prev["phase"] != "SAFE_STATE" and e["t_s"] < t_end - 1e-3]
    rx_timeout_eps = sum(1 for prev, e in zip(timeline, timeline[1:]) if e["fault_rx_timeout"] and not prev["fault_rx_timeout"]
                         and 1.0 < e["t_s"] < t_end)
    counts = s.get("logger_counts") or {}
    from hevcan.codec import CanCodec

    codec = CanCodec()
    on_bus_plant = sum(counts.get(f"0x{codec.spec(n).frame_id:03X}", 0) for n in PLANT_MESSAGES)
    tcu_ids = sorted(codec.ids_sent_by("TCU"))
    on_bus_tcu = sum(counts.get(f"0x{i:03X}", 0) for i in tcu_ids)
    produced = sum(expected_frames(t_end).values())
    sent = _int_field(emu, "frames_sent")
    received = _int_field(emu, "frames_received")
    tcu_sent = (s.get("tcu_sent_frames") or [None])[0]
    bus = _bus_log_figures(s, t_end)
    in_window = bus.get("tcu_frames_while_emulator_ran")
    result = {
        "mode": "two_process udp_multicast in a private netns",
        "duration_s": a.duration, "emulator_end_s": t_end, "wall_s": round(wall_s, 1), "twoproc_ok": s.get("ok"),
        "twoproc_returncode": rc, "errors": s.get("errors"), "netns_private": s.get("netns_private"),
        "loss": a.loss, "reorder": a.reorder, "load_processes": a.load, "tcu_rt_priority": a.tcu_rt_priority,
        "emulator_rt_priority": a.emulator_rt_priority,
        "false_safe_states": len(safe), "safe_state_entries": safe[:5],
        "first_safe_state_s": safe[0]["t_s"] if safe else None,
        "fault_rx_timeout_episodes": rx_timeout_eps,
        "plant_to_tcu": {
            "produced": produced, "sent": sent,
            "lost_by_injection": None if sent is None else produced - sent,
            "expected_lost_by_injection": round(produced * a.loss),
            "on_bus": on_bus_plant,
            "lost_in_transport": None if sent is None else sent - on_bus_plant,
            "max_e2e_error_count_reported_by_tcu": bus.get("max_e2e_error_count"),
        },
        "tcu_to_plant": {
            "sent": tcu_sent, "on_bus": on_bus_tcu, "received_by_emulator": received,
            "lost_before_bus": None if tcu_sent is None else tcu_sent - on_bus_tcu,
            "on_bus_while_emulator_ran": in_window,
            "lost_to_emulator": None if in_window is None or received is None else in_window - received,
        },
        "commands_rejected_by_emulator": _int_field(emu, "commands_rejected"),
        "rss": {role: rss_growth(v, rss_skip) for role, v in rss.items()},
        "rss_from_s": round(rss_skip, 2),
        "rss_samples_kb": {role: [(round(t - rss_skip + RSS_WARMUP_S, 1), kb) for t, kb in v[:: max(1, len(v) // 40)]]
                           for role, v in rss.items()},  # t relative to the emulator's first frame
        "kpi_line": s.get("kpi_line"),
        "emulator_late_wakeups": _int_field(emu, "late_wakeups"),
        "tcu": _tcu_stop_line(s) | {"max_cycle_overruns_reported": bus.get("max_cycle_overruns_reported")},
        "timing": {k: (s.get("timing") or {}).get(k) for k in ("worst_dev_p99_ms", "worst_dev_max_ms")},
    }
    if s.get("tcu_timing"):
        result["tcu_timing"] = s["tcu_timing"]
    return result


def failures(res: dict) -> list[str]:
    """What in a two-process soak result violates the soak criteria (empty: pass)."""
    if "skipped" in res:
        return []
    if res.get("error"):
        return [f"error: {res['error']}"]
    bad = []
    if not res.get("twoproc_ok") or res.get("errors"):
        bad.append(f"runner not ok: {res.get('errors')}")
    if res.get("netns_private") is not True:
        bad.append("not in a private network namespace")
    if res.get("false_safe_states") != 0:
        bad.append(f"{res.get('false_safe_states')} false SAFE_STATE(s): {res.get('safe_state_entries')}")
    p, t = res["plant_to_tcu"], res["tcu_to_plant"]
    if p.get("sent") is None or p.get("lost_in_transport") != 0:
        bad.append(f"plant→TCU frames lost in transport: {p}")
    exp = p.get("expected_lost_by_injection") or 0
    lost = p.get("lost_by_injection")
    if lost is None or not (0 < lost <= 2 * exp + 10 if exp else lost == 0):
        bad.append(f"injected loss {lost} not accounted for (expected ≈ {exp})")
    if p.get("max_e2e_error_count_reported_by_tcu") not in (0,):
        bad.append(f"TCU counted E2E errors: {p.get('max_e2e_error_count_reported_by_tcu')}")
    if t.get("lost_before_bus") != 0:
        bad.append(f"TCU frames sent but not on the bus: {t}")
    # negative: the emulator also counted frames queued between opening its bus and its first frame
    if (t.get("lost_to_emulator") is None or t["lost_to_emulator"] > EDGE_FRAMES
            or t["received_by_emulator"] > t["on_bus"]):
        bad.append(f"TCU→plant frames not accounted for: {t}")
    if res.get("commands_rejected_by_emulator") not in (0,):
        bad.append(f"emulator rejected commands: {res.get('commands_rejected_by_emulator')}")
    for role, g in (res.get("rss") or {}).items():
        if g.get("growth_pct") is None or g["growth_pct"] >= RSS_GROWTH_LIMIT_PCT:
            bad.append(f"RSS growth of the {role}: {g}")
    return bad


# ---------------------------------------------------------------------------------- lockstep
def run_lockstep(a: argparse.Namespace) -> dict:
    import resource

    from plant_emulator.faults import RandomLossFault, RandomReorderFault
    from tcu_bench.attack import AttackCase, execute

    with tempfile.TemporaryDirectory() as tmp:
        scen = write_scenario(Path(tmp) / "soak_cruise.toml", a.duration, a.loss, a.reorder)
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        wall0 = time.monotonic()
        run = execute(AttackCase("soak", "soak", (), "no SAFE_STATE", lambda v: v.safe, 0.0, None,
                                 duration_s=a.duration, scenario=str(scen)))
        wall = time.monotonic() - wall0
    res = run.result
    emu = run.engine.emulator
    kinds = emu.faults.kinds
    lost = next(k for k in kinds if isinstance(k, RandomLossFault)).lost
    swapped = next(k for k in kinds if isinstance(k, RandomReorderFault)).swapped
    produced = expected_frames(a.duration)
    sent = emu.counters.frames_sent
    accounting = {n: {"produced": produced[n], "sent": sent.get(n, 0), "lost_injected": lost.get(n, 0),
                      "unaccounted": produced[n] - sent.get(n, 0) - lost.get(n, 0), "swapped": swapped.get(n, 0)}
                  for n in PLANT_MESSAGES}
    verdicts = res.extra.get("verdicts") or {}
    received = sum(verdicts.values())  # every plant frame reaches the TCU's supervisor once
    total_sent = sum(v["sent"] for v in accounting.values())
    # frames produced after the TCU's last tick (≤ 9 ms before the end) are never delivered
    n_ms = int(round(a.duration * 1000))
    last_tick_ms = (n_ms - 1) // 10 * 10
    tail = sum(produced.values()) - sum(expected_frames((last_tick_ms + 1) / 1000.0).values())
    return {
        "mode": "lockstep (simulated time, one process)", "duration_s": a.duration, "wall_s": round(wall, 1),
        "false_safe_states": int(res.safe_state), "safe_reason": res.safe_reason,
        "unsafe_actuations": res.unsafe_actuations, "monitor_flags": res.extra.get("monitor_flags"),
        "verdicts": verdicts, "accounting": accounting,
        "unaccounted_total": sum(v["unaccounted"] for v in accounting.values()),
        "sent_total": total_sent, "received_by_tcu": received, "lost_between": total_sent - received,
        "produced_after_last_tcu_tick": tail,
        "max_rss_growth_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0,
    }


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python benchmarks/bench_soak.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=3600.0, help="seconds of scenario time (default 3600)")
    p.add_argument("--loss", type=float, default=0.01)
    p.add_argument("--reorder", type=float, default=0.01)
    p.add_argument("--out", default=None, help="output folder (default: a temporary one)")
    p.add_argument("--rss-every", type=float, default=2.0)
    p.add_argument("--load", type=int, default=0, help="CPU-bound processes in the namespace (tcu_bench.twoproc --load)")
    p.add_argument("--tcu-rt-priority", type=int, default=None, metavar="N",
                   help="run tcu-service under SCHED_FIFO priority N (needs CAP_SYS_NICE)")
    p.add_argument("--emulator-rt-priority", type=int, default=None, metavar="N",
                   help="run plant-emulator under SCHED_FIFO priority N, below the TCU's (needs CAP_SYS_NICE)")
    p.add_argument("--tcu-timing", action="store_true", help="tcu-service per-cycle timing file + figures")
    p.add_argument("--lockstep", action="store_true", help="simulated time in this process instead")
    p.add_argument("--model", action="store_true",
                   help="receive-side model only (supervisor + 100 ms rule), for each definition of its clock")
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.model:
        h = a.duration / 3600.0
        print(json.dumps([supervision_model(h, a.loss, a.reorder, clock=c) for c in CLOCKS], indent=2))
        return 0
    if a.out is None:
        a.out = tempfile.mkdtemp(prefix="soak_")
    res = run_lockstep(a) if a.lockstep else run_two_process(a)
    if not a.lockstep:
        res["failures"] = failures(res)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / ("soak_lockstep.json" if a.lockstep else "soak.json")).write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))
    if "skipped" in res:
        return 0
    if a.lockstep:
        ok = (res.get("false_safe_states") == 0 and res["unaccounted_total"] == 0
              and 0 <= res["lost_between"] <= res["produced_after_last_tcu_tick"])
    else:
        ok = not res["failures"]
    return 0 if ok else 1
