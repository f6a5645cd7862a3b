"""Exceptions of the CAN layer: one root, :class:`HevcanError`, as in cantools' ``errors.py``.

Callers that only want "something about the bus or the matrix went wrong" catch the root; the
subclasses keep their historical built-in bases (``ValueError`` / ``RuntimeError``) so existing
``except ValueError`` code keeps working.
"""

from __future__ import annotations


class HevcanError(Exception):
    """Root of every error raised by :mod:`hevcan`."""


class DbcError(HevcanError, ValueError):
    """The DBC file is missing, malformed, or violates the project's CAN-matrix rules."""


class EncodeRangeError(HevcanError, ValueError):
    """A physical value is outside the DBC range of its signal (or a signal is missing/unknown)."""

    def __init__(self, message: str, signal: str, value: object, detail: str) -> None:
        super().__init__(f"{message}.{signal} = {value!r}: {detail}")
        self.message = message
        self.signal = signal
        self.value = value


class BusOpenError(HevcanError, RuntimeError):
    """The bus could not be opened; the message says what failed and what to use instead."""
