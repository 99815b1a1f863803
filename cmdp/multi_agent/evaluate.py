"""A multi-agent run's latest checkpoint as a team policy, and its deterministic evaluation (every agent's
mean action, or its most likely one for Discrete actions) on fresh envs (``cmdp eval`` of a multi-agent run), and
recording it as a GIF/MP4 (``cmdp render`` of a multi-agent run)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from cmdp.checkpoint import latest_checkpoint, load_checkpoint
from cmdp.config import TrainConfig
from cmdp.errors import BadInputError
from cmdp.multi_agent.algorithm import multi_agent_class
from cmdp.multi_agent.envs import agent_costs, make_parallel_env
from cmdp.multi_agent.policy import MultiAgentPolicy, make_multi_agent_policy
from cmdp.multi_agent.trainer import make_normalizers
from cmdp.policies import RunningNormalizer


@dataclass(frozen=True)
class TeamPolicy:
    """``act(observations)`` maps the env's observation dict to the action dict (normalised as in training,
    Box actions clipped to their spaces)."""

    policy: MultiAgentPolicy
    normalizers: dict[str, RunningNormalizer]
    config: TrainConfig
    algo_config: Any
    epoch: int
    spaces: dict[str, Any]

    @torch.no_grad()
    def act(self, observations: dict[str, np.ndarray], deterministic: bool = True) -> dict[str, Any]:
        out = {}
        for agent in self.policy.agents:
            obs = torch.from_numpy(self.normalizers[agent].normalize(np.asarray(observations[agent])[None]))
            actor = self.policy[agent].actor
            act = actor.deterministic_action(obs) if deterministic else actor.distribution(obs).sample()
            space = self.spaces[agent]
            out[agent] = int(act[0]) if not hasattr(space, "low") else np.clip(act[0].numpy(), space.low, space.high)
        return out


def load_team(run_dir: str | Path, trust_checkpoint: bool = False) -> TeamPolicy:
    """The team policy of a multi-agent run's latest checkpoint."""
    from cmdp.api import read_configs

    run_dir = Path(run_dir)
    train, algo_config = read_configs(run_dir)
    latest = latest_checkpoint(run_dir)
    if latest is None:
        raise BadInputError(f"{str(run_dir)!r} has no checkpoint under checkpoints/")
    state = load_checkpoint(latest[1], trust=trust_checkpoint)
    env = make_parallel_env(train.task, **train.env_kwargs())
    cls = multi_agent_class(train.algo)
    policy = make_multi_agent_policy(env, train.hidden, train.activation, train.log_std_init, cls.critic_input,
                                     getattr(algo_config, "share_actors", False))
    policy.load_state_dict(state["agent"])
    normalizers = make_normalizers(env, policy.agents, train.obs_normalize)
    for key, norm in normalizers.items():
        norm.load_state_dict(state["normalizer"][key])
    spaces = {a: env.action_space(a) for a in policy.agents}
    env.close()
    return TeamPolicy(policy, normalizers, train, algo_config, latest[0], spaces)


def evaluate_team(run_dir: str | Path, episodes: int = 10, seed: int = 12345,
                  trust_checkpoint: bool = False) -> dict[str, float]:
    """Mean/std of the team's undiscounted episode return and cost, and the mean length, over ``episodes``
    deterministic episodes (team values: the mean over agents, as in training)."""
    team = load_team(run_dir, trust_checkpoint)
    env = make_parallel_env(team.config.task, **team.config.env_kwargs())
    agents, results = team.policy.agents, []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        ret = cost = 0.0
        length = 0
        while True:
            obs, rewards, terms, truncs, infos = env.step(team.act(obs))
            ret += float(np.mean([rewards[a] for a in agents]))
            cost += float(agent_costs(infos, agents, team.config.task).mean())
            length += 1
            if any(terms.values()) or any(truncs.values()):
                break
        results.append((ret, cost, length))
    env.close()
    arr = np.asarray(results, dtype=np.float64)
    return {"epoch": team.epoch, "episodes": episodes, "return_mean": arr[:, 0].mean(),
            "return_std": arr[:, 0].std(), "cost_mean": arr[:, 1].mean(), "cost_std": arr[:, 1].std(),
            "length_mean": arr[:, 2].mean()}


def record_team(out: str | Path, run_dir: str | Path | None = None, task: str | None = None, steps: int = 300,
                seed: int = 0, fps: int = 30, trust_checkpoint: bool = False) -> Path:
    """Write ``steps`` frames of a multi-agent run's deterministic team policy (or, without ``run_dir``, of
    random actions on the multi-agent ``task``) to a GIF or MP4; episodes restart when they end.

    The env is made with ``render_mode="rgb_array"`` (a ``module.path:callable`` task: with the run's
    task_kwargs only, as it renders). A task whose ``render()`` gives no ``[H, W, 3]`` frame is refused
    (BadInputError naming it) before anything is written."""
    from cmdp.evaluate import write_video
    from cmdp.user_task import is_entry_point

    team = load_team(run_dir, trust_checkpoint) if run_dir is not None else None
    task = task or (team.config.task if team else None)
    if task is None:
        raise BadInputError("render needs a run directory or --task")
    kwargs = team.config.env_kwargs() if team and task == team.config.task else {}
    if not is_entry_point(task):
        kwargs["render_mode"] = "rgb_array"
    try:
        env = make_parallel_env(task, **kwargs)
    except (TypeError, ValueError) as err:  # a factory that takes no render_mode, or refuses "rgb_array"
        raise BadInputError(f"task {task!r} does not render ({err}); valid: a multi-agent task that renders "
                            "rgb_array frames (the Safe MaMuJoCo and tabular team tasks)") from None
    obs, _ = env.reset(seed=seed)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + i)
    frames = []
    try:
        for _ in range(steps):
            frame = env.render()
            if not isinstance(frame, np.ndarray) or frame.ndim != 3:
                raise BadInputError(f"task {task!r} does not render: render() gave {type(frame).__name__}, not an "
                                    "[H, W, 3] frame; valid: a multi-agent task that renders rgb_array frames (the "
                                    "Safe MaMuJoCo and tabular team tasks, or a ParallelEnv whose render() gives "
                                    "one)")
            frames.append(frame)
            actions = team.act(obs) if team else {a: env.action_space(a).sample() for a in env.agents}
            obs, _, terms, truncs, _ = env.step(actions)
            if any(terms.values()) or any(truncs.values()) or not env.agents:
                obs, _ = env.reset()
    finally:
        env.close()
    return write_video(out, frames, fps)
