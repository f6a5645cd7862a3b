"""Benchmark: the plant emulator (driveline + virtual ECUs + E2E encoding) in simulated time.

    /tmp/venv/bin/python benchmarks/bench_emulator.py [--seconds 10] [--scenario upshift_1_2] [--trace]

Reports the real-time factor (simulated s / wall s) and µs per 10 ms of simulated time (one TCU
cycle = 10 plant steps + 7 encoded frames + 5 received TCU frames), plus a breakdown measured
in isolation: plant physics step, sensor model, E2E encoding (cantools + CRC), RX supervision.
Target: ≥ 200× real time on one core. Not a timed test.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plant_emulator.driveline import InitialState, Plant, PlantInputs  # noqa: E402
from plant_emulator.emulator import Emulator  # noqa: E402
from plant_emulator.scenario import load_scenario  # noqa: E402
from plant_emulator.service import trace_row  # noqa: E402
from hevcan.codec import CanCodec, E2ETransmitter  # noqa: E402

TCU_VALUES = {
    "TCU_MotorTorqueReq": {"MotorTorqueRequest": -10.0, "TorqueInterventionActive": 1},
    "TCU_ClutchCmd": {"Clutch1PositionTarget": 12.0, "Clutch2PositionTarget": 0.0},
    "TCU_GearCmd": {"Shaft1GearTarget": 1, "Shaft2GearTarget": 2},
    "TCU_Status": {"CurrentGear": 1, "TargetGear": 1, "ShiftPhase": 0, "ControllerMode": 0, "FaultRxTimeout": 0,
                   "FaultE2E": 0, "FaultPlausibility": 0, "FaultOverrun": 0, "FaultBus": 0, "FaultActuator": 0,
                   "ShiftRefused": 0, "FaultTiming": 0, "CycleOverruns": 0, "E2EErrorCount": 0, "DtcEventCount": 0},
    "TCU_ControlDebug": {"SlipSpeedEstimate": 0.0, "SlipSpeedReference": 0.0,
                         "OutputTorqueEstimate": 0.0, "OutputTorqueReference": 0.0},
}


def bench_emulator(codec: CanCodec, scenario_name: str, seconds: float, with_tcu: bool, trace: bool) -> float:
    """Wall seconds to emulate ``seconds`` of simulated time."""
    sc = load_scenario(scenario_name, [f"scenario.duration_s={seconds}"])
    emu = Emulator(sc, codec)
    tx = E2ETransmitter(codec)
    n = round(seconds * 1000)
    pending = []
    t0 = time.perf_counter()
    for k in range(n):
        t = k * 0.001
        for m in pending:
            emu.on_message(m, t)
        pending = []
        emu.step(t)
        if trace:
            trace_row(emu)
        if with_tcu and k % 10 == 0:
            pending = [tx.frame(name, v, t) for name, v in TCU_VALUES.items()]
    wall = time.perf_counter() - t0
    if with_tcu:  # the TCU frames' encoding is the TCU's cost, not the emulator's: subtract it
        t1 = time.perf_counter()
        for _ in range(n // 10):
            [tx.frame(name, v, 0.0) for name, v in TCU_VALUES.items()]
        wall -= time.perf_counter() - t1
    return wall


def bench_parts(codec: CanCodec, n: int = 5000) -> dict[str, float]:
    """µs per call of the main ingredients, in isolation."""
    sc = load_scenario("upshift_1_2")
    plant = Plant(sc.plant, InitialState(gear=1, vehicle_speed_kmh=21.0, engine_torque_nm=100.0), 0)
    u = PlantInputs(100.0, 0.0, 12.0, 0.0, 1, 0)
    out = {}
    t0 = time.perf_counter()
    for k in range(n):
        plant.step(k * 0.001, u)
    out["plant.step (1 ms)"] = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for _ in range(n):
        plant.sensors()
    out["plant.sensors()"] = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for k in range(n):
        plant.step(k * 0.001, u)
        plant.truth()
    out["plant.truth() (after a step)"] = (time.perf_counter() - t0) / n * 1e6 - out["plant.step (1 ms)"]
    tx = E2ETransmitter(codec)
    v = {"WheelSpeedFL": 21.0, "WheelSpeedFR": 21.0, "WheelSpeedRL": 21.0, "WheelSpeedRR": 21.0}
    t0 = time.perf_counter()
    for _ in range(n):
        tx.frame("ESC_WheelSpeeds", v, 0.0)
    out["E2ETransmitter.frame (codec.encode, strict range check + CRC)"] = (time.perf_counter() - t0) / n * 1e6
    msg = codec.db.get_message_by_name("ESC_WheelSpeeds")
    vv = dict(v, CHECKSUM=0, COUNTER=1)
    t0 = time.perf_counter()
    for _ in range(n):
        msg.encode(vv, scaling=True, padding=False, strict=False)
    out["  of which cantools Message.encode (strict=False)"] = (time.perf_counter() - t0) / n * 1e6
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--scenario", default="upshift_1_2")
    ap.add_argument("--trace", action="store_true", help="also build a trace row every ms")
    args = ap.parse_args(argv)
    codec = CanCodec()
    bench_emulator(codec, args.scenario, 0.2, True, False)  # warm-up
    print(f"plant emulator, scenario {args.scenario}, {args.seconds:g} s simulated, one core")
    for with_tcu in (False, True):
        wall = bench_emulator(codec, args.scenario, args.seconds, with_tcu, args.trace)
        rtf = args.seconds / wall
        per10 = wall / (args.seconds * 100) * 1e6
        label = "with TCU frames received" if with_tcu else "no TCU on the bus      "
        print(f"  {label}: {rtf:7.1f}x real time, {per10:7.1f} us per 10 ms step"
              f"{' (incl. trace_row)' if args.trace else ''}  [target >= 200x = <= 50 us]")
    parts = bench_parts(codec)
    print("  breakdown (us per call):")
    for name, us in parts.items():
        print(f"    {name:62s} {us:7.2f}")
    per10_plant = 10 * parts["plant.step (1 ms)"]
    per10_enc = 7 * parts["E2ETransmitter.frame (codec.encode, strict range check + CRC)"]
    per10_sens = 5 * parts["plant.sensors()"] + parts["plant.truth() (after a step)"]
    print(f"  per 10 ms: physics 10 x step = {per10_plant:.0f} us, sensors 5 x + truth 1 x = {per10_sens:.0f} us, "
          f"encoding 7 frames = {per10_enc:.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
