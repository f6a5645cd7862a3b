"""``tcu-bench campaign``: spec validation, deterministic draws, and the same table on 1 and 2
local workers, on an external ``dask scheduler`` + ``dask worker`` cluster, with a worker killed
mid-run and after an interrupted run finished with ``--resume``; a case that raises is a row.

Every process a test starts is bounded in time and stopped by its PID; Dask binds 127.0.0.1. The
tests that start Dask processes are in the ``realtime`` (process) tier: ``pytest -m realtime``.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tcu_bench import cli
from tcu_bench.campaign.draw import draw_case
from tcu_bench.campaign.run import TIMING_COLUMNS
from tcu_bench.campaign.spec import SpecError, load_spec, parse_spec

REPO = Path(__file__).resolve().parents[1]
SCHEDULER_CMD = [sys.executable, "-m", "distributed.cli.dask_scheduler"]  # = dask scheduler
WORKER_CMD = [sys.executable, "-m", "distributed.cli.dask_worker"]  # = dask worker
N_CASES = 6  # 2 cases per template; the third template raises
#: the tests that start Dask worker processes belong to the process tier (-m realtime)
REALTIME = pytest.mark.realtime

RAISING_TEMPLATE = """\
[scenario]
name = "unreachable"
description = "1st gear, 100 rpm at the request: no rolling start reaches it (the run raises)"
duration_s = 2.0
initial_gear = 1
request_input_speed_rpm = 100.0
events = [ { t_s = 0.5, target_gear = 2 } ]
"""

SPEC = """\
[campaign]
name = "ci"
cases = {n}
seed = 11

[parameters]
template = {{ grid = ["upshift_1_2", "upshift_3_4", "{raising}"] }}
"scenario.duration_s" = 2.0
"scenario.driver_torque_nm" = {{ uniform = [60.0, 160.0] }}
"plant.vehicle_mass_kg" = {{ uniform = [1300.0, 1800.0] }}
"plant.clutch_friction_coefficient" = {{ normal = [0.30, 0.02], bounds = [0.26, 0.34] }}
seed = {{ integers = [0, 1000] }}

[limits]
shift_completed = {{ equals = true }}
peak_jerk_m_s3 = {{ max = 10.0, target_yield = 0.9 }}
"""


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("campaign_spec")
    (d / "raises.toml").write_text(RAISING_TEMPLATE)
    p = d / "ci.toml"
    p.write_text(SPEC.format(n=N_CASES, raising=(d / "raises.toml").as_posix()))
    return p


def _campaign(*argv: str) -> int:
    return cli.main(["campaign", *argv, "--quiet"])


def _rows(out: Path) -> list[dict]:
    rows = pq.read_table(out / "results.parquet").to_pylist()
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def reference(spec_path, tmp_path_factory) -> tuple[Path, list[dict]]:
    """The campaign on a 2-worker LocalCluster (case 0 kept)."""
    out = tmp_path_factory.mktemp("campaign_ref")
    assert _campaign(str(spec_path), "--out", str(out), "--workers", "2", "--keep", "0") == 0
    return out, _rows(out)


# ---------------------------------------------------------------------------------------------
# spec validation: one clear line, exit 2, before anything runs
# ---------------------------------------------------------------------------------------------
BASE = '[campaign]\ncases = 4\nseed = 1\n[parameters]\ntemplate = "upshift_1_2"\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (BASE.replace("cases = 4", "cases = 0"), "cases must be > 0"),
        (BASE.replace("cases = 4", "cases = -3"), "cases must be > 0"),
        (BASE + '"plant.vehicle_mas_kg" = { uniform = [1200.0, 1800.0] }\n', "unknown parameter 'plant.vehicle_mas_kg'"),
        (BASE + '"plant.vehicle_mass_kg" = { uniform = [1800.0, 1200.0] }\n', "empty range"),
        (BASE + '"plant.vehicle_mass_kg" = { uniform = [1500.0, 1500.0] }\n', "empty range"),
        (BASE + '"plant.vehicle_mass_kg" = { choice = [] }\n', "non-empty list"),
        (BASE + '"plant.vehicle_mass_kg" = { uniform = [1.0, 2.0], spread = 3 }\n', "unknown distribution key 'spread'"),
        (BASE + '"plant.vehicle_mass_kg" = { normal = [1500.0, 0.0] }\n', "standard deviation > 0"),
        (BASE + 'seed = { uniform = [0.0, 5.0] }\n', "needs a float key"),
        (BASE.replace('"upshift_1_2"', '"upshift_9_9"'), "unknown scenario 'upshift_9_9'"),
        (BASE + '[limits]\npeak_jerk = { max = 10.0 }\n', "unknown KPI 'peak_jerk'"),
        (BASE + '[limits]\npeak_jerk_m_s3 = { min = 10.0, max = 5.0 }\n', "empty range"),
        (BASE.replace("seed = 1\n", "seed = 1\nworkers = 3\n"), "unknown key 'workers'"),
        (BASE + "[extra]\n", "unknown top-level key 'extra'"),
        (BASE.replace('template = "upshift_1_2"\n', ""), "parameters.template is required"),
    ],
)
def test_bad_specs_are_one_clear_error(tmp_path, capsys, text, message) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(SpecError, match=message):
        load_spec(p)
    out = tmp_path / "out"
    assert _campaign(str(p), "--out", str(out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tcu-bench: error: ") and message.split("'")[0] in err[0]
    assert not out.exists()  # nothing ran, nothing written


def test_bad_options_are_one_clear_error(spec_path, tmp_path, capsys) -> None:
    for argv, message in ((["--retry-errors"], "--retry-errors goes with --resume"),
                          (["--keep", "99"], "--keep: case 99 does not exist"),
                          (["--scheduler", "localhost"], "--scheduler expects an address like tcp://HOST:PORT")):
        assert _campaign(str(spec_path), "--out", str(tmp_path / "o"), *argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "o").exists()


def test_a_value_the_scenario_rejects_is_a_spec_error() -> None:
    with pytest.raises(SpecError, match="scenario.initial_gear"):
        parse_spec(BASE + '"scenario.initial_gear" = { choice = [1, 9] }\n')


def test_limits_pass_inclusive_bounds_and_fail_missing_kpis() -> None:
    spec = parse_spec(BASE + '[limits]\ninertia_phase_s = { min = 0.32, max = 0.48 }\n'
                             'shift_completed = { equals = true }\npeak_jerk_m_s3 = { max = 10.0 }\n')
    band, done, jerk = spec.limits
    assert band.passes(0.32) and band.passes(0.48) and not band.passes(0.481) and not band.passes(None)
    assert done.passes(True) and not done.passes(False) and not done.passes(None)
    assert jerk.passes(10.0) and not jerk.passes(10.5) and not jerk.passes(True)
    assert band.badness(0.40) < band.badness(0.47) < 0 < band.badness(0.50) < band.badness(None)


# ---------------------------------------------------------------------------------------------
# deterministic draws
# ---------------------------------------------------------------------------------------------
def test_case_i_does_not_depend_on_n_order_or_the_other_parameters(spec_path) -> None:
    spec = load_spec(spec_path)
    big = spec.with_cases(60)
    forward = [draw_case(spec, i) for i in range(N_CASES)]
    assert [draw_case(big, i) for i in reversed(range(N_CASES))][::-1] == forward
    assert len({c.values["plant.vehicle_mass_kg"] for c in forward}) == N_CASES
    # grid: every template in turn, so N/G cases each
    assert [c.values["template"].rsplit("/", 1)[-1] for c in forward[:3]] == ["upshift_1_2", "upshift_3_4", "raises.toml"]
    # adding a parameter does not move the others' draws
    text = spec_path.read_text().replace("[limits]", '"plant.road_grade_pct" = { uniform = [-5.0, 8.0] }\n\n[limits]')
    more = parse_spec(text, "more", spec_path.parent)
    for i in range(N_CASES):
        a, b = draw_case(spec, i).values, draw_case(more, i).values
        assert {k: b[k] for k in a} == a
    for c in forward:
        assert 0.26 <= c.values["plant.clutch_friction_coefficient"] <= 0.34
        assert 60.0 <= c.values["scenario.driver_torque_nm"] <= 160.0


def test_of_nominal_factors_scale_the_template_value() -> None:
    spec = parse_spec(BASE + '"plant.shaft_stiffness_nm_rad" = { uniform = [0.7, 1.3], of_nominal = true }\n')
    vals = [draw_case(spec, i).values["plant.shaft_stiffness_nm_rad"] for i in range(20)]
    assert all(7000.0 <= v <= 13000.0 for v in vals) and max(vals) - min(vals) > 1000.0


# ---------------------------------------------------------------------------------------------
# the campaign itself
# ---------------------------------------------------------------------------------------------
@REALTIME
def test_reference_table_summary_report_and_error_rows(reference, spec_path) -> None:
    out, rows = reference
    assert [r["case_id"] for r in rows] == list(range(N_CASES))
    raising = [r for r in rows if r["template"].endswith("raises.toml")]
    assert len(raising) == 2
    for r in raising:
        assert r["error"].startswith("ScenarioError") and "start speed" in r["error"]
        assert r["pass"] is False and r["shift_completed"] is None
    ok = [r for r in rows if not r["template"].endswith("raises.toml")]
    assert all(r["error"] == "" and r["shift_completed"] is not None for r in ok)
    assert {r["gear_pair"] for r in ok} == {"1->2", "3->4"}
    for r in rows:
        assert r["pass"] == (r["pass.shift_completed"] and r["pass.peak_jerk_m_s3"] and not r["error"])
        assert r["reproduce"].startswith("tcu-bench simulate ")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] == N_CASES and summary["errors"] == 2 and summary["missing"] == 0
    assert set(summary["per_gear_pair"]) == {"1->2", "3->4"}
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 3 and "Worst cases" in html
    csv_head = (out / "results.csv").read_text().splitlines()[0]
    assert csv_head.startswith('"case_id","template","gear_pair"')
    kept = json.loads((out / "cases" / "0" / "kpis.json").read_text())
    assert {k: kept[k] for k in ("inertia_phase_s", "peak_jerk_m_s3")} == {
        k: rows[0][k] for k in ("inertia_phase_s", "peak_jerk_m_s3")}


@REALTIME
def test_a_row_equals_the_simulate_run_of_its_reproduce_command(reference, tmp_path, capsys) -> None:
    _, rows = reference
    row = rows[1]  # upshift_3_4, a solved start speed
    argv = shlex.split(row["reproduce"])
    assert argv[:2] == ["tcu-bench", "simulate"]
    assert cli.main(argv[1:] + ["--out", str(tmp_path), "--log-format", "log"]) == 0
    capsys.readouterr()
    kpis = json.loads((tmp_path / "kpis.json").read_text())
    for k, v in kpis.items():
        if k in TIMING_COLUMNS:
            continue
        assert row[k] == (" ".join(v) if isinstance(v, list) else v), k


@REALTIME
def test_one_worker_after_an_interrupt_and_resume_gives_the_same_table(reference, spec_path, tmp_path) -> None:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "tcu_bench", "campaign", str(spec_path), "--out", str(out), "--workers", "1",
           "--batch-size", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        deadline = time.monotonic() + 120
        for line in proc.stderr:  # non-TTY progress: "campaign: k/N cases"
            if line.startswith("campaign: ") and not line.startswith(f"campaign: {N_CASES}/"):
                break
            assert time.monotonic() < deadline, "no progress line"
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 130
    partial = pq.read_table(out / "results.parquet").to_pylist()
    assert 1 <= len(partial) < N_CASES
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    assert _campaign(str(spec_path), "--out", str(out), "--workers", "1", "--resume") == 0
    final = pq.read_table(out / "results.parquet").to_pylist()
    # the rows of the interrupted run are kept as they were (same wall time), the rest were run
    by_id = {r["case_id"]: r for r in final}
    assert all(by_id[r["case_id"]]["case_wall_s"] == r["case_wall_s"] for r in partial)
    assert _rows(out) == reference[1]


# ---------------------------------------------------------------------------------------------
# an external cluster: dask scheduler + two dask worker processes on 127.0.0.1
# ---------------------------------------------------------------------------------------------
def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


@pytest.fixture(scope="module")
def external_cluster(tmp_path_factory):
    from distributed import Client

    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    env = dict(os.environ)
    procs = [subprocess.Popen([*SCHEDULER_CMD, "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=open(d / "scheduler.log", "w"), env=env)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            assert time.monotonic() < deadline and procs[0].poll() is None, "the scheduler did not start"
            time.sleep(0.2)
        for i in range(2):
            procs.append(subprocess.Popen(
                [*WORKER_CMD, "--scheduler-file", str(sched_file), "--host", "127.0.0.1", "--nworkers", "1",
                 "--nthreads", "1", "--no-dashboard", "--death-timeout", "60"],
                stdout=subprocess.DEVNULL, stderr=open(d / f"worker{i}.log", "w"), env=env))
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
            yield address, client
    finally:
        _stop(procs[1:])
        _stop(procs[:1])


@REALTIME
def test_external_scheduler_gives_the_same_table(reference, spec_path, external_cluster, tmp_path, monkeypatch) -> None:
    address, _ = external_cluster
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", address)  # the environment variable works like --scheduler
    out = tmp_path / "ext"
    assert _campaign(str(spec_path), "--out", str(out)) == 0
    assert _rows(out) == reference[1]
    assert json.loads((out / "summary.json").read_text())["execution"]["workers"] == 2


@REALTIME
def test_a_worker_killed_mid_run_is_recomputed_and_the_table_is_the_same(reference, spec_path, external_cluster,
                                                                          tmp_path) -> None:
    address, client = external_cluster
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "tcu_bench", "campaign", str(spec_path), "--out", str(out), "--scheduler", address,
           "--batch-size", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    killed = None
    try:
        deadline = time.monotonic() + 120
        while killed is None:
            assert time.monotonic() < deadline and proc.poll() is None, "no campaign task ever ran"
            busy = [w for w, keys in client.processing().items() if any("campaign-" in str(k) for k in keys)]
            if busy:
                pids = client.run(os.getpid, workers=busy[:1])
                killed = pids[busy[0]]
                os.kill(killed, signal.SIGKILL)  # the worker process, mid-task (its nanny restarts it)
            else:
                time.sleep(0.05)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, err[-2000:]
    assert _rows(out) == reference[1]
    client.wait_for_workers(2, timeout=60)  # the nanny restarted the killed process
    assert killed not in client.run(os.getpid).values()
