"""Review: a checkpoint written before ``spec_built_hash`` was recorded (the background queue's,
/root/sdab-campaign) still resumes -- its source hash is compared as before; a recorded built hash
that differs is still another run."""

from __future__ import annotations

import json

import pytest

from sdab_verify.errors import SdabError
from sdab_verify.train import TrainRun

TINY = {"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}


def _checkpointed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    stem = tmp_path / "agents" / "sac_none_seed0"
    TrainRun(
        "Pendulum-v1", "pendulum-avoid", "sac", "none", 100, 0, out=stem, checkpoint_every=100, overrides=TINY
    ).run()
    (ckpt,) = (tmp_path / "runs").glob("sac_none_seed0-*/checkpoint.json")
    stem.with_suffix(".json").unlink()  # not finished: the next run resumes from the checkpoint
    return stem, ckpt


def _resume(stem):
    return TrainRun("Pendulum-v1", "pendulum-avoid", "sac", "none", 200, 0, out=stem, overrides=TINY).run()


def test_a_checkpoint_without_a_built_hash_resumes(tmp_path, monkeypatch):
    stem, ckpt = _checkpointed(tmp_path, monkeypatch)
    saved = json.loads(ckpt.read_text())
    del saved["spec_built_hash"]  # what every checkpoint written before commit 49de06c holds
    ckpt.write_text(json.dumps(saved))
    assert _resume(stem)["steps"] == 200


def test_a_checkpoint_with_another_built_hash_is_another_run(tmp_path, monkeypatch):
    stem, ckpt = _checkpointed(tmp_path, monkeypatch)
    saved = json.loads(ckpt.read_text())
    saved["spec_built_hash"] = "0" * 64
    ckpt.write_text(json.dumps(saved))
    with pytest.raises(SdabError, match="belongs to another run"):
        _resume(stem)
