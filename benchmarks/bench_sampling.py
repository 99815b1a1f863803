"""Sampling speed: cmdp's rollout (``Collector.collect``) beside the same vector env stepping random actions.

    .venv/bin/python benchmarks/bench_sampling.py [--task SafetyHopperVelocity-v1] [--steps 20000] [--repeats 3]

Same process, same task, 2 envs, one torch thread (as benchmarks/bench_ppo_lag.py and training set it). The
env-alone rate steps the vector env with pre-drawn random actions (its resets included, as in the rollout);
the rollout rate is a whole ``collect`` of the same number of steps with an untrained PPO-L policy (the
numpy rollout policy, and with ``--plain`` also the torch path), GAE and batch assembly included. Each is
timed ``--repeats`` times, alternating, and the best is kept. Prints both rates and their ratio (issue 13's
target: the rollout at >= 70% of the env's own rate).
"""

from __future__ import annotations

import argparse
import sys
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="SafetyHopperVelocity-v1")
    parser.add_argument("--steps", type=int, default=20000, help="samples per timing (all envs together)")
    parser.add_argument("--num-envs", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--plain", action="store_true", help="also time the torch rollout path (fast=False)")
    args = parser.parse_args()
    import torch

    from cmdp.envs import make_vector_env
    from cmdp.policies import RunningNormalizer, make_actor_critic
    from cmdp.rollout import Collector

    torch.set_num_threads(1)
    torch.manual_seed(0)
    E = args.num_envs
    T = args.steps // E
    alone_envs = make_vector_env(args.task, E)
    alone_envs.reset(seed=0)
    alone_envs.action_space.seed(0)
    actions = [alone_envs.action_space.sample() for _ in range(256)]

    def env_alone() -> float:
        start = time.perf_counter()
        for t in range(T):
            alone_envs.step(actions[t % 256])
        return T * E / (time.perf_counter() - start)

    def collector(fast: bool) -> Collector:
        envs = make_vector_env(args.task, E)
        agent = make_actor_critic(envs.single_observation_space, envs.single_action_space)
        col = Collector(envs, agent, RunningNormalizer(envs.single_observation_space.shape), 0.99, 0.95, 0.95,
                        seed=0, fast=fast)
        col.collect(200)  # warm-up
        return col

    def rollout(col: Collector) -> float:
        start = time.perf_counter()
        col.collect(T)
        return T * E / (time.perf_counter() - start)

    paths = {"numpy rollout policy (default)": collector(True)}
    if args.plain:
        paths["torch rollout path (fast=False)"] = collector(False)
    best_alone, best = 0.0, dict.fromkeys(paths, 0.0)
    for _ in range(args.repeats):
        best_alone = max(best_alone, env_alone())
        for name, col in paths.items():
            best[name] = max(best[name], rollout(col))
    print(f"\n{args.task}, {E} envs, {T * E} samples per timing, best of {args.repeats}, 1 torch thread\n")
    print("| | steps/s | of the env's own rate |")
    print("|---|---:|---:|")
    print(f"| env alone (vector env, random actions) | {best_alone:,.0f} | 100% |")
    for name, rate in best.items():
        print(f"| cmdp rollout, {name} | {rate:,.0f} | {rate / best_alone:.0%} |")
    print(f"\nratio rollout / env alone: {next(iter(best.values())) / best_alone:.2f}")


if __name__ == "__main__":
    sys.exit(main())
