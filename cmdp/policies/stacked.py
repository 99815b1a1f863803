"""Several MLPs of the same hidden shape evaluated as one batched MLP.

The actor and both critics read the same observations through [64, 64] layers. Stacking their weights as
``[K, in, out]`` runs one ``baddbmm`` per layer for all three instead of three small matmuls, which on a CPU,
where a minibatch of 64 costs far less than the launch of its kernels, cuts the time of a first-order
minibatch step by about a sixth (1.42 -> 1.20 ms in a one-off profile on this machine; no committed
benchmark isolates it). The stacked tensors are the optimiser's
parameters during an update; ``pack`` copies the modules in and ``unpack`` copies the result back, so every
other part of the library sees ordinary modules.

A stacked forward's output ``out [K, B, max_out]`` (of ``StackedMLP``, ``FlatStack`` or ``NumpyPolicy``) holds the
actor in row 0, the reward critic in row 1 and the cost critic in row 2 (or, in the flat engine, one row per
cost critic); :func:`actor_distribution` and :func:`critic_values` read it, the one place that does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, TypeVar

import numpy as np
import torch
from torch import nn
from torch.distributions import Distribution

from cmdp.errors import BadInputError

if TYPE_CHECKING:
    from cmdp.policies.networks import Actor

Array = TypeVar("Array", torch.Tensor, np.ndarray)


def actor_distribution(actor: Actor, out: torch.Tensor, width: int) -> Distribution:
    """The actor's distribution for a stacked output ``out [K, B, max_out]``: row 0's first ``width`` columns
    (the actor MLP's own output) through ``actor.distribution_from_output``."""
    return actor.distribution_from_output(out[0, :, :width])


def critic_values(out: Array, m: int) -> tuple[Array, Array]:
    """(value ``[B]``, cost value ``[B]`` (``m == 1``) or ``[B, m]``) of a stacked output ``out [3, B, max_out]``
    (torch or numpy): rows 1 and 2, the reward critic and the cost critic with ``m`` value heads."""
    return out[1, :, 0], out[2, :, 0] if m == 1 else out[2, :, :m]


class StackedMLP:
    """``K`` MLPs (``nn.Sequential`` of Linear and one activation type) with equal hidden sizes and inputs.

    Output layers may differ in width; they are zero-padded to the widest, and ``forward`` returns
    ``[K, B, max_out]`` (network k's output is ``out[k, :, :out_dims[k]]``).
    """

    def __init__(self, nets: list[nn.Sequential]) -> None:
        self.layers = [[m for m in net if isinstance(m, nn.Linear)] for net in nets]
        activations = {type(m) for net in nets for m in net if not isinstance(m, nn.Linear)}
        shapes = {tuple((lin.in_features, lin.out_features) for lin in layers[:-1]) for layers in self.layers}
        inputs = {layers[-1].in_features for layers in self.layers}
        if len(activations) > 1 or len(shapes) != 1 or len(inputs) != 1:
            raise BadInputError("StackedMLP needs networks with the same hidden sizes and activation")
        self.activation = activations.pop()() if activations else nn.Identity()
        self.out_dims = [layers[-1].out_features for layers in self.layers]
        width = max(self.out_dims)
        k = len(nets)
        self.weights: list[torch.Tensor] = []
        self.biases: list[torch.Tensor] = []
        for depth, lin in enumerate(self.layers[0]):
            out = width if depth == len(self.layers[0]) - 1 else lin.out_features
            self.weights.append(torch.zeros(k, lin.in_features, out, requires_grad=True))
            self.biases.append(torch.zeros(k, 1, out, requires_grad=True))
        self.pack()

    def parameters(self) -> list[torch.Tensor]:
        return self.weights + self.biases

    @torch.no_grad()
    def pack(self) -> None:
        """Copy the modules' current weights into the stacked tensors."""
        for k, layers in enumerate(self.layers):
            for w, b, lin in zip(self.weights, self.biases, layers, strict=True):
                w[k, :, : lin.out_features] = lin.weight.T
                b[k, 0, : lin.out_features] = lin.bias

    @torch.no_grad()
    def unpack(self) -> None:
        """Copy the stacked tensors back into the modules."""
        for k, layers in enumerate(self.layers):
            for w, b, lin in zip(self.weights, self.biases, layers, strict=True):
                lin.weight.copy_(w[k, :, : lin.out_features].T)
                lin.bias.copy_(b[k, 0, : lin.out_features])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [B, in] -> [K, B, max_out]``."""
        h = x.expand(len(self.layers), *x.shape)
        last = len(self.weights) - 1
        for depth, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w)
            if depth < last:
                h = self.activation(h)
        return h

    def grad_norms(self) -> torch.Tensor:
        """Per-network gradient norms ``[K]`` (squared sums; take the root)."""
        return torch.stack([p.grad.pow(2).flatten(1).sum(1) for p in self.parameters() if p.grad is not None]).sum(0)
