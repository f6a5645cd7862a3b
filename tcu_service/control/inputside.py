"""Clutch torque measured from the input side: ``Q = T_in − J_in ω̇_s`` (docs/DESIGN.md §2.1).

While the on-coming clutch slips and the off-going one is open, the power-source side obeys
``J_in ω̇_in = T_in − T_c,on`` with ``ω̇_in = ω̇_s + i_on ω̇_o``, so

    Q = T_in − J_in ω̇_s = T_c,on + J_in i_on ω̇_o

is the on-coming clutch torque plus the small inertia torque of the engine following the output.
Once the clutch sticks, ``ω̇_s = 0`` and the input torque that keeps the clutch torque (hence the
output torque) continuous is exactly ``Q``: it is what the input torque must return to at the
stick, and what the driver demand must equal for no lock-up shock.

Everything here is measured on CAN: ``T_in`` from the engine and motor actual torques, the slip
from the engine and input-shaft speeds. ``J_in`` is the calibration's; its error (±25 %) enters
only multiplied by ``ω̇_s``, small when the slip lands (25–100 rad/s²) and large mid-phase
(≈ 400 rad/s²), which is why the landing alone trusts ``Q``. The clutch map and μ, the vehicle
mass and the road load do not enter at all.

The slip rate is the difference over the last two samples and ``T_in`` the mean over the same
interval (trapezoid), so both describe the same 20 ms; ``Q`` then lags by ≈ 10 ms, which matters
little because ``T_c`` moves with the clutch actuator (τ ≈ 25 ms), not with the fast motor.
"""

from __future__ import annotations

__all__ = ["InputSideClutchTorque"]


class InputSideClutchTorque:
    """Running ``Q = T_in − J_in ω̇_s`` from the last three samples (pure; time is an argument).

    Parameters
    ----------
    input_inertia_kg_m2 : float
        ``J_in`` of the calibration (kg·m²).
    """

    def __init__(self, input_inertia_kg_m2: float) -> None:
        if not input_inertia_kg_m2 > 0:
            raise ValueError(f"input_inertia_kg_m2 must be > 0, got {input_inertia_kg_m2}")
        self.j_in = float(input_inertia_kg_m2)
        self._hist: list[tuple[float, float, float]] = []
        self.value_nm: float | None = None
        self.slip_rate_rad_s2: float | None = None

    def reset(self) -> None:
        """Forget the samples (e.g. at the start of a phase)."""
        self._hist = []
        self.value_nm = None
        self.slip_rate_rad_s2 = None

    def update(self, t_s: float, slip_rad_s: float, input_torque_nm: float) -> float | None:
        """Add one sample; returns ``Q`` (N·m), or None until three samples are in.

        Parameters
        ----------
        t_s : float
            Time (s).
        slip_rad_s : float
            Measured slip ``ω_in − ω_shaft`` of the on-coming clutch (rad/s).
        input_torque_nm : float
            Measured input torque ``T_e + T_m`` (N·m).
        """
        hist = self._hist
        hist.append((float(t_s), float(slip_rad_s), float(input_torque_nm)))
        del hist[:-3]
        if len(hist) < 3:
            return None
        (t0, s0, q0), (_, _, q1), (t2, s2, q2) = hist
        if not t2 > t0:
            return self.value_nm
        rate = (s2 - s0) / (t2 - t0)
        self.slip_rate_rad_s2 = rate
        self.value_nm = 0.25 * (q0 + 2.0 * q1 + q2) - self.j_in * rate
        return self.value_nm


class InputInertiaEstimator:
    """Least-squares estimate of ``J_in`` from the start of the inertia phase (pure).

    Over the rise of the slip deceleration the input torque falls by 40–150 N·m within ≈ 0.1 s
    while the clutches, behind their actuators, change by a few N·m, so in

        T_in = k · T_c,map + J_in · ω̇_in

    (``T_c,map``: the calibrated map at the measured clutch positions, both clutches; ``k``: its
    unknown μ scale) the two regressors are far from collinear and ``J_in`` is found to a few
    per cent, from measured quantities only (``T_in`` = engine + motor actual torque, ``ω̇_in``
    from the engine speed). The slip loop cannot tell an inertia error from a torque error; this
    can.

    Parameters
    ----------
    input_inertia_kg_m2 : float
        The calibration's ``J_in`` (kg·m²): the estimate is bounded to ``bounds`` × it and is
        this value while the fit is poorly excited.
    bounds : tuple of float
        Relative bounds of the estimate.
    min_rate_spread_rad_s2 : float
        Least standard deviation of ``ω̇_in`` over the samples for the fit to count.
    """

    def __init__(self, input_inertia_kg_m2: float, bounds: tuple[float, float] = (0.6, 1.5),
                 min_rate_spread_rad_s2: float = 40.0) -> None:
        self.j_cal = float(input_inertia_kg_m2)
        self.bounds = (float(bounds[0]), float(bounds[1]))
        self.min_rate_spread_rad_s2 = float(min_rate_spread_rad_s2)
        self._prev: tuple[float, float, float, float] | None = None
        self._s = [0.0] * 6  # Σa², Σab, Σb², Σay, Σby, n with a = T_c,map, b = ω̇_in, y = T_in

    def update(self, t_s: float, input_speed_rad_s: float, input_torque_nm: float, clutch_map_nm: float) -> None:
        """Add one sample (time s, engine speed rad/s, measured ``T_in`` and ``T_c,map`` N·m)."""
        prev = self._prev
        self._prev = (float(t_s), float(input_speed_rad_s), float(input_torque_nm), float(clutch_map_nm))
        if prev is None or not t_s > prev[0]:
            return
        b = (input_speed_rad_s - prev[1]) / (t_s - prev[0])
        y = 0.5 * (input_torque_nm + prev[2])  # the mean torques over the same interval
        a = 0.5 * (clutch_map_nm + prev[3])
        s = self._s
        s[0] += a * a
        s[1] += a * b
        s[2] += b * b
        s[3] += a * y
        s[4] += b * y
        s[5] += 1.0

    @property
    def estimate_kg_m2(self) -> float:
        """``Ĵ_in`` (kg·m²), the calibration's value until the fit is excited."""
        saa, sab, sbb, say, sby, n = self._s
        if n < 4:
            return self.j_cal
        det = saa * sbb - sab * sab
        if not det > 0.0:
            return self.j_cal
        j = (saa * sby - sab * say) / det
        # excitation: the part of ω̇_in not explained by T_c,map (≈ its spread about the mean)
        resid_var = (sbb - sab * sab / saa) / n if saa > 0.0 else 0.0
        if resid_var < self.min_rate_spread_rad_s2**2:
            return self.j_cal
        lo, hi = self.bounds
        return min(hi * self.j_cal, max(lo * self.j_cal, j))
