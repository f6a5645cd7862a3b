"""Exceptions of :mod:`plant_emulator`: one root, :class:`PlantEmulatorError` (cantools'
``errors.py`` pattern). Subclasses keep ``ValueError`` as a base where they did before."""

from __future__ import annotations


class PlantEmulatorError(Exception):
    """Root of every error raised by :mod:`plant_emulator`."""


class ScenarioError(PlantEmulatorError, ValueError):
    """A scenario cannot be loaded or an override is invalid (message says which and why)."""


class FaultError(PlantEmulatorError, ValueError):
    """A fault entry is malformed (unknown kind, target or parameter, wrong type)."""
