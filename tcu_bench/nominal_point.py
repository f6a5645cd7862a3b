"""The nominal operating point of every power-on upshift, as an in-memory scenario.

Nominal car, ``driver_torque_nm`` (default 100 N·m), 0.40 s inertia-phase target; the HCU asks
for gear n+1 at 0.5 s when the engine turns ≈ ``request_rpm`` (default 2800 rpm). The start speed
comes from the rigid-car acceleration in gear n (nominal mass, rolling resistance, drag), so the
request lands within a few rpm of the wanted speed.
"""

from __future__ import annotations

import math

from tcu_service.calibration import NOMINAL

__all__ = ["nominal_point_scenario", "REQUEST_TIME_S"]

REQUEST_TIME_S = 0.5


def nominal_point_scenario(from_gear: int, request_rpm: float = 2800.0, driver_torque_nm: float = 100.0,
                           duration_s: float = 3.5):
    """``plant_emulator.scenario.Scenario`` of the ``from_gear → from_gear+1`` upshift.

    Parameters
    ----------
    from_gear : int
        1..5.
    request_rpm : float
        Engine speed at the shift request (rpm).
    driver_torque_nm : float
        Driver (input) torque demand (N·m).
    duration_s : float
        Run length (s).
    """
    from plant_emulator.scenario import parse_scenario

    if not 1 <= from_gear <= 5:
        raise ValueError(f"from_gear must be 1..5, got {from_gear}")
    cal = NOMINAL
    i = cal.overall_ratio(from_gear)
    r = cal.wheel_radius_m
    v_req = request_rpm * 2.0 * math.pi / 60.0 / i * r
    m_eff = cal.vehicle_mass_kg + (cal.wheels_inertia_kg_m2 + cal.input_inertia_kg_m2 * i * i) / r**2
    force = (driver_torque_nm * i / r - cal.vehicle_mass_kg * cal.gravity_m_s2 * cal.rolling_resistance
             - 0.5 * cal.air_density_kg_m3 * cal.drag_coefficient * cal.frontal_area_m2 * v_req**2)
    v0_kmh = max(0.0, (v_req - force / m_eff * REQUEST_TIME_S) * 3.6)
    to = from_gear + 1
    return parse_scenario(f"""
seed = 0
[scenario]
name = "upshift_{from_gear}_{to}_nominal_point"
description = "power-on {from_gear}->{to} upshift, request at {request_rpm:.0f} rpm, {driver_torque_nm:.0f} N·m"
duration_s = {duration_s}
initial_gear = {from_gear}
initial_speed_kmh = {v0_kmh:.3f}
driver_torque_nm = {driver_torque_nm}
motor_base_torque_nm = 0.0
inertia_phase_time_ms = 400.0
tcu_required = true
events = [ {{ t_s = {REQUEST_TIME_S}, target_gear = {to} }} ]
""", f"<nominal point {from_gear}->{to}>")
