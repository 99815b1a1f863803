"""A finite CMDP with several cost channels (one constraint each) and its gymnasium env.

:class:`MultiCostCMDP` is :class:`tasks.tabular.TabularCMDP` with ``C[i, s, a]`` of shape [m, S, A] and one
limit per channel; the exact optimum is the occupancy LP with m constraint rows
(``cmdp.solvers.solve_cmdp_lp(P, R, C, rho0, gamma, limits)``). As in :mod:`tasks.tabular` the discount lives in
the episode (each step ends it with probability 1 - gamma), so undiscounted episode sums are the LP's
discounted returns.

Each step's ``info`` has ``"cost_<name>"`` per channel, ``"cost"`` (their sum, for a one-constraint run) and
``"state"``. ``env.unwrapped.cmdp`` is the :class:`MultiCostCMDP`.

| id             | builder         | S x A | gamma | limits (a, b) | LP optimum: reward (cost_a, cost_b) |
|----------------|-----------------|-------|-------|---------------|-------------------------------------|
| TwoCostFork-v0 | two_cost_fork() | 4 x 3 | 0.9   | 1.5, 1.5      | 4.2771 (1.5, 1.5)                   |

Constraining cost_a alone the optimum is 6.9055 (1.5, 6.7569): far over the cost_b limit.
Unconstrained the optimum earns 8.2569 in lane A; the uniform policy 1.2883 (0.6135, 0.6135). Both LP
multipliers are positive (0.7 and 0.5): both limits bind.

(The figures come from the LP; ``tests/tasks/test_tabular_costs.py`` recomputes them.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tasks.tabular import TabularCMDP, TabularCMDPEnv, build_instance, register_instances


@dataclass(frozen=True, eq=False)
class MultiCostCMDP:
    """max E sum_t gamma^t R[s_t, a_t] s.t. E sum_t gamma^t C[i, s_t, a_t] <= cost_limits[i] for each channel i.

    Attributes:
        P [S, A, S], R [S, A], rho0 [S], gamma: as :class:`tasks.tabular.TabularCMDP`.
        C: costs, shape [m, S, A]; channel i is reported as ``info["cost_" + cost_names[i]]``.
        cost_limits: m bounds on the discounted cost returns. cost_names: m distinct names.
    """

    P: np.ndarray
    R: np.ndarray
    C: np.ndarray
    rho0: np.ndarray
    gamma: float
    cost_limits: tuple[float, ...]
    cost_names: tuple[str, ...]

    def __post_init__(self) -> None:
        C = np.array(self.C, dtype=np.float64)
        names, limits = tuple(self.cost_names), tuple(float(d) for d in self.cost_limits)
        if C.ndim != 3 or len(names) != C.shape[0] or len(limits) != C.shape[0] or len(set(names)) != len(names):
            raise ValueError(f"C must be [m, S, A] with m distinct cost_names and m cost_limits; got C {C.shape}, "
                             f"names {names}, limits {limits}")
        # each channel is validated as the cost of a one-constraint TabularCMDP
        channels = [TabularCMDP(self.P, self.R, c, self.rho0, self.gamma, d) for c, d in zip(C, limits, strict=True)]
        C.setflags(write=False)
        first = channels[0]
        for name, value in (("P", first.P), ("R", first.R), ("C", C), ("rho0", first.rho0),
                            ("gamma", first.gamma), ("cost_limits", limits), ("cost_names", names)):
            object.__setattr__(self, name, value)

    n_states = TabularCMDP.n_states  # S and A, read from P [S, A, S] as TabularCMDP reads them
    n_actions = TabularCMDP.n_actions

    @property
    def cost_keys(self) -> tuple[str, ...]:
        """The info keys of the channels: ``cost_<name>``."""
        return tuple(f"cost_{name}" for name in self.cost_names)

    def channel(self, i: int) -> TabularCMDP:
        """Channel ``i`` alone, as a one-constraint :class:`TabularCMDP`."""
        return TabularCMDP(self.P, self.R, self.C[i], self.rho0, self.gamma, self.cost_limits[i])

    def policy_returns(self, policy: Any) -> tuple[float, np.ndarray]:
        """Exact discounted (reward return, cost returns [m]) of a stochastic policy [S, A]."""
        values = [self.channel(i).policy_returns(policy) for i in range(len(self.cost_names))]
        return values[0][0], np.array([c for _, c in values])


class MultiCostCMDPEnv(TabularCMDPEnv):
    """Samples a :class:`MultiCostCMDP` as ``TabularCMDPEnv`` samples a TabularCMDP (one-hot observations,
    Discrete actions, the same random stream); ``info`` holds each cost key's c_i(s, a) and ``cost``, their sum."""

    def __init__(self, cmdp: MultiCostCMDP) -> None:
        self._bind(cmdp)

    def _costs(self, s: int, a: int) -> dict[str, Any]:
        costs = self.cmdp.C[:, s, a]
        info: dict[str, Any] = {key: float(c) for key, c in zip(self.cmdp.cost_keys, costs, strict=True)}
        info["cost"] = float(costs.sum())
        return info


def two_cost_fork(reward_a: float = 1.0, reward_b: float = 0.8, slow_reward: float = 0.3, stay: float = 0.9,
                  gamma: float = 0.9, limit_a: float = 1.5, limit_b: float = 1.5) -> MultiCostCMDP:
    """Four states, three actions: a fork into two lucrative lanes, each with its own cost, and a free poor one.

    States: 0 fork (start), 1 lane A, 2 lane B, 3 slow lane. At the fork action i enters lane i + 1 (reward
    0, no cost). In a lane, action 0 works it (lane A: ``reward_a`` and cost_a 1; lane B: ``reward_b`` and
    cost_b 1; slow: ``slow_reward``, no cost) and stays w.p. ``stay``, else returns to the fork; actions 1 and
    2 walk back to the fork (0, no cost). With both limits below what a lane alone spends, the optimum spends
    both budgets (both constraints bind); constraining cost_a alone sends the policy to lane B, far over
    the cost_b limit.
    """
    P = np.zeros((4, 3, 4))
    R = np.zeros((4, 3))
    C = np.zeros((2, 4, 3))
    for a in range(3):
        P[0, a, a + 1] = 1.0
    for lane, reward in ((1, reward_a), (2, reward_b), (3, slow_reward)):
        P[lane, 0, lane], P[lane, 0, 0] = stay, 1.0 - stay
        R[lane, 0] = reward
        P[lane, 1:, 0] = 1.0
    C[0, 1, 0] = 1.0
    C[1, 2, 0] = 1.0
    return MultiCostCMDP(P, R, C, np.array([1.0, 0.0, 0.0, 0.0]), gamma, (limit_a, limit_b), ("a", "b"))


INSTANCES = {"TwoCostFork-v0": two_cost_fork}
EPISODE_CAPS = {"TwoCostFork-v0": 200}


def make_multi_cost_env(instance: str, **kwargs: Any) -> MultiCostCMDPEnv:
    """Gymnasium entry point: build the named instance with ``kwargs`` and wrap it in a MultiCostCMDPEnv."""
    return MultiCostCMDPEnv(build_instance(INSTANCES, instance, "a multi-cost tabular CMDP", kwargs))


def register() -> None:
    """Register TwoCostFork-v0 (builder keyword arguments are forwarded)."""
    register_instances(INSTANCES, EPISODE_CAPS, "tasks.tabular_costs:make_multi_cost_env")
