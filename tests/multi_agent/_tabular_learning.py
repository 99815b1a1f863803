"""Shared by the multi-agent learning tests: train an algorithm in-process on a tabular team task and score
each epoch's policies exactly on the joint CMDP (``joint_cmdp.policy_returns`` of the product of the agents'
action probabilities in each one-hot sub-state), not from sampled returns."""

from __future__ import annotations

import numpy as np
import torch

from cmdp.algorithms import algorithm_class
from cmdp.config import TrainConfig, build
from cmdp.multi_agent.envs import make_parallel_envs
from cmdp.multi_agent.policy import make_multi_agent_policy
from cmdp.multi_agent.sampler import MultiAgentCollector
from cmdp.multi_agent.trainer import make_normalizers
from tasks.multi_agent.tabular import product_policy


def exact_returns(policy, env) -> tuple[float, float]:
    """(reward, cost) of the agents' current policies, exactly, on ``env``'s joint CMDP."""
    per_agent = []
    with torch.no_grad():
        for agent, cmdp in zip(policy.agents, env.unwrapped.agent_cmdps, strict=True):
            eye = torch.eye(cmdp.R.shape[0])
            probs = policy[agent].actor.distribution(eye).probs.double().numpy()
            per_agent.append(probs / probs.sum(axis=1, keepdims=True))  # float32 rounding
    return env.unwrapped.joint_cmdp.policy_returns(product_policy(per_agent))


def train_tabular(algo: str, epochs: int, steps_per_env: int, num_envs: int = 8, seed: int = 0,
                  task: str = "SafeTwoAgentTabular-v0", **settings) -> np.ndarray:
    """Train; returns the exact (reward, cost) after every epoch ``[epochs, 2]``."""
    torch.manual_seed(seed)
    np.random.seed(seed)
    train = build(TrainConfig, {"algo": algo, "task": task, "num_envs": num_envs, "gamma": 1.0, "cost_limit": 4.0,
                                "hidden": (16,), "obs_normalize": False, "seed": seed,
                                "steps_per_epoch": steps_per_env * num_envs, "total_steps": epochs * steps_per_env
                                * num_envs})
    cls = algorithm_class(algo)
    config = build(cls.Config, settings)
    envs = make_parallel_envs(task, num_envs)
    policy = make_multi_agent_policy(envs[0], train.hidden, train.activation, 0.0, cls.critic_input)
    normalizers = make_normalizers(envs[0], policy.agents, False)
    algorithm = cls(policy, config, train)
    collector = MultiAgentCollector(envs, policy, normalizers, train.gamma, train.lam, train.lam_c, seed=seed)
    scores = []
    for _ in range(epochs):
        algorithm.update(collector.collect(steps_per_env))
        scores.append(exact_returns(policy, envs[0]))
    return np.asarray(scores)
