"""A diagonal Gaussian with a state-independent log-std, in as few tensor operations as it takes.

``Independent(Normal(mean, log_std.exp()), 1)`` spends most of a 64-sample minibatch's loss head in the
distribution machinery (broadcasting the log-std to every state, validating shapes, ``Normal.log_prob``'s
general formula). ``DiagGaussian`` is the same distribution written directly: ``log_prob`` is
``-0.5 sum_i ((a_i - mu_i) e^{-s_i})^2 - sum_i s_i - (k / 2) log 2 pi`` with ``s`` the log-std ``[k]``. It is a
``torch.distributions.Distribution`` (batch shape ``[N]``, event shape ``[k]``), with ``kl_divergence``
registered against itself and against ``Independent(Normal)`` (the form ``Actor.distribution_from_params``
builds for stored old policies), so an algorithm's loss written for one works with the other.
"""

from __future__ import annotations

import math

import torch
from torch.distributions import Distribution, Independent, Normal, kl_divergence, register_kl

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class DiagGaussian(Distribution):
    """N(mean, diag(exp(log_std))^2): ``mean [N, k]``, ``log_std [k]`` (shared by every state) or ``[N, k]``."""

    arg_constraints: dict = {}
    has_rsample = True

    def __init__(self, mean: torch.Tensor, log_std: torch.Tensor) -> None:
        self.loc, self.log_std = mean, log_std
        super().__init__(mean.shape[:-1], mean.shape[-1:], validate_args=False)

    @property
    def mean(self) -> torch.Tensor:
        return self.loc

    @property
    def stddev(self) -> torch.Tensor:
        return self.log_std.exp().expand_as(self.loc)

    @property
    def variance(self) -> torch.Tensor:
        return self.stddev.pow(2)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """Summed over the action dimensions: ``[N]``."""
        z = (value - self.loc) * torch.exp(-self.log_std)
        return -0.5 * z.square().sum(-1) - (self.log_std.sum(-1) + self.loc.shape[-1] * _HALF_LOG_2PI)

    def entropy(self) -> torch.Tensor:
        """``[N]``: sum_i s_i + (k / 2)(1 + log 2 pi)."""
        per_state = self.log_std.sum(-1) + self.loc.shape[-1] * (0.5 + _HALF_LOG_2PI)
        return per_state.expand(self.batch_shape)

    def rsample(self, sample_shape: torch.Size | list[int] | tuple[int, ...] = torch.Size()) -> torch.Tensor:  # noqa: B008
        shape = self._extended_shape(torch.Size(sample_shape))
        return self.loc + torch.randn(shape, dtype=self.loc.dtype) * self.log_std.exp()

    def as_independent(self) -> Independent:
        return Independent(Normal(self.loc, self.stddev, validate_args=False), 1, validate_args=False)


def _kl(mu_p: torch.Tensor, s_p: torch.Tensor, mu_q: torch.Tensor, s_q: torch.Tensor) -> torch.Tensor:
    """KL(N(mu_p, e^{2 s_p}) || N(mu_q, e^{2 s_q})) summed over the last dimension: ``[N]``."""
    var_ratio = torch.exp(2.0 * (s_p - s_q))
    t = ((mu_p - mu_q) * torch.exp(-s_q)).square()
    return (0.5 * (var_ratio + t - 1.0) - (s_p - s_q)).sum(-1)


def _normal_parts(d: Independent) -> tuple[torch.Tensor, torch.Tensor]:
    base = d.base_dist
    if not isinstance(base, Normal) or d.reinterpreted_batch_ndims != 1:
        raise NotImplementedError("KL of DiagGaussian needs Independent(Normal, 1)")
    return base.loc, base.scale.log()


@register_kl(DiagGaussian, DiagGaussian)
def _kl_diag_diag(p: DiagGaussian, q: DiagGaussian) -> torch.Tensor:
    return _kl(p.loc, p.log_std, q.loc, q.log_std)


@register_kl(DiagGaussian, Independent)
def _kl_diag_independent(p: DiagGaussian, q: Independent) -> torch.Tensor:
    mu_q, s_q = _normal_parts(q)
    return _kl(p.loc, p.log_std, mu_q, s_q)


@register_kl(Independent, DiagGaussian)
def _kl_independent_diag(p: Independent, q: DiagGaussian) -> torch.Tensor:
    if not isinstance(p.base_dist, Normal):
        return kl_divergence(p, q.as_independent())
    mu_p, s_p = _normal_parts(p)
    return _kl(mu_p, s_p, q.loc, q.log_std)


def clipped_surrogate_head(mean: torch.Tensor, log_std: torch.Tensor, act: torch.Tensor, old_logp: torch.Tensor,
                           adv: torch.Tensor, clip: float, entropy_coef: float = 0.0,
                           out_mean: torch.Tensor | None = None,
                           out_log_std: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """PPO's clipped loss of ``DiagGaussian(mean, log_std)`` and its gradient, derived by hand (no autograd, no
    Distribution object): the fast loss head of the flat engine (``cmdp/algorithms/flat_engine.py``).

    ``mean [B, k]``, ``log_std [k]``, ``act [B, k]``, ``old_logp [B]`` (the collecting policy's log-probs),
    ``adv [B]``. With ``z = (a - mu) e^{-s}``, ``log p = -|z|^2 / 2 - sum s - (k / 2) log 2 pi`` and
    ``r = exp(log p - old_logp)``, the loss is

        L = -mean_i min(r_i A_i, clip(r_i, 1 - e, 1 + e) A_i) - entropy_coef * (sum s + (k / 2)(1 + log 2 pi))

    (the entropy bonus: the entropy is the same for every state). Returns ``(L [], dL/d mean [B, k],
    dL/d log_std [k])``, the two gradients written into ``out_mean`` / ``out_log_std`` where given. With
    ``g_i = dL/d log p_i``: ``dL/d mu_i = g_i z_i e^{-s}`` and ``dL/d s = sum_i g_i (z_i^2 - 1) - entropy_coef``.

    ``g_i = -c_i r_i A_i / B`` where ``c_i`` is the subgradient autograd takes of the min and the clamp
    (``torch.min`` of two equal values sends half the gradient to each; ``clamp`` passes the gradient where
    ``1 - e <= r <= 1 + e``, the bounds included): 1 where the unclipped term is the strictly smaller one or ``r``
    lies in the clip range (both terms are then the same number), 0 where the clipped term is strictly smaller,
    1/2 where the two are equal with ``r`` outside the range (``A = 0``, or ``r A`` and ``clip(r) A`` rounding
    to the same float). That is ``c = (1 + sign(v - u) + [r = clip(r)]) / 2`` with ``u = r A``,
    ``v = clip(r) A``, so the gradient equals autograd's through ``clipped_surrogate_loss`` sample by sample.
    The ratio is rounded as ``DiagGaussian.log_prob`` and ``clipped_surrogate_loss`` round it, so a sample
    lands on the same side of a bound in both.
    """
    k, n = mean.shape[-1], mean.shape[0]
    s_sum = log_std.sum()
    inv_std = log_std.neg().exp_()                        # e^{-s}                      [k]
    z = (act - mean).mul_(inv_std)                        # (a - mu) e^{-s}             [B, k]
    zz = z * z
    # log r = (-|z|^2 / 2 - (sum s + (k / 2) log 2 pi)) - old_logp
    ratio = zz.sum(-1).mul_(-0.5).sub_(s_sum + k * _HALF_LOG_2PI).sub_(old_logp).exp_()   # [B]
    clipped = ratio.clamp(1.0 - clip, 1.0 + clip)
    inside = ratio == clipped                             # 1 - e <= r <= 1 + e
    u, v = ratio.mul_(adv), clipped.mul_(adv)             # r A, clip(r) A
    loss = torch.minimum(u, v).mean().neg_()
    g = v.sub_(u).sign_().add_(inside).add_(1.0).mul_(u).mul_(-0.5 / n)   # 2 c, then dL/d log p = -c u / B  [B]
    grad_log_std = torch.mv(zz.sub_(1.0).t(), g, out=out_log_std)        # sum_i g_i (z_i^2 - 1)        [k]
    grad_mean = torch.mul(z.mul_(inv_std), g.unsqueeze(-1), out=out_mean)  # g_i z_i e^{-s}            [B, k]
    if entropy_coef:
        loss = loss - entropy_coef * (s_sum + k * (0.5 + _HALF_LOG_2PI))
        grad_log_std.sub_(entropy_coef)
    return loss, grad_mean, grad_log_std
