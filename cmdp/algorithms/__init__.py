"""One short module per algorithm, composed from the shared parts (policies, surrogates, solvers).

``ALGORITHMS`` maps each command-line name to the class that implements it; modules are imported only
when asked for, so a run pays only for the algorithm it uses. The registry is also where an algorithm name
is validated (:func:`algorithm_class`) and where a run's two configs are checked against each other
(:func:`check_configs`), so that :mod:`cmdp.config` never needs to import the algorithms.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

from cmdp.algorithms.base import Algorithm
from cmdp.config import SOLVER_SETTINGS, TrainConfig
from cmdp.errors import BadInputError, choice_error

ALGORITHMS: dict[str, str] = {
    "ppo": "cmdp.algorithms.ppo:PPO",
    "ppo_lag": "cmdp.algorithms.ppo_lag:PPOLag",
    "trpo": "cmdp.algorithms.trpo:TRPO",
    "trpo_lag": "cmdp.algorithms.trpo_lag:TRPOLag",
    "cpo": "cmdp.algorithms.cpo:CPO",
    "pcpo": "cmdp.algorithms.pcpo:PCPO",
    "focops": "cmdp.algorithms.focops:FOCOPS",
    "p3o": "cmdp.algorithms.p3o:P3O",
    "cup": "cmdp.algorithms.cup:CUP",
    "cppo_pid": "cmdp.algorithms.cppo_pid:CPPOPID",
    # multi-agent (PettingZoo tasks; docs/multi_agent.md)
    "ippo": "cmdp.algorithms.ippo:IPPO",
    "mappo": "cmdp.algorithms.mappo:MAPPO",
    "happo": "cmdp.algorithms.happo:HAPPO",
    "hatrpo": "cmdp.algorithms.hatrpo:HATRPO",
    "mappo_lag": "cmdp.algorithms.mappo_lag:MAPPOLag",
    "macpo": "cmdp.algorithms.macpo:MACPO",
}
MULTI_AGENT_ALGORITHMS = ("ippo", "mappo", "happo", "hatrpo", "mappo_lag", "macpo")


def algorithm_class(name: str) -> type[Algorithm]:
    """The class behind an algorithm name (``"ppo_lag"`` -> ``PPOLag``)."""
    if name not in ALGORITHMS:
        raise choice_error("algorithm", name, list(ALGORITHMS))
    module, cls = ALGORITHMS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def solver_algorithms() -> list[str]:
    """Names of the algorithms that solve a convex subproblem (``Algorithm.uses_solver``); imports them all."""
    return [name for name in ALGORITHMS if algorithm_class(name).uses_solver]


def check_configs(train: TrainConfig, algo_config: Any) -> type[Algorithm]:
    """Refuse a bad run before anything starts: the algorithm name, the run settings, the algorithm's own
    settings, and solver settings given to an algorithm that solves no subproblem (BadInputError naming the
    bad value and the valid ones). Returns the algorithm's class."""
    cls = algorithm_class(train.algo)
    train.validate()
    check_task_kind(train.algo, train.task, train.env_kwargs())
    if hasattr(algo_config, "validate"):
        algo_config.validate()
    if cls.max_constraints is not None and train.n_costs > cls.max_constraints:
        able = [name for name in ALGORITHMS if algorithm_class(name).max_constraints is None]
        raise BadInputError(f"bad value for cost_keys: {train.cost_keys!r} ({train.n_costs} constraints); "
                            f"{train.algo} takes {cls.max_constraints}; valid: one key, or an algorithm that "
                            f"takes several: {', '.join(able)}")
    if not cls.uses_solver:
        defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
        given = [name for name in SOLVER_SETTINGS if getattr(train, name) != defaults[name]]
        if given:
            raise solver_settings_error(train.algo, given)
    return cls


def check_task_kind(algo: str, task: str, task_kwargs: dict[str, Any] | None = None) -> None:
    """Refuse a single-agent algorithm on a multi-agent task and the reverse, naming what fits. An id with both
    forms (the Shadow-hand tasks: a gymnasium env and a two-agent ParallelEnv) takes either kind. The kind of a
    ``module.path:callable`` task is what it returns (built once with ``task_kwargs``): a PettingZoo ParallelEnv
    takes the multi-agent algorithms only, a gymnasium Env the single-agent ones only."""
    from cmdp.multi_agent.envs import multi_agent_task_ids, task_kind
    from cmdp.user_task import is_entry_point

    multi_algo = algo in MULTI_AGENT_ALGORITHMS
    single_algos = ", ".join(n for n in ALGORITHMS if n not in MULTI_AGENT_ALGORITHMS)
    kind = task_kind(task, **(task_kwargs or {}))
    if not multi_algo and kind == "multi":
        what = "returns a PettingZoo ParallelEnv (a multi-agent task)" if is_entry_point(task) else "a multi-agent task"
        raise BadInputError(f"{algo} is a single-agent algorithm and {task!r} {what}; valid for this task: --algo "
                            f"{', '.join(MULTI_AGENT_ALGORITHMS)}")
    if multi_algo and kind == "single":
        if is_entry_point(task):
            raise BadInputError(f"{algo} is a multi-agent algorithm and {task!r} returns a gymnasium Env (a "
                                f"single-agent task); valid for this task: --algo {single_algos}; or a callable "
                                "returning a PettingZoo ParallelEnv")
        raise BadInputError(f"{algo} is a multi-agent algorithm and {task!r} a single-agent task; valid: a "
                            f"multi-agent task ({', '.join(multi_agent_task_ids())}, or module.path:callable "
                            f"returning a PettingZoo ParallelEnv) or a single-agent algorithm ({single_algos})")


def solver_settings_error(algo: str, names: list[str]) -> BadInputError:
    """The error for solver settings given to an algorithm that solves no subproblem."""
    flags = ", ".join("--" + n.replace("_", "-") for n in names)
    return BadInputError(f"{algo} solves no convex subproblem, so {flags} does not apply to it; valid: drop "
                         f"{flags}, or an algorithm that takes a solver: {', '.join(solver_algorithms())}")


__all__ = ["ALGORITHMS", "MULTI_AGENT_ALGORITHMS", "Algorithm", "algorithm_class", "check_configs",
           "check_task_kind", "solver_algorithms",
           "solver_settings_error"]
