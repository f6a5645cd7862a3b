"""The inertia-phase loop-shaping design report of ``tcu-service design`` (docs/DESIGN.md §6.4).

Usage::

    tcu-service design [--shift 1-2|2-3|3-4|4-5|5-6] [--json FILE] [--plot FILE]
    python -m tcu_design.report [same options]

Prints a short summary (γ_min, γ, ε, worst-corner spectral radius, crossover per loop); ``--json``
writes ``design.json`` (``Ts``, ``gamma_min``, ``gamma``, ``epsilon_max``, ``plant``/``W1``/``Ks``/
``controller`` as ``{A, B, C, D}`` nested lists, ``feedback``, the 81-corner stability report and the
crossovers); ``--plot`` writes singular values of ``G``, ``G_s`` and the loop gain ``G K`` and the
closed-loop step responses of both channels (matplotlib, Agg). Exit codes: :mod:`hevcan.cliutil`.

:func:`report` takes plain arguments; the ``design`` command of ``tcu-service``
(:mod:`tcu_service.subparsers.design`) checks the output paths first and calls it; :func:`main` is
a standalone entry point.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import control
import numpy as np

from hevcan.cliutil import UsageError, run_main
from tcu_design.design import InertiaDesign, crossover_frequencies, design_inertia_controller
from tcu_service.calibration import NOMINAL, Calibration
from tcu_service.subparsers.design import add_arguments, config_from_args

__all__ = ["design_to_json", "main", "report"]


def _ss_dict(sys_: control.StateSpace) -> dict[str, Any]:
    return {k: np.atleast_2d(np.asarray(getattr(sys_, k), dtype=float)).tolist() for k in ("A", "B", "C", "D")}


def design_to_json(design: InertiaDesign) -> dict[str, Any]:
    """The docs/DESIGN.md §6.4 ``design.json`` object for a design."""
    cross = crossover_frequencies(design)
    worst = design.worst_corner
    return {
        "shift": f"{design.from_gear}-{design.to_gear}",
        "Ts": design.ts_s,
        "gamma_min": design.gamma_min,
        "gamma": design.gamma,
        "epsilon_max": design.epsilon_max,
        "plant": _ss_dict(design.plant),
        "plant_description": "sampled (ZOH) design plant incl. one sample of input delay; "
                             "inputs (T_in, T_c2) N·m, outputs (slip_rad_s, T_o N·m)",
        "W1": _ss_dict(design.W1),
        "Ks": _ss_dict(design.Ks),
        "Ks_feedback": "positive",
        "controller": _ss_dict(design.K),
        "feedback": design.feedback,
        "feedback_description": "u = K (r - y); y = (slip, T_o), u = (T_in, T_c2); K = -W1 Ks",
        "nominal_spectral_radius": design.nominal_spectral_radius,
        "stability": {
            "perturbation": "±30 % on J_in, J_t, J_v, k_o (factors 0.7, 1.0, 1.3)",
            "corners": [
                {"J_in": c.j_in, "J_t": c.j_t, "J_v": c.j_v, "k_o": c.k_o,
                 "spectral_radius": c.spectral_radius, "stable": c.stable}
                for c in design.corners
            ],
            "n_corners": len(design.corners),
            "all_stable": all(c.stable for c in design.corners),
            "worst_spectral_radius": worst.spectral_radius,
            "worst_corner": {"J_in": worst.j_in, "J_t": worst.j_t, "J_v": worst.j_v, "k_o": worst.k_o},
        },
        "crossovers_rad_s": cross,
    }


def _plot(design: InertiaDesign, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tcu_design.model import control_model

    ts = design.ts_s
    w = np.logspace(-1, np.log10(np.pi / ts * 0.999), 600)

    def sv(sys_, dt):
        out = []
        for x in w:
            s = np.exp(1j * x * dt) if dt else 1j * x
            M = np.atleast_2d(sys_(s))
            out.append(np.linalg.svd(M, compute_uv=False))
        return 20 * np.log10(np.array(out))

    Gc = control_model(design.params).G
    Gn = control.ss(Gc.A, Gc.B, np.diag([1.0 / 134.0, 1.0 / 1000.0]) @ Gc.C, 0 * Gc.D)
    fig, axs = plt.subplots(2, 2, figsize=(12, 8))
    ax = axs[0, 0]
    ax.semilogx(w, sv(Gn, None), "k:", label="G (outputs /134 rad/s, /1000 N·m)")
    ax.semilogx(w, sv(design.shaped_plant, ts), "b--", label="G_s = G W1")
    ax.semilogx(w, sv(design.plant * design.K, ts), "r-", label="loop gain G K")
    ax.axhline(0, color="gray", lw=0.5)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), fontsize=8)
    ax.set_xlabel("ω (rad/s)")
    ax.set_ylabel("singular values (dB)")
    ax.set_title(f"{design.from_gear}→{design.to_gear}: γ_min={design.gamma_min:.3f}, γ={design.gamma:.3f}, "
                 f"ε={design.epsilon_max:.3f}")
    ax = axs[0, 1]
    rho = [c.spectral_radius for c in design.corners]
    ax.plot(range(len(rho)), rho, "o", ms=3)
    ax.axhline(1.0, color="r")
    ax.set_xlabel("corner #")
    ax.set_ylabel("closed-loop spectral radius")
    ax.set_title(f"81 corners ±30 % J_in, J_t, J_v, k_o (worst {max(rho):.4f})")
    T = control.feedback(design.plant * design.K, np.eye(2))
    t = np.arange(0, 1.0, ts)
    resp = control.step_response(T, T=t)
    y = np.asarray(resp.outputs)
    names = ["slip ω_s", "output torque T_o"]
    for j in range(2):
        ax = axs[1, j]
        for i in range(2):
            ax.step(t, y[i, j, :], where="post", label=f"{names[i]}")
        ax.set_title(f"closed-loop step in the {names[j]} reference")
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=8)
        ax.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(shift: tuple[int, int] = (1, 2), json_file: str | None = None, plot_file: str | None = None,
           ts_s: float = 0.01, cal: Calibration = NOMINAL) -> int:
    """Print the design summary of one upshift, optionally write ``design.json`` and the plot.

    Returns
    -------
    int
        Exit code: 0, or 2 for a shift or sample time the design rejects.
    """
    from_gear, to_gear = shift
    try:
        design = design_inertia_controller(cal, from_gear, to_gear, float(ts_s))
    except ValueError as exc:
        raise UsageError(f"design {from_gear}-{to_gear} failed: {exc}") from None
    data = design_to_json(design)
    st = data["stability"]
    cr = data["crossovers_rad_s"]
    print(f"inertia-phase design {from_gear}->{to_gear}, Ts = {design.ts_s * 1e3:.0f} ms (1 sample CAN delay)")
    print(f"  gamma_min = {design.gamma_min:.4f}   gamma = {design.gamma:.4f}   epsilon_max = {design.epsilon_max:.4f}")
    print(f"  nominal closed-loop spectral radius = {design.nominal_spectral_radius:.4f}")
    print(f"  {st['n_corners']} corners (±30 % J_in, J_t, J_v, k_o): "
          f"{'all stable' if st['all_stable'] else 'UNSTABLE corners!'}, worst spectral radius = "
          f"{st['worst_spectral_radius']:.4f}")
    print(f"  crossover: slip/motor loop {cr['slip']:.1f} rad/s, torque/clutch loop {cr['torque']:.1f} rad/s")
    print(f"  controller: {design.K.nstates} states, feedback '{design.feedback}' (u = K (r - y))")
    try:
        if json_file:
            with open(json_file, "w", encoding="utf-8") as fh:
                json.dump(data, fh, indent=1)
            print(f"  wrote {json_file}")
        if plot_file:
            _plot(design, plot_file)
            print(f"  wrote {plot_file}")
    except OSError as exc:
        raise UsageError(f"cannot write the design report: {exc.strerror or exc}; choose another path") from None
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point: ``python -m tcu_design.report [options]``."""
    parser = argparse.ArgumentParser(prog="tcu-service design", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 on --help
        return int(exc.code or 0)

    def _run(_argv: object) -> int:
        cfg = config_from_args(args)
        return report((cfg.from_gear, cfg.to_gear), cfg.json_file, cfg.plot_file, cfg.ts_s)

    return run_main("tcu-service design", _run, argv)


if __name__ == "__main__":
    raise SystemExit(main())
