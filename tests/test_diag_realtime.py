"""Diagnostics in real time across processes (``realtime`` marker: not in the default run).

* ``kill -9`` of a process writing the store, 100 times (``tests/diag_kill_driver.py``), and of
  the real ``tcu-service run`` a few times: the store always loads.
* ``tcu-service run`` + ``plant-emulator run`` (ESC silenced by a scenario fault) + ``tcu-diag``
  as separate processes over ``udp_multicast`` inside a private network namespace
  (:func:`tcu_bench.netns.netns_command`; skipped with the reason where it cannot be made). Every
  process is bounded in time and stopped by its PID.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tcu_bench.netns import netns_command, netns_unavailable_reason
from tcu_service.diag import store

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.realtime


def test_kill_9_during_store_writes_100_times_store_always_loads(tmp_path):
    path = tmp_path / "dtc.json"
    r = subprocess.run([sys.executable, str(REPO / "tests" / "diag_kill_driver.py"), str(path), "100", "42"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["failures"] == [] and summary["backups"] == []
    assert summary["loaded"] == 100
    assert summary["last_operation_cycle"] == 100  # every child's start-up write was on disk before its kill


def _stop(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(5)


def test_kill_9_of_the_tcu_service_keeps_the_store_loadable(tmp_path):
    path = tmp_path / "dtc.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    for i, delay in enumerate((1.3, 1.6, 2.1)):  # while the lost-communication DTCs are being stored
        proc = subprocess.Popen([sys.executable, "-m", "tcu_service", "run", "--interface", "virtual", "--channel",
                                 f"kill{i}", "--controller", "pd", "--dtc-store", str(path), "--duration", "60"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        try:
            deadline = time.monotonic() + 60
            line = ""
            while "running on" not in line and time.monotonic() < deadline:
                line = proc.stderr.readline()
                if not line and proc.poll() is not None:
                    break
            assert "running on" in line, line
            time.sleep(delay)
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        finally:
            _stop(proc, signal.SIGKILL)
            proc.stderr.close()
        result = store.load(path)
        assert not result.corrupt and result.data is not None, result.message
        assert result.data["memory"]["operation_cycle"] == i + 1


SCENARIO = """
seed = 0
[scenario]
name = "esc_lost"
description = "1st gear at 21 km/h, ESC silenced after 25 s (the TCU starts in between)"
duration_s = 90.0
initial_gear = 1
initial_speed_kmh = 21.0
driver_torque_nm = 60.0
motor_base_torque_nm = 0.0
inertia_phase_time_ms = 400.0
tcu_required = true
events = []

[[faults]]
kind = "silence_node"
target = "ESC"
start_s = 25.0
"""
#: the same car without the fault, for the restarts (the rest bus is there, ESC included)
SCENARIO_OK = SCENARIO.split("[[faults]]")[0].replace('"esc_lost"', '"esc_ok"')

DRIVER = r"""
import json, os, signal, subprocess, sys, time
group, store_path, scenario, scenario_ok = sys.argv[1:5]
env = dict(os.environ, PYTHONUNBUFFERED="1")
bus = ["--interface", "udp_multicast", "--channel", group]
out = {}
def run_diag(*args, timeout=60):
    r = subprocess.run([sys.executable, "-m", "tcu_diag", *bus, "--timeout", "1.0", *args],
                       capture_output=True, text=True, timeout=timeout, env=env)
    return {"rc": r.returncode, "out": r.stdout, "err": r.stderr}
def start_tcu():
    p = subprocess.Popen([sys.executable, "-m", "tcu_service", "run", *bus, "--dtc-store", store_path,
                          "--vin", "WVWZZZ1KZAW000001", "--duration", "120"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 90
    line = ""
    while "running on" not in line and time.monotonic() < deadline:
        line = p.stderr.readline()
        if not line and p.poll() is not None:
            break
    return p, line
def stop(p, sig=signal.SIGTERM):
    if p.poll() is None:
        os.kill(p.pid, sig)
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            os.kill(p.pid, signal.SIGKILL); p.wait(5)
def wait_esc(present, timeout=120):
    import can
    b = can.Bus(interface="udp_multicast", channel=group)
    try:
        deadline = time.monotonic() + timeout
        last = time.monotonic()
        while time.monotonic() < deadline:
            m = b.recv(0.2)
            if m is not None and m.arbitration_id == 0x0D0:
                last = time.monotonic()
                if present:
                    return True
            elif not present and time.monotonic() - last > 1.0:
                return True
        return False
    finally:
        b.shutdown()
procs = []
try:
    out["no_tcu"] = run_diag("info")
    # the rest bus first, so the TCU never starts without it (that would be U-codes of its own)
    emu = subprocess.Popen([sys.executable, "-m", "plant_emulator", "run", *bus, "--scenario", scenario],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    procs.append(emu)
    out["esc_seen"] = wait_esc(True)
    tcu, line = start_tcu(); procs.append(tcu)
    out["tcu_line"] = line
    out["esc_silenced"] = wait_esc(False)  # the scenario fault silences ESC 25 s in
    time.sleep(1.5)  # lost after 100 ms, confirmed 0.5 s later
    out["info"] = run_diag("info")
    out["read_dtc"] = run_diag("read-dtc", "--mask", "0x08")
    out["snapshot"] = run_diag("snapshot", "U0121-87")
    out["supported"] = run_diag("read-dtc", "--mask", "0xFF")
    # the TCU first: stopping the rest bus first would be a real loss of communication to it
    stop(tcu)
    out["tcu_rc"] = tcu.returncode
    tcu_err = tcu.stderr.read(); tcu.stderr.close()
    stop(emu)
    out["emu_err"] = emu.stderr.read()[-2000:]; emu.stderr.close()
    out["tcu_err"] = tcu_err[-3000:]
    def with_rest_bus():
        emu = subprocess.Popen([sys.executable, "-m", "plant_emulator", "run", *bus, "--scenario", scenario_ok],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        procs.append(emu)
        wait_esc(True)
        tcu, line = start_tcu(); procs.append(tcu)
        time.sleep(1.5)
        return tcu, emu
    tcu, emu = with_rest_bus()
    out["after_restart"] = run_diag("read-dtc", "--mask", "0x08")
    out["after_restart_now"] = run_diag("read-dtc", "--mask", "0x01")
    out["clear"] = run_diag("clear-dtc")
    stop(tcu); tcu.stderr.close(); stop(emu)
    tcu, emu = with_rest_bus()
    out["after_clear"] = run_diag("read-dtc", "--mask", "0x08")
    stop(tcu); tcu.stderr.close(); stop(emu)
finally:
    for p in procs:
        stop(p, signal.SIGKILL)
print("RESULT " + json.dumps(out))
"""


def test_cross_process_tester_over_udp_multicast_in_a_namespace(tmp_path):
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(f"no private network namespace: {reason}")
    scenario = tmp_path / "esc_lost.toml"
    scenario.write_text(SCENARIO)
    scenario_ok = tmp_path / "esc_ok.toml"
    scenario_ok.write_text(SCENARIO_OK)
    store_path = tmp_path / "dtc.json"
    r = subprocess.run(netns_command([sys.executable, "-c", DRIVER, "ff11::4843:5531", str(store_path), str(scenario),
                                      str(scenario_ok)]),
                       capture_output=True, text=True, timeout=900, cwd=REPO)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, (r.returncode, r.stdout[-2000:], r.stderr[-3000:])
    out = json.loads(lines[-1][len("RESULT "):])
    assert out["no_tcu"]["rc"] == 1 and "0x7E1" in out["no_tcu"]["err"] and "0x7E9" in out["no_tcu"]["err"]
    assert len(out["no_tcu"]["err"].strip().splitlines()) == 1
    assert "running on" in out["tcu_line"]
    assert out["esc_seen"] and out["esc_silenced"], out
    info = out["info"]
    assert info["rc"] == 0, info
    assert "WVWZZZ1KZAW000001" in info["out"] and "HEVDCT-TCU-01" in info["out"]
    assert out["read_dtc"]["rc"] == 0 and "U0121-87" in out["read_dtc"]["out"], out["read_dtc"]
    assert "U0100-87" not in out["read_dtc"]["out"], out  # the rest of the rest bus was there
    snap = out["snapshot"]
    assert snap["rc"] == 0 and "vehicle speed" in snap["out"] and "0x0D0 ESC_WheelSpeeds" in snap["out"], snap
    assert out["supported"]["rc"] == 0
    assert "intrusion" not in out["tcu_err"]  # the looped-back response frames are our own echoes
    assert "U0121-87" in out["after_restart"]["out"], out["after_restart"]  # confirmed, still stored
    assert "U0121-87" not in out["after_restart_now"]["out"], out["after_restart_now"]  # but not failing now
    assert out["clear"]["rc"] == 0
    assert "U0121-87" not in out["after_clear"]["out"], out["after_clear"]
