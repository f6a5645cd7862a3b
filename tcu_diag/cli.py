"""``tcu-diag``: read and clear the TCU's fault memory, identify it, run its clutch test.

Any python-can interface/channel (``--interface``/``--channel``, or python-can's configuration
``can.rc`` / ``CAN_INTERFACE`` / ``CAN_CHANNEL``). Exit codes as in every program of the project
(:func:`hevcan.cliutil.run_main`): 0 success, 1 the TCU refused the request (negative response)
or did not answer, 2 bad usage, 3 the bus could not be opened, 130 Ctrl-C. Importing this module
is light (standard library and :mod:`hevcan.cliutil` only): python-can, udsoncan and the DBC are
loaded inside the command, where a Ctrl-C is one line.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from hevcan.cliutil import EXIT_FAILED, EXIT_OK, CliError, UsageError

if TYPE_CHECKING:
    import udsoncan.client

    from hevcan.codec import CanCodec

PROG = "tcu-diag"
PHASES = ("FIXED_GEAR", "PRESELECT", "TORQUE_PHASE", "INERTIA_PHASE", "LOCKUP", "SAFE_STATE")


def _int(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r} (e.g. 0x2F or 47)") from None


def _byte(text: str) -> int:
    value = _int(text)
    if not 0 <= value <= 0xFF:
        raise argparse.ArgumentTypeError(f"must be 0..0xFF, got {text!r}")
    return value


def _did(text: str) -> int:
    from hevcan.diag import ids

    value = _int(text if text.lower().startswith("0x") else "0x" + text)
    if value not in ids.DID_CODECS:
        known = ", ".join(f"{d:04X} ({ids.DID_NAMES[d]})" for d in ids.READABLE_DIDS)
        raise argparse.ArgumentTypeError(f"unknown DID {text!r}; known: {known}")
    return value


def _dtc(text: str) -> int:
    from hevcan.diag import ids

    try:
        return ids.parse_dtc(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    from hevcan.cliutil import EXIT_CODES_EPILOG

    p = argparse.ArgumentParser(prog=PROG, description="Workshop tester for the HEV DCT TCU "
                                                              "(UDS over ISO-TP, request 0x7E1 → response 0x7E9)",
                                epilog=EXIT_CODES_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--interface", help="python-can interface (default: python-can configuration / CAN_INTERFACE)")
    p.add_argument("--channel", help="channel (virtual name, ff11:: multicast group, vcan0, …)")
    p.add_argument("--timeout", type=float, default=0.150, metavar="S",
                   help="P2 time-out for a response in s (default 0.15; after 0x78 responsePending 5.5 s)")
    p.add_argument("--secret", help="SecurityAccess secret (default: the development secret)")
    p.add_argument("--padding", type=_byte, default=0xAA, metavar="BYTE", help="ISO-TP padding byte (default 0xAA)")
    p.add_argument("--stmin", type=_int, default=0, metavar="MS", help="ISO-TP STmin asked of the TCU (default 0)")
    p.add_argument("--block-size", type=_int, default=8, metavar="N", help="ISO-TP block size (default 8)")
    sub = p.add_subparsers(dest="command", required=True,
                           metavar="{info,read-dtc,snapshot,clear-dtc,read-did,routine}")
    sub.add_parser("info", help="identification (part number, software version, serial, VIN) and state")
    r = sub.add_parser("read-dtc", help="DTCs matching a status mask (0x19 0x02)")
    r.add_argument("--mask", type=_byte, default=0x2F,
                   help="status mask (default 0x2F: failed now / this cycle / pending / confirmed / since clear)")
    s = sub.add_parser("snapshot", help="freeze frame of one DTC (0x19 0x04)")
    s.add_argument("dtc", type=_dtc, help="DTC, e.g. U0121-87 or 0xC12187")
    sub.add_parser("clear-dtc", help="clear all DTCs and freeze frames (0x14 FFFFFF)")
    d = sub.add_parser("read-did", help="read one DID (0x22)")
    d.add_argument("did", type=_did, help="DID in hex, e.g. F190 or 0xFD02")
    rt = sub.add_parser("routine", help="run a routine (0x31; extended session + security access)")
    rt.add_argument("routine", choices=("clutch-test",))
    rt.add_argument("clutch", type=int, choices=(1, 2), help="clutch to stroke and return")
    return p


def _table(rows: list[tuple[str, ...]], header: tuple[str, ...]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(str(c).ljust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(out)


def _status_text(status: int) -> str:
    from hevcan.diag import ids

    return " ".join(n for i, n in enumerate(ids.SHORT_STATUS) if status >> i & 1) or "-"


def _fmt(did: int, value) -> str:
    from hevcan.diag import ids

    if isinstance(value, dict):
        if did in (ids.DID_GEAR_STATE, ids.DID_SNAP_GEAR):
            ph = int(value["shift_phase"])
            return (f"gear {value['current_gear']} → {value['target_gear']}, "
                    f"{PHASES[ph] if ph < len(PHASES) else ph}")
        return ", ".join(f"{k} {v:.3f}".rstrip("0").rstrip(".") if isinstance(v, float) else f"{k} {v}"
                         for k, v in value.items())
    if isinstance(value, list):
        return ", ".join(value) if value else "(none)"
    return str(value) if value != "" else "(not set)"


def _trigger_text(codec: CanCodec, v: dict) -> str:
    frame_id = int(v["frame_id"])
    if frame_id == 0xFFFF:
        return "(none)"
    data = bytes(int(v[f"b{i}"]) for i in range(8))
    spec = codec.spec_by_id(frame_id)
    head = f"0x{frame_id:03X} {spec.name if spec else ''} {data.hex(' ')} ({int(v['age_ms'])} ms before)"
    if spec is None:
        return head
    try:
        values = codec.decode(frame_id, data)
    except Exception:  # noqa: BLE001 - a corrupt triggering frame is shown raw
        return head
    return head + ": " + ", ".join(f"{k}={x:g}" for k, x in values.items() if k not in ("CHECKSUM", "COUNTER"))


def _dtc_rows(dtcs) -> list[tuple[str, ...]]:
    from hevcan.diag import ids

    rows = []
    for dtc in dtcs:
        d = ids.DTC_BY_CODE.get(dtc.id)
        status = dtc.status.get_byte_as_int()
        rows.append((ids.dtc_text(dtc.id), f"0x{dtc.id:06X}", f"0x{status:02X}", _status_text(status),
                     d.text if d else "(unknown to this tester)"))
    return rows


def run(args: argparse.Namespace, client: udsoncan.client.Client, out) -> int:
    from hevcan.codec import CanCodec
    from hevcan.diag import ids
    from tcu_diag.client import unlock

    codec = CanCodec()
    if args.command == "info":
        rows = []
        for did in ids.IDENTIFICATION_DIDS + (ids.DID_OPERATION, ids.DID_GEAR_STATE):
            value = client.read_data_by_identifier(did).service_data.values[did]
            rows.append((f"{did:04X}", ids.DID_NAMES[did], _fmt(did, value)))
        print(_table(rows, ("DID", "name", "value")), file=out)
        return EXIT_OK
    if args.command == "read-dtc":
        resp = client.get_dtc_by_status_mask(args.mask)
        dtcs = resp.service_data.dtcs
        print(f"{len(dtcs)} DTC(s) matching status mask 0x{args.mask:02X}", file=out)
        if dtcs:
            print(_table(_dtc_rows(dtcs), ("DTC", "code", "status", "bits", "description")), file=out)
        return EXIT_OK
    if args.command == "snapshot":
        resp = client.get_dtc_snapshot_by_dtc_number(args.dtc, record_number=ids.SNAPSHOT_RECORD)
        dtc = resp.service_data.dtcs[0]
        status = dtc.status.get_byte_as_int()
        print(f"{ids.dtc_text(dtc.id)} status 0x{status:02X} ({_status_text(status)})", file=out)
        if not dtc.snapshots:
            print("no freeze frame stored", file=out)
            return EXIT_OK
        rows = []
        for snap in dtc.snapshots:
            text = (_trigger_text(codec, snap.data) if snap.did == ids.DID_SNAP_TRIGGER
                    else _fmt(snap.did, snap.data))
            rows.append((f"{snap.did:04X}", ids.DID_NAMES.get(snap.did, "?"), text))
        print(_table(rows, ("DID", "name", "value")), file=out)
        return EXIT_OK
    if args.command == "clear-dtc":
        client.clear_dtc(0xFFFFFF)
        print("all DTCs and freeze frames cleared", file=out)
        return EXIT_OK
    if args.command == "read-did":
        value = client.read_data_by_identifier(args.did).service_data.values[args.did]
        print(f"{args.did:04X} {ids.DID_NAMES.get(args.did, '')}: {_fmt(args.did, value)}", file=out)
        return EXIT_OK
    # routine clutch-test N
    unlock(client)
    client.start_routine(ids.CLUTCH_TEST_RID, bytes((args.clutch,)))
    deadline = time.monotonic() + 10.0
    result = None
    while time.monotonic() < deadline:
        time.sleep(0.1)
        data = client.get_routine_result(ids.CLUTCH_TEST_RID).service_data.routine_status_record
        result = ids.ClutchTestResult.decode(data)
        if result.status != ids.RoutineStatus.RUNNING:
            break
        client.tester_present()
    if result is None or result.status == ids.RoutineStatus.RUNNING:
        raise CliError("the clutch test did not finish within 10 s")
    rows = [("status", ids.RoutineStatus.NAMES.get(result.status, str(result.status))),
            ("clutch", str(result.clutch)), ("peak position", f"{result.peak_mm:.3f} mm"),
            ("final position", f"{result.final_mm:.3f} mm"), ("duration", f"{result.duration_s:.3f} s")]
    if result.reason:
        rows.append(("reason", ids.ClutchTestResult.REASONS.get(result.reason, str(result.reason))))
    print(_table(rows, ("clutch test", "")), file=out)
    return EXIT_OK if result.status == ids.RoutineStatus.COMPLETED else EXIT_FAILED


def _main(argv: Sequence[str] | None, out) -> int:
    args = build_parser().parse_args(argv)
    from hevcan.cliutil import import_deferring_interrupts

    # python-can may import asammdf, which swallows a Ctrl-C in its imports
    import_deferring_interrupts("can", "udsoncan")
    from udsoncan import exceptions as uds_exc

    from hevcan.busfactory import open_bus
    from hevcan.diag import ids
    from hevcan.diag.transport import IsoTpConfig
    from tcu_diag.client import DiagClient

    try:
        config = IsoTpConfig.from_dbc(padding=args.padding, stmin_ms=args.stmin, block_size=args.block_size)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if not args.timeout > 0:
        raise UsageError("--timeout must be > 0")
    bus = open_bus(args.interface, args.channel)  # BusOpenError: exit 3 (run_main)
    secret = args.secret.encode("utf-8") if args.secret else ids.DEFAULT_SECRET
    try:
        with DiagClient(bus, config, timeout_s=args.timeout, secret=secret) as client:
            return run(args, client, out)
    except uds_exc.TimeoutException:
        raise CliError(f"no response from the TCU within {args.timeout:g} s (P2; 5.5 s after a "
                       f"responsePending) on {bus.channel_info}: tried {config.describe()}") from None
    except uds_exc.NegativeResponseException as exc:
        r = exc.response
        raise CliError(f"the TCU refused {r.service.get_name()}: NRC 0x{r.code:02X} {r.code_name}") from None
    except (uds_exc.InvalidResponseException, uds_exc.UnexpectedResponseException) as exc:
        raise CliError(f"unexpected answer from the TCU: {exc}") from None
    finally:
        bus.shutdown()


def main(argv: Sequence[str] | None = None, out=None) -> int:
    """``tcu-diag``: :func:`_main` under :func:`hevcan.cliutil.run_main` (exit codes, one-line
    errors, Ctrl-C → 130); ``out`` receives the tables (default stdout)."""
    try:  # even these small imports sit inside the Ctrl-C handling
        from hevcan.cliutil import run_main
        from hevcan.errors import BusOpenError
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return run_main(PROG, lambda a: _main(a, out if out is not None else sys.stdout), argv,
                    bus_errors=(BusOpenError,))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
