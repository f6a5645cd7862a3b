"""Actuator models of the plant (pure; time step is an argument).

- :class:`ClutchActuator`: position command → position, first order (τ) with a rate limit,
  clamped to the stroke; an optional stuck fault freezes the position and raises the fault flag.
- :class:`TorqueActuator`: torque request → actual torque, first-order lag with limits
  (engine: ``[0, T_max]``; motor: ``±min(T_max, P_max/|ω|)``).
- :func:`friction_coefficient`: true μ(slip, temperature) of a dry clutch around its nominal μ.

The clutch clamp-force map (kiss point + cushion spring) is
:meth:`plant_emulator.params.PlantParams.clutch_clamp_force_n`.
"""

from __future__ import annotations

import math

from .params import PlantParams


class ClutchActuator:
    """Electro-mechanical clutch actuator: first order with rate limit, stroke-clamped.

    Discretisation: exact first-order step ``x += (1 - e^{-h/τ}) (x_cmd - x)``, then the change
    is limited to ``rate · h``. Deterministic.
    """

    __slots__ = ("tau_s", "rate_mm_s", "stroke_mm", "position_mm", "stuck_at_mm", "_h", "_alpha", "_dmax")

    def __init__(self, params: PlantParams, position_mm: float = 0.0) -> None:
        self.tau_s = params.clutch_actuator_tau_s
        self.rate_mm_s = params.clutch_actuator_rate_mm_s
        self.stroke_mm = params.clutch_full_stroke_mm
        self.position_mm = min(max(position_mm, 0.0), self.stroke_mm)
        self.stuck_at_mm: float | None = None
        self._h = -1.0
        self._alpha = 0.0
        self._dmax = 0.0

    @property
    def fault(self) -> bool:
        return self.stuck_at_mm is not None

    def set_rate(self, rate_mm_s: float) -> None:
        """Change the rate limit (0 = the actuator cannot move)."""
        self.rate_mm_s = float(rate_mm_s)
        self._h = -1.0  # recompute the step constants at the next step

    def step(self, command_mm: float, h: float) -> float:
        """Advance by ``h`` seconds toward ``command_mm``; returns the new position."""
        if self.stuck_at_mm is not None:
            self.position_mm = self.stuck_at_mm
            return self.position_mm
        if h != self._h:
            self._h = h
            self._alpha = 1.0 - math.exp(-h / self.tau_s) if self.tau_s > 0.0 else 1.0
            self._dmax = self.rate_mm_s * h
        cmd = command_mm
        if cmd < 0.0:
            cmd = 0.0
        elif cmd > self.stroke_mm:
            cmd = self.stroke_mm
        x = self.position_mm
        if x == cmd:
            return x
        dx = self._alpha * (cmd - x)
        dmax = self._dmax
        if dx > dmax:
            dx = dmax
        elif dx < -dmax:
            dx = -dmax
        x += dx
        self.position_mm = x
        return x


class TorqueActuator:
    """Torque source with first-order lag and limits ``[lo, hi]`` (limits may vary per step)."""

    __slots__ = ("tau_s", "torque_nm", "_h", "_alpha")

    def __init__(self, tau_s: float, torque_nm: float = 0.0) -> None:
        self.tau_s = tau_s
        self.torque_nm = torque_nm
        self._h = -1.0
        self._alpha = 0.0

    def step(self, request_nm: float, lo: float, hi: float, h: float) -> float:
        """Advance by ``h`` toward ``clip(request, lo, hi)``; the output stays within the limits."""
        if h != self._h:
            self._h = h
            self._alpha = 1.0 - math.exp(-h / self.tau_s) if self.tau_s > 0.0 else 1.0
        r = request_nm
        if r < lo:
            r = lo
        elif r > hi:
            r = hi
        t = self.torque_nm
        if t == r:
            return t
        t += self._alpha * (r - t)
        if t < lo:
            t = lo
        elif t > hi:
            t = hi
        self.torque_nm = t
        return t


def motor_torque_limit_nm(params: PlantParams, speed_rad_s: float) -> float:
    """Inverter torque limit ``min(T_max, P_max / |ω|)`` (constant torque, then constant power)."""
    w = abs(speed_rad_s)
    t_max = params.motor_torque_max_nm
    if w * t_max > params.motor_power_max_w:
        return params.motor_power_max_w / w
    return t_max


def friction_coefficient(params: PlantParams, slip_rad_s: float, temp_c: float, scale: float = 1.0) -> float:
    """True μ of a dry clutch: ``μ0 · scale · f_T(temp) · (1 + g_s tanh(|slip|/slip_ref))``."""
    f_t = 1.0 + params.clutch_mu_temp_coeff_per_k * (temp_c - params.clutch_mu_temp_ref_c)
    if f_t < params.clutch_mu_temp_factor_min:
        f_t = params.clutch_mu_temp_factor_min
    elif f_t > params.clutch_mu_temp_factor_max:
        f_t = params.clutch_mu_temp_factor_max
    f_s = 1.0 + params.clutch_mu_slip_gain * math.tanh(abs(slip_rad_s) / params.clutch_mu_slip_ref_rad_s)
    return params.clutch_friction_coefficient * scale * f_t * f_s
