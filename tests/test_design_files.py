"""Runtime vs offline design: the shipped design files, their checks, and what the runtime imports."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tcu_design.designfiles import build_designs, package_design_dir, write_design_files
from tcu_design.observer import design_observer
from tcu_service.calibration import NOMINAL
from tcu_service.control.designfile import (
    FORMAT_VERSION,
    REGENERATE_COMMAND,
    DesignFileError,
    calibration_hash,
    design_filename,
    gear_pairs,
    load_design,
    load_designs,
    read_design,
    write_design,
)
from tcu_service.control.inertia import InertiaPhaseControl
from tcu_service.control.observer import OutputTorqueObserver
from tcu_service.core import TcuController

SHIPPED = package_design_dir()

# A fresh design is compared with the shipped one to this relative tolerance, not bit for bit:
# numpy's OpenBLAS picks its kernels by CPU (AVX2 or AVX-512), and their different summation order
# moves the entries by up to 1.7e-8 relative (the 5->6 slipping observer's pole placement, the worst
# conditioned) and the discretised matrices in their last bit. What makes a design stale, the
# calibration or the plant model, is compared exactly through its hash; a change of the synthesis
# itself moves the entries by far more than this.
DESIGN_RTOL = 1e-6
DESIGN_ATOL = 1e-12


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory) -> Path:
    """Every design file made afresh in-process, as `tcu-service design --all --out-dir` does."""
    out = tmp_path_factory.mktemp("designs")
    paths = write_design_files(out)
    assert sorted(p.name for p in paths) == sorted(design_filename(f, t) for f, t in gear_pairs())
    return out


# ---------------------------------------------------------------- drift

@pytest.mark.parametrize("pair", gear_pairs(), ids=lambda p: f"{p[0]}-{p[1]}")
def test_shipped_design_files_match_a_fresh_design(regenerated: Path, pair) -> None:
    """The shipped files are what the offline design makes now: they cannot drift from the code
    or the calibration (regenerate with `tcu-service design --all`)."""
    name = design_filename(*pair)
    shipped, fresh = read_design(SHIPPED / name), read_design(regenerated / name)
    hint = f"{name} differs from a fresh design; run `{REGENERATE_COMMAND}`"
    assert shipped.calibration_sha256 == fresh.calibration_sha256 == calibration_hash(NOMINAL), hint
    assert shipped.model_sha256 == fresh.model_sha256, hint
    assert (shipped.from_gear, shipped.to_gear, shipped.ts_s) == (fresh.from_gear, fresh.to_gear, fresh.ts_s)
    assert set(shipped.arrays) == set(fresh.arrays), hint
    assert set(shipped.params) == set(fresh.params), hint
    for key, a in fresh.arrays.items():
        assert shipped.arrays[key].shape == a.shape, f"{key}: {hint}"
        np.testing.assert_allclose(shipped.arrays[key], a, rtol=DESIGN_RTOL, atol=DESIGN_ATOL,
                                   err_msg=f"{key}: {hint}")
    for key, v in fresh.params.items():
        if isinstance(v, float):
            assert shipped.params[key] == pytest.approx(v, rel=DESIGN_RTOL, abs=DESIGN_ATOL), f"{key}: {hint}"
        else:
            assert shipped.params[key] == v, f"{key}: {hint}"


def test_design_all_command_writes_the_same_files(regenerated: Path, tmp_path: Path, capsys) -> None:
    from tcu_service.cli import main

    assert main(["design", "--all", "--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for f, t in gear_pairs():
        name = design_filename(f, t)
        assert name in out
        assert (tmp_path / name).read_bytes() == (regenerated / name).read_bytes()


def test_file_round_trip_is_bit_exact(tmp_path: Path) -> None:
    d = build_designs()[2]
    back = read_design(write_design(d, tmp_path))
    for key, a in d.arrays.items():
        assert np.array_equal(back.arrays[key], a) and back.arrays[key].dtype == np.float64
        assert not back.arrays[key].flags.writeable
    assert dict(back.params) == dict(d.params)


def test_design_file_contents() -> None:
    d = load_design(1, 2)
    assert d.array("hinf.A").shape[0] == d.array("hinf.B").shape[0] == d.array("hinf.antiwindup_L").shape[0]
    assert d.array("hinf.D").shape == (2, 2)
    # the figures of the report come along (docs/RESULTS.md: γ = 2.301, ε = 0.478 with the
    # 25 rad/s slip loop; the seed's 20 rad/s with an 8 rad/s integral zero gave 2.141 / 0.514)
    assert d.param("hinf.gamma") == pytest.approx(2.301, abs=1e-3)
    assert d.param("hinf.epsilon_max") == pytest.approx(0.478, abs=1e-3)
    assert d.param("hinf.gamma_min") < d.param("hinf.gamma")
    assert d.param("hinf.worst_corner_spectral_radius") < 1.0
    assert set(d.group("pd")) == {"kp_slip", "kd_slip", "kp_torque", "kd_torque", "derivative_filter_s"}
    # anti-windup: A − L C is Schur with the shipped gain
    A, C, L = d.array("hinf.A"), d.array("hinf.C"), d.array("hinf.antiwindup_L")
    assert np.max(np.abs(np.linalg.eigvals(A - L @ C))) < 1.0
    # observer error dynamics (I − L C) Ad have the placed poles, per mode
    for mode in ("slipping", "locked_1", "locked_2"):
        Ad, Cm, Lm = (d.array(f"observer.{mode}.{n}") for n in ("Ad", "C", "L"))
        got = np.sort(np.abs(np.linalg.eigvals((np.eye(4) - Lm @ Cm) @ Ad)))
        want = np.sort(np.exp(np.array(d.param("observer.poles_rad_s")) * d.ts_s))
        np.testing.assert_allclose(got, want, rtol=1e-6)
    with pytest.raises(DesignFileError, match="no array"):
        d.array("hinf.nonexistent")


def test_loaded_observer_equals_a_freshly_designed_one() -> None:
    loaded = OutputTorqueObserver.from_design(load_design(3, 4))
    fresh = design_observer(NOMINAL, 0.01, 3, 4)
    assert set(loaded.modes) == set(fresh.modes) == {None, 3, 4}
    for key, m in fresh.modes.items():
        for name in ("Ad", "Bd", "C", "L"):
            np.testing.assert_allclose(getattr(loaded.modes[key], name), getattr(m, name),
                                       rtol=DESIGN_RTOL, atol=DESIGN_ATOL)


def test_the_tolerance_still_sees_a_small_design_change() -> None:
    """The comparison's tolerance is far below what a real change of a design input makes: the
    observer poles moved by 0.1 % move the loaded gains by more than it."""
    from tcu_design.observer import OBSERVER_POLES_RAD_S

    loaded = OutputTorqueObserver.from_design(load_design(3, 4))
    moved = design_observer(NOMINAL, 0.01, 3, 4, poles_rad_s=tuple(p * 1.001 for p in OBSERVER_POLES_RAD_S))
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(loaded.modes[None].L, moved.modes[None].L, rtol=DESIGN_RTOL, atol=DESIGN_ATOL)


def test_new_named_entries_are_carried_and_ignored_by_old_readers(tmp_path: Path) -> None:
    """Adding a named array or parameter needs no format change."""
    d = load_design(1, 2)
    extended = replace(d, params={**d.params, "hinf.bandwidth_rad_s": 12.5},
                       arrays={**d.arrays, "schedule.gain": np.arange(6.0).reshape(2, 3)})
    back = read_design(write_design(extended, tmp_path))
    assert back.param("hinf.bandwidth_rad_s") == 12.5
    np.testing.assert_array_equal(back.array("schedule.gain"), np.arange(6.0).reshape(2, 3))
    InertiaPhaseControl(NOMINAL, 1, 2, "hinf", design=back)  # the runtime still takes it


# ---------------------------------------------------------------- missing / stale / unreadable

def _copy_shipped(dst: Path) -> None:
    for f, t in gear_pairs():
        (dst / design_filename(f, t)).write_bytes((SHIPPED / design_filename(f, t)).read_bytes())


def _fails(directory: Path, cal=NOMINAL) -> str:
    with pytest.raises(DesignFileError) as info:
        load_designs(cal, directory=directory)
    msg = str(info.value)
    assert REGENERATE_COMMAND in msg and "\n" not in msg
    return msg


def test_missing_design_file_names_the_fix(tmp_path: Path) -> None:
    _copy_shipped(tmp_path)
    (tmp_path / "upshift_3_4.json").unlink()
    assert "upshift_3_4.json is missing" in _fails(tmp_path)


def test_stale_design_file_names_the_fix(tmp_path: Path) -> None:
    _copy_shipped(tmp_path)
    other = replace(NOMINAL, shaft_stiffness_nm_rad=NOMINAL.shaft_stiffness_nm_rad * 1.1)
    assert "stale" in _fails(tmp_path, other)
    # the same when the file's own hash was edited
    p = tmp_path / "upshift_2_3.json"
    obj = json.loads(p.read_text())
    obj["calibration_sha256"] = "0" * 64
    p.write_text(json.dumps(obj))
    assert "upshift_2_3.json is stale" in _fails(tmp_path)


@pytest.mark.parametrize("damage", ["garbage", "version", "truncated", "other_pair"])
def test_unreadable_design_file_names_the_fix(tmp_path: Path, damage: str) -> None:
    _copy_shipped(tmp_path)
    p = tmp_path / "upshift_1_2.json"
    obj = json.loads(p.read_text())
    if damage == "garbage":
        p.write_bytes(b"\x00\xff not json")
    elif damage == "version":
        obj["format_version"] = FORMAT_VERSION + 1
        p.write_text(json.dumps(obj))
    elif damage == "truncated":
        del obj["arrays"]["hinf.A"]["shape"]
        p.write_text(json.dumps(obj))
    else:
        obj["from_gear"], obj["to_gear"] = 2, 3
        p.write_text(json.dumps(obj))
    assert "upshift_1_2.json" in _fails(tmp_path)


def test_tcu_start_fails_with_one_clear_line_without_design_files(tmp_path: Path) -> None:
    env_dir = tmp_path / "empty"
    env_dir.mkdir()
    code = ("from tcu_service.node import TcuNode\n"
            "from tcu_service.control.designfile import DesignFileError\n"
            "try:\n    TcuNode()\nexcept DesignFileError as e:\n    print(e)\nelse:\n    print('started')\n")
    r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True,
                       timeout=120, env={**_env(), "TCU_DESIGN_DIR": str(env_dir)})
    assert r.returncode == 0, r.stderr
    assert "missing" in r.stdout and REGENERATE_COMMAND in r.stdout


def test_tcu_service_run_without_design_files_exits_2_without_traceback(tmp_path: Path) -> None:
    env_dir = tmp_path / "empty"
    env_dir.mkdir()
    r = subprocess.run([sys.executable, "-m", "tcu_service", "run", "--interface", "virtual",
                        "--channel", "design-files-missing", "--duration", "0.2"],
                       check=False, capture_output=True, text=True, timeout=120,
                       env={**_env(), "TCU_DESIGN_DIR": str(env_dir)})
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and REGENERATE_COMMAND in lines[0]


def test_controller_loads_the_design_of_every_upshift() -> None:
    ctl = TcuController(NOMINAL, "hinf")
    assert sorted(ctl.designs) == [1, 2, 3, 4, 5]
    assert all(d.calibration_sha256 == calibration_hash(NOMINAL) for d in ctl.designs.values())


# ---------------------------------------------------------------- what the runtime imports

def _env() -> dict[str, str]:
    import os

    return {k: v for k, v in os.environ.items() if k != "TCU_DESIGN_DIR"}


RUNTIME_PROBE = """
import sys
import tcu_service.service
from hevcan.codec import CanCodec
from tcu_service.node import TcuNode
node = TcuNode(CanCodec(), controller="{kind}")
frames = node.step(0.0)
assert frames, "no frames"
heavy = [m for m in ("control", "scipy.signal", "scipy", "matplotlib", "tcu_design") if m in sys.modules]
print(",".join(heavy) or "clean")
"""


@pytest.mark.parametrize("kind", ["hinf", "pd"])
def test_runtime_imports_no_design_libraries(kind: str) -> None:
    r = subprocess.run([sys.executable, "-c", RUNTIME_PROBE.format(kind=kind)], check=False,
                       capture_output=True, text=True, timeout=120, env=_env())
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "clean"


@pytest.mark.parametrize("pair", [(3, 4), (4, 5), (5, 6)])
def test_slipping_observer_keeps_the_fast_shaft_mode_and_a_sane_gain(pair) -> None:
    """From 3→4 on the slipping output side (J_t ∝ i²) has a shaft root far beyond the 10 ms
    sampling; the observer keeps it instead of slowing it down, and its output-torque gain per
    rad/s of speed innovation stays ≈ 4·10³ N·m (slowing it gave 5.7e5 on 4→5 and 7e8 on 5→6)."""
    d = load_design(*pair)
    Ad, Cm, Lm = (d.array(f"observer.slipping.{n}") for n in ("Ad", "C", "L"))
    open_loop = np.abs(np.linalg.eigvals(Ad))
    closed = np.abs(np.linalg.eigvals((np.eye(4) - Lm @ Cm) @ Ad))
    fastest_wanted = np.exp(min(d.param("observer.poles_rad_s")) * d.ts_s)
    fast = open_loop[open_loop < fastest_wanted]
    assert fast.size >= 1
    for z in fast:
        assert np.min(np.abs(closed - z)) < 1e-6
    k, c = NOMINAL.shaft_stiffness_nm_rad, NOMINAL.shaft_damping_nm_s_rad
    gain = np.array([c, -c, k, 0.0]) @ Lm
    assert np.max(np.abs(gain)) < 2.0e4

