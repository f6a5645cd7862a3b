"""Kill -9 a process that writes the diagnostic store, again and again; check the store each time.

``python tests/diag_kill_driver.py STORE N SEED`` forks N children (the imports are paid once);
each builds a :class:`tcu_service.diag.hook.DiagHook` on STORE (loading what the previous one
left), reports once its start-up write is on disk, and runs 10 ms-style cycles whose ESC input
alternates valid / lost, so the fault memory changes — and the store is written — every cycle.
The parent kills each child with SIGKILL a random 0–40 ms after that report, then loads the store: it must parse, be of the right schema and no
``.corrupt-*`` backup may appear. Prints one JSON line: runs, failures, writes seen.
"""

from __future__ import annotations

import io
import json
import os
import random
import select
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tcu_helpers import valid_inputs  # noqa: E402
from tcu_service.diag import store  # noqa: E402
from tcu_service.diag.hook import DiagHook  # noqa: E402
from tcu_service.diag.memory import FaultMemory  # noqa: E402
from tcu_service.types import InputValidity, TcuOutputs  # noqa: E402


def _node():
    mon = lambda: SimpleNamespace(debounce=SimpleNamespace(fault=False), fault=False)  # noqa: E731
    return SimpleNamespace(
        ladder=SimpleNamespace(intrusions=0, send_errors=0, consecutive_send_errors=0, cycle_overruns=0,
                               _plausibility_fault=False),
        monitors=SimpleNamespace(wheel_shaft=mon(), motor_engine=mon(), tracking={1: mon(), 2: mon()},
                                 stuck={1: mon(), 2: mon()}))


def child(path: Path, ready_fd: int) -> None:
    hook = DiagHook(path, log=io.StringIO())
    hook.writer.flush()  # the start-up write is on disk: from here on every cycle writes
    os.write(ready_fd, b"r")
    node, ok = _node(), valid_inputs()
    lost = replace(ok, wheels_validity=InputValidity(valid=False, ever_valid=True, stale_s=0.5))
    out = TcuOutputs(current_gear=1, target_gear=1)
    t = 0.0
    while True:
        for inputs in (lost, ok):
            hook.on_cycle(node, inputs, out, t)
            t += 0.01
            time.sleep(0.001)


def main() -> int:
    path, n, seed = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    rng = random.Random(seed)
    failures: list[str] = []
    cycles: list[int] = []
    for i in range(n):
        r_fd, w_fd = os.pipe()
        pid = os.fork()
        if pid == 0:
            try:
                os.close(r_fd)
                child(path, w_fd)
            finally:
                os._exit(0)
        os.close(w_fd)
        ready, _, _ = select.select([r_fd], [], [], 30.0)
        os.close(r_fd)
        if not ready:
            failures.append(f"run {i}: the child did not start writing within 30 s")
        time.sleep(rng.uniform(0.0, 0.040))  # while it writes a new store every cycle
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        if not path.exists():
            continue  # killed before the first write
        result = store.load(path)
        if result.corrupt or result.data is None:
            failures.append(f"run {i}: {result.message}")
            continue
        try:
            FaultMemory().load_json(result.data["memory"])  # the content is consistent, not only JSON
        except (KeyError, ValueError, TypeError) as exc:
            failures.append(f"run {i}: inconsistent store: {exc}")
            continue
        cycles.append(result.data["memory"]["operation_cycle"])
    backups = sorted(p.name for p in path.parent.glob(path.name + ".corrupt-*"))
    print(json.dumps({"runs": n, "failures": failures, "backups": backups, "loaded": len(cycles),
                      "last_operation_cycle": cycles[-1] if cycles else None}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
