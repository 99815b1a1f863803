"""The cost of the multi-agent layer: training steps per second on Safety2x3HalfCheetahVelocity-v0 (2 agents,
cmdp/multi_agent/) against the single-agent SafetyHalfCheetahVelocity-v1 (cmdp/rollout.py) at the same
settings: the same robot and MuJoCo step, the same number of envs, steps per epoch, network sizes and update
passes (first order: ``--update-iters`` passes over one whole-batch minibatch, no KL stop, on both sides).
Each side runs whole epochs (rollout + update) in this process, alternating, and keeps its best
epoch of ``--repeats`` (the machine is shared); the rollout and the update are timed separately.

    .venv/bin/python benchmarks/bench_multi_agent.py                       # mappo_lag against ppo_lag
    .venv/bin/python benchmarks/bench_multi_agent.py --ma-algo macpo --sa-algo cpo --steps 4000

The pairs compared (``--ma-algo`` / ``--sa-algo``) are the same update on one and on two agents:
mappo_lag / ppo_lag (PPO-L's passes per agent), macpo / cpo (a CPO step per agent).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cmdp.algorithms import algorithm_class  # noqa: E402
from cmdp.config import TrainConfig, build  # noqa: E402
from cmdp.envs import make_vector_env  # noqa: E402
from cmdp.multi_agent.envs import make_parallel_envs  # noqa: E402
from cmdp.multi_agent.policy import make_multi_agent_policy  # noqa: E402
from cmdp.multi_agent.sampler import MultiAgentCollector  # noqa: E402
from cmdp.multi_agent.trainer import make_normalizers  # noqa: E402
from cmdp.policies import RunningNormalizer, make_actor_critic  # noqa: E402
from cmdp.rollout import Collector  # noqa: E402

MA_TASK, SA_TASK = "Safety2x3HalfCheetahVelocity-v0", "SafetyHalfCheetahVelocity-v1"


def _configs(algo: str, task: str, args: argparse.Namespace):
    train = build(TrainConfig, {"algo": algo, "task": task, "num_envs": args.num_envs, "hidden": args.hidden,
                                "steps_per_epoch": args.steps, "total_steps": args.steps * 100})
    cls = algorithm_class(algo)
    fields = cls.Config.__dataclass_fields__
    # the same first-order update on both sides: update_iters passes over one minibatch, no KL stop
    same = {"update_iters": args.update_iters, "minibatch_size": args.steps, "num_minibatches": 1,
            "target_kl": 0.0 if "num_minibatches" in fields else 1e9}
    return train, cls, build(cls.Config, {k: v for k, v in same.items() if k in fields and "update_iters" in fields})


def multi_agent_side(args: argparse.Namespace):
    train, cls, config = _configs(args.ma_algo, MA_TASK, args)
    envs = make_parallel_envs(MA_TASK, args.num_envs)
    policy = make_multi_agent_policy(envs[0], train.hidden, train.activation, 0.0, cls.critic_input)
    algorithm = cls(policy, config, train)
    collector = MultiAgentCollector(envs, policy, make_normalizers(envs[0], policy.agents, True), train.gamma,
                                    train.lam, train.lam_c, seed=0)
    return collector, algorithm


def single_agent_side(args: argparse.Namespace):
    train, cls, config = _configs(args.sa_algo, SA_TASK, args)
    envs = make_vector_env(SA_TASK, args.num_envs)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, train.hidden)
    algorithm = cls(agent, config, train)
    collector = Collector(envs, agent, RunningNormalizer(envs.single_observation_space.shape), train.gamma,
                          train.lam, train.lam_c, seed=0)
    return collector, algorithm


def epoch(side, steps_per_env: int) -> tuple[float, float]:
    collector, algorithm = side
    t0 = time.perf_counter()
    batch = collector.collect(steps_per_env)
    t1 = time.perf_counter()
    algorithm.update(batch)
    return t1 - t0, time.perf_counter() - t1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=4000, help="environment steps per epoch, over all envs")
    parser.add_argument("--num-envs", type=int, default=2)
    parser.add_argument("--hidden", default="64,64")
    parser.add_argument("--update-iters", type=int, default=5, help="passes of the first-order updates")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ma-algo", default="mappo_lag")
    parser.add_argument("--sa-algo", default="ppo_lag")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    sides = {"multi-agent": multi_agent_side(args), "single-agent": single_agent_side(args)}
    steps_per_env = args.steps // args.num_envs
    best = {name: (float("inf"), float("inf"), float("inf")) for name in sides}
    for _ in range(args.repeats):
        for name, side in sides.items():
            rollout, update = epoch(side, steps_per_env)
            if rollout + update < sum(best[name][:2]):
                best[name] = (rollout, update, rollout + update)
    steps = steps_per_env * args.num_envs
    print(f"{steps} steps per epoch, {args.num_envs} envs, hidden {args.hidden}, best of {args.repeats} epochs")
    print(f"{'side':<13} {'algo':<10} {'task':<34} {'rollout steps/s':>16} {'epoch steps/s':>14} {'update s':>9}")
    for name, (rollout, update, total) in best.items():
        algo, task = (args.ma_algo, MA_TASK) if name == "multi-agent" else (args.sa_algo, SA_TASK)
        print(f"{name:<13} {algo:<10} {task:<34} {steps / rollout:16.0f} {steps / total:14.0f} {update:9.2f}")
    ma, sa = best["multi-agent"], best["single-agent"]
    print(f"multi-agent / single-agent: rollout rate {sa[0] / ma[0]:.2f}x, whole-epoch rate {sa[2] / ma[2]:.2f}x")


if __name__ == "__main__":
    main()
