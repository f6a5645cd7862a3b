"""Scenarios: TOML files describing one run of the emulated car.

Schema (all sections optional except ``[scenario]``; units in the key names)::

    seed = 0                               # sensor-noise seed (deterministic runs)

    [scenario]
    name = "upshift_1_2"
    description = "..."
    duration_s = 3.5                       # run length (the emulator's finished())
    initial_gear = 1                       # 0 = neutral, clutches open, car coasting
    initial_speed_kmh = 21.0
    request_input_speed_rpm = 2800.0       # optional, instead of initial_speed_kmh: the start
                                           # speed is solved so the input speed is this at the
                                           # first gear event (plant_emulator.launch)
    driver_torque_nm = 100.0               # DriverTorqueDemand (T_e + T_m at the input)
    motor_base_torque_nm = 0.0             # HCU split: engine = clip(demand - base, 0, T_e,max)
    inertia_phase_time_ms = 400.0          # InertiaPhaseTimeTarget
    tcu_required = true                    # informational: a TCU must be on the bus
    events = [ { t_s = 0.5, target_gear = 2 } ]          # HCU TargetGear changes
    driver_demand_scale = [ [0.0, 1.0], [2.0, 0.5] ]     # optional: piecewise-linear factor
                                                          # of driver_torque_nm over time
    [plant]                                # overrides of PlantParams fields (true values)
    vehicle_mass_kg = 1500.0

    [[faults]]                             # see plant_emulator.faults
    kind = "drop"
    target = "EMS_Engine"
    start_s = 1.0
    duration_s = 0.05

Packaged scenarios live in ``plant_emulator.scenarios`` (the ``scenarios/`` folder) and are
loaded by name through :mod:`importlib.resources`; any other argument is a file path.

``--set KEY=VALUE`` (:func:`apply_overrides`) changes any scalar by dotted key: ``seed``,
``scenario.<field>`` and ``plant.<PlantParams field>`` (tuples as comma-separated numbers).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Mapping

from .errors import ScenarioError
from .faults import Fault, FaultError
from .params import GEAR_COUNT, PlantParams, check_bounds

PACKAGE = "plant_emulator.scenarios"


@dataclass(frozen=True)
class GearEvent:
    t_s: float
    target_gear: int


@dataclass(frozen=True)
class Scenario:
    """One run: initial state, driver inputs over time, plant parameters and faults."""

    name: str
    description: str = ""
    duration_s: float = 3.5
    initial_gear: int = 1
    initial_speed_kmh: float = 21.0
    request_input_speed_rpm: float = 0.0  # > 0: start speed solved from it (start_speed_kmh)
    driver_torque_nm: float = 100.0
    motor_base_torque_nm: float = 0.0
    inertia_phase_time_ms: float = 400.0
    tcu_required: bool = True
    events: tuple[GearEvent, ...] = ()
    driver_demand_scale: tuple[tuple[float, float], ...] = ()
    plant: PlantParams = field(default_factory=PlantParams)
    faults: tuple[Fault, ...] = ()
    seed: int = 0
    source: str = ""

    # ------------------------------------------------------------------ time functions
    def target_gear_at(self, t_s: float) -> int:
        gear = self.initial_gear
        for ev in self.events:
            if t_s + 1e-9 >= ev.t_s:
                gear = ev.target_gear
            else:
                break
        return gear

    def driver_demand_at(self, t_s: float) -> float:
        pts = self.driver_demand_scale
        if not pts:
            return self.driver_torque_nm
        if t_s <= pts[0][0]:
            f = pts[0][1]
        elif t_s >= pts[-1][0]:
            f = pts[-1][1]
        else:
            f = pts[-1][1]
            for (t0, f0), (t1, f1) in zip(pts, pts[1:]):
                if t0 <= t_s < t1:
                    f = f0 + (f1 - f0) * (t_s - t0) / (t1 - t0) if t1 > t0 else f1
                    break
        return self.driver_torque_nm * f

    def start_speed_kmh(self) -> float:
        """Vehicle speed at ``t = 0``: ``initial_speed_kmh``, or with ``request_input_speed_rpm``
        set the speed solved so the input speed at the shift request equals it
        (:func:`plant_emulator.launch.solve_start_speed_kmh`)."""
        if self.request_input_speed_rpm <= 0.0:
            return self.initial_speed_kmh
        from .launch import request_time_s, solve_start_speed_kmh

        t_req = request_time_s(self.initial_gear, self.events)
        if t_req is None or self.initial_gear == 0:
            raise ScenarioError(
                f"scenario {self.name!r}: request_input_speed_rpm needs an initial gear 1..{GEAR_COUNT} "
                "and a gear event that changes it"
            )
        v = solve_start_speed_kmh(self.plant, self.initial_gear, self.request_input_speed_rpm, t_req,
                                  self.driver_demand_at, self.motor_base_torque_nm)
        if not 0.0 < v <= 250.0:
            raise ScenarioError(
                f"scenario {self.name!r}: an input speed of {self.request_input_speed_rpm:g} rpm at the "
                f"request ({t_req:g} s) needs a start speed of {v:.1f} km/h (must be 0..250)"
            )
        return v

    @property
    def coast(self) -> bool:
        """Neutral start: both shafts in neutral, clutches open."""
        return self.initial_gear == 0


# ----------------------------------------------------------------------------------------------
# override keys
# ----------------------------------------------------------------------------------------------
#: scalar ``scenario.*`` keys and their types
SCENARIO_KEYS: dict[str, type] = {
    "name": str,
    "description": str,
    "duration_s": float,
    "initial_gear": int,
    "initial_speed_kmh": float,
    "request_input_speed_rpm": float,
    "driver_torque_nm": float,
    "motor_base_torque_nm": float,
    "inertia_phase_time_ms": float,
    "tcu_required": bool,
}
_PLANT_TYPES: dict[str, type] = {f.name: type(getattr(PlantParams(), f.name)) for f in dataclasses.fields(PlantParams)}


def valid_keys() -> list[str]:
    """Every dotted key ``--set`` accepts."""
    return (["seed"] + [f"scenario.{k}" for k in SCENARIO_KEYS] + [f"plant.{k}" for k in _PLANT_TYPES])


def _key_type(key: str) -> type:
    if key == "seed":
        return int
    section, _, name = key.partition(".")
    if section == "scenario" and name in SCENARIO_KEYS:
        return SCENARIO_KEYS[name]
    if section == "plant" and name in _PLANT_TYPES:
        return _PLANT_TYPES[name]
    close = difflib.get_close_matches(key, valid_keys(), n=5, cutoff=0.3)
    hint = f"closest: {', '.join(close)}; " if close else ""
    raise ScenarioError(f"unknown key {key!r}; {hint}--list-keys lists all {len(valid_keys())}")


_TYPE_NAMES = {float: "float", int: "int", bool: "bool (true/false)", str: "string", tuple: "comma-separated numbers"}


def _coerce(key: str, want: type, value: Any, default_len: int | None = None) -> Any:
    """Coerce a TOML value or a ``--set`` string to ``want``; ScenarioError on mismatch."""
    def bad(why: str = "") -> ScenarioError:
        return ScenarioError(
            f"key {key!r} expects {_TYPE_NAMES.get(want, want.__name__)}, got {value!r}" + (f" ({why})" if why else "")
        )

    if want is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in ("true", "1", "yes", "on", "false", "0", "no", "off"):
            return value.strip().lower() in ("true", "1", "yes", "on")
        raise bad()
    if want is str:
        if isinstance(value, str):
            return value
        raise bad()
    if want is tuple:
        items = value.split(",") if isinstance(value, str) else value
        if not isinstance(items, (list, tuple)):
            raise bad()
        try:
            out = tuple(float(v) for v in items)
        except (TypeError, ValueError):
            raise bad() from None
        if default_len is not None and len(out) != default_len:
            raise bad(f"need {default_len} values")
        return out
    if isinstance(value, bool):
        raise bad()
    if want is int:
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                f = float(value)
            except ValueError:
                raise bad() from None
            if f.is_integer():
                return int(f)
        raise bad()
    if want is float:
        if isinstance(value, (int, float)):
            v = float(value)
        elif isinstance(value, str):
            try:
                v = float(value)
            except ValueError:
                raise bad() from None
        else:
            raise bad()
        if math.isnan(v):
            raise bad("not a number")
        return v
    raise bad()


#: physical / DBC bounds of the numeric ``scenario.*`` keys: (low, high, unit)
SCENARIO_BOUNDS: dict[str, tuple[float, float, str]] = {
    "duration_s": (0.0, 3600.0, "s"),  # low bound exclusive
    "driver_torque_nm": (-200.0, 320.0, "N·m"),  # DBC DriverTorqueDemand
    "motor_base_torque_nm": (-200.0, 320.0, "N·m"),
    "inertia_phase_time_ms": (0.0, 1275.0, "ms"),  # DBC InertiaPhaseTimeTarget
}


def _check_scenario(s: Scenario) -> Scenario:
    if not 0 < s.duration_s <= SCENARIO_BOUNDS["duration_s"][1]:
        raise ScenarioError(f"scenario.duration_s = {s.duration_s:g} is out of range: allowed (0, 3600] s")
    for key in ("driver_torque_nm", "motor_base_torque_nm", "inertia_phase_time_ms"):
        lo, hi, unit = SCENARIO_BOUNDS[key]
        v = getattr(s, key)
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ScenarioError(f"scenario.{key} = {v:g} is out of range: allowed [{lo:g}, {hi:g}] {unit}")
    if s.seed < 0:
        raise ScenarioError(f"seed = {s.seed} is out of range: allowed 0 or more")
    try:
        check_bounds(s.plant)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    if not 0 <= s.initial_gear <= GEAR_COUNT:
        raise ScenarioError(f"scenario {s.name!r}: initial_gear must be 0..{GEAR_COUNT}, got {s.initial_gear}")
    if not 0 <= s.initial_speed_kmh <= 250:
        raise ScenarioError(f"scenario {s.name!r}: initial_speed_kmh must be 0..250, got {s.initial_speed_kmh}")
    if s.request_input_speed_rpm < 0:
        raise ScenarioError(f"scenario {s.name!r}: request_input_speed_rpm must be >= 0 (0 = use "
                            f"initial_speed_kmh), got {s.request_input_speed_rpm}")
    for ev in s.events:
        if not 0 <= ev.t_s <= s.duration_s:
            raise ScenarioError(f"scenario {s.name!r}: event t_s must be in [0, duration_s = {s.duration_s:g}] s, "
                                f"got {ev.t_s:g}")
        if not 0 <= ev.target_gear <= GEAR_COUNT:
            raise ScenarioError(f"scenario {s.name!r}: event target_gear must be 0..{GEAR_COUNT}, got {ev.target_gear}")
    return s


def apply_overrides(scenario: Scenario, overrides: Iterable[str | tuple[str, Any]]) -> Scenario:
    """Apply ``KEY=VALUE`` strings (or ``(key, value)`` pairs) by dotted key."""
    plant_changes: dict[str, Any] = {}
    top: dict[str, Any] = {}
    for item in overrides:
        if isinstance(item, str):
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep or not key:
                raise ScenarioError(f"override {item!r} is not KEY=VALUE (e.g. plant.vehicle_mass_kg=1700); "
                                    "--list-keys lists the keys")
            value: Any = raw.strip()
        else:
            key, value = item
        want = _key_type(key)
        section, _, name = key.partition(".")
        if key == "seed":
            top["seed"] = _coerce(key, int, value)
        elif section == "scenario":
            top[name] = _coerce(key, want, value)
        else:
            default_len = len(getattr(scenario.plant, name)) if want is tuple else None
            plant_changes[name] = _coerce(key, want, value, default_len)
    if "initial_speed_kmh" in top:  # an explicit start speed replaces a solved one
        if top.get("request_input_speed_rpm", 0.0) > 0:
            raise ScenarioError("give scenario.initial_speed_kmh or scenario.request_input_speed_rpm, not both")
        top["request_input_speed_rpm"] = 0.0
    plant = dataclasses.replace(scenario.plant, **plant_changes) if plant_changes else scenario.plant
    return _check_scenario(dataclasses.replace(scenario, plant=plant, **top))


# ----------------------------------------------------------------------------------------------
# loading
# ----------------------------------------------------------------------------------------------
def list_scenarios() -> list[str]:
    """Names of the packaged scenarios."""
    root = resources.files(PACKAGE)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def _read_source(name_or_path: str) -> tuple[str, str]:
    """(text, source label) of a packaged scenario name or a file path."""
    path = Path(name_or_path)
    looks_like_path = path.suffix == ".toml" or "/" in name_or_path or "\\" in name_or_path
    if not looks_like_path:
        res = resources.files(PACKAGE).joinpath(f"{name_or_path}.toml")
        if res.is_file():
            return res.read_text(encoding="utf-8"), f"{name_or_path}.toml (packaged)"
        if not path.is_file():
            raise ScenarioError(
                f"unknown scenario {name_or_path!r}; packaged scenarios: {', '.join(list_scenarios())} "
                "(or give a path to a .toml file)"
            )
    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {name_or_path}")
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc}") from None


def _table(doc: Mapping[str, Any], name: str, source: str) -> dict[str, Any]:
    value = doc.get(name, {})
    if not isinstance(value, dict):
        raise ScenarioError(f"{source}: [{name}] must be a table")
    return value


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Build a :class:`Scenario` from TOML text."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: malformed TOML: {exc}") from None
    allowed_top = {"seed", "scenario", "plant", "faults"}
    unknown = sorted(set(doc) - allowed_top)
    if unknown:
        raise ScenarioError(f"{source}: unknown top-level key(s) {', '.join(unknown)}; valid: {', '.join(sorted(allowed_top))}")
    sc = _table(doc, "scenario", source)
    kwargs: dict[str, Any] = {}
    try:
        for key, value in sc.items():
            if key in SCENARIO_KEYS:
                kwargs[key] = _coerce(f"scenario.{key}", SCENARIO_KEYS[key], value)
            elif key == "events":
                kwargs["events"] = _parse_events(value)
            elif key == "driver_demand_scale":
                kwargs["driver_demand_scale"] = _parse_profile(value)
            else:
                _key_type(f"scenario.{key}")  # raises with the valid keys
        plant_over = _table(doc, "plant", source)
        changes = {}
        base = PlantParams()
        for key, value in plant_over.items():
            want = _key_type(f"plant.{key}")
            changes[key] = _coerce(f"plant.{key}", want, value, len(getattr(base, key)) if want is tuple else None)
        kwargs["plant"] = dataclasses.replace(base, **changes)
        if "seed" in doc:
            kwargs["seed"] = _coerce("seed", int, doc["seed"])
        faults_raw = doc.get("faults", [])
        if not isinstance(faults_raw, list):
            raise ScenarioError("faults must be an array of tables ([[faults]])")
        faults = []
        for i, entry in enumerate(faults_raw):
            try:
                faults.append(Fault.from_dict(entry))
            except FaultError as exc:
                raise ScenarioError(f"faults[{i}]: {exc}") from None
        kwargs["faults"] = tuple(faults)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    if "initial_speed_kmh" in kwargs and kwargs.get("request_input_speed_rpm", 0.0) > 0:
        raise ScenarioError(f"{source}: give scenario.initial_speed_kmh or scenario.request_input_speed_rpm, not both")
    kwargs.setdefault("name", Path(source.split(" ")[0]).stem)
    return _check_scenario(Scenario(source=source, **kwargs))


def _parse_events(value: Any) -> tuple[GearEvent, ...]:
    if not isinstance(value, list):
        raise ScenarioError("scenario.events must be an array of {t_s, target_gear} tables")
    out = []
    for ev in value:
        if not isinstance(ev, dict) or set(ev) != {"t_s", "target_gear"}:
            raise ScenarioError(f"scenario.events entry {ev!r} must be {{t_s = <s>, target_gear = <0..6>}}")
        out.append(GearEvent(_coerce("events.t_s", float, ev["t_s"]), _coerce("events.target_gear", int, ev["target_gear"])))
    return tuple(sorted(out, key=lambda e: e.t_s))


def _parse_profile(value: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list) or not all(isinstance(p, list) and len(p) == 2 for p in value):
        raise ScenarioError("scenario.driver_demand_scale must be an array of [t_s, factor] pairs")
    pts = tuple((_coerce("driver_demand_scale.t_s", float, t), _coerce("driver_demand_scale.factor", float, f)) for t, f in value)
    if any(b[0] < a[0] for a, b in zip(pts, pts[1:])):
        raise ScenarioError("scenario.driver_demand_scale times must be increasing")
    return pts


def load_scenario(name_or_path: str, overrides: Iterable[str] = ()) -> Scenario:
    """Load a packaged scenario by name (``upshift_1_2``) or a TOML file by path, then apply
    ``KEY=VALUE`` overrides. Raises :class:`ScenarioError` with a one-line reason."""
    text, source = _read_source(name_or_path)
    return apply_overrides(parse_scenario(text, source), overrides)
