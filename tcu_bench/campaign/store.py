"""The results table: ``results.parquet`` (pyarrow) and ``results.csv``, one row per case.

Column order: ``case_id``, ``template``, ``gear_pair``, the spec parameters (spec order), every
``kpis.json`` key (its own name), ``pass.<kpi>`` per limit, ``pass``, ``error``, ``reproduce``,
``case_wall_s``. The parquet file's schema metadata carries the spec fingerprint, so ``--resume``
can refuse rows of a different spec. Both files are written to a temporary name and renamed, so
an interrupted write never leaves a truncated table.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from .spec import CampaignSpec

PARQUET = "results.parquet"
CSV = "results.csv"
META_KEY = b"tcu_campaign"


def column_order(spec: CampaignSpec, rows: Sequence[dict[str, Any]]) -> list[str]:
    from .spec import _known_kpis

    head = ["case_id", "template", "gear_pair"] + [p.key for p in spec.params if p.key != "template"]
    for k in ("controller", "ff_error"):
        if k not in head:
            head.append(k)
    tail = [f"pass.{lim.kpi}" for lim in spec.limits] + ["pass", "error", "reproduce", "case_wall_s"]
    seen = set(head) | set(tail)
    kpi_cols: list[str] = []
    for k in _known_kpis():
        if k not in seen:
            kpi_cols.append(k)
            seen.add(k)
    for r in rows:  # KPIs a newer bench adds, in their kpis.json order
        for k in r:
            if k not in seen:
                kpi_cols.append(k)
                seen.add(k)
    return head + kpi_cols + tail


def to_table(spec: CampaignSpec, rows: Sequence[dict[str, Any]]) -> pa.Table:
    rows = sorted(rows, key=lambda r: r["case_id"])
    cols = column_order(spec, rows)
    data = {c: [r.get(c) for r in rows] for c in cols}
    arrays = {}
    for c, vals in data.items():
        if any(isinstance(v, float) for v in vals) and all(
                v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in vals):
            vals = [None if v is None else float(v) for v in vals]  # one numeric type per column
        arrays[c] = pa.array(vals)
    meta = {META_KEY: json.dumps({"fingerprint": spec.fingerprint, "spec": spec.source, "name": spec.name}).encode()}
    return pa.table(arrays).replace_schema_metadata(meta)


def write_table(spec: CampaignSpec, rows: Sequence[dict[str, Any]], out: Path) -> pa.Table:
    out.mkdir(parents=True, exist_ok=True)
    table = to_table(spec, rows)
    tmp = out / (PARQUET + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, out / PARQUET)
    tmp = out / (CSV + ".tmp")
    pacsv.write_csv(table, tmp)
    os.replace(tmp, out / CSV)
    return table


def read_rows(out: Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Rows and metadata of an existing ``results.parquet`` (``([], {})`` if there is none)."""
    path = out / PARQUET
    if not path.is_file():
        return [], {}
    table = pq.read_table(path)
    meta = json.loads((table.schema.metadata or {}).get(META_KEY, b"{}"))
    return table.to_pylist(), meta


def read_table(out: Path) -> pa.Table:
    return pq.read_table(out / PARQUET)
