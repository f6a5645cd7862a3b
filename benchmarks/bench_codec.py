"""Encode/decode/supervise cost per frame (µs, median and p99) for every message of the DBC.

Run: python benchmarks/bench_codec.py [--n 20000]
"""

from __future__ import annotations

import argparse
import statistics
import time

from hevcan.codec import CanCodec, E2ETransmitter
from hevcan.supervision import RxSupervisor

VALUES = {
    "HCU_Request": {"TargetGear": 2, "DriverTorqueDemand": 100.0, "InertiaPhaseTimeTarget": 400},
    "EMS_Engine": {"EngineSpeed": 3000.0, "EngineTorqueActual": 80.0},
    "MCU_Motor": {"MotorSpeed": 3000.0, "MotorTorqueActual": 20.0, "MotorTorqueLimit": 170.0},
    "ESC_WheelSpeeds": {"WheelSpeedFL": 21.0, "WheelSpeedFR": 21.0, "WheelSpeedRL": 21.0, "WheelSpeedRR": 21.0},
    "CAS_Clutch": {"Clutch1Position": 12.0, "Clutch2Position": 0.0, "Clutch1Fault": 0, "Clutch2Fault": 0},
    "TSS_Shafts": {"InputShaft1Speed": 3000.0, "InputShaft2Speed": 1720.0, "Shaft1Gear": 1, "Shaft2Gear": 0},
}


def _stats(samples: list[float]) -> tuple[float, float]:
    samples.sort()
    return statistics.median(samples) * 1e6, samples[int(0.99 * (len(samples) - 1))] * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=20000)
    args = parser.parse_args()
    codec = CanCodec()
    tx = E2ETransmitter(codec)
    sup = RxSupervisor(codec, list(VALUES))
    clock = time.perf_counter
    enc: list[float] = []
    dec: list[float] = []
    chk: list[float] = []
    for i in range(args.n):
        name = list(VALUES)[i % len(VALUES)]
        t0 = clock()
        msg = tx.frame(name, VALUES[name])
        t1 = clock()
        codec.decode(msg.arbitration_id, msg.data)
        t2 = clock()
        sup.on_message(msg, i * 0.001)
        t3 = clock()
        enc.append(t1 - t0)
        dec.append(t2 - t1)
        chk.append(t3 - t2)
    for label, samples in (("encode+E2E (frame)", enc), ("decode (cantools)", dec), ("supervise (CRC+seq+decode+range+SM)", chk)):
        med, p99 = _stats(samples)
        print(f"{label:40s} median {med:7.2f} µs   p99 {p99:7.2f} µs   (n={args.n})")


if __name__ == "__main__":
    main()
