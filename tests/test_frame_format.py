"""A frame in another format than its DBC definition is not that message (FD, extended, remote,
error): both receive paths ignore it and count it, so it cannot poison the E2E state machine."""

from __future__ import annotations

import can
import pytest

from hevcan.supervision import FrameVerdict, RxSupervisor, SmState
from plant_emulator.emulator import Emulator, transmitting_gear
from plant_emulator.scenario import load_scenario
from tcu_service.node import TcuNode
from tcu_service.types import ShiftPhase

RX = ["ESC_WheelSpeeds", "EMS_Engine"]


def _copy(msg: can.Message, **kw) -> can.Message:
    base = dict(arbitration_id=msg.arbitration_id, data=bytes(msg.data), dlc=msg.dlc,
                is_extended_id=msg.is_extended_id, is_fd=msg.is_fd, timestamp=msg.timestamp)
    base.update(kw)
    return can.Message(**base)


@pytest.mark.parametrize("kind", ["fd", "extended", "remote", "error"])
def test_other_format_copies_leave_the_message_valid(codec, make_frame, kind) -> None:
    sup = RxSupervisor(codec, RX, own_tx_ids=codec.ids_sent_by("TCU"))
    variants = {"fd": dict(is_fd=True), "extended": dict(is_extended_id=True),
                "remote": dict(is_remote_frame=True, data=b""), "error": dict(is_error_frame=True)}
    for k in range(10):
        t = k * 0.01
        frame = make_frame("ESC_WheelSpeeds")
        assert sup.on_message(frame, t) is FrameVerdict.OK
        assert sup.on_message(_copy(frame, **variants[kind]), t + 0.001) is FrameVerdict.WRONG_FORMAT
        sup.tick(t + 0.005)
    assert sup.status("ESC_WheelSpeeds").state is SmState.VALID
    c = sup.counters()
    assert (c.format_errors, c.e2e_errors, c.sequence_errors) == (10, 0, 0)
    assert sup.frame_counts("ESC_WheelSpeeds")[FrameVerdict.WRONG_FORMAT] == 10


def test_fd_copy_of_an_own_id_is_not_an_intrusion_or_echo(codec, make_frame) -> None:
    sup = RxSupervisor(codec, RX, own_tx_ids=codec.ids_sent_by("TCU"))
    own = make_frame("TCU_ClutchCmd")
    sup.note_sent(own.arbitration_id, own.data, 0.0)
    assert sup.on_message(_copy(own, is_fd=True), 0.0) is FrameVerdict.WRONG_FORMAT
    assert sup.counters().intrusions == 0 and sup.counters().echoes == 0


def test_closed_loop_shift_completes_with_fd_copies_on_both_sides(codec) -> None:
    """Every frame on the bus is followed by a CAN FD copy (same ID, same bytes): the shift
    still completes on both sides' supervision, and both sides count the copies."""
    scenario = load_scenario("upshift_1_2")
    emu = Emulator(scenario, codec)
    node = TcuNode(codec)
    to_tcu: list[can.Message] = []
    to_plant: list[can.Message] = []
    phases = set()
    n_ms = round(scenario.duration_s * 1000)
    for k in range(n_ms):
        t = k / 1000.0
        if k % 10 == 0:
            for m in to_tcu:
                node.on_message(m, t)
            to_tcu.clear()
            out = node.step(t)
            for m in out:
                to_plant += [m, _copy(m, is_fd=True)]
            phases.add(node.last_outputs.phase)
        for m in to_plant:
            emu.on_message(m, t)
        to_plant.clear()
        for m in emu.step(t):
            to_tcu += [m, _copy(m, is_fd=True)]
    assert ShiftPhase.SAFE_STATE not in phases
    assert ShiftPhase.INERTIA_PHASE in phases
    assert transmitting_gear(emu.truth) == 2
    assert node.supervisor.counters().format_errors > 1000
    assert node.supervisor.counters().e2e_errors == 0
    assert emu.counters.format_errors > 1000 and emu.counters.commands_rejected == 0
