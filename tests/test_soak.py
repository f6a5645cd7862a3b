"""The 60 s soak (the 1 h one is ``benchmarks/bench_soak.py --duration 3600``).

Closed loop, cruise in 2nd, every plant frame lost with p = 1 % and swapped with its message's
next frame with p = 1 % (:mod:`tcu_bench.soak`):

* two processes (``tcu-service run`` + ``plant-emulator run`` + a passive ``can.logger``) over
  ``udp_multicast`` inside a private network namespace (skipped with the reason where one cannot
  be made): 0 false SAFE_STATEs, every frame accounted for in both directions (sender counters vs
  the logger vs the receiving program), the TCU saw no E2E error, RSS growth < 5 %;
* the same scenario in lockstep simulated time: the fault kinds' own per-message loss counters
  reconcile exactly with what the emulator sent and what the TCU received.

Every process is bounded in time and killed by its PID / process group (:mod:`tcu_bench.twoproc`,
:func:`tcu_bench.soak.run_two_process`).
"""

from __future__ import annotations

import json

import pytest

from tcu_bench import soak
from tcu_bench.netns import netns_unavailable_reason
from tcu_bench.rtprio import EMULATOR_RT_PRIORITY, TCU_RT_PRIORITY, rt_priority_unavailable_reason

DURATION_S = 60.0


@pytest.mark.netns
def test_soak_60s_two_processes_udp_multicast(tmp_path) -> None:
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    rt = {} if rt_priority_unavailable_reason() else {"tcu_rt_priority": TCU_RT_PRIORITY,
                                                      "emulator_rt_priority": EMULATOR_RT_PRIORITY}
    res = soak.run_two_process(soak.soak_args(DURATION_S, out=str(tmp_path), **rt))
    if "skipped" in res:
        pytest.skip(res["skipped"])
    (tmp_path / "soak.json").write_text(json.dumps(res, indent=2))
    print(json.dumps({k: res.get(k) for k in ("false_safe_states", "fault_rx_timeout_episodes", "plant_to_tcu",
                                              "tcu_to_plant", "rss", "tcu", "emulator_late_wakeups")}, indent=1))
    assert soak.failures(res) == [], json.dumps(res, indent=1)[:4000]
    # the run really was lossy, and lossy enough to invalidate messages (and not more)
    p = res["plant_to_tcu"]
    assert 0.5 * p["expected_lost_by_injection"] <= p["lost_by_injection"] <= 1.5 * p["expected_lost_by_injection"]
    assert res["fault_rx_timeout_episodes"] > 0
    assert res["emulator_end_s"] == pytest.approx(DURATION_S)


def test_soak_60s_lockstep_every_loss_accounted_for() -> None:
    a = soak.soak_args(DURATION_S)
    res = soak.run_lockstep(a)
    assert res["false_safe_states"] == 0, res["safe_reason"]
    assert res["unsafe_actuations"] == 0
    assert res["monitor_flags"] == {"timing": 0, "plausibility": 0, "actuator": 0}
    for name, acc in res["accounting"].items():
        assert acc["unaccounted"] == 0, (name, acc)  # produced = sent + lost by the injection
        assert acc["lost_injected"] > 0 and acc["swapped"] > 0, (name, acc)
    # everything sent reached the TCU's supervisor, except the frames produced after its last tick
    assert res["lost_between"] == res["produced_after_last_tcu_tick"]
    v = res["verdicts"]
    assert set(v) <= {"OK", "WRONG_SEQUENCE", "UNKNOWN_ID"}  # PLANT_Truth is not an RX message


def test_receive_model_1_percent_loss_and_reorder_trips_neither_rule() -> None:
    """Receive side alone, 2 simulated minutes of 1 % loss + 1 % reordering: INVALID episodes
    happen (the E2E_SM recovering), yet neither the 100 ms clock nor the 1 s not-VALID backstop
    trips, and the old clock (last VALID instant) would have."""
    from tcu_bench.soak import supervision_model

    new = supervision_model(2 / 60, 0.01, 0.01, clock="good_frame")
    assert new["invalid_episodes"] > 100
    assert new["would_be_safe_states"] == 0 and new["backstop_trips"] == 0
    assert new["max_stale_ms"] < 50 and new["max_not_valid_ms"] < 500
    old = supervision_model(2 / 60, 0.01, 0.01, clock="last_valid")
    assert old["would_be_safe_states"] > 0
