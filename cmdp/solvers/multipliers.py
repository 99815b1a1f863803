"""Lagrange-multiplier updates for the Lagrangian methods (PPO-Lag, TRPO-Lag, CPPO-PID, FOCOPS, CUP, ...).

Every class has ``value`` (the current multiplier, a float >= 0), ``update(ep_cost, cost_limit)`` (one step
from the epoch's mean episode cost; returns the new value), ``state_dict()`` and ``load_state_dict(d)``.
The problem is max_pi min_{lam >= 0} J(pi) - lam (J_c(pi) - d): lam grows while J_c > d.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from cmdp.errors import BadInputError

MULTIPLIER_KINDS = ("projected", "adam", "pid")


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise BadInputError(f"{name} must be finite, got {value!r}")
    return value


def _positive(name: str, value: float) -> float:
    value = _finite(name, value)
    if value <= 0:
        raise BadInputError(f"{name} must be > 0, got {value!r}")
    return value


class ProjectedGradientMultiplier:
    """Projected gradient ascent on lam (SafePO paper eq. 12): lam <- max(0, lam + lr (J_c - d))."""

    def __init__(self, init: float = 0.0, lr: float = 0.05) -> None:
        self._lam = max(0.0, _finite("init", init))
        self.lr = _positive("lr", lr)

    @property
    def value(self) -> float:
        return self._lam

    def update(self, ep_cost: float, cost_limit: float) -> float:
        violation = _finite("ep_cost", ep_cost) - _finite("cost_limit", cost_limit)
        self._lam = max(0.0, self._lam + self.lr * violation)
        return self._lam

    def state_dict(self) -> dict[str, Any]:
        return {"kind": "projected", "lam": self._lam, "lr": self.lr}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        _check_kind(d, "projected")
        self._lam, self.lr = float(d["lam"]), float(d["lr"])


class AdamMultiplier:
    """Adam on the loss -lam (J_c - d), then lam clamped to >= 0 (as SafePO and OmniSafe do).

    The gradient of the loss is -(J_c - d). The step follows torch.optim.Adam (no weight decay, no amsgrad):
    m <- b1 m + (1-b1) grad, v <- b2 v + (1-b2) grad^2,
    lam <- lam - (lr / (1 - b1^t)) m / (sqrt(v) / sqrt(1 - b2^t) + eps); the clamp leaves m and v alone.
    """

    def __init__(
        self,
        init: float = 0.001,
        lr: float = 0.035,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self._lam = max(0.0, _finite("init", init))
        self.lr = _positive("lr", lr)
        if len(betas) != 2 or not all(0.0 <= float(b) < 1.0 for b in betas):
            raise BadInputError(f"betas must be two numbers in [0, 1), got {betas!r}")
        self.betas = (float(betas[0]), float(betas[1]))
        self.eps = _positive("eps", eps)
        self._m = 0.0
        self._v = 0.0
        self._t = 0

    @property
    def value(self) -> float:
        return self._lam

    def update(self, ep_cost: float, cost_limit: float) -> float:
        grad = -(_finite("ep_cost", ep_cost) - _finite("cost_limit", cost_limit))
        b1, b2 = self.betas
        self._t += 1
        self._m = b1 * self._m + (1 - b1) * grad
        self._v = b2 * self._v + (1 - b2) * grad * grad
        denom = math.sqrt(self._v) / math.sqrt(1 - b2**self._t) + self.eps
        self._lam -= (self.lr / (1 - b1**self._t)) * self._m / denom
        self._lam = max(0.0, self._lam)
        return self._lam

    def state_dict(self) -> dict[str, Any]:
        return {
            "kind": "adam",
            "lam": self._lam,
            "lr": self.lr,
            "betas": list(self.betas),
            "eps": self.eps,
            "m": self._m,
            "v": self._v,
            "t": self._t,
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        _check_kind(d, "adam")
        self._lam, self.lr, self.eps = float(d["lam"]), float(d["lr"]), float(d["eps"])
        self.betas = (float(d["betas"][0]), float(d["betas"][1]))
        self._m, self._v, self._t = float(d["m"]), float(d["v"]), int(d["t"])


class PIDMultiplier:
    """PID Lagrangian (Stooke, Achiam and Abbeel 2020), with the options of OmniSafe's CPPO-PID.

    With e = J_c - d at each update:
    - integral: I <- max(0, I + ki e) (clipped to [0, 1] with ``diff_norm``), starting at ``init``;
    - proportional: an EMA of e, P <- a_p P + (1 - a_p) e;
    - derivative: an EMA of the cost, D_c <- a_d D_c + (1 - a_d) J_c, compared with its value ``d_delay``
      updates ago (0 before that): Dt = max(0, D_c - D_c[t - d_delay]);
    - lam = max(0, kp P + I + kd Dt), clipped to 1 with ``diff_norm``, else to ``penalty_max`` unless
      ``sum_norm``.
    ``sum_norm`` / ``diff_norm`` also tell the algorithm how to mix advantages ((A - lam A_c) / (1 + lam),
    resp. (1 - lam) A - lam A_c); this class only exposes them. Before the first update ``value`` is
    max(0, init), the integral term alone.
    """

    def __init__(
        self,
        kp: float = 0.1,
        ki: float = 0.01,
        kd: float = 0.01,
        d_delay: int = 10,
        pid_delta_p_ema_alpha: float = 0.95,
        pid_delta_d_ema_alpha: float = 0.95,
        sum_norm: bool = True,
        diff_norm: bool = False,
        penalty_max: float = 100.0,
        init: float = 0.0,
    ) -> None:
        self.kp, self.ki, self.kd = _finite("kp", kp), _finite("ki", ki), _finite("kd", kd)
        if int(d_delay) != d_delay or d_delay < 1:
            raise BadInputError(f"d_delay must be an integer >= 1, got {d_delay!r}")
        self.d_delay = int(d_delay)
        for name, alpha in (
            ("pid_delta_p_ema_alpha", pid_delta_p_ema_alpha),
            ("pid_delta_d_ema_alpha", pid_delta_d_ema_alpha),
        ):
            if not 0.0 <= float(alpha) < 1.0:
                raise BadInputError(f"{name} must be in [0, 1), got {alpha!r}")
        self.alpha_p, self.alpha_d = float(pid_delta_p_ema_alpha), float(pid_delta_d_ema_alpha)
        self.sum_norm, self.diff_norm = bool(sum_norm), bool(diff_norm)
        self.penalty_max = _positive("penalty_max", penalty_max)
        self._integral = _finite("init", init)
        self._delta_p = 0.0
        self._cost_d = 0.0
        self._cost_history: deque[float] = deque([0.0], maxlen=self.d_delay)
        self._lam = max(0.0, self._integral)

    @property
    def value(self) -> float:
        return self._lam

    def update(self, ep_cost: float, cost_limit: float) -> float:
        ep_cost = _finite("ep_cost", ep_cost)
        error = ep_cost - _finite("cost_limit", cost_limit)
        self._integral = max(0.0, self._integral + self.ki * error)
        if self.diff_norm:
            self._integral = min(1.0, self._integral)
        self._delta_p = self.alpha_p * self._delta_p + (1 - self.alpha_p) * error
        self._cost_d = self.alpha_d * self._cost_d + (1 - self.alpha_d) * ep_cost
        derivative = max(0.0, self._cost_d - self._cost_history[0])
        lam = max(0.0, self.kp * self._delta_p + self._integral + self.kd * derivative)
        if self.diff_norm:
            lam = min(1.0, lam)
        elif not self.sum_norm:
            lam = min(lam, self.penalty_max)
        self._cost_history.append(self._cost_d)
        self._lam = lam
        return lam

    def state_dict(self) -> dict[str, Any]:
        return {
            "kind": "pid",
            "lam": self._lam,
            "integral": self._integral,
            "delta_p": self._delta_p,
            "cost_d": self._cost_d,
            "cost_history": list(self._cost_history),
            "config": {
                "kp": self.kp,
                "ki": self.ki,
                "kd": self.kd,
                "d_delay": self.d_delay,
                "pid_delta_p_ema_alpha": self.alpha_p,
                "pid_delta_d_ema_alpha": self.alpha_d,
                "sum_norm": self.sum_norm,
                "diff_norm": self.diff_norm,
                "penalty_max": self.penalty_max,
            },
        }

    def load_state_dict(self, d: dict[str, Any]) -> None:
        _check_kind(d, "pid")
        cfg = d["config"]
        PIDMultiplier.__init__(self, **cfg, init=float(d["integral"]))  # re-validates the configuration
        self._lam, self._delta_p, self._cost_d = float(d["lam"]), float(d["delta_p"]), float(d["cost_d"])
        self._cost_history = deque((float(v) for v in d["cost_history"]), maxlen=self.d_delay)


class CappedMultiplier:
    """Projected gradient ascent kept in [0, upper] (FOCOPS's and CUP's nu): nu <- clip(nu + lr (J_c - d), 0, upper).

    The cap applies to the multiplier's state, not only to the value read, so a long violation cannot wind it
    up beyond ``upper``. ``init`` above ``upper`` starts at ``upper``.
    """

    def __init__(self, init: float, lr: float, upper: float) -> None:
        self.upper = _positive("upper", upper)
        self.inner = ProjectedGradientMultiplier(init=min(init, self.upper), lr=lr)

    @property
    def value(self) -> float:
        return self.inner.value

    def update(self, ep_cost: float, cost_limit: float) -> float:
        if self.inner.update(ep_cost, cost_limit) > self.upper:
            state = self.inner.state_dict()
            self.inner.load_state_dict({**state, "lam": self.upper})
        return self.inner.value

    def state_dict(self) -> dict[str, Any]:
        return {"inner": self.inner.state_dict(), "upper": self.upper}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.inner.load_state_dict(d["inner"])
        self.upper = float(d["upper"])


Multiplier = ProjectedGradientMultiplier | AdamMultiplier | PIDMultiplier | CappedMultiplier
_CLASSES: dict[str, type] = {
    "projected": ProjectedGradientMultiplier,
    "adam": AdamMultiplier,
    "pid": PIDMultiplier,
}


def _check_kind(d: dict[str, Any], kind: str) -> None:
    if d.get("kind") != kind:
        raise BadInputError(f"state dict is for a {d.get('kind')!r} multiplier, this one is {kind!r}")


def make_multiplier(kind: str, **kwargs: Any) -> Multiplier:
    """A multiplier by name: "projected", "adam" or "pid"; ``kwargs`` go to its constructor."""
    if kind not in _CLASSES:
        raise BadInputError(f"unknown multiplier kind {kind!r}; valid kinds: {list(MULTIPLIER_KINDS)}")
    return _CLASSES[kind](**kwargs)


class MultiplierVector:
    """One independent multiplier per constraint (m of them), for the m-constraint Lagrangian
    max_pi min_{lam >= 0} J(pi) - sum_i lam_i (J_c_i(pi) - d_i): each lam_i follows its own rule from its own
    J_c_i and d_i. ``make`` builds one multiplier (called m times)."""

    def __init__(self, make: Any, m: int) -> None:
        self.items = [make() for _ in range(m)]

    @property
    def values(self) -> list[float]:
        return [item.value for item in self.items]

    def update(self, ep_costs: Any, cost_limits: Any) -> list[float]:
        """One step of each multiplier; returns the m new values."""
        ep_costs, cost_limits = list(ep_costs), list(cost_limits)
        if not len(ep_costs) == len(cost_limits) == len(self.items):
            raise BadInputError(f"need {len(self.items)} costs and limits, got {len(ep_costs)} and {len(cost_limits)}")
        return [item.update(j, d) for item, j, d in zip(self.items, ep_costs, cost_limits, strict=True)]

    def state_dict(self) -> dict[str, Any]:
        """One multiplier's own state when m = 1 (what older runs saved); the list of states otherwise."""
        if len(self.items) == 1:
            return self.items[0].state_dict()
        return {"kind": "vector", "items": [item.state_dict() for item in self.items]}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        states = d["items"] if d.get("kind") == "vector" else [d]
        if len(states) != len(self.items):
            raise BadInputError(f"the checkpoint holds {len(states)} multipliers; this run has {len(self.items)}")
        for item, state in zip(self.items, states, strict=True):
            item.load_state_dict(state)
