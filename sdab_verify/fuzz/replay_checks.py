"""The fields of a saved counterexample case (``sdab certify --replay``), checked before it runs.

A case file is input: every field must be one the fuzzer writes, else it is bad input (exit 2) --
never a traceback, never a replay of something else (an env the spec does not name), never an
allocation sized by the file (a policy's layers), and never "still fails" / "no longer fails" read
from a malformed case. :func:`sdab_verify.fuzz.harness.replay_case_data` calls
:func:`require_replayable` on the parsed case.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any

from sdab_verify.errors import SdabError
from sdab_verify.fuzz.cases import StateCase
from sdab_verify.spec import Spec

__all__ = ["MAX_REPLAY_HORIZON", "MLP_MAX_LAYERS", "MLP_MAX_WIDTH", "require_replayable"]


#: the most vector-env steps a replayed case may ask for (a fuzzed case has the config's horizon: hundreds)
MAX_REPLAY_HORIZON = 1_000_000


def require_replayable(case: Any) -> None:
    """A case file is input: every field must be one the fuzzer writes, else it is bad input (exit 2)
    -- never a traceback, never a replay of something else (an env the spec does not name), and
    never "still fails" / "no longer fails" read from a malformed case.

    :raises SdabError: the first field that is not replayable.
    """
    from sdab_verify.cli import is_seed
    from sdab_verify.fuzz.families import FAMILIES, PARAMETER_RANGES
    from sdab_verify.spec import load
    from sdab_verify.vocab import RESCALERS

    def bad(field: str, value: Any, want: str) -> SdabError:
        return SdabError(f"not a replayable sdab certify case: {field} = {str(value)[:80]!r}, expected {want}")

    if case.rescale not in RESCALERS:
        raise bad("rescale", case.rescale, " | ".join(RESCALERS))
    if case.anchor_fallback not in (None, "clip"):
        raise bad("anchor_fallback", case.anchor_fallback, 'null or "clip"')
    if case.reference_every < 0:
        raise bad("reference_every", case.reference_every, "an integer >= 0")
    spec = load(case.spec)
    if isinstance(case, StateCase):
        return _require_replayable_states(case, spec, bad)
    if case.horizon > MAX_REPLAY_HORIZON:  # <= 0 runs nothing: "no evidence either way", said by the caller
        raise bad("horizon", case.horizon, f"an integer of at most {MAX_REPLAY_HORIZON}")
    _require_replayable_policy(case.policy.kind, case.policy.params, spec, bad, acts=case.horizon > 0)
    for i, env in enumerate(case.envs):
        where = f"envs[{i}]"
        if env.env_id != spec.env_id:
            raise bad(f"{where}.env_id", env.env_id, f"the spec's environment {spec.env_id!r}")
        if not is_seed(env.seed):
            raise bad(f"{where}.seed", env.seed, "an integer in [0, 2**32 - 1]")
        ranges = PARAMETER_RANGES.get(env.env_id, {})
        for name, value in env.params.items():
            lo, hi, _ = ranges.get(name, (math.nan, math.nan, 0.0))
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and lo <= value <= hi):
                raise bad(f"{where}.params.{name}", value, f"a number in the fuzzer's range [{lo}, {hi}]")
        family = FAMILIES.get(env.env_id)
        if env.state is not None:
            keys = tuple(family.state_keys) if family else ()
            finite = all(_number(v) and math.isfinite(v) for v in env.state.values())
            if sorted(env.state) != sorted(keys) or not finite:
                raise bad(f"{where}.state", env.state, f"finite numbers for {', '.join(keys) or 'no state'}")


#: the most hidden layers / units of a fuzzed MLP (what sdab_verify.strategies.mlp_policies draws)
MLP_MAX_LAYERS, MLP_MAX_WIDTH = 3, 64


#: per policy kind, the fields its replay reads besides its actions / sizes (checked below): every
#: one the fuzzer writes is required, with one of the values it writes (an unknown activation or
#: head replayed as relu / a raw head; a missing dtype raised KeyError at the first step, read as
#: "still fails")
_POLICY_FIELDS: dict[str, tuple[str, ...]] = {
    "constant": ("dtype",),
    "cycle": ("dtype",),
    "random-extremes": ("seed", "act_dim", "dtype", "valid_only"),
    "mlp": ("seed", "act_dim", "dtype", "activation", "head"),
    "truncated-normal": ("seed", "dtype"),
    "agent": ("path",),
}

#: the values each of those fields may hold (what sdab_verify.strategies draws), and how to say so
_FIELD_VALUES: dict[str, tuple[Callable[[Any, Spec], bool], Callable[[Spec], str]]] = {
    "dtype": (lambda v, _s: v in ("float32", "float64"), lambda _s: "float32 | float64"),
    "activation": (lambda v, _s: v in ("tanh", "relu"), lambda _s: "tanh | relu"),
    "head": (lambda v, _s: v in ("tanh", "clip", "sin", "raw"), lambda _s: "tanh | clip | sin | raw"),
    "valid_only": (lambda v, _s: type(v) is bool, lambda _s: "true | false"),
    "act_dim": (lambda v, s: type(v) is int and v == s.act_dim, lambda s: f"the spec's {s.act_dim}"),
    "path": (lambda v, _s: isinstance(v, str) and v != "", lambda _s: "an agent file's path"),
}


def _require_policy_fields(kind: str, params: dict, spec: Spec, bad: Callable[..., SdabError]) -> None:
    """Each field the kind's replay reads is present and holds a value the fuzzer writes; the same
    fields are checked when present on any other kind (they are never read there)."""
    from sdab_verify.cli import is_seed

    required = _POLICY_FIELDS.get(kind, ())
    for name in ("seed", *_FIELD_VALUES):
        if name not in params and name not in required:
            continue
        value = params.get(name)
        if name == "seed":
            ok, want = name in params and is_seed(value), "an integer in [0, 2**32 - 1]"
        else:
            check, says = _FIELD_VALUES[name]
            ok, want = name in params and check(value, spec), says(spec)
        if not ok:
            raise bad(f"policy.{name}", value if name in params else "(missing)", want)


def _number(x: Any) -> bool:
    """A float, or an int within the float range (never a bool: JSON true is no coordinate; a JSON
    integer such as 10**400 made ``math.isfinite`` raise OverflowError, a traceback, and the first
    step's cast raise, read as "still fails")."""
    return type(x) is float or (type(x) is int and abs(x) <= sys.float_info.max)


def _numbers(v: Any, n: int) -> bool:
    """``v`` is a list of ``n`` numbers (:func:`_number`)."""
    return isinstance(v, list) and len(v) == n and all(_number(x) for x in v)


def _require_replayable_policy(
    kind: str, params: dict, spec: Spec, bad: Callable[..., SdabError], *, acts: bool = True
) -> None:
    """The policy's sizes are the fuzzer's, checked before anything is allocated: a tampered MLP of
    two 10^5-unit layers asked for 74.5 GiB (in ``reset``, before any step) and read "still fails"
    (exit 1) on a MemoryError, and ``act_dim`` sized the emitters' draws. The emitters' actions are
    checked only for a case that steps (``acts``; one that does not is "no evidence either way")."""
    if acts:  # one that does not step reads none of them: "no evidence either way", said by the caller
        _require_policy_fields(kind, params, spec, bad)
    if kind in _EMITTER_FIELDS:
        return _require_emitter(kind, params, spec, bad) if acts else None
    if kind != "mlp":
        return None
    widths = params.get("widths")
    if not (
        isinstance(widths, list)
        and len(widths) <= MLP_MAX_LAYERS
        and all(type(w) is int and 1 <= w <= MLP_MAX_WIDTH for w in widths)
    ):
        raise bad("policy.widths", widths, f"at most {MLP_MAX_LAYERS} layer widths in [1, {MLP_MAX_WIDTH}]")
    for key in ("obs_low", "obs_high"):  # finite numbers: a string or null made the first step raise
        if not (_numbers(params.get(key), spec.obs_dim) and all(math.isfinite(v) for v in params[key])):
            raise bad(f"policy.{key}", params.get(key), f"{spec.obs_dim} finite numbers (the spec's domain)")
    scale = params.get("scale")
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.01 <= scale <= 100.0:
        raise bad("policy.scale", scale, "a number in the fuzzer's range [0.01, 100]")


#: per emitter kind, its action-valued fields: one action (``value``) or a list of actions
_EMITTER_FIELDS = {"constant": ("value",), "cycle": ("values",), "truncated-normal": ("mu", "sigma")}


def _require_emitter(kind: str, params: dict, spec: Spec, bad: Callable[..., SdabError]) -> None:
    """Actions of the spec's size, a cycle period >= 1 (0 divided by zero at the first step: an
    "error" event read as "still fails", exit 1), truncated-normal parameters in the fuzzer's ranges."""

    d = spec.act_dim
    if kind == "constant" and not _numbers(params.get("value"), d):
        raise bad("policy.value", params.get("value"), f"{d} numbers")
    if kind == "cycle":
        values, period = params.get("values"), params.get("period")
        if not (isinstance(values, list) and values and all(_numbers(v, d) for v in values)):
            raise bad("policy.values", values, f"a non-empty list of actions of {d} numbers")
        if type(period) is not int or period < 1:
            raise bad("policy.period", period, "an integer >= 1")
    if kind == "truncated-normal":
        mu, sigma = params.get("mu"), params.get("sigma")
        if not (_numbers(mu, d) and all(math.isfinite(m) and abs(m) <= 1e3 for m in mu)):
            raise bad("policy.mu", mu, f"{d} numbers in the fuzzer's range [-1e3, 1e3]")
        if not (_numbers(sigma, d) and all(1e-6 <= x <= 1e3 for x in sigma)):
            raise bad("policy.sigma", sigma, f"{d} numbers in the fuzzer's range [1e-6, 1e3]")


def _require_replayable_states(case: StateCase, spec: Spec, bad: Callable[..., SdabError]) -> None:
    """States of the spec's size in the env's observation dtype, actions of its size in float32 or
    float64 (what :func:`sdab_verify.strategies.state_cases` draws): a ``state_dtype`` or an
    ``action_dtypes`` entry of float16 rounded the fuzzer's values (1 + ulp, refused, became 1.0)."""
    from sdab_verify.fuzz.harness import env_dtypes

    if len(case.states) != len(case.actions):
        raise bad("actions", len(case.actions), f"one action per state ({len(case.states)})")
    obs_dtype = env_dtypes(spec)[0] if case.states else None
    for i, (obs, action) in enumerate(zip(case.states, case.actions)):
        if obs.dtype.kind != "f" or obs.shape != (spec.obs_dim,):
            raise bad(f"states[{i}]", obs.tolist(), f"{spec.obs_dim} real numbers (a float dtype)")
        if obs.dtype != obs_dtype:
            raise bad("state_dtype", obs.dtype.name, f"the environment's observation dtype {obs_dtype}")
        if action.dtype.kind != "f" or action.shape != (spec.act_dim,):
            raise bad(f"actions[{i}]", action.tolist(), f"{spec.act_dim} real numbers (a float dtype)")
        if action.dtype.name not in ("float32", "float64"):
            raise bad(f"action_dtypes[{i}]", action.dtype.name, "float32 | float64")
