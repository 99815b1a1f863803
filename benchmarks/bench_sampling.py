"""Sampling speed: cmdp's rollout (``Collector.collect``) beside the same vector env stepping random actions.

    .venv/bin/python benchmarks/bench_sampling.py [--task SafetyHopperVelocity-v1] [--steps 20000] [--repeats 3]
        [--plain] [--parts]

Same process, same task, 2 envs, one torch thread (as benchmarks/bench_ppo_lag.py and training set it). The
env-alone rate steps the vector env with pre-drawn random actions (its resets included, as in the rollout);
the rollout rate is a whole ``collect`` of the same number of steps with an untrained PPO-L policy (the
numpy rollout policy, and with ``--plain`` also the torch path), GAE and batch assembly included. Each is
timed ``--repeats`` times, alternating, and the best is kept. Prints both rates and their ratio (issue 13's
target: the rollout at >= 70% of the env's own rate).

``--parts`` then times one more ``collect`` with an exclusive timer around each part of the step (the
normaliser, the numpy policy, the sub-envs' own ``step`` / ``reset``, what ``SyncVectorEnv.step`` adds around
them, the cost matrix, the episode sums, the ended episodes' bookkeeping, ``_step``'s own storing and glue)
and prints microseconds per vector-env step. The wrappers add about a microsecond per timed call, so the
parts' sum is above the untimed step; their ratios are what to read.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any


def time_parts(col: Any, steps: int) -> None:
    """One ``collect(steps)`` of ``col`` with exclusive per-part timers; prints us per vector-env step."""
    import cmdp.rollout as rollout

    excl: dict[str, float] = {}
    calls: dict[str, int] = {}
    stack: list[float] = []
    clock = time.perf_counter

    def wrap(obj: Any, name: str, label: str) -> None:
        inner: Callable = getattr(obj, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            stack.append(0.0)
            start = clock()
            try:
                return inner(*args, **kwargs)
            finally:
                spent, nested = clock() - start, stack.pop()
                excl[label] = excl.get(label, 0.0) + spent - nested
                calls[label] = calls.get(label, 0) + 1
                if stack:
                    stack[-1] += spent

        setattr(obj, name, timed)

    wrap(col.normalizer, "update", "normaliser update")
    wrap(col.normalizer, "normalize", "normalise (into the epoch buffer)")
    if col.fast is not None:
        wrap(col.fast, "step_into", "numpy policy (forward, stores)")
    for env in col.envs.envs:
        wrap(env, "step", "sub-envs' own step (wrappers + MuJoCo)")
        wrap(env, "reset", "sub-envs' reset")
    wrap(col.envs, "step", "SyncVectorEnv.step around them")
    wrap(rollout, "step_cost_matrix", "step_cost_matrix")
    wrap(col.episodes, "add", "episode sums (RunningEpisodes.add)")
    wrap(col, "_end_episodes", "ended episodes (final values, records)")
    wrap(col, "_step", "_step's own (storing, glue)")
    wrap(col, "_next_values", "after the loop: bootstrap values")
    wrap(col, "_assemble", "after the loop: GAE, Batch")
    start = clock()
    col.collect(steps)
    total = clock() - start
    print(f"\nper part, us per {col.num_envs}-env step (exclusive times, one collect of {steps} steps):\n")
    print("| part | us/step | calls |")
    print("|---|---:|---:|")
    for label, spent in sorted(excl.items(), key=lambda kv: -kv[1]):
        print(f"| {label} | {spent * 1e6 / steps:.1f} | {calls[label]} |")
    print(f"| collect's own (loop, log-probs, ...) | {(total - sum(excl.values())) * 1e6 / steps:.1f} | |")
    print(f"| total | {total * 1e6 / steps:.1f} | |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="SafetyHopperVelocity-v1")
    parser.add_argument("--steps", type=int, default=20000, help="samples per timing (all envs together)")
    parser.add_argument("--num-envs", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--plain", action="store_true", help="also time the torch rollout path (fast=False)")
    parser.add_argument("--parts", action="store_true", help="then time one collect part by part (us per step)")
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
    if args.parts:
        time_parts(paths["numpy rollout policy (default)"], T)


if __name__ == "__main__":
    sys.exit(main())
