"""The training loop: sample an epoch, hand it to the algorithm, log a row, checkpoint.

Everything a resumed run needs is in the checkpoint: agent, algorithm state (optimisers, multipliers),
observation statistics and random-number state. ``progress.csv`` is cut back to the checkpoint's epoch on
resume, so a killed run continues without a lost or duplicated epoch.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from cmdp import distributed
from cmdp.algorithms import algorithm_class, check_configs
from cmdp.batch import EpisodeStats
from cmdp.checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from cmdp.config import TrainConfig, save_run_config
from cmdp.envs import check_cost_keys, make_vector_env
from cmdp.errors import BadInputError, NonFiniteError, UnsafeCheckpointError
from cmdp.logger import ProgressBar, ProgressLog
from cmdp.policies import IdentityNormalizer, RunningNormalizer, make_actor_critic
from cmdp.rollout import Collector
from cmdp.run_files import PROGRESS_FILE, RUN_CONFIG_FILE
from cmdp.surrogates.units import cost_discount


@dataclass
class EpochPlan:
    """How an epoch's steps are split: ``steps_per_env`` steps in each of this rank's envs."""

    epochs: int
    steps_per_env: int
    steps_per_epoch: int  # actually sampled per epoch, summed over envs and ranks


def plan_epochs(train: TrainConfig, world_size: int | None = None, rank: int | None = None) -> EpochPlan:
    """The plan of rank ``rank`` of ``world_size`` (default: this process's).

    An epoch is U = steps_per_epoch // num_envs steps of a rank's vector env (each one sample per env); the U
    are dealt out as evenly as they go, the first U % world_size ranks taking one more, so the ranks together
    sample exactly U * num_envs = steps_per_epoch (rounded down to a multiple of num_envs) however many ranks
    there are. The algorithms weight every rank by its sample count.
    """
    world_size = distributed.world_size() if world_size is None else world_size
    rank = distributed.rank() if rank is None else rank
    vector_steps = train.steps_per_epoch // train.num_envs
    if vector_steps < world_size:
        raise BadInputError(f"bad value for steps_per_epoch: {train.steps_per_epoch}; valid: at least "
                            f"num_envs x processes = {train.num_envs * world_size} (every process steps its "
                            f"{train.num_envs} envs at least once per epoch)")
    share = vector_steps // world_size + (1 if rank < vector_steps % world_size else 0)
    return EpochPlan(max(1, math.ceil(train.total_steps / train.steps_per_epoch)), share,
                     vector_steps * train.num_envs)


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)


def train(train_cfg: TrainConfig, algo_cfg: Any, resume: bool = False, trust_checkpoint: bool = False) -> Path:
    """Run (or resume) one training run; returns its run directory. ``trust_checkpoint`` lets a resume load a
    checkpoint that holds arbitrary pickled objects (an older cmdp's; see :mod:`cmdp.checkpoint`)."""
    if check_configs(train_cfg, algo_cfg).multi_agent:
        from cmdp.multi_agent.trainer import train as train_multi_agent

        return train_multi_agent(train_cfg, algo_cfg, resume, trust_checkpoint)
    plan = plan_epochs(train_cfg)
    run_dir = train_cfg.run_dir()
    checkpoint = _shared_checkpoint(run_dir, trust_checkpoint) if resume else None
    if resume and checkpoint is None and distributed.is_main():
        print(f"no checkpoint in {run_dir}: starting from scratch")
    torch.set_num_threads(train_cfg.torch_threads)
    rank_seed = train_cfg.seed + 1000 * distributed.rank()
    seed_everything(rank_seed)

    env_kwargs = train_cfg.env_kwargs()
    check_cost_keys(train_cfg.task, train_cfg.cost_key_list(), seed=rank_seed, **env_kwargs)
    # The safety layer is part of the env (cmdp/safety_layer): fitted now (every rank fits the same model from
    # the run's seed), or read back from the run when resuming.
    from cmdp.safety_layer import training_wrapper

    wrapper = training_wrapper(train_cfg, run_dir, resume=checkpoint is not None, save=distributed.is_main())
    seed_everything(rank_seed)
    envs = make_vector_env(train_cfg.task, train_cfg.num_envs, train_cfg.vector_mode, wrapper=wrapper,
                           **env_kwargs)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, train_cfg.hidden,
                              train_cfg.activation, train_cfg.log_std_init, n_costs=train_cfg.n_costs)
    distributed.broadcast_module(agent)
    obs_space = envs.single_observation_space
    assert isinstance(obs_space, gym.spaces.Box)  # make_actor_critic refused any other observation space
    obs_shape = obs_space.shape
    normalizer = RunningNormalizer(obs_shape) if train_cfg.obs_normalize else IdentityNormalizer(obs_shape)
    algorithm = algorithm_class(train_cfg.algo)(agent, algo_cfg, train_cfg)

    start_epoch, recent = 0, []
    if checkpoint is not None:  # every rank loads the same checkpoint, so the ranks start identical again
        start_epoch, state = checkpoint
        agent.load_state_dict(state["agent"])
        algorithm.load_state_dict(state["algorithm"])
        normalizer.load_state_dict(state["normalizer"])
        recent = _restore_rank_state(state, rank_seed + 104729 * start_epoch)
    if distributed.is_main():
        run_dir.mkdir(parents=True, exist_ok=True)
        save_run_config(run_dir / RUN_CONFIG_FILE, train_cfg, algo_cfg)
    # A resumed run resets its envs with a fresh seed so it does not replay the episodes it already saw.
    collector = Collector(envs, agent, normalizer, train_cfg.gamma, train_cfg.lam, train_cfg.lam_c,
                          seed=rank_seed + 104729 * start_epoch, cost_keys=train_cfg.cost_key_list(),
                          gamma_c=cost_discount(train_cfg))
    collector.recent.extend(recent)
    log = ProgressLog(run_dir, resume_epoch=start_epoch if checkpoint else None,
                      tensorboard=train_cfg.tensorboard)
    bar = ProgressBar(plan.epochs * plan.steps_per_epoch, start_epoch * plan.steps_per_epoch,
                      train_cfg.progress_bar, f"{train_cfg.algo} {train_cfg.task}")
    if distributed.is_main():
        keys = train_cfg.cost_key_list()
        limits = ", ".join(f"{k} <= {d:g}" for k, d in zip(keys, train_cfg.cost_limits(), strict=True))
        print(f"run directory: {run_dir}  (cost: {train_cfg.cost_form} episode sum, limit "
              + (f"{train_cfg.cost_limit})" if keys == ("cost",) else f"{limits}; ep_cost is their sum)"))

    def checkpoint_state(epoch: int, ranks: list[dict[str, Any]]) -> dict[str, Any]:
        return {"epoch": epoch, "agent": agent.state_dict(), "algorithm": algorithm.state_dict(),
                "normalizer": normalizer.state_dict(), **ranks[0], "ranks": ranks, "train_config": train_cfg,
                "algo_config": algo_cfg}

    epoch, saved = start_epoch, start_epoch
    wall = time.perf_counter()

    def update(batch: Any) -> Mapping[str, Any]:  # every rank's batch -> one update (--dist-update)
        return distributed.shared_update(algorithm.update, batch, agent, algorithm, train_cfg.dist_update)

    try:
        for epoch in range(start_epoch + 1, plan.epochs + 1):
            step = run_epoch(collector, update, agent.parameters(), plan.steps_per_env, epoch,
                             f"; the last good checkpoint is epoch {saved}")
            ep = step.batch.episodes
            cost_sum = distributed.all_reduce_sum(torch.tensor([collector.last_cost_sum])).item()
            row = {**episode_columns(epoch, plan.steps_per_epoch, ep), "epoch_cost_sum": cost_sum,
                   **per_key_costs(train_cfg, ep), **step.metrics,
                   **(_safety_metrics(envs) if wrapper is not None else {}),
                   **step.timing_columns(plan.steps_per_epoch, wall)}
            log.write(row)
            bar.update(epoch * plan.steps_per_epoch, f"ret {ep.ret:8.2f} cost {ep.cost:7.2f}")
            if epoch % train_cfg.checkpoint_every == 0 or epoch == plan.epochs:
                # The ranks' models are identical; their random streams and recent episodes are their own.
                ranks = distributed.all_gather_object({"torch_rng": torch.get_rng_state(),
                                                       "recent_episodes": list(collector.recent)})
                if distributed.is_main():
                    save_checkpoint(run_dir, epoch, checkpoint_state(epoch, ranks))
                saved = epoch
    finally:  # a killed run keeps its last checkpoint and every logged row; --resume continues from there
        bar.close()
        log.close()
        envs.close()
    if distributed.is_main():
        print(f"done: {plan.epochs} epochs; progress: {run_dir / PROGRESS_FILE}")
    return run_dir


@dataclass
class EpochResult:
    """One epoch of training: the batch collected (a Batch, or a MultiAgentBatch), the update's metrics and
    when each part ended (``time.perf_counter()`` seconds)."""

    batch: Any
    metrics: Mapping[str, Any]
    t_start: float
    t_collected: float
    t_updated: float

    def timing_columns(self, steps_per_epoch: int, wall_start: float) -> dict[str, float]:
        """The progress columns time_rollout, time_update (s), steps_per_s and wall_time (s since
        ``wall_start``)."""
        return {"time_rollout": self.t_collected - self.t_start, "time_update": self.t_updated - self.t_collected,
                "steps_per_s": steps_per_epoch / (self.t_updated - self.t_start),
                "wall_time": time.perf_counter() - wall_start}


def run_epoch(collector: Any, update: Callable[[Any], Mapping[str, Any]], parameters: Iterable[torch.Tensor],
              steps_per_env: int, epoch: int, note: str = "") -> EpochResult:
    """Collect ``steps_per_env`` steps per env with ``collector``, call ``update`` (the algorithm's update, or
    its rank-shared form) on the batch and return its metrics, and refuse
    an update that left any of ``parameters`` non-finite (NonFiniteError naming the epoch, then ``note``).
    Used by the single- and the multi-agent trainer."""
    t0 = time.perf_counter()
    batch = collector.collect(steps_per_env)
    t1 = time.perf_counter()
    metrics = update(batch)
    t2 = time.perf_counter()
    if not all(torch.isfinite(p).all() for p in parameters):
        raise NonFiniteError(f"the update of epoch {epoch} produced non-finite parameters{note}")
    return EpochResult(batch, metrics, t0, t1, t2)


def episode_columns(epoch: int, steps_per_epoch: int, episodes: EpisodeStats) -> dict[str, float]:
    """The leading progress columns: epoch, total_steps and the epoch's episode statistics (ep_return, ep_cost,
    ep_length, ep_discounted_cost, episodes)."""
    return {"epoch": epoch, "total_steps": epoch * steps_per_epoch, "ep_return": episodes.ret,
            "ep_cost": episodes.cost, "ep_length": episodes.length, "ep_discounted_cost": episodes.discounted_cost,
            "episodes": episodes.count}


def per_key_costs(train: TrainConfig, episodes: Any) -> dict[str, float]:
    """The progress columns of each cost key: ``ep_cost_<key>`` (undiscounted) and ``ep_discounted_cost_<key>``;
    none for the default single key ``cost`` (``ep_cost`` is then the key's own column)."""
    keys = train.cost_key_list()
    if keys == ("cost",):
        return {}
    out = {f"ep_cost_{k}": c for k, c in zip(keys, episodes.costs, strict=True)}
    out.update({f"ep_discounted_cost_{k}": c for k, c in zip(keys, episodes.discounted_costs, strict=True)})
    return out


def _safety_metrics(envs: gym.vector.SyncVectorEnv | gym.vector.AsyncVectorEnv) -> dict[str, float]:
    """The safety layer's epoch: mean |a' - a|, fraction of steps it changed the action, mean active
    constraints, steps with contradicting constraints (summed over envs and ranks)."""
    stats = distributed.all_reduce_sum(torch.from_numpy(np.sum(envs.call("pop_stats"), axis=0))).numpy()
    steps = max(stats[0], 1.0)
    return {"safety_shift": stats[1] / steps, "safety_projected": stats[2] / steps,
            "safety_active": stats[3] / steps, "safety_infeasible": float(stats[4])}


def _shared_checkpoint(run_dir: Path, trust: bool) -> tuple[int, dict[str, Any]] | None:
    """(epoch, state) of the run's latest checkpoint, read by rank 0 and sent to every rank: all ranks start
    from the same one, also when rank 0 is still writing it or the others cannot see its disk (multi-node).
    A refused checkpoint stops every rank with the same error (not the others by a timeout)."""
    found, refused = None, ""
    if distributed.is_main():
        latest = latest_checkpoint(run_dir)
        try:
            found = (latest[0], load_checkpoint(latest[1], trust)) if latest else None
        except UnsafeCheckpointError as err:
            refused = str(err)
    found, refused = distributed.broadcast_object((found, refused))
    if refused:
        raise UnsafeCheckpointError(refused)
    return found


def _restore_rank_state(state: dict[str, Any], reseed: int) -> list[tuple[float, float, float, float]]:
    """Set this rank's torch random state from a checkpoint and return its recent episodes.

    Each rank restores its own state when the checkpoint has one per rank of this run's size; otherwise rank
    0 takes the saved (rank-0) state and the other ranks reseed with ``reseed``, so that no two ranks ever
    sample the same action noise.
    """
    ranks = state.get("ranks")
    if ranks is not None and len(ranks) == distributed.world_size():
        mine = ranks[distributed.rank()]
    elif distributed.is_main():
        mine = {"torch_rng": state["torch_rng"], "recent_episodes": state["recent_episodes"]}
    else:
        torch.manual_seed(reseed)
        return []
    torch.set_rng_state(mine["torch_rng"])
    return list(mine["recent_episodes"])
