"""Design files: what the offline design (:mod:`tcu_design`) computed, loaded by the runtime.

One JSON file per upshift, ``tcu_service/designs/upshift_<n>_<n+1>.json`` (package data), made by
``tcu-service design --all``. The runtime reads it with numpy only: no synthesis, no pole
placement, no robustness sweep at start-up.

Format (``format_version`` 1)::

    {"format": "tcu-design", "format_version": 1,
     "from_gear": 1, "to_gear": 2, "ts_s": 0.01,
     "calibration_sha256": "…",   # calibration_hash() of the Calibration it was made from
     "model_sha256": "…",         # hash of the control-oriented plant model (tcu_design.model)
     "generator": "…",
     "params": {"<group>.<name>": number | string | [numbers], …},
     "arrays": {"<group>.<name>": {"shape": [r, c], "data": [row-major floats]}, …}}

Names are flat and dotted by group (``hinf.A``, ``observer.slipping.L``, ``pd.kp_slip``,
``driveline.j_in``, ``hinf.gamma``); a design adds a named array or parameter by putting it in
the two dictionaries, and a reader that does not know a name ignores it. Floats are written with
Python's shortest round-trip ``repr``, so loading gives bit-identical values.

A file that is missing, unreadable, of another format version, for another gear pair or sample
time, or made from another calibration (stale hash) raises :class:`DesignFileError`, whose message
names the command that regenerates the files.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from tcu_service.calibration import GEAR_COUNT, NOMINAL, Calibration

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "REGENERATE_COMMAND",
    "DesignFileError",
    "GearPairDesign",
    "calibration_hash",
    "canonical_hash",
    "default_design_dir",
    "design_filename",
    "gear_pairs",
    "load_design",
    "load_designs",
    "read_design",
    "write_design",
]

FORMAT = "tcu-design"
FORMAT_VERSION = 1
REGENERATE_COMMAND = "tcu-service design --all"
#: Environment variable naming another directory of design files (tests, calibration work).
DESIGN_DIR_ENV = "TCU_DESIGN_DIR"

Param = float | int | str | list[float] | list[int]


class DesignFileError(RuntimeError):
    """A design file is missing, unreadable or does not match the running calibration."""


def canonical_hash(obj: Any) -> str:
    """SHA-256 of the canonical JSON of ``obj`` (sorted keys, floats as shortest ``repr``)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def calibration_hash(cal: Calibration) -> str:
    """Hash of every field of a :class:`Calibration` (nested dataclasses included)."""
    return canonical_hash(dataclasses.asdict(cal))


def gear_pairs() -> tuple[tuple[int, int], ...]:
    """The upshifts that have a design file: ``(1, 2) … (5, 6)``."""
    return tuple((g, g + 1) for g in range(1, GEAR_COUNT))


def design_filename(from_gear: int, to_gear: int) -> str:
    """``upshift_<from>_<to>.json``."""
    return f"upshift_{from_gear}_{to_gear}.json"


def default_design_dir() -> Path:
    """Where the runtime reads design files: ``$TCU_DESIGN_DIR`` or the package's ``designs/``."""
    env = os.environ.get(DESIGN_DIR_ENV)
    if env:
        return Path(env)
    return Path(str(resources.files("tcu_service") / "designs"))


@dataclass(frozen=True, eq=False)
class GearPairDesign:
    """Contents of one design file.

    Attributes
    ----------
    from_gear, to_gear : int
    ts_s : float
        Sample time the design is for (s).
    calibration_sha256, model_sha256 : str
        Hashes of the calibration and of the plant model it was made from.
    params : Mapping[str, Param]
        Named scalars, strings and short lists (``group.name``).
    arrays : Mapping[str, numpy.ndarray]
        Named read-only float arrays (``group.name``).
    generator : str
        What made it (free text).
    """

    from_gear: int
    to_gear: int
    ts_s: float
    calibration_sha256: str
    model_sha256: str
    params: Mapping[str, Param] = field(default_factory=dict)
    arrays: Mapping[str, np.ndarray] = field(default_factory=dict)
    generator: str = ""

    def array(self, name: str) -> np.ndarray:
        """Named array; :class:`DesignFileError` if the file has none of that name."""
        try:
            return self.arrays[name]
        except KeyError:
            raise DesignFileError(f"design {self.label} has no array {name!r}; "
                                  f"regenerate with `{REGENERATE_COMMAND}`") from None

    def param(self, name: str) -> Any:
        """Named parameter; :class:`DesignFileError` if the file has none of that name."""
        try:
            return self.params[name]
        except KeyError:
            raise DesignFileError(f"design {self.label} has no parameter {name!r}; "
                                  f"regenerate with `{REGENERATE_COMMAND}`") from None

    def group(self, prefix: str) -> dict[str, Any]:
        """Parameters ``prefix.<name>`` as ``{name: value}`` (one level)."""
        p = prefix + "."
        return {k[len(p):]: v for k, v in self.params.items() if k.startswith(p) and "." not in k[len(p):]}

    @property
    def label(self) -> str:
        return f"{self.from_gear}->{self.to_gear}"

    def to_json(self) -> dict[str, Any]:
        """The file's JSON object (see the module docstring)."""
        arrays = {}
        for name in sorted(self.arrays):
            a = np.asarray(self.arrays[name], dtype=float)
            if not np.all(np.isfinite(a)):
                raise ValueError(f"array {name!r} of design {self.label} is not finite")
            arrays[name] = {"shape": list(a.shape), "data": [float(x) for x in a.ravel()]}
        params = {}
        for name in sorted(self.params):
            v = self.params[name]
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"parameter {name!r} of design {self.label} is not finite")
            params[name] = list(v) if isinstance(v, tuple) else v
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "from_gear": self.from_gear,
            "to_gear": self.to_gear,
            "ts_s": self.ts_s,
            "calibration_sha256": self.calibration_sha256,
            "model_sha256": self.model_sha256,
            "generator": self.generator,
            "params": params,
            "arrays": arrays,
        }

    @classmethod
    def from_json(cls, obj: Any, source: str = "design") -> GearPairDesign:
        """Parse and check the structure of a file's JSON object."""
        def bad(why: str) -> DesignFileError:
            return DesignFileError(f"{source}: {why}; regenerate with `{REGENERATE_COMMAND}`")

        if not isinstance(obj, dict) or obj.get("format") != FORMAT:
            raise bad("not a TCU design file")
        if obj.get("format_version") != FORMAT_VERSION:
            raise bad(f"format version {obj.get('format_version')!r}, this TCU reads {FORMAT_VERSION}")
        try:
            arrays = {}
            for name, spec in obj["arrays"].items():
                a = np.array(spec["data"], dtype=float).reshape([int(n) for n in spec["shape"]])
                a.setflags(write=False)
                arrays[str(name)] = a
            params = dict(obj["params"])
            return cls(from_gear=int(obj["from_gear"]), to_gear=int(obj["to_gear"]), ts_s=float(obj["ts_s"]),
                       calibration_sha256=str(obj["calibration_sha256"]), model_sha256=str(obj["model_sha256"]),
                       params=params, arrays=arrays, generator=str(obj.get("generator", "")))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise bad(f"malformed ({type(exc).__name__}: {exc})") from None


def write_design(design: GearPairDesign, directory: str | os.PathLike[str]) -> Path:
    """Write ``design`` as ``directory/upshift_<n>_<n+1>.json``; returns the path."""
    path = Path(directory) / design_filename(design.from_gear, design.to_gear)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = _dumps(design.to_json())
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def _dumps(obj: dict[str, Any]) -> str:
    """JSON with one line per header field, parameter and array (diff-friendly, still plain JSON)."""
    def one(v: Any) -> str:
        return json.dumps(v, ensure_ascii=False, allow_nan=False)

    lines = ["{"]
    for key, value in obj.items():
        if isinstance(value, dict) and key in ("params", "arrays"):
            items = [f"  {one(k)}: {one(v)}" for k, v in value.items()]
            lines.append(f" {one(key)}: {{" + ("\n" + ",\n".join(items) + "\n }" if items else "}") + ",")
        else:
            lines.append(f" {one(key)}: {one(value)},")
    lines[-1] = lines[-1].rstrip(",")
    lines.append("}")
    return "\n".join(lines) + "\n"


def read_design(path: str | os.PathLike[str]) -> GearPairDesign:
    """Read one design file (structure and format version checked, not the calibration)."""
    p = Path(path)
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DesignFileError(f"design file {p} is missing; generate it with `{REGENERATE_COMMAND}`") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DesignFileError(f"design file {p} is unreadable ({exc}); "
                              f"regenerate it with `{REGENERATE_COMMAND}`") from None
    return GearPairDesign.from_json(obj, source=f"design file {p}")


def load_design(from_gear: int, to_gear: int, cal: Calibration = NOMINAL, ts_s: float = 0.01,
                directory: str | os.PathLike[str] | None = None) -> GearPairDesign:
    """Read and check the design of one upshift against the running calibration.

    Raises
    ------
    DesignFileError
        Missing, unreadable, other format version, other gear pair / sample time, or stale
        (made from another calibration).
    """
    d = Path(directory) if directory is not None else default_design_dir()
    return _load_checked(str(d), from_gear, to_gear, cal, float(ts_s))


@functools.lru_cache(maxsize=64)
def _load_checked(directory: str, from_gear: int, to_gear: int, cal: Calibration, ts_s: float) -> GearPairDesign:
    path = Path(directory) / design_filename(from_gear, to_gear)
    design = read_design(path)
    fix = f"regenerate with `{REGENERATE_COMMAND}`"
    if (design.from_gear, design.to_gear) != (from_gear, to_gear):
        raise DesignFileError(f"design file {path} is for {design.label}, not {from_gear}->{to_gear}; {fix}")
    if design.ts_s != ts_s:
        raise DesignFileError(f"design file {path} is for Ts = {design.ts_s} s, the TCU runs at {ts_s} s; {fix}")
    want = calibration_hash(cal)
    if design.calibration_sha256 != want:
        raise DesignFileError(
            f"design file {path} is stale: made from calibration {design.calibration_sha256[:12]}…, "
            f"the TCU runs calibration {want[:12]}…; {fix}")
    return design


def load_designs(cal: Calibration = NOMINAL, ts_s: float = 0.01,
                 directory: str | os.PathLike[str] | None = None,
                 pairs: Iterable[tuple[int, int]] | None = None) -> dict[int, GearPairDesign]:
    """Designs of every upshift, keyed by ``from_gear`` (each checked, see :func:`load_design`)."""
    return {f: load_design(f, t, cal, ts_s, directory) for f, t in (pairs or gear_pairs())}
