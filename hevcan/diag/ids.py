"""UDS identifiers of the TCU: DIDs, the routine, the DTC table, snapshots and seed/key.

Shared by the server (``tcu_service.diag``) and the client (``tcu_diag``) so both read the same
byte layouts. docs/DIAGNOSTICS.md documents every entry. Multi-byte integers are big-endian
(UDS convention); scaled values are unsigned or two's-complement integers with the stated LSB.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from dataclasses import dataclass
from typing import Any

import udsoncan
import udsoncan.configs

# ---------------------------------------------------------------------------------------------
# sessions, security, routine
# ---------------------------------------------------------------------------------------------
DEFAULT_SESSION = 0x01
EXTENDED_SESSION = 0x03
S3_TIMEOUT_S = 5.0  # non-default session without a request this long → default session
SECURITY_LEVEL = 0x01  # requestSeed 0x01 / sendKey 0x02
SEED_BYTES = 4
KEY_BYTES = 4
MAX_KEY_ATTEMPTS = 3
SECURITY_DELAY_S = 10.0
#: development secret (documented; a production TCU is configured with its own: --diag-secret)
DEFAULT_SECRET = b"hev-dct-tcu-development-secret"

CLUTCH_TEST_RID = 0x0201


def security_key(seed: bytes, secret: bytes) -> bytes:
    """Key for ``seed``: the first 4 bytes of HMAC-SHA256(secret, seed)."""
    return hmac.new(secret, seed, hashlib.sha256).digest()[:KEY_BYTES]


class RoutineStatus:
    RUNNING = 0
    COMPLETED = 1
    ABORTED = 2
    NAMES = {0: "running", 1: "completed", 2: "aborted"}


@dataclass(frozen=True)
class ClutchTestResult:
    """``requestRoutineResults`` record of the clutch actuator test (11 bytes)."""

    status: int
    clutch: int
    peak_mm: float
    final_mm: float
    duration_s: float
    reason: int  # 0 none, 1 vehicle moving, 2 gear engaged, 3 safe state, 4 inputs invalid, 5 stopped, 6 not returned

    FORMAT = ">BBHHHB"
    REASONS = {0: "", 1: "vehicle moving", 2: "gear engaged", 3: "SAFE_STATE", 4: "inputs invalid",
               5: "stopped by tester", 6: "clutch did not return"}

    def encode(self) -> bytes:
        return struct.pack(self.FORMAT, self.status, self.clutch, _u16(self.peak_mm / 0.005),
                           _u16(self.final_mm / 0.005), _u16(self.duration_s * 1000), self.reason)

    @classmethod
    def decode(cls, data: bytes) -> ClutchTestResult:
        s, c, p, f, d, r = struct.unpack(cls.FORMAT, bytes(data[:struct.calcsize(cls.FORMAT)]))
        return cls(s, c, p * 0.005, f * 0.005, d / 1000, r)


def _u16(x: float) -> int:
    return max(0, min(0xFFFF, int(round(x))))


def _s16(x: float) -> int:
    return max(-0x8000, min(0x7FFF, int(round(x))))


def _u32(x: float) -> int:
    return max(0, min(0xFFFFFFFF, int(round(x))))


# ---------------------------------------------------------------------------------------------
# DIDs
# ---------------------------------------------------------------------------------------------
class StructCodec(udsoncan.DidCodec):
    """A fixed-length DID as named fields: ``fields = ((name, struct code, LSB), ...)``.

    ``encode`` takes a dict of physical values, ``decode`` returns one.
    """

    def __init__(self, fields: tuple[tuple[str, str, float], ...]) -> None:
        self.fields = fields
        self.fmt = ">" + "".join(code for _, code, _ in fields)
        self.size = struct.calcsize(self.fmt)

    def encode(self, value: Any) -> bytes:
        raw = []
        for name, code, lsb in self.fields:
            x = float(value[name]) / lsb
            if code in "BHI":
                top = (1 << (8 * struct.calcsize(code))) - 1
                raw.append(max(0, min(top, int(round(x)))))
            else:
                half = 1 << (8 * struct.calcsize(code) - 1)
                raw.append(max(-half, min(half - 1, int(round(x)))))
        return struct.pack(self.fmt, *raw)

    def decode(self, payload: bytes) -> dict[str, float]:
        values = struct.unpack(self.fmt, bytes(payload[:self.size]))
        return {name: (v if lsb == 1 else v * lsb) for (name, _, lsb), v in zip(self.fields, values)}

    def __len__(self) -> int:
        return self.size


class AsciiField(udsoncan.DidCodec):
    """Fixed-length ASCII, space padded."""

    def __init__(self, length: int) -> None:
        self.length = length

    def encode(self, value: Any) -> bytes:
        data = str(value).encode("ascii")[:self.length]
        return data.ljust(self.length, b" ")

    def decode(self, payload: bytes) -> str:
        return bytes(payload[:self.length]).decode("ascii", errors="replace").rstrip(" \x00")

    def __len__(self) -> int:
        return self.length


class HashListCodec(udsoncan.DidCodec):
    """Design-file hashes: up to 4 entries of (8-byte SHA-256 prefix); unused entries are zero."""

    ENTRIES = 4

    def encode(self, value: Any) -> bytes:
        items = list(value)[:self.ENTRIES]
        out = b"".join(bytes.fromhex(h)[:8] for h in items)
        return out.ljust(8 * self.ENTRIES, b"\x00")

    def decode(self, payload: bytes) -> list[str]:
        data = bytes(payload[:8 * self.ENTRIES])
        return [data[i:i + 8].hex() for i in range(0, len(data), 8) if any(data[i:i + 8])]

    def __len__(self) -> int:
        return 8 * self.ENTRIES


DID_PART_NUMBER = 0xF187
DID_SOFTWARE_VERSION = 0xF189
DID_SERIAL_NUMBER = 0xF18C
DID_VIN = 0xF190
DID_GEAR_STATE = 0xFD00
DID_CLUTCH_TEMPERATURES = 0xFD01
DID_SHIFT_COUNTERS = 0xFD02
DID_DESIGN_HASHES = 0xFD03
DID_LAST_SHIFT_KPIS = 0xFD04
DID_OPERATION = 0xFD05
# snapshot (freeze-frame) DIDs
DID_SNAP_TIME = 0xDD01
DID_SNAP_SPEED = 0xDD02
DID_SNAP_GEAR = 0xDD03
DID_SNAP_INPUT_SPEED = 0xDD04
DID_SNAP_CLUTCH = 0xDD05
DID_SNAP_TRIGGER = 0xDD06

VIN_LENGTH = 17
GEAR_PAIRS = ((1, 2), (2, 3), (3, 4), (4, 5), (5, 6))

DID_CODECS: dict[int, udsoncan.DidCodec] = {
    DID_PART_NUMBER: AsciiField(16),
    DID_SOFTWARE_VERSION: AsciiField(16),
    DID_SERIAL_NUMBER: AsciiField(16),
    DID_VIN: AsciiField(VIN_LENGTH),
    DID_GEAR_STATE: StructCodec((("current_gear", "B", 1), ("target_gear", "B", 1), ("shift_phase", "B", 1))),
    DID_CLUTCH_TEMPERATURES: StructCodec((("clutch1_c", "h", 0.1), ("clutch2_c", "h", 0.1))),
    DID_SHIFT_COUNTERS: StructCodec(tuple((f"shifts_{a}_{b}", "I", 1) for a, b in GEAR_PAIRS)),
    DID_DESIGN_HASHES: HashListCodec(),
    DID_LAST_SHIFT_KPIS: StructCodec((("from_gear", "B", 1), ("to_gear", "B", 1), ("inertia_phase_s", "H", 0.001),
                                      ("peak_jerk_m_s3", "H", 0.01), ("clutch_energy_j", "I", 1))),
    DID_OPERATION: StructCodec((("operation_cycle", "H", 1), ("time_in_cycle_s", "I", 0.01))),
    DID_SNAP_TIME: StructCodec((("operation_cycle", "H", 1), ("time_s", "I", 0.001))),
    DID_SNAP_SPEED: StructCodec((("vehicle_speed_kmh", "H", 0.01),)),
    DID_SNAP_GEAR: StructCodec((("current_gear", "B", 1), ("target_gear", "B", 1), ("shift_phase", "B", 1))),
    DID_SNAP_INPUT_SPEED: StructCodec((("input_speed_rpm", "H", 0.25),)),
    DID_SNAP_CLUTCH: StructCodec((("clutch1_mm", "H", 0.005), ("clutch2_mm", "H", 0.005))),
    DID_SNAP_TRIGGER: StructCodec((("frame_id", "H", 1), ("age_ms", "H", 1), ("b0", "B", 1), ("b1", "B", 1),
                                   ("b2", "B", 1), ("b3", "B", 1), ("b4", "B", 1), ("b5", "B", 1),
                                   ("b6", "B", 1), ("b7", "B", 1))),
}
DID_NAMES = {
    DID_PART_NUMBER: "part number", DID_SOFTWARE_VERSION: "software version", DID_SERIAL_NUMBER: "serial number",
    DID_VIN: "VIN", DID_GEAR_STATE: "gear state", DID_CLUTCH_TEMPERATURES: "clutch temperatures",
    DID_SHIFT_COUNTERS: "shift counters", DID_DESIGN_HASHES: "design file hashes",
    DID_LAST_SHIFT_KPIS: "last shift KPIs", DID_OPERATION: "operation cycle",
    DID_SNAP_TIME: "time", DID_SNAP_SPEED: "vehicle speed", DID_SNAP_GEAR: "gear",
    DID_SNAP_INPUT_SPEED: "input speed", DID_SNAP_CLUTCH: "clutch positions", DID_SNAP_TRIGGER: "triggering input",
}
IDENTIFICATION_DIDS = (DID_PART_NUMBER, DID_SOFTWARE_VERSION, DID_SERIAL_NUMBER, DID_VIN)
READABLE_DIDS = IDENTIFICATION_DIDS + (DID_GEAR_STATE, DID_CLUTCH_TEMPERATURES, DID_SHIFT_COUNTERS,
                                       DID_DESIGN_HASHES, DID_LAST_SHIFT_KPIS, DID_OPERATION)
WRITABLE_DIDS = (DID_VIN,)
SNAPSHOT_DIDS = (DID_SNAP_TIME, DID_SNAP_SPEED, DID_SNAP_GEAR, DID_SNAP_INPUT_SPEED, DID_SNAP_CLUTCH,
                 DID_SNAP_TRIGGER)
SNAPSHOT_RECORD = 0x01  # the first-failure freeze frame


def valid_vin(vin: str) -> bool:
    """17 characters of 0-9 and A-Z without I, O, Q (ISO 3779)."""
    return len(vin) == VIN_LENGTH and all(c in "0123456789ABCDEFGHJKLMNPRSTUVWXYZ" for c in vin)


def udsoncan_client_config(timeout_s: float = 0.150) -> dict:
    """udsoncan client configuration that can decode every DID and snapshot of the TCU."""
    cfg = dict(udsoncan.configs.default_client_config)
    cfg.update({
        "data_identifiers": dict(DID_CODECS),
        "input_output": {},
        "request_timeout": None,
        "p2_timeout": timeout_s,
        "use_server_timing": False,  # keep our P2 (a loaded tester/bus needs more than the server's 50 ms)
        "p2_star_timeout": 5.5,
        "dtc_snapshot_did_size": 2,
        "standard_version": 2020,
        "exception_on_negative_response": True,
        "exception_on_invalid_response": True,
        "exception_on_unexpected_response": True,
        "tolerate_zero_padding": True,
        "ignore_all_zero_dtc": True,
        "server_address_format": None,
        "server_memorysize_format": None,
        "security_algo": lambda level, seed, params: security_key(bytes(seed), params["secret"]),
        "security_algo_params": {"secret": DEFAULT_SECRET},
    })
    return cfg


# ---------------------------------------------------------------------------------------------
# DTCs
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DtcDef:
    """One DTC of the TCU.

    Attributes
    ----------
    code : 3-byte DTC (ISO 14229-1 format: 2-byte SAE J2012 base code + failure type byte).
    key : stable name used by the fault detection and the store.
    text : description for the technician.
    confirm_cycles : failed 10 ms cycles (net, see docs/DIAGNOSTICS.md) until confirmedDTC;
        1 for events that are definite at once.
    warning : warningIndicatorRequested while confirmed (the fault leads to SAFE_STATE).
    trigger : DBC message whose last frame is the "triggering input" of the snapshot ("" = none;
        "*" = the offending frame itself).
    """

    code: int
    key: str
    text: str
    confirm_cycles: int = 50
    warning: bool = True
    trigger: str = ""

    @property
    def name(self) -> str:
        return dtc_text(self.code)


def dtc_text(code: int) -> str:
    """``0xC10087`` → ``U0100-87`` (SAE J2012 letter and digits, failure type byte)."""
    hi, lo, ftb = (code >> 16) & 0xFF, (code >> 8) & 0xFF, code & 0xFF
    letter = "PCBU"[hi >> 6]
    return f"{letter}{(hi >> 4) & 0x3}{hi & 0xF:X}{lo:02X}-{ftb:02X}"


def parse_dtc(text: str) -> int:
    """``U0100-87`` / ``U010087`` / ``0xC10087`` → 3-byte DTC; ``ValueError`` otherwise."""
    t = text.strip().upper().replace("-", "")
    if t.startswith("0X"):
        value = int(t, 16)
        if not 0 <= value <= 0xFFFFFF:
            raise ValueError(f"DTC out of range: {text!r}")
        return value
    if len(t) == 7 and t[0] in "PCBU":
        hi = ("PCBU".index(t[0]) << 6) | (int(t[1], 4) << 4) | int(t[2], 16)
        return (hi << 16) | (int(t[3:5], 16) << 8) | int(t[5:7], 16)
    raise ValueError(f"not a DTC: {text!r} (expected e.g. U0100-87 or 0xC10087)")


#: per sender: DBC message, key, base code of "lost communication" (failure type 0x87), base code
#: of "invalid data received" (failure type 0x81), name. SAE J2012 assigns U0100–U02FF to lost
#: communication and U0400–U05FF to invalid data received from a module: U0293 hybrid powertrain
#: control module, U0100 / U0401 ECM/PCM "A", U0110 drive motor control module "A", U0121 / U0415
#: anti-lock brake system (ABS) control module. The others (U1101–U1104) are manufacturer codes:
#: no J2012 code for them (the TSS and CAS of this TCU) or none verified (invalid data from the
#: HCU, from the motor control unit). Sources: docs/DIAGNOSTICS.md §5.
_SENDERS = (("HCU_Request", "hcu", 0xC29300, 0xD10400, "hybrid control unit (HCU_Request)"),
            ("EMS_Engine", "ems", 0xC10000, 0xC40100, "engine management (EMS_Engine)"),
            ("MCU_Motor", "mcu", 0xC11000, 0xD10100, "motor control unit (MCU_Motor)"),
            ("ESC_WheelSpeeds", "esc", 0xC12100, 0xC41500, "ESC / ABS (ESC_WheelSpeeds)"),
            ("CAS_Clutch", "cas", 0xD10200, 0xD10200, "clutch actuation system (CAS_Clutch)"),
            ("TSS_Shafts", "tss", 0xD10300, 0xD10300, "transmission speed sensors (TSS_Shafts)"))

DTCS: tuple[DtcDef, ...] = (
    *(DtcDef(lost | 0x87, f"lost_{k}", f"lost communication with the {what}: message missing or timed out",
             trigger=msg) for msg, k, lost, _invalid, what in _SENDERS),
    *(DtcDef(invalid | 0x81, f"e2e_{k}", f"invalid data from the {what}: E2E CRC / counter / length / range errors",
             trigger=msg) for msg, k, _lost, invalid, what in _SENDERS),
    DtcDef(0xD11081, "intrusion", "own transmit ID received from another sender (spoofing / second TCU)",
           confirm_cycles=1, trigger="*"),
    DtcDef(0xD11181, "timing", "injected or flooded frames on an input ID (inter-arrival monitor)",
           warning=False, trigger="*"),
    DtcDef(0xD11288, "send_error", "CAN transmit errors (send() failing)", trigger=""),
    DtcDef(0x170064, "plaus_wheel_shaft", "wheel speed implausible vs output-shaft speed × ratio",
           confirm_cycles=1, trigger="ESC_WheelSpeeds"),
    DtcDef(0x170164, "plaus_motor_engine", "motor speed implausible vs engine speed (engine clutch closed)",
           confirm_cycles=1, trigger="MCU_Motor"),
    DtcDef(0x171077, "clutch1_tracking", "clutch 1 actuator does not follow its target", confirm_cycles=1,
           trigger="CAS_Clutch"),
    DtcDef(0x171177, "clutch2_tracking", "clutch 2 actuator does not follow its target", confirm_cycles=1,
           trigger="CAS_Clutch"),
    DtcDef(0x171071, "clutch1_stuck", "clutch 1 stuck (does not release / engage)", confirm_cycles=1,
           trigger="CAS_Clutch"),
    DtcDef(0x171171, "clutch2_stuck", "clutch 2 stuck (does not release / engage)", confirm_cycles=1,
           trigger="CAS_Clutch"),
    DtcDef(0x171096, "clutch1_reported", "clutch actuation system reports a clutch 1 fault", trigger="CAS_Clutch"),
    DtcDef(0x171196, "clutch2_reported", "clutch actuation system reports a clutch 2 fault", trigger="CAS_Clutch"),
    DtcDef(0x172047, "overrun", "10 ms cycle overran its deadline", warning=False),
    DtcDef(0x172146, "design_invalid", "controller design file invalid or unreadable", confirm_cycles=1),
    DtcDef(0x172244, "memory_lost", "fault memory lost (store corrupt or unreadable; kept aside as a backup)",
           confirm_cycles=1, warning=False),
    DtcDef(0x172348, "internal_error", "software fault inside the 10 ms cycle", confirm_cycles=1),
)
DTC_BY_CODE = {d.code: d for d in DTCS}
DTC_BY_KEY = {d.key: d for d in DTCS}
assert len(DTC_BY_CODE) == len(DTCS) and len(DTC_BY_KEY) == len(DTCS)

#: status bits the server supports (all eight of ISO 14229-1)
STATUS_AVAILABILITY_MASK = 0xFF
STATUS_BITS = ("testFailed", "testFailedThisOperationCycle", "pendingDTC", "confirmedDTC",
               "testNotCompletedSinceLastClear", "testFailedSinceLastClear",
               "testNotCompletedThisOperationCycle", "warningIndicatorRequested")
SHORT_STATUS = ("TF", "TFTOC", "PDTC", "CDTC", "TNCSLC", "TFSLC", "TNCTOC", "WIR")
