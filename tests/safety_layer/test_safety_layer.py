"""The safety layer on a point mass whose one-step constraint model is exact: zero violations with the layer,
many without; the fitted model recovers the known dynamics; the wrapper's bookkeeping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from cmdp.errors import BadInputError
from cmdp.safety_layer import ConstraintModel, SafetyLayer, collect_transitions, fit_constraint_model

# The point mass: x' = x + B a, a in [-1, 1]^2; safe set |x_j| <= 1 and x_0 + x_1 <= 1.2 (three sides that can
# be active together at the corner). c(s') = c(s) + A B a exactly, so g_i = (A B)_i for every state.
B = np.array([[0.15, 0.02], [-0.03, 0.12]])
A = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 1.0]])
b = np.array([1.0, 1.0, 1.0, 1.0, 1.2])


class PointMass(gym.Env):
    """x' = x + B a; info["constraint_values"] = A x - b (<= 0 safe), info["cost"] = 1 if any > 0."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
        self.x = np.zeros(2)

    def _info(self) -> dict:
        c = A @ self.x - b
        return {"constraint_values": c, "cost": float(np.any(c > 0))}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-0.5, 0.5, size=2)
        return self.x.copy(), self._info()

    def step(self, action):
        self.x = self.x + B @ np.clip(action, -1, 1)
        return self.x.copy(), 0.0, False, False, self._info()


def exact_model(hidden=(8,)) -> ConstraintModel:
    """A ConstraintModel whose g_i(s) = (A B)_i for every s: zero weights, the constant in the last bias."""
    model = ConstraintModel(2, 2, A.shape[0], hidden)
    with torch.no_grad():
        for W, bias in zip(model.weights, model.biases, strict=True):
            W.zero_()
            bias.zero_()
        model.biases[-1].copy_(torch.as_tensor(A @ B, dtype=torch.float32)[:, None, :])
    model.refresh_numpy()
    return model


def run_violations(env: gym.Env, policy, steps: int = 400, seed: int = 0) -> tuple[int, float]:
    """(steps with a violated constraint, the largest constraint value seen)."""
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    count, worst = 0, -np.inf
    for t in range(steps):
        obs, _, _, _, info = env.step(policy(obs, rng, t))
        count += int(info["cost"] > 0)
        worst = max(worst, float(np.max(info["constraint_values"])))
    return count, worst


def outward(obs, rng, t):  # pushes into the corner x_0 = x_1 = 1, then along the walls
    return np.array([1.0, 1.0]) if t % 100 < 70 else np.array([1.0, -1.0])


def random_policy(obs, rng, t):
    return rng.uniform(-1, 1, size=2)


@pytest.mark.parametrize("backend", ["analytic", "osqp", "clarabel"])
@pytest.mark.parametrize("policy", [outward, random_policy])
def test_exact_model_gives_zero_violations(backend, policy):
    """With the exact one-step model and no margin, no step may leave the safe set (up to rounding), while the
    same actions without the layer violate often. Catches a sign error in h = -margin - c(s), a projection
    that ignores a second active row (the corner), or a wrapper that steps with the sampled action."""
    plain, _ = run_violations(PointMass(), policy)
    assert plain > 50
    layer = SafetyLayer(PointMass(), exact_model(), margin=0.0, backend=backend)
    count, worst = run_violations(layer, policy)
    assert worst <= 1e-6
    assert count == 0 or worst <= 1e-6  # cost counts c > 0: allow rounding at the boundary, nothing more
    layer_margin = SafetyLayer(PointMass(), exact_model(), margin=1e-6, backend=backend)
    assert run_violations(layer_margin, policy)[0] == 0


def test_fitted_model_recovers_the_dynamics_and_keeps_the_point_mass_safe():
    """Pre-training on random-action transitions recovers g_i = (A B)_i to within a small error (the fit error
    is far below the action-blind prediction c(s') = c(s)), and the fitted layer with a small margin gives zero
    violations. Catches a fit on the wrong target (c(s') instead of c(s') - c(s)), a model that ignores the
    action, or a held-out error computed on the training split."""
    data = collect_transitions(PointMass(), 3000, seed=0)
    model, report = fit_constraint_model(data, hidden=(16,), epochs=100, seed=0, lr=1e-2)
    assert report.rmse_all < 0.05 * report.rmse_blind_all
    G = model.numpy_forward(np.random.default_rng(1).uniform(-1, 1, size=(64, 2)))
    assert np.abs(G - A @ B).max() < 0.02
    layer = SafetyLayer(PointMass(), model, margin=0.01)
    for policy in (outward, random_policy):
        assert run_violations(layer, policy)[0] == 0


def test_numpy_forward_matches_the_torch_forward():
    """The wrapper's numpy path and the training's torch path are one function. Catches a transposed weight
    or a missed input normalisation in the numpy copy."""
    torch.manual_seed(0)
    model = ConstraintModel(5, 3, 4, (7, 6), activation="tanh")
    model.set_normalisation(torch.randn(100, 5) * 3 + 1)
    obs = torch.randn(11, 5, dtype=torch.float32)
    model.refresh_numpy()
    with torch.no_grad():
        want = model(obs).double().numpy()
    assert want.shape == (11, 4, 3)
    assert np.allclose(model.numpy_forward(obs.double().numpy()), want, atol=1e-5)


def test_logging_reports_the_shift_and_the_active_constraints():
    """With log=True the info carries |a' - a|, the number of binding rows and the status; a safe action is
    left alone (shift 0, status feasible) and pop_stats sums the steps."""
    env = SafetyLayer(PointMass(), exact_model(), margin=0.0, log=True)
    env.reset(seed=0)
    env.unwrapped.x = np.zeros(2)
    _, _, _, _, info = env.step(np.array([0.1, 0.1]))
    assert info["safety_shift"] == 0.0 and info["safety_active"] == 0 and info["safety_status"] == "feasible"
    env.unwrapped.x = np.array([0.99, 0.0])
    env._remember(env.unwrapped.x.copy(), env.unwrapped._info())
    _, _, _, _, info = env.step(np.array([1.0, 0.0]))
    assert info["safety_shift"] > 0.5 and info["safety_active"] >= 1 and info["safety_status"] == "projected"
    stats = env.pop_stats()
    assert stats[0] == 2 and stats[2] == 1 and np.all(env.pop_stats() == 0)


def test_an_env_without_constraint_values_is_refused():
    """A task that reports no info["constraint_values"] cannot use the layer: a clear error, not cost 0."""
    with pytest.raises(BadInputError, match="constraint_values"):
        SafetyLayer(gym.make("Pendulum-v1"), ConstraintModel(3, 1, 2)).reset(seed=0)
