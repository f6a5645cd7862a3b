"""Benchmark: real-time bus timing of ``tcu-service run`` + ``plant-emulator run`` as two processes.

    /tmp/venv/bin/python benchmarks/bench_two_process.py [--duration 600] [--modes idle,load] [--out DIR]

Each mode runs both programs over ``udp_multicast`` (interface-local group ff11::4843:5531) inside
a private network namespace (``tcu_bench.twoproc --netns``), with ``python -m can.logger`` as a
third, logging process. ``load`` adds one CPU-bound process (``while True: pass``) for the whole
run. The scenario is upshift_1_2 followed by a cruise in 2nd (the driver demand falls to ~6 N·m
after the shift, so the car settles at ≈ 38 km/h instead of accelerating for 10 minutes).

Figures, from the logger's kernel receive timestamps over the time both programs run:

* period of each TCU message (5 IDs): mean, p99 and max of |period − 10 ms|
  (issue 7 targets: p99 ≤ 1 ms, max ≤ 3 ms);
* frames lost: frames the sender sent (TCU: 5 per cycle + the 5 safe-state frames, from its exit
  line; emulator: ``frames_sent`` of its KPI line) minus frames the logger received (target 0);
* sensor-frame-to-command latency: from each ESC_WheelSpeeds / TSS_Shafts frame to the next
  TCU_MotorTorqueReq, p50/p99/max.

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


def run_mode(out: Path, scenario: Path, duration: float, load: int) -> dict:
    cmd = [sys.executable, "-m", "tcu_bench.twoproc", "--netns", "--out", str(out), "--scenario", str(scenario),
           "--duration", str(duration), "--logger", "--load", str(load), "--no-trace", "--no-service-logs"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=duration + 120)
    except subprocess.TimeoutExpired:
        import os
        import signal

        os.killpg(proc.pid, signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=30)
    summary = json.loads((out / "summary.json").read_text())
    frames = read_bus_log(out / "bus.log")
    t0 = summary["emulator_t0_wall"]
    fig = timing_figures(frames, t_from=t0, t_to=t0 + duration)
    fig_all = timing_figures(frames)
    counts = count_ids(frames, list(TCU_IDS) + list(PLANT_IDS))
    tcu_sent = summary["tcu_sent_frames"][0]
    tcu_seen = sum(counts[i] for i in TCU_IDS)
    emu = summary.get("emulator_summary") or {}
    emu_sent = int(emu["frames_sent"]) if "frames_sent" in emu else None
    emu_seen = sum(counts[i] for i in PLANT_IDS)
    tcu_proc = next(p for p in summary["processes"] if p["role"] == "tcu")
    return {
        "mode": "load" if load else "idle",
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
    print(f"\n== {r['mode']}  ({r['duration_s']:.0f} s, ok={r['ok']}) ==")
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
    print(f"  TCU: {r['tcu_exit_line']}")
    print(f"  emulator: {r['kpi_line']}")
    if r["errors"]:
        print(f"  errors: {r['errors']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=600.0, help="seconds per mode (default 600)")
    p.add_argument("--modes", default="idle,load", help="comma list of idle, load (default both)")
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
    for mode in [m.strip() for m in a.modes.split(",") if m.strip()]:
        r = run_mode(out / mode, scenario, a.duration, 1 if mode == "load" else 0)
        results.append(r)
        print_mode(r)
    (out / "bench_two_process.json").write_text(json.dumps(results, indent=2))
    print(f"\nwrote {out / 'bench_two_process.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
