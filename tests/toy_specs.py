"""Small specs on a toy env for the checker's tests, and what runs at a state (one definition)."""

from __future__ import annotations

import numpy as np
import sympy as sp

from sdab_verify.check.obligations import _obligations, _violated
from sdab_verify.spec import Spec

x, y = sp.symbols("x y", real=True)


def toy_spec(lower, upper, low=(-1,), high=(1,), act=(-1, 1), obs=(x,), name="toy", **fields) -> Spec:
    """A spec of ``Toy-v0`` (no env): one action interval per entry of ``lower`` / ``upper``."""
    dims = len(lower)
    return Spec(
        name=name,
        env_id="Toy-v0",
        obs=list(obs),
        obs_low=list(low),
        obs_high=list(high),
        act_low=[act[0]] * dims,
        act_high=[act[1]] * dims,
        lower=lower,
        upper=upper,
        **fields,
    )


def runs_violated(spec: Spec, name: str, state, dtype_part: bool = True) -> bool:
    """Does what runs (the compiled evaluator) violate obligation ``name`` at ``state``? With
    ``dtype_part``, ``non-empty`` also asks for a number of the action dtype in the interval."""
    X = np.atleast_2d(np.asarray(state, dtype=np.float64))
    lo, hi = spec.evaluate_unguarded(X)
    ob = next(o for o in _obligations(spec, None) if o.name == name)
    return bool(_violated(ob, spec, lo, hi, spec.anchor_unguarded(X), X if dtype_part else None)[0])
