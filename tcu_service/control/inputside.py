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
