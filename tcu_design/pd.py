"""Tuning rule of the decentralised PD baseline (:mod:`tcu_service.control.pd`, the paper's §3.2).

Tuning (documented; :func:`default_pd_gains`):

* slip loop ``≈ a/s`` (rigid body, ``a = 1/J_in``): ``Kp_s = ω_m J_in`` gives the same 20 rad/s
  crossover as the H∞ slip loop; ``Kd_s = 0.02 N·m·s²/rad`` (small, damps the delay);
* torque loop ``≈ c`` (static gain ``c = i_on J_v/(J_t + J_v)``) with the 75 rad/s shaft mode and one
  sample of delay: ``Kp_T = g/c`` with loop gain ``g = 0.8`` and ``Kd_T = 0.001/c`` s. ``g = 2`` is
  unstable with the delay; ``g ≥ 1.2`` degrades nominal tracking (resonance).

The values came from a grid search (``Kp_s`` 2…8, ``Kd_s`` 0…0.05, ``g`` 0.1…1.2, ``Kd_T`` 0…0.003/c)
on the nominal reference 1→2 shift (linear model, 1-sample delay, ff_error 0) minimising the RMS slip
and torque errors normalised by 134 rad/s and 1000 N·m: all of ``g`` 0.5…1.0 match the H∞ nominal
tracking (slip RMS ≈ 0.17 rad/s, torque RMS ≈ 1.3 N·m vs H∞ 0.18 / 2.9); ``g = 0.8`` was taken as
the most robust of those to feed-forward error. No integrator, by construction (as in the paper),
so a feed-forward error shows up one to one divided by ``1 + g`` in the torque tracking.
"""

from __future__ import annotations

from tcu_service.control.driveline import DrivelineParams
from tcu_service.control.pd import PDGains

__all__ = ["default_pd_gains"]


def default_pd_gains(params: DrivelineParams, motor_crossover_rad_s: float = 20.0,
                     torque_loop_gain: float = 0.8) -> PDGains:
    """Gains per the tuning rule in the module docstring."""
    return PDGains(
        kp_slip=motor_crossover_rad_s * params.j_in,
        kd_slip=0.02,
        kp_torque=torque_loop_gain / params.torque_gain_clutch,
        kd_torque=0.001 / params.torque_gain_clutch,
        derivative_filter_s=0.02,
    )
