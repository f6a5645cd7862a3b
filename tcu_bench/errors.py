"""Exceptions of :mod:`tcu_bench`: one root, :class:`BenchError` (cantools' ``errors.py`` pattern)."""

from __future__ import annotations


class BenchError(RuntimeError):
    """Root of every error raised by :mod:`tcu_bench`: a bench run could not be set up (message says why)."""
