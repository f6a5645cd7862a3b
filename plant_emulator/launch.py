"""Start speed of a scenario whose shift is requested at a given input speed.

A shift schedule asks for the next gear at an input speed, not at a clock time. A scenario with
``scenario.request_input_speed_rpm = N`` keeps its request *time* (the first gear event's
``t_s``) and instead solves the initial vehicle speed so that the input (engine) speed is ``N``
at that time. The car may accelerate or decelerate before the request (light throttle up a steep
grade in a high gear decelerates): both are handled, because the solution integrates the
pre-shift dynamics *backwards* from the request instead of waiting for a threshold crossing that
might never come.

Model (the state the plant starts in, ``driveline.InitialState`` with ``steady=True``): the
initial gear ``k`` engaged behind its locked clutch, the driveline rigid, engine and motor at the
HCU split of the driver demand, the motor clipped to its torque/power limit::

    J_tot dω_o/dt = i_k (T_e + T_m(ω_in)) − T_load(ω_o),   ω_in = i_k ω_o,
    J_tot = J_v + J_out + i_k² (J_in + J_shaft)

with ``T_load`` the plant's true road load (mass, grade, rolling resistance, drag). It is
integrated with classical RK4 (1 ms steps) from ``ω_o(t_req) = N / i_k`` back to ``t = 0``.
The closed-loop run then meets ``N`` at the request to within the effect of the shaft
compliance and the TCU's pre-shift commands (a few rpm; tested in ``tests/test_scenario.py``).
The engine speed at ``t = 0`` may lie below idle for a heavy throttle in 1st gear (the plant does
not model stalling).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .params import PlantParams

RPM_TO_RAD_S = math.pi / 30.0
STEP_S = 0.001


def request_time_s(initial_gear: int, events) -> float | None:
    """Time of the first gear event that changes the gear (``None`` if there is none)."""
    for ev in events:
        if ev.target_gear != initial_gear:
            return ev.t_s
    return None


def solve_start_speed_kmh(
    params: PlantParams,
    gear: int,
    request_input_speed_rpm: float,
    request_t_s: float,
    demand_nm: Callable[[float], float],
    motor_base_nm: float = 0.0,
) -> float:
    """Initial vehicle speed (km/h) that puts the input speed at ``request_input_speed_rpm`` at
    ``request_t_s`` in ``gear``, for the driver demand ``demand_nm(t)`` (N·m at the input).

    Parameters
    ----------
    params
        True plant parameters (road load, inertias, ratios, actuator limits).
    gear
        Initial gear, 1..6.
    request_input_speed_rpm
        Input speed at the request, rpm (> 0).
    request_t_s
        Time of the request, s (≥ 0).
    demand_nm
        Driver torque demand at the input as a function of time.
    motor_base_nm
        HCU split: engine = clip(demand − base, 0, T_e,max), the motor the rest.

    Returns
    -------
    float
        The start speed in km/h; negative if the target cannot be reached from a rolling start
        (the caller reports it).
    """
    i = params.overall_ratio(gear)
    j_tot = (params.vehicle_inertia_kg_m2 + params.output_inertia_kg_m2
             + i * i * (params.input_inertia_kg_m2 + params.shaft_inertia_kg_m2))
    te_max, tm_max, p_max = params.engine_torque_max_nm, params.motor_torque_max_nm, params.motor_power_max_w

    def accel(t: float, wo: float) -> float:
        d = demand_nm(t)
        te = min(max(d - motor_base_nm, 0.0), te_max)
        w_in = abs(i * wo)
        lim = tm_max if w_in * tm_max <= p_max else p_max / w_in
        tm = max(-lim, min(lim, d - te))
        return (i * (te + tm) - params.road_load_torque_nm(wo)) / j_tot

    wo = request_input_speed_rpm * RPM_TO_RAD_S / i
    n = max(1, int(math.ceil(request_t_s / STEP_S - 1e-9)))
    h = -request_t_s / n
    t = request_t_s
    for _ in range(n):
        k1 = accel(t, wo)
        k2 = accel(t + h / 2, wo + h / 2 * k1)
        k3 = accel(t + h / 2, wo + h / 2 * k2)
        k4 = accel(t + h, wo + h * k3)
        wo += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return wo * params.wheel_radius_m * 3.6
