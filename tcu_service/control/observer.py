"""Output-shaft torque observer (no torque sensor in a car; docs/DESIGN.md §3.3).

Model (output side of docs/DESIGN.md §2.1), states ``z = (ω_o, ω_w, θ, d)``::

    J ω̇_o = τ + d − T_o,     J_v ω̇_w = T_o − T_load,     θ̇ = ω_o − ω_w,     ḋ = 0
    T_o = k_o θ + c_o (ω_o − ω_w)

measured ``y = (ω_o, ω_w)``: ``ω_o`` = speed of the input shaft carrying the engaged/on-coming gear
divided by its overall ratio, ``ω_w`` = wheel speed (rad/s). ``τ`` is the known torque into the
output shaft (e.g. ``i_on · T_c,on`` command while slipping), ``T_load`` the road-load estimate.
The constant-disturbance state ``d`` absorbs a constant error of ``τ`` (clutch friction, map, torque
reporting), so the estimate is **unbiased in steady state** with respect to it: in steady state
``T̂_o`` follows from the vehicle side (``J_v ω̇_w + T_load``) and no longer from ``τ``.
(A constant road-load error cannot be separated from ``d`` and ``θ`` with these two sensors; it
biases ``T̂_o`` one to one. :meth:`OutputTorqueObserver.update` can instead estimate the road-load
correction while the clutch is locked and ``τ`` is well known — ``locked_gear=k``: then the shaft
inertia is ``J_t + i_k² J_in``, ``τ = i_k T_in``, and ``d`` is a wheel-side disturbance, which is
kept, frozen, for the next slipping phase.)

The value frozen for the slipping phase is not the last locked sample of ``d`` but its running
mean over the settled locked driving before the shift (exponential, ``correction_tau_s``; the first
``correction_settle_samples`` after a reset or mode switch and the samples with ``adapt=False``,
e.g. the torque phase, are left out). One sample of ``d`` carries the wheel-speed quantisation
noise (σ ≈ 35 N·m at 10 ms): frozen as it was, it offset ``T̂_o`` by up to ≈ 55 N·m for the whole
inertia phase (upshift_2_3: +55 N·m frozen, true correction 0).

Discrete (ZOH at ``Ts``) current-estimator form (matrices made offline by
:mod:`tcu_design.observer`, loaded from the design files); poles placed at continuous −60, −70, −80, −90 rad/s
(modes of the model already faster than that are kept: :func:`tcu_design.observer.observer_poles_z`)
(``z = e^{pTs}``): **observer bandwidth 60 rad/s** (slowest error mode), above the 10 rad/s torque
loop and ≈ the 75 rad/s shaft mode, below Nyquist (314 rad/s). Noise: with the CAN resolutions
(wheel speed 0.03125 km/h ≈ 0.029 rad/s, shaft speed 0.25 rpm / ratio) modelled as uniform
quantisation noise, ``T̂_o`` has σ ≈ 31 N·m (≈ 3 % of the 1→2 inertia-phase torque), almost all of
it from the wheel speed; slower poles (``poles_rad_s``) trade bandwidth for noise (−20 rad/s on the
slowest pole: σ ≈ 12 N·m).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from tcu_service.control.designfile import GearPairDesign

__all__ = ["OBSERVER_POLES_RAD_S", "ObserverMode", "OutputTorqueObserver", "mode_name"]

OBSERVER_POLES_RAD_S = (-60.0, -70.0, -80.0, -90.0)


def mode_name(locked_gear: int | None) -> str:
    """Name of an observer mode in a design file: ``slipping`` or ``locked_<gear>``."""
    return "slipping" if locked_gear is None else f"locked_{locked_gear}"


@dataclass(frozen=True, eq=False)
class ObserverMode:
    """Discrete observer matrices of one configuration (inertia, disturbance location).

    Made offline (:func:`tcu_design.observer.observer_mode`: ZOH of the model, pole placement) and
    carried in the design files.

    Attributes
    ----------
    Ad : numpy.ndarray, shape (4, 4)
    Bd : numpy.ndarray, shape (4, 3)
        Inputs ``(τ, T_load, frozen other-side disturbance)``.
    C : numpy.ndarray, shape (2, 4)
    L : numpy.ndarray, shape (4, 2)
        Current-estimator gain: error dynamics ``(I − L C) Ad``.
    k, c : float
        Shaft stiffness (N·m/rad) and damping (N·m·s/rad) of ``T_o = k θ + c (ω_o − ω_w)``.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    L: np.ndarray
    k: float
    c: float


class OutputTorqueObserver:
    """Luenberger observer of the output-shaft torque, discrete at ``ts_s``.

    Parameters
    ----------
    modes : Mapping[int | None, ObserverMode]
        Matrices per mode: ``None`` while the on-coming clutch slips, the engaged gear while
        locked (for a gear pair n → n+1: ``None``, ``n``, ``n+1``).
    ts_s : float
        Sample time (s) the modes were made for.
    poles_rad_s : tuple of float
        Continuous-equivalent observer poles the modes were placed at (rad/s).
    correction_tau_s, correction_settle_samples
        Running mean of the locked-mode correction (see the module docstring).

    Notes
    -----
    Call :meth:`update` once per sample with SI inputs; it returns ``T̂_o`` (N·m). The runtime
    builds it with :meth:`from_design`; :func:`tcu_design.observer.design_observer` designs one.
    """

    def __init__(self, modes: Mapping[int | None, ObserverMode], ts_s: float,
                 poles_rad_s: tuple[float, ...] = OBSERVER_POLES_RAD_S,
                 correction_tau_s: float = 0.3, correction_settle_samples: int = 10) -> None:
        if not ts_s > 0:
            raise ValueError(f"ts_s must be > 0, got {ts_s}")
        if None not in modes:
            raise ValueError("the observer needs the slipping mode (key None)")
        self.ts_s = float(ts_s)
        self.poles_rad_s = tuple(poles_rad_s)
        self._modes: dict[int | None, ObserverMode] = dict(modes)
        self.z = np.zeros(4)
        self._u = np.zeros(3)  # buffers of update(): input (τ, T_load, frozen), innovation
        self._innov = np.zeros(2)
        self.frozen_other = 0.0  # wheel-side (road-load) correction while slipping, frozen (N·m)
        self._mode_key: int | None = None
        self.correction_tau_s = float(correction_tau_s)
        self.correction_settle_samples = int(correction_settle_samples)
        self._corr_mean = 0.0  # running mean of the locked-mode d (wheel-side correction), N·m
        self._corr_n = 0  # samples in that mean
        self._since_switch = 0  # locked samples since the last reset / mode switch

    @classmethod
    def from_design(cls, design: GearPairDesign, **kwargs: Any) -> OutputTorqueObserver:
        """Observer of a gear pair from its design file (``observer.*``; numpy only)."""
        k = float(design.param("observer.shaft_stiffness_nm_rad"))
        c = float(design.param("observer.shaft_damping_nm_s_rad"))
        modes: dict[int | None, ObserverMode] = {}
        for key in (None, design.from_gear, design.to_gear):
            name = f"observer.{mode_name(key)}"
            modes[key] = ObserverMode(design.array(f"{name}.Ad"), design.array(f"{name}.Bd"),
                                      design.array(f"{name}.C"), design.array(f"{name}.L"), k, c)
        poles = tuple(float(p) for p in design.param("observer.poles_rad_s"))
        return cls(modes, design.ts_s, poles, **kwargs)

    @property
    def modes(self) -> Mapping[int | None, ObserverMode]:
        """The observer's modes (read-only view)."""
        return dict(self._modes)

    @property
    def bandwidth_rad_s(self) -> float:
        """Slowest observer error mode (rad/s)."""
        return float(min(abs(p) for p in self.poles_rad_s))

    def _mode(self, locked_gear: int | None) -> ObserverMode:
        try:
            return self._modes[locked_gear]
        except KeyError:
            raise ValueError(f"observer has no mode for locked gear {locked_gear} "
                             f"(modes: {sorted(map(mode_name, self._modes))})") from None

    def reset(self, omega_o_rad_s: float, omega_w_rad_s: float, output_torque_nm: float = 0.0,
              disturbance_nm: float = 0.0) -> None:
        """Initialise at measured speeds and a torque guess (N·m), e.g. the quasi-static value."""
        m = self._mode(self._mode_key)
        theta = (output_torque_nm - m.c * (omega_o_rad_s - omega_w_rad_s)) / m.k
        self.z = np.array([omega_o_rad_s, omega_w_rad_s, theta, disturbance_nm])
        self._corr_mean, self._corr_n, self._since_switch = float(disturbance_nm), 0, 0

    @property
    def wheel_correction_nm(self) -> float:
        """Running mean of the locked-mode wheel-side disturbance (what a slipping phase freezes)."""
        if self._corr_n:
            return self._corr_mean
        return float(self.z[3]) if self._mode_key is not None else self.frozen_other

    def _switch(self, locked_gear: int | None) -> None:
        if locked_gear == self._mode_key:
            return
        was_locked = self._mode_key is not None
        if locked_gear is not None and not was_locked:  # slipping -> locked: estimate wheel side
            self.z[3] = self.frozen_other
            self._corr_mean, self._corr_n = self.frozen_other, 0
            self.frozen_other = 0.0  # input torque is taken as known while locked
        elif locked_gear is None and was_locked:  # locked -> slipping: freeze the road-load correction
            # its settled mean, not one noisy sample (see module docstring)
            self.frozen_other = self._corr_mean if self._corr_n else float(self.z[3])
            self.z[3] = 0.0
        self._mode_key = locked_gear
        self._since_switch = 0

    def update(self, omega_o_rad_s: float, omega_w_rad_s: float, torque_into_output_nm: float,
               road_load_nm: float = 0.0, locked_gear: int | None = None, adapt: bool = True) -> float:
        """One observer step; returns the output-shaft torque estimate (N·m).

        Parameters
        ----------
        omega_o_rad_s : float
            Output-shaft speed from the engaged/on-coming input-shaft speed / overall ratio (rad/s).
        omega_w_rad_s : float
            Wheel speed (rad/s).
        torque_into_output_nm : float
            Known torque into the output shaft over the interval ending now (N·m): ``i_on T_c,on``
            (command) while slipping, ``i_k T_in`` with ``locked_gear=k``.
        road_load_nm : float
            Road-load estimate at the wheels (N·m).
        locked_gear : int or None
            ``None`` while the on-coming clutch slips (estimate the shaft-side disturbance), the
            engaged gear while locked (estimate the wheel-side disturbance).
        adapt : bool
            While locked, let this sample into the running mean of the wheel-side correction
            (``False`` during a shift's torque phase, where ``τ`` comes from the clutch map).

        Returns
        -------
        float
            ``T̂_o = k_o θ̂ + c_o (ω̂_o − ω̂_w)`` (N·m).
        """
        if locked_gear != self._mode_key:
            self._switch(locked_gear)
        m = self._modes.get(locked_gear) or self._mode(locked_gear)
        # the input and innovation vectors are written into buffers kept for it (same values as
        # new arrays); ndarray.dot is the same BLAS product as ``@`` (same bits), less dispatch
        u = self._u
        u[0] = torque_into_output_nm
        u[1] = road_load_nm
        u[2] = self.frozen_other
        zp = m.Ad.dot(self.z) + m.Bd.dot(u)
        zp0, zp1 = zp.tolist()[:2]  # plain floats: the same IEEE differences as numpy's scalars
        innov = self._innov
        innov[0] = omega_o_rad_s - zp0
        innov[1] = omega_w_rad_s - zp1
        z = self.z = zp + m.L.dot(innov)
        w_o, w_w, theta, d = z.tolist()
        if locked_gear is not None:
            self._since_switch += 1
            if adapt and self._since_switch > self.correction_settle_samples:
                self._corr_n += 1
                alpha = max(1.0 / self._corr_n, self.ts_s / self.correction_tau_s) if self.correction_tau_s > 0 else 1.0
                self._corr_mean += alpha * (d - self._corr_mean)
        return m.k * theta + m.c * (w_o - w_w)

    @property
    def output_torque_nm(self) -> float:
        """Current estimate of ``T_o`` (N·m)."""
        m = self._mode(self._mode_key)
        return float(m.k * self.z[2] + m.c * (self.z[0] - self.z[1]))

    @property
    def disturbance_nm(self) -> float:
        """Estimated constant disturbance torque of the active mode (N·m)."""
        return float(self.z[3])
