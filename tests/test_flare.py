"""Torque-phase flare detection (``tcu_service.control.flare``): same-instant samples, confirmation, μ fit."""

from __future__ import annotations

import math

import pytest

from tcu_service.calibration import NOMINAL
from tcu_service.control.flare import FlareConfig, FlareDetector, FlareMu, SameInstantSlip

J_IN = NOMINAL.input_inertia_kg_m2
NAN = math.nan


def test_flare_fit_finds_the_clutch_mu_scale_from_the_input_side():
    """In a torque-phase flare both clutches slip: T_in − J_in ω̇_in = k·(map torques) gives k."""
    k_true = 0.81
    fit = FlareMu((0.6, 1.0))
    assert fit.k == 1.0 and not fit.seen  # no flare sample: the map is trusted
    for i in range(1, 5):
        t_map = 150.0 + 20.0 * i  # on-coming + off-going map torque at the measured positions
        rate = 400.0 - 50.0 * i  # engine flaring
        fit.add(k_true * t_map + J_IN * rate, rate, t_map, J_IN)
    assert fit.seen and fit.k == pytest.approx(k_true, abs=0.02)
    strong = FlareMu((0.6, 1.0))  # a clutch stronger than its map is not raised above the map
    strong.add(1.3 * 150.0 + J_IN * 100.0, 100.0, 150.0, J_IN)
    assert strong.k == 1.0


def test_same_instant_slip_pairs_only_frames_received_together():
    pair = SameInstantSlip(0.003)
    assert pair.update(300.0, 1.000, 299.0, 1.0005, 1.0) == pytest.approx(1.0)  # one sender cycle
    assert pair.update(301.4, 1.010, 300.0, 1.0005, 1.01) is None  # shaft frame a cycle older
    assert pair.update(301.4, 1.010, 301.4, 1.0102, 1.02) == pytest.approx(0.0)
    assert pair.update(301.4, 1.010, 301.4, 1.0102, 1.03) is None  # nothing new (lost frames)
    assert pair.slip_rad_s == pytest.approx(0.0)  # the last same-instant sample is kept
    assert SameInstantSlip(0.003).update(300.0, NAN, 299.5, NAN, 1.0) == pytest.approx(0.5)  # no bus


def _feed(det: FlareDetector, samples, clutch_map_nm=200.0):
    """samples: (clock, engine speed, engine rx, shaft speed, shaft rx) per cycle."""
    return [det.update(t, we, te, ws, ts, 250.0, clutch_map_nm) for t, we, te, ws, ts in samples]


def test_one_cycle_skew_of_an_accelerating_engine_is_no_flare():
    """First gear, engine +140 rad/s²: every other cycle the shaft frame is the previous cycle's."""
    det = FlareDetector(FlareConfig(), J_IN)
    rows = []
    for n in range(20):
        t = 0.01 * n
        w = 300.0 + 140.0 * t
        if n % 2:  # shaft frame late: the one of the cycle before (1.4 rad/s low)
            rows.append((t, w, t, w - 1.4, t - 0.01))
        else:
            rows.append((t, w, t, w, t + 0.0004))
    assert not any(_feed(det, rows))
    assert det.t0_s is None and not det.mu.seen and det.mu.k == 1.0


def test_constant_delay_of_the_shaft_frame_is_no_flare():
    """A shaft frame one cycle old *every* cycle, received with the engine frame (a transport delay
    the receive times cannot show): a constant 1.4 rad/s offset, not a growing flare."""
    det = FlareDetector(FlareConfig(), J_IN)
    rows = [(0.01 * n, 300.0 + 1.4 * n, 0.01 * n, 300.0 + 1.4 * (n - 1), 0.01 * n + 0.0003) for n in range(30)]
    assert not any(_feed(det, rows))
    assert det.slip_rad_s == pytest.approx(1.4)


def test_one_skewed_or_noisy_sample_does_not_confirm_but_a_growing_flare_does():
    det = FlareDetector(FlareConfig(), J_IN)
    rows = [(0.00, 300.0, 0.00, 300.0, 0.0), (0.01, 302.5, 0.01, 300.5, 0.0101),  # one sample 2 rad/s up
            (0.02, 301.0, 0.02, 301.0, 0.0201)]
    assert not any(_feed(det, rows))
    # shaft +0.5 rad/s per cycle, the engine flaring away from it: 0.7, 1.8, 3.0, 4.4 rad/s
    rows = [(0.01 * n, 301.0 + 0.5 * (n - 2) + slip, 0.01 * n, 301.0 + 0.5 * (n - 2), 0.01 * n + 0.0001)
            for n, slip in ((3, 0.7), (4, 1.8), (5, 3.0), (6, 4.4))]
    # the slip counts beyond the shaft's increment per cycle (what a one-cycle skew reads)
    assert _feed(det, rows) == [False, False, True, True]
    assert det.t0_s == pytest.approx(0.04) and det.flaring
    assert det.mu.seen  # both confirming samples entered the fit


def test_implausible_slip_jump_restarts_the_confirmation():
    det = FlareDetector(FlareConfig(max_slip_accel_rad_s2=2500.0), J_IN)
    rows = [(0.00, 300.0, 0.00, 300.0, 0.0), (0.01, 300.0, 0.01, 300.0, 0.0101),
            (0.02, 340.0, 0.02, 300.0, 0.0201),  # 40 rad/s in 10 ms: more than any torque can do
            (0.03, 340.2, 0.03, 300.0, 0.0301)]
    assert _feed(det, rows) == [False, False, False, False]
    assert _feed(det, [(0.04, 340.4, 0.04, 300.0, 0.0401)]) == [True]


def test_a_large_flare_confirms_on_one_sample_only_if_its_mu_scale_is_physical():
    """After the ramps there is no time for a second sample: a sample far above the flare limit
    confirms alone when ``(T_in − J_in ω̇_in) / T_map`` is a μ scale inside the bounds."""
    def first(t_in: float) -> FlareDetector:
        det = FlareDetector(FlareConfig(), J_IN)
        # the engine jumps 8 rad/s above its shaft in one cycle (ω̇_in = 800 rad/s²)
        det.update(0.00, 300.0, 0.00, 300.0, 0.0001, t_in, 200.0)
        det.update(0.01, 308.0, 0.01, 300.0, 0.0101, t_in, 200.0)
        return det

    k_true = 0.85
    det = first(k_true * 200.0 + J_IN * 800.0)
    assert not det.confirmed and det.confirm_large(5.0)
    assert det.mu.k == pytest.approx(k_true) and det.t0_s == pytest.approx(0.01)
    stuck = first(0.4 * 200.0 + J_IN * 800.0)  # carries less than its map: not a slipping clutch
    assert not stuck.confirm_large(5.0) and stuck.mu.k == 1.0
    assert not first(k_true * 200.0 + J_IN * 800.0).confirm_large(10.0)  # below the limit asked
