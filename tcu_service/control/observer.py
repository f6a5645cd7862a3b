"""Output-shaft torque observer (no torque sensor in a car; DESIGN §3.3).

Model (output side of DESIGN §2.1), states ``z = (ω_o, ω_w, θ, d)``::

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

Discrete (ZOH at ``Ts``) current-estimator form; poles placed at continuous −60, −70, −80, −90 rad/s
(modes of the model already faster than that are kept, see :func:`observer_poles_z`)
(``z = e^{pTs}``): **observer bandwidth 60 rad/s** (slowest error mode), above the 10 rad/s torque
loop and ≈ the 75 rad/s shaft mode, below Nyquist (314 rad/s). Noise: with the CAN resolutions
(wheel speed 0.03125 km/h ≈ 0.029 rad/s, shaft speed 0.25 rpm / ratio) modelled as uniform
quantisation noise, ``T̂_o`` has σ ≈ 31 N·m (≈ 3 % of the 1→2 inertia-phase torque), almost all of
it from the wheel speed; slower poles (``poles_rad_s``) trade bandwidth for noise (−20 rad/s on the
slowest pole: σ ≈ 12 N·m).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.signal

from tcu_service.calibration import Calibration

__all__ = ["OutputTorqueObserver", "OBSERVER_POLES_RAD_S"]

OBSERVER_POLES_RAD_S = (-60.0, -70.0, -80.0, -90.0)


class _Mode:
    """Discrete observer matrices for one configuration (inertia, disturbance location)."""

    def __init__(self, j_o: float, j_v: float, k: float, c: float, ts: float, wheel_side: bool,
                 poles: tuple[float, ...]) -> None:
        A = np.array([
            [-c / j_o, c / j_o, -k / j_o, 0.0 if wheel_side else 1.0 / j_o],
            [c / j_v, -c / j_v, k / j_v, 1.0 / j_v if wheel_side else 0.0],
            [1.0, -1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
        ])
        # inputs: tau (into output shaft), T_load, frozen other disturbance (at the other side)
        B = np.array([
            [1.0 / j_o, 0.0, 1.0 / j_o if wheel_side else 0.0],
            [0.0, -1.0 / j_v, 0.0 if wheel_side else 1.0 / j_v],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
        ])
        n = 4
        M = sla.expm(np.block([[A, B], [np.zeros((3, n + 3))]]) * ts)
        self.Ad = M[:n, :n]
        self.Bd = M[:n, n:]
        self.C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
        self.poles_z = observer_poles_z(self.Ad, poles, ts)
        # current form: the error dynamics are (I − L C) Ad, placed directly on the pair
        # (Adᵀ, (C Ad)ᵀ). (Placing Ad − Lp C and taking L = Ad⁻¹ Lp is the same when Ad is well
        # conditioned, but Ad is nearly singular once the shaft mode is faster than the sampling:
        # the output-torque gain was 5.7e5 N·m per rad/s on 4→5 and 7e8 on 5→6.)
        # (YT iterations only improve robustness of the placement; 8 are plenty here)
        self.L = scipy.signal.place_poles(self.Ad.T, (self.C @ self.Ad).T, self.poles_z, maxiter=8).gain_matrix.T
        self.k, self.c = k, c


def observer_poles_z(Ad: np.ndarray, poles_rad_s: tuple[float, ...], ts_s: float) -> np.ndarray:
    """Discrete observer poles: ``e^{p Ts}`` of the slowest ``poles_rad_s``, but every open-loop
    mode of ``Ad`` already faster than the fastest wanted pole is left where it is.

    While the on-coming clutch slips, the output side is the transmission inertia ``J_t`` (all
    shaft inertias referred to the output, ``∝ i²``) on the drive-shaft spring: ``J_t s² + c_o s
    + k_o``. In the low gears that is the lightly damped ≈ 75 rad/s shuffle mode (1→2); from 3→4 on
    ``J_t`` is so small that the mode is overdamped with one root at −394 (3→4), −926 (4→5) and
    ≈ −1700 rad/s (5→6), far beyond the 10 ms sampling (``|z| ≤ 0.02``): the shaft twist follows
    the clutch torque quasi-statically. Slowing such a mode down to the observer's −60…−90 rad/s
    needs gains that multiply the speed-sensor quantisation into 10⁵…10⁸ N·m of estimate, so it is
    kept (it converges by itself, faster than the observer needs).

    Parameters
    ----------
    Ad : numpy.ndarray
        Discrete observer model state matrix.
    poles_rad_s : tuple of float
        Wanted continuous-equivalent poles (rad/s, negative), one per state.
    ts_s : float
        Sample time (s).

    Returns
    -------
    numpy.ndarray
        ``len(poles_rad_s)`` discrete poles (complex pairs kept together).
    """
    want = np.exp(np.sort(np.asarray(poles_rad_s, dtype=float))[::-1] * ts_s)  # slowest first
    fastest = float(np.min(np.abs(want)))
    ev = np.linalg.eigvals(Ad)
    keep = ev[np.abs(ev) < fastest]
    keep = np.where(np.abs(keep.imag) < 1e-12, keep.real, keep)
    return np.concatenate([keep, want[: len(want) - len(keep)]])


class OutputTorqueObserver:
    """Luenberger observer of the output-shaft torque, discrete at ``ts_s``.

    Parameters
    ----------
    cal : Calibration
        Nominal parameters (``J_t`` of the gear pair, ``J_v``, ``k_o``, ``c_o``, ``J_in``).
    ts_s : float
        Sample time (s).
    from_gear, to_gear : int
        Gear pair whose shafts make up ``J_t`` (default the 1→2 shift).
    poles_rad_s : tuple of float
        Continuous-equivalent observer poles (rad/s).

    Notes
    -----
    Call :meth:`update` once per sample with SI inputs; it returns ``T̂_o`` (N·m).
    """

    def __init__(self, cal: Calibration, ts_s: float, from_gear: int = 1, to_gear: int = 2,
                 poles_rad_s: tuple[float, ...] = OBSERVER_POLES_RAD_S,
                 correction_tau_s: float = 0.3, correction_settle_samples: int = 10) -> None:
        if not ts_s > 0:
            raise ValueError(f"ts_s must be > 0, got {ts_s}")
        self.cal = cal
        self.ts_s = float(ts_s)
        self.poles_rad_s = tuple(poles_rad_s)
        self.j_t = cal.transmission_inertia_kg_m2(from_gear, to_gear)
        self._modes: dict[int | None, _Mode] = {}
        self.z = np.zeros(4)
        self.frozen_other = 0.0  # wheel-side (road-load) correction while slipping, frozen (N·m)
        self._mode_key: int | None = None
        self.correction_tau_s = float(correction_tau_s)
        self.correction_settle_samples = int(correction_settle_samples)
        self._corr_mean = 0.0  # running mean of the locked-mode d (wheel-side correction), N·m
        self._corr_n = 0  # samples in that mean
        self._since_switch = 0  # locked samples since the last reset / mode switch

    def warm_up(self, *locked_gears: int | None) -> None:
        """Precompute the observer matrices of the given modes (``None`` = slipping) outside the
        real-time loop (each costs a pole placement, a few ms)."""
        for g in locked_gears or (None,):
            self._mode(g)

    @property
    def bandwidth_rad_s(self) -> float:
        """Slowest observer error mode (rad/s)."""
        return float(min(abs(p) for p in self.poles_rad_s))

    def _mode(self, locked_gear: int | None) -> _Mode:
        if locked_gear not in self._modes:
            cal = self.cal
            if locked_gear is None:
                j_o, wheel_side = self.j_t, False
            else:
                j_o = self.j_t + cal.overall_ratio(locked_gear) ** 2 * cal.input_inertia_kg_m2
                wheel_side = True
            self._modes[locked_gear] = _Mode(j_o, cal.vehicle_inertia_kg_m2, cal.shaft_stiffness_nm_rad,
                                             cal.shaft_damping_nm_s_rad, self.ts_s, wheel_side, self.poles_rad_s)
        return self._modes[locked_gear]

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
        self._switch(locked_gear)
        m = self._mode(locked_gear)
        u = np.array([torque_into_output_nm, road_load_nm, self.frozen_other])
        zp = m.Ad @ self.z + m.Bd @ u
        innov = np.array([omega_o_rad_s - zp[0], omega_w_rad_s - zp[1]])
        self.z = zp + m.L @ innov
        if locked_gear is not None:
            self._since_switch += 1
            if adapt and self._since_switch > self.correction_settle_samples:
                self._corr_n += 1
                alpha = max(1.0 / self._corr_n, self.ts_s / self.correction_tau_s) if self.correction_tau_s > 0 else 1.0
                self._corr_mean += alpha * (float(self.z[3]) - self._corr_mean)
        return self.output_torque_nm

    @property
    def output_torque_nm(self) -> float:
        """Current estimate of ``T_o`` (N·m)."""
        m = self._mode(self._mode_key)
        return float(m.k * self.z[2] + m.c * (self.z[0] - self.z[1]))

    @property
    def disturbance_nm(self) -> float:
        """Estimated constant disturbance torque of the active mode (N·m)."""
        return float(self.z[3])
