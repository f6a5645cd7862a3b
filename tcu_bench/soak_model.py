"""The TCU's receive side alone under random loss and reordering: a fast model of the soak.

:func:`supervision_model` feeds six 10 ms messages through the :class:`RxSupervisor` and the
100 ms rule for hours of simulated time in seconds of wall time (``python benchmarks/bench_soak.py
--model``). The frames carry in-range values from the DBC: the receive side judges counters,
CRCs, lengths and ranges, not the physics.
"""

from __future__ import annotations

import random

from hevcan.codec import CanCodec, E2ETransmitter, MessageSpec
from hevcan.supervision import RxSupervisor
from tcu_service import carstate


def in_range_values(spec: MessageSpec) -> dict[str, float]:
    """A value for every signal of ``spec``: 0 clamped into the signal's DBC range."""
    return {s.name: min(max(0.0, s.minimum), s.maximum) for s in spec.signals}


CLOCKS = ("good_frame", "last_ok_frame", "last_valid")


def supervision_model(hours: float, loss: float, reorder: float, *, clock: str = "good_frame",
                      seed: int = 3) -> dict:
    """The TCU's receive side alone (RxSupervisor + the 100 ms rule) on six 10 ms messages with
    ``loss`` / ``reorder`` (swap with the next frame); the TCU is "restarted" (fresh supervisor)
    after each trip. ``clock``: what the 100 ms rule measures from — ``good_frame`` (the TCU's,
    ``carstate.validity`` = ``MessageStatus.invalid_for_s``), ``last_ok_frame`` (``rx_time_s``) or
    ``last_valid`` (the earlier of the last OK frame and the last VALID instant: an earlier
    definition, kept to show what it would have tripped)."""
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {CLOCKS}")

    def stale_of(st, t, validity):
        if clock == "good_frame":
            return validity.stale_s
        times = [x for x in (st.rx_time_s, None if clock == "last_ok_frame" else st.last_valid_time_s)
                 if x is not None]
        return t - min(times) if times else float("inf")

    codec = CanCodec()
    values = {name: in_range_values(codec.spec(name)) for name in carstate.RX_MESSAGES}
    rng = random.Random(seed)
    sup = RxSupervisor(codec, carstate.RX_MESSAGES)
    tx = E2ETransmitter(codec)
    held: dict = {}
    trips = episodes = 0
    max_stale = max_not_valid = 0.0
    backstop_trips = 0
    invalid_now: set = set()
    for k in range(int(hours * 3600 * 100)):
        t = k * 0.01
        for name in carstate.RX_MESSAGES:
            f = tx.frame(name, values[name], t)
            if name in held:
                out = [f, held.pop(name)]
            elif rng.random() < loss:
                out = []
            elif rng.random() < reorder:
                held[name], out = f, []
            else:
                out = [f]
            for m in out:
                sup.on_message(m, t)
        tick = t + 0.005
        sup.tick(tick)
        for name in carstate.RX_MESSAGES:
            st = sup.status(name)
            if st.valid or not st.ever_valid:
                invalid_now.discard(name)
                continue
            v = carstate.validity(st, tick, None)
            stale = stale_of(st, tick, v)
            max_stale = max(max_stale, stale)
            # the 1 s backstop: continuously not VALID although frames arrive (carstate.not_valid_s)
            not_valid = v.not_valid_s
            max_not_valid = max(max_not_valid, not_valid)
            if name not in invalid_now:
                episodes += 1
                invalid_now.add(name)
            backstop = clock == "good_frame" and not_valid >= 1.0 - 1e-9
            backstop_trips += backstop
            if stale >= 0.1 - 1e-9 or backstop:
                trips += 1
                sup, invalid_now = RxSupervisor(codec, carstate.RX_MESSAGES), set()
                break
    return {"mode": "supervision model", "hours": hours, "loss": loss, "reorder": reorder,
            "clock": clock, "would_be_safe_states": trips,
            "invalid_episodes": episodes, "max_stale_ms": round(max_stale * 1000, 1),
            "max_not_valid_ms": round(max_not_valid * 1000, 1), "backstop_trips": backstop_trips}


