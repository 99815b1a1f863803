"""Making the N copies of a PettingZoo ParallelEnv a multi-agent run samples from, and checking that they keep
the contract the sampler relies on (docs/multi_agent_tasks.md): flat Box observations, Box or Discrete
actions, ``state()``, every agent alive until the episode ends, and ``infos[agent]["cost"]`` every step."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from cmdp.errors import BadInputError


def multi_agent_task_ids() -> list[str]:
    """Every id ``tasks.multi_agent.make`` accepts (aliases included)."""
    import tasks.multi_agent as ma

    return ma.task_ids()


def is_multi_agent_task(task: str) -> bool:
    """Whether ``task`` names a multi-agent (PettingZoo) task rather than a gymnasium one."""
    return task in multi_agent_task_ids()


def make_parallel_envs(task: str, num_envs: int, **env_kwargs: Any) -> list[Any]:
    """``num_envs`` independent copies of the multi-agent task ``task`` (ParallelEnvs), each checked."""
    import tasks.multi_agent as ma

    if not is_multi_agent_task(task):
        raise BadInputError(f"unknown multi-agent task {task!r}; valid: {', '.join(multi_agent_task_ids())}")
    envs = [ma.make(task, **env_kwargs) for _ in range(num_envs)]
    for env in envs:
        check_parallel_env(env, task)
    return envs


def check_parallel_env(env: Any, name: str = "the env") -> None:
    """Refuse a ParallelEnv whose spaces the multi-agent learners cannot take (BadInputError naming it)."""
    agents = list(getattr(env, "possible_agents", []))
    if not agents:
        raise BadInputError(f"{name} has no possible_agents; valid: a PettingZoo ParallelEnv")
    for agent in agents:
        obs_space, act_space = env.observation_space(agent), env.action_space(agent)
        if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
            raise BadInputError(f"{name}: observation space of {agent!r} is {obs_space}; valid: a flat Box")
        if not isinstance(act_space, (gym.spaces.Box, gym.spaces.Discrete)):
            raise BadInputError(f"{name}: action space of {agent!r} is {act_space}; valid: Box or Discrete")
    if not callable(getattr(env, "state", None)):
        raise BadInputError(f"{name} has no state(); valid: a ParallelEnv with state() (the global state the "
                            "centralised critics read)")


def agent_costs(infos: dict, agents: list[str], name: str) -> np.ndarray:
    """``infos[agent]["cost"]`` of every agent ``[n]`` float64; refuses an env that does not report it (it is
    never trained on as cost 0)."""
    out = np.empty(len(agents))
    for i, agent in enumerate(agents):
        info = infos.get(agent, {})
        if "cost" not in info:
            raise BadInputError(f"{name}: infos[{agent!r}] has no 'cost' (keys: {sorted(info)}); valid: a "
                                "ParallelEnv that reports each step's cost in infos[agent]['cost']")
        out[i] = float(info["cost"])
    if not np.all(np.isfinite(out)):
        raise FloatingPointError(f"{name}: non-finite cost from the environment: {out}")
    return out
