"""RSS sampling of a process tree from ``/proc`` (Linux), for soak runs.

:class:`RssSampler` samples VmRSS of the TCU and emulator programs below a root PID every
``every_s`` seconds in a daemon thread; :func:`rss_growth` turns a sample series into the growth
from its first to its last 10 %.
"""

from __future__ import annotations

import os
import threading
import time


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
        self.wall0 = time.time()  # the same instant on the wall clock (the runner's summary uses it)

    def run(self) -> None:
        while not self.stop.wait(self.every):
            for pid in _tree(self.root):
                cmd = _cmdline(pid)
                for role, mark in self.ROLES.items():
                    if mark in cmd and not cmd.startswith("timeout"):
                        rss = _rss_kb(pid)
                        if rss:
                            self.samples[role].append((round(time.monotonic() - self.t0, 2), rss))


#: RSS growth is measured over the closed loop: from this long after the emulator's first frame.
#: (Measuring from a fixed time after the runner started, as before, took start-up for growth under
#: CPU load: the TCU waits ~3 s idle / up to ~10 s loaded for its imports, the emulator starts only
#: then and needs seconds more for its own, so its RSS was still rising 80 → 97 MB in the first
#: "10 %" of a loaded 60 s run — +21 % — and flat at 97 MB afterwards.)
RSS_WARMUP_S = 5.0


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


