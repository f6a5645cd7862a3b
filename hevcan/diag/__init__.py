"""Diagnostics on the wire, shared by the TCU's UDS server and the ``tcu-diag`` client.

* :mod:`hevcan.diag.transport` — ISO-TP (ISO 15765-2, ``can-isotp``) addressing and parameters,
  and a python-can bus ↔ ISO-TP adapter driven from an asyncio loop (no threads).
* :mod:`hevcan.diag.ids` — the UDS identifiers of the TCU: DIDs and their udsoncan codecs,
  the clutch actuator test routine, the DTC table, snapshot records and the seed/key algorithm.

The services, NRCs and DTC status bits themselves are udsoncan's definitions.
"""
