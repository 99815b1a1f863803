"""The first-order update's minibatch step: the flat engine with the hand-derived PPO head beside the same
engine with the autograd head (and, with ``--engines``, the autograd engine).

    .venv/bin/python benchmarks/bench_minibatch_step.py [--minibatch-size 64] [--entropy-coef 0] [--repeats 7]

Hopper's sizes (11 observations, 3 actions, [64, 64] actor and critics, one cost critic), one torch thread,
PPO's clipped loss (``ppo_clip_loss(0.2)``) on a fixed random 20,000-sample batch cut into minibatches as an
epoch's pass cuts it (minibatches gathered before the timing). Each configuration runs whole passes of
``FlatEngine.step`` (or the autograd engine's step) ``--repeats`` times, alternating, and the best pass is
kept. Prints ms per minibatch step for each (wall clock, and the process's CPU time, which a busy machine
disturbs less but still does), and the load average before and after (a figure taken above a load of ~1.5 on
this 2-core machine is not a measurement).
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minibatch-size", type=int, default=64)
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--entropy-coef", type=float, default=0.0)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--engines", default="hand,autograd-head",
                        help="comma-separated: hand (flat engine, hand head), autograd-head (flat engine, "
                             "autograd head), autograd (the autograd engine)")
    args = parser.parse_args()
    import gymnasium as gym
    import numpy as np
    import torch

    from cmdp.algorithms.base import ppo_clip_loss
    from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
    from cmdp.algorithms.flat_engine import PackedBatch
    from cmdp.batch import Batch, EpisodeStats
    from cmdp.config import TrainConfig
    from cmdp.policies import make_actor_critic

    print(f"load average before: {os.getloadavg()[0]:.2f}")
    torch.set_num_threads(1)
    n = args.samples
    gen = torch.Generator().manual_seed(1)

    def optimizer(engine: str) -> MinibatchOptimizer:
        torch.manual_seed(0)
        agent = make_actor_critic(gym.spaces.Box(-np.inf, np.inf, (11,)), gym.spaces.Box(-1, 1, (3,)), (64, 64))
        cfg = FirstOrderConfig(minibatch_size=args.minibatch_size, entropy_coef=args.entropy_coef,
                               engine="autograd" if engine == "autograd" else "flat")
        return MinibatchOptimizer(agent, cfg, TrainConfig(total_steps=2 * n, steps_per_epoch=n))

    probe = optimizer("hand")
    obs = torch.randn(n, 11, generator=gen)
    with torch.no_grad():
        params = probe.agent.actor.dist_params(obs)
        dist = probe.agent.actor.distribution_from_params(params)
        act = dist.sample()
    batch = Batch(obs, act, dist.log_prob(act), params, torch.randn(n, generator=gen),
                  torch.randn(n, generator=gen), torch.randn(n, generator=gen), torch.randn(n, generator=gen),
                  EpisodeStats(0, 0, 0, 0, 0))
    loss = ppo_clip_loss(0.2)
    idx = torch.randperm(n, generator=gen).tensor_split(max(1, n // args.minibatch_size))
    packed = PackedBatch(batch)
    flat_mbs = [packed.minibatch(i) for i in idx]
    plain_mbs = [batch.minibatch(i) for i in idx]

    passes = {}
    for engine in args.engines.split(","):
        opt = optimizer(engine)
        if engine == "autograd":
            passes[engine] = _autograd_pass(opt, plain_mbs, loss)
            continue
        fast = opt.fast
        assert fast is not None
        fast.hand_head = engine == "hand"
        fast.begin([3e-4, 3e-4, 3e-4])

        def run(fast=fast) -> None:
            for mb in flat_mbs:
                fast.step(mb, loss, float(len(mb.adv)))

        passes[engine] = run
    best = {name: float("inf") for name in passes}
    best_cpu = dict(best)
    for run in passes.values():
        run()  # warm-up
    for _ in range(args.repeats):
        for name, run in passes.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            run()
            best[name] = min(best[name], (time.perf_counter() - start) / len(idx) * 1e3)
            best_cpu[name] = min(best_cpu[name], (time.process_time() - start_cpu) / len(idx) * 1e3)
    for name, ms in best.items():
        print(f"{name:14s} {ms:.3f} ms per minibatch step, wall clock ({best_cpu[name]:.3f} ms CPU time of this "
              f"process; best of {args.repeats} passes of {len(idx)})")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def _autograd_pass(opt, mbs, loss):
    """A pass of the autograd engine's minibatch step (``MinibatchOptimizer.run``'s loop body)."""
    import torch

    cfg = opt.config
    opt.stack.pack()
    lr = torch.tensor([cfg.actor_lr, cfg.critic_lr, cfg.critic_lr]).view(-1, 1, 1)

    def run() -> None:
        for mb in mbs:
            loss_pi, loss_v, loss_vc = opt._losses(mb, loss)
            opt.optimizer.zero_grad(set_to_none=True)
            (loss_pi + loss_v + loss_vc).backward()
            opt._clip()
            opt._step(lr)

    return run


if __name__ == "__main__":
    main()
