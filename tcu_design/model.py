"""Control-oriented driveline model of the inertia phase (docs/DESIGN.md §2.2), for any upshift n → n+1.

States ``x = (ω_s, ω_o − ω_w, T_o)``: on-coming clutch slip ``ω_s = ω_in − i_on ω_o`` (rad/s,
positive during a power-on upshift and decreasing to 0 at lock-up), drive-shaft twist rate (rad/s),
output-shaft torque (N·m). Inputs ``u = (T_in, T_c,off, T_c,on)`` (N·m), ``T_in = T_e + T_m``;
disturbance ``T_load`` (N·m at the wheels). From the bodies of docs/DESIGN.md §2.1::

    J_in ω̇_in = T_in − T_c,off − T_c,on
    J_t  ω̇_o  = i_off T_c,off + i_on T_c,on − T_o
    J_v  ω̇_w  = T_o − T_load,        T_o = k_o θ + c_o (ω_o − ω_w)

    ẋ1 = (T_in − T_c,off − T_c,on)/J_in − i_on (i_off T_c,off + i_on T_c,on − T_o)/J_t
    ẋ2 = (i_off T_c,off + i_on T_c,on − T_o)/J_t − (T_o − T_load)/J_v
    ẋ3 = k_o x2 + c_o ẋ2

NOTE: this deliberately differs from the paper's eq. (1): the paper prints the same structure
(zero pattern, ``c_o`` rows) but its entries mix two referrals of ``J_a2,eq`` and name
``T_v``/``T_cl`` inconsistently (typos). The matrices here are re-derived from first principles
as in docs/DESIGN.md §2.2; for the 1→2 shift ``i_off = i_1``, ``i_on = i_2`` and they equal DESIGN's A, B, E.

Clutch/shaft convention: odd gears are on shaft 1 (clutch 1), even gears on shaft 2 (clutch 2);
the off-going clutch is the one of ``from_gear``'s shaft, the on-coming one that of ``to_gear``.
In the inertia phase ``T_c,off ≈ 0`` and the 2×2 plant ``G`` maps ``(T_in, T_c,on)`` to
``(ω_s, T_o)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from tcu_service.control.driveline import DrivelineParams, validate_gear_pair

__all__ = ["DrivelineParams", "ControlModel", "control_model", "sampled_plant_with_delay",
           "validate_gear_pair", "model_hash"]


@dataclass(frozen=True)
class ControlModel:
    """Continuous-time control-oriented model ``ẋ = A x + B u + E T_load``.

    Attributes
    ----------
    params : DrivelineParams
    A : numpy.ndarray, shape (3, 3)
    B : numpy.ndarray, shape (3, 3)
        Columns ``(T_in, T_c,off, T_c,on)``.
    E : numpy.ndarray, shape (3, 1)
        Road-load input (N·m at the wheels).
    C : numpy.ndarray, shape (2, 3)
        Outputs ``(ω_s, T_o)``.
    """

    params: DrivelineParams
    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray

    @property
    def G(self) -> control.StateSpace:
        """Inertia-phase plant ``(T_in, T_c,on) → (ω_s, T_o)``, continuous, 3 states."""
        return control.ss(self.A, self.B[:, [0, 2]], self.C, np.zeros((2, 2)),
                          inputs=["T_in", "T_c_on"], outputs=["slip", "T_o"])

    @property
    def G_full(self) -> control.StateSpace:
        """``(T_in, T_c,off, T_c,on, T_load) → (ω_s, T_o)``, continuous."""
        return control.ss(self.A, np.hstack([self.B, self.E]), self.C, np.zeros((2, 4)))


def control_model(params: DrivelineParams) -> ControlModel:
    """Build the matrices of docs/DESIGN.md §2.2 for the given parameters.

    Parameters
    ----------
    params : DrivelineParams

    Returns
    -------
    ControlModel
    """
    p = params
    s = 1.0 / p.j_t + 1.0 / p.j_v
    A = np.array([
        [0.0, 0.0, p.i_on / p.j_t],
        [0.0, 0.0, -s],
        [0.0, p.k_o, -p.c_o * s],
    ])
    B = np.array([
        [1.0 / p.j_in, -(1.0 / p.j_in + p.i_off * p.i_on / p.j_t), -(1.0 / p.j_in + p.i_on**2 / p.j_t)],
        [0.0, p.i_off / p.j_t, p.i_on / p.j_t],
        [0.0, p.c_o * p.i_off / p.j_t, p.c_o * p.i_on / p.j_t],
    ])
    E = np.array([[0.0], [1.0 / p.j_v], [p.c_o / p.j_v]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return ControlModel(params=p, A=A, B=B, E=E, C=C)


def sampled_plant_with_delay(params: DrivelineParams, ts_s: float, delay_samples: int = 1) -> control.StateSpace:
    """ZOH-sampled inertia-phase plant with ``delay_samples`` of input transport delay.

    State order: the 3 model states, then ``2·delay_samples`` delay states (oldest last).
    Inputs ``(T_in, T_c,on)`` (N·m) as commanded by the TCU at step k reach the driveline at k+d.

    Parameters
    ----------
    params : DrivelineParams
    ts_s : float
        Sample time (s).
    delay_samples : int
        Whole samples of transport delay (≥ 0).

    Returns
    -------
    control.StateSpace
        Discrete, ``dt = ts_s``, ``D = 0``.
    """
    if ts_s <= 0:
        raise ValueError(f"ts_s must be > 0, got {ts_s}")
    Gd = control.c2d(control_model(params).G, ts_s, method="zoh")
    Ad, Bd, Cd = np.asarray(Gd.A), np.asarray(Gd.B), np.asarray(Gd.C)
    if delay_samples <= 0:
        return control.ss(Ad, Bd, Cd, np.zeros((2, 2)), ts_s)
    n, m = Ad.shape[0], Bd.shape[1]
    nd = m * delay_samples
    A = np.zeros((n + nd, n + nd))
    B = np.zeros((n + nd, m))
    A[:n, :n] = Ad
    A[:n, n + nd - m:] = Bd  # oldest delayed input drives the plant
    B[n:n + m] = np.eye(m)
    for k in range(1, delay_samples):
        A[n + k * m:n + (k + 1) * m, n + (k - 1) * m:n + k * m] = np.eye(m)
    C = np.hstack([Cd, np.zeros((2, nd))])
    return control.ss(A, B, C, np.zeros((2, m)), ts_s)


def model_hash(params: DrivelineParams, ts_s: float, delay_samples: int = 1) -> str:
    """Hash of the design plant of one upshift: the continuous model matrices ``A, B, E, C`` of
    :func:`control_model`, the sample time and the transport delay (what a design is made from;
    a change of the model's equations changes it even at the same calibration)."""
    from tcu_service.control.designfile import canonical_hash

    m = control_model(params)
    return canonical_hash({
        "model": "inertia-phase control-oriented model, states (slip, twist rate, T_o)",
        "A": m.A.tolist(), "B": m.B.tolist(), "E": m.E.tolist(), "C": m.C.tolist(),
        "ts_s": float(ts_s), "delay_samples": int(delay_samples),
    })
