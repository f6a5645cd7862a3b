"""Names of the messages in the DBC, as constants, so no module spells a message name by hand.

Signal names stay in the one module per side that owns them (``tcu_service.carstate`` /
``tcu_service.tcucan`` on the TCU, ``plant_emulator.plantcan`` on the plant); message names are
shared by both sides, the bench and the logging tools. A test checks that this list and the DBC
agree.
"""

from __future__ import annotations

HCU_REQUEST = "HCU_Request"
EMS_ENGINE = "EMS_Engine"
MCU_MOTOR = "MCU_Motor"
ESC_WHEEL_SPEEDS = "ESC_WheelSpeeds"
CAS_CLUTCH = "CAS_Clutch"
TSS_SHAFTS = "TSS_Shafts"
TCU_MOTOR_TORQUE_REQ = "TCU_MotorTorqueReq"
TCU_CLUTCH_CMD = "TCU_ClutchCmd"
TCU_GEAR_CMD = "TCU_GearCmd"
TCU_STATUS = "TCU_Status"
TCU_CONTROL_DEBUG = "TCU_ControlDebug"
PLANT_TRUTH = "PLANT_Truth"
DIAG_FUNCTIONAL_REQUEST = "DIAG_FunctionalRequest"
TCU_DIAG_REQUEST = "TCU_DiagRequest"
TCU_DIAG_RESPONSE = "TCU_DiagResponse"

#: Messages the TCU receives (the plant's virtual ECUs send them).
PLANT_TO_TCU: tuple[str, ...] = (HCU_REQUEST, EMS_ENGINE, MCU_MOTOR, ESC_WHEEL_SPEEDS, CAS_CLUTCH, TSS_SHAFTS)
#: Messages the TCU sends every cycle.
TCU_TO_PLANT: tuple[str, ...] = (TCU_MOTOR_TORQUE_REQ, TCU_CLUTCH_CMD, TCU_GEAR_CMD, TCU_STATUS, TCU_CONTROL_DEBUG)
#: Raw diagnostic (ISO-TP / UDS) messages: functional request, physical request, TCU response.
DIAGNOSTIC: tuple[str, ...] = (DIAG_FUNCTIONAL_REQUEST, TCU_DIAG_REQUEST, TCU_DIAG_RESPONSE)
#: Every cyclic signal message of the matrix.
SIGNAL_MESSAGES: tuple[str, ...] = PLANT_TO_TCU + TCU_TO_PLANT + (PLANT_TRUTH,)
#: Every message of the DBC.
ALL: tuple[str, ...] = SIGNAL_MESSAGES + DIAGNOSTIC

#: ``TCU_GearCmd`` ``Shaft<n>GearTarget`` value "no request / hold": keep the engagement the shaft
#: has now. The TCU sends it while it does not know the engaged gears, so the message stays cyclic
#: (receivers' timeouts keep their meaning) without a guess that would move a synchronizer.
GEAR_TARGET_HOLD = 7
