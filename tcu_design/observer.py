"""Offline design of the output-shaft torque observer (:mod:`tcu_service.control.observer`).

For each mode of a gear pair (slipping; locked in the from- or to-gear) the continuous model of
the output side is sampled with ZOH and the observer poles are placed (``scipy.signal.place_poles``)
at ``z = e^{p Ts}``. The runtime only loads the resulting matrices from the design files.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.signal

from tcu_service.calibration import Calibration
from tcu_service.control.observer import (
    OBSERVER_POLES_RAD_S,
    ObserverMode,
    OutputTorqueObserver,
)

__all__ = ["design_observer", "observer_mode", "observer_modes"]


def observer_mode(j_o: float, j_v: float, k: float, c: float, ts: float, wheel_side: bool,
                  poles: tuple[float, ...]) -> ObserverMode:
    """Discrete observer matrices for one configuration.

    Parameters
    ----------
    j_o : float
        Inertia on the output-shaft side (kg·m²): ``J_t`` while slipping, ``J_t + i_k² J_in`` locked.
    j_v : float
        Vehicle inertia at the wheels (kg·m²).
    k, c : float
        Shaft stiffness (N·m/rad) and damping (N·m·s/rad).
    ts : float
        Sample time (s).
    wheel_side : bool
        The constant disturbance acts at the wheels (locked) instead of the output shaft (slipping).
    poles : tuple of float
        Continuous-equivalent poles (rad/s).

    Returns
    -------
    ObserverMode
    """
    A = np.array([
        [-c / j_o, c / j_o, -k / j_o, 0.0 if wheel_side else 1.0 / j_o],
        [c / j_v, -c / j_v, k / j_v, 1.0 / j_v if wheel_side else 0.0],
        [1.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
    ])
    # inputs: tau (into output shaft), T_load, frozen other disturbance (at the other side)
    B = np.array([
        [1.0 / j_o, 0.0, 1.0 / j_o if wheel_side else 0.0],
        [0.0, -1.0 / j_v, 0.0 if wheel_side else 1.0 / j_v],
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
    ])
    n = 4
    M = sla.expm(np.block([[A, B], [np.zeros((3, n + 3))]]) * ts)
    Ad = M[:n, :n]
    Bd = M[:n, n:]
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    zp = observer_poles_z(Ad, poles, ts)
    # current form: the error dynamics are (I − L C) Ad, placed directly on the pair
    # (Adᵀ, (C Ad)ᵀ). (Placing Ad − Lp C and taking L = Ad⁻¹ Lp is the same when Ad is well
    # conditioned, but Ad is nearly singular once the shaft mode is faster than the sampling:
    # the output-torque gain was 5.7e5 N·m per rad/s on 4→5 and 7e8 on 5→6.)
    # (YT iterations only improve robustness of the placement; 8 are plenty here)
    L = scipy.signal.place_poles(Ad.T, (C @ Ad).T, zp, maxiter=8).gain_matrix.T
    return ObserverMode(Ad=Ad, Bd=Bd, C=C, L=L, k=k, c=c)


def observer_poles_z(Ad: np.ndarray, poles_rad_s: tuple[float, ...], ts_s: float) -> np.ndarray:
    """Discrete observer poles: ``e^{p Ts}`` of the slowest ``poles_rad_s``, but every open-loop
    mode of ``Ad`` already faster than the fastest wanted pole is left where it is.

    While the on-coming clutch slips, the output side is the transmission inertia ``J_t`` (all
    shaft inertias referred to the output, ``∝ i²``) on the drive-shaft spring: ``J_t s² + c_o s
    + k_o``. In the low gears that is the lightly damped ≈ 75 rad/s shuffle mode (1→2); from 3→4 on
    ``J_t`` is so small that the mode is overdamped with one root at −394 (3→4), −926 (4→5) and
    ≈ −1700 rad/s (5→6), far beyond the 10 ms sampling (``|z| ≤ 0.02``): the shaft twist follows
    the clutch torque quasi-statically. Slowing such a mode down to the observer's −60…−90 rad/s
    needs gains that multiply the speed-sensor quantisation into 10⁵…10⁸ N·m of estimate, so it is
    kept (it converges by itself, faster than the observer needs).

    Parameters
    ----------
    Ad : numpy.ndarray
        Discrete observer model state matrix.
    poles_rad_s : tuple of float
        Wanted continuous-equivalent poles (rad/s, negative), one per state.
    ts_s : float
        Sample time (s).

    Returns
    -------
    numpy.ndarray
        ``len(poles_rad_s)`` discrete poles (complex pairs kept together).
    """
    want = np.exp(np.sort(np.asarray(poles_rad_s, dtype=float))[::-1] * ts_s)  # slowest first
    fastest = float(np.min(np.abs(want)))
    ev = np.linalg.eigvals(Ad)
    keep = ev[np.abs(ev) < fastest]
    keep = np.where(np.abs(keep.imag) < 1e-12, keep.real, keep)
    return np.concatenate([keep, want[: len(want) - len(keep)]])


def observer_modes(cal: Calibration, ts_s: float, from_gear: int, to_gear: int,
                   poles_rad_s: tuple[float, ...] = OBSERVER_POLES_RAD_S) -> dict[int | None, ObserverMode]:
    """The three modes of the ``from_gear → to_gear`` observer: slipping (``None``) and locked in
    either gear, from the calibration's ``J_t`` of the pair, ``J_v``, ``k_o``, ``c_o``, ``J_in``."""
    j_t = cal.transmission_inertia_kg_m2(from_gear, to_gear)
    modes: dict[int | None, ObserverMode] = {}
    for locked in (None, from_gear, to_gear):
        if locked is None:
            j_o, wheel_side = j_t, False
        else:
            j_o, wheel_side = j_t + cal.overall_ratio(locked) ** 2 * cal.input_inertia_kg_m2, True
        modes[locked] = observer_mode(j_o, cal.vehicle_inertia_kg_m2, cal.shaft_stiffness_nm_rad,
                                      cal.shaft_damping_nm_s_rad, ts_s, wheel_side, tuple(poles_rad_s))
    return modes


def design_observer(cal: Calibration, ts_s: float, from_gear: int = 1, to_gear: int = 2,
                    poles_rad_s: tuple[float, ...] = OBSERVER_POLES_RAD_S,
                    **kwargs: Any) -> OutputTorqueObserver:
    """A fresh :class:`OutputTorqueObserver` designed here (not loaded from a design file)."""
    if not ts_s > 0:
        raise ValueError(f"ts_s must be > 0, got {ts_s}")
    return OutputTorqueObserver(observer_modes(cal, ts_s, from_gear, to_gear, poles_rad_s), ts_s,
                                poles_rad_s, **kwargs)
