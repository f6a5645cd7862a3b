"""What a two-process run leaves behind, read back: bus logs, the TCU's timing file, service output.

Pure functions over files and lines (no processes, no bus): :func:`read_bus_log` (any
python-can log format), :func:`timing_figures` (bus timing per message from a log),
:func:`read_tcu_timing` / :func:`tcu_timing_figures` (the TCU's own per-cycle timestamps against
the bus), :func:`count_ids`, :func:`status_timeline` (``TCU_Status`` over time),
:func:`tcu_sent_frames` / :func:`emulator_summary` (the services' stop lines) and
:func:`trace_kpis` (KPIs recomputed from the emulator's trace). Message IDs and the TCU period
come from the DBC.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from hevcan import messages as M
from hevcan.codec import CanCodec

_CODEC = CanCodec()
TCU_PERIOD_S = _CODEC.spec(M.TCU_STATUS).cycle_time_s
#: TCU transmit messages (ID → name), from the DBC.
TCU_IDS = {_CODEC.spec(n).frame_id: n for n in M.TCU_TO_PLANT}
PLANT_IDS = {_CODEC.spec(n).frame_id: n for n in (*M.PLANT_TO_TCU, M.PLANT_TRUTH)}
#: sensor messages → latency to the next motor-torque request
SENSOR_IDS = (_CODEC.spec(M.ESC_WHEEL_SPEEDS).frame_id, _CODEC.spec(M.TSS_SHAFTS).frame_id)
CMD_ID = _CODEC.spec(M.TCU_MOTOR_TORQUE_REQ).frame_id


def read_bus_log(path: str | Path) -> list[tuple[float, int, bytes]]:
    """(timestamp, id, data) of every frame in a python-can log file (any reader format)."""
    import can

    frames = []
    for msg in can.LogReader(str(path)):
        frames.append((float(msg.timestamp), int(msg.arbitration_id), bytes(msg.data)))
    frames.sort(key=lambda f: f[0])
    return frames


def _pct(values: Sequence[float], q: float) -> float | None:
    import numpy as np

    return float(np.percentile(np.asarray(values), q)) if len(values) else None


def timing_figures(frames: Sequence[tuple[float, int, bytes]], *, t_from: float | None = None,
                   t_to: float | None = None) -> dict[str, Any]:
    """Per TCU message: count, period statistics, |period − 10 ms| p99/max (ms); and the
    sensor-frame → next ``TCU_MotorTorqueReq`` latency (ms) for ESC/TSS frames."""
    import numpy as np

    sel = [f for f in frames if (t_from is None or f[0] >= t_from) and (t_to is None or f[0] <= t_to)]
    out: dict[str, Any] = {"messages": {}}
    worst_p99 = worst_max = 0.0
    for fid, name in TCU_IDS.items():
        ts = np.array([f[0] for f in sel if f[1] == fid])
        if ts.size < 3:
            out["messages"][name] = {"count": int(ts.size)}
            continue
        per = np.diff(ts)
        dev = np.abs(per - TCU_PERIOD_S) * 1000.0
        m = {
            "count": int(ts.size),
            "period_mean_ms": round(float(per.mean()) * 1000, 4),
            "period_min_ms": round(float(per.min()) * 1000, 4),
            "period_max_ms": round(float(per.max()) * 1000, 4),
            "dev_p50_ms": round(float(np.percentile(dev, 50)), 4),
            "dev_p99_ms": round(float(np.percentile(dev, 99)), 4),
            "dev_max_ms": round(float(dev.max()), 4),
        }
        worst_p99, worst_max = max(worst_p99, m["dev_p99_ms"]), max(worst_max, m["dev_max_ms"])
        out["messages"][name] = m
    out["worst_dev_p99_ms"] = round(worst_p99, 4)
    out["worst_dev_max_ms"] = round(worst_max, 4)
    cmd = np.array([f[0] for f in sel if f[1] == CMD_ID])
    lat: list[float] = []
    if cmd.size:
        for f in sel:
            if f[1] in SENSOR_IDS:
                i = int(np.searchsorted(cmd, f[0], side="right"))
                if i < cmd.size:
                    lat.append((cmd[i] - f[0]) * 1000.0)
    if lat:
        out["sensor_to_command_latency_ms"] = {
            "count": len(lat), "p50": round(_pct(lat, 50), 4), "p99": round(_pct(lat, 99), 4),
            "max": round(max(lat), 4)}
    return out


def read_tcu_timing(path: str | Path) -> dict[str, Any]:
    """The TCU's ``--timing-log`` CSV (see ``tcu_service.service.TimingLog``) as numpy arrays."""
    import numpy as np

    rows: dict[str, list[tuple[int, int, float, str]]] = {}
    with open(path, encoding="utf-8") as fh:
        next(fh)
        for line in fh:
            kind, cycle, aid, t, data = line.rstrip("\n").split(",")
            rows.setdefault(kind, []).append((int(cycle), int(aid), float(t), data))
    out: dict[str, Any] = {}
    for kind in ("deadline", "wake", "stepped"):
        r = rows.get(kind, [])
        out[kind] = np.array([x[2] for x in r])
        out[kind + "_cycle"] = np.array([x[0] for x in r], dtype=int)
    sends = rows.get("send", [])
    out["send_cycle"] = np.array([x[0] for x in sends], dtype=int)
    out["send_id"] = np.array([x[1] for x in sends], dtype=int)
    out["send_t"] = np.array([x[2] for x in sends])
    out["send_data"] = [x[3] for x in sends]
    out["gc"] = [(k, x[0], x[1], x[2]) for k in ("gc_start", "gc_stop") for x in rows.get(k, [])]
    rx = rows.get("rx", [])
    out["rx_cycle"] = np.array([x[0] for x in rx], dtype=int)
    out["rx_id"] = np.array([x[1] for x in rx], dtype=int)
    out["rx_t"] = np.array([x[2] for x in rx])
    return out


def _stats_ms(x: Any) -> dict[str, float] | None:
    import numpy as np

    x = np.asarray(x, dtype=float)
    if not x.size:
        return None
    return {"n": int(x.size), "p50": round(float(np.percentile(x, 50)) * 1e3, 4),
            "p99": round(float(np.percentile(x, 99)) * 1e3, 4), "max": round(float(x.max()) * 1e3, 4),
            "min": round(float(x.min()) * 1e3, 4)}


def tcu_timing_figures(timing: dict[str, Any], frames: Sequence[tuple[float, int, bytes]], *,
                       t_from: float | None = None, t_to: float | None = None) -> dict[str, Any]:
    """Separates the sources of TCU period jitter in one run (all from the same cycles):

    * ``tick_lateness_ms``: timerfd wake-up − deadline (the ticker / scheduler);
    * ``step_ms``: ``node.step`` duration; ``send_offset_ms[msg]``: its ``bus.send()`` return − deadline;
    * ``sender_period_dev_ms[msg]``: |period − 10 ms| from the TCU's own send timestamps;
    * ``kernel_minus_send_ms[msg]``: the logger's kernel receive timestamp − the TCU's send
      timestamp of the same frame (same id and bytes): near 0 means the logger's timestamps are
      the send times and the logger's own scheduling plays no part;
    * ``gc``: collector pauses (count, max) and how many ran inside a cycle (between wake and last send);
    * ``sensor_to_consuming_command_ms[msg]``: from an ESC/TSS frame's bus timestamp to the
      ``TCU_MotorTorqueReq`` of the cycle that used it (the first cycle after the TCU received it):
      the true sensor-to-command latency. Its level is set by the arbitrary phase between the two
      programs' clocks (0…10 ms + the step); ``timing_figures``' "next command" latency is the same
      minus the frames that arrived during a cycle's own step.
    """
    import numpy as np

    def win(t: Any) -> Any:
        m = np.ones(len(t), dtype=bool)
        if t_from is not None:
            m &= t >= t_from
        if t_to is not None:
            m &= t <= t_to
        return m

    out: dict[str, Any] = {}
    dl, wk = timing["deadline"], timing["wake"]
    n = min(dl.size, wk.size)
    dl, wk = dl[:n], wk[:n]
    m = win(dl)
    out["tick_lateness_ms"] = _stats_ms((wk - dl)[m])
    st = timing["stepped"][:n]
    out["step_ms"] = _stats_ms((st - wk)[m])
    deadline_of = dict(zip(timing["deadline_cycle"].tolist(), timing["deadline"].tolist()))
    sid, st_t, sc = timing["send_id"], timing["send_t"], timing["send_cycle"]
    ms = win(st_t)
    # logger frames by (id, data) → kernel timestamps, for matching
    by_key: dict[tuple[int, str], list[float]] = {}
    for t, fid, data in frames:
        if fid in TCU_IDS:
            by_key.setdefault((fid, data.hex()), []).append(t)
    by_key = {k: np.sort(np.asarray(v)) for k, v in by_key.items()}
    out["send_offset_ms"], out["sender_period_dev_ms"], out["kernel_minus_send_ms"] = {}, {}, {}
    unmatched = 0
    for fid, name in TCU_IDS.items():
        sel = np.where((sid == fid) & ms)[0]
        if sel.size < 3:
            continue
        ts = st_t[sel]
        out["send_offset_ms"][name] = _stats_ms([ts[j] - deadline_of.get(int(sc[i]), np.nan)
                                                 for j, i in enumerate(sel)])
        out["sender_period_dev_ms"][name] = _stats_ms(np.abs(np.diff(ts) - TCU_PERIOD_S))
        diffs = []
        for i in sel:
            c = by_key.get((fid, timing["send_data"][i]))
            if c is None:
                unmatched += 1
                continue
            k = int(np.searchsorted(c, st_t[i]))
            near = [c[j] for j in (k - 1, k) if 0 <= j < c.size]
            best = min(near, key=lambda x: abs(x - st_t[i]))
            if abs(best - st_t[i]) < 0.05:  # the same bytes recur every 160 ms (4-bit E2E counter)
                diffs.append(best - st_t[i])
            else:
                unmatched += 1
        out["kernel_minus_send_ms"][name] = _stats_ms(diffs)
    out["sent_frames_not_found_in_logger"] = unmatched
    starts = sorted((x[3], x[2]) for x in timing["gc"] if x[0] == "gc_start")
    stops = sorted(x[3] for x in timing["gc"] if x[0] == "gc_stop")
    pauses = [b - a for (a, _), b in zip(starts, stops)]
    # a pause inside a cycle: between a wake-up and that cycle's last send
    last_send: dict[int, float] = {}
    for c, t in zip(sc.tolist(), st_t.tolist()):
        last_send[c] = t
    wake_of = dict(zip(timing["wake_cycle"].tolist(), timing["wake"].tolist()))
    spans = sorted((wake_of[c], last_send[c]) for c in last_send if c in wake_of)
    span_starts = np.array([a for a, _ in spans])
    inside = 0
    for a, _ in starts:
        j = int(np.searchsorted(span_starts, a, side="right")) - 1
        if j >= 0 and spans[j][0] <= a <= spans[j][1]:
            inside += 1
    # sensor frame → the command computed from it (first MotorTorqueReq of the next cycle)
    cmd_of_cycle: dict[int, float] = {}
    for c, fid, t in zip(sc.tolist(), sid.tolist(), st_t.tolist()):
        if fid == CMD_ID and c not in cmd_of_cycle:
            cmd_of_cycle[c] = t
    cyc_sorted = np.array(sorted(cmd_of_cycle))
    lat: dict[str, Any] = {}
    rc, rid, rt = timing.get("rx_cycle", np.array([])), timing.get("rx_id", np.array([])), timing.get("rx_t", np.array([]))
    mr = win(rt) if rt.size else np.zeros(0, dtype=bool)
    for fid in SENSOR_IDS:
        vals = []
        for c, t in zip(rc[(rid == fid) & mr].tolist(), rt[(rid == fid) & mr].tolist()):
            j = int(np.searchsorted(cyc_sorted, c + 1))  # first cycle after the delivery
            if j < cyc_sorted.size:
                vals.append(cmd_of_cycle[int(cyc_sorted[j])] - t)
        if vals:
            lat[PLANT_IDS[fid]] = _stats_ms(vals)
    out["sensor_to_consuming_command_ms"] = lat
    out["gc"] = {"pauses": len(pauses), "max_ms": round(max(pauses) * 1e3, 4) if pauses else None,
                 "inside_a_cycle": inside}
    return out


def count_ids(frames: Sequence[tuple[float, int, bytes]], ids: Sequence[int]) -> dict[int, int]:
    counts = {i: 0 for i in ids}
    for f in frames:
        if f[1] in counts:
            counts[f[1]] += 1
    return counts


def status_timeline(frames: Sequence[tuple[float, int, bytes]], t_ref: float = 0.0) -> list[dict[str, Any]]:
    """Decoded TCU_Status changes: time (relative to ``t_ref``), ShiftPhase, FaultRxTimeout."""
    import cantools
    from hevcan.dbc import dbc_path

    db = cantools.database.load_file(str(dbc_path()), strict=False)
    msg = db.get_message_by_frame_id(0x130)
    sig = msg.get_signal_by_name("ShiftPhase")
    phase_names = {int(k): str(v) for k, v in (sig.choices or {}).items()}
    out: list[dict[str, Any]] = []
    last = None
    for t, fid, data in frames:
        if fid != 0x130:
            continue
        try:
            v = msg.decode(data, decode_choices=False, scaling=True)
        except Exception:  # noqa: BLE001 - a damaged frame is simply skipped here
            continue
        phase = phase_names.get(int(v["ShiftPhase"]), str(v["ShiftPhase"]))
        key = (phase, int(v["FaultRxTimeout"]), int(v["CurrentGear"]))
        if key != last:
            out.append({"t_s": round(t - t_ref, 4), "phase": key[0], "fault_rx_timeout": key[1],
                        "current_gear": key[2]})
            last = key
    return out


def tcu_sent_frames(stderr_lines: Sequence[str]) -> int | None:
    """Frames the TCU sent, from its final stderr line: its own count (``N frames sent``: every
    frame ``bus.send()`` accepted, safe-state frames included). Older exit lines without it: 5 per
    cycle + 5 safe-state frames (an overestimate: no ``TCU_GearCmd`` while the gears are unknown)."""
    import re

    for line in reversed(stderr_lines):
        m = re.search(r"send errors, (\d+) frames sent", line)
        if m:
            return int(m.group(1))
        m = re.search(r"stopped after (\d+) cycles, (\d+) overruns, (\d+) send errors", line)
        if m:
            cycles, send_errors = int(m.group(1)), int(m.group(3))
            return 5 * (cycles - send_errors) + 5 if send_errors == 0 else None
    return None


def emulator_summary(stdout_lines: Sequence[str]) -> dict[str, Any]:
    """The emulator's one-line KPI summary and the ``key=value`` fields in it."""
    import re

    line = next((ln for ln in reversed(stdout_lines) if "stopped_by=" in ln), None)
    if line is None:
        return {"line": None}
    fields: dict[str, Any] = {"line": line}
    for k, v in re.findall(r"(\w+)=([^\s|\]]+)", line):
        fields.setdefault(k, v)
    return fields


def trace_kpis(trace_path: Path, scenario: str, overrides: Sequence[str], controller: str,
               ff_error: float) -> dict[str, Any] | None:
    from tcu_bench import kpis as K
    from tcu_bench.harness import gears_of, load_scenario

    if not trace_path.exists() or trace_path.stat().st_size == 0:
        return None
    sc = load_scenario(scenario, overrides)
    g0, g1 = gears_of(sc)
    tr = K.read_trace_csv(trace_path)
    k = K.compute_kpis(tr, scenario=sc.name, controller=controller, ff_error=ff_error,
                       inertia_phase_target_s=sc.inertia_phase_time_ms / 1000.0, from_gear=g0, to_gear=g1,
                       sim_time_s=float(tr["time_s"][-1]) if len(tr["time_s"]) else None)
    # emulator-side facts from the trace's extra columns
    for col in ("mcu_fallback", "cas_fallback", "tss_fallback"):
        if col in tr:
            import numpy as np

            x = np.nan_to_num(np.asarray(tr[col], dtype=float))
            k[f"{col}_ms"] = int(np.count_nonzero(x))  # 1 ms rows with the fallback active
    return k


