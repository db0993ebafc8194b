"""Campaigns: many flights from one SPEC, on a local process pool or a Ray cluster.

:func:`run_campaign` (``decm-mj sweep``) expands a TOML SPEC
(:mod:`~decm_mj.experiments.campaign.spec`), flies every flight not finished yet
(content-addressed, :mod:`~decm_mj.experiments.campaign.flights`) on an executor
(:mod:`~decm_mj.experiments.campaign.executors`), and writes the results table
(:mod:`~decm_mj.experiments.campaign.table`) and a report
(:mod:`~decm_mj.experiments.campaign.report`). The user's guide: docs/campaigns.md.
"""

from __future__ import annotations

import importlib

# lazy, so that importing one submodule (a worker imports ``flights``) loads only that one
_NAMES = {"CampaignInterrupted": "engine", "run_campaign": "engine", "DEFAULT_MAX_RUNS": "spec",
          "Campaign": "spec", "SpecError": "spec", "expand": "spec"}


def __getattr__(name: str):
    if name in _NAMES:
        module = importlib.import_module(f"decm_mj.experiments.campaign.{_NAMES[name]}")
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["DEFAULT_MAX_RUNS", "Campaign", "CampaignInterrupted", "SpecError", "expand",
           "run_campaign"]
