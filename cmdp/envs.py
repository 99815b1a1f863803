"""Making the vector environments a run samples from, and reading the cost out of their infos."""

from __future__ import annotations

import difflib
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import tasks  # noqa: F401  (registers the cmdp task suite with gymnasium)
from cmdp.errors import BadInputError


def registered_tasks() -> list[str]:
    """Ids of the safety tasks (every registered id whose entry point lives in ``tasks``)."""
    return sorted(eid for eid, spec in gym.registry.items()
                  if isinstance(spec.entry_point, str) and spec.entry_point.startswith("tasks"))


def check_task(task: str) -> None:
    """Refuse an unknown task id, naming the closest known ones and where the full list is."""
    if task in gym.registry:
        return
    known = registered_tasks()
    close = difflib.get_close_matches(task, known, n=5, cutoff=0.5)
    hint = f"did you mean: {', '.join(close)}? " if close else ""
    raise BadInputError(f"unknown task {task!r}; {hint}valid: {', '.join(known)}")


def make_vector_env(task: str, num_envs: int, mode: str = "sync", wrapper: Callable[[gym.Env], gym.Env] | None = None,
                    **env_kwargs) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``task`` that reset themselves in the same step an episode ends
    (``AutoresetMode.SAME_STEP``): the final observation and info of an ended episode come in
    ``infos["final_obs"]`` / ``infos["final_info"]``. ``wrapper`` (e.g. the safety layer) wraps each copy."""
    check_task(task)
    vector_cls = gym.vector.SyncVectorEnv if mode == "sync" else gym.vector.AsyncVectorEnv
    wrap = wrapper or (lambda env: env)
    fns = [lambda: wrap(gym.make(task, **env_kwargs)) for _ in range(num_envs)]
    return vector_cls(fns, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


def step_costs(infos: dict, done: np.ndarray) -> np.ndarray:
    """Per-env cost of the step just taken ``[E]``. For envs whose episode ended this step, the vector env has
    already reset them and their step info sits in ``final_info``."""
    cost = np.zeros(done.shape[0], dtype=np.float64)
    if "cost" in infos:
        cost = np.where(infos.get("_cost", np.ones_like(done)), infos["cost"], 0.0).astype(np.float64)
    if done.any():
        final = infos.get("final_info", {})
        if "cost" in final:
            cost = np.where(done, np.asarray(final["cost"], dtype=np.float64), cost)
    if not np.all(np.isfinite(cost)):
        raise FloatingPointError(f"non-finite cost from the environment: {cost}")
    return cost


def final_observations(infos: dict, done: np.ndarray) -> np.ndarray:
    """The last observations ``[k, obs_dim]`` of the episodes that ended this step (rows where ``done``)."""
    return np.stack([infos["final_obs"][i] for i in np.flatnonzero(done)])
