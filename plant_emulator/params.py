"""True plant parameters of the emulated hybrid dry-DCT driveline (docs/DESIGN.md §2.1, §2.3).

These are the *true* values of the emulated car. The TCU keeps its own nominal calibration
(``tcu_service.calibration``) and never sees these; ``--set plant.<name>=VALUE`` changes a field
here only, which is how robustness is tested. Every field is a float, an int or a tuple of floats
so that a dotted key can override it (see :meth:`PlantParams.with_overrides`).

Units are SI unless the field name says otherwise (``_mm`` for actuator strokes, ``_c`` for
temperatures in °C, ``_rpm``/``_kmh`` for sensor noise in CAN units).
"""

from __future__ import annotations

import dataclasses
from typing import Any
import math
from collections.abc import Mapping
from dataclasses import dataclass

GEAR_COUNT = 6


@dataclass(frozen=True)
class PlantParams:
    """True parameters of the plant. Defaults are the docs/DESIGN.md §2.3 nominal car."""

    # --- integration -------------------------------------------------------------------------
    dt_s: float = 0.001  # one Plant.step advances exactly this much
    substeps: int = 1  # internal substeps per step (fixed step dt_s / substeps)

    # --- vehicle and road ---------------------------------------------------------------------
    vehicle_mass_kg: float = 1500.0
    wheel_radius_m: float = 0.305
    wheels_inertia_kg_m2: float = 3.6
    rolling_resistance: float = 0.010  # f_r
    drag_coefficient: float = 0.24  # C_d
    frontal_area_m2: float = 2.2
    air_density_kg_m3: float = 1.2
    gravity_m_s2: float = 9.81
    road_grade_pct: float = 0.0  # 100·tan(α); positive = uphill
    # rolling resistance opposes motion; below this speed it is regularised linearly to zero
    # (keeps a car at rest from chattering between ±f_r m g; far below any test speed)
    rolling_resistance_speed_eps_m_s: float = 0.01

    # --- driveline ------------------------------------------------------------------------------
    gear_ratios: tuple[float, ...] = (3.867, 2.217, 1.371, 0.930, 0.956, 0.767)
    final_drives: tuple[float, ...] = (4.188, 4.188, 4.188, 4.188, 3.045, 3.045)
    input_inertia_kg_m2: float = 0.22  # J_in: engine + motor rotor + DMF/clutch housings
    shaft_inertia_kg_m2: float = 0.005  # clutch disc + input shaft + gears, per shaft, at the shaft
    # Final-drive gear + differential carrier at the output shaft. Small; it keeps the
    # both-shafts-neutral case well posed (the drive-shaft spring then sees only this inertia).
    output_inertia_kg_m2: float = 0.01
    shaft_stiffness_nm_rad: float = 10_000.0  # k_o, drive shafts referred to the output shaft
    shaft_damping_nm_s_rad: float = 120.0  # c_o

    # --- dry clutches (both) --------------------------------------------------------------------
    clutch_friction_coefficient: float = 0.30  # nominal μ at reference temperature, zero slip
    clutch_friction_faces: int = 2  # n
    clutch_mean_radius_m: float = 0.095  # R_m
    clutch_static_peak_factor: float = 1.1  # static capacity / dynamic capacity at zero slip
    # Clamp-force map (same functional form as tcu_service.calibration.ClutchMapCalibration):
    # s = (x - x_kp)/(x_full - x_kp), F = F_full (a s + (1 - a) s^3) for x > x_kp, else 0.
    clutch_kiss_point_mm: float = 2.5
    clutch_full_stroke_mm: float = 12.0
    clutch_force_full_n: float = 5300.0
    clutch_linear_fraction: float = 0.4
    # μ(slip, temperature) = μ0 · f_T · f_s,
    #   f_T = clip(1 + k_T (temp - temp_ref), f_T_min, f_T_max)   (fade when hot)
    #   f_s = 1 + g_s tanh(|slip| / slip_ref)                      (positive μ-slip gradient)
    clutch_mu_temp_ref_c: float = 80.0
    clutch_mu_temp_coeff_per_k: float = -0.0008
    clutch_mu_temp_factor_min: float = 0.8334  # ≈0.25 at μ0 = 0.30
    clutch_mu_temp_factor_max: float = 1.3333  # ≈0.40 at μ0 = 0.30
    clutch_mu_slip_gain: float = 0.05
    clutch_mu_slip_ref_rad_s: float = 50.0
    # First-order thermal model per clutch: C dT/dt = P_friction - G (T - T_amb)
    clutch_heat_capacity_j_k: float = 2000.0
    clutch_cooling_w_k: float = 10.0
    ambient_temp_c: float = 80.0  # transmission housing air
    clutch_initial_temp_c: float = 80.0

    # --- clutch actuators (both) ----------------------------------------------------------------
    clutch_actuator_tau_s: float = 0.025
    clutch_actuator_rate_mm_s: float = 100.0

    # --- power sources -----------------------------------------------------------------------
    motor_torque_tau_s: float = 0.005
    motor_torque_max_nm: float = 170.0
    motor_power_max_w: float = 32_000.0  # limit = min(T_max, P_max / |ω|)
    engine_torque_tau_s: float = 0.05
    engine_torque_max_nm: float = 147.0
    idle_speed_rpm: float = 800.0  # engine speed of the coast / neutral initial state

    # --- synchronizers (per shaft) --------------------------------------------------------------
    # engage = travel to the cone (presync) + cone-friction speed matching (physics) + sleeve
    # through the blocker (engage). With 134 rad/s to match on a free shaft ≈ 0.2 s in all.
    synchro_presync_time_s: float = 0.05
    synchro_cone_torque_nm: float = 6.0
    synchro_engage_time_s: float = 0.04
    synchro_disengage_time_s: float = 0.06
    synchro_max_speed_diff_rad_s: float = 350.0  # refuse above this at the start of the cone phase

    # --- sensors (noise std in CAN units; 0 = noiseless) ---------------------------------------
    speed_noise_std_rpm: float = 0.0
    wheel_speed_noise_std_kmh: float = 0.0
    position_noise_std_mm: float = 0.0
    torque_noise_std_nm: float = 0.0

    # ------------------------------------------------------------------------------------------
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """All overridable field names (the ``plant.<name>`` keys)."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def with_overrides(self, overrides: Mapping[str, object]) -> PlantParams:
        """A copy with ``overrides`` applied; values are coerced to the field's type.

        Raises ``KeyError`` naming the key and the valid choices for an unknown name, and
        ``ValueError`` for a value of the wrong type.
        """
        types = {f.name: type(getattr(self, f.name)) for f in dataclasses.fields(self)}
        changes: dict[str, Any] = {}
        value: Any
        for key, value in overrides.items():
            if key not in types:
                raise KeyError(f"unknown plant parameter {key!r}; valid: {', '.join(sorted(types))}")
            want = types[key]
            try:
                if want is tuple:
                    seq = value.split(",") if isinstance(value, str) else list(value)
                    coerced: Any = tuple(float(v) for v in seq)
                    if len(coerced) != len(getattr(self, key)):
                        raise ValueError("wrong length")
                elif want is int:
                    if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                        raise ValueError("not an integer")
                    coerced = int(value)
                else:
                    if isinstance(value, bool):
                        raise ValueError("not a number")
                    coerced = float(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"plant parameter {key!r} expects {want.__name__}, got {value!r} ({exc})"
                ) from None
            changes[key] = coerced
        return dataclasses.replace(self, **changes)

    # --- derived quantities -------------------------------------------------------------------
    def overall_ratio(self, gear: int) -> float:
        """``i_k = i_gear · i_final`` (input-shaft speed / output-shaft speed) of gear 1..6."""
        if not 1 <= gear <= GEAR_COUNT:
            raise ValueError(f"gear must be 1..{GEAR_COUNT}, got {gear}")
        return self.gear_ratios[gear - 1] * self.final_drives[gear - 1]

    @staticmethod
    def shaft_of_gear(gear: int) -> int:
        """Input shaft carrying ``gear``: odd gears on shaft 1, even gears on shaft 2."""
        if not 1 <= gear <= GEAR_COUNT:
            raise ValueError(f"gear must be 1..{GEAR_COUNT}, got {gear}")
        return 1 if gear % 2 else 2

    @property
    def vehicle_inertia_kg_m2(self) -> float:
        """``J_v = m r_w² + J_wheels`` at the wheels."""
        return self.vehicle_mass_kg * self.wheel_radius_m**2 + self.wheels_inertia_kg_m2

    @property
    def grade_rad(self) -> float:
        return math.atan(self.road_grade_pct / 100.0)

    def road_load_torque_nm(self, wheel_speed_rad_s: float) -> float:
        """``T_load = r_w (m g (f_r cos α + sin α) + ½ ρ C_d A v|v|)`` at the wheels.

        Rolling resistance opposes motion; for ``|v| <`` ``rolling_resistance_speed_eps_m_s`` it
        is scaled by ``v / eps`` (regularised sign, no chatter at standstill).
        """
        v = self.wheel_radius_m * wheel_speed_rad_s
        a = self.grade_rad
        roll = self.vehicle_mass_kg * self.gravity_m_s2 * self.rolling_resistance * math.cos(a)
        eps = self.rolling_resistance_speed_eps_m_s
        if v < eps:
            roll = -roll if v <= -eps else roll * v / eps
        aero = 0.5 * self.air_density_kg_m3 * self.drag_coefficient * self.frontal_area_m2 * v * abs(v)
        return self.wheel_radius_m * (roll + self.vehicle_mass_kg * self.gravity_m_s2 * math.sin(a) + aero)

    def clutch_clamp_force_n(self, position_mm: float) -> float:
        """True clamp force of the cushion-spring curve at actuator position ``position_mm``."""
        x_kp = self.clutch_kiss_point_mm
        if position_mm <= x_kp:
            return 0.0
        s = (position_mm - x_kp) / (self.clutch_full_stroke_mm - x_kp)
        a = self.clutch_linear_fraction
        return self.clutch_force_full_n * (a * s + (1.0 - a) * s * s * s)

    def clutch_position_for_force_mm(self, force_n: float) -> float:
        """Inverse of :meth:`clutch_clamp_force_n` (Newton on the monotone cubic)."""
        if force_n <= 0.0:
            return self.clutch_kiss_point_mm
        a = self.clutch_linear_fraction
        target = force_n / self.clutch_force_full_n
        s = min(1.0, target)
        for _ in range(50):
            f = a * s + (1.0 - a) * s**3 - target
            s -= f / (a + 3.0 * (1.0 - a) * s * s)
        return self.clutch_kiss_point_mm + s * (self.clutch_full_stroke_mm - self.clutch_kiss_point_mm)


NOMINAL = PlantParams()


@dataclass(frozen=True)
class Bound:
    """Allowed physical range of one parameter: ``lo < v`` (``lo <= v`` if ``lo_closed``), ``v <= hi``."""

    lo: float
    hi: float
    lo_closed: bool = False
    unit: str = ""

    def contains(self, v: float) -> bool:
        return math.isfinite(v) and (v >= self.lo if self.lo_closed else v > self.lo) and v <= self.hi

    def describe(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{'[' if self.lo_closed else '('}{self.lo:g}, {self.hi:g}]{unit}"


def _pos(hi: float, unit: str = "") -> Bound:
    return Bound(0.0, hi, False, unit)


def _nonneg(hi: float, unit: str = "") -> Bound:
    return Bound(0.0, hi, True, unit)


#: Physical bounds of every :class:`PlantParams` field (tuples: every element). Out of bounds is
#: an error naming the key, the value and this range (``--set`` and scenario files alike).
PARAM_BOUNDS: dict[str, Bound] = {
    "dt_s": Bound(1e-5, 0.01, True, "s"),
    "substeps": Bound(1, 1000, True),
    "vehicle_mass_kg": Bound(100.0, 40_000.0, True, "kg"),
    "wheel_radius_m": Bound(0.1, 1.0, True, "m"),
    "wheels_inertia_kg_m2": _pos(100.0, "kg·m²"),
    "rolling_resistance": _nonneg(0.1),
    "drag_coefficient": _nonneg(2.0),
    "frontal_area_m2": _nonneg(15.0, "m²"),
    "air_density_kg_m3": _nonneg(2.0, "kg/m³"),
    "gravity_m_s2": _pos(30.0, "m/s²"),
    "road_grade_pct": Bound(-30.0, 30.0, True, "%"),
    "rolling_resistance_speed_eps_m_s": _pos(1.0, "m/s"),
    "gear_ratios": _pos(20.0),
    "final_drives": _pos(20.0),
    "input_inertia_kg_m2": _pos(10.0, "kg·m²"),
    "shaft_inertia_kg_m2": _pos(1.0, "kg·m²"),
    "output_inertia_kg_m2": _pos(1.0, "kg·m²"),
    "shaft_stiffness_nm_rad": _pos(1e7, "N·m/rad"),
    "shaft_damping_nm_s_rad": _nonneg(1e5, "N·m·s/rad"),
    "clutch_friction_coefficient": _pos(1.0),
    "clutch_friction_faces": Bound(1, 20, True),
    "clutch_mean_radius_m": _pos(0.5, "m"),
    "clutch_static_peak_factor": Bound(1.0, 3.0, True),
    "clutch_kiss_point_mm": _nonneg(50.0, "mm"),
    "clutch_full_stroke_mm": _pos(50.0, "mm"),
    "clutch_force_full_n": _pos(1e5, "N"),
    "clutch_linear_fraction": _nonneg(1.0),
    "clutch_mu_temp_ref_c": Bound(-40.0, 400.0, True, "°C"),
    "clutch_mu_temp_coeff_per_k": Bound(-0.01, 0.01, True, "1/K"),
    "clutch_mu_temp_factor_min": _pos(1.0),
    "clutch_mu_temp_factor_max": Bound(1.0, 5.0, True),
    "clutch_mu_slip_gain": Bound(-0.5, 1.0, True),
    "clutch_mu_slip_ref_rad_s": _pos(1000.0, "rad/s"),
    "clutch_heat_capacity_j_k": _pos(1e6, "J/K"),
    "clutch_cooling_w_k": _nonneg(1e4, "W/K"),
    "ambient_temp_c": Bound(-40.0, 200.0, True, "°C"),
    "clutch_initial_temp_c": Bound(-40.0, 400.0, True, "°C"),
    "clutch_actuator_tau_s": _pos(1.0, "s"),
    "clutch_actuator_rate_mm_s": _pos(10_000.0, "mm/s"),
    "motor_torque_tau_s": _pos(1.0, "s"),
    "motor_torque_max_nm": _nonneg(2000.0, "N·m"),
    "motor_power_max_w": _nonneg(1e6, "W"),
    "engine_torque_tau_s": _pos(2.0, "s"),
    "engine_torque_max_nm": _nonneg(2000.0, "N·m"),
    "idle_speed_rpm": Bound(300.0, 3000.0, True, "rpm"),
    "synchro_presync_time_s": _nonneg(2.0, "s"),
    "synchro_cone_torque_nm": _pos(1000.0, "N·m"),
    "synchro_engage_time_s": _nonneg(2.0, "s"),
    "synchro_disengage_time_s": _nonneg(2.0, "s"),
    "synchro_max_speed_diff_rad_s": _pos(2000.0, "rad/s"),
    "speed_noise_std_rpm": _nonneg(1000.0, "rpm"),
    "wheel_speed_noise_std_kmh": _nonneg(50.0, "km/h"),
    "position_noise_std_mm": _nonneg(5.0, "mm"),
    "torque_noise_std_nm": _nonneg(500.0, "N·m"),
}


def check_bounds(params: PlantParams, prefix: str = "plant.") -> None:
    """Raise ``ValueError`` naming the first field outside :data:`PARAM_BOUNDS` (or a clutch
    stroke with the kiss point not below the full stroke), its value and the allowed range."""
    for name, bound in PARAM_BOUNDS.items():
        value = getattr(params, name)
        for v in (value if isinstance(value, tuple) else (value,)):
            if not bound.contains(float(v)):
                shown = ",".join(f"{x:g}" for x in value) if isinstance(value, tuple) else f"{value:g}"
                each = "each element " if isinstance(value, tuple) else ""
                raise ValueError(f"{prefix}{name} = {shown} is out of range: {each}allowed {bound.describe()}")
    if not params.clutch_kiss_point_mm < params.clutch_full_stroke_mm:
        raise ValueError(f"{prefix}clutch_kiss_point_mm = {params.clutch_kiss_point_mm:g} must be below "
                         f"{prefix}clutch_full_stroke_mm = {params.clutch_full_stroke_mm:g}")
    if not params.clutch_mu_temp_factor_min <= 1.0 <= params.clutch_mu_temp_factor_max:
        raise ValueError(f"{prefix}clutch_mu_temp_factor_min <= 1 <= {prefix}clutch_mu_temp_factor_max "
                         f"must hold, got {params.clutch_mu_temp_factor_min:g} and {params.clutch_mu_temp_factor_max:g}")
