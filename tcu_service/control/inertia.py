"""Inertia-phase controller: references + feed-forward + H∞ (or PD) feedback, every 10 ms.

The TCU core calls :meth:`InertiaPhaseControl.start` once when the off-going clutch has released
(end of the torque phase) and :meth:`InertiaPhaseControl.step` every sample until ``done``. It then
converts the input-torque command to a motor request (``T_m = T_in − T_e,actual``) and the clutch
torque to a position with :class:`tcu_service.control.clutchmap.ClutchMap`. Time is an argument.

Feedback convention: ``u = u_ff + K (r − y)``, ``y = (ω_s, T̂_o)``, ``u = (T_in, T_c,on)``;
``K`` is the H∞ controller of the gear pair's design file (``hinf.A … hinf.D``, made by
:func:`tcu_design.design.design_inertia_controller`; negative feedback) or the decentralised PD of
:mod:`tcu_service.control.pd` (gains ``pd.*`` of the same file). The feed-forward uses the file's
``driveline.*`` parameters. Commands are saturated per step to
``T_in ∈ [input_torque_min, input_torque_max]``, ``T_c,on ∈ [0, clutch_capacity]`` with anti-windup.

End of the phase (``done``): slip (signed; it falls from positive values) below
``lockup_slip_rad_s`` (10 rpm) **and** either the slip rate, estimated by a filtered backward
difference, below ``lockup_slip_rate_rad_s2`` in magnitude (150 rad/s² ≈ 33 N·m of inertia torque
at the input, i.e. "slip acceleration ≈ 0") or the reference has ended (``τ ≥ duration``) or the
slip has crossed zero (the real clutch has stuck already); or, after the reference has ended, slip
below 3 × 10 rpm with the slip rate small (the lock-up clamp closes the rest); or a
time-out ``timeout_s`` (0.25 s) after the end of the reference, flagged ``timed_out`` — the core
decides what to do then (e.g. clamp anyway or abort the shift).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from tcu_service.calibration import Calibration
from tcu_service.control.designfile import GearPairDesign, load_design
from tcu_service.control.driveline import DrivelineParams, validate_gear_pair
from tcu_service.control.feedforward import FeedForward
from tcu_service.control.inputside import InputInertiaEstimator, InputSideClutchTorque
from tcu_service.control.pd import DecentralisedPD, PDGains
from tcu_service.control.reference import InertiaReference
from tcu_service.control.runtime import DiscreteController

__all__ = ["LOCKUP_SLIP_RAD_S", "InertiaCommand", "InertiaPhaseControl", "driveline_params"]

LOCKUP_SLIP_RAD_S = 10.0 * 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class InertiaCommand:
    """Output of one inertia-phase step (SI).

    Attributes
    ----------
    input_torque_nm : float
        Total input torque ``T_in = T_e + T_m`` wanted at the transmission input (N·m).
    oncoming_clutch_torque_nm : float
        On-coming clutch torque (N·m, 0 … capacity).
    slip_ref_rad_s : float
        Slip reference (rad/s).
    output_torque_ref_nm : float
        Output-torque reference (N·m).
    done : bool
        Lock-up condition met (or time-out, see ``timed_out``).
    timed_out : bool
        ``done`` because of the time-out, not the lock-up condition.
    input_torque_ff_nm, oncoming_clutch_torque_ff_nm : float
        Feed-forward parts of the two commands (N·m); the feedback part is the command minus
        these (after saturation), the split of the seed's Figs 8–9.
    """

    input_torque_nm: float
    oncoming_clutch_torque_nm: float
    slip_ref_rad_s: float
    output_torque_ref_nm: float
    done: bool
    timed_out: bool = False
    input_torque_ff_nm: float = 0.0
    oncoming_clutch_torque_ff_nm: float = 0.0


def driveline_params(design: GearPairDesign) -> DrivelineParams:
    """The nominal driveline parameters a design was made for (``driveline.*``)."""
    return DrivelineParams(
        **{f: float(design.param(f"driveline.{f}")) for f in ("j_in", "j_t", "j_v", "k_o", "c_o", "i_off", "i_on")},
        from_gear=design.from_gear, to_gear=design.to_gear)


class InertiaPhaseControl:
    """Composite inertia-phase controller for one upshift.

    Parameters
    ----------
    cal : Calibration
    from_gear, to_gear : int
        Upshift ``n → n+1``.
    kind : {"hinf", "pd"}
        Feedback law.
    ff_error : float
        Feed-forward scaled by ``1 − ff_error``.
    ts_s : float
        Sample time (s).
    duration_s : float
        Desired inertia-phase duration (s).
    torque_rise_fraction : float
        Relative output-torque rise of the reference at mid-phase.
    lockup_slip_rad_s, lockup_slip_rate_rad_s2, timeout_s : float
        End-of-phase thresholds (see module docstring).
    torque_profile : {"quintic", "cosine"}
        Shape of the output-torque transition (:class:`InertiaReference`).
    torque_duration_s : float, optional
        Duration of the output-torque transition (default ``duration_s``).
    landing_fraction : float
        ``τ_L/T`` of the soft-landing slip profile (:class:`InertiaReference`).
    profile : str
        Slip-reference profile of :class:`InertiaReference`.
    fall_fraction, end_slip_rate_rad_s2 : float
        Smooth-landing deceleration fall ``τ₂/T`` and terminal slip rate (:class:`InertiaReference`).
    stick_slip_rad_s : float, optional
        If given, the phase ends when the clutch is *measured* stuck (see :meth:`_step_until_stuck`)
        instead of at 10 rpm; ``landing_grace_s`` is how long after the reference the clamp may
        close a residual slip.
    ff_preview_s : float, optional
        The feed-forward uses the references this far ahead (default ``1.5 Ts``: one sample of CAN
        delay plus half the zero-order hold), so it arrives at the driveline in time.
    actuator_preview : bool
        Add each actuator's calibrated first-order lag to its channel's preview (motor
        ``motor_torque_tau_s``, clutch ``clutch_actuator_tau_s``): the inverse of a lag ``1/(τs+1)``
        to first order is a lead of ``τ``, so the clutch feed-forward reaches the clutch when the
        reference wants it rather than ≈ 25 ms later (a model of the actuator, not a fitted time).
    design : GearPairDesign, optional
        The gear pair's design (default: :func:`load_design` of the shipped design file, checked
        against ``cal``; :class:`DesignFileError` if it is missing or stale).
    inertia_estimate : bool
        Estimate ``J_in`` from the measured input side before the landing and use it there
        (:meth:`_landing_inertia_correction`).
    final_offset_rad_s : float
        Exponential final approach below ``ε`` (:class:`InertiaReference`).
    tail_slip_rad_s : float
        Constant-rate tail of the smooth landing (:class:`InertiaReference`).
    input_side_landing_estimated_rad_s2, input_side_ramp_s : float
        ``d₀`` once ``J_in`` is estimated (0 = keep ``input_side_landing_rad_s2``), and the ramp
        (s) over which the input side's weight is brought in from the landing start then.
    input_side_landing_rad_s2 : float
        ``d₀`` of the input-side torque measurement of the landing (:meth:`landing_torque_measurement`);
        0 = off (the torque channel always measures the observer's estimate).
    landing_torque_tau_s, landing_torque_rate_rad_s2 : float
        Time constant (s; 0 = off) and weighting rate of the common-mode landing correction that
        brings the input-side clutch torque to the driver torque before the stick
        (:meth:`_landing_torque_shift`).
    deficit_ramp_s : float
        With ``inertia_estimate``: the feed-forward also takes over the inertia-torque deficit the
        slip loop's integral carried when ``J_in`` was estimated, ramped in over this time (s);
        0 = only its change from then on (:meth:`_landing_inertia_correction`).
    """

    def __init__(self, cal: Calibration, from_gear: int, to_gear: int,
                 kind: Literal["hinf", "pd"] = "hinf", ff_error: float = 0.0, ts_s: float = 0.01,
                 duration_s: float = 0.40, torque_rise_fraction: float = 0.05,
                 lockup_slip_rad_s: float = LOCKUP_SLIP_RAD_S, lockup_slip_rate_rad_s2: float = 150.0,
                 timeout_s: float = 0.25, ff_preview_s: float | None = None,
                 torque_profile: str = "quintic", torque_duration_s: float | None = None,
                 landing_fraction: float = 0.1, profile: str = "soft_landing",
                 actuator_preview: bool = False, fall_fraction: float = 0.35,
                 end_slip_rate_rad_s2: float = 25.0, stick_slip_rad_s: float | None = None,
                 landing_grace_s: float = 0.08, design: GearPairDesign | None = None,
                 input_side_landing_rad_s2: float = 0.0, tail_slip_rad_s: float = 0.0,
                 inertia_estimate: bool = False, input_side_landing_estimated_rad_s2: float = 0.0,
                 input_side_ramp_s: float = 0.04, final_offset_rad_s: float = 0.0,
                 stick_inertia_torque_fraction: float = 0.06, end_slip_rate_min_rad_s2: float = 5.0,
                 landing_torque_tau_s: float = 0.0, landing_torque_rate_rad_s2: float = 30.0,
                 deficit_ramp_s: float = 0.0) -> None:
        validate_gear_pair(from_gear, to_gear)
        if kind not in ("hinf", "pd"):
            raise ValueError(f"kind must be 'hinf' or 'pd', got {kind!r}")
        if not duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {duration_s}")
        self.cal = cal
        self.kind = kind
        self.ts_s = float(ts_s)
        self.duration_s = float(duration_s)
        self.torque_rise_fraction = float(torque_rise_fraction)
        self.torque_profile = torque_profile
        self.landing_fraction = float(landing_fraction)
        self.profile = profile
        self.fall_fraction = float(fall_fraction)
        self.end_slip_rate_rad_s2 = float(end_slip_rate_rad_s2)
        self.torque_duration_s = None if torque_duration_s is None else float(torque_duration_s)
        self.lockup_slip_rad_s = float(lockup_slip_rad_s)
        self.lockup_slip_rate_rad_s2 = float(lockup_slip_rate_rad_s2)
        self.timeout_s = float(timeout_s)
        self.landing_accept_factor = 3.0
        self.stick_slip_rad_s = None if stick_slip_rad_s is None else float(stick_slip_rad_s)
        self.landing_grace_s = float(landing_grace_s)
        self.input_side_landing_rad_s2 = float(input_side_landing_rad_s2)
        self.tail_slip_rad_s = float(tail_slip_rad_s)
        self.inertia_estimate = bool(inertia_estimate)
        self.input_side_landing_estimated_rad_s2 = float(input_side_landing_estimated_rad_s2)
        self.input_side_ramp_s = float(input_side_ramp_s)
        self.final_offset_rad_s = float(final_offset_rad_s)
        self.stick_inertia_torque_fraction = float(stick_inertia_torque_fraction)
        self.end_slip_rate_min_rad_s2 = float(end_slip_rate_min_rad_s2)
        self.landing_torque_tau_s = float(landing_torque_tau_s)
        self.landing_torque_rate_rad_s2 = float(landing_torque_rate_rad_s2)
        self.deficit_ramp_s = float(deficit_ramp_s)
        self._driver_nm: float | None = None
        self._landing_shift_nm = 0.0
        self.ff_preview_s = 1.5 * self.ts_s if ff_preview_s is None else float(ff_preview_s)
        extra = (cal.motor_torque_tau_s, cal.clutch_actuator_tau_s) if actuator_preview else (0.0, 0.0)
        self.ff_preview_motor_s = self.ff_preview_s + extra[0]
        self.ff_preview_clutch_s = self.ff_preview_s + extra[1]
        if design is None:
            design = load_design(from_gear, to_gear, cal, self.ts_s)
        elif (design.from_gear, design.to_gear) != (from_gear, to_gear) or design.ts_s != self.ts_s:
            raise ValueError(f"design {design.label} at Ts = {design.ts_s} s does not fit the "
                             f"{from_gear}->{to_gear} shift at Ts = {self.ts_s} s")
        self.design = design
        self.params = driveline_params(design)
        self.ff = FeedForward(self.params, ff_error)
        if kind == "hinf":
            self.fb: DiscreteController | DecentralisedPD = DiscreteController.from_matrices(
                design.array("hinf.A"), design.array("hinf.B"), design.array("hinf.C"),
                design.array("hinf.D"), self.ts_s, antiwindup_gain=design.array("hinf.antiwindup_L"),
                output_null_space=design.array("hinf.output_null_space"))
        else:
            self.fb = DecentralisedPD(PDGains.from_design(design), self.ts_s)
        self.reference: InertiaReference | None = None
        self.t0 = 0.0
        self.road_load_nm = 0.0
        self._slip_prev = 0.0
        self._t_prev = 0.0
        self._slip_rate = 0.0
        self.input_side = InputSideClutchTorque(self.params.j_in)
        self.inertia_estimator = InputInertiaEstimator(self.params.j_in)
        self._landing_inertia: tuple[float, float] | None = None  # (Ĵ_in, x when it was frozen)
        self._inertia_known_s = math.inf  # τ at which Ĵ_in was frozen
        self._final_checked = False  # the final approach was chosen (on time / late slip)
        self._torque_input_side = math.nan
        self._input_side_weight = 0.0
        self._lower = np.zeros(2)
        self._upper = np.zeros(2)
        self._done = False

    def start(self, t_s: float, slip_rad_s: float, output_torque_nm: float, input_torque_nm: float,
              oncoming_clutch_torque_nm: float, road_load_nm: float = 0.0,
              driver_input_torque_nm: float | None = None,
              reference_output_torque_nm: float | None = None) -> None:
        """Begin the inertia phase (bumpless: the first command equals the given torques).

        Exact when the first :meth:`step` is at the same ``t_s`` with the same measurements (the
        TCU core calls ``start`` then ``step`` in the same cycle); otherwise the bump is the change
        of feed-forward and error over the gap.

        Parameters
        ----------
        t_s : float
            Time now (s).
        slip_rad_s : float
            On-coming clutch slip now (rad/s).
        output_torque_nm : float
            Output-torque estimate now (N·m); the reference starts here.
        input_torque_nm, oncoming_clutch_torque_nm : float
            Torques currently commanded (N·m).
        road_load_nm : float
            Road-load estimate at the wheels (N·m), used by the feed-forward.
        driver_input_torque_nm : float, optional
            Input torque the driver demands after the shift (N·m). If given, the output-torque
            reference ends at the predicted post-lock torque
            (:meth:`DrivelineParams.post_lock_output_torque_nm`) so lock-up brings no torque
            step; otherwise it ends where it started.
        reference_output_torque_nm : float, optional
            Where the output-torque reference starts (default ``output_torque_nm``), e.g. a
            smoothed estimate; the bumpless reset still uses the error against ``output_torque_nm``.
        """
        self.t0 = float(t_s)
        self.road_load_nm = float(road_load_nm)
        final = None if driver_input_torque_nm is None else self.params.post_lock_output_torque_nm(
            driver_input_torque_nm, road_load_nm)
        t_o_ref0 = output_torque_nm if reference_output_torque_nm is None else reference_output_torque_nm
        self.reference = InertiaReference(slip_rad_s, t_o_ref0, self.duration_s,
                                          self.torque_rise_fraction, final_output_torque_nm=final,
                                          lockup_slip_rad_s=self.lockup_slip_rad_s,
                                          torque_profile=self.torque_profile,
                                          torque_duration_s=self.torque_duration_s,
                                          landing_fraction=self.landing_fraction,
                                          profile=self.profile, fall_fraction=self.fall_fraction,
                                          end_slip_rate_rad_s2=self._end_slip_rate(driver_input_torque_nm),
                                          tail_slip_rad_s=self.tail_slip_rad_s,
                                          final_offset_rad_s=self.final_offset_rad_s)
        r = self.reference.sample(0.0)
        uff = self._feedforward(0.0)
        e0 = np.array([r.slip_rad_s - slip_rad_s, r.output_torque_nm - output_torque_nm])
        self.fb.reset(np.array([input_torque_nm, oncoming_clutch_torque_nm]) - uff, e0)
        self._slip_prev = float(slip_rad_s)
        self._t_prev = float(t_s)
        self._slip_rate = 0.0
        self.input_side = InputSideClutchTorque(self.params.j_in)
        self.inertia_estimator = InputInertiaEstimator(self.params.j_in)
        self._landing_inertia = None
        self._inertia_known_s = math.inf
        self._final_checked = False
        self._torque_input_side = math.nan
        self._input_side_weight = 0.0
        self._driver_nm = None if driver_input_torque_nm is None else float(driver_input_torque_nm)
        self._landing_shift_nm = 0.0
        self._done = False

    def _landing_torque_shift(self, tau_s: float, ref, dt_s: float, uff: np.ndarray) -> None:
        """Common-mode correction of both commands in the landing: ``Δ̇ = w (T_d − Q)/τ_q``,
        ``uff += (Δ, Δ)``.

        Why. At the stick the output torque steps from what the clutch carried, ``Q``, to what
        the driver torque sustains, so the lock-up shock is ``≈ |Q − T_d|/T_d``. With a true μ or
        ``J_in`` off the calibration the torque loop had not brought ``Q`` to ``T_d`` when the clutch
        stuck (5–10 % off on high-torque low-gear cars). Raising the input and the clutch torque
        together by ``Δ`` changes the torque the clutch carries by ``Δ`` and the slip
        acceleration not at all (``J_in ω̇_s = T_in − T_c``), so the slip loop and the landing time
        are left alone. Mid-phase ``Q`` is rightly above ``T_d`` (the clutch also decelerates the
        engine), so the weight is ``w = 1/(1 + (ω̇_s,ref/d)²)`` from the landing start on (0
        before it), ``d = landing_torque_rate_rad_s2``: it acts where the slip deceleration has
        fallen towards its terminal rate. ``Q`` is :class:`InputSideClutchTorque` (with ``Ĵ_in``
        once estimated); ``τ_q`` is ``landing_torque_tau_s`` (0 = off; 30 ms overshot on the
        envelope). ``uff`` is modified in place.
        """
        tau_q = self.landing_torque_tau_s
        q = self.input_side.value_nm
        start = self.reference.landing_start_s if self.reference is not None else None
        w = 0.0 if start is None or tau_s < start else 1.0 / (1.0 + (ref.slip_rate_rad_s2 / self.landing_torque_rate_rad_s2) ** 2)
        if tau_q > 0.0 and self._driver_nm is not None and q is not None and w > 0.0 and dt_s > 0.0:
            self._landing_shift_nm += w * (self._driver_nm - q) * dt_s / tau_q
        uff += self._landing_shift_nm

    def _end_slip_rate(self, driver_input_torque_nm: float | None) -> float:
        """Terminal slip rate of the landing, scheduled with the driver torque (input-side landing only).

        When the clutch sticks, the inertia torque of the slip deceleration ``J_in |ω̇_s|`` that it
        was carrying above the input torque vanishes; the output torque then moves by about
        ``i_on J_in |ω̇_s|`` while the input torque returns to the driver's, i.e. a lock-up shock of
        ``J_in |ω̇_s| / T_d``. At a light load the fixed terminal rate is most of the 5 % limit
        (25 rad/s² × 0.22 kg·m² = 5.5 N·m = 11 % of 50 N·m), so the rate is
        ``min(d_end, max(d_min, f · |T_d| / J_in))`` with ``f = stick_inertia_torque_fraction``
        (``d_end`` from 92 N·m up at the calibration's ``J_in``: the nominal point keeps it).
        """
        d = self.end_slip_rate_rad_s2
        f = self.stick_inertia_torque_fraction
        if (f <= 0.0 or driver_input_torque_nm is None or d <= 0.0 or not self.input_side_landing_rad_s2 > 0.0):
            return d
        return min(d, max(self.end_slip_rate_min_rad_s2, f * abs(driver_input_torque_nm) / self.params.j_in))

    def _step_until_stuck(self, u: np.ndarray, r, uff: np.ndarray, tau: float, slip: float) -> InertiaCommand:
        """End of phase by measured slip and slip rate: the slip loop stays closed (the smooth
        landing goes on through zero at its terminal rate) until the clutch is measured stuck —
        ``|ω_s| ≤ stick_slip_rad_s`` at a small rate — or would be before the next command acts
        (``ω_s + ω̇_s · 2 Ts ≤ 0``: one sample of CAN delay and one of hold). The clamp then follows
        a clutch that has just stuck instead of closing the last rpm itself. Once the reference has
        ended by ``landing_grace_s`` a residual slip below 3 × 10 rpm at a small rate is closed by
        the clamp (clutch μ off its calibration); time-out as in :meth:`step`."""
        rate = self._slip_rate
        small = abs(rate) < self.lockup_slip_rate_rad_s2
        assert self.stick_slip_rad_s is not None
        stuck = abs(slip) <= self.stick_slip_rad_s and small
        crossing = slip < self.lockup_slip_rad_s and slip + rate * 2.0 * self.ts_s <= 0.0
        landed = (tau >= self.duration_s + self.landing_grace_s
                  and slip < self.landing_accept_factor * self.lockup_slip_rad_s and small)
        locked = stuck or crossing or landed
        timed_out = (not locked) and tau >= self.duration_s + self.timeout_s
        self._done = locked or timed_out
        return InertiaCommand(float(u[0]), float(u[1]), r.slip_rad_s, r.output_torque_nm,
                              self._done, timed_out, float(uff[0]), float(uff[1]))

    def _feedforward(self, tau_s: float) -> np.ndarray:
        """``(T_in, T_c,on)`` feed-forward, each channel from the reference at its own preview."""
        assert self.reference is not None
        t_in = self.ff.torques(self.reference.sample(tau_s + self.ff_preview_motor_s), self.road_load_nm)[0]
        if self.ff_preview_clutch_s == self.ff_preview_motor_s:
            return np.array(self.ff.torques(self.reference.sample(tau_s + self.ff_preview_motor_s), self.road_load_nm))
        t_c = self.ff.torques(self.reference.sample(tau_s + self.ff_preview_clutch_s), self.road_load_nm)[1]
        return np.array([t_in, t_c])

    def landing_torque_measurement(self, tau_s: float, ref, slip_rad_s: float, observer_nm: float,
                                   input_torque_meas_nm: float | None) -> float:
        """Output torque the torque channel is fed back on: the observer, blended in the landing
        with the output torque the *input side* implies.

        Why. What the driveline carries after lock-up is set by the input torque alone (the
        clutch is then a rigid joint): ``T_o,post = T_L + J_v (i_on T_d − T_L)/J_tot``. It equals
        the output torque just before the clutch sticks — no lock-up shock — when the clutch is
        already carrying ``Q = T_in − J_in ω̇_s = T_d``: the input torque less the inertia
        torque of the slip deceleration, which vanishes at the stick. The observer cannot see
        that with the clutch map and the vehicle model (a true μ or vehicle mass off the
        calibration biases it by up to ±15 % in the landing: ``T̂_o`` follows
        ``J_v,cal ω̇_w + T_L`` in steady state), but the input side can, from the engine and
        motor torques and the measured slip rate, with one uncertain parameter ``J_in`` that
        multiplies only ``ω̇_s`` — small in the landing, large (±25 % of 400 rad/s²) mid-phase.

        So ``y₂ = (1 − w) T̂_o + w T̂_o,Q`` with ``T̂_o,Q = T_L + J_v (i_on Q − T_L)/J_tot`` (the
        same rigid model as the reference's end value, so the torque loop drives ``Q → T_d``
        whatever ``J_v``, ``T_L`` and μ are) and the weight ``w = 1/(1 + (ω̇_s,ref/d₀)²)``
        from the start of the landing (the reference's deceleration fall) on, 0 before it.
        ``Q`` is :class:`tcu_service.control.inputside.InputSideClutchTorque`. Returns the observer estimate when ``input_torque_meas_nm`` is
        None or ``d₀ = 0``.
        """
        d0 = self.input_side_landing_rad_s2
        if input_torque_meas_nm is None or not d0 > 0.0 or self.reference is None:
            self._input_side_weight = 0.0
            return observer_nm
        q = self.input_side.update(self.t0 + tau_s, slip_rad_s, input_torque_meas_nm)
        start = self.reference.landing_start_s
        if self._landing_inertia is not None and self.input_side_landing_estimated_rad_s2 > 0.0:
            start = self._inertia_known_s  # with Ĵ_in, Q is trusted from the end of the rise on
        if q is None or start is None or tau_s < start:
            self._input_side_weight = 0.0
            return observer_nm
        self._torque_input_side = self.params.post_lock_output_torque_nm(q, self.road_load_nm)
        if self._landing_inertia is not None and self.input_side_landing_estimated_rad_s2 > 0.0:
            # with Ĵ_in the error of Q is a few per cent of J_in ω̇_s: trusted from the end of the
            # rise, ramped in over ``input_side_ramp_s`` so the torque loop sees no step
            d0 = self.input_side_landing_estimated_rad_s2
            ramp = self.input_side_ramp_s
            x = (tau_s - start) / ramp if ramp > 0.0 else 1.0
            w0 = 0.5 - 0.5 * math.cos(math.pi * min(1.0, max(0.0, x)))
        else:
            w0 = 1.0
        w = w0 / (1.0 + (ref.slip_rate_rad_s2 / d0) ** 2)
        self._input_side_weight = w
        return (1.0 - w) * observer_nm + w * self._torque_input_side

    def _landing_inertia_correction(self, t_s: float, tau_s: float, uff: np.ndarray, input_speed_rad_s: float | None,
                                    input_torque_nm: float | None, clutch_map_nm: float | None) -> None:
        """Estimate ``J_in`` over the rise; after it, correct the feed-forward's inertia torque by
        the change of its deficit ``D = Ĵ_in ω̇_in,ref − (T_in,ff − T_c,ff)`` since then, and
        measure ``Q`` with ``Ĵ_in``.

        Why. With a true ``J_in`` off the calibration (±25 %) the feed-forward's inertia torque
        ``J_in ω̇_s,ref`` is off by 20–30 N·m through the hold, which the slip loop's integral
        supplies; so it does when the feed-forward itself is off (its inertia torque
        ``T_in,ff − T_c,ff`` short of ``Ĵ_in ω̇_in,ref``). In the landing that need falls with the
        deceleration within ≈ 140 ms, faster than the loop (τ ≈ 0.1 s) unwinds, so a heavy input
        side was still pulled down hard at lock-up (120–190 rad/s²), landed early, and the input
        side's ``Q`` was off by ``δJ ω̇_s`` too. The correction ``D(τ) − D(τ₁)`` is zero when the
        estimate is frozen at the end of the rise (bumpless: the integrator holds the deficit
        then), stays ≈ 0 through the hold and takes the deficit back as the deceleration falls.
        ``Ĵ_in`` is :class:`tcu_service.control.inputside.InputInertiaEstimator` over the rise
        (measured quantities only), frozen at its end ``τ₁``; the correction is zero through
        the hold (constant deceleration) as well; ``uff`` is modified in place.

        With ``deficit_ramp_s`` > 0 the deficit at ``τ₁`` is taken over too, ramped in over that
        time: ``uff += D(τ) − (1 − w) D(τ₁)``, ``w = min(1, (τ − τ₁)/deficit_ramp_s)``. The
        change-only form assumes the integral holds all of ``D(τ₁)`` at ``τ₁`` and gives it back
        as the deceleration falls; but the integral builds only what the slip error has asked
        for by then (a heavy input side, ``J_in`` +15–25 %: ``D(τ₁)`` ≈ −20 … −30 N·m, the slip
        already lagging its reference by a few rad/s), and the difference came back in the
        landing as an input-torque error. With the whole measured deficit in the feed-forward
        the integral keeps only what the estimate misses. Where the motor is at its power limit
        through the hold the change is inert (the saturated command is the same; the anti-windup
        holds the integral back).
        """
        ref = self.reference
        assert ref is not None
        end = ref.rise_end_s
        if end is None:
            return
        if tau_s < end:
            if input_speed_rad_s is not None and input_torque_nm is not None and clutch_map_nm is not None:
                self.inertia_estimator.update(t_s, input_speed_rad_s, input_torque_nm, clutch_map_nm)
            return
        r_m = ref.sample(tau_s + self.ff_preview_motor_s)
        t_in_ff, t_c_ff = self.ff.torques(r_m, self.road_load_nm)
        if self._landing_inertia is None:
            self._landing_inertia = (self.inertia_estimator.estimate_kg_m2, 0.0)
            self._inertia_known_s = tau_s
            self.input_side.j_in = self._landing_inertia[0]
        j_hat = self._landing_inertia[0]
        # the measured inertia torque less the one the feed-forward supplies
        deficit = j_hat * self.ff.input_acceleration_rad_s2(r_m, self.road_load_nm) - (t_in_ff - t_c_ff)
        if self._inertia_known_s == tau_s:
            self._landing_inertia = (j_hat, deficit)
        # the part of the deficit at τ₁ the slip loop's integral had not built up: the whole
        # measured deficit is taken over by the feed-forward, ramped in (w: 0 → 1)
        ramp = self.deficit_ramp_s
        w = 0.0 if ramp <= 0.0 else min(1.0, (tau_s - self._inertia_known_s) / ramp)
        uff[0] += deficit - (1.0 - w) * self._landing_inertia[1]

    @property
    def landing_inertia_kg_m2(self) -> float | None:
        """``Ĵ_in`` used in the landing (None before the landing or without the estimate)."""
        return None if self._landing_inertia is None else self._landing_inertia[0]

    def _choose_final_approach(self, tau_s: float, slip_rad_s: float) -> None:
        """When the reference reaches its exponential final approach, keep it only for a slip that
        is on time (measured below 10 rpm): a late slip is pulled on through zero at ``d_end``
        instead, as the flat exponential would let it creep (30–40 ms longer phases)."""
        ref = self.reference
        if ref is None or self._final_checked:
            return
        start = ref.final_approach_start_s
        if start is None:
            self._final_checked = True
            return
        if tau_s >= start:
            self._final_checked = True
            if slip_rad_s >= self.lockup_slip_rad_s:
                self.reference = replace(ref, final_offset_rad_s=0.0)

    @property
    def slip_rate_rad_s2(self) -> float:
        """Measured slip rate (filtered backward difference, rad/s²) of the last step."""
        return self._slip_rate

    def step(self, t_s: float, slip_rad_s: float, output_torque_est_nm: float,
             input_torque_max_nm: float, input_torque_min_nm: float,
             clutch_capacity_nm: float, input_torque_meas_nm: float | None = None,
             input_speed_rad_s: float | None = None, clutch_map_torque_nm: float | None = None) -> InertiaCommand:
        """One control sample.

        Parameters
        ----------
        t_s : float
            Time now (s).
        slip_rad_s : float
            Measured on-coming clutch slip ``ω_in − i_on ω_o`` (rad/s).
        output_torque_est_nm : float
            Observer output-torque estimate (N·m).
        input_torque_max_nm, input_torque_min_nm : float
            Achievable input-torque range this sample (N·m), e.g. ``T_e ± motor limit``.
        clutch_capacity_nm : float
            Clutch torque upper limit (N·m).
        input_torque_meas_nm : float, optional
            Measured input torque ``T_e + T_m`` (engine and motor actual torques, N·m) for the
            input-side torque measurement of the landing (:meth:`landing_torque_measurement`).
        input_speed_rad_s, clutch_map_torque_nm : float, optional
            Measured engine speed (rad/s) and the calibrated map's torque of both clutches at
            their measured positions (N·m), for the inertia estimate (``inertia_estimate``).

        Returns
        -------
        InertiaCommand
        """
        if self.reference is None:
            raise RuntimeError("InertiaPhaseControl.step() before start()")
        tau = t_s - self.t0
        self._choose_final_approach(tau, slip_rad_s)
        r = self.reference.sample(tau)
        # feed-forward previews the reference by the transport delay + half a hold interval
        uff = self._feedforward(tau)
        dt = t_s - self._t_prev
        if dt > 0:
            raw = (slip_rad_s - self._slip_prev) / dt
            self._slip_rate = 0.5 * self._slip_rate + 0.5 * raw if tau > dt else raw
        self._slip_prev = float(slip_rad_s)
        self._t_prev = float(t_s)
        if self.inertia_estimate:
            self._landing_inertia_correction(t_s, tau, uff, input_speed_rad_s, input_torque_meas_nm,
                                             clutch_map_torque_nm)
        torque_meas = self.landing_torque_measurement(tau, r, slip_rad_s, output_torque_est_nm, input_torque_meas_nm)
        self._landing_torque_shift(tau, r, dt, uff)
        e = np.array([r.slip_rad_s - slip_rad_s, r.output_torque_nm - torque_meas])
        self._lower[0] = input_torque_min_nm
        self._lower[1] = 0.0
        self._upper[0] = input_torque_max_nm
        self._upper[1] = max(0.0, clutch_capacity_nm)
        u = self.fb.step(e, self._lower, self._upper, uff)
        if self.stick_slip_rad_s is not None:
            return self._step_until_stuck(u, r, uff, tau, slip_rad_s)
        locked = slip_rad_s < self.lockup_slip_rad_s and (
            abs(self._slip_rate) < self.lockup_slip_rate_rad_s2 or tau >= self.duration_s
            or slip_rad_s <= 0.0)
        # once the reference has landed, a residual slip of a few rpm that the feedback is still
        # integrating away (clutch μ off its calibration, heat) is closed by the lock-up clamp
        landed = (tau >= self.duration_s and slip_rad_s < self.landing_accept_factor * self.lockup_slip_rad_s
                  and abs(self._slip_rate) < self.lockup_slip_rate_rad_s2)
        locked = locked or landed
        timed_out = (not locked) and tau >= self.duration_s + self.timeout_s
        self._done = locked or timed_out
        return InertiaCommand(float(u[0]), float(u[1]), r.slip_rad_s, r.output_torque_nm,
                              self._done, timed_out, float(uff[0]), float(uff[1]))
