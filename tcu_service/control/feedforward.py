"""Inertia-phase feed-forward: inversion of the nominal rigid-body model (the paper's §3.2 FF).

With the off-going clutch open, from the bodies of docs/DESIGN.md §2.1 and the references of
:mod:`tcu_service.control.reference`::

    ω̇_w  = (T_o,ref − T_load)/J_v                          vehicle
    ω̇_o  = ω̇_w + T̈_o,ref/k_o                               shaft twist follows T_o (θ ≈ T_o/k_o)
    T_c,on = (T_o,ref + J_t ω̇_o)/i_on                        transmission (≈ T_o/i_on quasi-static)
    T_in   = T_c,on + J_in (ω̇_s,ref + i_on ω̇_o)              power-source side (ω̇_in = ω̇_s + i_on ω̇_o)

Both terms are multiplied by ``(1 − ff_error)`` (the paper's 30 % case is ``ff_error = 0.3``: the
feed-forward is 70 % of the nominal).
"""

from __future__ import annotations

from dataclasses import dataclass

from tcu_service.control.driveline import DrivelineParams
from tcu_service.control.reference import ReferenceSample

__all__ = ["FeedForward"]


@dataclass(frozen=True)
class FeedForward:
    """Nominal-model feed-forward.

    Parameters
    ----------
    params : DrivelineParams
        Nominal parameters of the shift.
    ff_error : float
        Relative feed-forward error; the output is scaled by ``1 − ff_error``.
    """

    params: DrivelineParams
    ff_error: float = 0.0

    def torques(self, ref: ReferenceSample, road_load_nm: float = 0.0) -> tuple[float, float]:
        """Feed-forward ``(T_in, T_c,on)`` in N·m for the reference sample.

        Parameters
        ----------
        ref : ReferenceSample
        road_load_nm : float
            Road-load estimate at the wheels (N·m).

        Returns
        -------
        tuple[float, float]
            ``(T_in, T_c,on)``, already scaled by ``1 − ff_error``.
        """
        p = self.params
        t_c, rate = self._clutch_and_input_rate(ref, road_load_nm)
        t_in = t_c + p.j_in * rate
        scale = 1.0 - self.ff_error
        return scale * t_in, scale * t_c

    def input_acceleration_rad_s2(self, ref: ReferenceSample, road_load_nm: float = 0.0) -> float:
        """``ω̇_in = ω̇_s,ref + i_on ω̇_o`` the feed-forward's inertia torque is made for (rad/s²)."""
        return self._clutch_and_input_rate(ref, road_load_nm)[1]

    def _clutch_and_input_rate(self, ref: ReferenceSample, road_load_nm: float) -> tuple[float, float]:
        p = self.params
        w_w_dot = (ref.output_torque_nm - road_load_nm) / p.j_v
        w_o_dot = w_w_dot + ref.output_torque_accel_nm_s2 / p.k_o
        t_c = (ref.output_torque_nm + p.j_t * w_o_dot) / p.i_on
        return t_c, ref.slip_rate_rad_s2 + p.i_on * w_o_dot
