"""KPIs (tcu_bench.kpis) on synthetic traces with known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal

from tcu_bench import kpis as K

RPM = 2 * math.pi / 60
DT = 0.001

T_SHIFT = 0.5  # PRESELECT starts
T_TORQUE = 0.7  # TORQUE_PHASE starts
T_INERTIA = 0.9  # clutch 1 released, speed change starts
T_END_RAMP = 1.3  # slip2 reaches zero (linear ramp)
SLIP0 = 134.0
T_PRE = 1600.0
T_POST = 930.0


def synthetic_trace(*, t_end: float = 3.0, accel_sine=(0.5, 2.0), post_osc: float = 10.0) -> dict:
    """A 1→2 upshift: linear slip ramp 134 → 0 rad/s over 0.4 s starting at clutch-1 release."""
    t = np.round(np.arange(0.0, t_end + DT / 2, DT), 9)
    n = len(t)
    phase = np.full(n, "FIXED_GEAR", dtype=object)
    phase[(t >= T_SHIFT) & (t < T_TORQUE)] = "PRESELECT"
    phase[(t >= T_TORQUE) & (t < T_INERTIA)] = "TORQUE_PHASE"
    phase[(t >= T_INERTIA) & (t < 1.29)] = "INERTIA_PHASE"
    phase[(t >= 1.29) & (t < 1.45)] = "LOCKUP"
    gear = np.where(t < 1.45, 1, 2)

    slip2 = np.where(t < T_INERTIA, SLIP0, np.clip(SLIP0 * (T_END_RAMP - t) / 0.4, 0.0, None))
    slip2[t < T_TORQUE - 0.1] = SLIP0
    slip1 = slip2 - SLIP0  # ω1 − ω2 constant: slip1 departs from 0 at release
    c2 = np.interp(t, [T_TORQUE, T_INERTIA, T_END_RAMP], [0.0, 100.0, 100.0], left=0.0, right=100.0)
    c1 = np.interp(t, [T_TORQUE, T_INERTIA], [100.0, 0.0], left=100.0, right=0.0)

    t_o = np.interp(
        t,
        [T_TORQUE, T_INERTIA, 0.5 * (T_INERTIA + T_END_RAMP), T_END_RAMP],
        [T_PRE, T_POST, 1100.0, T_POST],
    )
    after = t > T_END_RAMP
    t_o[after] = T_POST + post_osc * np.sin(2 * math.pi * 4.0 * (t[after] - T_END_RAMP))
    amp, f = accel_sine
    accel = 1.0 + amp * np.sin(2 * math.pi * f * t)

    zeros = np.zeros(n)
    return {
        "time_s": t,
        "shift_phase": phase,
        "gear": gear,
        "engine_speed_rad_s": 300 + slip1,
        "input_shaft1_speed_rad_s": np.full(n, 300.0),
        "input_shaft2_speed_rad_s": np.full(n, 300.0 - SLIP0),
        "wheel_speed_rad_s": np.full(n, 300 / 16.19),
        "vehicle_speed_m_s": np.full(n, 5.7),
        "vehicle_accel_m_s2": accel,
        "engine_torque_nm": np.full(n, 60.0),
        "motor_torque_nm": np.full(n, 40.0),
        "clutch1_torque_nm": c1,
        "clutch2_torque_nm": c2,
        "clutch1_position_mm": zeros,
        "clutch2_position_mm": zeros,
        "slip1_rad_s": slip1,
        "slip2_rad_s": slip2,
        "output_torque_nm": t_o,
        "slip_ref_rad_s": slip2 + 0.5,
        "output_torque_ref_nm": t_o - 12.0,
        "output_torque_est_nm": t_o,
        "motor_torque_cmd_nm": zeros,
        "clutch1_position_cmd_mm": zeros,
        "clutch2_position_cmd_mm": zeros,
        "tcu_cycle_overruns": zeros,
        "tcu_e2e_errors": zeros,
    }


def kp(trace, **kw):
    args = dict(scenario="synthetic", controller="hinf", ff_error=0.0, inertia_phase_target_s=0.4)
    args.update(kw)
    return K.compute_kpis(trace, **args)


def test_all_contract_keys_present_and_json_serialisable():
    out = kp(synthetic_trace())
    assert list(out)[: len(K.KPI_KEYS)] == list(K.KPI_KEYS)
    json.dumps(out, allow_nan=False)


def test_inertia_phase_of_a_linear_slip_ramp():
    out = kp(synthetic_trace())
    # linear ramp: |slip2| < 10 rpm after (1 − 10 rpm / 134) of the 0.4 s
    expected_lock = T_INERTIA + 0.4 * (1 - 10 * RPM / SLIP0)
    assert out["inertia_start_source"] == "clutch_release"
    assert out["t_inertia_start_s"] == pytest.approx(T_INERTIA, abs=1.5e-3)
    assert out["t_lockup_s"] == pytest.approx(expected_lock, abs=1.5e-3)
    assert out["inertia_phase_s"] == pytest.approx(expected_lock - T_INERTIA, abs=2e-3)
    assert out["torque_phase_s"] == pytest.approx(T_INERTIA - T_TORQUE, abs=1.5e-3)
    assert out["shift_time_s"] == pytest.approx(expected_lock - T_SHIFT, abs=1.5e-3)
    assert out["lockup_slip_accel_rad_s2"] == pytest.approx(SLIP0 / 0.4, rel=1e-3)
    assert out["lockup_slip_rpm"] == pytest.approx(SLIP0 * (T_END_RAMP - 1.29) / 0.4 / RPM, rel=1e-3)
    assert out["shift_completed"] is True
    assert out["safe_state"] is False


def test_inertia_start_found_despite_cubic_departure():
    """A slip profile starting with zero slip acceleration still dates the start at release."""
    tr = synthetic_trace()
    t = tr["time_s"]
    x = np.clip((t - T_INERTIA) / 0.4, 0, 1)
    s = 3 * x**2 - 2 * x**3
    slip2 = np.where(t < T_TORQUE - 0.1, SLIP0, SLIP0 * (1 - s))
    tr["slip2_rad_s"] = slip2
    tr["slip1_rad_s"] = slip2 - SLIP0
    out = kp(tr)
    assert out["t_inertia_start_s"] == pytest.approx(T_INERTIA, abs=1.5e-3)
    # smoothstep: 1 − s ≈ 3(1 − x)² near the end → 10 rpm reached at x = 1 − √(10 rpm / 3·134)
    x_lock = 1 - math.sqrt(10 * RPM / SLIP0 / 3)
    assert out["inertia_phase_s"] == pytest.approx(0.4 * x_lock, abs=3e-3)
    # LSQ slope over the last 20 ms = derivative at the window midpoint (exact for a quadratic)
    x_mid = x_lock - 0.5 * 0.020 / 0.4
    expected = SLIP0 * 6 * x_mid * (1 - x_mid) / 0.4
    assert out["lockup_slip_accel_rad_s2"] == pytest.approx(expected, rel=0.03)


def test_tcu_phase_fallback_when_offgoing_clutch_never_stuck():
    tr = synthetic_trace()
    tr["slip1_rad_s"] = tr["slip1_rad_s"] + 5.0
    out = kp(tr)
    assert out["inertia_start_source"] == "tcu_phase"
    assert out["t_inertia_start_s"] == pytest.approx(T_INERTIA, abs=1.5e-3)


def test_jerk_of_a_sine_acceleration():
    amp, f = 0.5, 2.0
    out = kp(synthetic_trace(accel_sine=(amp, f)))
    gain = 1.0 / (1.0 + (f / 10.0) ** 4)  # |H|² of a 2nd-order Butterworth run forward+backward
    assert out["peak_jerk_m_s3"] == pytest.approx(2 * math.pi * f * amp * gain, rel=5e-3)


def test_jerk_filter_attenuates_above_10_hz():
    t = np.arange(0, 4, DT)
    a = 0.5 * np.sin(2 * math.pi * 40 * t)
    j = K.jerk(t, a)[500:-500]
    raw = 2 * math.pi * 40 * 0.5
    assert np.max(np.abs(j)) == pytest.approx(raw / (1 + 4**4), rel=0.05)


def test_wd_weighting_matches_iso_2631_table():
    num, den = K.wd_weighting_analog()
    table = {0.5: 0.853, 1.0: 1.011, 2.0: 0.890, 4.0: 0.512, 8.0: 0.253, 16.0: 0.125}
    for f, w in table.items():
        _, h = signal.freqs(num, den, [2 * math.pi * f])
        assert abs(h[0]) == pytest.approx(w, abs=2e-3), f


def test_vdv_of_a_sine():
    f, amp, t_end = 4.0, 1.0, 20.0
    t = np.arange(0, t_end, DT)
    a = amp * np.sin(2 * math.pi * f * t)
    aw = K.wd_weight(t, a)
    num, den = K.wd_weighting_analog()
    _, h = signal.freqs(num, den, [2 * math.pi * f])
    seg = t >= 5.0  # after the 0.4 Hz band-limit transient
    expected = amp * abs(h[0]) * (3 * (t_end - 5.0) / 8) ** 0.25
    assert K.vdv(t[seg], aw[seg]) == pytest.approx(expected, rel=0.01)


def test_friction_energy_both_clutches():
    out = kp(synthetic_trace())
    # torque phase: c2 0→100 N·m over 0.2 s at 134 rad/s; inertia: 100 N·m, slip 134→0 in 0.4 s;
    # clutch 1 is stuck (zero slip) while it carries torque
    expected = 134 * 100 * 0.2 / 2 + 100 * 134 * 0.4 / 2
    assert out["friction_energy_j"] == pytest.approx(expected, rel=2e-3)


def test_torque_dip_oscillation_and_tracking():
    out = kp(synthetic_trace(post_osc=10.0))
    assert out["pre_shift_output_torque_nm"] == pytest.approx(T_PRE)
    assert out["output_torque_dip_pct"] == pytest.approx(100 * (T_PRE - T_POST) / T_PRE, rel=1e-3)
    # 4 Hz ±10 N·m around 930 N·m, window 0.3–1.0 s after lock-up (lock is 7.8 ms before the
    # ramp end, where the oscillation starts; the window still covers whole periods)
    assert out["post_lock_oscillation_pct"] == pytest.approx(100 * 20 / T_POST, rel=2e-3)
    assert out["slip_rms_error_rad_s"] == pytest.approx(0.5, rel=1e-6)
    assert out["torque_rms_error_nm"] == pytest.approx(12.0, rel=1e-6)
    assert out["torque_rms_error_second_half_nm"] == pytest.approx(12.0, rel=1e-6)
    assert out["torque_rms_error_second_half_pct"] == pytest.approx(100 * 12 / T_PRE, rel=1e-4)


def test_post_lock_oscillation_null_when_trace_too_short():
    out = kp(synthetic_trace(t_end=1.8))
    assert out["t_lockup_s"] is not None
    assert out["post_lock_oscillation_pct"] is None


def test_no_shift_gives_nulls():
    tr = synthetic_trace()
    tr["shift_phase"] = np.full(len(tr["time_s"]), "FIXED_GEAR", dtype=object)
    out = kp(tr)
    assert out["shift_completed"] is False
    for key in ("inertia_phase_s", "peak_jerk_m_s3", "friction_energy_j", "torque_rms_error_nm"):
        assert out[key] is None


def test_safe_state_and_slip_never_locking():
    tr = synthetic_trace()
    tr["slip2_rad_s"] = np.maximum(tr["slip2_rad_s"], 20.0)
    tr["shift_phase"][-100:] = "SAFE_STATE"
    out = kp(tr)
    assert out["safe_state"] is True
    assert out["shift_completed"] is False
    assert out["inertia_phase_s"] is None
    assert out["peak_jerk_m_s3"] is not None  # to the trace end


def test_csv_roundtrip_reproduces_kpis(tmp_path):
    tr = synthetic_trace()
    cols = list(tr)
    n = len(tr["time_s"])
    rows = [{c: tr[c][i] for c in cols} for i in range(n)]
    path = tmp_path / "trace.csv"
    K.write_trace_csv(path, cols, rows)
    back = K.read_trace_csv(path)
    assert back["shift_phase"][0] == "FIXED_GEAR"
    np.testing.assert_array_equal(back["slip2_rad_s"], tr["slip2_rad_s"])
    a = kp(tr, from_gear=1, to_gear=2)
    b = K.kpis_from_trace_csv(path, a)
    assert a == b


def test_plots_from_synthetic_trace(tmp_path):
    from tcu_bench import plots

    tr = synthetic_trace()
    tr["clutch2_torque_cmd_nm"] = tr["clutch2_torque_nm"]
    k = kp(tr, from_gear=1, to_gear=2)
    plots.plot_shift(tr, k, tmp_path / "shift.png", "synthetic")
    runs = {(c, ff): (tr, k) for c in ("hinf", "pd") for ff in (0.0, 0.3)}
    plots.plot_compare(runs, tmp_path / "compare.png", "synthetic")
    for name in ("shift.png", "compare.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_none_phase_before_first_status_is_not_a_shift():
    tr = synthetic_trace()
    tr["shift_phase"][:100] = "NONE"
    out = kp(tr)
    assert out["t_shift_start_s"] == pytest.approx(T_SHIFT)


def test_lockup_shock_and_declare_delay_from_the_slip_fallback():
    out = kp(synthetic_trace())
    # no clutch-lock column: the clutch sticks where the slip ramp reaches zero
    assert out["t_stick_s"] == pytest.approx(T_END_RAMP, abs=1.5e-3)
    assert out["lockup_declare_delay_s"] == pytest.approx(1.29 - T_END_RAMP, abs=1.5e-3)
    post = out["post_lock_output_torque_nm"]
    assert post == pytest.approx(T_POST, abs=3.0)
    # the only deviation in the 300 ms after sticking is the 10 N·m post-lock sine
    assert out["lockup_shock_pct"] == pytest.approx(100 * 10.0 / post, rel=0.05)


def test_lockup_shock_sees_a_dip_right_after_the_clutch_sticks():
    tr = synthetic_trace()
    t = tr["time_s"]
    t_stick = 1.25  # the plant reports the clutch stuck before the slip column reaches zero
    tr["clutch2_locked"] = (t >= t_stick).astype(float)
    dip = (t >= t_stick + 0.05) & (t < t_stick + 0.08)
    tr["output_torque_nm"] = np.where(dip, tr["output_torque_nm"] - 140.0, tr["output_torque_nm"])
    out = kp(tr)
    assert out["t_stick_s"] == pytest.approx(t_stick, abs=1.5e-3)
    assert out["lockup_declare_delay_s"] == pytest.approx(1.29 - t_stick, abs=1.5e-3)
    # the dip sits on top of the ramp's end value
    ref = float(np.max(np.abs(tr["output_torque_nm"][(t >= t_stick) & (t <= t_stick + 0.3)]
                              - out["post_lock_output_torque_nm"])))
    assert out["lockup_shock_pct"] == pytest.approx(100 * ref / out["post_lock_output_torque_nm"], rel=1e-3)
    assert out["lockup_shock_pct"] > 10.0


@pytest.mark.parametrize("fs", [1000.0, 100.0, 333.3])
def test_numpy_filters_match_scipy_signal(fs):
    """tcu_bench.dsp stands in for scipy.signal in the KPIs (import time); same results."""
    from tcu_bench import dsp

    x = np.cumsum(np.random.default_rng(3).standard_normal(2000))
    b, a = signal.butter(2, 10.0, btype="low", fs=fs)
    b2, a2 = dsp.butter_lowpass(2, 10.0, fs)
    np.testing.assert_allclose(b2, b, rtol=1e-12)
    np.testing.assert_allclose(a2, a, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(dsp.filtfilt(b2, a2, x, padlen=9), signal.filtfilt(b, a, x, padlen=9),
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(dsp.filtfilt(b2, a2, x), signal.filtfilt(b, a, x), rtol=1e-12, atol=1e-9)
    num, den = K.wd_weighting_analog()
    bw, aw = signal.bilinear(num, den, fs=fs)
    bw2, aw2 = dsp.bilinear(num, den, fs)
    np.testing.assert_allclose(bw2, bw, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(aw2, aw, rtol=1e-12, atol=1e-15)
    zi = signal.lfilter_zi(bw, aw)
    np.testing.assert_allclose(dsp.lfilter_zi(bw2, aw2), zi, rtol=1e-10, atol=1e-12)
    y, zf = signal.lfilter(bw, aw, x, zi=zi * x[0])
    y2, zf2 = dsp.lfilter(bw2, aw2, x, zi * x[0])
    np.testing.assert_allclose(y2, y, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(zf2, zf, rtol=1e-10, atol=1e-9)
    y0, _ = signal.lfilter(bw, aw, x, zi=np.zeros(len(aw) - 1))
    np.testing.assert_allclose(dsp.lfilter(bw2, aw2, x)[0], y0, rtol=1e-10, atol=1e-9)
    with pytest.raises(ValueError):
        dsp.butter_lowpass(2, fs, fs)
    with pytest.raises(ValueError):
        dsp.filtfilt(b2, a2, x[:5])


def test_kpis_import_no_scipy():
    import subprocess
    import sys

    code = "import sys, tcu_bench.kpis; print('scipy' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"
