"""Machine-checked proofs behind ``sdab prove`` (installed as ``sdab_verify.proofs``).

* :mod:`.engine` -- obligations, verdicts, how the two provers' results combine.
* :mod:`.sym` / :mod:`.zsolve` -- the sympy and the z3 decider.
* :mod:`.sigmas` -- σ_lin, σ_pwl, σ_hyp assembled from ``sdab_verify.rescale``'s formula functions.
* :mod:`.rescalers` -- obligations O1-O7 and the code links C1 (symbolic) and C2 (:mod:`.numeric`).
* :mod:`.paper` / :mod:`.audit` -- the paper's printed formulas and their audit.
* :mod:`.rss` -- the RSS safe distance, its reduction to the braking criterion (4), R1-R5.

Import it lazily: the deciders import sympy and z3 at module top (``proofs.rss``'s formula
functions do not).
"""
