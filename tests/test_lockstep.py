"""The lockstep engine (tcu_bench.lockstep) and the frame exchange (hevcan.exchange)."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from hevcan.exchange import FrameExchange, VirtualBusExchange, open_exchange
from tcu_bench import lockstep as L
from tcu_bench.records import can_log_writer


def _msg(i: int, t: float = 0.0) -> can.Message:
    return can.Message(arbitration_id=0x100 + i, data=bytes([i] * 8), is_extended_id=False, timestamp=t)


@pytest.mark.parametrize("cls", [FrameExchange, VirtualBusExchange])
def test_exchange_broadcasts_to_the_other_ports_in_order(cls) -> None:
    seen = []

    class L_(can.Listener):
        def on_message_received(self, msg):
            seen.append(msg.arbitration_id)

    ex = cls([L_()])
    a, b, c = ex.port("a"), ex.port("b"), ex.port("c")
    try:
        a.send(_msg(1))
        b.send(_msg(2))
        a.send(_msg(3))
        assert [m.arbitration_id for m in a.drain()] == [0x102]  # never its own frames
        assert [m.arbitration_id for m in b.drain()] == [0x101, 0x103]
        assert [m.arbitration_id for m in c.drain()] == [0x101, 0x102, 0x103]
        assert c.drain() == []
        assert seen == [0x101, 0x102, 0x103]
    finally:
        ex.shutdown()


def test_open_exchange_rejects_an_unknown_transport() -> None:
    with pytest.raises(ValueError, match="inprocess"):
        open_exchange("udp")


def test_both_transports_give_byte_identical_can_logs(tmp_path) -> None:
    """The same run over the in-process exchange and over python-can virtual buses: the BLF files
    written by python-can's writer attached as a listener are identical byte for byte, and so are
    the KPIs and the trace."""
    results = {}
    for transport in ("inprocess", "virtual"):
        path = tmp_path / f"{transport}.blf"
        writer = can_log_writer(path)
        try:
            results[transport] = L.run_case("upshift_1_2", duration_s=1.0, transport=transport, listeners=[writer])
        finally:
            writer.stop()
    a, b = (tmp_path / "inprocess.blf").read_bytes(), (tmp_path / "virtual.blf").read_bytes()
    assert len(a) > 10_000 and a == b
    ra, rb = results["inprocess"], results["virtual"]
    assert len(ra.frames) > 1000
    assert [(f.timestamp, f.arbitration_id, f.data) for f in ra.frames] == \
        [(f.timestamp, f.arbitration_id, f.data) for f in rb.frames]
    timing = {"wall_time_s", "tcu_step_p99_ms", "tcu_step_max_ms"}
    assert {k: v for k, v in ra.kpis.items() if k not in timing} == {k: v for k, v in rb.kpis.items() if k not in timing}
    for c in ra.trace:
        np.testing.assert_array_equal(ra.trace[c], rb.trace[c])


def test_trace_recorder_equals_the_plant_trace_row_merged_with_the_tcu_values() -> None:
    """The column recorder gives, cell for cell, ``plant_emulator.service.trace_row`` of every
    millisecond updated with the TCU's values held since its last cycle."""
    from plant_emulator.emulator import Emulator
    from plant_emulator.service import trace_row

    scenario = L.load_scenario("upshift_1_2")
    rows: list[dict] = []

    class RowObserver(L.Observer):
        def __init__(self) -> None:
            self.tcu: dict = {}

        def on_tcu_cycle(self, engine, t_s, sent) -> None:
            out = engine.tcu.last_outputs
            self.tcu = dict(zip(L.TCU_COLUMNS, L.tcu_values(out)))

        def on_step(self, engine, k, t_s) -> None:
            row = trace_row(engine.emulator)
            row.update(self.tcu)
            rows.append(row)

    rec = L.TraceRecorder()
    engine = L.Lockstep(Emulator(scenario), L.make_tcu_node("hinf", 0.0), observers=[RowObserver(), rec])
    engine.run(900)  # through the start of the shift
    trace = rec.trace()
    assert trace.n_rows == len(rows) == 900
    for c in trace:
        want = [r.get(c) for r in rows]
        got = trace[c].tolist()
        for w, g in zip(want, got):
            if w is None or w == "":
                assert g == "" or (isinstance(g, float) and math.isnan(g)), c
            elif isinstance(w, str):
                assert g == w, c
            else:
                assert g == float(w) or (math.isnan(g) and math.isnan(w)), c
        if c in trace.int_columns:
            assert all(isinstance(w, int) for w in want if w not in (None, "")), c


def test_run_case_accepts_a_loaded_scenario_and_rejects_overrides_with_it() -> None:
    sc = L.load_scenario("upshift_1_2")
    res = L.run_case(sc, "pd", 0.3, duration_s=0.2)
    assert res.kpis["controller"] == "pd" and res.kpis["ff_error"] == 0.3
    assert res.trace.n_rows == 200 and res.sim_time_s == pytest.approx(0.2)
    with pytest.raises(ValueError, match="overrides"):
        L.run_case(sc, overrides=("seed=3",))


def test_plant_trace_values_are_the_truth_values_the_trace_needs() -> None:
    from plant_emulator.driveline import TRACE_TRUTH_FIELDS, TRUTH_FIELDS
    from plant_emulator.emulator import Emulator

    emu = Emulator(L.load_scenario("upshift_1_2"))
    for k in range(1200):
        emu.step(k / 1000)
        full = emu.plant.truth_values()
        assert emu.plant.trace_values() == tuple(full[TRUTH_FIELDS.index(f)] for f in TRACE_TRUTH_FIELDS)


def test_simulate_command_transports_write_byte_identical_logs(tmp_path) -> None:
    """``tcu-bench simulate --transport inprocess|virtual``: the same can.blf, trace.csv and KPIs."""
    import contextlib
    import io
    import json

    from tcu_bench import cli

    for transport in ("inprocess", "virtual"):
        with contextlib.redirect_stdout(io.StringIO()):
            assert cli.main(["simulate", "--transport", transport, "--out", str(tmp_path / transport)]) == 0
    a, b = tmp_path / "inprocess", tmp_path / "virtual"
    assert (a / "can.blf").read_bytes() == (b / "can.blf").read_bytes()
    assert (a / "trace.csv").read_bytes() == (b / "trace.csv").read_bytes()
    ka, kb = (json.loads((d / "kpis.json").read_text()) for d in (a, b))
    timing = {"wall_time_s", "tcu_step_p99_ms", "tcu_step_max_ms"}
    assert {k: v for k, v in ka.items() if k not in timing} == {k: v for k, v in kb.items() if k not in timing}


def test_fast_init_keeps_the_dataclass_contract() -> None:
    """Frozen snapshots built with hevcan.fastinit: same defaults, fresh default factories,
    still frozen, equal and hashable like the dataclass, ``replace`` works."""
    import dataclasses

    from hevcan.fastinit import fast_init
    from tcu_service.types import FaultFlags, TcuOutputs

    a, b = TcuOutputs(), TcuOutputs(current_gear=2)
    assert a.faults == FaultFlags() and a.faults is not TcuOutputs().faults
    assert dataclasses.replace(a, current_gear=2) == b and hash(dataclasses.replace(a, current_gear=2)) == hash(b)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.current_gear = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        TcuOutputs(no_such_field=1)  # type: ignore[call-arg]

    @dataclasses.dataclass(frozen=True)
    class WithPost:
        x: int = 0

        def __post_init__(self) -> None: ...

    with pytest.raises(TypeError, match="__post_init__"):
        fast_init(WithPost)
