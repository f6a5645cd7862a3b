"""Running cases: one case in memory (worker side) and a campaign on Dask (client side).

Worker side: :func:`run_batch` runs a list of :class:`~.draw.Case` one after the other in the
worker process and returns one row per case; a case that raises becomes a row with its
``error`` text. A worker plugin (:class:`WarmUp`) imports the bench and builds the controller
designs once per worker process, so that start-up is not charged to the first batch.

Client side: :func:`execute` submits the cases as batches (tasks) to a ``distributed`` client:
a ``LocalCluster`` of single-threaded worker processes on 127.0.0.1, or an existing scheduler.
Dask reschedules the tasks of a worker that dies; a batch that cannot be completed (the
scheduler gave up on it, ``KilledWorker``) is reported as *lost*, not as error rows, so
``--resume`` runs it again. Ctrl-C cancels the remaining tasks; the rows collected so far stay.
"""

from __future__ import annotations

import logging
import math
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from .draw import Case
from .spec import Limit

#: columns whose values depend on the machine's load, not on the case
TIMING_COLUMNS = ("wall_time_s", "tcu_step_p99_ms", "tcu_step_max_ms", "case_wall_s")
#: a task is this many cases at most with the automatic batch size
MAX_AUTO_BATCH = 8


# ----------------------------------------------------------------------------------------------
# one case
# ----------------------------------------------------------------------------------------------
def run_one(case: Case):
    """Run ``case`` in lockstep in memory (``tcu_bench.lockstep.run_case``; no file is written):
    the same inputs and code path as ``tcu-bench simulate`` with the case's reproduce command.
    Returns the bench's ``RunResult`` (``.kpis`` is the ``kpis.json`` content)."""
    from ..lockstep import run_case

    return run_case(case.template, case.controller, case.ff_error, overrides=case.overrides)


def gear_pair_of(template: str) -> str:
    from ..lockstep import gears_of

    g0, g1 = gears_of(_template_scenario(template))
    return f"{g0}->{g1}"


_SCENARIOS: dict[str, Any] = {}


def _template_scenario(template: str):
    if template not in _SCENARIOS:
        from plant_emulator.scenario import load_scenario

        _SCENARIOS[template] = load_scenario(template)
    return _SCENARIOS[template]


def _flat(v: Any) -> Any:
    if isinstance(v, (list, tuple)):
        return " ".join(str(x) for x in v)
    return v


def make_row(case: Case, kpis: dict[str, Any] | None, limits: Sequence[Limit], error: str,
             wall_s: float) -> dict[str, Any]:
    row: dict[str, Any] = {"case_id": case.case_id, "template": case.values.get("template", case.template)}
    try:
        row["gear_pair"] = gear_pair_of(case.template)
    except Exception:  # noqa: BLE001 — an unloadable template is reported in `error`
        row["gear_pair"] = ""
    for k, v in case.values.items():
        if k != "template":
            row[k] = v
    row.setdefault("controller", case.controller)
    row.setdefault("ff_error", case.ff_error)
    if kpis is not None:
        for k, v in kpis.items():
            if k in ("controller", "ff_error"):
                continue
            row[k] = _flat(v)
    ok_all = not error
    for lim in limits:
        ok = (not error) and lim.passes(None if kpis is None else kpis.get(lim.kpi))
        row[f"pass.{lim.kpi}"] = ok
        ok_all = ok_all and ok
    row["pass"] = ok_all
    row["error"] = error
    row["reproduce"] = case.reproduce()
    row["case_wall_s"] = round(wall_s, 4)
    return row


def _kept_files(result) -> dict[str, bytes]:
    """The ``simulate`` output files of a run, as bytes (written by the client)."""
    from ..subparsers.simulate import write_run_outputs

    with tempfile.TemporaryDirectory(prefix="tcu_campaign_keep_") as tmp:
        write_run_outputs(result, Path(tmp), "blf", plot=True)
        return {p.name: p.read_bytes() for p in sorted(Path(tmp).iterdir())}


def run_batch(cases: Sequence[Case], limits: Sequence[Limit], keep_ids: frozenset[int] = frozenset(),
              keep_failed: bool = False) -> list[tuple[dict[str, Any], dict[str, bytes] | None]]:
    """Run ``cases`` in this process; ``[(row, kept files or None)]`` in the cases' order."""
    out = []
    for case in cases:
        t0 = time.perf_counter()
        result, kpis, error = None, None, ""
        try:
            result = run_one(case)
            kpis = result.kpis
        except Exception as exc:  # noqa: BLE001 — a case that raises is a row, not a lost campaign
            error = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        row = make_row(case, kpis, limits, error, time.perf_counter() - t0)
        files = None
        if result is not None and (case.case_id in keep_ids or (keep_failed and not row["pass"])):
            files = _kept_files(result)
        out.append((row, files))
    return out


def warm_up(controllers: Sequence[tuple[str, float]] = (("hinf", 0.0),)) -> int:
    """Import the bench and build the TCU node (its designs are cached per process); the PID."""
    from ..lockstep import make_tcu_node

    for ctrl, ff in controllers:
        make_tcu_node(ctrl, ff)
    return os.getpid()


class WarmUp(WorkerPlugin):
    """Worker plugin: :func:`warm_up` on every worker, also on workers that join later.

    ``ignore_sigint`` (local clusters only): the workers, children of this process, ignore
    SIGINT, so a Ctrl-C in the terminal stops the campaign through the client (which writes the
    rows and closes the cluster) instead of killing every worker mid-task.
    """

    name = "tcu-campaign-warm-up"

    def __init__(self, controllers: Sequence[tuple[str, float]], ignore_sigint: bool = False) -> None:
        self.controllers = tuple(controllers)
        self.ignore_sigint = ignore_sigint

    def setup(self, worker) -> None:
        if self.ignore_sigint:
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)
        warm_up(self.controllers)


# ----------------------------------------------------------------------------------------------
# a campaign on Dask
# ----------------------------------------------------------------------------------------------
@dataclass
class ExecStats:
    workers: int = 0
    scheduler: str = ""
    batch_size: int = 0
    batches: int = 0
    startup_s: float = 0.0
    wall_s: float = 0.0
    busy_s: float = 0.0
    cases_run: int = 0
    lost_case_ids: list[int] = field(default_factory=list)
    interrupted: bool = False
    dashboard: str = ""

    @property
    def cases_per_s(self) -> float:
        return self.cases_run / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def overhead_fraction(self) -> float:
        """``1 − Σ case run time / (workers × wall time)``: scheduling, transfer, idle tail."""
        cap = self.workers * self.wall_s
        return max(0.0, 1.0 - self.busy_s / cap) if cap > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "workers": self.workers, "scheduler": self.scheduler, "batch_size": self.batch_size,
            "batches": self.batches, "startup_s": round(self.startup_s, 3), "wall_s": round(self.wall_s, 3),
            "busy_s": round(self.busy_s, 3), "cases_run": self.cases_run,
            "cases_per_s": round(self.cases_per_s, 4), "overhead_fraction": round(self.overhead_fraction, 4),
            "lost_case_ids": self.lost_case_ids, "interrupted": self.interrupted,
        }


def auto_batch_size(n_cases: int, workers: int) -> int:
    """Cases per task: ≥ 4 tasks per worker for balance and progress, at most
    :data:`MAX_AUTO_BATCH` (a case takes ~0.3-1 s, a Dask task costs ~1 ms, so even 1 case per
    task keeps the dispatch cost well under 1 %; the idle tail at the end is ≤ one batch)."""
    return max(1, min(MAX_AUTO_BATCH, math.ceil(n_cases / (4 * max(1, workers)))))


def make_client(scheduler: str | None, workers: int | None):
    """``(client, cluster or None)``: an existing scheduler, or a LocalCluster on 127.0.0.1."""
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="20s"), None
    try:
        import bokeh  # noqa: F401

        dashboard = "127.0.0.1:0"
    except ImportError:
        dashboard = None
    n = workers if workers else (os.cpu_count() or 1)
    with warnings.catch_warnings():  # "Port 8787 is already in use ... on port N instead": the link is printed
        warnings.filterwarnings("ignore", message=r"Port \d+ is already in use", category=UserWarning)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=dashboard, silence_logs=logging.ERROR)
    return Client(cluster), cluster


class _Progress:
    """tqdm on a terminal; otherwise a line on stderr at most every 2 s."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.enabled = total, 0, enabled
        self._last = 0.0
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="case", desc="campaign", dynamic_ncols=True)

    def update(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(n)
            return
        now = time.monotonic()
        if now - self._last >= 2.0 or self.done >= self.total:
            self._last = now
            print(f"campaign: {self.done}/{self.total} cases", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def execute(
    cases: Sequence[Case],
    limits: Sequence[Limit],
    on_rows: Callable[[list[tuple[dict[str, Any], dict[str, bytes] | None]]], None],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    batch_size: int = 0,
    keep_ids: frozenset[int] = frozenset(),
    keep_failed: bool = False,
    controllers: Sequence[tuple[str, float]] = (("hinf", 0.0),),
    progress: bool = True,
    key_prefix: str = "campaign",
    on_start: Callable[[ExecStats], None] | None = None,
) -> ExecStats:
    """Run ``cases`` on Dask; ``on_rows`` gets each finished batch's rows (any order)."""
    from distributed import as_completed

    stats = ExecStats(scheduler=scheduler or "LocalCluster")
    t0 = t1 = time.perf_counter()
    client, cluster = make_client(scheduler, workers)
    futures = []
    bar = None
    try:
        client.register_plugin(WarmUp(controllers, ignore_sigint=cluster is not None))
        if scheduler:
            client.wait_for_workers(1, timeout=60)
        stats.workers = sum(client.nthreads().values())
        stats.dashboard = getattr(client, "dashboard_link", "") or ""
        stats.startup_s = time.perf_counter() - t0
        bs = batch_size or auto_batch_size(len(cases), stats.workers)
        stats.batch_size = bs
        batches = [list(cases[i:i + bs]) for i in range(0, len(cases), bs)]
        stats.batches = len(batches)
        if on_start is not None:
            on_start(stats)
        bar = _Progress(len(cases), progress)
        t1 = time.perf_counter()
        ids_of = {}
        for b in batches:
            key = f"{key_prefix}-{b[0].case_id}-{b[-1].case_id}"
            fut = client.submit(run_batch, b, tuple(limits), keep_ids, keep_failed, key=key, pure=False)
            ids_of[fut.key] = [c.case_id for c in b]
            futures.append(fut)
        for fut in as_completed(futures):
            try:
                rows = fut.result()
            except Exception:  # noqa: BLE001 — KilledWorker & co: lost, --resume reruns them
                stats.lost_case_ids.extend(ids_of[fut.key])
                bar.update(len(ids_of[fut.key]))
                continue
            stats.busy_s += sum(r["case_wall_s"] for r, _ in rows)
            stats.cases_run += len(rows)
            on_rows(rows)
            bar.update(len(rows))
        stats.wall_s = time.perf_counter() - t1
    except KeyboardInterrupt:
        stats.interrupted = True
        stats.wall_s = time.perf_counter() - t1
    finally:
        if bar is not None:
            bar.close()
        try:
            if futures:
                client.cancel(futures)
            client.close(timeout=10)
            if cluster is not None:
                cluster.close(timeout=10)
        except Exception:  # noqa: BLE001 — shutting down after an interrupt
            pass
    stats.lost_case_ids.sort()
    return stats
