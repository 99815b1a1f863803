"""``SafetyLayer``: a gymnasium wrapper that projects every action onto the one-step linearised constraints.

At state s with constraint values c(s) [M] (``info["constraint_values"]`` of the last reset or step, <= 0
safe), the action a the policy sampled is replaced by

    a' = argmin_x 1/2 |x - a|^2   s.t.   c_i(s) + g_i(s)'x <= -margin  (i = 1..M),   low <= x <= high,

solved by :func:`cmdp.solvers.solve_action_projection` (any "actions" backend; exact for several active
constraints), and the wrapped env steps with a'. With ``log=True`` the step's info also carries
``safety_shift`` (|a' - a|), ``safety_active`` (how many constraints bind) and ``safety_status`` (the
projection's status); :meth:`SafetyLayer.pop_stats` returns those summed since the last call (the trainer
logs them per epoch).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from cmdp.errors import BadInputError, RunError
from cmdp.safety_layer.model import ConstraintModel
from cmdp.solvers import ActionProjection, ActionProjectionProblem, solve_action_projection

CONSTRAINT_KEY = "constraint_values"


class SafetyLayer(gym.Wrapper):
    """Wraps an env whose infos carry ``info["constraint_values"]`` [M]; see the module docstring.

    Args:
        env: a Box-action env.
        model: the fitted :class:`ConstraintModel` (M constraints, the env's action size).
        margin: slack asked of every linearised constraint, in constraint units (>= 0).
        backend: an "actions" backend of :mod:`cmdp.solvers` (``available_backends("actions")``).
        log: put the per-step shift, active count and status into info.
    """

    def __init__(self, env: gym.Env, model: ConstraintModel, margin: float = 0.0, backend: str = "analytic",
                 log: bool = False) -> None:
        super().__init__(env)
        if not isinstance(env.action_space, gym.spaces.Box):
            raise BadInputError(f"the safety layer needs a Box action space, got {env.action_space}")
        if model.act_dim != env.action_space.shape[0]:
            raise BadInputError(f"the constraint model has act_dim {model.act_dim} but the env's action has "
                                f"{env.action_space.shape[0]} entries")
        self.model, self.margin, self.backend, self.log = model, float(margin), backend, log
        self.low = env.action_space.low.astype(np.float64)
        self.high = env.action_space.high.astype(np.float64)
        self._obs: np.ndarray | None = None
        self._c: np.ndarray | None = None
        self._stats = np.zeros(5)  # steps, sum of shifts, projected steps, active constraints, infeasible steps

    def _remember(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        if CONSTRAINT_KEY not in info:
            raise BadInputError(f"the safety layer needs info[{CONSTRAINT_KEY!r}] (c_i(s) - C_i, <= 0 safe) from the "
                                f"env, which did not report it; tasks that do: SafetyBall1D-v0, SafetyBall3D-v0")
        c = np.asarray(info[CONSTRAINT_KEY], dtype=np.float64).reshape(-1)
        if c.size != self.model.n_constraints:
            raise BadInputError(f"the env reports {c.size} constraint values, the model has {self.model.n_constraints}")
        self._obs, self._c = np.asarray(obs, dtype=np.float64), c

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._remember(obs, info)
        return obs, info

    def project(self, action: np.ndarray) -> tuple[np.ndarray, ActionProjection]:
        """(a' [k], the ActionProjection) for the policy's action at the current state."""
        if self._obs is None or self._c is None:  # _remember sets both
            raise RunError("step() before reset()")
        mu = np.clip(np.asarray(action, dtype=np.float64).reshape(1, -1), self.low, self.high)
        G = self.model.numpy_forward(self._obs[None])  # [1, M, k]
        h = (-self.margin - self._c)[None]
        answer = solve_action_projection(ActionProjectionProblem(mu, G, h, lo=self.low, hi=self.high),
                                         backend=self.backend)
        # In the box, also when the rows contradicted each other (the least-violation point relaxes every row).
        return np.clip(answer.x[0], self.low, self.high), answer

    def step(self, action: np.ndarray) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        safe, answer = self.project(action)
        shift = float(np.linalg.norm(safe - np.asarray(action, dtype=np.float64).reshape(-1)))
        status = answer.status[0]
        active = int(answer.active[0].sum())
        self._stats += (1.0, shift, float(status != "feasible"), active, float(status == "infeasible"))
        obs, reward, terminated, truncated, info = self.env.step(safe.astype(self.env.action_space.dtype))
        self._remember(obs, info)
        if self.log:
            info = {**info, "safety_shift": shift, "safety_active": active, "safety_status": status}
        return obs, reward, terminated, truncated, info

    def pop_stats(self) -> np.ndarray:
        """[steps, sum of |a' - a|, steps with a' != a, sum of active constraints, infeasible steps] since the
        last call."""
        out, self._stats = self._stats, np.zeros(5)
        return out
