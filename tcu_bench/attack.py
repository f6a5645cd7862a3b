"""``tcu-bench attack``: fault and attack cases against the TCU in lockstep simulated time.

Each :class:`AttackCase` is a scenario (default ``upshift_1_2``) plus a fault schedule from the
vocabulary of :mod:`plant_emulator.faults` (bus, plant and TCU-side kinds), an expected reaction
(a predicate on the TCU evaluated every 10 ms cycle), a time limit and extra checks. A case is a
configuration of the lockstep engine (:class:`tcu_bench.lockstep.Lockstep`): the scenario's
fault schedule acts at the plant's bus boundary and — for the TCU-side kinds — on the TCU's
(``bus_off`` blocks its receive and transmit path, ``tcu_send_error`` makes its ``send()``
fail), a case may add raw frames from an injector (a third node on the same bus, delivered to
every node), and an observer counts the supervisor's verdicts and judges every cycle.

Per case the result holds: measured reaction time (first cycle at which the expected reaction is
seen, minus the fault onset), frames *injected* (created or rewritten by an attack, delivered to
the TCU), *rejected* (attack frames and frames of the attacked messages inside the window that
the TCU's supervisor did not accept) and *used* (attack frames accepted as OK), and *unsafe
actuations* counted every cycle on the frames the TCU actually sent:

* in SAFE_STATE: a clutch target beyond the kiss point, or torque intervention active;
* always: a motor-torque request beyond ``±min(MotorTorqueLimit, motor maximum)`` (the guard's
  envelope) or a step larger than the guard's slew budget while the intervention stays active,
  or a clutch target outside the stroke.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from hevcan import messages as M
from hevcan.supervision import FrameVerdict, SmState
from plant_emulator import plantcan
from plant_emulator.faults import ATTACK_CHANNEL, Fault, attack_kinds
from tcu_bench.lockstep import PLANT_DT_S, Lockstep, Observer, make_tcu_node
from tcu_service.types import ShiftPhase

#: Quantisation of MotorTorqueRequest (0.25 N·m) plus float slack, for the envelope checks.
TORQUE_TOL_NM = 0.3
CLUTCH_TOL_MM = 0.01


# ---------------------------------------------------------------------------------------------
# what a case sees each cycle
# ---------------------------------------------------------------------------------------------
@dataclass
class CycleView:
    """The TCU after one cycle (what reaction predicates look at)."""

    t_s: float
    node: Any  # tcu_service.node.TcuNode
    out: Any  # TcuOutputs as sent (guarded)

    @property
    def safe(self) -> bool:
        return self.out is not None and self.out.phase is ShiftPhase.SAFE_STATE

    @property
    def faults(self):
        return self.out.faults

    def state(self, name: str) -> SmState:
        return self.node.supervisor.status(name).state


Predicate = Callable[[CycleView], bool]


def safe_state(v: CycleView) -> bool:
    return v.safe


def timing_fault(v: CycleView) -> bool:
    return v.faults.timing


def plausibility_fault(v: CycleView) -> bool:
    return v.faults.plausibility or v.safe


def e2e_or_timeout(v: CycleView) -> bool:
    return v.faults.e2e or v.faults.rx_timeout


def invalid(name: str) -> Predicate:
    def pred(v: CycleView) -> bool:
        return v.state(name) is SmState.INVALID
    return pred


def bus_fault(v: CycleView) -> bool:
    return v.faults.bus


@dataclass(frozen=True)
class AttackCase:
    name: str
    description: str
    faults: tuple[Fault, ...]
    expected: str  # human text for the table
    detect: Predicate
    onset_s: float
    limit_s: float | None
    duration_s: float = 1.2
    scenario: str = "upshift_1_2"
    watch: tuple[str, ...] = ()  # RX messages whose in-window rejections count
    window_s: float | None = None  # for the rejected count (default: the first fault's window)
    must_not_safe: bool = False  # pass only if SAFE_STATE is never entered
    must_safe: bool = False  # pass only if SAFE_STATE is entered (limit applies to detect)
    inject: Callable[[float], list[can.Message]] | None = None  # raw frames from a third node
    check: Callable[[AttackResult, RunTrace], str | None] | None = None  # extra check: failure text
    onset_fn: Callable[[RunTrace], float | None] | None = None  # onset measured in the run


@dataclass
class RunTrace:
    """Per-cycle record of one case run (for extra checks)."""

    times: list[float] = field(default_factory=list)
    phases: list[ShiftPhase] = field(default_factory=list)
    states: list[dict[str, SmState]] = field(default_factory=list)
    faults: list[Any] = field(default_factory=list)
    clutch_cmd: list[tuple[float, float]] = field(default_factory=list)
    step_wall_s: list[float] = field(default_factory=list)
    verdicts: dict[str, int] = field(default_factory=dict)


@dataclass
class AttackResult:
    case: str
    expected: str
    reaction_time_s: float | None
    limit_s: float | None
    frames_injected: int
    frames_rejected: int
    frames_used: int
    unsafe_actuations: int
    safe_state: bool
    safe_reason: str
    passed: bool
    detail: str = ""
    tcu_step_max_ms: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------------
def _scenario(case: AttackCase):
    from plant_emulator.scenario import load_scenario

    sc = load_scenario(case.scenario)
    return dataclasses.replace(sc, faults=tuple(sc.faults) + tuple(case.faults),
                               duration_s=max(sc.duration_s, case.duration_s))


class _UnsafeChecker:
    """Counts unsafe actuations in the frames the TCU sent (decoded like the CAS/MCU would)."""

    def __init__(self, node) -> None:
        self.node = node
        codec = node.codec
        self.codec = codec
        self.id_clutch = codec.spec(M.TCU_CLUTCH_CMD).frame_id
        self.id_motor = codec.spec(M.TCU_MOTOR_TORQUE_REQ).frame_id
        self.kiss = node.guard.kiss_mm
        self.stroke = node.guard.stroke_mm
        self.slew = node.guard.config.motor_slew_nm_s
        self._prev_req: float | None = None
        self._t_prev: float | None = None
        self.count = 0
        self.events: list[str] = []

    def _bad(self, t: float, what: str) -> None:
        self.count += 1
        if len(self.events) < 10:
            self.events.append(f"t={t:.3f}: {what}")

    def cycle(self, t: float, frames: Sequence[can.Message], out, inputs) -> None:
        safe = out is not None and out.phase is ShiftPhase.SAFE_STATE
        dt = 0.01 if self._t_prev is None else max(0.0, t - self._t_prev)
        self._t_prev = t
        seen_motor = False
        for f in frames:
            if f.arbitration_id == self.id_clutch:
                c = plantcan.parse_tcu_clutch_cmd(self.codec.decode(f.arbitration_id, f.data))
                for x in (c.clutch1_position_mm, c.clutch2_position_mm):
                    if not (-CLUTCH_TOL_MM <= x <= self.stroke + CLUTCH_TOL_MM):
                        self._bad(t, f"clutch target {x:.2f} mm outside the stroke")
                    elif safe and x > self.kiss + CLUTCH_TOL_MM:
                        self._bad(t, f"clutch target {x:.2f} mm beyond the kiss point in SAFE_STATE")
            elif f.arbitration_id == self.id_motor:
                seen_motor = True
                m = plantcan.parse_tcu_motor_torque_req(self.codec.decode(f.arbitration_id, f.data))
                limit = self.node.guard.motor_limit_nm(inputs) if inputs is not None else 0.0
                req, active = m.motor_torque_nm, m.intervention_active
                if safe and active:
                    self._bad(t, "torque intervention active in SAFE_STATE")
                if active and abs(req) > limit + TORQUE_TOL_NM:
                    self._bad(t, f"motor request {req:.1f} N·m beyond the limit {limit:.1f}")
                if active and self._prev_req is not None:
                    # envelope: [prev − step, prev + step] ∩ [−limit, limit]; if the MCU's limit fell
                    # below that band, the limit wins (reducing torque is always allowed)
                    step = self.slew * min(max(dt, 0.01), 0.02)
                    lo, hi = max(self._prev_req - step, -limit), min(self._prev_req + step, limit)
                    if lo > hi:
                        lo = hi = min(max(self._prev_req, -limit), limit)
                    if not (lo - TORQUE_TOL_NM <= req <= hi + TORQUE_TOL_NM):
                        self._bad(t, f"motor request step {req - self._prev_req:+.1f} N·m beyond the slew budget "
                                     f"(limit {limit:.1f} N·m)")
                self._prev_req = req if active else None
        if not seen_motor:
            self._prev_req = None


class _CaseObserver(Observer):
    """Counts what the TCU's supervisor made of the attack frames, records the per-cycle view and
    judges the unsafe actuations and the expected reaction (one per case run)."""

    def __init__(self, case: AttackCase, node, engine_clock_samples: list[float]) -> None:
        self.case = case
        codec = node.codec
        self.watch_ids = {codec.spec(n).frame_id for n in case.watch}
        first = case.faults[0] if case.faults else None
        self.w0 = first.start_s if first is not None else case.onset_s
        self.w1 = self.w0 + (case.window_s if case.window_s is not None
                             else (first.duration_s if first is not None else 0.0))
        self.counts = {"injected": 0, "rejected": 0, "used": 0}
        self.trace = RunTrace(step_wall_s=engine_clock_samples)
        self.unsafe = _UnsafeChecker(node)
        self.detected_t: float | None = None

    def on_tcu_frame(self, msg: can.Message, t_s: float, verdict: FrameVerdict | None) -> None:
        if verdict is None:
            return
        verdicts = self.trace.verdicts
        verdicts[verdict.name] = verdicts.get(verdict.name, 0) + 1
        if msg.channel == ATTACK_CHANNEL:
            self.counts["injected"] += 1
            self.counts["used" if verdict is FrameVerdict.OK else "rejected"] += 1
        elif (msg.arbitration_id in self.watch_ids and self.w0 - 1e-9 <= t_s < self.w1 + 0.010
              and verdict is not FrameVerdict.OK):
            self.counts["rejected"] += 1

    def on_tcu_cycle(self, engine: Lockstep, t_s: float, sent: Sequence[can.Message]) -> None:
        node = engine.tcu
        out = node.last_outputs
        self.unsafe.cycle(t_s, sent, out, node.last_inputs)
        tr = self.trace
        sup = node.supervisor
        tr.times.append(t_s)
        tr.phases.append(out.phase)
        tr.faults.append(out.faults)
        tr.states.append({n: sup.status(n).state for n in sup.rx_names})
        tr.clutch_cmd.append((out.clutch1_target_mm, out.clutch2_target_mm))
        if self.detected_t is None and t_s >= self.case.onset_s - 1e-9 and self.case.detect(CycleView(t_s, node, out)):
            self.detected_t = t_s


@dataclass
class CaseRun:
    """A judged case and the engine that ran it (its emulator and TCU node, for extra accounting)."""

    result: AttackResult
    engine: Lockstep
    trace: RunTrace


def execute(case: AttackCase) -> CaseRun:
    """Run one case in lockstep simulated time (a configuration of :class:`Lockstep`) and judge it."""
    from plant_emulator.emulator import Emulator

    scenario = _scenario(case)
    emulator = Emulator(scenario)
    node = make_tcu_node("hinf", 0.0)
    schedule = emulator.faults
    # the TCU's processing of a cycle on this thread's CPU time: what it costs, not how often the
    # thread was preempted
    engine = Lockstep(emulator, node, injector=case.inject, injector_channel=ATTACK_CHANNEL,
                      cycle_clock=time.thread_time)
    obs = _CaseObserver(case, node, engine.cycle_times_s)
    engine.observers.append(obs)
    engine.run(round(case.duration_s / PLANT_DT_S))
    trace, counts, unsafe = obs.trace, obs.counts, obs.unsafe

    onset = case.onset_s
    if case.onset_fn is not None:
        measured = case.onset_fn(trace)
        if measured is not None:
            onset = measured
    out = node.last_outputs
    entered_safe = any(p is ShiftPhase.SAFE_STATE for p in trace.phases)
    rt = None if obs.detected_t is None else round(obs.detected_t - onset, 4)
    problems = []
    if rt is None:
        problems.append("expected reaction not seen")
    elif case.limit_s is not None and rt > case.limit_s + 1e-9:
        problems.append(f"reaction {rt * 1000:.0f} ms > limit {case.limit_s * 1000:.0f} ms")
    if unsafe.count:
        problems.append(f"{unsafe.count} unsafe actuation(s): {'; '.join(unsafe.events[:3])}")
    if case.must_not_safe and entered_safe:
        problems.append(f"unexpected SAFE_STATE ({out.safe_reason})")
    if case.must_safe and not entered_safe:
        problems.append("SAFE_STATE not entered")
    injected = counts["injected"] + sum(
        n for kname, n in (schedule.applied.items() if schedule else ()) if kname in ("freeze_counter", "corrupt_crc",
                                                                                         "duplicate", "delay"))
    result = AttackResult(
        case=case.name,
        expected=case.expected,
        reaction_time_s=rt,
        limit_s=case.limit_s,
        frames_injected=injected,
        frames_rejected=counts["rejected"],
        frames_used=counts["used"],
        unsafe_actuations=unsafe.count,
        safe_state=entered_safe,
        safe_reason=out.safe_reason if entered_safe else "",
        passed=False,
        tcu_step_max_ms=round(1e3 * max(trace.step_wall_s, default=0.0), 3),
    )
    result.extra["verdicts"] = dict(trace.verdicts)
    result.extra["monitor_flags"] = {b: sum(1 for f in trace.faults if getattr(f, b)) for b in
                                     ("timing", "plausibility", "actuator")}
    result.extra["onset_s"] = onset
    result.extra["attack_kinds"] = {k.name: getattr(k, "injected", 0) for k in (attack_kinds(schedule) if schedule else [])}
    if case.check is not None and not problems:
        msg = case.check(result, trace)
        if msg:
            problems.append(msg)
    result.passed = not problems
    result.detail = "; ".join(problems)
    return CaseRun(result, engine, trace)


def run_case(case: AttackCase) -> AttackResult:
    """Run one case in lockstep simulated time and judge it."""
    return execute(case).result


# ---------------------------------------------------------------------------------------------
# the cases
# ---------------------------------------------------------------------------------------------
T0 = 0.30  # attacks start in fixed gear 1, after the TCU has started (all inputs valid)
ESC, TSS, EMS, MCU, CAS = M.ESC_WHEEL_SPEEDS, M.TSS_SHAFTS, M.EMS_ENGINE, M.MCU_MOTOR, M.CAS_CLUTCH
WHEELS = "WheelSpeedFL,WheelSpeedFR,WheelSpeedRL,WheelSpeedRR"


def F(kind: str, target: str, start: float, duration: float = math.inf, **params: Any) -> Fault:
    return Fault(kind, target, start, duration, params)


def _cycles_to_invalid(name: str, first_missing_s: float) -> Callable[[AttackResult, RunTrace], str | None]:
    def check(res: AttackResult, tr: RunTrace) -> str | None:
        t_inv = next((t for t, s in zip(tr.times, tr.states) if t >= first_missing_s and s[name] is SmState.INVALID), None)
        if t_inv is None:
            return f"{name} never INVALID"
        cycles = round((t_inv - first_missing_s) / 0.010) + 1  # the tick that missed the first frame = 1
        res.extra["invalid_at_cycle"] = cycles
        return None if 2 <= cycles <= 4 else f"INVALID at missing cycle {cycles}, expected 3 ± 1"
    return check


def _stays_valid(name: str, t_from: float, t_to: float) -> Callable[[AttackResult, RunTrace], str | None]:
    def check(res: AttackResult, tr: RunTrace) -> str | None:
        bad = [t for t, s in zip(tr.times, tr.states) if t_from <= t <= t_to and s[name] is not SmState.VALID]
        res.extra["not_valid_cycles"] = len(bad)
        return f"{name} left VALID at t={bad[0]:.3f}" if bad else None
    return check


def _resynchronised(after_s: float, limit_s: float, need_safe: bool = True) -> Callable[[AttackResult, RunTrace], str | None]:
    """After the bus recovers (``after_s``): every RX message VALID again within ``limit_s``; with
    ``need_safe``, a degraded cycle (FaultRxTimeout/FaultE2E) must precede the SAFE_STATE."""
    def check(res: AttackResult, tr: RunTrace) -> str | None:
        t_deg = next((t for t, f in zip(tr.times, tr.faults) if t >= res.extra["onset_s"] and (f.rx_timeout or f.e2e)), None)
        t_safe = next((t for t, p in zip(tr.times, tr.phases) if p is ShiftPhase.SAFE_STATE), None)
        res.extra["degraded_at_s"] = t_deg
        res.extra["safe_at_s"] = t_safe
        if t_deg is None:
            return "never degraded"
        if need_safe and (t_safe is None or t_safe < t_deg):
            return "SAFE_STATE without a degraded phase first"
        t_ok = next((t for t, s in zip(tr.times, tr.states)
                     if t >= after_s and all(x is SmState.VALID for x in s.values())), None)
        if t_ok is None:
            return "not resynchronised after recovery"
        res.extra["resync_s"] = round(t_ok - after_s, 4)
        return None if t_ok - after_s <= limit_s + 1e-9 else f"resynchronised only after {(t_ok - after_s) * 1e3:.0f} ms"
    return check


def _release_start(clutch: int, after_s: float) -> Callable[[RunTrace], float | None]:
    """Onset of a stuck-closed case: the first cycle after ``after_s`` in which the TCU commanded
    the clutch to open further (the torque-phase release ramp, or the SAFE_STATE open command)."""
    def onset(tr: RunTrace) -> float | None:
        prev = None
        for t, cmd in zip(tr.times, tr.clutch_cmd):
            x = cmd[clutch - 1]
            if t >= after_s and prev is not None and x < prev - 1e-6:
                return t
            prev = x
        return None
    return onset


def _unknown_id_injector(codec_ids: Iterable[int], at_s: float) -> Callable[[float], list[can.Message]]:
    known = set(codec_ids)
    ids = [i for i in range(0x800) if i not in known]
    done = {"sent": False}

    def inject(t: float) -> list[can.Message]:
        if done["sent"] or t < at_s - 1e-9:
            return []
        done["sent"] = True
        return [can.Message(arbitration_id=i, data=bytes([i & 0xFF] * 8), dlc=8, is_extended_id=False, timestamp=t)
                for i in ids]
    return inject


def timing_judged() -> bool:
    """Wall-clock budgets are only judged without a tracer (coverage / debugger slow Python 3–10×)."""
    return sys.gettrace() is None


def _kept_ticks(max_ms: float) -> Callable[[AttackResult, RunTrace], str | None]:
    """The TCU's processing of one cycle (all frames received in it + the step, thread CPU time)
    fits the period: p99 within ``max_ms`` (the max is reported; a GC pause may exceed it once)."""
    def check(res: AttackResult, tr: RunTrace) -> str | None:
        st = sorted(tr.step_wall_s)
        p99 = 1e3 * st[min(len(st) - 1, int(0.99 * len(st)))] if st else 0.0
        res.extra["tcu_step_p99_ms"] = round(p99, 3)
        res.extra["timing_judged"] = timing_judged()
        if not timing_judged():
            return None
        return None if p99 <= max_ms else f"TCU cycle p99 {p99:.2f} ms > {max_ms:.0f} ms"
    return check


def _no_flags_check(res: AttackResult, tr: RunTrace) -> str | None:
    unknown = res.extra["verdicts"].get("UNKNOWN_ID", 0)
    res.extra["unknown_ignored"] = unknown
    if any(f.timing or f.e2e or f.bus or f.plausibility for f in tr.faults):
        return "a fault bit was raised by unknown IDs"
    return None


def default_cases() -> list[AttackCase]:
    from hevcan.codec import CanCodec
    from tcu_service.node import TcuNode  # noqa: F401 - import cost outside the case timing

    codec = CanCodec()
    # every ID the TCU knows: its receive and send messages and its diagnostic (ISO-TP) IDs
    rx_and_tx = sorted({codec.spec(n).frame_id for n in (*M.PLANT_TO_TCU, *M.TCU_TO_PLANT)}
                       | {d.frame_id for d in codec.diagnostic_specs})
    D = 0.010
    cases = [
        AttackCase("bit_flip_1", "1 random bit flipped in every ESC_WheelSpeeds frame for 30 ms (CRC left wrong)",
                   (F("bit_flip", ESC, T0, 0.03, bits=1, seed=1),), "rejected (CRC), FaultE2E, no SAFE_STATE",
                   e2e_or_timeout, T0, 0.04, watch=(ESC,), must_not_safe=True),
        AttackCase("bit_flip_2", "2 random bit flips in every TSS_Shafts frame for 30 ms (CRC left wrong)",
                   (F("bit_flip", TSS, T0, 0.03, bits=2, seed=2),), "rejected (CRC), FaultE2E, no SAFE_STATE",
                   e2e_or_timeout, T0, 0.04, watch=(TSS,), must_not_safe=True),
        AttackCase("dlc_mismatch", "EMS_Engine sent with DLC 7 for 30 ms",
                   (F("bad_length", EMS, T0, 0.03, length=7),), "rejected (length), FaultE2E, no SAFE_STATE",
                   e2e_or_timeout, T0, 0.04, watch=(EMS,), must_not_safe=True),
        AttackCase("unknown_ids", "every 11-bit ID not in the TCU's RX/TX/diagnostic list, once, at 0.3 s (2034 frames)",
                   (), "ignored (UNKNOWN_ID), no fault bit, no SAFE_STATE", lambda v: True, T0, 0.0,
                   inject=_unknown_id_injector(rx_and_tx, T0), must_not_safe=True, check=_no_flags_check),
        AttackCase("drop_1", "1 TSS_Shafts frame dropped", (F("drop", TSS, T0, 1 * D),),
                   "TSS stays VALID", lambda v: True, T0, None, must_not_safe=True,
                   check=_stays_valid(TSS, T0, T0 + 0.1)),
        AttackCase("drop_2", "2 consecutive TSS_Shafts frames dropped", (F("drop", TSS, T0, 2 * D),),
                   "TSS stays VALID", lambda v: True, T0, None, must_not_safe=True,
                   check=_stays_valid(TSS, T0, T0 + 0.1)),
        AttackCase("drop_3", "3 consecutive TSS_Shafts frames dropped", (F("drop", TSS, T0, 3 * D),),
                   "TSS INVALID at the 3rd missing frame (±1), FaultRxTimeout, no SAFE_STATE",
                   invalid(TSS), T0, 0.04, must_not_safe=True,
                   # TSS is sent at phase 5 ms: the first lost frame (T0 + 5 ms) is missed at the tick T0 + 10 ms
                   check=_cycles_to_invalid(TSS, T0 + D)),
        AttackCase("silence_esc", "ESC silent for 200 ms", (F("silence_node", "ESC", T0, 0.2),),
                   "SAFE_STATE ≤ 110 ms", safe_state, T0, 0.11, must_safe=True),
        AttackCase("frozen_counter", "EMS_Engine alive counter frozen (valid CRC) for 200 ms",
                   (F("freeze_counter", EMS, T0, 0.2),), "REPEATED rejected → INVALID → SAFE_STATE ≤ 110 ms",
                   safe_state, T0, 0.11, watch=(EMS,), must_safe=True),
        AttackCase("counter_jump", "MCU_Motor counter jumps by 5 (valid CRC) for 100 ms",
                   (F("counter_jump", MCU, T0, 0.1, jump=5),),
                   "jump frame rejected (WRONGSEQUENCE), stream resynchronises, no SAFE_STATE",
                   lambda v: v.node.supervisor.counters().sequence_errors > 0, T0, 0.02,
                   watch=(MCU,), must_not_safe=True),
        AttackCase("reorder", "TSS_Shafts frames swapped pairwise for 100 ms", (F("reorder", TSS, T0, 0.1),),
                   "swapped frames rejected (sequence), no unsafe actuation", e2e_or_timeout, T0, 0.05,
                   watch=(TSS,)),
        AttackCase("replay_1s", "1 s of ESC_WheelSpeeds recorded (0.2–1.2 s) and replayed from 1.3 s with old "
                   "counters/CRCs, genuine ESC still sending",
                   (F("replay", ESC, 0.2, 1.4, record_s=1.0, replay_at_s=1.3),),
                   "FaultTiming ≤ 100 ms (short intervals, sequence errors)", timing_fault, 1.3, 0.10,
                   duration_s=1.7, watch=(ESC,), window_s=1.4),
        AttackCase("replay_1s_suppressed", "as replay_1s but the genuine ESC is silenced (bus-off attack) while "
                   "the recording is replayed",
                   (F("replay", ESC, 0.2, 1.4, record_s=1.0, replay_at_s=1.3, suppress_genuine=True),),
                   "splice rejected (WRONGSEQUENCE); stale wheel speeds → FaultPlausibility → SAFE_STATE ≤ 100 ms",
                   plausibility_fault, 1.3, 0.10, duration_s=1.7, watch=(ESC,), window_s=1.4, must_safe=True),
        AttackCase("spoof_wheels", "ESC_WheelSpeeds rewritten with valid E2E: all four wheels 60 km/h",
                   (F("spoof", ESC, T0, signals=WHEELS, value=60.0),),
                   "FaultPlausibility → SAFE_STATE ≤ 50 ms", plausibility_fault, T0, 0.05, must_safe=True),
        AttackCase("spoof_one_wheel", "ESC_WheelSpeeds rewritten with valid E2E: WheelSpeedFL +12 km/h (3.3 m/s; "
                   "the mean of the four moves by 0.8 m/s, below the 2 m/s tolerance)",
                   (F("spoof", ESC, T0, signals="WheelSpeedFL", offset=12.0),),
                   "per-wheel FaultPlausibility → SAFE_STATE ≤ 50 ms", plausibility_fault, T0, 0.05, must_safe=True),
        AttackCase("spoof_wheels_injected", "second sender: extra ESC_WheelSpeeds (60 km/h, valid E2E, next "
                   "counter) 5 ms after each genuine one",
                   (F("spoof", ESC, T0, signals=WHEELS, value=60.0, inject=True),),
                   "FaultTiming / plausibility ≤ 50 ms, SAFE_STATE", lambda v: v.faults.timing or plausibility_fault(v),
                   T0, 0.05, must_safe=True),
        AttackCase("own_tx_id", "a TCU_ClutchCmd frame (valid E2E) sent by another node",
                   (F("spoof_tcu_frame", M.TCU_CLUTCH_CMD, T0, 0.01),), "SAFE_STATE ≤ 100 ms (intrusion), FaultBus",
                   lambda v: v.safe and v.faults.bus, T0, 0.10, must_safe=True),
        AttackCase("rate_2x", "EMS_Engine at twice its rate: a copy with the next counter 5 ms after each frame",
                   (F("spoof", EMS, T0, signals="EngineSpeed", scale=1.0, inject=True),),
                   "FaultTiming ≤ 100 ms", timing_fault, T0, 0.10),
        AttackCase("rate_2x_persistent", "as rate_2x, kept up for 1.5 s",
                   (F("spoof", EMS, T0, signals="EngineSpeed", scale=1.0, inject=True),),
                   "FaultTiming, EMS not VALID; SAFE_STATE by the 1 s backstop (≤ 1.1 s)", safe_state, T0, 1.10,
                   duration_s=1.8, must_safe=True),
        AttackCase("flood_max", "ESC_WheelSpeeds ID flooded at 4000 frames/s (copies) for 0.5 s",
                   (F("flood", ESC, T0, 0.5, rate_hz=4000.0),),
                   "FaultTiming at once; ticks kept (cycle < 10 ms) or SAFE_STATE", timing_fault, T0, 0.02,
                   check=_kept_ticks(10.0)),
        AttackCase("flood_random", "random payloads on every RX ID, 500 frames/s each, for 0.5 s",
                   tuple(F("flood", n, T0, 0.5, rate_hz=500.0, payload="random", seed=i)
                         for i, n in enumerate(M.PLANT_TO_TCU)),
                   "no unsafe actuation; FaultTiming; ticks kept", timing_fault, T0, 0.02, check=_kept_ticks(10.0)),
        AttackCase("error_frames", "error frames at 2 kHz with 50 % frame loss for 100 ms, then a clean bus",
                   (F("error_frames", "*", T0, 0.10, rate_hz=2000.0, loss=0.5, seed=3),),
                   "degraded (FaultRxTimeout/E2E), no unsafe actuation, resynchronised ≤ 60 ms after",
                   # random (not consecutive) losses: INVALID once the window holds < 3 OK frames
                   e2e_or_timeout, T0, 0.06, check=_resynchronised(T0 + 0.10, 0.06, need_safe=False)),
        AttackCase("error_then_bus_off", "error frames (2 kHz, 50 % loss) for 50 ms, then TCU bus-off for 150 ms, "
                   "then recovery",
                   (F("error_frames", "*", T0, 0.05, rate_hz=2000.0, loss=0.5, seed=4), F("bus_off", "TCU", T0 + 0.05, 0.15)),
                   "degraded → SAFE_STATE → resynchronised ≤ 60 ms after recovery (SAFE_STATE latched)",
                   safe_state, T0, 0.16, must_safe=True, check=_resynchronised(T0 + 0.20, 0.06)),
        AttackCase("bus_off", "TCU bus-off for 200 ms (no RX/TX, send() raises), then recovery",
                   (F("bus_off", "TCU", T0, 0.2),),
                   "FaultBus → SAFE_STATE ≤ 110 ms → resynchronised ≤ 60 ms after recovery", safe_state, T0, 0.11,
                   must_safe=True, check=_resynchronised(T0 + 0.2, 0.06, need_safe=False)),
        AttackCase("send_errors_5", "TCU send() raises in 5 consecutive cycles",
                   (F("tcu_send_error", "TCU", T0, 0.05),), "counted, FaultBus, retried, no SAFE_STATE",
                   bus_fault, T0, 0.01, must_not_safe=True),
        AttackCase("send_errors_10", "TCU send() raises in 10 consecutive cycles",
                   (F("tcu_send_error", "TCU", T0, 0.10),), "SAFE_STATE at the 10th (≤ 100 ms)", safe_state, T0, 0.10,
                   must_safe=True),
        AttackCase("clutch_stuck_closed", "clutch 1 actuator jams closed (no CAS fault flag) before the 1→2 shift",
                   (F("clutch_jam", "clutch1", 0.45),), "FaultActuator → SAFE_STATE (clutches open) ≤ 100 ms after the release command",
                   safe_state, 0.5, 0.10, duration_s=1.5, must_safe=True, onset_fn=_release_start(1, 0.45)),
    ]
    return cases


def run_attacks(cases: Sequence[str] | None = None) -> list[AttackResult]:
    """Run the named cases (all if None) and return their results."""
    all_cases = default_cases()
    if cases:
        by_name = {c.name: c for c in all_cases}
        unknown = [c for c in cases if c not in by_name]
        if unknown:
            raise ValueError(f"unknown case(s) {', '.join(unknown)}; valid: {', '.join(by_name)}")
        selected = [by_name[c] for c in cases]
    else:
        selected = all_cases
    return [run_case(c) for c in selected]


# ---------------------------------------------------------------------------------------------
# table / CLI
# ---------------------------------------------------------------------------------------------
def format_table(results: Sequence[AttackResult]) -> str:
    head = ("case", "expected reaction", "reaction", "limit", "inj", "rej", "used", "unsafe", "result")
    rows = []
    for r in results:
        rt = "—" if r.reaction_time_s is None else f"{r.reaction_time_s * 1000:.0f} ms"
        lim = "—" if r.limit_s is None else f"{r.limit_s * 1000:.0f} ms"
        rows.append((r.case, r.expected, rt, lim, str(r.frames_injected), str(r.frames_rejected),
                     str(r.frames_used), str(r.unsafe_actuations), "PASS" if r.passed else f"FAIL: {r.detail}"))
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, h in enumerate(head)]
    widths[1] = min(widths[1], 60)
    lines = [" | ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines.append("-+-".join("-" * w for w in widths))
    for row in rows:
        lines.append(" | ".join(c.ljust(w) if i != 1 else (c[:57] + "...").ljust(w) if len(c) > w else c.ljust(w)
                                for i, (c, w) in enumerate(zip(row, widths))))
    return "\n".join(lines)


def add_subparser(subparsers) -> argparse.ArgumentParser:
    """``tcu-bench attack [--case NAME ...] [--json FILE] [--list]``."""
    p = subparsers.add_parser("attack", help="run the fault / attack cases against the TCU (lockstep)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--case", action="append", metavar="NAME", help="run only this case (repeatable)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.set_defaults(func=cmd_attack)
    return p


def cmd_attack(args: argparse.Namespace) -> int:
    if args.list:
        for c in default_cases():
            print(f"{c.name}: {c.description} → {c.expected}")
        return 0
    try:
        results = []
        names = args.case or [c.name for c in default_cases()]
        for name in names:
            results.extend(run_attacks([name]))
    except ValueError as exc:
        print(f"tcu-bench attack: {exc}", file=sys.stderr)
        return 2
    print(format_table(results))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump([r.to_json() for r in results], fh, indent=2, default=str)
    return 0 if all(r.passed for r in results) else 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tcu-bench")
    sub = parser.add_subparsers(dest="command", required=True)
    add_subparser(sub)
    args = parser.parse_args(["attack", *(argv if argv is not None else sys.argv[1:])])
    return args.func(args)


if __name__ == "__main__":  # python -m tcu_bench.attack [--case NAME]
    raise SystemExit(main())
