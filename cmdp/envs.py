"""Making the vector environments a run samples from, and reading the cost out of their infos."""

from __future__ import annotations

import difflib
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import tasks  # noqa: F401  (registers the cmdp task suite with gymnasium)
from cmdp.errors import BadInputError, NonFiniteError
from cmdp.user_task import build, is_entry_point, resolve


def registered_tasks() -> list[str]:
    """Ids of the safety tasks (every registered id whose entry point lives in ``tasks``)."""
    return sorted(eid for eid, spec in gym.registry.items()
                  if isinstance(spec.entry_point, str) and spec.entry_point.startswith("tasks"))


def check_task(task: str) -> None:
    """Refuse an unknown task id, naming the closest known ones and where the full list is. A task written
    ``module.path:callable`` is checked by importing the module and finding the callable (not by calling it)."""
    from cmdp.multi_agent.envs import multi_agent_task_ids

    if is_entry_point(task):
        resolve(task)
        return
    if task in gym.registry or task in multi_agent_task_ids():
        return
    known = registered_tasks() + multi_agent_task_ids()
    close = difflib.get_close_matches(task, known, n=5, cutoff=0.5)
    hint = f"did you mean: {', '.join(close)}? " if close else ""
    raise BadInputError(f"unknown task {task!r}; {hint}valid: {', '.join(known)}, or module.path:callable "
                        "returning your own gymnasium Env (or PettingZoo ParallelEnv, for the multi-agent algorithms)")


def make_env(task: str, /, **env_kwargs: Any) -> gym.Env:
    """One environment of ``task``: ``gymnasium.make(task, **env_kwargs)`` for a registered id, or the Env that
    ``module.path:callable(**env_kwargs)`` returns (refused, naming what it returned, if not a gymnasium Env)."""
    check_task(task)
    if not is_entry_point(task):
        return gym.make(task, **env_kwargs)
    env = build(task, **env_kwargs)
    if not isinstance(env, gym.Env):
        raise BadInputError(f"bad task {task!r}: it returned a {type(env).__name__}; valid: a callable returning "
                            "a gymnasium.Env (a PettingZoo ParallelEnv only for the multi-agent algorithms)")
    return env


def make_vector_env(task: str, num_envs: int, mode: str = "sync", wrapper: Callable[[gym.Env], gym.Env] | None = None,
                    **env_kwargs) -> gym.vector.SyncVectorEnv | gym.vector.AsyncVectorEnv:
    """``num_envs`` copies of ``task`` (a registered id or ``module.path:callable``, :func:`make_env`) that reset
    themselves in the same step an episode ends (``AutoresetMode.SAME_STEP``): the final observation and info
    of an ended episode come in ``infos["final_obs"]`` / ``infos["final_info"]``. ``wrapper`` (e.g. the safety
    layer) wraps each copy."""
    check_task(task)
    vector_cls = gym.vector.SyncVectorEnv if mode == "sync" else gym.vector.AsyncVectorEnv
    wrap = wrapper or (lambda env: env)
    fns = [lambda: wrap(make_env(task, **env_kwargs)) for _ in range(num_envs)]
    return vector_cls(fns, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


PROBE_STEPS = 200


def check_cost_keys(task: str, keys: tuple[str, ...], steps: int = PROBE_STEPS, seed: int = 0,
                    **env_kwargs: Any) -> None:
    """Refuse, before training, a task whose steps never carry one of the cost ``keys`` in their info.

    Steps one fresh env with random actions (resetting when an episode ends) for ``steps`` steps, or until
    every key has been seen. Without this a gymnasium env with no ``info["cost"]`` would train as if every step
    were free. The message names the keys its steps did carry, so the user can point ``--cost-keys`` at theirs.
    """
    env = make_env(task, **env_kwargs)
    missing, carried = set(keys), set()
    try:
        env.action_space.seed(seed)
        env.reset(seed=seed)
        for _ in range(steps):
            _, _, term, trunc, info = env.step(env.action_space.sample())
            carried |= set(info)
            missing -= set(info)
            if not missing:
                return
            if term or trunc:
                env.reset()
    finally:
        env.close()
    numeric = sorted(k for k in carried if not k.startswith("_"))
    raise BadInputError(
        f"task {task!r}: its steps never carried the cost key(s) {', '.join(repr(k) for k in sorted(missing))} "
        f"in {steps} random steps, so it would train as if every step were free; the info keys its steps "
        f"carried: {', '.join(numeric) or '(none)'}; valid: --cost-keys naming keys the env reports (or "
        "put the step's cost in info['cost'])")


def step_costs(infos: dict, done: np.ndarray, key: str = "cost") -> np.ndarray:
    """Per-env cost ``info[key]`` of the step just taken ``[E]``. For envs whose episode ended this step, the
    vector env has already reset them and their step info sits in ``final_info``."""
    cost = np.zeros(done.shape[0], dtype=np.float64)
    if key in infos:
        cost = np.where(infos.get("_" + key, np.ones_like(done)), infos[key], 0.0).astype(np.float64)
    if done.any():
        final = infos.get("final_info", {})
        if key in final:
            cost = np.where(done, np.asarray(final[key], dtype=np.float64), cost)
    if not np.all(np.isfinite(cost)):
        raise NonFiniteError(f"non-finite cost {key!r} from the environment: {cost}")
    return cost


def step_cost_matrix(infos: dict, done: np.ndarray, keys: tuple[str, ...] = ("cost",),
                     out: np.ndarray | None = None, any_done: bool | None = None, check: bool = True) -> np.ndarray:
    """The costs of the step just taken, one column per key: ``[E, m]`` float64, column j equal to
    :func:`step_costs` of key j (written once per step for all keys: the rollout calls it every step).

    The rollout passes ``out`` (a zeroed ``[E, m]`` float64 row of its epoch buffer, written in place and
    returned), ``any_done`` (``done.any()``, which it has already) and ``check=False`` (it checks the whole
    epoch's costs at once afterwards: :func:`check_finite_costs`)."""
    if out is None:
        out = np.zeros((done.shape[0], len(keys)))
    if any_done is None:
        any_done = bool(done.any())
    final = infos.get("final_info", {}) if any_done else None
    for j, key in enumerate(keys):
        if key in infos:
            mask = infos.get("_" + key)
            out[:, j] = infos[key] if mask is None else np.where(mask, infos[key], 0.0)
        if final is not None and key in final:
            out[done, j] = np.asarray(final[key], dtype=np.float64)[done]
    if check:
        check_finite_costs(out, keys)
    return out


def check_finite_costs(costs: np.ndarray, keys: tuple[str, ...]) -> None:
    """Refuse non-finite costs ``[..., m]`` (column j of key j), naming the first bad key and its values."""
    if not np.isfinite(costs).all():
        bad = next(j for j in range(len(keys)) if not np.isfinite(costs[..., j]).all())
        column = costs[..., bad]
        where = np.flatnonzero(~np.isfinite(column).reshape(-1, column.shape[-1]).all(axis=-1))[0]
        raise NonFiniteError(f"non-finite cost {keys[bad]!r} from the environment: "
                             f"{column.reshape(-1, column.shape[-1])[where]}")


def final_observations(infos: dict, done: np.ndarray) -> np.ndarray:
    """The last observations ``[k, obs_dim]`` of the episodes that ended this step (rows where ``done``)."""
    return np.stack([infos["final_obs"][i] for i in np.flatnonzero(done)])
