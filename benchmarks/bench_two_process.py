"""Benchmark: real-time bus timing of ``tcu-service run`` + ``plant-emulator run`` as two processes.

    /tmp/venv/bin/python benchmarks/bench_two_process.py [--duration 600] [--modes idle-rt,load-rt] [--out DIR]

Each mode runs both programs over ``udp_multicast`` (interface-local group ff11::4843:5531) inside
a private network namespace (``tcu_bench.twoproc --netns``), with ``python -m can.logger`` as a
third, logging process. ``load`` adds one CPU-bound process (``while True: pass``) for the whole
run. ``-rt`` modes run the TCU under SCHED_FIFO (``tcu-service run --rt-priority N``, default
50), as a real TCU runs; without it (``idle``, ``load``) the TCU is an ordinary process and its
period jitter is whatever the Linux scheduler gives it on a shared machine (see
docs/TWO_PROCESS.md "Timing benchmark" for what was measured and why). The scenario is upshift_1_2 followed by a cruise in 2nd (the driver demand falls to ~6 N·m
after the shift, so the car settles at ≈ 38 km/h instead of accelerating for 10 minutes).

Figures, from the logger's kernel receive timestamps over the time both programs run:

* period of each TCU message (5 IDs): mean, p99 and max of |period − 10 ms|
  (targets: p99 ≤ 1 ms, max ≤ 3 ms);
* frames lost: frames the sender sent (TCU: 5 per cycle + the 5 safe-state frames, from its exit
  line; emulator: ``frames_sent`` of its KPI line) minus frames the logger received (target 0);
* sensor-frame-to-command latency: from each ESC_WheelSpeeds / TSS_Shafts frame to the next
  TCU_MotorTorqueReq, p50/p99/max; and (from the TCU's timing log) to the TCU_MotorTorqueReq
  computed from it;
* the sources, separated in the same run from the TCU's own timestamps (``--timing-log``): tick
  lateness, ``node.step`` time, GC pauses, each send's offset from the deadline, the period at the
  sender, and the logger's kernel timestamp minus the TCU's send time of the same frame.

Not a timed test; prints the figures and writes ``DIR/bench_two_process.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tcu_bench.netns import netns_unavailable_reason  # noqa: E402
from tcu_bench.twoproc import (  # noqa: E402
    PLANT_IDS,
    TCU_IDS,
    count_ids,
    read_bus_log,
    timing_figures,
)

CRUISE_SCENARIO = """\
# upshift_1_2, then a cruise in 2nd: demand 100 N·m → ~6 N·m after the shift (≈ 38 km/h steady)
seed = 0

[scenario]
name = "bench_upshift_cruise"
description = "upshift_1_2 then cruise in 2nd (two-process timing benchmark)"
duration_s = {duration}
initial_gear = 1
initial_speed_kmh = 21.0
driver_torque_nm = 100.0
motor_base_torque_nm = 0.0
inertia_phase_time_ms = 400.0
tcu_required = true
events = [ {{ t_s = 0.5, target_gear = 2 }} ]
driver_demand_scale = [ [0.0, 1.0], [2.5, 1.0], [3.5, 0.06] ]
"""


def fifo_unavailable_reason(priority: int) -> str | None:
    """None if a child process may switch itself to SCHED_FIFO ``priority`` here, else why not."""
    code = f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({priority}))"
    try:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return str(exc)
    if proc.returncode != 0:
        return (proc.stderr.strip().splitlines() or ["failed"])[-1] + \
            " (SCHED_FIFO needs root, CAP_SYS_NICE or an rtprio limit, and RT runtime for the cgroup)"
    return None


def plant_periods(frames: list, t_from: float, t_to: float) -> dict:
    """|period − 10 ms| of the emulator's 10 ms messages (information: its own 1 ms clock's jitter)."""
    import numpy as np

    out = {}
    for fid, name in PLANT_IDS.items():
        ts = np.array([f[0] for f in frames if f[1] == fid and t_from <= f[0] <= t_to])
        if ts.size < 3:
            continue
        dev = np.abs(np.diff(ts) - 0.010) * 1e3
        out[name] = {"count": int(ts.size), "dev_p99_ms": round(float(np.percentile(dev, 99)), 4),
                     "dev_max_ms": round(float(dev.max()), 4)}
    return out


def parse_mode(mode: str, rt_priority: int) -> tuple[int, int | None]:
    """``idle`` / ``load`` [+ ``-rt``] → (load processes, TCU SCHED_FIFO priority or None)."""
    base, _, suffix = mode.partition("-")
    if base not in ("idle", "load") or suffix not in ("", "rt"):
        raise SystemExit(f"bench_two_process: unknown mode {mode!r} (idle, load, idle-rt, load-rt)")
    return (1 if base == "load" else 0), (rt_priority if suffix == "rt" else None)


def run_mode(out: Path, scenario: Path, duration: float, mode: str, rt_priority: int, gc_mode: str | None,
             tcu_timing: bool = True, emulator_rt: int | None = None) -> dict:
    load, rt = parse_mode(mode, rt_priority)
    cmd = [sys.executable, "-m", "tcu_bench.twoproc", "--netns", "--out", str(out), "--scenario", str(scenario),
           "--duration", str(duration), "--logger", "--load", str(load), "--no-trace", "--no-service-logs"]
    if tcu_timing:
        cmd += ["--tcu-timing"]
    if rt is not None:
        cmd += ["--tcu-rt-priority", str(rt)]
    if gc_mode is not None:
        cmd += ["--tcu-gc", gc_mode]
    if emulator_rt is not None:
        cmd += ["--emulator-rt-priority", str(emulator_rt)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=duration + 300)  # start-up + analysis of a 10 min log: ~1 min
    except subprocess.TimeoutExpired:
        import os
        import signal

        os.killpg(proc.pid, signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    if not (out / "summary.json").exists():
        return {"mode": mode, "skipped": f"tcu_bench.twoproc wrote no summary (rc {proc.returncode}): "
                                         f"{stderr[-1000:]}"}
    summary = json.loads((out / "summary.json").read_text())
    frames = read_bus_log(out / "bus.log")
    t0 = summary["emulator_t0_wall"]
    fig = timing_figures(frames, t_from=t0, t_to=t0 + duration)
    fig_all = timing_figures(frames)
    counts = count_ids(frames, list(TCU_IDS) + list(PLANT_IDS))
    emu_periods = plant_periods(frames, t0, t0 + duration)
    tcu_sent = summary["tcu_sent_frames"][0]
    tcu_seen = sum(counts[i] for i in TCU_IDS)
    emu = summary.get("emulator_summary") or {}
    emu_sent = int(emu["frames_sent"]) if "frames_sent" in emu else None
    emu_seen = sum(counts[i] for i in PLANT_IDS)
    tcu_proc = next(p for p in summary["processes"] if p["role"] == "tcu")
    return {
        "mode": mode,
        "load_processes": load,
        "tcu_rt_priority": rt,
        "tcu_gc": gc_mode or "freeze",
        "emulator_rt_priority": emulator_rt,
        "tcu_timing": summary.get("tcu_timing"),
        "emulator_periods": emu_periods,
        "duration_s": duration,
        "ok": summary["ok"],
        "errors": summary["errors"],
        "timing_both_running": fig,
        "timing_whole_tcu_run": {k: fig_all[k] for k in ("worst_dev_p99_ms", "worst_dev_max_ms")},
        "tcu_frames_sent": tcu_sent,
        "tcu_frames_logged": tcu_seen,
        "tcu_frames_lost": None if tcu_sent is None else tcu_sent - tcu_seen,
        "emulator_frames_sent": emu_sent,
        "emulator_frames_logged": emu_seen,
        "emulator_frames_lost": None if emu_sent is None else emu_sent - emu_seen,
        "tcu_exit_line": tcu_proc["stderr_tail"][-1:] if tcu_proc["stderr_tail"] else None,
        "kpi_line": summary.get("kpi_line"),
        "twoproc_rc": proc.returncode,
        "twoproc_stderr": stderr[-1000:],
    }


def print_mode(r: dict) -> None:
    f = r["timing_both_running"]
    rt = f"SCHED_FIFO {r['tcu_rt_priority']}" if r["tcu_rt_priority"] else "SCHED_OTHER"
    print(f"\n== {r['mode']}  ({r['duration_s']:.0f} s, {r['load_processes']} CPU-bound process(es), TCU {rt}, "
          f"gc={r['tcu_gc']}{', emulator SCHED_FIFO ' + str(r['emulator_rt_priority']) if r.get('emulator_rt_priority') else ''}"
          f", ok={r['ok']}) ==")
    print(f"  {'message':<20} {'count':>7} {'mean ms':>8} {'p50|dev|':>9} {'p99|dev|':>9} {'max|dev|':>9}")
    for name, m in f["messages"].items():
        if "dev_p99_ms" not in m:
            print(f"  {name:<20} {m['count']:>7}")
            continue
        print(f"  {name:<20} {m['count']:>7} {m['period_mean_ms']:>8.3f} {m['dev_p50_ms']:>9.3f} "
              f"{m['dev_p99_ms']:>9.3f} {m['dev_max_ms']:>9.3f}")
    print(f"  worst p99 |period − 10 ms| = {f['worst_dev_p99_ms']:.3f} ms (target ≤ 1),"
          f" max = {f['worst_dev_max_ms']:.3f} ms (target ≤ 3)")
    print(f"  TCU frames sent {r['tcu_frames_sent']}, logged {r['tcu_frames_logged']}, lost {r['tcu_frames_lost']}"
          f" (target 0);  emulator frames sent {r['emulator_frames_sent']}, logged {r['emulator_frames_logged']},"
          f" lost {r['emulator_frames_lost']}")
    lat = f.get("sensor_to_command_latency_ms")
    if lat:
        print(f"  sensor frame → next TCU_MotorTorqueReq: p50 {lat['p50']:.3f} ms, p99 {lat['p99']:.3f} ms,"
              f" max {lat['max']:.3f} ms (n={lat['count']})")
    tt = r.get("tcu_timing")
    if tt:
        def st(d: dict | None) -> str:
            return "n/a" if not d else f"p50 {d['p50']:.3f} p99 {d['p99']:.3f} max {d['max']:.3f} ms"

        print("  sources, from the TCU's own timestamps in the same run:")
        print(f"    tick lateness (timerfd wake − deadline): {st(tt['tick_lateness_ms'])}")
        print(f"    node.step: {st(tt['step_ms'])};  GC pauses {tt['gc']['pauses']}"
              f" (max {tt['gc']['max_ms']} ms, {tt['gc']['inside_a_cycle']} inside a cycle)")
        print(f"    {'message':<20} {'send − deadline':>34} {'|period − 10 ms| at the sender':>36} "
              f"{'logger kernel ts − send ts':>34}")
        for name in f["messages"]:
            if name in tt["send_offset_ms"]:
                print(f"    {name:<20} {st(tt['send_offset_ms'][name]):>34} "
                      f"{st(tt['sender_period_dev_ms'][name]):>36} {st(tt['kernel_minus_send_ms'][name]):>34}")
        print(f"    sent frames not found in the logger's file: {tt['sent_frames_not_found_in_logger']}")
        for name, d in (tt.get("sensor_to_consuming_command_ms") or {}).items():
            print(f"    {name} frame → the TCU_MotorTorqueReq computed from it: {st(d)}")
    pf = r.get("emulator_periods")
    if pf:
        worst = max(pf.values(), key=lambda m: m.get("dev_p99_ms", 0.0))
        print(f"  emulator frames (for information, no target): worst p99 |period − 10 ms| "
              f"{worst.get('dev_p99_ms', float('nan')):.3f} ms, max {max(m.get('dev_max_ms', 0.0) for m in pf.values()):.3f} ms")
    print(f"  TCU: {r['tcu_exit_line']}")
    print(f"  emulator: {r['kpi_line']}")
    if r["errors"]:
        print(f"  errors: {r['errors']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=600.0, help="seconds per mode (default 600)")
    p.add_argument("--modes", default="idle-rt,load-rt",
                   help="comma list of idle, load, idle-rt, load-rt (-rt: the TCU under SCHED_FIFO "
                        "--rt-priority, as a real TCU runs; default idle-rt,load-rt)")
    p.add_argument("--rt-priority", type=int, default=50, choices=range(1, 100), metavar="N",
                   help="SCHED_FIFO priority of the TCU in the -rt modes (default 50)")
    p.add_argument("--emulator-rt-priority", type=int, choices=range(1, 100), metavar="M",
                   help="also run the emulator under SCHED_FIFO M (all modes; keep M below the TCU's). Not "
                        "needed for the TCU targets; it removes the emulator's own jitter from the latency")
    p.add_argument("--no-tcu-timing", action="store_true",
                   help="without the TCU's own timing log (≈ 10 marks of ≈ 1.6 µs a cycle; then no source breakdown)")
    p.add_argument("--tcu-gc", choices=("freeze", "off", "on"), help="tcu-service --gc (default freeze)")
    p.add_argument("--out", help="output folder (default: a temporary folder, kept)")
    a = p.parse_args(argv)
    reason = netns_unavailable_reason()
    if reason:
        print(f"bench_two_process: skipped: {reason}")
        return 0
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_two_process_"))
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "bench_upshift_cruise.toml"
    scenario.write_text(CRUISE_SCENARIO.format(duration=a.duration))
    results = []
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    for mode in modes:
        parse_mode(mode, a.rt_priority)  # bad names fail before any run
    for mode in modes:
        _, rt = parse_mode(mode, a.rt_priority)
        if rt is not None:
            why = fifo_unavailable_reason(rt)
            if why:
                print(f"\n== {mode}: skipped: {why}")
                results.append({"mode": mode, "skipped": why})
                continue
        r = run_mode(out / mode, scenario, a.duration, mode, a.rt_priority, a.tcu_gc, not a.no_tcu_timing,
                     a.emulator_rt_priority)
        results.append(r)
        if "skipped" in r:
            print(f"\n== {mode}: failed: {r['skipped']}")
            continue
        print_mode(r)
    (out / "bench_two_process.json").write_text(json.dumps(results, indent=2))
    print(f"\nwrote {out / 'bench_two_process.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
