"""``TcuNode``: the TCU side of the node protocol (docs/ARCHITECTURE.md). Owns no bus, no clock.

``on_message(msg, t_s)`` feeds a received frame into the :class:`RxSupervisor`;
``step(t_s)`` runs one 10 ms cycle — supervision tick, input snapshot (:mod:`tcu_service.carstate`),
:class:`TcuController` step, :class:`OutputGuard`, encode the five TX frames
(:mod:`tcu_service.tcucan`; four while the engaged gears are still unknown at start-up: no
``TCU_GearCmd`` then) — and returns the frames to send now. The asyncio shell
(:mod:`tcu_service.service`) and the lockstep bench call the same methods.

Bus events go to the reaction ladder: ``report_send_error`` / ``report_send_ok`` (once per cycle
whose sending failed / succeeded), ``report_overrun``; received own-ID frames that are not echoes
of frames this node sent (``note_sent``) are intrusions → SAFE_STATE.
"""

from __future__ import annotations

from dataclasses import replace

import can

from hevcan import messages
from hevcan.codec import CanCodec, E2ETransmitter
from hevcan.supervision import FrameVerdict, RxSupervisor
from tcu_service import carstate, tcucan
from tcu_service.calibration import NOMINAL, Calibration
from tcu_service.core import CoreConfig, TcuController
from tcu_service.guard import OutputGuard
from tcu_service.monitors import TcuMonitors
from tcu_service.types import ShiftPhase, TcuInputs, TcuOutputs

_CHECK_FAILURES = frozenset({FrameVerdict.CRC_ERROR, FrameVerdict.LENGTH_ERROR, FrameVerdict.RANGE_ERROR,
                             FrameVerdict.REPEATED, FrameVerdict.WRONG_SEQUENCE})
#: the verdicts of nearly every frame, as module constants (an enum member lookup per frame costs
#: more than the identity test)
_OK, _UNKNOWN_ID = FrameVerdict.OK, FrameVerdict.UNKNOWN_ID


class TcuNode:
    """The TCU as a bus node.

    Parameters
    ----------
    codec : CanCodec, optional
    cal : Calibration
    controller : {"hinf", "pd"}
    ff_error : float
    diag : tcu_service.diag.hook.DiagHook, optional
        Diagnostics (fault memory, UDS): ``diag.on_rx`` sees every received frame,
        ``diag.on_cycle`` the guarded outputs of every cycle (it may override the clutch targets
        while the clutch actuator test runs, and sets ``dtc_event_count``).
    """

    def __init__(self, codec: CanCodec | None = None, cal: Calibration = NOMINAL, controller: str = "hinf",
                 ff_error: float = 0.0, diag=None) -> None:
        self.codec = codec or CanCodec()
        self.cal = cal
        self.diag = diag
        # --- diagnostics: request IDs are known (not unknown, not checked); the response ID is an own TX ID
        diag_rx = [self.codec.diagnostic(n).frame_id for n in (messages.TCU_DIAG_REQUEST, messages.DIAG_FUNCTIONAL_REQUEST)]
        diag_tx = self.codec.diagnostic(messages.TCU_DIAG_RESPONSE).frame_id
        self.supervisor = RxSupervisor(self.codec, carstate.RX_MESSAGES,
                                       own_tx_ids=[self.codec.spec(n).frame_id for n in tcucan.TX_MESSAGES] + [diag_tx],
                                       diagnostic_ids=diag_rx, echo_memory_by_id={diag_tx: 64})
        # the flare fit takes the engine acceleration over the engine frame's cycle (from the DBC)
        config = CoreConfig()
        flare = replace(config.torque_phase_flare, sender_period_s=self.codec.spec(messages.EMS_ENGINE).cycle_time_s)
        self.controller = TcuController(cal, controller, ff_error, config=replace(config, torque_phase_flare=flare))
        self.guard = OutputGuard(cal)
        self.tx = E2ETransmitter(self.codec)
        self._rx_names = {self.codec.spec(n).frame_id: n for n in carstate.RX_MESSAGES}
        self._last_error_s: dict[str, float] = {}
        self.last_inputs: TcuInputs | None = None
        self.last_outputs: TcuOutputs | None = None  # guarded, as sent
        self.last_raw_outputs: TcuOutputs | None = None  # controller, before the guard
        self.last_t_s: float | None = None
        self.verdicts: dict[FrameVerdict, int] = {}
        # the inter-arrival monitor judges each message's intervals against its DBC cycle time
        self.monitors = TcuMonitors(self._rx_names, cal.wheel_radius_m,
                                    [cal.overall_ratio(g) for g in range(1, len(cal.gear_ratios) + 1)],
                                    kiss_mm=cal.clutch.kiss_point_mm,
                                    cycle_s={i: self.codec.spec(n).cycle_time_s for i, n in self._rx_names.items()})

    @property
    def ladder(self):
        return self.controller.ladder

    # ------------------------------------------------------------------ node protocol
    def on_message(self, msg: can.Message, t_s: float) -> FrameVerdict:
        """Feed a received frame; return the supervisor's verdict on it."""
        verdict = self.supervisor.on_message(msg, t_s)
        verdicts = self.verdicts
        verdicts[verdict] = verdicts.get(verdict, 0) + 1
        if self.diag is not None:
            self.diag.on_rx(msg, verdict, t_s)
        if verdict is _OK or verdict is _UNKNOWN_ID:  # the common cases
            frame_id = msg.arbitration_id
            if frame_id in self._rx_names:
                # the one flood / injection detector: the inter-arrival monitor (its thresholds
                # live in tcu_service.monitors)
                timing = self.monitors.on_frame(frame_id, t_s)
                if timing.fault and timing.detail:  # a new injection / flood detection
                    self.ladder.report_timing(t_s)
            return verdict
        if verdict is FrameVerdict.WRONG_FORMAT:  # not the DBC message of its ID: ignored, counted
            return verdict
        if verdict is FrameVerdict.INTRUSION:
            self.ladder.report_intrusion(t_s, msg.arbitration_id)
            return verdict
        name = self._rx_names.get(msg.arbitration_id)
        if name is None:
            return verdict
        timing = self.monitors.on_frame(msg.arbitration_id, t_s)
        if timing.fault and timing.detail:  # a new injection / flood detection
            self.ladder.report_timing(t_s)
        if verdict in _CHECK_FAILURES:
            self._last_error_s[name] = t_s
        return verdict

    def step(self, t_s: float) -> list[can.Message]:
        self.supervisor.tick(t_s)
        inputs = carstate.read_inputs(self.supervisor, t_s, self._last_error_s, self.cal)
        flags = self.monitors.cycle(inputs, t_s, self.last_outputs if self.ladder.started else None)
        if flags.plausibility or flags.actuator:
            self.ladder.report_monitor(flags.plausibility, flags.actuator, flags.reason, t_s)
        raw = self.controller.step(inputs, t_s)
        out = self.guard.apply(raw, inputs, t_s)
        if self.diag is not None:
            out = self.diag.on_cycle(self, inputs, out, t_s)
        self.last_inputs, self.last_raw_outputs, self.last_outputs, self.last_t_s = inputs, raw, out, t_s
        return self._encode(out, t_s)

    def _encode(self, out: TcuOutputs, t_s: float) -> list[can.Message]:
        frames = tcucan.create_frames(self.tx, out, t_s)
        for f in frames:
            self.supervisor.note_sent(f.arbitration_id, f.data, t_s)
        return frames

    # ------------------------------------------------------------------ bus events
    def report_send_error(self, t_s: float) -> None:
        self.ladder.report_send_error(t_s)

    def report_send_ok(self) -> None:
        self.ladder.report_send_ok()

    def report_overrun(self, t_s: float, lateness_s: float = 0.0) -> None:
        self.ladder.report_overrun(t_s, lateness_s)

    # ------------------------------------------------------------------ shutdown
    def safe_frames(self, t_s: float, reason: str = "shutdown") -> list[can.Message]:
        """Frames commanding the SAFE_STATE outputs now (clutches open, intervention off)."""
        self.ladder.trip(reason, t_s)
        inputs = self.last_inputs or TcuInputs()
        base = self.last_outputs or TcuOutputs(controller_mode=self.controller.mode)
        out = self.guard.safe_outputs(replace(base, phase=ShiftPhase.SAFE_STATE, safe_reason=self.ladder.safe_reason),
                                      inputs)
        self.last_outputs = out
        return self._encode(out, t_s)

    # ------------------------------------------------------------------ tracing
    @property
    def debug(self) -> dict[str, float | int | str]:
        """Last cycle's internals for traces (SI units)."""
        out = self.last_outputs
        if out is None:
            return {}
        return {
            "shift_phase": out.phase.name,
            "slip_ref_rad_s": out.slip_reference_rad_s,
            "slip_est_rad_s": out.slip_estimate_rad_s,
            "output_torque_ref_nm": out.output_torque_reference_nm,
            "output_torque_est_nm": out.output_torque_estimate_nm,
            "motor_torque_cmd_nm": out.motor_torque_request_nm,
            "input_torque_cmd_nm": out.input_torque_request_nm,
            "clutch1_position_cmd_mm": out.clutch1_target_mm,
            "clutch2_position_cmd_mm": out.clutch2_target_mm,
            "current_gear": out.current_gear,
            "target_gear": out.target_gear,
            "cycle_overruns": out.cycle_overruns,
            "e2e_errors": out.e2e_error_count,
            "safe_reason": out.safe_reason,
        }
