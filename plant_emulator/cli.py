"""``plant-emulator`` command line (DESIGN §6.1).

``plant-emulator run --interface virtual --channel sim0 --scenario coastdown --duration 5 \\
    --trace t.csv --log t.blf`` runs a scenario in real time against whatever TCU is on the bus.

Exit codes: 0 success (also after Ctrl-C / SIGTERM, which stop cleanly and close the files),
2 bad usage or bad input (unknown scenario / key / value, bad interface configuration),
1 runtime bus failure.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from typing import Sequence

from hevcan.busfactory import BusOpenError, open_bus, resolve_bus_config

from .faults import describe_kinds
from .scenario import ScenarioError, list_scenarios, load_scenario, valid_keys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plant-emulator",
        description="Rest-bus simulation of the HEV dry-DCT car around a TCU (virtual HCU, EMS, MCU, ESC, CAS, TSS + driveline).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run = sub.add_parser(
        "run",
        help="run a scenario in real time on a CAN bus",
        description="Run a scenario in real time on a CAN bus (any python-can interface).",
        epilog="fault kinds for [[faults]] in a scenario:\n" + describe_kinds(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    run.add_argument("--interface", "-i", help="python-can interface (virtual, udp_multicast, socketcan, ...); default: python-can config")
    run.add_argument("--channel", "-c", help="channel (e.g. sim0, vcan0, ff11::4843:5531); default: python-can config")
    run.add_argument("--scenario", "-s", default="upshift_1_2", help="packaged scenario name or TOML file (default: %(default)s)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario/plant value by dotted key, e.g. plant.vehicle_mass_kg=1700 (repeatable)")
    run.add_argument("--duration", type=float, metavar="S", help="run for S seconds (default: the scenario's duration)")
    run.add_argument("--trace", metavar="FILE", help="write the DESIGN §6.3 trace CSV (1 ms rows)")
    run.add_argument("--log", metavar="FILE", help="log every frame sent and received (.blf .asc .log .csv .mf4)")
    run.add_argument("--rt-priority", type=int, metavar="N", choices=range(1, 100),
                     help="run under SCHED_FIFO priority N (1..99; needs CAP_SYS_NICE), as a HIL rest-bus "
                          "simulator would; keep it below the TCU's")
    run.add_argument("--list-scenarios", action="store_true", help="list the packaged scenarios and exit")
    run.add_argument("--list-keys", action="store_true", help="list the --set keys and exit")
    return parser


def _fail(message: str, code: int) -> int:
    print(f"plant-emulator: error: {message}", file=sys.stderr)
    return code


async def _run_async(args: argparse.Namespace, scenario) -> int:
    from .service import run_emulator

    try:  # configuration problems are bad input (2) ...
        resolve_bus_config(args.interface, args.channel)
    except BusOpenError as exc:
        return _fail(str(exc), 2)
    try:  # ... a bus that fails to open is a runtime failure (1)
        bus = open_bus(args.interface, args.channel)
    except BusOpenError as exc:
        return _fail(str(exc), 1)
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):  # pragma: no cover - non-Unix
            pass
    try:
        result = await run_emulator(bus, scenario, args.duration, args.trace, args.log, stop)
    except (OSError, ValueError) as exc:
        return _fail(f"run failed: {exc}", 1)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.remove_signal_handler(sig)
            except (NotImplementedError, RuntimeError):  # pragma: no cover
                pass
        bus.shutdown()
    print(result.summary_line())
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command != "run":
        parser.print_usage(sys.stderr)
        return _fail("a command is required (run)", 2)
    if args.list_scenarios:
        for name in list_scenarios():
            try:
                desc = load_scenario(name).description
            except ScenarioError as exc:  # pragma: no cover - packaged files are tested
                desc = f"(broken: {exc})"
            print(f"{name}: {desc}")
        return 0
    if args.list_keys:
        print("\n".join(valid_keys()))
        return 0
    if args.duration is not None and not args.duration > 0:
        return _fail(f"--duration must be > 0, got {args.duration}", 2)
    try:
        scenario = load_scenario(args.scenario, args.overrides)
    except ScenarioError as exc:
        return _fail(str(exc), 2)
    if args.rt_priority is not None:
        import os

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (AttributeError, OSError) as exc:
            return _fail(f"cannot set SCHED_FIFO priority {args.rt_priority}: {exc}", 2)
    try:
        return asyncio.run(_run_async(args, scenario))
    except KeyboardInterrupt:  # a second Ctrl-C before the handler was installed
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
