"""Start-up weight of the two run paths, each as a ratio to the bare imports it cannot avoid.

Measured side by side in one run, interleaved, ``--repeat`` rounds, medians:

* ``simulate``: ``tcu-bench simulate --out TMP`` as a whole process (launch → exit), against
  ``python -c "import numpy, can, cantools, matplotlib.pyplot"`` (launch → exit).
  Target ratio ≤ 2.
* ``first frame``: ``tcu-service run --interface udp_multicast`` from ``Popen`` to the first TCU
  frame received by a python-can bus of this process on the same ``ff11::`` group (the frame's
  kernel receive timestamp), against ``python -c "import numpy, can, cantools;
  cantools.database.load_file(DBC)"`` from launch to the end of the load (the child prints its
  clock; its exit is not counted, as the service's is not). Target ratio ≤ 1.5.

``udp_multicast`` frames only cross processes through a network, so the whole benchmark re-runs
itself inside a private network namespace (:func:`tcu_bench.netns.netns_command`: ``unshare -n``
with lo + a veth pair, nothing can leave). Where no namespace can be made (no root / user
namespaces) it says so and measures the first frame by the service's own first-send mark instead
(``--timing-log``: ``bus.send`` returned, ``time.monotonic`` clock shared with this process) on
a ``virtual`` bus.

Usage: ``python benchmarks/bench_startup.py [--repeat N] [--json FILE]``. Absolute times depend
on the machine's load; the ratios are what to compare.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GROUP = "ff11::4843:5532"  # interface-local: never leaves the namespace
TIMEOUT_S = 120.0
DBC_BASELINE = ("import sys, time, numpy, can, cantools; cantools.database.load_file(sys.argv[1]); "
                "print(repr(time.time()))")


def _script(name: str, module: str) -> list[str]:
    exe = Path(sys.executable).with_name(name)
    return [str(exe)] if exe.exists() else [sys.executable, "-m", module]


def _timed(argv: list[str], **kw) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, timeout=TIMEOUT_S, **kw)
    return time.perf_counter() - t0


def _until_done(argv: list[str]) -> float:
    """Launch → the moment the child prints its ``time.time()`` (its work done, before exit)."""
    launch_wall = time.time()
    r = subprocess.run(argv, check=True, capture_output=True, text=True, timeout=TIMEOUT_S)
    return float(r.stdout.strip().splitlines()[-1]) - launch_wall


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def first_frame_multicast(tcu_ids: set[int], env: dict[str, str] | None = None) -> float:
    """Popen → first TCU frame seen by a receiver on the group (s)."""
    import can

    with can.Bus(interface="udp_multicast", channel=GROUP) as rx:
        while rx.recv(timeout=0.0) is not None:  # drain anything left from the previous round
            pass
        argv = [*_script("tcu-service", "tcu_service"), "run", "--interface", "udp_multicast",
                "--channel", GROUP, "--duration", "60"]
        launch_wall, launch = time.time(), time.perf_counter()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
                                env=env)
        try:
            while True:
                msg = rx.recv(timeout=1.0)
                if proc.poll() is not None:
                    raise RuntimeError(f"tcu-service exited {proc.returncode}: {proc.stderr.read().decode()}")
                if time.perf_counter() - launch > TIMEOUT_S:
                    raise RuntimeError("no TCU frame within the time-out")
                if msg is not None and msg.arbitration_id in tcu_ids:
                    now_wall = time.time()
                    t = msg.timestamp if launch_wall < msg.timestamp <= now_wall else now_wall
                    return t - launch_wall
        finally:
            _stop(proc)


def first_frame_timing_log(tmp: Path, env: dict[str, str] | None = None) -> float:
    """Popen → the service's first ``send`` mark (its own ``--timing-log``), virtual bus (s)."""
    log = tmp / "timing.csv"
    argv = [*_script("tcu-service", "tcu_service"), "run", "--interface", "virtual", "--channel",
            "bench-startup", "--duration", "1.0", "--timing-log", str(log)]
    offset = time.time() - time.monotonic()  # the service's log uses the same wall - monotonic offset
    launch = time.monotonic()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, timeout=TIMEOUT_S, env=env)
    with open(log, encoding="utf-8") as fh:
        sends = [float(r["t_wall"]) for r in csv.DictReader(fh) if r["kind"] == "send"]
    return min(sends) - offset - launch


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="rounds (default 5)")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    ap.add_argument("--no-netns", action="store_true", help="do not re-run inside a private network namespace")
    ap.add_argument("--also-tree", metavar="DIR",
                    help="also time simulate and first frame with another source tree first on PYTHONPATH "
                         "(e.g. an older commit unpacked with git archive), interleaved in the same rounds")
    ap.add_argument("--in-netns", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be ≥ 1")

    from tcu_bench.twoproc import in_private_netns

    mode = "udp_multicast receiver in a private network namespace"
    if not in_private_netns():
        from tcu_bench.netns import netns_command, netns_unavailable_reason

        reason = None if args.no_netns else netns_unavailable_reason()
        if not args.no_netns and reason is None:
            cmd = netns_command([sys.executable, str(Path(__file__).resolve()), "--in-netns",
                                 "--repeat", str(args.repeat), *(["--json", args.json] if args.json else []),
                                 *(["--also-tree", args.also_tree] if args.also_tree else [])])
            return subprocess.run(cmd, check=False, timeout=TIMEOUT_S * 4 * args.repeat).returncode
        mode = f"first-send mark of the service's --timing-log on a virtual bus ({reason or '--no-netns'})"

    from hevcan.dbc import dbc_path

    from hevcan.codec import CanCodec
    from tcu_service import tcucan

    codec = CanCodec()
    tcu_ids = {codec.spec(n).frame_id for n in tcucan.TX_MESSAGES}
    dbc = str(dbc_path())
    py = sys.executable
    rows: dict[str, list[float]] = {"imports_mpl": [], "simulate": [], "imports_dbc": [], "first_frame": []}
    trees: list[tuple[str, dict[str, str] | None]] = [("", None)]
    if args.also_tree:
        other = {**os.environ, "PYTHONPATH": str(Path(args.also_tree).resolve())}
        trees.append(("_other_tree", other))
        rows.update({"simulate_other_tree": [], "first_frame_other_tree": []})
    with tempfile.TemporaryDirectory(prefix="bench_startup_") as tmpdir:
        tmp = Path(tmpdir)
        for k in range(args.repeat):
            rows["imports_mpl"].append(_timed([py, "-c", "import numpy, can, cantools, matplotlib.pyplot"]))
            for suffix, env in trees:
                out = tmp / f"sim{k}{suffix}"
                rows[f"simulate{suffix}"].append(
                    _timed([*_script("tcu-bench", "tcu_bench"), "simulate", "--out", str(out)], env=env))
                shutil.rmtree(out, ignore_errors=True)
            rows["imports_dbc"].append(_until_done([py, "-c", DBC_BASELINE, dbc]))
            for suffix, env in trees:
                if mode.startswith("udp_multicast"):
                    rows[f"first_frame{suffix}"].append(first_frame_multicast(tcu_ids, env))
                else:
                    rows[f"first_frame{suffix}"].append(first_frame_timing_log(tmp, env))
    med = {k: statistics.median(v) for k, v in rows.items()}
    res = {
        "repeat": args.repeat,
        "first_frame_measured_by": mode,
        "cpus": os.cpu_count(),
        "loadavg_1min": os.getloadavg()[0],
        "median_s": med,
        "samples_s": rows,
        "simulate_ratio": med["simulate"] / med["imports_mpl"],
        "first_frame_ratio": med["first_frame"] / med["imports_dbc"],
        "targets": {"simulate_ratio": 2.0, "first_frame_ratio": 1.5},
    }
    print(f"start-up, {args.repeat} rounds, medians (load average {res['loadavg_1min']:.1f} on {res['cpus']} CPUs)")
    print(f"  import numpy, can, cantools, matplotlib.pyplot   {med['imports_mpl']:.3f} s")
    print(f"  tcu-bench simulate (whole process)               {med['simulate']:.3f} s"
          f"   ratio {res['simulate_ratio']:.2f} (target ≤ 2)")
    print(f"  import numpy, can, cantools + load the DBC       {med['imports_dbc']:.3f} s")
    print(f"  tcu-service run: launch → first frame            {med['first_frame']:.3f} s"
          f"   ratio {res['first_frame_ratio']:.2f} (target ≤ 1.5)")
    if args.also_tree:
        res["also_tree"] = args.also_tree
        res["simulate_ratio_other_tree"] = med["simulate_other_tree"] / med["imports_mpl"]
        res["first_frame_ratio_other_tree"] = med["first_frame_other_tree"] / med["imports_dbc"]
        print(f"  {args.also_tree}: tcu-bench simulate {med['simulate_other_tree']:.3f} s ratio "
              f"{res['simulate_ratio_other_tree']:.2f}; first frame {med['first_frame_other_tree']:.3f} s ratio "
              f"{res['first_frame_ratio_other_tree']:.2f}")
    print(f"  first frame measured by: {mode}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
