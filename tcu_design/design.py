"""Inertia-phase H∞ loop-shaping design at 10 ms (docs/DESIGN.md §3.2), per upshift.

Design plant: the control-oriented model (:mod:`tcu_design.model`) sampled with ZOH at
``Ts`` plus one sample of CAN transport delay on both inputs. Pre-compensator::

    W1(s) = G_lf(s)⁻¹ · diag(ω_m/s · (s + z_m)/s,  ω_c/s)
    G_lf(s) = [[a/s, b/s], [0, c]]       (rigid-body part of G: ω̇_s ≈ a T_in + b T_c,on, T_o ≈ c T_c,on)

i.e. the desired loop shapes are the paper's pure integrators with crossovers ω_m = 25 rad/s (motor
/ slip loop) and ω_c = 17.5 rad/s (clutch / output-torque loop), with an extra integral boost
``(s + z_m)/s`` (z_m = 12 rad/s, below the 25 rad/s crossover) on the slip loop so that a constant
input-torque error (feed-forward error, engine torque error) leaves no steady slip error (the plain
docs/DESIGN.md §3.2 shape gives integral action on the torque loop only; the slip loop's integrator would be
the plant's). The loop-shaping synthesis, the CAN delay and the shaft mode pull the realised
crossover of the torque loop well below ``ω_c``: ``ω_c`` = 10 rad/s gave only 6.0 rad/s
(:func:`crossover_frequencies`); 17.5 rad/s gives the paper's 10 rad/s (10.0 on 1→2, 10.1 on 2→3)
with γ and the corner spectral radii unchanged (see docs/RESULTS.md §6).
The slip loop was the paper's 20 rad/s with z_m = 8 rad/s (γ = 2.14, slowest closed-loop mode
τ ≈ 0.15 s): the slip then lagged its reference by ≈ 1 rad/s at the end of the phase, which at the
reference's 25 rad/s² terminal rate is 20–40 ms of inertia phase (1→2 … 3→4: 0.421–0.427 s).
25 rad/s / 12 rad/s gives γ = 2.30 (≤ 2.5), τ ≈ 0.10 s, all 81 ±30 % corners stable (worst
spectral radius 0.918) and 0.391–0.413 s on every pair; 30 / 15 (γ = 2.42, τ ≈ 0.08 s) was faster
still but let a 30 % weak feed-forward land 1→2 in 0.350 s.
``W1`` is discretised with ZOH, ``W2 = I``; the synthesis is discrete
(:func:`tcu_design.ncfsyn.ncfsyn`, factor 1.1).

Feedback convention of the final controller: ``K = −W1 Ks W2`` is stored for **negative feedback**,
``u_fb = K (r − y)`` with ``y = (ω_s, T_o)`` and ``u = (T_in, T_c,on)``; this is the same loop as
the positive-feedback ``u = W1 Ks W2 y`` of the synthesis.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import control
import numpy as np

from tcu_design.model import DrivelineParams, sampled_plant_with_delay, validate_gear_pair
from tcu_design.ncfsyn import NcfsynResult, ncfsyn
from tcu_service.calibration import Calibration

__all__ = [
    "CornerResult",
    "InertiaDesign",
    "design_inertia_controller",
    "make_w1",
    "closed_loop_A",
    "corner_table",
    "crossover_frequencies",
]

MOTOR_LOOP_CROSSOVER_RAD_S = 25.0
CLUTCH_LOOP_CROSSOVER_RAD_S = 17.5  # W1 target; realised torque-loop crossover 10.0 rad/s (10 → 6.0 rad/s)
# (slip loop: 20 rad/s, z_m 8 rad/s before; see the module docstring)
SLIP_INTEGRAL_ZERO_RAD_S = 12.0
SYNTHESIS_FACTOR = 1.1
CORNER_SCALES = (0.7, 1.0, 1.3)


@dataclass(frozen=True)
class CornerResult:
    """One robustness corner: factors on ``J_in, J_t, J_v, k_o`` and the closed-loop spectral radius."""

    j_in: float
    j_t: float
    j_v: float
    k_o: float
    spectral_radius: float

    @property
    def stable(self) -> bool:
        """``True`` if the sampled closed loop is Schur stable (spectral radius < 1)."""
        return self.spectral_radius < 1.0


@dataclass(frozen=True, eq=False)
class InertiaDesign:
    """Result of :func:`design_inertia_controller`.

    Attributes
    ----------
    from_gear, to_gear : int
    ts_s : float
        Sample time (s).
    params : DrivelineParams
        Nominal design parameters.
    plant : control.StateSpace
        Sampled design plant incl. one sample of delay; inputs ``(T_in, T_c,on)`` N·m, outputs
        ``(ω_s rad/s, T_o N·m)``.
    W1 : control.StateSpace
        Discrete pre-compensator.
    shaped_plant : control.StateSpace
        ``G_s = G W1``.
    synthesis : NcfsynResult
        ``Ks`` (positive feedback around ``G_s``), ``gamma_min``, ``gamma``, ``epsilon_max``.
    K : control.StateSpace
        Final controller for **negative** feedback ``u = K (r − y)``: ``K = −W1 Ks``.
    feedback : str
        ``"negative"``.
    nominal_spectral_radius : float
        Of the nominal sampled closed loop.
    corners : tuple[CornerResult, ...]
        The 81 corners of ±30 % on ``J_in, J_t, J_v, k_o``.
    antiwindup_gain : numpy.ndarray
        ``L`` of the observer-form anti-windup of :class:`tcu_service.control.runtime.DiscreteController`
        (precomputed here so that building a runtime controller costs no Riccati solve).
    """

    from_gear: int
    to_gear: int
    ts_s: float
    params: DrivelineParams
    plant: control.StateSpace
    W1: control.StateSpace
    shaped_plant: control.StateSpace
    synthesis: NcfsynResult
    K: control.StateSpace
    feedback: str
    nominal_spectral_radius: float
    corners: tuple[CornerResult, ...]
    antiwindup_gain: np.ndarray | None = None

    @property
    def gamma_min(self) -> float:
        return self.synthesis.gamma_min

    @property
    def gamma(self) -> float:
        return self.synthesis.gamma

    @property
    def epsilon_max(self) -> float:
        return self.synthesis.epsilon_max

    @property
    def worst_corner(self) -> CornerResult:
        """Corner with the largest closed-loop spectral radius."""
        return max(self.corners, key=lambda c: c.spectral_radius)

    @property
    def Ks(self) -> control.StateSpace:
        return self.synthesis.Ks


def make_w1(params: DrivelineParams, ts_s: float,
            motor_crossover_rad_s: float = MOTOR_LOOP_CROSSOVER_RAD_S,
            clutch_crossover_rad_s: float = CLUTCH_LOOP_CROSSOVER_RAD_S,
            slip_integral_zero_rad_s: float = SLIP_INTEGRAL_ZERO_RAD_S) -> control.StateSpace:
    """Discrete (ZOH) pre-compensator ``W1 = G_lf⁻¹ · diag(ω_m (s+z_m)/s², ω_c/s)``.

    Parameters
    ----------
    params : DrivelineParams
    ts_s : float
        Sample time (s).
    motor_crossover_rad_s, clutch_crossover_rad_s : float
        Desired crossovers of the slip (motor) and output-torque (clutch) loops (rad/s).
    slip_integral_zero_rad_s : float
        Zero of the slip-loop integral boost (rad/s); 0 gives the plain docs/DESIGN.md §3.2 shape.

    Returns
    -------
    control.StateSpace
        2 inputs (shaped-plant inputs), 2 outputs ``(T_in, T_c,on)`` N·m; 1 or 2 states.
    """
    a, b, c = params.slip_gain_input, params.slip_gain_clutch, params.torque_gain_clutch
    wm, wc, zm = motor_crossover_rad_s, clutch_crossover_rad_s, slip_integral_zero_rad_s
    if zm > 0:
        A = np.zeros((2, 2))
        B = np.eye(2)
        C = np.array([[wm * zm / a, -b * wc / (a * c)], [0.0, wc / c]])
        D = np.array([[wm / a, 0.0], [0.0, 0.0]])
    else:
        A = np.zeros((1, 1))
        B = np.array([[0.0, 1.0]])
        C = np.array([[-b * wc / (a * c)], [wc / c]])
        D = np.array([[wm / a, 0.0], [0.0, 0.0]])
    return control.c2d(control.ss(A, B, C, D), ts_s, method="zoh")


def closed_loop_A(plant: control.StateSpace, K: control.StateSpace) -> np.ndarray:
    """State matrix of the sampled loop ``u = K(r − y)`` around a strictly proper ``plant``."""
    Ap, Bp, Cp = (np.asarray(M, dtype=float) for M in (plant.A, plant.B, plant.C))
    Ak, Bk, Ck, Dk = (np.asarray(M, dtype=float) for M in (K.A, K.B, K.C, K.D))
    if np.any(np.asarray(plant.D) != 0):
        raise ValueError("closed_loop_A expects a strictly proper plant")
    return np.block([[Ap - Bp @ Dk @ Cp, Bp @ Ck], [-Bk @ Cp, Ak]])


def spectral_radius(M: np.ndarray) -> float:
    """Largest eigenvalue magnitude."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def corner_table(params: DrivelineParams, K: control.StateSpace, ts_s: float,
                 scales: tuple[float, ...] = CORNER_SCALES) -> tuple[CornerResult, ...]:
    """Closed-loop spectral radius at every corner of ``scales`` on ``J_in, J_t, J_v, k_o``.

    Parameters
    ----------
    params : DrivelineParams
        Nominal parameters.
    K : control.StateSpace
        Negative-feedback discrete controller.
    ts_s : float
        Sample time (s).
    scales : tuple of float
        Factors per parameter (default ``(0.7, 1.0, 1.3)`` → 81 corners).

    Returns
    -------
    tuple[CornerResult, ...]
    """
    out = []
    for fj_in, fj_t, fj_v, fk in itertools.product(scales, repeat=4):
        P = sampled_plant_with_delay(params.scaled(fj_in, fj_t, fj_v, fk), ts_s, 1)
        out.append(CornerResult(fj_in, fj_t, fj_v, fk, spectral_radius(closed_loop_A(P, K))))
    return tuple(out)


def crossover_frequencies(design: InertiaDesign, n_freq: int = 3000) -> dict[str, float]:
    """Crossover of each loop of the loop gain ``L = G K`` (diagonal elements, rad/s).

    Returns the lowest frequency where ``|L_ii(e^{jωT})|`` drops below 1 for the slip (motor) loop
    ``"slip"`` and the output-torque (clutch) loop ``"torque"``, and ``"sigma_min"``/``"sigma_max"``
    crossovers of the singular values of ``L``.
    """
    L = design.plant * design.K
    w = np.logspace(-1, np.log10(np.pi / design.ts_s * 0.999), n_freq)
    resp = L.frequency_response(w)
    mag = np.asarray(resp.frdata)  # (out, in, freq)
    res: dict[str, float] = {}
    for name, i in (("slip", 0), ("torque", 1)):
        m = np.abs(mag[i, i, :])
        idx = np.nonzero(m < 1.0)[0]
        res[name] = float(w[idx[0]]) if idx.size else float("nan")
    sv = np.array([np.linalg.svd(mag[:, :, k], compute_uv=False) for k in range(len(w))])
    for name, col in (("sigma_max", 0), ("sigma_min", -1)):
        idx = np.nonzero(sv[:, col] < 1.0)[0]
        res[name] = float(w[idx[0]]) if idx.size else float("nan")
    return res


@functools.lru_cache(maxsize=32)
def design_inertia_controller(cal: Calibration, from_gear: int, to_gear: int, ts_s: float = 0.01, *,
                              motor_crossover_rad_s: float = MOTOR_LOOP_CROSSOVER_RAD_S,
                              clutch_crossover_rad_s: float = CLUTCH_LOOP_CROSSOVER_RAD_S,
                              slip_integral_zero_rad_s: float = SLIP_INTEGRAL_ZERO_RAD_S,
                              factor: float = SYNTHESIS_FACTOR) -> InertiaDesign:
    """Design the inertia-phase controller of the ``from_gear → to_gear`` upshift (cached).

    Parameters
    ----------
    cal : Calibration
        Nominal parameters (hashable, frozen).
    from_gear, to_gear : int
        Upshift ``n → n+1``.
    ts_s : float
        Controller sample time (s), default 10 ms.
    motor_crossover_rad_s, clutch_crossover_rad_s, slip_integral_zero_rad_s : float
        Loop-shape parameters, see :func:`make_w1`.
    factor : float
        ``γ = factor · γ_min`` of the synthesis.

    Returns
    -------
    InertiaDesign
        Discrete negative-feedback ``K`` (``u = K (r − y)``), synthesis figures, corner table.

    Raises
    ------
    ValueError
        Bad gear pair or sample time; synthesis failure.
    """
    validate_gear_pair(from_gear, to_gear)
    if not ts_s > 0:
        raise ValueError(f"ts_s must be > 0, got {ts_s}")
    params = DrivelineParams.from_calibration(cal, from_gear, to_gear)
    plant = sampled_plant_with_delay(params, ts_s, 1)
    W1 = make_w1(params, ts_s, motor_crossover_rad_s, clutch_crossover_rad_s, slip_integral_zero_rad_s)
    Gs = plant * W1
    syn = ncfsyn(Gs, factor)
    K = -(W1 * syn.Ks)
    K = control.ss(K.A, K.B, K.C, K.D, ts_s, inputs=["e_slip", "e_T_o"], outputs=["T_in", "T_c_on"])
    rho_nom = spectral_radius(closed_loop_A(plant, K))
    corners = corner_table(params, K, ts_s)
    from tcu_service.control.runtime import DiscreteController

    aw = DiscreteController(K).L
    aw.setflags(write=False)
    return InertiaDesign(
        from_gear=from_gear, to_gear=to_gear, ts_s=ts_s, params=params, plant=plant, W1=W1,
        shaped_plant=Gs, synthesis=syn, K=K, feedback="negative", nominal_spectral_radius=rho_nom,
        corners=corners, antiwindup_gain=aw,
    )
