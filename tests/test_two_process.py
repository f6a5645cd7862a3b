"""Two programs on one bus: ``tcu-service run`` + ``plant-emulator run`` as processes.

Every udp_multicast run happens inside a private network namespace made for it
(:func:`tcu_bench.netns.netns_command`; skipped with the reason where it cannot be made) through
the runner :mod:`tcu_bench.twoproc`, which bounds every process in time and stops it by PID. The
runner writes ``summary.json``; the checks below read it (exit codes, the emulator's KPI line,
KPIs recomputed from the emulator's trace, the TCU_Status timeline seen by a third, logging
process).

Real-time tolerance (measured here, 2 vCPU VM, 12 cross-process runs of upshift_1_2 — with the
TCU start-up fix emulated, see ``HOLD_COMMANDS_UNTIL_STARTED`` — against the lockstep
simulated-time run of the same code; see docs/TWO_PROCESS.md): the jitter of two independent
10 ms / 1 ms clocks (p99 |period − 10 ms| ≈ 2–4 ms) moves the inertia phase by typically
+0.01…0.03 s but up to +0.19 s (2 of 12 runs locked up late), the shift time by up to +0.20 s,
the torque phase by ≤ 1 ms, peak jerk by ≤ 24 %, friction energy by ≤ 9 %; the lock-up slip
acceleration and post-lock oscillation vary by up to ~100 % of their simulated value (they depend
on which 10 ms cycle sees the lock-up). ``REALTIME_TOL`` below is that spread with margin.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tcu_bench.netns import netns_command, netns_unavailable_reason
from tcu_bench.rtprio import twoproc_rt_args

REPO = Path(__file__).resolve().parents[1]
RUN_TIMEOUT_S = 150.0

#: simulated-time bench targets (tests/test_bench.py, H∞ nominal upshift_1_2): key → (lo, hi)
BENCH_TARGETS: dict[str, tuple[float, float]] = {
    "inertia_phase_s": (0.38, 0.42),
    "peak_jerk_m_s3": (0.0, 5.0),
    "lockup_slip_accel_rad_s2": (0.0, 50.0),
    "friction_energy_j": (0.0, 2000.0),
    "post_lock_oscillation_pct": (0.0, 2.0),
}
#: measured real-time tolerance, cross-process vs simulated time: key → (abs, rel); allowed
#: deviation = abs + rel·|simulated value|
REALTIME_TOL: dict[str, tuple[float, float]] = {
    "inertia_phase_s": (0.20, 0.0),
    "shift_time_s": (0.22, 0.0),
    "torque_phase_s": (0.03, 0.0),
    "peak_jerk_m_s3": (1.0, 0.30),
    "friction_energy_j": (100.0, 0.20),
    "lockup_slip_accel_rad_s2": (60.0, 1.0),
    "post_lock_oscillation_pct": (3.0, 1.0),
}


# --------------------------------------------------------------------------------- helpers
def _need_netns() -> None:
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)


def _vcan0_unavailable_reason() -> str | None:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)  # type: ignore[attr-defined]
    except (AttributeError, OSError) as exc:
        if isinstance(exc, AttributeError) or exc.errno in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT):
            return "no SocketCAN in this kernel"
        return f"no SocketCAN in this kernel ({exc})"
    try:
        s.bind(("vcan0",))
    except OSError as exc:
        return f"vcan0 not present ({exc.strerror}); ip link add dev vcan0 type vcan; ip link set up vcan0"
    finally:
        s.close()
    return None


def run_twoproc(out: Path, *args: str, interface: str = "udp_multicast", timeout_s: float = RUN_TIMEOUT_S) -> dict[str, Any]:
    """Run ``python -m tcu_bench.twoproc`` (in a fresh namespace for udp_multicast); bounded,
    stopped by PID (SIGTERM to its group, then SIGKILL)."""
    argv = [sys.executable, "-m", "tcu_bench.twoproc", "--out", str(out), *args]
    if not any(a.endswith("-rt-priority") for a in args):
        argv += twoproc_rt_args()  # both under SCHED_FIFO where permitted, as on an ECU and a HIL rig
    if interface == "udp_multicast":
        cmd = netns_command(argv)
    else:
        cmd = argv + ["--interface", "socketcan", "--channel", "vcan0"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            stdout, stderr = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            stdout, stderr = proc.communicate()
        pytest.fail(f"twoproc did not finish in {timeout_s} s: {stderr[-2000:]}")
    path = out / "summary.json"
    assert path.exists(), f"no summary (rc {proc.returncode}): {stderr[-2000:]} {stdout[-500:]}"
    summary = json.loads(path.read_text())
    summary["_rc"] = proc.returncode
    summary["_stderr"] = stderr
    return summary


def proc_of(summary: dict[str, Any], name: str) -> dict[str, Any]:
    return next(p for p in summary["processes"] if p["name"] == name)


def phases(summary: dict[str, Any], t_from: float = -1e9, t_to: float = 1e9) -> list[dict[str, Any]]:
    """TCU_Status changes seen by the logger (times relative to the emulator's first frame)."""
    return [e for e in summary.get("status_timeline", []) if t_from <= e["t_s"] <= t_to]


def phase_at(summary: dict[str, Any], t: float) -> dict[str, Any] | None:
    last = None
    for e in summary.get("status_timeline", []):
        if e["t_s"] <= t:
            last = e
    return last


def describe(summary: dict[str, Any]) -> str:
    procs = [(p["name"], p["returncode"], p["ended_by"], p["stderr_tail"][-2:]) for p in summary["processes"]]
    return json.dumps({"errors": summary["errors"], "kpi_line": summary.get("kpi_line"),
                       "kpi_line_2": summary.get("kpi_line_2"), "processes": procs,
                       "timeline": summary.get("status_timeline", [])[:30]}, indent=1)


@pytest.fixture(scope="module")
def simulated_kpis() -> dict[str, Any]:
    """The same scenario, controller and code in lockstep simulated time (the reference)."""
    from tcu_bench.harness import RunConfig, run_lockstep

    return run_lockstep(RunConfig(scenario="upshift_1_2", controller="hinf", ff_error=0.0)).kpis


def _check_clean_upshift(s: dict[str, Any]) -> None:
    emu, tcu = proc_of(s, "emulator"), proc_of(s, "tcu")
    assert emu["returncode"] == 0 and emu["ended_by"] == "self", describe(s)
    assert tcu["returncode"] == 0, describe(s)  # SIGTERM: safe-state frames sent, exit 0
    line = s["kpi_line"]
    assert line and line.startswith("upshift_1_2:") and "stopped_by=scenario_end" in line, describe(s)
    assert len(line.splitlines()) == 1
    k = s["kpis"]
    assert k["shift_completed"] is True, describe(s)
    assert k["safe_state"] is False, describe(s)
    assert s["emulator_summary"]["commands_rejected"] == "0", line


# --------------------------------------------------------------------------------- udp_multicast
@pytest.fixture(scope="module")
def upshift_udp(tmp_path_factory) -> dict[str, Any]:
    _need_netns()
    return run_twoproc(tmp_path_factory.mktemp("twoproc_upshift"), "--logger")


@pytest.mark.netns
def test_udp_upshift_both_programs_exit_cleanly_with_kpi_line(upshift_udp):
    s = upshift_udp
    assert s["netns_private"] is True
    emu, tcu, logger = proc_of(s, "emulator"), proc_of(s, "tcu"), proc_of(s, "logger")
    assert emu["returncode"] == 0 and emu["ended_by"] == "self", describe(s)
    assert tcu["returncode"] == 0 and tcu["ended_by"].startswith("SIGTERM"), describe(s)
    assert "safe-state frames sent" in tcu["stderr_tail"][-1]
    assert s["kpi_line"].startswith("upshift_1_2:") and "stopped_by=scenario_end" in s["kpi_line"]
    # the third process saw both sides
    c = s["logger_counts"]
    assert c["0x0A0"] >= 340 and c["0x130"] >= 340, c
    assert logger["t_ready_s"] is not None


@pytest.mark.netns
def test_udp_upshift_tcu_waits_in_fixed_gear_with_rx_timeout_until_emulator(upshift_udp):
    s = upshift_udp
    first = s["status_timeline"][0]
    assert first["t_s"] < 0 and first["phase"] == "FIXED_GEAR" and first["fault_rx_timeout"] == 1, describe(s)
    valid = next(e for e in s["status_timeline"] if e["fault_rx_timeout"] == 0)
    assert 0.0 <= valid["t_s"] <= 0.1, describe(s)  # valid within a few frames of the emulator


@pytest.mark.netns
def test_udp_upshift_completed(upshift_udp):
    _check_clean_upshift(upshift_udp)


@pytest.mark.netns
def test_udp_upshift_tcu_never_commands_neutral_under_a_driving_car(upshift_udp):
    """The car drives in 1st from the emulator's first millisecond; no TCU command may take the
    gear out before the shift (trace column ``shaft1_gear`` stays 1 until the shift starts).

    The defect it guards against: a TCU that sends TCU_GearCmd N/N (E2E-valid) while it waits for
    valid inputs; the emulator's TSS obeys it at its start, the car drops out of 1st and the
    engine flares before the shift, which then spoils every shift KPI."""
    from tcu_bench.kpis import read_trace_csv

    tr = read_trace_csv(Path(upshift_udp["out"]) / "trace.csv")
    t_shift = upshift_udp["kpis"]["t_shift_start_s"] or 0.5
    pre = [g for t, g in zip(tr["time_s"], tr["shaft1_gear"]) if t < t_shift]
    assert min(pre) == 1, "shaft 1 went to neutral before the shift: TCU_GearCmd N while waiting"


@pytest.mark.netns
def test_udp_upshift_kpis_match_simulated_time_within_realtime_tolerance(upshift_udp, simulated_kpis):
    _check_clean_upshift(upshift_udp)
    k, sim = upshift_udp["kpis"], simulated_kpis
    bad = {}
    for key, (a, r) in REALTIME_TOL.items():
        if sim.get(key) is None or k.get(key) is None:
            bad[key] = (k.get(key), sim.get(key))
            continue
        if abs(k[key] - sim[key]) > a + r * abs(sim[key]):
            bad[key] = (k[key], sim[key], a + r * abs(sim[key]))
    assert not bad, f"cross-process vs simulated (value, simulated, allowed): {bad}"


@pytest.mark.netns
def test_udp_upshift_kpis_within_bench_targets_widened(upshift_udp, simulated_kpis):
    _check_clean_upshift(upshift_udp)
    k, sim = upshift_udp["kpis"], simulated_kpis
    bad = {}
    for key, (lo, hi) in BENCH_TARGETS.items():
        if sim.get(key) is None or not lo <= sim[key] <= hi:
            # the simulated-time bench misses this target itself (xfailed with its figures in
            # tests/test_bench.py); cross-process is held to the simulated value instead, by
            # test_udp_upshift_kpis_match_simulated_time_within_realtime_tolerance
            continue
        a, r = REALTIME_TOL[key]
        widen = a + r * abs(sim.get(key) or 0.0)
        v = k.get(key)
        if v is None or not (lo - widen <= v <= hi + widen):
            sim_ok = sim.get(key) is not None and lo <= sim[key] <= hi
            bad[key] = {"cross_process": v, "target": (lo, hi), "widened_by": round(widen, 4),
                        "simulated": sim.get(key), "simulated_meets_target": sim_ok}
    assert not bad, f"KPIs outside the bench targets widened by the real-time tolerance: {bad}"


#: Test double of the proposed TCU change (report): no command frames (TCU_MotorTorqueReq,
#: TCU_ClutchCmd, TCU_GearCmd) until all inputs have been valid once; status/debug as before.
HOLD_COMMANDS_UNTIL_STARTED = """\
import sys
from tcu_service import cli, node as node_mod

_orig = node_mod.TcuNode.step
_cmd_ids = {0x100, 0x110, 0x120}


def step(self, t_s):
    frames = _orig(self, t_s)
    if not self.ladder.started:
        frames = [f for f in frames if f.arbitration_id not in _cmd_ids]
    return frames


node_mod.TcuNode.step = step
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.mark.slow
@pytest.mark.netns
def test_udp_upshift_with_proposed_startup_fix_matches_simulated_time(tmp_path, simulated_kpis):
    """With the TCU holding its command frames until its inputs are valid (a test double of the
    proposed change), the cross-process upshift matches simulated time within REALTIME_TOL."""
    _need_netns()
    shim = tmp_path / "tcu_hold_commands.py"
    shim.write_text(HOLD_COMMANDS_UNTIL_STARTED)
    s = run_twoproc(tmp_path / "run", "--logger", "--tcu-cmd", f"{sys.executable} {shim}")
    _check_clean_upshift(s)
    k, sim = s["kpis"], simulated_kpis
    bad = {key: (k.get(key), sim.get(key)) for key, (a, r) in REALTIME_TOL.items()
           if k.get(key) is None or abs(k[key] - sim[key]) > a + r * abs(sim[key])}
    assert not bad, bad


# --------------------------------------------------------------------------------- start order
@pytest.mark.netns
def test_udp_emulator_first_falls_back_then_normal_operation(tmp_path):
    """Emulator first: its MCU/CAS fall back until the TCU's commands are valid (the TCU is
    launched gap_s after the emulator's first frame, and then needs its own start-up time); then
    the fallbacks end and the car is under TCU control (no SAFE_STATE while the emulator runs).
    The gap is explicit so the order does not rest on how slow the TCU's start-up happens to be
    on this host. (The TCU's very first TCU_Status is already valid here: it opens its bus before
    building the controller, so the socket buffer already holds emulator frames.)"""
    _need_netns()
    gap_s = 1.0
    s = run_twoproc(tmp_path, "--order", "emulator-first", "--gap", str(gap_s), "--duration", "11", "--logger")
    assert s["logger_counts"]["0x130"] > 100, "the TCU never ran (start-up > 10 s?): " + describe(s)
    emu = proc_of(s, "emulator")
    assert emu["returncode"] == 0 and emu["ended_by"] == "self", describe(s)
    assert "fallback_entries[MCU=1,CAS=1,TSS=1]" in s["kpi_line"], s["kpi_line"]
    k = s["kpis"]
    assert k["cas_fallback_ms"] > 500 and k["mcu_fallback_ms"] > 500, k
    from tcu_bench.kpis import read_trace_csv

    tr = read_trace_csv(Path(s["out"]) / "trace.csv")
    assert tr["cas_fallback"][-1] == 0 and tr["mcu_fallback"][-1] == 0, "fallback still active at the end"
    tl = s["status_timeline"]
    assert tl and tl[0]["t_s"] > gap_s, describe(s)  # the TCU came later
    assert not any(e["phase"] == "SAFE_STATE" for e in phases(s, 0, 10.9)), describe(s)
    assert phase_at(s, 10.9)["fault_rx_timeout"] == 0, describe(s)


# --------------------------------------------------------------------------------- restarts
@pytest.mark.slow
@pytest.mark.netns
def test_udp_tcu_killed_mid_shift_and_restarted(tmp_path):
    """TCU SIGKILLed in the shift (no safe-state frames): the emulator's ECUs fall back after
    100 ms (MCU ignores the intervention, CAS opens both clutches); after the restarted TCU's
    commands are valid the fallbacks end and the new TCU runs without SAFE_STATE."""
    _need_netns()
    s = run_twoproc(tmp_path, "--duration", "8", "--kill", "tcu", "--kill-at", "0.75", "--restart-after", "0.3",
                    "--logger")
    emu, tcu1, tcu2 = proc_of(s, "emulator"), proc_of(s, "tcu"), proc_of(s, "tcu_2")
    assert tcu1["ended_by"].startswith("SIGKILL"), describe(s)
    # the emulator ran to its end and says the TCU was lost mid-run (exit 1, docs/DESIGN.md §7)
    assert emu["returncode"] == 1 and emu["ended_by"] == "self", describe(s)
    assert any("TCU lost mid-run" in line for line in emu["stderr_tail"]), describe(s)
    assert tcu2["returncode"] == 0, describe(s)
    from tcu_bench.kpis import read_trace_csv

    tr = read_trace_csv(Path(s["out"]) / "trace.csv")
    t = tr["time_s"]
    killed = s["killed_at_s"]
    fb = [(ti, c, m) for ti, c, m in zip(t, tr["cas_fallback"], tr["mcu_fallback"]) if c or m]
    assert fb, "no fallback after the TCU was killed"
    assert "fallback_entries[MCU=1,CAS=1" in s["kpi_line"], s["kpi_line"]
    assert tr["cas_fallback"][-1] == 0 and tr["mcu_fallback"][-1] == 0, "fallback still active at the end"
    assert fb[0][0] > killed, (fb[0], killed)
    # the restarted TCU: FIXED_GEAR + FaultRxTimeout first, then valid; never SAFE_STATE
    after = phases(s, s["tcu_2_ready_at_s"], 7.9)
    assert after and all(e["phase"] != "SAFE_STATE" for e in after), describe(s)
    assert phase_at(s, 7.9)["fault_rx_timeout"] == 0, describe(s)


@pytest.mark.netns
def test_udp_emulator_killed_while_shifting_tcu_goes_safe_state(tmp_path):
    """Emulator SIGKILLed in the shift and restarted: the TCU goes SAFE_STATE (latched), the new
    emulator sees SAFE_STATE throughout. Runs the TCU with HOLD_COMMANDS_UNTIL_STARTED so the
    start-up neutral-gear defect (see test_udp_upshift_tcu_never_commands_neutral_...) cannot
    prevent the shift; the double changes nothing once the inputs have been valid."""
    _need_netns()
    shim = tmp_path / "tcu_hold_commands.py"
    shim.write_text(HOLD_COMMANDS_UNTIL_STARTED)
    s = run_twoproc(tmp_path / "run", "--tcu-cmd", f"{sys.executable} {shim}", "--duration", "3.5", "--kill", "emulator", "--kill-at", "0.65",
                    "--restart-after", "0.5", "--logger")
    tl = s["status_timeline"]
    shifting = [e for e in tl if e["phase"] in ("PRESELECT", "TORQUE_PHASE", "INERTIA_PHASE", "LOCKUP")]
    assert shifting, describe(s)
    safe = next((e for e in tl if e["phase"] == "SAFE_STATE"), None)
    assert safe is not None and safe["t_s"] > shifting[0]["t_s"], describe(s)
    # latched: the second emulator sees SAFE_STATE all along
    k2 = s["kpis_2"]
    assert k2 is not None and k2["safe_state"] is True and k2["shift_completed"] is False, describe(s)
    from tcu_bench.kpis import read_trace_csv

    tr = read_trace_csv(Path(s["out"]) / "trace_2.csv")
    seen = {str(p) for p in tr["shift_phase"] if str(p) not in ("NONE", "nan")}
    assert seen == {"SAFE_STATE"}, seen
    # the second emulator's scenario did not complete: exit 1 naming SAFE_STATE (docs/DESIGN.md §7)
    emu2 = proc_of(s, "emulator_2")
    assert emu2["returncode"] == 1 and any("SAFE_STATE" in line for line in emu2["stderr_tail"]), describe(s)
    assert proc_of(s, "tcu")["returncode"] == 0, describe(s)


@pytest.mark.netns
def test_udp_emulator_restarted_in_fixed_gear_tcu_waits_then_resumes(tmp_path):
    """Emulator killed after the shift (FIXED_GEAR 2) and restarted: the TCU must *wait* —
    FIXED_GEAR with FaultRxTimeout, no SAFE_STATE — and run the new emulator's scenario.
    (TCU run with HOLD_COMMANDS_UNTIL_STARTED, as in the test above.)"""
    _need_netns()
    shim = tmp_path / "tcu_hold_commands.py"
    shim.write_text(HOLD_COMMANDS_UNTIL_STARTED)
    s = run_twoproc(tmp_path / "run", "--tcu-cmd", f"{sys.executable} {shim}", "--duration", "3.5", "--kill", "emulator", "--kill-at", "2.5",
                    "--restart-after", "0.5", "--logger")
    tl = s["status_timeline"]
    assert any(e["phase"] == "FIXED_GEAR" and e["current_gear"] == 2 for e in tl), describe(s)
    waited = [e for e in tl if e["fault_rx_timeout"] == 1 and e["t_s"] > 2.5]
    assert waited, describe(s)
    assert not any(e["phase"] == "SAFE_STATE" for e in phases(s, 0.0, 1e9)[:-1]), describe(s)
    k2 = s["kpis_2"]
    assert k2 is not None and k2["safe_state"] is False and k2["shift_completed"] is True, describe(s)


# --------------------------------------------------------------------------------- vcan0
VCAN_REASON = _vcan0_unavailable_reason()


@pytest.mark.vcan
@pytest.mark.skipif(VCAN_REASON is not None, reason=VCAN_REASON or "")
def test_vcan0_upshift(tmp_path, simulated_kpis):
    s = run_twoproc(tmp_path, "--logger", interface="socketcan")
    _check_clean_upshift(s)
    assert s["logger_counts"]["0x130"] >= 340


@pytest.mark.vcan
@pytest.mark.skipif(VCAN_REASON is not None, reason=VCAN_REASON or "")
def test_vcan0_emulator_first(tmp_path):
    s = run_twoproc(tmp_path, "--order", "emulator-first", "--duration", "7", "--logger", interface="socketcan")
    assert proc_of(s, "emulator")["returncode"] == 0, describe(s)
    assert "fallback_entries[MCU=1,CAS=1,TSS=1]" in s["kpi_line"], s["kpi_line"]


# --------------------------------------------------------------------------------- the runner
def test_twoproc_refuses_udp_multicast_in_the_host_namespace(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tcu_bench.twoproc", "--out", str(tmp_path)], cwd=REPO,
                       capture_output=True, text=True, timeout=60)
    from tcu_bench.twoproc import in_private_netns

    if in_private_netns():
        pytest.skip("this test itself runs inside a private namespace")
    assert r.returncode == 2 and "refusing" in r.stderr
    assert not (tmp_path / "summary.json").exists()


@pytest.mark.parametrize("group", ["ff15::1", "239.74.163.2", "ff02::1"])
def test_twoproc_refuses_non_interface_local_groups(tmp_path, group):
    r = subprocess.run([sys.executable, "-m", "tcu_bench.twoproc", "--out", str(tmp_path), "--channel", group],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "ff11" in r.stderr


def test_timing_figures_on_a_synthetic_log():
    from tcu_bench.twoproc import timing_figures

    frames = []
    for k in range(200):
        t = 100.0 + 0.010 * k + (0.002 if k == 50 else 0.0)
        frames += [(t - 0.004, 0x0D0, b""), (t, 0x100, b""), (t, 0x130, b"")]
    f = timing_figures(frames)
    m = f["messages"]["TCU_MotorTorqueReq"]
    assert m["count"] == 200 and m["dev_max_ms"] == pytest.approx(2.0, abs=1e-6)
    lat = f["sensor_to_command_latency_ms"]
    assert lat["p50"] == pytest.approx(4.0, abs=1e-6)


def test_tcu_sent_frames_prefers_the_tcus_own_counter():
    from tcu_bench.twoproc import tcu_sent_frames

    new = ("tcu-service: stopped after 6122 cycles, 0 overruns, 0 send errors, 30501 frames sent, "
           "tick lateness p50 0.044 p99 2.355 max 4.699 ms; safe-state frames sent")
    assert tcu_sent_frames(["x", new]) == 30501
    old = "tcu-service: stopped after 10 cycles, 0 overruns, 0 send errors; safe-state frames sent"
    assert tcu_sent_frames([old]) == 55


def test_tcu_timing_figures_separate_ticker_and_receiver(tmp_path):
    """Synthetic timing log + logger frames: lateness, send offsets and kernel − send come out."""
    from tcu_bench.twoproc import read_tcu_timing, tcu_timing_figures

    rows = ["kind,cycle,arbitration_id,t_wall,data_hex"]
    frames = []
    for k in range(100):
        d = 1000.0 + 0.010 * k
        late = 0.003 if k == 40 else 0.0001
        rows += [f"deadline,{k},-1,{d:.7f},", f"wake,{k},-1,{d + late:.7f},", f"stepped,{k},-1,{d + late + 0.0003:.7f},"]
        rows.append(f"rx,{k - 1},208,{d - 0.004:.7f},")  # ESC frame 4 ms before cycle k, used by cycle k
        for j, fid in enumerate((0x100, 0x110)):
            ts = d + late + 0.0004 + 0.00002 * j
            data = bytes([k % 16, j])
            rows.append(f"send,{k},{fid},{ts:.7f},{data.hex()}")
            frames.append((ts - 0.000003, fid, data))  # kernel timestamp: inside sendto
    rows += ["gc_start,7,0,1000.0705000,", "gc_stop,7,0,1000.0705500,"]
    path = tmp_path / "tcu_timing.csv"
    path.write_text("\n".join(rows) + "\n")
    f = tcu_timing_figures(read_tcu_timing(path), frames)
    assert f["tick_lateness_ms"]["max"] == pytest.approx(3.0, abs=1e-3)
    assert f["tick_lateness_ms"]["p50"] == pytest.approx(0.1, abs=1e-3)
    assert f["step_ms"]["p50"] == pytest.approx(0.3, abs=1e-3)
    assert f["send_offset_ms"]["TCU_ClutchCmd"]["p50"] == pytest.approx(0.52, abs=1e-3)
    assert f["sender_period_dev_ms"]["TCU_MotorTorqueReq"]["max"] == pytest.approx(2.9, abs=1e-3)
    assert f["kernel_minus_send_ms"]["TCU_MotorTorqueReq"]["p50"] == pytest.approx(-0.003, abs=1e-4)
    assert f["sent_frames_not_found_in_logger"] == 0
    lat = f["sensor_to_consuming_command_ms"]["ESC_WheelSpeeds"]
    assert lat["p50"] == pytest.approx(4.5, abs=1e-3) and lat["max"] == pytest.approx(7.4, abs=1e-3)
    assert f["gc"] == {"pauses": 1, "max_ms": pytest.approx(0.05, abs=1e-3), "inside_a_cycle": 1}
