"""Compatibility shim: ``sdab report`` moved to :mod:`sdab_verify.reproduction.report`.

``from sdab_verify import report`` keeps working: every public name of the reproduction report
modules is re-exported here.
"""

from sdab_verify.reproduction.lunar import *  # noqa: F403
from sdab_verify.reproduction.pendulum import *  # noqa: F403
from sdab_verify.reproduction.report import *  # noqa: F403
from sdab_verify.reproduction.report import add_arguments, run_cli  # noqa: F401
from sdab_verify.reproduction.rescaler_figures import *  # noqa: F403
from sdab_verify.reproduction.runs import *  # noqa: F403
