"""Clutch torque ↔ actuator position through the calibrated cushion-spring map.

Forward map (see :class:`tcu_service.calibration.ClutchMapCalibration`)::

    s = (x − x_kp)/(x_full − x_kp),  T(x) = μ n R_m F_full (a s + (1 − a) s³)   for x > x_kp, else 0

Strictly increasing over ``(x_kp, x_full]`` for ``0 < a ≤ 1``; the inverse solves the depressed cubic
``(1 − a) s³ + a s = T/T_cap`` in closed form (Cardano, one real root).
"""

from __future__ import annotations

import math

from tcu_service.calibration import ClutchMapCalibration

__all__ = ["ClutchMap"]


class ClutchMap:
    """Calibrated torque–position characteristic of one clutch.

    Parameters
    ----------
    cal : ClutchMapCalibration
    below_kiss_mm : float
        Position returned for a torque request ≤ 0: this far below the kiss point (mm, default
        0.2), so the clutch is open but ready (no dead stroke to travel on re-engagement).
    """

    def __init__(self, cal: ClutchMapCalibration, below_kiss_mm: float = 0.2) -> None:
        if not 0.0 < cal.linear_fraction <= 1.0:
            raise ValueError(f"linear_fraction must be in (0, 1] for an invertible map, got {cal.linear_fraction}")
        if not cal.full_stroke_mm > cal.kiss_point_mm >= 0.0:
            raise ValueError("need 0 <= kiss_point_mm < full_stroke_mm")
        self.cal = cal
        self.below_kiss_mm = float(below_kiss_mm)
        self._span = cal.full_stroke_mm - cal.kiss_point_mm
        self._a = cal.linear_fraction

    @property
    def capacity_nm(self) -> float:
        """Torque at full stroke ``μ n R_m F_full`` (N·m)."""
        c = self.cal
        return c.friction_coefficient * c.friction_faces * c.mean_radius_m * c.force_full_n

    def slip_factor(self, slip_rad_s: float | None) -> float:
        """Friction rise with slip ``1 + g tanh(|ω_s|/ω_ref)`` (1 for ``None`` or ``g = 0``)."""
        g = self.cal.mu_slip_gain
        if slip_rad_s is None or g == 0.0:
            return 1.0
        return 1.0 + g * math.tanh(abs(slip_rad_s) / self.cal.mu_slip_ref_rad_s)

    def slipping_torque_nm(self, position_mm: float, slip_rad_s: float | None) -> float:
        """Torque transmitted at ``position_mm`` while slipping at ``slip_rad_s`` (N·m)."""
        return self.torque_nm(position_mm) * self.slip_factor(slip_rad_s)

    def torque_nm(self, position_mm: float) -> float:
        """Slipping torque capacity (N·m) at actuator position ``position_mm`` (clamped to the stroke)."""
        x = min(max(position_mm, 0.0), self.cal.full_stroke_mm)
        if x <= self.cal.kiss_point_mm:
            return 0.0
        s = (x - self.cal.kiss_point_mm) / self._span
        return self.capacity_nm * (self._a * s + (1.0 - self._a) * s**3)

    def position_mm(self, torque_nm: float) -> float:
        """Actuator position (mm) giving ``torque_nm``; inverse of :meth:`torque_nm`.

        ``torque_nm ≤ 0`` returns ``kiss_point − below_kiss_mm`` (≥ 0): open, just below the kiss
        point. Torques above the capacity return the full stroke.
        """
        if not torque_nm > 0.0:
            return max(0.0, self.cal.kiss_point_mm - self.below_kiss_mm)
        t = torque_nm / self.capacity_nm
        if t >= 1.0:
            return self.cal.full_stroke_mm
        a = self._a
        if a >= 1.0:
            s = t
        else:
            p = a / (1.0 - a)
            q = -t / (1.0 - a)
            r = math.sqrt(q * q / 4.0 + p**3 / 27.0)
            s = _cbrt(-q / 2.0 + r) + _cbrt(-q / 2.0 - r)
            # one Newton polish step against round-off
            f = (1.0 - a) * s**3 + a * s - t
            s -= f / (3.0 * (1.0 - a) * s * s + a)
        s = min(max(s, 0.0), 1.0)
        return self.cal.kiss_point_mm + s * self._span


def _cbrt(v: float) -> float:
    return math.copysign(abs(v) ** (1.0 / 3.0), v)
