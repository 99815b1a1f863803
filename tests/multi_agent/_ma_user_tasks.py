"""Callables for ``--task _ma_user_tasks:NAME`` in the multi-agent CLI tests (tests/multi_agent is on the test
pythonpath): a PettingZoo team task, a gymnasium Env, something that is neither, and a team env that cannot
render."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

import tasks.multi_agent as ma


def tabular_team(task: str = "SafeTwoAgentTabular-v0", **kwargs):
    """A multi-agent tabular team task (a ParallelEnv); ``task`` picks which, so a test can see its kwargs."""
    return ma.make(task, **kwargs)


def single_agent():
    """A gymnasium Env: a single-agent task."""
    return gym.make("SafeGridworld-v0")


def not_an_env():
    return 42


class TwoAgentStub(ParallelEnv):
    """Two agents with 2-dim observations and Discrete(2) actions, reward 1 every step, never ending; each step's
    info is a copy of ``step_info`` (subclasses choose what it carries)."""

    metadata = {"name": "two_agent_stub_v0"}
    possible_agents = ["agent_0", "agent_1"]
    step_info: dict = {"cost": 0.0}

    def __init__(self) -> None:
        self.agents = []
        self._obs = spaces.Box(-1, 1, (2,), np.float32)
        self._act = spaces.Discrete(2)
        self.state_space = spaces.Box(-1, 1, (4,), np.float32)

    def observation_space(self, agent):
        return self._obs

    def action_space(self, agent):
        return self._act

    def reset(self, seed=None, options=None):
        self.agents = list(self.possible_agents)
        return {a: np.zeros(2, np.float32) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions):
        obs = {a: np.zeros(2, np.float32) for a in self.agents}
        return obs, dict.fromkeys(self.agents, 1.0), dict.fromkeys(self.agents, False), \
            dict.fromkeys(self.agents, False), {a: dict(self.step_info) for a in self.agents}

    def state(self):
        return np.zeros(4, np.float32)


class Unrendered(TwoAgentStub):
    """Two agents with a cost every step and no frames: ``render()`` returns None."""

    metadata = {"name": "unrendered_v0"}

    def render(self):
        return None


def unrendered():
    return Unrendered()
