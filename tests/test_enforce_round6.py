"""Round 6 of the enforcement hunt: training and deployment.

Classes found (each test fails on the code before its fix):

* ``sdab train`` resumed a checkpoint after the rescaler's *map* changed (a σ fix between sessions):
  the replay buffer held transitions the old map executed, the new ones another map's, one agent
  trained on two enforcements -> the resume identity records what the rescaler executes on fixed
  probes (``rescaler_fingerprint``), and a checkpoint of another map belongs to another run.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from sdab_verify import rescale as rescale_module
from sdab_verify.errors import SdabError
from sdab_verify.train import TrainRun, rescaler_fingerprint

TINY = {"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}


# ---- a checkpoint of another rescaler map ------------------------------------------------------
def _checkpointed(tmp_path, monkeypatch, rescale="lin"):
    monkeypatch.chdir(tmp_path)
    stem = tmp_path / "agents" / f"bsac_{rescale}_seed0"
    TrainRun(
        "Pendulum-v1", "pendulum-avoid", "bsac", rescale, 100, 0, out=stem, checkpoint_every=100, overrides=TINY
    ).run()
    (ckpt,) = (tmp_path / "runs").glob(f"bsac_{rescale}_seed0-*/checkpoint.json")
    stem.with_suffix(".json").unlink()  # not finished: the next run resumes from the checkpoint
    return stem, ckpt


def _resume(stem, rescale="lin"):
    return TrainRun("Pendulum-v1", "pendulum-avoid", "bsac", rescale, 200, 0, out=stem, overrides=TINY).run()


def _shifted(real):
    """A planted change of σ: every executed action a hair towards the lower bound (still inside)."""

    def rescale(x, low, high, *args, **kwargs):
        y = real(x, low, high, *args, **kwargs)
        return np.maximum(np.asarray(low, y.dtype), y - np.asarray(1e-3, y.dtype) * (y - np.asarray(low, y.dtype)))

    return rescale


def test_a_checkpoint_of_another_rescaler_map_is_another_run(tmp_path, monkeypatch):
    stem, ckpt = _checkpointed(tmp_path, monkeypatch)
    assert json.loads(ckpt.read_text())["rescaler_fingerprint"] == rescaler_fingerprint("lin")
    monkeypatch.setattr(rescale_module, "rescale", _shifted(rescale_module.rescale))
    with pytest.raises(SdabError, match="belongs to another run.*rescaler_fingerprint"):
        _resume(stem)


def test_a_checkpoint_of_the_same_map_or_without_a_fingerprint_resumes(tmp_path, monkeypatch):
    """The twin, and the background queue's checkpoints (written before the fingerprint)."""
    stem, ckpt = _checkpointed(tmp_path, monkeypatch)
    saved = json.loads(ckpt.read_text())
    del saved["rescaler_fingerprint"]
    ckpt.write_text(json.dumps(saved))
    assert _resume(stem)["steps"] == 200


def test_the_fingerprint_tells_the_maps_and_fallbacks_apart():
    prints = {(m, f): rescaler_fingerprint(m, f) for m in ("lin", "pwl", "hyp", "clip") for f in (None, "clip")}
    assert len(set(prints.values())) == len(prints) and rescaler_fingerprint(None) is None
    assert rescaler_fingerprint("hyp", "clip") == rescaler_fingerprint("hyp", "clip")  # deterministic
