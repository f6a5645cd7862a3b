"""A udsoncan client on a python-can bus: the tester side of the TCU's diagnostics.

``DiagClient(bus, config)`` is a context manager: it starts a Notifier and an ISO-TP stack
(:func:`hevcan.diag.transport.client_stack`) on ``bus`` and opens a ``udsoncan.Client`` whose
configuration decodes every DID and freeze frame of the TCU
(:func:`hevcan.diag.ids.udsoncan_client_config`). Blocking (udsoncan is synchronous): in
asyncio code run it in a thread.
"""

from __future__ import annotations

import logging

import can
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection

from hevcan.diag import ids
from hevcan.diag.transport import IsoTpConfig, client_stack


# udsoncan/can-isotp log every failure themselves; the CLI reports them in one line instead
for _name in ("UdsClient", "Connection", "isotp"):
    logging.getLogger(_name).addHandler(logging.NullHandler())
    logging.getLogger(_name).propagate = False


class DiagClient:
    """udsoncan client + ISO-TP stack on ``bus`` (the bus stays the caller's)."""

    def __init__(self, bus: can.BusABC, config: IsoTpConfig | None = None, *, timeout_s: float = 0.150,
                 secret: bytes = ids.DEFAULT_SECRET) -> None:
        self.bus = bus
        self.config = config or IsoTpConfig.from_dbc()
        self.timeout_s = timeout_s
        self.secret = secret
        self.notifier: can.Notifier | None = None
        self.client: Client | None = None

    def __enter__(self) -> Client:
        self.notifier = can.Notifier(self.bus, [], timeout=0.05)
        stack = client_stack(self.bus, self.notifier, self.config)
        conn = PythonIsoTpConnection(stack)
        cfg = ids.udsoncan_client_config(self.timeout_s)
        cfg["security_algo_params"] = {"secret": self.secret}
        self.client = Client(conn, config=cfg)
        self.client.open()
        return self.client

    def __exit__(self, *exc) -> None:
        try:
            if self.client is not None:
                self.client.close()
        finally:
            if self.notifier is not None:
                self.notifier.stop(timeout=1.0)


def unlock(client: Client) -> None:
    """Extended session + SecurityAccess level 1 (seed/key with the client's configured secret)."""
    client.change_session(udsoncan.services.DiagnosticSessionControl.Session.extendedDiagnosticSession)
    client.unlock_security_access(ids.SECURITY_LEVEL)
