"""Glover–McFarlane H∞ loop-shaping synthesis (normalised-coprime-factor robust stabilisation).

python-control 0.10 has no ``ncfsyn`` and slycot does not wrap SLICOT SB10ID/SB10KD, so this module
implements the explicit central-controller formulas of docs/DESIGN.md §3.1 for a *shaped* plant
``G_s = W2 G W1 = (A, B, C, D)``:

* continuous time, ``D ≠ 0`` allowed (McFarlane & Glover; SLICOT SB10ID). At ``factor = 1`` exactly
  the central formula is singular; the controller is then built in descriptor form and its
  algebraic (singular) part is eliminated, which lowers the controller order by the rank defect, as
  SB10ID does;
* discrete time, ``D = 0`` (Iglesias & Glover 1991; SLICOT SB10KD).

The returned controller ``Ks`` is meant for **positive** feedback ``u = Ks y`` around ``G_s``; the
final controller is ``K = W1 Ks W2`` (also positive feedback, i.e. ``u = -K (r - y)`` in the
usual negative-feedback tracking form with reference ``r``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import control
import numpy as np
import scipy.linalg as sla

__all__ = ["NcfsynResult", "ncfsyn", "normalized_coprime_gamma_min", "loop_shaping_norm"]


@dataclass(frozen=True)
class NcfsynResult:
    """Result of :func:`ncfsyn`.

    Attributes
    ----------
    Ks : control.StateSpace
        Central controller for **positive** feedback ``u = Ks y`` around the shaped plant; same
        time base as the shaped plant.
    gamma_min : float
        Optimal robust-stabilisation level ``γ_min = 1/ε_max = sqrt(1 + ρ(XZ))`` (dimensionless).
    gamma : float
        Level the central controller was built for, ``factor · γ_min``.
    epsilon_max : float
        Best achievable normalised-coprime-factor stability margin ``1/γ_min``.
    diagnostics : dict
        ``X`` and ``Z`` (Riccati solutions), their residuals, ``rho_XZ``, ``order_removed``
        (states eliminated at ``factor = 1``), ``closed_loop_poles`` (of the loop ``Gs``/``Ks``)
        and ``closed_loop_stable``.
    """

    Ks: control.StateSpace
    gamma_min: float
    gamma: float
    epsilon_max: float
    diagnostics: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)


def _check_shapes(G: control.StateSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if not isinstance(G, control.StateSpace):
        raise ValueError(f"ncfsyn needs a control.StateSpace shaped plant, got {type(G).__name__}")
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (G.A, G.B, G.C, G.D))
    n = A.shape[0]
    if n == 0:
        raise ValueError("ncfsyn needs a shaped plant with at least one state")
    if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n or D.shape != (C.shape[0], B.shape[1]):
        raise ValueError(
            f"inconsistent state-space shapes A{A.shape} B{B.shape} C{C.shape} D{D.shape}"
        )
    if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
        raise ValueError("shaped plant matrices must be finite")
    return A, B, C, D


def _unstable_modes(A: np.ndarray, discrete: bool) -> np.ndarray:
    ev = np.linalg.eigvals(A)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(ev))))
    if discrete:
        return ev[np.abs(ev) >= 1.0 - tol]
    return ev[ev.real >= -tol]


def _check_stabilisable_detectable(A: np.ndarray, B: np.ndarray, C: np.ndarray, discrete: bool) -> None:
    """PBH rank tests on the closed-unstable eigenvalues; raises ``ValueError`` on failure."""
    n = A.shape[0]
    # diagonal state scaling (balancing) so that badly scaled realisations are judged fairly
    _, (sc, _perm) = sla.matrix_balance(A, permute=False, separate=True)
    A = A * (1.0 / sc)[:, None] * sc[None, :]
    B = B / sc[:, None]
    C = C * sc[None, :]
    tol_c = 1e-9 * max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(B, 2)))
    tol_o = 1e-9 * max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(C, 2)))
    for lam in _unstable_modes(A, discrete):
        M = np.hstack([A - lam * np.eye(n), B])
        if np.linalg.svd(M, compute_uv=False)[-1] < tol_c:
            raise ValueError(
                f"shaped plant is not stabilisable: mode {lam:.6g} is uncontrollable and "
                f"{'outside the unit circle' if discrete else 'not in the open left half-plane'}"
            )
        M = np.vstack([A - lam * np.eye(n), C])
        if np.linalg.svd(M, compute_uv=False)[-1] < tol_o:
            raise ValueError(
                f"shaped plant is not detectable: mode {lam:.6g} is unobservable and "
                f"{'outside the unit circle' if discrete else 'not in the open left half-plane'}"
            )


def _riccati_continuous(A, B, C, D):
    m, p = B.shape[1], C.shape[0]
    S = np.eye(m) + D.T @ D
    R = np.eye(p) + D @ D.T
    Sinv = np.linalg.inv(S)
    Rinv = np.linalg.inv(R)
    Ar = A - B @ Sinv @ D.T @ C
    X = sla.solve_continuous_are(Ar, B, C.T @ Rinv @ C, S)
    Z = sla.solve_continuous_are(Ar.T, C.T, B @ Sinv @ B.T, R)
    X = 0.5 * (X + X.T)
    Z = 0.5 * (Z + Z.T)
    resX = Ar.T @ X + X @ Ar - X @ B @ Sinv @ B.T @ X + C.T @ Rinv @ C
    resZ = Ar @ Z + Z @ Ar.T - Z @ C.T @ Rinv @ C @ Z + B @ Sinv @ B.T
    return X, Z, S, R, float(np.linalg.norm(resX)), float(np.linalg.norm(resZ))


def _riccati_discrete(A, B, C):
    m, p = B.shape[1], C.shape[0]
    X = sla.solve_discrete_are(A, B, C.T @ C, np.eye(m))
    Z = sla.solve_discrete_are(A.T, C.T, B @ B.T, np.eye(p))
    X = 0.5 * (X + X.T)
    Z = 0.5 * (Z + Z.T)
    resX = A.T @ X @ A - X - A.T @ X @ B @ np.linalg.solve(np.eye(m) + B.T @ X @ B, B.T @ X @ A) + C.T @ C
    resZ = A @ Z @ A.T - Z - A @ Z @ C.T @ np.linalg.solve(np.eye(p) + C @ Z @ C.T, C @ Z @ A.T) + B @ B.T
    return X, Z, float(np.linalg.norm(resX)), float(np.linalg.norm(resZ))


def _descriptor_to_ss(E, Ad, Bd, Cd, Dd, rtol=1e-9):
    """Standard realisation of ``E ẋ = Ad x + Bd y, u = Cd x + Dd y`` with ``E`` possibly singular.

    The algebraic part (null space of ``E``) is eliminated; requires the pencil to be impulse-free
    (``A22`` invertible). Returns ``(A, B, C, D, removed)``.
    """
    U, s, Vt = np.linalg.svd(E)
    tol = rtol * max(1.0, s[0])
    r = int(np.sum(s > tol))
    removed = E.shape[0] - r
    if removed == 0:
        Einv = np.linalg.inv(E)
        return Einv @ Ad, Einv @ Bd, Cd, Dd, 0
    V = Vt.T
    At = U.T @ Ad @ V
    Bt = U.T @ Bd
    Ct = Cd @ V
    A11, A12, A21, A22 = At[:r, :r], At[:r, r:], At[r:, :r], At[r:, r:]
    B1, B2 = Bt[:r], Bt[r:]
    C1, C2 = Ct[:, :r], Ct[:, r:]
    if np.linalg.svd(A22, compute_uv=False)[-1] < 1e-12 * max(1.0, np.linalg.norm(At)):
        raise ValueError("descriptor controller at factor=1 is not impulse-free (A22 singular)")
    S1inv = np.diag(1.0 / s[:r])
    A22i_A21 = np.linalg.solve(A22, A21)
    A22i_B2 = np.linalg.solve(A22, B2)
    Ak = S1inv @ (A11 - A12 @ A22i_A21)
    Bk = S1inv @ (B1 - A12 @ A22i_B2)
    Ck = C1 - C2 @ A22i_A21
    Dk = Dd - C2 @ A22i_B2
    return Ak, Bk, Ck, Dk, removed


def ncfsyn(G: control.StateSpace, factor: float = 1.1) -> NcfsynResult:
    """Glover–McFarlane loop-shaping synthesis of the central controller for a shaped plant.

    Parameters
    ----------
    G : control.StateSpace
        Shaped plant ``G_s = W2 G W1`` (continuous, any ``D``; or discrete with ``D = 0``). Must be
        stabilisable and detectable.
    factor : float, optional
        ``γ = factor · γ_min``; ``factor ≥ 1``. ``factor = 1`` (optimal) is allowed in continuous
        time (descriptor form with the singular part removed, like SLICOT SB10ID). In discrete time
        ``factor = 1`` is nudged to ``1 + 1e-8`` (the Iglesias–Glover formula needs ``W`` invertible).

    Returns
    -------
    NcfsynResult
        ``Ks`` for **positive** feedback ``u = Ks y`` and ``gamma_min``, ``gamma``,
        ``epsilon_max`` (dimensionless) plus diagnostics.

    Raises
    ------
    ValueError
        ``factor < 1`` or not finite, inconsistent shapes, non-stabilisable or non-detectable
        shaped plant, ``D ≠ 0`` in discrete time.
    """
    try:
        factor = float(factor)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"factor must be a number >= 1, got {factor!r}") from exc
    if not np.isfinite(factor) or factor < 1.0:
        raise ValueError(f"factor must be >= 1 (gamma = factor * gamma_min), got {factor}")
    A, B, C, D = _check_shapes(G)
    discrete = control.isdtime(G, strict=True)
    _check_stabilisable_detectable(A, B, C, discrete)
    n, m = B.shape
    p = C.shape[0]

    if discrete:
        if np.linalg.norm(D) > 1e-12 * max(1.0, float(np.linalg.norm(B) * np.linalg.norm(C))):
            raise ValueError("discrete-time ncfsyn needs a strictly proper shaped plant (D = 0)")
        try:
            X, Z, resX, resZ = _riccati_discrete(A, B, C)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ValueError(f"discrete Riccati equations have no stabilising solution: {exc}") from exc
        rho = float(np.max(np.abs(np.linalg.eigvals(X @ Z))))
        gamma_min = float(np.sqrt(1.0 + rho))
        f_eff = max(factor, 1.0 + 1e-8)
        gamma = f_eff * gamma_min
        g2 = gamma**2
        W = (g2 - 1.0) * np.eye(n) - Z @ X
        H = -A @ Z @ C.T @ np.linalg.inv(np.eye(p) + C @ Z @ C.T)
        XWinv = X @ np.linalg.inv(W)
        h = np.eye(n) + g2 * B @ B.T @ XWinv
        Ak = np.linalg.solve(h, A + H @ C)
        Bk = np.linalg.solve(h, H)
        Ck = g2 * B.T @ XWinv @ Ak
        Dk = g2 * B.T @ XWinv @ Bk
        removed = 0
        Ks = control.ss(Ak, Bk, Ck, Dk, G.dt)
    else:
        try:
            X, Z, S, R, resX, resZ = _riccati_continuous(A, B, C, D)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ValueError(f"continuous Riccati equations have no stabilising solution: {exc}") from exc
        rho = float(np.max(np.abs(np.linalg.eigvals(X @ Z))))
        gamma_min = float(np.sqrt(1.0 + rho))
        gamma = factor * gamma_min
        g2 = gamma**2
        F = -np.linalg.solve(S, D.T @ C + B.T @ X)
        L = (1.0 - g2) * np.eye(n) + X @ Z
        # descriptor form: L^T x' = (L^T (A + B F) + γ² Z C^T (C + D F)) x + γ² Z C^T y
        E = L.T
        Ad = L.T @ (A + B @ F) + g2 * Z @ C.T @ (C + D @ F)
        Bd = g2 * Z @ C.T
        Cd = B.T @ X
        Dd = -D.T
        Ak, Bk, Ck, Dk, removed = _descriptor_to_ss(E, Ad, Bd, Cd, Dd, rtol=1e-9 if factor > 1.0 else 1e-7)
        Ks = control.ss(Ak, Bk, Ck, Dk)

    # closed-loop poles of the positive-feedback loop Gs/Ks (diagnostic)
    Acl = _positive_feedback_closed_loop_A(A, B, C, D, Ks)
    poles = np.linalg.eigvals(Acl)
    stable = bool(np.all(np.abs(poles) < 1.0)) if discrete else bool(np.all(poles.real < 0.0))
    diagnostics = {
        "X": X,
        "Z": Z,
        "riccati_residual_X": resX,
        "riccati_residual_Z": resZ,
        "rho_XZ": rho,
        "order_removed": removed,
        "discrete": discrete,
        "closed_loop_poles": poles,
        "closed_loop_stable": stable,
    }
    return NcfsynResult(Ks=Ks, gamma_min=gamma_min, gamma=gamma, epsilon_max=1.0 / gamma_min,
                        diagnostics=diagnostics)


def _positive_feedback_closed_loop_A(A, B, C, D, K: control.StateSpace) -> np.ndarray:
    """State matrix of ``y = G u``, ``u = K y`` (positive feedback), ``G = (A,B,C,D)``."""
    Ak, Bk, Ck, Dk = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (K.A, K.B, K.C, K.D))
    nk = Ak.shape[0]
    p = C.shape[0]
    m = B.shape[1]
    # u = Ck xk + Dk y, y = C x + D u  ->  (I - D Dk) y = C x + D Ck xk
    Minv = np.linalg.inv(np.eye(p) - D @ Dk)
    Y = Minv @ np.hstack([C, D @ Ck]) if nk else Minv @ C
    U = np.hstack([np.zeros((m, A.shape[0])), Ck]) + Dk @ Y if nk else Dk @ Y
    top = np.hstack([A, np.zeros((A.shape[0], nk))]) + B @ U
    if nk == 0:
        return top
    bot = np.hstack([np.zeros((nk, A.shape[0])), Ak]) + Bk @ Y
    return np.vstack([top, bot])


def loop_shaping_norm(G: control.StateSpace, K: control.StateSpace, n_freq: int = 4000) -> float:
    """``‖[K; I](I − G K)⁻¹[I  G]‖∞`` by a dense logarithmic frequency sweep (positive feedback).

    Independent of the Riccati solutions: used to check the achieved level of :func:`ncfsyn`.
    The sweep is refined locally around the peak (golden-section on the log frequency).

    Parameters
    ----------
    G, K : control.StateSpace
        Plant and positive-feedback controller on the same time base.
    n_freq : int
        Number of grid points of the initial sweep.

    Returns
    -------
    float
        Peak maximum singular value (dimensionless).
    """
    discrete = control.isdtime(G, strict=True)
    p = G.noutputs

    mats = [tuple(np.atleast_2d(np.asarray(M, dtype=float)) for M in (S.A, S.B, S.C, S.D)) for S in (G, K)]

    def fr(i: int, s: complex) -> np.ndarray:
        A_, B_, C_, D_ = mats[i]
        if A_.shape[0] == 0:
            return D_.astype(complex)
        return C_ @ np.linalg.solve(s * np.eye(A_.shape[0]) - A_, B_) + D_

    def sv(w: float) -> float:
        s = np.exp(1j * w * G.dt) if discrete else 1j * w
        Gj = fr(0, s)
        Kj = fr(1, s)
        Sinv = np.linalg.inv(np.eye(p) - Gj @ Kj)
        T = np.vstack([Kj, np.eye(p)]) @ Sinv @ np.hstack([np.eye(p), Gj])
        return float(np.linalg.svd(T, compute_uv=False)[0])

    if discrete:
        wmax = np.pi / G.dt
        w = np.concatenate([np.logspace(-6, np.log10(wmax * 0.999999), n_freq), [wmax * 0.999999]])
    else:
        poles = np.concatenate([np.abs(np.linalg.eigvals(G.A)), np.abs(np.linalg.eigvals(K.A)) if K.nstates else []])
        hi = max(1e3, 100.0 * float(np.max(poles)) if poles.size else 1e3)
        w = np.logspace(-6, np.log10(hi), n_freq)
    vals = np.array([sv(x) for x in w])
    k = int(np.argmax(vals))
    best = float(vals[k])
    if 0 < k < len(w) - 1 and w[k - 1] > 0:
        lo, hi_ = np.log(w[k - 1]), np.log(w[k + 1])
        gr = (np.sqrt(5) - 1) / 2
        a, b = lo, hi_
        c, d = b - gr * (b - a), a + gr * (b - a)
        fc, fd = sv(np.exp(c)), sv(np.exp(d))
        for _ in range(60):
            if fc > fd:
                b, d, fd = d, c, fc
                c = b - gr * (b - a)
                fc = sv(np.exp(c))
            else:
                a, c, fc = c, d, fd
                d = a + gr * (b - a)
                fd = sv(np.exp(d))
        best = max(best, fc, fd)
    if not discrete:
        best = max(best, sv(1e9))
    return best


def normalized_coprime_gamma_min(G: control.StateSpace) -> float:
    """``γ_min = (1 − ‖[Ñ M̃]‖_H²)^(−1/2)`` from a normalised left coprime factorisation.

    Independent route to ``γ_min`` (uses only the filter Riccati equation and Hankel singular
    values from the Gramians; not the control Riccati ``X``).

    Parameters
    ----------
    G : control.StateSpace
        Shaped plant (continuous with any ``D``, or discrete with ``D = 0``).

    Returns
    -------
    float
        ``γ_min`` (dimensionless).
    """
    A, B, C, D = _check_shapes(G)
    p = C.shape[0]
    if control.isdtime(G, strict=True):
        Z = sla.solve_discrete_are(A.T, C.T, B @ B.T, np.eye(p))
        R = np.eye(p) + C @ Z @ C.T
        H = -A @ Z @ C.T @ np.linalg.inv(R)
        Rih = np.real(sla.inv(sla.sqrtm(R)))
        Af = A + H @ C
        Bf = np.hstack([B + H @ D, H])
        Cf = Rih @ C
        P = sla.solve_discrete_lyapunov(Af, Bf @ Bf.T)
        Q = sla.solve_discrete_lyapunov(Af.T, Cf.T @ Cf)
    else:
        m = B.shape[1]
        S = np.eye(m) + D.T @ D
        R = np.eye(p) + D @ D.T
        Ar = A - B @ np.linalg.solve(S, D.T @ C)
        Z = sla.solve_continuous_are(Ar.T, C.T, B @ np.linalg.solve(S, B.T), R)
        H = -(B @ D.T + Z @ C.T) @ np.linalg.inv(R)
        Rih = np.real(sla.inv(sla.sqrtm(R)))
        Af = A + H @ C
        Bf = np.hstack([B + H @ D, H])
        Cf = Rih @ C
        P = sla.solve_continuous_lyapunov(Af, -Bf @ Bf.T)
        Q = sla.solve_continuous_lyapunov(Af.T, -Cf.T @ Cf)
    hsv = np.sqrt(np.abs(np.linalg.eigvals(P @ Q)))
    hn = float(np.max(hsv))
    if hn >= 1.0:
        raise ValueError(f"Hankel norm of [N M] is {hn} >= 1; factorisation is not normalised")
    return float((1.0 - hn**2) ** -0.5)
