"""Decentralised PD baseline (the paper's §3.2): one PD per loop on the same feed-forward as the H∞ design.

* motor / input-torque loop on slip: ``T_in,fb = Kp_s e_s + Kd_s ė_s``,
* clutch loop on output torque: ``T_c,fb = Kp_T e_T + Kd_T ė_T``,

with ``e = r − y`` and the derivative through a first-order filter (time constant ``Tf``).

Tuning (documented; :func:`default_pd_gains`):

* slip loop ``≈ a/s`` (rigid body, ``a = 1/J_in``): ``Kp_s = ω_m J_in`` gives the same 20 rad/s
  crossover as the H∞ slip loop; ``Kd_s = 0.02 N·m·s²/rad`` (small, damps the delay);
* torque loop ``≈ c`` (static gain ``c = i_on J_v/(J_t + J_v)``) with the 75 rad/s shaft mode and one
  sample of delay: ``Kp_T = g/c`` with loop gain ``g = 0.8`` and ``Kd_T = 0.001/c`` s. ``g = 2`` is
  unstable with the delay; ``g ≥ 1.2`` degrades nominal tracking (resonance).

The values came from a grid search (``Kp_s`` 2…8, ``Kd_s`` 0…0.05, ``g`` 0.1…1.2, ``Kd_T`` 0…0.003/c)
on the nominal reference 1→2 shift (linear model, 1-sample delay, ff_error 0) minimising the RMS slip
and torque errors normalised by 134 rad/s and 1000 N·m: all of ``g`` 0.5…1.0 match the H∞ nominal
tracking (slip RMS ≈ 0.17 rad/s, torque RMS ≈ 1.3 N·m vs H∞ 0.18 / 2.9); ``g = 0.8`` was taken as
the most robust of those to feed-forward error. No integrator, by construction (as in the paper),
so a feed-forward error shows up one to one divided by ``1 + g`` in the torque tracking.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcu_service.control.model import DrivelineParams

__all__ = ["PDGains", "default_pd_gains", "DecentralisedPD"]


@dataclass(frozen=True)
class PDGains:
    """Gains of the two loops (SI: N·m per rad/s, N·m per N·m, times seconds for the D terms)."""

    kp_slip: float
    kd_slip: float
    kp_torque: float
    kd_torque: float
    derivative_filter_s: float = 0.02


def default_pd_gains(params: DrivelineParams, motor_crossover_rad_s: float = 20.0,
                     torque_loop_gain: float = 0.8) -> PDGains:
    """Gains per the tuning rule in the module docstring."""
    return PDGains(
        kp_slip=motor_crossover_rad_s * params.j_in,
        kd_slip=0.02,
        kp_torque=torque_loop_gain / params.torque_gain_clutch,
        kd_torque=0.001 / params.torque_gain_clutch,
        derivative_filter_s=0.02,
    )


class DecentralisedPD:
    """Two independent PD loops with filtered derivative, output limits and bumpless start.

    Parameters
    ----------
    gains : PDGains
    ts_s : float
        Sample time (s).
    bump_decay_s : float
        Bumpless start: the difference between the requested first output and the PD output
        decays with this time constant (s); there is no integrator to absorb it.
    """

    def __init__(self, gains: PDGains, ts_s: float, bump_decay_s: float = 0.05) -> None:
        self.g = gains
        self.ts_s = float(ts_s)
        self.kp = np.array([gains.kp_slip, gains.kp_torque])
        self.kd = np.array([gains.kd_slip, gains.kd_torque])
        tf = gains.derivative_filter_s
        self._alpha = tf / (tf + self.ts_s)
        self._decay = float(np.exp(-self.ts_s / bump_decay_s)) if bump_decay_s > 0 else 0.0
        self.e_prev = np.zeros(2)
        self.de = np.zeros(2)
        self.offset = np.zeros(2)

    def reset(self, u0: np.ndarray, e0: np.ndarray) -> None:
        """Next feedback output with error ``e0`` equals ``u0`` (then the offset decays)."""
        e0 = np.asarray(e0, dtype=float)
        self.e_prev = e0.copy()
        self.de = np.zeros(2)
        self.offset = np.asarray(u0, dtype=float) - self.kp * e0

    def step(self, e: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             u_ff: np.ndarray | None = None) -> np.ndarray:
        """One sample: saturated total command ``sat(u_ff + Kp e + Kd ė + offset)``."""
        e = np.asarray(e, dtype=float)
        self.de = self._alpha * self.de + (1.0 - self._alpha) * (e - self.e_prev) / self.ts_s
        self.e_prev = e
        v = self.kp * e + self.kd * self.de + self.offset
        self.offset = self.offset * self._decay
        uff = np.zeros(2) if u_ff is None else np.asarray(u_ff, dtype=float)
        return np.minimum(np.maximum(uff + v, lower), upper)
