"""The Fisher information of the policy: as a matrix-free product (any network) and as a matrix (small ones).

H = d^2/dtheta^2 KL(pi_k || pi_theta) at theta = theta_k, with the KL summed over action dimensions and
averaged over states: the Fisher information of the policy averaged over the batch's states. Both forms add
``damping * I``, which keeps H positive definite (and CG well conditioned) when the Fisher is singular.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np
import torch
from torch import nn
from torch.distributions import Distribution

from cmdp import distributed
from cmdp.errors import BadInputError
from cmdp.policies import Actor, mean_kl
from cmdp.surrogates.flat import flat_grad, trainable
from cmdp.surrogates.objectives import kl_to_old


class FisherVectorProduct:
    """v -> (F + damping I) v by double backpropagation of the mean KL (Pearlmutter's trick).

    ``obs`` ``[N, obs_dim]`` and ``old_params`` ``[N, k]`` are the states and the collecting policy's
    parameters; pass a subset of the batch's rows to estimate F on a subsample (cheaper, noisier). The
    gradient of the KL is built once (it is zero at theta_k but its graph is what the products need); each
    call then costs one backward pass. Averaged over ranks, so every rank gets the same product.
    """

    def __init__(self, actor: Actor, obs: torch.Tensor, old_params: torch.Tensor, damping: float) -> None:
        if not damping >= 0:
            raise BadInputError(f"damping must be >= 0, got {damping!r}")
        self.params = trainable(actor)
        self.damping = float(damping)
        self.weight = float(obs.shape[0])
        self.n = sum(p.numel() for p in self.params)
        self.dtype = self.params[0].dtype
        self._kl_grad = flat_grad(kl_to_old(actor, obs, old_params), self.params, create_graph=True)
        self.calls = 0

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        """(F + damping I) v for ``v`` ``[n]`` (the parameters' dtype)."""
        if v.shape != (self.n,):
            raise BadInputError(f"v must have shape ({self.n},), got {tuple(v.shape)}")
        v = v.to(self.dtype)
        fv = flat_grad(self._kl_grad @ v, self.params, retain_graph=True)
        self.calls += 1
        return distributed.weighted_mean(fv, self.weight) + self.damping * v

    def numpy(self, v: np.ndarray) -> np.ndarray:
        """The same product on float64 numpy vectors (the form cmdp.solvers takes)."""
        return self(torch.as_tensor(v, dtype=self.dtype)).detach().to(torch.float64).numpy()


@contextlib.contextmanager
def _no_distribution_validation() -> Iterator[None]:
    # torch.func's forward-mode batching cannot run the data-dependent argument checks of Distribution.
    previous = Distribution._validate_args
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(previous)


class _DistParams(nn.Module):
    """Exposes ``actor.dist_params`` as ``forward`` so torch.func.functional_call can evaluate it."""

    def __init__(self, actor: Actor) -> None:
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor.dist_params(obs)


def explicit_fisher(actor: Actor, obs: torch.Tensor, old_params: torch.Tensor,
                    damping: float = 0.0) -> torch.Tensor:
    """The dense matrix ``[n, n]`` (F + damping I): the Hessian of the mean KL in the flat actor parameters,
    by torch.func (forward-over-reverse). Memory grows as N n^2: meant for small networks (n up to a few
    thousand) so the dense problem can be built and the matrix-free product checked."""
    wrapper = _DistParams(actor)
    names = [name for name, p in wrapper.named_parameters() if p.requires_grad]
    params = [p for p in wrapper.parameters() if p.requires_grad]
    shapes = [p.shape for p in params]
    sizes = [p.numel() for p in params]
    frozen = {name: p.detach() for name, p in wrapper.named_parameters() if not p.requires_grad}
    old = old_params.detach()

    def kl_of(flat: torch.Tensor) -> torch.Tensor:
        pieces = {name: t.reshape(s) for name, t, s in zip(names, flat.split(sizes), shapes, strict=True)}
        new_params = torch.func.functional_call(wrapper, {**pieces, **frozen}, (obs,))
        return mean_kl(actor.distribution_from_params(old), actor.distribution_from_params(new_params))

    flat0 = torch.cat([p.detach().reshape(-1) for p in params])
    with _no_distribution_validation():
        fisher = torch.func.hessian(kl_of)(flat0)
    fisher = 0.5 * (fisher + fisher.T)  # exact symmetry (forward-over-reverse rounds each side differently)
    return fisher + damping * torch.eye(flat0.numel(), dtype=fisher.dtype)
