"""Make the design files the runtime loads (:mod:`tcu_service.control.designfile`).

For every upshift n → n+1 this runs what the TCU used to compute at start-up — the H∞ loop-shaping
synthesis and its anti-windup gain (:func:`tcu_design.design.design_inertia_controller`), the PD
gains (:func:`tcu_design.pd.default_pd_gains`), the observer pole placements of the three modes
(:func:`tcu_design.observer.observer_modes`) and the feed-forward's driveline parameters — and
stores the results as named arrays and parameters with the hashes of the calibration and of the
plant model they were made from. ``tcu-service design --all`` calls :func:`write_design_files`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from tcu_design.design import design_inertia_controller
from tcu_design.model import model_hash
from tcu_design.observer import observer_modes
from tcu_design.pd import default_pd_gains
from tcu_service.calibration import NOMINAL, Calibration
from tcu_service.control.designfile import (
    GearPairDesign,
    calibration_hash,
    gear_pairs,
    write_design,
)
from tcu_service.control.driveline import DrivelineParams
from tcu_service.control.observer import OBSERVER_POLES_RAD_S, mode_name

__all__ = ["build_design", "build_designs", "package_design_dir", "write_design_files"]

GENERATOR = "tcu_design.designfiles (tcu-service design --all)"


def package_design_dir() -> Path:
    """The ``designs/`` folder of the installed ``tcu_service`` package (ignores ``$TCU_DESIGN_DIR``)."""
    import tcu_service

    return Path(tcu_service.__file__).resolve().parent / "designs"


def build_design(cal: Calibration, from_gear: int, to_gear: int, ts_s: float = 0.01) -> GearPairDesign:
    """Design one upshift and collect what the runtime needs.

    Parameters
    ----------
    cal : Calibration
    from_gear, to_gear : int
    ts_s : float
        Controller sample time (s).

    Returns
    -------
    GearPairDesign
        Arrays ``hinf.{A,B,C,D,antiwindup_L,output_null_space}``, ``observer.<mode>.{Ad,Bd,C,L}``; parameters
        ``hinf.*`` figures, ``pd.*`` gains, ``observer.*``, ``driveline.*``.
    """
    params = DrivelineParams.from_calibration(cal, from_gear, to_gear)
    d = design_inertia_controller(cal, from_gear, to_gear, ts_s)
    arrays: dict[str, np.ndarray] = {
        "hinf.A": np.asarray(d.K.A, dtype=float), "hinf.B": np.asarray(d.K.B, dtype=float),
        "hinf.C": np.asarray(d.K.C, dtype=float), "hinf.D": np.asarray(d.K.D, dtype=float),
        "hinf.antiwindup_L": np.asarray(d.antiwindup_gain, dtype=float),
        # the bumpless reset's constraint C x = target is solved in this basis (SciPy's SVD)
        "hinf.output_null_space": np.asarray(sla.null_space(np.asarray(d.K.C, dtype=float)), dtype=float),
    }
    values: dict = {
        "hinf.feedback": "negative: u = u_ff + K (r - y), y = (slip rad/s, T_o N·m), u = (T_in, T_c_on) N·m",
        "hinf.gamma_min": float(d.gamma_min),
        "hinf.gamma": float(d.gamma),
        "hinf.epsilon_max": float(d.epsilon_max),
        "hinf.nominal_spectral_radius": float(d.nominal_spectral_radius),
        "hinf.worst_corner_spectral_radius": float(d.worst_corner.spectral_radius),
        "hinf.n_corners": len(d.corners),
    }
    gains = default_pd_gains(params)
    for f in ("kp_slip", "kd_slip", "kp_torque", "kd_torque", "derivative_filter_s"):
        values[f"pd.{f}"] = float(getattr(gains, f))
    modes = observer_modes(cal, ts_s, from_gear, to_gear, OBSERVER_POLES_RAD_S)
    values["observer.poles_rad_s"] = [float(p) for p in OBSERVER_POLES_RAD_S]
    values["observer.shaft_stiffness_nm_rad"] = float(cal.shaft_stiffness_nm_rad)
    values["observer.shaft_damping_nm_s_rad"] = float(cal.shaft_damping_nm_s_rad)
    for key, m in modes.items():
        for name in ("Ad", "Bd", "C", "L"):
            arrays[f"observer.{mode_name(key)}.{name}"] = np.asarray(getattr(m, name), dtype=float)
    for f in ("j_in", "j_t", "j_v", "k_o", "c_o", "i_off", "i_on"):
        values[f"driveline.{f}"] = float(getattr(params, f))
    return GearPairDesign(from_gear=from_gear, to_gear=to_gear, ts_s=float(ts_s),
                          calibration_sha256=calibration_hash(cal), model_sha256=model_hash(params, ts_s),
                          params=values, arrays=arrays, generator=GENERATOR)


def build_designs(cal: Calibration = NOMINAL, ts_s: float = 0.01) -> dict[int, GearPairDesign]:
    """:func:`build_design` of every upshift, keyed by ``from_gear``."""
    return {f: build_design(cal, f, t, ts_s) for f, t in gear_pairs()}


def write_design_files(out_dir: str | os.PathLike[str] | None = None, cal: Calibration = NOMINAL,
                       ts_s: float = 0.01) -> list[Path]:
    """Design every upshift and write its file into ``out_dir`` (default: the package's
    ``designs/`` folder); returns the paths written."""
    target = Path(out_dir) if out_dir is not None else package_design_dir()
    return [write_design(d, target) for d in build_designs(cal, ts_s).values()]

