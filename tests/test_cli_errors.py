"""The front door: every bad input is one stderr line, the documented exit code, no traceback;
the same failure has the same code in every program; ``python -m pkg`` is the console script.

Most cases call ``main()`` in-process (fast); the ones about the process itself (Ctrl-C while
importing, a second Ctrl-C in shutdown, a closed pipe, light imports) run subprocesses, each
bounded in time and stopped by its PID.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from hevcan.cliutil import EXIT_BUS, EXIT_INTERRUPTED, EXIT_PIPE, EXIT_USAGE
from plant_emulator import cli as plant_cli
from tcu_bench import cli as bench_cli
from tcu_diag import cli as diag_cli
from tcu_service import cli as tcu_cli

PROGRAMS = {"tcu-service": tcu_cli.main, "plant-emulator": plant_cli.main, "tcu-bench": bench_cli.main,
            "tcu-diag": diag_cli.main}
UNWRITABLE = "/proc/no_such_dir"  # a folder not creatable even for root
UNWRITABLE_FILE_DIR = "/proc"  # a folder no file can be created in, even for root

CASES = [
    # (program, argv, exit code, words the one line must contain)
    ("tcu-service", ["design", "--json", "/nonexistent_dir/d.json"], EXIT_USAGE, ["--json", "does not exist"]),
    ("tcu-service", ["design", "--plot", f"{UNWRITABLE_FILE_DIR}/d.png"], EXIT_USAGE, ["--plot"]),
    ("tcu-service", ["design", "--plot", "design.xyz"], EXIT_USAGE, ["--plot", ".xyz", ".png"]),
    ("tcu-service", ["run", "--interface", "virtual", "--log", f"{UNWRITABLE_FILE_DIR}/tcu.blf"], EXIT_USAGE, ["--log", "not writable"]),
    ("tcu-service", ["run", "--interface", "virtual", "--log", "tcu.xyz"], EXIT_USAGE, ["--log", ".xyz", ".blf"]),
    ("tcu-service", ["run", "--interface", "socketcan", "--channel", "nosuchcan0"], EXIT_BUS, ["socketcan"]),
    ("tcu-service", ["run", "--interface", "udp_multicast", "--channel", "239.0.0.1"], EXIT_BUS, ["ff11"]),
    ("plant-emulator", ["run", "-i", "socketcan", "-c", "nosuchcan0"], EXIT_BUS, ["socketcan"]),
    ("plant-emulator", ["run", "-i", "udp_multicast", "-c", "239.0.0.1"], EXIT_BUS, ["ff11"]),
    ("plant-emulator", ["run", "-i", "virtual", "--trace", f"{UNWRITABLE_FILE_DIR}/t.csv"], EXIT_USAGE, ["--trace"]),
    ("plant-emulator", ["run", "-i", "virtual", "--log", "t.xyz"], EXIT_USAGE, ["--log", ".xyz"]),
    ("plant-emulator", ["run", "-i", "virtual", "--set", "plant.vehicle_mass_kg=-5"], EXIT_USAGE,
     ["plant.vehicle_mass_kg", "-5", "allowed"]),
    ("plant-emulator", ["run", "-i", "virtual", "--set", "plant.dt_s=0"], EXIT_USAGE, ["plant.dt_s", "= 0", "allowed"]),
    ("plant-emulator", ["run", "-i", "virtual", "--wait-tcu", "-1"], EXIT_USAGE, ["--wait-tcu"]),
    ("tcu-bench", ["simulate", "--set", "plant.vehicle_mass_kg=0"], EXIT_USAGE, ["plant.vehicle_mass_kg", "allowed"]),
    ("tcu-bench", ["simulate", "--set", "plant.clutch_friction_coefficient=1.5"], EXIT_USAGE,
     ["plant.clutch_friction_coefficient", "(0, 1]"]),
    ("tcu-bench", ["simulate", "--set", "plant.road_grade_pct=31"], EXIT_USAGE, ["plant.road_grade_pct", "[-30, 30]"]),
    ("tcu-bench", ["simulate", "--set", "plant.substeps=0"], EXIT_USAGE, ["plant.substeps"]),
    ("tcu-bench", ["simulate", "--set", "plant.vehicle_mas=1500"], EXIT_USAGE,
     ["plant.vehicle_mass_kg", "--list-keys"]),
    ("tcu-bench", ["simulate", "--out", f"{UNWRITABLE}/out"], EXIT_USAGE, ["--out", "pass --out"]),
    ("tcu-bench", ["compare", "--out", f"{UNWRITABLE}/out"], EXIT_USAGE, ["--out"]),
    ("tcu-diag", ["--interface", "socketcan", "--channel", "nosuchcan0", "info"], EXIT_BUS, ["socketcan"]),
]


@pytest.mark.parametrize(("prog", "argv", "code", "words"), CASES, ids=[f"{c[0]} {' '.join(c[1])}" for c in CASES])
def test_bad_input_is_one_line_and_its_exit_code(prog, argv, code, words, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    rc = PROGRAMS[prog](argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert rc == code, captured.err
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), captured.err
    assert "Traceback" not in captured.err
    for word in words:
        assert word in lines[0], lines[0]
    assert len(lines[0]) < 400
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_design_paths_are_checked_before_the_design_work(monkeypatch, capsys) -> None:
    import tcu_design.report as report

    def never(*a, **k):  # the seconds of synthesis must not start for a path that cannot be written
        raise AssertionError("design started before the output paths were checked")

    monkeypatch.setattr(report, "design_inertia_controller", never)
    assert tcu_cli.main(["design", "--plot", "x.xyz"]) == EXIT_USAGE
    assert tcu_cli.main(["design", "--json", "/nonexistent_dir/d.json"]) == EXIT_USAGE
    capsys.readouterr()


def test_unknown_key_lists_five_closest_and_stays_short(capsys) -> None:
    assert bench_cli.main(["simulate", "--set", "plant.mass=1"]) == EXIT_USAGE
    line = capsys.readouterr().err.strip()
    closest = line.split("closest: ")[1].split(";")[0].split(", ")
    assert len(closest) == 5 and len(line) < 300


def test_every_help_documents_the_exit_codes(capsys) -> None:
    for prog, main in PROGRAMS.items():
        sub = {"tcu-service": ["run", "design"], "plant-emulator": ["run"], "tcu-bench": ["simulate", "compare"],
               "tcu-diag": []}[prog]
        for argv in ([], *([s] for s in sub)):
            with pytest.raises(SystemExit) as exc:
                main([*argv, "--help"])
            assert exc.value.code == 0
            out = capsys.readouterr().out
            assert "exit codes" in out and "3    the CAN bus could not be opened" in out, (prog, argv)


def test_bench_output_folder_of_other_files_is_not_replaced(tmp_path, capsys) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    assert bench_cli.main(["simulate", "--out", str(tmp_path)]) == EXIT_USAGE
    assert "notes.txt" in capsys.readouterr().err and (tmp_path / "notes.txt").read_text() == "mine"


# ----------------------------------------------------------------------------- processes
def _popen(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise
    return proc.returncode, out, err


def test_console_modules_import_nothing_heavy() -> None:
    code = ("import sys; import hevcan, tcu_service, plant_emulator, tcu_bench, tcu_service.cli, plant_emulator.cli, "
            "tcu_bench.cli; print(' '.join(m for m in ('can', 'cantools', 'numpy', 'scipy', 'control', 'matplotlib') "
            "if m in sys.modules))")
    rc, out, err = _finish(_popen(["-c", code]))
    assert rc == 0, err
    assert out.strip() == ""


@pytest.mark.parametrize(("args", "delay_s"), [(["-m", "tcu_bench", "simulate"], 1.0), (["-m", "tcu_service", "design"], 0.3),
                                             (["-m", "tcu_service", "run", "--interface", "virtual"], 0.6)])
def test_ctrl_c_while_starting_is_one_line(args, delay_s, tmp_path) -> None:
    proc = _popen(args + ["--out", str(tmp_path / "out")] if args[-1] == "simulate" else args)
    # importing and designing take seconds: this lands in the start-up (not earlier: a Ctrl-C
    # while the interpreter itself initialises, before any project code, is Python's own)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    rc, _, err = _finish(proc)
    assert "Traceback" not in err
    # 130, or killed by SIGINT after the handler ran (CPython does that when the interrupt hit a
    # C extension's PyRun_* call during an import); a shell shows 130 for both
    assert rc in (EXIT_INTERRUPTED, -signal.SIGINT), err
    assert err.strip().splitlines()[-1].endswith(": interrupted")
    assert not (tmp_path / "out").exists()  # nothing that looks like a result


def test_second_ctrl_c_during_shutdown_is_no_traceback() -> None:
    proc = _popen(["-m", "tcu_service", "run", "--interface", "virtual", "--channel", f"cc-{os.getpid()}"])
    try:
        deadline = time.monotonic() + 60.0
        line = ""
        while "running on" not in line:  # bounded: start-up on a loaded machine takes seconds
            assert time.monotonic() < deadline and proc.poll() is None, line
            line = proc.stderr.readline()
        proc.send_signal(signal.SIGINT)
        time.sleep(0.005)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        rc, _, err = _finish(proc, 30.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in err
    assert rc in (0, EXIT_INTERRUPTED), err
    assert all(x.startswith("tcu-service:") for x in err.strip().splitlines()), err


def test_closed_pipe_is_not_a_traceback() -> None:
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from plant_emulator.cli import main; "
                             "sys.exit(main(['run', '--list-keys'] ))"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader went away, as `| head` does
    try:
        err = proc.stderr.read().decode()
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert rc == EXIT_PIPE


@pytest.mark.parametrize(("module", "script"), [("tcu_service", "tcu-service"), ("plant_emulator", "plant-emulator"),
                                                ("tcu_bench", "tcu-bench")])
def test_python_m_is_the_console_script(module, script) -> None:
    exe = os.path.join(os.path.dirname(sys.executable), script)
    a = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    b = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert a.returncode == b.returncode == 0
    assert a.stdout == b.stdout


def test_console_run_freezes_what_is_left_in_process_runs_do_not() -> None:
    """A console command (``argv=None``) leaves its objects frozen, so the interpreter's final
    collection skips them, on success and on a one-line error; a caller passing ``argv`` keeps its
    collector as it was."""
    import gc

    from hevcan.cliutil import UsageError, run_main

    before = gc.get_freeze_count()
    assert run_main("x", lambda a: 0, []) == 0
    assert gc.get_freeze_count() == before

    def bad(a):
        raise UsageError("impossible value")

    code = ("import gc, sys; from hevcan.cliutil import UsageError, run_main\n"
            "def bad(a):\n    raise UsageError('impossible value')\n"
            "f = sys.argv[1] == 'ok'\n"
            "rc = run_main('x', (lambda a: 0) if f else bad, None)\n"
            "print(rc, gc.get_freeze_count() > 0)\n")
    ok = subprocess.run([sys.executable, "-c", code, "ok"], capture_output=True, text=True, timeout=60)
    err = subprocess.run([sys.executable, "-c", code, "bad"], capture_output=True, text=True, timeout=60)
    assert ok.stdout.split() == ["0", "True"], ok.stderr
    assert err.stdout.split() == [str(EXIT_USAGE), "True"], err.stderr
    assert err.stderr.strip() == "x: error: impossible value"
    assert run_main("x", bad, []) == EXIT_USAGE and gc.get_freeze_count() == before
