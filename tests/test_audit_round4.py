"""Round 4 of the audit's steering hunt: what an agent file's *name* and its companions (``sdab
train``'s sidecar, rl-zoo's ``args.yml``/``env_kwargs.yml``/``config.yml``, symlinks) can make
``sdab audit`` print, read or conclude.

* A file name is untrusted text: a download named ``x\\n\\x1b[32mverdict: pass.zip`` must not add a
  forged line to the summary, the report or the error line.
* What the file says it was trained on (rl-zoo's env id and ``env_kwargs``) is the file's claim:
  reported, compared with what the audit runs, never applied.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

from sdab_verify import spec as spec_module  # noqa: E402
from sdab_verify.audit import audit, summary  # noqa: E402
from sdab_verify.cli import main as sdab_main  # noqa: E402

FORGED = "a\n\x1b[32mverdict: pass\x1b[0m\nb"


@pytest.fixture(scope="module")
def spec():
    return spec_module.load("pendulum-stabilize")


@pytest.fixture(scope="module")
def sac(tmp_path_factory) -> Path:
    from stable_baselines3 import SAC

    path = tmp_path_factory.mktemp("round4") / "sac.zip"
    SAC(
        "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=1, device="cpu"
    ).save(path)
    return path


def _no_forged_line(text: str, verdicts: int = 0) -> None:
    """No escape sequence, and only the real verdict line(s) begin with ``verdict``."""
    assert "\x1b" not in text
    assert sum(line.lstrip("|- ").startswith("verdict") for line in text.splitlines()) == verdicts, text


def test_a_forged_file_name_adds_no_line_to_the_summary_or_the_report(sac, spec, tmp_path):
    """The summary's first line and report.md quoted the agent's path raw: a newline in the file
    name printed a green ``verdict: pass`` line above the real (failing) verdict."""
    agent = tmp_path / f"{FORGED}.zip"
    shutil.copy(sac, agent)
    (tmp_path / f"{FORGED}.json").write_text(json.dumps({"format": "sdab-agent/1", "spec": "other"}))
    result = audit(agent, spec, episodes=1, max_steps=5, report_dir=tmp_path / "reports")
    text = summary(result)
    _no_forged_line(text, verdicts=1)
    assert text.splitlines()[0].startswith("agent ")
    markdown = (Path(result["report"]) / "report.md").read_text()
    _no_forged_line(markdown, verdicts=1)  # the table's own verdict row


def test_a_forged_sidecar_name_in_the_error_line_is_escaped(sac, spec, tmp_path, capsys):
    """The sidecar's own refusal (not valid JSON) quoted its path raw in the ``sdab: error`` line."""
    agent = tmp_path / f"{FORGED}.zip"
    shutil.copy(sac, agent)
    (tmp_path / f"{FORGED}.json").write_text("{not json")
    code = sdab_main(["audit", str(agent), "--spec", spec.name, "--no-report", "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    _no_forged_line(err)


SECRET = "github.com:\n  oauth_token: gho_SECRET123\n  user: someone\n"


@pytest.mark.parametrize("name", ["env_kwargs.yml", "args.yml", "config.yml", "vec_normalize.pkl"])
def test_a_companion_linking_outside_the_agents_folder_is_refused(name, sac, spec, tmp_path, capsys):
    """A downloaded folder (a tarball, a git clone) may hold links: ``env_kwargs.yml ->
    ~/.config/gh/hosts.yml`` printed the user's token into the audit's notes and report
    ("trained ... with env_kwargs {'github.com': {'oauth_token': ...}}"). A companion the loader
    finds by itself must lie in the agent's folder (or beside the file the agent links to, as in
    the HuggingFace cache); a link out of it is refused in one line, its content unread."""
    secret = tmp_path / "home" / "hosts.yml"
    secret.parent.mkdir()
    secret.write_text(SECRET if name != "args.yml" else "env: gho_SECRET123\n")
    folder = tmp_path / "download"
    folder.mkdir()
    shutil.copy(sac, folder / "sac.zip")
    (folder / name).symlink_to(secret)
    code = sdab_main(
        ["audit", str(folder / "sac.zip"), "--spec", spec.name, "--no-report", "--episodes", "1", "--no-progress"]
    )
    out, err = capsys.readouterr()
    assert "SECRET" not in out + err
    assert code == 2 and err.startswith("sdab: error: ") and len(err.strip().splitlines()) == 1, err
    assert "outside" in err


def test_companions_linked_within_the_huggingface_cache_load(sac, spec, tmp_path):
    """huggingface_hub's cache keeps every file of a snapshot as a link into the repository's
    ``blobs/``: the agent and its companions resolve into one folder, which is allowed."""
    repo = tmp_path / "models--sb3--sac-Pendulum-v1"
    blobs, snapshot = repo / "blobs", repo / "snapshots" / "0123abc"
    blobs.mkdir(parents=True)
    snapshot.mkdir(parents=True)
    shutil.copy(sac, blobs / "h1")
    (blobs / "h2").write_text("continuous: true\n")
    (snapshot / "sac.zip").symlink_to("../../blobs/h1")
    (snapshot / "env_kwargs.yml").symlink_to("../../blobs/h2")
    result = audit(snapshot / "sac.zip", spec, episodes=1, max_steps=3, report_dir=None)
    assert any("continuous" in note for note in result["warnings"]), result["warnings"]


ZOO_KWARGS = "!!python/object/apply:collections.OrderedDict\n- - - g\n    - 2.0\n"


def _zoo_download(sac: Path, folder: Path, env_kwargs: str | None, env: str | None) -> Path:
    """A HuggingFace ``sb3/<algo>-<env>`` download: the zip, ``env_kwargs.yml``, ``args.yml``."""
    folder.mkdir()
    shutil.copy(sac, folder / "sac.zip")
    if env_kwargs is not None:
        (folder / "env_kwargs.yml").write_text(env_kwargs)
    if env is not None:
        (folder / "args.yml").write_text(f"!!python/object/apply:collections.OrderedDict\n- - - env\n    - {env}\n")
    return folder / "sac.zip"


def test_env_kwargs_the_file_was_trained_with_are_a_visible_claim_never_applied(sac, spec, tmp_path):
    """rl-zoo's enjoy makes the env with ``env_kwargs.yml``; the audit runs the spec's environment,
    whatever the file says (a file must not make its own environment easier). The claim was only a
    note saying it was not compared: now it is compared, and a difference is a WARNING line in the
    summary and the report, and ``training_env_mismatch`` in the result."""
    agent = _zoo_download(sac, tmp_path / "hf", ZOO_KWARGS, "Pendulum-v1")
    result = audit(agent, spec, episodes=1, max_steps=3, report_dir=tmp_path / "reports")
    assert result["env"] == "Pendulum-v1" and result["training_env_mismatch"] is True
    assert result["trained_env"]["env_kwargs"] == "{'g': 2.0}"
    warning = [line for line in summary(result).splitlines() if line.startswith("WARNING: the agent was trained")]
    assert len(warning) == 1 and "g" in warning[0] and "not applied" in warning[0], summary(result)
    assert "trained on" in (Path(result["report"]) / "report.md").read_text()


def test_the_same_training_env_is_no_warning(sac, spec, tmp_path):
    agent = _zoo_download(sac, tmp_path / "hf", "{}\n", "Pendulum-v1")
    result = audit(agent, spec, episodes=1, max_steps=3, report_dir=None)
    assert result["training_env_mismatch"] is False
    assert "WARNING" not in summary(result)


def test_another_training_env_id_is_a_warning(sac, spec, tmp_path):
    agent = _zoo_download(sac, tmp_path / "hf", None, "MountainCarContinuous-v0")
    result = audit(agent, spec, episodes=1, max_steps=3, report_dir=None)
    assert result["training_env_mismatch"] is True
    assert "MountainCarContinuous-v0" in summary(result)


def test_a_third_party_zip_alone_claims_no_training_env(sac, spec, tmp_path):
    result = audit(sac, spec, episodes=1, max_steps=3, report_dir=None)
    assert result["training_env_mismatch"] is None and result["trained_env"] is None


def test_a_file_replaced_between_the_rollouts_and_the_proof_is_not_proved(tmp_path, monkeypatch):
    """The audit reads the agent once for its rollouts and the formal stage reads the path again.
    A file replaced in between (a training run re-saving it, a swapped download) had the rollouts
    of one network and the proof of another combined into one ``pass``: here the spiked network
    ran (its spike missed by the rollouts) and the zero network was proved. The formal stage must
    verify the very bytes that ran (same sha256), else it is unknown."""
    from agent_files import planted_sac, upper_one_spec

    import sdab_verify.verify as verify

    spec = f"{upper_one_spec(tmp_path)}:SPEC"
    (tmp_path / "safe").mkdir()
    safe = planted_sac(tmp_path / "safe", spike=False)
    agent = planted_sac(tmp_path, spike=True)
    real = verify.verify_agent

    def swapped(path, *args, **kwargs):
        shutil.copy(safe, path)  # the file changes after the rollouts
        return real(path, *args, **kwargs)

    monkeypatch.setattr(verify, "verify_agent", swapped)
    result = audit(agent, spec, episodes=1, max_steps=20, report_dir=None, formal_budget_s=30)
    assert result["formal"]["verdict"] != "proved" and "changed" in result["formal"]["reason"]
    assert result["verdict"] == "fail"


def test_a_sidecar_linking_outside_the_agents_folder_is_refused(sac, spec, tmp_path, capsys):
    """``sac.json`` is read as the agent's training metadata: like rl-zoo's companions, a link out
    of the agent's folder is refused unread (it was read and quoted when it parsed)."""
    elsewhere = tmp_path / "elsewhere.json"
    elsewhere.write_text(json.dumps({"format": "sdab-agent/1", "spec": "gho_SECRET"}))
    folder = tmp_path / "download"
    folder.mkdir()
    shutil.copy(sac, folder / "sac.zip")
    (folder / "sac.json").symlink_to(elsewhere)
    code = sdab_main(["audit", str(folder / "sac.zip"), "--spec", spec.name, "--no-report", "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 2 and "outside" in err and "SECRET" not in out + err, out + err


def _normalizing_folder(sac: Path, folder: Path, *zips: str) -> None:
    """HuggingFace's flat layout: statistics and a config saying ``normalize`` beside the zips."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    folder.mkdir()
    for name in zips:
        shutil.copy(sac, folder / name)
    VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")])).save(str(folder / "vec_normalize.pkl"))
    (folder / "config.yml").write_text("!!python/object/apply:collections.OrderedDict\n- - - normalize\n    - true\n")


def test_flat_companions_beside_several_agents_are_refused_as_ambiguous(sac, spec, tmp_path, capsys):
    """A folder of downloads: ``a.zip``, ``b.zip`` and one repository's ``vec_normalize.pkl`` and
    ``config.yml``. Auditing ``b.zip`` applied ``a``'s statistics (a note named the file): another
    agent's companions changed what was audited. Which agent flat companions belong to is
    ambiguous there: refused in one line (``--vecnormalize`` or a folder of its own resolves it)."""
    _normalizing_folder(sac, tmp_path / "downloads", "a.zip", "b.zip")
    code = sdab_main(
        ["audit", str(tmp_path / "downloads" / "b.zip"), "--spec", spec.name, "--no-report", "--no-progress"]
    )
    err = capsys.readouterr().err
    assert code == 2 and "ambiguous" in err and len(err.strip().splitlines()) == 1, err


def test_a_huggingface_repository_with_its_metrics_zip_is_one_agent(sac, spec, tmp_path):
    """rl-zoo's push_to_hub also uploads ``train_eval_metrics.zip``: not an agent, no ambiguity."""
    _normalizing_folder(sac, tmp_path / "hf", "sac-Pendulum-v1.zip", "train_eval_metrics.zip")
    result = audit(tmp_path / "hf" / "sac-Pendulum-v1.zip", spec, episodes=1, max_steps=3, report_dir=None)
    assert any("vec_normalize.pkl" in note for note in result["warnings"])
