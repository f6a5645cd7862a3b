"""DBC contract (docs/DESIGN.md §4): messages, senders, receivers, cycle times, E2E layout, comments.

Rule: every cyclic signal message is sent every 10 ms and carries the E2E header, except
``PLANT_Truth`` (logging only); the diagnostic messages (``DiagRequest``/``DiagResponse`` = Yes) are
raw ISO-TP frames: event-driven, no signals, no E2E.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import cantools
import pytest

from hevcan.codec import CanCodec, DbcError, load_database
from hevcan.dbc import dbc_path

REPO = Path(__file__).resolve().parents[1]

# docs/DESIGN.md §4 table: id, name, sender, receivers, payload signals
MATRIX = {
    0x0A0: ("HCU_Request", "HCU", {"TCU"}, {"TargetGear", "DriverTorqueDemand", "InertiaPhaseTimeTarget"}),
    0x0B0: ("EMS_Engine", "EMS", {"TCU"}, {"EngineSpeed", "EngineTorqueActual"}),
    0x0C0: ("MCU_Motor", "MCU", {"TCU"}, {"MotorSpeed", "MotorTorqueActual", "MotorTorqueLimit"}),
    0x0D0: ("ESC_WheelSpeeds", "ESC", {"TCU"}, {"WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL", "WheelSpeedRR"}),
    0x0E0: ("CAS_Clutch", "CAS", {"TCU"}, {"Clutch1Position", "Clutch2Position", "Clutch1Fault", "Clutch2Fault"}),
    0x0F0: ("TSS_Shafts", "TSS", {"TCU"}, {"InputShaft1Speed", "InputShaft2Speed", "Shaft1Gear", "Shaft2Gear"}),
    0x100: ("TCU_MotorTorqueReq", "TCU", {"MCU"}, {"MotorTorqueRequest", "TorqueInterventionActive"}),
    0x110: ("TCU_ClutchCmd", "TCU", {"CAS"}, {"Clutch1PositionTarget", "Clutch2PositionTarget"}),
    0x120: ("TCU_GearCmd", "TCU", {"TSS"}, {"Shaft1GearTarget", "Shaft2GearTarget"}),
    0x130: ("TCU_Status", "TCU", {"HCU", "EMS", "MCU", "ESC", "CAS", "TSS"}, {
        "CurrentGear", "TargetGear", "ShiftPhase", "ControllerMode", "FaultRxTimeout", "FaultE2E",
        "FaultPlausibility", "FaultOverrun", "FaultBus", "FaultActuator", "CycleOverruns", "E2EErrorCount",
        "DtcEventCount"}),
    0x140: ("TCU_ControlDebug", "TCU", {"LOGGER"}, {
        "SlipSpeedEstimate", "SlipSpeedReference", "OutputTorqueEstimate", "OutputTorqueReference"}),
    0x7F0: ("PLANT_Truth", "PLANT", {"LOGGER"}, {"OutputShaftTorque", "Clutch2Slip", "VehicleAccel", "ClutchEnergy"}),
}
# docs/DESIGN.md §7 diagnostics: id → (name, sender, DiagRequest/DiagResponse attribute set)
DIAGNOSTIC = {
    0x7DF: ("DIAG_FunctionalRequest", "TESTER", "DiagRequest"),
    0x7E1: ("TCU_DiagRequest", "TESTER", "DiagRequest"),
    0x7E9: ("TCU_DiagResponse", "TCU", "DiagResponse"),
}


def _is_diagnostic(m) -> bool:
    attrs = m.dbc.attributes
    return any(k in attrs and attrs[k].value in (1, "Yes") for k in ("DiagRequest", "DiagResponse"))
UNITS = {
    "DriverTorqueDemand": ("Nm", 0.25), "InertiaPhaseTimeTarget": ("ms", 5), "EngineSpeed": ("rpm", 0.25),
    "EngineTorqueActual": ("Nm", 0.25), "MotorSpeed": ("rpm", 0.5), "MotorTorqueActual": ("Nm", 0.25),
    "MotorTorqueLimit": ("Nm", 2), "WheelSpeedFL": ("km/h", 0.03125), "Clutch1Position": ("mm", 0.005),
    "Clutch2Position": ("mm", 0.005), "InputShaft1Speed": ("rpm", 0.25), "MotorTorqueRequest": ("Nm", 0.25),
    "Clutch1PositionTarget": ("mm", 0.005), "Clutch2PositionTarget": ("mm", 0.005),
    "SlipSpeedEstimate": ("rad/s", None), "OutputTorqueEstimate": ("Nm", None),
}


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_file(str(dbc_path()), strict=True)


def test_packaged_dbc_is_the_checkout_dbc() -> None:
    assert dbc_path().read_bytes() == (REPO / "dbc" / "hev_dct.dbc").read_bytes()


def test_matrix_matches_design(db) -> None:
    assert {m.frame_id for m in db.messages} == set(MATRIX) | set(DIAGNOSTIC)
    for m in db.messages:
        if m.frame_id in DIAGNOSTIC:
            continue
        assert not _is_diagnostic(m)
        name, sender, receivers, signals = MATRIX[m.frame_id]
        assert m.name == name
        assert m.senders == [sender]
        assert m.length == 8 and not m.is_extended_frame
        payload = {s.name for s in m.signals} - {"CHECKSUM", "COUNTER"}
        assert signals <= payload, f"{name} lacks {signals - payload}"
        assert {r for s in m.signals for r in s.receivers} == receivers
        assert m.dbc.attributes["GenMsgCycleTime"].value == 10  # explicit, not the default
        assert m.cycle_time == 10
        assert m.comment, f"{name} has no CM_ comment"
        for s in m.signals:
            assert s.comment, f"{name}.{s.name} has no CM_ comment"
            assert s.byte_order == "little_endian"
            assert s.minimum is not None and s.maximum is not None


def test_diagnostic_messages_are_raw_event_frames(db) -> None:
    for frame_id, (name, sender, attribute) in DIAGNOSTIC.items():
        m = db.get_message_by_frame_id(frame_id)
        assert m.name == name and m.senders == [sender]
        assert m.length == 8 and not m.is_extended_frame
        assert m.signals == []  # raw ISO-TP: no signals, hence no E2E header
        assert m.dbc.attributes[attribute].value == 1  # "Yes"
        assert m.dbc.attributes["GenMsgSendType"].value == 1  # "Event"
        assert not m.cycle_time
        assert m.comment
    codec = CanCodec()
    assert {s.frame_id for s in codec.diagnostic_specs} == set(DIAGNOSTIC)
    assert not {s.frame_id for s in codec.specs} & set(DIAGNOSTIC)


def test_units_and_resolutions(db) -> None:
    for m in db.messages:
        for s in m.signals:
            if s.name in UNITS:
                unit, scale = UNITS[s.name]
                assert s.unit == unit, s.name
                if scale is not None:
                    assert s.scale == pytest.approx(scale), s.name


def test_e2e_layout_and_distinct_data_id_lists(db) -> None:
    lists = set()
    for m in db.messages:
        names = {s.name for s in m.signals}
        if m.name == "PLANT_Truth" or m.frame_id in DIAGNOSTIC:
            assert not names & {"CHECKSUM", "COUNTER"}
            continue
        chk, ctr = m.get_signal_by_name("CHECKSUM"), m.get_signal_by_name("COUNTER")
        assert (chk.start, chk.length, ctr.start, ctr.length) == (0, 8, 8, 4)
        raw = m.dbc.attributes["E2E_DataIDList"].value
        assert re.fullmatch(r"[0-9A-F]{32}", raw)
        lists.add(raw)
    assert len(lists) == len(MATRIX) - 1


def test_value_tables(db) -> None:
    status = db.get_message_by_name("TCU_Status")
    phases = status.get_signal_by_name("ShiftPhase").choices
    assert [str(phases[i]) for i in range(6)] == [
        "FIXED_GEAR", "PRESELECT", "TORQUE_PHASE", "INERTIA_PHASE", "LOCKUP", "SAFE_STATE"]
    assert {str(v) for v in status.get_signal_by_name("ControllerMode").choices.values()} == {"HINF", "PD"}
    gear = db.get_message_by_name("HCU_Request").get_signal_by_name("TargetGear").choices
    assert str(gear[0]) == "N" and len(gear) == 7


def test_canmatrix_loads_without_warnings(caplog) -> None:
    canmatrix_formats = pytest.importorskip("canmatrix.formats")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with caplog.at_level("WARNING"):
            dbs = canmatrix_formats.loadp(str(dbc_path()))
    assert len(dbs[""].frames) == len(MATRIX) + len(DIAGNOSTIC)
    assert not [r for r in caplog.records if r.levelname in ("WARNING", "ERROR")]


def test_malformed_dbc_is_a_clear_error(tmp_path) -> None:
    bad = tmp_path / "bad.dbc"
    bad.write_text((REPO / "dbc" / "hev_dct.dbc").read_text().replace("BO_ 160 HCU_Request: 8 HCU", "BO_ 160 HCU_Request 8 HCU"))
    with pytest.raises(DbcError, match="cannot load DBC"):
        load_database(bad)
    with pytest.raises(DbcError, match="not found"):
        load_database(tmp_path / "missing.dbc")


def test_dbc_without_cycle_time_is_rejected(tmp_path) -> None:
    text = (REPO / "dbc" / "hev_dct.dbc").read_text().replace('BA_ "GenMsgCycleTime" BO_ 208 10;\n', "")
    path = tmp_path / "nocycle.dbc"
    path.write_text(text)
    with pytest.raises(DbcError, match="ESC_WheelSpeeds.*GenMsgCycleTime"):
        CanCodec(load_database(path))


def test_signal_names_used_by_code_exist(db) -> None:
    """Every quoted DBC-looking name in the signal-naming modules exists in the DBC."""
    known = {m.name for m in db.messages} | {s.name for m in db.messages for s in m.signals}
    modules = [REPO / "tcu_service" / "carstate.py", REPO / "tcu_service" / "tcucan.py",
               REPO / "plant_emulator" / "plantcan.py"]
    checked = 0
    for path in modules:
        if not path.exists():
            continue
        for word in re.findall(r"[\"']([A-Z][A-Za-z0-9]+(?:_[A-Za-z0-9]+)?)[\"']", path.read_text()):
            if word in known or re.fullmatch(r"[A-Z]{2,5}_[A-Z][a-z][A-Za-z]+|[A-Z][a-z]+[A-Z][A-Za-z0-9]*", word):
                assert word in known, f"{path.name} names {word!r}, which is not in the DBC"
                checked += 1
    if not checked:
        pytest.skip("signal-naming modules not present yet")


def test_message_name_constants_match_the_dbc() -> None:
    from hevcan import messages

    db = load_database(dbc_path())
    assert set(messages.ALL) == {m.name for m in db.messages}
    assert set(messages.DIAGNOSTIC) == {m.name for m in db.messages if _is_diagnostic(m)}
    codec = CanCodec()
    assert set(messages.PLANT_TO_TCU) | {messages.PLANT_TRUTH} == set(codec.names_sent_by("HCU")) | set(
        codec.names_sent_by("EMS")) | set(codec.names_sent_by("MCU")) | set(codec.names_sent_by("ESC")) | set(
        codec.names_sent_by("CAS")) | set(codec.names_sent_by("TSS")) | set(codec.names_sent_by("PLANT"))
    assert set(messages.TCU_TO_PLANT) == set(codec.names_sent_by("TCU"))
