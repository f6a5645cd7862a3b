"""Deterministic case draws.

Case ``i`` is a pure function of ``(campaign seed, i)``: each random parameter takes its own
stream ``numpy.random.SeedSequence(seed, spawn_key=(i, crc32(key)))`` (PCG64), so a case does not
depend on N, on the worker count, on the order the cases run in, nor on the other parameters
(adding a parameter to a spec does not move the draws of the others). Grid parameters enumerate
their cross product: case ``i`` takes grid point ``i mod G`` (row-major in spec order), so with N a
multiple of G every point gets exactly N/G cases.

Drawn floats are rounded to 9 significant digits: the value in the results table, the value the
case ran with and the value in its reproduce command are the same number.
"""

from __future__ import annotations

import math
import shlex
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from .spec import SPECIAL, CampaignSpec, Dist, _load_template, _nominal, resolve_template

SIGNIFICANT_DIGITS = 9


@dataclass(frozen=True)
class Case:
    """One drawn case: the run's inputs and the values of every spec parameter."""

    case_id: int
    template: str  # argument for --scenario (packaged name or absolute path)
    controller: str
    ff_error: float
    overrides: tuple[str, ...]  # KEY=VALUE, in spec order
    values: dict[str, Any]  # parameter key → value (template as written in the spec)

    def reproduce(self) -> str:
        """``tcu-bench simulate …`` that reruns this case (append ``--out DIR``)."""
        parts = ["tcu-bench", "simulate", "--scenario", self.template, "--controller", self.controller,
                 "--ff-error", repr(float(self.ff_error))]
        for o in self.overrides:
            parts += ["--set", o]
        return " ".join(shlex.quote(p) for p in parts)


def _round(x: float) -> float:
    if x == 0.0 or not math.isfinite(x):
        return float(x)
    return float(f"{x:.{SIGNIFICANT_DIGITS}g}")


def _rng(seed: int, case_id: int, key: str) -> np.random.Generator:
    ss = np.random.SeedSequence(seed, spawn_key=(case_id, zlib.crc32(key.encode())))
    return np.random.Generator(np.random.PCG64(ss))


def _sample(d: Dist, rng: np.random.Generator) -> Any:
    if d.kind == "uniform":
        lo, hi = d.values
        return lo + (hi - lo) * rng.random()
    if d.kind == "normal":
        mean, std = d.values
        if d.bounds is None:
            return mean + std * rng.standard_normal()
        from scipy.stats import truncnorm

        a, b = (d.bounds[0] - mean) / std, (d.bounds[1] - mean) / std
        return float(truncnorm.ppf(rng.random(), a, b, loc=mean, scale=std))
    if d.kind == "integers":
        return int(rng.integers(d.values[0], d.values[1], endpoint=True))
    if d.kind == "choice":
        if d.weights is None:
            return d.values[int(rng.integers(len(d.values)))]
        w = np.asarray(d.weights, dtype=float)
        cum = np.cumsum(w / w.sum())
        return d.values[min(int(np.searchsorted(cum, rng.random(), side="right")), len(d.values) - 1)]
    raise AssertionError(d.kind)


def _format(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def grid_point(spec: CampaignSpec, case_id: int) -> dict[str, Any]:
    """Values of the grid parameters for ``case_id`` (row-major over the spec order)."""
    grids = [p for p in spec.params if p.dist.kind == "grid"]
    idx = case_id % spec.grid_size
    out: dict[str, Any] = {}
    for p in reversed(grids):
        n = len(p.dist.values)
        out[p.key] = p.dist.values[idx % n]
        idx //= n
    return out


def draw_case(spec: CampaignSpec, case_id: int) -> Case:
    """The ``case_id``-th case of ``spec`` (independent of N and of every other case)."""
    if case_id < 0:
        raise ValueError("case ids are >= 0")
    grid = grid_point(spec, case_id)
    values: dict[str, Any] = {}
    for p in spec.params:
        d = p.dist
        if d.kind == "fixed":
            v = d.values[0]
        elif d.kind == "grid":
            v = grid[p.key]
        else:
            v = _sample(d, _rng(spec.seed, case_id, p.key))
        values[p.key] = v
    template_arg = resolve_template(values["template"], spec.base_dir)
    base = _load_template(values["template"], spec.base_dir)
    overrides: list[str] = []
    for p in spec.params:
        if p.key in SPECIAL:
            continue
        v = values[p.key]
        if p.dist.of_nominal:
            v = float(v) * _nominal(base, p.key)
        if isinstance(v, float) or (p.dist.kind in ("uniform", "normal")):
            v = _round(float(v))
        if isinstance(v, int) and not isinstance(v, bool) and _is_float_key(p.key):
            v = float(v)
        values[p.key] = v
        overrides.append(f"{p.key}={_format(v)}")
    ff = values.get("ff_error", 0.0)
    ff = _round(float(ff))
    if "ff_error" in values:
        values["ff_error"] = ff
    return Case(case_id, template_arg, str(values.get("controller", "hinf")), ff, tuple(overrides), values)


def _is_float_key(key: str) -> bool:
    from .spec import _key_type

    return _key_type(key) is float
