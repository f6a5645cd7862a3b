"""Start-up order of the two programs over ``udp_multicast`` in a private network namespace.

* emulator first, TCU 2 s after the emulator's first frame: the scenario waits at t = 0 for the
  TCU, then the shift completes and both exit 0;
* no TCU at all with ``--wait-tcu 2``: the emulator exits 1 with one clear line;
* the TCU alone: ``TCU_GearCmd`` is on the bus every 10 ms (HOLD while the gears are unknown).

Each case runs a small driver inside its own namespace that bounds every process in time and
stops it by PID.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import can
import pytest

from hevcan.codec import CanCodec
from hevcan.messages import GEAR_TARGET_HOLD, TCU_GEAR_CMD
from tcu_bench.netns import netns_command, netns_unavailable_reason
from tcu_bench.rtprio import emulator_rt_args, tcu_rt_args

pytestmark = [pytest.mark.realtime, pytest.mark.netns]

DRIVER = textwrap.dedent('''
    import json, signal, subprocess, sys, time
    py = sys.executable
    bus = ["--interface", "udp_multicast", "--channel", "ff11::4843:5531"]
    case = sys.argv[1]
    rt = json.loads(sys.argv[2])  # --rt-priority options per program, where SCHED_FIFO is permitted
    procs = {}

    def start(name, argv):
        argv = [*argv, *rt[argv[0]]]
        procs[name] = subprocess.Popen([py, "-m", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def finish(name, timeout, stop=False):
        p = procs[name]
        if stop and p.poll() is None:
            p.send_signal(signal.SIGTERM)
        try:
            out, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
        return {"rc": p.returncode, "out": out, "err": err}

    res = {}
    try:
        if case == "emulator_first":
            import can
            with can.Bus(interface="udp_multicast", channel=bus[3]) as watch:
                start("emu", ["plant_emulator", "run", *bus, "--scenario", "upshift_1_2", "--wait-tcu", "90",
                              "--trace", "trace.csv"])
                watch.recv(60.0)  # the emulator's first frame: its clock (and hold) has started
            time.sleep(2.0)
            start("tcu", ["tcu_service", "run", *bus, "--log", "tcu.asc"])
            res["emu"] = finish("emu", 150)
            res["tcu"] = finish("tcu", 20, stop=True)
        elif case == "no_tcu":
            start("emu", ["plant_emulator", "run", *bus, "--scenario", "upshift_1_2", "--wait-tcu", "2"])
            res["emu"] = finish("emu", 90)
        elif case == "tcu_alone":
            start("tcu", ["tcu_service", "run", *bus, "--duration", "1.5", "--log", "tcu.asc"])
            res["tcu"] = finish("tcu", 90)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    json.dump(res, open("result.json", "w"))
''')


def _run(case: str, tmp_path: Path) -> dict:
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    (tmp_path / "driver.py").write_text(DRIVER)
    rt = {"tcu_service": tcu_rt_args(), "plant_emulator": emulator_rt_args()}
    proc = subprocess.run(netns_command([sys.executable, "driver.py", case, json.dumps(rt)]), cwd=tmp_path,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    return json.loads((tmp_path / "result.json").read_text())


def test_emulator_first_tcu_two_seconds_later_completes_the_shift(tmp_path: Path) -> None:
    res = _run("emulator_first", tmp_path)
    emu, tcu = res["emu"], res["tcu"]
    assert emu["rc"] == 0, emu["err"]
    assert "Traceback" not in emu["err"] + tcu["err"]
    summary = emu["out"].strip().splitlines()[-1]
    assert " gear=2 " in summary and "stopped_by=scenario_end" in summary, summary
    waited = float(summary.split("waited_for_tcu=")[1].split()[0])
    assert waited >= 2.0, summary  # the scenario clock held while the TCU started
    assert tcu["rc"] == 0, tcu["err"]
    rows = (tmp_path / "trace.csv").read_text().splitlines()
    # the trace starts at scenario time 0, after the wait: its first row is the state after the
    # first 1 ms step, as in the lockstep bench's trace
    assert float(rows[1].split(",")[0]) == pytest.approx(0.001), rows[1][:40]
    assert "SAFE_STATE" not in "".join(rows[1:-50])


def test_no_tcu_exits_non_zero_with_one_clear_line(tmp_path: Path) -> None:
    emu = _run("no_tcu", tmp_path)["emu"]
    assert emu["rc"] == 1
    lines = emu["err"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("plant-emulator: error:"), emu["err"]
    assert "no TCU" in lines[0] and "--wait-tcu 2" in lines[0]


def test_tcu_alone_sends_gear_cmd_every_10_ms(tmp_path: Path) -> None:
    tcu = _run("tcu_alone", tmp_path)["tcu"]
    assert tcu["rc"] == 0, tcu["err"]
    assert "running on udp_multicast channel ff11::4843:5531" in tcu["err"]  # not "unknown"
    codec = CanCodec()
    gear_id = codec.spec(TCU_GEAR_CMD).frame_id
    frames = [m for m in can.LogReader(str(tmp_path / "tcu.asc")) if m.arbitration_id == gear_id]
    frames = frames[:-1]  # the last one is the safe-state frame at shutdown
    assert len(frames) >= 140, len(frames)
    periods = [(b.timestamp - a.timestamp) * 1e3 for a, b in zip(frames, frames[1:])]
    assert sum(periods) / len(periods) == pytest.approx(10.0, abs=0.5)
    assert max(periods) < 50.0  # a receiver's 100 ms timeout never sees a gap
    values = {(v["Shaft1GearTarget"], v["Shaft2GearTarget"]) for v in (codec.decode(gear_id, m.data) for m in frames)}
    assert values == {(GEAR_TARGET_HOLD, GEAR_TARGET_HOLD)}
