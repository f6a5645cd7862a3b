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

from dataclasses import dataclass, replace

import control
import numpy as np

from tcu_service.calibration import Calibration

__all__ = ["DrivelineParams", "ControlModel", "control_model", "sampled_plant_with_delay"]


@dataclass(frozen=True)
class DrivelineParams:
    """Lumped parameters of the control-oriented model for one gear pair.

    Attributes
    ----------
    j_in : float
        Power-source-side inertia ``J_in`` (kg·m²).
    j_t : float
        Transmission inertia referred to the output shaft ``J_t`` (kg·m²).
    j_v : float
        Vehicle inertia at the wheels ``J_v`` (kg·m²).
    k_o : float
        Drive-shaft stiffness (N·m/rad).
    c_o : float
        Drive-shaft damping (N·m·s/rad).
    i_off, i_on : float
        Overall ratios (input-shaft speed / output speed) of the off-going and on-coming gear.
    from_gear, to_gear : int
        The gear pair.
    """

    j_in: float
    j_t: float
    j_v: float
    k_o: float
    c_o: float
    i_off: float
    i_on: float
    from_gear: int
    to_gear: int

    @classmethod
    def from_calibration(cls, cal: Calibration, from_gear: int, to_gear: int) -> "DrivelineParams":
        """Parameters of the ``from_gear → to_gear`` shift from a :class:`Calibration`."""
        validate_gear_pair(from_gear, to_gear)
        return cls(
            j_in=cal.input_inertia_kg_m2,
            j_t=cal.transmission_inertia_kg_m2(from_gear, to_gear),
            j_v=cal.vehicle_inertia_kg_m2,
            k_o=cal.shaft_stiffness_nm_rad,
            c_o=cal.shaft_damping_nm_s_rad,
            i_off=cal.overall_ratio(from_gear),
            i_on=cal.overall_ratio(to_gear),
            from_gear=from_gear,
            to_gear=to_gear,
        )

    def scaled(self, j_in: float = 1.0, j_t: float = 1.0, j_v: float = 1.0, k_o: float = 1.0) -> "DrivelineParams":
        """Copy with ``J_in, J_t, J_v, k_o`` multiplied by the given factors (robustness corners)."""
        return replace(self, j_in=self.j_in * j_in, j_t=self.j_t * j_t, j_v=self.j_v * j_v, k_o=self.k_o * k_o)

    def post_lock_output_torque_nm(self, input_torque_nm: float, road_load_nm: float = 0.0) -> float:
        """Output-shaft torque once the on-coming clutch is locked (rigid driveline), N·m.

        ``(J_v + J_t + J_in i_on²) ω̇_w = i_on T_in − T_load`` and ``T_o = T_load + J_v ω̇_w``.
        Ending the inertia-phase torque reference here avoids the lock-up torque step.
        """
        j_total = self.j_v + self.j_t + self.j_in * self.i_on**2
        return road_load_nm + self.j_v * (self.i_on * input_torque_nm - road_load_nm) / j_total

    # rigid-body (low-frequency) gains, T_c,off = 0:
    @property
    def slip_gain_input(self) -> float:
        """``a``: ``ω̇_s ≈ a T_in + b T_c,on`` (rad/s² per N·m)."""
        return 1.0 / self.j_in

    @property
    def slip_gain_clutch(self) -> float:
        """``b = −(1/J_in + i_on²/(J_t + J_v))`` (rad/s² per N·m), rigid driveline."""
        return -(1.0 / self.j_in + self.i_on**2 / (self.j_t + self.j_v))

    @property
    def torque_gain_clutch(self) -> float:
        """``c = i_on J_v/(J_t + J_v)``: quasi-static ``T_o ≈ c T_c,on`` (N·m per N·m)."""
        return self.i_on * self.j_v / (self.j_t + self.j_v)


def validate_gear_pair(from_gear: int, to_gear: int) -> None:
    """Raise ``ValueError`` unless ``to_gear = from_gear + 1`` within 1..6 (upshifts only)."""
    if not (isinstance(from_gear, int) and isinstance(to_gear, int)):
        raise ValueError(f"gears must be integers, got {from_gear!r}, {to_gear!r}")
    if not (1 <= from_gear <= 5 and to_gear == from_gear + 1):
        raise ValueError(
            f"only single-step upshifts n→n+1 with n in 1..5 are supported, got {from_gear}→{to_gear}"
        )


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
