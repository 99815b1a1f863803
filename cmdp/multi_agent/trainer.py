"""The multi-agent training loop: the single-agent trainer's plan, checkpoints, progress.csv, TensorBoard and
progress bar (cmdp/trainer.py, cmdp/logger.py, cmdp/checkpoint.py) around the multi-agent sampler and
update. progress.csv has the contract columns (ep_return, ep_cost: the team's episode return and cost)
followed by the algorithm's columns, per-agent ones named ``<column>_<agent>`` (``ep_cost_agent_0``,
``kl_agent_1``, ``multiplier_agent_0``, ``case_agent_1``, ...)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch

from cmdp import distributed
from cmdp.checkpoint import save_checkpoint
from cmdp.config import TrainConfig, save_run_config
from cmdp.errors import BadInputError
from cmdp.logger import ProgressBar, ProgressLog
from cmdp.multi_agent.algorithm import multi_agent_class
from cmdp.multi_agent.envs import make_parallel_envs
from cmdp.multi_agent.policy import make_multi_agent_policy, state_space_of
from cmdp.multi_agent.sampler import MultiAgentCollector
from cmdp.policies import IdentityNormalizer, RunningNormalizer
from cmdp.run_files import PROGRESS_FILE, RUN_CONFIG_FILE
from cmdp.surrogates.units import cost_discount


def make_normalizers(env: Any, agents: list[str], enabled: bool) -> dict[str, RunningNormalizer]:
    """One running normaliser per agent's observation and one (key "state") for the global state."""
    cls = RunningNormalizer if enabled else IdentityNormalizer
    out = {a: cls(env.observation_space(a).shape) for a in agents}
    out["state"] = cls(state_space_of(env).shape)
    return out


def train(train_cfg: TrainConfig, algo_cfg: Any, resume: bool = False, trust_checkpoint: bool = False) -> Path:
    """Run (or resume) one multi-agent run (the configs already checked by ``check_configs``)."""
    from cmdp.trainer import _shared_checkpoint, episode_columns, plan_epochs, run_epoch, seed_everything

    if distributed.world_size() > 1:
        raise BadInputError(f"{train_cfg.algo} runs in one process; valid: --nproc 1 (multi-agent runs do not "
                            "take torch.distributed yet)")
    if getattr(train_cfg, "safety_layer", False):
        raise BadInputError(f"--safety-layer does not apply to multi-agent runs ({train_cfg.algo}); valid: drop "
                            "--safety-layer, or a single-agent algorithm on a single-agent task")
    plan = plan_epochs(train_cfg)
    run_dir = train_cfg.run_dir()
    checkpoint = _shared_checkpoint(run_dir, trust_checkpoint) if resume else None
    if resume and checkpoint is None:
        print(f"no checkpoint in {run_dir}: starting from scratch")
    torch.set_num_threads(train_cfg.torch_threads)
    seed_everything(train_cfg.seed)
    cls = multi_agent_class(train_cfg.algo)
    envs = make_parallel_envs(train_cfg.task, train_cfg.num_envs, **train_cfg.env_kwargs())
    policy = make_multi_agent_policy(envs[0], train_cfg.hidden, train_cfg.activation, train_cfg.log_std_init,
                                     cls.critic_input, getattr(algo_cfg, "share_actors", False))
    normalizers = make_normalizers(envs[0], policy.agents, train_cfg.obs_normalize)
    algorithm = cls(policy, algo_cfg, train_cfg)

    start_epoch, recent = 0, []
    if checkpoint is not None:
        start_epoch, state = checkpoint
        policy.load_state_dict(state["agent"])
        algorithm.load_state_dict(state["algorithm"])
        for key, norm in normalizers.items():
            norm.load_state_dict(state["normalizer"][key])
        torch.set_rng_state(state["torch_rng"])
        recent = [tuple(e) for e in state["recent_episodes"]]
    run_dir.mkdir(parents=True, exist_ok=True)
    save_run_config(run_dir / RUN_CONFIG_FILE, train_cfg, algo_cfg)
    collector = MultiAgentCollector(envs, policy, normalizers, train_cfg.gamma, train_cfg.lam, train_cfg.lam_c,
                                    seed=train_cfg.seed + 104729 * start_epoch, name=train_cfg.task,
                                    gamma_c=cost_discount(train_cfg))
    collector.recent.extend(recent)
    log = ProgressLog(run_dir, resume_epoch=start_epoch if checkpoint else None, tensorboard=train_cfg.tensorboard)
    bar = ProgressBar(plan.epochs * plan.steps_per_epoch, start_epoch * plan.steps_per_epoch,
                      train_cfg.progress_bar, f"{train_cfg.algo} {train_cfg.task}")
    print(f"run directory: {run_dir}  ({len(policy.agents)} agents; team cost: {train_cfg.cost_form} episode "
          f"sum, limit {train_cfg.cost_limit})")

    wall = time.perf_counter()
    try:
        for epoch in range(start_epoch + 1, plan.epochs + 1):
            step = run_epoch(collector, algorithm.update, policy.parameters(), plan.steps_per_env, epoch)
            ep = step.batch.episodes
            row = {**episode_columns(epoch, plan.steps_per_epoch, ep),
                   **{f"ep_cost_{a}": c for a, c in step.batch.agent_costs.items()}, **step.metrics,
                   **step.timing_columns(plan.steps_per_epoch, wall)}
            log.write(row)
            bar.update(epoch * plan.steps_per_epoch, f"ret {ep.ret:8.2f} cost {ep.cost:7.2f}")
            if epoch % train_cfg.checkpoint_every == 0 or epoch == plan.epochs:
                save_checkpoint(run_dir, epoch, {
                    "epoch": epoch, "agent": policy.state_dict(), "algorithm": algorithm.state_dict(),
                    "normalizer": {k: n.state_dict() for k, n in normalizers.items()},
                    "torch_rng": torch.get_rng_state(), "recent_episodes": [list(e) for e in collector.recent],
                    "train_config": train_cfg, "algo_config": algo_cfg, "agents": list(policy.agents)})
    finally:
        bar.close()
        log.close()
        for env in envs:
            env.close()
    print(f"done: {plan.epochs} epochs; progress: {run_dir / PROGRESS_FILE}")
    return run_dir


__all__ = ["make_normalizers", "train"]
