"""The shared CAN layer of the project: the DBC, codec, E2E, receive supervision and bus factory.

Both the TCU (``tcu_service``) and the rest-bus simulation (``plant_emulator``) use this package;
neither owns it and neither imports the other, so a codec or supervision bug cannot hide on both
sides of the closed loop at once.

The public names below are imported on first use (PEP 562), so ``import hevcan`` — which every
console script does before parsing its arguments — stays as light as the standard library.
"""

from __future__ import annotations

from hevcan.lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "DEFAULT_MULTICAST_GROUP": "hevcan.busfactory",
    "DEFAULT_VIRTUAL_CHANNEL": "hevcan.busfactory",
    "open_bus": "hevcan.busfactory",
    "resolve_bus_config": "hevcan.busfactory",
    "COUNTER_MODULO": "hevcan.codec",
    "CanCodec": "hevcan.codec",
    "E2ETransmitter": "hevcan.codec",
    "MessageSpec": "hevcan.codec",
    "SignalSpec": "hevcan.codec",
    "load_database": "hevcan.codec",
    "dbc_path": "hevcan.dbc",
    "BusOpenError": "hevcan.errors",
    "DbcError": "hevcan.errors",
    "EncodeRangeError": "hevcan.errors",
    "HevcanError": "hevcan.errors",
    "BusNode": "hevcan.node",
    "FrameVerdict": "hevcan.supervision",
    "MessageStatus": "hevcan.supervision",
    "RxSupervisor": "hevcan.supervision",
    "SmState": "hevcan.supervision",
}

__all__ = [
    "COUNTER_MODULO",
    "DEFAULT_MULTICAST_GROUP",
    "DEFAULT_VIRTUAL_CHANNEL",
    "BusNode",
    "BusOpenError",
    "CanCodec",
    "DbcError",
    "E2ETransmitter",
    "EncodeRangeError",
    "FrameVerdict",
    "HevcanError",
    "MessageSpec",
    "MessageStatus",
    "RxSupervisor",
    "SignalSpec",
    "SmState",
    "dbc_path",
    "load_database",
    "open_bus",
    "resolve_bus_config",
]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
