"""Robustness campaigns: many closed-loop shifts drawn over an operating envelope, run on Dask.

``spec`` (TOML spec → :class:`~.spec.CampaignSpec`), ``draw`` (deterministic cases), ``run``
(one case in memory; batches on a ``distributed`` cluster), ``store`` (results.parquet/.csv),
``report`` (summary.json, report.html) and ``command`` (``tcu-bench campaign``). The format is
described in docs/CAMPAIGNS.md.
"""

from .spec import CampaignSpec, SpecError, load_spec, parse_spec

__all__ = ["CampaignSpec", "SpecError", "load_spec", "parse_spec"]
