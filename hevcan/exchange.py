"""Frame exchange for lockstep runs: broadcast of encoded ``can.Message`` objects between ports.

A lockstep engine owns the clock; the nodes own no bus. The engine gives every node a *port* of
one exchange: ``port.send(msg)`` puts the frame on the shared medium, it is queued for every
other port (a node never receives its own frames, like a python-can bus without
``receive_own_messages``) and handed to every listener; ``port.drain()`` returns the frames
queued for that port since its last drain, in the order they were sent. Nothing here knows which
nodes take part or what the frames mean.

Two transports offer the same interface:

* :class:`FrameExchange` (``"inprocess"``): plain lists in this process, no copies, no locks.
  The receivers get the sent object itself; they must not change it.
* :class:`VirtualBusExchange` (``"virtual"``): one python-can ``virtual`` bus object per port on a
  channel unique to the exchange, ``preserve_timestamps=True``; draining is
  ``bus.recv(timeout=0)`` until ``None``. The receivers get python-can's copies.

Both deliver the same frames in the same order at the same drain calls, so a deterministic engine
gives byte-identical logs with either.

Listeners follow python-can's :class:`can.Listener` protocol: anything with
``on_message_received(msg)`` (python-can's writers — BLF, ASC, log, MF4 — included). They see
every frame once, when it is sent.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable
from typing import Protocol

import can

TRANSPORTS: tuple[str, ...] = ("inprocess", "virtual")


class MessageListener(Protocol):
    """The part of :class:`can.Listener` an exchange calls."""

    def on_message_received(self, msg: can.Message) -> None: ...


class ExchangePort(Protocol):
    """One node's access to an exchange."""

    name: str

    def send(self, msg: can.Message) -> None: ...

    def drain(self) -> list[can.Message]: ...


class Exchange(Protocol):
    """A shared medium with ports and listeners (see the module docstring)."""

    def port(self, name: str) -> ExchangePort: ...

    def add_listener(self, listener: MessageListener) -> None: ...

    def shutdown(self) -> None: ...


class _Port:
    __slots__ = ("_exchange", "_listeners", "_peers", "_queue", "name")

    def __init__(self, name: str, exchange: FrameExchange) -> None:
        self.name = name
        self._exchange = exchange
        self._listeners = exchange._listeners  # the exchange's list itself (add_listener shows here)
        self._queue: list[can.Message] = []
        self._peers: tuple[_Port, ...] = ()  # every other port (kept by the exchange)

    def send(self, msg: can.Message) -> None:
        for port in self._peers:
            port._queue.append(msg)
        for listener in self._listeners:
            listener.on_message_received(msg)

    def drain(self) -> list[can.Message]:
        q = self._queue
        if not q:
            return []
        self._queue = []
        return q


class FrameExchange:
    """In-process exchange (transport ``"inprocess"``)."""

    transport = "inprocess"

    def __init__(self, listeners: Iterable[MessageListener] = ()) -> None:
        self._ports: list[_Port] = []
        self._listeners: list[MessageListener] = list(listeners)

    def port(self, name: str) -> _Port:
        if any(p.name == name for p in self._ports):
            raise ValueError(f"port {name!r} exists already")
        p = _Port(name, self)
        self._ports.append(p)
        for q in self._ports:
            q._peers = tuple(x for x in self._ports if x is not q)
        return p

    def add_listener(self, listener: MessageListener) -> None:
        self._listeners.append(listener)

    def shutdown(self) -> None:
        for p in self._ports:
            p._queue = []


class _VirtualPort:
    __slots__ = ("_listeners", "bus", "name")

    def __init__(self, name: str, bus: can.BusABC, listeners: list[MessageListener]) -> None:
        self.name = name
        self.bus = bus
        self._listeners = listeners

    def send(self, msg: can.Message) -> None:
        self.bus.send(msg)
        for listener in self._listeners:
            listener.on_message_received(msg)

    def drain(self) -> list[can.Message]:
        out: list[can.Message] = []
        recv = self.bus.recv
        while True:
            m = recv(timeout=0)
            if m is None:
                return out
            out.append(m)


class VirtualBusExchange:
    """python-can ``virtual`` bus objects on one private channel (transport ``"virtual"``)."""

    transport = "virtual"

    def __init__(self, listeners: Iterable[MessageListener] = (), channel: str | None = None) -> None:
        self.channel = channel or f"hevcan_exchange_{uuid.uuid4().hex}"
        self._ports: list[_VirtualPort] = []
        self._listeners: list[MessageListener] = list(listeners)

    def port(self, name: str) -> _VirtualPort:
        if any(p.name == name for p in self._ports):
            raise ValueError(f"port {name!r} exists already")
        bus = can.Bus(interface="virtual", channel=self.channel, preserve_timestamps=True)
        p = _VirtualPort(name, bus, self._listeners)
        self._ports.append(p)
        return p

    def add_listener(self, listener: MessageListener) -> None:
        self._listeners.append(listener)

    def shutdown(self) -> None:
        for p in self._ports:
            p.bus.shutdown()
        self._ports = []


def open_exchange(transport: str = "inprocess", listeners: Iterable[MessageListener] = ()) -> FrameExchange | VirtualBusExchange:
    """An exchange of the named transport (``"inprocess"`` or ``"virtual"``)."""
    if transport == "inprocess":
        return FrameExchange(listeners)
    if transport == "virtual":
        return VirtualBusExchange(listeners)
    raise ValueError(f"unknown transport {transport!r}; choose one of {', '.join(TRANSPORTS)}")
