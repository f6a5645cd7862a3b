"""What every console script of the project shares: exit codes, one-line errors, output checks.

``tcu-service``, ``plant-emulator`` and ``tcu-bench`` (and any later CLI) map the same failure to
the same exit code and document the table in their ``--help`` epilog (:data:`EXIT_CODES_EPILOG`):

====  ===========================================================================================
code  meaning
====  ===========================================================================================
0     success (a run stopped by Ctrl-C / SIGTERM after it started is a clean stop: 0)
1     the run failed: the bus failed while running, the scenario did not complete, no TCU came,
      a bench run raised, an attack case failed
2     bad usage or bad input: arguments, scenario file, ``--set`` key or value, an output path
      that cannot be written, a missing or unsupported file extension
3     the CAN bus could not be opened (unknown interface, missing device, refused channel)
130   interrupted (Ctrl-C) before the run started, e.g. while importing, or a second Ctrl-C
      during shutdown
141   the output pipe was closed early (e.g. ``… | head``); nothing is wrong
====  ===========================================================================================

Bad input is one line ``PROG: error: …`` on stderr, never a Python traceback (:func:`run_main`).
This module imports only the standard library (it runs before the heavy imports, so a Ctrl-C
while they load is already handled).
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from hevcan.errors import HevcanError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_BUS = 3
EXIT_INTERRUPTED = 130
EXIT_PIPE = 141

EXIT_CODES_EPILOG = """\
exit codes (the same in every program of this project):
  0    success (Ctrl-C / SIGTERM after the run started is a clean stop)
  1    the run failed (bus failed while running, scenario not completed,
       no TCU, a run raised, an attack case failed)
  2    bad usage or bad input (arguments, scenario, --set, output path)
  3    the CAN bus could not be opened
  130  interrupted before the run started, or a second Ctrl-C in shutdown
  141  output pipe closed early (e.g. | head)"""


def ff_error_arg(text: str) -> float:
    """argparse type of ``--ff-error``: the feed-forward error F in [0, 1) (FF scaled by 1 − F)."""
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1) (0.3 = 30 % feed-forward error), got {value:g}")
    return value


def positive_float_arg(text: str) -> float:
    """argparse type of a strictly positive number (durations, time-outs)."""
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value:g}")
    return value


@contextlib.contextmanager
def interrupts_deferred():
    """Hold SIGINT (Ctrl-C) for the duration of the block; one that arrives meanwhile is delivered
    (``KeyboardInterrupt``) as the block ends.

    For third-party imports: asammdf, which python-can imports at ``import can`` whenever it is
    installed, wraps optional imports in a bare ``except:`` and so swallows a Ctrl-C that lands
    there — the command would then run on as if nothing had been pressed.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def import_deferring_interrupts(*modules: str) -> None:
    """Import ``modules`` with Ctrl-C held (:func:`interrupts_deferred`)."""
    with interrupts_deferred():
        for name in modules:
            importlib.import_module(name)


class CliError(HevcanError):
    """A command-line failure with its exit code; the message is the one line the user sees."""

    exit_code = EXIT_FAILED

    def __init__(self, message: str, exit_code: int | None = None) -> None:
        super().__init__(message)
        if exit_code is not None:
            self.exit_code = exit_code


class UsageError(CliError, ValueError):
    """Bad usage or bad input (exit 2)."""

    exit_code = EXIT_USAGE


def _describe_os_error(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_output_dir(path: str | os.PathLike[str], flag: str) -> Path:
    """Create ``path`` (and parents) or raise :class:`UsageError` saying what to do instead."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create the {flag} folder {str(p)!r}: {_describe_os_error(exc)}; "
                         f"pass {flag} a folder you can write (e.g. {flag} /tmp/{p.name or 'out'})") from None
    if not p.is_dir():
        raise UsageError(f"{flag} {str(p)!r} exists and is not a folder; pass another {flag}")
    import tempfile

    try:  # the only reliable test (root, read-only mounts, /proc): write a file there
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as exc:
        raise UsageError(f"{flag} folder {str(p)!r} is not writable ({_describe_os_error(exc)}); pass {flag} "
                         f"a folder you can write (e.g. {flag} /tmp/{p.name or 'out'})") from None
    return p


def check_output_file(path: str | os.PathLike[str], flag: str,
                      suffixes: Iterable[str] | None = None) -> Path:
    """Check before any work that ``path`` can be written: its folder exists and is writable, it
    is not a folder, and (if ``suffixes`` is given) its extension is one of them."""
    p = Path(path)
    if suffixes is not None:
        allowed = sorted({s.lower() for s in suffixes})
        if p.suffix.lower() not in allowed:
            shown = p.suffix or "no extension"
            raise UsageError(f"{flag} {str(p)!r}: unsupported file type ({shown}); use one of "
                             f"{' '.join(allowed)}")
    if p.is_dir():
        raise UsageError(f"{flag} {str(p)!r} is a folder; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{flag} {str(p)!r}: folder {str(parent)!r} does not exist; create it or "
                         "choose another path")
    try:  # the only reliable test (root, read-only mounts, /proc): open it for writing
        if p.exists():
            with open(p, "ab"):
                pass
        else:
            with open(p, "xb"):
                pass
            p.unlink()
    except OSError as exc:
        raise UsageError(f"{flag} {str(p)!r} is not writable ({_describe_os_error(exc)}); choose a path "
                         f"you can write (e.g. /tmp/{p.name})") from None
    return p


def _silence_stdout() -> None:
    """After a closed pipe: point stdout at /dev/null so the interpreter's final flush is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def run_main(prog: str, main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None,
             bus_errors: tuple[type[BaseException], ...] = ()) -> int:
    """Call ``main(argv)`` and turn every expected failure into one stderr line and an exit code.

    ``CliError`` → its code; ``bus_errors`` (e.g. :class:`hevcan.errors.BusOpenError`) → 3;
    ``KeyboardInterrupt`` → 130; ``BrokenPipeError`` on stdout → 141. ``SystemExit`` (argparse)
    passes through; anything else is a bug and keeps its traceback.

    With ``argv=None`` the command line is the process's own (a console script), and the process
    exits next: the objects left are then frozen (:func:`gc.freeze`), so that the interpreter's
    final full collection does not traverse everything the command made only for the OS to free
    the memory anyway (``tcu-bench simulate``: ≈ 0.4 s of its ≈ 3 s). Every output is written
    and closed by then; ``atexit`` handlers and reference-count deallocation still run, only the
    finalizers of objects in unreachable cycles are skipped. In-process callers pass ``argv``
    and keep their collector as it was.
    """
    try:
        return _run_main(prog, main, argv, bus_errors)
    finally:
        if argv is None:
            gc.freeze()


def _run_main(prog: str, main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None,
              bus_errors: tuple[type[BaseException], ...]) -> int:
    try:
        return int(main(argv))
    except CliError as exc:
        _print_error(prog, str(exc))
        return exc.exit_code
    except KeyboardInterrupt:
        _print_error(prog, "interrupted", prefix="")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_PIPE
    except bus_errors as exc:
        _print_error(prog, str(exc))
        return EXIT_BUS


def _print_error(prog: str, message: str, prefix: str = "error: ") -> None:
    try:
        print(f"{prog}: {prefix}{message}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def can_log_suffixes() -> tuple[str, ...]:
    """File extensions python-can's ``can.Logger`` writes (``.gz`` may follow any of them)."""
    from can.io.logger import MESSAGE_WRITERS

    return tuple(sorted(MESSAGE_WRITERS))


def check_can_log_file(path: str | os.PathLike[str], flag: str = "--log") -> Path:
    """A CAN log path python-can can write: known extension, writable folder, and for ``.mf4``
    the optional ``asammdf`` package present. Raises :class:`UsageError` before any work."""
    p = Path(path)
    suffixes = can_log_suffixes()
    inner = Path(p.stem) if p.suffix.lower() == ".gz" else p
    if inner.suffix.lower() not in suffixes:
        raise UsageError(f"{flag} {str(p)!r}: unknown CAN log format ({inner.suffix or 'no extension'}); "
                         f"use one of {' '.join(suffixes)} (optionally + .gz)")
    if inner.suffix.lower() == ".mf4":
        import importlib.util

        if importlib.util.find_spec("asammdf") is None:
            raise UsageError(f"{flag} {str(p)!r}: MF4 logs need asammdf: pip install -e \".[mf4]\"")
    return check_output_file(p, flag)


def process_elapsed_s() -> float | None:
    """Seconds since this process started (interpreter start-up and imports included), from
    ``/proc``; ``None`` where that is not available."""
    try:
        with open("/proc/self/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        start_ticks = int(fields[19])  # field 22 (starttime), counted after "pid (comm)"
        with open("/proc/uptime", encoding="ascii") as fh:
            uptime = float(fh.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError, AttributeError):
        return None
