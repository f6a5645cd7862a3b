"""UDS (ISO 14229-1) request handler of the TCU. Pure: time is an argument, no bus, no asyncio.

``UdsServer.handle(request, t_s, functional)`` returns the response payload, ``None`` (no
response: suppressed positive response, or a functional request whose NRC is suppressed), or a
:class:`Pending` (the answer depends on a store write finishing; the shell sends 0x78
responsePending if it takes longer than P2 and the final response when ``ready()``).
Services, NRCs and sub-functions are udsoncan's definitions. docs/DIAGNOSTICS.md has the
table of services, sessions, security and NRCs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable, Protocol

from udsoncan import Response
from udsoncan import services as svc

from hevcan.diag import ids
from hevcan.diag.transport import P2_SERVER_S, P2_STAR_SERVER_S
from tcu_service.diag.memory import FaultMemory

NRC = Response.Code
SID_DSC = svc.DiagnosticSessionControl._sid  # 0x10
SID_CDTC = svc.ClearDiagnosticInformation._sid  # 0x14
SID_RDTC = svc.ReadDTCInformation._sid  # 0x19
SID_RDBI = svc.ReadDataByIdentifier._sid  # 0x22
SID_SA = svc.SecurityAccess._sid  # 0x27
SID_WDBI = svc.WriteDataByIdentifier._sid  # 0x2E
SID_RC = svc.RoutineControl._sid  # 0x31
SID_TP = svc.TesterPresent._sid  # 0x3E
SUPPRESS = 0x80
RDTC = svc.ReadDTCInformation.Subfunction
RC = svc.RoutineControl.ControlType
SESSIONS = (svc.DiagnosticSessionControl.Session.defaultSession,
            svc.DiagnosticSessionControl.Session.extendedDiagnosticSession)
#: NRCs not sent for functional requests (ISO 14229-1 §7.5)
FUNCTIONAL_SUPPRESSED = frozenset({NRC.ServiceNotSupported, NRC.SubFunctionNotSupported, NRC.RequestOutOfRange,
                                   NRC.SubFunctionNotSupportedInActiveSession,
                                   NRC.ServiceNotSupportedInActiveSession})
MAX_DIDS_PER_REQUEST = 8
DTC_FORMAT_ISO14229_1 = 0x01


@dataclass(frozen=True)
class Pending:
    """A response that waits for a store write (see the module docstring)."""

    ready: Callable[[], bool]
    response: bytes


class DiagContext(Protocol):
    """What the server needs from the TCU (implemented by :class:`tcu_service.diag.hook.DiagHook`)."""

    memory: FaultMemory
    security_attempts: int

    def read_did(self, did: int) -> bytes | None: ...
    def write_vin(self, vin: str) -> Callable[[], bool]: ...
    def clear_dtcs(self) -> Callable[[], bool]: ...
    def save_security(self) -> None: ...
    def routine_start(self, clutch: int, t_s: float) -> int | None: ...  # NRC or None
    def routine_stop(self, t_s: float) -> int | None: ...
    def routine_results(self) -> bytes | None: ...


def negative(sid: int, nrc: int) -> bytes:
    return bytes((0x7F, sid & 0xFF, nrc))


class UdsServer:
    """Session, security and service dispatch of the TCU's UDS server.

    Parameters
    ----------
    ctx : the TCU side (:class:`DiagContext`).
    secret : seed/key secret (:func:`hevcan.diag.ids.security_key`).
    rng : random bytes for seeds.
    """

    def __init__(self, ctx: DiagContext, secret: bytes = ids.DEFAULT_SECRET,
                 rng: Callable[[int], bytes] = os.urandom) -> None:
        self.ctx = ctx
        self.secret = secret
        self.rng = rng
        self.session = ids.DEFAULT_SESSION
        self.unlocked = False
        self._seed: bytes | None = None
        self._last_request_s: float | None = None
        # a persisted exhausted counter restarts the delay at power-up (ISO 14229-1 §10.4)
        self._delay_until_s: float | None = None
        self._delay_from_start = ctx.security_attempts >= ids.MAX_KEY_ATTEMPTS
        self.requests = 0
        self.negatives: dict[int, int] = {}
        self._handlers = {SID_DSC: self._dsc, SID_TP: self._tester_present, SID_RDBI: self._rdbi,
                          SID_RDTC: self._rdtc, SID_CDTC: self._clear, SID_SA: self._security,
                          SID_WDBI: self._wdbi, SID_RC: self._routine}

    # ------------------------------------------------------------------ session timing
    def tick(self, t_s: float) -> None:
        """S3: a non-default session without any request for 5 s falls back to default."""
        if self._delay_from_start:
            self._delay_from_start = False
            self._delay_until_s = t_s + ids.SECURITY_DELAY_S
        if (self.session != ids.DEFAULT_SESSION and self._last_request_s is not None
                and t_s - self._last_request_s > ids.S3_TIMEOUT_S):
            self._to_default()

    def _to_default(self) -> None:
        self.session = ids.DEFAULT_SESSION
        self.unlocked = False
        self._seed = None

    # ------------------------------------------------------------------ dispatch
    def handle(self, request: bytes, t_s: float, functional: bool = False) -> bytes | Pending | None:
        """Answer one complete request payload (never raises on any payload)."""
        self.tick(t_s)
        if not request:
            return None
        self.requests += 1
        self._last_request_s = t_s
        sid = request[0]
        handler = self._handlers.get(sid)
        try:
            result = handler(request, t_s) if handler is not None else NRC.ServiceNotSupported
        except _Nrc as exc:
            result = exc.code
        if isinstance(result, int):
            self.negatives[result] = self.negatives.get(result, 0) + 1
            if functional and result in FUNCTIONAL_SUPPRESSED:
                return None
            return negative(sid, result)
        return result

    # ------------------------------------------------------------------ 0x10
    def _dsc(self, req: bytes, t_s: float):
        if len(req) != 2:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        sub = req[1] & 0x7F
        if sub not in SESSIONS:
            return NRC.SubFunctionNotSupported
        if sub == ids.DEFAULT_SESSION or sub != self.session:
            self.unlocked = False  # every session change relocks
            self._seed = None
        self.session = sub
        p2 = round(P2_SERVER_S * 1000)
        p2_star = round(P2_STAR_SERVER_S * 100)  # 10 ms resolution
        return None if req[1] & SUPPRESS else bytes((0x50, sub, p2 >> 8, p2 & 0xFF, p2_star >> 8, p2_star & 0xFF))

    # ------------------------------------------------------------------ 0x3E
    def _tester_present(self, req: bytes, t_s: float):
        if len(req) != 2:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        if req[1] & 0x7F != 0x00:
            return NRC.SubFunctionNotSupported
        return None if req[1] & SUPPRESS else b"\x7E\x00"

    # ------------------------------------------------------------------ 0x22
    def _rdbi(self, req: bytes, t_s: float):
        if len(req) < 3 or len(req) % 2 != 1 or (len(req) - 1) // 2 > MAX_DIDS_PER_REQUEST:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        out = bytearray(b"\x62")
        for i in range(1, len(req), 2):
            did = (req[i] << 8) | req[i + 1]
            data = self.ctx.read_did(did)
            if data is not None:
                out += bytes((req[i], req[i + 1])) + data
        if len(out) == 1:
            return NRC.RequestOutOfRange
        if len(out) > 4095:
            return NRC.ResponseTooLong
        return bytes(out)

    # ------------------------------------------------------------------ 0x2E
    def _wdbi(self, req: bytes, t_s: float):
        if self.session != ids.EXTENDED_SESSION:
            return NRC.ServiceNotSupportedInActiveSession
        if len(req) < 4:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        did = (req[1] << 8) | req[2]
        if did not in ids.WRITABLE_DIDS:
            return NRC.RequestOutOfRange
        if len(req) != 3 + ids.VIN_LENGTH:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        if not self.unlocked:
            return NRC.SecurityAccessDenied
        try:
            vin = bytes(req[3:]).decode("ascii")
        except UnicodeDecodeError:
            return NRC.RequestOutOfRange
        if not ids.valid_vin(vin):
            return NRC.RequestOutOfRange
        ready = self.ctx.write_vin(vin)
        return Pending(ready, bytes((0x6E, req[1], req[2])))

    # ------------------------------------------------------------------ 0x19
    def _rdtc(self, req: bytes, t_s: float):
        if len(req) < 2:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        sub = req[1]
        mem = self.ctx.memory
        avail = ids.STATUS_AVAILABILITY_MASK
        if sub == RDTC.reportNumberOfDTCByStatusMask:
            if len(req) != 3:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            n = len(mem.by_mask(req[2] & avail))
            return bytes((0x59, sub, avail, DTC_FORMAT_ISO14229_1, n >> 8, n & 0xFF))
        if sub == RDTC.reportDTCByStatusMask:
            if len(req) != 3:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            return bytes((0x59, sub, avail)) + _dtc_list(mem.by_mask(req[2] & avail))
        if sub == RDTC.reportSupportedDTCs:
            if len(req) != 2:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            return bytes((0x59, sub, avail)) + _dtc_list(mem.supported())
        if sub == RDTC.reportDTCSnapshotRecordByDTCNumber:
            if len(req) != 6:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            code = (req[2] << 16) | (req[3] << 8) | req[4]
            record = req[5]
            rec = mem.records.get(code)
            if rec is None or record not in (ids.SNAPSHOT_RECORD, 0xFF):
                return NRC.RequestOutOfRange
            out = bytearray((0x59, sub, req[2], req[3], req[4], rec.status))
            if rec.snapshot is not None:
                out += bytes((ids.SNAPSHOT_RECORD, len(rec.snapshot)))
                for did, values in rec.snapshot.items():
                    out += bytes((did >> 8, did & 0xFF)) + ids.DID_CODECS[did].encode(values)
            return bytes(out)
        return NRC.SubFunctionNotSupported

    # ------------------------------------------------------------------ 0x14
    def _clear(self, req: bytes, t_s: float):
        if len(req) != 4:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        if bytes(req[1:4]) != b"\xFF\xFF\xFF":
            return NRC.RequestOutOfRange  # only "all groups" is supported
        return Pending(self.ctx.clear_dtcs(), b"\x54")

    # ------------------------------------------------------------------ 0x27
    def _delay_active(self, t_s: float) -> bool:
        return self._delay_until_s is not None and t_s < self._delay_until_s

    def _security(self, req: bytes, t_s: float):
        if self.session != ids.EXTENDED_SESSION:
            return NRC.ServiceNotSupportedInActiveSession
        if len(req) < 2:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        sub = req[1] & 0x7F
        if sub == ids.SECURITY_LEVEL:  # requestSeed
            if len(req) != 2:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            if self._delay_active(t_s):
                return NRC.RequiredTimeDelayNotExpired
            if self.unlocked:
                return bytes((0x67, sub)) + bytes(ids.SEED_BYTES)
            seed = self.rng(ids.SEED_BYTES)
            if not any(seed):
                seed = b"\x00\x00\x00\x01"
            self._seed = seed
            return bytes((0x67, sub)) + seed
        if sub == ids.SECURITY_LEVEL + 1:  # sendKey
            if len(req) != 2 + ids.KEY_BYTES:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            if self._delay_active(t_s):
                return NRC.RequiredTimeDelayNotExpired
            if self._seed is None:
                return NRC.RequestSequenceError
            seed, self._seed = self._seed, None
            if bytes(req[2:]) == ids.security_key(seed, self.secret):
                self.unlocked = True
                if self.ctx.security_attempts:
                    self.ctx.security_attempts = 0
                    self.ctx.save_security()
                return bytes((0x67, sub))
            self.ctx.security_attempts = min(self.ctx.security_attempts + 1, ids.MAX_KEY_ATTEMPTS)
            self.ctx.save_security()
            if self.ctx.security_attempts >= ids.MAX_KEY_ATTEMPTS:
                self._delay_until_s = t_s + ids.SECURITY_DELAY_S
                # one attempt more once the delay has expired
                self.ctx.security_attempts = ids.MAX_KEY_ATTEMPTS - 1
                self._exhausted_save()
                return NRC.ExceedNumberOfAttempts
            return NRC.InvalidKey
        return NRC.SubFunctionNotSupported

    def _exhausted_save(self) -> None:
        # persisted as exhausted so a restart during the delay restarts the delay
        self.ctx.security_attempts = ids.MAX_KEY_ATTEMPTS
        self.ctx.save_security()
        self.ctx.security_attempts = ids.MAX_KEY_ATTEMPTS - 1

    # ------------------------------------------------------------------ 0x31
    def _routine(self, req: bytes, t_s: float):
        if len(req) < 4:
            return NRC.IncorrectMessageLengthOrInvalidFormat
        sub = req[1] & 0x7F
        rid = (req[2] << 8) | req[3]
        if sub not in (RC.startRoutine, RC.stopRoutine, RC.requestRoutineResults):
            return NRC.SubFunctionNotSupported
        if rid != ids.CLUTCH_TEST_RID:
            return NRC.RequestOutOfRange
        if sub != RC.requestRoutineResults and self.session != ids.EXTENDED_SESSION:
            return NRC.SubFunctionNotSupportedInActiveSession
        head = bytes((0x71, sub, req[2], req[3]))
        if sub == RC.requestRoutineResults:
            if len(req) != 4:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            data = self.ctx.routine_results()
            return NRC.RequestSequenceError if data is None else head + data
        if not self.unlocked:
            return NRC.SecurityAccessDenied
        if sub == RC.startRoutine:
            if len(req) != 5:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            if req[4] not in (1, 2):
                return NRC.RequestOutOfRange
            nrc = self.ctx.routine_start(req[4], t_s)
        else:
            if len(req) != 4:
                return NRC.IncorrectMessageLengthOrInvalidFormat
            nrc = self.ctx.routine_stop(t_s)
        if nrc is not None:
            return nrc
        return None if req[1] & SUPPRESS else head + bytes((ids.RoutineStatus.RUNNING if sub == RC.startRoutine
                                                           else ids.RoutineStatus.ABORTED,))


class _Nrc(Exception):
    def __init__(self, code: int) -> None:
        self.code = code


def _dtc_list(items: list[tuple[int, int]]) -> bytes:
    out = bytearray()
    for code, status in items:
        out += bytes(((code >> 16) & 0xFF, (code >> 8) & 0xFF, code & 0xFF, status))
    return bytes(out)
