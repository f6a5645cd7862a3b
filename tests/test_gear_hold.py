"""``TCU_GearCmd`` is cyclic even while the TCU does not know the gears: HOLD = keep the engagement."""

from __future__ import annotations

from hevcan.messages import GEAR_TARGET_HOLD, TCU_GEAR_CMD
from hevcan.supervision import MessageStatus, SmState
from plant_emulator.ecus import Tss


def _status(g1: int, g2: int, t: float) -> MessageStatus:
    return MessageStatus(TCU_GEAR_CMD, SmState.VALID, {"Shaft1GearTarget": g1, "Shaft2GearTarget": g2},
                         rx_time_s=t, last_valid_time_s=t, ever_valid=True, last_error=None, good_time_s=t)


def test_hold_keeps_the_present_engagement_per_shaft() -> None:
    tss = Tss((1, 0))
    def engaged() -> tuple[int, int]:  # what the synchronizers hold now
        return 3, 2

    assert tss.update(_status(GEAR_TARGET_HOLD, GEAR_TARGET_HOLD, 0.01), engaged, 0.01) == (3, 2)
    assert tss.update(_status(GEAR_TARGET_HOLD, 4, 0.02), engaged, 0.02) == (3, 4)
    assert tss.update(_status(1, 0, 0.03), engaged, 0.03) == (1, 0)


def test_hold_is_in_the_dbc_value_table(codec) -> None:
    sig = codec.db.get_message_by_name(TCU_GEAR_CMD).get_signal_by_name("Shaft1GearTarget")
    assert str(sig.choices[GEAR_TARGET_HOLD]) == "HOLD" and sig.maximum == GEAR_TARGET_HOLD
