"""Torque-phase flare: the engine speeding up above the off-going shaft, measured robustly (pure).

In the torque phase the off-going clutch is stuck and the engine turns with its shaft
(ω_in − ω_off = 0). If the on-coming clutch carries less than its share (true μ below the
calibrated map) the off-going one lets go early and the engine *flares*: ω_in − ω_off > 0 grows.
While it flares both clutches slip, so the input side measures their true torque and the
clutches' μ scale (docs/DESIGN.md §3.3).

The engine speed (``EMS_Engine``) and the shaft speeds (``TSS_Shafts``) come in two frames. In
lockstep both frames of an instant arrive together; in real time the latest frame of each can
be from different instants (transport skew of up to a cycle, a lost or late frame), and with the
engine accelerating at ≈ 140 rad/s² in first gear one cycle of skew reads as a 1.4 rad/s
"flare" that is not there. So:

* :class:`SameInstantSlip` compares only an engine frame and a shaft frame *of the same
  instant* — their receive times within ``pair_window_s`` (the sender puts both on the bus in
  the same cycle, back to back) — and only a new engine frame (a repeated snapshot adds nothing);
  any other cycle gives no sample (it neither confirms nor denies a flare).
* Frames of the same receive time can still be of different instants (a transport delay of one
  message, a sender catching up in a burst): an engine or shaft frame ``n`` cycles older than the
  other reads as a slip off by ``n`` of the shaft's increments per cycle (1.4 rad/s at the
  shaft's 140 rad/s² in first gear; the shaft turns with the car, which a flare does not change).
  Only the slip *beyond* ``skew_margin_cycles`` such increments counts.
* :class:`FlareDetector` confirms a flare only after ``confirm_samples`` consecutive such
  samples above the dead band, each slip change physically plausible: the slip of a flare grows
  (at ``(T_in − T_clutches) / J_in``, tens to hundreds of rad/s²) but not faster than the input
  torque over ``J_in`` allows.
* :class:`FlareMu` fits the μ scale from confirmed flare samples only (least squares), with the
  engine acceleration taken over the *sender's* sampling interval (receive-time difference
  rounded to whole sender cycles), not over the receiver's clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class FlareConfig:
    """Detection and fit parameters of the torque-phase flare (defaults: the bench calibration).

    Attributes
    ----------
    deadband_rad_s : float
        A same-instant ``ω_in − ω_off`` above this is a flare sample (sensor resolution 0.03 rad/s,
        noise ≈ 0.1 rad/s).
    confirm_samples : int
        Consecutive flare samples that confirm a flare (2: one mispaired or noisy sample never does).
    pair_window_s : float
        An engine and a shaft frame whose receive times are this close are of the same instant
        (the frames of one sender cycle arrive back to back; the next cycle's are 10 ms later).
    sender_period_s : float
        Cycle time of ``EMS_Engine``: the unit the engine-speed difference is taken over. The
        TCU node sets it from the DBC's ``GenMsgCycleTime``; the default is that value for pure
        use of the controller without a codec.
    max_slip_accel_rad_s2 : float
        Largest plausible rate of change of the flare slip: ``(T_in,max + T_clutch,max) / J_in``
        with a margin (≈ 2500 rad/s² for 450 N·m on 0.18 kg·m²). A faster change is a measurement
        artefact and restarts the confirmation.
    min_growth_rad_s2 : float
        Consecutive flare samples must grow at least at this rate (0.1 rad/s per cycle, four
        quanta of the speed signals): a flare grows, a skew offset does not.
    skew_margin_cycles : float
        A slip up to this many of the shaft's per-cycle speed increments is what frames that far
        apart would read without any flare: it is subtracted before the dead band.
    mu_bounds : tuple of float
        Bounds of the fitted μ scale (a clutch stronger than its map is not raised above it).
    """

    deadband_rad_s: float = 0.3
    confirm_samples: int = 2
    pair_window_s: float = 0.003
    sender_period_s: float = 0.01
    max_slip_accel_rad_s2: float = 2500.0
    min_growth_rad_s2: float = 10.0
    skew_margin_cycles: float = 1.0
    mu_bounds: tuple[float, float] = (0.6, 1.0)


class SameInstantSlip:
    """``ω_in − ω_off`` from an engine frame and a shaft frame of the same instant (pure).

    Receive times ``NaN`` mean "not known" (a snapshot built without a bus, e.g. in a unit test):
    such a snapshot is taken as one instant.
    """

    def __init__(self, pair_window_s: float) -> None:
        self.pair_window_s = float(pair_window_s)
        self._engine_rx_s = -math.inf  # engine frame of the last sample
        self.slip_rad_s: float | None = None  # the last same-instant sample
        self.t_s: float | None = None  # its engine frame's receive time (or the caller's clock)

    def update(self, engine_speed_rad_s: float, engine_rx_s: float, shaft_speed_rad_s: float,
               shaft_rx_s: float, clock_s: float) -> float | None:
        """This cycle's same-instant slip, or ``None`` if the two latest frames are not of one
        instant or the engine frame is the one already used."""
        if math.isnan(engine_rx_s) or math.isnan(shaft_rx_s):
            t = clock_s
        else:
            if abs(engine_rx_s - shaft_rx_s) > self.pair_window_s or not engine_rx_s > self._engine_rx_s:
                return None
            t = engine_rx_s
        self._engine_rx_s = engine_rx_s if not math.isnan(engine_rx_s) else -math.inf
        self.slip_rad_s = engine_speed_rad_s - shaft_speed_rad_s
        self.t_s = t
        return self.slip_rad_s


class FlareMu:
    """Least-squares μ scale ``k`` of the clutches from torque-phase flare samples (pure).

    ``y = T_in − J_in ω̇_in`` against ``a = T_map,on + T_map,off`` (signed by each clutch's slip):
    ``k = Σ a y / Σ a²``, bounded; 1 until a sample is added.
    """

    def __init__(self, bounds: tuple[float, float] = FlareConfig.mu_bounds) -> None:
        self.bounds = bounds
        self.k = 1.0
        self.seen = False  # a sample has been added
        self._saa = 0.0
        self._say = 0.0

    def add(self, input_torque_nm: float, input_accel_rad_s2: float, clutch_map_nm: float,
            input_inertia_kg_m2: float) -> None:
        """Add one flare sample (the input torque, the engine acceleration, the map torque)."""
        if clutch_map_nm <= 1.0:
            return
        self.seen = True
        y = input_torque_nm - input_inertia_kg_m2 * input_accel_rad_s2
        self._saa += clutch_map_nm * clutch_map_nm
        self._say += clutch_map_nm * y
        self.k = min(self.bounds[1], max(self.bounds[0], self._say / self._saa))


@dataclass(frozen=True)
class _Sample:
    t_s: float
    slip_rad_s: float
    input_torque_nm: float
    input_accel_rad_s2: float | None
    clutch_map_nm: float | None


class FlareDetector:
    """Confirmed torque-phase flare and the μ scale it measures (pure; one per shift).

    Feed every torque-phase cycle with :meth:`update`. ``confirmed`` turns True after
    ``confirm_samples`` consecutive same-instant samples above the dead band with plausible
    changes; ``t0_s`` is then the time of the first of them and the fit ``mu`` has all of them.
    """

    def __init__(self, config: FlareConfig, input_inertia_kg_m2: float) -> None:
        self.config = config
        self.j_in = float(input_inertia_kg_m2)
        self.pair = SameInstantSlip(config.pair_window_s)
        self.mu = FlareMu(config.mu_bounds)
        self.confirmed = False
        self.t0_s: float | None = None
        self._run: list[_Sample] = []  # consecutive flare samples not yet confirmed
        #: (t, slip, engine speed, shaft speed) of the last sample
        self._prev: tuple[float, float, float, float] | None = None
        #: the slip error of frames ``skew_margin_cycles`` apart (from the last shaft-speed
        #: increment; ∞ before there is one)
        self.skew_margin_rad_s = math.inf

    @property
    def slip_rad_s(self) -> float | None:
        """The latest same-instant ``ω_in − ω_off`` (``None`` before the first)."""
        return self.pair.slip_rad_s

    @property
    def flaring(self) -> bool:
        """The latest same-instant sample is above the dead band and the skew margin (confirmed or not)."""
        s = self.pair.slip_rad_s
        return s is not None and s - self.skew_margin_rad_s > self.config.deadband_rad_s

    def update(self, clock_s: float, engine_speed_rad_s: float, engine_rx_s: float,
               shaft_speed_rad_s: float, shaft_rx_s: float, input_torque_nm: float,
               clutch_map_nm: float | None) -> bool:
        """One cycle; ``clutch_map_nm`` None = the clutch positions or torques are not valid
        (the sample then counts for detection, not for the fit). Returns ``confirmed``."""
        c = self.config
        slip = self.pair.update(engine_speed_rad_s, engine_rx_s, shaft_speed_rad_s, shaft_rx_s, clock_s)
        if slip is None:
            return self.confirmed
        t = self.pair.t_s
        assert t is not None
        prev = self._prev
        self._prev = (t, slip, engine_speed_rad_s, shaft_speed_rad_s)
        accel: float | None = None
        plausible = True
        dt = c.sender_period_s
        if prev is not None:
            # the sender samples every sender_period_s: the receive-time difference in whole cycles
            n = max(1, round((t - prev[0]) / c.sender_period_s))
            dt = n * c.sender_period_s
            plausible = abs(slip - prev[1]) <= c.max_slip_accel_rad_s2 * dt
            accel = (engine_speed_rad_s - prev[2]) / dt
            shaft_accel = (shaft_speed_rad_s - prev[3]) / dt
            self.skew_margin_rad_s = c.skew_margin_cycles * abs(shaft_accel) * c.sender_period_s
        if not (slip - self.skew_margin_rad_s > c.deadband_rad_s and plausible):
            self._run = []
            return self.confirmed
        if self._run and prev is not None and slip - prev[1] < c.min_growth_rad_s2 * dt:
            self._run = []  # not growing: this sample may start a new run
        self._run.append(_Sample(clock_s, slip, input_torque_nm, accel, clutch_map_nm))
        if not self.confirmed and len(self._run) >= c.confirm_samples:
            self.confirmed = True
            self.t0_s = self._run[0].t_s
        if self.confirmed:
            self._fit_run()
        return self.confirmed

    def _fit_run(self) -> None:
        for s in self._run:
            if s.clutch_map_nm is not None and s.input_accel_rad_s2 is not None:
                self.mu.add(s.input_torque_nm, s.input_accel_rad_s2, s.clutch_map_nm, self.j_in)
        self._run = []

    def confirm_large(self, slip_min_rad_s: float) -> bool:
        """Confirm on the latest sample alone when there is no time for a second: it is a flare
        sample (beyond the skew margin and the dead band) above ``slip_min_rad_s``, and the μ scale
        it implies, ``(T_in − J_in ω̇_in) / T_map``, is inside ``mu_bounds`` — a still-stuck
        off-going clutch carries less than its map and reads below them. Returns ``confirmed``."""
        if self.confirmed or not self._run or self._prev is None:
            return self.confirmed
        s = self._run[-1]
        if s.slip_rad_s != self._prev[1] or s.slip_rad_s <= slip_min_rad_s:
            return False  # the run's last sample is not this cycle's, or too small
        if s.clutch_map_nm is None or s.input_accel_rad_s2 is None or s.clutch_map_nm <= 1.0:
            return False
        k = (s.input_torque_nm - self.j_in * s.input_accel_rad_s2) / s.clutch_map_nm
        lo, hi = self.config.mu_bounds
        if not lo < k <= hi:
            return False
        self.confirmed = True
        self.t0_s = self._run[0].t_s
        self._fit_run()
        return True
