"""Offline design of the TCU's controllers (python-control, SciPy, matplotlib).

Everything the runtime used to compute at start-up lives here: the H∞ loop-shaping synthesis
(:mod:`tcu_design.ncfsyn`, :mod:`tcu_design.design`), the control-oriented model
(:mod:`tcu_design.model`), the observer pole placement (:mod:`tcu_design.observer`), the PD tuning
rule (:mod:`tcu_design.pd`), the robustness corners and the report (:mod:`tcu_design.report`), and
the linear closed-loop check (:mod:`tcu_design.linear_sim`). :mod:`tcu_design.designfiles` writes
the per-upshift design files that :mod:`tcu_service.control.designfile` loads; ``tcu-service design
--all`` regenerates them. This package may import ``tcu_service`` (calibration, runtime types);
``tcu_service`` never imports it.
"""
