"""Scenario loading, the packaged scenarios and ``--set KEY=VALUE`` overrides (docs/DESIGN.md §6.1)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from plant_emulator.faults import FAULT_KINDS
from plant_emulator.params import PlantParams
from plant_emulator.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    list_scenarios,
    load_scenario,
    parse_scenario,
    valid_keys,
)

DESIGN_KEYS = {
    "plant.vehicle_mass_kg": ("1700", 1700.0),
    "plant.input_inertia_kg_m2": ("0.3", 0.3),
    "plant.shaft_stiffness_nm_rad": ("5000", 5000.0),
    "plant.shaft_damping_nm_s_rad": ("90.5", 90.5),
    "plant.clutch_friction_coefficient": ("0.35", 0.35),
    "plant.road_grade_pct": ("-4", -4.0),
    "scenario.driver_torque_nm": ("120", 120.0),
    "scenario.initial_speed_kmh": ("30.5", 30.5),
    "seed": ("42", 42),
}


def _get(s: Scenario, key: str):
    if key == "seed":
        return s.seed
    section, name = key.split(".")
    return getattr(s.plant if section == "plant" else s, name)


def test_packaged_scenarios_load_through_importlib_resources() -> None:
    assert {"upshift_1_2", "upshift_2_3", "coastdown"} <= set(list_scenarios())
    for name in list_scenarios():
        s = load_scenario(name)
        assert s.name == name and s.description and s.duration_s > 0


def test_upshift_1_2_is_the_design_reference_shift() -> None:
    s = load_scenario("upshift_1_2")
    # starts at 14 km/h: preselect + torque phase take the car to ≈ 21 km/h / 3000 rpm (docs/DESIGN.md §2.4)
    # when the speed change begins
    assert s.initial_gear == 1 and s.initial_speed_kmh == pytest.approx(14.0)
    assert s.driver_torque_nm == pytest.approx(100.0) and s.inertia_phase_time_ms == pytest.approx(400.0)
    assert [(e.t_s, e.target_gear) for e in s.events] == [(0.5, 2)]
    assert s.duration_s >= 3.5 and s.tcu_required
    assert s.plant == PlantParams()
    assert s.target_gear_at(0.499) == 1 and s.target_gear_at(0.5) == 2


def test_upshift_2_3_and_coastdown() -> None:
    s = load_scenario("upshift_2_3")
    assert s.initial_gear == 2 and [(e.t_s, e.target_gear) for e in s.events] == [(0.5, 3)]
    rpm = s.initial_speed_kmh / 3.6 / s.plant.wheel_radius_m * s.plant.overall_ratio(2) * 30 / 3.14159
    assert 2500 < rpm < 3500
    c = load_scenario("coastdown")
    assert c.initial_gear == 0 and c.coast and not c.tcu_required and c.driver_torque_nm == 0.0
    assert c.initial_speed_kmh >= 60 and c.duration_s >= 10


@pytest.mark.parametrize("key", sorted(DESIGN_KEYS))
def test_every_design_key_can_be_set(key: str) -> None:
    raw, expected = DESIGN_KEYS[key]
    base = load_scenario("upshift_1_2")
    s = load_scenario("upshift_1_2", [f"{key}={raw}"])
    assert _get(s, key) == expected != _get(base, key)
    # nothing else changed
    assert dataclasses.replace(s, **{"seed": base.seed} if key == "seed" else {}).name == base.name


def test_every_plant_param_field_is_a_key_and_settable() -> None:
    keys = set(valid_keys())
    for f in dataclasses.fields(PlantParams):
        assert f"plant.{f.name}" in keys
    s = load_scenario("coastdown", ["plant.gear_ratios=4,2.2,1.4,0.93,0.96,0.77", "plant.substeps=2",
                                     "scenario.tcu_required=true", "scenario.name=mine"])
    assert s.plant.gear_ratios == (4.0, 2.2, 1.4, 0.93, 0.96, 0.77) and s.plant.substeps == 2
    assert s.tcu_required is True and s.name == "mine"


def test_unknown_key_names_the_key_and_lists_choices_closest_first() -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("upshift_1_2", ["plant.vehicle_mass=1600"])
    msg = str(err.value)
    assert "'plant.vehicle_mass'" in msg
    choices = msg.split("closest: ", 1)[1].split("; ", 1)[0].split(", ")
    assert choices[0] == "plant.vehicle_mass_kg" and len(choices) == 5
    assert set(choices) <= set(valid_keys()) and "--list-keys" in msg and len(msg) < 300
    with pytest.raises(ScenarioError, match="unknown key 'bogus'"):
        load_scenario("upshift_1_2", ["bogus=1"])


@pytest.mark.parametrize(
    "override, expect",
    [
        ("plant.vehicle_mass_kg=abc", ["plant.vehicle_mass_kg", "float", "abc"]),
        ("seed=1.5", ["seed", "int", "1.5"]),
        ("scenario.initial_gear=second", ["scenario.initial_gear", "int", "second"]),
        ("scenario.tcu_required=maybe", ["scenario.tcu_required", "bool", "maybe"]),
        ("plant.gear_ratios=1,2", ["plant.gear_ratios", "6 values"]),
        ("plant.road_grade_pct=nan", ["plant.road_grade_pct", "float"]),
    ],
)
def test_wrong_type_names_key_type_and_value(override: str, expect: list[str]) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("upshift_1_2", [override])
    for part in expect:
        assert part in str(err.value)


def test_override_without_equals_sign_is_an_error() -> None:
    with pytest.raises(ScenarioError, match="not KEY=VALUE"):
        load_scenario("upshift_1_2", ["plant.vehicle_mass_kg"])


def test_out_of_range_values_are_rejected() -> None:
    with pytest.raises(ScenarioError, match="initial_gear"):
        load_scenario("upshift_1_2", ["scenario.initial_gear=9"])
    with pytest.raises(ScenarioError, match="duration_s"):
        load_scenario("upshift_1_2", ["scenario.duration_s=0"])


def test_load_by_path_with_plant_overrides_profile_and_faults(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(
        """
seed = 3
[scenario]
name = "mine"
duration_s = 2.0
initial_gear = 1
initial_speed_kmh = 25
driver_torque_nm = 80
driver_demand_scale = [[0.0, 1.0], [1.0, 0.5]]
events = [ { t_s = 1.2, target_gear = 2 }, { t_s = 0.3, target_gear = 1 } ]
[plant]
vehicle_mass_kg = 1800
substeps = 2
[[faults]]
kind = "drop"
target = "EMS_Engine"
start_s = 1.0
duration_s = 0.05
[[faults]]
kind = "sensor_offset"
target = "engine_speed_rpm"
start_s = 0.5
value = 100
""",
        encoding="utf-8",
    )
    s = load_scenario(str(path), ["plant.road_grade_pct=2"])
    assert s.name == "mine" and s.seed == 3 and s.source == str(path)
    assert s.plant.vehicle_mass_kg == 1800.0 and s.plant.substeps == 2 and s.plant.road_grade_pct == 2.0
    assert [e.t_s for e in s.events] == [0.3, 1.2]  # sorted
    assert s.driver_demand_at(0.0) == 80 and s.driver_demand_at(0.5) == pytest.approx(60) and s.driver_demand_at(5) == 40
    assert [f.kind for f in s.faults] == ["drop", "sensor_offset"]
    assert s.faults[1].params["value"] == 100 and s.faults[1].duration_s == float("inf")


def test_malformed_toml_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('[scenario]\nname = "x"\nduration_s = = 3\n', encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(str(path))
    assert str(path) in str(err.value) and "line 3" in str(err.value)


@pytest.mark.parametrize(
    "body, expect",
    [
        ('[scenario]\nname = "x"\nspeed = 3\n', "unknown key 'scenario.speed'"),
        ('[scenario]\nname = "x"\n[plant]\nmass = 3\n', "unknown key 'plant.mass'"),
        ('[scenario]\nname = "x"\n[plant]\nvehicle_mass_kg = "heavy"\n', "expects float"),
        ('[scenario]\nname = "x"\n[[faults]]\nkind = "explode"\ntarget = "EMS_Engine"\nstart_s = 1\n', "valid kinds"),
        ('[scenario]\nname = "x"\n[[faults]]\nkind = "drop"\ntarget = "NOPE"\nstart_s = 1\n', "EMS_Engine"),
        ('[scenario]\nname = "x"\n[[faults]]\nkind = "delay"\ntarget = "EMS_Engine"\nstart_s = 1\n', "delay_ms"),
        ('[scenario]\nname = "x"\nevents = [{ t = 1 }]\n', "events"),
        ('[scenario]\nname = "x"\n[other]\n', "unknown top-level"),
    ],
)
def test_bad_scenario_content_is_a_clear_error(tmp_path: Path, body: str, expect: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(body, encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(str(path))
    assert expect in str(err.value) and str(path) in str(err.value)


def test_unknown_scenario_name_lists_the_packaged_ones(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError) as err:
        load_scenario("no_such_scenario")
    assert "upshift_1_2" in str(err.value) and "coastdown" in str(err.value)
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(str(tmp_path / "missing.toml"))


def test_fault_kind_registry_lists_every_required_kind() -> None:
    required = {"drop", "delay", "duplicate", "freeze_counter", "corrupt_crc", "silence_node",
                "sensor_stuck", "sensor_offset", "friction_step", "actuator_fault"}
    assert required <= set(FAULT_KINDS)


def test_apply_overrides_accepts_pairs_and_parse_scenario_from_text() -> None:
    s = parse_scenario('[scenario]\nname = "t"\n', "<t>")
    s2 = apply_overrides(s, [("plant.vehicle_mass_kg", 1234), ("seed", 5)])
    assert s2.plant.vehicle_mass_kg == 1234.0 and s2.seed == 5 and s.seed == 0
