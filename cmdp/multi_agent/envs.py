"""Making the N copies of a PettingZoo ParallelEnv a multi-agent run samples from, and checking that they keep
the contract the sampler relies on (docs/multi_agent_tasks.md): flat Box observations, Box or Discrete
actions, ``state()``, every agent alive until the episode ends, and ``infos[agent]["cost"]`` every step."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from cmdp.errors import BadInputError, NonFiniteError


def multi_agent_task_ids() -> list[str]:
    """Every id ``tasks.multi_agent.make`` accepts (aliases included)."""
    import tasks.multi_agent as ma

    return ma.task_ids()


def is_parallel_env(obj: Any) -> bool:
    """Whether ``obj`` is a PettingZoo ParallelEnv (a subclass, or an object with its ``possible_agents``,
    ``reset``, ``step`` API that is not a gymnasium Env)."""
    from pettingzoo import ParallelEnv

    if isinstance(obj, ParallelEnv):
        return True
    return (not isinstance(obj, gym.Env) and hasattr(obj, "possible_agents") and callable(getattr(obj, "step", None))
            and callable(getattr(obj, "reset", None)))


def task_kind(task: str, /, **env_kwargs: Any) -> str:
    """``"multi"`` for a multi-agent task, ``"single"`` for a gymnasium one, ``"both"`` for an id with both forms
    (the Shadow-hand tasks). A ``module.path:callable`` task is decided by what it returns, built once with
    ``env_kwargs`` (a ParallelEnv: multi; a gymnasium Env: single; anything else is refused by name)."""
    from cmdp.user_task import build, is_entry_point

    if is_entry_point(task):
        env = build(task, **env_kwargs)
        try:
            if is_parallel_env(env):
                return "multi"
            if isinstance(env, gym.Env):
                return "single"
        finally:
            if callable(getattr(env, "close", None)):
                env.close()
        raise BadInputError(f"bad task {task!r}: it returned a {type(env).__name__}; valid: a callable returning a "
                            "gymnasium.Env (single-agent algorithms) or a PettingZoo ParallelEnv (multi-agent ones)")
    multi, single = task in multi_agent_task_ids(), task in gym.registry
    return "both" if multi and single else "multi" if multi else "single"


def is_multi_agent_task(task: str) -> bool:
    """Whether ``task`` names a registered multi-agent (PettingZoo) task rather than a gymnasium one (a
    ``module.path:callable`` task: see :func:`task_kind`)."""
    return task in multi_agent_task_ids()


def make_parallel_env(task: str, /, **env_kwargs: Any) -> Any:
    """One checked ParallelEnv of ``task``: ``tasks.multi_agent.make(task, **env_kwargs)`` for a registered id,
    or what ``module.path:callable(**env_kwargs)`` returns (refused, naming it, unless a ParallelEnv)."""
    import tasks.multi_agent as ma
    from cmdp.user_task import build, is_entry_point

    if is_entry_point(task):
        env = build(task, **env_kwargs)
        if not is_parallel_env(env):
            raise BadInputError(f"bad task {task!r}: it returned a {type(env).__name__}; valid for the multi-agent "
                                "algorithms: a callable returning a PettingZoo ParallelEnv")
    elif is_multi_agent_task(task):
        env = ma.make(task, **env_kwargs)
    else:
        raise BadInputError(f"unknown multi-agent task {task!r}; valid: {', '.join(multi_agent_task_ids())}, or "
                            "module.path:callable returning a PettingZoo ParallelEnv")
    check_parallel_env(env, task)
    return env


def make_parallel_envs(task: str, num_envs: int, /, **env_kwargs: Any) -> list[Any]:
    """``num_envs`` independent copies of the multi-agent task ``task`` (ParallelEnvs, :func:`make_parallel_env`)."""
    return [make_parallel_env(task, **env_kwargs) for _ in range(num_envs)]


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
        raise NonFiniteError(f"{name}: non-finite cost from the environment: {out}")
    return out
