"""Runtime stepper, anti-windup, references, feed-forward, observer, clutch map, PD and the
inertia-phase composite in closed loop on the linear control model with one sample of delay."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg as sla

from tcu_design.design import design_inertia_controller
from tcu_design.linear_sim import simulate_inertia_phase
from tcu_design.model import DrivelineParams, control_model
from tcu_design.observer import design_observer
from tcu_design.pd import default_pd_gains
from tcu_service.calibration import NOMINAL, ClutchMapCalibration
from tcu_service.control.clutchmap import ClutchMap
from tcu_service.control.feedforward import FeedForward
from tcu_service.control.inertia import InertiaPhaseControl
from tcu_service.control.pd import DecentralisedPD
from tcu_service.control.reference import InertiaReference
from tcu_service.control.runtime import DiscreteController

INF2 = np.array([np.inf, np.inf])


@pytest.fixture(scope="module")
def design():
    return design_inertia_controller(NOMINAL, 1, 2, 0.01)


@pytest.fixture(scope="module")
def params():
    return DrivelineParams.from_calibration(NOMINAL, 1, 2)


# ---------------------------------------------------------------- runtime stepper

def test_stepper_matches_forced_response(design):
    K = design.K
    rng = np.random.default_rng(1)
    N = 300
    t = np.arange(N) * K.dt
    U = np.vstack([5.0 * rng.standard_normal(N), 50.0 * rng.standard_normal(N)])
    x0 = rng.standard_normal(K.nstates)
    ref = control.forced_response(K, T=t, U=U, X0=x0)
    dc = DiscreteController(K)
    dc.x = x0.copy()
    out = np.array([dc.step(U[:, k], -INF2, INF2) for k in range(N)]).T
    np.testing.assert_allclose(out, np.asarray(ref.outputs), rtol=1e-9, atol=1e-9)


def test_stepper_feedforward_and_limits(design):
    dc = DiscreteController(design.K)
    u = dc.step(np.zeros(2), np.array([-10.0, 0.0]), np.array([10.0, 50.0]), u_ff=np.array([30.0, -5.0]))
    assert u.tolist() == [10.0, 0.0]
    assert dc.saturated.all()
    with pytest.raises(ValueError):
        DiscreteController(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]))


def test_antiwindup_keeps_state_bounded_when_saturated_1s(design):
    e = np.array([20.0, 200.0])  # large, persistent error
    lo, hi = np.array([-5.0, 0.0]), np.array([5.0, 5.0])
    aw = DiscreteController(design.K)
    naive = DiscreteController(design.K, antiwindup_gain=np.zeros((design.K.nstates, 2)))
    assert aw.antiwindup_spectral_radius < 1.0
    norms, nnorms, sat = [], [], []
    for _ in range(100):  # 1 s at 10 ms
        ua = aw.step(e, lo, hi)
        naive.step(e, lo, hi)
        norms.append(np.linalg.norm(aw.x))
        nnorms.append(np.linalg.norm(naive.x))
        sat.append(aw.saturated.copy())
    assert np.all(sat[30:])  # both outputs saturated (all but the first few samples)
    assert abs(norms[-1] - norms[49]) < 0.02 * norms[-1]  # converged, not growing
    assert nnorms[-1] - nnorms[49] > 0.25 * nnorms[49]  # without anti-windup the integrators keep winding up
    assert max(norms) < 1.2 * norms[-1]  # with it the state settles to a bounded value
    # after the limits are released with zero error the output returns near the limit, not far off
    u = aw.step(np.zeros(2), -INF2, INF2)
    un = naive.step(np.zeros(2), -INF2, INF2)
    assert np.max(np.abs(u - ua)) < 0.2 * np.max(np.abs(un - ua))


def test_bumpless_reset(design):
    dc = DiscreteController(design.K)
    u0, e0 = np.array([-12.0, 37.0]), np.array([0.5, -3.0])
    dc.reset(u0, e0)
    u1 = dc.step(e0, -INF2, INF2)
    np.testing.assert_allclose(u1, u0, atol=1e-9)
    u2 = dc.step(e0, -INF2, INF2)
    assert np.max(np.abs(u2 - u0)) < 0.05 * np.max(np.abs(u0)) + 1.0


# ---------------------------------------------------------------- references and feed-forward

def test_reference_shape():
    r = InertiaReference(134.0, 917.0, 0.40, profile="smoothstep", torque_rise_fraction=0.15)
    s0, send = r.sample(0.0), r.sample(0.40)
    assert s0.slip_rad_s == 134.0 and send.slip_rad_s == 0.0
    assert s0.slip_rate_rad_s2 == 0.0 and send.slip_rate_rad_s2 == 0.0
    assert r.sample(0.3999).slip_rate_rad_s2 == pytest.approx(0.0, abs=2.0)  # zero slip accel at lock-up
    t = np.linspace(0.0, 0.4, 401)
    decel = np.array([-r.sample(x).slip_rate_rad_s2 for x in t])
    k = int(np.argmax(decel))
    assert t[k] == pytest.approx(0.2, abs=0.002)
    assert np.all(np.diff(decel[:k]) >= 0) and np.all(np.diff(decel[k:]) <= 0)
    assert decel.max() == pytest.approx(r.peak_slip_deceleration_rad_s2)
    to = np.array([r.sample(x).output_torque_nm for x in t])
    assert np.all(np.diff(to[:200]) > 0) and np.all(np.diff(to[201:]) < 0)
    assert to[200] == pytest.approx(917.0 * 1.15)
    assert to[-1] == pytest.approx(917.0)
    # derivatives consistent with finite differences
    h = 1e-6
    for x in (0.05, 0.17, 0.33):
        a, b = r.sample(x), r.sample(x + h)
        assert (b.slip_rad_s - a.slip_rad_s) / h == pytest.approx(a.slip_rate_rad_s2, rel=1e-4, abs=1e-3)
        assert (b.output_torque_nm - a.output_torque_nm) / h == pytest.approx(a.output_torque_rate_nm_s, rel=1e-4, abs=1e-2)
    assert InertiaReference(134.0, 917.0, 0.6, profile="smoothstep").sample(0.3).slip_rad_s == pytest.approx(67.0)
    with pytest.raises(ValueError):
        InertiaReference(134.0, 917.0, 0.0)


@pytest.mark.parametrize("slip0", [60.0, 134.0, 250.0])
def test_soft_landing_reference(slip0):
    """Deceleration rises, holds, then falls with the slip: ε (10 rpm) is reached exactly at T with
    a slip rate ≤ 50 rad/s² (the lock-up KPI), and the torque ends at the post-lock value."""
    T, eps = 0.40, 10 * 2 * np.pi / 60
    r = InertiaReference(slip0, 1160.0, T, final_output_torque_nm=824.0)
    assert r._landing is not None
    t = np.linspace(0.0, T, 4001)
    samples = [r.sample(x) for x in t]
    slip = np.array([s.slip_rad_s for s in samples])
    rate = np.array([s.slip_rate_rad_s2 for s in samples])
    assert np.all(np.diff(slip) < 0)
    assert slip[-2] == pytest.approx(eps, abs=0.01)
    assert abs(rate[-2]) <= 50.0
    assert np.max(np.abs(np.diff(rate))) < 0.01 * r.peak_slip_deceleration_rad_s2  # continuous rate
    assert rate[0] == 0.0 and -rate.min() == pytest.approx(r.peak_slip_deceleration_rad_s2, rel=1e-3)
    to = np.array([s.output_torque_nm for s in samples])
    assert to[0] == 1160.0 and to[-1] == pytest.approx(824.0, abs=0.5)
    assert r.sample(T + 0.05).output_torque_nm == 824.0 and r.sample(T + 0.2).slip_rad_s < 0.0
    h = 1e-6
    for x in (0.05, 0.2, 0.35):
        a, b = r.sample(x), r.sample(x + h)
        assert (b.slip_rad_s - a.slip_rad_s) / h == pytest.approx(a.slip_rate_rad_s2, rel=1e-4, abs=1e-3)
        assert (b.output_torque_nm - a.output_torque_nm) / h == pytest.approx(a.output_torque_rate_nm_s, rel=1e-4, abs=1e-2)


def test_small_slip_falls_back_to_smoothstep():
    r = InertiaReference(3.0, 900.0, 0.40)
    assert r._landing is None and r.sample(0.2).slip_rad_s == pytest.approx(1.5)


def test_post_lock_torque_is_rigid_body_share(params):
    t_in, load = 100.0, 30.0
    to = params.post_lock_output_torque_nm(t_in, load)
    j = params.j_v + params.j_t + params.j_in * params.i_on**2
    assert to == pytest.approx(load + params.j_v * (params.i_on * t_in - load) / j)
    assert load < to < params.i_on * t_in


def test_feedforward_inverts_the_model(params):
    """Open loop, no delay, 1 ms: FF torques drive the nominal model along the references."""
    r = InertiaReference(134.0, params.torque_gain_clutch * 100.0, 0.40)
    ff = FeedForward(params)
    m = control_model(params)
    h = 1e-3
    Bu = m.B[:, [0, 2]]
    M = sla.expm(np.block([[m.A, Bu], [np.zeros((2, 5))]]) * h)
    x = np.array([134.0, 0.0, r.initial_output_torque_nm])
    worst_s, worst_t = 0.0, 0.0
    for k in range(400):
        u = np.array(ff.torques(r.sample((k + 0.5) * h)))
        x = M[:3, :3] @ x + M[:3, 3:] @ u
        ref = r.sample((k + 1) * h)
        worst_s = max(worst_s, abs(x[0] - ref.slip_rad_s))
        worst_t = max(worst_t, abs(x[2] - ref.output_torque_nm))
    assert worst_s < 1.0 and worst_t < 30.0
    ti, tc = ff.torques(r.sample(0.2))
    ti7, tc7 = FeedForward(params, 0.3).torques(r.sample(0.2))
    assert (ti7, tc7) == pytest.approx((0.7 * ti, 0.7 * tc))


# ---------------------------------------------------------------- observer

def _simulate_shaft(obs, j_o, tau_true, tau_given, road_true, road_given, n_steps, locked_gear=None, x0=None,
                    adapt=True, quantum=0.0):
    """Output shaft + drive shaft + vehicle at 1 ms, observer at 10 ms; returns (true T_o, estimate)."""
    k, c, j_v = NOMINAL.shaft_stiffness_nm_rad, NOMINAL.shaft_damping_nm_s_rad, NOMINAL.vehicle_inertia_kg_m2
    A = np.array([[-c / j_o, c / j_o, -k / j_o], [c / j_v, -c / j_v, k / j_v], [1.0, -1.0, 0.0]])
    B = np.array([[1 / j_o, 0.0], [0.0, -1 / j_v], [0.0, 0.0]])
    M = sla.expm(np.block([[A, B], [np.zeros((2, 5))]]) * 1e-3)
    x = np.array([30.0, 30.0, 0.0]) if x0 is None else x0
    out = []
    for i in range(n_steps):
        for _ in range(10):
            x = M[:3, :3] @ x + M[:3, 3:] @ np.array([tau_true(i), road_true])
        w_o, w_w = (x[0], x[1]) if quantum <= 0 else (np.round(x[0] / quantum) * quantum,
                                                      np.round(x[1] / quantum) * quantum)
        est = obs.update(w_o, w_w, tau_given(i), road_given, locked_gear=locked_gear, adapt=adapt)
        out.append((k * x[2] + c * (x[0] - x[1]), est))
    return np.array(out), x


def test_observer_converges_unbiased_with_clutch_torque_error():
    obs = design_observer(NOMINAL, 0.01, 1, 2)
    assert 60.0 <= obs.bandwidth_rad_s <= 100.0
    j_t = NOMINAL.transmission_inertia_kg_m2(1, 2)
    i2 = NOMINAL.overall_ratio(2)
    obs.reset(30.0, 30.0, 0.0)
    true_tau = lambda i: i2 * (100.0 + 15.0 * math.sin(2 * math.pi * 1.5 * i * 0.01))  # known torque, varying
    given_tau = lambda i: 0.8 * true_tau(i)  # clutch friction 20 % lower than believed
    res, _ = _simulate_shaft(obs, j_t, true_tau, given_tau, 50.0, 50.0, 150)
    err = res[:, 1] - res[:, 0]
    assert np.max(np.abs(err[60:])) < 0.03 * 1000.0  # within 3 % of ~900 N·m after 0.6 s
    # constant torque: steady state unbiased
    obs2 = design_observer(NOMINAL, 0.01, 1, 2)
    obs2.reset(30.0, 30.0, 500.0)
    res2, _ = _simulate_shaft(obs2, j_t, lambda i: i2 * 100.0, lambda i: 0.7 * i2 * 100.0, 50.0, 50.0, 150)
    assert res2[-1, 1] == pytest.approx(res2[-1, 0], rel=2e-3)
    assert obs2.disturbance_nm == pytest.approx(0.3 * i2 * 100.0, rel=0.02)
    # without the disturbance state the estimate would follow the wrong torque: check it is needed
    assert abs(0.7 * i2 * 100.0 - res2[-1, 0]) > 100.0


def test_observer_locked_mode_estimates_road_load_then_keeps_it():
    obs = design_observer(NOMINAL, 0.01, 1, 2)
    i2 = NOMINAL.overall_ratio(2)
    j_eff = NOMINAL.transmission_inertia_kg_m2(1, 2) + i2**2 * NOMINAL.input_inertia_kg_m2
    obs.reset(30.0, 30.0, 0.0)
    res, x = _simulate_shaft(obs, j_eff, lambda i: i2 * 80.0, lambda i: i2 * 80.0, 250.0, 100.0, 200, locked_gear=2)
    assert res[-1, 1] == pytest.approx(res[-1, 0], rel=2e-3)  # road-load error absorbed
    # now slipping with an exact clutch torque: the frozen road-load correction keeps it unbiased
    j_t = NOMINAL.transmission_inertia_kg_m2(1, 2)
    res2, _ = _simulate_shaft(obs, j_t, lambda i: i2 * 90.0, lambda i: i2 * 90.0, 250.0, 100.0, 150, x0=x)
    assert res2[-1, 1] == pytest.approx(res2[-1, 0], rel=5e-3)


def test_observer_freezes_settled_mean_of_road_load_correction():
    """The slipping phase freezes the running mean of the locked-mode correction, not the last
    (noisy, or torque-phase-contaminated) sample (docs/RESULTS.md §6)."""
    i2 = NOMINAL.overall_ratio(2)
    j_eff = NOMINAL.transmission_inertia_kg_m2(1, 2) + i2**2 * NOMINAL.input_inertia_kg_m2
    j_t = NOMINAL.transmission_inertia_kg_m2(1, 2)
    # 1) wheel speed quantised as on CAN (0.03125 km/h): single samples of d are noisy
    obs = design_observer(NOMINAL, 0.01, 1, 2)
    obs.reset(30.0, 30.0, 0.0)
    q = 0.03125 / 3.6 / NOMINAL.wheel_radius_m
    _, x = _simulate_shaft(obs, j_eff, lambda i: i2 * 80.0, lambda i: i2 * 80.0, 250.0, 100.0, 120,
                           locked_gear=2, quantum=q)
    mean = obs.wheel_correction_nm
    obs.update(x[0], x[1], i2 * 80.0, 100.0, locked_gear=None)
    assert obs.frozen_other == pytest.approx(mean)
    assert abs(mean + 150.0) < 10.0  # the true correction (road load 250 vs 100 believed)
    # 2) torque-phase samples (adapt=False) with a wrong τ move d but not the frozen value
    obs = design_observer(NOMINAL, 0.01, 1, 2)
    obs.reset(30.0, 30.0, 0.0)
    _, x = _simulate_shaft(obs, j_eff, lambda i: i2 * 80.0, lambda i: i2 * 80.0, 250.0, 100.0, 150, locked_gear=2)
    settled = obs.wheel_correction_nm
    assert settled == pytest.approx(-150.0, rel=0.02)
    _, x = _simulate_shaft(obs, j_eff, lambda i: i2 * 80.0, lambda i: i2 * 110.0, 250.0, 100.0, 10,
                           locked_gear=2, x0=x, adapt=False)
    assert abs(obs.disturbance_nm - settled) > 30.0
    res, _ = _simulate_shaft(obs, j_t, lambda i: i2 * 90.0, lambda i: i2 * 90.0, 250.0, 100.0, 100, x0=x)
    assert obs.frozen_other == pytest.approx(settled)
    assert res[-1, 1] == pytest.approx(res[-1, 0], rel=5e-3)


# ---------------------------------------------------------------- clutch map

def test_clutch_map_round_trip_and_monotone():
    cm = ClutchMap(ClutchMapCalibration())
    assert cm.capacity_nm == pytest.approx(0.30 * 2 * 0.095 * 5300.0)
    x = np.linspace(2.5001, 12.0, 500)
    T = np.array([cm.torque_nm(v) for v in x])
    assert np.all(np.diff(T) > 0)
    back = np.array([cm.position_mm(t) for t in T])
    np.testing.assert_allclose(back, x, atol=1e-9)
    for t in np.linspace(0.01, cm.capacity_nm, 200):
        assert cm.torque_nm(cm.position_mm(t)) == pytest.approx(t, rel=1e-10, abs=1e-9)
    assert cm.position_mm(0.0) == pytest.approx(2.3) and cm.position_mm(-50.0) == pytest.approx(2.3)
    assert cm.position_mm(1e6) == 12.0
    assert cm.torque_nm(-1.0) == 0.0 and cm.torque_nm(2.0) == 0.0 and cm.torque_nm(20.0) == cm.capacity_nm
    lin = ClutchMap(ClutchMapCalibration(linear_fraction=1.0))
    assert lin.torque_nm(lin.position_mm(100.0)) == pytest.approx(100.0)
    with pytest.raises(ValueError):
        ClutchMap(ClutchMapCalibration(linear_fraction=0.0))


# ---------------------------------------------------------------- PD

def test_pd_bumpless_and_limits(params):
    pd = DecentralisedPD(default_pd_gains(params), 0.01)
    pd.reset(np.array([5.0, -7.0]), np.array([1.0, 10.0]))
    u = pd.step(np.array([1.0, 10.0]), -INF2, INF2, u_ff=np.array([100.0, 100.0]))
    np.testing.assert_allclose(u, [105.0, 93.0])
    u = pd.step(np.array([1e3, 1e4]), np.array([-70.0, 0.0]), np.array([270.0, 300.0]))
    assert u.tolist() == [270.0, 300.0]


# ---------------------------------------------------------------- inertia phase, closed loop

@pytest.fixture(scope="module")
def runs():
    out = {}
    for kind in ("hinf", "pd"):
        for ffe in (0.0, 0.3):
            out[kind, ffe] = simulate_inertia_phase(InertiaPhaseControl(NOMINAL, 1, 2, kind, ffe))
    return out


@pytest.mark.parametrize("kind", ["hinf", "pd"])
@pytest.mark.parametrize("ffe", [0.0, 0.3])
def test_inertia_phase_completes_in_time(runs, kind, ffe):
    r = runs[kind, ffe]
    assert r.slip_rad_s[0] == pytest.approx(134.0)
    assert r.done_time_s is not None and not r.timed_out
    assert r.done_time_s == pytest.approx(0.40, abs=0.035)
    # locked, a zero crossing counts as stuck; after the reference has landed ≤ 3 × 10 rpm is
    # handed to the lock-up clamp (InertiaPhaseControl.landing_accept_factor)
    assert -3.0 < r.slip_rad_s[-1] < 3 * 10 * 2 * math.pi / 60
    # bumpless: the first command equals the torques at the start
    assert r.input_torque_cmd_nm[0] == pytest.approx(100.0) and r.clutch_torque_cmd_nm[0] == pytest.approx(100.0)


def test_inertia_phase_tracking_hinf(runs):
    for ffe in (0.0, 0.3):
        r = runs["hinf", ffe]
        # soft-landing slip profile (rise, hold, landing): ~1 % of the 134 rad/s initial slip
        assert r.slip_rms_error_rad_s < (2.0 if ffe == 0 else 5.0)
        assert r.torque_rms_error_nm < (5.0 if ffe == 0 else 30.0)  # of ~1000 N·m


def test_hinf_clearly_better_than_pd_with_ff_error(runs):
    assert runs["hinf", 0.3].torque_rms_error_nm < 0.3 * runs["pd", 0.3].torque_rms_error_nm
    # nominal: PD tuned to match the H∞ tracking
    assert runs["pd", 0.0].torque_rms_error_nm < 5.0 and runs["pd", 0.0].slip_rms_error_rad_s < 1.0


def test_inertia_phase_robust_plant_corner():
    ctrl = InertiaPhaseControl(NOMINAL, 1, 2, "hinf", 0.3)
    true = ctrl.params.scaled(1.3, 0.7, 1.3, 0.7)
    r = simulate_inertia_phase(ctrl, params=true)
    assert r.done_time_s is not None and r.done_time_s == pytest.approx(0.40, abs=0.05)


def test_inertia_phase_respects_limits_and_2_3_shift():
    ctrl = InertiaPhaseControl(NOMINAL, 2, 3, "hinf", 0.0)
    r = simulate_inertia_phase(ctrl, initial_slip_rad_s=80.0, input_torque_limits_nm=(40.0, 150.0),
                               clutch_capacity_nm=120.0)
    assert np.all(r.input_torque_cmd_nm >= 40.0 - 1e-9) and np.all(r.input_torque_cmd_nm <= 150.0 + 1e-9)
    assert np.all(r.clutch_torque_cmd_nm >= 0.0) and np.all(r.clutch_torque_cmd_nm <= 120.0 + 1e-9)
    assert r.done_time_s is not None


def test_inertia_phase_api_errors():
    with pytest.raises(ValueError):
        InertiaPhaseControl(NOMINAL, 1, 2, "lqr")  # type: ignore[arg-type]
    c = InertiaPhaseControl(NOMINAL, 1, 2)
    with pytest.raises(RuntimeError):
        c.step(0.0, 100.0, 900.0, 200.0, -50.0, 300.0)
    c.start(1.0, 134.0, 917.0, 100.0, 100.0)
    cmd = c.step(1.0, 134.0, 917.0, 270.0, -70.0, 300.0)
    assert (cmd.input_torque_nm, cmd.oncoming_clutch_torque_nm) == pytest.approx((100.0, 100.0))
    assert cmd.slip_ref_rad_s == 134.0 and not cmd.done
    # time-out: slip never comes down
    for k in range(1, 80):
        cmd = c.step(1.0 + 0.01 * k, 134.0, 917.0, 270.0, -70.0, 300.0)
    assert cmd.done and cmd.timed_out


def test_cosine_torque_profile_over_its_own_duration():
    from tcu_service.control.reference import InertiaReference

    ref = InertiaReference(130.0, 1200.0, 0.34, 0.0, final_output_torque_nm=820.0,
                           torque_profile="cosine", torque_duration_s=0.40)
    assert ref.sample(0.0).output_torque_nm == 1200.0
    assert ref.sample(0.0).output_torque_rate_nm_s == 0.0
    assert ref.sample(0.20).output_torque_nm == pytest.approx(1010.0)
    # the torque transition continues after the slip reference (0.34 s) and ends at 0.40 s
    assert ref.sample(0.37).output_torque_nm > 820.0
    assert ref.sample(0.40).output_torque_nm == 820.0
    peak = max(abs(ref.sample(0.001 * i).output_torque_rate_nm_s) for i in range(400))
    assert peak == pytest.approx(math.pi / 2 * 380.0 / 0.40, rel=1e-3)
