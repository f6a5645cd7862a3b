"""``tcu-service`` command line: help, usage errors, bus errors, SIGTERM handling (subprocesses)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import can
import pytest

from hevcan.codec import CanCodec
from tcu_service.cli import build_parser, main
from tcu_service.types import ShiftPhase

PY = [sys.executable, "-m", "tcu_service"]


def _run(args, timeout=60.0):
    return subprocess.run(PY + args, capture_output=True, text=True, timeout=timeout)


def test_help_of_every_command():
    for args in (["--help"], ["run", "--help"], ["design", "--help"]):
        with pytest.raises(SystemExit) as e:
            main(args)
        assert e.value.code == 0
    text = build_parser().format_help()
    assert "run" in text and "design" in text


@pytest.mark.parametrize("args", [["run", "--controller", "lqr"], ["run", "--ff-error", "1.5"],
                                  ["run", "--duration", "-1"], [], ["fly"]])
def test_bad_usage_exits_2(args, capsys):
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2


def test_bus_that_cannot_open_is_one_line_and_exit_3():
    p = _run(["run", "--interface", "udp_multicast", "--channel", "239.0.0.1"])
    assert p.returncode == 3
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tcu-service: error:") and "ff11" in lines[0]
    p = _run(["run", "--interface", "nosuchbus"])
    assert p.returncode == 3 and "unknown CAN interface" in p.stderr


@pytest.mark.realtime
def test_duration_run_exits_0(tmp_path):
    log = tmp_path / "tcu.log"
    p = _run(["run", "--interface", "virtual", "--channel", f"cli-{os.getpid()}", "--duration", "0.3",
              "--controller", "pd", "--log", str(log)])
    assert p.returncode == 0, p.stderr
    assert "safe-state frames sent" in p.stderr
    frames = list(can.LogReader(str(log)))
    # alone on the bus the TCU waits: five frames per 10 ms cycle for 0.3 s from the first tick;
    # TCU_GearCmd stays cyclic and says HOLD (the engaged gears are unknown without TSS_Shafts)
    assert len(frames) >= 5 * 30
    gear = [f for f in frames if f.arbitration_id == 0x120]
    assert len(gear) >= 30
    assert {(v["Shaft1GearTarget"], v["Shaft2GearTarget"]) for v in
            (CanCodec().decode(0x120, f.data) for f in gear)} == {(7, 7)}


@pytest.mark.realtime
def test_sigterm_sends_safe_frames_and_exits_0_within_1s(tmp_path, codec):
    log = tmp_path / "tcu.log"
    proc = subprocess.Popen(PY + ["run", "--interface", "virtual", "--channel", f"sig-{os.getpid()}",
                                  "--log", str(log)], stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        deadline = time.monotonic() + 60.0
        while "running on" not in line:  # bounded: imports on a loaded machine take seconds
            assert time.monotonic() < deadline and proc.poll() is None, line
            line = proc.stderr.readline()
        time.sleep(0.3)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5.0)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    rest = proc.stderr.read()
    assert rc == 0, rest
    assert elapsed < 1.0
    assert "safe-state frames sent" in rest
    last: dict[str, dict[str, float]] = {}
    for m in can.LogReader(str(log)):
        spec = codec.spec_by_id(m.arbitration_id)
        last[spec.name] = codec.decode(m.arbitration_id, m.data)
    assert last["TCU_Status"]["ShiftPhase"] == ShiftPhase.SAFE_STATE
    assert last["TCU_ClutchCmd"] == {**last["TCU_ClutchCmd"], "Clutch1PositionTarget": 0.0, "Clutch2PositionTarget": 0.0}
    assert last["TCU_MotorTorqueReq"]["TorqueInterventionActive"] == 0


def test_console_script_is_installed():
    import shutil

    exe = shutil.which("tcu-service", path=os.path.dirname(sys.executable))
    assert exe is not None
