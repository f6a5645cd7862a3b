"""Figures of the bench (matplotlib, Agg backend, no display needed).

- :func:`plot_shift` → ``shift.png``: the paper's Fig. 4 panels (a) clutch actuator positions
  (command and actual), (b) torques (engine, motor, clutch 1, clutch 2), (c) angular speeds
  (engine, input shafts), (d) on-coming clutch slip with its reference, (e) output-shaft torque
  (plant truth) with reference and observer estimate, (f) vehicle jerk (10 Hz low-pass), and the
  paper's Figs 8–9 split: (g) on-coming clutch and (h) motor torque commands into feed-forward and
  feedback (inertia phase).
- :func:`plot_compare` → ``compare.png``: the paper's Figs 6–9 on one page, H∞ (left) and PD
  (right), feed-forward error 0 (solid) and 0.3 (dashed): torques, slip, output torque and the
  clutch-2 torque command ``T_c2,d``.

Traces are column mappings as produced by the harness or :func:`tcu_bench.kpis.read_trace_csv`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import kpis as K  # noqa: E402

# deterministic PNG metadata (no matplotlib version / date churn)
_PNG_META = {"Software": None}
# legend corner per panel of plot_shift (a)…(f), where the traces of a power-on upshift leave room
_SHIFT_LEGEND_LOC = ("center left", "lower left", "lower right", "upper right", "lower left", "lower left",
                     "upper right", "lower left")
_SHIFT_MARGINS = {"left": 0.07, "right": 0.985, "bottom": 0.055, "top": 0.93, "wspace": 0.2, "hspace": 0.18}


def _arr(trace: Mapping[str, Any], name: str) -> np.ndarray | None:
    if name not in trace:
        return None
    return np.asarray(trace[name], dtype=float)


def _window(trace: Mapping[str, Any], kpis: Mapping[str, Any] | None) -> tuple[float, float]:
    t = np.asarray(trace["time_s"], dtype=float)
    lo, hi = float(t[0]), float(t[-1])
    if kpis:
        ts = kpis.get("t_shift_start_s")
        tl = kpis.get("t_lockup_s")
        if ts is not None:
            lo = max(lo, ts - 0.3)
        if tl is not None:
            hi = min(hi, tl + 1.2)
    return lo, hi


def _on_coming(kpis: Mapping[str, Any] | None, trace: Mapping[str, Any]) -> int:
    to_gear = (kpis or {}).get("to_gear")
    if to_gear is None and "gear" in trace:
        to_gear = int(np.asarray(trace["gear"], dtype=float)[-1])
    return K.shaft_of_gear(int(to_gear)) if to_gear else 2


PHASE_LINE = dict(color="0.55", lw=0.8, ls=":", zorder=0)


def _phase_marks(ax, trace: Mapping[str, Any], names: bool = False) -> None:
    """Dotted vertical line at every ``shift_phase`` change (labelled "phase change" once, for the
    legend); with ``names`` the new phase's name is written at the top of the axes."""
    phases = [str(p) for p in trace["shift_phase"]]
    t = np.asarray(trace["time_s"], dtype=float)
    label = "shift-phase change"
    for i in range(1, len(phases)):
        if phases[i] != phases[i - 1]:
            ax.axvline(t[i], label=label, **PHASE_LINE)
            label = "_nolegend_"
            if names:
                ax.text(t[i], 1.0, " " + phases[i], transform=ax.get_xaxis_transform(), rotation=90,
                        va="top", ha="left", fontsize=6, color="0.35")


def _kpi_text(kpis: Mapping[str, Any]) -> str:
    """KPIs for a title, each with the precision it deserves (``energy 4.37 kJ``)."""
    def num(key: str, fmt: str, scale: float = 1.0) -> str:
        v = kpis.get(key)
        return "—" if v is None else format(float(v) * scale, fmt)

    return (f"inertia phase {num('inertia_phase_s', '.3f')} s, peak jerk {num('peak_jerk_m_s3', '.1f')} m/s³, "
            f"friction energy {num('friction_energy_j', '.2f', 1e-3)} kJ")


def _fmt(v) -> str:
    return "—" if v is None else f"{v:.3g}"


def _title(ax, text: str) -> None:
    """Panel title at the top edge of the axes (``y=1``, matplotlib's default place). Giving ``y``
    turns off matplotlib's automatic title placement, which measures every tick label of the axes
    at each draw to move a title clear of top-edge decorations; these panels have none (the same
    pixels either way), and the search costs about 5 % of the shift figure's time."""
    ax.set_title(text, y=1.0)


def _plot(ax, t, y, *args, **kw):
    if y is not None:
        ax.plot(t, y, *args, **kw)


def plot_shift(trace: Mapping[str, Any], kpis: Mapping[str, Any] | None, path: str | Path, title: str = "") -> None:
    """Write the shift figure to ``path``: the paper's Fig. 4 panels (a)–(f) and the FF / FB split of
    the on-coming clutch and motor commands (g)–(h), as in the paper's Figs 8–9."""
    t = np.asarray(trace["time_s"], dtype=float)
    lo, hi = _window(trace, kpis)
    m = (t >= lo) & (t <= hi)
    tm = t[m]

    def g(name):
        a = _arr(trace, name)
        return None if a is None else a[m]

    on = _on_coming(kpis, trace)
    fig, axes = plt.subplots(4, 2, figsize=(12, 13), sharex=True)
    (a, b), (c, d), (e, f), (gc, gm) = axes

    _plot(a, tm, g("clutch1_position_mm"), "C0-", label="clutch 1")
    _plot(a, tm, g("clutch1_position_cmd_mm"), "C0--", lw=0.9, label="clutch 1 cmd")
    _plot(a, tm, g("clutch2_position_mm"), "C1-", label="clutch 2")
    _plot(a, tm, g("clutch2_position_cmd_mm"), "C1--", lw=0.9, label="clutch 2 cmd")
    a.set_ylabel("position [mm]")
    _title(a, "(a) clutch actuator positions")

    _plot(b, tm, g("engine_torque_nm"), "C3-", label="engine")
    _plot(b, tm, g("motor_torque_nm"), "C2-", label="motor")
    _plot(b, tm, g("motor_torque_cmd_nm"), "C2--", lw=0.8, label="motor cmd")
    _plot(b, tm, g("clutch1_torque_nm"), "C0-", label="clutch 1")
    _plot(b, tm, g("clutch2_torque_nm"), "C1-", label="clutch 2")
    b.set_ylabel("torque [N·m]")
    _title(b, "(b) torques")

    _plot(c, tm, g("engine_speed_rad_s"), "C3-", label="engine")
    _plot(c, tm, g("input_shaft1_speed_rad_s"), "C0-", label="input shaft 1")
    _plot(c, tm, g("input_shaft2_speed_rad_s"), "C1-", label="input shaft 2")
    c.set_ylabel("speed [rad/s]")
    _title(c, "(c) angular speeds")

    _plot(d, tm, g(f"slip{on}_rad_s"), "C1-", label=f"slip clutch {on}")
    _plot(d, tm, g("slip_ref_rad_s"), "k--", lw=1.0, label="reference")
    d.set_ylabel("slip [rad/s]")
    _title(d, "(d) on-coming clutch slip")

    _plot(e, tm, g("output_torque_nm"), "C0-", label="actual (plant)")
    _plot(e, tm, g("output_torque_ref_nm"), "k--", lw=1.0, label="reference")
    _plot(e, tm, g("output_torque_est_nm"), "C2-.", lw=0.9, label="observer")
    e.set_ylabel("torque [N·m]")
    _title(e, "(e) output-shaft torque")

    accel = _arr(trace, "vehicle_accel_m_s2")
    if accel is not None and len(t) > 16:
        f.plot(tm, K.jerk(t, accel)[m], "C4-", label="jerk (10 Hz LP)")
        f.axhline(5.0, color="r", lw=0.6, ls="--")
        f.axhline(-5.0, color="r", lw=0.6, ls="--", label="±5 m/s³")
    f.set_ylabel("jerk [m/s³]")
    _title(f, "(f) vehicle jerk")

    # the paper's Figs 8–9: how much of each command is feed-forward and how much feedback
    _plot(gc, tm, g("clutch_on_torque_cmd_nm"), "k-", lw=1.0, label="command")
    _plot(gc, tm, g("clutch_on_torque_ff_nm"), "C0--", label="feed-forward")
    _plot(gc, tm, g("clutch_on_torque_fb_nm"), "C3-", label="feedback")
    gc.set_ylabel("torque [N·m]")
    _title(gc, "(g) on-coming clutch torque command: FF / FB")
    _plot(gm, tm, g("motor_torque_cmd_nm"), "k-", lw=1.0, label="command")
    _plot(gm, tm, g("motor_torque_ff_nm"), "C0--", label="feed-forward")
    _plot(gm, tm, g("motor_torque_fb_nm"), "C3-", label="feedback")
    gm.set_ylabel("torque [N·m]")
    _title(gm, "(h) motor torque command: FF / FB")

    # fixed legend corners and margins: loc="best" and tight_layout cost more than the rest of the
    # figure (both search over every drawn point / text extent)
    window = {"time_s": tm, "shift_phase": np.asarray(trace["shift_phase"], dtype=object)[m]}
    for i, (ax, loc) in enumerate(zip(axes.flat, _SHIFT_LEGEND_LOC)):
        _phase_marks(ax, window, names=i < 2)
        ax.grid(True, lw=0.3)
        if ax.get_legend_handles_labels()[0]:  # (g)/(h) are empty for traces without the FF/FB split
            ax.legend(fontsize=7, loc=loc)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if kpis:
        info = _kpi_text(kpis)
        title = f"{title}\n{info}" if title else info
    if title:
        fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(**_SHIFT_MARGINS)
    fig.savefig(path, dpi=100, metadata=_PNG_META)
    plt.close(fig)


RunKey = tuple[str, float]  # (controller, ff_error)


def plot_compare(
    runs: Mapping[RunKey, tuple[Mapping[str, Any], Mapping[str, Any]]],
    path: str | Path,
    title: str = "",
    controllers: Sequence[str] = ("hinf", "pd"),
    ff_errors: Sequence[float] = (0.0, 0.3),
) -> None:
    """``runs[(controller, ff_error)] = (trace, kpis)`` → four rows × two columns figure."""
    fig, axes = plt.subplots(4, len(controllers), figsize=(12, 12), sharex=True, squeeze=False)
    names = {"hinf": "H∞ loop shaping", "pd": "decentralised PD"}
    styles = {ff_errors[0]: "-", ff_errors[-1]: "--"} if ff_errors else {}
    lo_all, hi_all = None, None
    for col, ctrl in enumerate(controllers):
        ax_tq, ax_slip, ax_to, ax_c2 = axes[:, col]
        for ff in ff_errors:
            if (ctrl, ff) not in runs:
                continue
            trace, kp = runs[(ctrl, ff)]
            t_all = np.asarray(trace["time_s"], dtype=float)
            lo, hi = _window(trace, kp)
            lo_all = lo if lo_all is None else min(lo_all, lo)
            hi_all = hi if hi_all is None else max(hi_all, hi)
            m = (t_all >= lo) & (t_all <= hi)
            t = t_all[m]

            def g(name, _trace=trace, _m=m):
                a = _arr(_trace, name)
                return None if a is None else a[_m]

            ls = styles.get(ff, ":")
            lab = f"ff err {ff:g}"
            on = _on_coming(kp, trace)
            _plot(ax_tq, t, g("engine_torque_nm"), "C3" + ls, lw=0.9, label=f"engine, {lab}")
            _plot(ax_tq, t, g("motor_torque_nm"), "C2" + ls, lw=0.9, label=f"motor, {lab}")
            _plot(ax_tq, t, g(f"clutch{on}_torque_nm"), "C1" + ls, lw=0.9, label=f"clutch {on}, {lab}")
            _plot(ax_slip, t, g(f"slip{on}_rad_s"), "C1" + ls, label=f"slip, {lab}")
            _plot(ax_slip, t, g("slip_ref_rad_s"), "k" + ls, lw=0.7, label=f"ref, {lab}")
            _plot(ax_to, t, g("output_torque_nm"), "C0" + ls, label=f"actual, {lab}")
            _plot(ax_to, t, g("output_torque_ref_nm"), "k" + ls, lw=0.7, label=f"ref, {lab}")
            _plot(ax_c2, t, g(f"clutch{on}_torque_cmd_nm"), "C1" + ls, label=f"T_c{on},d, {lab}")
            if kp:
                rms2 = kp.get("torque_rms_error_second_half_pct")
                ax_to.text(
                    0.99, 0.95 - 0.08 * list(ff_errors).index(ff),
                    f"{lab}: inertia {kp.get('inertia_phase_s')} s, T_o RMS err {_fmt(kp.get('torque_rms_error_nm'))} N·m"
                    f" (2nd half {_fmt(rms2)} %)",
                    transform=ax_to.transAxes, fontsize=7, ha="right", va="top",
                )
        _title(ax_tq, f"{names.get(ctrl, ctrl)}: (a) torques")
        _title(ax_slip, "(b) on-coming clutch slip")
        _title(ax_to, "(c) output-shaft torque")
        _title(ax_c2, "(d) on-coming clutch torque command")
        ax_tq.set_ylabel("N·m")
        ax_slip.set_ylabel("rad/s")
        ax_to.set_ylabel("N·m")
        ax_c2.set_ylabel("N·m")
        ax_c2.set_xlabel("time [s]")
    for ax in axes.flat:
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=6, loc="lower left")
        if lo_all is not None:
            ax.set_xlim(lo_all, hi_all)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata=_PNG_META)
    plt.close(fig)
