"""Whether processes started here may run under SCHED_FIFO, as a TCU and a HIL rest-bus do.

A production TCU runs its 10 ms task at a real-time priority; on a desktop or CI machine the
same service shares the CPU with whatever else runs. The bench and the process tests start
``tcu-service run --rt-priority`` / ``plant-emulator run --rt-priority`` where the kernel allows
it (root or CAP_SYS_NICE), so another CPU-bound process cannot starve the 10 ms loop, and fall
back to the normal scheduler (with the reason) where it does not.
"""

from __future__ import annotations

import functools
import subprocess
import sys

#: SCHED_FIFO priorities: the TCU above the emulator (the device under test is never the one
#: starved by its own rest-bus), both below the kernel's threaded IRQs (50 is their default: the
#: TCU shares it, as in a typical PREEMPT_RT set-up).
TCU_RT_PRIORITY = 50
EMULATOR_RT_PRIORITY = 40

_PROBE = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"


@functools.lru_cache(maxsize=1)
def rt_priority_unavailable_reason() -> str | None:
    """None if a child process may switch itself to SCHED_FIFO, else why not (one line)."""
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot probe SCHED_FIFO: {exc}"
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return f"SCHED_FIFO not permitted here ({last}); needs root or CAP_SYS_NICE"
    return None


def tcu_rt_args() -> list[str]:
    """``["--rt-priority", "50"]`` for ``tcu-service run`` where permitted, else ``[]``."""
    return [] if rt_priority_unavailable_reason() else ["--rt-priority", str(TCU_RT_PRIORITY)]


def emulator_rt_args() -> list[str]:
    """``["--rt-priority", "40"]`` for ``plant-emulator run`` where permitted, else ``[]``."""
    return [] if rt_priority_unavailable_reason() else ["--rt-priority", str(EMULATOR_RT_PRIORITY)]


def twoproc_rt_args() -> list[str]:
    """The ``tcu_bench.twoproc`` options that start both processes under SCHED_FIFO, where permitted."""
    if rt_priority_unavailable_reason():
        return []
    return ["--tcu-rt-priority", str(TCU_RT_PRIORITY), "--emulator-rt-priority", str(EMULATOR_RT_PRIORITY)]
