"""TCU calibration: the nominal driveline parameters the controller is designed for.

These are the TCU's *beliefs* about the car (docs/DESIGN.md §2.3). The plant emulator keeps its own
true parameters (``plant_emulator.params``); ``--set plant.*`` changes only those, which is how
robustness is tested. The TCU never imports plant code.

Units are SI unless the field name says otherwise (``_mm`` for actuator strokes, which is what
the CAN matrix carries).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

GEAR_COUNT = 6


@dataclass(frozen=True)
class ClutchMapCalibration:
    """Calibrated clutch torque–position characteristic (per clutch).

    Clamp force above the kiss point follows a stiffening cushion-spring curve::

        s = (x - x_kp) / (x_full - x_kp),   F_n(x) = F_full * (a*s + (1 - a)*s**3),  x > x_kp
        F_n(x) = 0,                                                                  x <= x_kp

    and the transmitted torque while slipping is ``T = mu * n * R_m * F_n(x)``.
    The plant emulator uses the same functional form with its own (true) parameters, so the
    calibrated and true maps can differ by parameters only.
    """

    kiss_point_mm: float = 2.5
    full_stroke_mm: float = 12.0
    force_full_n: float = 5300.0  # clamp force at full stroke -> ~300 N·m capacity at mu = 0.30
    linear_fraction: float = 0.4  # a: share of the linear term of the cushion curve
    friction_coefficient: float = 0.30
    friction_faces: int = 2
    mean_radius_m: float = 0.095
    # Dry-clutch friction rises with the slip speed (clutch test-bench characteristic):
    # μ(ω_s) = μ · (1 + g · tanh(|ω_s| / ω_ref)); g = 0 gives the slip-independent map.
    mu_slip_gain: float = 0.05
    mu_slip_ref_rad_s: float = 50.0


@dataclass(frozen=True)
class Calibration:
    """Nominal parameters of the Ioniq-HEV-like 6-speed dry DCT (docs/DESIGN.md §2.3)."""

    gear_ratios: tuple[float, ...] = (3.867, 2.217, 1.371, 0.930, 0.956, 0.767)
    final_drives: tuple[float, ...] = (4.188, 4.188, 4.188, 4.188, 3.045, 3.045)
    engine_torque_max_nm: float = 147.0
    motor_torque_max_nm: float = 170.0
    vehicle_mass_kg: float = 1500.0
    wheel_radius_m: float = 0.305
    input_inertia_kg_m2: float = 0.22  # J_in: engine 0.15 + motor rotor 0.04 + DMF/clutch input 0.03
    shaft_inertia_kg_m2: float = 0.005  # clutch disc + input shaft + gears, each shaft, at the shaft
    wheels_inertia_kg_m2: float = 3.6
    shaft_stiffness_nm_rad: float = 10_000.0  # k_o
    shaft_damping_nm_s_rad: float = 120.0  # c_o
    rolling_resistance: float = 0.010
    drag_coefficient: float = 0.24
    frontal_area_m2: float = 2.2
    air_density_kg_m3: float = 1.2
    gravity_m_s2: float = 9.81
    # actuator lags the TCU believes in (first order; the plant's true ones vary ±30 %)
    clutch_actuator_tau_s: float = 0.025
    motor_torque_tau_s: float = 0.005
    clutch: ClutchMapCalibration = field(default_factory=ClutchMapCalibration)

    def overall_ratio(self, gear: int) -> float:
        """Overall ratio ``i_k = i_gear * i_final`` of gear 1..6 (input-shaft speed / output speed)."""
        if not 1 <= gear <= GEAR_COUNT:
            raise ValueError(f"gear must be 1..{GEAR_COUNT}, got {gear}")
        return self.gear_ratios[gear - 1] * self.final_drives[gear - 1]

    @staticmethod
    def shaft_of_gear(gear: int) -> int:
        """Input shaft carrying ``gear``: odd gears on shaft 1, even gears on shaft 2."""
        if not 1 <= gear <= GEAR_COUNT:
            raise ValueError(f"gear must be 1..{GEAR_COUNT}, got {gear}")
        return 1 if gear % 2 else 2

    def transmission_inertia_kg_m2(self, gear_a: int, gear_b: int) -> float:
        """``J_t``: both input shafts referred to the output shaft (``Σ J_shaft i_k²``).

        During a shift between ``gear_a`` and ``gear_b`` each shaft turns with its engaged gear.
        """
        return self.shaft_inertia_kg_m2 * (
            self.overall_ratio(gear_a) ** 2 + self.overall_ratio(gear_b) ** 2
        )

    @property
    def vehicle_inertia_kg_m2(self) -> float:
        """``J_v = m r_w² + J_wheels`` at the wheels."""
        return self.vehicle_mass_kg * self.wheel_radius_m**2 + self.wheels_inertia_kg_m2

    def road_load_torque_nm(self, wheel_speed_rad_s: float, grade_rad: float = 0.0) -> float:
        """Road-load torque at the wheels (rolling resistance, grade, aerodynamic drag), N·m."""
        v = self.wheel_radius_m * wheel_speed_rad_s
        m_g = self.vehicle_mass_kg * self.gravity_m_s2
        aero = 0.5 * self.air_density_kg_m3 * self.drag_coefficient * self.frontal_area_m2 * v * abs(v)
        return self.wheel_radius_m * (
            m_g * (self.rolling_resistance * math.cos(grade_rad) + math.sin(grade_rad)) + aero
        )


NOMINAL = Calibration()
