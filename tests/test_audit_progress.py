"""``sdab audit``'s progress: on stderr, a live line with an ETA on a terminal, one line per episode
(at most ~10) in logs; on by default in the CLI (``--no-progress``), off by default in :func:`audit`."""

from __future__ import annotations

import io
import json
import re

import pytest

pytest.importorskip("stable_baselines3")

from sdab_verify.audit import audit  # noqa: E402
from sdab_verify.audit.progress import RolloutProgress  # noqa: E402
from sdab_verify.cli import main as sdab_main  # noqa: E402

SPEC = "pendulum-stabilize"


@pytest.fixture(scope="module")
def agent(tmp_path_factory):
    from stable_baselines3 import SAC

    from sdab_verify import spec as spec_module
    from sdab_verify.wrappers import make_env

    path = tmp_path_factory.mktemp("progress") / "sac.zip"
    env = make_env(spec_module.load(SPEC), method=None, monitor=False)
    SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0, device="cpu").save(path)
    return path


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_api_is_silent_by_default(agent, capsys):
    audit(agent, SPEC, episodes=2, max_steps=5, report_dir=None)
    assert capsys.readouterr().err == ""


def test_cli_shows_one_line_per_episode_in_logs(agent, capsys):
    """capsys' stderr is not a terminal: plain lines, no carriage returns; stdout stays pure JSON."""
    args = ["audit", str(agent), "--spec", SPEC, "--episodes", "3", "--max-steps", "4", "--no-report", "--json"]
    sdab_main(args)
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    lines = captured.err.splitlines()
    assert "\r" not in captured.err and all(line.startswith("[audit ") for line in lines)
    episodes = [line for line in lines if re.search(r"\] episode \d+/3: 4 steps", line)]
    assert len(episodes) == 3 and "12 steps" in episodes[-1]
    assert f"rollouts: 3 episodes, 12 steps, {result['violations']} violating" in lines[-1]
    sdab_main([*args, "--no-progress"])
    assert capsys.readouterr().err == ""


def test_many_episodes_give_about_ten_lines(agent):
    stream = io.StringIO()
    audit(agent, SPEC, episodes=25, max_steps=1, report_dir=None, progress=stream)
    lines = [line for line in stream.getvalue().splitlines() if "] episode " in line]
    assert 9 <= len(lines) <= 13 and "episode 25/25" in lines[-1]


def test_a_terminal_gets_a_live_line_with_an_eta(agent):
    stream = Terminal()
    audit(agent, SPEC, episodes=2, max_steps=3, report_dir=None, progress=stream)
    text = stream.getvalue()
    assert "\r\x1b[K" in text and "audit " in text and "] episode " not in text
    assert "rollouts: 2 episodes, 6 steps, " in text and text.endswith("\r\x1b[K")  # summary kept, live line cleared

    shown = RolloutProgress(4, horizon=10, stream=Terminal())
    for _ in range(10):
        shown.step(violating=2)
    shown.episode_end(0, 10, 2, -1.0)
    for _ in range(5):
        shown.step(violating=3)
    status = shown.progress.status()
    assert "rollouts 38%" in status and "(1/4 episodes, 15 steps, 3 violating)" in status and "ETA" in status


def test_an_error_during_the_rollout_is_the_last_line(agent, capsys, monkeypatch):
    """Progress lines of the finished episodes, then the one-line error; no closing summary."""
    from sdab_verify.audit import core

    calls = []

    def breaks_in_episode_2(*_a, **_k):
        calls.append(1)
        if len(calls) > 3:
            raise core.SdabError("the environment broke")
        return False

    monkeypatch.setattr(core, "_crashed", breaks_in_episode_2)
    args = ["audit", str(agent), "--spec", SPEC, "--episodes", "2", "--max-steps", "3", "--no-report"]
    assert sdab_main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert "episode 1/2" in lines[0] and len(lines) == 2 and lines[-1] == "sdab: error: the environment broke"
