"""Persistent diagnostic store: one JSON file, written atomically off the 10 ms tick path.

Content: the fault memory (:class:`tcu_service.diag.memory.FaultMemory`), the security-access
attempt counter, the VIN written by 0x2E and the shift counters.

* Write: ``PATH.<pid>.tmp`` is written and ``fsync``-ed, then ``os.replace``-d onto ``PATH`` and the
  directory is ``fsync``-ed. A ``kill -9`` at any instant leaves the old or the new file, never a
  mix (rename is atomic on POSIX file systems).
* :class:`StoreWriter` runs the writes in one background thread: the tick only hands over a
  snapshot (a dict) and returns; a newer snapshot replaces one not yet written (coalescing).
  ``wait(revision)`` lets the UDS server answer 0x14 / 0x2E only once the change is on disk.
* Load: a missing file is a first start (empty memory). A file that cannot be read or parsed
  is renamed to ``PATH.corrupt-<UTC time>`` (kept for analysis), reported in one log line, and
  the TCU starts with an empty memory and the "fault memory lost" DTC.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

STORE_SCHEMA = 1
APP_DIR = "hev-dct-tcu"


def default_store_path() -> Path:
    """``$XDG_STATE_HOME/hev-dct-tcu/dtc.json`` (default ``~/.local/state/hev-dct-tcu/dtc.json``)."""
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / APP_DIR / "dtc.json"


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically and durably (tmp + fsync + rename + dir fsync)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")  # per process: two TCUs on one store stay whole
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


@dataclass
class LoadResult:
    data: dict[str, Any] | None  # None: nothing usable (first start or corrupt)
    corrupt: bool = False
    backup: Path | None = None
    message: str = ""


def _remove_stale_temporaries(path: Path) -> None:
    """Delete ``PATH.<pid>.tmp`` left by writers that died (``kill -9`` between write and rename)."""
    for tmp in path.parent.glob(path.name + ".*.tmp"):
        try:
            pid = int(tmp.name[len(path.name) + 1:-4])
            os.kill(pid, 0)
        except ProcessLookupError:
            tmp.unlink(missing_ok=True)
        except (ValueError, PermissionError, OSError):
            pass


def load(path: Path) -> LoadResult:
    """Read the store; on a corrupt/unreadable file move it aside (see module docstring)."""
    if path.parent.is_dir():
        _remove_stale_temporaries(path)
    if not path.exists():
        return LoadResult(None)
    try:
        raw = path.read_bytes()
        data = json.loads(raw.decode("utf-8"))
        if not isinstance(data, dict) or data.get("schema") != STORE_SCHEMA or not isinstance(data.get("memory"), dict):
            raise ValueError("not a diagnostic store of schema 1")
        return LoadResult(data)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        backup = path.with_name(f"{path.name}.corrupt-{stamp}")
        n = 1
        while backup.exists():
            backup = path.with_name(f"{path.name}.corrupt-{stamp}-{n}")
            n += 1
        try:
            os.replace(path, backup)
        except OSError as mv_exc:
            return LoadResult(None, True, None, f"diagnostic store {path} unreadable ({exc}); "
                                                f"could not keep it aside ({mv_exc}); fault memory lost")
        return LoadResult(None, True, backup, f"diagnostic store {path} unreadable ({exc}); kept as {backup}; "
                                              f"fault memory lost")


def encode(snapshot: dict) -> bytes:
    """The store file's bytes for ``snapshot`` (compact, sorted JSON)."""
    return json.dumps({"schema": STORE_SCHEMA, **snapshot}, separators=(",", ":"), sort_keys=True).encode("utf-8")


class StoreWriter:
    """Background writer: ``submit(revision, snapshot)`` from any thread; writes the newest one.

    ``snapshot`` is a dict (encoded in the writer thread) or its :func:`encode` bytes — the TCU
    encodes in a slot between ticks (:class:`tcu_service.diag.slots.TickSlots`), so the writer
    thread never holds the GIL for the encoding (≈ 0.2 ms) when a tick is due: what is left
    there is the file I/O, which releases it.

    Parameters
    ----------
    path : the store file.
    on_error : called (in the writer thread) with a one-line message when a write fails.
    write : the write function (tests inject a slow one).
    """

    def __init__(self, path: Path, on_error: Callable[[str], None] | None = None,
                 write: Callable[[Path, bytes], None] = write_atomic) -> None:
        self.path = path
        self.on_error = on_error
        self._write = write
        self._cond = threading.Condition()
        self._pending: tuple[int, dict | bytes] | None = None
        self.written_revision = -1
        self._submitted = -1
        self.writes = 0
        self.errors = 0
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="dtc-store-writer", daemon=True)
        self._thread.start()

    def submit(self, revision: int, snapshot: dict | bytes) -> None:
        with self._cond:
            self._pending = (revision, snapshot)
            self._submitted = max(self._submitted, revision)
            self._cond.notify_all()

    def written(self, revision: int) -> bool:
        return self.written_revision >= revision

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait()
                if self._pending is None:
                    return
                revision, snapshot = self._pending
                self._pending = None
            try:
                data = snapshot if isinstance(snapshot, bytes) else encode(snapshot)
                self._write(self.path, data)
                self.writes += 1
            except Exception as exc:  # noqa: BLE001 - report, keep the TCU running
                self.errors += 1
                if self.on_error is not None:
                    self.on_error(f"cannot write the diagnostic store {self.path}: {exc}")
            with self._cond:
                self.written_revision = max(self.written_revision, revision)
                self._cond.notify_all()

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait until everything submitted is written (shutdown)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._pending is not None or self.written_revision < self._submitted:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def close(self, timeout_s: float = 5.0) -> None:
        self.flush(timeout_s)
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout_s)
