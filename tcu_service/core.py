"""Pure TCU core: ``TcuController.step(inputs, t_s) -> TcuOutputs`` (docs/DESIGN.md §1.2, §3.3, §4.2).

Composes the reaction ladder (:mod:`tcu_service.reactions`), the shift sequencer
(:mod:`tcu_service.sequencer`), the output-torque observer, the inertia-phase controller
(:class:`tcu_service.control.inertia.InertiaPhaseControl`, H∞ or PD) and the calibrated clutch map.
No asyncio, no python-can, no clock: time is the argument. The output guard is *not* part of the
controller (:mod:`tcu_service.guard`); the node applies it to what this returns.

Commands per phase (clutch k drives input shaft k: odd gears on 1, even on 2):

* start-up (inputs never all valid yet): FIXED_GEAR, both clutches open (0 mm), no torque
  intervention, synchronizers held where TSS reports them (``TCU_GearCmd`` = HOLD on both shafts while TSS
  is not valid). The same wait is re-entered when the whole rest bus is lost outside a shift.
* FIXED_GEAR(n): engaged clutch clamped with margin — position for
  ``min(capacity, max(clamp_factor·max(|T_demand|, |T_in|), clamp_floor))`` — other clutch open,
  idle shaft in neutral, no intervention.
* PRESELECT: gear n+1 commanded on the idle shaft, wait for TSS to report it (time-out → abort,
  ``FaultActuator``, not retried until the HCU target changes).
* TORQUE_PHASE (``torque_phase_s``): ratio r = 0→1; on-coming clutch torque ``r·T_o,pre/i_on``,
  input torque raised by the motor so the output torque stays at its pre-shift value (no torque
  hole, see ``_handover_torques``), off-going clutch capacity ``(1 − r)·T_clamp`` (above its load,
  which falls to zero exactly at r = 1);
  then hold until CAS measures the off-going clutch below the kiss point (≤ ``release_settle_s``),
  so the speed change starts together with the inertia-phase references (actuator lag ≈ 25 ms).
  If the engine flares above the off-going shaft first (on-coming clutch short of its share), the
  clutches' μ scale measured in the flare rescales the on-coming clutch's map for the rest of the
  shift and the off-going clutch is released from where it is (``CoreConfig.torque_phase_flare_control``).
* INERTIA_PHASE: ``InertiaPhaseControl.start`` with the torques commanded at the end of the torque
  phase (bumpless), then ``step`` every cycle until ``done``; off-going clutch fully open.
* LOCKUP (``lockup_s``): soft close (on-coming clutch torque raised at ``lockup_soft_rate_nm_s``
  until the measured slip is ≈ 0), then ramped to the clamp position in ``lockup_clamp_s``; input
  torque returned smoothly (cosine blend over ``lockup_blend_s``) to the driver demand plus the
  motor's active damping of the shuffle ``−K (ω_o − ω_w)`` from CAN speeds (faded out at the end),
  then intervention off; off-going shaft to neutral.

Motor request = requested input torque − actual engine torque (the guard clips it to the MCU limit
and slew-limits it). Only power-on upshifts n → n+1 (n = 1..5) are built; anything else sets
``ShiftRefused`` while it is requested.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from tcu_service.calibration import GEAR_COUNT, NOMINAL, Calibration
from tcu_service.control.clutchmap import ClutchMap
from tcu_service.control.designfile import load_designs
from tcu_service.control.flare import FlareConfig, FlareDetector
from tcu_service.control.inertia import LOCKUP_SLIP_RAD_S, InertiaPhaseControl
from tcu_service.control.inputside import InputSideClutchTorque
from tcu_service.control.observer import OutputTorqueObserver
from tcu_service.reactions import ReactionLadder, Reactions
from tcu_service.sequencer import SequencerTiming, ShiftPlan, ShiftSequencer
from tcu_service.types import ControllerMode, ShiftPhase, TcuInputs, TcuOutputs


@dataclass(frozen=True)
class CoreConfig:
    """Tuning of the core outside the inertia-phase controller."""

    ts_s: float = 0.01
    clamp_factor: float = 1.5  # engaged clutch: capacity ≥ 1.5 × required torque
    clamp_floor_nm: float = 60.0
    torque_phase_assist: float = 1.0  # cap of the motor's torque-phase assist, × driver demand
    min_shift_torque_nm: float = 10.0  # power-on upshifts only
    default_inertia_time_s: float = 0.40
    # No time lead: the slip reference lasts the HCU's inertia-phase target. (A calibrated 30 ms lead
    # used to shorten it, fitted on upshift_1_2 / upshift_2_3; it made 3→4 … 5→6 0.355–0.373 s
    # and a 30 % weak feed-forward 0.33 s.) What it stood for is now modelled: each feed-forward
    # channel previews its actuator's lag (``inertia_actuator_preview``), the inertia phase starts
    # when the off-going clutch is measured slipping (``start_inertia_on_measured_slip``) and the
    # slip reference lands smoothly at a terminal rate (``inertia_slip_profile``).
    inertia_time_lead_s: float = 0.0
    # Output-torque reference of the inertia phase (reference shaping for jerk): no mid-phase hump
    # (β = 0; the paper's 5 % hump raised the peak jerk 5.6 → 6.1 m/s³ on upshift_1_2), a cosine
    # transition (peak rate π/2·ΔT/T, the lowest of the zero-end-rate shapes; quintic: 1.875·ΔT/T)
    # spanning the whole *measured* inertia-phase target (not the shortened slip reference), since
    # vehicle jerk is proportional to the output-torque rate.
    inertia_torque_rise_fraction: float = 0.0
    inertia_torque_profile: str = "cosine"
    inertia_landing_fraction: float = 0.1  # τ_L/T of the soft-landing slip profile
    # smooth landing (continuous slip acceleration, see control/reference.py): with the exponential
    # "soft_landing" a 30 % FF error landed 30–70 ms early with 100–220 rad/s² at lock-up
    inertia_slip_profile: str = "smooth_landing"
    inertia_actuator_preview: bool = True
    inertia_fall_fraction: float = 0.35
    inertia_end_slip_rate_rad_s2: float = 25.0
    # the last part of the slip is run down at that terminal rate (InertiaReference.tail_slip_rad_s)
    inertia_tail_slip_rad_s: float = 0.5
    # below ≈ 5 rpm the slip reference approaches −δ exponentially (InertiaReference.final_offset_rad_s)
    inertia_final_offset_rad_s: float = 0.1
    # J_in estimated from the measured input side before the landing and used in it
    # (InertiaPhaseControl._landing_inertia_correction)
    inertia_estimate: bool = True
    # ... and the feed-forward takes over the whole inertia-torque deficit it measures, ramped in
    # over this time, not only its change from the end of the rise (InertiaPhaseControl
    # deficit_ramp_s; 0 = off). Envelope, 1000 cases: lock-up slip acceleration 98.9 → 99.8 %,
    # lock-up shock 96.0 → 96.7 %, every limit 88.2 → 89.1 %
    inertia_deficit_ramp_s: float = 0.05
    # with that estimate the input side's Q is good to a few per cent at any deceleration, so the
    # landing trusts it from its start (weight ramped in over 40 ms, d0 = 500 rad/s²)
    inertia_input_side_landing_estimated_rad_s2: float = 500.0
    # In the landing the torque channel is fed back on the output torque the input side implies
    # (engine + motor torque less the slip's inertia torque), blended in as the slip deceleration
    # falls below this (InertiaPhaseControl.landing_torque_measurement); 0 = the observer only
    inertia_input_side_landing_rad_s2: float = 60.0
    # In the landing both commands are shifted together towards Q = T_d with this time constant,
    # weighted 1/(1 + (ω̇_s,ref/d)²) with d the rate below (InertiaPhaseControl._landing_torque_shift);
    # 0 = off. Envelope, first 200 cases: lock-up shock yield 93.5 % (off) → 96.5 % (50 ms);
    # 30 ms overshot (95.0 %, 1→2 85 %)
    inertia_landing_torque_tau_s: float = 0.05
    inertia_landing_torque_rate_rad_s2: float = 30.0
    # End of the inertia phase by measured slip and slip rate (the clutch measured stuck, ≈ 1 rpm,
    # or about to be), not at 10 rpm; None = the 10 rpm rule with the soft lock-up below. (3 rpm
    # left the soft close below to force the last slip shut, J_in·|ω̇_s| ≈ 5 N·m of step at the stick.)
    inertia_stick_slip_rad_s: float | None = 0.1
    # Off-going clutch capacity floor during the handover, × its quasi-static load T_in − T_c,on.
    # 0 = off: the ramp alone. In a power-on upshift the accelerating engine's inertia torque
    # (J_in ω̇_in ≈ 28 N·m on upshift_1_2) relieves the off-going clutch, whose real load falls to 0 at
    # r = 1; holding 1.2 × the quasi-static load kept it stuck into the speed change (bench: torque
    # RMS error 31 → 114 N·m, peak jerk 6.1 → 7.0 m/s³), so it is off by default.
    handover_hold_margin: float = 0.0
    # The clutch actuators answer ≈ 30 ms after a command (CAN cycle + position lag), the motor
    # ≈ 10 ms: the on-coming clutch ramp of the torque phase runs this much *ahead* of the motor's
    # assist ramp so both torques arrive together. Otherwise the motor's surplus leaves through the
    # still-stuck off-going clutch at the larger ratio: T_o rose ≈ 130 N·m above T_pre (1→2) and fell
    # back at the release (peak jerk 4.6 → 3.0 m/s³ nominal, 5.6 → 3.2 m/s³ with mass −20 %).
    # Bench: 0.02 s; 0.015 s: torque RMS error 51 N·m (late release), 0.025–0.03 s: H∞ ff0.3
    # second-half torque error 5.1–5.6 % (> 5 %). A sensitive calibration (see docs/RESULTS.md).
    torque_phase_clutch_lead_s: float = 0.02
    # Flare control of the torque phase. The ramps run open loop on the calibrated clutch map, so
    # with a true μ below the calibration the on-coming clutch carries less than its share and the
    # off-going one lets go before the handover is complete: the engine flares above the off-going
    # shaft (ω_in − ω_off > 0 on CAN) and, when the inertia phase then opened the off-going clutch,
    # the output torque fell by i_off·T_off within ≈ 30 ms (1→2 at 164 N·m, μ 0.243: 2068 → 1204 N·m,
    # peak jerk 36 m/s³). While the engine flares both clutches slip, so the input side measures
    # their true torque: ``T_in − J_in ω̇_in = k (T_map,on + T_map,off)`` (engine + motor actual
    # torque, engine speed, the map at the measured positions) gives the clutches' μ scale ``k``
    # (least squares over the flare samples, bounded to ``FlareConfig.mu_bounds``). The
    # on-coming command is divided by ``k`` from then on, to the end of the shift (the inertia
    # phase's commands stay in N·m of true torque; the position is for ``T/k``), the inertia phase
    # starts on a flare only above ``torque_phase_flare_max_rad_s`` (the engine pulled *below* the
    # off-going shaft starts it beyond ``locked_slip_rad_s`` plus one shaft-speed increment per
    # cycle, what a skew of a cycle reads), and the off-going clutch is
    # released from its measured position over ``torque_phase_flare_release_s`` while the engine
    # still flares above its shaft (it then still pushes the output; open at once when it does not).
    # The flare is detected on frames of one instant only and confirmed over consecutive cycles
    # (``tcu_service.control.flare``): in real time the latest engine and shaft-speed frames can be
    # a cycle apart, which reads as a 1.4 rad/s flare of an accelerating first-gear car.
    torque_phase_flare_control: bool = True
    torque_phase_flare: FlareConfig = FlareConfig()
    torque_phase_flare_max_rad_s: float = 5.0
    torque_phase_flare_release_s: float = 0.03
    min_inertia_reference_s: float = 0.15
    slip_compensation_blend_s: float = 0.10
    reference_anchor_samples: int = 4  # output-torque reference starts at the mean of this many estimates
    locked_slip_rad_s: float = 1.5  # |ω_in − ω_shaft| below this: that clutch is taken as stuck
    start_inertia_on_measured_slip: bool = True  # see the torque phase in ``TcuController.step``
    observer_measured_clutch: bool = True  # observer input: map(measured position), not the command
    # Soft lock-up: the TCU declares lock-up at a few rpm of (measured, one cycle old) slip; clamping
    # then at once closes that slip in ≈ 20 ms (≈ 100 rad/s² at the 10 rpm mark). Instead the
    # on-coming clutch torque first rises from its inertia-phase value at this rate until the
    # measured slip is below ``lockup_soft_slip_rad_s`` (at most ``lockup_soft_max_s``), and only
    # then is ramped to the clamp position. The end slope of the slip is ≈ √(2 ω_s ṫ/J_in), and the
    # clutch torque above Q at the stick ≈ √(2 ω_s J_in ṫ): 50 N·m/s from 1 rpm is ≈ 1 N·m (150 N·m/s
    # from 3 rpm was ≈ 3.5 N·m). A residual slip above 10 rpm is closed proportionally faster.
    # 0 = off (clamp ramp from the start of LOCKUP).
    lockup_soft_rate_nm_s: float = 50.0
    lockup_soft_slip_rad_s: float = 0.1
    lockup_soft_max_s: float = 0.12
    # Active damping of the driveline shuffle after lock-up ("anti-jerk"): during LOCKUP the motor
    # adds ``−K (ω_o − ω_w)``, the twist rate of the drive shafts measured on CAN (output-shaft speed
    # = on-coming input-shaft speed / i_on from TSS, wheel speed from ABS). ``K`` is chosen so the
    # rigid-mass two-inertia shuffle mode gets this damping ratio in total (0 = off); the nominal
    # mode has ζ ≈ 0.15 from the shaft damping alone.
    # When the on-coming clutch is measured stuck, the inertia torque J_in·|ω̇_s| the input torque
    # was short of the clutch torque (to decelerate the engine at the reference's terminal slip
    # rate) is no longer needed: the engine now turns with the output. Left in the blend, it is a
    # dip of J_in·d_end / T_in in the output torque (≈ 5.5 % at 100 N·m, 25 rad/s²) for the length of
    # the blend; the motor returns it in one step at the stick instead (no output-torque step: it
    # replaces the vanished inertia torque).
    lockup_inertia_step: bool = True
    # ... measured instead: at the stick the input torque returns to the input-side clutch torque
    # Q = T_in − J_in ω̇_s of the last slipping sample (tcu_service.control.inputside), whatever the
    # slip rate was. The nominal J_in·d_end left the input torque 10–20 N·m short at the stick when
    # the slip landed faster than the reference (true μ or J_in off the calibration): a dip of
    # 10–20 % of a light-load output torque.
    lockup_inertia_measured: bool = True
    # ... and already when the clutch is predicted to stick before the next cycle
    lockup_return_on_predicted_stick: bool = True
    active_damping_ratio: float = 0.6
    active_damping_fade_s: float = 0.10  # gain faded out (cosine) over the last part of LOCKUP
    active_damping_max_nm: float = 30.0  # |damping torque| cap at the motor
    # Physical bound of the output-torque estimate: no clutch and no power source can put more
    # than ``i_k · max(clutch capacity at the highest μ, T_e,max + T_m,max)`` into the output shaft
    # of gear k; the drive-shaft spring can overshoot a step by at most ≈ 2× (undamped), so an
    # estimate beyond this margin × that torque is an observer fault (FaultPlausibility, the
    # observer is re-initialised at the quasi-static torque), never an input to the controller.
    observer_bound_margin: float = 2.0
    observer_bound_mu_ratio: float = 0.40 / 0.30  # highest μ of a hot/new clutch over the calibration


def _smooth(x: float) -> float:
    """Cosine blend 0 → 1 with zero slope at both ends."""
    x = min(1.0, max(0.0, x))
    return 0.5 - 0.5 * math.cos(math.pi * x)


class TcuController:
    """The TCU's pure control core.

    Parameters
    ----------
    cal : Calibration
        The TCU's calibration (nominal, never the plant's truth).
    kind : {"hinf", "pd"}
        Inertia-phase feedback law.
    ff_error : float
        Feed-forward error (feed-forward scaled by ``1 − ff_error``).
    config, timing : optional tuning.
    ladder : ReactionLadder, optional
        The reaction ladder; the node reports bus events to it (``controller.ladder``).
    """

    def __init__(self, cal: Calibration = NOMINAL, kind: str = "hinf", ff_error: float = 0.0, *,
                 config: CoreConfig | None = None, timing: SequencerTiming | None = None,
                 ladder: ReactionLadder | None = None) -> None:
        self.cal = cal
        self.mode = ControllerMode.from_kind(kind)
        self.ff_error = float(ff_error)
        if not 0.0 <= self.ff_error < 1.0:
            raise ValueError(f"ff_error must be in [0, 1), got {ff_error}")
        self.config = config or CoreConfig()
        self.ladder = ladder or ReactionLadder(cal)
        self.seq = ShiftSequencer(timing)
        self.clutch_map = ClutchMap(cal.clutch)
        ts = self.config.ts_s
        # the offline design of every upshift (controller, PD gains, observer modes, feed-forward
        # parameters), loaded and checked against the calibration now, not when a shift starts
        self.designs = load_designs(cal, ts)
        # one observer per gear pair (its J_t), every mode loaded, so no cycle pays for it
        self._observers = {g: OutputTorqueObserver.from_design(d) for g, d in self.designs.items()}
        self.ipc: InertiaPhaseControl | None = None
        self._obs_pair: int | None = None
        self._torque_est = 0.0
        # output_torque_bound_nm per pair, for (cal, config, clutch map, its calibration)
        self._bound_memo: tuple[object, object, object, object, dict[int, float]] | None = None
        self._gear_table: tuple[object, dict[int, tuple[int, float]]] = (None, {})  # see _gear
        self._last_position: tuple[object, object, float, float, float] = (None, None, math.nan, math.nan, 0.0)
        self._clock = 0.0  # shift clock: stops while a shift holds on invalid inputs
        self._t_prev: float | None = None
        # commands of the previous cycle (the observer needs the torque applied over the interval)
        self._cmd_input_torque = 0.0
        self._cmd_clutch = {1: 0.0, 2: 0.0}
        self._clamp_at_handover = 0.0
        self._output_torque_pre = 0.0  # output-torque estimate when the torque phase starts
        self._lockup_from_torque = 0.0
        self._lockup_from_mm = 0.0
        self._lockup_from_clutch_nm = 0.0
        self._lockup_inertia_nm = 0.0
        self._lockup_q: InputSideClutchTorque | None = None  # input-side clutch torque in the soft close
        self._lockup_soft_end_s: float | None = None  # elapsed LOCKUP time when the soft close ended
        self._lockup_soft_rate_nm_s = self.config.lockup_soft_rate_nm_s
        self._slip_ref = 0.0
        self._torque_ref = 0.0
        self._last: TcuOutputs | None = None
        self._was_started = False
        self._damping_gain: dict[int, float] = {}
        self._torque_est_hist: list[float] = []  # torque-phase estimates (reference anchor)
        # torque-phase flare (same-instant samples, confirmed) and the μ scale it measures
        self._flare = FlareDetector(self.config.torque_phase_flare, self.cal.input_inertia_kg_m2)
        self._off_hold_mm: float | None = None  # off-going release after a flare: from here
        self._observer_fault = False  # this cycle's estimate was outside the physical bound
        self.observer_fault_count = 0

    # ------------------------------------------------------------------ helpers
    def clamp_torque_nm(self, inputs: TcuInputs) -> float:
        """Torque the engaged clutch is clamped for: margin × required, floored, ≤ capacity."""
        c = self.config
        need = max(abs(inputs.driver_torque_nm), abs(inputs.input_torque_nm))
        return min(self.clutch_map.capacity_nm, max(c.clamp_factor * need, c.clamp_floor_nm))

    def _handover_torques(self, inputs: TcuInputs, from_gear: int, to_gear: int, ratio: float) -> tuple[float, float]:
        """Torque-phase ramps ``(T_in, T_c,on)`` at handover ratio ``r``, keeping ``T_o`` constant.

        While the off-going clutch is stuck, ``T_o = i_off (T_in − T_c,on − J_in ω̇_in) + i_on T_c,on``.
        With the on-coming clutch ramped to ``T_c,on = r·T_o,pre / i_on`` (so the output torque is
        unchanged when the off-going clutch lets go) the motor must raise the input torque to
        ``T_in = T_d + r·(T_o,pre / i_on)(1 − i_on / i_off)`` — the off-going clutch torque then falls
        to zero exactly at ``r = 1`` and the engine keeps its acceleration: no torque hole, no step.
        (Ramping the assist on the clutch torque *measured* by CAS instead was tried: the assist then
        lags the release and the output torque dips by ≈ 120 N·m at release — peak jerk 7.9 vs 5.2.)
        The assist is capped at ``torque_phase_assist × |T_d|``.
        """
        t_d = inputs.driver_torque_nm
        i_off, i_on = self.cal.overall_ratio(from_gear), self.cal.overall_ratio(to_gear)
        t_on_end = self._output_torque_pre / i_on if self._output_torque_pre > 0.0 else t_d
        assist = min(t_on_end * (1.0 - i_on / i_off), self.config.torque_phase_assist * abs(t_d))
        t_in = t_d + ratio * assist
        # the on-coming clutch never carries more than is put in: T_c,on > T_in would already pull
        # the engine down (start the speed change) against the still-stuck off-going clutch
        return t_in, ratio * min(t_on_end, t_in)

    def _flare_update(self, inputs: TcuInputs, off_shaft: int) -> None:
        """One cycle of the torque-phase flare detection and fit (``CoreConfig.torque_phase_flare``)."""
        if not (inputs.engine_validity.valid and inputs.shafts_validity.valid):
            return
        w_off = inputs.shaft_speed_rad_s(off_shaft)
        # the map torque only for a sample that can be a flare sample (it is this snapshot's slip)
        flaring = inputs.input_speed_rad_s - w_off > self._flare.config.deadband_rad_s
        measured = flaring and inputs.clutch_validity.valid and inputs.motor_validity.valid
        self._flare.update(self._clock, inputs.input_speed_rad_s, inputs.engine_rx_s, w_off, inputs.shafts_rx_s,
                           inputs.input_torque_nm, self._clutch_torque_on_input(inputs) if measured else None)

    def _sticks_before_next_cycle(self, slip_rad_s: float) -> bool:
        """The measured slip and its rate (input-side tracker) reach zero before the next cycle's
        command acts: the input torque then returns to ``Q`` now, so that it arrives with the stick
        (waiting for the clutch to be *measured* stuck returned it 10–20 ms late, a dip of up to
        10 % of a light-load output torque)."""
        q = self._lockup_q
        if not self.config.lockup_return_on_predicted_stick or q is None or q.slip_rate_rad_s2 is None:
            return False
        return slip_rad_s > 0.0 and slip_rad_s + q.slip_rate_rad_s2 * self.config.ts_s <= 0.0

    def _lockup_return_torque(self, inputs: TcuInputs, clock: float, slip_rad_s: float, stuck: bool) -> None:
        """Input torque the blend of LOCKUP starts from once the clutch is measured stuck.

        With ``lockup_inertia_measured`` this is the input-side clutch torque ``Q`` of the last
        sample in which the clutch still slipped (:mod:`tcu_service.control.inputside`): the
        input torque that keeps the clutch torque, hence the output torque, continuous through
        the stick whatever the slip rate was. Otherwise the commanded input torque plus the
        inertia torque of the reference's terminal slip rate (``lockup_inertia_step``)."""
        q = self._lockup_q
        measured = inputs.engine_validity.valid and inputs.motor_validity.valid
        if q is not None and measured and not stuck:
            q.update(clock, slip_rad_s, inputs.input_torque_nm)
            return
        if stuck and q is not None and q.value_nm is not None:
            self._lockup_from_torque = q.value_nm
        else:
            self._lockup_from_torque += self._lockup_inertia_nm
        self._lockup_q = None

    def active_damping_gain(self, gear: int) -> float:
        """Motor damping gain ``K`` (N·m per rad/s of ``ω_o − ω_w``) in ``gear`` (calibration only).

        Locked driveline as two inertias at the output shaft, ``J₁ = J_in i² + J_t`` (power source and
        shafts) and ``J_v``, coupled by ``k_o, c_o``. A motor torque ``T_m = −K ż`` (``z`` the twist)
        acts on ``J₁`` only, so the twist obeys ``z̈ + (c_o/J_eq + i K/J₁) ż + (k_o/J_eq) z = 0`` with
        ``J_eq = J₁J_v/(J₁+J_v)``: ``ζ = (c_o + i K J_eq/J₁) / (2 √(k_o J_eq))``.
        """
        zeta = self.config.active_damping_ratio
        if zeta <= 0.0 or gear == 0:
            return 0.0
        cal = self.cal
        i = cal.overall_ratio(gear)
        j1 = cal.input_inertia_kg_m2 * i * i + cal.shaft_inertia_kg_m2 * i * i
        jv = cal.vehicle_inertia_kg_m2
        j_eq = j1 * jv / (j1 + jv)
        c_need = 2.0 * zeta * math.sqrt(cal.shaft_stiffness_nm_rad * j_eq) - cal.shaft_damping_nm_s_rad
        return max(0.0, c_need * j1 / (j_eq * i))

    def _active_damping(self, inputs: TcuInputs, gear: int, elapsed_s: float, duration_s: float) -> float:
        """Damping torque to add to the input-torque request during LOCKUP (0 if signals invalid)."""
        k = self._damping_gain.get(gear)
        if k is None:
            k = self._damping_gain[gear] = self.active_damping_gain(gear)
        if k == 0.0 or not (inputs.wheels_validity.valid and inputs.shafts_validity.valid):
            return 0.0
        twist_rate = self._output_speed(inputs, gear) - inputs.wheel_speed_rad_s
        fade_s = self.config.active_damping_fade_s
        w = 1.0 - _smooth((elapsed_s - (duration_s - fade_s)) / fade_s) if fade_s > 0 else 1.0
        cap = self.config.active_damping_max_nm
        return w * min(cap, max(-cap, -k * twist_rate))

    def _position(self, torque_nm: float) -> float:
        """Actuator position for a clutch torque (plain map; the inertia phase divides the torque
        by the calibrated μ(slip) factor itself, faded in after the handover).

        The map is a pure function of the torque: the last torque's position is kept and given
        again for an equal torque of the same map (a clamp torque often repeats cycle to cycle)."""
        cmap = self.clutch_map
        last = self._last_position
        if (last[3] == torque_nm and last[0] is cmap and last[1] is cmap.cal
                and last[2] == cmap.below_kiss_mm):
            return last[4]
        pos = cmap.position_mm(torque_nm)
        self._last_position = (cmap, cmap.cal, cmap.below_kiss_mm, torque_nm, pos)
        return pos

    @staticmethod
    def _clutch_slip(inputs: TcuInputs, clutch: int) -> float:
        """Measured slip of clutch ``clutch`` (drives shaft ``clutch``): ``ω_in − ω_shaft``."""
        return inputs.input_speed_rad_s - inputs.shaft_speed_rad_s(clutch)

    def _motor_limit(self, inputs: TcuInputs) -> float:
        return max(0.0, min(inputs.motor_torque_limit_nm, self.cal.motor_torque_max_nm))

    @staticmethod
    def _detect_gear(inputs: TcuInputs) -> int:
        """Gear carrying the torque at start-up: the engaged gear whose shaft turns with the input."""
        engaged = [s for s in (1, 2) if inputs.shaft_gear(s) != 0]
        if not engaged:
            return 0
        best = min(engaged, key=lambda s: (abs(inputs.input_speed_rad_s - inputs.shaft_speed_rad_s(s)),
                                            -inputs.clutch_position_mm(s)))
        return inputs.shaft_gear(best)

    def _gear(self, gear: int) -> tuple[int, float]:
        """``(Calibration.shaft_of_gear(gear), cal.overall_ratio(gear))``, looked up once per
        calibration object (an unknown gear raises as those do)."""
        table = self._gear_table
        if table[0] is not self.cal:
            cal = self.cal
            table = self._gear_table = (cal, {g: (Calibration.shaft_of_gear(g), cal.overall_ratio(g))
                                              for g in range(1, GEAR_COUNT + 1)})
        entry = table[1].get(gear)
        if entry is None:
            return Calibration.shaft_of_gear(gear), self.cal.overall_ratio(gear)
        return entry

    def _slip(self, inputs: TcuInputs, gear: int) -> float:
        if gear == 0:
            return 0.0
        shaft = self._gear(gear)[0]
        return inputs.engine_speed_rad_s - (inputs.shaft1_speed_rad_s if shaft == 1 else inputs.shaft2_speed_rad_s)

    def _output_speed(self, inputs: TcuInputs, gear: int) -> float:
        shaft, ratio = self._gear(gear)
        return (inputs.shaft1_speed_rad_s if shaft == 1 else inputs.shaft2_speed_rad_s) / ratio

    def _clutch_torque(self, inputs: TcuInputs, clutch: int) -> float:
        """Slipping clutch torque for the observer: the calibrated map at the *measured* position
        when CAS is valid (the actuator lags its command by ≈ 25 ms), else the last command."""
        if self.config.observer_measured_clutch and inputs.clutch_validity.valid:
            return self.clutch_map.slipping_torque_nm(inputs.clutch_position_mm(clutch),
                                                      self._clutch_slip(inputs, clutch))
        return self._cmd_clutch[clutch]

    def _clutch_torque_on_input(self, inputs: TcuInputs) -> float:
        """Torque both slipping clutches take from the input side (N·m): the calibrated map at the
        measured positions, each with the sign of its measured slip (the off-going clutch can slip
        backwards for a moment after its release, when the engine flares before the speed change)."""
        total = 0.0
        for k in (1, 2):
            slip = self._clutch_slip(inputs, k)
            total += math.copysign(self._clutch_torque(inputs, k), slip) if slip != 0.0 else 0.0
        return total

    def _observe(self, inputs: TcuInputs) -> float:
        """Run the output-torque observer for this cycle (held while its inputs are invalid)."""
        seq = self.seq
        gear = seq.current_gear
        if gear == 0 or not (inputs.wheels_validity.valid and inputs.shafts_validity.valid
                             and inputs.engine_validity.valid and inputs.motor_validity.valid):
            return self._torque_est
        plan = seq.plan
        pair = plan.from_gear if plan is not None else min(gear, GEAR_COUNT - 1)
        obs = self._observers[pair]
        w_w = inputs.wheel_speed_rad_s
        road_load = self.cal.road_load_torque_nm(w_w)
        t_in = inputs.engine_torque_nm + inputs.motor_torque_nm  # (inputs.input_torque_nm)
        phase = seq.phase
        in_shift = phase is ShiftPhase.TORQUE_PHASE or phase is ShiftPhase.INERTIA_PHASE
        if in_shift and plan is not None:
            i_off, i_on = self.cal.overall_ratio(plan.from_gear), self.cal.overall_ratio(plan.to_gear)
            t_on = self._clutch_torque(inputs, plan.on_shaft)
            off_slip = inputs.input_speed_rad_s - inputs.shaft_speed_rad_s(plan.off_shaft)
            if seq.phase is ShiftPhase.TORQUE_PHASE and abs(off_slip) < self.config.locked_slip_rad_s:
                # off-going clutch still stuck: the input inertia moves with the output shaft
                w_o = self._output_speed(inputs, plan.from_gear)
                tau, locked = i_off * (t_in - t_on) + i_on * t_on, plan.from_gear
            else:  # both clutches slip (release, inertia phase): torques from the measured positions
                w_o = self._output_speed(inputs, plan.to_gear)
                tau, locked = i_off * self._clutch_torque(inputs, plan.off_shaft) + i_on * t_on, None
        else:
            shaft, ratio = self._gear(gear)
            w_o = (inputs.shaft1_speed_rad_s if shaft == 1 else inputs.shaft2_speed_rad_s) / ratio
            tau, locked = ratio * t_in, gear
        if pair != self._obs_pair:
            guess = self._torque_est if self._obs_pair is not None else tau
            obs.reset(w_o, w_w, guess)
            self._obs_pair = pair
        # the wheel-side correction that the inertia phase freezes is learnt in steady locked
        # driving only, not from the torque phase (τ there comes from the clutch map)
        est = obs.update(w_o, w_w, tau, road_load, locked, not in_shift)
        bound = self.output_torque_bound_nm(pair)
        self._observer_fault = not (math.isfinite(est) and abs(est) <= bound)
        if self._observer_fault:
            self.observer_fault_count += 1
            est = min(bound, max(-bound, tau if math.isfinite(tau) else 0.0))
            obs.reset(w_o, w_w, est)
        self._torque_est = est
        return self._torque_est

    def output_torque_bound_nm(self, pair: int) -> float:
        """Largest output-shaft torque (N·m, magnitude) the estimate may show in the gear pair
        ``pair → pair+1`` (or fixed gear ``pair``): see ``CoreConfig.observer_bound_margin``."""
        cal, c, cmap = self.cal, self.config, self.clutch_map
        memo = self._bound_memo  # per pair, for this cal / config / clutch map
        if memo is None or memo[0] is not cal or memo[1] is not c or memo[2] is not cmap or memo[3] is not cmap.cal:
            memo = self._bound_memo = (cal, c, cmap, cmap.cal, {})
        bound = memo[4].get(pair)
        if bound is None:
            source = max(cmap.capacity_nm * c.observer_bound_mu_ratio,
                         cal.engine_torque_max_nm + cal.motor_torque_max_nm)
            gears = [g for g in (pair, pair + 1) if 1 <= g <= GEAR_COUNT]
            bound = memo[4][pair] = c.observer_bound_margin * source * max(cal.overall_ratio(g) for g in gears)
        return bound

    # ------------------------------------------------------------------ outputs
    def _outputs(self, inputs: TcuInputs, r: Reactions, *, clutch: dict[int, float], positions: dict[int, float],
                 gears: dict[int, int], input_torque: float | None, refused: bool = False,
                 actuator: bool = False, slip_gear: int = 0) -> TcuOutputs:
        """Assemble ``TcuOutputs``; ``input_torque`` None = no torque intervention."""
        active = input_torque is not None
        if input_torque is not None:
            motor = input_torque - inputs.engine_torque_nm
            self._cmd_input_torque = input_torque
        else:
            motor = inputs.motor_torque_nm  # tracked, so the next intervention starts bumpless
            self._cmd_input_torque = inputs.input_torque_nm
        self._cmd_clutch = dict(clutch)
        faults = r.faults
        if self._observer_fault:
            faults = replace(faults, plausibility=True)
        if refused or actuator:
            faults = replace(faults, shift_refused=faults.shift_refused or refused,
                             actuator=faults.actuator or actuator)
        out = TcuOutputs(
            phase=self.seq.phase,
            controller_mode=self.mode,
            current_gear=self.seq.current_gear,
            target_gear=self.seq.target_gear,
            motor_torque_request_nm=motor,
            torque_intervention=active,
            clutch1_target_mm=positions[1],
            clutch2_target_mm=positions[2],
            shaft1_gear_target=gears[1],
            shaft2_gear_target=gears[2],
            faults=faults,
            cycle_overruns=r.cycle_overruns,
            e2e_error_count=inputs.e2e_error_count,
            slip_estimate_rad_s=self._slip(inputs, slip_gear),
            slip_reference_rad_s=self._slip_ref,
            output_torque_estimate_nm=self._torque_est,
            output_torque_reference_nm=self._torque_ref,
            input_torque_request_nm=self._cmd_input_torque,
            clutch1_torque_cmd_nm=clutch[1],
            clutch2_torque_cmd_nm=clutch[2],
            safe_reason=r.safe_reason,
        )
        self._last = out
        return out

    def _safe(self, inputs: TcuInputs, r: Reactions) -> TcuOutputs:
        if self.seq.phase is not ShiftPhase.SAFE_STATE:
            self.seq.enter_safe_state(self._clock)
            self.ipc = None
        self._slip_ref = 0.0
        self._torque_ref = self._torque_est
        out = self._outputs(inputs, r, clutch={1: 0.0, 2: 0.0}, positions={1: 0.0, 2: 0.0},
                            gears={1: inputs.shaft1_gear, 2: inputs.shaft2_gear}, input_torque=None)
        return replace(out, motor_torque_request_nm=0.0, target_gear=out.current_gear)

    def _waiting(self, inputs: TcuInputs, r: Reactions) -> TcuOutputs:
        """Start-up: inputs never all valid yet — clutches open, no intervention; the gear command
        is sent only while TSS is valid (then it holds the measured gears), never a guess."""
        out = self._outputs(inputs, r, clutch={1: 0.0, 2: 0.0}, positions={1: 0.0, 2: 0.0},
                            gears={1: inputs.shaft1_gear, 2: inputs.shaft2_gear}, input_torque=None)
        if not inputs.shafts_validity.valid:
            out = replace(out, gear_command_known=False)
            self._last = out
        return out

    def _fixed(self, inputs: TcuInputs, r: Reactions, refused: bool, actuator: bool) -> TcuOutputs:
        g = self.seq.current_gear
        clutch = {1: 0.0, 2: 0.0}
        positions = {1: 0.0, 2: 0.0}
        gears = {1: 0, 2: 0}
        if g != 0:
            s = self._gear(g)[0]
            clutch[s] = self.clamp_torque_nm(inputs)
            positions[s] = self._position(clutch[s])
            gears[s] = g
        self._slip_ref = 0.0
        self._torque_ref = self._torque_est
        return self._outputs(inputs, r, clutch=clutch, positions=positions, gears=gears, input_torque=None,
                             refused=refused, actuator=actuator, slip_gear=g)

    # ------------------------------------------------------------------ step
    def step(self, inputs: TcuInputs, t_s: float) -> TcuOutputs:
        """One 10 ms cycle: reactions → observer → sequencer → commands (unguarded)."""
        dt = self.config.ts_s if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        r = self.ladder.evaluate(inputs, t_s, shifting=self.seq.shifting)
        if r.safe_state:
            return self._safe(inputs, r)
        if not r.started:
            if self._was_started:  # rest bus lost outside a shift: forget the car, wait for it
                self._was_started = False
                self.seq.current_gear = 0
                self._obs_pair = None
            return self._waiting(inputs, r)
        self._was_started = True
        seq = self.seq
        if seq.current_gear == 0 and seq.phase is ShiftPhase.FIXED_GEAR and inputs.shafts_validity.valid:
            seq.current_gear = self._detect_gear(inputs)
        self._observe(inputs)
        if not r.inputs_ok and seq.shifting and self._last is not None:
            # a shift in progress continues only with valid inputs: hold the last commands, stop
            # the shift clock (the 100 ms rule of the ladder ends this in SAFE_STATE)
            out = replace(self._last, faults=r.faults, cycle_overruns=r.cycle_overruns,
                          e2e_error_count=inputs.e2e_error_count,
                          output_torque_estimate_nm=self._torque_est)
            self._last = out
            return out
        self._clock += dt
        clock = self._clock

        if seq.phase is ShiftPhase.FIXED_GEAR:
            requested = inputs.target_gear
            wants = seq.wants_shift(requested)
            can_start = (wants and r.new_shift_allowed
                         and inputs.driver_torque_nm >= self.config.min_shift_torque_nm)
            if not can_start:
                refused = requested != seq.current_gear
                actuator = seq.blocked_target is not None and requested == seq.blocked_target
                return self._fixed(inputs, r, refused, actuator)
            plan: ShiftPlan | None = seq.start_shift(requested, clock)
            assert plan is not None
            target = inputs.inertia_time_target_s or self.config.default_inertia_time_s
            duration = max(self.config.min_inertia_reference_s, target - self.config.inertia_time_lead_s)
            # the landing of the product controller (constant-rate tail, input-side torque
            # measurement, J_in estimate); the PD comparison keeps the paper's landing
            landing = self.mode.kind == "hinf"
            self.ipc = InertiaPhaseControl(self.cal, plan.from_gear, plan.to_gear, self.mode.kind,
                                           self.ff_error, ts_s=self.config.ts_s, duration_s=duration,
                                           design=self.designs[plan.from_gear],
                                           torque_rise_fraction=self.config.inertia_torque_rise_fraction,
                                           torque_profile=self.config.inertia_torque_profile,
                                           torque_duration_s=max(duration, target),
                                           landing_fraction=self.config.inertia_landing_fraction,
                                           profile=self.config.inertia_slip_profile,
                                           actuator_preview=self.config.inertia_actuator_preview,
                                           fall_fraction=self.config.inertia_fall_fraction,
                                           end_slip_rate_rad_s2=self.config.inertia_end_slip_rate_rad_s2,
                                           stick_slip_rad_s=self.config.inertia_stick_slip_rad_s,
                                           input_side_landing_rad_s2=self.config.inertia_input_side_landing_rad_s2 if landing else 0.0,
                                           tail_slip_rad_s=self.config.inertia_tail_slip_rad_s if landing else 0.0,
                                           inertia_estimate=self.config.inertia_estimate and landing,
                                           input_side_landing_estimated_rad_s2=self.config.inertia_input_side_landing_estimated_rad_s2,
                                           final_offset_rad_s=self.config.inertia_final_offset_rad_s if landing else 0.0,
                                           landing_torque_tau_s=self.config.inertia_landing_torque_tau_s if landing else 0.0,
                                           landing_torque_rate_rad_s2=self.config.inertia_landing_torque_rate_rad_s2,
                                           deficit_ramp_s=self.config.inertia_deficit_ramp_s if landing else 0.0)

        plan = seq.plan
        assert plan is not None
        if seq.phase is ShiftPhase.PRESELECT:
            if inputs.shaft_gear(plan.on_shaft) == plan.to_gear:
                self._clamp_at_handover = self.clamp_torque_nm(inputs)
                self._flare = FlareDetector(self.config.torque_phase_flare, self.cal.input_inertia_kg_m2)
                self._off_hold_mm = None
                self._output_torque_pre = self._torque_est
                self._torque_est_hist = []
                seq.preselect_confirmed(clock)
            elif seq.preselect_timed_out(clock):
                seq.abort(clock)
                self.ipc = None
                return self._fixed(inputs, r, refused=True, actuator=True)
            else:
                out = self._fixed(inputs, r, refused=False, actuator=False)
                gears = {plan.off_shaft: plan.from_gear, plan.on_shaft: plan.to_gear}
                out = replace(out, shaft1_gear_target=gears[1], shaft2_gear_target=gears[2],
                              slip_estimate_rad_s=self._slip(inputs, plan.to_gear))
                self._last = out
                return out

        gears = {plan.off_shaft: plan.from_gear, plan.on_shaft: plan.to_gear}
        if seq.phase is ShiftPhase.TORQUE_PHASE:
            ratio = seq.torque_phase_ratio(clock)
            t_in, t_on = self._handover_torques(inputs, plan.from_gear, plan.to_gear, ratio)
            lead_s = self.config.torque_phase_clutch_lead_s
            if lead_s > 0.0:  # on-coming clutch ramp ahead of the motor by the actuator lag difference
                r_c = min(1.0, max(0.0, (seq.elapsed(clock) + lead_s) / seq.timing.torque_phase_s))
                t_on = self._handover_torques(inputs, plan.from_gear, plan.to_gear, r_c)[1]
            flare_control = self.config.torque_phase_flare_control
            if flare_control:
                self._flare_update(inputs, plan.off_shaft)
                if ratio >= 1.0:  # ramps done: a flare too large to wait for a second sample
                    self._flare.confirm_large(self.config.torque_phase_flare_max_rad_s)
            # the actuators lag their targets (≈ 25 ms + rate limit): after the ramps, hold until
            # the off-going clutch is *measured* below the kiss point, so the speed change starts
            # together with the inertia-phase references (bounded by release_settle_s)
            released = inputs.clutch_position_mm(plan.off_shaft) <= self.cal.clutch.kiss_point_mm
            # ... or measured slipping already: with a high driver torque or a clutch whose μ is
            # below its calibration the off-going clutch lets go before its ramp has ended (up to
            # 55 ms early at 172 N·m, μ 0.284 on 4→5), and the speed change has begun without the
            # inertia-phase control. (The handover is then incomplete; the inertia phase starts
            # bumpless from the torques commanded now.)
            if self.config.start_inertia_on_measured_slip:
                if flare_control:
                    # only on same-instant samples: the engine pulled below its shaft by more than
                    # a one-cycle skew reads, or a flare beyond the one the handover can still
                    # catch — confirmed, or once the ramps are done (the phase then only waits
                    # for the off-going clutch to reach its kiss point)
                    off_slip = self._flare.slip_rad_s
                    released = released or (off_slip is not None and (
                        off_slip < -(self.config.locked_slip_rad_s + self._flare.skew_margin_rad_s)
                        or ((self._flare.confirmed or ratio >= 1.0)
                            and off_slip > self.config.torque_phase_flare_max_rad_s)))
                else:
                    off_slip = inputs.input_speed_rad_s - inputs.shaft_speed_rad_s(plan.off_shaft)
                    released = released or abs(off_slip) > self.config.locked_slip_rad_s
            if flare_control and self._flare.confirmed and inputs.clutch_validity.valid:
                # after a flare the on-coming clutch carries the load: the off-going one is released
                # once it holds next to nothing, not only at the kiss point (its last 0.2 mm take
                # ≈ 60 ms behind the actuator lag)
                off_nm = self.clutch_map.torque_nm(inputs.clutch_position_mm(plan.off_shaft))
                released = released or (ratio >= 1.0 and off_nm <= 0.02 * max(t_on, 0.0))
            settled = released or seq.elapsed(clock) >= seq.timing.torque_phase_s + seq.timing.release_settle_s
            if ratio < 1.0 or not settled:
                # off-going capacity: the ramp, but never below what it carries quasi-statically
                # (with margin), so it cannot slip before the handover is complete
                hold = self.config.handover_hold_margin * max(0.0, t_in - t_on)
                clutch = {plan.on_shaft: t_on,
                          plan.off_shaft: max((1.0 - ratio) * self._clamp_at_handover, hold)}
                # the on-coming position is for the torque over the clutches' μ scale (1 without a flare)
                positions = {plan.on_shaft: self._position(t_on / self._flare.mu.k),
                             plan.off_shaft: self._position(clutch[plan.off_shaft])}
                self._slip_ref = self._slip(inputs, plan.to_gear)
                self._torque_ref = self._torque_est
                self._torque_est_hist.append(self._torque_est)
                del self._torque_est_hist[:-self.config.reference_anchor_samples]
                return self._outputs(inputs, r, clutch=clutch, positions=positions, gears=gears,
                                     input_torque=t_in, slip_gear=plan.to_gear)
            assert self.ipc is not None
            # the torque reference starts at the mean estimate of the last cycles, not at one sample:
            # the observer switches mode as the off-going clutch starts to slip, and a one-sample
            # jump there (≈ 50 N·m seen on upshift_1_2) would offset the whole reference
            hist = self._torque_est_hist
            t_o_start = sum(hist) / len(hist) if hist else self._torque_est
            if self._flare.t0_s is not None:
                # the shift is felt from the flare on, when the off-going clutch let go: the inertia
                # phase's target counts from there, so its references are shorter by the wait
                late = clock - self._flare.t0_s
                ipc = self.ipc
                ipc.duration_s = max(self.config.min_inertia_reference_s, ipc.duration_s - late)
                if ipc.torque_duration_s is not None:
                    ipc.torque_duration_s = max(ipc.duration_s, ipc.torque_duration_s - late)
            self.ipc.start(clock, self._slip(inputs, plan.to_gear), self._torque_est, t_in, t_on,
                           self.cal.road_load_torque_nm(inputs.wheel_speed_rad_s),
                           driver_input_torque_nm=inputs.driver_torque_nm,
                           reference_output_torque_nm=t_o_start)
            flaring = flare_control and self._flare.flaring
            self._off_hold_mm = inputs.clutch_position_mm(plan.off_shaft) if flaring else None
            seq.torque_handover_done(clock)

        if seq.phase is ShiftPhase.INERTIA_PHASE:
            assert self.ipc is not None
            limit = self._motor_limit(inputs)
            measured_in = inputs.input_torque_nm if (inputs.engine_validity.valid and inputs.motor_validity.valid) else None
            cmd = self.ipc.step(clock, self._slip(inputs, plan.to_gear), self._torque_est,
                                inputs.engine_torque_nm + limit, inputs.engine_torque_nm - limit,
                                self.clutch_map.capacity_nm, input_torque_meas_nm=measured_in,
                                input_speed_rad_s=inputs.input_speed_rad_s,
                                clutch_map_torque_nm=self._clutch_torque_on_input(inputs)
                                if inputs.clutch_validity.valid else None)
            self._slip_ref = cmd.slip_ref_rad_s
            self._torque_ref = cmd.output_torque_ref_nm
            clutch = {plan.on_shaft: cmd.oncoming_clutch_torque_nm, plan.off_shaft: 0.0}
            # the calibrated μ(slip) rise is compensated in the inertia phase, faded in so the
            # position does not step at the handover (the torque phase uses the plain map)
            blend = self.config.slip_compensation_blend_s
            w = min(1.0, seq.elapsed(clock) / blend) if blend > 0 else 1.0
            f = 1.0 + w * (self.clutch_map.slip_factor(self._clutch_slip(inputs, plan.on_shaft)) - 1.0)
            positions = {plan.on_shaft: self._position(cmd.oncoming_clutch_torque_nm / (f * self._flare.mu.k)),
                         plan.off_shaft: 0.0}
            if self._off_hold_mm is not None:  # released from where it was after a flare
                if inputs.engine_validity.valid and inputs.shafts_validity.valid:  # same-instant samples
                    self._flare.pair.update(inputs.input_speed_rad_s, inputs.engine_rx_s,
                                            inputs.shaft_speed_rad_s(plan.off_shaft), inputs.shafts_rx_s, clock)
                off_slip = self._flare.slip_rad_s
                rel_s = self.config.torque_phase_flare_release_s
                a_off = seq.elapsed(clock) / rel_s if rel_s > 0.0 else 1.0
                if off_slip is not None and off_slip > self.config.locked_slip_rad_s and a_off < 1.0:
                    kiss = self.cal.clutch.kiss_point_mm
                    positions[plan.off_shaft] = kiss + (1.0 - a_off) * max(0.0, self._off_hold_mm - kiss)
                    clutch[plan.off_shaft] = self.clutch_map.torque_nm(positions[plan.off_shaft])
                else:
                    self._off_hold_mm = None
            if not cmd.done:
                out = self._outputs(inputs, r, clutch=clutch, positions=positions, gears=gears,
                                    input_torque=cmd.input_torque_nm, slip_gear=plan.to_gear)
                out = replace(out, feedforward_active=True, input_torque_ff_nm=cmd.input_torque_ff_nm,
                              oncoming_clutch_torque_ff_nm=cmd.oncoming_clutch_torque_ff_nm)
                self._last = out
                return out
            self._lockup_from_torque = cmd.input_torque_nm
            # the inertia torque the commands spent on the slip deceleration (the reference's
            # terminal rate): it vanishes the instant the clutch sticks, see lockup_inertia_step
            rate = self.ipc.reference.sample(clock - self.ipc.t0).slip_rate_rad_s2 if self.ipc.reference else 0.0
            self._lockup_inertia_nm = max(0.0, -self.cal.input_inertia_kg_m2 * rate) if self.config.lockup_inertia_step else 0.0
            # the input-side clutch torque Q goes on being measured through the soft close
            self._lockup_q = self.ipc.input_side if self.config.lockup_inertia_measured else None
            self._lockup_from_mm = positions[plan.on_shaft]
            self._lockup_from_clutch_nm = cmd.oncoming_clutch_torque_nm
            self._lockup_soft_end_s = None if self.config.lockup_soft_rate_nm_s > 0.0 else 0.0
            # a residual slip above 10 rpm (the reference ended with the slip late) is closed
            # proportionally faster, so the soft close takes about as long as for 10 rpm
            self._lockup_soft_rate_nm_s = self.config.lockup_soft_rate_nm_s * max(
                1.0, abs(self._slip(inputs, plan.to_gear)) / LOCKUP_SLIP_RAD_S)
            if self._lockup_soft_end_s is not None:
                self._lockup_return_torque(inputs, clock, self._slip(inputs, plan.to_gear), stuck=True)
            self.ipc = None
            seq.lockup(clock)

        # LOCKUP
        timing = seq.timing
        e = seq.elapsed(clock)
        clamp_t = self.clamp_torque_nm(inputs)
        clamp_mm = self._position(clamp_t)
        c = self.config
        if self._lockup_soft_end_s is None:
            soft_nm = self._lockup_from_clutch_nm + self._lockup_soft_rate_nm_s * e
            slip_now = self._slip(inputs, plan.to_gear)
            if (abs(slip_now) <= c.lockup_soft_slip_rad_s or self._sticks_before_next_cycle(slip_now)
                    or e >= c.lockup_soft_max_s or soft_nm >= clamp_t):
                self._lockup_soft_end_s = e
                self._lockup_from_mm = self._position(min(soft_nm / self._flare.mu.k, clamp_t))
                self._lockup_return_torque(inputs, clock, slip_now, stuck=True)
            else:
                on_mm = self._position(soft_nm / self._flare.mu.k)
                self._lockup_return_torque(inputs, clock, slip_now, stuck=False)
        if self._lockup_soft_end_s is not None:
            e_c = e - self._lockup_soft_end_s
            a = min(1.0, e_c / timing.lockup_clamp_s) if timing.lockup_clamp_s > 0 else 1.0
            on_mm = self._lockup_from_mm + a * (clamp_mm - self._lockup_from_mm)
        blend_s = timing.lockup_s if timing.lockup_blend_s is None else timing.lockup_blend_s
        b = _smooth(e / blend_s) if blend_s > 0 else 1.0
        t_in = self._lockup_from_torque + b * (inputs.driver_torque_nm - self._lockup_from_torque)
        t_in += self._active_damping(inputs, plan.to_gear, e, timing.lockup_s)
        gears = {plan.off_shaft: 0, plan.on_shaft: plan.to_gear}
        self._slip_ref = 0.0
        self._torque_ref = self._torque_est
        if seq.lockup_done(clock):
            seq.finish(clock)
            return self._fixed(inputs, r, refused=False, actuator=False)
        return self._outputs(inputs, r, clutch={plan.on_shaft: self.clutch_map.torque_nm(on_mm), plan.off_shaft: 0.0},
                             positions={plan.on_shaft: on_mm, plan.off_shaft: 0.0}, gears=gears,
                             input_torque=t_in, slip_gear=plan.to_gear)

    # ------------------------------------------------------------------ introspection
    @property
    def phase(self) -> ShiftPhase:
        return self.seq.phase

    @property
    def last_outputs(self) -> TcuOutputs | None:
        return self._last


__all__ = ["CoreConfig", "TcuController"]
