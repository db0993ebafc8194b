"""Campaigns: many flights from one SPEC, on a local process pool or a Ray cluster.

:func:`run_campaign` (``decm-mj sweep``) expands a TOML SPEC
(:mod:`~decm_mj.experiments.campaign.spec`), flies every flight not finished yet
(content-addressed, :mod:`~decm_mj.experiments.campaign.flights`) on an executor
(:mod:`~decm_mj.experiments.campaign.executors`), and writes the results table
(:mod:`~decm_mj.experiments.campaign.table`) and a report
(:mod:`~decm_mj.experiments.campaign.report`). The user's guide: docs/campaigns.md.
"""

from decm_mj.experiments.campaign.engine import CampaignInterrupted, run_campaign
from decm_mj.experiments.campaign.spec import DEFAULT_MAX_RUNS, Campaign, SpecError, expand

__all__ = ["DEFAULT_MAX_RUNS", "Campaign", "CampaignInterrupted", "SpecError", "expand",
           "run_campaign"]
