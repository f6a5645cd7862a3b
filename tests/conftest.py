"""Shared fixtures: the packaged DBC codec, frame builders and unique virtual-bus channels."""

from __future__ import annotations

import itertools
import os
from typing import Callable, Mapping

import can
import pytest

from hevcan.codec import CanCodec, E2ETransmitter

_channel_ids = itertools.count()

#: Markers whose tests run against the wall clock (asyncio services on a real bus, processes, a
#: network namespace, vcan0): they form the ``realtime`` tier, kept out of the fast default run.
_REALTIME_MARKERS = frozenset({"asyncio", "netns", "vcan"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("slow") is not None:
            continue  # the slow tier is its own (-m slow), whatever clock it runs on
        if any(item.get_closest_marker(m) is not None for m in _REALTIME_MARKERS):
            item.add_marker(pytest.mark.realtime)


@pytest.fixture(scope="session")
def codec() -> CanCodec:
    return CanCodec()


@pytest.fixture
def transmitter(codec: CanCodec) -> E2ETransmitter:
    return E2ETransmitter(codec)


@pytest.fixture
def virtual_channel() -> str:
    """A virtual-bus channel name no other test uses (python-can virtual buses are per process)."""
    return f"test-{os.getpid()}-{next(_channel_ids)}"


# Plausible physical values for every protected message, used to build valid frames in tests.
NOMINAL_VALUES: dict[str, dict[str, float]] = {
    "HCU_Request": {"TargetGear": 1, "DriverTorqueDemand": 100.0, "InertiaPhaseTimeTarget": 400},
    "EMS_Engine": {"EngineSpeed": 3000.0, "EngineTorqueActual": 80.0},
    "MCU_Motor": {"MotorSpeed": 3000.0, "MotorTorqueActual": 20.0, "MotorTorqueLimit": 170.0},
    "ESC_WheelSpeeds": {"WheelSpeedFL": 21.0, "WheelSpeedFR": 21.0, "WheelSpeedRL": 21.0, "WheelSpeedRR": 21.0},
    "CAS_Clutch": {"Clutch1Position": 12.0, "Clutch2Position": 0.0, "Clutch1Fault": 0, "Clutch2Fault": 0},
    "TSS_Shafts": {"InputShaft1Speed": 3000.0, "InputShaft2Speed": 1720.0, "Shaft1Gear": 1, "Shaft2Gear": 0},
    "TCU_MotorTorqueReq": {"MotorTorqueRequest": 0.0, "TorqueInterventionActive": 0},
    "TCU_ClutchCmd": {"Clutch1PositionTarget": 12.0, "Clutch2PositionTarget": 0.0},
    "TCU_GearCmd": {"Shaft1GearTarget": 1, "Shaft2GearTarget": 0},
    "TCU_Status": {
        "CurrentGear": 1, "TargetGear": 1, "ShiftPhase": 0, "ControllerMode": 0, "FaultRxTimeout": 0,
        "FaultE2E": 0, "FaultPlausibility": 0, "FaultOverrun": 0, "FaultBus": 0, "FaultActuator": 0,
        "ShiftRefused": 0, "FaultTiming": 0, "CycleOverruns": 0, "E2EErrorCount": 0,
        "DtcEventCount": 0,
    },
    "TCU_ControlDebug": {"SlipSpeedEstimate": 0.0, "SlipSpeedReference": 0.0,
                         "OutputTorqueEstimate": 0.0, "OutputTorqueReference": 0.0},
    "PLANT_Truth": {"OutputShaftTorque": 0.0, "Clutch2Slip": 0.0, "VehicleAccel": 0.0, "ClutchEnergy": 0.0},
}


@pytest.fixture(scope="session")
def nominal_values() -> dict[str, dict[str, float]]:
    return NOMINAL_VALUES


@pytest.fixture
def make_frame(transmitter: E2ETransmitter) -> Callable[..., can.Message]:
    """``make_frame(name, **overrides)`` → a valid, E2E-protected frame with the next counter."""

    def _make(name: str, values: Mapping[str, float] | None = None, **overrides: float) -> can.Message:
        v = dict(NOMINAL_VALUES[name])
        v.update(values or {})
        v.update(overrides)
        return transmitter.frame(name, v)

    return _make


@pytest.fixture(autouse=True, scope="session")
def _private_state_home(tmp_path_factory):
    """The TCU's default fault-memory store lives under $XDG_STATE_HOME: keep tests (and the
    processes they start) out of the user's real state directory."""
    old = os.environ.get("XDG_STATE_HOME")
    os.environ["XDG_STATE_HOME"] = str(tmp_path_factory.mktemp("xdg_state"))
    yield
    if old is None:
        os.environ.pop("XDG_STATE_HOME", None)
    else:
        os.environ["XDG_STATE_HOME"] = old
