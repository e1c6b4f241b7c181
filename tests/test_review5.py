"""Review 5 (H-R): a fresh-eyes review of round 5's commits -- new wrong passes, over-broad refusals,
inconsistencies between helpers. Each test failed on the code it was written against (the
docstring says how); the xfail ones describe a fix in a file another helper owns."""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path
from types import SimpleNamespace

import pytest

from sdab_verify.certify.config import load_config
from sdab_verify.certify.verifies import VerifyStage
from sdab_verify.errors import SdabError

SHIPPED = Path(__file__).resolve().parent.parent / "reports" / "agents"
PENDULUM = SHIPPED / "pendulum" / "pendulum-stabilize"


def _copy_agent(stem: str, folder: Path) -> Path:
    """A shipped agent and its ``sdab train`` sidecar, copied to ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for suffix in (".zip", ".json"):
        shutil.copy(PENDULUM / f"{stem}{suffix}", folder / f"{stem}{suffix}")
    return folder / f"{stem}.zip"


def _verify_stage(cfg) -> tuple[VerifyStage, SimpleNamespace]:
    """The verify stage's agent resolution alone (no verification runs): its tasks and entries."""
    return VerifyStage(), SimpleNamespace(cfg=cfg, skipped=[])


def _config(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "certify.toml"
    path.write_text(f'seed = 0\noutput_dir = "{tmp_path / "out"}"\n' + textwrap.dedent(body))
    return path


needs_shipped = pytest.mark.skipif(not (PENDULUM / "bsac_pwl_seed0.zip").is_file(), reason="no shipped agents")


@needs_shipped
def test_verify_entries_differing_only_in_the_anchor_fallback_are_bad_input(tmp_path):
    """Was a silent drop: two required ``[[verify.agents]]`` entries for one agent, pwl with the
    anchor fallback first and pwl without it second (which also proves the anchor feasible), were
    "the same mode" to the verify stage (enforce, required) -- the first won and the stricter
    evidence the second asked for was never produced, unsaid. The audit stage's same rule compares
    the fallback too (certify/audits.py); the verify stage now does."""
    agent = _copy_agent("bsac_pwl_seed0", tmp_path / "agents")
    body = f"""
        [[verify.agents]]
        agent = "{agent}"
        spec = "pendulum-stabilize"
        enforce = "pwl"
        anchor_fallback = "clip"
        [[verify.agents]]
        agent = "{agent}"
        spec = "pendulum-stabilize"
        enforce = "pwl"
    """
    stage, ctx = _verify_stage(load_config(_config(tmp_path, body)))
    with pytest.raises(SdabError, match=r"verify\.agents\[0\] and verify\.agents\[1\] both match .*anchor_fallback"):
        stage.tasks(ctx)
    # the same entry twice is no conflict: one task
    same = body.rstrip() + '\n        anchor_fallback = "clip"\n'
    stage, ctx = _verify_stage(load_config(_config(tmp_path, same)))
    assert len(stage.tasks(ctx)) == 1


@needs_shipped
def test_a_missing_anchor_fallback_is_refused_with_the_flag_that_fixes_it(tmp_path):
    """Was 'verify: anchor fallback None contradicts the agent's metadata': the shipped pwl/hyp agents
    record ``anchor_fallback: "clip"``, and ``sdab verify --enforce pwl`` without the new flag told
    the user about a Python None, not about ``--anchor-fallback clip``."""
    from sdab_verify import spec as specs
    from sdab_verify.verify import verify_agent

    agent = _copy_agent("bsac_pwl_seed0", tmp_path)
    with pytest.raises(SdabError) as err:
        verify_agent(agent, specs.load("pendulum-stabilize"), budget_s=5, enforce="pwl")
    message = str(err.value)
    assert "--anchor-fallback clip" in message and "None" not in message and "\n" not in message


@needs_shipped
def test_the_default_config_does_not_fail_an_agents_folder_without_a_lin_agent(tmp_path):
    """Over-broad (a usability regression of dc6982f; fixed by db722c7's ``missing_ok``): ``sdab certify
    --agents DIR`` with the packaged default, DIR holding only ``sdab train --rescale hyp`` agents
    (audited fine, enforced), FAILED with
    "no evidence: verify.agents[0] (enforce lin, required) matches no agent" -- the default config
    asks for a lin agent the user never trained; before, the stage was skipped with a note, and the
    audit stage still lists its unmatched entries under skipped. A required entry the *user* wrote
    (an explicit path or pattern) that matches nothing should fail; an entry of the packaged
    default whose ``{agents}`` pattern matches nothing should be noted as skipped (or the default
    gains pwl/hyp verify entries with ``anchor_fallback = "clip"`` and only a folder none of them
    matches fails, as the audit stage's empty-folder rule)."""
    _copy_agent("bsac_hyp_seed0", tmp_path / "agents" / "pendulum" / "pendulum-stabilize")
    stage, ctx = _verify_stage(load_config(None, {"agents_dir": str(tmp_path / "agents")}))
    stage.tasks(ctx)
    failing = [e for e in stage.entries(ctx) if e["required"] and not e["passed"]]
    assert failing == [], failing[0]["reason"]


_METHOD_OF_NON_EMPTY = (
    "from sdab_verify import check, spec\n"
    "r = check.check(spec.load('pendulum-stabilize'), 'lin', env=False, time_budget=60)\n"
    "print(r.verdict('non-empty[0]').verdict, '|', r.verdict('non-empty[0]').method)\n"
)


@pytest.mark.slow
def test_the_shipped_non_empty_proof_needs_no_nonlinear_solver():
    """`make demo` (the packaged default certify, --agents reports/agents) FAILED on this 2-core
    machine under load: check/pendulum-stabilize/lin non-empty[0] unknown, its 10 s budget spent.
    Before 32cb5d9 the float32 part of non-empty was proved by interval reasoning alone (under every
    PYTHONHASHSEED tried); now, under PYTHONHASHSEED 2..5, three witness queries come back unknown
    and the narrow-interval goal needs z3-nra (~6 s of solver time on a loaded machine, against a
    10 s budget). Cause: a_U = Piecewise((-19/10, ..), (-(19/3)*sin_theta, ..), (2, True)) does not
    round in order around the witness 2 as a whole (its first two cases are not doubles), so
    every case gets the error-bound margin -- also the case a_U = 2, which is exact. A per-case
    margin keeps the old, cheap proof: in ``dtype_gap._inside``, subtract from ``high - w`` (``w - low``
    likewise) ``M = Piecewise((0 if rounds_in_order(v, w, below=False) else margin, c) for v, c in
    high.args)`` (recursively; ``margin`` as now) -- tried: proved by interval reasoning alone under
    PYTHONHASHSEED=2. Sound for the same reason the whole-Piecewise rule is: the case taken is the
    prover view's (FloatDecided) business, and the margin of the whole bounds every case's error."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONHASHSEED": "2"}
    out = subprocess.run([sys.executable, "-c", _METHOD_OF_NON_EMPTY], env=env, capture_output=True, text=True)
    verdict, method = out.stdout.strip().splitlines()[-1].split(" | ")
    assert verdict == "proved" and "z3" not in method, method


@pytest.mark.parametrize(
    "entry",
    [
        'glob = "{agents}/*/*/*_lin_seed*.zip"\nenforce = "lin"\nanchor_fallback = "clip"',  # fallback on lin
        'glob = "{agents}/*/*/*_lin_seed*.zip"\nenforce = "lni"',  # a misspelt rescaler
        'agent = "no/such/agent.zip"\nspec = "pendulum-stabilize"\nenforce = "lin"',
    ],
    ids=["fallback-on-lin", "misspelt-rescaler", "missing-file"],
)
def test_a_malformed_verify_entry_is_bad_input_before_any_stage_runs_and_named_as_itself(tmp_path, entry, monkeypatch):
    """Was: ``sdab certify`` ran the prove and check stages (23 s here) before refusing a malformed
    ``[[verify.agents]]`` entry, and the one-line error named it ``audit.agents[0]`` (the verify
    stage resolves its entries through the audit's resolver on a one-entry copy): a user looking
    for their mistake in [[audit.agents]] found nothing there. The entries are checked when the
    campaign starts, and the message names ``verify.agents[1]``."""
    from sdab_verify.certify import certify

    body = """
        [[check]]
        spec = "pendulum-stabilize"
        rescale = ["lin"]
        [[verify.agents]]
        glob = "{agents}/*/*/*_lin_seed*.zip"
        enforce = "lin"
        [[verify.agents]]
    """
    path = _config(tmp_path, textwrap.dedent(body) + entry + "\n")
    (tmp_path / "agents").mkdir()
    cfg = load_config(path, {"agents_dir": str(tmp_path / "agents")})

    def no_stage(*args, **kwargs):
        raise AssertionError("a stage started before the entries were checked")

    monkeypatch.setattr("sdab_verify.certify.campaign.make_backend", no_stage)
    with pytest.raises(SdabError, match=r"verify\.agents\[1\]") as err:
        certify(cfg, quiet=True)
    assert "audit.agents" not in str(err.value)
