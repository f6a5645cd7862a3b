"""Fault injection by layer: a schedule of faults applied on the bus, in the plant and on the TCU side.

Vocabulary (:mod:`.base`)
-------------------------
A :class:`Fault` is data (``kind``, ``target``, ``start_s``, ``duration_s``, ``params``), e.g. from
a scenario's ``[[faults]]`` tables; its behaviour is a :class:`FaultKind` subclass registered
under the kind's name (:func:`register`, :data:`FAULT_KINDS`). :func:`describe_kinds` lists them.

Layers
------
* bus (:mod:`.bus`) — the frames the emulator is about to send: ``drop``, ``delay``
  (``delay_ms``), ``duplicate`` (``copies``), ``freeze_counter``, ``corrupt_crc``,
  ``silence_node`` (target = DBC node), ``reorder`` (``every``), ``random_loss`` /
  ``random_reorder`` (``probability``, ``seed``; target a message, a comma list or ``*``),
  ``counter_jump`` (``jump``), ``bad_length`` (``length``), ``bit_flip`` (``bits``,
  ``recompute_crc``, ``seed``), ``spoof`` (``signals``, ``value`` | ``scale``/``offset``,
  ``inject``, ``offset_ms``), ``replay`` (``record_s``, ``replay_at_s``, ``suppress_genuine``),
  ``flood`` (``rate_hz``, ``frame_id``, ``payload``, ``seed``), ``spoof_tcu_frame`` (``count``;
  target a TCU message), ``error_frames`` (``rate_hz``, ``loss``, ``seed``), ``send_error``;
* plant (:mod:`.plant`) — through the plant's public hooks (:class:`PlantFaultHooks`):
  ``sensor_stuck`` (``value``), ``sensor_offset`` (``value``), ``friction_step`` (``scale``;
  target ``clutch1``/``clutch2``/``both``), ``actuator_fault`` (``stuck_at_mm``; sets the CAS
  fault flag), ``clutch_jam`` (jams without the flag);
* TCU side (:mod:`.tcu`) — applied by the lockstep engine: ``bus_off`` (``error_frames``),
  ``tcu_send_error`` (``every``).

:class:`FaultSchedule` (:mod:`.schedule`) holds one kind instance per scheduled fault and applies
them in schedule order.

Extending: subclass :class:`FaultKind` (or :class:`PlantFaultKind`), declare ``layer``,
``target_type`` and ``params``, override the hooks you need and decorate with ``@register("name")``.
"""

from . import bus as _bus  # noqa: F401 - registers the bus kinds
from . import plant as _plant  # noqa: F401 - registers the plant kinds
from . import tcu as _tcu  # noqa: F401 - registers the TCU-side kinds
from .base import (
    ATTACK_CHANNEL,
    CLUTCH_TARGETS,
    ERROR_FRAME_SPEC,
    FAULT_KINDS,
    LAYER_BUS,
    LAYER_PLANT,
    LAYER_TCU,
    MAX_FRAME_RATE_HZ,
    AttackKind,
    Fault,
    FaultContext,
    FaultError,
    FaultKind,
    MessageSetKind,
    PlantFaultHooks,
    PlantFaultKind,
    TcuSideFault,
    TxFrame,
    error_frame,
    is_attack_frame,
    register,
    resolve_params,
    validate_fault,
)
from .bus import (
    BadLengthFault,
    BitFlipFault,
    CorruptCrcFault,
    CounterJumpFault,
    DelayFault,
    DropFault,
    DuplicateFault,
    ErrorFramesFault,
    FloodFault,
    FreezeCounterFault,
    RandomLossFault,
    RandomReorderFault,
    ReorderFault,
    ReplayFault,
    SendErrorFault,
    SilenceNodeFault,
    SpoofFault,
    SpoofTcuFrameFault,
)
from .plant import (
    ActuatorFault,
    ClutchJamFault,
    FrictionStepFault,
    SensorOffsetFault,
    SensorStuckFault,
)
from .schedule import FaultSchedule, attack_kinds, describe_kinds, tcu_side_kinds
from .tcu import BusOffFault, TcuSendErrorFault

__all__ = [
    "ATTACK_CHANNEL", "CLUTCH_TARGETS", "ERROR_FRAME_SPEC", "FAULT_KINDS", "LAYER_BUS", "LAYER_PLANT", "LAYER_TCU",
    "MAX_FRAME_RATE_HZ", "ActuatorFault", "AttackKind", "BadLengthFault", "BitFlipFault", "BusOffFault",
    "ClutchJamFault", "CorruptCrcFault", "CounterJumpFault", "DelayFault", "DropFault", "DuplicateFault",
    "ErrorFramesFault", "Fault", "FaultContext", "FaultError", "FaultKind", "FaultSchedule", "FloodFault",
    "FreezeCounterFault", "FrictionStepFault", "MessageSetKind", "PlantFaultHooks", "PlantFaultKind",
    "RandomLossFault", "RandomReorderFault", "ReorderFault", "ReplayFault", "SendErrorFault", "SensorOffsetFault",
    "SensorStuckFault", "SilenceNodeFault", "SpoofFault", "SpoofTcuFrameFault", "TcuSendErrorFault", "TcuSideFault",
    "TxFrame", "attack_kinds", "describe_kinds", "error_frame", "is_attack_frame", "register", "resolve_params",
    "tcu_side_kinds", "validate_fault",
]
