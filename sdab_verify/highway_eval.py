"""Compatibility shim: ``sdab highway-report`` moved to :mod:`sdab_verify.reproduction.highway_eval`.

``from sdab_verify import highway_eval`` keeps working (replay hints in stored crash cases use
``sdab_verify.highway_eval.replay_case``): every public name of the highway reproduction modules is
re-exported here.
"""

from sdab_verify.reproduction.highway_agents import *  # noqa: F403
from sdab_verify.reproduction.highway_cases import *  # noqa: F403
from sdab_verify.reproduction.highway_diagnose import *  # noqa: F403
from sdab_verify.reproduction.highway_eval import *  # noqa: F403
from sdab_verify.reproduction.highway_eval import add_arguments, run_cli  # noqa: F401
from sdab_verify.reproduction.highway_report import *  # noqa: F403
