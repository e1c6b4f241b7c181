"""sdab-verify: hard state-dependent action bounds for deep RL, proved, checked, enforced, certified.

Public surface (kept small):

* :mod:`sdab_verify.rescale` -- σ_lin, σ_pwl, σ_hyp, clip; inverse by involution swap.
* :mod:`sdab_verify.spec` -- bound specs: ``load(name_or_path)`` -> spec with ``bounds(obs)``.
* :mod:`sdab_verify.check` -- ``sdab check``: prove or refute a spec's obligations for all states.
* :mod:`sdab_verify.wrappers` -- the enforcement wrapper and the independent monitor.
* :mod:`sdab_verify.strategies` -- hypothesis strategies for users' own tests.
"""

__version__ = "0.1.0"

import sdab_verify.envs  # noqa: E402,F401 -- registers "sdab/Highway-v0" (imports neither highway-env nor the env)
