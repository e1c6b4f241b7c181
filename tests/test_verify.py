"""sdab verify: planted bugs are never proved, proved cells survive dense sampling, no Marabou -> unknown."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec
from sdab_verify.verify import Options, verify_agent
from sdab_verify.verify.network import policy_actions
from sdab_verify.verify.search import CODES
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED, UNKNOWN, loads_strict

REPO = Path(__file__).resolve().parents[1]
AGENTS = REPO / "reports" / "agents" / "pendulum" / "pendulum-stabilize"
X0, HALF_WIDTH = 0.123456, 1e-4  # the planted bug: a spike of the action around cos_theta = X0


def _box_spec(upper: float = 1.0) -> Spec:
    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    return Spec(
        name="planted",
        env_id="Pendulum-v1",
        obs=[c, s, w],
        obs_low=[-1, -1, -8],
        obs_high=[1, 1, 8],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[sp.Integer(-2)],
        upper=[sp.nsimplify(upper)],
    )


def _sac(tmp_path: Path, name: str, set_weights) -> Path:
    """A real SB3 SAC (Pendulum spaces, net_arch [3, 3]) with hand-set actor weights, saved as a zip."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    model = SAC(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        policy_kwargs={"net_arch": [3, 3]},
        buffer_size=10,
        learning_starts=0,
        device="cpu",
        seed=0,
    )
    actor = model.policy.actor
    with torch.no_grad():
        set_weights(actor.latent_pi[0], actor.latent_pi[2], actor.mu)
    path = tmp_path / f"{name}.zip"
    model.save(path)
    return path


def _spike(l1, l2, mu) -> None:
    """pre-activation = -3 + (6/d)·tri(cos_theta), tri the hat of half-width d at X0 (peak 3: action 1.99)."""
    import torch

    d = HALF_WIDTH
    l1.weight.zero_()
    l1.weight[:, 0] = 1.0
    l1.bias.copy_(torch.tensor([-X0 + d, -X0, -X0 - d]))
    l2.weight.copy_(torch.eye(3))
    l2.bias.zero_()
    mu.weight.copy_(torch.tensor([[1.0, -2.0, 1.0]]) * (6 / d))
    mu.bias.fill_(-3.0)


def _constant(l1, l2, mu) -> None:
    for layer in (l1, l2, mu):
        layer.weight.zero_()
        layer.bias.zero_()


@pytest.fixture(scope="module")
def planted(tmp_path_factory) -> Path:
    return _sac(tmp_path_factory.mktemp("planted"), "spike", _spike)


def _cell_of(result, state) -> int:
    return int(result.search.tree.locate(np.asarray(state, dtype=np.float64)[None])[0])


def test_planted_spike_is_never_proved(planted):
    opt = Options(min_width=2.0**-8, resolution=2.0**-8, samples=0)  # centre/corners only: they miss the spike
    result = verify_agent(planted, _box_spec(), budget_s=60, options=opt)
    assert result.verdict != PROVED
    assert _cell_of(result, [X0, 0.0, 0.0]) != CODES[PROVED]
    assert result.exit_code == 1
    if result.backend["marabou_available"]:  # Marabou finds the spike; it is re-executed and confirmed
        assert result.verdict == COUNTEREXAMPLE
        worst = result.counterexamples[0]
        assert abs(worst["state"][0] - X0) <= HALF_WIDTH and worst["action"][0] > 1.0
        assert worst["found_by"] == "Marabou"
    _dense_check(result, _box_spec(), n=20000, around=X0)


def test_without_marabou_leaves_are_unknown_never_proved(planted, monkeypatch):
    monkeypatch.setitem(sys.modules, "maraboupy", None)  # `import maraboupy` raises ImportError
    opt = Options(min_width=2.0**-8, resolution=2.0**-8, samples=0)
    result = verify_agent(planted, _box_spec(), budget_s=60, options=opt)
    assert not result.backend["marabou_available"] and "maraboupy" in result.backend["marabou_reason"]
    assert _cell_of(result, [X0, 0.0, 0.0]) == CODES[UNKNOWN]
    assert result.verdict == UNKNOWN and result.shares[UNKNOWN] > 0 and result.exit_code == 1
    _dense_check(result, _box_spec(), n=20000, around=X0)


def test_a_lying_marabou_is_not_believed(planted, monkeypatch):
    """A 'sat' with a bogus witness refines/unknowns; an 'unsat' is only asked where bounds are needed."""
    from sdab_verify.verify import marabou

    monkeypatch.setattr(marabou.MarabouBackend, "query", lambda self, lo, hi, *a, **k: ("sat", (lo + hi) / 2 + 10))
    result = verify_agent(
        planted, _box_spec(), budget_s=30, options=Options(min_width=2.0**-8, resolution=2.0**-8, samples=0)
    )
    assert _cell_of(result, [X0, 0.0, 0.0]) != CODES[PROVED]
    assert result.stats["marabou_spurious"] > 0


def test_safe_constant_network_is_proved_everywhere(tmp_path):
    path = _sac(tmp_path, "zero", _constant)  # action 0 everywhere, bounds [-2, 1]
    result = verify_agent(path, _box_spec(), budget_s=30)
    assert result.verdict == PROVED and result.exit_code == 0 and result.shares[PROVED] == 1.0
    _dense_check(result, _box_spec(), n=5000)


def test_bound_just_below_the_action_is_a_counterexample(tmp_path):
    """The float32 action of the zero network is exactly 0: an upper bound of -1e-9 is violated everywhere."""
    path = _sac(tmp_path, "zero", _constant)
    result = verify_agent(path, _box_spec(upper=-1e-9), budget_s=20)
    assert result.verdict == COUNTEREXAMPLE and result.shares[PROVED] == 0.0


def _dense_check(result, spec, n: int, around: float | None = None) -> None:
    """Every sampled state in a proved cell keeps its bounds when re-executed (the policy and the spec)."""
    rng = np.random.default_rng(1)
    states = rng.uniform(spec.obs_low, spec.obs_high, size=(n, spec.obs_dim))
    if around is not None:
        states[: n // 2, 0] = rng.uniform(around - 2 * HALF_WIDTH, around + 2 * HALF_WIDTH, n // 2)
    if spec.relations:
        theta = rng.uniform(-np.pi, np.pi, n)
        states[:, 0], states[:, 1] = np.cos(theta), np.sin(theta)
    states = states.astype(np.float32).astype(np.float64)
    actions = policy_actions(result.search.agent, states)
    low, high = spec.evaluate_unguarded(states)
    violating = np.any((actions < low) | (actions > high), axis=1)
    proved = result.search.tree.locate(states) == CODES[PROVED]
    assert not np.any(violating & proved), states[violating & proved][:3]


@pytest.mark.skipif(not (AGENTS / "sac_none_seed1.zip").exists(), reason="shipped agents not present")
def test_shipped_pendulum_sac_proved_cells_survive_dense_sampling():
    from sdab_verify import spec as specs

    spec = specs.load("pendulum-stabilize")
    result = verify_agent(AGENTS / "sac_none_seed1.zip", spec, budget_s=15)
    assert result.n_counterexamples > 0 and result.verdict == COUNTEREXAMPLE
    assert result.shares[PROVED] > 0.5
    for c in result.counterexamples[:20]:  # confirmed: re-executed here once more
        state = np.array([c["state"]])
        low, high = spec.evaluate_unguarded(state)
        action = policy_actions(result.search.agent, state)
        assert np.any((action < low) | (action > high))
        assert abs(state[0, 0] ** 2 + state[0, 1] ** 2 - 1) <= 1e-6
    _dense_check(result, spec, n=50000)


@pytest.mark.skipif(not (AGENTS / "bsac_lin_seed0.zip").exists(), reason="shipped agents not present")
def test_bounded_agent_by_construction_and_refused_without_the_flag(tmp_path):
    from sdab_verify import spec as specs

    spec = specs.load("pendulum-stabilize")
    with pytest.raises(SdabError, match="--enforce"):
        verify_agent(AGENTS / "bsac_lin_seed0.zip", spec, budget_s=5)
    result = verify_agent(AGENTS / "bsac_lin_seed0.zip", spec, budget_s=20, enforce="lin")
    assert result.mode == "by-construction" and result.property == "finite"
    assert result.verdict == PROVED and result.exit_code == 0
    assert any("sdab prove" in p for p in result.by_construction["proofs"])
    assert any("sdab check pendulum-stabilize --rescale lin" in p for p in result.by_construction["proofs"])
    assert result.by_construction["spec_check"]["proved"]


@pytest.mark.skipif(not (AGENTS / "bsac_pwl_seed0.zip").exists(), reason="shipped agents not present")
def test_by_construction_is_not_proved_when_the_spec_check_refutes_the_anchor(tmp_path):
    """pendulum-stabilize's anchor 0 is infeasible in S.1: sigma_pwl's guarantee does not apply.
    (The zip alone: its sidecar records anchor_fallback clip, which a verification without the
    fallback contradicts -- refused, tests/test_verify_round5.py.)"""
    import shutil

    from sdab_verify import spec as specs

    alone = shutil.copy(AGENTS / "bsac_pwl_seed0.zip", tmp_path / "bsac_pwl_seed0.zip")
    result = verify_agent(alone, specs.load("pendulum-stabilize"), budget_s=10, enforce="pwl")
    assert result.verdict == COUNTEREXAMPLE and result.exit_code == 1
    assert not result.by_construction["spec_check"]["proved"]


def test_enforce_refused_for_an_agent_acting_in_the_raw_action_box(planted):
    with pytest.raises(SdabError, match="normalized actions"):
        verify_agent(planted, _box_spec(), budget_s=5, enforce="lin")


def test_cli_writes_strict_json_png_rrd_and_exit_codes(planted, tmp_path, monkeypatch, capsys):
    from sdab_verify.cli import main

    monkeypatch.chdir(tmp_path)
    spec_file = tmp_path / "planted_spec.py"
    spec_file.write_text(
        "import sympy as sp\nfrom sdab_verify.spec import Spec\n"
        "c, s, w = sp.symbols('cos_theta sin_theta theta_dot', real=True)\n"
        "SPEC = Spec(name='planted', env_id='Pendulum-v1', obs=[c, s, w], obs_low=[-1, -1, -8], obs_high=[1, 1, 8],\n"
        "            act_low=[-2.0], act_high=[2.0], lower=[sp.Integer(-2)], upper=[sp.Integer(1)])\n"
    )
    out = tmp_path / "out"
    rc = main(
        [
            "verify",
            str(planted),
            "--spec",
            str(spec_file),
            "--budget",
            "30",
            "--out",
            str(out),
            "--min-width",
            str(2.0**-8),
            "--no-progress",
        ]
    )
    assert rc == 1
    doc = loads_strict((out / "verify.json").read_text())
    assert doc["schema"] == "sdab-verify/verify/1" and set(doc["shares"]) == {PROVED, COUNTEREXAMPLE, UNKNOWN}
    assert abs(sum(doc["shares"].values()) - 1) < 1e-9 and doc["history"]
    assert (out / "regions.png").stat().st_size > 1000
    import rerun as rr

    columns = rr.chunk.RrdReader(out / "verify.rrd").stream().collect().reader(index=None).to_arrow_table().column_names
    assert "/verify/slice:Image:buffer" in columns and "/verify/summary:TextDocument:text" in columns
    assert main(["verify", str(planted), "--spec", "no-such-spec", "--out", str(out)]) == 2
    assert main(["verify", str(tmp_path / "missing.zip"), "--spec", str(spec_file)]) == 2
    assert main(["verify", str(planted), "--spec", str(spec_file), "--budget", "nan"]) == 2
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"PK\x03\x04 not really a zip")
    assert main(["verify", str(corrupt), "--spec", str(spec_file)]) == 2
    assert not list(Path(tmp_path).glob("verify-out"))  # nothing written to the default folder
    json.dumps(doc)


def test_a_violation_exactly_on_a_switching_plane_is_found(tmp_path):
    """a_U = -1 only at cos_theta == 1/4 (a plane of measure 0): the zero network violates there and
    nowhere else; bisection never isolates the plane, the switching-plane split does."""
    c, s, w = sp.symbols("cos_theta sin_theta theta_dot", real=True)
    spec = Spec(
        name="plane",
        env_id="Pendulum-v1",
        obs=[c, s, w],
        obs_low=[-1, -1, -8],
        obs_high=[1, 1, 8],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[sp.Integer(-2)],
        upper=[sp.Piecewise((-1, sp.Eq(c, sp.Rational(1, 4))), (1, True))],
    )
    result = verify_agent(_sac(tmp_path, "zero", _constant), spec, budget_s=30)
    assert result.verdict == COUNTEREXAMPLE
    assert all(cex["state"][0] == 0.25 for cex in result.counterexamples)
    assert _cell_of(result, [0.25, 0.3, 1.0]) == CODES[COUNTEREXAMPLE]
    assert result.shares[PROVED] == pytest.approx(1.0)  # the plane has measure 0


@pytest.mark.parametrize("algo", ["td3", "sac-tanh"])
def test_td3_and_tanh_hidden_layers_are_verified_soundly(tmp_path, algo):
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC, TD3

    env = gym.make("Pendulum-v1")
    if algo == "td3":
        model = TD3("MlpPolicy", env, policy_kwargs={"net_arch": [8, 8]}, buffer_size=10, device="cpu", seed=1)
    else:
        model = SAC(
            "MlpPolicy",
            env,
            policy_kwargs={"net_arch": [8, 8], "activation_fn": torch.nn.Tanh},
            buffer_size=10,
            device="cpu",
            seed=1,
        )
    path = tmp_path / f"{algo}.zip"
    model.save(path)
    spec = _box_spec(upper=1.2)
    result = verify_agent(path, spec, budget_s=6)
    assert result.shares[PROVED] > 0 and abs(sum(result.shares.values()) - 1) < 1e-9
    _dense_check(result, spec, n=20000)
    for cex in result.counterexamples[:10]:
        assert cex["action"][0] > 1.2


def test_tqc_actor_is_verified_and_its_planted_spike_found(tmp_path):
    """sb3-contrib TQC (the RL Zoo's best agents): the safe loader builds its actor alone; the spike is found."""
    pytest.importorskip("sb3_contrib")
    import gymnasium as gym
    import torch
    from sb3_contrib import TQC

    model = TQC(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        policy_kwargs={"net_arch": [3, 3], "n_quantiles": 5},
        buffer_size=10,
        device="cpu",
        seed=0,
    )
    actor = model.policy.actor
    with torch.no_grad():
        _spike(actor.latent_pi[0], actor.latent_pi[2], actor.mu)
    path = tmp_path / "tqc.zip"
    model.save(path)
    result = verify_agent(path, _box_spec(), budget_s=60, options=Options(min_width=2.0**-8, resolution=2.0**-8))
    assert result.shares[PROVED] < 1.0 and result.verdict != PROVED
    assert _cell_of(result, [X0, 0.0, 0.0]) != CODES[PROVED]
    for cex in result.counterexamples:
        assert cex["action"][0] > 1.0


def test_huge_layers_bound_the_batch_memory():
    from sdab_verify.verify.network import ActorNet
    from sdab_verify.verify.search import BATCH_BYTES, _batch_for_memory

    def net(width: int) -> ActorNet:
        return ActorNet(
            [np.zeros((width, 3)), np.zeros((1, width))],
            [np.zeros(width), np.zeros(1)],
            ["relu", "identity"],
            "tanh",
            np.array([-1.0]),
            np.array([1.0]),
            False,
        )

    assert _batch_for_memory(net(64), 128, True) == (128, True)
    batch, crown = _batch_for_memory(net(2048), 128, True)
    assert crown and batch * 8 * 6 * 2048**2 <= BATCH_BYTES
    batch, crown = _batch_for_memory(net(10**5), 128, True)
    assert not crown and batch >= 1


def test_marabou_failing_to_read_the_network_leaves_unknowns(planted, monkeypatch):
    from maraboupy import Marabou

    def broken(*_args, **_kwargs):
        raise RuntimeError("parser crashed")

    monkeypatch.setattr(Marabou, "read_onnx", broken)
    result = verify_agent(planted, _box_spec(), budget_s=30, options=Options(min_width=2.0**-8, samples=0))
    assert not result.backend["marabou_available"] and "parser crashed" in result.backend["marabou_reason"]
    assert _cell_of(result, [X0, 0.0, 0.0]) == CODES[UNKNOWN] and result.verdict == UNKNOWN


def test_spec_of_other_dimensions_is_bad_input(planted):
    x, y = sp.symbols("x y", real=True)
    spec = Spec(
        name="two",
        env_id="Pendulum-v1",
        obs=[x, y],
        obs_low=[-1, -1],
        obs_high=[1, 1],
        act_low=[-2.0],
        act_high=[2.0],
        lower=[sp.Integer(-2)],
        upper=[sp.Integer(2)],
    )
    with pytest.raises(SdabError, match="observes 3 dims"):
        verify_agent(planted, spec, budget_s=5)


def test_stochastic_policy_without_a_deterministic_actor_is_refused(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    path = tmp_path / "ppo.zip"
    PPO(
        "MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [4]}, n_steps=8, batch_size=8, device="cpu"
    ).save(path)
    with pytest.raises(SdabError, match="no deterministic actor"):
        verify_agent(path, _box_spec(), budget_s=5)


def test_the_budget_bounds_the_search_when_cells_are_slow(planted, monkeypatch):
    """A wide actor costs about a second of CROWN per cell: a batch of 128 cells started just before
    the deadline ran minutes past --budget. On a fake clock where each cell costs 1 s, the search
    stops within one cell of its budget and leaves the rest unknown (never proved)."""
    import types

    import sdab_verify.verify.search as search_mod

    clock = [0.0]
    monkeypatch.setattr(search_mod, "time", types.SimpleNamespace(monotonic=lambda: clock[0]))

    def slow(self, nodes, deadline):
        clock[0] += 1.0 * len(nodes)
        return [child for node in nodes for child in self.tree.split(node, 0)]

    monkeypatch.setattr(search_mod.Search, "_process", slow)
    result = verify_agent(planted, _box_spec(), budget_s=10, marabou=False)
    assert clock[0] <= 10 + 1
    assert result.verdict == UNKNOWN and result.shares[UNKNOWN] == pytest.approx(1.0)


@pytest.mark.parametrize("failure", ["TIMEOUT", "ERROR", "raise"])
def test_a_marabou_timeout_or_error_is_unknown_never_proved(planted, monkeypatch, failure):
    from maraboupy.MarabouNetwork import MarabouNetwork

    def solve(*_args, **_kwargs):
        if failure == "raise":
            raise RuntimeError("solver crashed")
        return failure, {}, None

    monkeypatch.setattr(MarabouNetwork, "solve", solve)
    result = verify_agent(planted, _box_spec(), budget_s=30, options=Options(min_width=2.0**-8, samples=0))
    if not result.backend["marabou_available"]:
        pytest.skip(result.backend["marabou_reason"])
    assert result.stats["marabou_queries"] > 0 and result.stats["marabou_proved"] == 0
    assert _cell_of(result, [X0, 0.0, 0.0]) == CODES[UNKNOWN] and result.verdict == UNKNOWN
