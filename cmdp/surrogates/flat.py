"""The actor's parameters as one flat vector: read, write, and gradients of a scalar.

Every second-order quantity (g, b, the Fisher, a step x) lives in R^n, n = the number of actor parameters
in ``actor.parameters()`` order; these helpers are the only place that order is spelled out.
"""

from __future__ import annotations

import torch
from torch import nn

from cmdp.errors import BadInputError


def trainable(module: nn.Module) -> list[nn.Parameter]:
    """The parameters of ``module`` that require gradients, in ``parameters()`` order."""
    return [p for p in module.parameters() if p.requires_grad]


def get_flat(params: list[nn.Parameter]) -> torch.Tensor:
    """A detached copy of ``params`` concatenated into one vector ``[n]`` (their dtype and device)."""
    return torch.nn.utils.parameters_to_vector(params).detach().clone()


def set_flat(params: list[nn.Parameter], flat: torch.Tensor) -> None:
    """Overwrite ``params`` in place with the entries of ``flat`` ``[n]``."""
    n = sum(p.numel() for p in params)
    if flat.shape != (n,):
        raise BadInputError(f"flat parameter vector must have shape ({n},), got {tuple(flat.shape)}")
    with torch.no_grad():
        torch.nn.utils.vector_to_parameters(flat.to(params[0].dtype), params)


def flat_grad(output: torch.Tensor, params: list[nn.Parameter], create_graph: bool = False,
              retain_graph: bool | None = None) -> torch.Tensor:
    """d output / d params as one vector ``[n]``; parameters ``output`` does not depend on get zeros."""
    grads = torch.autograd.grad(output, params, create_graph=create_graph, retain_graph=retain_graph,
                                allow_unused=True)
    return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1)
                      for g, p in zip(grads, params, strict=True)])
