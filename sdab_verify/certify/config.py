"""The certify config: a TOML file (default: the packaged ``certify_default.toml``), validated once.

Every path a campaign writes is derived from two settings, both explicit and documented:

* ``out`` (``--out DIR``, default :data:`DEFAULT_OUT` relative to the current directory): the
  certificate ``<out>/certificate.{json,md,junit.xml}`` and the campaign files (counterexamples/,
  traces/, hypothesis-db/, proofs.md, audits/). ``output_dir`` and ``certificate`` override the
  two parts separately.
* ``agents_dir`` (``--agents DIR``, default none): where trained agents are looked for. Agent
  globs in the config are written ``{agents}/...``; without an agents directory they match
  nothing, and the certificate notes that the agent source and the audits were not used.

>>> cfg = load_config(None, {"out": "/tmp/x"})
>>> str(cfg.certificate), str(cfg.output_dir), cfg.agents_dir
('/tmp/x/certificate', '/tmp/x', None)
"""

from __future__ import annotations

import glob
import hashlib
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdab_verify.cli import is_seed
from sdab_verify.errors import SdabError
from sdab_verify.inputs import read_small_text

__all__ = [
    "DEFAULT_CONFIG",
    "DEFAULT_OUT",
    "BACKENDS",
    "Budget",
    "Config",
    "load_config",
    "require_something_to_certify",
    "resolve_budget",
]

DEFAULT_CONFIG = "certify_default.toml"
#: where a campaign writes when neither the config nor ``--out`` says otherwise (relative to the cwd)
DEFAULT_OUT = ".sdab/certify"
#: how the fuzz shards and audits are executed
BACKENDS = ("process", "ray")
AGENTS_PLACEHOLDER = "{agents}"


@dataclass
class Budget:
    """How much the campaign runs.

    :param name: the profile (``demo``, ``default``, ...) or ``steps`` for ``--budget N``.
    :param steps: executed env steps in the rollout checks, all together (> 0).
    :param state_examples: examples per fuzz-states check (1-8 states each).
    :param audit_episodes: episodes per audited agent (None: the config's ``[audit] episodes``).
    :param audit_max_steps: cap on steps per audit episode (None: the environment's limit).
    :param audit_per_spec: audit only the first agents (by path) of each spec (None: all).
    """

    name: str
    steps: int
    state_examples: int
    audit_episodes: int | None = None
    audit_max_steps: int | None = None
    audit_per_spec: int | None = None


@dataclass
class Config:
    """A parsed certify config (see ``sdab_verify/certify_default.toml`` for every key)."""

    source: str
    sha256: str
    seed: int
    output_dir: Path
    certificate: Path
    workers: int
    shard_steps: int
    budgets: dict[str, Budget]
    prove: dict[str, Any]
    checks: list[dict[str, Any]]
    fuzz: list[dict[str, Any]]
    audit: dict[str, Any]
    raw: dict[str, Any]
    agents_dir: Path | None = None
    backend: str = "process"
    address: str | None = None


_TOP_KEYS = {
    "seed",
    "out",
    "output_dir",
    "certificate",
    "agents_dir",
    "workers",
    "backend",
    "address",
    "shard_steps",
    "budget",
    "prove",
    "check",
    "fuzz",
    "audit",
    "verify",
}
_FUZZ_DEFAULTS: dict[str, Any] = {
    "rescale": ["lin"],
    "anchor_fallback": None,
    "horizon": 200,
    "max_envs": 4,
    "policies": ["adversarial", "mlp", "truncated_normal"],
    "agents": [],
    "weight": 1.0,
    "reference_every": 0,
    "perturb": True,
    "initial_states": True,
    "states": True,
    "state_scale": 1.0,
    "state_reference_every": 1,
}
_FUZZ_INTERNAL = {"notes"}


#: the largest certify config read (the packaged one is ~3 KiB)
MAX_CONFIG_BYTES = 1024 * 1024
#: more workers than any machine has is a typo, not a request (the process pool overflowed a C int)
MAX_WORKERS = 4096
#: the most sub-envs per fuzz example: each is built up front (a highway env takes megabytes)
MAX_ENVS = 1024
#: the most vector-env steps per fuzz example (what ``sdab certify --replay`` accepts back)
MAX_HORIZON = 1_000_000
#: the most executed steps a budget may ask for (``--budget N`` or a profile's ``steps``)
MAX_BUDGET_STEPS = 10**12


def load_config(path: str | os.PathLike | None = None, overrides: dict[str, Any] | None = None) -> Config:
    """Read and validate a TOML config (None: the packaged default).

    :param path: the config file.
    :param overrides: top-level keys to replace (``seed``, ``out``, ``output_dir``, ``certificate``,
        ``agents_dir``, ``workers``, ``backend``, ``address``); None values are ignored.
    :raises SdabError: unreadable file, TOML syntax, unknown keys or bad values (exit code 2).
    """
    import tomllib

    if path is None:
        from importlib.resources import files

        resource = files("sdab_verify") / DEFAULT_CONFIG
        text, source = resource.read_text(encoding="utf-8"), f"<packaged {DEFAULT_CONFIG}>"
    else:  # a config is a page of TOML, not a dataset: a bounded read of a regular file
        text, source = read_small_text(path, "the certify config", MAX_CONFIG_BYTES), str(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SdabError(f"{source}: invalid TOML: {err}") from None
    except RecursionError:  # a = [[[[...]]]]: tomllib recurses per level
        raise SdabError(f"{source}: invalid TOML: nested too deeply") from None
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    if "out" in given:  # --out replaces both locations unless they are given too
        raw.pop("output_dir", None)
        raw.pop("certificate", None)
    raw.update(given)
    return _validate(raw, source, hashlib.sha256(text.encode()).hexdigest())


def _validate(raw: dict[str, Any], source: str, sha: str) -> Config:
    def fail(msg: str) -> SdabError:
        return SdabError(f"{source}: {msg}")

    unknown = sorted(set(raw) - _TOP_KEYS)
    if unknown:
        raise fail(f"unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(_TOP_KEYS))}")
    for key, kind in (("budget", dict), ("audit", dict), ("check", list), ("fuzz", list)):  # TOML types first
        if raw.get(key) is not None and not isinstance(raw[key], kind):
            raise fail(f"{key} must be {'a table' if kind is dict else 'an array of tables'}, got {raw[key]!r}")
    budgets = {name: _budget(name, b, fail) for name, b in (raw.get("budget") or {}).items()}
    budgets.setdefault("default", Budget("default", 100_000, 100))
    budgets.setdefault("demo", Budget("demo", 10_000, 10))
    workers = raw.get("workers", 1)
    if not isinstance(workers, int) or isinstance(workers, bool) or not 0 <= workers <= MAX_WORKERS:
        raise fail(f"workers must be an int in [0, {MAX_WORKERS}] (0 = all cores), got {workers!r}")
    shard_steps = raw.get("shard_steps", 20_000)
    if not _positive_int(shard_steps):
        raise fail(f"shard_steps must be an int >= 1, got {shard_steps!r}")
    for key in ("out", "output_dir", "certificate", "agents_dir", "address"):  # '' would mean "here" or "none"
        if key in raw and not (isinstance(raw[key], str) and raw[key].strip()):
            raise fail(f"{key} must be a non-empty path, got {raw[key]!r} (an empty string is not a location)")
    backend = raw.get("backend", "process")
    if backend not in BACKENDS:
        raise fail(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    agents_dir = Path(raw["agents_dir"]) if "agents_dir" in raw else None
    if agents_dir is not None and not agents_dir.is_dir():
        raise fail(f"agents directory not found: {agents_dir}")
    checks = [_check_entry(c, i, fail) for i, c in enumerate(raw.get("check") or [])]
    fuzz = [_fuzz_entry(f, i, fail, agents_dir) for i, f in enumerate(raw.get("fuzz") or [])]
    prove = _prove_section(raw.get("prove") or {}, fail)
    audit = {"agents": [], "glob": None, "episodes": 5, "seed": 0, "optional": True, **(raw.get("audit") or {})}
    unknown = sorted(set(audit) - {"agents", "glob", "episodes", "seed", "optional"})
    if unknown:  # a misspelt key (agent = ...) would silently audit nothing
        raise fail(f"audit: unknown key(s) {', '.join(unknown)}; known: agents, glob, episodes, seed, optional")
    if not isinstance(audit["agents"], list):
        raise fail(f"audit.agents must be an array of tables, got {audit['agents']!r}")
    if audit["glob"] is not None and not isinstance(audit["glob"], str):
        raise fail(f"audit.glob must be a string, got {audit['glob']!r}")
    if audit["optional"] is not True:  # nothing reads it: "false" would ask for audits that can silently not run
        raise fail(
            f"audit.optional = {audit['optional']!r} is not supported: audits are optional (an entry matching no "
            "agent is listed under skipped); remove the key"
        )
    if not _positive_int(audit["episodes"]):  # a bool is no count (true was 1 episode)
        raise fail(f"audit.episodes must be an int >= 1, got {audit['episodes']!r}")
    for name, value in (("seed", raw.get("seed", 0)), ("audit.seed", audit["seed"])):
        if not is_seed(value):
            raise fail(f"{name} must be an integer in [0, 2**32 - 1], got {value!r}")
    out = Path(raw.get("out", DEFAULT_OUT))
    return Config(
        source,
        sha,
        raw.get("seed", 0),
        Path(raw.get("output_dir", out)),
        Path(raw.get("certificate", out / "certificate")),
        workers,
        shard_steps,
        budgets,
        prove,
        checks,
        fuzz,
        audit,
        raw,
        agents_dir,
        backend,
        raw.get("address"),
    )


def require_something_to_certify(cfg: Config) -> None:
    """A campaign must name a spec or an agent: an empty config (or one with ``[prove]`` alone)
    certified the rescaler proofs and PASSED, saying nothing about any spec or policy.

    :raises SdabError: no ``[[check]]``, ``[[fuzz]]``, audit or ``[[verify.agents]]`` entry (exit 2).
    """
    section = cfg.raw.get("verify")
    verify_agents = isinstance(section, dict) and bool(section.get("agents"))
    if not (cfg.checks or cfg.fuzz or cfg.audit["agents"] or cfg.audit["glob"] or verify_agents):
        raise SdabError(
            f"{cfg.source}: nothing to certify: no [[check]], [[fuzz]], [[audit.agents]] (or [audit] glob) "
            "or [[verify.agents]] entry -- the rescaler proofs alone say nothing about a spec or a policy"
        )


def _prove_section(section: Any, fail: Callable[[str], SdabError]) -> dict[str, Any]:
    """``[prove]``: ``enabled`` (bool) and a non-empty list of known ``groups`` -- no groups would be
    a prove check of 0 obligations reading as "all proved"."""
    from sdab_verify.prove import GROUPS

    if not isinstance(section, dict):
        raise fail("prove must be a table")
    unknown = sorted(set(section) - {"enabled", "groups"})
    if unknown:
        raise fail(f"prove: unknown key(s) {', '.join(unknown)}; known: enabled, groups")
    out = {"enabled": True, "groups": list(GROUPS), **section}
    if not isinstance(out["enabled"], bool):
        raise fail(f"prove.enabled must be true or false, got {out['enabled']!r}")
    groups = out["groups"]
    if not (isinstance(groups, list) and groups and all(g in GROUPS for g in groups)):
        raise fail(f"prove.groups must be a non-empty list of {', '.join(GROUPS)} (or enabled = false), got {groups!r}")
    return out


def _budget(name: str, b: Any, fail: Callable[[str], SdabError]) -> Budget:
    """A budget profile; every amount must be positive (a budget of nothing would certify nothing)."""
    if not isinstance(b, dict) or not _positive_int(b.get("steps")):
        raise fail(
            f"budget.{name}: needs steps = <int > 0> (and optionally state_examples, audit_episodes, audit_max_steps)"
        )
    unknown = sorted(set(b) - {"steps", "state_examples", "audit_episodes", "audit_max_steps", "audit_per_spec"})
    if unknown:
        raise fail(f"budget.{name}: unknown key(s) {', '.join(unknown)}")
    for key in ("state_examples", "audit_episodes", "audit_max_steps", "audit_per_spec"):
        if key in b and not _positive_int(b[key]):
            raise fail(f"budget.{name}.{key} must be an int > 0, got {b[key]!r}")
    for key, most in (("steps", MAX_BUDGET_STEPS), ("state_examples", 10**9), ("audit_episodes", 10**9)):
        if key in b and b[key] > most:  # what --budget N refuses too: beyond any campaign
            raise fail(f"budget.{name}.{key} must be at most {most:.0e}, got {b[key]!r}")
    return Budget(
        name,
        int(b["steps"]),
        int(b.get("state_examples", 20)),
        b.get("audit_episodes"),
        b.get("audit_max_steps"),
        b.get("audit_per_spec"),
    )


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def _check_entry(entry: Any, i: int, fail: Callable[[str], SdabError]) -> dict[str, Any]:
    from sdab_verify.vocab import RESCALERS

    if not isinstance(entry, dict) or not isinstance(entry.get("spec"), str):
        raise fail(f'check[{i}]: needs spec = "<name or path>"')
    unknown = sorted(set(entry) - {"spec", "rescale", "informational"})
    if unknown:
        raise fail(f"check[{i}]: unknown key(s) {', '.join(unknown)}; known: spec, rescale, informational")
    out = {
        "spec": entry["spec"],
        "rescale": _str_list(entry.get("rescale", ["lin"])),
        "informational": _str_list(entry.get("informational", [])),
    }
    bad = [r for r in out["rescale"] + out["informational"] if r not in RESCALERS]
    if bad:
        raise fail(f"check[{i}]: unknown rescaler(s) {bad}; choose from {', '.join(RESCALERS)}")
    if not out["rescale"] + out["informational"]:
        raise fail(f"check[{i}]: checks nothing (rescale and informational are both empty)")
    return out


def _fuzz_entry(entry: Any, i: int, fail: Callable[[str], SdabError], agents_dir: Path | None) -> dict[str, Any]:
    from sdab_verify.fuzz.cases import POLICY_KINDS
    from sdab_verify.vocab import RESCALERS

    if not isinstance(entry, dict) or not isinstance(entry.get("spec"), str):
        raise fail(f'fuzz[{i}]: needs spec = "<name or path>"')
    unknown = sorted(set(entry) - set(_FUZZ_DEFAULTS) - {"spec"} - _FUZZ_INTERNAL)
    if unknown:
        raise fail(f"fuzz[{i}]: unknown key(s) {', '.join(unknown)}; known: spec, {', '.join(_FUZZ_DEFAULTS)}")
    out = {**_FUZZ_DEFAULTS, **entry}
    out["rescale"] = _str_list(out["rescale"])
    out["policies"] = _str_list(out["policies"])
    patterns = _str_list(out["agents"])
    out["agents"], out["notes"] = expand_agents(patterns, agents_dir)
    if "agent" in out["policies"] and not out["agents"] and all(_is_pattern(p) for p in patterns):
        out["policies"] = [p for p in out["policies"] if p != "agent"] or ["adversarial"]
        if not out["notes"]:
            out["notes"].append(
                f"no agent matches {', '.join(patterns) or '(none given)'}: the agent source is not used"
            )
    for key in ("rescale", "policies"):
        if not out[key]:
            raise fail(f"fuzz[{i}]: {key} is empty: the entry would fuzz nothing")
    if [r for r in out["rescale"] if r not in RESCALERS]:
        raise fail(f"fuzz[{i}]: unknown rescaler in {out['rescale']}; choose from {', '.join(RESCALERS)}")
    if [p for p in out["policies"] if p not in POLICY_KINDS]:
        raise fail(f"fuzz[{i}]: unknown policy kind in {out['policies']}; choose from {', '.join(POLICY_KINDS)}")
    if out["anchor_fallback"] not in (None, "clip"):
        raise fail(f'fuzz[{i}]: anchor_fallback must be "clip" or absent')
    for key in ("horizon", "max_envs"):
        if not _positive_int(out[key]):
            raise fail(f"fuzz[{i}]: {key} must be an int >= 1, got {out[key]!r}")
    if out["horizon"] > MAX_HORIZON:
        raise fail(
            f"fuzz[{i}]: horizon must be at most {MAX_HORIZON} vector-env steps per example, got {out['horizon']}"
        )
    if out["max_envs"] > MAX_ENVS:
        raise fail(
            f"fuzz[{i}]: max_envs must be at most {MAX_ENVS} (each sub-env is built up front), got {out['max_envs']}"
        )
    weight = out["weight"]
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not 0 < weight < math.inf:
        raise fail(f"fuzz[{i}]: weight must be a finite number > 0, got {weight!r}")
    _fuzz_settings(out, i, fail)
    missing = [p for p in out["agents"] if not Path(p).is_file()]
    if missing:
        raise fail(f"fuzz[{i}]: agent file(s) not found: {', '.join(missing)}")
    if "agent" in out["policies"] and not out["agents"]:
        raise fail(f"fuzz[{i}]: policy kind 'agent' needs agents = [\"path.zip\", ...]")
    return out


#: the largest ``state_scale`` (x the budget's state_examples, itself at most 1e9)
MAX_STATE_SCALE = 1e6


def _fuzz_settings(out: dict[str, Any], i: int, fail: Callable[[str], SdabError]) -> None:
    """The switches and periods of a ``[[fuzz]]`` entry, typed: a string ``perturb = "false"`` read
    as true, ``reference_every = -1`` switched the symbolic cross-check off (and made the check's
    counterexample unreplayable: ``--replay`` refuses it), ``state_scale = "x"``, NaN or inf was a
    traceback, 1e30 a campaign that never started, and 0 ran one example (``states = false`` drops it)."""
    for key in ("perturb", "initial_states", "states"):
        if not isinstance(out[key], bool):
            raise fail(f"fuzz[{i}]: {key} must be true or false, got {out[key]!r}")
    for key in ("reference_every", "state_reference_every"):
        value = out[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise fail(f"fuzz[{i}]: {key} must be an int >= 0 (0 = off), got {value!r}")
    scale = out["state_scale"]
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 < scale <= MAX_STATE_SCALE:
        raise fail(
            f"fuzz[{i}]: state_scale must be a number in (0, {MAX_STATE_SCALE:.0e}] (x the budget's "
            f"state_examples; states = false drops the fuzz-states check), got {scale!r}"
        )


def _is_pattern(p: str) -> bool:
    return glob.has_magic(p) or AGENTS_PLACEHOLDER in p


def expand_agents(patterns: list[str], agents_dir: Path | None) -> tuple[list[str], list[str]]:
    """Agent files for ``patterns`` (globs; ``{agents}`` = ``agents_dir``) and notes on what was not used.

    :param patterns: paths or globs.
    :param agents_dir: the agents directory, or None (then ``{agents}/...`` patterns match nothing).
    :returns: (sorted matching files, notes).
    """
    found, notes = set(), []
    for pattern in patterns:
        if AGENTS_PLACEHOLDER in pattern:
            if agents_dir is None:
                notes.append(f"{pattern}: no agents directory given (--agents DIR): the agent source is not used")
                continue
            pattern = pattern.replace(AGENTS_PLACEHOLDER, str(agents_dir))
        found |= set(glob.glob(pattern)) if glob.has_magic(pattern) else {pattern}
    return sorted(found), notes


def _str_list(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return list(value)
    raise SdabError(f"expected a string or a list of strings, got {value!r}")


def resolve_budget(config: Config, budget: str | int | float | None) -> Budget:
    """``None`` -> the ``default`` profile; a profile name; or a number of executed steps (> 0).

    :param config: the config (its profiles).
    :param budget: the ``--budget`` argument.
    :raises SdabError: neither a profile nor a positive number (exit code 2).

    >>> resolve_budget(load_config(), "2e4").steps
    20000
    """
    if budget is None:
        return config.budgets["default"]
    if isinstance(budget, str) and budget in config.budgets:
        return config.budgets[budget]
    try:
        value = float(budget)
    except (TypeError, ValueError):
        raise SdabError(
            f"--budget: expected a number of steps or one of {', '.join(sorted(config.budgets))}, got {budget!r}"
        ) from None
    if not value >= 1:  # also NaN
        raise SdabError(f"--budget must be a number of steps >= 1, got {budget!r}")
    if value > MAX_BUDGET_STEPS:
        raise SdabError(f"--budget {budget!r} is beyond any campaign (at most 1e12 steps)")
    steps = int(value)
    base = config.budgets["default"]
    scaled = round(base.state_examples * steps / base.steps)
    return Budget(
        "steps", steps, max(1, min(scaled, 20 * base.state_examples)), base.audit_episodes, base.audit_max_steps
    )
