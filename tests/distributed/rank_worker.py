"""One rank of the two-process checks: ``python rank_worker.py OUT_DIR`` with RANK, WORLD_SIZE, MASTER_ADDR
and MASTER_PORT set (by ``conftest.run_ranks``): gradients, pooled statistics and whole training runs (PPO-L,
CPO, a resume). Each rank saves what it found to ``OUT_DIR/rank<r>.pt``; the tests compare the ranks' files
with each other and with one-process answers.
"""

from __future__ import annotations

import os
import sys
import types
from collections import deque
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from cmdp import distributed, trainer
from cmdp.algorithms import algorithm_class
from cmdp.algorithms.base import clipped_surrogate_loss
from cmdp.batch import Batch, EpisodeStats
from cmdp.config import TrainConfig
from cmdp.policies import RunningNormalizer, make_actor_critic
from cmdp.rollout import Collector, RunningEpisodes, StatisticsExchange, advantage_moments

TIMEOUT_S = float(os.environ.get("CMDP_TEST_TIMEOUT_S", "60"))


def flat_grads(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.grad.reshape(-1) for p in module.parameters()]).clone()


def ppo_loss_gradient(rows: slice, weight_by_samples: bool = True) -> dict[str, torch.Tensor]:
    """The gradient of PPO's clipped loss plus both critics' squared errors on ``rows`` of a fixed batch of 4
    (the same on every rank), all-reduced over the ranks; and, on every rank, the one-process gradient on
    all 4 rows."""
    torch.manual_seed(0)
    obs_space = gym.spaces.Box(-1, 1, (3,), np.float32)
    act_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    agent = make_actor_critic(obs_space, act_space, (8,))
    obs, act = torch.randn(4, 3), torch.randn(4, 2)
    adv, ret, ret_c = torch.randn(4), torch.randn(4), torch.randn(4)
    old_logp = agent.actor.distribution(obs).log_prob(act).detach() + 0.3 * torch.randn(4)  # ratios != 1

    def backward(idx: slice) -> None:
        agent.zero_grad(set_to_none=True)
        dist = agent.actor.distribution(obs[idx])
        loss = clipped_surrogate_loss(dist.log_prob(act[idx]), old_logp[idx], adv[idx], 0.2)
        loss = loss + (agent.reward_critic(obs[idx]) - ret[idx]).pow(2).mean()
        loss = loss + (agent.cost_critic(obs[idx]) - ret_c[idx]).pow(2).mean()
        loss.backward()

    backward(slice(0, 4))
    whole = flat_grads(agent)
    backward(rows)
    local = flat_grads(agent)
    n = len(range(4)[rows])
    distributed.average_gradients(agent.parameters(), float(n) if weight_by_samples else 1.0)
    return {"whole": whole, "reduced": flat_grads(agent), "local": local}


def pooled_statistics() -> dict[str, object]:
    """Advantage moments, episode statistics and observation statistics pooled over ranks whose data differ
    in size; each rank also returns its own data so the test can pool it in one process."""
    r = distributed.rank()
    rng = np.random.default_rng(10 + r)
    adv, adv_c = rng.normal(1.0, 2.0, 5 + 3 * r), rng.normal(-1.0, 0.5, 5 + 3 * r)  # 5 and 8 samples

    # Episode statistics: the Collector's own method on stand-ins for its episode sums.
    def episode_stats(finished: list, recent: list) -> tuple:
        running = RunningEpisodes(2, 1, gamma=0.99)
        running.ret[:], running.cost[:, 0], running.length[:] = [1.0 + r, 2.0], [0.5, 0.25 * r], [3, 4 + r]
        running.disc_cost[:, 0] = [0.4, 0.2]
        fake = types.SimpleNamespace(episodes=running, m=1, recent=deque(recent))
        s = Collector._episode_stats(fake, finished)
        return (s.ret, s.cost, s.length, s.discounted_cost, s.count)

    # (return, cost, length, discounted cost) of 3 episodes on rank 0, 1 on rank 1
    episodes = [(float(rng.normal()), float(rng.normal()), float(rng.integers(1, 9)), float(rng.normal()))
                for _ in range(3 - 2 * r)]
    cases = {
        "both_finished": episode_stats(episodes, []),
        "one_finished": episode_stats(episodes if r == 1 else [], []),
        "recent_only": episode_stats([], episodes),
        "in_progress": episode_stats([], []),
    }

    # Observation statistics: rank 0 takes 37 steps, rank 1 30 (it joins the remaining exchanges with None).
    obs = rng.normal(3.0, 2.0, (37 - 7 * r, 2, 4))
    normalizer = RunningNormalizer((4,))
    exchange = StatisticsExchange(normalizer, every=16)
    rounds = exchange.rounds(len(obs))
    normalized_at = []  # what each step would be normalised with (the same on both ranks)
    for t in range(rounds):
        exchange.step(obs[t] if t < len(obs) else None)
        normalized_at.append(normalizer.normalize(np.ones((1, 4))))
    exchange.finish()
    return {"adv": adv, "adv_c": adv_c, "moments": advantage_moments(adv, adv_c), "episodes": episodes,
            "episode_stats": cases, "obs": obs, "obs_mean": normalizer.mean, "obs_var": normalizer.var,
            "obs_count": normalizer.count, "normalized_at": np.concatenate(normalized_at)}


def learner_update() -> dict[str, object]:
    """``shared_update`` in learner mode on batches of 30 (rank 0) and 20 (rank 1) random samples, with the
    same PPO-L (seeded alike on both ranks); beside it, on every rank, the one-process update of a fresh copy on
    the two batches concatenated in rank order, and on this rank's batch alone."""
    obs_space = gym.spaces.Box(-1, 1, (3,), np.float32)
    act_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    train_cfg = TrainConfig(algo="ppo_lag", task="TinyCMDP-v0", total_steps=1000, steps_per_epoch=50, seed=5)
    algo_cfg = algorithm_class("ppo_lag").Config(update_iters=4, minibatch_size=16)

    def fresh() -> tuple[torch.nn.Module, object]:
        torch.manual_seed(0)
        agent = make_actor_critic(obs_space, act_space, (8,))
        with distributed.alone():  # built as in one process (the minibatch generator's seed is rank 0's)
            return agent, algorithm_class("ppo_lag")(agent, algo_cfg, train_cfg)

    agent, algorithm = fresh()
    rng = torch.Generator().manual_seed(100 + distributed.rank())
    n = 30 - 10 * distributed.rank()
    obs, act = torch.randn(n, 3, generator=rng), torch.randn(n, 2, generator=rng)
    with torch.no_grad():
        old = agent.actor.dist_params(obs)
        logp = agent.actor.distribution_from_params(old).log_prob(act) + 0.1 * torch.randn(n, generator=rng)
    episodes = EpisodeStats(ret=1.0, cost=30.0, length=10.0, discounted_cost=20.0, count=3)  # pooled alike
    batch = Batch(obs=obs, act=act, logp=logp, old_params=old, adv=torch.randn(n, generator=rng),
                  adv_c=torch.randn(n, generator=rng), ret=torch.randn(n, generator=rng),
                  ret_c=torch.randn(n, generator=rng), episodes=episodes)
    both = distributed.all_gather_object(batch)
    metrics = distributed.shared_update(algorithm.update, batch, agent, algorithm, "learner")
    results: dict[str, object] = {"params": torch.cat([p.detach().reshape(-1) for p in agent.parameters()]),
                                  "multiplier": algorithm.multiplier.state_dict(), "metrics": metrics,
                                  "adam": algorithm.state_dict()["learner"]["optimizer"]}
    for name, data in (("pooled", distributed.concat_batches(both)), ("own", batch)):
        ref_agent, ref_algorithm = fresh()
        with distributed.alone():
            ref_metrics = ref_algorithm.update(data)
        results[name] = {"params": torch.cat([p.detach().reshape(-1) for p in ref_agent.parameters()]),
                         "multiplier": ref_algorithm.multiplier.state_dict(), "metrics": ref_metrics,
                         "n": len(data)}
    return results


def training_run(algo: str, out: Path, steps_per_epoch: int, epochs: int, resume: bool = False,
                 dist_update: str = "learner", **algo_settings: object) -> dict[str, object]:
    """A real ``trainer.train`` run; returns this rank's final parameters, statistics and batch sizes."""
    agents, algorithms, batches = [], [], []
    real_make, real_class = trainer.make_actor_critic, trainer.algorithm_class

    def make_and_keep(*args, **kwargs):
        agents.append(real_make(*args, **kwargs))
        return agents[-1]

    def class_that_keeps(name):
        class Kept(real_class(name)):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **kwargs)
                algorithms.append(self)
        return Kept

    class RecordingCollector(Collector):
        def collect(self, steps_per_env):
            batch = super().collect(steps_per_env)
            batches.append((len(batch), float(batch.obs.sum()), float(batch.adv.mean())))
            return batch

    trainer.make_actor_critic, trainer.algorithm_class = make_and_keep, class_that_keeps
    trainer.Collector = RecordingCollector
    try:
        cfg = TrainConfig(algo=algo, task="TinyCMDP-v0", total_steps=epochs * steps_per_epoch,
                          steps_per_epoch=steps_per_epoch, num_envs=2, hidden=(16,), out=str(out),
                          checkpoint_every=1, tensorboard=False, progress_bar=False, seed=3,
                          dist_update=dist_update)
        trainer.train(cfg, algorithm_class(algo).Config(**algo_settings), resume=resume)
    finally:
        trainer.make_actor_critic, trainer.algorithm_class = real_make, real_class
        trainer.Collector = Collector
    multiplier = getattr(algorithms[0], "multiplier", None)
    return {"params": torch.cat([p.detach().reshape(-1) for p in agents[0].parameters()]), "batches": batches,
            "multiplier": multiplier.state_dict() if multiplier is not None else None}


def checks(out: Path) -> dict[str, object]:
    half = slice(2 * distributed.rank(), 2 * distributed.rank() + 2)
    results: dict[str, object] = {"halves": ppo_loss_gradient(half)}
    three_one = slice(0, 3) if distributed.rank() == 0 else slice(3, 4)
    results["three_one"] = ppo_loss_gradient(three_one)
    results["three_one_unweighted"] = ppo_loss_gradient(three_one, weight_by_samples=False)
    results["pooled"] = pooled_statistics()
    results["learner_update"] = learner_update()
    # 101 vector steps of 2 envs: rank 0 takes 51, rank 1 50 (102 and 100 samples), 2 minibatches each.
    results["ppo_lag"] = training_run("ppo_lag", out / "ppo_lag", 202, 3, update_iters=3, minibatch_size=64)
    results["ppo_lag_resumed"] = training_run("ppo_lag", out / "ppo_lag", 202, 4, resume=True, update_iters=3,
                                              minibatch_size=64)
    # the same with every rank updating (one gradient all-reduce per minibatch of 32 per rank)
    results["ppo_lag_allreduce"] = training_run("ppo_lag", out / "ppo_lag_allreduce", 202, 3,
                                                dist_update="allreduce", update_iters=3, minibatch_size=32)
    for name, mode in (("cpo", "learner"), ("cpo_allreduce", "allreduce")):
        try:  # last, so that a failing CPO fails its own test only
            results[name] = training_run("cpo", out / name, 202, 3, dist_update=mode)
        except Exception as err:  # noqa: BLE001 (reported by the CPO test)
            results[name] = {"error": f"{type(err).__name__}: {err}"}
    return results


def main() -> None:
    out = Path(sys.argv[1])
    distributed.init_from_env(TIMEOUT_S)
    results = checks(out)
    torch.save(results, out / f"rank{distributed.rank()}.pt")
    distributed.shutdown()


if __name__ == "__main__":
    main()
