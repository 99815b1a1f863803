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
    """v -> (F + damping I) v, F the Hessian of the mean KL to pi_k at theta_k.

    ``obs`` ``[N, obs_dim]`` and ``old_params`` ``[N, k]`` are the states and the collecting policy's
    parameters; pass a subset of the batch's rows to estimate F on a subsample (cheaper, noisier). Averaged
    over ranks, so every rank gets the same product. Two ways, the same F:

    - a Gaussian actor (``GaussianActor``: an MLP of Linear layers and tanh / relu / elu for the mean, a
      state-independent log-std) whose parameters are still theta_k (they reproduce ``old_params``): the
      Gauss-Newton form, exact there because the KL's gradient in the distribution's parameters vanishes,
      F = J' M J / N with J the Jacobian of the mean in theta and M = diag(1 / sigma^2) per state, plus 2 I on
      the log-std (the KL's curvature in log sigma). Each product is a tangent pass forward through the MLP
      (J v) and one backward pass (J' u), written by hand on activations kept from one forward
      (``GaussNewtonGaussian``), about 5x cheaper than double backpropagation;
    - otherwise (a categorical actor, other modules, parameters away from theta_k), double backpropagation of
      the mean KL (Pearlmutter's trick): the KL's gradient is built once with its graph, each product is one
      backward pass through it. ``method`` says which ("gauss_newton" or "double_backprop");
      ``double_backprop=True`` asks for the second whatever the actor (the reference the tests compare with).
    """

    def __init__(self, actor: Actor, obs: torch.Tensor, old_params: torch.Tensor, damping: float,
                 double_backprop: bool = False) -> None:
        if not damping >= 0:
            raise BadInputError(f"damping must be >= 0, got {damping!r}")
        self.params = trainable(actor)
        self.damping = float(damping)
        self.weight = float(obs.shape[0])
        self.n = sum(p.numel() for p in self.params)
        self.dtype = self.params[0].dtype
        self._fast = None if double_backprop else GaussNewtonGaussian.build(actor, obs, old_params, self.params)
        self.method = "gauss_newton" if self._fast is not None else "double_backprop"
        self._kl_grad = None if self._fast is not None else \
            flat_grad(kl_to_old(actor, obs, old_params), self.params, create_graph=True)
        self.calls = 0

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        """(F + damping I) v for ``v`` ``[n]`` (the parameters' dtype)."""
        if v.shape != (self.n,):
            raise BadInputError(f"v must have shape ({self.n},), got {tuple(v.shape)}")
        v = v.to(self.dtype)
        if self._fast is not None:
            fv = self._fast(v)
        else:
            assert self._kl_grad is not None
            fv = flat_grad(self._kl_grad @ v, self.params, retain_graph=True)
        self.calls += 1
        return distributed.weighted_mean(fv, self.weight) + self.damping * v

    def numpy(self, v: np.ndarray) -> np.ndarray:
        """The same product on float64 numpy vectors (the form cmdp.solvers takes)."""
        return self(torch.as_tensor(v, dtype=self.dtype)).detach().to(torch.float64).numpy()


_DERIVATIVES = {nn.Tanh: "tanh", nn.ReLU: "relu", nn.ELU: "elu"}


class GaussNewtonGaussian:
    """F v = J' M J v / N for a ``GaussianActor`` at theta_k (see ``FisherVectorProduct``), by hand.

    One forward at construction keeps each Linear layer's input ``x_i [N, in_i]`` and each activation's
    derivative ``d_i [N, out_i]``; a product is then, per layer, two matmuls forward (the tangent
    ``dz = x dW' + db + t W'``, ``t = d * dz``) and two backward (``gW = delta' x``, ``delta = (delta W) * d``),
    with ``M = 1 / sigma_k^2`` per state and action dimension in between. The log-std block is ``2 v``.
    Shapes: v and the result ``[n]`` in ``trainable(actor)`` order.
    """

    def __init__(self, linears: list[nn.Linear], kinds: list[str], slices: list[tuple[int, int]],
                 log_std_slice: tuple[int, int] | None, obs: torch.Tensor, inv_var: torch.Tensor,
                 n: int) -> None:
        self.linears, self.slices, self.log_std_slice, self.n = linears, slices, log_std_slice, n
        self.weights = [lin.weight.detach() for lin in linears]
        self.inputs: list[torch.Tensor] = []
        self.derivs: list[torch.Tensor] = []
        x = obs.detach().to(self.weights[0].dtype)
        with torch.no_grad():
            for i, lin in enumerate(linears):
                self.inputs.append(x)
                z = torch.addmm(lin.bias.detach(), x, self.weights[i].T)
                if i == len(linears) - 1:
                    self.mean = z
                    break
                x, d = _activation_and_derivative(kinds[i], z)
                self.derivs.append(d)
        self.scale = inv_var / obs.shape[0]  # M / N, [N, act_dim]

    @classmethod
    def build(cls, actor: Actor, obs: torch.Tensor, old_params: torch.Tensor,
              params: list[nn.Parameter]) -> GaussNewtonGaussian | None:
        """The fast product for ``actor`` if it applies (see ``FisherVectorProduct``), else None."""
        from cmdp.policies.networks import GaussianActor

        if type(actor) is not GaussianActor or set(dict(actor.named_parameters())) - {"log_std"} != {
                name for name, _ in actor.net.named_parameters(prefix="net")}:
            return None
        layers = list(actor.net)
        linears = [m for m in layers if isinstance(m, nn.Linear)]
        kinds = [_DERIVATIVES.get(type(m), "") for m in layers if not isinstance(m, nn.Linear)]
        plain = all(isinstance(m, nn.Linear) == (i % 2 == 0) for i, m in enumerate(layers))
        if not linears or not plain or "" in kinds or len(kinds) != len(linears) - 1 or obs.dim() != 2:
            return None
        if isinstance(actor.net[-1], nn.ELU) or any(type(m) is nn.ELU and m.alpha != 1.0 for m in layers):
            return None
        offsets, offset = {}, 0
        for p in params:
            offsets[id(p)] = (offset, offset + p.numel())
            offset += p.numel()
        wanted = [lin.weight for lin in linears] + [lin.bias for lin in linears]
        if any(id(p) not in offsets for p in wanted):
            return None
        slices = [offsets[id(t)] for lin in linears for t in (lin.weight, lin.bias)]
        log_std_slice = offsets.get(id(actor.log_std))
        act = actor.act_dim
        old = old_params.detach()
        old_mean, old_log_std = old[:, :act], old[:, act:]
        fast = cls(linears, kinds, slices, log_std_slice, obs, torch.exp(-2.0 * old_log_std.to(torch.float64))
                   .to(linears[0].weight.dtype), offset)
        # Exact only at theta_k: the current parameters must reproduce the stored ones.
        tol = 1e-5 if fast.mean.dtype == torch.float32 else 1e-10
        same_std = torch.allclose(old_log_std, actor.log_std.detach().expand_as(old_log_std), rtol=0, atol=tol)
        same_mean = torch.allclose(old_mean.to(fast.mean.dtype), fast.mean, rtol=tol, atol=tol)
        return fast if same_std and same_mean else None

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        out = torch.zeros(self.n, dtype=v.dtype)
        last = len(self.linears) - 1
        t: torch.Tensor | None = None
        for i, w in enumerate(self.weights):  # the tangent J v of the mean
            (ws, we), (bs, be) = self.slices[2 * i], self.slices[2 * i + 1]
            dz = torch.addmm(v[bs:be], self.inputs[i], v[ws:we].view_as(w).T)
            if t is not None:
                dz.addmm_(t, w.T)
            t = dz if i == last else self.derivs[i] * dz
        assert t is not None
        delta = t * self.scale  # M J v / N
        for i in range(last, -1, -1):  # J' delta
            (ws, we), (bs, be) = self.slices[2 * i], self.slices[2 * i + 1]
            out[ws:we] = (delta.T @ self.inputs[i]).reshape(-1)
            out[bs:be] = delta.sum(0)
            if i:
                delta = (delta @ self.weights[i]) * self.derivs[i - 1]
        if self.log_std_slice is not None:
            ls, le = self.log_std_slice
            out[ls:le] = 2.0 * v[ls:le]
        return out


def _activation_and_derivative(kind: str, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(a(z), a'(z)) for tanh, relu, elu (alpha 1), as torch's modules compute a."""
    if kind == "tanh":
        y = torch.tanh(z)
        return y, 1.0 - y * y
    if kind == "relu":
        return torch.relu(z), (z > 0).to(z.dtype)
    y = nn.functional.elu(z)
    return y, torch.where(z > 0, torch.ones_like(z), y + 1.0)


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
