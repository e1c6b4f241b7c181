"""``sdab certify``: the CI safety certification campaign, its certificate and its CLI.

"Every action this policy executes, in these environments, lies within its state-dependent
bounds" -- with evidence, a certificate and a non-zero exit code when it does not.

What this package owns (the fuzzing itself is :mod:`sdab_verify.fuzz`):

* :mod:`~sdab_verify.certify.config` -- the TOML config, budgets, output and agent locations;
* :mod:`~sdab_verify.certify.stage` -- the stage API (:class:`Stage`, its context);
* :mod:`~sdab_verify.certify.stages` and :mod:`~sdab_verify.certify.audits` -- the stages (prove,
  check, fuzz; audit) in certificate order (:data:`STAGES`);
* :mod:`~sdab_verify.certify.campaign` -- :func:`certify`: the stages on one backend, then the certificate;
* :mod:`~sdab_verify.certify.kinds` -- the registry of check kinds (how each is judged and told);
* :mod:`~sdab_verify.certify.backends` -- in-process, spawned processes, Ray; stopping on signals;
* :mod:`~sdab_verify.certify.certificate` -- entries, the certificate, atomic writing, counterexamples;
* :mod:`~sdab_verify.certify.render` -- one-line, JUnit and Markdown forms, the closing summary;
* :mod:`~sdab_verify.certify.progress` -- stage progress with an ETA (terminal) or one line per stage (logs);
* :mod:`~sdab_verify.certify.policy` -- :func:`certify_policy`, the pytest plugin's building block;
* :mod:`~sdab_verify.certify.cli` and :mod:`~sdab_verify.certify.bench` -- ``sdab certify``, ``sdab bench certify``.

Exit codes: 0 every required check passed, 1 otherwise, 2 bad input (config, spec, agent file,
budget), 128 + signal when interrupted (the certificate then says INCOMPLETE). See docs/certify.md.
"""

from sdab_verify.certify.bench import bench_certify
from sdab_verify.certify.campaign import certify
from sdab_verify.certify.certificate import (
    Certificate,
    build_certificate,
    clopper_pearson_upper,
    save_counterexample,
    write_certificate,
)
from sdab_verify.certify.cli import add_arguments, replay_case, run_cli
from sdab_verify.certify.config import Budget, Config, load_config, resolve_budget
from sdab_verify.certify.kinds import KINDS, CheckKind
from sdab_verify.certify.policy import certify_policy
from sdab_verify.certify.render import render_markdown
from sdab_verify.certify.stages import STAGES, Stage
from sdab_verify.fuzz.cases import StateCase
from sdab_verify.fuzz.harness import RolloutOutcome, replay_case_data, run_rollout, run_states
from sdab_verify.fuzz.search import SearchResult, search

__all__ = [
    "certify",
    "certify_policy",
    "run_rollout",
    "run_states",
    "replay_case",
    "replay_case_data",
    "search",
    "StateCase",
    "RolloutOutcome",
    "SearchResult",
    "Certificate",
    "Config",
    "Budget",
    "load_config",
    "resolve_budget",
    "build_certificate",
    "write_certificate",
    "save_counterexample",
    "render_markdown",
    "clopper_pearson_upper",
    "bench_certify",
    "add_arguments",
    "run_cli",
    "STAGES",
    "Stage",
    "KINDS",
    "CheckKind",
]
