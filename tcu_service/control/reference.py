"""Inertia-phase reference trajectories (DESIGN §2.4, seed §3.1).

With ``x = τ/T`` (``τ`` time since the inertia phase started, ``T`` the desired duration):

* slip ``ω_s,ref = ω_s0 (1 − 3x² + 2x³)``: slip deceleration ``6 ω_s0 x(1 − x)/T`` grows from 0
  in the first half, peaks at ``1.5 ω_s0/T`` at mid-phase and falls back to **zero at lock-up**
  (no torque discontinuity when the clutch locks);
* output torque ``T_o,ref = T_o0 (1 + β sin²(πx))``: rises in the first half (fast engagement) and
  falls back to the pre-shift value in the second (soft lock-up), with zero slope at both ends.

For ``τ ≥ T`` the references hold their end values (slip 0, ``T_o0``); for ``τ < 0`` the start values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ReferenceSample", "InertiaReference"]


@dataclass(frozen=True)
class ReferenceSample:
    """References at one instant.

    Attributes
    ----------
    slip_rad_s, slip_rate_rad_s2, slip_accel_rad_s3 : float
        On-coming clutch slip reference and its first two time derivatives.
    output_torque_nm, output_torque_rate_nm_s, output_torque_accel_nm_s2 : float
        Output-shaft torque reference and its first two time derivatives.
    """

    slip_rad_s: float
    slip_rate_rad_s2: float
    slip_accel_rad_s3: float
    output_torque_nm: float
    output_torque_rate_nm_s: float
    output_torque_accel_nm_s2: float


@dataclass(frozen=True)
class InertiaReference:
    """Reference generator of the inertia phase.

    Parameters
    ----------
    initial_slip_rad_s : float
        On-coming clutch slip at the start of the phase (rad/s, > 0 for a power-on upshift).
    initial_output_torque_nm : float
        Output-shaft torque at the start (end of torque phase), N·m.
    duration_s : float
        Desired inertia-phase duration ``T`` (s), default 0.40.
    torque_rise_fraction : float
        ``β``: peak relative rise of the output-torque reference at mid-phase (default 0.15).
    """

    initial_slip_rad_s: float
    initial_output_torque_nm: float
    duration_s: float = 0.40
    torque_rise_fraction: float = 0.15

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s}")

    def sample(self, tau_s: float) -> ReferenceSample:
        """References at ``tau_s`` seconds since the phase started."""
        T = self.duration_s
        s0 = self.initial_slip_rad_s
        t0 = self.initial_output_torque_nm
        beta = self.torque_rise_fraction
        if tau_s <= 0.0:
            return ReferenceSample(s0, 0.0, 0.0, t0, 0.0, 0.0) if tau_s < 0.0 else ReferenceSample(
                s0, 0.0, -6.0 * s0 / T**2, t0, 0.0, t0 * beta * 2.0 * math.pi**2 / T**2)
        if tau_s >= T:
            return ReferenceSample(0.0, 0.0, 0.0, t0, 0.0, 0.0)
        x = tau_s / T
        slip = s0 * (1.0 - 3.0 * x * x + 2.0 * x**3)
        slip_rate = s0 / T * (-6.0 * x + 6.0 * x * x)
        slip_acc = s0 / T**2 * (-6.0 + 12.0 * x)
        sp = math.sin(math.pi * x)
        to = t0 * (1.0 + beta * sp * sp)
        to_rate = t0 * beta * math.pi / T * math.sin(2.0 * math.pi * x)
        to_acc = t0 * beta * 2.0 * math.pi**2 / T**2 * math.cos(2.0 * math.pi * x)
        return ReferenceSample(slip, slip_rate, slip_acc, to, to_rate, to_acc)

    @property
    def peak_slip_deceleration_rad_s2(self) -> float:
        """``1.5 ω_s0 / T`` at mid-phase (rad/s²)."""
        return 1.5 * self.initial_slip_rad_s / self.duration_s
