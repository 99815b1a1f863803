"""c = J_c(pi_k) - d in the units of b . x (per step), and the name of the units for the log.

b is the gradient of the per-step surrogate mean(ratio * adv_c), so a step x changes the episode cost by
about T * b . x. The linearised constraint J_c(pi_k) + T b . x <= d is therefore

    b . x + c <= 0   with   c = (J_c(pi_k) - d) / T.

- undiscounted cost (the benchmarks'): J_c is the mean episode cost sum and T the mean episode length of the
  epoch (each episode contributes T samples on average, so the per-sample mean is the episode sum over T);
- discounted cost (the paper's eq. (10)): J_c = E sum_t gamma^t c_t, c = (1-gamma)(J_c - d), T = 1/(1-gamma).

Putting the episode-unit gap against a per-step b . x (as SafePO and OmniSafe do) makes the half-space either
miss the trust region or contain all of it, so the update flips between a TRPO step and a pure recovery.

Also here: the discount of the cost advantage (``cost_discount``, ``--cost-discount``), and the expected excess
of the true over the batch's cost change of a step chosen on that batch (``split_noise``, ``step_optimism``;
``--cost-noise split`` of CPO and PCPO adds it to c).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cmdp.batch import EpisodeStats
from cmdp.config import COST_DISCOUNTS, COST_FORMS, TrainConfig
from cmdp.errors import BadInputError


@dataclass(frozen=True)
class ConstraintValue:
    """The constraint of one update.

    ``measured`` J_c(pi_k) and ``limit`` d in episode units; ``horizon`` T (steps); ``c`` = (J_c - d) / T, the
    per-step value the subproblem takes; ``units`` a short text saying which form was used.
    """

    measured: float
    limit: float
    horizon: float
    c: float
    units: str

    @property
    def gap(self) -> float:
        """J_c(pi_k) - d in episode units."""
        return self.measured - self.limit


def constraint_value(episodes: EpisodeStats, cost_limit: float, cost_form: str,
                     gamma: float) -> ConstraintValue:
    """The per-step c from the epoch's episode statistics (see the module docstring)."""
    if cost_form == "undiscounted":
        horizon = max(float(episodes.length), 1.0)
        measured, units = float(episodes.cost), "per-step: (episode cost - limit) / mean episode length"
    elif cost_form == "discounted":
        if not 0 < gamma < 1:
            raise BadInputError(f"the discounted cost form needs gamma in (0, 1), got {gamma!r}")
        horizon = 1.0 / (1.0 - gamma)
        measured, units = float(episodes.discounted_cost), "per-step: (1 - gamma) (discounted cost - limit)"
    else:
        raise BadInputError(f"unknown cost form {cost_form!r}; valid: {', '.join(COST_FORMS)}")
    return ConstraintValue(measured, float(cost_limit), horizon, (measured - cost_limit) / horizon, units)


def cost_discount(train: TrainConfig) -> float:
    """The discount of the cost advantage (GAE) and of the cost critic's targets (``--cost-discount``).

    ``gamma``: the reward's ``--gamma`` (the anchors'). ``matched``: the discount of J_c itself, 1 for the
    undiscounted form and gamma for the discounted one. Only then is T b . x the first-order change of J_c
    (the performance-difference lemma holds for the advantage of the objective being linearised): with a
    gamma < 1 cost advantage on an undiscounted J_c, an action that makes the episode last longer is charged
    only the discounted part of the cost its extra steps will incur, so the linear model misses the rise of
    the episode cost as episodes lengthen (docs/algorithms.md, section 15).
    """
    if train.cost_discount not in COST_DISCOUNTS:
        raise BadInputError(f"unknown cost discount {train.cost_discount!r}; valid: {', '.join(COST_DISCOUNTS)}")
    if train.cost_discount == "matched" and train.cost_form == "undiscounted":
        return 1.0
    return float(train.gamma)


@dataclass(frozen=True)
class GradientNoise:
    """The sampling noise of the batch's surrogate gradients that a step chosen on the same batch exploits.

    With n_b, n_g the noise of the full-batch b and g (b_hat = b + n_b, g_hat = g + n_g) and M the metric of
    the step's cost direction (H for CPO and PCPO-kl, I for PCPO-l2): ``tau_bb`` = E[n_b' M^-1 n_b] =
    tr(M^-1 Sigma_b) and ``tau_bg`` = E[n_b' H^-1 n_g] = tr(H^-1 Sigma_bg), per-step units squared over the
    metric's. Estimated by :func:`split_noise` from two independent halves of the batch.
    """

    tau_bb: float
    tau_bg: float


def split_noise(b_halves: tuple[np.ndarray, np.ndarray], g_halves: tuple[np.ndarray, np.ndarray],
                sizes: tuple[float, float], hinv_db: np.ndarray, minv_db: np.ndarray) -> GradientNoise:
    """tau_bb and tau_bg from the gradients of two independent halves of the batch (``[n]`` each).

    d = half_0 - half_1 has covariance Sigma_row (1/n_0 + 1/n_1) while the full-batch mean has Sigma_row / N
    (N = n_0 + n_1), so Sigma = Cov(d) n_0 n_1 / N^2 (a quarter for equal halves), and

        tau_bb ~ k d_b' M^-1 d_b,   tau_bg ~ k d_g' H^-1 d_b,   k = n_0 n_1 / N^2,

    unbiased for each trace. ``hinv_db`` is H^-1 d_b, ``minv_db`` M^-1 d_b (the same array when M = H, d_b
    itself when M = I)."""
    n0, n1 = (float(s) for s in sizes)
    if not (n0 > 0 and n1 > 0):
        raise BadInputError(f"split_noise needs two non-empty halves, got sizes {sizes!r}")
    k = n0 * n1 / (n0 + n1) ** 2
    d_b, d_g = b_halves[0] - b_halves[1], g_halves[0] - g_halves[1]
    return GradientNoise(tau_bb=k * float(d_b @ minv_db), tau_bg=k * float(d_g @ hinv_db))


def step_optimism(x: np.ndarray, hinv_g: np.ndarray, minv_b: np.ndarray, noise: GradientNoise) -> float:
    """E[b . x - b_hat . x]: how much more the step x raises the *true* cost surrogate than the batch says
    (per-step units, the units of c), when x was chosen on the same batch.

    The constrained steps lie in span{H^-1 g_hat, M^-1 b_hat}: x = alpha H^-1 g_hat + beta M^-1 b_hat (CPO:
    alpha = 1/lam, beta = -nu/lam; PCPO: alpha = sqrt(2 delta / q), beta = -kappa). The noise in x is
    alpha H^-1 n_g + beta M^-1 n_b, so b_hat . x - b . x = n_b . x has mean alpha tau_bg + beta tau_bb, and

        E[b . x] = b_hat . x - (alpha tau_bg + beta tau_bb)

    to first order in the noise, holding alpha and beta fixed (their own dependence on the noise adds rank-one
    terms, small against the traces when the noise spreads over many parameters). A step pushed against the
    cost (beta < 0) is thereby optimistic: b_hat . x = -c on the boundary, b . x = -c - beta tau_bb > -c.
    alpha, beta are the least-squares coefficients of x in the two directions (exact for these steps)."""
    basis = np.stack([hinv_g, minv_b], axis=1)
    (alpha, beta), *_ = np.linalg.lstsq(basis, x, rcond=None)
    return -(float(alpha) * noise.tau_bg + float(beta) * noise.tau_bb)
