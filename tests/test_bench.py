"""Closed-loop bench (tcu_bench): CLI, outputs, determinism, CAN log, KPI targets.

The nominal closed loop (upshift_1_2, H∞, ff_error 0) runs once per session (fixture ``nominal``)
through the real CLI; ``compare`` runs once (fixture ``compare``) for the FF-error ordering.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tcu_bench import cli
from tcu_bench import harness as H
from tcu_bench import kpis as K

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "dbc" / "hev_dct.dbc"

pytest.importorskip("tcu_service.node", reason="TCU node not available yet")
pytest.importorskip("plant_emulator.service", reason="plant emulator service not available yet")


def _simulate(out: Path, *extra: str) -> None:
    rc = cli.main(["simulate", "--out", str(out), *extra])
    assert rc == 0


@pytest.fixture(scope="session")
def nominal(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("nominal")
    _simulate(out, "--log-format", "log")
    return out


@pytest.fixture(scope="session")
def nominal_kpis(nominal) -> dict:
    return json.loads((nominal / "kpis.json").read_text())


@pytest.fixture(scope="session")
def compare(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("compare")
    assert cli.main(["compare", "--out", str(out)]) == 0
    return out


# ------------------------------------------------------------------------------ CLI usage
@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--scenario", "no_such_scenario"], "unknown scenario"),
        (["simulate", "--set", "plant.no_such_key=1"], "plant.no_such_key"),
        (["simulate", "--set", "plant.vehicle_mass_kg=heavy"], "plant.vehicle_mass_kg"),
        (["simulate", "--set", "novalue"], "KEY=VALUE"),
        (["compare", "--scenario", "no_such_scenario"], "unknown scenario"),
    ],
)
def test_bad_usage_exits_2_with_one_line(argv, needle, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize(
    "argv",
    [["simulate", "--controller", "lqr"], ["simulate", "--ff-error", "1.5"], ["simulate", "--log-format", "csv"], []],
)
def test_argparse_errors_exit_2(argv):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2


def test_mf4_without_asammdf_is_a_clear_usage_error(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "asammdf", None)  # import asammdf → ImportError
    with pytest.raises(H.BenchError, match="asammdf"):
        H.check_log_format("mf4")
    assert cli.main(["simulate", "--log-format", "mf4", "--out", "/nonexistent/never"]) == 2
    err = capsys.readouterr().err
    assert "asammdf" in err and len(err.strip().splitlines()) == 1


def test_help_of_each_command():
    for cmd in ("simulate", "compare"):
        r = subprocess.run([sys.executable, "-m", "tcu_bench", cmd, "--help"], capture_output=True, text=True)
        assert r.returncode == 0 and "--out" in r.stdout and "--set" in r.stdout


def test_default_out_folder_names():
    ns = cli.build_parser().parse_args(["simulate", "--ff-error", "0.3", "--controller", "pd"])
    assert cli.default_out(ns) == Path("bench_out") / "upshift_1_2_pd_ff0.3"


# ------------------------------------------------------------------------------ outputs
def test_every_output_file_exists(nominal):
    for name in ("kpis.json", "trace.csv", "can.log", "shift.png"):
        assert (nominal / name).stat().st_size > 0, name


def test_kpis_json_has_every_contract_key(nominal_kpis):
    missing = [k for k in K.KPI_KEYS if k not in nominal_kpis]
    assert not missing
    assert nominal_kpis["scenario"] == "upshift_1_2"
    assert nominal_kpis["controller"] == "hinf"
    assert nominal_kpis["ff_error"] == 0.0


def test_trace_csv_has_contract_columns_at_1ms(nominal):
    with open(nominal / "trace.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert [c for c in H.CONTRACT_COLUMNS if c not in header] == []
    tr = K.read_trace_csv(nominal / "trace.csv")
    dt = tr["time_s"][1:] - tr["time_s"][:-1]
    assert max(abs(dt - 0.001)) < 1e-9
    assert "INERTIA_PHASE" in set(tr["shift_phase"])


def test_kpis_recomputed_from_trace_csv_agree(nominal, nominal_kpis):
    again = K.kpis_from_trace_csv(nominal / "trace.csv", nominal_kpis)
    for key in K.KPI_KEYS + K.EXTRA_KPI_KEYS:
        a, b = nominal_kpis[key], again[key]
        if isinstance(a, float) and isinstance(b, float):
            assert b == pytest.approx(a, rel=1e-9, abs=1e-9), key
        else:
            assert a == b, key


def test_friction_energy_matches_plant_energy_counter(nominal, nominal_kpis):
    tr = K.read_trace_csv(nominal / "trace.csv")
    t0 = nominal_kpis["t_shift_start_s"]
    i0 = int(round((t0 - tr["time_s"][0]) / 0.001))
    plant = tr["clutch_energy_j"][-1] - tr["clutch_energy_j"][i0]
    assert nominal_kpis["friction_energy_j"] == pytest.approx(plant, rel=0.02, abs=5.0)


def test_deterministic_bytes(nominal, tmp_path):
    _simulate(tmp_path, "--log-format", "log")
    for name in ("can.log", "trace.csv"):
        assert (tmp_path / name).read_bytes() == (nominal / name).read_bytes(), name


def test_seeded_sensor_noise_is_deterministic(tmp_path):
    """With sensor noise on, the same seed gives the same bytes and another seed does not."""
    noise = ("plant.speed_noise_std_rpm=3", "plant.wheel_speed_noise_std_kmh=0.1", "scenario.duration_s=0.6")

    def run(seed: int, name: str) -> tuple[bytes, bytes]:
        res = H.run_lockstep(H.RunConfig(overrides=noise, seed=seed))
        H.write_can_log(res.frames, tmp_path / f"{name}.log")
        H.write_trace(res, tmp_path / f"{name}.csv")
        return (tmp_path / f"{name}.log").read_bytes(), (tmp_path / f"{name}.csv").read_bytes()

    a, b, c = run(7, "a"), run(7, "b"), run(8, "c")
    assert a == b
    assert a[0] != c[0] and a[1] != c[1]


# ------------------------------------------------------------------------------ CAN log
def test_log_decodes_with_cantools(nominal):
    data = (nominal / "can.log").read_bytes()
    r = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(DBC)], input=data, capture_output=True, timeout=120
    )
    assert r.returncode == 0, r.stderr.decode()[-500:]
    text = r.stdout.decode()
    for name in ("EMS_Engine", "TCU_ClutchCmd", "TCU_Status", "TCU_ControlDebug", "PLANT_Truth"):
        assert name in text, name
    assert "Unknown frame id" not in text


def test_e2e_crc_of_every_logged_frame(nominal):
    import can

    from hevcan.codec import CanCodec

    codec = CanCodec()
    n = bad = protected = 0
    last_counter: dict[int, int] = {}
    for msg in can.LogReader(str(nominal / "can.log")):
        spec = codec.spec_by_id(msg.arbitration_id)
        assert spec is not None, hex(msg.arbitration_id)
        n += 1
        if spec.protected:
            protected += 1
            bad += not codec.check_crc(spec, bytes(msg.data))
            c = CanCodec.counter_of(bytes(msg.data))
            prev = last_counter.get(msg.arbitration_id)
            assert prev is None or c == (prev + 1) % 16, spec.name
            last_counter[msg.arbitration_id] = c
    assert n > 1000 and protected > 0 and bad == 0


def test_other_log_formats_write_and_read_back(nominal, tmp_path):
    import can

    frames = [
        H.LoggedFrame(m.timestamp, m.arbitration_id, bytes(m.data), "x")
        for m in can.LogReader(str(nominal / "can.log"))
    ]
    for fmt in ("blf", "asc"):
        path = tmp_path / f"can.{fmt}"
        H.write_can_log(frames, path)
        back = list(can.LogReader(str(path)))
        assert len(back) == len(frames), fmt
        assert bytes(back[-1].data) == frames[-1].data, fmt
        assert back[-1].timestamp == pytest.approx(frames[-1].timestamp, abs=1e-3), fmt


def _frames_of(path: Path) -> list:
    import can

    return [H.LoggedFrame(m.timestamp, m.arbitration_id, bytes(m.data), "x") for m in can.LogReader(str(path))]


def test_mf4_log_decodes_with_asammdf(nominal, tmp_path):
    pytest.importorskip("asammdf")
    from asammdf import MDF

    path = tmp_path / "can.mf4"
    H.write_can_log(_frames_of(nominal / "can.log"), path)
    decoded = MDF(str(path)).extract_bus_logging({"CAN": [(str(DBC), 0)]})
    sig = decoded.get("EngineSpeed")
    assert len(sig.samples) > 300
    assert 1500 < float(sig.samples[0]) < 5000  # rpm (1st gear at 14 km/h ≈ 1970 rpm)
    # channel times are the simulated times
    assert float(sig.timestamps[0]) == pytest.approx(0.001, abs=1e-9)
    assert float(sig.timestamps[-1]) == pytest.approx(3.491, abs=1e-6)


def test_blf_replays_with_can_player(nominal, tmp_path):
    path = tmp_path / "can.blf"
    H.write_can_log(_frames_of(nominal / "can.log"), path)
    r = subprocess.run(
        [sys.executable, "-m", "can.player", "-i", "virtual", "-c", f"replay_{tmp_path.name}",
         "--ignore-timestamps", str(path)],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 0, r.stderr[-500:]


# ------------------------------------------------------------------------------ targets (H∞ nominal)
def test_nominal_shift_completed_without_faults(nominal_kpis):
    k = nominal_kpis
    assert k["shift_completed"] is True
    assert k["safe_state"] is False
    assert k["tcu_cycle_overruns"] == 0
    assert k["e2e_errors"] == 0
    assert k["emulator_commands_rejected"] == 0
    assert k["observer_bound_faults"] == 0


def test_nominal_inertia_phase_duration(nominal_kpis):
    assert nominal_kpis["inertia_phase_s"] == pytest.approx(0.40, abs=0.02)


def test_nominal_peak_jerk(nominal_kpis):
    """Met since the reference shaping (cosine output-torque transition over the whole 0.40 s
    target, no mid-phase hump) and the on-coming clutch ramp running 20 ms ahead of the motor in
    the torque phase: 3.03 m/s³ measured (was 6.13)."""
    assert nominal_kpis["peak_jerk_m_s3"] <= 5.0


def test_nominal_lockup_slip_acceleration(nominal_kpis):
    assert nominal_kpis["lockup_slip_accel_rad_s2"] <= 50.0


def _energy_floor_j(trace_dir: Path, k: dict) -> tuple[float, float]:
    """Friction-energy floor of the inertia phase for the slip trajectory actually flown.

    In the inertia phase ``T_o ≈ i_on T_c,on`` (the off-going clutch is open), so keeping the
    output torque at least at its post-shift level ``T_post`` needs ``T_c,on ≥ T_post / i_on``
    and dissipates at least ``(T_post / i_on) ∫ |slip_on| dt``. Returns (floor, T_post).
    """
    from plant_emulator.params import PlantParams

    tr = K.read_trace_csv(trace_dir / "trace.csv")
    p = PlantParams()
    g = k["to_gear"]
    i_on = p.gear_ratios[g - 1] * p.final_drives[g - 1]
    t = tr["time_s"]
    t_post = float(tr["output_torque_nm"][t >= t[-1] - 0.2].mean())
    w = (t >= k["t_inertia_start_s"]) & (t <= k["t_lockup_s"])
    slip = tr[f"slip{K.shaft_of_gear(g)}_rad_s"]
    return t_post / i_on * float(abs(np.trapezoid(slip[w], t[w]))), t_post


@pytest.mark.xfail(strict=True, reason=(
    "physically infeasible: keeping T_o at least at its post-shift level (824 N·m measured) needs "
    "T_c2 ≥ T_post/i_2 = 824/9.285 = 88.8 N·m over the inertia phase, whose slip integral is "
    "∫ω_s dt = 23.7 rad (ω_s0 = 131 rad/s, 0.41 s): ≥ 2.10 kJ; the torque-phase handover (T_c2 "
    "ramped 0 → T_pre/i_2 = 125 N·m at ≈ 125 rad/s slip over 0.1 s) adds ≥ ½·125·125·0.1 = 0.78 kJ: "
    "floor ≈ 2.9 kJ. Measured 4.38 kJ on upshift_1_2, H∞ nominal (1.49 kJ torque phase, 2.89 kJ "
    "inertia phase); see test_friction_energy_floor_exceeds_target"))
def test_nominal_friction_energy(nominal_kpis):
    assert nominal_kpis["friction_energy_j"] <= 2000.0


def test_nominal_friction_energy_no_worse_than_measured(nominal_kpis):
    """Regression bound slightly above the measured 4.38 kJ while the 2 kJ target is infeasible."""
    assert nominal_kpis["friction_energy_j"] <= 4600.0


def test_friction_energy_floor_exceeds_target(nominal, nominal_kpis):
    """Documents why the 2 kJ target is infeasible (measured, not assumed)."""
    floor, t_post = _energy_floor_j(nominal, nominal_kpis)
    assert floor > 2000.0, f"floor {floor:.0f} J (T_post {t_post:.0f} N·m): the 2 kJ target may be feasible now"
    assert nominal_kpis["friction_energy_j"] >= 0.9 * floor


def test_nominal_post_lock_oscillation(nominal_kpis):
    """Met since the motor's active damping of the shuffle during LOCKUP: 0.71 % (was 3.9 %)."""
    assert nominal_kpis["post_lock_oscillation_pct"] is not None
    assert nominal_kpis["post_lock_oscillation_pct"] <= 2.0


@pytest.fixture(scope="session")
def upshift_2_3_kpis(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("upshift_2_3")
    _simulate(out, "--scenario", "upshift_2_3", "--log-format", "log")
    return json.loads((out / "kpis.json").read_text())


def test_upshift_2_3_nominal_targets(upshift_2_3_kpis):
    """H∞ nominal targets on 2→3 (measured: 0.408 s, 2.45 m/s³, 14.3 rad/s², 0.41 %)."""
    k = upshift_2_3_kpis
    assert k["shift_completed"] is True and k["safe_state"] is False
    assert k["tcu_cycle_overruns"] == 0 and k["e2e_errors"] == 0
    assert k["inertia_phase_s"] == pytest.approx(0.40, abs=0.02)
    assert k["peak_jerk_m_s3"] <= 5.0
    assert k["lockup_slip_accel_rad_s2"] <= 50.0
    assert k["post_lock_oscillation_pct"] <= 2.0


@pytest.mark.xfail(strict=True, reason=(
    "infeasible as for 1→2: T_c1 ≥ T_post/i_3 = 549/5.742 = 95.6 N·m over a slip integral of "
    "25.7 rad (ω_s0 = 135 rad/s) is ≥ 2.46 kJ before the torque-phase handover; measured 5.38 kJ "
    "on upshift_2_3"))
def test_upshift_2_3_friction_energy(upshift_2_3_kpis):
    assert upshift_2_3_kpis["friction_energy_j"] <= 2000.0


def test_upshift_2_3_friction_energy_no_worse_than_measured(upshift_2_3_kpis):
    """Regression bound slightly above the measured 5.38 kJ."""
    assert upshift_2_3_kpis["friction_energy_j"] <= 5600.0


# ------------------------------------------------------------------------------ compare
def test_compare_outputs(compare):
    data = json.loads((compare / "compare.json").read_text())
    runs = data["runs"]
    assert [(r["controller"], r["ff_error"]) for r in runs] == list(cli.COMPARE_RUNS)
    for r in runs:
        assert all(k in r for k in K.KPI_KEYS)
    assert (compare / "compare.png").stat().st_size > 0
    md = (compare / "compare.md").read_text()
    assert "torque_rms_error_nm" in md and "PD ff 0.3" in md


def test_ff_error_hinf_beats_pd_on_output_torque_tracking(compare):
    runs = {(r["controller"], r["ff_error"]): r for r in json.loads((compare / "compare.json").read_text())["runs"]}
    hinf, pd = runs[("hinf", 0.3)], runs[("pd", 0.3)]
    assert hinf["torque_rms_error_nm"] is not None and pd["torque_rms_error_nm"] is not None
    # "by a wide margin": at least a factor 2
    assert hinf["torque_rms_error_nm"] * 2.0 <= pd["torque_rms_error_nm"]


def test_ff_error_hinf_absorbs_the_error(compare):
    runs = {(r["controller"], r["ff_error"]): r for r in json.loads((compare / "compare.json").read_text())["runs"]}
    h = runs[("hinf", 0.3)]
    assert h["shift_completed"] is True
    assert h["inertia_phase_s"] <= 0.44
    assert h["torque_rms_error_second_half_pct"] <= 5.0


# ------------------------------------------------------------------------------ robustness (slow)
@pytest.mark.slow
@pytest.mark.parametrize(
    "extra",
    [
        ["--scenario", "upshift_2_3"],
        ["--set", "plant.vehicle_mass_kg=1800"],
        ["--set", "plant.vehicle_mass_kg=1200"],
        ["--set", "plant.shaft_stiffness_nm_rad=13000"],
        ["--set", "plant.shaft_stiffness_nm_rad=7000"],
    ],
    ids=["upshift_2_3", "mass+20%", "mass-20%", "stiffness+30%", "stiffness-30%"],
)
def test_robust_targets(extra, tmp_path):
    _simulate(tmp_path, "--log-format", "log", *extra)
    k = json.loads((tmp_path / "kpis.json").read_text())
    assert k["shift_completed"] is True and k["safe_state"] is False
    assert k["inertia_phase_s"] == pytest.approx(0.40, abs=0.02)
    assert k["peak_jerk_m_s3"] <= 5.0
    assert k["lockup_slip_accel_rad_s2"] <= 50.0
    assert k["post_lock_oscillation_pct"] <= 2.0


# ------------------------------------------------------------------------------ real time
@pytest.mark.slow
def test_realtime_run(tmp_path):
    rc = cli.main(["simulate", "--realtime", "--out", str(tmp_path), "--log-format", "log"])
    assert rc == 0
    k = json.loads((tmp_path / "kpis.json").read_text())
    assert k["realtime"] is True
    assert math.isclose(k["sim_time_s"], 3.5, abs_tol=0.05)
    assert k["shift_completed"] is True


def test_observer_bound_faults_counts_cycles_outside_the_physical_bound(monkeypatch):
    """A diverging observer is counted in kpis.json (healthy runs report 0, see above)."""
    from tcu_bench import lockstep as L

    class Diverging:
        def __init__(self, obs) -> None:
            self.obs = obs

        def update(self, *a, **k):
            return 5.0e5  # far beyond what any clutch or motor can put into the output shaft

        def __getattr__(self, name):
            return getattr(self.obs, name)

    make = L.make_tcu_node

    def make_diverging(controller, ff_error):
        node = make(controller, ff_error)
        ctl = node.controller
        ctl._observers = {g: Diverging(o) for g, o in ctl._observers.items()}  # noqa: SLF001
        return node

    monkeypatch.setattr(L, "make_tcu_node", make_diverging)
    k = L.run_case("upshift_1_2", duration_s=0.2).kpis
    assert k["observer_bound_faults"] >= 1
