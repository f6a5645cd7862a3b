"""The landing of the slip and the lock-up handover: input-side clutch torque Q, the J_in
estimate, the smooth landing's constant-rate tail and exponential final approach, and the
torque channel's input-side measurement (tcu_service.control.inputside, .reference, .inertia)."""

from __future__ import annotations

import numpy as np
import pytest

from tcu_service.calibration import NOMINAL
from tcu_service.control.inertia import LOCKUP_SLIP_RAD_S, InertiaPhaseControl
from tcu_service.control.inputside import InputInertiaEstimator, InputSideClutchTorque
from tcu_service.control.reference import InertiaReference

TS = 0.01


def _driveline(j_in: float, t_c, t_in, n: int = 40, omega0: float = 300.0):
    """Samples of a power-source side ``J ω̇ = T_in − T_c`` (exact integration of piecewise-linear
    torques is not needed: the torques are held over each sample)."""
    t = np.arange(n) * TS
    tin = np.array([t_in(x) for x in t])
    tc = np.array([t_c(x) for x in t])
    omega = np.empty(n)
    omega[0] = omega0
    for k in range(1, n):  # trapezoid of the torque over the interval, as the estimator assumes
        omega[k] = omega[k - 1] + TS * 0.5 * ((tin[k] - tc[k]) + (tin[k - 1] - tc[k - 1])) / j_in
    return t, omega, tin, tc


def test_input_side_clutch_torque_is_the_clutch_torque_whatever_the_slip_rate():
    j = 0.22
    t, omega, tin, tc = _driveline(j, lambda x: 120.0, lambda x: 120.0 - 400.0 * x)
    q = InputSideClutchTorque(j)
    out = [q.update(ti, wi, ti_in) for ti, wi, ti_in in zip(t, omega, tin)]
    assert out[0] is None and out[1] is None
    assert np.allclose(out[2:], 120.0, atol=1e-9)  # T_in fell by 160 N·m; Q stays T_c
    assert q.slip_rate_rad_s2 == pytest.approx((tin[-1] - 120.0) / j, rel=0.05)
    with pytest.raises(ValueError):
        InputSideClutchTorque(0.0)


@pytest.mark.parametrize("j_true", [0.165, 0.22, 0.275])
@pytest.mark.parametrize("mu_scale", [0.8, 1.0, 1.2])
def test_inertia_estimate_finds_j_in_whatever_the_clutch_mu(j_true, mu_scale):
    # the map says 100 → 95 N·m over the rise; the true clutch carries mu_scale × that
    t_map = lambda x: 100.0 - 40.0 * x  # noqa: E731
    t, omega, tin, tc = _driveline(j_true, lambda x: mu_scale * t_map(x),
                                   lambda x: 100.0 - 8000.0 * x * x, n=13)
    est = InputInertiaEstimator(NOMINAL.input_inertia_kg_m2)
    for ti, wi, ti_in in zip(t, omega, tin):
        est.update(ti, wi, ti_in, t_map(ti))
    assert est.estimate_kg_m2 == pytest.approx(j_true, rel=0.02)


def test_inertia_estimate_is_the_calibration_without_excitation_and_bounded():
    j = NOMINAL.input_inertia_kg_m2
    est = InputInertiaEstimator(j)
    assert est.estimate_kg_m2 == j
    for k in range(10):  # constant torques: no deceleration to learn from
        est.update(k * TS, 300.0, 100.0, 100.0)
    assert est.estimate_kg_m2 == j
    t, omega, tin, _ = _driveline(3.0 * j, lambda x: 100.0, lambda x: 100.0 - 8000.0 * x * x, n=13)
    est = InputInertiaEstimator(j)
    for ti, wi, ti_in in zip(t, omega, tin):
        est.update(ti, wi, ti_in, 100.0)
    assert est.estimate_kg_m2 == pytest.approx(est.bounds[1] * j)


def _landing_ref(**kw) -> InertiaReference:
    args = dict(profile="smooth_landing", end_slip_rate_rad_s2=25.0, fall_fraction=0.35)
    args.update(kw)
    return InertiaReference(130.0, 1000.0, 0.40, 0.0, **args)


def test_tail_reaches_the_terminal_rate_before_the_threshold():
    h, d_end = 0.5, 25.0
    ref = _landing_ref(tail_slip_rad_s=h)
    t_tail = h / d_end
    # at T the slip is at ε, and the whole last h was run at d_end
    assert ref.sample(0.40).slip_rad_s == pytest.approx(LOCKUP_SLIP_RAD_S, abs=1e-9)
    for tau in (0.40 - t_tail + 1e-4, 0.40 - t_tail / 2, 0.40 - 1e-4):
        assert ref.sample(tau).slip_rate_rad_s2 == pytest.approx(-d_end, abs=1e-6)
    assert ref.sample(0.40 - t_tail).slip_rad_s == pytest.approx(LOCKUP_SLIP_RAD_S + h, abs=1e-6)
    # without the tail the rate there is still far above d_end
    assert abs(_landing_ref().sample(0.40 - t_tail).slip_rate_rad_s2) > 1.5 * d_end
    # the price: a higher peak deceleration (same slip in less time)
    assert ref.peak_slip_deceleration_rad_s2 > _landing_ref().peak_slip_deceleration_rad_s2
    assert ref.rise_end_s == pytest.approx(0.3 * 0.40)
    assert ref.landing_start_s == pytest.approx(0.40 - 0.35 * 0.40 - t_tail)


def test_final_approach_sticks_at_a_small_rate_with_a_continuous_slope():
    d_end, off = 25.0, 0.1
    ref = _landing_ref(final_offset_rad_s=off, final_start_rad_s=0.5)
    start = ref.final_approach_start_s
    assert start is not None and start > 0.40  # below ε, after T
    before, after = ref.sample(start - 1e-6), ref.sample(start + 1e-6)
    assert before.slip_rad_s == pytest.approx(after.slip_rad_s, abs=1e-4)
    assert before.slip_rate_rad_s2 == pytest.approx(after.slip_rate_rad_s2, abs=1e-2)
    taus = np.linspace(start, start + 0.3, 3001)
    s = np.array([ref.sample(x).slip_rad_s for x in taus])
    k0 = int(np.argmax(s <= 0.0))
    assert s[k0] <= 0.0 < s[k0 - 1]
    rate_at_stick = abs(ref.sample(float(taus[k0])).slip_rate_rad_s2)
    assert rate_at_stick == pytest.approx(off * d_end / (0.5 + off), rel=0.02)  # δ_f/τ_f
    assert rate_at_stick < 0.2 * d_end
    assert s[-1] > -off  # approaches −δ_f, never below
    assert _landing_ref().final_approach_start_s is None


def test_landing_measures_the_output_torque_from_the_input_side():
    """Before the landing the torque channel sees the observer; in the landing, as the
    reference's deceleration falls, the output torque the input side's Q implies (the rigid
    post-lock model of the reference's end value), whatever the observer says."""
    ipc = InertiaPhaseControl(NOMINAL, 1, 2, "hinf", ts_s=TS, duration_s=0.40, profile="smooth_landing",
                              torque_profile="cosine", input_side_landing_rad_s2=60.0)
    p = ipc.params
    t_d, t_c, observer = 100.0, 90.0, 123.0
    ipc.start(0.0, 130.0, p.i_on * t_c, t_d, t_c, 0.0, driver_input_torque_nm=t_d)
    ref = ipc.reference
    assert ref is not None and ref.landing_start_s is not None
    seen = []
    slip = 130.0
    for k in range(int(0.40 / TS) + 1):
        tau = k * TS
        r = ref.sample(tau)
        t_in = t_c + p.j_in * r.slip_rate_rad_s2  # the input side of a clutch carrying t_c
        seen.append((tau, r.slip_rate_rad_s2, ipc.landing_torque_measurement(tau, r, slip, observer, t_in)))
        slip += TS * r.slip_rate_rad_s2
    q_model = p.post_lock_output_torque_nm(t_c, 0.0)
    for tau, rate, y in seen:
        if tau < ref.landing_start_s:
            assert y == observer
        else:
            w = 1.0 / (1.0 + (rate / 60.0) ** 2)
            assert y == pytest.approx((1.0 - w) * observer + w * q_model, abs=0.05 * abs(q_model - observer))
    # at the terminal rate (25 rad/s²) the input side has ≈ 85 % of the weight
    assert abs(seen[-1][2] - q_model) < 0.2 * abs(q_model - observer)
    assert ipc.landing_torque_measurement(0.2, ref.sample(0.2), slip, observer, None) == observer


def test_landing_torque_shift_is_common_mode_and_only_in_the_landing():
    """The landing correction moves both commands by the same Δ (the slip acceleration
    ``T_in − T_c`` is unchanged), is zero before the landing and integrates ``T_d − Q`` there,
    weighted by how far the reference's deceleration has fallen; off with ``τ_q = 0``."""
    t_d, q = 100.0, 110.0
    shifts = {}
    for tau_q in (0.0, 0.05):
        ipc = InertiaPhaseControl(NOMINAL, 1, 2, "hinf", ts_s=TS, duration_s=0.40, profile="smooth_landing",
                                  input_side_landing_rad_s2=60.0, landing_torque_tau_s=tau_q,
                                  landing_torque_rate_rad_s2=30.0)
        ipc.start(0.0, 130.0, 1000.0, t_d, 120.0, 0.0, driver_input_torque_nm=t_d)
        ref = ipc.reference
        assert ref is not None and ref.landing_start_s is not None
        ipc.input_side.value_nm = q  # the clutch carries 10 % more than the driver torque
        seen = []
        delta = 0.0
        for k in range(int(0.40 / TS) + 1):
            tau = k * TS
            r = ref.sample(tau)
            uff = np.array([50.0, 80.0])
            ipc._landing_torque_shift(tau, r, TS, uff)
            assert uff[0] - 50.0 == pytest.approx(uff[1] - 80.0)  # common mode
            if tau_q > 0.0 and tau >= ref.landing_start_s:
                delta += TS * (t_d - q) / tau_q / (1.0 + (r.slip_rate_rad_s2 / 30.0) ** 2)
            assert uff[0] - 50.0 == pytest.approx(delta)
            seen.append((tau, uff[0] - 50.0))
        shifts[tau_q] = seen
    assert all(d == 0.0 for _, d in shifts[0.0])
    before = [d for tau, d in shifts[0.05] if tau < 0.15]
    assert before and all(d == 0.0 for d in before)
    assert shifts[0.05][-1][1] < -1.0  # Q above T_d: both commands brought down by the end


def test_feedforward_takes_over_the_whole_inertia_deficit_ramped_in():
    """After the rise the feed-forward corrects its inertia torque by the deficit
    ``D = Ĵ_in ω̇_in,ref − (T_in,ff − T_c,ff)`` measured with the estimate: with ``deficit_ramp_s``
    = 0 only by its change since the end of the rise ``τ₁`` (zero at ``τ₁``), with a ramp by the
    whole deficit, the part ``D(τ₁)`` blended in linearly over the ramp (also zero at ``τ₁``:
    bumpless); nothing before ``τ₁``."""

    class HeavyInputSide:  # the estimator's answer: a true J_in 20 % above the calibration
        estimate_kg_m2 = 1.2 * NOMINAL.input_inertia_kg_m2

        def update(self, *args) -> None:
            pass

    runs = {}
    for ramp in (0.0, 0.05):
        ipc = InertiaPhaseControl(NOMINAL, 1, 2, "hinf", ts_s=TS, duration_s=0.40, profile="smooth_landing",
                                  input_side_landing_rad_s2=60.0, inertia_estimate=True, deficit_ramp_s=ramp)
        ipc.start(0.0, 130.0, 1000.0, 100.0, 120.0, 0.0, driver_input_torque_nm=100.0)
        ipc.inertia_estimator = HeavyInputSide()  # type: ignore[assignment]
        ref = ipc.reference
        assert ref is not None and ref.rise_end_s is not None
        corr = []
        for k in range(int(0.40 / TS) + 1):
            uff = np.zeros(2)
            ipc._landing_inertia_correction(k * TS, k * TS, uff, 300.0, 120.0, 100.0)
            corr.append((k * TS, float(uff[0]), float(uff[1])))
        runs[ramp] = (corr, ipc._landing_inertia[1], ipc._inertia_known_s)
    (plain, d1_plain, t1), (ramped, d1, t1_r) = runs[0.0], runs[0.05]
    assert t1 == t1_r and d1 == d1_plain
    assert abs(d1) > 1.0  # a heavy input side: a real deficit at τ₁ (N·m)
    assert any(tau > t1 + 0.05 for tau, _, _ in ramped)  # the ramp is complete within the phase
    for (tau, c0, c0_clutch), (_, c, c_clutch) in zip(plain, ramped):
        assert c0_clutch == 0.0 and c_clutch == 0.0  # only the input-torque feed-forward moves
        if tau < t1 - 1e-12:
            assert c0 == 0.0 and c == 0.0
            continue
        w = min(1.0, (tau - t1) / 0.05)
        assert c - c0 == pytest.approx(w * d1, abs=1e-9)
    at_t1 = next(c for tau, c, _ in ramped if abs(tau - t1) < 1e-12)
    assert at_t1 == pytest.approx(0.0, abs=1e-9)
