"""What a bench run leaves behind: the frames on the bus, the trace columns, and their writers.

* :class:`LoggedFrame` — one frame as it went over the bus (time, ID, bytes, sending node);
  :class:`FrameRecorder` is a python-can-style listener that collects them during a run.
* :func:`can_log_writer` — python-can's writer for a file suffix (``.blf``/``.asc``/``.log``/
  ``.mf4``), usable directly as a listener of a lockstep run; :func:`write_can_log` writes recorded
  frames with it after a run.
* :class:`Trace` — the trace as numpy columns in contract order (floats, NaN where a value is
  missing; ``shift_phase`` as text), with the columns that hold integers marked so the CSV shows
  them as integers; :func:`write_trace_csv` writes it column-wise.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np
from can.io.generic import MessageWriter

from .errors import BenchError

LOG_FORMATS = ("blf", "asc", "log", "mf4")
#: Columns holding text (not converted to floats).
TEXT_COLUMNS = frozenset({"shift_phase"})




# ---------------------------------------------------------------------------------------------
# frames
# ---------------------------------------------------------------------------------------------
@dataclass
class LoggedFrame:
    timestamp: float
    arbitration_id: int
    data: bytes
    sender: str  # "plant" / "tcu" / "injector"

    def to_message(self) -> can.Message:
        return can.Message(
            timestamp=self.timestamp,
            arbitration_id=self.arbitration_id,
            data=self.data,
            dlc=len(self.data),
            is_extended_id=False,
            is_rx=True,
            channel=0,
        )


class FrameRecorder(can.Listener):
    """Listener keeping ``(timestamp, id, bytes)`` of every frame; ``sender_of(id)`` names the node.

    The three values of each frame are laid end to end in one flat list: no container object is
    kept per frame, so recording leaves the garbage collector's young generation alone."""

    def __init__(self, tcu_ids: Iterable[int] = ()) -> None:
        self._tcu_ids = frozenset(tcu_ids)
        self._raw: list[float | int | bytes] = []  # timestamp, id, bytes of each frame in turn

    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_error_frame:
            self._raw.extend((msg.timestamp, msg.arbitration_id, bytes(msg.data)))

    def frames(self) -> list[LoggedFrame]:
        tcu = self._tcu_ids
        raw = self._raw
        return [LoggedFrame(t, i, d, "tcu" if i in tcu else "plant")  # type: ignore[arg-type]
                for t, i, d in zip(raw[0::3], raw[1::3], raw[2::3])]

    def __len__(self) -> int:
        return len(self._raw) // 3


def check_log_format(fmt: str) -> None:
    if fmt not in LOG_FORMATS:
        raise BenchError(f"unknown log format {fmt!r}; choose one of {', '.join(LOG_FORMATS)}")
    if fmt == "mf4":
        try:
            import asammdf  # noqa: F401
        except ImportError:
            raise BenchError(
                "--log-format mf4 needs asammdf: pip install 'hev-dct-tcu[mf4]' (or asammdf>=7.4)"
            ) from None


def can_log_writer(path: str | Path) -> MessageWriter:
    """python-can's writer for the file's suffix; close it with ``stop()`` (or use ``with``).

    python-can's MF4Writer stamps its header with the wall-clock start and stores
    ``timestamp − start`` (absolute epoch times expected). Its reference is set to 0 here so the
    MDF channel times are exactly the simulated times (0 … duration); the header keeps the
    wall-clock date of the recording.
    """
    path = Path(path)
    writer = can.Logger(str(path))
    if path.suffix.lower() == ".mf4" and hasattr(writer, "_start_time"):
        writer._start_time = 0.0
        setattr(writer, "last_timestamp", 0.0)  # noqa: B010 - an MF4Writer attribute
    return writer


def write_can_log(frames: Sequence[LoggedFrame], path: str | Path) -> None:
    """Write recorded frames with python-can's writer for the file's suffix (.blf/.asc/.log/.mf4)."""
    with can_log_writer(path) as writer:
        for f in frames:
            writer.on_message_received(f.to_message())


# ---------------------------------------------------------------------------------------------
# trace
# ---------------------------------------------------------------------------------------------
class Trace(Mapping[str, np.ndarray]):
    """Trace columns (name → array) in column order; ``int_columns`` hold whole numbers or NaN."""

    def __init__(self, columns: Mapping[str, np.ndarray], int_columns: Iterable[str] = ()) -> None:
        self._cols = dict(columns)
        self.int_columns = frozenset(int_columns)

    @classmethod
    def from_lists(cls, columns: Mapping[str, Sequence[Any]]) -> Trace:
        """Build from per-column value lists (``None``/``""`` = missing; ints stay marked as ints)."""
        out: dict[str, np.ndarray] = {}
        ints = []
        for name, vals in columns.items():
            if name in TEXT_COLUMNS:
                out[name] = np.asarray(["" if v is None else str(v) for v in vals], dtype=object)
                continue
            present = [v for v in vals if v is not None and v != ""]
            if present and all(isinstance(v, (int, np.integer)) for v in present):  # bools are ints
                ints.append(name)
            try:
                out[name] = np.asarray([math.nan if v is None or v == "" else float(v) for v in vals], dtype=float)
            except (TypeError, ValueError):
                out[name] = np.asarray(["" if v is None else str(v) for v in vals], dtype=object)
        return cls(out, ints)

    def __getitem__(self, name: str) -> np.ndarray:
        return self._cols[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._cols)

    def __len__(self) -> int:
        return len(self._cols)

    @property
    def columns(self) -> list[str]:
        return list(self._cols)

    @property
    def n_rows(self) -> int:
        return len(next(iter(self._cols.values()))) if self._cols else 0


def _cells(arr: np.ndarray, as_int: bool) -> list[str]:
    """CSV cells of one column: shortest round-trip repr for floats, '' for NaN (kpis.format_value)."""
    if arr.dtype == object:
        return ["" if v is None else str(v) for v in arr.tolist()]
    vals = arr.tolist()
    if as_int:
        return ["" if math.isnan(v) else str(int(v)) for v in vals]
    return ["" if math.isnan(v) else repr(v) for v in vals]


def write_trace_csv(path: str | Path, trace: Trace) -> None:
    """Write the trace column-wise (header = column names); byte-identical for identical input."""
    cols = [_cells(trace[c], c in trace.int_columns) for c in trace]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(list(trace))
        w.writerows(zip(*cols))
