"""Round 6 of the evidence hunt (certify, the fuzzers, the pytest plugin): no PASSED resting on no
evidence or on the wrong evidence, and bad input as one line with exit code 2. Each test failed on the
code before its fix (the docstring says how)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from certify_configs import write_config

from sdab_verify.certify.config import load_config
from sdab_verify.errors import SdabError

pytest_plugins = ["pytester"]

_FUZZ = """
[[fuzz]]
spec = "pendulum-stabilize"
rescale = ["lin"]
horizon = 5
max_envs = 1
{line}
"""


@pytest.mark.parametrize(
    "line",
    [
        'state_scale = "x"',  # traceback (TypeError in the plan)
        "state_scale = nan",  # traceback (ValueError)
        "state_scale = inf",  # traceback (OverflowError)
        "state_scale = 1e30",  # a campaign that never started (10^31 examples planned)
        "state_scale = 0",  # PASSED on one example, the entry asking for none
        "state_scale = -1",
        'perturb = "false"',  # read as true
        "initial_states = 2",
        'states = "no"',  # read as true
        "reference_every = -1",  # the cross-check silently off; --replay refuses the case it found
        "reference_every = 1.5",
        'state_reference_every = "x"',  # a traceback-shaped message from the replay parser
        "state_reference_every = -3",
    ],
)
def test_a_fuzz_setting_of_the_wrong_type_or_range_is_bad_input(tmp_path, line):
    """Was a traceback, a hang, or a PASSED that read the setting as something else."""
    path = write_config(tmp_path, _FUZZ.format(line=line))
    key = line.split("=")[0].strip()
    with pytest.raises(SdabError, match=key) as info:
        load_config(path)
    assert info.value.exit_code == 2 and "\n" not in str(info.value)


def test_a_state_example_count_beyond_any_campaign_is_bad_input_not_a_hang(tmp_path):
    """state_scale within its range times a large budget profile: 10^15 examples planned up front
    (a shard list that never fits in memory) is exit 2 from the CLI, one line, before any fuzzing."""
    path = write_config(tmp_path, _FUZZ.format(line="state_scale = 1e6"), state_examples=10**9)
    run = subprocess.run(
        [sys.executable, "-m", "sdab_verify.cli", "certify", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert run.returncode == 2, run.stderr[-2000:]
    assert "beyond any campaign" in run.stderr and "Traceback" not in run.stderr


def test_the_valid_settings_still_load(tmp_path):
    """The guard refuses only what is malformed: booleans, periods >= 0 and a positive scale load."""
    lines = "perturb = false\ninitial_states = true\nstates = true\nreference_every = 0\nstate_scale = 0.5"
    cfg = load_config(write_config(tmp_path, _FUZZ.format(line=lines)))
    assert cfg.fuzz[0]["state_scale"] == 0.5 and cfg.fuzz[0]["perturb"] is False
