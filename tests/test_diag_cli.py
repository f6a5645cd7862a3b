"""``tcu-diag`` under the shared CLI runner (:func:`hevcan.cliutil.run_main`): exit codes, one-line
errors, Ctrl-C → 130, a light module import, ``python -m tcu_diag`` = the console script.

The tables and the UDS paths against a running TCU are in ``tests/test_diag_service.py``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from hevcan.cliutil import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_USAGE
from tcu_diag import cli


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tcu-diag: error: "), err
    assert "Traceback" not in err
    return lines[0]


def test_bad_isotp_parameter_is_usage_error(capsys) -> None:
    assert cli.main(["--interface", "virtual", "--stmin", "500", "info"]) == EXIT_USAGE
    assert "stmin" in _one_error_line(capsys)


def test_non_positive_timeout_is_usage_error(capsys) -> None:
    assert cli.main(["--interface", "virtual", "--timeout", "0", "info"]) == EXIT_USAGE
    assert "--timeout" in _one_error_line(capsys)


def test_unknown_did_is_argparse_usage(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--interface", "virtual", "read-did", "1234"])
    assert exc.value.code == EXIT_USAGE
    assert "unknown DID" in capsys.readouterr().err


def test_no_tcu_is_one_line_naming_the_ids(capsys) -> None:
    rc = cli.main(["--interface", "virtual", "--channel", f"no-tcu-{os.getpid()}", "--timeout", "0.05", "info"])
    assert rc == EXIT_FAILED
    line = _one_error_line(capsys)
    assert "no response" in line and "0x7E1" in line and "0x7E9" in line


def test_ctrl_c_inside_the_command_is_130(monkeypatch, capsys) -> None:
    def interrupted(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "run", interrupted)
    assert cli.main(["--interface", "virtual", "--channel", f"cc-{os.getpid()}", "info"]) == EXIT_INTERRUPTED
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["tcu-diag: interrupted"]


def test_importing_the_cli_is_light() -> None:
    code = ("import sys, tcu_diag.cli; print(' '.join(m for m in ('can', 'cantools', 'udsoncan', 'isotp') "
            "if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""


def test_python_m_is_the_console_script() -> None:
    exe = os.path.join(os.path.dirname(sys.executable), "tcu-diag")
    a = subprocess.run([sys.executable, "-m", "tcu_diag", "--help"], capture_output=True, text=True, timeout=60)
    b = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert a.returncode == b.returncode == 0
    assert a.stdout == b.stdout and "exit codes" in a.stdout


def test_ctrl_c_while_starting_is_one_line() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "tcu_diag", "--interface", "virtual", "info"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(0.3)  # inside the imports (python-can, udsoncan, the DBC), or waiting for a TCU
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in err, err
    assert proc.returncode in (EXIT_INTERRUPTED, -signal.SIGINT), err
    assert err.strip().splitlines()[-1].endswith(": interrupted"), err
