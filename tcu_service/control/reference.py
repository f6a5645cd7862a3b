"""Inertia-phase reference trajectories (docs/DESIGN.md §2.4, the paper's §3.1).

Slip of the on-coming clutch (``τ`` time since the inertia phase started, ``T`` its desired
duration, ``ε`` the 10 rpm lock-up threshold). Default profile ``"soft_landing"``:

1. the slip deceleration rises smoothly, ``d = a sin²(πτ/2τ₁)`` for ``τ < τ₁`` (no jerk at the
   start of the phase);
2. it holds ``a`` (peak deceleration) for ``τ_B``;
3. it falls with the slip — ``ω_s = (ω_C + δ) e^{−(τ−τ_C)/τ_L} − δ`` — so at the lock-up threshold the
   slip rate is only ``(ε + δ)/τ_L`` (≈ 34 rad/s² with the defaults). A cubic smoothstep falls to
   zero rate only *at* zero slip and still slopes at ≈ 2√(3εω_s0)/T ≈ 100–120 rad/s² when the slip
   crosses 10 rpm, which is what the lock-up slip-acceleration KPI measures. The small target
   offset ``δ`` makes the slip actually cross zero (the clutch sticks) instead of creeping.

Profile ``"smooth_landing"``: the same rise and hold, but the deceleration then falls smoothly,
``d = d_end + (a − d_end) cos²(π(τ−τ_C)/2τ₂)`` over ``τ₂`` (``fall_fraction · T``), to a small
terminal slip rate ``d_end`` at which the slip crosses ``ε`` exactly at ``T`` (and goes on at
``d_end``; the lock-up sequence closes the rest). The slip acceleration — the inertia torque
``J_in ω̈`` the commands must supply — is continuous everywhere, unlike the exponential landing
whose acceleration steps at ``τ_C``: a feed-forward error on that step is a disturbance faster
than the feedback can reject, and it landed the slip 30–70 ms early with 100–220 rad/s² at lock-up
(30 % FF error, every gear pair). Here ``a = (ω_s0 − ε − d_end τ₂/2)/(τ₁/2 + τ_B + τ₂/2)`` with
``τ_B = T − τ₁ − τ₂``.

``a`` and ``τ_B`` are solved so that the slip reaches ``ε`` exactly at ``T``. Where that is not
possible (very small initial slip) the classic cubic smoothstep ``ω_s0 (1 − 3x² + 2x³)``,
``x = τ/T``, is used (profile ``"smoothstep"``, also selectable).

Output-shaft torque: ``T_o,ref = T_o0 + (T_end − T_o0) S₅(x) + β T_o0 sin²(πx)`` with the quintic
smoothstep ``S₅`` — it rises in the first half (the hump ``β``) and falls back in the second to
``T_end``, the torque the driveline will carry *after* lock-up (seed: "to avoid lock-up shock").
``T_end`` defaults to ``T_o0``; the caller passes the predicted post-lock torque
(:meth:`tcu_service.control.driveline.DrivelineParams.post_lock_output_torque_nm`).

For ``τ ≥ T`` the torque holds ``T_end`` and the soft landing continues towards ``−δ``; for
``τ < 0`` the references hold their start values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["ReferenceSample", "InertiaReference"]

LOCKUP_SLIP_RAD_S = 10.0 * 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class ReferenceSample:
    """References at one instant.

    Attributes
    ----------
    slip_rad_s, slip_rate_rad_s2, slip_accel_rad_s3 : float
        On-coming clutch slip reference and its first two time derivatives.
    output_torque_nm, output_torque_rate_nm_s, output_torque_accel_nm_s2 : float
        Output-shaft torque reference and its first two time derivatives.
    """

    slip_rad_s: float
    slip_rate_rad_s2: float
    slip_accel_rad_s3: float
    output_torque_nm: float
    output_torque_rate_nm_s: float
    output_torque_accel_nm_s2: float


@dataclass(frozen=True)
class _SoftLanding:
    """Solved parameters of the soft-landing slip profile (see module docstring)."""

    a: float  # peak deceleration, rad/s²
    tau_rise_s: float
    tau_hold_s: float
    tau_land_s: float
    offset_rad_s: float

    def sample(self, s0: float, tau: float) -> tuple[float, float, float]:
        a, t1, tb, tl, d = self.a, self.tau_rise_s, self.tau_hold_s, self.tau_land_s, self.offset_rad_s
        if tau < t1:
            w = math.pi / (2.0 * t1)
            slip = s0 - a * (tau / 2.0 - math.sin(2.0 * w * tau) / (4.0 * w))
            rate = -a * math.sin(w * tau) ** 2
            acc = -a * w * math.sin(2.0 * w * tau)
            return slip, rate, acc
        s1 = s0 - a * t1 / 2.0
        if tau < t1 + tb:
            return s1 - a * (tau - t1), -a, 0.0
        s_c = s1 - a * tb
        e = math.exp(-(tau - t1 - tb) / tl)
        return (s_c + d) * e - d, -(s_c + d) * e / tl, (s_c + d) * e / tl**2


@dataclass(frozen=True)
class _SmoothLanding:
    """Solved parameters of the smooth-landing slip profile (see module docstring)."""

    a: float  # peak deceleration, rad/s²
    tau_rise_s: float
    tau_hold_s: float
    tau_fall_s: float
    end_rate_rad_s2: float  # d_end (> 0: deceleration)
    final_start_rad_s: float = 0.0  # s_f: slip where the final approach starts
    final_offset_rad_s: float = 0.0  # δ_f of the final approach (0 = linear at d_end)

    def sample(self, s0: float, tau: float) -> tuple[float, float, float]:
        a, t1, tb, t2, de = self.a, self.tau_rise_s, self.tau_hold_s, self.tau_fall_s, self.end_rate_rad_s2
        if tau < t1:
            w = math.pi / (2.0 * t1)
            slip = s0 - a * (tau / 2.0 - math.sin(2.0 * w * tau) / (4.0 * w))
            return slip, -a * math.sin(w * tau) ** 2, -a * w * math.sin(2.0 * w * tau)
        s1 = s0 - a * t1 / 2.0
        if tau < t1 + tb:
            return s1 - a * (tau - t1), -a, 0.0
        s_c = s1 - a * tb
        x = tau - t1 - tb
        if x < t2:
            w = math.pi / (2.0 * t2)
            # d = de + (a − de) cos²(w x) = de + (a − de)(1 + cos 2wx)/2
            drop = de * x + (a - de) * (x / 2.0 + math.sin(2.0 * w * x) / (4.0 * w))
            rate = -(de + (a - de) * math.cos(w * x) ** 2)
            acc = (a - de) * w * math.sin(2.0 * w * x)
            return s_c - drop, rate, acc
        s_e = s_c - de * t2 - (a - de) * t2 / 2.0
        s_lin = s_e - de * (x - t2)
        off, s_f = self.final_offset_rad_s, self.final_start_rad_s
        if off > 0.0 and s_lin < s_f and de > 0.0:
            # below s_f: exponential approach to −δ, slope continuous there (τ_f = (s_f + δ)/d_end)
            tau_f = (s_f + off) / de
            x_f = t2 + (s_e - s_f) / de
            e = math.exp(-(x - x_f) / tau_f)
            return (s_f + off) * e - off, -(s_f + off) * e / tau_f, (s_f + off) * e / tau_f**2
        return s_lin, -de, 0.0


def _solve_smooth_landing(s0: float, duration_s: float, eps: float, rise: float, fall: float,
                          end_rate: float, tail: float = 0.0, final_offset: float = 0.0,
                          final_start: float = 0.0) -> _SmoothLanding | None:
    """Closed-form smooth landing; None when it does not exist (hold < 0 or ``a ≤ d_end``).
    ``tail``: the fall ends at ``ε + tail`` and the last ``tail`` of slip is run down at ``d_end``."""
    t1, t2 = rise * duration_s, fall * duration_s
    t_tail = tail / end_rate if tail > 0.0 and end_rate > 0.0 else 0.0
    hold = duration_s - t1 - t2 - t_tail
    if hold < 0.0:
        return None
    a = (s0 - eps - tail - end_rate * t2 / 2.0) / (t1 / 2.0 + hold + t2 / 2.0)
    if not a > end_rate:
        return None
    return _SmoothLanding(a, t1, hold, t2, end_rate, min(eps, final_start), final_offset)


def _solve_soft_landing(s0: float, duration_s: float, eps: float, rise: float, land: float,
                        offset: float) -> _SoftLanding | None:
    """Peak deceleration ``a`` such that the slip reaches ``eps`` at ``duration_s``; None if the
    profile does not exist for this slip (then the caller falls back to the smoothstep)."""
    t1, tl = rise * duration_s, land * duration_s

    def end_time(a: float) -> float:  # time at which the profile reaches eps
        hold = (s0 + offset) / a - t1 / 2.0 - tl
        return t1 + hold + tl * math.log(a * tl / (eps + offset))

    lo, hi = (s0 + offset) / duration_s, (s0 + offset) / (t1 / 2.0 + tl)  # hold ≥ 0 at hi
    if not (end_time(lo) > duration_s > end_time(hi)):
        return None
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if end_time(mid) > duration_s else (lo, mid)
    a = 0.5 * (lo + hi)
    hold = (s0 + offset) / a - t1 / 2.0 - tl
    if hold < 0.0 or a * tl - offset <= eps:
        return None
    return _SoftLanding(a, t1, hold, tl, offset)


@dataclass(frozen=True)
class InertiaReference:
    """Reference generator of the inertia phase.

    Parameters
    ----------
    initial_slip_rad_s : float
        On-coming clutch slip at the start of the phase (rad/s, > 0 for a power-on upshift).
    initial_output_torque_nm : float
        Output-shaft torque at the start (end of torque phase), N·m.
    duration_s : float
        Desired inertia-phase duration ``T`` (s), default 0.40.
    torque_rise_fraction : float
        ``β``: relative hump of the output-torque reference at mid-phase (default 0.05).
    final_output_torque_nm : float, optional
        ``T_end``: output torque at the end of the phase (the predicted post-lock torque);
        default ``initial_output_torque_nm``.
    profile : {"soft_landing", "smooth_landing", "smoothstep"}
        Slip profile (see module docstring).
    rise_fraction, landing_fraction : float
        ``τ₁/T`` and ``τ_L/T`` of the soft-landing profile.
    landing_offset_rad_s : float
        ``δ``: the landing aims this far below zero slip so the clutch really sticks.
    lockup_slip_rad_s : float
        ``ε``: slip at which the phase ends (10 rpm).
    fall_fraction : float
        ``τ₂/T``: the smooth landing's deceleration fall.
    end_slip_rate_rad_s2 : float
        ``d_end``: slip rate of the smooth landing at ``T`` (rad/s², magnitude).
    final_offset_rad_s, final_start_rad_s : float
        ``δ_f``, ``s_f``: below ``s_f`` (< ``ε``, so a late slip is still pulled through
        ``ε`` at ``d_end``) the smooth landing approaches ``−δ_f`` exponentially, its slope
        continuous at ``s_f`` (``τ_f = (s_f + δ_f)/d_end``), so the clutch sticks at a slip rate
        of only ``δ_f/τ_f`` and the inertia torque that vanishes at the stick, ``J_in |ω̇_s|``,
        is ≈ 1 N·m instead of ``J_in d_end`` ≈ 5.5 N·m (10 % of a 50 N·m light load); ``δ_f = 0``:
        the slip goes on through zero at ``d_end``.
    tail_slip_rad_s : float
        ``h``: the smooth landing's deceleration reaches ``d_end`` already at ``ε + h`` and the
        slip runs the last ``h`` down at that rate (``h/d_end`` seconds before ``T``). A slip
        that leads its reference by up to ``h`` then still meets ``ε`` at ``d_end``; without the
        tail (``h = 0``) the reference's own rate is ≈ 50 / 110 rad/s² 20 / 40 ms before ``T``,
        and a slip 20–40 ms ahead (true ``J_in`` or μ off the calibration) locked at that rate.
    """

    initial_slip_rad_s: float
    initial_output_torque_nm: float
    duration_s: float = 0.40
    torque_rise_fraction: float = 0.05
    final_output_torque_nm: float | None = None
    profile: str = "soft_landing"
    rise_fraction: float = 0.3
    landing_fraction: float = 0.1
    landing_offset_rad_s: float = 0.3
    lockup_slip_rad_s: float = LOCKUP_SLIP_RAD_S
    torque_profile: str = "quintic"
    torque_duration_s: float | None = None
    fall_fraction: float = 0.35
    end_slip_rate_rad_s2: float = 25.0
    tail_slip_rad_s: float = 0.0
    final_offset_rad_s: float = 0.0
    final_start_rad_s: float = 0.5
    _landing: _SoftLanding | _SmoothLanding | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s}")
        if self.profile not in ("soft_landing", "smooth_landing", "smoothstep"):
            raise ValueError(
                f"profile must be 'soft_landing', 'smooth_landing' or 'smoothstep', got {self.profile!r}")
        if self.torque_profile not in ("quintic", "cosine"):
            raise ValueError(f"torque_profile must be 'quintic' or 'cosine', got {self.torque_profile!r}")
        if self.torque_duration_s is not None and not self.torque_duration_s > 0:
            raise ValueError(f"torque_duration_s must be > 0, got {self.torque_duration_s}")
        landing: _SoftLanding | _SmoothLanding | None = None
        if self.profile == "soft_landing" and self.initial_slip_rad_s > self.lockup_slip_rad_s:
            landing = _solve_soft_landing(self.initial_slip_rad_s, self.duration_s, self.lockup_slip_rad_s,
                                          self.rise_fraction, self.landing_fraction, self.landing_offset_rad_s)
        elif self.profile == "smooth_landing" and self.initial_slip_rad_s > self.lockup_slip_rad_s:
            landing = _solve_smooth_landing(self.initial_slip_rad_s, self.duration_s, self.lockup_slip_rad_s,
                                            self.rise_fraction, self.fall_fraction, self.end_slip_rate_rad_s2,
                                            self.tail_slip_rad_s, self.final_offset_rad_s, self.final_start_rad_s)
            if landing is None and self.tail_slip_rad_s > 0.0:  # too little slip or time for a tail
                landing = _solve_smooth_landing(self.initial_slip_rad_s, self.duration_s, self.lockup_slip_rad_s,
                                                self.rise_fraction, self.fall_fraction, self.end_slip_rate_rad_s2,
                                                0.0, self.final_offset_rad_s, self.final_start_rad_s)
        object.__setattr__(self, "_landing", landing)

    @property
    def end_output_torque_nm(self) -> float:
        t_end = self.final_output_torque_nm
        return self.initial_output_torque_nm if t_end is None else t_end

    def _slip(self, tau: float) -> tuple[float, float, float]:
        s0, T = self.initial_slip_rad_s, self.duration_s
        if self._landing is not None:
            return self._landing.sample(s0, tau)
        x = tau / T
        return (s0 * (1.0 - 3.0 * x * x + 2.0 * x**3), s0 / T * (-6.0 * x + 6.0 * x * x),
                s0 / T**2 * (-6.0 + 12.0 * x))

    def _torque(self, tau_s: float) -> tuple[float, float, float]:
        """Output-torque reference and its two derivatives at ``tau_s`` (0 ≤ τ)."""
        T = self.duration_s if self.torque_duration_s is None else self.torque_duration_s
        t0, t1 = self.initial_output_torque_nm, self.end_output_torque_nm
        if tau_s >= T:
            return t1, 0.0, 0.0
        x = tau_s / T
        dt = t1 - t0
        hump = self.torque_rise_fraction * t0
        if self.torque_profile == "cosine":  # lowest peak rate (π/2 Δ/T) with zero rate at both ends
            s5 = 0.5 - 0.5 * math.cos(math.pi * x)
            s5_d = 0.5 * math.pi / T * math.sin(math.pi * x)
            s5_dd = 0.5 * (math.pi / T) ** 2 * math.cos(math.pi * x)
        else:
            s5 = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
            s5_d = 30.0 * x * x * (1.0 - x) ** 2 / T
            s5_dd = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / T**2
        sp = math.sin(math.pi * x)
        to = t0 + dt * s5 + hump * sp * sp
        to_rate = dt * s5_d + hump * math.pi / T * math.sin(2.0 * math.pi * x)
        to_acc = dt * s5_dd + hump * 2.0 * math.pi**2 / T**2 * math.cos(2.0 * math.pi * x)
        return to, to_rate, to_acc

    def sample(self, tau_s: float) -> ReferenceSample:
        """References at ``tau_s`` seconds since the phase started."""
        T = self.duration_s
        s0 = self.initial_slip_rad_s
        if tau_s < 0.0:
            return ReferenceSample(s0, 0.0, 0.0, self.initial_output_torque_nm, 0.0, 0.0)
        torque = self._torque(tau_s)
        if tau_s >= T:  # the landing continues towards −δ; smoothstep ends at rest
            if self._landing is None:
                return ReferenceSample(0.0, 0.0, 0.0, *torque)
            return ReferenceSample(*self._landing.sample(s0, tau_s), *torque)
        return ReferenceSample(*self._slip(tau_s), *torque)

    @property
    def peak_slip_deceleration_rad_s2(self) -> float:
        """Peak slip deceleration of the profile (rad/s²)."""
        if self._landing is not None:
            return self._landing.a
        return 1.5 * self.initial_slip_rad_s / self.duration_s

    @property
    def landing_start_s(self) -> float | None:
        """Time (s since the phase start) at which the slip deceleration starts to fall towards
        its end value: ``τ₁ + τ_B`` of the smooth and soft landings, ``T/2`` of the smoothstep
        (where its deceleration peaks); None without a slip to land."""
        land = self._landing
        if land is not None:
            return land.tau_rise_s + land.tau_hold_s
        if self.initial_slip_rad_s > self.lockup_slip_rad_s:
            return 0.5 * self.duration_s
        return None

    @property
    def rise_end_s(self) -> float | None:
        """Time (s since the phase start) at which the slip deceleration has risen to its peak
        (``τ₁`` of the smooth and soft landings); None for the smoothstep or without a slip."""
        land = self._landing
        return None if land is None else land.tau_rise_s

    @property
    def final_approach_start_s(self) -> float | None:
        """Time (s since the phase start) at which the smooth landing's exponential final
        approach begins (the slip reference at ``s_f``); None without one."""
        land = self._landing
        if not isinstance(land, _SmoothLanding) or not (land.final_offset_rad_s > 0.0 and land.end_rate_rad_s2 > 0.0):
            return None
        s_c = self.initial_slip_rad_s - land.a * land.tau_rise_s / 2.0 - land.a * land.tau_hold_s
        s_e = s_c - land.end_rate_rad_s2 * land.tau_fall_s - (land.a - land.end_rate_rad_s2) * land.tau_fall_s / 2.0
        x_f = land.tau_fall_s + max(0.0, s_e - land.final_start_rad_s) / land.end_rate_rad_s2
        return land.tau_rise_s + land.tau_hold_s + x_f
