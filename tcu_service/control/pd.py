"""Decentralised PD baseline (the paper's §3.2): one PD per loop on the same feed-forward as the H∞ design.

* motor / input-torque loop on slip: ``T_in,fb = Kp_s e_s + Kd_s ė_s``,
* clutch loop on output torque: ``T_c,fb = Kp_T e_T + Kd_T ė_T``,

with ``e = r − y`` and the derivative through a first-order filter (time constant ``Tf``).

The gains are designed offline (:func:`tcu_design.pd.default_pd_gains`, tuning rule there) and
loaded from the design files (``pd.*``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from tcu_service.control.designfile import GearPairDesign

__all__ = ["DecentralisedPD", "PDGains"]


@dataclass(frozen=True)
class PDGains:
    """Gains of the two loops (SI: N·m per rad/s, N·m per N·m, times seconds for the D terms)."""

    kp_slip: float
    kd_slip: float
    kp_torque: float
    kd_torque: float
    derivative_filter_s: float = 0.02

    @classmethod
    def from_design(cls, design: GearPairDesign) -> PDGains:
        """Gains of a gear pair from its design file (``pd.*``)."""
        return cls(**{f: float(design.param(f"pd.{f}")) for f in
                      ("kp_slip", "kd_slip", "kp_torque", "kd_torque", "derivative_filter_s")})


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
