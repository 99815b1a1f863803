"""Dalal's pre-training: fit the constraint models on single-step transitions under random actions.

:func:`collect_transitions` steps a fresh env with uniformly random actions for ``steps`` steps (resetting
when an episode ends) and keeps (s, a, c(s), c(s')) for every step; :func:`fit_constraint_model` minimises the
mean squared error of c(s') - c(s) - g_i(s)'a with Adam on 90% of them and reports the error on the other
10% beside that of the action-blind prediction c(s') = c(s) (how much of the change the model explains).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from cmdp.errors import BadInputError
from cmdp.safety_layer.model import ConstraintModel
from cmdp.safety_layer.wrapper import CONSTRAINT_KEY


@dataclass(frozen=True)
class Transitions:
    obs: np.ndarray  # [N, obs_dim]
    act: np.ndarray  # [N, k]
    c: np.ndarray  # [N, M]
    c_next: np.ndarray  # [N, M]


@dataclass(frozen=True)
class FitReport:
    """Held-out fit error of the model: RMSE per constraint [M] of c(s') (``rmse``), of the action-blind
    prediction c(s') = c(s) (``rmse_blind``), and over all constraints (``rmse_all``, ``rmse_blind_all``)."""

    rmse: list[float]
    rmse_blind: list[float]
    rmse_all: float
    rmse_blind_all: float
    train_samples: int
    test_samples: int


def _constraints(info: dict) -> np.ndarray:
    if CONSTRAINT_KEY not in info:
        raise BadInputError(f"the safety layer needs info[{CONSTRAINT_KEY!r}] from the task; tasks that report it: "
                            "SafetyBall1D-v0, SafetyBall3D-v0")
    return np.asarray(info[CONSTRAINT_KEY], dtype=np.float64).reshape(-1)


def collect_transitions(env: gym.Env, steps: int, seed: int) -> Transitions:
    """``steps`` single-step transitions of ``env`` under uniformly random actions."""
    if steps < 2:
        raise BadInputError(f"bad value for safety_pretrain_steps: {steps}; valid: an integer >= 2")
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    c = _constraints(info)
    rows: tuple[list, list, list, list] = ([], [], [], [])
    for _ in range(steps):
        a = env.action_space.sample()
        nxt, _, terminated, truncated, info = env.step(a)
        c_next = _constraints(info)
        for buf, value in zip(rows, (obs, a, c, c_next), strict=True):
            buf.append(np.asarray(value, dtype=np.float64))
        obs, c = nxt, c_next
        if terminated or truncated:
            obs, info = env.reset()
            c = _constraints(info)
    return Transitions(*(np.stack(buf) for buf in rows))


def fit_constraint_model(data: Transitions, hidden: tuple[int, ...], epochs: int, seed: int, lr: float = 1e-3,
                         batch_size: int = 256) -> tuple[ConstraintModel, FitReport]:
    """Fit a :class:`ConstraintModel` to ``data`` (module docstring); returns it with its held-out error."""
    generator = torch.Generator().manual_seed(seed)
    n = data.obs.shape[0]
    order = torch.randperm(n, generator=generator)
    n_test = max(1, n // 10)
    test, train = order[:n_test], order[n_test:]
    obs, act, c, c_next = (torch.as_tensor(v, dtype=torch.float32) for v in (data.obs, data.act, data.c, data.c_next))
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = ConstraintModel(obs.shape[1], act.shape[1], c.shape[1], hidden)
    model.set_normalisation(obs[train])
    # Targets in units of their own spread, so constraints of different scales weigh alike.
    delta = c_next - c
    scale = delta[train].std(0).clamp_min(1e-8)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    for _ in range(epochs):
        perm = train[torch.randperm(train.numel(), generator=generator)]
        for start in range(0, perm.numel(), batch_size):
            idx = perm[start:start + batch_size]
            pred = torch.einsum("bmk,bk->bm", model(obs[idx]), act[idx])
            loss = (((pred - delta[idx]) / scale) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    model.eval()
    model.refresh_numpy()
    with torch.no_grad():
        err = model.predict(obs[test], c[test], act[test]) - c_next[test]
        blind = c[test] - c_next[test]
    report = FitReport(
        rmse=[float(v) for v in err.pow(2).mean(0).sqrt()],
        rmse_blind=[float(v) for v in blind.pow(2).mean(0).sqrt()],
        rmse_all=float(err.pow(2).mean().sqrt()),
        rmse_blind_all=float(blind.pow(2).mean().sqrt()),
        train_samples=int(train.numel()),
        test_samples=int(n_test),
    )
    return model, report
