"""``tcu-bench campaign SPEC``: the command (argument parsing and the run, resume, write flow)."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

from hevcan.cliutil import EXIT_FAILED as EXIT_FAIL
from hevcan.cliutil import EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from tcu_bench.errors import BenchError

CHECKPOINT_S = 10.0


class CampaignUsageError(BenchError):
    """Bad usage found after argparse (spec, --keep, --resume mismatch)."""


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def parse_case_ids(text: str) -> frozenset[int]:
    """``"3,7,10-12"`` → {3, 7, 10, 11, 12}."""
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise argparse.ArgumentTypeError(f"expected case ids like 3,7,10-12, got {text!r}")
        a, b = int(m.group(1)), int(m.group(2) or m.group(1))
        if b < a:
            raise argparse.ArgumentTypeError(f"empty range {part!r}")
        out.update(range(a, b + 1))
    return frozenset(out)


def add_parser(sub) -> argparse.ArgumentParser:
    """Register ``campaign`` on the ``tcu-bench`` sub-parsers; sets ``func``."""
    p = sub.add_parser(
        "campaign",
        help="many shifts over an operating envelope on Dask → results.parquet/.csv, summary.json, report.html",
        description="Draw the cases of a campaign spec (TOML), run each in lockstep in memory on Dask (a local "
                    "cluster of single-threaded worker processes, or --scheduler), and write the results table, "
                    "summary and report into --out. Spec format: docs/CAMPAIGNS.md.",
    )
    p.add_argument("spec", metavar="SPEC", help="campaign spec (.toml), e.g. campaigns/smoke.toml")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default bench_out/campaign_<name>)")
    p.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                   help="local worker processes (default: one per CPU core); ignored with --scheduler")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster (default: $DASK_SCHEDULER_ADDRESS, else a local cluster)")
    p.add_argument("--cases", type=_positive_int, default=None, metavar="N",
                   help="number of cases instead of the spec's (case i is the same whatever N)")
    p.add_argument("--batch-size", type=_positive_int, default=None, metavar="K",
                   help="cases per Dask task (default: the spec's, else automatic)")
    p.add_argument("--resume", action="store_true",
                   help="keep the rows already in DIR (same spec) and run only the missing cases")
    p.add_argument("--retry-errors", action="store_true",
                   help="with --resume: run the cases that raised again too (e.g. after fixing the environment)")
    p.add_argument("--keep", type=parse_case_ids, default=frozenset(), metavar="CASE_IDS",
                   help="write the simulate outputs (kpis.json, trace.csv, can.blf, shift.png) of these cases "
                        "into DIR/cases/<id>/, e.g. 3,7,10-12")
    p.add_argument("--keep-failed", action="store_true", help="the same for every case outside a limit")
    p.add_argument("--no-report", action="store_true", help="skip report.html and its figures")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run_command)
    return p


def _write_kept(out: Path, case_id: int, files: dict[str, bytes]) -> None:
    d = out / "cases" / str(case_id)
    d.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (d / name).write_bytes(data)


def _warm_set(spec) -> list[tuple[str, float]]:
    p = spec.param("controller")
    ctrls = list(p.dist.values) if p is not None else ["hinf"]
    return [(c, 0.0) for c in dict.fromkeys(ctrls)]


def run_command(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except CampaignUsageError as exc:
        print(f"tcu-bench: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


def _run(args: argparse.Namespace) -> int:
    from . import report as R
    from . import store as S
    from .draw import draw_case
    from .run import execute
    from .spec import SpecError, load_spec

    try:
        spec = load_spec(args.spec)
        if args.cases is not None:
            spec = spec.with_cases(args.cases)
    except SpecError as exc:
        raise CampaignUsageError(str(exc)) from None
    out: Path = args.out if args.out is not None else Path("bench_out") / f"campaign_{spec.name}"
    scheduler = args.scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if scheduler and not re.match(r"^[a-z]+://", scheduler):
        raise CampaignUsageError(f"--scheduler expects an address like tcp://HOST:PORT, got {scheduler!r}")
    if args.retry_errors and not args.resume:
        raise CampaignUsageError("--retry-errors goes with --resume")
    bad_keep = sorted(i for i in args.keep if i >= spec.cases)
    if bad_keep:
        raise CampaignUsageError(f"--keep: case {bad_keep[0]} does not exist (cases are 0..{spec.cases - 1})")

    rows: dict[int, dict[str, Any]] = {}
    if args.resume:
        old, meta = S.read_rows(out)
        if old and meta.get("fingerprint") != spec.fingerprint:
            raise CampaignUsageError(
                f"--resume: {out / S.PARQUET} holds rows of a different spec ({meta.get('spec', '?')}); "
                "use another --out or drop --resume")
        rows = {r["case_id"]: r for r in old if r["case_id"] < spec.cases and not (args.retry_errors and r["error"])}
    todo = [i for i in range(spec.cases) if i not in rows]
    cases = [draw_case(spec, i) for i in todo]
    out.mkdir(parents=True, exist_ok=True)
    print(f"tcu-bench campaign: {spec.name}, {spec.cases} cases (seed {spec.seed})"
          + (f", {len(rows)} already in {out}, {len(todo)} to run" if args.resume else ""))
    print(f"output folder: {out}")

    last_ckpt = [time.monotonic()]

    def on_rows(batch) -> None:
        for row, files in batch:
            rows[row["case_id"]] = row
            if files:
                _write_kept(out, row["case_id"], files)
        if time.monotonic() - last_ckpt[0] >= CHECKPOINT_S:
            S.write_table(spec, list(rows.values()), out)  # a hard kill loses at most ~10 s
            last_ckpt[0] = time.monotonic()

    def on_start(st) -> None:
        where = scheduler or f"LocalCluster, {st.workers} worker process(es) on 127.0.0.1"
        print(f"dask: {where}; {st.batches} tasks of up to {st.batch_size} cases"
              + (f"; dashboard {st.dashboard}" if st.dashboard else ""), flush=True)

    execution: dict[str, Any] = {}
    interrupted = False
    lost: list[int] = []
    if cases:
        try:
            stats = execute(cases, spec.limits, on_rows, scheduler=scheduler, workers=args.workers,
                            batch_size=args.batch_size or spec.batch_size, keep_ids=args.keep,
                            keep_failed=args.keep_failed, controllers=_warm_set(spec),
                            progress=not args.quiet, key_prefix=f"campaign-{spec.fingerprint}", on_start=on_start)
        except OSError as exc:  # cannot reach the scheduler / start the cluster
            print(f"tcu-bench: error: cannot start or reach the Dask cluster: {exc}", file=sys.stderr)
            return EXIT_FAIL
        execution = stats.as_dict()
        interrupted, lost = stats.interrupted, stats.lost_case_ids
    missing = [i for i in range(spec.cases) if i not in rows]
    table_rows = list(rows.values())
    S.write_table(spec, table_rows, out)
    summary = R.summarize(spec, table_rows, execution, missing)
    summary["interrupted"] = interrupted
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n")
    if not args.no_report and table_rows:
        R.write_report(spec, table_rows, summary, out)
    print(R.format_summary(summary))
    print(f"wrote {out / S.PARQUET}, {out / S.CSV}, {out / 'summary.json'}"
          + ("" if args.no_report or not table_rows else f", {out / 'report.html'}"))
    if interrupted:
        print(f"tcu-bench campaign: interrupted with {len(table_rows)} of {spec.cases} cases done; "
              f"run again with --resume to finish the {len(missing)} missing", file=sys.stderr)
        return EXIT_INTERRUPTED
    if lost:
        print(f"tcu-bench campaign: {len(lost)} case(s) lost to worker failures (first: {lost[:5]}); "
              "run again with --resume", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_OK
