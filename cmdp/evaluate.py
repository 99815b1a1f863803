"""Deterministic evaluation (mean action) of a run's latest checkpoint, on fresh environments (never the
training ones), and recording a policy as a GIF/MP4. A run trained with ``--safety-layer`` is evaluated and
recorded through the same layer (its saved constraint model), as it was trained."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch
from torch.distributions import Categorical

import tasks  # noqa: F401
from cmdp.api import load
from cmdp.envs import make_env
from cmdp.errors import BadInputError
from cmdp.policies import Actor
from cmdp.user_task import is_entry_point


def evaluate(run_dir: str | Path, episodes: int = 10, seed: int = 12345,
             trust_checkpoint: bool = False) -> dict[str, float]:
    """Mean/std of undiscounted return, cost and length over ``episodes`` deterministic episodes of the run's
    latest checkpoint (``trust_checkpoint``: see :func:`cmdp.api.load`)."""
    if episodes < 1:
        raise BadInputError(f"bad value for episodes: {episodes}; valid: a positive integer")
    from cmdp.algorithms import MULTI_AGENT_ALGORITHMS
    from cmdp.api import read_configs

    if read_configs(run_dir)[0].algo in MULTI_AGENT_ALGORITHMS:
        from cmdp.multi_agent.evaluate import evaluate_team

        return evaluate_team(run_dir, episodes, seed, trust_checkpoint)
    policy = load(run_dir, trust_checkpoint=trust_checkpoint)
    keys = policy.config.cost_key_list()
    env = policy.make_env()  # with the run's safety layer when it trained with one; its task_kwargs
    results = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        ret, costs = 0.0, np.zeros(len(keys))
        length = 0
        while True:
            obs, r, term, trunc, info = env.step(policy.act(obs))
            ret, length = ret + float(r), length + 1
            costs += [float(info.get(key, 0.0)) for key in keys]
            if term or trunc:
                break
        results.append((ret, costs.sum(), length, *costs))
    env.close()
    arr = np.asarray(results, dtype=np.float64)
    out = {"epoch": policy.epoch, "episodes": episodes,
           "return_mean": arr[:, 0].mean(), "return_std": arr[:, 0].std(),
           "cost_mean": arr[:, 1].mean(), "cost_std": arr[:, 1].std(), "length_mean": arr[:, 2].mean()}
    if len(keys) > 1:  # one mean per constraint; cost_mean is their sum
        out.update({f"cost_mean_{key}": arr[:, 3 + i].mean() for i, key in enumerate(keys)})
    return {k: float(v) for k, v in out.items()}


def record(out: str | Path, run_dir: str | Path | None = None, task: str | None = None, steps: int = 300,
           seed: int = 0, fps: int = 30, trust_checkpoint: bool = False) -> Path:
    """Write ``steps`` frames of the run's policy (or of random actions on ``task``) to a GIF or MP4. A
    multi-agent run (or, without a run, a multi-agent ``task``) goes to
    :func:`cmdp.multi_agent.evaluate.record_team`."""
    from cmdp.algorithms import algorithm_class
    from cmdp.api import read_configs

    if run_dir is not None and algorithm_class(read_configs(run_dir)[0].algo).multi_agent:
        from cmdp.multi_agent.evaluate import record_team

        return record_team(out, run_dir, task, steps, seed, fps, trust_checkpoint)
    if run_dir is None and task is not None and _multi_agent_only(task):
        from cmdp.multi_agent.evaluate import record_team

        return record_team(out, None, task, steps, seed, fps)
    policy = load(run_dir, trust_checkpoint=trust_checkpoint) if run_dir else None
    task = task or (policy.config.task if policy else None)
    if task is None:
        raise BadInputError("render needs a run directory or --task")
    render = {} if is_entry_point(task) else {"render_mode": "rgb_array"}  # a user's callable: as it renders
    env = policy.make_env(**render) if policy and task == policy.config.task else make_env(task, **render)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    frames: list[np.ndarray] = []
    for _ in range(steps):
        frame = env.render()
        if not isinstance(frame, np.ndarray) or frame.ndim != 3:
            env.close()
            raise BadInputError(f"task {task!r} does not render: render() gave {type(frame).__name__}, not an "
                                "[H, W, 3] frame; valid: a task that renders rgb_array frames (the registered "
                                "tasks, or a module.path:callable whose env's render() gives one)")
        frames.append(frame)
        action = policy.act(obs) if policy else env.action_space.sample()
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    return write_video(out, frames, fps)


def _multi_agent_only(task: str) -> bool:
    """Whether ``task`` is a multi-agent task with no gymnasium form (a ``module.path:callable`` task: whether
    it returns a PettingZoo ParallelEnv)."""
    from cmdp.multi_agent.envs import task_kind

    return task_kind(task) == "multi"


def write_video(out: str | Path, frames: list[np.ndarray], fps: int = 30) -> Path:
    """Write RGB ``frames`` (each ``[H, W, 3]`` uint8) to ``out``: a looping GIF for ``.gif``, else a video
    (``.mp4`` through imageio's ffmpeg plugin)."""
    import imageio.v2 as imageio

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    images: list[npt.ArrayLike] = list(frames)
    if out.suffix == ".gif":
        imageio.mimsave(out, images, duration=1000 / fps, loop=0)
    else:
        imageio.mimsave(out, images, fps=fps)
    return out


def tabular_policy(actor: Actor, n_states: int) -> np.ndarray:
    """The action probabilities ``[S, A]`` of a categorical actor on the one-hot states of a tabular CMDP, for
    exact scoring with ``cmdp.solvers.evaluate_policy``. (Observation normalisation must be off.)"""
    with torch.no_grad():
        dist = actor.distribution(torch.eye(n_states))
        if not isinstance(dist, Categorical):
            raise TypeError(f"tabular_policy needs a categorical actor, got {type(actor).__name__}")
        return torch.softmax(dist.logits.double(), dim=-1).numpy()
