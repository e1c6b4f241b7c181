"""Round 6 of the enforcement hunt: training and deployment.

Classes found (each test fails on the code before its fix):

* ``sdab train`` resumed a checkpoint after the rescaler's *map* changed (a σ fix between sessions):
  the replay buffer held transitions the old map executed, the new ones another map's, one agent
  trained on two enforcements -> the resume identity records what the rescaler executes on fixed
  probes (``rescaler_fingerprint``), and a checkpoint of another map belongs to another run.
"""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import sympy as sp

from sdab_verify import rescale as rescale_module
from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec
from sdab_verify.train import TrainRun, rescaler_fingerprint
from sdab_verify.wrappers import BoundedActionWrapper, BoundsMonitor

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


# ---- an observation edited in place outside the enforcement -----------------------------------
class _Float64State(gym.Env):
    """Observation = a copy of its float64 state (4.0), which never changes; records the actions."""

    def __init__(self, obs_dtype=np.float64, obs_shape=(1,)):
        self.action_space = gym.spaces.Box(-5, 5, (1,), np.float32)
        self.observation_space = gym.spaces.Box(-10, 10, obs_shape, obs_dtype)
        self.obs_dtype, self.obs_shape, self.executed = obs_dtype, obs_shape, []

    def _obs(self):
        return np.full(self.obs_shape, 4.0, self.obs_dtype)

    def reset(self, *, seed=None, options=None):
        return self._obs(), {}

    def step(self, action):
        self.executed.append(float(action[0]))
        return self._obs(), 0.0, False, False, {}


class _InPlace(gym.ObservationWrapper):
    """A wrapper outside the enforcement that normalizes the observation in place."""

    def observation(self, obs):
        obs *= 0.1
        return obs


@pytest.mark.parametrize("obs_dtype, obs_shape", [(np.float64, (1,)), (np.float64, (1, 1)), (np.float32, (1, 1))])
@pytest.mark.parametrize("method", ["lin", "pwl", "hyp", "clip"])
def test_an_observation_edited_in_place_outside_does_not_move_the_bounds(obs_dtype, obs_shape, method):
    """The enforcement and the monitor kept a float64 observation by reference (a flat float32 one
    was converted, hence a copy): editing it in place outside moved both to another state, and at
    the true state 4.0 (a_L = 0.4) the enforcement executed 0.04, with 0 violations counted."""
    x = sp.Symbol("x", real=True)
    spec = Spec(
        name="t", env_id="T", obs=[x], obs_low=[-10], obs_high=[10], act_low=[-5], act_high=[5],
        lower=[x / 10], upper=[x / 10 + 0.5], anchor=[x / 10 + 0.25],
    )  # fmt: skip
    inner = _Float64State(obs_dtype, obs_shape)
    env = _InPlace(BoundedActionWrapper(BoundsMonitor(inner, spec), spec, method))
    env.reset()
    for a in (-1.0, 0.0, 1.0, -1.0):
        env.step(np.array([a], np.float32))
    assert all(0.4 <= a <= 0.9 for a in inner.executed), inner.executed
    assert env.env.env.stats.steps == 4 and env.env.env.stats.violations == 0


def test_a_monitor_alone_checks_the_true_state_after_an_in_place_edit():
    """An unconstrained agent's action 0.2 is outside the true state's [0.4, 0.9]: the monitor alone,
    under the same wrapper, checked it against the edited state's [0.04, 0.54] and counted nothing."""
    x = sp.Symbol("x", real=True)
    spec = Spec(
        name="t", env_id="T", obs=[x], obs_low=[-10], obs_high=[10], act_low=[-5], act_high=[5],
        lower=[x / 10], upper=[x / 10 + 0.5],
    )  # fmt: skip
    env = _InPlace(BoundsMonitor(_Float64State(), spec))
    env.reset()
    env.step(np.array([0.2], np.float32))  # inside [0.04, 0.54], outside the true [0.4, 0.9]
    env.step(np.array([0.2], np.float32))
    assert env.env.stats.violations == 2


# ---- a session killed between its final evaluation and its metadata ---------------------------
def test_a_resume_at_the_final_step_reuses_the_logged_final_evaluation(tmp_path, monkeypatch):
    """The resumed session evaluated t = T a second time: the eval log had one timestep twice, which
    ``sdab report`` refuses as unreadable (and the two copies weighed twice in every mean)."""
    from sdab_verify.reproduction.runs import load_run

    monkeypatch.chdir(tmp_path)
    stem = tmp_path / "agents" / "pendulum" / "pendulum-avoid" / "bsac_lin_seed0"
    kwargs = dict(out=stem, checkpoint_every=100, eval_every=100, eval_episodes=1, overrides=TINY)
    TrainRun("Pendulum-v1", "pendulum-avoid", "bsac", "lin", 200, 0, **kwargs).run()
    before = stem.with_suffix(".eval.jsonl").read_text()
    for suffix in (".json", ".zip"):  # killed after the final evaluation and checkpoint, before these
        stem.with_suffix(suffix).unlink()
    meta = TrainRun("Pendulum-v1", "pendulum-avoid", "bsac", "lin", 200, 0, **kwargs).run()
    assert stem.with_suffix(".eval.jsonl").read_text() == before  # nothing evaluated again
    assert meta["final_eval"] == json.loads(before.splitlines()[-1])
    run = load_run(stem)
    assert run.finished and run.problem is None and [e["timesteps"] for e in run.evals] == [0, 100, 200]


# ---- a wrapper under the enforcement that executes one action several times --------------------
class _PhysicsCheck(gym.Wrapper):
    """Directly on the raw env: counts the actions the physics receives outside their state's bounds."""

    def __init__(self, env, spec):
        super().__init__(env)
        self.bound_spec, self.outside, self.steps = spec, 0, 0

    def reset(self, **kwargs):
        self.obs, info = self.env.reset(**kwargs)
        return self.obs, info

    def step(self, action):
        low, high = self.bound_spec.evaluate_unguarded(np.asarray(self.obs, np.float64)[None])
        self.steps += 1
        self.outside += int(not low[0][0] <= float(action[0]) <= high[0][0])
        self.obs, *rest = self.env.step(action)
        return (self.obs, *rest)


def _repeaters():
    from stable_baselines3.common.atari_wrappers import MaxAndSkipEnv

    yield "RepeatAction", lambda env: gym.wrappers.RepeatAction(env, 5)
    yield "MaxAndSkipObservation", lambda env: gym.wrappers.MaxAndSkipObservation(env, 4)
    yield "MaxAndSkipEnv", lambda env: MaxAndSkipEnv(env, 4)


@pytest.mark.parametrize("name, layer", list(_repeaters()))
def test_a_wrapper_repeating_actions_under_the_enforcement_is_refused(name, layer):
    """Pendulum under RepeatAction(5): 33 of 1500 physics steps outside their state's bounds, the
    monitor (which saw one action per 5 steps) counted 0."""
    from sdab_verify.spec import load

    spec = load("pendulum-stabilize")
    for build in (
        lambda env: BoundedActionWrapper(env, spec, "lin"),
        lambda env: BoundsMonitor(env, spec),
        lambda env: BoundedActionWrapper(BoundsMonitor(env, spec), spec, "lin"),
    ):
        with pytest.raises(ValueError, match=f"{name} under it executes one action on several states"):
            build(layer(_PhysicsCheck(gym.make("Pendulum-v1").unwrapped, spec)))


def test_the_same_wrappers_outside_the_enforcement_keep_every_physics_step_inside():
    """The twin: outside the enforcement, each repeated step is rescaled at its own state."""
    from sdab_verify.spec import load

    spec = load("pendulum-stabilize")
    raw = _PhysicsCheck(gym.make("Pendulum-v1").unwrapped, spec)
    env = gym.wrappers.RepeatAction(BoundedActionWrapper(BoundsMonitor(raw, spec), spec, "lin"), 5)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(100):
        env.step(rng.uniform(-1, 1, 1).astype(np.float32))
    assert raw.steps == 500 and raw.outside == 0 and env.env.env.stats.steps == 500


def test_a_monitor_above_the_enforcement_is_refused():
    """BoundsMonitor(BoundedActionWrapper(env)) was accepted: the monitor checked the normalized ã
    against [a_L, a_U] -- on pendulum-stabilize's [-2, 2] box every ã in [-1, 1] is "inside", whatever
    the rescaler executed."""
    from sdab_verify.spec import load

    spec = load("pendulum-stabilize")
    with pytest.raises(ValueError, match="BoundedActionWrapper under it changes actions"):
        BoundsMonitor(BoundedActionWrapper(gym.make("Pendulum-v1"), spec, "lin"), spec)
    BoundedActionWrapper(BoundsMonitor(gym.make("Pendulum-v1"), spec), spec, "lin")  # the twin: the documented order


# ---- a reset that raises ----------------------------------------------------------------------
class _BadReset(_Float64State):
    """Its second reset moves the state to 9.0, then raises (a refused per-episode configuration)."""

    def __init__(self):
        super().__init__()
        self.resets, self.state = 0, 4.0

    def _obs(self):
        return np.array([self.state], self.obs_dtype)

    def reset(self, *, seed=None, options=None):
        self.resets += 1
        if self.resets == 2:
            self.state = 9.0
            raise SdabError("refused configuration")
        return self._obs(), {}


@pytest.mark.parametrize("method", ["lin", "clip", None])
def test_a_step_after_a_reset_that_raised_is_reset_needed(method):
    """The wrappers kept the last episode's observation: after the reset raised (the env now at 9.0,
    a_L = 0.9), a step was rescaled into the old state's [0.4, 0.9] and executed 0.4, with no
    violation counted."""
    x = sp.Symbol("x", real=True)
    spec = Spec(
        name="t", env_id="T", obs=[x], obs_low=[-10], obs_high=[10], act_low=[-5], act_high=[5],
        lower=[x / 10], upper=[x / 10 + 0.5],
    )  # fmt: skip
    inner = _BadReset()
    env = BoundsMonitor(inner, spec)
    env = env if method is None else BoundedActionWrapper(env, spec, method)
    env.reset()
    env.step(np.array([0.5 if method is None else -1.0], np.float32))
    with pytest.raises(SdabError, match="refused"):
        env.reset()
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.array([0.5 if method is None else -1.0], np.float32))
    assert len(inner.executed) == 1  # only the step before the failed reset
    env.reset()  # a reset that succeeds: stepping works again
    env.step(np.array([1.0], np.float32))
    assert len(inner.executed) == 2


# ---- rescale's dtype argument (lead, after H-U's report) ------------------------------------------
@pytest.mark.parametrize("method", ["lin", "pwl", "hyp"])
@pytest.mark.parametrize("dtype", [np.float32, np.float16, "float32"])
def test_a_numpy_dtype_for_torch_actions_is_the_same_cast_as_for_numpy(method, dtype):
    """rescale(tensor, ..., dtype=np.float32) raised a TypeError traceback in the torch cast; it now
    means the same dtype, and the tensor result is the numpy result, inside [low, high] after the cast."""
    import torch

    x = np.linspace(-1.0, 1.0, 41)
    low, high = np.full(41, 1 / 3), np.full(41, 0.7 + 1e-9)
    kw = {"anchor": np.full(41, 0.5)} if method != "lin" else {}
    want = rescale_module.rescale(x, low, high, method, dtype=dtype, **kw)
    got = rescale_module.rescale(
        torch.from_numpy(x),
        torch.from_numpy(low),
        torch.from_numpy(high),
        method,
        dtype=dtype,
        **{k: torch.from_numpy(v) for k, v in kw.items()},
    )
    assert got.numpy().dtype == want.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(got.numpy(), want)
    assert np.all((want.astype(np.float64) >= low) & (want.astype(np.float64) <= high))


@pytest.mark.parametrize("dtype", [np.int32, "bogus", np.longdouble, bool, complex, "int8"])
@pytest.mark.parametrize("backend", ["numpy", "torch", "float"])
def test_an_output_dtype_that_is_no_float_dtype_is_one_line(dtype, backend):
    """An integer output dtype raised OverflowError/RuntimeError (it would round the action outside
    [low, high]); an unknown name a TypeError."""
    import torch

    x = {"numpy": np.array([0.5]), "torch": torch.tensor([0.5]), "float": 0.5}[backend]
    for fn in (rescale_module.rescale, rescale_module.inverse):
        with pytest.raises(rescale_module.RescaleError, match="a float dtype is needed"):
            fn(x, -1.0, 2.0, "lin", dtype=dtype)
