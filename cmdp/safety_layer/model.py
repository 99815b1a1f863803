"""The per-constraint one-step model of the safety layer (Dalal et al. 2018, section 4):

    c_i(s') ~ c_i(s) + g_i(s; w_i)' a,        i = 1..M,

g_i a small MLP of the observation, one per constraint (computed side by side as a stack of M independent
MLPs: weights [M, d_in, d_out], so one forward gives every g_i). It is fitted on single-step transitions
(s, a, c(s), c(s')) by least squares on c(s') - c(s) - g_i(s)'a (:mod:`cmdp.safety_layer.pretrain`).

At every env step the wrapper evaluates it in numpy (:meth:`ConstraintModel.numpy_forward`): no torch call
on the stepping path, the same numbers as the torch forward to float rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from cmdp.errors import BadInputError

ACTIVATIONS: dict[str, tuple[Callable[[torch.Tensor], torch.Tensor], Callable[[np.ndarray], np.ndarray]]] = {
    "tanh": (torch.tanh, np.tanh), "relu": (torch.relu, lambda v: np.maximum(v, 0.0))}


class ConstraintModel(nn.Module):
    """M independent MLPs obs [B, obs_dim] -> G [B, M, k] (row i is g_i(s)'), with fixed input normalisation
    (the mean and std of the pre-training observations)."""

    obs_mean: torch.Tensor  # buffers [obs_dim]
    obs_std: torch.Tensor

    def __init__(self, obs_dim: int, act_dim: int, n_constraints: int, hidden: tuple[int, ...] = (32, 32),
                 activation: str = "tanh") -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise BadInputError(f"unknown activation {activation!r}; valid: {sorted(ACTIVATIONS)}")
        self.obs_dim, self.act_dim, self.n_constraints = obs_dim, act_dim, n_constraints
        self.hidden, self.activation = tuple(hidden), activation
        sizes = [obs_dim, *hidden, act_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for d_in, d_out in zip(sizes[:-1], sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(d_in)  # torch.nn.Linear's default initialisation, per constraint
            self.weights.append(nn.Parameter(torch.empty(n_constraints, d_in, d_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(n_constraints, 1, d_out).uniform_(-bound, bound)))
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self._numpy: list[tuple[np.ndarray, np.ndarray]] | None = None

    def set_normalisation(self, obs: torch.Tensor) -> None:
        self.obs_mean.copy_(obs.mean(0))
        self.obs_std.copy_(obs.std(0).clamp_min(1e-6))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """G [B, M, k] for observations [B, obs_dim]."""
        act = ACTIVATIONS[self.activation][0]
        x = ((obs - self.obs_mean) / self.obs_std).unsqueeze(0).expand(self.n_constraints, -1, -1)
        for j, (W, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, W)
            if j < len(self.weights) - 1:
                x = act(x)
        return x.transpose(0, 1)

    def predict(self, obs: torch.Tensor, c: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """c(s') predicted [B, M] from obs [B, obs_dim], c(s) [B, M] and actions [B, k]."""
        return c + torch.einsum("bmk,bk->bm", self(obs), act)

    def refresh_numpy(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Copy the weights to float64 numpy for :meth:`numpy_forward` (call after training or loading); returns
        the (W, b) per layer."""
        self._numpy = [(W.detach().double().numpy().copy(), b.detach().double().numpy().copy())
                       for W, b in zip(self.weights, self.biases, strict=True)]
        self._np_mean = self.obs_mean.double().numpy().copy()
        self._np_std = self.obs_std.double().numpy().copy()
        return self._numpy

    def numpy_forward(self, obs: np.ndarray) -> np.ndarray:
        """G [B, M, k] for obs [B, obs_dim] in numpy float64 (the wrapper's per-step path)."""
        layers = self._numpy if self._numpy is not None else self.refresh_numpy()
        act = ACTIVATIONS[self.activation][1]
        x = (np.asarray(obs, dtype=np.float64) - self._np_mean) / self._np_std
        x = np.broadcast_to(x, (self.n_constraints, *x.shape))
        for j, (W, b) in enumerate(layers):
            x = x @ W + b
            if j < len(layers) - 1:
                x = act(x)
        return x.transpose(1, 0, 2)

    def spec(self) -> dict[str, object]:
        """What rebuilds the module before its state_dict is loaded."""
        return {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "n_constraints": self.n_constraints,
                "hidden": list(self.hidden), "activation": self.activation}
