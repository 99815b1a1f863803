"""The Python entry points, also importable from the package itself:

    import cmdp
    run = cmdp.train(algo="cpo", task="SafetyHopperVelocity-v1", total_steps=40_000, out="runs/x", seed=1)
    run.progress                    # pandas DataFrame, a row per epoch (progress.csv)
    policy = cmdp.load("runs/x")    # the latest checkpoint as a policy
    action = policy.act(obs, deterministic=True)

``cmdp.train`` takes every setting that ``cmdp train`` takes as a flag (a TrainConfig field or a field of the
algorithm's Config, by its field name) and refuses unknown ones naming the valid ones; it runs in this
process (use ``cmdp train --nproc N`` for several). ``cmdp.load`` applies the run's observation
normalisation and clips Box actions to the action space, as the training rollouts did; it reads the
checkpoint without running code from it (see :mod:`cmdp.checkpoint`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch

import tasks  # noqa: F401  (registers the task suite with gymnasium)
from cmdp.algorithms import algorithm_class
from cmdp.checkpoint import latest_checkpoint, list_checkpoints, load_checkpoint
from cmdp.config import TrainConfig, build, current_keys, split_config
from cmdp.envs import make_env
from cmdp.errors import BadInputError, choice_error
from cmdp.policies import ActorCritic, IdentityNormalizer, RunningNormalizer, make_actor_critic
from cmdp.run_files import PROGRESS_FILE, RUN_CONFIG_FILE

if TYPE_CHECKING:
    import pandas as pd


def read_configs(run_dir: str | Path) -> tuple[TrainConfig, Any]:
    """The (TrainConfig, algorithm Config) a run saved in RUN_DIR/config.json."""
    path = Path(run_dir) / RUN_CONFIG_FILE
    if not path.exists():
        raise BadInputError(f"{str(run_dir)!r} is not a run directory (no {RUN_CONFIG_FILE})")
    train_values, algo_values = split_config(json.loads(path.read_text()))
    train = build(TrainConfig, train_values)
    return train, build(algorithm_class(train.algo).Config, algo_values)


@dataclass(frozen=True)
class Policy:
    """A trained policy read back from a run: ``act`` maps raw observations (as the env returns them) to
    actions. ``config`` and ``algo_config`` are the run's settings, ``epoch`` the checkpoint's epoch."""

    agent: ActorCritic
    normalizer: RunningNormalizer
    action_space: gym.Space
    config: TrainConfig
    algo_config: Any
    epoch: int
    run_dir: Path

    def make_env(self, **kwargs: Any) -> gym.Env:
        """A fresh env of the run's task as the run trained on it: wrapped in the run's saved safety layer when
        it trained with ``--safety-layer`` (``kwargs`` go to ``gymnasium.make``, e.g. render_mode, or to the
        callable of a ``module.path:callable`` task, over the run's ``task_kwargs``)."""
        from cmdp.safety_layer import wrap_for_run

        env = make_env(self.config.task, **{**self.config.env_kwargs(), **kwargs})
        return wrap_for_run(env, self.config, self.run_dir)

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The action for one observation ``[obs_dim]`` (or actions ``[N, ...]`` for a batch ``[N, obs_dim]``):
        the mean (Gaussian) or most likely (categorical) action when ``deterministic``, else a sample (torch's
        global random state). Box actions are clipped to the action space, as in training."""
        obs = np.asarray(obs)
        single = obs.ndim == len(self.normalizer.mean.shape)
        with torch.inference_mode():
            x = torch.from_numpy(self.normalizer.normalize(obs[None] if single else obs))
            actor = self.agent.actor
            action = (actor.deterministic_action(x) if deterministic else actor.distribution(x).sample()).numpy()
        if isinstance(self.action_space, gym.spaces.Box):
            action = np.clip(action, self.action_space.low, self.action_space.high).astype(self.action_space.dtype)
        return action[0] if single else action


def load(run_dir: str | Path, epoch: int | None = None, trust_checkpoint: bool = False) -> Policy:
    """The policy of a run's latest checkpoint (by epoch number), or of checkpoint ``epoch``.

    ``trust_checkpoint=True`` also reads a checkpoint holding arbitrary pickled objects (an older cmdp's),
    which can run code: only for runs whose origin you trust."""
    run_dir = Path(run_dir)
    train, algo_config = read_configs(run_dir)
    if algorithm_class(train.algo).multi_agent:
        raise BadInputError(f"{str(run_dir)!r} is a multi-agent run ({train.algo} on {train.task}); valid: "
                            "cmdp.multi_agent.evaluate.load_team(run_dir) for its team policy, or `cmdp eval`")
    if epoch is not None:
        found = dict(list_checkpoints(run_dir))
        if epoch not in found:
            raise choice_error(f"checkpoint epoch of {str(run_dir)!r}", str(epoch), [str(e) for e in found])
        latest: tuple[int, Path] | None = (epoch, found[epoch])
    else:
        latest = latest_checkpoint(run_dir)
    if latest is None:
        raise BadInputError(f"{str(run_dir)!r} has no checkpoint under checkpoints/")
    state = load_checkpoint(latest[1], trust=trust_checkpoint)
    env = make_env(train.task, **train.env_kwargs())
    obs_space, action_space = env.observation_space, env.action_space
    env.close()
    agent = make_actor_critic(obs_space, action_space, train.hidden, train.activation, train.log_std_init,
                              n_costs=train.n_costs)
    agent.load_state_dict(state["agent"])
    agent.eval()
    assert isinstance(obs_space, gym.spaces.Box)  # make_actor_critic refused any other observation space
    normalizer = RunningNormalizer(obs_space.shape) if train.obs_normalize else IdentityNormalizer(obs_space.shape)
    normalizer.load_state_dict(state["normalizer"])
    return Policy(agent, normalizer, action_space, train, algo_config, latest[0], run_dir)


@dataclass(frozen=True)
class Run:
    """A training run on disk: its directory and settings; ``progress`` reads RUN_DIR/progress.csv."""

    run_dir: Path
    config: TrainConfig
    algo_config: Any

    @property
    def progress(self) -> pd.DataFrame:
        """One row per epoch: epoch, total_steps, ep_return, ep_cost, ep_length and the algorithm's metrics."""
        import pandas as pd

        return pd.read_csv(self.run_dir / PROGRESS_FILE)

    def policy(self, trust_checkpoint: bool = False) -> Policy:
        """The run's latest checkpoint as a :class:`Policy` (:func:`load`)."""
        return load(self.run_dir, trust_checkpoint=trust_checkpoint)


def train(algo: str = TrainConfig.algo, task: str = TrainConfig.task, total_steps: int = TrainConfig.total_steps,
          out: str | Path | None = None, *, resume: bool = False, trust_checkpoint: bool = False,
          **settings: Any) -> Run:
    """Train (or with ``resume`` continue) a run in this process and return it.

    ``settings`` are any TrainConfig or algorithm Config fields by name (``steps_per_epoch=4000``,
    ``cost_limit=10``, ``target_kl=0.01``, ...); ``out`` defaults to runs/<algo>-<task>-seed<seed>. Bad values
    raise :class:`~cmdp.errors.BadInputError` naming the valid ones before anything runs."""
    from cmdp.trainer import train as run_training

    cls = algorithm_class(algo)
    train_names = {f.name for f in dataclasses.fields(TrainConfig)}
    algo_names = {f.name for f in dataclasses.fields(cls.Config)}
    settings = current_keys(cls.Config, settings)
    for key in settings:
        if key not in train_names | algo_names:
            raise choice_error(f"setting for {algo}", key, sorted((train_names | algo_names) - {"algo", "task"}))
    given = {"algo": algo, "task": task, "total_steps": total_steps, "out": str(out) if out is not None else ""}
    train_cfg = build(TrainConfig, {k: v for k, v in settings.items() if k in train_names}, given)
    algo_cfg = build(cls.Config, {k: v for k, v in settings.items() if k not in train_names})
    run_dir = run_training(train_cfg, algo_cfg, resume=resume, trust_checkpoint=trust_checkpoint)
    return Run(Path(run_dir), train_cfg, algo_cfg)
