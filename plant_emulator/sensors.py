"""Sensor models: truth → readings in CAN units, quantised at the DBC resolution (docs/DESIGN.md §4).

Optional seeded Gaussian noise (std in CAN units, from :class:`PlantParams`) and fault hooks:
``stuck`` (reading frozen at a value, or at the current reading when ``value`` is ``None``) and
``offset`` (value added before quantisation).
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .params import PlantParams

RAD_S_TO_RPM = 30.0 / math.pi


@dataclass(frozen=True)
class SensorReadings:
    """What the plant's ECUs measure, in CAN units, quantised at DBC resolution."""

    engine_speed_rpm: float  # 0.25
    engine_torque_actual_nm: float  # 0.25
    motor_speed_rpm: float  # 0.5
    motor_torque_actual_nm: float  # 0.25
    motor_torque_limit_nm: float  # 2
    wheel_speed_fl_kmh: float  # 0.03125
    wheel_speed_fr_kmh: float
    wheel_speed_rl_kmh: float
    wheel_speed_rr_kmh: float
    clutch1_position_mm: float  # 0.005
    clutch2_position_mm: float
    clutch1_fault: bool
    clutch2_fault: bool
    input_shaft1_speed_rpm: float  # 0.25
    input_shaft2_speed_rpm: float
    shaft1_gear: int  # engaged gear, 0 while not engaged
    shaft2_gear: int


SENSOR_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(SensorReadings))

#: DBC resolution per analogue reading (booleans and gears are exact).
RESOLUTION: dict[str, float] = {
    "engine_speed_rpm": 0.25,
    "engine_torque_actual_nm": 0.25,
    "motor_speed_rpm": 0.5,
    "motor_torque_actual_nm": 0.25,
    "motor_torque_limit_nm": 2.0,
    "wheel_speed_fl_kmh": 0.03125,
    "wheel_speed_fr_kmh": 0.03125,
    "wheel_speed_rl_kmh": 0.03125,
    "wheel_speed_rr_kmh": 0.03125,
    "clutch1_position_mm": 0.005,
    "clutch2_position_mm": 0.005,
    "input_shaft1_speed_rpm": 0.25,
    "input_shaft2_speed_rpm": 0.25,
}

FAULT_KINDS = ("stuck", "offset")


def quantize(value: float, resolution: float) -> float:
    """Round to the nearest multiple of ``resolution`` (what the DBC scale can carry)."""
    return round(value / resolution) * resolution


class SensorModel:
    """Noise, faults and quantisation. Deterministic for a given seed."""

    def __init__(self, params: PlantParams, seed: int = 0) -> None:
        self._rng = random.Random(seed)
        self._std: dict[str, float] = {}
        for name in RESOLUTION:
            if name.endswith("_rpm"):
                std = params.speed_noise_std_rpm
            elif name.endswith("_kmh"):
                std = params.wheel_speed_noise_std_kmh
            elif name.endswith("_mm"):
                std = params.position_noise_std_mm
            elif name == "motor_torque_limit_nm":
                std = 0.0
            else:
                std = params.torque_noise_std_nm
            if std > 0.0:
                self._std[name] = std
        self._faults: dict[str, tuple[str, float | None]] = {}
        self._stuck_value: dict[str, float] = {}
        self._last: SensorReadings | None = None
        #: the true values of the last reading taken by a :meth:`field_reader` (its readings,
        #: ``_last``, are built from them only if a stuck fault needs them); None after measure_values
        self._last_raw: tuple | None = None
        self._plain = _plain_measure(self._std, _GAUSS_INLINE)  # the no-fault path as straight-line code

    # --- fault hooks ----------------------------------------------------------------------------
    def set_fault(self, name: str, kind: str = "stuck", value: float | None = None) -> None:
        if name not in SENSOR_NAMES:
            raise ValueError(f"unknown sensor {name!r}; valid: {', '.join(SENSOR_NAMES)}")
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown sensor fault kind {kind!r}; valid: {', '.join(FAULT_KINDS)}")
        if kind == "offset" and value is None:
            raise ValueError("an offset fault needs a value")
        self._faults[name] = (kind, value)
        self._stuck_value.pop(name, None)
        if kind == "stuck":
            if value is not None:
                self._stuck_value[name] = value
            else:
                last = self._last_readings()
                if last is not None:
                    self._stuck_value[name] = getattr(last, name)

    def clear_fault(self, name: str) -> None:
        if name not in SENSOR_NAMES:
            raise ValueError(f"unknown sensor {name!r}; valid: {', '.join(SENSOR_NAMES)}")
        self._faults.pop(name, None)
        self._stuck_value.pop(name, None)

    @property
    def faults(self) -> dict[str, tuple[str, float | None]]:
        return dict(self._faults)

    def _last_readings(self) -> SensorReadings | None:
        """The readings of the last measurement (a field reader's built now from its true values:
        it only runs without noise and faults, so they are the quantisation of those values)."""
        raw = self._last_raw
        if raw is not None:
            readings = object.__new__(SensorReadings)
            readings.__dict__.update(self._plain(raw, self._rng))  # (no noise: no draw)
            self._last, self._last_raw = readings, None
        return self._last

    # --- measurement ----------------------------------------------------------------------------
    def field_reader(self, fields: Sequence[str], source: Callable[[], tuple]) -> Callable[[], tuple] | None:
        """``read()`` → the readings of ``fields`` (a tuple, in that order) of
        ``measure_values(source())``, computing only those — or ``None`` if this model draws noise
        (every measurement then draws for every channel, in order: take :meth:`measure_values`).

        A frame carries a few readings; the others of the measurement would be computed and
        dropped. The reader quantises the ones asked for with the same generated operations as
        the no-fault path of :meth:`measure_values`, and keeps the true values so that a later
        stuck-at-current fault finds the readings of this measurement. While a sensor fault is
        set it takes :meth:`measure_values` itself."""
        if self._std:
            return None
        unknown = [f for f in fields if f not in _INDEX]
        if unknown:
            raise ValueError(f"unknown sensor(s) {', '.join(unknown)}; valid: {', '.join(SENSOR_NAMES)}")
        return _field_reader(self, tuple(fields), source)

    def measure(self, raw: dict[str, float | int | bool]) -> SensorReadings:
        """``raw``: true values in CAN units for every name in :data:`SENSOR_NAMES`."""
        return self.measure_values(tuple(raw[n] for n in SENSOR_NAMES))

    def measure_values(self, raw: tuple) -> SensorReadings:
        """Like :meth:`measure` with the true values as a tuple in :data:`SENSOR_NAMES` order."""
        self._last_raw = None
        if not self._faults:
            readings = object.__new__(SensorReadings)
            readings.__dict__.update(self._plain(raw, self._rng))  # fast path for the frozen dataclass
            self._last = readings
            return readings
        if self._std or self._faults:
            out = list(raw)
            if self._std:
                gauss = self._rng.gauss
                for name, std in self._std.items():
                    i = _INDEX[name]
                    out[i] = out[i] + gauss(0.0, std)
            if self._faults:
                for name, (kind, value) in self._faults.items():
                    i = _INDEX[name]
                    if kind == "offset":
                        out[i] = out[i] + value
                    else:
                        if name not in self._stuck_value:
                            self._stuck_value[name] = out[i]  # freeze at the first reading
                        out[i] = self._stuck_value[name]
            raw = tuple(out)
        vals = [v if res is None else round(v / res) * res for v, res in zip(raw, _RES_BY_INDEX)]
        for i in _BOOL_INDEX:
            vals[i] = bool(vals[i])
        for i in _INT_INDEX:
            vals[i] = int(vals[i])
        readings = object.__new__(SensorReadings)
        readings.__dict__.update(zip(SENSOR_NAMES, vals))  # fast path for the frozen dataclass
        self._last = readings
        return readings


_INDEX = {name: i for i, name in enumerate(SENSOR_NAMES)}
_RES_BY_INDEX = tuple(RESOLUTION.get(name) for name in SENSOR_NAMES)
_BOOL_INDEX = (_INDEX["clutch1_fault"], _INDEX["clutch2_fault"])
_INT_INDEX = (_INDEX["shaft1_gear"], _INDEX["shaft2_gear"])


#: 1.5·2^52 and the bound below which ``(q + _ROUND_MAGIC) - _ROUND_MAGIC == round(q)`` (see
#: :func:`_plain_measure`)
_ROUND_MAGIC = 6755399441055744.0
_ROUND_LIMIT = 2.0 ** 50


def _plain_measure(std: dict[str, float], inline_gauss: bool):
    """``f(raw, rng)`` → the readings' field dict when no sensor fault is set: the noise draws
    in ``std`` order, quantisation and the bool/int fields of :meth:`SensorModel.measure_values`,
    written out once per model (the same operations in the same order, so the same values).

    With ``inline_gauss`` each draw is :meth:`random.Random.gauss` written out (the same
    Box-Muller operations on ``rng.random()`` and the same spare value ``rng.gauss_next``, so the
    same numbers and the same generator state, without a Python call per draw); otherwise
    ``rng.gauss`` is called."""
    ns: dict[str, object] = {"round": round, "bool": bool, "int": int, "TWOPI": 2.0 * math.pi, "sqrt": math.sqrt,
                             "log": math.log, "cos": math.cos, "sin": math.sin}
    lines = ["def plain(raw, rng):", f"    {', '.join(f'v{i}' for i in range(len(SENSOR_NAMES)))}, = raw"]
    if std:
        lines += ["    rnd = rng.random", "    gn = rng.gauss_next"] if inline_gauss else ["    gauss = rng.gauss"]
    for name, sd in std.items():
        i = _INDEX[name]
        ns[f"s{i}"] = sd
        if inline_gauss:
            lines += ["    z = gn", "    if z is None:", "        x2pi = rnd() * TWOPI",
                      "        g2rad = sqrt(-2.0 * log(1.0 - rnd()))", "        z = cos(x2pi) * g2rad",
                      "        gn = sin(x2pi) * g2rad", "    else:", "        gn = None",
                      f"    v{i} = v{i} + (0.0 + z * s{i})"]
        else:
            lines.append(f"    v{i} = v{i} + gauss(0.0, s{i})")
    if std and inline_gauss:
        lines.append("    rng.gauss_next = gn")
    items = []
    # quantisation round(v / r) * r with the rounding done in float arithmetic: adding and
    # subtracting 1.5·2^52 rounds a double of magnitude < 2^51 to the nearest integer, ties to
    # even — round()'s integer, as a float, without the int object (the same value and sign, a
    # test checks it); NaN, ±inf and huge quotients take round() itself (which raises as before)
    ns["RM"], ns["RL"] = _ROUND_MAGIC, _ROUND_LIMIT
    for i, (name, res) in enumerate(zip(SENSOR_NAMES, _RES_BY_INDEX)):
        if res is not None:
            ns[f"r{i}"] = res
            lines.append(f"    q = v{i} / r{i}")
            lines.append(f"    v{i} = ((q + RM) - RM if -RL < q < RL else round(q)) * r{i}")
            expr = f"v{i}"
        elif i in _BOOL_INDEX:
            expr = f"bool(v{i})"
        elif i in _INT_INDEX:
            expr = f"int(v{i})"
        else:
            expr = f"v{i}"
        items.append(f"{name!r}: {expr}")
    lines.append("    return {" + ", ".join(items) + "}")
    exec(compile("\n".join(lines), "<sensor readings>", "exec"), ns)  # noqa: S102 - generated from the field list
    return ns["plain"]


def _field_reader(model: SensorModel, fields: tuple[str, ...], source: Callable[[], tuple]) -> Callable[[], tuple]:
    """:meth:`SensorModel.field_reader` written out: per field the line of :func:`_plain_measure`
    (no noise) that gives its reading."""
    ns: dict[str, object] = {"model": model, "source": source, "round": round, "bool": bool, "int": int,
                             "RM": _ROUND_MAGIC, "RL": _ROUND_LIMIT, "getattr": getattr}
    lines = ["def read():", "    raw = source()", "    if model._faults:",
             "        r = model.measure_values(raw)",
             "        return (" + "".join(f"r.{f}, " for f in fields) + ")",
             "    model._last_raw = raw"]
    out = []
    for k, name in enumerate(fields):
        i = _INDEX[name]
        res = _RES_BY_INDEX[i]
        lines.append(f"    a{k} = raw[{i}]")
        if res is not None:
            ns[f"r{i}"] = res
            lines += [f"    q = a{k} / r{i}", f"    a{k} = ((q + RM) - RM if -RL < q < RL else round(q)) * r{i}"]
        elif i in _BOOL_INDEX:
            lines.append(f"    a{k} = bool(a{k})")
        elif i in _INT_INDEX:
            lines.append(f"    a{k} = int(a{k})")
        out.append(f"a{k}, ")
    lines.append("    return (" + "".join(out) + ")")
    exec(compile("\n".join(lines), "<sensor field reader>", "exec"), ns)  # noqa: S102 - generated from the field list
    return ns["read"]  # type: ignore[return-value]


def _gauss_inline_matches() -> bool:
    """True if the written-out draw gives this Python's ``random.Random.gauss`` numbers and state
    (checked once at import on a scratch generator: five calls of 13 draws, so the spare value
    crosses calls)."""
    std = {name: 1.0 + 0.25 * k for k, name in enumerate(RESOLUTION)}
    raw = tuple(0.0 for _ in SENSOR_NAMES)
    a, b = random.Random(20261218), random.Random(20261218)
    f, g = _plain_measure(std, True), _plain_measure(std, False)
    for _ in range(5):
        if f(raw, a) != g(raw, b) or a.getstate() != b.getstate():  # (the state holds the spare value)
            return False
    return True


_GAUSS_INLINE = _gauss_inline_matches()
