"""Discrete state-space controller stepper with output limits, anti-windup and bumpless start.

Controller ``x[k+1] = A x[k] + B e[k]``, ``v[k] = C x[k] + D e[k]`` (feedback part), total command
``u[k] = sat(u_ff[k] + v[k], lower[k], upper[k])``. Limits are arguments of every step because they
change (motor ±limit from ``MCU_Motor``, clutch ``0 … capacity``).

Anti-windup: observer form (Åström & Rundqwist) ::

    x[k+1] = A x[k] + B e[k] + L (v_sat[k] − v[k]),      v_sat = u − u_ff

which is the nominal controller while nothing saturates and ``x[k+1] = (A − L C) x + (B − L D) e
+ L v_sat`` (Schur-stable, so the state stays bounded) while saturated. ``L`` is the steady-state
Kalman predictor gain of ``(A, C)`` (identity weights), so ``A − L C`` is Schur.

Bumpless transfer: :meth:`DiscreteController.reset` chooses the state so the first feedback output
equals the requested value exactly, and among those states the one closest to a steady state
(minimum ``‖(A − I) x + B e0‖``, lightly regularised), so the second output does not jump either.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

__all__ = ["DiscreteController", "StateSpaceLike"]


class StateSpaceLike(Protocol):
    """Anything with discrete state-space matrices and a sample time (e.g. ``control.StateSpace``)."""

    A: Any
    B: Any
    C: Any
    D: Any
    dt: Any


class DiscreteController:
    """Stepper for a discrete state-space controller (pure: no clock, no I/O).

    Parameters
    ----------
    K : StateSpaceLike
        Discrete controller (``A, B, C, D`` and ``dt > 0``; a discrete ``control.StateSpace``
        qualifies), inputs = errors, outputs = feedback commands (SI units of the plant).
    antiwindup_gain : numpy.ndarray, optional
        ``L`` (n×m); default: Kalman predictor gain making ``A − L C`` Schur stable (a Riccati
        solve: the design files carry it precomputed, see :meth:`from_matrices`).
    output_null_space : numpy.ndarray, optional
        Orthonormal basis of the null space of ``C`` used by :meth:`reset` (default: computed with
        SciPy on the first reset; the design files carry it precomputed).
    """

    def __init__(self, K: StateSpaceLike, antiwindup_gain: np.ndarray | None = None,
                 output_null_space: np.ndarray | None = None) -> None:
        dt = getattr(K, "dt", None)
        if dt is None or dt is True or not float(dt) > 0:
            raise ValueError("DiscreteController needs a discrete-time controller with a sample time")
        self.A = np.asarray(K.A, dtype=float)
        self.B = np.asarray(K.B, dtype=float)
        self.C = np.asarray(K.C, dtype=float)
        self.D = np.asarray(K.D, dtype=float)
        self.dt = float(dt)
        self.n, self.ninputs, self.noutputs = self.A.shape[0], self.B.shape[1], self.C.shape[0]
        if antiwindup_gain is None:
            antiwindup_gain = self._default_aw_gain()
        self.L = np.array(antiwindup_gain, dtype=float).reshape(self.n, self.noutputs)
        self._null_space = None if output_null_space is None else np.asarray(output_null_space, dtype=float)
        if self._null_space is not None and self._null_space.shape[0] != self.n:
            raise ValueError(f"output_null_space needs {self.n} rows, got {self._null_space.shape[0]}")
        self.x = np.zeros(self.n)
        self.saturated = np.zeros(self.noutputs, dtype=bool)

    @classmethod
    def from_matrices(cls, A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, dt_s: float,
                      antiwindup_gain: np.ndarray | None = None,
                      output_null_space: np.ndarray | None = None) -> DiscreteController:
        """Controller from plain matrices (as loaded from a design file) and sample time (s)."""
        return cls(_Matrices(A, B, C, D, dt_s), antiwindup_gain, output_null_space)

    @property
    def output_null_space(self) -> np.ndarray:
        """Orthonormal basis of the null space of ``C`` (n × (n − rank C))."""
        if self._null_space is None:
            import scipy.linalg as sla  # only when not given (the design files give it)

            self._null_space = sla.null_space(self.C)
        return self._null_space

    def _default_aw_gain(self) -> np.ndarray:
        if self.n == 0:
            return np.zeros((0, self.noutputs))
        import scipy.linalg as sla  # a Riccati solve: only when no gain is given

        P = sla.solve_discrete_are(self.A.T, self.C.T, np.eye(self.n), np.eye(self.noutputs))
        L = self.A @ P @ self.C.T @ np.linalg.inv(np.eye(self.noutputs) + self.C @ P @ self.C.T)
        if np.max(np.abs(np.linalg.eigvals(self.A - L @ self.C))) >= 1.0:  # pragma: no cover
            raise ValueError("could not find a stabilising anti-windup gain (C, A not detectable)")
        return L

    @property
    def antiwindup_spectral_radius(self) -> float:
        """Spectral radius of ``A − L C`` (state dynamics while saturated)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.A - self.L @ self.C)))) if self.n else 0.0

    def reset(self, u0: np.ndarray | float = 0.0, e0: np.ndarray | float = 0.0) -> None:
        """Bumpless initialisation: the next :meth:`output` with error ``e0`` equals ``u0``.

        Parameters
        ----------
        u0 : array_like, shape (noutputs,)
            Wanted first feedback output (total command minus feed-forward), plant input units.
        e0 : array_like, shape (ninputs,)
            Error at the first step.
        """
        u0 = np.broadcast_to(np.asarray(u0, dtype=float), (self.noutputs,))
        e0 = np.broadcast_to(np.asarray(e0, dtype=float), (self.ninputs,))
        self.saturated[:] = False
        if self.n == 0:
            self.x = np.zeros(0)
            return
        target = u0 - self.D @ e0
        # min ||(A - I) x + B e0||^2 + lam ||x||^2  s.t.  C x = target
        xp = np.linalg.lstsq(self.C, target, rcond=None)[0]
        N = self.output_null_space
        if N.shape[1] == 0:
            self.x = xp
            return
        M = self.A - np.eye(self.n)
        lam = 1e-6 * max(1.0, float(np.linalg.norm(M))) ** 2
        lhs = np.vstack([M @ N, np.sqrt(lam) * N])
        rhs = np.concatenate([-(M @ xp + self.B @ e0), -np.sqrt(lam) * xp])
        z = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        self.x = xp + N @ z

    def output(self, e: np.ndarray) -> np.ndarray:
        """Unsaturated feedback output ``C x + D e`` for error ``e`` (does not advance the state)."""
        return self.C @ self.x + self.D @ np.asarray(e, dtype=float)

    def step(self, e: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             u_ff: np.ndarray | None = None) -> np.ndarray:
        """Advance one sample.

        Parameters
        ----------
        e : array_like, shape (ninputs,)
            Error ``r − y`` at this sample.
        lower, upper : array_like, shape (noutputs,)
            Limits on the **total** command ``u_ff + v`` this sample (plant input units); use
            ``±inf`` for none.
        u_ff : array_like, optional
            Feed-forward added before saturation (default 0).

        Returns
        -------
        numpy.ndarray, shape (noutputs,)
            Saturated total command.
        """
        e = np.asarray(e, dtype=float)
        # ndarray.dot: the same BLAS products as ``@`` (same bits) with less dispatch per call
        x = self.x
        v = self.C.dot(x) + self.D.dot(e)
        uff = np.zeros(self.noutputs) if u_ff is None else np.asarray(u_ff, dtype=float)
        u = np.minimum(np.maximum(uff + v, lower), upper)
        dv = (u - uff) - v
        self.saturated = dv != 0.0
        self.x = self.A.dot(x) + self.B.dot(e) + self.L.dot(dv)
        return u


class _Matrices:
    """Minimal :class:`StateSpaceLike` record."""

    __slots__ = ("A", "B", "C", "D", "dt")

    def __init__(self, A: Any, B: Any, C: Any, D: Any, dt: float) -> None:
        self.A, self.B, self.C, self.D, self.dt = A, B, C, D, dt
