"""Glover–McFarlane loop-shaping synthesis against SLICOT SB10ID/SB10KD and S&P Example 9.3."""

from __future__ import annotations

import re
from pathlib import Path

import control
import numpy as np
import pytest

from tcu_design.ncfsyn import loop_shaping_norm, ncfsyn, normalized_coprime_gamma_min

DATA = Path(__file__).parent / "data" / "slicot"


def read_dat(name: str, has_d: bool):
    body = (DATA / f"{name}.dat").read_text().split("\n", 1)[1]
    v = [float(t) for t in body.split()]
    n, m, p = int(v[0]), int(v[1]), int(v[2])
    i = 3
    A = np.array(v[i:i + n * n]).reshape(n, n); i += n * n
    B = np.array(v[i:i + n * m]).reshape(n, m); i += n * m
    C = np.array(v[i:i + p * n]).reshape(p, n); i += p * n
    D = np.zeros((p, m))
    if has_d:
        D = np.array(v[i:i + p * m]).reshape(p, m); i += p * m
    return A, B, C, D, v[i]


def read_res(name: str) -> dict[str, np.ndarray]:
    txt = (DATA / f"{name}.res").read_text()
    parts = re.split(r"The controller (?:\w+ )?matrix (\w+) is", txt)
    out = {}
    for key, body in zip(parts[1::2], parts[2::2]):
        rows = []
        for line in body.strip().splitlines():
            try:
                rows.append([float(x) for x in line.split()])
            except ValueError:
                break
            if not line.strip():
                break
        out[key] = np.array([r for r in rows if r])
    return out


def max_rel_freq_error(K1: control.StateSpace, K2: control.StateSpace, s_points) -> float:
    err = 0.0
    for s in s_points:
        a = np.atleast_2d(K1(s))
        b = np.atleast_2d(K2(s))
        err = max(err, np.linalg.norm(a - b, 2) / np.linalg.norm(b, 2))
    return err


@pytest.fixture(scope="module")
def sb10id():
    A, B, C, D, factor = read_dat("SB10ID", True)
    return control.ss(A, B, C, D), factor, read_res("SB10ID")


@pytest.fixture(scope="module")
def sb10kd():
    A, B, C, D, factor = read_dat("SB10KD", False)
    return control.ss(A, B, C, D, 1.0), factor, read_res("SB10KD")


@pytest.fixture(scope="module")
def sp93():
    s = control.tf("s")
    G = 200 / ((10 * s + 1) * (0.05 * s + 1) ** 2)
    W1 = (s + 2) / s
    return control.ss(control.minreal(G * W1, verbose=False))


def test_sb10id_continuous_factor_one(sb10id):
    G, factor, ref = sb10id
    assert factor == 1.0
    res = ncfsyn(G, factor)
    Kref = control.ss(ref["AK"], ref["BK"], ref["CK"], ref["DK"])
    assert res.Ks.nstates == 5 == Kref.nstates  # optimal case removes one state
    assert res.diagnostics["order_removed"] == 1
    w = np.logspace(-2, 3, 300)
    assert max_rel_freq_error(res.Ks, Kref, 1j * w) < 2e-3
    assert np.allclose(np.asarray(res.Ks.D), ref["DK"], atol=1e-4)
    assert res.diagnostics["closed_loop_stable"]
    assert res.gamma == pytest.approx(res.gamma_min)


def test_sb10kd_discrete_factor_1p1(sb10kd):
    G, factor, ref = sb10kd
    res = ncfsyn(G, factor)
    Kref = control.ss(ref["AK"], ref["BK"], ref["CK"], ref["DK"], 1.0)
    w = np.linspace(1e-3, np.pi * 0.999, 300)
    assert max_rel_freq_error(res.Ks, Kref, np.exp(1j * w)) < 2e-3
    assert res.gamma == pytest.approx(1.1 * res.gamma_min)
    assert res.diagnostics["closed_loop_stable"]


def test_skogestad_postlethwaite_example_9_3(sp93):
    res = ncfsyn(sp93, 1.1)
    assert res.gamma_min == pytest.approx(2.34, abs=0.01)
    assert res.epsilon_max == pytest.approx(1 / res.gamma_min)
    assert res.diagnostics["closed_loop_stable"]


@pytest.mark.parametrize("case", ["sb10id", "sp93"])
def test_achieved_norm_equals_gamma_at_optimum(case, request):
    """Independent check (dense sweep): at factor 1 the central controller achieves γ = γ_min."""
    if case == "sb10id":
        G = request.getfixturevalue("sb10id")[0]
    else:
        G = request.getfixturevalue("sp93")
    res = ncfsyn(G, 1.0)
    assert loop_shaping_norm(G, res.Ks) == pytest.approx(res.gamma, rel=0.01)


@pytest.mark.parametrize("factor", [1.05, 1.1])
def test_achieved_norm_suboptimal_continuous(sp93, factor):
    """Above the optimum the central controller achieves ≤ γ (here within 1 % of γ)."""
    res = ncfsyn(sp93, factor)
    nrm = loop_shaping_norm(sp93, res.Ks)
    assert nrm == pytest.approx(res.gamma, rel=0.01)
    assert res.gamma_min * 0.999 <= nrm <= res.gamma * 1.001


def test_achieved_norm_discrete_bounded_by_gamma(sb10kd, sp93):
    for G, f in ((sb10kd[0], sb10kd[1]), (control.c2d(sp93, 0.01), 1.1)):
        res = ncfsyn(G, f)
        nrm = loop_shaping_norm(G, res.Ks)
        assert res.gamma_min * 0.999 <= nrm <= res.gamma * 1.01


def _four_block_system(G: control.StateSpace, K: control.StateSpace) -> control.StateSpace:
    """``(d1, d2) → (u, y)`` of ``y = G (u + d2) + d1``, ``u = K y``: equals ``[K; I](I − GK)⁻¹[I G]``."""
    A, B, C, D = (np.asarray(M, dtype=float) for M in (G.A, G.B, G.C, G.D))
    Ak, Bk, Ck, Dk = (np.asarray(M, dtype=float) for M in (K.A, K.B, K.C, K.D))
    p, m, n, nk = C.shape[0], B.shape[1], A.shape[0], Ak.shape[0]
    M = np.linalg.inv(np.eye(p) - D @ Dk)
    # y = M (C xg + D Ck xk + d1 + D d2); u = Ck xk + Dk y
    Yx = M @ np.hstack([C, D @ Ck])
    Yd = M @ np.hstack([np.eye(p), D])
    Ux = np.hstack([np.zeros((m, n)), Ck]) + Dk @ Yx
    Ud = Dk @ Yd
    Acl = np.block([[A, np.zeros((n, nk))], [np.zeros((nk, n)), Ak]]) + np.vstack([B @ Ux, Bk @ Yx])
    Bcl = np.vstack([B @ Ud + np.hstack([np.zeros((n, p)), B]), Bk @ Yd])
    return control.ss(Acl, Bcl, np.vstack([Ux, Yx]), np.vstack([Ud, Yd]), G.dt)


def test_sweep_agrees_with_python_control_norm(sp93):
    res = ncfsyn(sp93, 1.1)
    T = _four_block_system(sp93, res.Ks)
    nrm = control.norm(T, "inf", method="scipy", print_warning=False)
    assert nrm == pytest.approx(loop_shaping_norm(sp93, res.Ks), rel=0.01)


@pytest.mark.parametrize("case", ["sb10id", "sb10kd", "sp93", "sp93d"])
def test_gamma_min_from_normalised_coprime_factorisation(case, request):
    if case == "sp93d":
        G = control.c2d(request.getfixturevalue("sp93"), 0.01)
    elif case == "sp93":
        G = request.getfixturevalue("sp93")
    else:
        G = request.getfixturevalue(case)[0]
    res = ncfsyn(G, 1.1)
    assert normalized_coprime_gamma_min(G) == pytest.approx(res.gamma_min, rel=1e-6)


def test_rejects_factor_below_one(sp93):
    with pytest.raises(ValueError, match="factor"):
        ncfsyn(sp93, 0.99)
    with pytest.raises(ValueError, match="factor"):
        ncfsyn(sp93, float("nan"))


def test_rejects_wrong_types_and_shapes(sp93):
    with pytest.raises(ValueError, match="StateSpace"):
        ncfsyn(control.tf([1], [1, 1]), 1.1)
    with pytest.raises(ValueError):
        ncfsyn(control.ss([], [], [], [[1.0]]), 1.1)


def test_rejects_non_stabilisable_and_non_detectable():
    A = np.diag([1.0, -1.0])
    with pytest.raises(ValueError, match="not stabilisable"):
        ncfsyn(control.ss(A, [[0.0], [1.0]], [[1.0, 1.0]], [[0.0]]), 1.1)
    with pytest.raises(ValueError, match="not detectable"):
        ncfsyn(control.ss(A, [[1.0], [1.0]], [[0.0, 1.0]], [[0.0]]), 1.1)
    with pytest.raises(ValueError, match="not stabilisable"):
        ncfsyn(control.ss(np.diag([1.5, 0.5]), [[0.0], [1.0]], [[1.0, 1.0]], [[0.0]], 0.1), 1.1)


def test_rejects_discrete_with_feedthrough():
    with pytest.raises(ValueError, match="D = 0"):
        ncfsyn(control.ss([[0.5]], [[1.0]], [[1.0]], [[0.3]], 0.1), 1.1)


def test_continuous_with_feedthrough_factor_one_and_above(sb10id):
    G = sb10id[0]
    r1 = ncfsyn(G, 1.0)
    r2 = ncfsyn(G, 1.2)
    assert r2.Ks.nstates == G.nstates
    assert r2.gamma == pytest.approx(1.2 * r1.gamma_min)
    assert r2.diagnostics["closed_loop_stable"]
    nrm = loop_shaping_norm(G, r2.Ks)
    assert r1.gamma_min <= nrm <= r2.gamma * 1.001
