"""Closed-loop check of :class:`InertiaPhaseControl` on the linear control-oriented model.

Used by the tests, the design report and the benchmark (not by the TCU at run time). The plant is
the continuous model of docs/DESIGN.md §2.2 (``T_c,off = 0``) integrated exactly (ZOH) at ``ts/substeps``;
every command reaches the plant ``delay_samples`` samples after it was computed (CAN transport
delay); the controller sees the true slip and output torque at the sample instants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from tcu_design.model import DrivelineParams, control_model
from tcu_service.control.inertia import InertiaPhaseControl

__all__ = ["ShiftResult", "simulate_inertia_phase"]


@dataclass(frozen=True)
class ShiftResult:
    """Sampled trajectories (one row per controller sample) and summary figures (SI)."""

    t_s: np.ndarray
    slip_rad_s: np.ndarray
    slip_ref_rad_s: np.ndarray
    output_torque_nm: np.ndarray
    output_torque_ref_nm: np.ndarray
    input_torque_cmd_nm: np.ndarray
    clutch_torque_cmd_nm: np.ndarray
    done_time_s: float | None
    timed_out: bool

    @property
    def slip_rms_error_rad_s(self) -> float:
        return float(np.sqrt(np.mean((self.slip_rad_s - self.slip_ref_rad_s) ** 2)))

    @property
    def torque_rms_error_nm(self) -> float:
        return float(np.sqrt(np.mean((self.output_torque_nm - self.output_torque_ref_nm) ** 2)))


def simulate_inertia_phase(ctrl: InertiaPhaseControl, params: DrivelineParams | None = None,
                           input_torque_nm: float = 100.0, initial_slip_rad_s: float = 134.0,
                           t_end_s: float = 0.8, substeps: int = 10, delay_samples: int = 1,
                           input_torque_limits_nm: tuple[float, float] = (-70.0, 270.0),
                           clutch_capacity_nm: float = 300.0, road_load_nm: float = 0.0) -> ShiftResult:
    """Run one inertia phase from the end of the torque phase until ``done`` or ``t_end_s``.

    Parameters
    ----------
    ctrl : InertiaPhaseControl
        Fresh controller (``start`` is called here at t = 0).
    params : DrivelineParams, optional
        True plant parameters (default: the controller's nominal ones).
    input_torque_nm : float
        Input torque at the end of the torque phase; all of it goes through the on-coming clutch.
    initial_slip_rad_s : float
        Slip at the start (rad/s).
    t_end_s : float
        Simulation limit (s).
    substeps : int
        Plant integration steps per controller sample.
    delay_samples : int
        Transport delay of the commands (samples).
    input_torque_limits_nm : tuple
        ``(min, max)`` input torque (default: engine at 100 N·m ± motor 170 N·m).
    clutch_capacity_nm : float
    road_load_nm : float
        True road load (N·m at the wheels).
    """
    p = params if params is not None else ctrl.params
    m = control_model(p)
    ts = ctrl.ts_s
    h = ts / substeps
    Bu = np.hstack([m.B[:, [0, 2]], m.E])
    n = 3
    M = sla.expm(np.block([[m.A, Bu], [np.zeros((3, n + 3))]]) * h)
    Ad, Bd = M[:n, :n], M[:n, n:]
    t_c0 = input_torque_nm
    t_o0 = (p.i_on * p.j_v * t_c0 + p.j_t * road_load_nm) / (p.j_t + p.j_v)
    x = np.array([initial_slip_rad_s, 0.0, t_o0])
    queue = [np.array([input_torque_nm, t_c0])] * delay_samples
    ctrl.start(0.0, x[0], x[2], input_torque_nm, t_c0, road_load_nm=road_load_nm)
    rows = []
    done_t = None
    timed_out = False
    k = 0
    while k * ts <= t_end_s + 1e-12:
        t = k * ts
        cmd = ctrl.step(t, x[0], x[2], input_torque_limits_nm[1], input_torque_limits_nm[0], clutch_capacity_nm)
        rows.append((t, x[0], cmd.slip_ref_rad_s, x[2], cmd.output_torque_ref_nm,
                     cmd.input_torque_nm, cmd.oncoming_clutch_torque_nm))
        if cmd.done:
            done_t, timed_out = t, cmd.timed_out
            break
        queue.append(np.array([cmd.input_torque_nm, cmd.oncoming_clutch_torque_nm]))
        u_applied = queue.pop(0) if delay_samples > 0 else queue.pop()
        u = np.array([u_applied[0], u_applied[1], road_load_nm])
        for _ in range(substeps):
            x = Ad @ x + Bd @ u
        k += 1
    a = np.array(rows)
    return ShiftResult(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6], done_t, timed_out)
