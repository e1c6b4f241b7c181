"""``sdab campaign CONFIG.toml``: grids of training runs on Ray, then the audits and the reports.

This subpackage owns the campaign file format (:mod:`.config`), the tasks it hands out
(:mod:`.tasks`: one training run, one audit), the driver (:mod:`.run`: plan from the files on disk,
submit to Ray or run in-process, progress, summary) and the command line (:mod:`.cli`). Training
itself is :mod:`sdab_verify.train`, auditing :mod:`sdab_verify.audit`, reports
:mod:`sdab_verify.report`; scheduling is Ray's. Reference: ``docs/campaign.md``.
"""

from sdab_verify.campaign.config import Campaign, RunPlan, load_campaign
from sdab_verify.campaign.run import CampaignResult, connect_ray, run_campaign

__all__ = ["Campaign", "CampaignResult", "RunPlan", "connect_ray", "load_campaign", "run_campaign"]
