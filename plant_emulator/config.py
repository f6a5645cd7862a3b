"""Frozen configuration of ``plant-emulator run`` handed to the library (no ``argparse.Namespace``
below the CLI). Standard library only."""

from __future__ import annotations

from dataclasses import dataclass

#: default ``--wait-tcu``: how long a scenario that needs a TCU waits for its frames at t = 0
DEFAULT_WAIT_TCU_S = 30.0


@dataclass(frozen=True)
class EmulatorRunConfig:
    """Where the emulator runs, which scenario, and what it writes."""

    interface: str | None = None
    channel: str | None = None
    scenario: str = "upshift_1_2"
    overrides: tuple[str, ...] = ()
    duration_s: float | None = None  # scenario time; None = the scenario's duration_s
    trace: str | None = None
    log: str | None = None
    rt_priority: int | None = None
    wait_tcu_s: float = DEFAULT_WAIT_TCU_S  # 0 = start the scenario at once

    def __post_init__(self) -> None:
        from plant_emulator.errors import PlantEmulatorError

        if self.duration_s is not None and not self.duration_s > 0:
            raise PlantEmulatorError(f"--duration must be > 0 s, got {self.duration_s:g}")
        if not 0 <= self.wait_tcu_s <= 3600:
            raise PlantEmulatorError(f"--wait-tcu must be in [0, 3600] s, got {self.wait_tcu_s:g}")
