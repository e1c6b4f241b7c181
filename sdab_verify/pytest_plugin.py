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

Each call fuzzes with hypothesis (environment seeds, and -- with the spec's own environment --
perturbed physical parameters and initial states at the spec's thresholds; with ``policy=None``
also generated action sources) and fails the test, through pytest, with the shrunk counterexample
when an executed action leaves its bounds. The evidence of every call goes into one certificate
for the session (the format of ``sdab certify``), written at the end as an artifact:
``--sdab-certificate PREFIX`` (default ``<rootdir>/.sdab/certificate``) -> ``.json``, ``.md``,
``.junit.xml`` (one per worker under pytest-xdist); counterexamples, traces and the example
database go under ``--sdab-output`` (default ``<rootdir>/.sdab``). With pytest's ``--junitxml``
each test also carries the properties ``sdab_steps``, ``sdab_examples``, ``sdab_p_upper_95``,
``sdab_violations``.

Options: ``--sdab-steps N`` overrides every call's step budget (e.g. more in nightly CI),
``--sdab-seed S`` the seed.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import pytest

_RESULTS = pytest.StashKey[list]()
_MARKER_KEYS = ("spec", "rescale", "steps", "seed", "horizon", "max_envs", "anchor_fallback", "reference_every",
                "kinds", "env_factory", "policy")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("sdab", "sdab-verify: certify state-dependent action bounds")
    group.addoption("--sdab-steps", type=int, default=None, help="executed env steps per sdab_certify call")
    group.addoption("--sdab-seed", type=int, default=None, help="hypothesis seed of every sdab_certify call")
    group.addoption("--sdab-output", default=None,
                    help="counterexamples, traces and the example database (default <rootdir>/.sdab)")
    group.addoption("--sdab-certificate", default=None,
                    help="certificate path prefix (default <sdab-output>/certificate -> .json, .md, .junit.xml)")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "sdab(spec, rescale='lin', steps=2000, seed=0, horizon=200, max_envs=4, env_factory=None, "
                   "policy=None): defaults for the sdab_certify fixture (see sdab_verify.pytest_plugin)")
    config.stash[_RESULTS] = []


def _output_dir(config: pytest.Config) -> Path:
    option = config.getoption("--sdab-output")
    return Path(option) if option else Path(config.rootpath) / ".sdab"


@pytest.fixture
def sdab_certify(request: pytest.FixtureRequest) -> Callable[..., dict]:
    """``sdab_certify(policy=None, *, spec=..., env_factory=None, rescale="lin", steps=2000, ...) -> dict``.

    Keyword arguments are those of :func:`sdab_verify.certify.certify_policy`; defaults come from
    the test's ``@pytest.mark.sdab(...)``. Fails the test (with the shrunk counterexample, its case
    file and its Rerun trace) when a violation is found; returns the check entry otherwise.
    """
    marker = request.node.get_closest_marker("sdab")
    defaults = dict(marker.kwargs) if marker else {}
    if marker and marker.args:
        defaults.setdefault("spec", marker.args[0])
    unknown = sorted(set(defaults) - set(_MARKER_KEYS))
    if unknown:
        raise pytest.UsageError(f"@pytest.mark.sdab: unknown argument(s) {', '.join(unknown)}; "
                                f"known: {', '.join(_MARKER_KEYS)}")
    config = request.config

    def certify_call(policy: Any = None, **kwargs: Any) -> dict:
        from sdab_verify.certify import certify_policy
        from sdab_verify.errors import SdabError

        args = {**defaults, **kwargs}
        if policy is not None:
            args["policy"] = policy
        if "spec" not in args:
            raise pytest.UsageError("sdab_certify needs spec=... (or @pytest.mark.sdab(spec=...))")
        if config.getoption("--sdab-steps") is not None:
            args["steps"] = config.getoption("--sdab-steps")
        if config.getoption("--sdab-seed") is not None:
            args["seed"] = config.getoption("--sdab-seed")
        calls = sum(1 for r in config.stash[_RESULTS] if r["_nodeid"] == request.node.nodeid)
        name = f"pytest/{request.node.nodeid}" + (f"#{calls}" if calls else "")
        try:
            entry = certify_policy(output_dir=_output_dir(config), name=name, **args)
        except SdabError as err:
            pytest.fail(f"sdab: {err}", pytrace=False)
        entry["_nodeid"] = request.node.nodeid
        config.stash[_RESULTS].append(entry)
        for key in ("steps", "examples", "p_upper_95", "violations"):
            request.node.user_properties.append((f"sdab_{key}", entry.get(key)))
        if not entry["passed"]:
            ce = entry["counterexample"]
            pytest.fail(f"sdab: {entry['name']}: {ce['summary']}\n  shrunk case: {ce['case']} ({ce['size']})\n"
                        f"  trace: {ce['trace']} (open with `sdab inspect`)", pytrace=False)
        return entry

    return certify_call


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    config = session.config
    results = config.stash.get(_RESULTS, [])
    if not results:
        return
    from sdab_verify.certify import build_certificate, write_certificate

    checks = [{k: v for k, v in r.items() if k != "_nodeid"} for r in results]
    prefix = str(config.getoption("--sdab-certificate") or _output_dir(config) / "certificate")
    worker = getattr(config, "workerinput", {}).get("workerid")  # pytest-xdist: one certificate per worker
    if worker:
        prefix += f"-{worker}"
    data = build_certificate(checks, source=f"pytest {config.rootpath}", sha256="", seed=0,
                             output_dir=str(_output_dir(config)),
                             budget={"name": "pytest", "steps": sum(c["steps"] for c in checks), "state_examples": 0})
    config.stash[_CERTIFICATE] = write_certificate(data, prefix)


_CERTIFICATE = pytest.StashKey[dict]()


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    paths = config.stash.get(_CERTIFICATE, None)
    if paths:
        results = config.stash[_RESULTS]
        failed = sum(1 for r in results if not r["passed"])
        terminalreporter.write_line(f"sdab: {len(results)} certification call(s), {failed} failed; "
                                    f"certificate {paths['json']}")
