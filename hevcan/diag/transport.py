"""ISO-TP (ISO 15765-2) for the TCU's diagnostics: addressing, parameters and two stacks.

Normal 11-bit addressing (docs/DESIGN.md §7): the tester sends physical requests on 0x7E1 and
functional requests on 0x7DF; the TCU answers both on 0x7E9. The IDs are read from the DBC
(``TCU_DiagRequest``, ``DIAG_FunctionalRequest``, ``TCU_DiagResponse``).

* :class:`IsoTpConfig` — IDs, padding byte (``None`` = no padding, DLC = payload length), STmin
  (ms) and block size the receiver announces in its flow control, time-outs.
* :class:`AsyncIsoTp` — the server side: ``can-isotp``'s :class:`isotp.TransportLayerLogic`
  (the state machine, no threads) fed with frames by the owner of the bus (the TCU's Notifier
  callback) and pumped by ``loop.call_later`` while a transfer needs it (consecutive frames paced
  by the peer's STmin, flow-control time-outs). A received frame is only queued; the state
  machine with the request handler is one unit of work handed to ``run_soon``, and every frame
  it sends is another (queued in order) — the TCU passes
  :meth:`tcu_service.diag.slots.TickSlots.submit`, which runs them only where they cannot delay a
  10 ms tick.
* :func:`client_stack` — the tester side: ``isotp.NotifierBasedCanStack`` (its own threads) on
  a bus the caller owns, for udsoncan's ``PythonIsoTpConnection``.
"""

from __future__ import annotations

import asyncio
import collections
from collections.abc import Callable
from dataclasses import dataclass

import can
import isotp

from hevcan import messages
from hevcan.codec import CanCodec

#: The tester waits this long for a response to a request (P2 client).
P2_SERVER_S = 0.050
#: After a 0x78 responsePending, the tester waits up to this long (P2* server).
P2_STAR_SERVER_S = 5.0


@dataclass(frozen=True)
class IsoTpConfig:
    """ISO-TP addressing and flow-control parameters of one diagnostic link.

    Attributes
    ----------
    request_id, functional_id, response_id : CAN IDs (11 bit).
    padding : fill byte for short frames (``None`` = no padding: DLC = payload length).
    stmin_ms : minimum separation time this side asks the sender for (flow control), 0..127 ms.
    block_size : consecutive frames between flow controls this side asks for (0 = no limit).
    timeout_s : flow-control / consecutive-frame time-out (N_Bs / N_Cr).
    """

    request_id: int = 0x7E1
    functional_id: int = 0x7DF
    response_id: int = 0x7E9
    padding: int | None = 0xAA
    stmin_ms: int = 0
    block_size: int = 8
    timeout_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("request_id", "functional_id", "response_id"):
            value = getattr(self, name)
            if not 0 <= value <= 0x7FF:
                raise ValueError(f"{name} must be an 11-bit CAN ID, got 0x{value:X}")
        if self.padding is not None and not 0 <= self.padding <= 0xFF:
            raise ValueError(f"padding must be a byte or None, got {self.padding}")
        if not 0 <= self.stmin_ms <= 127:
            raise ValueError(f"stmin_ms must be 0..127, got {self.stmin_ms}")
        if not 0 <= self.block_size <= 255:
            raise ValueError(f"block_size must be 0..255, got {self.block_size}")

    @classmethod
    def from_dbc(cls, codec: CanCodec | None = None, **kw) -> IsoTpConfig:
        """IDs from the DBC's diagnostic messages, the rest from ``kw``."""
        codec = codec or CanCodec()
        return cls(request_id=codec.diagnostic(messages.TCU_DIAG_REQUEST).frame_id,
                   functional_id=codec.diagnostic(messages.DIAG_FUNCTIONAL_REQUEST).frame_id,
                   response_id=codec.diagnostic(messages.TCU_DIAG_RESPONSE).frame_id, **kw)

    def params(self) -> dict:
        """``can-isotp`` parameters."""
        ms = round(self.timeout_s * 1000)
        return {"stmin": self.stmin_ms, "blocksize": self.block_size, "tx_padding": self.padding,
                "tx_data_min_length": 8 if self.padding is not None else None,
                "rx_flowcontrol_timeout": ms, "rx_consecutive_frame_timeout": ms,
                "max_frame_size": 4095, "blocking_send": False}

    def server_address(self) -> isotp.Address:
        return isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=self.request_id, txid=self.response_id)

    def server_functional_address(self) -> isotp.Address:
        return isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=self.functional_id, txid=self.response_id)

    def client_address(self) -> isotp.Address:
        return isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=self.response_id, txid=self.request_id)

    def describe(self) -> str:
        return (f"request 0x{self.request_id:03X} (functional 0x{self.functional_id:03X}) → "
                f"response 0x{self.response_id:03X}")


def to_can(msg: isotp.CanMessage) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data), dlc=msg.dlc,
                       is_extended_id=msg.is_extended_id, is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch)


def from_can(msg: can.Message) -> isotp.CanMessage:
    return isotp.CanMessage(arbitration_id=msg.arbitration_id, data=bytes(msg.data), dlc=msg.dlc,
                            extended_id=msg.is_extended_id, is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch)


class _Link:
    """One ``TransportLayerLogic`` with a frame inbox (its non-blocking ``rxfn``)."""

    def __init__(self, address: isotp.Address, config: IsoTpConfig, send: Callable[[can.Message], None],
                 on_error: Callable[[Exception], None]) -> None:
        self.inbox: collections.deque[isotp.CanMessage] = collections.deque()
        self.logic = isotp.TransportLayerLogic(rxfn=self._rx, txfn=lambda m: send(to_can(m)), address=address,
                                               error_handler=on_error, params=config.params())

    def _rx(self, timeout: float = 0.0) -> isotp.CanMessage | None:  # non-blocking: timeout unused
        return self.inbox.popleft() if self.inbox else None

    def process(self, do_tx: bool = True) -> list[bytes]:
        """Run the state machine over every queued frame; returns the complete payloads.
        ``do_tx=False``: reception only (nothing is sent now; the transmit side runs later)."""
        out: list[bytes] = []
        while True:
            self.logic.process(do_tx=do_tx)
            while self.logic.available():
                data = self.logic.recv()
                if data is not None:
                    out.append(bytes(data))
            if not self.inbox:
                return out

    def busy(self) -> bool:
        return self.logic.transmitting() or self.logic.is_rx_active()


class AsyncIsoTp:
    """Server-side ISO-TP on a bus owned by someone else, driven by an asyncio loop.

    Parameters
    ----------
    loop : the running loop (all methods are called in its thread).
    config : :class:`IsoTpConfig`.
    send : sends one CAN frame now (the owner's ``bus.send``; may raise ``can.CanError``/``OSError``).
    on_request : ``on_request(payload, functional)`` for every complete request.
    on_error : ISO-TP protocol errors (time-outs, unexpected frames); default: counted only.
    run_soon : ``run_soon(fn)`` runs the unit of work ``fn`` (the state machine over the queued
        frames and the requests it completes; or sending one frame) when the owner allows;
        default: at once, frames sent as they are made.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, config: IsoTpConfig, send: Callable[[can.Message], None],
                 on_request: Callable[[bytes, bool], None],
                 on_error: Callable[[Exception], None] | None = None,
                 run_soon: Callable[[Callable[[], None]], None] | None = None) -> None:
        self.loop = loop
        self._run_soon = run_soon if run_soon is not None else (lambda fn: fn())
        self._work_queued = False
        # with a run_soon, frames the state machine emits are queued and each is sent as a unit of
        # its own (a block of consecutive frames is 8 sends: one send() on udp_multicast ≈ 0.1 ms)
        self._outbox: collections.deque[can.Message] | None = collections.deque() if run_soon is not None else None
        self.config = config
        self.on_request = on_request
        self.errors = 0
        self.send_errors = 0
        self._user_error = on_error
        self._send = send
        self.physical = _Link(config.server_address(), config, self._tx, self._error)
        self.functional = _Link(config.server_functional_address(), config, self._tx, self._error)
        self._timer: asyncio.TimerHandle | None = None
        self._closed = False

    @property
    def ids(self) -> frozenset[int]:
        return frozenset({self.config.request_id, self.config.functional_id})

    def _tx(self, msg: can.Message) -> None:
        if self._outbox is None:
            self._send_now(msg)
            return
        self._outbox.append(msg)
        if len(self._outbox) == 1:
            self._run_soon(self._send_next)

    def _send_next(self) -> None:
        """One queued frame on the bus (a unit of work); the next one as the following unit.

        The state machine does not transmit while frames are queued (:meth:`_work`), and its
        STmin timer restarts when a consecutive frame is really sent, so the peer's STmin holds
        between the frames on the bus however long they waited for a slot."""
        assert self._outbox is not None
        if self._closed or not self._outbox:
            return
        msg = self._outbox.popleft()
        self._send_now(msg)
        if msg.data and msg.data[0] >> 4 == 0x2 and msg.arbitration_id == self.config.response_id:
            self.physical.logic.timer_tx_stmin.start()  # a consecutive frame: STmin from now
        if self._outbox:
            self._run_soon(self._send_next)
        elif self.physical.busy() or self.functional.busy():
            self._request_work()  # the transfer goes on (next block / next consecutive frame)

    def _send_now(self, msg: can.Message) -> None:
        try:
            self._send(msg)
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            self._error(exc)

    def _error(self, exc: Exception) -> None:
        self.errors += 1
        if self._user_error is not None:
            self._user_error(exc)

    def feed(self, msg: can.Message) -> None:
        """A frame on one of the request IDs (call in the loop thread)."""
        if self._closed or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return
        if msg.arbitration_id == self.config.request_id:
            link = self.physical
        elif msg.arbitration_id == self.config.functional_id:
            link = self.functional
        else:
            return
        link.inbox.append(from_can(msg))
        self._request_work()

    def _request_work(self) -> None:
        """One unit of work (:meth:`_work`) queued with ``run_soon``, at most one at a time."""
        if self._closed or self._work_queued:
            return
        self._work_queued = True
        self._run_soon(self._work)

    def _tx_allowed(self) -> bool:
        return not self._outbox  # None (frames sent at once) or nothing queued

    def _work(self) -> None:
        self._work_queued = False
        if self._closed:
            return
        for link, functional in ((self.physical, False), (self.functional, True)):
            for payload in link.process(do_tx=self._tx_allowed()):
                self.on_request(payload, functional)
        self._schedule()

    def send(self, payload: bytes) -> None:
        """Queue a response (single or multi-frame) on the response ID and start sending (call it
        from ``on_request``, i.e. inside a unit of work, or from a unit of work of the owner's)."""
        if self._closed:
            return
        self.physical.logic.send(payload)
        for request in self.physical.process(do_tx=self._tx_allowed()):
            self.on_request(request, False)
        self._schedule()

    def _schedule(self) -> None:
        """While a transfer runs: the next unit when the state machine needs it (STmin, time-outs)."""
        if self._closed:
            return
        busy = self.physical.busy() or self.functional.busy()
        if not busy or not self._tx_allowed():
            return  # idle, or frames queued: _send_next resumes the transfer once they are out
        delay = self.physical.logic.next_cf_delay()
        delay = 0.001 if delay is None else max(delay, 0.0)
        if self._timer is not None:
            self._timer.cancel()
        self._timer = self.loop.call_later(delay, self._pump)

    def _pump(self) -> None:
        self._timer = None
        self._request_work()

    def close(self) -> None:
        self._closed = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None


def client_stack(bus: can.BusABC, notifier: can.Notifier, config: IsoTpConfig) -> isotp.NotifierBasedCanStack:
    """The tester's ISO-TP stack (threads of its own; ``start()``/``stop()`` it around use)."""
    return isotp.NotifierBasedCanStack(bus, notifier, address=config.client_address(), params=config.params())
