"""Options and helpers shared by the ``tcu-bench`` run commands (standard library only at import)."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from hevcan.cliutil import EXIT_CODES_EPILOG, UsageError, ff_error_arg, process_elapsed_s

EPILOG = EXIT_CODES_EPILOG


ff_error = ff_error_arg


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="upshift_1_2", metavar="NAME|FILE",
                   help="packaged scenario name or a .toml file (default: upshift_1_2)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario/plant value by dotted key (repeatable), e.g. "
                        "plant.vehicle_mass_kg=1800; the TCU calibration stays nominal (--list-keys)")
    p.add_argument("--seed", type=int, default=None, help="sensor-noise seed (same as --set seed=N)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder (default bench_out/<run>); written complete or not at all")
    p.add_argument("--list-keys", action="store_true", help="list the --set keys and exit")


def summary_keys() -> tuple[str, ...]:
    """The KPIs the run commands print: the docs/DESIGN.md §6.2 keys plus three extras."""
    from tcu_bench import kpis as K

    return tuple(K.KPI_KEYS) + ("torque_rms_error_second_half_nm", "torque_rms_error_second_half_pct",
                                "pre_shift_output_torque_nm")


def list_keys() -> int:
    from plant_emulator.scenario import valid_keys

    for key in valid_keys():
        print(key)
    return 0


def scenario_label(name_or_path: str) -> str:
    return Path(name_or_path).stem if ("/" in name_or_path or name_or_path.endswith(".toml")) else name_or_path


def default_out(args: argparse.Namespace) -> Path:
    label = scenario_label(args.scenario)
    if args.command == "compare":
        return Path("bench_out") / f"compare_{label}"
    return Path("bench_out") / f"{label}_{args.controller}_ff{args.ff_error:g}"


def all_overrides(args: argparse.Namespace) -> list[str]:
    return list(args.overrides) + ([f"seed={args.seed}"] if args.seed is not None else [])


def load(args: argparse.Namespace):
    """The scenario with the overrides applied; a bad one is a :class:`UsageError`."""
    from plant_emulator.scenario import ScenarioError, load_scenario

    try:
        return load_scenario(args.scenario, all_overrides(args))
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None


def dump_json(obj: Any, path: Path) -> None:
    path.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n")


#: what the bench writes into an output folder; a folder holding anything else is not replaced
_OURS = re.compile(r"^(kpis\.json|trace\.csv|shift\.png|can\.(blf|asc|log|mf4)|compare\.(json|md|png)"
                   r"|(hinf|pd)_ff[0-9.]+)$")


def check_out(out: Path) -> Path:
    """Before any work: the parent can be written, and ``out`` is new or a previous bench result."""
    parent = out.parent if str(out.parent) else Path(".")
    try:  # the only reliable test (root, read-only mounts, /proc): create the parent, write a file
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        raise UsageError(f"--out {str(out)!r}: cannot write in {str(parent)!r} ({exc.strerror or exc}); "
                         f"pass --out a folder you can write, e.g. --out /tmp/{out.name or 'bench_out'}") from None
    if out.exists():
        if not out.is_dir():
            raise UsageError(f"--out {str(out)!r} exists and is not a folder; pass a new folder")
        foreign = sorted(p.name for p in out.iterdir() if not _OURS.match(p.name))
        if foreign:
            raise UsageError(f"--out {str(out)!r} holds files the bench did not write ({', '.join(foreign[:3])}"
                             f"{', …' if len(foreign) > 3 else ''}); pass a new or empty folder")
    return out


@contextmanager
def atomic_out(out: Path) -> Iterator[Path]:
    """Write into a hidden temporary folder next to ``out`` and rename it to ``out`` at the end,
    so an interrupted run (Ctrl-C) never leaves a half-written folder that looks complete. A
    previous result in ``out`` is replaced only then."""
    parent = out.parent if str(out.parent) else Path(".")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    except OSError as exc:
        raise UsageError(f"cannot write into {str(parent)!r}: {exc.strerror or exc}; pass another --out") from None
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if out.exists():
        old = parent / f".{out.name}.old-{os.getpid()}"
        os.rename(out, old)
    os.rename(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def print_times(loop_s: float | None, sim_s: float | None = None) -> None:
    whole = process_elapsed_s()
    parts = []
    if sim_s is not None and loop_s is not None:
        parts.append(f"simulated {sim_s:.3f} s in {loop_s:.3f} s of loop wall time ({sim_s / loop_s:.1f}x real time)"
                     if loop_s > 0 else f"simulated {sim_s:.3f} s")
    if whole is not None:
        parts.append(f"whole command {whole:.2f} s (Python start-up, imports and output files included)")
    print("; ".join(parts))
