"""Control-oriented model, sampled H∞ design with delay, robustness corners and the design report."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from tcu_design.design import (
    closed_loop_A,
    crossover_frequencies,
    design_inertia_controller,
    spectral_radius,
)
from tcu_design.model import DrivelineParams, control_model, sampled_plant_with_delay
from tcu_design.report import main as design_main
from tcu_service.calibration import NOMINAL
from tcu_service.cli import main as tcu_service_main


@pytest.fixture(scope="module")
def d12():
    return design_inertia_controller(NOMINAL, 1, 2, 0.01)


def test_model_matches_design_section_2_2():
    p = DrivelineParams.from_calibration(NOMINAL, 1, 2)
    i1, i2 = 3.867 * 4.188, 2.217 * 4.188
    J_in, J_t, J_v, k, c = 0.22, NOMINAL.transmission_inertia_kg_m2(1, 2), NOMINAL.vehicle_inertia_kg_m2, 1e4, 120.0
    assert (p.i_off, p.i_on, p.j_t) == pytest.approx((i1, i2, J_t))
    m = control_model(p)
    s = 1 / J_t + 1 / J_v
    A = [[0, 0, i2 / J_t], [0, 0, -s], [0, k, -c * s]]
    B = [[1 / J_in, -(1 / J_in + i1 * i2 / J_t), -(1 / J_in + i2**2 / J_t)],
         [0, i1 / J_t, i2 / J_t], [0, c * i1 / J_t, c * i2 / J_t]]
    E = [[0], [1 / J_v], [c / J_v]]
    np.testing.assert_allclose(m.A, A)
    np.testing.assert_allclose(m.B, B)
    np.testing.assert_allclose(m.E, E)
    # shaft mode ≈ 75 rad/s while slipping (docs/DESIGN.md §2.3)
    wn = np.sqrt(k * s)
    assert 70 < wn < 80


def test_model_is_gear_pair_specific():
    p23 = DrivelineParams.from_calibration(NOMINAL, 2, 3)
    assert p23.i_off == pytest.approx(2.217 * 4.188)
    assert p23.i_on == pytest.approx(1.371 * 4.188)
    p56 = DrivelineParams.from_calibration(NOMINAL, 5, 6)
    assert p56.i_on == pytest.approx(0.767 * 3.045)
    with pytest.raises(ValueError):
        DrivelineParams.from_calibration(NOMINAL, 1, 3)
    with pytest.raises(ValueError):
        DrivelineParams.from_calibration(NOMINAL, 2, 1)


def test_sampled_plant_has_one_sample_delay():
    p = DrivelineParams.from_calibration(NOMINAL, 1, 2)
    P = sampled_plant_with_delay(p, 0.01, 1)
    assert P.nstates == 5 and P.dt == 0.01
    # impulse: nothing at k=0 and k=1 (ZOH) -> first response at k=2
    r = control.impulse_response(P, T=np.arange(0, 0.05, 0.01))
    y = np.asarray(r.outputs)
    assert np.allclose(y[:, :, :2], 0.0)
    assert np.abs(y[0, 0, 2]) > 0


def test_design_targets(d12):
    assert d12.gamma_min <= d12.gamma <= 2.5
    assert d12.epsilon_max >= 0.4
    assert d12.gamma == pytest.approx(1.1 * d12.gamma_min)
    assert d12.feedback == "negative"
    assert d12.nominal_spectral_radius < 1.0
    assert spectral_radius(closed_loop_A(d12.plant, d12.K)) < 1.0


def test_81_corners_stable(d12):
    assert len(d12.corners) == 81
    assert len({(c.j_in, c.j_t, c.j_v, c.k_o) for c in d12.corners}) == 81
    assert all(c.stable for c in d12.corners)
    assert d12.worst_corner.spectral_radius < 0.99


def test_corner_table_can_detect_instability(d12):
    """The corner check is not vacuous: an 8x gain on K destabilises the delayed loop (GM ≈ 5.5)."""
    K3 = control.ss(d12.K.A, d12.K.B, 8.0 * np.asarray(d12.K.C), 8.0 * np.asarray(d12.K.D), d12.ts_s)
    assert spectral_radius(closed_loop_A(d12.plant, K3)) > 1.0


def test_final_controller_is_minus_W1_Ks(d12):
    for w in (0.3, 3.0, 30.0, 200.0):
        z = np.exp(1j * w * d12.ts_s)
        K = np.asarray(d12.K(z))
        W1Ks = np.asarray(d12.W1(z)) @ np.asarray(d12.Ks(z))
        np.testing.assert_allclose(K, -W1Ks, rtol=1e-8, atol=1e-10)


def test_step_responses_track_with_zero_steady_state_error(d12):
    T = control.feedback(d12.plant * d12.K, np.eye(2))
    t = np.arange(0, 4.0, 0.01)
    y = np.asarray(control.step_response(T, T=t).outputs)
    np.testing.assert_allclose(y[0, 0, -1], 1.0, atol=2e-3)
    np.testing.assert_allclose(y[1, 1, -1], 1.0, atol=2e-3)
    assert abs(y[0, 1, -1]) < 2e-3 and abs(y[1, 0, -1]) < 2e-3
    # both loops settle to 5 % within 0.8 s
    for i in range(2):
        late = np.nonzero(np.abs(y[i, i] - 1.0) > 0.05)[0]
        assert t[late[-1]] < 0.8
    # DC gain of the closed loop is exactly identity (integral action in both loops)
    np.testing.assert_allclose(np.asarray(T.dcgain()), np.eye(2), atol=1e-6)


def test_crossovers(d12):
    cr = crossover_frequencies(d12)
    assert 12.0 < cr["slip"] < 30.0
    assert 4.0 < cr["torque"] < 15.0
    # the W1 torque-loop target (17.5 rad/s) is chosen so the realised crossover is the paper's
    # 10 rad/s (W1 at 10 rad/s realised only 6 rad/s); 2→3 the same
    assert cr["torque"] == pytest.approx(10.0, abs=0.5)
    cr23 = crossover_frequencies(design_inertia_controller(NOMINAL, 2, 3))
    assert cr23["torque"] == pytest.approx(10.0, abs=0.5)


def test_design_2_3_and_cache():
    d23 = design_inertia_controller(NOMINAL, 2, 3)
    assert d23 is design_inertia_controller(NOMINAL, 2, 3)
    assert d23.params.i_on == pytest.approx(1.371 * 4.188)
    assert d23.gamma <= 2.5 and all(c.stable for c in d23.corners)


def test_design_report_json_and_plot(tmp_path, capsys):
    jf, pf = tmp_path / "d.json", tmp_path / "d.png"
    assert design_main(["--json", str(jf), "--plot", str(pf)]) == 0
    out = capsys.readouterr().out
    assert "gamma_min" in out and "worst spectral radius" in out and "crossover" in out
    d = json.loads(jf.read_text())
    for key in ("Ts", "gamma_min", "gamma", "epsilon_max", "plant", "W1", "Ks", "controller", "feedback"):
        assert key in d
    for key in ("plant", "W1", "Ks", "controller"):
        assert set(d[key]) == {"A", "B", "C", "D"}
    assert d["feedback"] == "negative"
    assert d["Ts"] == 0.01
    assert d["stability"]["n_corners"] == 81 and d["stability"]["all_stable"]
    # a user recomputes stability from the JSON alone
    P = control.ss(*(np.array(d["plant"][k]) for k in "ABCD"), d["Ts"])
    K = control.ss(*(np.array(d["controller"][k]) for k in "ABCD"), d["Ts"])
    sign = -1 if d["feedback"] == "negative" else 1
    L = control.feedback(P * K, np.eye(2), sign=sign)
    assert np.max(np.abs(L.poles())) < 1.0
    assert np.max(np.abs(L.poles())) == pytest.approx(d["nominal_spectral_radius"], rel=1e-6)
    assert pf.stat().st_size > 10_000


def test_design_report_bad_shift_exits_2(capsys):
    assert design_main(["--shift", "1-3"]) == 2
    assert "invalid shift" in capsys.readouterr().err
    assert design_main(["--shift", "banana"]) == 2


def test_tcu_service_design_command_reports_and_rejects_bad_usage(tmp_path, capsys):
    jf = tmp_path / "d45.json"
    assert tcu_service_main(["design", "--shift", "4-5", "--json", str(jf)]) == 0
    assert json.loads(jf.read_text())["shift"] == "4-5"
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:  # argparse: usage line + one error line, exit 2
        tcu_service_main(["design", "--shift", "1-3"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid shift" in err.strip().splitlines()[-1] and "Traceback" not in err
    assert tcu_service_main(["design", "--all", "--shift", "2-3"]) == 2
    assert tcu_service_main(["design", "--out-dir", str(tmp_path)]) == 2
    assert "--all" in capsys.readouterr().err


def test_design_report_other_shift(tmp_path):
    jf = tmp_path / "d23.json"
    assert design_main(["--shift", "2-3", "--json", str(jf)]) == 0
    assert json.loads(jf.read_text())["shift"] == "2-3"
