"""Lumped driveline parameters of one upshift n → n+1 (docs/DESIGN.md §2.2), as the TCU believes them.

Numbers only (no model, no synthesis): the runtime's feed-forward and PD gains use these, the
offline design (:mod:`tcu_design.model`) builds the control-oriented model from them, and the
design files carry them per gear pair (``driveline.*``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from tcu_service.calibration import Calibration

__all__ = ["DrivelineParams", "validate_gear_pair"]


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
    def from_calibration(cls, cal: Calibration, from_gear: int, to_gear: int) -> DrivelineParams:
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

    def scaled(self, j_in: float = 1.0, j_t: float = 1.0, j_v: float = 1.0, k_o: float = 1.0) -> DrivelineParams:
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
