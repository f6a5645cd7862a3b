"""Run ``tcu-service run`` and ``plant-emulator run`` as two processes on one bus.

``python -m tcu_bench.twoproc --out DIR [--duration S] [--logger] ...`` starts the two programs
(and optionally ``python -m can.logger`` as a third, watching process, and CPU-bound load
processes), bounds every one of them in time, stops them by PID (process group) and writes
``DIR/summary.json``: argv, PID, start/end times, exit code and how each process ended, the
emulator's one-line KPI summary, the KPIs recomputed from the emulator's trace
(``tcu_bench.kpis.compute_kpis``), the TCU_Status timeline and the bus-timing figures measured
from the logger's file.

``udp_multicast`` runs must happen inside a private network namespace so no datagram can reach
a real link (docs/DESIGN.md §5): the runner refuses to start them in the host's namespace; either run it
through :func:`tcu_bench.netns.netns_command` or pass ``--netns`` to have it re-execute itself
inside a fresh namespace. Only interface-local IPv6 groups (``ff11::…``) are accepted.

Timeline (times in ``summary.json`` are relative to the first emulator's t = 0, its first frame):

* ``--order tcu-first`` (default): start the TCU, wait until it prints ``running on`` (it takes
  ~3 s to import and build the controller), then start the emulator.
* ``--order emulator-first``: start the emulator, then the TCU ``--gap`` seconds later.
* ``--kill tcu|emulator --kill-at T [--restart-after D]`` (T in the first emulator's scenario
  time, taken from its first frame seen by a passive bus object of the runner): SIGKILL that process group at T
  (a crash, no safe-state frames), restart the same command D seconds later. A restarted
  emulator writes ``trace_2.csv`` / ``emulator_2.log`` and runs its own scenario from t = 0.

The run ends when the (last) emulator ends; the TCU is then stopped with SIGTERM (it sends its
safe-state frames and exits 0), the load processes are killed, and the logger gets SIGINT.

Exit code: 0 if every process ended as expected (the emulator(s) and the TCU with 0), 1 if not,
2 on bad usage / refusing to run outside a namespace.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from tcu_bench.buslog import (
    CMD_ID,
    PLANT_IDS,
    SENSOR_IDS,
    TCU_IDS,
    TCU_PERIOD_S,
    count_ids,
    emulator_summary,
    read_bus_log,
    read_tcu_timing,
    status_timeline,
    tcu_sent_frames,
    tcu_timing_figures,
    timing_figures,
    trace_kpis,
)

__all__ = [
    "CMD_ID", "PLANT_IDS", "SENSOR_IDS", "TCU_IDS", "TCU_PERIOD_S", "Runner", "TwoProcError", "build_parser",
    "check_channel", "count_ids", "emulator_summary", "in_private_netns", "main", "read_bus_log", "read_tcu_timing",
    "run", "status_timeline", "tcu_sent_frames", "tcu_timing_figures", "timing_figures", "trace_kpis",
]

from .errors import BenchError

DEFAULT_GROUP = "ff11::4843:5531"  # == hevcan.busfactory.DEFAULT_MULTICAST_GROUP
TCU_READY_MARK = "tcu-service: running on"
LOGGER_READY_MARK = "Connected to"


class TwoProcError(BenchError):
    """A two-process run could not be set up or did not produce its files."""


# ----------------------------------------------------------------------------------- namespace
def in_private_netns() -> bool:
    """True if every network interface this process can see is ``lo`` or one of the veth pair
    made by :func:`tcu_bench.netns.netns_command` (``v0``/``v1``, both inside): then no datagram
    can leave. (``/proc/1/ns/net`` is often unreadable in containers, so the namespace inode
    cannot be compared; the interface list comes from the kernel for *this* namespace.)"""
    import socket

    try:
        names = {name for _, name in socket.if_nameindex()}
    except OSError:
        return False
    return names <= {"lo", "v0", "v1"}


def check_channel(interface: str, channel: str | None) -> None:
    if interface == "udp_multicast":
        g = (channel or "").lower()
        if not (g.startswith("ff") and len(g) > 4 and g[3] == "1" and g[4] == ":"):
            raise TwoProcError(f"refusing udp_multicast group {channel!r}: only interface-local IPv6 "
                               f"groups (ff11::…) are allowed, e.g. {DEFAULT_GROUP}")


# ----------------------------------------------------------------------------------- processes
@dataclass
class Proc:
    role: str
    name: str
    argv: list[str]
    stdout_path: str
    stderr_path: str
    pid: int | None = None
    t_start_s: float | None = None  # relative to the runner's t0 (monotonic)
    t_ready_s: float | None = None
    t_end_s: float | None = None
    returncode: int | None = None
    ended_by: str = ""  # "self", "SIGTERM", "SIGINT", "SIGKILL", "timeout"
    _popen: Any = field(default=None, repr=False)

    def public(self) -> dict[str, Any]:
        return {k: v for k, v in vars(self).items() if not k.startswith("_")}


class Runner:
    """Starts, bounds and stops processes by PID / process group."""

    def __init__(self, out: Path, hard_timeout_s: float) -> None:
        self.out = out
        self.hard_timeout_s = hard_timeout_s
        self.t0 = time.monotonic()
        self.procs: list[Proc] = []

    def now(self) -> float:
        return time.monotonic() - self.t0

    def start(self, role: str, name: str, argv: list[str], bound_s: float | None = None) -> Proc:
        bound = bound_s if bound_s is not None else self.hard_timeout_s
        # coreutils timeout bounds the process even if this runner dies (-k: SIGKILL 3 s after the
        # TERM); --foreground: a signal sent to timeout reaches the program exactly once (without it
        # timeout re-sends it to the whole group, and a second SIGTERM can land after the program
        # removed its handler); --preserve-status: the program's own exit status
        full = ["timeout", "--foreground", "--preserve-status", "-k", "3", f"{bound:.1f}", *argv]
        p = Proc(role, name, full, str(self.out / f"{name}.stdout"), str(self.out / f"{name}.stderr"))
        with open(p.stdout_path, "wb") as so, open(p.stderr_path, "wb") as se:
            p._popen = subprocess.Popen(full, stdout=so, stderr=se, stdin=subprocess.DEVNULL,
                                        start_new_session=True, cwd=str(self.out))
        p.pid = p._popen.pid
        p.t_start_s = self.now()
        self.procs.append(p)
        return p

    def poll(self, p: Proc) -> bool:
        """True once ``p`` has ended (records its end)."""
        if p.returncode is not None:
            return True
        rc = p._popen.poll()
        if rc is None:
            return False
        p.returncode = rc
        p.t_end_s = self.now()
        if not p.ended_by:
            p.ended_by = "timeout" if rc == 124 else "self"
        return True

    def send_signal(self, p: Proc, sig: int) -> None:
        if self.poll(p):
            return
        try:
            if sig == signal.SIGKILL:
                os.killpg(p.pid, sig)  # the group: the timeout wrapper and the program
            else:
                os.kill(p.pid, sig)  # timeout forwards it to the program
        except ProcessLookupError:
            pass
        p.ended_by = p.ended_by or signal.Signals(sig).name

    def stop(self, p: Proc, sig: int = signal.SIGTERM, grace_s: float = 8.0) -> None:
        """Send ``sig``; SIGKILL the group if it has not ended after ``grace_s``."""
        if self.poll(p):
            return
        self.send_signal(p, sig)
        if not self.wait(p, grace_s):
            p.ended_by = f"{p.ended_by}+SIGKILL"
            self.send_signal(p, signal.SIGKILL)
            self.wait(p, 5.0)

    def wait(self, p: Proc, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.poll(p):
                return True
            time.sleep(0.01)
        return self.poll(p)

    def wait_for_text(self, p: Proc, text: str, timeout_s: float, stream: str = "stderr") -> bool:
        path = p.stderr_path if stream == "stderr" else p.stdout_path
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                if text in Path(path).read_text(errors="replace"):
                    p.t_ready_s = self.now()
                    return True
            except OSError:
                pass
            if self.poll(p):
                return False
            time.sleep(0.01)
        return False

    def kill_all(self) -> None:
        for p in self.procs:
            if not self.poll(p):
                self.send_signal(p, signal.SIGKILL)
                self.wait(p, 3.0)


def tail(path: str, n: int = 12) -> list[str]:
    try:
        return Path(path).read_text(errors="replace").splitlines()[-n:]
    except OSError:
        return []


# ----------------------------------------------------------------------------------- the run
class FirstFrameWatch:
    """A passive bus object that notes the wall/monotonic time of the first plant frame: the
    emulator's t = 0 (it needs ~1 s after launch to import and open its bus)."""

    def __init__(self, interface: str, channel: str | None) -> None:
        from hevcan.busfactory import open_bus

        self.bus = open_bus(interface, channel)

    def wait(self, timeout_s: float) -> tuple[float, float] | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = self.bus.recv(timeout=0.05)
            if msg is not None and msg.arbitration_id in PLANT_IDS:
                return time.time(), time.monotonic()
        return None

    def drain(self) -> None:
        while self.bus.recv(timeout=0) is not None:
            pass

    def close(self) -> None:
        self.bus.shutdown()


def build_commands(a: argparse.Namespace, trace: str, emu_log: str, tcu_log: str) -> tuple[list[str], list[str]]:
    py = sys.executable
    bus = ["--interface", a.interface] + (["--channel", a.channel] if a.channel else [])
    tcu = [*(shlex.split(a.tcu_cmd) if a.tcu_cmd else [py, "-m", "tcu_service"]), "run", *bus,
           "--controller", a.controller, "--ff-error", str(a.ff_error)]
    if a.tcu_rt_priority is not None:
        tcu += ["--rt-priority", str(a.tcu_rt_priority)]
    if a.tcu_gc is not None:
        tcu += ["--gc", a.tcu_gc]
    if a.tcu_timing:
        tcu += ["--timing-log", tcu_log.replace(".log", "_timing.csv")]
    emu = [py, "-m", "plant_emulator", "run", *bus, "--scenario", a.scenario, "--wait-tcu", f"{a.wait_tcu:g}"]
    if a.emulator_rt_priority is not None:
        emu += ["--rt-priority", str(a.emulator_rt_priority)]
    if not a.no_service_logs:
        tcu += ["--log", tcu_log]
        emu += ["--log", emu_log]
    if not a.no_trace:
        emu += ["--trace", trace]
    if a.duration is not None:
        emu += ["--duration", str(a.duration)]
    for s in a.set:
        emu += ["--set", s]
    return tcu, emu


def run(a: argparse.Namespace) -> dict[str, Any]:
    out = Path(a.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    from tcu_bench.harness import load_scenario

    sc = load_scenario(a.scenario, a.set)
    emu_duration = a.duration if a.duration is not None else sc.duration_s
    # every process is bounded: the whole run, plus start-up, restarts and slack
    bound = emu_duration + (a.restart_after or 0.0) * 2 + a.gap + 40.0
    r = Runner(out, bound)
    summary: dict[str, Any] = {"args": {k: v for k, v in vars(a).items()}, "out": str(out),
                               "netns_private": in_private_netns(), "ok": False, "errors": []}
    tcu_cmd, emu_cmd = build_commands(a, "trace.csv", "emulator.log", "tcu.log")
    tcu_cmd2, emu_cmd2 = build_commands(a, "trace_2.csv", "emulator_2.log", "tcu_2.log")
    logger = load = None
    tcus: list[Proc] = []
    emus: list[Proc] = []
    emu_t0_wall: float | None = None
    try:
        if a.logger:
            logger = r.start("logger", "logger", [sys.executable, "-m", "can.logger", "-i", a.interface,
                                                 *(["-c", a.channel] if a.channel else []), "-f", "bus.log"])
            if not r.wait_for_text(logger, LOGGER_READY_MARK, 15.0, stream="stdout"):
                raise TwoProcError(f"can.logger did not connect: {tail(logger.stderr_path)}")
        loads = [r.start("load", f"load_{i}", [sys.executable, "-c", "while True: pass"]) for i in range(a.load)]
        load = loads
        watch = FirstFrameWatch(a.interface, a.channel)
        try:
            if a.order == "tcu-first":
                tcus.append(r.start("tcu", "tcu", tcu_cmd))
                if not r.wait_for_text(tcus[0], TCU_READY_MARK, a.ready_timeout):
                    raise TwoProcError(f"tcu-service did not start: {tail(tcus[0].stderr_path)}")
                watch.drain()
                emus.append(r.start("emulator", "emulator", emu_cmd))
                first = watch.wait(30.0)
            else:
                emus.append(r.start("emulator", "emulator", emu_cmd))
                first = watch.wait(30.0)
                if a.gap:
                    time.sleep(a.gap)
                tcus.append(r.start("tcu", "tcu", tcu_cmd))
            if first is None:
                raise TwoProcError(f"no emulator frame on the bus: {tail(emus[0].stderr_path)}")
            emu_t0_wall, emu_t0_mono = first
            summary["emulator_t0_wall"] = emu_t0_wall

            def emu_time() -> float:
                return time.monotonic() - emu_t0_mono

            # kill / restart (times in the first emulator's scenario time)
            if a.kill:
                while emu_time() < a.kill_at:
                    if r.poll(emus[-1]):
                        break
                    time.sleep(0.002)
                victim = tcus[-1] if a.kill == "tcu" else emus[-1]
                summary["killed_at_s"] = round(emu_time(), 4)
                r.send_signal(victim, signal.SIGKILL)
                r.wait(victim, 5.0)
                if a.restart_after is not None:
                    time.sleep(a.restart_after)
                    summary["restarted_at_s"] = round(emu_time(), 4)
                    if a.kill == "tcu":
                        tcus.append(r.start("tcu", "tcu_2", tcu_cmd2))
                        if not r.wait_for_text(tcus[-1], TCU_READY_MARK, a.ready_timeout):
                            summary["errors"].append("restarted tcu-service did not start")
                        summary["tcu_2_ready_at_s"] = round(emu_time(), 4)
                    else:
                        watch.drain()
                        emus.append(r.start("emulator", "emulator_2", emu_cmd2))
                        first2 = watch.wait(30.0)
                        if first2 is not None:
                            summary["emulator_2_t0_s"] = round(first2[1] - emu_t0_mono, 4)
        finally:
            watch.close()
        # the run ends when the last emulator ends (bounded)
        if not r.wait(emus[-1], bound):
            summary["errors"].append("emulator did not end in time")
            r.stop(emus[-1], signal.SIGTERM)
        time.sleep(a.tail)
        for t in tcus:
            r.stop(t, signal.SIGTERM)
        for p in load or []:
            r.stop(p, signal.SIGKILL, 3.0)
        if logger is not None:
            time.sleep(0.3)  # the last safe-state frames reach the logger
            r.stop(logger, signal.SIGINT)
    except TwoProcError as exc:
        summary["errors"].append(str(exc))
    finally:
        r.kill_all()

    # ---------------------------------------------------------------- results
    summary["processes"] = [p.public() | {"stderr_tail": tail(p.stderr_path), "stdout_tail": tail(p.stdout_path, 3)}
                            for p in r.procs]
    for i, e in enumerate(emus):
        s = emulator_summary(tail(e.stdout_path, 5))
        trace_name = "trace.csv" if i == 0 else "trace_2.csv"
        key = "" if i == 0 else "_2"
        summary[f"kpi_line{key}"] = s.get("line")
        summary[f"emulator_summary{key}"] = s
        try:
            summary[f"kpis{key}"] = trace_kpis(out / trace_name, a.scenario, a.set, a.controller, a.ff_error)
        except Exception as exc:  # noqa: BLE001 - report it, the rest of the summary is still useful
            summary["errors"].append(f"KPIs from {trace_name}: {exc!r}")
    summary["tcu_sent_frames"] = [tcu_sent_frames(tail(t.stderr_path, 5)) for t in tcus]
    if logger is not None and (out / "bus.log").exists():
        summary["logger_file"] = str(out / "bus.log")
        try:
            frames = read_bus_log(out / "bus.log")
            summary["logger_frames"] = len(frames)
            # the emulator's t = 0 is its first frame (it needs ~1 s to start after launch)
            t_ref = emu_t0_wall or next((f[0] for f in frames if f[1] in PLANT_IDS), 0.0)
            summary["status_timeline"] = status_timeline(frames, t_ref)
            summary["logger_counts"] = {f"0x{k:03X}": v for k, v in
                                        count_ids(frames, list(TCU_IDS) + list(PLANT_IDS)).items()}
            summary["timing"] = timing_figures(frames)
            tpath = out / "tcu_timing.csv"
            if a.tcu_timing and tpath.exists():
                t_to = emu_t0_wall + emu_duration if emu_t0_wall else None
                summary["tcu_timing"] = tcu_timing_figures(read_tcu_timing(tpath), frames,
                                                           t_from=emu_t0_wall, t_to=t_to)
        except Exception as exc:  # noqa: BLE001
            summary["errors"].append(f"logger analysis: {exc!r}")
    expected_ok = all(e.returncode == 0 for e in emus[-1:]) and all(
        t.returncode == 0 for t in tcus if t.ended_by.startswith("SIGTERM") or t.ended_by == "self")
    summary["ok"] = bool(emus) and bool(tcus) and expected_ok and not summary["errors"]
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    return summary


def _json_default(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if hasattr(o, "item"):
        return o.item()
    return str(o)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tcu_bench.twoproc", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="output folder (summary.json, traces, logs, stdout/stderr)")
    p.add_argument("--interface", default="udp_multicast", help="python-can interface (default udp_multicast)")
    p.add_argument("--channel", default=None, help=f"channel (default {DEFAULT_GROUP} for udp_multicast)")
    p.add_argument("--scenario", default="upshift_1_2")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="emulator --set (repeatable)")
    p.add_argument("--duration", type=float, help="emulator --duration (default: the scenario's)")
    p.add_argument("--controller", default="hinf", choices=("hinf", "pd"))
    p.add_argument("--ff-error", type=float, default=0.0)
    p.add_argument("--tcu-cmd", metavar="CMD", help="command that replaces 'python -m tcu_service' "
                   "(shell-quoted; 'run' and the bus/controller/log arguments are appended)")
    p.add_argument("--order", choices=("tcu-first", "emulator-first"), default="tcu-first")
    p.add_argument("--wait-tcu", type=float, default=0.0, metavar="S",
                   help="the emulator's --wait-tcu (default 0: the scenario starts at once, so --order and "
                        "--gap decide what the TCU finds; plant-emulator's own default is 30)")
    p.add_argument("--gap", type=float, default=0.0, help="emulator-first: seconds before the TCU starts")
    p.add_argument("--kill", choices=("tcu", "emulator"), help="SIGKILL this process mid-run")
    p.add_argument("--kill-at", type=float, default=1.0, help="when: seconds of the (first) emulator's scenario time")
    p.add_argument("--restart-after", type=float, help="restart the killed process after this many seconds")
    p.add_argument("--logger", action="store_true", help="run python -m can.logger as a third process (bus.log)")
    p.add_argument("--load", type=int, default=0, help="extra CPU-bound processes")
    p.add_argument("--tcu-rt-priority", type=int, metavar="N", choices=range(1, 100),
                   help="tcu-service --rt-priority N (SCHED_FIFO, as a real TCU runs; needs CAP_SYS_NICE)")
    p.add_argument("--emulator-rt-priority", type=int, metavar="N", choices=range(1, 100),
                   help="plant-emulator --rt-priority N (SCHED_FIFO; keep it below the TCU's)")
    p.add_argument("--tcu-gc", choices=("freeze", "off", "on"), help="tcu-service --gc (default: its own, freeze)")
    p.add_argument("--tcu-timing", action="store_true",
                   help="tcu-service --timing-log tcu_timing.csv: the TCU's own cycle/send/GC timestamps; "
                        "summary.json then has tcu_timing (sources of the jitter separated)")
    p.add_argument("--no-trace", action="store_true", help="no emulator --trace (long runs); no KPIs then")
    p.add_argument("--no-service-logs", action="store_true", help="no --log files of the two programs")
    p.add_argument("--tail", type=float, default=0.3, help="seconds the TCU keeps running after the emulator ends")
    p.add_argument("--ready-timeout", type=float, default=30.0, help="seconds to wait for tcu-service to start")
    p.add_argument("--netns", action="store_true", help="re-execute inside a fresh private network namespace")
    p.add_argument("--allow-host-netns", action="store_true",
                   help="run udp_multicast in the current namespace anyway (not recommended)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    a = build_parser().parse_args(argv)
    if a.interface == "udp_multicast" and a.channel is None:
        a.channel = DEFAULT_GROUP
    try:
        check_channel(a.interface, a.channel)
    except TwoProcError as exc:
        print(f"twoproc: error: {exc}", file=sys.stderr)
        return 2
    if a.netns:
        from tcu_bench.netns import netns_command, netns_unavailable_reason

        reason = netns_unavailable_reason()
        if reason:
            print(f"twoproc: error: {reason}", file=sys.stderr)
            return 2
        inner = [x for x in argv if x != "--netns"]
        return subprocess.run(netns_command([sys.executable, "-m", "tcu_bench.twoproc", *inner])).returncode
    if a.interface == "udp_multicast" and not a.allow_host_netns and not in_private_netns():
        print("twoproc: error: refusing to run udp_multicast processes in the host's network namespace; "
              "use --netns (or tcu_bench.netns.netns_command)", file=sys.stderr)
        return 2
    def _terminated(signum, frame):  # noqa: ARG001 - stop the children by PID, still write the summary
        raise TwoProcError(f"terminated by signal {signum}")

    signal.signal(signal.SIGTERM, _terminated)
    s = run(a)
    print(json.dumps({"ok": s["ok"], "kpi_line": s.get("kpi_line"), "kpi_line_2": s.get("kpi_line_2"),
                      "errors": s["errors"], "summary": str(Path(a.out).resolve() / "summary.json")}))
    return 0 if s["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
