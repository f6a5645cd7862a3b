"""Robustness campaigns: many closed-loop shifts drawn over an operating envelope, run on Dask.

``spec`` (TOML spec → :class:`~.spec.CampaignSpec`), ``draw`` (deterministic cases), ``run``
(one case in memory; batches on a ``distributed`` cluster), ``store`` (results.parquet/.csv),
``report`` (summary.json, report.html) and ``command`` (``tcu-bench campaign``). The format is
described in docs/CAMPAIGNS.md.

Public names are imported on first use (PEP 562), so registering the command with the console's
parser does not load the spec parser.
"""

from __future__ import annotations

from hevcan.lazy import lazy_exports

_EXPORTS: dict[str, str] = {name: "tcu_bench.campaign.spec"
                            for name in ("CampaignSpec", "SpecError", "load_spec", "parse_spec")}

__all__ = ["CampaignSpec", "SpecError", "load_spec", "parse_spec"]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
