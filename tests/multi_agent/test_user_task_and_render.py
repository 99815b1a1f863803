"""``--task module.path:callable`` for multi-agent runs (a callable returning a PettingZoo ParallelEnv trains with
the multi-agent algorithms, with its ``--task-kwargs``, and evaluates; the kind check follows what the callable
returns) and ``cmdp render`` of multi-agent runs (a GIF of the team policy on a real MuJoCo task; a task that
cannot render is refused)."""

from __future__ import annotations

import csv
import json
import math

import imageio.v2 as imageio
import numpy as np
import pytest

from cmdp.cli import main

TINY = ["--num-envs", "2", "--total-steps", "400", "--steps-per-epoch", "200", "--hidden", "16",
        "--no-tensorboard", "--no-progress-bar"]


def rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_user_parallel_env_trains_with_its_kwargs_and_evaluates(tmp_path):
    """A callable returning a ParallelEnv trains 2 epochs of mappo_lag from the CLI, its --task-kwargs reach it
    (they pick the three-agent team, so a third agent's columns appear) and ``cmdp eval`` rebuilds it with the
    same kwargs. Catches a multi-agent path that only knows registered ids, drops task_kwargs in training or in
    eval (eval would rebuild a two-agent team and fail to load three agents' weights)."""
    out = tmp_path / "run"
    task = "_ma_user_tasks:tabular_team"
    kwargs = json.dumps({"task": "SafeNAgentTabular-v0"})
    assert main(["train", "--algo", "mappo_lag", "--task", task, "--task-kwargs", kwargs, "--out", str(out),
                 "--update-iters", "2", "--critic-iters", "1", *TINY]) == 0
    got = rows(out / "progress.csv")
    assert [int(r["epoch"]) for r in got] == [1, 2]
    for r in got:
        for column in ("ep_return", "ep_cost", "kl_agent_2", "multiplier_agent_2", "ep_cost_agent_2"):
            assert math.isfinite(float(r[column])), (column, r[column])
    assert main(["eval", str(out), "--episodes", "3"]) == 0
    result = json.loads((out / "eval.json").read_text())
    assert result["episodes"] == 3 and math.isfinite(result["return_mean"]) and math.isfinite(result["cost_mean"])


@pytest.mark.parametrize(("algo", "task", "says", "valid"), [
    ("ppo_lag", "_ma_user_tasks:tabular_team", "returns a PettingZoo ParallelEnv", "mappo_lag"),
    ("mappo_lag", "_ma_user_tasks:single_agent", "returns a gymnasium Env", "ppo_lag"),
    ("mappo", "_ma_user_tasks:not_an_env", "returned a int", "PettingZoo ParallelEnv"),
])
def test_user_task_of_the_wrong_kind_exits_2(algo, task, says, valid, tmp_path, capsys):
    """A user callable's kind is what it returns: a ParallelEnv takes only the multi-agent algorithms, a
    gymnasium Env only the single-agent ones, anything else neither; each mismatch exits 2 naming what fits
    and writes no run. Catches a kind check that looks only at registered ids (a crash deep in a trainer)."""
    out = tmp_path / "r"
    assert main(["train", "--algo", algo, "--task", task, "--out", str(out), *TINY]) == 2
    err = capsys.readouterr().err
    assert says in err and valid in err, err
    assert not (out / "progress.csv").exists()


def test_render_of_a_multi_agent_mujoco_run_writes_a_gif(tmp_path, monkeypatch):
    """``cmdp render`` of a tiny MAPPO run on Safety2x3HalfCheetahVelocity-v0 writes 3 real MuJoCo frames of the
    team policy to a GIF. Catches render refusing multi-agent runs, an env made without rgb_array frames, or a
    team policy that cannot drive the env (wrong action dict)."""
    monkeypatch.setenv("MUJOCO_GL", "egl")
    out = tmp_path / "run"
    assert main(["train", "--algo", "mappo", "--task", "Safety2x3HalfCheetahVelocity-v0", "--out", str(out),
                 "--update-iters", "2", "--critic-iters", "1", *TINY]) == 0
    gif = tmp_path / "team.gif"
    assert main(["render", str(out), "--steps", "3", "--out", str(gif)]) == 0
    frames = imageio.mimread(gif)
    assert len(frames) == 3
    first = np.asarray(frames[0])
    assert first.ndim == 3 and first.shape[0] > 32 and first.shape[1] > 32
    assert first.std() > 1.0, "a blank frame"


def test_render_refuses_a_team_task_that_cannot_render(tmp_path, capsys):
    """A ParallelEnv whose render() gives no frame is refused (exit 2, naming the task and what renders) and no
    video is written. Catches a GIF of None frames or a traceback from the video writer."""
    gif = tmp_path / "x.gif"
    assert main(["render", "--task", "_ma_user_tasks:unrendered", "--steps", "3", "--out", str(gif)]) == 2
    err = capsys.readouterr().err
    assert "does not render" in err and "_ma_user_tasks:unrendered" in err
    assert not gif.exists()
