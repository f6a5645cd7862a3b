"""Gear-pair scenarios and the "input speed at the shift request" key (plant_emulator.launch)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_emulator.driveline import InitialState, Plant
from plant_emulator.params import PlantParams
from plant_emulator.scenario import ScenarioError, load_scenario, parse_scenario, valid_keys
from tcu_bench.lockstep import run_case

GEAR_PAIRS = ((1, 2), (2, 3), (3, 4), (4, 5), (5, 6))


def _input_speed_rpm_at(name: str, overrides: list[str], t_s: float) -> float:
    """Closed-loop lockstep run up to just after ``t_s``; the true input (engine) speed at ``t_s``."""
    tr = run_case(name, overrides=overrides, duration_s=t_s + 0.02).trace
    i = int(np.argmin(np.abs(tr["time_s"] - t_s)))
    assert tr["time_s"][i] == pytest.approx(t_s)
    return float(tr["engine_speed_rad_s"][i]) * 30.0 / math.pi


def test_every_gear_pair_has_a_packaged_nominal_scenario() -> None:
    for g, h in GEAR_PAIRS:
        s = load_scenario(f"upshift_{g}_{h}")
        assert s.initial_gear == g and [e.target_gear for e in s.events] == [h]
        assert s.driver_torque_nm == 100.0 and s.inertia_phase_time_ms == 400.0
        assert s.plant == PlantParams()
    for g in (3, 4, 5):
        s = load_scenario(f"upshift_{g}_{g + 1}")
        assert s.request_input_speed_rpm == 2800.0 and s.events[0].t_s == 0.5


def test_the_reference_scenarios_keep_their_fixed_start_speed() -> None:
    assert load_scenario("upshift_1_2").start_speed_kmh() == 14.0
    assert load_scenario("upshift_2_3").start_speed_kmh() == 37.0


@pytest.mark.parametrize(
    ("name", "overrides", "rpm"),
    [
        ("upshift_3_4", [], 2800.0),
        # full throttle downhill, light car in 1st: strong acceleration before the request
        ("upshift_1_2", ["scenario.request_input_speed_rpm=2000", "scenario.driver_torque_nm=180",
                         "plant.road_grade_pct=-5", "plant.vehicle_mass_kg=1250"], 2000.0),
        # light throttle up an 8 % grade, heavy car in 5th: the car decelerates into the request
        ("upshift_5_6", ["scenario.request_input_speed_rpm=3500", "scenario.driver_torque_nm=40",
                         "plant.road_grade_pct=8", "plant.vehicle_mass_kg=1900"], 3500.0),
    ],
)
def test_input_speed_at_the_request_matches_the_key_in_closed_loop(name, overrides, rpm) -> None:
    s = load_scenario(name, overrides)
    assert s.request_input_speed_rpm == rpm
    assert abs(_input_speed_rpm_at(name, overrides, s.events[0].t_s) - rpm) < 1.0


def test_decelerating_case_starts_faster_than_the_request_speed() -> None:
    up = load_scenario("upshift_5_6", ["plant.road_grade_pct=8", "scenario.driver_torque_nm=40"])
    down = load_scenario("upshift_5_6", ["plant.road_grade_pct=-5", "scenario.driver_torque_nm=180"])
    at_request = 2800.0 * math.pi / 30.0 / PlantParams().overall_ratio(5) * PlantParams().wheel_radius_m * 3.6
    assert up.start_speed_kmh() > at_request > down.start_speed_kmh()


def test_an_explicit_start_speed_override_replaces_the_solve() -> None:
    s = load_scenario("upshift_3_4", ["scenario.initial_speed_kmh=50"])
    assert s.request_input_speed_rpm == 0.0 and s.start_speed_kmh() == 50.0
    s = load_scenario("upshift_2_3", ["scenario.request_input_speed_rpm=3000"])
    assert s.start_speed_kmh() != 37.0
    for both in (["scenario.initial_speed_kmh=30", "scenario.request_input_speed_rpm=3000"],
                 ["scenario.request_input_speed_rpm=3000", "scenario.initial_speed_kmh=30"]):
        with pytest.raises(ScenarioError, match="not both"):
            load_scenario("upshift_2_3", both)


def test_bad_request_speed_settings_are_one_clear_error() -> None:
    with pytest.raises(ScenarioError, match="not both"):
        parse_scenario('[scenario]\ninitial_speed_kmh = 30.0\nrequest_input_speed_rpm = 2800.0\n'
                       'events = [ { t_s = 0.5, target_gear = 2 } ]\n')
    with pytest.raises(ScenarioError, match=">= 0"):
        load_scenario("upshift_3_4", ["scenario.request_input_speed_rpm=-1"])
    no_shift = parse_scenario('[scenario]\nname = "x"\nrequest_input_speed_rpm = 2800.0\nevents = []\n')
    with pytest.raises(ScenarioError, match="gear event"):
        no_shift.start_speed_kmh()
    unreachable = load_scenario("upshift_1_2", ["scenario.request_input_speed_rpm=300",
                                                "scenario.driver_torque_nm=180"])
    with pytest.raises(ScenarioError, match="start speed"):
        unreachable.start_speed_kmh()


def test_actuator_time_constants_and_noise_seed_are_settable_and_reach_the_plant() -> None:
    keys = set(valid_keys())
    assert {"plant.clutch_actuator_tau_s", "plant.motor_torque_tau_s", "seed"} <= keys
    s = load_scenario("upshift_3_4", ["plant.clutch_actuator_tau_s=0.0325", "plant.motor_torque_tau_s=0.0035"])
    plant = Plant(s.plant, InitialState(gear=3, vehicle_speed_kmh=50.0))
    assert plant._clutch[0].tau_s == 0.0325 and plant._motor.tau_s == 0.0035  # noqa: SLF001

    def readings(seed: int) -> list[float]:
        sc = load_scenario("upshift_3_4", [f"seed={seed}", "plant.speed_noise_std_rpm=5"])
        p = Plant(sc.plant, InitialState(gear=3, vehicle_speed_kmh=50.0), sc.seed)
        return [p.sensors().engine_speed_rpm for _ in range(1)]

    assert readings(1) == readings(1) and readings(1) != readings(2)
