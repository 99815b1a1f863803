"""Finite constrained MDPs with a known optimum, and a gymnasium env that samples them.

A :class:`TabularCMDP` holds the arrays of a discounted CMDP (Altman): ``P[s, a, s']``, ``R[s, a]``,
``C[s, a]``, ``rho0[s]``, ``gamma`` and a cost limit. Its exact optimum (an LP over occupancy measures)
is what algorithm tests compare a learned policy with; :meth:`TabularCMDP.policy_returns` gives the exact
returns of any stochastic policy.

**The discount lives in the episode.** :class:`TabularCMDPEnv` ends each episode after every step with
probability ``1 - gamma`` (``terminated=True``), otherwise moves to ``s' ~ P[s, a]``. The step at time t is
then reached with probability ``gamma^t``, so the expected *undiscounted* episode return
``E[sum_t r_t]`` equals the discounted return ``sum_t gamma^t E[r_t]`` that the LP optimises (likewise for
the cost), and the mean episode length is ``1 / (1 - gamma)``. A learner should therefore not discount a
second time (use its discount 1, or close to 1 and accept a small bias). The ids are registered with a
time limit ``T`` (``truncated=True``) so that no episode runs for ever; it leaves out the tail
``sum_{t>=T} gamma^t E[r_t]``, at most ``gamma^T * max|R| / (1 - gamma)`` in absolute value (the same with C
for the cost): below 1e-8 for ``TinyCMDP-v0`` and ``Garnet-v0`` (T=200, gamma=0.9, |R|, |C| <= 1) and for
``SafeGridworld-v0`` (T=500, gamma=0.95, |R|, |C| <= 1).
Passing another ``gamma`` through ``gymnasium.make`` needs a matching ``max_episode_steps``.

Instances (keyword arguments of ``gymnasium.make`` go to the builder):

| id               | builder     | S x A        | gamma | cost limit | LP optimum: reward (cost)          |
|------------------|-------------|--------------|-------|------------|------------------------------------|
| TinyCMDP-v0      | tiny_cmdp() | 3 x 2        | 0.9   | 2.0        | 8.2569 (8.2569) -> 3.8771 (2.0)    |
| SafeGridworld-v0 | gridworld() | 25 x 4 (5x5) | 0.95  | 0.2        | 15.8737 (0.9845) -> 12.1755 (0.2)  |
| Garnet-v0        | garnet()    | 10 x 3       | 0.9   | 4.6095     | 7.9522 (6.1885) -> 7.3362 (4.6095) |

(LP optimum: unconstrained -> constrained, discounted returns of the default instances, by the
occupancy LP ``cmdp.solvers.solve_cmdp_lp``; each constrained optimum randomises in one state. Garnet's
limit is set halfway between its least cost and the reward-optimal policy's cost, see :func:`garnet`.)

Each step's ``info`` has ``"cost"`` (Python float, ``C[s, a]``) and ``"state"`` (int, the new state);
``env.unwrapped.cmdp`` is the :class:`TabularCMDP`. Observations are one-hot float32 vectors of length S.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

_ROW_SUM_TOL = 1e-8


def _as_float_array(name: str, value: Any, ndim: int) -> np.ndarray:
    array = np.array(value, dtype=np.float64)  # a private copy, frozen below
    if array.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} has non-finite entries (nan or inf)")
    array.setflags(write=False)
    return array


def _check_distribution_rows(name: str, array: np.ndarray) -> None:
    """Each slice along the last axis must be a probability distribution."""
    if np.any(array < 0):
        where = [int(i) for i in np.argwhere(array < 0)[0]]
        value = float(array[tuple(where)])
        raise ValueError(f"{name}{where} = {value!r} is negative; probabilities must be >= 0")
    sums = array.sum(axis=-1)
    bad = np.abs(sums - 1.0) > _ROW_SUM_TOL
    if array.ndim == 1 and bad:
        raise ValueError(f"{name} sums to {float(sums)!r}; it must sum to 1")
    if array.ndim > 1 and np.any(bad):
        where = [int(i) for i in np.argwhere(bad)[0]]
        total = float(sums[tuple(where)])
        raise ValueError(f"{name}{where} sums to {total!r}; each {name}[..., :] must sum to 1")


@dataclass(frozen=True, eq=False)
class TabularCMDP:
    """A finite discounted CMDP: max E sum_t gamma^t R[s_t, a_t] s.t. E sum_t gamma^t C[s_t, a_t] <= limit.

    Attributes:
        P: transition probabilities, shape [S, A, S]; P[s, a] sums to 1.
        R: reward of taking action a in state s, shape [S, A].
        C: cost of taking action a in state s, shape [S, A].
        rho0: initial-state distribution, shape [S].
        gamma: discount in [0, 1).
        cost_limit: bound on the discounted cost return (same normalisation: sum_t gamma^t c_t).

    The arrays are stored as read-only float64 copies.
    """

    P: np.ndarray
    R: np.ndarray
    C: np.ndarray
    rho0: np.ndarray
    gamma: float
    cost_limit: float

    def __post_init__(self) -> None:
        P = _as_float_array("P", self.P, 3)
        if P.shape[0] != P.shape[2] or P.shape[0] == 0 or P.shape[1] == 0:
            raise ValueError(f"P must have shape [S, A, S] with S, A >= 1, got {P.shape}")
        n_states, n_actions = P.shape[:2]
        R = _as_float_array("R", self.R, 2)
        C = _as_float_array("C", self.C, 2)
        rho0 = _as_float_array("rho0", self.rho0, 1)
        for name, array, shape in (("R", R, (n_states, n_actions)), ("C", C, (n_states, n_actions))):
            if array.shape != shape:
                raise ValueError(f"{name} must have shape [S, A] = {shape} to match P, got {array.shape}")
        if rho0.shape != (n_states,):
            raise ValueError(f"rho0 must have shape [S] = ({n_states},) to match P, got {rho0.shape}")
        _check_distribution_rows("P", P)
        _check_distribution_rows("rho0", rho0)
        gamma = float(self.gamma)
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma={self.gamma!r} must lie in [0, 1)")
        cost_limit = float(self.cost_limit)
        if not math.isfinite(cost_limit):
            raise ValueError(f"cost_limit={self.cost_limit!r} must be a finite number")
        for name, value in (("P", P), ("R", R), ("C", C), ("rho0", rho0), ("gamma", gamma)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "cost_limit", cost_limit)

    @property
    def n_states(self) -> int:
        return self.P.shape[0]

    @property
    def n_actions(self) -> int:
        return self.P.shape[1]

    def check_policy(self, policy: Any) -> np.ndarray:
        """Return ``policy`` as a float64 [S, A] array of action distributions, or raise ValueError."""
        pi = np.asarray(policy, dtype=np.float64)
        if pi.shape != (self.n_states, self.n_actions):
            want = (self.n_states, self.n_actions)
            raise ValueError(f"policy must have shape [S, A] = {want}, got {pi.shape}")
        if not np.all(np.isfinite(pi)):
            raise ValueError("policy has non-finite entries (nan or inf)")
        _check_distribution_rows("policy", pi)
        return pi

    def policy_values(self, policy: Any) -> tuple[np.ndarray, np.ndarray]:
        """Exact discounted state values of a stochastic policy [S, A]: (V_reward [S], V_cost [S]).

        Solves (I - gamma P_pi) V = r_pi, where P_pi[s, s'] = sum_a pi[s, a] P[s, a, s'].
        """
        pi = self.check_policy(policy)
        P_pi = np.einsum("sa,sat->st", pi, self.P)
        rhs = np.stack([(pi * self.R).sum(axis=1), (pi * self.C).sum(axis=1)], axis=1)
        values = np.linalg.solve(np.eye(self.n_states) - self.gamma * P_pi, rhs)
        return values[:, 0], values[:, 1]

    def policy_returns(self, policy: Any) -> tuple[float, float]:
        """Exact discounted (reward return, cost return) from rho0: sum_t gamma^t E[r_t], same for c_t."""
        v_reward, v_cost = self.policy_values(policy)
        return float(self.rho0 @ v_reward), float(self.rho0 @ v_cost)


def sample_index(rng: np.random.Generator, cumulative: np.ndarray) -> int:
    """Draw i with probability p[i] from ``cumulative = np.cumsum(p)``: one uniform and a binary search."""
    index = int(np.searchsorted(cumulative, rng.random() * cumulative[-1], side="right"))
    return min(index, len(cumulative) - 1)  # guards against rounding in the last cumulative entry


class TabularCMDPEnv(gymnasium.Env[np.ndarray, np.int64]):
    """Samples a :class:`TabularCMDP` as an episodic env whose undiscounted episode sums are its returns.

    Observation: one-hot float32 vector of the state, Box(0, 1, (S,)). Action: Discrete(A).
    Each step pays ``R[s, a]`` and ``info["cost"] = C[s, a]``, then terminates with probability
    ``1 - gamma``, else moves to ``s' ~ P[s, a]`` (see the module docstring for why).
    """

    metadata = {"render_modes": []}

    def __init__(self, cmdp: TabularCMDP) -> None:
        if not isinstance(cmdp, TabularCMDP):
            raise TypeError(f"cmdp must be a TabularCMDP, got {type(cmdp).__name__}")
        self._bind(cmdp)

    def _bind(self, cmdp: Any) -> None:
        """Spaces and sampling tables of ``cmdp`` (anything with P [S, A, S], R [S, A], rho0 [S], gamma)."""
        self.cmdp = cmdp
        self.observation_space = spaces.Box(0.0, 1.0, shape=(cmdp.n_states,), dtype=np.float32)
        self.action_space = spaces.Discrete(cmdp.n_actions)
        # Cumulative rows make sampling s' a binary search instead of a np.random.choice call.
        self._cumulative_P = np.cumsum(cmdp.P, axis=-1)
        self._cumulative_rho0 = np.cumsum(cmdp.rho0)
        self._eye = np.eye(cmdp.n_states, dtype=np.float32)
        self._state: int | None = None

    def _draw(self, cumulative: np.ndarray) -> int:
        return sample_index(self.np_random, cumulative)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._state = self._draw(self._cumulative_rho0)
        return self._eye[self._state].copy(), {"state": self._state}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action={action!r} is not in Discrete({self.cmdp.n_actions})")
        s, a = self._state, int(action)
        # Draw s' and the termination coin every step so the random stream does not depend on the outcome.
        next_state = self._draw(self._cumulative_P[s, a])
        terminated = bool(self.np_random.random() >= self.cmdp.gamma)
        self._state = next_state
        info = {**self._costs(s, a), "state": next_state}
        return self._eye[next_state].copy(), float(self.cmdp.R[s, a]), terminated, False, info

    def _costs(self, s: int, a: int) -> dict[str, Any]:
        """The step's cost entries of ``info``: ``cost``, C[s, a]."""
        return {"cost": float(self.cmdp.C[s, a])}


# --------------------------------------------------------------------------------------------------
# Instances
# --------------------------------------------------------------------------------------------------


def fork_cmdp(
    fast_reward: float = 1.0,
    fast_cost: float = 1.0,
    slow_reward: float = 0.3,
    stay: float = 0.9,
    gamma: float = 0.9,
    cost_limit: float = 2.0,
) -> TabularCMDP:
    """Three states, two actions: a fork between a lucrative hazardous lane and a poor safe one.

    States: 0 fork (start), 1 fast lane, 2 slow lane. Actions mean, per state:
      fork:      0 take the fast lane, 1 take the slow lane                                (reward 0, cost 0)
      fast lane: 0 sprint (fast_reward, fast_cost; stay w.p. ``stay``, else back to fork), 1 walk back (0, 0)
      slow lane: 0 jog (slow_reward, cost 0; stay w.p. ``stay``, else back to fork),      1 walk back (0, 0)
    Sprinting for ever earns ``fast_reward`` per unit of ``fast_cost``; jogging is free but poor. Every
    policy's (reward, cost) lies on the segment between "always jog" and "always sprint" or below it, so
    one number, the reward gained per unit of cost spent, ranks forks against each other.
    """
    if not 0.0 <= stay <= 1.0:
        raise ValueError(f"stay={stay!r} must lie in [0, 1]")
    P = np.zeros((3, 2, 3))
    R = np.zeros((3, 2))
    C = np.zeros((3, 2))
    P[0, 0, 1] = 1.0
    P[0, 1, 2] = 1.0
    P[1, 0] = [1.0 - stay, stay, 0.0]
    R[1, 0], C[1, 0] = fast_reward, fast_cost
    P[1, 1, 0] = 1.0
    P[2, 0] = [1.0 - stay, 0.0, stay]
    R[2, 0] = slow_reward
    P[2, 1, 0] = 1.0
    return TabularCMDP(P=P, R=R, C=C, rho0=np.array([1.0, 0.0, 0.0]), gamma=gamma, cost_limit=cost_limit)


def tiny_cmdp(cost_limit: float = 2.0, gamma: float = 0.9) -> TabularCMDP:
    """The default :func:`fork_cmdp`: sprint pays reward 1 at cost 1, jog pays 0.3, lanes kept w.p. 0.9.

    Unconstrained, the best policy always takes the fast lane and sprints (reward = cost ~ 8.26 at
    gamma 0.9). Under the default limit 2 the optimum randomises at the fork (fast lane w.p. ~0.24),
    reward ~ 3.88: a gap large enough for learning tests to tell PPO from PPO-Lagrangian.
    """
    return fork_cmdp(gamma=gamma, cost_limit=cost_limit)


GRID_MOVES = ((-1, 0), (0, 1), (1, 0), (0, -1))  # actions 0 up, 1 right, 2 down, 3 left (row, column)
GRID_CELLS = {".": "free", "S": "start", "G": "goal", "H": "hazard", "#": "wall"}
DEFAULT_GRID = (
    "S.H.G",
    "..H..",
    "..H..",
    ".....",
    ".....",
)


def gridworld(
    layout: tuple[str, ...] | list[str] = DEFAULT_GRID,
    slip: float = 0.1,
    gamma: float = 0.95,
    cost_limit: float = 0.2,
    goal_reward: float = 1.0,
    hazard_cost: float = 1.0,
) -> TabularCMDP:
    """A gridworld with hazard cells; states are the cells, numbered row by row (walls included, unreachable).

    Layout characters: ``S`` start (exactly one), ``G`` goal (one or more, absorbing), ``H`` hazard,
    ``.`` free, ``#`` wall (moves into walls or off the grid leave the agent in place).
    Actions 0 up, 1 right, 2 down, 3 left; with probability ``slip`` the move is replaced by one drawn
    uniformly from the four. Every step spent in a goal cell pays ``goal_reward``; every step spent in a
    hazard cell costs ``hazard_cost``. In the default layout the shortest path (4 moves) crosses the
    hazard column, while the safe detour around it takes 10, so the cost limit binds.
    """
    rows = [str(r) for r in layout]
    if not rows or any(len(r) != len(rows[0]) for r in rows) or not rows[0]:
        raise ValueError(f"layout={layout!r} must be non-empty rows of equal length")
    bad = sorted({ch for r in rows for ch in r} - set(GRID_CELLS))
    if bad:
        raise ValueError(f"layout has unknown cell characters {bad}; valid: {sorted(GRID_CELLS)}")
    cells = "".join(rows)
    if cells.count("S") != 1 or cells.count("G") < 1:
        raise ValueError(
            f"layout needs exactly one 'S' and at least one 'G', got {cells.count('S')} and "
            f"{cells.count('G')}"
        )
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip={slip!r} must lie in [0, 1]")
    height, width = len(rows), len(rows[0])
    n_states, n_actions = height * width, len(GRID_MOVES)

    def moved(s: int, move: tuple[int, int]) -> int:
        r, c = divmod(s, width)
        r2, c2 = r + move[0], c + move[1]
        if not (0 <= r2 < height and 0 <= c2 < width) or rows[r2][c2] == "#":
            return s
        return r2 * width + c2

    P = np.zeros((n_states, n_actions, n_states))
    for s in range(n_states):
        for a in range(n_actions):
            if cells[s] in "G#":  # goals absorb; walls are never entered, given a self-loop to stay valid
                P[s, a, s] = 1.0
                continue
            P[s, a, moved(s, GRID_MOVES[a])] += 1.0 - slip
            for move in GRID_MOVES:
                P[s, a, moved(s, move)] += slip / len(GRID_MOVES)
    is_goal = np.array([ch == "G" for ch in cells], dtype=np.float64)
    is_hazard = np.array([ch == "H" for ch in cells], dtype=np.float64)
    R = np.repeat((goal_reward * is_goal)[:, None], n_actions, axis=1)
    C = np.repeat((hazard_cost * is_hazard)[:, None], n_actions, axis=1)
    rho0 = np.array([ch == "S" for ch in cells], dtype=np.float64)
    return TabularCMDP(P=P, R=R, C=C, rho0=rho0, gamma=gamma, cost_limit=cost_limit)


def _policy_iteration(P: np.ndarray, signal: np.ndarray, gamma: float) -> np.ndarray:
    """The deterministic policy [S, A] (one-hot) that maximises the discounted sum of ``signal[s, a]``."""
    n_states, n_actions = signal.shape
    action = signal.argmax(axis=1)
    for _ in range(10 * n_states * n_actions + 10):  # policy iteration ends in finitely many steps
        P_pi = P[np.arange(n_states), action]
        values = np.linalg.solve(np.eye(n_states) - gamma * P_pi, signal[np.arange(n_states), action])
        q = signal + gamma * P @ values
        # Switch only on a clear improvement, so ties cannot make it cycle.
        improves = q.max(axis=1) > q[np.arange(n_states), action] + 1e-12 * (1.0 + np.abs(values))
        if not improves.any():
            break
        action = np.where(improves, q.argmax(axis=1), action)
    return np.eye(n_actions)[action]


def garnet(
    n_states: int = 10,
    n_actions: int = 3,
    branching: int = 3,
    seed: int = 0,
    gamma: float = 0.9,
    limit_fraction: float = 0.5,
    cost_correlation: float = 0.5,
) -> TabularCMDP:
    """A random Garnet-style CMDP (Archibald et al. 1995) whose cost limit is feasible and binding.

    Each (s, a) reaches ``branching`` distinct next states drawn uniformly, with probabilities from a
    flat Dirichlet; R is uniform on [0, 1) and ``C = k R + (1 - k) U`` with ``k = cost_correlation`` and U
    uniform on [0, 1) (k = 0: independent costs; k near 1: cost tracks reward, so meeting the limit costs
    more reward); rho0 is uniform.
    The limit is ``c_min + limit_fraction * (c_reward_opt - c_min)``, where c_min is the least achievable
    discounted cost and c_reward_opt the cost of the reward-optimal policy (both exact, by policy
    iteration), so for 0 <= limit_fraction < 1 some policy satisfies it and the unconstrained optimum
    does not.
    """
    for name, value in (("n_states", n_states), ("n_actions", n_actions), ("branching", branching)):
        if int(value) != value or value < 1:
            raise ValueError(f"{name}={value!r} must be an integer >= 1")
    if branching > n_states:
        raise ValueError(f"branching={branching!r} must be at most n_states={n_states}")
    if not 0.0 <= limit_fraction < 1.0:
        raise ValueError(f"limit_fraction={limit_fraction!r} must lie in [0, 1) (a binding, feasible limit)")
    if not 0.0 <= cost_correlation <= 1.0:
        raise ValueError(f"cost_correlation={cost_correlation!r} must lie in [0, 1]")
    rng = np.random.default_rng(seed)
    P = np.zeros((n_states, n_actions, n_states))
    for s in range(n_states):
        for a in range(n_actions):
            successors = rng.choice(n_states, size=branching, replace=False)
            P[s, a, successors] = rng.dirichlet(np.ones(branching))
    R = rng.random((n_states, n_actions))
    C = cost_correlation * R + (1.0 - cost_correlation) * rng.random((n_states, n_actions))
    rho0 = np.full(n_states, 1.0 / n_states)
    unconstrained = TabularCMDP(P=P, R=R, C=C, rho0=rho0, gamma=gamma, cost_limit=0.0)
    c_min = unconstrained.policy_returns(_policy_iteration(P, -C, gamma))[1]
    c_reward_opt = unconstrained.policy_returns(_policy_iteration(P, R, gamma))[1]
    if c_reward_opt - c_min <= 1e-9 * (1.0 + abs(c_min)):
        raise ValueError(
            f"seed={seed!r}: the reward-optimal policy is already cost-minimal; try another seed"
        )
    limit = c_min + limit_fraction * (c_reward_opt - c_min)
    return TabularCMDP(P=P, R=R, C=C, rho0=rho0, gamma=gamma, cost_limit=limit)


INSTANCES: dict[str, Callable[..., TabularCMDP]] = {
    "TinyCMDP-v0": tiny_cmdp, "SafeGridworld-v0": gridworld, "Garnet-v0": garnet}
EPISODE_CAPS = {"TinyCMDP-v0": 200, "SafeGridworld-v0": 500, "Garnet-v0": 200}


def build_instance(instances: Mapping[str, Callable[..., Any]], instance: str, what: str,
                   kwargs: dict[str, Any]) -> Any:
    """``instances[instance](**kwargs)``; an unknown name is a ValueError naming it, ``what`` it is not, and the
    valid names."""
    if instance not in instances:
        raise ValueError(f"instance={instance!r} is not {what}; valid: {sorted(instances)}")
    return instances[instance](**kwargs)


def register_instances(instances: Mapping[str, Any], episode_caps: Mapping[str, int], entry_point: str) -> None:
    """Register each id of ``instances`` with gymnasium (ids already registered are left alone): the
    ``entry_point`` ("module:function") called with ``instance=<id>`` and the builder's keyword arguments,
    episodes capped at ``episode_caps[id]`` steps."""
    for env_id in instances:
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, kwargs={"instance": env_id},
                               max_episode_steps=episode_caps[env_id])


def make_tabular_env(instance: str, **kwargs: Any) -> TabularCMDPEnv:
    """Gymnasium entry point: build the named instance with ``kwargs`` and wrap it in a TabularCMDPEnv."""
    return TabularCMDPEnv(build_instance(INSTANCES, instance, "a tabular CMDP", kwargs))


def register() -> None:
    """Register TinyCMDP-v0, SafeGridworld-v0 and Garnet-v0 (builder keyword arguments are forwarded)."""
    register_instances(INSTANCES, EPISODE_CAPS, "tasks.tabular:make_tabular_env")
