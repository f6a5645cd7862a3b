"""Physics tests of the plant emulator's driveline, actuators and sensors.

Each test compares with a value computed here from first principles and the plant's own true
parameters, so a wrong inertia referral, ratio, sign or booking makes it fail.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant_emulator.actuators import ClutchActuator, TorqueActuator, friction_coefficient
from plant_emulator.driveline import (
    DrivelineMode,
    DrivelineTorques,
    InitialState,
    Plant,
    PlantInputs,
    rhs,
)
from plant_emulator.params import PlantParams
from plant_emulator.sensors import RESOLUTION

P = PlantParams()
KMH = 1 / 3.6


def run(plant: Plant, u, t0: float, duration: float, every=None):
    """Step ``plant`` for ``duration`` s; ``u`` is PlantInputs or a function of time."""
    n = int(round(duration / plant.params.dt_s))
    t = t0
    out = []
    for _ in range(n):
        plant.step(t, u(t) if callable(u) else u)
        t += plant.params.dt_s
        if every is not None:
            out.append(every(plant))
    return t, out


def analytic_fixed_gear_accel(p: PlantParams, gear: int, t_in: float, v_m_s: float) -> float:
    """Vehicle acceleration in a fixed gear: all inertias referred to the wheels, road load."""
    i = p.overall_ratio(gear)
    j_tot = (p.vehicle_mass_kg * p.wheel_radius_m**2 + p.wheels_inertia_kg_m2 + p.output_inertia_kg_m2
             + i * i * (p.input_inertia_kg_m2 + p.shaft_inertia_kg_m2))
    alpha = math.atan(p.road_grade_pct / 100)
    f_load = (p.vehicle_mass_kg * p.gravity_m_s2 * (p.rolling_resistance * math.cos(alpha) + math.sin(alpha))
              + 0.5 * p.air_density_kg_m3 * p.drag_coefficient * p.frontal_area_m2 * v_m_s * abs(v_m_s))
    return p.wheel_radius_m * (i * t_in - p.wheel_radius_m * f_load) / j_tot


# ----------------------------------------------------------------------------------------------
# fixed gear, constant torque
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "gear, te, tm, overrides",
    [
        (1, 60.0, 40.0, {}),
        (2, 100.0, 20.0, {"road_grade_pct": 6.0}),
        (3, 147.0, 0.0, {"vehicle_mass_kg": 1800.0, "shaft_stiffness_nm_rad": 5000.0}),
        (6, 80.0, 30.0, {}),
    ],
)
def test_fixed_gear_constant_torque_acceleration(gear, te, tm, overrides):
    p = P.with_overrides(overrides)
    v0 = {1: 21.0, 2: 35.0, 3: 50.0, 6: 110.0}[gear]
    plant = Plant(p, InitialState(gear=gear, vehicle_speed_kmh=v0, engine_torque_nm=te, motor_torque_nm=tm))
    k = p.shaft_of_gear(gear)
    u = PlantInputs(te, tm, 12.0 if k == 1 else 0.0, 12.0 if k == 2 else 0.0,
                    gear if k == 1 else 0, gear if k == 2 else 0)
    errs = []

    def sample(pl):
        tr = pl.truth()
        return tr.vehicle_accel_m_s2, tr.vehicle_speed_m_s

    _, samples = run(plant, u, 0.0, 1.5, every=sample)
    for a, v in samples[300::100]:  # after 0.3 s (drive-shaft transient from the speed change)
        ref = analytic_fixed_gear_accel(p, gear, te + tm, v)
        errs.append(abs(a - ref) / abs(ref))
    tr = plant.truth()
    assert tr.clutch1_locked == (k == 1) and tr.clutch2_locked == (k == 2)
    assert tr.clutch1_transitions == 0 and tr.clutch2_transitions == 0
    assert max(errs) < 0.01, f"max relative acceleration error {max(errs):.2e}"
    print(f"gear {gear}: max accel error {max(errs):.2e}")


# ----------------------------------------------------------------------------------------------
# coast-down
# ----------------------------------------------------------------------------------------------
def coast_inputs(_t=0.0):
    return PlantInputs(0.0, 0.0, 0.0, 0.0, 0, 0)


def test_coastdown_follows_road_load():
    p = P
    m_eff = (p.vehicle_inertia_kg_m2 + p.output_inertia_kg_m2) / p.wheel_radius_m**2
    a_roll = p.vehicle_mass_kg * p.gravity_m_s2 * p.rolling_resistance
    b_aero = 0.5 * p.air_density_kg_m3 * p.drag_coefficient * p.frontal_area_m2
    # instantaneous deceleration at points over the speed range
    worst = 0.0
    for v_kmh in (130.0, 100.0, 70.0, 40.0, 15.0, 5.0):
        plant = Plant(p, InitialState(coast=True, vehicle_speed_kmh=v_kmh))
        _, s = run(plant, coast_inputs, 0.0, 0.5, every=lambda pl: (pl.truth().vehicle_accel_m_s2,
                                                                  pl.truth().vehicle_speed_m_s))
        for a, v in s[100::50]:
            ref = -(a_roll + b_aero * v * v) / m_eff
            worst = max(worst, abs(a - ref) / abs(ref))
        tr = plant.truth()
        assert not tr.clutch1_locked and not tr.clutch2_locked
        assert tr.clutch1_torque_nm == 0.0 and tr.clutch2_torque_nm == 0.0
    assert worst < 0.02, f"coast-down deceleration error {worst:.2e}"
    # speed trajectory over 100 s against the closed form of m v' = -(A + B v²)
    plant = Plant(p, InitialState(coast=True, vehicle_speed_kmh=120.0))
    v0 = 120.0 * KMH
    _, s = run(plant, coast_inputs, 0.0, 100.0, every=None)
    t = 100.0
    q = math.sqrt(a_roll / b_aero)
    v_ref = q * math.tan(math.atan(v0 / q) - math.sqrt(a_roll * b_aero) * t / m_eff)
    v = plant.truth().vehicle_speed_m_s
    assert abs(v - v_ref) / v_ref < 0.02, (v, v_ref)
    print(f"coast-down: max decel error {worst:.2e}; v(100 s) {v:.3f} vs {v_ref:.3f} m/s")


# ----------------------------------------------------------------------------------------------
# energy balance over a scripted 1→2 shift
# ----------------------------------------------------------------------------------------------
def scripted_upshift(p: PlantParams):
    """Open-loop 1→2 power-on upshift: preselect, torque handover c1→c2, inertia phase, lock-up."""
    mu_n_r = p.clutch_friction_coefficient * p.clutch_friction_faces * p.clutch_mean_radius_m
    x_c2_slip = p.clutch_position_for_force_mm(130.0 / mu_n_r)  # ≈130 N·m while slipping
    x_kiss = p.clutch_kiss_point_mm
    t_pre, t_tq, t_tq_end = 0.05, 0.30, 0.45

    state = {"locked_at": None}

    def u(t: float) -> PlantInputs:
        te, tm = 60.0, 40.0
        g1, g2 = 1, 0
        c1, c2 = 12.0, 0.0
        if t >= t_pre:
            g2 = 2
        if t >= t_tq:  # torque phase: c2 from kiss point to its slipping position, c1 opens
            s = min(1.0, (t - t_tq) / (t_tq_end - t_tq))
            c2 = x_kiss + s * (x_c2_slip - x_kiss)
            c1 = 12.0 * (1.0 - s) if s < 1.0 else 0.0
        if t >= t_tq_end:  # inertia phase: motor torque reduced
            tm = -10.0
        if state["locked_at"] is not None:
            tm = 40.0
            c2 = 12.0
            g1 = 0
        return PlantInputs(te, tm, c1, c2, g1, g2)

    return u, state


def kinetic(p: PlantParams, tr) -> float:
    return 0.5 * (p.input_inertia_kg_m2 * tr.engine_speed_rad_s**2
                  + p.shaft_inertia_kg_m2 * (tr.input_shaft1_speed_rad_s**2 + tr.input_shaft2_speed_rad_s**2)
                  + p.output_inertia_kg_m2 * tr.output_shaft_speed_rad_s**2
                  + p.vehicle_inertia_kg_m2 * tr.wheel_speed_rad_s**2)


def test_energy_balance_full_upshift_1_2():
    p = P
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0, engine_torque_nm=60.0, motor_torque_nm=40.0))
    u, state = scripted_upshift(p)
    tr0 = plant.truth()
    e0 = kinetic(p, tr0) + 0.5 * p.shaft_stiffness_nm_rad * tr0.shaft_twist_rad**2
    t = 0.0
    max_slip2 = 0.0
    heat2 = [0.0]
    lock2_changes = 0
    prev_lock2 = False
    while t < 1.6:
        plant.step(t, u(t))
        t += p.dt_s
        tr = plant.truth()
        max_slip2 = max(max_slip2, tr.slip2_rad_s)
        if not tr.clutch2_locked:
            heat2[0] += tr.clutch2_torque_nm * tr.slip2_rad_s * p.dt_s
        if tr.clutch2_locked != prev_lock2:
            lock2_changes += 1
            prev_lock2 = tr.clutch2_locked
            if tr.clutch2_locked and state["locked_at"] is None:
                state["locked_at"] = t
    tr = plant.truth()
    assert state["locked_at"] is not None, "clutch 2 never locked"
    assert 0.6 < state["locked_at"] < 1.3
    assert lock2_changes == 1, "clutch 2 chattered"
    assert tr.shaft2_gear == 2 and tr.shaft1_gear == 0 and not tr.clutch1_locked
    assert max_slip2 > 120.0  # the on-coming slip of the reference shift (≈134 rad/s)
    e1 = kinetic(p, tr) + 0.5 * p.shaft_stiffness_nm_rad * tr.shaft_twist_rad**2
    losses = tr.clutch_energy_j + tr.synchro_energy_j + tr.damping_loss_j + tr.road_load_work_j
    residual = tr.work_in_j - (e1 - e0) - losses
    assert tr.clutch_energy_j > 3000.0  # the shift dissipates kJ in clutch 2
    assert abs(tr.kinetic_energy_j - kinetic(p, tr)) < 1e-6 * kinetic(p, tr)
    rel = abs(residual) / tr.work_in_j
    assert rel < 0.01, f"energy residual {residual:.3f} J of {tr.work_in_j:.1f} J"
    # clutch heat equals ∫ T_c2 · slip2 dt (sampled), and heats clutch 2 (first-order thermal model)
    assert tr.clutch2_energy_j == pytest.approx(heat2[0], rel=0.01)
    rise = tr.clutch2_temp_c - p.ambient_temp_c
    assert rise == pytest.approx(tr.clutch2_energy_j / p.clutch_heat_capacity_j_k, rel=0.02)
    print(f"1→2 shift: lock at {state['locked_at']:.3f} s, clutch heat {tr.clutch_energy_j:.0f} J, "
          f"work in {tr.work_in_j:.0f} J, residual {residual:.2e} J ({rel:.1e})")


# ----------------------------------------------------------------------------------------------
# stick-slip: lock below capacity, slip above, no chatter
# ----------------------------------------------------------------------------------------------
def test_clutch_locks_below_capacity_slips_above_without_chatter():
    p = P
    mu_n_r = p.clutch_friction_coefficient * p.clutch_friction_faces * p.clutch_mean_radius_m
    static_cap = 60.0
    x = p.clutch_position_for_force_mm(static_cap / (p.clutch_static_peak_factor * mu_n_r))
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0, engine_torque_nm=40.0, motor_torque_nm=0.0))

    def te_of(t):
        if t < 0.3:
            return 40.0  # required ≈ 0.7·40 = 28 N·m < 60: locked
        if t < 0.5:
            return 40.0 + (t - 0.3) / 0.2 * 100.0  # up to 140 N·m: required ≈ 100 N·m > 60: slips
        if t < 0.8:
            return 140.0
        return 20.0  # below capacity again: slip decays to zero and locks

    events = []
    prev = [True]

    def sample(pl):
        tr = pl.truth()
        if tr.clutch1_locked != prev[0]:
            events.append((tr.time_s, tr.clutch1_locked, tr.clutch1_torque_nm))
            prev[0] = tr.clutch1_locked
        return tr

    u = lambda t: PlantInputs(te_of(t), 0.0, x, 0.0, 1, 0)  # noqa: E731
    _, trs = run(plant, u, 0.0, 2.0, every=sample)
    assert [e[1] for e in events] == [False, True], events
    t_unlock, t_lock = events[0][0], events[1][0]
    assert 0.3 < t_unlock < 0.5 and t_lock > 0.8
    # while locked the transmitted torque is within the static capacity; while slipping it is the
    # dynamic capacity and slip keeps one sign
    for tr in trs:
        if tr.clutch1_locked:
            assert abs(tr.clutch1_torque_nm) <= static_cap * 1.0001
        else:
            assert tr.slip1_rad_s >= 0.0
            assert tr.clutch1_torque_nm == pytest.approx(tr.clutch1_capacity_nm)
    # required torque just before the unlock was at the static capacity
    before = [tr for tr in trs if tr.time_s < t_unlock][-1]
    assert before.clutch1_torque_nm == pytest.approx(static_cap, rel=0.03)
    assert plant.truth().clutch1_transitions == 2
    print(f"stick-slip: unlock at {t_unlock:.3f} s, lock at {t_lock:.3f} s, transitions 2")


def test_stick_slip_cycle_with_compliant_drive_shaft():
    """A weak clutch (≈20 N·m) against a strong motor: slip, reversal, one stick phase per zero
    crossing. The stick phase is physical: at the crossing the drive shafts' twist is what the
    clutch must hold (the output side is light), and it breaks loose once the twist exceeds the
    static capacity. No numerical chatter: every stick lasts many steps and every slip phase is
    one-signed with the dynamic capacity."""
    p = P
    mu_n_r = p.clutch_friction_coefficient * p.clutch_friction_faces * p.clutch_mean_radius_m
    x = p.clutch_position_for_force_mm(20.0 / mu_n_r)
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0))
    _, trs = run(plant, PlantInputs(0.0, 150.0, x, 0.0, 1, 0), 0.0, 0.15, every=lambda pl: pl.truth())
    assert not trs[-1].clutch1_locked and trs[-1].slip1_rad_s > 20.0
    _, trs2 = run(plant, PlantInputs(0.0, -150.0, x, 0.0, 1, 0), 0.15, 0.5, every=lambda pl: pl.truth())
    trs += trs2
    phases = []  # (locked, n_steps, slip signs)
    for tr in trs:
        if not phases or phases[-1][0] != tr.clutch1_locked:
            phases.append([tr.clutch1_locked, 0, set()])
        phases[-1][1] += 1
        if not tr.clutch1_locked:
            phases[-1][2].add(tr.slip1_rad_s > 0.0)
            assert abs(tr.clutch1_torque_nm) == pytest.approx(tr.clutch1_capacity_nm)
        else:
            assert abs(tr.clutch1_torque_nm) <= p.clutch_static_peak_factor * tr.clutch1_capacity_nm * 1.0001
    assert plant.truth().clutch1_transitions == len(phases) - 1  # the initial lock is no event
    assert len(phases) <= 4, [(ph[0], ph[1]) for ph in phases]
    for locked, n, signs in phases:
        assert n >= 10, "stick or slip phase of less than 10 ms: chatter"
        if not locked:
            assert len(signs) == 1
    assert trs[-1].slip1_rad_s < -20.0
    print("stick-slip phases:", [(("lock" if ph[0] else "slip"), ph[1]) for ph in phases])


# ----------------------------------------------------------------------------------------------
# consistency with the control model (docs/DESIGN.md §2.2)
# ----------------------------------------------------------------------------------------------
def design_matrices(p: PlantParams):
    i1, i2 = p.overall_ratio(1), p.overall_ratio(2)
    j_in = p.input_inertia_kg_m2
    j_t = p.shaft_inertia_kg_m2 * (i1**2 + i2**2)
    j_v = p.vehicle_inertia_kg_m2
    k, c = p.shaft_stiffness_nm_rad, p.shaft_damping_nm_s_rad
    a = np.array([[0, 0, i2 / j_t], [0, 0, -(1 / j_t + 1 / j_v)], [0, k, -c * (1 / j_t + 1 / j_v)]])
    b = np.array([
        [1 / j_in, -(1 / j_in + i1 * i2 / j_t), -(1 / j_in + i2**2 / j_t)],
        [0, i1 / j_t, i2 / j_t],
        [0, c * i1 / j_t, c * i2 / j_t],
    ])
    return a, b, j_t


def test_jt_matches_tcu_calibration_formula():
    from tcu_service.calibration import Calibration

    _, _, j_t = design_matrices(P)
    assert j_t == pytest.approx(Calibration().transmission_inertia_kg_m2(1, 2), rel=1e-12)


@pytest.mark.parametrize("overrides", [{}, {"shaft_stiffness_nm_rad": 20000.0, "vehicle_mass_kg": 1200.0}])
def test_linearisation_matches_design_model(overrides):
    p = P.with_overrides(overrides)
    i1, i2 = p.overall_ratio(1), p.overall_ratio(2)
    k, c = p.shaft_stiffness_nm_rad, p.shaft_damping_nm_s_rad
    mode = DrivelineMode(shaft1_gear=1, shaft2_gear=2, clutch1_locked=False, clutch2_locked=False)
    w_w0 = 21.0 * KMH / p.wheel_radius_m

    def reduced(xr, ur):
        s, d, t_o = xr
        w_o = w_w0 + d
        x = (s + i2 * w_o, i1 * w_o, i2 * w_o, w_o, (t_o - c * d) / k, w_w0)
        u = DrivelineTorques(input_torque_nm=ur[0], clutch1_torque_nm=ur[1], clutch2_torque_nm=ur[2])
        dx = rhs(0.0, x, u, p, mode)
        dd = dx[3] - dx[5]
        return np.array([dx[0] - i2 * dx[3], dd, k * d + c * dd])

    x0 = np.array([134.0, 0.01, 300.0])  # inertia phase: slip 134 rad/s, T_o ≈ 300 N·m
    u0 = np.array([100.0, 0.0, 130.0])  # clutch 1 open, clutch 2 slipping at 130 N·m
    f0 = reduced(x0, u0)
    a_fd = np.zeros((3, 3))
    b_fd = np.zeros((3, 3))
    for j in range(3):
        h = 1e-3 * max(1.0, abs(x0[j]))
        e = np.zeros(3)
        e[j] = h
        a_fd[:, j] = (reduced(x0 + e, u0) - reduced(x0 - e, u0)) / (2 * h)
        e = np.zeros(3)
        e[j] = 1.0
        b_fd[:, j] = (reduced(x0, u0 + e) - reduced(x0, u0 - e)) / 2.0
    a_ref, b_ref, _ = design_matrices(p)
    worst = 0.0
    for m_fd, m_ref in ((a_fd, a_ref), (b_fd, b_ref)):
        scale = np.abs(m_ref).max()
        for idx in np.ndindex(3, 3):
            if m_ref[idx] == 0.0:
                assert abs(m_fd[idx]) < 1e-9 * scale, (idx, m_fd[idx])
            else:
                err = abs(m_fd[idx] - m_ref[idx]) / abs(m_ref[idx])
                worst = max(worst, err)
                assert err < 0.02, (idx, m_fd[idx], m_ref[idx])
    assert np.all(np.isfinite(f0))
    print(f"linearisation {overrides}: worst entry error {worst:.2e}")


def test_plant_step_follows_rhs_in_inertia_phase():
    """The stepped plant integrates the same model: one 1 ms step from an inertia-phase state
    matches an RK4 integration of :func:`rhs` with the same torques."""
    p = P
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0, preselected_gear=2))
    # hand-set an inertia-phase state: clutch 1 open, clutch 2 slipping
    plant._locked = [False, False]
    plant._cur_topo = None
    plant._clutch[0].position_mm = 0.0
    mu_n_r = p.clutch_friction_coefficient * p.clutch_friction_faces * p.clutch_mean_radius_m
    x2 = p.clutch_position_for_force_mm(130.0 / mu_n_r)
    plant._clutch[1].position_mm = x2
    w_o = plant._w[3]
    plant._w[0] = p.overall_ratio(2) * w_o + 134.0
    plant._engine.torque_nm, plant._motor.torque_nm = 60.0, 40.0
    x0 = (*plant._w, plant._th, plant._ww)
    t_c2 = friction_coefficient(p, 134.0, 80.0) * p.clutch_friction_faces * p.clutch_mean_radius_m * \
        p.clutch_clamp_force_n(x2)
    mode = DrivelineMode(1, 2, False, False)
    u = DrivelineTorques(100.0, 0.0, t_c2)
    h = p.dt_s
    x = np.array(x0)

    def f(xx):
        return np.array(rhs(0.0, tuple(xx), u, p, mode))

    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    x_ref = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    plant.step(0.0, PlantInputs(60.0, 40.0, 0.0, x2, 1, 2))
    x_plant = np.array((*plant._w, plant._th, plant._ww))
    d_ref, d_plant = x_ref - x, x_plant - x
    for j in (0, 3, 5):  # speed increments of IN, O, W
        assert d_plant[j] == pytest.approx(d_ref[j], rel=0.02), (j, d_plant[j], d_ref[j])


# ----------------------------------------------------------------------------------------------
# synchronizers
# ----------------------------------------------------------------------------------------------
def gear_sequence(plant, u, t0, duration, shaft):
    seq = []
    _, trs = run(plant, u, t0, duration, every=lambda pl: pl.truth())
    for tr in trs:
        g = tr.shaft1_gear if shaft == 1 else tr.shaft2_gear
        if not seq or seq[-1][1] != g:
            seq.append((tr.time_s, g))
    return seq, trs


def test_synchronizer_engagement_time():
    p = P
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0))
    tr0 = plant.truth()
    dw = tr0.input_shaft2_speed_rad_s - p.overall_ratio(2) * tr0.output_shaft_speed_rad_s
    assert dw == pytest.approx(134.0, abs=2.0)
    u = PlantInputs(0.0, 0.0, 12.0, 0.0, 1, 2)
    seq, trs = gear_sequence(plant, u, 0.0, 0.5, shaft=2)
    assert [g for _, g in seq] == [0, 2]
    t_eng = seq[1][0]
    expected = (p.synchro_presync_time_s + p.shaft_inertia_kg_m2 * abs(dw) / p.synchro_cone_torque_nm
                + p.synchro_engage_time_s)
    assert 0.15 <= t_eng <= 0.30
    assert t_eng == pytest.approx(expected, abs=0.006)
    tr = trs[-1]
    assert tr.input_shaft2_speed_rad_s == pytest.approx(p.overall_ratio(2) * tr.output_shaft_speed_rad_s, rel=1e-9)
    assert tr.synchro_energy_j > 0.0
    # disengage: gear reported until the sleeve is out, then neutral
    seq, _ = gear_sequence(plant, PlantInputs(0.0, 0.0, 12.0, 0.0, 1, 0), 0.5, 0.3, shaft=2)
    assert [g for _, g in seq] == [2, 0]
    assert seq[1][0] - 0.5 == pytest.approx(p.synchro_disengage_time_s, abs=0.0015)
    print(f"synchronizer: engaged after {t_eng * 1e3:.0f} ms (expected {expected * 1e3:.0f} ms)")


def test_synchronizer_refuses_large_speed_difference_and_one_gear_per_shaft():
    p = P
    # in 2nd at 60 km/h, shaft 1 free at engine speed; gear 1 would need Δω ≈ 380 rad/s
    plant = Plant(p, InitialState(gear=2, vehicle_speed_kmh=60.0))
    tr = plant.truth()
    dw = tr.input_shaft1_speed_rad_s - p.overall_ratio(1) * tr.output_shaft_speed_rad_s
    assert abs(dw) > p.synchro_max_speed_diff_rad_s
    seq, trs = gear_sequence(plant, PlantInputs(0.0, 0.0, 0.0, 12.0, 1, 2), 0.0, 0.5, shaft=1)
    assert [g for _, g in seq] == [0]
    assert trs[-1].shaft1_sync_refused and trs[-1].shaft1_sync_state == "NEUTRAL"
    # gear 3 is within range: engages; switching the target to 5 goes through neutral first
    seq, _ = gear_sequence(plant, PlantInputs(0.0, 0.0, 0.0, 12.0, 3, 2), 0.5, 0.5, shaft=1)
    assert [g for _, g in seq] == [0, 3]
    seq, trs = gear_sequence(plant, PlantInputs(0.0, 0.0, 0.0, 12.0, 5, 2), 1.0, 0.6, shaft=1)
    assert [g for _, g in seq] == [3, 0, 5]
    assert seq[1][0] - 1.0 >= p.synchro_disengage_time_s - 1e-9
    # a gear the shaft does not carry is ignored
    _, trs = gear_sequence(plant, PlantInputs(0.0, 0.0, 0.0, 12.0, 4, 2), 1.6, 0.3, shaft=1)
    assert trs[-1].shaft1_gear == 5


# ----------------------------------------------------------------------------------------------
# actuators
# ----------------------------------------------------------------------------------------------
def test_clutch_actuator_rate_limit_and_first_order():
    p = P
    act = ClutchActuator(p, 0.0)
    h = 1e-3
    xs = [act.step(12.0, h) for _ in range(300)]
    rate = p.clutch_actuator_rate_mm_s
    # rate-limited part: exactly rate·t
    assert xs[49] == pytest.approx(rate * 0.050, rel=1e-9)
    # first-order tail once (x_cmd - x)/τ < rate: x = 12 - Δ e^{-(t - t1)/τ}
    i1 = next(i for i, x in enumerate(xs) if (12.0 - x) / p.clutch_actuator_tau_s < rate)
    for n in (25, 50, 75):
        expect = 12.0 - (12.0 - xs[i1]) * math.exp(-n * h / p.clutch_actuator_tau_s)
        assert xs[i1 + n] == pytest.approx(expect, abs=1e-9)
    # small step: pure first order
    act = ClutchActuator(p, 3.0)
    xs = [act.step(4.0, h) for _ in range(25)]
    assert xs[-1] == pytest.approx(4.0 - math.exp(-1.0), rel=1e-9)
    # stroke clamp
    act = ClutchActuator(p, 11.9)
    for _ in range(200):
        act.step(50.0, h)
    assert act.position_mm <= p.clutch_full_stroke_mm and act.position_mm == pytest.approx(12.0, abs=1e-4)
    # through the plant: the sensor reads the quantised actuator position
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0))
    run(plant, PlantInputs(0.0, 0.0, 12.0, 6.0, 1, 0), 0.0, 0.030)
    assert plant.sensors().clutch2_position_mm == pytest.approx(3.0, abs=0.0051)


def test_torque_actuators_lag_and_limits():
    p = P
    mot = TorqueActuator(p.motor_torque_tau_s)
    ts = [mot.step(50.0, -170.0, 170.0, 1e-3) for _ in range(5)]
    assert ts[-1] == pytest.approx(50.0 * (1 - math.exp(-1.0)), rel=1e-9)
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0))
    run(plant, PlantInputs(500.0, 500.0, 12.0, 0.0, 1, 0), 0.0, 0.3)
    tr = plant.truth()
    limit = min(p.motor_torque_max_nm, p.motor_power_max_w / tr.motor_speed_rad_s)
    assert tr.motor_torque_limit_nm == pytest.approx(limit, rel=2e-3)  # evaluated at the step's start
    assert tr.motor_torque_nm == pytest.approx(limit, rel=1e-3)
    assert tr.engine_torque_nm == pytest.approx(p.engine_torque_max_nm * (1 - math.exp(-0.3 / p.engine_torque_tau_s)))
    s = plant.sensors()
    assert s.motor_torque_limit_nm == pytest.approx(limit, abs=1.0)
    # engine lag: first order with its own τ
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0))
    n = int(round(p.engine_torque_tau_s / p.dt_s))
    run(plant, PlantInputs(100.0, 0.0, 12.0, 0.0, 1, 0), 0.0, n * p.dt_s)
    assert plant.truth().engine_torque_nm == pytest.approx(100.0 * (1 - math.exp(-1.0)), rel=1e-6)
    plant2 = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0))
    run(plant2, PlantInputs(-50.0, 0.0, 12.0, 0.0, 1, 0), 0.0, 0.1)
    assert plant2.truth().engine_torque_nm == 0.0


def test_friction_scale_and_actuator_fault():
    p = P
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0))
    cap = plant.truth().clutch1_capacity_nm
    plant.set_friction_scale(1, 0.5)
    run(plant, PlantInputs(0.0, 0.0, 12.0, 0.0, 1, 0), 0.0, 0.002)
    assert plant.truth().clutch1_capacity_nm == pytest.approx(0.5 * cap, rel=1e-3)
    plant.set_actuator_fault(2, 4.0)
    run(plant, PlantInputs(0.0, 0.0, 12.0, 9.0, 1, 0), 0.002, 0.1)
    s = plant.sensors()
    assert s.clutch2_fault and not s.clutch1_fault and s.clutch2_position_mm == 4.0
    plant.set_actuator_fault(2, None)
    run(plant, PlantInputs(0.0, 0.0, 12.0, 9.0, 1, 0), 0.102, 0.2)
    s = plant.sensors()
    assert not s.clutch2_fault and s.clutch2_position_mm == pytest.approx(9.0, abs=0.01)
    with pytest.raises(ValueError):
        plant.set_friction_scale(3, 1.0)


# ----------------------------------------------------------------------------------------------
# sensors
# ----------------------------------------------------------------------------------------------
def test_sensor_quantisation_noise_and_faults():
    p = P
    plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=23.7, engine_torque_nm=37.3, motor_torque_nm=-11.1))
    run(plant, PlantInputs(37.3, -11.1, 12.0, 3.3, 1, 0), 0.0, 0.137)
    s, tr = plant.sensors(), plant.truth()
    rpm = 30 / math.pi
    true_vals = {
        "engine_speed_rpm": tr.engine_speed_rad_s * rpm,
        "motor_speed_rpm": tr.motor_speed_rad_s * rpm,
        "engine_torque_actual_nm": tr.engine_torque_nm,
        "motor_torque_actual_nm": tr.motor_torque_nm,
        "motor_torque_limit_nm": tr.motor_torque_limit_nm,
        "wheel_speed_fl_kmh": tr.vehicle_speed_m_s * 3.6,
        "wheel_speed_rr_kmh": tr.vehicle_speed_m_s * 3.6,
        "clutch1_position_mm": tr.clutch1_position_mm,
        "clutch2_position_mm": tr.clutch2_position_mm,
        "input_shaft1_speed_rpm": tr.input_shaft1_speed_rad_s * rpm,
        "input_shaft2_speed_rpm": tr.input_shaft2_speed_rad_s * rpm,
    }
    for name, true in true_vals.items():
        res = RESOLUTION[name]
        val = getattr(s, name)
        assert abs(val / res - round(val / res)) < 1e-9, name  # a multiple of the DBC resolution
        assert abs(val - true) <= res / 2 + 1e-9, name
    assert s.shaft1_gear == 1 and s.shaft2_gear == 0 and isinstance(s.shaft1_gear, int)
    # seeded noise: deterministic per seed, different across seeds
    noisy = p.with_overrides({"speed_noise_std_rpm": 5.0, "wheel_speed_noise_std_kmh": 0.2})

    def readings(seed):
        pl = Plant(noisy, InitialState(gear=1, vehicle_speed_kmh=21.0), seed=seed)
        out = []
        for i in range(20):
            pl.step(i * 1e-3, PlantInputs(0.0, 0.0, 12.0, 0.0, 1, 0))
            out.append(pl.sensors())
        return out

    a, b, c = readings(1), readings(1), readings(2)
    assert a == b and a != c
    spread = np.std([r.engine_speed_rpm for r in a])
    assert 1.0 < spread < 20.0
    # faults
    plant.set_sensor_fault("wheel_speed_fl_kmh", "stuck", 12.5)
    plant.set_sensor_fault("engine_speed_rpm", "offset", 100.0)
    s2 = plant.sensors()
    assert s2.wheel_speed_fl_kmh == 12.5
    assert s2.engine_speed_rpm == pytest.approx(s.engine_speed_rpm + 100.0, abs=0.25)
    plant.set_sensor_fault("input_shaft1_speed_rpm", "stuck")  # frozen at the current reading
    frozen = plant.sensors().input_shaft1_speed_rpm
    run(plant, PlantInputs(100.0, 0.0, 12.0, 0.0, 1, 0), 0.137, 0.2)
    assert plant.sensors().input_shaft1_speed_rpm == frozen
    plant.clear_sensor_fault("input_shaft1_speed_rpm")
    assert plant.sensors().input_shaft1_speed_rpm != frozen
    with pytest.raises(ValueError, match="valid"):
        plant.set_sensor_fault("no_such_sensor", "stuck", 1.0)
    with pytest.raises(ValueError, match="valid"):
        plant.set_sensor_fault("engine_speed_rpm", "drift", 1.0)


# ----------------------------------------------------------------------------------------------
# parameters, determinism
# ----------------------------------------------------------------------------------------------
def test_params_overrides_and_contract_keys():
    names = PlantParams.field_names()
    for key in ("vehicle_mass_kg", "input_inertia_kg_m2", "shaft_stiffness_nm_rad", "shaft_damping_nm_s_rad",
                "clutch_friction_coefficient", "road_grade_pct"):
        assert key in names
    p = P.with_overrides({"vehicle_mass_kg": "1600", "substeps": 2, "gear_ratios": "4,2,1.4,1,0.9,0.8"})
    assert p.vehicle_mass_kg == 1600.0 and p.substeps == 2 and p.gear_ratios[0] == 4.0
    with pytest.raises(KeyError, match="vehicle_mass_kg"):
        P.with_overrides({"vehicle_mas_kg": 1.0})
    with pytest.raises(ValueError, match="vehicle_mass_kg"):
        P.with_overrides({"vehicle_mass_kg": "heavy"})
    with pytest.raises(ValueError, match="substeps"):
        P.with_overrides({"substeps": 1.5})
    for f in dataclasses.fields(PlantParams):
        assert isinstance(getattr(P, f.name), (int, float, tuple)), f.name


def test_deterministic_and_substeps_converge():
    u, _ = scripted_upshift(P)

    def final(p, seed=0):
        plant = Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0, engine_torque_nm=60.0, motor_torque_nm=40.0),
                      seed=seed)
        run(plant, u, 0.0, 0.8)
        return plant.truth()

    assert final(P) == final(P)
    a, b = final(P), final(P.with_overrides({"substeps": 4}))
    assert a.slip2_rad_s == pytest.approx(b.slip2_rad_s, rel=0.02)
    assert a.vehicle_speed_m_s == pytest.approx(b.vehicle_speed_m_s, rel=1e-3)


def test_passive_fast_path_equals_general_path():
    """The no-slip fast path is the general step specialised: results are bit-identical."""
    u_shift, _state = scripted_upshift(P)

    def u_drive(t):
        base = u_shift(t)
        if t < 0.3:  # vary the torque in fixed gear (fast path) before the shift (general path)
            return dataclasses.replace(base, engine_torque_request_nm=60.0 + 60.0 * math.sin(20 * t))
        return base

    def u_coast(t):  # coasting (fast path), then gear 2 preselected, clutch 2 closed (general)
        if t < 0.3:
            return PlantInputs(10.0, 0.0, 0.0, 0.0, 0, 0)
        return PlantInputs(0.0, 0.0, 0.0, 6.0 if t > 0.6 else 0.0, 0, 2)

    def trace(fast, ini, u):
        plant = Plant(P, ini)
        plant._fast = fast
        _, trs = run(plant, u, 0.0, 1.0, every=lambda pl: pl.truth())
        return trs

    for ini, u in ((InitialState(gear=1, vehicle_speed_kmh=21.0, engine_torque_nm=60.0, motor_torque_nm=40.0), u_drive),
                   (InitialState(gear=1, vehicle_speed_kmh=30.0, preselected_gear=2), u_drive),
                   (InitialState(coast=True, vehicle_speed_kmh=80.0, engine_speed_rpm=1500.0), u_coast)):
        a, b = trace(True, ini, u), trace(False, ini, u)
        assert a == b


def test_coast_to_standstill_without_chatter():
    plant = Plant(P, InitialState(coast=True, vehicle_speed_kmh=3.0))
    _, trs = run(plant, coast_inputs, 0.0, 15.0, every=lambda pl: pl.truth().wheel_speed_rad_s)
    assert min(trs) > -1e-6 and abs(trs[-1]) < 1e-3
    assert plant.truth().vehicle_accel_m_s2 == pytest.approx(0.0, abs=1e-3)


def test_friction_coefficient_temperature_and_slip():
    p = P
    assert friction_coefficient(p, 0.0, p.clutch_mu_temp_ref_c) == pytest.approx(p.clutch_friction_coefficient)
    hot = friction_coefficient(p, 0.0, 400.0)
    assert hot == pytest.approx(p.clutch_friction_coefficient * p.clutch_mu_temp_factor_min)  # fade, clipped
    assert 0.25 <= hot < friction_coefficient(p, 0.0, 200.0) < 0.30
    slipping = friction_coefficient(p, 1000.0, p.clutch_mu_temp_ref_c)
    assert slipping == pytest.approx(p.clutch_friction_coefficient * (1 + p.clutch_mu_slip_gain), rel=1e-6)
    assert friction_coefficient(p, 50.0, 80.0) == friction_coefficient(p, -50.0, 80.0)


def test_shuffle_mode_frequency_and_damping_in_second_gear():
    """Torque step in 2nd: the drive-shaft (shuffle) oscillation of the stepped plant has the
    analytic frequency and damping of the two-inertia model (docs/DESIGN.md §2.3: ≈24 rad/s)."""
    p = P
    i2 = p.overall_ratio(2)
    j_oc = p.output_inertia_kg_m2 + i2**2 * (p.input_inertia_kg_m2 + p.shaft_inertia_kg_m2)
    j_v = p.vehicle_inertia_kg_m2
    j_eff = j_oc * j_v / (j_oc + j_v)
    k, c = p.shaft_stiffness_nm_rad, p.shaft_damping_nm_s_rad
    wn = math.sqrt(k / j_eff)
    zeta = c / (2 * j_eff * wn)
    wd = wn * math.sqrt(1 - zeta**2)
    assert 23.0 < wn < 25.5
    plant = Plant(p, InitialState(gear=2, vehicle_speed_kmh=40.0))  # steady at zero torque
    _, tos = run(plant, PlantInputs(0.0, 80.0, 0.0, 12.0, 0, 2), 0.0, 1.0,  # motor: τ = 5 ms
                 every=lambda pl: (pl.truth().time_s, pl.truth().output_torque_nm))
    t = np.array([a for a, _ in tos])
    x = np.array([b for _, b in tos])
    # remove the (slowly varying) steady torque: T_o,ss = T_load + J_v a, a ≈ const over 1 s
    x = x - x[-200:].mean()
    peaks = [n for n in range(1, len(x) - 1) if x[n] > x[n - 1] and x[n] >= x[n + 1] and x[n] > 0]
    assert len(peaks) >= 3
    period = t[peaks[1]] - t[peaks[0]]
    assert 2 * math.pi / period == pytest.approx(wd, rel=0.02)
    log_dec = math.log(x[peaks[0]] / x[peaks[1]])
    assert log_dec == pytest.approx(2 * math.pi * zeta / math.sqrt(1 - zeta**2), rel=0.05)
    print(f"shuffle 2nd gear: ω_d {2 * math.pi / period:.2f} rad/s (analytic {wd:.2f}), "
          f"log decrement {log_dec:.3f} (analytic {2 * math.pi * zeta / math.sqrt(1 - zeta**2):.3f})")


def test_sensor_fast_path_quantises_like_round():
    """The no-fault readings (generated code, rounding in float arithmetic) equal the generic
    path's ``round(v / r) * r`` — value and sign — on random values, exact ties and values near
    zero, and NaN still raises as round() does."""
    import random

    from plant_emulator.sensors import _BOOL_INDEX, _INT_INDEX, _RES_BY_INDEX, SENSOR_NAMES, _plain_measure

    plain = _plain_measure({}, True)  # no noise: quantisation only
    rng = random.Random(11)
    for _ in range(20000):
        raw = []
        for i, res in enumerate(_RES_BY_INDEX):
            if res is None:
                raw.append(rng.randint(0, 1) if i in _BOOL_INDEX else rng.randint(0, 6))
            else:
                kind = rng.randrange(4)
                if kind == 0:
                    raw.append(rng.uniform(-9000.0, 9000.0))
                elif kind == 1:
                    raw.append((rng.randint(-40000, 40000) + 0.5) * res)  # an exact tie
                elif kind == 2:
                    raw.append(rng.uniform(-res, res))  # around zero (sign of the zero)
                else:
                    raw.append(rng.choice([0.0, -0.0, 1e15, -1e15]))
        got = plain(tuple(raw), None)
        for i, (name, res) in enumerate(zip(SENSOR_NAMES, _RES_BY_INDEX)):
            if res is not None:
                want = round(raw[i] / res) * res
                assert got[name] == want and math.copysign(1.0, got[name]) == math.copysign(1.0, want), (name, raw[i])
            elif i not in _BOOL_INDEX and i not in _INT_INDEX:
                assert got[name] == raw[i]
    raw = [0.0] * len(SENSOR_NAMES)
    raw[0] = math.nan
    with pytest.raises(ValueError):
        plain(tuple(raw), None)


def test_sensor_frame_builders_equal_saturated_readings():
    """The emulator's sensor frames built from only the readings they carry (written-out readers
    and saturation) equal the saturated ``create_*`` values of the whole measurement, key order
    and types included (and the PLANT_Truth frame's written-out builder its saturated
    ``create_plant_truth``) — through a shift (clutch slip, synchronisers), beyond the DBC ranges,
    with sensor faults set, and a stuck-at-current fault after a frame freezes that frame's
    reading. With sensor noise there is no field reader (every measurement draws for all)."""
    from hevcan.codec import CanCodec
    from plant_emulator import plantcan

    codec = CanCodec()
    sat = plantcan.Saturator(codec)
    create = {plantcan.EMS_ENGINE: plantcan.create_ems_engine, plantcan.MCU_MOTOR: plantcan.create_mcu_motor,
              plantcan.ESC_WHEEL_SPEEDS: plantcan.create_esc_wheel_speeds,
              plantcan.CAS_CLUTCH: plantcan.create_cas_clutch, plantcan.TSS_SHAFTS: plantcan.create_tss_shafts}
    assert set(create) == set(plantcan.SENSOR_FRAMES)
    p = PlantParams()
    plant, ref = (Plant(p, InitialState(gear=1, vehicle_speed_kmh=21.0)) for _ in range(2))
    tapped: list[float] = []
    builders = {name: sat.sensor_builder(
        name, plant.sensor_reader(tuple(f for _s, f, _i in items)),
        tapped.append if name == plantcan.EMS_ENGINE else None)
        for name, items in plantcan.SENSOR_FRAMES.items()}
    schedule = [(0.0, PlantInputs(120.0, 20.0, 12.0, 0.0, 1, 2)), (0.3, PlantInputs(120.0, 20.0, 6.0, 9.0, 1, 2)),
                (0.6, PlantInputs(260.0, -150.0, 0.0, 12.0, 0, 2)), (1.0, PlantInputs(0.0, 0.0, 0.0, 0.0, 0, 0))]
    checked = 0
    for k in range(1400):
        t = k * 1e-3
        u = [v for t0, v in schedule if t >= t0][-1]
        plant.step(t, u)
        ref.step(t, u)
        if k == 700:
            for pl in (plant, ref):
                pl.set_sensor_fault("engine_speed_rpm", "offset", 1e6)  # beyond the DBC range
                pl.set_sensor_fault("clutch1_position_mm", "stuck", -3.0)
        if k == 900:
            for pl in (plant, ref):
                pl.clear_sensor_fault("engine_speed_rpm")
                pl.clear_sensor_fault("clutch1_position_mm")
        truth_frame = sat.builder(plantcan.PLANT_TRUTH, plantcan.PLANT_TRUTH_SIGNALS, plant.truth_frame_values)()
        want_truth = sat(plantcan.PLANT_TRUTH, plantcan.create_plant_truth(ref.truth()))
        assert list(truth_frame.items()) == list(want_truth.items()), k
        name = list(create)[k % len(create)]
        got = builders[name]()
        want = sat(name, create[name](ref.sensors()))
        assert list(got.items()) == list(want.items()), (k, name)
        assert [type(v) for v in got.values()] == [type(v) for v in want.values()], (k, name)
        if name == plantcan.EMS_ENGINE:
            assert tapped[-1] == ref.sensors().engine_speed_rpm
        checked += 1
    assert checked == 1400
    # stuck at the current reading: the reading of the frame read last
    builders[plantcan.TSS_SHAFTS]()
    frozen = ref.sensors().input_shaft1_speed_rpm
    plant.set_sensor_fault("input_shaft1_speed_rpm", "stuck")
    run(plant, PlantInputs(100.0, 0.0, 12.0, 0.0, 1, 0), 1.4, 0.2)
    assert builders[plantcan.TSS_SHAFTS]()["InputShaft1Speed"] == frozen
    assert plant.sensors().input_shaft1_speed_rpm == frozen
    noisy = Plant(p.with_overrides({"speed_noise_std_rpm": 5.0}), InitialState(gear=1, vehicle_speed_kmh=21.0))
    assert noisy.sensor_reader(("engine_speed_rpm",)) is None
    with pytest.raises(ValueError, match="valid"):
        plant.sensor_reader(("no_such_sensor",))
