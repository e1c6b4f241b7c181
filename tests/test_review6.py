"""Review round 6 (H-W): fresh-eyes review of the round's commits (b0dff4b..).

Each test is either a regression test of a fix made here (H-T's files: loading/, audit/, zoo,
traces) or an ``xfail(strict=True)`` naming a bug in a file another helper owns (the recipe is in
the review report); each asserts first that its input is what the fuzzer / SB3 / the tool writes,
so it cannot pass vacuously.
"""

from __future__ import annotations

import copy
import json

import pytest

from sdab_verify.errors import SdabError


# -- sdab certify --replay: a malformed case file read as "still fails" (exit 1) ------------------------
# b8a2967 / d4f2ac0 (fuzz/replay_checks.py) promise that a case file is input: "never 'still fails' /
# 'no longer fails' read from a malformed case". A field the checks do not look at still reaches the
# replay, whose error event then reads as "still fails".
def _genuine_case(kind: str) -> dict:
    from hypothesis import find, settings

    from sdab_verify import strategies as sst

    quiet = settings(database=None, derandomize=True)
    kinds = ["mlp"] if kind == "mlp" else ["adversarial"]
    strategy = sst.rollouts("pendulum-stabilize", horizon=3, max_envs=1, kinds=kinds)
    return find(strategy, lambda c: c.policy.kind == kind and c.horizon >= 1, settings=quiet).to_json()


def _replay(tmp_path, case: dict):
    from sdab_verify.certify.cli import replay_case

    path = tmp_path / "case.json"
    path.write_text(json.dumps({"case": case}))
    return replay_case(path)


@pytest.mark.xfail(
    strict=True,
    reason="fuzz/replay_checks._require_replayable_policy checks only the length of policy.obs_low / "
    "obs_high: strings or nulls there make the replay's MLP raise at its first step (an 'error' event), "
    "read as 'still fails' (exit 1) instead of bad input (exit 2)",
)
@pytest.mark.parametrize("entries", [["a", "b", "c"], [None, None, None], [[1.0], [2.0], [3.0]]])
def test_review6_mlp_case_with_non_numeric_domain_is_bad_input(tmp_path, entries):
    case = _genuine_case("mlp")
    assert not _replay(tmp_path, case).failed  # as the fuzzer wrote it: replays, no failure
    case["policy"]["obs_low"] = entries
    with pytest.raises(SdabError, match="policy.obs_low") as info:
        _replay(tmp_path, case)
    assert info.value.exit_code == 2


@pytest.mark.xfail(
    strict=True,
    reason="fuzz/replay_checks does not require policy.dtype (every emitter case the fuzzer writes has "
    "it): without it the emitter raises KeyError('dtype') at its first step, read as 'still fails' (exit 1)",
)
@pytest.mark.parametrize("kind", ["constant", "cycle"])
def test_review6_emitter_case_without_its_dtype_is_bad_input(tmp_path, kind):
    case = _genuine_case(kind)
    assert "dtype" in case["policy"]
    assert not _replay(tmp_path, case).failed  # as the fuzzer wrote it: replays, no failure
    tampered = copy.deepcopy(case)
    del tampered["policy"]["dtype"]
    with pytest.raises(SdabError, match="dtype") as info:
        _replay(tmp_path, tampered)
    assert info.value.exit_code == 2
