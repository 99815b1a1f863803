"""``--task module.path:callable``: the README's own-environment example trains, evaluates and runs in a benchmark
grid; its keyword arguments reach the callable; an env that never reports its cost key is refused before training.
"""

import csv
import json
import re
import textwrap
from pathlib import Path

import pytest

from cmdp.cli import main
from cmdp.errors import BadInputError

ROOT = Path(__file__).resolve().parents[2]
FAST = ["--steps-per-epoch", "200", "--total-steps", "400", "--update-iters", "2", "--num-envs", "2",
        "--no-tensorboard", "--no-progress-bar"]

NO_COST_ENV = textwrap.dedent('''
    import gymnasium as gym
    import numpy as np


    class Silent(gym.Env):
        """Reports its hazard under its own name, never as info["cost"]."""

        observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        action_space = gym.spaces.Discrete(2)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.t = 0
            return np.zeros(2, np.float32), {}

        def step(self, action):
            self.t += 1
            info = {"hazard": float(action), "speed": 0.5}
            return np.zeros(2, np.float32), 1.0, False, self.t >= 20, info


    def make():
        return Silent()


    class Unrendered(Silent):
        def render(self):
            return None  # as a gymnasium env made without a render_mode does


    def make_unrendered():
        return Unrendered()


    def not_an_env():
        return 42
''')


def readme_example() -> str:
    """The python block of the README's own-environment section."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("### Train on your own environment"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.fixture
def user_modules(tmp_path, monkeypatch):
    (tmp_path / "my_env.py").write_text(readme_example())
    (tmp_path / "silent_env.py").write_text(NO_COST_ENV)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_readme_env_trains_evaluates_with_its_kwargs(user_modules, tmp_path, capsys):
    """Catches a --task module:callable that is not imported and called with --task-kwargs (the length sets the
    observation size the saved policy must take), or eval/load rebuilding the env without them."""
    out = tmp_path / "run"
    assert main(["train", "--algo", "ppo_lag", "--task", "my_env:make", "--task-kwargs", '{"length": 6}',
                 "--cost-limit", "2", "--out", str(out), *FAST]) == 0
    table = rows(out / "progress.csv")
    assert len(table) == 2 and float(table[-1]["ep_cost"]) > 0  # running happens under a random policy
    saved = json.loads((out / "config.json").read_text())
    assert saved["task"] == "my_env:make" and json.loads(saved["task_kwargs"]) == {"length": 6}
    import cmdp

    policy = cmdp.load(out)
    assert policy.agent.actor.net[0].in_features == 6
    capsys.readouterr()
    assert main(["eval", str(out), "--episodes", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and result["length_mean"] <= 50


def test_benchmark_takes_a_user_task(user_modules, tmp_path):
    """Catches the benchmark grid refusing (or mangling) a module:callable task."""
    out = tmp_path / "grid"
    assert main(["benchmark", "--algos", "ppo", "--tasks", "my_env:make", "--seeds", "0", "--total-steps", "200",
                 "--out", str(out), "--set", "steps_per_epoch=100", "--set", "update_iters=1",
                 "--set", "tensorboard=false", "--set", "progress_bar=false"]) == 0
    summary = rows(out / "summary.csv")
    assert [r["status"] for r in summary] == ["done"] and summary[0]["task"] == "my_env:make"


def test_env_without_the_cost_key_is_refused_naming_its_keys(user_modules, tmp_path, capsys):
    """Catches the silent failure the issue names: an env with no info["cost"] training as if every step were
    free. The refusal must come before training (no progress.csv) and name the keys the env did report."""
    out = tmp_path / "silent"
    assert main(["train", "--algo", "ppo_lag", "--task", "silent_env:make", "--out", str(out), *FAST]) == 2
    err = capsys.readouterr().err
    assert "'cost'" in err and "hazard" in err and "speed" in err and "--cost-keys" in err
    assert not (out / "progress.csv").exists()
    # pointing --cost-keys at the env's own key trains, and counts it
    assert main(["train", "--algo", "ppo_lag", "--task", "silent_env:make", "--cost-keys", "hazard",
                 "--out", str(out), *FAST]) == 0
    assert float(rows(out / "progress.csv")[-1]["ep_cost"]) > 0


@pytest.mark.parametrize("task, kwargs, bad, valid", [
    ("no_such_module_xyz:make", "", "no_such_module_xyz", "importable module"),
    ("silent_env:maker", "", "maker", "make"),
    ("silent_env:not_an_env", "", "int", "gymnasium.Env"),
    ("my_env:make", '{"width": 3}', "width", "length"),
    ("my_env:make", "[1, 2]", "[1, 2]", "JSON object"),
])
def test_bad_user_task_exits_2(user_modules, tmp_path, capsys, task, kwargs, bad, valid):
    """Catches a bad module, attribute, return type or keyword argument surfacing as a traceback (exit 1)."""
    argv = ["train", "--task", task, "--out", str(tmp_path / "r"), *FAST]
    assert main([*argv, "--task-kwargs", kwargs] if kwargs else argv) == 2
    err = capsys.readouterr().err
    assert bad in err and valid in err


def test_resolver_returns_what_the_callable_builds(user_modules):
    """The resolver returns whatever the callable builds (what a multi-agent run's ParallelEnv needs)."""
    from cmdp.user_task import build, is_entry_point

    assert build("silent_env:not_an_env") == 42
    assert is_entry_point("a.b:c") and not is_entry_point("TinyCMDP-v0") and not is_entry_point(":x")
    with pytest.raises(BadInputError):
        build("silent_env:make", size=3)


def test_render_refuses_a_task_that_gives_no_frame(user_modules, tmp_path, capsys):
    """``cmdp render --task module:callable`` of an env whose render() gives None is refused (exit 2, naming the
    task and what renders) and no video is written. Catches frames of None reaching the video writer (an
    imageio traceback, exit 1), which mypy found: env.render() may return None or a list."""
    gif = tmp_path / "x.gif"
    assert main(["render", "--task", "silent_env:make_unrendered", "--steps", "3", "--out", str(gif)]) == 2
    err = capsys.readouterr().err
    assert "does not render" in err and "silent_env:make_unrendered" in err
    assert not gif.exists()
