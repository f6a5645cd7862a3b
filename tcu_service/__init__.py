"""The TCU (device under test): pure core, supervision of its inputs, the H∞ / PD shift control,
the output guard and the asyncio service around them.

Public names are imported on first use (PEP 562): ``import tcu_service`` — which the console script
does before it parses its arguments — stays as light as the standard library, and
``import tcu_service.<module>`` pulls in only what that module needs.
"""

from __future__ import annotations

from hevcan.lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "TcuNode": "tcu_service.node",
    "TcuController": "tcu_service.core",
    "Calibration": "tcu_service.calibration",
    "NOMINAL": "tcu_service.calibration",
    "TcuInputs": "tcu_service.types",
    "TcuOutputs": "tcu_service.types",
    "ShiftPhase": "tcu_service.types",
    "run_service": "tcu_service.service",
    "run_configured": "tcu_service.service",
    "ServiceConfig": "tcu_service.config",
    "DesignConfig": "tcu_service.config",
    "TcuServiceError": "tcu_service.errors",
    "ConfigError": "tcu_service.errors",
}

__all__ = [
    "NOMINAL",
    "Calibration",
    "ConfigError",
    "DesignConfig",
    "ServiceConfig",
    "ShiftPhase",
    "TcuController",
    "TcuInputs",
    "TcuNode",
    "TcuOutputs",
    "TcuServiceError",
    "run_configured",
    "run_service",
]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
