"""``plant-emulator run``: a scenario in real time on a CAN bus, around whatever TCU is there."""

from __future__ import annotations

import argparse

from hevcan.cliutil import (
    EXIT_CODES_EPILOG,
    EXIT_FAILED,
    EXIT_OK,
    CliError,
    UsageError,
    check_can_log_file,
    check_output_file,
)
from plant_emulator.config import DEFAULT_WAIT_TCU_S, EmulatorRunConfig

PROG = "plant-emulator"


def _fault_kinds_epilog() -> str:
    try:
        from plant_emulator.faults import describe_kinds
    except ImportError:  # pragma: no cover - a broken install: --help still works
        return ""
    return "fault kinds for [[faults]] in a scenario:\n" + describe_kinds() + "\n\n"


def add_subparser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "run",
        help="run a scenario in real time on a CAN bus",
        description="Run a scenario in real time on a CAN bus (any python-can interface). With "
                    "tcu_required = true (the shift scenarios) the scenario clock holds at t = 0 — car in "
                    "its initial state, cyclic frames sent — until the TCU's command frames are valid "
                    "(--wait-tcu), so the two programs may start in any order. The run exits 1 if the "
                    "scenario did not complete (target gear not reached, SAFE_STATE, TCU lost or absent).",
        epilog=_fault_kinds_epilog() + EXIT_CODES_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--interface", "-i", help="python-can interface (virtual, udp_multicast, socketcan, ...); default: python-can config")
    p.add_argument("--channel", "-c", help="channel (e.g. sim0, vcan0, ff11::4843:5531); default: python-can config")
    p.add_argument("--scenario", "-s", default="upshift_1_2", help="packaged scenario name or TOML file (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario/plant value by dotted key, e.g. plant.vehicle_mass_kg=1700 (repeatable)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="run S seconds of scenario time (default: the scenario's duration)")
    p.add_argument("--wait-tcu", type=float, default=DEFAULT_WAIT_TCU_S, metavar="S",
                   help=f"hold the scenario at t = 0 until the TCU's frames are valid, at most S seconds, then "
                        f"exit 1 (default {DEFAULT_WAIT_TCU_S:g}; 0 = start at once)")
    p.add_argument("--trace", metavar="FILE", help="write the docs/DESIGN.md §6.3 trace CSV (1 ms rows)")
    p.add_argument("--log", metavar="FILE", help="log every frame sent and received (.blf .asc .log .csv .mf4)")
    p.add_argument("--rt-priority", type=int, metavar="N", choices=range(1, 100),
                   help="run under SCHED_FIFO priority N (1..99; needs CAP_SYS_NICE), as a HIL rest-bus "
                        "simulator would; keep it below the TCU's")
    p.add_argument("--list-scenarios", action="store_true", help="list the packaged scenarios and exit")
    p.add_argument("--list-keys", action="store_true", help="list the --set keys and exit")
    p.set_defaults(func=run)
    return p


def config_from_args(args: argparse.Namespace) -> EmulatorRunConfig:
    from plant_emulator.errors import PlantEmulatorError

    if args.trace:
        check_output_file(args.trace, "--trace", suffixes=(".csv",))
    if args.log:
        check_can_log_file(args.log, "--log")
    try:
        return EmulatorRunConfig(interface=args.interface, channel=args.channel, scenario=args.scenario,
                                 overrides=tuple(args.overrides), duration_s=args.duration, trace=args.trace,
                                 log=args.log, rt_priority=args.rt_priority, wait_tcu_s=args.wait_tcu)
    except PlantEmulatorError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from plant_emulator.scenario import (
        ScenarioError,
        list_scenarios,
        load_scenario,
        valid_keys,
    )

    if args.list_scenarios:
        for name in list_scenarios():
            try:
                desc = load_scenario(name).description
            except ScenarioError as exc:  # pragma: no cover - packaged files are tested
                desc = f"(broken: {exc})"
            print(f"{name}: {desc}")
        return EXIT_OK
    if args.list_keys:
        for key in valid_keys():
            print(key)
        return EXIT_OK
    config = config_from_args(args)
    try:
        scenario = load_scenario(config.scenario, config.overrides)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    return run_config(config, scenario)


def run_config(config: EmulatorRunConfig, scenario) -> int:
    """Open the bus, run, print the summary; exit code per :mod:`hevcan.cliutil`."""
    import asyncio
    import os
    import signal

    from hevcan.busfactory import open_bus
    from plant_emulator.service import run_emulator

    if config.overrides:
        print(f"overrides: {' '.join(config.overrides)}")
    if config.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(config.rt_priority))
        except (AttributeError, OSError) as exc:
            raise UsageError(f"cannot set SCHED_FIFO priority {config.rt_priority}: {exc} "
                             "(needs root or CAP_SYS_NICE; leave out --rt-priority)") from None
    bus = open_bus(config.interface, config.channel)  # BusOpenError → exit 3 (run_main)

    async def _run():
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
            except (NotImplementedError, RuntimeError):  # pragma: no cover - non-Unix
                pass
        try:
            return await run_emulator(bus, scenario, config.duration_s, config.trace, config.log, stop,
                                      wait_tcu_s=config.wait_tcu_s or None)
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.remove_signal_handler(sig)
                except (NotImplementedError, RuntimeError):  # pragma: no cover
                    pass

    if config.wait_tcu_s and scenario.tcu_required:
        print(f"{PROG}: scenario {scenario.name} held at t = 0 until the TCU's frames are valid "
              f"(at most {config.wait_tcu_s:g} s)", flush=True)
    try:
        result = asyncio.run(_run())
    except (OSError, ValueError) as exc:
        raise CliError(f"run failed: {exc}", EXIT_FAILED) from None
    finally:
        bus.shutdown()
    print(result.summary_line())
    if result.problems:
        raise CliError("scenario not completed: " + "; ".join(result.problems), EXIT_FAILED)
    return EXIT_OK
