"""Open a python-can bus from flags or from python-can's own configuration, with clear errors.

Interface and channel come from the command line, or — when not given — from python-can's
configuration (``can.rc`` / ``~/.canrc``, ``CAN_INTERFACE`` / ``CAN_CHANNEL``), exactly as
``python -m can.logger`` resolves them.

``udp_multicast`` defaults to an *interface-local* IPv6 group (``ff11::…``), so nothing leaves the
host: python-can's own default group is site-local and its IPv4 group is not loopback (docs/DESIGN.md §5).
"""

from __future__ import annotations

import errno
from typing import Any

import can

from hevcan.errors import BusOpenError

DEFAULT_MULTICAST_GROUP = "ff11::4843:5531"  # interface-local scope (ff11), never leaves the host
DEFAULT_VIRTUAL_CHANNEL = "hev_dct"
SUPPORTED_HINT = "use --interface virtual (one process), udp_multicast (processes on one host) or socketcan (vcan0 / real hardware)"


def _is_interface_local_ipv6(group: str) -> bool:
    """IPv6 multicast ``ffXS::`` with scope nibble S = 1 (interface-local, RFC 4291 §2.7)."""
    g = group.lower()
    return g.startswith("ff") and len(g) > 4 and g[3] == "1" and g[4] == ":"


def resolve_bus_config(interface: str | None, channel: str | None) -> dict[str, Any]:
    """Interface/channel from the arguments, falling back to python-can's configuration."""
    config: dict[str, Any] = {}
    if interface is None or channel is None:
        try:
            loaded = can.util.load_config()
        except can.CanInterfaceNotImplementedError as exc:
            if interface is None and 'type "None"' not in str(exc):
                raise BusOpenError(f"python-can configuration is invalid: {exc}; {SUPPORTED_HINT}") from exc
            loaded = {}
        except (can.CanError, ValueError) as exc:
            raise BusOpenError(f"python-can configuration is invalid: {exc}; {SUPPORTED_HINT}") from exc
        if interface is None or loaded.get("interface") == interface:
            config.update({k: v for k, v in loaded.items() if k not in ("interface", "channel")})
            interface = interface or loaded.get("interface")
            channel = channel or loaded.get("channel")
    if interface is None:
        raise BusOpenError(
            "no CAN interface given: pass --interface (or set CAN_INTERFACE / can.rc); " + SUPPORTED_HINT
        )
    if interface not in can.VALID_INTERFACES:
        raise BusOpenError(
            f"unknown CAN interface {interface!r}; python-can knows {sorted(can.VALID_INTERFACES)}; "
            + SUPPORTED_HINT
        )
    if channel is None:
        if interface == "udp_multicast":
            channel = DEFAULT_MULTICAST_GROUP
        elif interface == "virtual":
            channel = DEFAULT_VIRTUAL_CHANNEL
        else:
            raise BusOpenError(f"interface {interface!r} needs --channel (e.g. vcan0 for socketcan)")
    if interface == "udp_multicast" and not _is_interface_local_ipv6(str(channel)):
        raise BusOpenError(
            f"refusing udp_multicast group {channel!r}: only interface-local IPv6 groups (ff11::…) "
            f"are allowed so no frame leaves this host; use e.g. {DEFAULT_MULTICAST_GROUP}"
        )
    config["interface"] = interface
    config["channel"] = channel
    return config


def open_bus(interface: str | None = None, channel: str | None = None, **kwargs: Any) -> can.BusABC:
    """Open a bus; raise ``BusOpenError`` with an actionable message on any failure."""
    config = resolve_bus_config(interface, channel)
    config.update(kwargs)
    if config["interface"] == "udp_multicast":
        config.pop("receive_own_messages", None)  # unsupported there; frames loop back anyway
    try:
        return can.Bus(**config)
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            raise BusOpenError(
                f"cannot open {config['interface']} channel {config['channel']!r}: this kernel has no "
                "SocketCAN support (errno 97, address family not supported); "
                "use --interface udp_multicast or virtual instead"
            ) from exc
        if exc.errno in (errno.ENODEV, errno.ENXIO, errno.EINVAL):
            raise BusOpenError(
                f"cannot open {config['interface']} channel {config['channel']!r}: no such device "
                f"({exc.strerror}); create it (ip link add dev vcan0 type vcan; ip link set up vcan0) "
                "or pick another --channel"
            ) from exc
        raise BusOpenError(f"cannot open {config['interface']} channel {config['channel']!r}: {exc}") from exc
    except ImportError as exc:
        raise BusOpenError(
            f"interface {config['interface']!r} needs an extra package: {exc}; "
            "install python-can[multicast] for udp_multicast"
        ) from exc
    except (can.CanError, ValueError, TypeError) as exc:
        raise BusOpenError(
            f"cannot open {config['interface']} channel {config['channel']!r}: {exc}; {SUPPORTED_HINT}"
        ) from exc
