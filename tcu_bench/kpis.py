"""Shift-quality KPIs (docs/DESIGN.md §6.2) computed from a 1 ms trace (docs/DESIGN.md §6.3).

Everything here is a pure function of the trace columns (plant truth plus the TCU-side columns
held between its 10 ms cycles) and a few facts about the run (scenario, controller, gears), so a
test can recompute every KPI from ``trace.csv`` alone and compare it with ``kpis.json``.

Definitions (all times in s, SI units; ``None`` where a KPI does not apply):

On-coming / off-going clutch
    Odd gears sit on shaft 1 (clutch 1), even gears on shaft 2 (clutch 2). For a shift
    ``from_gear → to_gear`` the on-coming clutch is the one of ``to_gear``'s shaft. Slips are the
    plant's truth ``slip1_rad_s``/``slip2_rad_s`` (``ω_in − ω_k``).

Shift start ``t_shift``
    First row whose ``shift_phase`` is ``PRESELECT``, ``TORQUE_PHASE``, ``INERTIA_PHASE`` or
    ``LOCKUP`` (the TCU started the shift). No such row → the shift never started: only the run facts are set.

Inertia phase
    Starts at the *release of the off-going clutch*, i.e. the start of the speed change: the
    first row after ``t_shift`` where ``|slip_off| > 1 rpm`` is found, then the start is the last
    row at or before it where ``|slip_off| ≤ 0.01 rpm`` (the clutch was still stuck). The backward
    search matters: the paper's slip reference starts with zero slip acceleration, so the slip
    departs from zero cubically and a plain 1 rpm threshold would start the phase 20–60 ms late.
    If the off-going clutch was never stuck after ``t_shift`` the TCU's first ``INERTIA_PHASE``
    row is used instead (``inertia_start_source`` says which).
    Ends at lock-up ``t_lock``: the first row after the start from which ``|slip_on| < 10 rpm``
    holds for 100 ms (or to the end of the trace). ``inertia_phase_s = t_lock − t_start``.

``torque_phase_s``
    First ``TORQUE_PHASE`` row → inertia start (``None`` without a torque phase).
``shift_time_s``
    ``t_shift`` (preselection command) → ``t_lock``.
``shift_completed``
    Lock-up found, no ``SAFE_STATE`` row, the trace ends in ``FIXED_GEAR`` and (if the ``gear``
    column exists) in ``to_gear``.

Vehicle jerk ``peak_jerk_m_s3``
    ``vehicle_accel_m_s2`` low-passed by a 2nd-order Butterworth at 10 Hz applied forward and
    backward (:func:`tcu_bench.dsp.filtfilt`, the numpy twin of ``scipy.signal.filtfilt``: zero
    phase, effective 4th order, −6 dB at 10 Hz), then differentiated (``numpy.gradient``). Peak of ``|jerk|`` over the *analysis window*
    ``[t_shift, t_lock + 1 s]`` (clipped to the trace; to the trace end without lock-up).

``vdv_m_s1_75``
    Vibration dose value per ISO 2631-1:1997 §6.3.2, ``(∫ a_w⁴ dt)^¼`` over the analysis window.
    ``a_w`` is the vehicle (x-axis, fore-aft) acceleration frequency-weighted with **W_d**, the
    horizontal-axis weighting of ISO 2631-1 Annex A (band limit 0.4–100 Hz, a–v transition
    f3 = f4 = 2 Hz, Q4 = 0.63, no upward step, k = 1), discretised with the bilinear transform and
    run causally from the trace start with the filter state initialised at the first sample.

``friction_energy_j``
    ``∫ (|T_c1 · slip1| + |T_c2 · slip2|) dt`` from ``t_shift`` to the trace end (trapezoid).

``lockup_slip_accel_rad_s2``
    ``|d slip_on/dt|`` at lock-up: slope of the least-squares line through ``slip_on`` over the
    20 ms up to ``t_lock``.
``lockup_slip_rpm``
    ``|slip_on|`` in rpm at the first ``LOCKUP`` row of the TCU (the slip at which the TCU
    declared lock-up and clamped the clutch); ``None`` without a ``LOCKUP`` row.

``output_torque_dip_pct``
    ``100 (T_pre − min T_o) / |T_pre|`` with ``T_pre`` the mean output-shaft torque over the
    100 ms before ``t_shift`` (``pre_shift_output_torque_nm``) and the minimum over
    ``[t_shift, t_lock]``. Note that in an upshift at constant input torque the ratio step alone
    lowers the output torque by ``1 − i_to/i_from`` (43 % for 1→2).
``post_lock_oscillation_pct``
    ``100 (max − min) / |mean|`` of ``output_torque_nm`` over ``[t_lock + 0.3, t_lock + 1.0]``;
    ``None`` if the trace ends before ``t_lock + 1.0`` (minus one sample).

Tracking errors
    ``slip_rms_error_rad_s`` = RMS(``slip_on − slip_ref_rad_s``) and ``torque_rms_error_nm`` =
    RMS(``output_torque_nm − output_torque_ref_nm``) over the inertia phase ``[t_start, t_lock]``
    (plant truth against the TCU's references; rows with a non-finite reference are skipped).
    Extra keys: the same over the second half ``[(t_start + t_lock)/2, t_lock]``
    (``…_second_half_…``) and the torque ones in % of ``|T_pre|``.

Lock-up shock (extra keys)
    ``t_stick_s``: the first row at or after the inertia-phase start where the plant reports the
    on-coming clutch stuck (``clutch<k>_locked``; without that column: ``|slip_on| ≤ 0.01 rpm``).
    ``post_lock_output_torque_nm``: mean ``output_torque_nm`` over ``[t_stick + 0.3, t_stick + 1.0]``
    (clipped to the trace). ``lockup_shock_pct`` = ``100 max |T_o − T_post| / |T_post|`` over
    ``[t_stick, t_stick + 0.3]``: the torque step or dip the sticking clutch sends down the
    driveline, which ``post_lock_oscillation_pct`` (from ``t_lock + 0.3``) cannot see.
    ``lockup_declare_delay_s`` = first ``LOCKUP`` row − ``t_stick``: positive when the clutch
    stuck before the TCU declared lock-up (the TCU was still running the slip loop on a stuck
    clutch), negative when the TCU closed it.

``inertia_phase_tcu_s`` (extra)
    Duration of the TCU's own ``INERTIA_PHASE`` (its reference clock), for comparison: the
    physical phase starts later by the off-going clutch's release delay and ends earlier by the
    time the last 10 rpm take.
``lockup_slip_rpm``: 0 means the clutch had already stuck when the TCU declared lock-up.

Run facts
    ``tcu_cycle_overruns`` / ``e2e_errors`` are the last values of the trace columns
    ``tcu_cycle_overruns`` / ``tcu_e2e_errors`` (the TCU's ``CycleOverruns`` / ``E2EErrorCount``)
    unless given; ``safe_state`` is true if any row is ``SAFE_STATE``. ``sim_time_s`` is the
    simulated duration, ``wall_time_s`` the wall time of the run loop (set-up excluded). The bench
    adds a few non-trace keys after these (``emulator_commands_rejected``, ``observer_bound_faults``
    = cycles whose output-torque estimate lay outside the physical bound, ``overrides``,
    ``realtime``, ``tcu_step_p99_ms``/``tcu_step_max_ms`` = wall-clock compute time of
    ``TcuNode.step`` in lockstep; tick lateness in real time).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tcu_bench import dsp

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm

LOCK_SLIP_RAD_S = 10.0 * RPM
LOCK_HOLD_S = 0.100
RELEASE_DEPART_RAD_S = 1.0 * RPM
RELEASE_STUCK_RAD_S = 0.01 * RPM
JERK_CUTOFF_HZ = 10.0
JERK_FILTER_ORDER = 2
ANALYSIS_AFTER_LOCK_S = 1.0
LOCKUP_SLOPE_WINDOW_S = 0.020
PRE_SHIFT_WINDOW_S = 0.100
POST_LOCK_WINDOW_S = (0.3, 1.0)
LOCKUP_SHOCK_WINDOW_S = 0.3

PHASE_FIXED = "FIXED_GEAR"
PHASE_TORQUE = "TORQUE_PHASE"
PHASE_INERTIA = "INERTIA_PHASE"
PHASE_LOCKUP = "LOCKUP"
PHASE_SAFE = "SAFE_STATE"
#: phases of a shift in progress (anything else — FIXED_GEAR, SAFE_STATE, "NONE" before the first
#: TCU_Status — is not)
SHIFT_PHASES = ("PRESELECT", PHASE_TORQUE, PHASE_INERTIA, PHASE_LOCKUP)

#: Every key of docs/DESIGN.md §6.2, in contract order.
KPI_KEYS: tuple[str, ...] = (
    "scenario",
    "controller",
    "ff_error",
    "shift_completed",
    "torque_phase_s",
    "inertia_phase_s",
    "shift_time_s",
    "inertia_phase_target_s",
    "peak_jerk_m_s3",
    "vdv_m_s1_75",
    "friction_energy_j",
    "slip_rms_error_rad_s",
    "torque_rms_error_nm",
    "lockup_slip_accel_rad_s2",
    "lockup_slip_rpm",
    "output_torque_dip_pct",
    "post_lock_oscillation_pct",
    "tcu_cycle_overruns",
    "e2e_errors",
    "safe_state",
    "sim_time_s",
    "wall_time_s",
)

#: Extra keys (after the contract keys) that explain or extend them.
EXTRA_KPI_KEYS: tuple[str, ...] = (
    "from_gear",
    "to_gear",
    "t_shift_start_s",
    "t_inertia_start_s",
    "t_lockup_s",
    "inertia_start_source",
    "inertia_phase_tcu_s",
    "pre_shift_output_torque_nm",
    "torque_rms_error_pct",
    "torque_rms_error_second_half_nm",
    "torque_rms_error_second_half_pct",
    "slip_rms_error_second_half_rad_s",
    "peak_jerk_time_s",
    "t_stick_s",
    "post_lock_output_torque_nm",
    "lockup_shock_pct",
    "lockup_declare_delay_s",
)


# ---------------------------------------------------------------------------------------------
# trace I/O
# ---------------------------------------------------------------------------------------------
def read_trace_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ``trace.csv`` into columns: floats as ``float64`` arrays, text as ``object`` arrays."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = list(reader)
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        raw = [r[j] for r in rows]
        try:
            columns[name] = np.array([float(v) if v != "" else math.nan for v in raw], dtype=float)
        except ValueError:
            columns[name] = np.array(raw, dtype=object)
    return columns


def format_value(v: Any) -> str:
    """CSV cell: shortest round-trip repr for floats (exact and deterministic), '' for NaN."""
    if isinstance(v, str):
        return v
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    f = float(v)
    if not math.isfinite(f):
        return "" if math.isnan(f) else repr(f)
    return repr(f)


def write_trace_csv(path: str | Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """Write ``rows`` (dicts) with the header ``columns``; byte-identical for identical input."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        for row in rows:
            w.writerow([format_value(row.get(c)) for c in columns])


def _col(trace: Mapping[str, Any], name: str) -> np.ndarray:
    if name not in trace:
        raise KeyError(f"trace has no column {name!r}")
    return np.asarray(trace[name], dtype=float)


def _phases(trace: Mapping[str, Any]) -> np.ndarray:
    return np.asarray([str(p) for p in trace["shift_phase"]], dtype=object)


# ---------------------------------------------------------------------------------------------
# signal processing building blocks (public: the tests use them on synthetic signals)
# ---------------------------------------------------------------------------------------------
def sample_time(t: np.ndarray) -> float:
    if len(t) < 2:
        raise ValueError("trace needs at least two rows")
    return float((t[-1] - t[0]) / (len(t) - 1))


def jerk(t: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Vehicle jerk: ``accel`` zero-phase low-passed at 10 Hz (2nd-order Butterworth, filtfilt),
    then differentiated."""
    dt = sample_time(t)
    fs = 1.0 / dt
    b, a = dsp.butter_lowpass(JERK_FILTER_ORDER, JERK_CUTOFF_HZ, fs)
    padlen = min(3 * max(len(a), len(b)), len(accel) - 1)
    filtered = dsp.filtfilt(b, a, accel, padlen=padlen)
    return np.gradient(filtered, dt)


def wd_weighting_analog() -> tuple[np.ndarray, np.ndarray]:
    """ISO 2631-1 Annex A weighting W_d as an analog transfer function ``(num, den)`` in s."""
    w1 = 2 * math.pi * 0.4  # high-pass band limit
    w2 = 2 * math.pi * 100.0  # low-pass band limit
    w3 = 2 * math.pi * 2.0  # a–v transition
    w4 = 2 * math.pi * 2.0
    q1 = q2 = 1.0 / math.sqrt(2.0)
    q4 = 0.63
    # H_h = s²/(s² + w1 s/q1 + w1²); H_l = w2²/(s² + w2 s/q2 + w2²)
    # H_t = (1 + s/w3) / (1 + s/(q4 w4) + s²/w4²)
    num = np.polymul(np.polymul([1.0, 0.0, 0.0], [w2**2]), [1.0 / w3, 1.0])
    den = np.polymul(
        np.polymul([1.0, w1 / q1, w1**2], [1.0, w2 / q2, w2**2]), [1.0 / w4**2, 1.0 / (q4 * w4), 1.0]
    )
    return num, den


def wd_weight(t: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """``accel`` frequency-weighted with W_d (bilinear discretisation, causal)."""
    fs = 1.0 / sample_time(t)
    num, den = wd_weighting_analog()
    b, a = dsp.bilinear(num, den, fs)
    zi = dsp.lfilter_zi(b, a) * accel[0]
    out, _ = dsp.lfilter(b, a, accel, zi=zi)
    return out


def vdv(t: np.ndarray, a_weighted: np.ndarray) -> float:
    """``(∫ a_w⁴ dt)^¼`` (trapezoid)."""
    if len(t) < 2:
        return 0.0
    return float(np.trapezoid(a_weighted**4, t) ** 0.25)


def rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None
    return float(np.sqrt(np.mean(x**2)))


def first_hold_below(t: np.ndarray, x: np.ndarray, level: float, hold_s: float, start: int) -> int | None:
    """Index of the first row ≥ ``start`` from which ``|x| < level`` holds for ``hold_s``
    (or to the end of the trace)."""
    below = np.abs(x) < level
    n = len(x)
    i = start
    while i < n:
        if not below[i]:
            i += 1
            continue
        j = i
        while j < n and below[j] and t[j] - t[i] < hold_s - 1e-9:
            j += 1
        if j >= n or below[j]:
            return i
        i = j + 1
    return None


def shaft_of_gear(gear: int) -> int:
    """Odd gears on shaft 1, even gears on shaft 2 (docs/DESIGN.md §2.3)."""
    return 1 if gear % 2 == 1 else 2


# ---------------------------------------------------------------------------------------------
# the KPIs
# ---------------------------------------------------------------------------------------------
def _r(x: float | None, nd: int = 6) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(round(x, nd))


def compute_kpis(
    trace: Mapping[str, Any],
    *,
    scenario: str,
    controller: str,
    ff_error: float,
    inertia_phase_target_s: float | None,
    from_gear: int | None = None,
    to_gear: int | None = None,
    tcu_cycle_overruns: int | None = None,
    e2e_errors: int | None = None,
    sim_time_s: float | None = None,
    wall_time_s: float | None = None,
) -> dict[str, Any]:
    """All docs/DESIGN.md §6.2 KPIs (contract keys first, then :data:`EXTRA_KPI_KEYS`)."""
    t = _col(trace, "time_s")
    phases = _phases(trace)
    n = len(t)
    dt = sample_time(t)

    gear_col = _col(trace, "gear") if "gear" in trace else None
    if from_gear is None and gear_col is not None:
        from_gear = int(gear_col[0])
    if to_gear is None and gear_col is not None:
        to_gear = int(gear_col[-1])

    out: dict[str, Any] = {k: None for k in KPI_KEYS + EXTRA_KPI_KEYS}
    out.update(
        scenario=scenario,
        controller=controller,
        ff_error=float(ff_error),
        inertia_phase_target_s=None if inertia_phase_target_s is None else float(inertia_phase_target_s),
        from_gear=from_gear,
        to_gear=to_gear,
        sim_time_s=None if sim_time_s is None else _r(sim_time_s),
        wall_time_s=None if wall_time_s is None else _r(wall_time_s, 3),
        safe_state=bool(np.any(phases == PHASE_SAFE)),
        shift_completed=False,
    )
    if tcu_cycle_overruns is None and "tcu_cycle_overruns" in trace:
        tcu_cycle_overruns = int(np.nan_to_num(_col(trace, "tcu_cycle_overruns"))[-1])
    if e2e_errors is None and "tcu_e2e_errors" in trace:
        e2e_errors = int(np.nan_to_num(_col(trace, "tcu_e2e_errors"))[-1])
    out["tcu_cycle_overruns"] = tcu_cycle_overruns
    out["e2e_errors"] = e2e_errors

    active = np.nonzero(np.isin(phases, SHIFT_PHASES))[0]
    if active.size == 0 or from_gear is None or to_gear is None or from_gear == to_gear:
        return out
    i_shift = int(active[0])
    t_shift = float(t[i_shift])
    out["t_shift_start_s"] = _r(t_shift)

    on = shaft_of_gear(to_gear)
    off = shaft_of_gear(from_gear)
    slip_on = _col(trace, f"slip{on}_rad_s")
    slip_off = _col(trace, f"slip{off}_rad_s")
    t_o = _col(trace, "output_torque_nm")

    # pre-shift output torque
    pre = (t >= t_shift - PRE_SHIFT_WINDOW_S - 1e-9) & (t < t_shift)
    t_pre = float(np.mean(t_o[pre])) if np.any(pre) else float(t_o[i_shift])
    out["pre_shift_output_torque_nm"] = _r(t_pre)

    # inertia-phase start: release of the off-going clutch
    i_start: int | None = None
    source = None
    if on != off:
        depart = np.nonzero((np.abs(slip_off) > RELEASE_DEPART_RAD_S) & (np.arange(n) >= i_shift))[0]
        if depart.size:
            k = int(depart[0])
            stuck = np.nonzero(np.abs(slip_off[i_shift : k + 1]) <= RELEASE_STUCK_RAD_S)[0]
            if stuck.size:
                i_start = i_shift + int(stuck[-1])
                source = "clutch_release"
    tcu_inertia = np.nonzero(phases == PHASE_INERTIA)[0]
    if i_start is None and tcu_inertia.size:
        i_start = int(tcu_inertia[0])
        source = "tcu_phase"
    if tcu_inertia.size:
        out["inertia_phase_tcu_s"] = _r(float(t[tcu_inertia[-1]] - t[tcu_inertia[0]] + dt))
    torque_rows = np.nonzero(phases == PHASE_TORQUE)[0]

    i_lock: int | None = None
    if i_start is not None:
        out["t_inertia_start_s"] = _r(float(t[i_start]))
        out["inertia_start_source"] = source
        if torque_rows.size:
            out["torque_phase_s"] = _r(float(t[i_start] - t[torque_rows[0]]))
        i_lock = first_hold_below(t, slip_on, LOCK_SLIP_RAD_S, LOCK_HOLD_S, i_start)

    t_end_window = float(t[-1])
    if i_lock is not None:
        t_lock = float(t[i_lock])
        t_start = float(t[i_start])  # type: ignore[index]
        out["t_lockup_s"] = _r(t_lock)
        out["inertia_phase_s"] = _r(t_lock - t_start)
        out["shift_time_s"] = _r(t_lock - t_shift)
        t_end_window = min(t_lock + ANALYSIS_AFTER_LOCK_S, float(t[-1]))

        # lock-up slip acceleration: LSQ slope over the last 20 ms
        w = (t >= t_lock - LOCKUP_SLOPE_WINDOW_S - 1e-9) & (t <= t_lock + 1e-9)
        if np.count_nonzero(w) >= 3:
            slope = np.polyfit(t[w] - t_lock, slip_on[w], 1)[0]
            out["lockup_slip_accel_rad_s2"] = _r(abs(float(slope)), 3)

        # tracking errors over the inertia phase
        inert = (t >= t_start - 1e-9) & (t <= t_lock + 1e-9)
        half = (t >= 0.5 * (t_start + t_lock) - 1e-9) & (t <= t_lock + 1e-9)
        slip_ref = _col(trace, "slip_ref_rad_s")
        tq_ref = _col(trace, "output_torque_ref_nm")
        e_slip = slip_on - slip_ref
        e_tq = t_o - tq_ref
        out["slip_rms_error_rad_s"] = _r(rms(e_slip[inert]))
        out["slip_rms_error_second_half_rad_s"] = _r(rms(e_slip[half]))
        out["torque_rms_error_nm"] = _r(rms(e_tq[inert]))
        out["torque_rms_error_second_half_nm"] = _r(rms(e_tq[half]))
        if abs(t_pre) > 1e-9:
            for key in ("torque_rms_error", "torque_rms_error_second_half"):
                if out[f"{key}_nm"] is not None:
                    out[f"{key}_pct"] = _r(100.0 * out[f"{key}_nm"] / abs(t_pre), 4)

        # output-torque dip
        dip = (t >= t_shift - 1e-9) & (t <= t_lock + 1e-9)
        if abs(t_pre) > 1e-9:
            out["output_torque_dip_pct"] = _r(100.0 * (t_pre - float(np.min(t_o[dip]))) / abs(t_pre), 4)

        # post-lock oscillation
        a0, a1 = t_lock + POST_LOCK_WINDOW_S[0], t_lock + POST_LOCK_WINDOW_S[1]
        if t[-1] >= a1 - dt - 1e-9:
            w = (t >= a0 - 1e-9) & (t <= a1 + 1e-9)
            seg = t_o[w]
            mean = float(np.mean(seg))
            if abs(mean) > 1e-9:
                out["post_lock_oscillation_pct"] = _r(100.0 * float(np.ptp(seg)) / abs(mean), 4)

    # jerk and VDV over the analysis window
    window = (t >= t_shift - 1e-9) & (t <= t_end_window + 1e-9)
    accel = _col(trace, "vehicle_accel_m_s2")
    if n >= 16:
        j = jerk(t, accel)
        jw = np.abs(j[window])
        k = int(np.argmax(jw))
        out["peak_jerk_m_s3"] = _r(float(jw[k]), 4)
        out["peak_jerk_time_s"] = _r(float(t[window][k]))
        aw = wd_weight(t, accel)
        out["vdv_m_s1_75"] = _r(vdv(t[window], aw[window]), 5)

    # friction energy (both clutches) from the shift start
    e_win = t >= t_shift - 1e-9
    power = np.abs(_col(trace, "clutch1_torque_nm") * _col(trace, "slip1_rad_s")) + np.abs(
        _col(trace, "clutch2_torque_nm") * _col(trace, "slip2_rad_s")
    )
    out["friction_energy_j"] = _r(float(np.trapezoid(power[e_win], t[e_win])), 3)

    # slip at which the TCU declared lock-up
    lock_rows = np.nonzero(phases == PHASE_LOCKUP)[0]
    if lock_rows.size:
        out["lockup_slip_rpm"] = _r(abs(float(slip_on[lock_rows[0]])) / RPM, 3)

    # lock-up shock: output torque around the instant the on-coming clutch sticks
    if i_start is not None:
        lock_col = f"clutch{on}_locked"
        on_stuck = (_col(trace, lock_col) > 0.5) if lock_col in trace else (np.abs(slip_on) <= RELEASE_STUCK_RAD_S)
        idx = np.nonzero(on_stuck & (np.arange(n) >= i_start))[0]
        if idx.size:
            t_stick = float(t[int(idx[0])])
            out["t_stick_s"] = _r(t_stick)
            post = (t >= t_stick + POST_LOCK_WINDOW_S[0] - 1e-9) & (t <= t_stick + POST_LOCK_WINDOW_S[1] + 1e-9)
            if np.any(post):
                t_post = float(np.mean(t_o[post]))
                out["post_lock_output_torque_nm"] = _r(t_post)
                shock = (t >= t_stick - 1e-9) & (t <= t_stick + LOCKUP_SHOCK_WINDOW_S + 1e-9)
                if abs(t_post) > 1e-9:
                    out["lockup_shock_pct"] = _r(100.0 * float(np.max(np.abs(t_o[shock] - t_post))) / abs(t_post), 4)
            if lock_rows.size:
                out["lockup_declare_delay_s"] = _r(float(t[lock_rows[0]]) - t_stick)

    final_gear_ok = gear_col is None or int(gear_col[-1]) == to_gear
    out["shift_completed"] = bool(
        i_lock is not None and not out["safe_state"] and phases[-1] == PHASE_FIXED and final_gear_ok
    )
    return out


def kpis_from_trace_csv(path: str | Path, meta: Mapping[str, Any]) -> dict[str, Any]:
    """Recompute the KPIs from ``trace.csv`` and the run facts in ``meta`` (e.g. ``kpis.json``)."""
    trace = read_trace_csv(path)
    return compute_kpis(
        trace,
        scenario=meta["scenario"],
        controller=meta["controller"],
        ff_error=meta["ff_error"],
        inertia_phase_target_s=meta.get("inertia_phase_target_s"),
        from_gear=meta.get("from_gear"),
        to_gear=meta.get("to_gear"),
        sim_time_s=meta.get("sim_time_s"),
        wall_time_s=meta.get("wall_time_s"),
    )


def format_kpi_table(kpis: Mapping[str, Any], keys: Sequence[str] | None = None) -> str:
    """A two-column plain-text table of the KPIs."""
    keys = list(keys) if keys is not None else [k for k in KPI_KEYS if k in kpis]
    width = max(len(k) for k in keys)
    lines = []
    for k in keys:
        v = kpis.get(k)
        if isinstance(v, float):
            s = f"{v:.4g}"
        else:
            s = "null" if v is None else str(v)
        lines.append(f"  {k:<{width}}  {s}")
    return "\n".join(lines)
