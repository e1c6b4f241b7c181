"""Training hyperparameters are user input: out-of-range values are one line, exit 2, before SB3
allocates anything (they were numpy/SB3 tracebacks, or the allocation itself)."""

from __future__ import annotations

import math

import pytest

from sdab_verify.cli import main
from sdab_verify.errors import SdabError
from sdab_verify.hyperparams import MAX_WEIGHTS, check_hyperparams

BAD = [
    ("batch_size", -1),
    ("batch_size", 0),
    ("batch_size", 2.5),
    ("batch_size", True),
    ("buffer_size", 0),
    ("learning_starts", -5),
    ("gamma", 2),
    ("gamma", math.nan),
    ("tau", 0),
    ("tau", 1.5),
    ("train_freq", 0),
    ("train_freq", [2, "epoch"]),
    ("train_freq", [0, "step"]),
    ("gradient_steps", 0),
    ("learning_rate", -1e-3),
    ("learning_rate", math.inf),
    ("learning_rate", "lin_x"),
    ("learning_rate", "lin_-1"),
    ("ent_coef", -1),
    ("ent_coef", "manual"),
    ("policy_delay", 0),
    ("target_policy_noise", -0.1),
    ("exploration_std", math.nan),
    ("policy_kwargs", [1, 2]),
    ("policy_kwargs", {"net_arch": [100_000, 100_000]}),
    ("policy_kwargs", {"net_arch": [60_000, 60_000]}),  # 3.6e9 weights
    ("policy_kwargs", {"net_arch": {"pi": [64], "qf": [0]}}),
    ("policy_kwargs", {"net_arch": "big"}),
]


@pytest.mark.parametrize("key,value", BAD)
def test_an_out_of_range_value_is_refused_naming_the_key(key, value):
    with pytest.raises(SdabError, match=f"hyperparameter {key}"):
        check_hyperparams("sac", {key: value})


@pytest.mark.parametrize(
    "hp",
    [
        {"batch_size": 256, "buffer_size": 200_000, "learning_starts": 0, "gamma": 0.98, "tau": 1.0},
        {"train_freq": [1, "episode"], "gradient_steps": -1, "learning_rate": "lin_7.3e-4", "ent_coef": "auto_0.1"},
        {"policy_kwargs": {"net_arch": {"pi": [400, 300], "qf": [400, 300]}}, "exploration_std": 0.1},
        {"policy_kwargs": {"net_arch": [4096, 4096]}},
    ],
)
def test_the_profiles_values_pass(hp):
    check_hyperparams("sac", hp)


def test_the_weight_cap_is_the_loaders():
    from sdab_verify.loading import ZipLimits

    assert MAX_WEIGHTS == ZipLimits().max_parameters


@pytest.mark.parametrize("setting", ["batch_size=-1", "train_freq=0", 'policy_kwargs={"net_arch": [100000, 100000]}'])
def test_train_refuses_them_in_one_line(tmp_path, capsys, setting):
    argv = ["train", "Pendulum-v1", "--spec", "pendulum-stabilize", "--algo", "sac", "--rescale", "none"]
    argv += ["--steps", "10", "--set", setting, "--out", str(tmp_path / "a"), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "hyperparameter" in err


def test_a_deeply_nested_hyperparameter_file_is_one_line(tmp_path, capsys):
    path = tmp_path / "deep.yml"
    path.write_text("a: " + "[" * 100_000)
    argv = ["train", "Pendulum-v1", "--spec", "pendulum-stabilize", "--algo", "sac", "--rescale", "none"]
    assert main([*argv, "--steps", "10", "--hyperparams", str(path), "--out", str(tmp_path / "a")]) == 2
    assert "nested too deeply" in capsys.readouterr().err
