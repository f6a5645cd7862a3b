"""Diagnostics, pure parts: fault memory status bits, debounce and ageing; the store (atomic
write, corrupt file); the UDS request handler (every positive service and NRC path, and 10⁵
random payloads) driven directly, without a bus."""

from __future__ import annotations

import json
import random
import time
from pathlib import Path

import pytest
from tcu_helpers import valid_inputs
from udsoncan import Response

from hevcan.diag import ids
from tcu_service.diag import store
from tcu_service.diag.hook import DiagHook
from tcu_service.diag.memory import AGEING_CYCLES, CDTC, CLEARED_STATUS, PDTC, TF, TFSLC, TFTOC, TNCSLC, TNCTOC, WIR, FaultMemory
from tcu_service.diag.server import Pending
from tcu_service.types import ShiftPhase, TcuOutputs

NRC = Response.Code
ESC_LOST = ids.DTC_BY_KEY["lost_esc"]


# ------------------------------------------------------------------------------ fault memory
def test_status_bits_follow_iso14229_through_debounce_cycles_and_clear() -> None:
    m = FaultMemory()
    m.start_operation_cycle()
    code = ESC_LOST.code
    assert m.status(code) == CLEARED_STATUS
    m.report("lost_esc", False)
    assert m.status(code) == 0  # tested, passed: no bit
    m.report("lost_esc", True, lambda d: {ids.DID_SNAP_SPEED: {"vehicle_speed_kmh": 21.0}})
    assert m.status(code) == TF | TFTOC | PDTC | TFSLC  # pending, not yet confirmed
    assert m.records[code].snapshot == {ids.DID_SNAP_SPEED: {"vehicle_speed_kmh": 21.0}}
    assert m.events == 1
    for _ in range(ESC_LOST.confirm_cycles - 2):
        m.report("lost_esc", True)
    assert not m.status(code) & CDTC
    m.report("lost_esc", True)
    assert m.status(code) & CDTC and m.status(code) & WIR
    m.report("lost_esc", False)
    assert m.status(code) == TFTOC | PDTC | CDTC | TFSLC | WIR
    assert m.events == 1  # one event: testFailed went 0 → 1 once
    # next operation cycle: failed last cycle → pending kept, this-cycle bits reset
    m.start_operation_cycle()
    assert m.status(code) == PDTC | CDTC | TFSLC | WIR | TNCTOC
    m.report("lost_esc", False)
    m.start_operation_cycle()  # a completed fault-free cycle: pending cleared
    assert m.status(code) & (PDTC | TFTOC) == 0 and m.status(code) & CDTC
    m.clear()
    assert m.status(code) == TNCSLC | TNCTOC and m.records[code].snapshot is None


def test_debounce_counter_counts_net_failed_cycles() -> None:
    m = FaultMemory()
    m.start_operation_cycle()
    for _ in range(200):  # alternate: the counter never climbs past 1
        m.report("lost_esc", True)
        m.report("lost_esc", False)
    assert not m.status(ESC_LOST.code) & CDTC


def test_ageing_after_40_fault_free_cycles_and_warning_healing() -> None:
    m = FaultMemory()
    m.start_operation_cycle()
    for _ in range(ESC_LOST.confirm_cycles):
        m.report("lost_esc", True, lambda d: {})
    code = ESC_LOST.code
    for n in range(1, AGEING_CYCLES + 1):  # cycle n: n − 1 completed fault-free cycles behind it
        m.start_operation_cycle()
        m.report("lost_esc", False)
        assert m.status(code) & CDTC, n
        assert bool(m.status(code) & WIR) == (n <= 3), n  # warning off after 3 fault-free cycles
    m.start_operation_cycle()  # the 40th completed fault-free cycle is evaluated here
    assert m.status(code) & (CDTC | PDTC | TFSLC | WIR) == 0
    assert m.records[code].snapshot is None


def test_a_failure_restarts_ageing_and_untested_cycles_do_not_age() -> None:
    m = FaultMemory()
    m.start_operation_cycle()
    for _ in range(ESC_LOST.confirm_cycles):
        m.report("lost_esc", True)
    code = ESC_LOST.code
    for _ in range(30):
        m.start_operation_cycle()
        m.report("lost_esc", False)
    m.start_operation_cycle()
    m.report("lost_esc", True)  # fails again: counter restarts
    for _ in range(AGEING_CYCLES + 5):
        m.start_operation_cycle()  # never tested: not completed → no ageing
    assert m.status(code) & CDTC
    assert m.records[code].ageing == 0


def test_memory_json_round_trip() -> None:
    m = FaultMemory()
    m.start_operation_cycle()
    m.report("intrusion", True, lambda d: {ids.DID_SNAP_GEAR: {"current_gear": 2, "target_gear": 3, "shift_phase": 3}})
    data = json.loads(json.dumps(m.to_json()))
    n = FaultMemory()
    n.load_json(data)
    assert {c: r.status for c, r in n.records.items()} == {c: r.status for c, r in m.records.items()}
    assert n.records[ids.DTC_BY_KEY["intrusion"].code].snapshot == m.records[ids.DTC_BY_KEY["intrusion"].code].snapshot
    with pytest.raises((ValueError, KeyError, TypeError)):
        n.load_json({"schema": 1, "operation_cycle": 1, "dtcs": {"C12187": {"status": 999}}})


# ------------------------------------------------------------------------------ store
def test_atomic_write_leaves_no_temporary_and_loads(tmp_path) -> None:
    path = tmp_path / "sub" / "dtc.json"
    store.write_atomic(path, b'{"schema": 1, "memory": {}}')
    assert path.read_bytes() == b'{"schema": 1, "memory": {}}'
    assert not list((tmp_path / "sub").glob("*.tmp"))
    assert store.load(path).data == {"schema": 1, "memory": {}}


@pytest.mark.parametrize("content", [b"{not json", b"", b"\xff\xfe", b'{"schema": 99, "memory": {}}', b"[1, 2]",
                                     b'{"schema": 1, "memory": {"schema": 1, "operation_cycle": -4, "dtcs": {}}}'])
def test_corrupt_store_is_kept_aside_logged_once_and_sets_memory_lost(tmp_path, content) -> None:
    import io

    path = tmp_path / "dtc.json"
    path.write_bytes(content)
    log = io.StringIO()
    hook = DiagHook(path, log=log)
    try:
        lines = log.getvalue().splitlines()
        assert len(lines) == 1 and "fault memory lost" in lines[0] and str(path) in lines[0]
        backups = list(tmp_path.glob("dtc.json.corrupt-*"))
        assert len(backups) == 1 and backups[0].read_bytes() == content
        hook.on_cycle(_FakeNode(), valid_inputs(), TcuOutputs(current_gear=1, target_gear=1), 0.0)
        lost = ids.DTC_BY_KEY["memory_lost"].code
        assert hook.memory.status(lost) & (TF | CDTC)
        others = [c for c, r in hook.memory.records.items() if c != lost and r.status & TFSLC]
        assert others == []  # otherwise empty
    finally:
        hook.close()
    again = DiagHook(path, log=io.StringIO())  # the new store is valid: loads, memory-lost stays stored
    try:
        assert again.memory.status(ids.DTC_BY_KEY["memory_lost"].code) & CDTC
        assert again.load_message == ""
    finally:
        again.close()


def test_writer_coalesces_and_flushes(tmp_path) -> None:
    writes: list[bytes] = []

    def slow(path: Path, data: bytes) -> None:
        time.sleep(0.05)
        writes.append(data)
        store.write_atomic(path, data)

    w = store.StoreWriter(tmp_path / "s.json", write=slow)
    for i in range(20):
        w.submit(i, {"memory": {"i": i}})
    assert w.flush(5.0)
    w.close()
    assert 1 <= len(writes) < 20  # coalesced
    assert json.loads(writes[-1])["memory"] == {"i": 19}
    assert w.written(19)


# ------------------------------------------------------------------------------ the handler
class _Monitor:
    def __init__(self) -> None:
        from types import SimpleNamespace

        self.debounce = SimpleNamespace(fault=False)
        self.fault = False


class _FakeNode:
    """What ``evaluate_tests`` reads from a node: the ladder counters and the monitors."""

    def __init__(self) -> None:
        from types import SimpleNamespace

        self.ladder = SimpleNamespace(intrusions=0, send_errors=0, consecutive_send_errors=0, cycle_overruns=0,
                                      _plausibility_fault=False)
        self.monitors = SimpleNamespace(wheel_shaft=_Monitor(), motor_engine=_Monitor(),
                                        tracking={1: _Monitor(), 2: _Monitor()}, stuck={1: _Monitor(), 2: _Monitor()})


@pytest.fixture
def hook(tmp_path):
    h = DiagHook(tmp_path / "dtc.json", vin="WVWZZZ1KZAW000001")
    standstill = valid_inputs(vehicle_speed_m_s=0.0, gear=1, shaft1_gear=0, shaft2_gear=0, target_gear=0,
                              engine_speed_rad_s=80.0, shaft1_speed_rad_s=0.0, shaft2_speed_rad_s=0.0)
    h.on_cycle(_FakeNode(), standstill, TcuOutputs(), 0.0)
    yield h
    h.close()


def ask(h: DiagHook, *payload: int, t: float = 1.0, functional: bool = False):
    r = h.server.handle(bytes(payload), t, functional)
    if isinstance(r, Pending):
        deadline = time.monotonic() + 5
        while not r.ready():
            assert time.monotonic() < deadline
            time.sleep(0.002)
        return r.response
    return r


def unlock(h: DiagHook, t: float = 1.0) -> None:
    assert ask(h, 0x10, 0x03, t=t)[:2] == b"\x50\x03"
    seed = ask(h, 0x27, 0x01, t=t)[2:]
    assert ask(h, 0x27, 0x02, *ids.security_key(seed, ids.DEFAULT_SECRET), t=t) == b"\x67\x02"


def nrc(sid: int, code: int) -> bytes:
    return bytes((0x7F, sid, code))


def test_positive_services(hook) -> None:
    r = ask(hook, 0x10, 0x01)
    assert r == bytes((0x50, 0x01, 0x00, 0x32, 0x01, 0xF4))  # P2 50 ms, P2* 5000 ms
    assert ask(hook, 0x3E, 0x00) == b"\x7E\x00"
    assert ask(hook, 0x3E, 0x80) is None  # suppressPosRspMsgIndicationBit
    r = ask(hook, 0x22, 0xF1, 0x90, 0xF1, 0x87)
    assert r[:3] == b"\x62\xF1\x90" and r[3:20] == b"WVWZZZ1KZAW000001" and r[20:22] == b"\xF1\x87"
    assert ask(hook, 0x22, 0xF1, 0x89)[3:].decode().strip() == hook.version
    for did in ids.READABLE_DIDS:
        r = ask(hook, 0x22, did >> 8, did & 0xFF)
        assert r[0] == 0x62 and len(r) == 3 + len(ids.DID_CODECS[did])
    assert ask(hook, 0x19, 0x01, 0xFF)[:4] == bytes((0x59, 0x01, 0xFF, 0x01))
    assert ask(hook, 0x19, 0x02, 0x08) == b"\x59\x02\xFF"  # nothing confirmed
    sup = ask(hook, 0x19, 0x0A)
    assert len(sup) == 3 + 4 * len(ids.DTCS)
    code = ESC_LOST.code
    assert ask(hook, 0x19, 0x04, code >> 16, (code >> 8) & 0xFF, code & 0xFF, 0x01)[:5] == bytes(
        (0x59, 0x04, code >> 16, (code >> 8) & 0xFF, code & 0xFF))
    assert ask(hook, 0x14, 0xFF, 0xFF, 0xFF) == b"\x54"
    unlock(hook)
    assert ask(hook, 0x2E, 0xF1, 0x90, *b"1HGCM82633A004352") == b"\x6E\xF1\x90"
    assert hook.vin == "1HGCM82633A004352"
    assert ask(hook, 0x31, 0x01, 0x02, 0x01, 0x01) == b"\x71\x01\x02\x01\x00"
    r = ask(hook, 0x31, 0x03, 0x02, 0x01)
    assert r[:4] == b"\x71\x03\x02\x01" and ids.ClutchTestResult.decode(r[4:]).status == ids.RoutineStatus.RUNNING
    assert ask(hook, 0x31, 0x02, 0x02, 0x01)[:4] == b"\x71\x02\x02\x01"


def test_every_nrc_path(hook) -> None:
    assert ask(hook, 0x11, 0x01) == nrc(0x11, NRC.ServiceNotSupported)
    assert ask(hook, 0x85, 0x02) == nrc(0x85, NRC.ServiceNotSupported)
    assert ask(hook, 0x10, 0x02) == nrc(0x10, NRC.SubFunctionNotSupported)  # programming session
    assert ask(hook, 0x3E, 0x01) == nrc(0x3E, NRC.SubFunctionNotSupported)
    assert ask(hook, 0x19, 0x42) == nrc(0x19, NRC.SubFunctionNotSupported)
    assert ask(hook, 0x10) == nrc(0x10, NRC.IncorrectMessageLengthOrInvalidFormat)
    assert ask(hook, 0x22, 0xF1) == nrc(0x22, NRC.IncorrectMessageLengthOrInvalidFormat)
    assert ask(hook, 0x19, 0x02) == nrc(0x19, NRC.IncorrectMessageLengthOrInvalidFormat)
    assert ask(hook, 0x14, 0xFF, 0xFF) == nrc(0x14, NRC.IncorrectMessageLengthOrInvalidFormat)
    assert ask(hook, 0x22, 0x12, 0x34) == nrc(0x22, NRC.RequestOutOfRange)
    assert ask(hook, 0x19, 0x04, 0x12, 0x34, 0x56, 0x01) == nrc(0x19, NRC.RequestOutOfRange)
    assert ask(hook, 0x14, 0x00, 0x01, 0x00) == nrc(0x14, NRC.RequestOutOfRange)
    # session-bound services in the default session
    assert ask(hook, 0x27, 0x01) == nrc(0x27, NRC.ServiceNotSupportedInActiveSession)
    assert ask(hook, 0x2E, 0xF1, 0x90, *b"1HGCM82633A004352") == nrc(0x2E, NRC.ServiceNotSupportedInActiveSession)
    assert ask(hook, 0x31, 0x01, 0x02, 0x01, 0x01) == nrc(0x31, NRC.SubFunctionNotSupportedInActiveSession)
    assert ask(hook, 0x31, 0x03, 0x02, 0x01) == nrc(0x31, NRC.RequestSequenceError)  # never run
    ask(hook, 0x10, 0x03)
    # locked
    assert ask(hook, 0x2E, 0xF1, 0x90, *b"1HGCM82633A004352") == nrc(0x2E, NRC.SecurityAccessDenied)
    assert ask(hook, 0x31, 0x01, 0x02, 0x01, 0x01) == nrc(0x31, NRC.SecurityAccessDenied)
    assert ask(hook, 0x27, 0x02, 1, 2, 3, 4) == nrc(0x27, NRC.RequestSequenceError)  # no seed asked
    assert ask(hook, 0x27, 0x05) == nrc(0x27, NRC.SubFunctionNotSupported)
    unlock(hook)
    assert ask(hook, 0x2E, 0xF1, 0x87, *b"X" * 16) == nrc(0x2E, NRC.RequestOutOfRange)  # read-only
    assert ask(hook, 0x2E, 0xF1, 0x90, *b"1HGCM82633A00435") == nrc(0x2E, NRC.IncorrectMessageLengthOrInvalidFormat)
    assert ask(hook, 0x2E, 0xF1, 0x90, *b"1HGCM82633A00435O") == nrc(0x2E, NRC.RequestOutOfRange)  # 'O'
    assert ask(hook, 0x31, 0x01, 0x02, 0x02, 0x01) == nrc(0x31, NRC.RequestOutOfRange)  # unknown RID
    assert ask(hook, 0x31, 0x01, 0x02, 0x01, 0x03) == nrc(0x31, NRC.RequestOutOfRange)  # clutch 3
    assert ask(hook, 0x31, 0x04, 0x02, 0x01) == nrc(0x31, NRC.SubFunctionNotSupported)
    assert ask(hook, 0x31, 0x02, 0x02, 0x01) == nrc(0x31, NRC.RequestSequenceError)  # not running
    # conditions: moving, or a gear engaged
    node = _FakeNode()
    hook.on_cycle(node, valid_inputs(), TcuOutputs(current_gear=1, target_gear=1), 1.0)  # 21 km/h in 1st
    assert ask(hook, 0x31, 0x01, 0x02, 0x01, 0x01) == nrc(0x31, NRC.ConditionsNotCorrect)
    hook.on_cycle(node, valid_inputs(vehicle_speed_m_s=0.0), TcuOutputs(current_gear=1), 1.01)  # standstill, in gear
    assert ask(hook, 0x31, 0x01, 0x02, 0x01, 0x01) == nrc(0x31, NRC.ConditionsNotCorrect)
    hook.on_cycle(node, valid_inputs(vehicle_speed_m_s=0.0, shaft1_gear=0, shaft2_gear=0),
                  TcuOutputs(phase=ShiftPhase.SAFE_STATE), 1.02)
    assert ask(hook, 0x31, 0x01, 0x02, 0x01, 0x01) == nrc(0x31, NRC.ConditionsNotCorrect)


def test_functional_requests_suppress_the_not_supported_nrcs(hook) -> None:
    assert ask(hook, 0x3E, 0x00, functional=True) == b"\x7E\x00"
    assert ask(hook, 0x85, 0x01, functional=True) is None  # 0x11 suppressed
    assert ask(hook, 0x22, 0x12, 0x34, functional=True) is None  # 0x31 suppressed
    assert ask(hook, 0x10, functional=True) == nrc(0x10, NRC.IncorrectMessageLengthOrInvalidFormat)


def test_s3_timeout_returns_to_default_and_relocks(hook) -> None:
    unlock(hook, t=1.0)
    hook.server.tick(1.0 + ids.S3_TIMEOUT_S - 0.1)
    assert hook.server.session == ids.EXTENDED_SESSION and hook.server.unlocked
    assert ask(hook, 0x3E, 0x80, t=1.0 + ids.S3_TIMEOUT_S - 0.1) is None  # tester present keeps it
    hook.server.tick(1.0 + 2 * ids.S3_TIMEOUT_S - 0.2)
    assert hook.server.session == ids.EXTENDED_SESSION
    hook.server.tick(1.0 + 2 * ids.S3_TIMEOUT_S)
    assert hook.server.session == ids.DEFAULT_SESSION and not hook.server.unlocked


def test_wrong_keys_count_lock_out_and_the_counter_survives_a_restart(tmp_path) -> None:
    path = tmp_path / "dtc.json"
    h = DiagHook(path)
    try:
        ask(h, 0x10, 0x03)
        for expected in (NRC.InvalidKey, NRC.InvalidKey, NRC.ExceedNumberOfAttempts):
            ask(h, 0x27, 0x01)
            assert ask(h, 0x27, 0x02, 0, 0, 0, 0) == nrc(0x27, expected)
        for k in range(1, 4):  # tester present keeps the session (S3 5 s)
            ask(h, 0x3E, 0x80, t=1.0 + 3 * k)
        assert ask(h, 0x27, 0x01, t=1.0 + ids.SECURITY_DELAY_S - 0.5) == nrc(0x27, NRC.RequiredTimeDelayNotExpired)
        seed = ask(h, 0x27, 0x01, t=1.0 + ids.SECURITY_DELAY_S + 0.1)[2:]  # delay over: one more attempt
        assert len(seed) == 4
        h.writer.flush()
    finally:
        h.close()
    assert json.loads(path.read_text())["security_attempts"] == ids.MAX_KEY_ATTEMPTS
    h2 = DiagHook(path)  # restart: the delay runs again from power-up, the attempts are not restored
    try:
        ask(h2, 0x10, 0x03, t=0.5)
        assert ask(h2, 0x27, 0x01, t=1.0) == nrc(0x27, NRC.RequiredTimeDelayNotExpired)
        for k in range(1, 4):
            ask(h2, 0x3E, 0x80, t=0.5 + 3 * k)
        seed = ask(h2, 0x27, 0x01, t=0.5 + ids.SECURITY_DELAY_S + 0.1)[2:]
        assert ask(h2, 0x27, 0x02, 9, 9, 9, 9, t=11.0) == nrc(0x27, NRC.ExceedNumberOfAttempts)  # no fresh 3
        for k in range(1, 4):
            ask(h2, 0x3E, 0x80, t=11.0 + 3 * k)
        seed = ask(h2, 0x27, 0x01, t=22.0)[2:]
        assert ask(h2, 0x27, 0x02, *ids.security_key(seed, ids.DEFAULT_SECRET), t=22.0) == b"\x67\x02"
        h2.writer.flush()
    finally:
        h2.close()
    assert json.loads(path.read_text())["security_attempts"] == 0


def test_clear_waits_for_the_store_and_is_pending_meanwhile(tmp_path) -> None:
    def slow(path: Path, data: bytes) -> None:
        time.sleep(0.2)
        store.write_atomic(path, data)

    h = DiagHook(tmp_path / "dtc.json", write=slow)
    try:
        r = h.server.handle(b"\x14\xFF\xFF\xFF", 1.0)
        assert isinstance(r, Pending) and not r.ready()
        deadline = time.monotonic() + 5
        while not r.ready():
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert r.response == b"\x54"
    finally:
        h.close()


# the NRCs each service may answer (docs/DIAGNOSTICS.md table)
ALLOWED = {
    0x10: {0x12, 0x13}, 0x3E: {0x12, 0x13}, 0x22: {0x13, 0x31, 0x14}, 0x19: {0x12, 0x13, 0x31},
    0x14: {0x13, 0x31}, 0x27: {0x7F, 0x12, 0x13, 0x24, 0x35, 0x36, 0x37},
    0x2E: {0x7F, 0x13, 0x31, 0x33}, 0x31: {0x7E, 0x12, 0x13, 0x22, 0x24, 0x31, 0x33},
}


def _check_reply(req: bytes, r, functional: bool) -> None:
    if r is None:
        return
    if isinstance(r, Pending):
        r = r.response
    sid = req[0]
    if r[0] == 0x7F:
        assert len(r) == 3 and r[1] == sid
        if sid not in ALLOWED:
            assert r[2] == NRC.ServiceNotSupported and not functional
        else:
            assert r[2] in ALLOWED[sid], (req.hex(), r.hex())
    else:
        assert r[0] == sid + 0x40, (req.hex(), r.hex())


def test_100k_random_payloads_never_raise_and_get_correct_nrcs(hook) -> None:
    rng = random.Random(1234)
    sids = list(ALLOWED) + [0x11, 0x28, 0x85, 0x00, 0xFF, 0x3F]
    t = 1.0
    for _ in range(100_000):
        n = rng.choice((1, 2, 3, 4, 5, 6, 7, 8, 20, rng.randint(1, 64)))
        sid = rng.choice(sids) if rng.random() < 0.9 else rng.randint(0, 255)
        if sid == 0x14 and rng.random() < 0.99:
            continue  # keep the store writer idle (clear is tested above)
        req = bytes((sid,)) + bytes(rng.getrandbits(8) for _ in range(n - 1))
        functional = rng.random() < 0.1
        t += 0.001
        _check_reply(req, hook.server.handle(req, t, functional), functional)
    assert hook.server.requests > 90_000


def test_first_dtc_events_do_no_start_up_work_inside_a_tick(monkeypatch, tmp_path) -> None:
    """The first failures of every lost-communication DTC (a TCU alone on the bus, 1 s after start)
    build their freeze frames from what the hook prepared at start: no DBC load in the 10 ms tick
    (it took ≈70 ms per message, 0.2–0.4 s in one cycle, and overran into a false intrusion)."""
    import hevcan.codec
    from tcu_service.diag.hook import DiagHook
    from tcu_service.node import TcuNode

    hook = DiagHook(tmp_path / "dtc.json", vin="")
    node = TcuNode(controller="hinf", ff_error=0.0, diag=hook)

    def no_dbc_load(*a, **k):
        raise AssertionError("the DBC was loaded inside a tick")

    monkeypatch.setattr(hevcan.codec, "load_database", no_dbc_load)
    try:
        for k in range(150):
            node.step(k * 0.01)
        assert any(r.status & 0x01 for r in hook.memory.records.values())  # some DTC did fail
    finally:
        hook.close()


def test_hook_uses_the_node_codec_without_loading_the_dbc_again(tmp_path, monkeypatch) -> None:
    """Given the node's codec the hook takes its ISO-TP IDs and DTC trigger frames from it (one DBC
    load at start-up), and they are the ones it finds on its own."""
    import io

    import hevcan.codec as codec_mod
    from hevcan.codec import CanCodec

    own = DiagHook(tmp_path / "a.json", log=io.StringIO())
    codec = CanCodec()

    def no_load(*a, **kw):
        raise AssertionError("the DBC was loaded again")

    monkeypatch.setattr(codec_mod, "load_database", no_load)
    shared = DiagHook(tmp_path / "b.json", log=io.StringIO(), codec=codec)
    assert shared.isotp_config == own.isotp_config
    assert shared._trigger_ids == own._trigger_ids and shared._trigger_ids
    with pytest.raises(AssertionError, match="loaded again"):
        DiagHook(tmp_path / "c.json", log=io.StringIO())
