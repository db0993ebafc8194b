"""Campaigns: many flights from one SPEC, on a local process pool or a Ray cluster.

:func:`run_campaign` (``decm-mj sweep``, :mod:`~decm_mj.experiments.campaign.sweep`) expands
a TOML SPEC (:mod:`~decm_mj.experiments.campaign.spec`), flies it through the store's one
driver (:mod:`decm_mj.experiments.store`: content-addressed flights, resume, executors, the
results table) and writes a report (:mod:`~decm_mj.experiments.campaign.readme`). The
user's guide: docs/campaigns.md.
"""

from __future__ import annotations

import importlib

# lazy, so that importing one submodule loads only that one
_NAMES = {"CampaignInterrupted": "sweep", "run_campaign": "sweep", "DEFAULT_MAX_RUNS": "spec",
          "Campaign": "spec", "SpecError": "spec", "expand": "spec"}


def __getattr__(name: str):
    if name in _NAMES:
        module = importlib.import_module(f"decm_mj.experiments.campaign.{_NAMES[name]}")
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["DEFAULT_MAX_RUNS", "Campaign", "CampaignInterrupted", "SpecError", "expand",
           "run_campaign"]
