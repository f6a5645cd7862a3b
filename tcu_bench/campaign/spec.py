"""Campaign specs: TOML → :class:`CampaignSpec`, validated before anything runs.

Format (docs/CAMPAIGNS.md has the full description)::

    [campaign]
    name = "envelope"
    description = "..."
    cases = 1000                 # N > 0
    seed = 20261218              # draws are a pure function of (seed, case id, parameter key)
    batch_size = 0               # cases per Dask task; 0 = automatic

    [parameters]                 # any tcu-bench simulate --set key, plus template/controller/ff_error
    template = { grid = ["upshift_1_2", "upshift_2_3"] }
    controller = "hinf"                                  # a plain value: fixed
    "scenario.driver_torque_nm" = { uniform = [40, 180] }
    "plant.input_inertia_kg_m2" = { uniform = [0.75, 1.25], of_nominal = true }
    "plant.clutch_friction_coefficient" = { normal = [0.30, 0.02], bounds = [0.24, 0.36] }
    seed = { integers = [0, 2147483647] }

    [plant]                      # nested tables work too: [parameters.plant] vehicle_mass_kg = {...}

    [limits]                     # KPI name (kpis.json) → bounds; optional target yield
    shift_completed = { equals = true, target_yield = 1.0 }
    inertia_phase_s = { min = 0.32, max = 0.48, target_yield = 0.95 }

Every error is a :class:`SpecError` with a one-line message naming the file and the key.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: keys of a distribution table
DIST_KEYS = frozenset({"uniform", "normal", "bounds", "choice", "weights", "grid", "integers", "of_nominal"})
#: special parameters (not ``--set`` keys)
SPECIAL = ("template", "controller", "ff_error")
CONTROLLERS = ("hinf", "pd")
CAMPAIGN_KEYS = {"name": str, "description": str, "cases": int, "seed": int, "batch_size": int}
LIMIT_KEYS = frozenset({"min", "max", "equals", "target_yield"})


class SpecError(ValueError):
    """A campaign spec is invalid (one-line message: file, key, reason)."""


@dataclass(frozen=True)
class Dist:
    """One parameter's distribution.

    ``kind`` is ``fixed`` (``values[0]``), ``uniform`` (``[lo, hi]``), ``normal`` (``mean, std``
    truncated to ``bounds``), ``integers`` (``[lo, hi]`` inclusive), ``choice`` (``values`` with
    optional ``weights``) or ``grid`` (``values`` enumerated: case ``i`` takes point ``i mod G``
    of the cross product of all grid parameters). ``of_nominal``: numbers are factors of the
    template's nominal value.
    """

    kind: str
    values: tuple[Any, ...] = ()
    bounds: tuple[float, float] | None = None
    weights: tuple[float, ...] | None = None
    of_nominal: bool = False

    def describe(self) -> str:
        f = " × nominal" if self.of_nominal else ""
        if self.kind == "fixed":
            return f"{self.values[0]!r}{f}"
        if self.kind == "uniform":
            return f"uniform [{self.values[0]:g}, {self.values[1]:g}]{f}"
        if self.kind == "normal":
            b = f" in [{self.bounds[0]:g}, {self.bounds[1]:g}]" if self.bounds else ""
            return f"normal({self.values[0]:g}, {self.values[1]:g}){b}{f}"
        if self.kind == "integers":
            return f"integers [{self.values[0]}, {self.values[1]}]"
        return f"{self.kind} {list(self.values)}{f}"


@dataclass(frozen=True)
class Param:
    key: str
    dist: Dist

    @property
    def varied(self) -> bool:
        return self.dist.kind != "fixed"


@dataclass(frozen=True)
class Limit:
    """A pass/fail criterion on one KPI: ``min ≤ x ≤ max`` or ``x == equals``; a missing (None)
    KPI fails. ``target_yield``: the fraction of cases that must pass (reported, default 1)."""

    kpi: str
    min: float | None = None
    max: float | None = None
    equals: Any = None
    target_yield: float = 1.0

    def passes(self, value: Any) -> bool:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return False
        if self.equals is not None:
            return value == self.equals
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        return (self.min is None or value >= self.min) and (self.max is None or value <= self.max)

    def badness(self, value: Any) -> float:
        """How far outside (or how close to) the limit ``value`` is: larger = worse; > 0 fails."""
        if value is None or isinstance(value, str) or (isinstance(value, float) and math.isnan(value)):
            return math.inf
        if self.equals is not None:
            return 1.0 if value != self.equals else -1.0
        lo, hi = self.min, self.max
        if lo is not None and hi is not None:
            mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
            return abs(value - mid) / half - 1.0 if half > 0 else abs(value - mid)
        if hi is not None:
            return (value - hi) / (abs(hi) or 1.0)
        assert lo is not None
        return (lo - value) / (abs(lo) or 1.0)

    def describe(self) -> str:
        if self.equals is not None:
            return f"{self.kpi} = {str(self.equals).lower() if isinstance(self.equals, bool) else self.equals}"
        if self.min is not None and self.max is not None:
            return f"{self.min:g} ≤ {self.kpi} ≤ {self.max:g}"
        if self.max is not None:
            return f"{self.kpi} ≤ {self.max:g}"
        return f"{self.kpi} ≥ {self.min:g}"


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    cases: int
    seed: int
    params: tuple[Param, ...]
    limits: tuple[Limit, ...]
    description: str = ""
    batch_size: int = 0
    source: str = ""
    base_dir: str = "."
    fingerprint: str = field(default="", compare=False)

    def param(self, key: str) -> Param | None:
        for p in self.params:
            if p.key == key:
                return p
        return None

    @property
    def varied(self) -> tuple[Param, ...]:
        return tuple(p for p in self.params if p.varied)

    @property
    def grid_size(self) -> int:
        n = 1
        for p in self.params:
            if p.dist.kind == "grid":
                n *= len(p.dist.values)
        return n

    def with_cases(self, n: int) -> CampaignSpec:
        import dataclasses

        if n <= 0:
            raise SpecError(f"{self.source}: cases must be > 0, got {n}")
        return dataclasses.replace(self, cases=n)


# ----------------------------------------------------------------------------------------------
def _known_kpis() -> list[str]:
    from .. import kpis as K

    extra = ("emulator_commands_rejected", "observer_bound_faults", "tcu_step_p99_ms", "tcu_step_max_ms",
             "torque_rms_error_second_half_nm", "torque_rms_error_second_half_pct")
    out: list[str] = []
    for k in (*K.KPI_KEYS, *K.EXTRA_KPI_KEYS, *getattr(K, "CAMPAIGN_KPI_KEYS", ()), *extra):
        if k not in out:
            out.append(k)
    return out


def _unknown(what: str, key: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(key, valid, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else f"; valid: {', '.join(valid)}"
    return f"unknown {what} {key!r}{hint}"


def _num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))


def _pair(key: str, name: str, v: Any) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == 2 and all(_num(x) for x in v)):
        raise SpecError(f"{key}: {name} must be [low, high] (two numbers), got {v!r}")
    return float(v[0]), float(v[1])


def _parse_dist(key: str, raw: Any) -> Dist:
    if not isinstance(raw, dict):
        if isinstance(raw, list):
            raise SpecError(f"{key}: a list is ambiguous; write {{ choice = [...] }} or {{ grid = [...] }}")
        return Dist("fixed", (raw,))
    bad = sorted(set(raw) - DIST_KEYS)
    if bad:
        raise SpecError(f"{key}: {_unknown('distribution key', bad[0], sorted(DIST_KEYS))}")
    kinds = [k for k in ("uniform", "normal", "choice", "grid", "integers") if k in raw]
    if len(kinds) != 1:
        raise SpecError(f"{key}: give exactly one of uniform, normal, integers, choice, grid (got {kinds or 'none'})")
    kind = kinds[0]
    of_nominal = raw.get("of_nominal", False)
    if not isinstance(of_nominal, bool):
        raise SpecError(f"{key}: of_nominal must be true or false")
    extra = set(raw) - {kind, "of_nominal"} - ({"bounds"} if kind == "normal" else set()) - (
        {"weights"} if kind == "choice" else set())
    if extra:
        raise SpecError(f"{key}: {', '.join(sorted(extra))} does not apply to a {kind} distribution")
    v = raw[kind]
    if kind == "uniform":
        lo, hi = _pair(key, "uniform", v)
        if not lo < hi:
            raise SpecError(f"{key}: empty range uniform [{lo:g}, {hi:g}] (need low < high; a fixed value is a plain number)")
        return Dist(kind, (lo, hi), of_nominal=of_nominal)
    if kind == "normal":
        mean, std = _pair(key, "normal", v)
        if not std > 0:
            raise SpecError(f"{key}: normal needs a standard deviation > 0, got {std:g}")
        bounds = None
        if "bounds" in raw:
            bounds = _pair(key, "bounds", raw["bounds"])
            if not bounds[0] < bounds[1]:
                raise SpecError(f"{key}: empty range bounds [{bounds[0]:g}, {bounds[1]:g}]")
        return Dist(kind, (mean, std), bounds=bounds, of_nominal=of_nominal)
    if kind == "integers":
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
            raise SpecError(f"{key}: integers must be [low, high] (two integers, inclusive), got {v!r}")
        if v[0] > v[1]:
            raise SpecError(f"{key}: empty range integers [{v[0]}, {v[1]}]")
        if of_nominal:
            raise SpecError(f"{key}: of_nominal does not apply to integers")
        return Dist(kind, (int(v[0]), int(v[1])))
    # choice / grid
    if not isinstance(v, list) or not v:
        raise SpecError(f"{key}: {kind} must be a non-empty list of values")
    if any(isinstance(x, (list, dict)) for x in v):
        raise SpecError(f"{key}: {kind} values must be scalars")
    weights = None
    if "weights" in raw:
        w = raw["weights"]
        if not (isinstance(w, list) and len(w) == len(v) and all(_num(x) and x >= 0 for x in w) and sum(w) > 0):
            raise SpecError(f"{key}: weights must be {len(v)} non-negative numbers with a positive sum")
        weights = tuple(float(x) for x in w)
    return Dist(kind, tuple(v), weights=weights, of_nominal=of_nominal)


def _flatten(table: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``[parameters]`` entries as (dotted key, raw value); nested tables that are not
    distributions (no distribution key) are namespaces (``[parameters.plant]``)."""
    out: list[tuple[str, Any]] = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v and not (set(v) & DIST_KEYS):
            out.extend(_flatten(v, key + "."))
        else:
            out.append((key, v))
    return out


def _check_value(key: str, value: Any, want: type) -> None:
    if want in (float, int) and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise SpecError(f"{key}: expects a number, got {value!r}")
    if want is int and isinstance(value, float) and not value.is_integer():
        raise SpecError(f"{key}: expects an integer, got {value!r}")
    if want is bool and not isinstance(value, bool):
        raise SpecError(f"{key}: expects true or false, got {value!r}")
    if want is str and not isinstance(value, str):
        raise SpecError(f"{key}: expects a string, got {value!r}")


def _validate_param(p: Param, base_dir: Path) -> None:
    """Types and ranges of one parameter, checked against the scenario keys and the templates."""
    from plant_emulator.scenario import ScenarioError, valid_keys

    d = p.dist
    if p.key in SPECIAL:
        if d.of_nominal or d.kind in ("uniform", "normal", "integers") and p.key != "ff_error":
            raise SpecError(f"{p.key}: use a plain value, choice or grid")
        values = list(d.values) if d.kind in ("fixed", "choice", "grid") else list(d.values)
        if p.key == "template":
            for v in values:
                if not isinstance(v, str):
                    raise SpecError(f"template: expects scenario names or .toml paths, got {v!r}")
                try:
                    _load_template(v, base_dir)
                except ScenarioError as exc:
                    raise SpecError(f"template: {exc}") from None
        elif p.key == "controller":
            for v in values:
                if v not in CONTROLLERS:
                    raise SpecError(f"controller: expects one of {', '.join(CONTROLLERS)}, got {v!r}")
        else:
            lo_hi = values if d.kind != "normal" else list(d.bounds or ())
            if d.kind == "normal" and d.bounds is None:
                raise SpecError("ff_error: a normal distribution needs bounds inside [0, 1)")
            for v in lo_hi:
                if not _num(v) or not 0.0 <= float(v) < 1.0:
                    raise SpecError(f"ff_error: values must be numbers in [0, 1), got {v!r}")
        return
    keys = valid_keys()
    if p.key not in keys:
        raise SpecError(_unknown("parameter", p.key, keys))
    want = _key_type(p.key)
    if want is tuple:
        raise SpecError(f"{p.key}: tuple-valued keys cannot be varied in a campaign")
    if d.kind in ("uniform", "normal") and want is not float:
        raise SpecError(f"{p.key}: a {d.kind} distribution needs a float key ({p.key} is {want.__name__}; use integers or choice)")
    if d.kind == "integers" and want not in (int, float):
        raise SpecError(f"{p.key}: integers need a numeric key")
    if d.of_nominal and want is not float:
        raise SpecError(f"{p.key}: of_nominal needs a float key")
    if d.kind in ("fixed", "choice", "grid"):
        for v in d.values:
            _check_value(p.key, v, want)


def _key_type(key: str) -> type:
    from plant_emulator.scenario import _key_type as kt

    return kt(key)


_TEMPLATE_CACHE: dict[str, Any] = {}


def resolve_template(name: str, base_dir: str | Path) -> str:
    """A template as given in the spec → the argument for ``--scenario``: packaged names stay
    names; paths are made absolute (relative to the spec file)."""
    looks_like_path = name.endswith(".toml") or "/" in name or "\\" in name
    if not looks_like_path:
        return name
    p = Path(name)
    if not p.is_absolute():
        p = Path(base_dir) / p
    return str(p.resolve())


def _load_template(name: str, base_dir: str | Path):
    from plant_emulator.scenario import load_scenario

    arg = resolve_template(name, base_dir)
    if arg not in _TEMPLATE_CACHE:
        _TEMPLATE_CACHE[arg] = load_scenario(arg)
    return _TEMPLATE_CACHE[arg]


def _parse_limits(table: Any, source: str) -> tuple[Limit, ...]:
    if not isinstance(table, dict):
        raise SpecError(f"{source}: [limits] must be a table")
    known = _known_kpis()
    out = []
    for kpi, raw in table.items():
        if kpi not in known:
            raise SpecError(f"{source}: limits: {_unknown('KPI', kpi, known)}")
        if not isinstance(raw, dict) or not raw:
            raise SpecError(f"{source}: limits.{kpi} must be a table like {{ max = 10 }}")
        bad = sorted(set(raw) - LIMIT_KEYS)
        if bad:
            raise SpecError(f"{source}: limits.{kpi}: {_unknown('key', bad[0], sorted(LIMIT_KEYS))}")
        lo, hi, eq = raw.get("min"), raw.get("max"), raw.get("equals")
        ty = raw.get("target_yield", 1.0)
        for name, v in (("min", lo), ("max", hi)):
            if v is not None and not _num(v):
                raise SpecError(f"{source}: limits.{kpi}.{name} must be a number, got {v!r}")
        if not _num(ty) or not 0.0 <= ty <= 1.0:
            raise SpecError(f"{source}: limits.{kpi}.target_yield must be in [0, 1], got {ty!r}")
        if eq is not None and (lo is not None or hi is not None):
            raise SpecError(f"{source}: limits.{kpi}: give equals or min/max, not both")
        if eq is None and lo is None and hi is None:
            raise SpecError(f"{source}: limits.{kpi}: give min, max or equals")
        if lo is not None and hi is not None and not lo <= hi:
            raise SpecError(f"{source}: limits.{kpi}: empty range min {lo:g} > max {hi:g}")
        out.append(Limit(kpi, None if lo is None else float(lo), None if hi is None else float(hi), eq, float(ty)))
    return tuple(out)


def parse_spec(text: str, source: str = "<spec>", base_dir: str | Path = ".") -> CampaignSpec:
    """Parse and validate a campaign spec; :class:`SpecError` with a one-line reason."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: malformed TOML: {exc}") from None
    top = {"campaign", "parameters", "limits"}
    bad = sorted(set(doc) - top)
    if bad:
        raise SpecError(f"{source}: {_unknown('top-level key', bad[0], sorted(top))}")
    camp = doc.get("campaign")
    if not isinstance(camp, dict):
        raise SpecError(f"{source}: a [campaign] table with cases and seed is required")
    for k, v in camp.items():
        if k not in CAMPAIGN_KEYS:
            raise SpecError(f"{source}: campaign: {_unknown('key', k, list(CAMPAIGN_KEYS))}")
        want = CAMPAIGN_KEYS[k]
        if want is int and (isinstance(v, bool) or not isinstance(v, int)):
            raise SpecError(f"{source}: campaign.{k} must be an integer, got {v!r}")
        if want is str and not isinstance(v, str):
            raise SpecError(f"{source}: campaign.{k} must be a string, got {v!r}")
    for k in ("cases", "seed"):
        if k not in camp:
            raise SpecError(f"{source}: campaign.{k} is required")
    if camp["cases"] <= 0:
        raise SpecError(f"{source}: campaign.cases must be > 0, got {camp['cases']}")
    if camp["seed"] < 0:
        raise SpecError(f"{source}: campaign.seed must be >= 0, got {camp['seed']}")
    if camp.get("batch_size", 0) < 0:
        raise SpecError(f"{source}: campaign.batch_size must be >= 0 (0 = automatic)")
    params_raw = doc.get("parameters", {})
    if not isinstance(params_raw, dict):
        raise SpecError(f"{source}: [parameters] must be a table")
    params = []
    seen = set()
    try:
        for key, raw in _flatten(params_raw):
            if key in seen:
                raise SpecError(f"{key}: given twice")
            seen.add(key)
            p = Param(key, _parse_dist(key, raw))
            _validate_param(p, Path(base_dir))
            params.append(p)
    except SpecError as exc:
        raise SpecError(f"{source}: parameters.{exc}") from None
    if not any(p.key == "template" for p in params):
        raise SpecError(f"{source}: parameters.template is required (a scenario name or .toml path, or a choice/grid of them)")
    limits = _parse_limits(doc.get("limits", {}), source)
    spec = CampaignSpec(
        name=camp.get("name", Path(source).stem), description=camp.get("description", ""),
        cases=camp["cases"], seed=camp["seed"], params=tuple(params), limits=limits,
        batch_size=camp.get("batch_size", 0), source=source, base_dir=str(base_dir),
    )
    _check_bounds_apply(spec)
    import dataclasses

    return dataclasses.replace(spec, fingerprint=fingerprint(doc))


def _check_bounds_apply(spec: CampaignSpec) -> None:
    """Apply each parameter's extreme values to every template through the scenario's own
    override checks, so a value the scenario rejects is a spec error, not a thousand error rows."""
    from plant_emulator.scenario import ScenarioError, apply_overrides

    tp = spec.param("template")
    assert tp is not None
    for tname in tp.dist.values:
        base = _load_template(tname, spec.base_dir)
        for p in spec.params:
            if p.key in SPECIAL:
                continue
            d = p.dist
            if d.kind in ("uniform", "integers"):
                vals = list(d.values)
            elif d.kind == "normal":
                vals = list(d.bounds) if d.bounds else [d.values[0]]
            else:
                vals = list(d.values)
            if d.of_nominal:
                nominal = _nominal(base, p.key)
                vals = [v * nominal for v in vals]
            for v in vals:
                try:
                    apply_overrides(base, [(p.key, v)])
                except ScenarioError as exc:
                    raise SpecError(f"{spec.source}: parameters.{p.key} = {v!r} on template {tname}: {exc}") from None


def _nominal(scenario, key: str) -> float:
    if key == "seed":
        return float(scenario.seed)
    section, _, name = key.partition(".")
    return float(getattr(scenario.plant if section == "plant" else scenario, name))


def fingerprint(doc: dict[str, Any]) -> str:
    """Hash of the spec without ``cases`` and ``batch_size`` (a resumed or extended campaign may
    change those; any other change makes the stored rows stale)."""
    d = json.loads(json.dumps(doc, default=str))
    camp = d.get("campaign", {})
    for k in ("cases", "batch_size", "description"):
        camp.pop(k, None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def load_spec(path: str | Path) -> CampaignSpec:
    p = Path(path)
    if not p.is_file():
        raise SpecError(f"campaign spec not found: {path}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read campaign spec {path}: {exc}") from None
    return parse_spec(text, str(path), p.resolve().parent)
