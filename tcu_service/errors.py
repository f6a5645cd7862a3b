"""Exceptions of :mod:`tcu_service`: one root, :class:`TcuServiceError` (cantools' ``errors.py``).

The command-line layer maps them to the project's exit codes (:mod:`hevcan.cliutil`).
"""

from __future__ import annotations


class TcuServiceError(Exception):
    """Root of every error raised by :mod:`tcu_service`."""


class ConfigError(TcuServiceError, ValueError):
    """A run or design configuration is invalid (the message names the option and the fix)."""
