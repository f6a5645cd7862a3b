"""The shared CAN layer of the project: the DBC, codec, E2E, receive supervision and bus factory.

Both the TCU (``tcu_service``) and the rest-bus simulation (``plant_emulator``) use this package;
neither owns it and neither imports the other, so a codec or supervision bug cannot hide on both
sides of the closed loop at once.
"""

from hevcan.busfactory import DEFAULT_MULTICAST_GROUP, DEFAULT_VIRTUAL_CHANNEL, open_bus, resolve_bus_config
from hevcan.codec import COUNTER_MODULO, CanCodec, E2ETransmitter, MessageSpec, SignalSpec, load_database
from hevcan.dbc import dbc_path
from hevcan.errors import BusOpenError, DbcError, EncodeRangeError, HevcanError
from hevcan.node import BusNode
from hevcan.supervision import FrameVerdict, MessageStatus, RxSupervisor, SmState

__all__ = [
    "BusNode",
    "BusOpenError",
    "COUNTER_MODULO",
    "CanCodec",
    "DEFAULT_MULTICAST_GROUP",
    "DEFAULT_VIRTUAL_CHANNEL",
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
]
