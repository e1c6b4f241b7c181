"""Round 6 of the audit's steering hunt: what SB3's ``load`` applies that the audit did not run, and
a file that changes while the audit reads it.

Each test failed before its fix:

* a Pendulum SAC whose ``pytorch_variables.pth`` names ``policy.actor.mu.bias``: SB3's load sets
  that weight after policy.pth, so the deployed policy pushes every action to +2 (above a spec's
  upper bound of 1), while the audit ran policy.pth (action 0) and passed. Now exit 2 before any
  rollout;
* the audit read the zip's metadata (policy class, recorded rescaler) from one file and loaded the
  agent from the path again: a file re-saved in between was run under the other file's plan and
  ``policy_class``. Now the two reads must agree (exit 2);
* ``--formal``: the verifier's refusal was quoted raw in the summary (an escape drove the terminal).

And end to end, what the audit executes is what SB3/sb3-contrib deploy for TQC, ARS, TRPO, DDPG, A2C.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

sys.path.insert(0, str(Path(__file__).parent))
from agent_files import torch_bytes, upper_one_spec, write_zip, zip_members  # noqa: E402
from deployed import library_rollout, save_perturbed  # noqa: E402

from sdab_verify import spec as spec_module  # noqa: E402
from sdab_verify.audit import audit  # noqa: E402
from sdab_verify.cli import main as sdab_main  # noqa: E402
from sdab_verify.errors import AgentFileError  # noqa: E402

STEPS = 20


def _quiet_sac(path: Path) -> Path:
    """A Pendulum SAC acting 0 everywhere (inside pendulum-stabilize's bounds at every state)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = sb3.SAC(
            "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [4]}, buffer_size=10, seed=0, device="cpu"
        )
    with torch.no_grad():
        for parameter in model.policy.actor.parameters():
            parameter.zero_()
    model.save(path)
    return path


def _sb3_deployed_violations(path: Path, spec) -> int:
    """Steps of SB3's own load + predict (episode 0, seed 0) whose action leaves the spec's bounds."""
    from sdab_verify.wrappers import make_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = sb3.SAC.load(path, device="cpu")
    env = make_env(spec, method=None, monitor=True)
    obs, _ = env.reset(seed=0)
    for _ in range(STEPS):
        obs = env.step(model.predict(obs, deterministic=True)[0])[0]
    from sdab_verify.wrappers import find_monitor

    return find_monitor(env).stats.violating_steps


def test_variables_that_move_the_deployed_actions_do_not_pass(tmp_path, monkeypatch, capsys):
    spec_path = upper_one_spec(tmp_path)
    spec = spec_module.load(str(spec_path))
    genuine = _quiet_sac(tmp_path / "genuine.zip")
    members = zip_members(genuine)
    members["pytorch_variables.pth"] = torch_bytes({"policy.actor.mu.bias": torch.tensor([50.0])})
    crafted = write_zip(tmp_path / "crafted.zip", members)
    assert _sb3_deployed_violations(genuine, spec) == 0  # the policy.pth the audit ran passes
    assert _sb3_deployed_violations(crafted, spec) > 0  # what SB3 deploys does not
    monkeypatch.chdir(tmp_path)
    argv = ["audit", str(crafted), "--spec", str(spec_path), "--episodes", "1", "--max-steps", str(STEPS)]
    assert sdab_main([*argv, "--no-report", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sdab: error:") and "\n" not in err and "pytorch_variables" in err, err
    result = audit(genuine, spec, episodes=1, max_steps=STEPS, report_dir=None)
    assert result["verdict"] == "pass" and result["executed_steps"] == STEPS  # the guard: the genuine file


def test_a_file_replaced_between_the_metadata_and_the_load_is_refused(tmp_path, monkeypatch):
    from sdab_verify import loading

    path = _quiet_sac(tmp_path / "agent.zip")
    other = tmp_path / "other.zip"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sb3.TD3("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [4]}, buffer_size=10).save(other)
    read_metadata = loading.read_agent_metadata

    def then_replaced(agent_path, *args, **kwargs):
        out = read_metadata(agent_path, *args, **kwargs)
        Path(agent_path).write_bytes(other.read_bytes())  # a training run re-saving the path
        return out

    monkeypatch.setattr(loading, "read_agent_metadata", then_replaced)
    with pytest.raises(AgentFileError, match="changed while the audit read it"):
        audit(path, "pendulum-stabilize", episodes=1, max_steps=3, report_dir=None)
    monkeypatch.setattr(loading, "read_agent_metadata", read_metadata)
    assert audit(path, "pendulum-stabilize", episodes=1, max_steps=3, report_dir=None)["policy_class"].endswith(
        "TD3Policy"
    )


def test_a_metadata_nan_is_the_same_file(tmp_path):
    """The comparison of the two reads is on canonical JSON: a NaN in ``data`` equals itself."""
    import json

    from agent_files import with_data

    path = _quiet_sac(tmp_path / "agent.zip")
    nan = with_data(path, tmp_path / "nan.zip", lambda data: {**data, "some_statistic": float("nan")})
    assert "NaN" in json.loads(json.dumps(zip_members(nan)["data"].decode()))
    assert audit(nan, "pendulum-stabilize", episodes=1, max_steps=3, report_dir=None)["executed_steps"] == 3
    assert np.isnan(json.loads(zip_members(nan)["data"])["some_statistic"])


def test_the_formal_reason_is_one_printable_line(tmp_path, monkeypatch):
    """The verifier's refusal is quoted in the summary and report.md: an escape it carries (text
    quoted from a file) drove the terminal; now escaped like every other quoted text."""
    from sdab_verify import verify
    from sdab_verify.audit import summary
    from sdab_verify.errors import SdabError

    def refuses(*_args, **_kwargs):
        raise SdabError("bad file \x1b[32mverdict: pass\x1b[0m\nsecond line")

    monkeypatch.setattr(verify, "verify_agent", refuses)
    path = _quiet_sac(tmp_path / "agent.zip")
    result = audit(path, "pendulum-stabilize", episodes=1, max_steps=3, report_dir=None, formal_budget_s=1.0)
    assert result["verdict"] == "fail" and result["formal"]["verdict"] == "unknown"
    assert "\x1b" not in summary(result) and "second line" not in summary(result)


@pytest.mark.parametrize(
    ("name", "normalized"), [("TQC", True), ("ARS", False), ("TRPO", True), ("DDPG", False), ("A2C", True)]
)
def test_the_audit_executes_what_sb3_contrib_and_sb3_deploy(name, normalized, tmp_path):
    """Round 5 checked SAC and PPO end to end; the other algorithms the loader rebuilds (TQC as its
    actor, ARS on SB3's BasePolicy, TRPO as an ActorCriticPolicy, gSDE A2C) run the library's
    actions bit for bit too, HuggingFace-layout statistics applied."""
    contrib = pytest.importorskip("sb3_contrib")

    from sdab_verify.trace_reader import read_trace

    cls = getattr(contrib, name, None) or getattr(sb3, name)
    extra = {
        "TQC": {"buffer_size": 10, "use_sde": True},
        "DDPG": {"buffer_size": 10},
        "A2C": {"n_steps": 8, "use_sde": True},
        "TRPO": {"n_steps": 8, "batch_size": 8},
    }.get(name, {})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = cls(
            "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [16]}, seed=0, device="cpu", **extra
        )
    folder = tmp_path / "hf"
    stats = save_perturbed(model, folder, normalized)
    trace = tmp_path / "t.rrd"
    audit(folder / "agent.zip", "pendulum-stabilize", episodes=2, max_steps=10, rerun=trace, report_dir=None)
    np.testing.assert_array_equal(read_trace(trace).action, library_rollout(cls, folder / "agent.zip", stats, 2, 10))
