"""The rollout's per-step policy in numpy: the actor's mean and the critics' values for a few rows.

Sampling calls the policy once per vector-env step on ``E`` (often 2) rows, where torch's per-operation
overhead and the ``Distribution`` objects cost more than the arithmetic. ``NumpyPolicy`` copies the weights of
a Gaussian actor and its critics into numpy once per epoch (``refresh``, in ``FlatStack``'s layout: one
matmul for every network's first layer, one batched matmul per later layer) and takes the Gaussian noise for
the whole epoch as an argument, drawn up front by the caller (``begin_epoch``). ``step`` returns the action
``a = mu + sigma * noise``, the mean and the critics' values; ``log pi(a|s)`` (summed over action dimensions)
follows for the whole epoch at once from ``log_prob`` (what ``ActorCritic.step`` returns, in two calls).
Only Gaussian actors with activations numpy has (tanh, relu, elu) take this path.
"""

from __future__ import annotations

import math

import numpy as np

from cmdp.errors import BadInputError
from cmdp.policies.flatstack import FlatStack
from cmdp.policies.networks import ActorCritic, GaussianActor
from cmdp.policies.stacked import critic_values

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class NumpyPolicy:
    """Numpy copy of ``agent``'s actor mean and critics (the reward critic, then the cost critic)."""

    def __init__(self, agent: ActorCritic) -> None:
        if not self.supports(agent):
            raise BadInputError("NumpyPolicy needs a GaussianActor and critics FlatStack can stack")
        self.agent = agent
        actor = agent.actor
        assert isinstance(actor, GaussianActor)  # supports() checked it
        self.actor = actor
        self.stack = FlatStack([actor.net, agent.reward_critic.net, agent.cost_critic.net])
        self.act_dim = actor.act_dim
        self.m = getattr(agent.cost_critic, "outputs", 1)  # value heads of the cost critic (constraints)
        self._plans: dict[int, tuple] = {}
        self.refresh()

    @staticmethod
    def supports(agent: ActorCritic) -> bool:
        return isinstance(agent.actor, GaussianActor) and \
            FlatStack.supports([agent.actor.net, agent.reward_critic.net, agent.cost_critic.net])

    def refresh(self) -> None:
        """Copy the agent's current weights (call once per epoch, before sampling)."""
        self.stack.pack()
        self.w = [w.detach().numpy().copy() for w in self.stack.w]
        self.b = [b.detach().numpy().copy() for b in self.stack.b]
        self._plans = {}  # step_into's forward plans hold the weights of the epoch
        log_std = self.actor.log_std.detach().numpy().astype(np.float32)
        self.std = np.exp(log_std)
        self.logp_const = np.float32(log_std.sum() + self.act_dim * _HALF_LOG_2PI)

    def _act(self, z: np.ndarray) -> np.ndarray:
        kind = self.stack.activation
        if kind == "tanh":
            return np.tanh(z, out=z)
        if kind == "relu":
            return np.maximum(z, 0.0, out=z)
        return np.where(z > 0, z, np.expm1(np.minimum(z, 0.0)))

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """``obs [E, in] float32 -> [K, E, out]``, as ``FlatStack.forward``."""
        K, depth, E = self.stack.K, len(self.w), obs.shape[0]
        if depth == 1:
            return obs @ self.w[0] + self.b[0]
        h = self._act(obs @ self.w[0] + self.b[0]).reshape(E, K, -1).transpose(1, 0, 2)
        for layer in range(1, depth):
            h = h @ self.w[layer] + self.b[layer]
            if layer < depth - 1:
                h = self._act(h)
        return h

    def _plan(self, E: int) -> tuple | None:
        """The pre-allocated forward for ``E`` rows, made once per ``E`` and epoch (``refresh`` drops them):
        ``([(input view or None for obs, W, b, output buffer) per layer], mean view, value view, cost value
        view)`` over float32 buffers ``[E, K*H1]``, then ``[K, E, H]`` per later layer; None where ``step_into``
        takes the plain ``forward`` (one layer, elu, weights other than float32)."""
        plan = self._plans.get(E)
        if plan is None and len(self.w) > 1 and self.stack.activation in ("tanh", "relu") and \
                all(w.dtype == np.float32 for w in self.w + self.b):
            K = self.stack.K
            outs = [np.empty((E, self.w[0].shape[1]), np.float32)]
            outs += [np.empty((K, E, w.shape[2]), np.float32) for w in self.w[1:]]
            ins = [None, outs[0].reshape(E, K, -1).transpose(1, 0, 2), *outs[1:-1]]
            last = outs[-1]
            plan = self._plans[E] = (list(zip(ins, self.w, self.b, outs, strict=True)), last[0, :, : self.act_dim],
                                     last[1, :, 0], last[2, :, : self.m])
        return plan

    def _forward_into(self, obs: np.ndarray, layers: list) -> None:
        """``forward(obs)`` written into the buffers of ``layers`` (``_plan``): the same matmuls, adds and
        activations in the same order into pre-allocated outputs (the same bits; tests/core/)."""
        relu, last = self.stack.activation == "relu", len(layers) - 1
        for i, (src, w, b, h) in enumerate(layers):
            np.matmul(obs if src is None else src, w, h)  # positional outputs: less argument handling
            np.add(h, b, h)
            if i < last:
                np.maximum(h, 0.0, out=h) if relu else np.tanh(h, h)

    def begin_epoch(self, noise: np.ndarray) -> None:
        """Take the epoch's standard-normal noise ``[T, E, A]``: ``sigma * noise`` is formed for all steps at
        once (elementwise, the same numbers as step by step)."""
        self.scaled_noise = self.std * noise

    def step(self, obs: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(action ``mu + sigma noise[t]`` [E, A], mean mu [E, A], value [E], cost value [E] or [E, m]) of step
        ``t`` of the epoch (``begin_epoch``); the log-probs follow for the whole epoch from ``log_prob``."""
        out = self.forward(obs)
        mean = out[0, :, : self.act_dim]
        return mean + self.scaled_noise[t], mean, *critic_values(out, self.m)

    def step_into(self, obs: np.ndarray, t: int, act: np.ndarray, mean: np.ndarray, val: np.ndarray,
                  val_c: np.ndarray) -> None:
        """``step(obs, t)`` written into the given arrays (the rollout's epoch buffers at step ``t``): ``act``,
        ``mean`` ``[E, A]`` float32, ``val`` ``[E]``, ``val_c`` ``[E, m]``; bit for bit ``step``'s numbers. A
        float32 ``obs`` goes through pre-allocated layer buffers (``_plan``); anything else through
        ``forward``."""
        plan = self._plan(obs.shape[0]) if obs.dtype == np.float32 else None
        if plan is None:
            out = self.forward(obs)
            mu, v, vc = out[0, :, : self.act_dim], out[1, :, 0], out[2, :, : self.m]
        else:
            layers, mu, v, vc = plan
            self._forward_into(obs, layers)
        np.add(mu, self.scaled_noise[t], act)
        mean[...] = mu
        val[...] = v
        val_c[...] = vc

    def log_prob(self, act: np.ndarray, mean: np.ndarray) -> np.ndarray:
        """``log pi(a|s)`` summed over the action dimensions, ``[...]`` for ``act``, ``mean [..., A]`` float32
        (row by row the numbers of one call per step: every operation is elementwise or per row)."""
        z = (act - mean) / self.std
        return (-0.5 * np.einsum("...j,...j->...", z, z) - self.logp_const).astype(np.float32)
