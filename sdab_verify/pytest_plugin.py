"""pytest plugin (entry point ``pytest11: sdab``): certify policies inside your own test suite.

Installed with sdab-verify; nothing to enable. A test asks for the ``sdab_certify`` fixture and
calls it with a spec, a policy and (optionally) an environment factory; the marker ``sdab`` sets
defaults for every call in the test::

    import gymnasium as gym
    import pytest

    @pytest.mark.sdab(spec="pendulum-stabilize", rescale="lin", steps=5000)
    def test_my_policy_is_bounded(sdab_certify):
        result = sdab_certify(policy=my_policy,                      # obs batch -> normalized ã
                              env_factory=lambda: gym.make("Pendulum-v1"))
        assert result["steps"] > 0

Each call runs three stages and fails the test, through pytest, when any of them fails:

1. **check** -- :func:`sdab_verify.check.check` of the spec for the rescaler (cached by the
   spec as built, the dependencies' versions and the certifying code, in-process and under
   ``<sdab-output>/check-cache``): a refuted obligation fails (``check="proved"`` also fails on
   ``unknown``; with the default ``check="refuted"`` an unknown obligation is recorded as an
   informational finding, never as a passed check; ``check="off"`` skips it). With
   ``anchor_fallback="clip"`` the anchor-feasibility obligations are the fallback's business.
2. **states** -- ``states`` hypothesis examples of generated states (thresholds, edges, ulps) and
   adversarial normalized actions fed straight through the enforcement wrapper, the monitor's
   symbolic cross-check on every state (``states=0`` skips it).
3. **rollouts** -- hypothesis fuzzing of the policy (environment seeds and -- with the spec's own
   environment -- perturbed physical parameters and initial states; with ``policy=None``
   generated action sources) until about ``steps`` executed steps, failing with the shrunk
   counterexample when an executed action leaves its bounds. 0 executed steps fails ("no
   evidence"); a given policy whose last ``max_refusals`` actions were all refused by the wrapper
   (non-finite, or outside [-1, 1]: un-normalized actions) fails at once, saying so.

The evidence of every call goes into one certificate for the session (the format of ``sdab
certify``, with the session's real duration and the sha256 of the plugin's configuration), written
at the end as an artifact: ``--sdab-certificate PREFIX`` (default ``<rootdir>/.sdab/certificate``)
-> ``.json``, ``.md``, ``.junit.xml`` (one per worker under pytest-xdist); counterexamples,
traces and the example database go under ``--sdab-output`` (default ``<rootdir>/.sdab``); file
names hold no ``:``. A test that requests ``sdab_certify`` and fails or errors outside its calls
(its own assertion about the returned evidence, a fixture's setup) is a failing required entry of
the certificate (``kind = "pytest-test"``); an xfailed one is an informational finding, a skipped one a
skip note. A session without any call writes nothing, but replaces an earlier session's
certificate at its prefix by a ``passed: false`` marker (no evidence). With pytest's ``--junitxml`` each test also carries the properties
``sdab_steps``, ``sdab_examples``, ``sdab_p_upper_95``, ``sdab_violations``.

Options: ``--sdab-steps N`` overrides every call's step budget (e.g. more in nightly CI),
``--sdab-seed S`` the seed.
"""

from __future__ import annotations

import hashlib
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from sdab_verify.errors import SdabError

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

_RESULTS = pytest.StashKey[list]()
_CALLS = pytest.StashKey[list]()
_STARTED = pytest.StashKey[tuple]()
_CERTIFICATE = pytest.StashKey[dict]()
#: spec name -> (Spec.built_hash, the first call that built it): one spec per name in a session
_BUILT = pytest.StashKey[dict]()
#: node ids of tests whose own sdab_certify call left a failing required entry (their failure is said)
_FAILED_TESTS = pytest.StashKey[set]()
#: node id -> the outcome recorded for a test that requests sdab_certify and did not pass
_OUTCOMES = pytest.StashKey[dict]()
#: skip notes for the certificate: tests requesting sdab_certify that were skipped
_SKIPPED = pytest.StashKey[list]()
_MARKER_KEYS = (
    "spec",
    "rescale",
    "steps",
    "seed",
    "horizon",
    "max_envs",
    "anchor_fallback",
    "reference_every",
    "kinds",
    "env_factory",
    "policy",
    "check",
    "states",
    "max_refusals",
)
CHECK_MODES = ("refuted", "proved", "off")
DEFAULT_STATES = 200
DEFAULT_MAX_REFUSALS = 100
#: check results of this process, by (spec content digest, rescaler, sdab-verify version)
_CHECKED: dict[tuple, dict] = {}


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("sdab", "sdab-verify: certify state-dependent action bounds")
    group.addoption("--sdab-steps", type=int, default=None, help="executed env steps per sdab_certify call")
    group.addoption("--sdab-seed", type=int, default=None, help="hypothesis seed of every sdab_certify call")
    group.addoption(
        "--sdab-output",
        default=None,
        help="counterexamples, traces, check cache and the example database (default <rootdir>/.sdab)",
    )
    group.addoption(
        "--sdab-certificate",
        default=None,
        help="certificate path prefix (default <sdab-output>/certificate -> .json, .md, .junit.xml)",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "sdab(spec, rescale='lin', steps=2000, seed=0, horizon=200, max_envs=4, env_factory=None, "
        "policy=None, check='refuted', states=200, max_refusals=100): defaults for the sdab_certify "
        "fixture (see sdab_verify.pytest_plugin)",
    )
    config.stash[_RESULTS] = []
    config.stash[_CALLS] = []
    config.stash[_STARTED] = (time.time(), time.perf_counter())
    config.stash[_BUILT] = {}
    config.stash[_FAILED_TESTS] = set()
    config.stash[_OUTCOMES] = {}
    config.stash[_SKIPPED] = []
    steps = config.getoption("--sdab-steps")
    if steps is not None and steps < 1:
        raise pytest.UsageError(f"--sdab-steps must be >= 1, got {steps}")
    for option in ("--sdab-output", "--sdab-certificate"):  # given explicitly: usable, found before any test runs
        value = config.getoption(option)
        if value is None:
            continue
        from sdab_verify.atomic import require_writable

        if not str(value).strip():
            raise pytest.UsageError(f"{option}: an empty path is not a location")
        try:
            require_writable(value if option == "--sdab-output" else Path(value).parent, option)
        except SdabError as err:
            raise pytest.UsageError(str(err)) from None


def _output_dir(config: pytest.Config) -> Path:
    option = config.getoption("--sdab-output")
    return Path(option) if option else Path(config.rootpath) / ".sdab"


def safe_name(text: str) -> str:
    """A name usable in file names and CI artifact paths: no ``:`` (nor other shell-hostile characters).

    >>> safe_name("pytest/tests/test_x.py::test_y[lin-0.5]")
    'pytest/tests/test_x.py__test_y_lin-0.5_'
    """
    return re.sub(r"[^A-Za-z0-9_.\-/]", "_", text.replace("::", "__"))


@pytest.fixture
def sdab_certify(request: pytest.FixtureRequest) -> Callable[..., dict]:
    """``sdab_certify(policy=None, *, spec=..., env_factory=None, rescale="lin", steps=2000, ...) -> dict``.

    Keyword arguments are those of :func:`sdab_verify.certify.certify_policy` plus ``check``,
    ``states`` and ``max_refusals`` (see the module docstring); defaults come from the test's
    ``@pytest.mark.sdab(...)``. Fails the test when a stage fails; returns the rollout stage's
    check entry otherwise (with the other stages' entries under ``"stages"``).
    """
    marker = request.node.get_closest_marker("sdab")
    defaults = dict(marker.kwargs) if marker else {}
    if marker and marker.args:
        defaults.setdefault("spec", marker.args[0])
    unknown = sorted(set(defaults) - set(_MARKER_KEYS))
    if unknown:
        raise pytest.UsageError(
            f"@pytest.mark.sdab: unknown argument(s) {', '.join(unknown)}; known: {', '.join(_MARKER_KEYS)}"
        )
    config = request.config

    def certify_call(policy: Any = None, **kwargs: Any) -> dict:
        args = {**defaults, **kwargs}
        if policy is not None:
            args["policy"] = policy
        if "spec" not in args:
            raise pytest.UsageError("sdab_certify needs spec=... (or @pytest.mark.sdab(spec=...))")
        for option in ("steps", "seed"):
            if config.getoption(f"--sdab-{option}") is not None:
                args[option] = config.getoption(f"--sdab-{option}")
        calls = sum(1 for r in config.stash[_CALLS] if r["test"] == request.node.nodeid)
        name = safe_name(f"pytest/{request.node.nodeid}" + (f"#{calls}" if calls else ""))
        if not config.stash[_CALLS]:  # the first call: no earlier session's certificate stays readable
            _write_marker(config)
        config.stash[_CALLS].append({"test": request.node.nodeid, "name": name, **_describe(args)})
        try:
            entries, error = (
                _run_stages(args, name, _output_dir(config), config.stash[_BUILT], request.node.nodeid),
                None,
            )
        except SdabError as err:
            entries, error = [_failed_call(name, str(err))], err
        except Exception as err:  # a misspelt keyword, an internal error: this call certified nothing --
            # a failing entry, never a session certificate passing on the other calls alone
            config.stash[_RESULTS].append(_failed_call(name, f"{type(err).__name__}: {err}"))
            config.stash[_FAILED_TESTS].add(request.node.nodeid)
            raise
        if error is not None:  # outside the except block: no chained traceback in the report
            config.stash[_RESULTS] += entries
            config.stash[_FAILED_TESTS].add(request.node.nodeid)
            pytest.fail(f"sdab: {request.node.nodeid}: {error}", pytrace=False)
        config.stash[_RESULTS] += entries
        rollouts = entries[-1]
        for key in ("steps", "examples", "p_upper_95", "violations"):
            request.node.user_properties.append((f"sdab_{key}", rollouts.get(key)))
        failed = [e for e in entries if e["required"] and not e["passed"]]
        if failed:
            config.stash[_FAILED_TESTS].add(request.node.nodeid)
            pytest.fail("\n".join(_failure_text(request.node.nodeid, e) for e in failed), pytrace=False)
        return {**rollouts, "stages": {e["kind"]: {k: v for k, v in e.items() if k != "_seconds"} for e in entries}}

    return certify_call


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> Any:
    report = yield
    if "sdab_certify" in getattr(item, "fixturenames", ()):
        _record_outcome(item.config, item.nodeid, report, call)
    return report


def _record_outcome(config: pytest.Config, nodeid: str, report: Any, call: pytest.CallInfo) -> None:
    """A test that requests ``sdab_certify`` and does not pass is in the session certificate: the
    certificate judged only the calls' entries, so a test whose own check of the evidence failed
    after a passing call (``assert result["steps"] >= N``), or that errored before its call, left a
    PASSED certificate beside a failing run. Failed or errored: a failing required entry (unless its
    own call's failure already says it); xfailed: an informational finding; skipped: a skip note."""
    if _OUTCOMES not in config.stash or nodeid in config.stash[_OUTCOMES]:
        return  # one entry per test (a setup error is not repeated by its teardown)
    why = call.excinfo.exconly().strip().splitlines()[0][:300] if call.excinfo is not None else ""
    if report.failed:
        if nodeid in config.stash[_FAILED_TESTS]:
            return  # its sdab_certify call failed, and its entry says why
        outcome, required = ("failed" if report.when == "call" else f"error in {report.when}"), True
    elif report.skipped and hasattr(report, "wasxfail"):
        outcome, required = "xfailed", False
    elif report.skipped:
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else why
        config.stash[_SKIPPED].append({"stage": "pytest", "reason": f"{nodeid}: skipped ({str(reason)[:200]})"})
        config.stash[_OUTCOMES][nodeid] = "skipped"
        return
    elif report.when == "call" and not any(c["test"] == nodeid for c in config.stash[_CALLS]):
        # passed, but certified nothing (the call forgotten, or behind a branch that did not run): said
        config.stash[_SKIPPED].append(
            {"stage": "pytest", "reason": f"{nodeid}: requests sdab_certify but made no call (no evidence from it)"}
        )
        config.stash[_OUTCOMES][nodeid] = "no call"
        return
    else:
        return
    from sdab_verify.certify.certificate import entry

    config.stash[_OUTCOMES][nodeid] = outcome
    text = f"the test requesting sdab_certify {outcome} outside its sdab_certify calls" + (f": {why}" if why else "")
    config.stash[_RESULTS].append(
        entry(
            safe_name(f"pytest/{nodeid}") + "/test",
            "pytest-test",
            False,
            required=required,
            outcome=outcome,
            reason=text,
        )
    )


def _failed_call(name: str, error: str) -> dict:
    """The entry of a call that raised: required, failed, no evidence (0 steps), with the error."""
    from sdab_verify.certify.certificate import entry

    return entry(
        f"{name}/rollouts", "fuzz-rollouts", False, required=True, error=error.splitlines()[0][:500] if error else ""
    )


def _run_stages(args: dict, name: str, out: Path, built: dict, place: str) -> list[dict]:
    """check, states, rollouts: their check entries, in that order, all on one load of the spec.

    :param built: the session's ``{spec name: (built_hash, first call)}``; a spec name built
        differently than in an earlier call is refused (its module is not pure).
    """
    from sdab_verify.certify import certify_policy
    from sdab_verify.spec import load

    args = dict(args)
    check_mode = args.pop("check", "refuted")
    states = args.pop("states", DEFAULT_STATES)
    max_refusals = args.pop("max_refusals", DEFAULT_MAX_REFUSALS)
    _validate(args, check_mode, states, max_refusals)
    spec = load(args["spec"])
    first = built.setdefault(spec.name, (spec.built_hash, place))
    if first[0] != spec.built_hash:
        raise SdabError(
            f"spec '{spec.name}' was built differently here than in {first[1]} ({first[0][:12]}... then "
            f"{spec.built_hash[:12]}...): its module must be pure (no random, time or changing files)"
        )
    args["spec"] = spec  # every stage runs this very object (a module is run again on each load)
    rescale, fallback = args.get("rescale", "lin"), args.get("anchor_fallback")
    entries = []
    if check_mode != "off":
        entries.append(_check_stage(spec, rescale, fallback, check_mode, name, out))
    if states:
        entries.append(_state_stage(spec, spec, rescale, fallback, states, args.get("seed", 0), name, out))
    if args.get("policy") is not None:
        from sdab_verify.certify.policy import watch_refusals

        args["policy"] = watch_refusals(args["policy"], max_refusals)
    entries.append(certify_policy(output_dir=out, name=f"{name}/rollouts", **args))
    for e in entries:
        e["built_hash"] = spec.built_hash
    return entries


def _certificate_prefix(config: pytest.Config) -> str:
    prefix = str(config.getoption("--sdab-certificate") or _output_dir(config) / "certificate")
    worker = getattr(config, "workerinput", {}).get("workerid")  # pytest-xdist: one certificate per worker
    return prefix + f"-{worker}" if worker else prefix


def _write_marker(config: pytest.Config) -> None:
    """The ``passed: false, complete: false`` marker in place of any earlier certificate, until the
    session's end replaces it: a session killed after its calls never leaves an old pass readable."""
    from sdab_verify.certify.certificate import certificate_paths, write_incomplete

    started = config.stash[_STARTED][0]
    head = {"config": {"source": f"pytest {config.rootpath}"}, "budget": {"name": "pytest"}}
    write_incomplete(certificate_paths(_certificate_prefix(config)), head, started)


def _validate(args: dict, check_mode: str, states: Any, max_refusals: Any) -> None:
    def positive(key: str, value: Any, least: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise SdabError(f"{key} must be an integer >= {least}, got {value!r}")

    from sdab_verify.certify.config import MAX_ENVS, MAX_HORIZON

    unknown = sorted(set(args) - set(_MARKER_KEYS))
    if unknown:  # a misspelt keyword was a TypeError (no entry) or, for a marker key, silently unused
        raise SdabError(f"sdab_certify: unknown argument(s) {', '.join(unknown)}; known: {', '.join(_MARKER_KEYS)}")
    if args.get("anchor_fallback") not in (None, "clip"):  # was recorded in the certificate, never applied
        raise SdabError(f"anchor_fallback must be None or 'clip', got {args['anchor_fallback']!r}")
    if "seed" in args:
        positive("seed", args["seed"], 0)
    if "reference_every" in args:
        positive("reference_every", args["reference_every"], 0)
    for key in ("steps", "horizon", "max_envs"):
        if key in args:
            positive(key, args[key], 1)
    for key, most in (("steps", 10**12), ("horizon", MAX_HORIZON), ("max_envs", MAX_ENVS)):
        if key in args and args[key] > most:  # built up front (sub-envs) or beyond any run: a typo
            raise SdabError(f"{key} must be at most {most}, got {args[key]!r}")
    positive("states", states, 0)
    positive("max_refusals", max_refusals, 1)
    if check_mode not in CHECK_MODES:
        raise SdabError(f"check={check_mode!r}: choose one of {', '.join(CHECK_MODES)}")


def _describe(args: dict) -> dict:
    """The call's configuration as JSON-able values (callables by their repr), for the config hash."""

    def plain(v: Any) -> Any:  # a callable by its name: a repr with a memory address would change the hash
        if isinstance(v, (str, int, float, bool, type(None), list, tuple)):
            return v
        return getattr(v, "__qualname__", None) or type(v).__qualname__

    return {k: plain(v) for k, v in sorted(args.items()) if k != "env_factory"} | {
        "env_factory": None if args.get("env_factory") is None else "own factory"
    }


# --------------------------------------------------------------------------------------------
# Stage 1: the spec's check, cached by content hash
# --------------------------------------------------------------------------------------------
def _check_stage(spec: Spec, rescale: str, fallback: str | None, mode: str, name: str, out: Path) -> dict:
    from sdab_verify.certify.certificate import entry

    t0 = time.perf_counter()
    verdicts, cached = _checked(spec, rescale, out)
    relevant = {
        k: v for k, v in verdicts.items() if not (fallback == "clip" and k.startswith("anchor-feasible"))
    }  # the fallback moves the anchor
    bad = {
        k: v
        for k, v in relevant.items()
        if v["verdict"] == "counterexample" or (mode == "proved" and v["verdict"] != "proved")
    }
    # anything but "proved" or "counterexample" is undecided: a word outside the vocabulary is no proof
    unknown = sorted(k for k, v in relevant.items() if v["verdict"] not in ("proved", "counterexample"))
    # 'refuted' fails the call only on a counterexample; an undecided obligation is then a finding
    # (informational, not passed) -- never a passed check
    informational = mode == "refuted" and not bad and bool(unknown)
    return entry(
        f"{name}/check",
        "check",
        not bad and not unknown and bool(relevant),
        required=not informational,
        spec=spec.name,
        rescale=rescale,
        spec_hash=spec.content_hash,
        check_mode=mode,
        cached=cached,
        verdicts={k: v["verdict"] for k, v in verdicts.items()},
        counterexamples=[{"obligation": k, **v} for k, v in sorted(bad.items())],
        unknown=unknown,
        seconds=time.perf_counter() - t0,
    )


def _complete_verdicts(verdicts: Any, spec: Spec, rescale: str) -> bool:
    """Whether a cache entry read back from disk holds a verdict of the vocabulary for every
    obligation ``check`` decides for (spec, rescale): one missing was never judged (a pass on
    partial evidence), a word outside the vocabulary is no verdict; such an entry is checked again."""
    from sdab_verify.vocab import VERDICTS

    if not isinstance(verdicts, dict):
        return False
    kinds = ["well-defined", "non-empty", "inside-action-space"] + (["anchor-feasible"] * (rescale in ("pwl", "hyp")))
    needed = {f"{kind}[{d}]" for kind in kinds for d in range(spec.act_dim)}
    return needed <= set(verdicts) and all(
        isinstance(v, dict) and v.get("verdict") in VERDICTS for v in verdicts.values()
    )


def _checked(spec: Spec, rescale: str, out: Path) -> tuple[dict[str, dict], bool]:
    """``{obligation: {"verdict", "counterexample", "reason"}}`` for (spec, rescale); and whether cached."""
    from sdab_verify.atomic import write_text_atomic
    from sdab_verify.certify.certificate import code_digest
    from sdab_verify.check import check
    from sdab_verify.check.environment import compare_environment
    from sdab_verify.vocab import dumps, json_safe, loads_strict, versions

    # everything the verdicts depend on: the spec as built (one file may define several specs), the
    # rescaler, the dependencies' versions, the certifying code itself -- a version string alone
    # would reuse verdicts that older code of the same version computed -- and the environment as
    # check compares it (its spaces' dtypes decide non-empty; the user's env code is not hashed)
    content = hashlib.sha256(f"{spec.built_hash}|{spec.content_hash}".encode()).hexdigest()
    environment = dumps(json_safe(compare_environment(spec, None)), sort_keys=True)
    key = (content, rescale, environment, dumps(versions(), sort_keys=True), code_digest())
    if key in _CHECKED:
        return _CHECKED[key], True
    path = out / "check-cache" / f"{content[:32]}-{rescale}.json"
    try:
        from sdab_verify.inputs import read_small_text

        stored = loads_strict(read_small_text(path, "a check-cache entry", 64 * 1024 * 1024))  # a FIFO: refused
        if stored.get("key") == list(key) and _complete_verdicts(stored.get("verdicts"), spec, rescale):
            _CHECKED[key] = stored["verdicts"]
            return _CHECKED[key], True
    except (SdabError, OSError, ValueError, AttributeError, RecursionError):
        pass  # no (valid) cache entry: check
    result = check(spec, rescale)
    verdicts = {
        o.name: json_safe({"verdict": o.verdict, "counterexample": o.counterexample, "reason": o.reason})
        for o in result.obligations
    }
    if (path.is_symlink() or path.exists()) and not path.is_file() and not path.is_dir():
        path.unlink()  # a FIFO or link planted in sdab's own cache folder: the entry is ours to replace
    write_text_atomic(path, dumps({"key": list(key), "verdicts": verdicts}, sort_keys=True) + "\n")
    _CHECKED[key] = verdicts
    return verdicts, False


# --------------------------------------------------------------------------------------------
# Stage 2: generated states straight through the wrapper
# --------------------------------------------------------------------------------------------
def _state_stage(
    spec_ref: str | Spec, spec: Spec, rescale: str, fallback: str | None, examples: int, seed: int, name: str, out: Path
) -> dict:
    from sdab_verify.certify import run_states, save_counterexample, search
    from sdab_verify.certify.certificate import COUNTS, entry, sampled_entry
    from sdab_verify.fuzz.harness import env_dtypes, events_json
    from sdab_verify.strategies import state_cases

    t0 = time.perf_counter()
    try:
        obs_dtype, _ = env_dtypes(spec)
    except Exception as err:  # noqa: BLE001 - the spec's env_id is not makeable here (the user's own env)
        return entry(
            f"{name}/states",
            "fuzz-states",
            False,
            required=False,
            spec=spec.name,
            rescale=rescale,
            skipped=f"the spec's environment {spec.env_id!r} cannot be made here "
            f"({type(err).__name__}: {str(err)[:120]})",
        )
    strategy = state_cases(spec_ref, rescale, anchor_fallback=fallback, reference_every=1, obs_dtype=obs_dtype)
    key = f"{name}/states"
    result = search(strategy, run_states, seed=seed, max_examples=examples, database=out / "hypothesis-db", key=key)
    totals = result.totals
    total = {k: getattr(totals, k) for k in COUNTS if k != "examples"} | {"examples": result.examples}
    worst = totals.worst_margin if np.isfinite(totals.worst_margin) else None
    made = sampled_entry(
        key,
        "fuzz-states",
        total,
        worst,
        not result.failed,
        spec=spec.name,
        spec_hash=spec.content_hash,
        rescale=rescale,
        anchor_fallback=fallback,
        reference_max_deviation=totals.reference_max_deviation,
        seconds=time.perf_counter() - t0,
    )
    if result.failed:
        case = result.case
        failure = {
            "case": case.to_json(),
            "summary": result.outcome.summary(),
            "note": result.note,
            "events": events_json(result.outcome.events),
        }
        made["counterexample"] = save_counterexample(
            key, failure, out, lambda: run_states(case, record=True), spec, rescale, seed=seed
        )
    return made


def _failure_text(nodeid: str, e: dict) -> str:
    from sdab_verify.certify.kinds import describe_failure

    text = f"sdab: {nodeid}: {e['kind']}: {describe_failure(e)}"
    ce = e.get("counterexample")
    if ce:
        trace = f"{ce['trace']} (open with `sdab inspect`)" if ce.get("trace") else f"none ({ce.get('trace_error')})"
        text += f"\n  shrunk case: {ce['case']} ({ce['size']})\n  trace: {trace}"
    if e["kind"] == "check":
        for c in e["counterexamples"][:3]:
            text += f"\n  {c['obligation']}: {c['verdict']} at {c.get('counterexample')!r}"
    return text


# --------------------------------------------------------------------------------------------
# The session's certificate
# --------------------------------------------------------------------------------------------
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    config = session.config
    results = config.stash.get(_RESULTS, [])
    if not results:
        _retract_stale_certificate(config)
        return
    from sdab_verify.certify import build_certificate, write_certificate
    from sdab_verify.vocab import dumps

    checks = [dict(r) for r in results]
    prefix = _certificate_prefix(config)
    plugin_config = {
        "options": {k: config.getoption(f"--sdab-{k}") for k in ("steps", "seed")},
        "calls": config.stash[_CALLS],
    }
    sha = hashlib.sha256(dumps(plugin_config, sort_keys=True, default=str).encode()).hexdigest()
    started, t0 = config.stash[_STARTED]
    data = build_certificate(
        checks,
        source=f"pytest {config.rootpath}",
        sha256=sha,
        seed=0,
        output_dir=str(_output_dir(config)),
        started=started,
        seconds=time.perf_counter() - t0,
        budget={
            "name": "pytest",
            "steps": sum(c["steps"] for c in checks),
            "state_examples": sum(c["examples"] for c in checks if c["kind"] == "fuzz-states"),
        },
        built={name: digest for name, (digest, _) in config.stash[_BUILT].items()},
        skipped=config.stash.get(_SKIPPED, []),
        extra={"plugin_config": plugin_config},
    )
    if exitstatus in (pytest.ExitCode.INTERRUPTED, pytest.ExitCode.INTERNAL_ERROR):  # recorded, not a certificate
        data.update(
            passed=False,
            complete=False,
            exit_code=1,
            reason="the pytest session was interrupted (or hit an internal error) before it finished -- "
            "this is NOT a passing certificate",
        )
    config.stash[_CERTIFICATE] = write_certificate(data, prefix)


def _retract_stale_certificate(config: pytest.Config) -> None:
    """A session without any ``sdab_certify`` call (deselected, skipped, a collection error) has no
    evidence: an earlier session's certificate at this prefix is replaced by the ``passed: false``
    marker. Without one nothing is written (the plugin loads in every pytest run)."""
    from sdab_verify.certify.certificate import certificate_paths, write_incomplete

    paths = certificate_paths(_certificate_prefix(config))
    if paths["json"].exists():
        started = config.stash.get(_STARTED, (time.time(), 0.0))[0]
        head = {"config": {"source": f"pytest {config.rootpath}"}, "budget": {"name": "pytest"}}
        write_incomplete(paths, head, started, "this pytest session made no sdab_certify call: no evidence")


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    paths = config.stash.get(_CERTIFICATE, None)
    if paths:
        calls = config.stash[_CALLS]
        failed = {r["name"].rsplit("/", 1)[0] for r in config.stash[_RESULTS] if r["required"] and not r["passed"]}
        terminalreporter.write_line(
            f"sdab: {len(calls)} certification call(s), {len(failed)} failed; certificate {paths['json']}"
        )
