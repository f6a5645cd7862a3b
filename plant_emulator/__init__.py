"""The rest-bus simulation around the TCU: virtual HCU, EMS, MCU, ESC, CAS, TSS and the physical
driveline, scenarios and fault injection, and the asyncio service.

Public names are imported on first use (PEP 562): ``import plant_emulator`` — which the console script
does before it parses its arguments — stays as light as the standard library, and
``import plant_emulator.<module>`` pulls in only what that module needs.
"""

from __future__ import annotations

from hevcan.lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "Emulator": "plant_emulator.emulator",
    "transmitting_gear": "plant_emulator.emulator",
    "PlantParams": "plant_emulator.params",
    "Scenario": "plant_emulator.scenario",
    "load_scenario": "plant_emulator.scenario",
    "list_scenarios": "plant_emulator.scenario",
    "valid_keys": "plant_emulator.scenario",
    "run_emulator": "plant_emulator.service",
    "EmulatorResult": "plant_emulator.service",
    "EmulatorRunConfig": "plant_emulator.config",
    "PlantEmulatorError": "plant_emulator.errors",
    "ScenarioError": "plant_emulator.errors",
    "FaultError": "plant_emulator.errors",
}

__all__ = [
    "Emulator",
    "EmulatorResult",
    "EmulatorRunConfig",
    "FaultError",
    "PlantEmulatorError",
    "PlantParams",
    "Scenario",
    "ScenarioError",
    "list_scenarios",
    "load_scenario",
    "run_emulator",
    "transmitting_gear",
    "valid_keys",
]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
