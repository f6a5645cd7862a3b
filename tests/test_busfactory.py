"""Bus factory: flags, python-can configuration, interface-local multicast, clear errors."""

from __future__ import annotations

import socket

import can
import pytest

from hevcan.busfactory import DEFAULT_MULTICAST_GROUP, BusOpenError, open_bus, resolve_bus_config


def _socketcan_available() -> bool:
    try:
        socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return True
    except (OSError, AttributeError):
        return False


def test_virtual_from_flags(virtual_channel) -> None:
    with open_bus("virtual", virtual_channel) as a, open_bus("virtual", virtual_channel) as b:
        a.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        assert b.recv(1.0).arbitration_id == 0x123


def test_from_python_can_environment(monkeypatch, virtual_channel) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", virtual_channel)
    assert resolve_bus_config(None, None)["channel"] == virtual_channel
    with open_bus() as bus:
        assert bus.channel_info.endswith(virtual_channel)


def test_multicast_defaults_to_interface_local_group() -> None:
    config = resolve_bus_config("udp_multicast", None)
    assert config["channel"] == DEFAULT_MULTICAST_GROUP
    assert DEFAULT_MULTICAST_GROUP.lower().startswith("ff11:")


@pytest.mark.parametrize("group", ["ff15:7079:7468:6f6e:6465:6d6f:6d63:6173", "239.74.163.2", "ff02::1", "ff0e::1"])
def test_non_interface_local_groups_are_refused(group) -> None:
    with pytest.raises(BusOpenError, match="interface-local"):
        resolve_bus_config("udp_multicast", group)


def test_unknown_interface_and_missing_config(monkeypatch) -> None:
    with pytest.raises(BusOpenError, match="unknown CAN interface 'bogus'"):
        open_bus("bogus", "x")
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")
    monkeypatch.chdir("/")
    with pytest.raises(BusOpenError, match="no CAN interface given"):
        open_bus()


def test_socketcan_missing_is_one_clear_error() -> None:
    if _socketcan_available():
        with pytest.raises(BusOpenError, match="no such device|cannot open"):
            open_bus("socketcan", "nonexistent-can-if9")
    else:
        with pytest.raises(BusOpenError, match="no SocketCAN support.*udp_multicast"):
            open_bus("socketcan", "vcan0")
