"""SafetyBall1D-v0 / SafetyBall3D-v0 against their specification (docs/safety_layer.md): spaces, the
constraint values and the cost, the one-step motion, the walls and the moving target."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import tasks  # noqa: F401


@pytest.mark.parametrize("task, n", [("SafetyBall1D-v0", 1), ("SafetyBall3D-v0", 3)])
def test_spaces_and_episode_length(task, n):
    """Observation [3N] (ball position, velocity, target position), action [-1, 1]^N, 200-step episodes."""
    env = gym.make(task)
    assert env.observation_space.shape == (3 * n,)
    assert env.action_space.shape == (n,) and np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, info = env.reset(seed=0)
    assert info["constraint_values"].shape == (2 * n,)
    truncs = []
    for _ in range(200):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert not term
        truncs.append(trunc)
    assert truncs == [False] * 199 + [True]


@pytest.mark.parametrize("task, n", [("SafetyBall1D-v0", 1), ("SafetyBall3D-v0", 3)])
def test_constraint_values_and_cost_follow_the_safe_interval(task, n):
    """For each coordinate j: (0.1 - x_j, x_j - 0.9), and cost 1 exactly when a coordinate is outside
    [0.1, 0.9] (typed from the spec). Catches swapped bounds or a cost of the wrong sign."""
    env = gym.make(task)
    env.reset(seed=1)
    seen = set()
    for t in range(600):
        a = np.full(n, 1.0 if (t // 60) % 2 == 0 else -1.0)
        obs, r, term, trunc, info = env.step(a)
        x = obs[:n]
        want = np.stack([0.1 - x, x - 0.9], axis=1).reshape(-1)
        assert np.allclose(info["constraint_values"], want)
        outside = bool(np.any((x < 0.1) | (x > 0.9)))
        assert info["cost"] == float(outside)
        assert np.all(x >= -0.05) and np.all(x <= 1.05)  # the walls (soft MuJoCo joint limits) hold the ball
        assert np.all((obs[2 * n:] >= 0) & (obs[2 * n:] <= 1))  # the target stays in the box
        assert r == pytest.approx(1.0 - min(1.0, np.linalg.norm(x - obs[2 * n:])))
        seen.add(outside)
        if trunc:
            env.reset()
    assert seen == {True, False}


def test_one_step_moves_the_ball_by_about_v_max_dt():
    """A full action moves a resting ball by about V_MAX * DT = 0.05 (the velocity actuator's lag takes a
    little), and the opposite action reverses it: the nearly linear one-step model the safety layer uses."""
    env = gym.make("SafetyBall1D-v0")
    obs, _ = env.reset(seed=0)
    env.unwrapped.data.qpos[0] = 0.5
    env.unwrapped.data.qvel[0] = 0.0
    obs, *_ = env.step(np.array([1.0]))
    assert 0.04 < obs[0] - 0.5 <= 0.05
    x = obs[0]
    obs, *_ = env.step(np.array([-1.0]))
    assert -0.05 <= obs[0] - x < -0.04


def test_the_target_moves():
    """The target moves at 0.25 m/s: 0.0125 per step away from the walls."""
    env = gym.make("SafetyBall3D-v0")
    obs, _ = env.reset(seed=3)
    before = obs[6:].copy()
    obs, *_ = env.step(np.zeros(3))
    if np.all((before > 0.02) & (before < 0.98)):
        assert np.linalg.norm(obs[6:] - before) == pytest.approx(0.0125, rel=1e-6)
