"""Fault memory: ISO 14229-1 DTC status bytes, debounce, ageing, freeze frames. Pure, clock-free.

One :class:`DtcRecord` per DTC of :data:`hevcan.diag.ids.DTCS`, always present (so every status
bit is tracked, including the "not completed" ones). The fault detection reports one test result
per DTC and 10 ms cycle: ``True`` failed, ``False`` passed, ``None`` not tested this cycle.

Status bits (bit: name — set / cleared):

0 testFailed — the latest result failed / passed (kept across operation cycles).
1 testFailedThisOperationCycle — a failure this cycle / start of a cycle, clear.
2 pendingDTC — a failure this cycle / start of a cycle after a *completed* fault-free cycle, clear.
3 confirmedDTC — the fault detection counter reached the DTC's ``confirm_cycles`` (net failed
  cycles: +1 per failed, −1 per passed cycle, reset at a new operation cycle) / ageing, clear.
4 testNotCompletedSinceLastClear — set by clear / cleared by any result.
5 testFailedSinceLastClear — a failure / clear, ageing.
6 testNotCompletedThisOperationCycle — start of a cycle, clear / any result.
7 warningIndicatorRequested — confirmed and the DTC is of the warning class / 3 completed
  fault-free operation cycles in a row, ageing, clear.

Ageing: at the start of an operation cycle, a confirmed DTC whose previous cycle completed
without failure counts one; a failure resets the count; at 40 the DTC is aged out
(confirmed, pending, failed-since-clear and warning bits cleared, freeze frame deleted). The
evaluation of the previous cycle happens at the *start* of the next one, from the persisted
bits, so it is right after a ``kill -9`` too.

Freeze frame: taken at the first failure since the last clear (or since ageing out): a dict of
snapshot DID → physical values (:data:`hevcan.diag.ids.SNAPSHOT_DIDS`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from hevcan.diag.ids import DTCS, DtcDef

TF, TFTOC, PDTC, CDTC, TNCSLC, TFSLC, TNCTOC, WIR = (1 << i for i in range(8))
CLEARED_STATUS = TNCSLC | TNCTOC
_FAILED_SETTLED = TF | TFTOC | PDTC | TFSLC | CDTC  # a failure changes none of these once all are set
AGEING_CYCLES = 40
WARNING_HEAL_CYCLES = 3
SCHEMA = 1


@dataclass
class DtcRecord:
    """Mutable state of one DTC (persisted, except ``fdc``)."""

    status: int = CLEARED_STATUS
    fdc: int = 0  # fault detection counter of this operation cycle
    ageing: int = 0  # completed fault-free cycles since the last failure (confirmed DTCs)
    healed: int = 0  # completed fault-free cycles in a row (warning indicator)
    occurrences: int = 0  # testFailed 0 → 1 transitions since the last clear
    snapshot: dict[int, dict[str, Any]] | None = None

    def to_json(self) -> dict:
        return {"status": self.status, "ageing": self.ageing, "healed": self.healed,
                "occurrences": self.occurrences,
                "snapshot": None if self.snapshot is None else {f"{k:04X}": v for k, v in self.snapshot.items()}}

    @classmethod
    def from_json(cls, d: Mapping) -> DtcRecord:
        status = d["status"]
        if not isinstance(status, int) or not 0 <= status <= 0xFF:
            raise ValueError(f"bad status {status!r}")
        snap = d.get("snapshot")
        snapshot = None if snap is None else {int(k, 16): dict(v) for k, v in snap.items()}
        return cls(status=status, ageing=int(d.get("ageing", 0)), healed=int(d.get("healed", 0)),
                   occurrences=int(d.get("occurrences", 0)), snapshot=snapshot)


class FaultMemory:
    """The DTC memory of one ECU.

    Parameters
    ----------
    defs : the DTC table (default :data:`hevcan.diag.ids.DTCS`).
    """

    def __init__(self, defs: Iterable[DtcDef] = DTCS) -> None:
        self.defs = {d.code: d for d in defs}
        self.by_key = {d.key: d for d in self.defs.values()}
        self.records: dict[int, DtcRecord] = {c: DtcRecord() for c in self.defs}
        self.operation_cycle = 0
        self.events = 0  # DTC events (testFailed 0 → 1) in this run: TCU_Status.DtcEventCount
        self.revision = 0  # +1 on every persisted change (the store writes when it moves)

    # ------------------------------------------------------------------ operation cycle
    def start_operation_cycle(self) -> None:
        """Power-up: evaluate the previous cycle (pending, ageing, warning), start a new one."""
        for r in self.records.values():
            completed = not r.status & TNCTOC
            failed = bool(r.status & TFTOC)
            if completed and not failed:
                r.status &= ~PDTC
                if r.status & CDTC:
                    r.ageing += 1
                r.healed += 1
                if r.healed >= WARNING_HEAL_CYCLES:
                    r.status &= ~WIR
                if r.status & CDTC and r.ageing >= AGEING_CYCLES:
                    r.status &= ~(CDTC | PDTC | TFSLC | WIR)
                    r.ageing = 0
                    r.snapshot = None
            elif failed:
                r.ageing = 0
                r.healed = 0
            r.status = (r.status & ~TFTOC) | TNCTOC
            r.fdc = 0
        self.operation_cycle += 1
        self.revision += 1

    # ------------------------------------------------------------------ test results
    def report(self, key: str, failed: bool | None, snapshot: Callable[[DtcDef], dict[int, dict]] | None = None) -> bool:
        """One test result of DTC ``key``; returns True if a persisted field changed."""
        if failed is None:
            return False
        d = self.by_key[key]
        r = self.records[d.code]
        before = r.status
        snap_taken = False
        if failed:
            if not before & TF:
                self.events += 1
                r.occurrences += 1
            if not before & TFSLC and snapshot is not None:
                r.snapshot = snapshot(d)
                snap_taken = True
            r.fdc = min(d.confirm_cycles, r.fdc + 1)
            status = (before | TF | TFTOC | PDTC | TFSLC) & ~(TNCSLC | TNCTOC)
            if r.fdc >= d.confirm_cycles:
                status |= CDTC
                if d.warning:
                    status |= WIR
            r.ageing = 0
            r.healed = 0
        else:
            r.fdc = max(0, r.fdc - 1)
            status = before & ~(TF | TNCSLC | TNCTOC)
        r.status = status
        changed = status != before or snap_taken
        if changed:
            self.revision += 1
        return changed

    def report_many(self, results: Mapping[str, bool | None],
                    snapshot: Callable[[DtcDef], dict[int, dict]] | None = None) -> bool:
        """One cycle's test results (key → result) at once; the same as :meth:`report` for each,
        but a result that cannot change anything (a settled DTC: passed again with its counter
        at 0, or failed again with everything already set) costs only a status check."""
        changed = False
        by_key, records = self.by_key, self.records
        for key, failed in results.items():
            if failed is None:
                continue
            d = by_key[key]
            r = records[d.code]
            st = r.status
            if failed:
                if (r.fdc >= d.confirm_cycles and st & _FAILED_SETTLED == _FAILED_SETTLED
                        and not st & (TNCSLC | TNCTOC) and (st & WIR or not d.warning)
                        and not r.ageing and not r.healed):
                    continue
            elif not r.fdc and not st & (TF | TNCSLC | TNCTOC):
                continue
            changed = self.report(key, failed, snapshot) or changed
        return changed

    def clear(self) -> None:
        """ClearDiagnosticInformation (all groups): every DTC back to "not completed", no freeze frames."""
        for code in self.records:
            self.records[code] = DtcRecord()
        self.revision += 1

    # ------------------------------------------------------------------ queries
    def status(self, code: int) -> int:
        return self.records[code].status

    def by_mask(self, mask: int) -> list[tuple[int, int]]:
        """``(code, status)`` of every DTC whose status has a bit of ``mask`` set, by code."""
        return [(c, r.status) for c, r in sorted(self.records.items()) if r.status & mask]

    def supported(self) -> list[tuple[int, int]]:
        return [(c, r.status) for c, r in sorted(self.records.items())]

    # ------------------------------------------------------------------ persistence
    def to_json(self) -> dict:
        return {"schema": SCHEMA, "operation_cycle": self.operation_cycle,
                "dtcs": {f"{c:06X}": r.to_json() for c, r in self.records.items()}}

    def load_json(self, data: Mapping) -> None:
        """Restore from :meth:`to_json` output; ``ValueError``/``KeyError``/``TypeError`` if malformed.
        DTCs not in the table are dropped, new DTCs start cleared."""
        if data.get("schema") != SCHEMA:
            raise ValueError(f"unknown fault-memory schema {data.get('schema')!r}")
        cycle = data["operation_cycle"]
        if not isinstance(cycle, int) or cycle < 0:
            raise ValueError(f"bad operation_cycle {cycle!r}")
        records = {c: DtcRecord() for c in self.defs}
        for text, rec in data["dtcs"].items():
            code = int(text, 16)
            if code in records:
                records[code] = DtcRecord.from_json(rec)
        self.records = records
        self.operation_cycle = cycle
