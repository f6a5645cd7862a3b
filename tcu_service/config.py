"""Frozen configurations the command line hands to the library (no ``argparse.Namespace`` below
the CLI). Standard library only: the CLI builds and checks them before any heavy import."""

from __future__ import annotations

from dataclasses import dataclass

CONTROLLERS = ("hinf", "pd")
TICKER_MODES = ("auto", "timerfd", "call_at", "hybrid")
GC_MODES = ("freeze", "off", "on")
SHIFT_CHOICES = ("1-2", "2-3", "3-4", "4-5", "5-6")


@dataclass(frozen=True)
class ServiceConfig:
    """``tcu-service run``: where and how the TCU runs (see :func:`tcu_service.service.run_service`)."""

    interface: str | None = None
    channel: str | None = None
    controller: str = "hinf"
    ff_error: float = 0.0
    log: str | None = None
    duration_s: float | None = None
    ticker_mode: str = "auto"
    gc_mode: str = "freeze"
    timing_log: str | None = None
    rt_priority: int | None = None
    # diagnostics (UDS over ISO-TP on the same bus; docs/DIAGNOSTICS.md)
    diagnostics: bool = True
    dtc_store: str | None = None  # None: the per-user default store
    vin: str | None = None
    diag_secret: str | None = None

    def __post_init__(self) -> None:
        from tcu_service.errors import ConfigError

        if self.controller not in CONTROLLERS:
            raise ConfigError(f"controller must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}")
        if not 0.0 <= self.ff_error < 1.0:
            raise ConfigError(f"ff_error must be in [0, 1), got {self.ff_error:g}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"duration must be > 0 s, got {self.duration_s:g}")
        if self.ticker_mode not in TICKER_MODES:
            raise ConfigError(f"ticker must be one of {', '.join(TICKER_MODES)}, got {self.ticker_mode!r}")
        if self.gc_mode not in GC_MODES:
            raise ConfigError(f"gc must be one of {', '.join(GC_MODES)}, got {self.gc_mode!r}")


@dataclass(frozen=True)
class DesignConfig:
    """``tcu-service design``: which upshift, and where the report goes."""

    from_gear: int = 1
    to_gear: int = 2
    json_file: str | None = None
    plot_file: str | None = None
    ts_s: float = 0.01

    def __post_init__(self) -> None:
        from tcu_service.errors import ConfigError

        if not (1 <= self.from_gear <= 5 and self.to_gear == self.from_gear + 1):
            raise ConfigError(f"shift must be an upshift n-(n+1), one of {', '.join(SHIFT_CHOICES)}; "
                              f"got {self.from_gear}-{self.to_gear}")
        if not 0 < self.ts_s <= 0.1:
            raise ConfigError(f"sample time must be in (0, 0.1] s, got {self.ts_s:g}")
