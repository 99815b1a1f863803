"""The flat engine's hand-derived PPO loss head (``clipped_surrogate_head`` in cmdp/policies/diag_gaussian.py,
``PPOClipLoss.gaussian_head_gradient``) against autograd through ``ppo_clip_loss`` on a ``DiagGaussian`` and
on torch's ``Independent(Normal)``: the loss value and its gradients in the mean rows and the log-std, samples
inside and outside the clip range, exactly on its bounds and on a rounding tie of the min; then whole updates
with the hand head and the autograd head, and the losses that must keep autograd."""

from __future__ import annotations

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from _fixed_batches import agent_batch
from torch.distributions import Independent, Normal

from cmdp.algorithms.base import PPOClipLoss, ppo_clip_loss
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.algorithms.flat_engine import FlatEngine
from cmdp.algorithms.focops import focops_loss
from cmdp.config import TrainConfig
from cmdp.policies import make_actor_critic
from cmdp.policies.diag_gaussian import DiagGaussian, clipped_surrogate_head

CLIP = 0.2


def _old_logp_for_ratio(logp: torch.Tensor, target: torch.Tensor) -> torch.Tensor | None:
    """An ``old_logp`` with ``exp(logp - old_logp) == target`` exactly in ``logp``'s dtype (None if the float
    grid near ``logp - log(target)`` has no such value)."""
    start = logp - math.log(float(target))
    for direction in (math.inf, -math.inf):
        old = start.clone()
        for _ in range(40):
            if torch.exp(logp - old) == target:
                return old
            old = torch.nextafter(old, torch.tensor(direction, dtype=logp.dtype))
    return None


def _case(dtype: torch.dtype, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, SimpleNamespace, dict[str, int]]:
    """(mean [B, 3], log_std [3], minibatch, {kind: row}) with rows of every kind the clip distinguishes:
    ratios spread over [0.4, 1.8] with advantages of both signs (clipped and unclipped), ratios exactly on
    1 - e and 1 + e with A > 0 and A < 0, a ratio one float above 1 + e whose ``r A`` rounds to ``(1 + e) A``
    (a tie of the min outside the range), and A = 0."""
    gen = torch.Generator().manual_seed(seed)
    n_random, k = 48, 3
    # sum s near -(k / 2) log 2 pi, so that a row with a small z has log p near 0 and an old_logp of magnitude
    # < 1 (a float grid fine enough to hit any ratio exactly): the rows on the bounds are drawn so
    log_std = torch.randn(k, generator=gen, dtype=dtype) * 0.1 - 0.9
    mean_rows, act_rows, old_rows, adv_rows, kinds = [], [], [], [], {}

    def logp_of(mean: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return DiagGaussian(mean[None], log_std).log_prob(act[None])[0]

    def draw(z_scale: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
        mean = torch.randn(k, generator=gen, dtype=dtype)
        return mean, mean + z_scale * torch.randn(k, generator=gen, dtype=dtype) * log_std.exp()

    for _ in range(n_random):
        mean, act = draw()
        ratio = 0.4 + 1.4 * torch.rand((), generator=gen, dtype=dtype)
        mean_rows.append(mean)
        act_rows.append(act)
        old_rows.append(logp_of(mean, act) - ratio.log())
        adv_rows.append(torch.randn((), generator=gen, dtype=dtype))
    hi, lo = torch.tensor(1.0 + CLIP, dtype=dtype), torch.tensor(1.0 - CLIP, dtype=dtype)
    above = torch.nextafter(hi, torch.tensor(2.0, dtype=dtype))
    wanted = [("hi+", hi, 1.3), ("hi-", hi, -0.8), ("lo+", lo, 0.9), ("lo-", lo, -1.1), ("tie", above, None),
              ("zero", torch.tensor(1.5, dtype=dtype), 0.0)]
    for kind, target, adv in wanted:
        for _ in range(200):  # actions until the float grid holds an old_logp giving exactly this ratio
            mean, act = draw(0.3)
            old = _old_logp_for_ratio(logp_of(mean, act), target)
            if old is not None:
                break
        assert old is not None, kind
        if adv is None:  # an advantage with fl(r A) == fl((1 + e) A) although r > 1 + e
            for _ in range(200):
                a = torch.rand((), generator=gen, dtype=dtype) + 0.5
                if target * a == hi * a:
                    break
            assert target * a == hi * a
        else:
            a = torch.tensor(adv, dtype=dtype)
        kinds[kind] = len(mean_rows)
        mean_rows.append(mean)
        act_rows.append(act)
        old_rows.append(old)
        adv_rows.append(a)
    mb = SimpleNamespace(act=torch.stack(act_rows), logp=torch.stack(old_rows), adv=torch.stack(adv_rows))
    return torch.stack(mean_rows), log_std, mb, kinds


def _autograd(mean: torch.Tensor, log_std: torch.Tensor, mb: SimpleNamespace, entropy_coef: float,
              independent: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The engine's autograd head: ppo_clip_loss(dist, mb) - entropy_coef * mean entropy, differentiated."""
    mean, log_std = mean.clone().requires_grad_(), log_std.clone().requires_grad_()
    dist = Independent(Normal(mean, log_std.exp().expand_as(mean)), 1) if independent else \
        DiagGaussian(mean, log_std)
    loss = ppo_clip_loss(CLIP)(dist, mb)
    if entropy_coef:
        loss = loss - entropy_coef * dist.entropy().mean()
    g_mean, g_log_std = torch.autograd.grad(loss, [mean, log_std])
    return loss.detach(), g_mean, g_log_std


@pytest.mark.parametrize("entropy_coef", [0.0, 0.01])
def test_head_equals_autograd_float64(entropy_coef):
    """Catches a wrong sign, factor or constant in the hand-derived value or gradient (the 1/B, e^{-s} vs
    e^{-2s}, the -1 of d log p / d s, the entropy's -coef), and a wrong subgradient where the clip or the min
    decides: a ratio exactly on 1 +- e must keep the unclipped gradient (torch's clamp passes its bounds), a
    clipped sample must carry none, and a rounding tie of the min outside the range half of it (torch's min
    splits ties). Float64, to 1e-10 against autograd through DiagGaussian, row by row."""
    mean, log_std, mb, kinds = _case(torch.float64)
    ratio = torch.exp(DiagGaussian(mean, log_std).log_prob(mb.act) - mb.logp)
    assert float(ratio[kinds["hi+"]]) == 1.0 + CLIP and float(ratio[kinds["lo-"]]) == 1.0 - CLIP
    assert ((ratio > 1 + CLIP) & (mb.adv > 0)).any() and ((ratio < 1 - CLIP) & (mb.adv < 0)).any()  # clipped
    assert ((ratio > 1 + CLIP) & (mb.adv < 0)).any() and ((ratio < 1 - CLIP) & (mb.adv > 0)).any()  # unclipped
    loss, g_mean, g_log_std = PPOClipLoss(CLIP).gaussian_head_gradient(mean, log_std, mb, entropy_coef)
    ref_loss, ref_mean, ref_log_std = _autograd(mean, log_std, mb, entropy_coef)
    assert float(loss) == pytest.approx(float(ref_loss), rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(g_mean.numpy(), ref_mean.numpy(), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(g_log_std.numpy(), ref_log_std.numpy(), rtol=1e-10, atol=1e-12)
    # the rows the subgradient convention decides: on the bound a full gradient, on the tie half of one
    z = (mb.act - mean) * torch.exp(-2 * log_std)
    n = len(mb.adv)
    for kind, share in (("hi+", 1.0), ("hi-", 1.0), ("lo+", 1.0), ("lo-", 1.0), ("tie", 0.5), ("zero", 0.0)):
        i = kinds[kind]
        full = -ratio[i] * mb.adv[i] / n * z[i]  # d/d mu of -r A / B
        np.testing.assert_allclose(g_mean[i].numpy(), (share * full).numpy(), rtol=1e-10, atol=1e-15,
                                   err_msg=kind)
        assert float(full.abs().max()) > 1e-4 or kind == "zero"


@pytest.mark.parametrize("entropy_coef", [0.0, 0.01])
def test_head_equals_torch_independent_normal_float64(entropy_coef):
    """Catches the hand head and DiagGaussian sharing one error (the two compared above use the same log-prob
    formula): against autograd through torch's own Independent(Normal), float64, to 1e-10."""
    mean, log_std, mb, kinds = _case(torch.float64, seed=3)
    rows = slice(0, min(kinds.values()))  # the random rows: rounding may move a row built on a bound across it
    mean, mb = mean[rows], SimpleNamespace(act=mb.act[rows], logp=mb.logp[rows], adv=mb.adv[rows])
    got = clipped_surrogate_head(mean, log_std, mb.act, mb.logp, mb.adv, CLIP, entropy_coef)
    ref = _autograd(mean, log_std, mb, entropy_coef, independent=True)
    assert float(got[0]) == pytest.approx(float(ref[0]), rel=1e-10, abs=1e-12)
    np.testing.assert_allclose(got[1].numpy(), ref[1].numpy(), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got[2].numpy(), ref[2].numpy(), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("entropy_coef", [0.0, 0.01])
def test_head_equals_autograd_float32(entropy_coef):
    """Catches a float32-only problem (an op that silently promotes, a sum ordered so that it loses digits):
    the same comparison as in float64, in float32, to ~1e-6 (the gradient rows to 1e-6 of the largest)."""
    mean, log_std, mb, _ = _case(torch.float32, seed=1)
    loss, g_mean, g_log_std = clipped_surrogate_head(mean, log_std, mb.act, mb.logp, mb.adv, CLIP, entropy_coef)
    ref_loss, ref_mean, ref_log_std = _autograd(mean, log_std, mb, entropy_coef)
    assert loss.dtype == g_mean.dtype == g_log_std.dtype == torch.float32
    assert float(loss) == pytest.approx(float(ref_loss), rel=1e-6, abs=1e-7)
    scale = float(ref_mean.abs().max())
    np.testing.assert_allclose(g_mean.numpy(), ref_mean.numpy(), rtol=1e-5, atol=1e-6 * scale)
    np.testing.assert_allclose(g_log_std.numpy(), ref_log_std.numpy(), rtol=1e-5,
                               atol=1e-6 * float(ref_log_std.abs().max()))


def test_head_leaves_its_inputs_unchanged():
    """Catches an in-place op of the fast head writing into its inputs (the engine passes a view of the
    trunk's output and of the flat parameter buffer; the minibatch's columns are views of the packed batch)."""
    mean, log_std, mb, _ = _case(torch.float32, seed=2)
    before = [t.clone() for t in (mean, log_std, mb.act, mb.logp, mb.adv)]
    clipped_surrogate_head(mean, log_std, mb.act, mb.logp, mb.adv, CLIP, 0.01)
    for t, b in zip((mean, log_std, mb.act, mb.logp, mb.adv), before, strict=True):
        assert torch.equal(t, b)


def _optimizer(hand_head: bool, entropy_coef: float = 0.0, engine: str = "flat",
               act_space: gym.Space | None = None, m: int = 1):
    torch.manual_seed(0)
    agent = make_actor_critic(gym.spaces.Box(-np.inf, np.inf, (11,)), act_space or gym.spaces.Box(-1, 1, (3,)),
                              n_costs=m)
    cfg = FirstOrderConfig(engine=engine, update_iters=3, target_kl=1e9, minibatch_size=64, actor_lr=3e-3,
                           entropy_coef=entropy_coef, critic_lr=1e-3)
    opt = MinibatchOptimizer(agent, cfg, TrainConfig(total_steps=4000, steps_per_epoch=2000))
    if opt.fast is not None:
        opt.fast.hand_head = hand_head
    return agent, opt


def _count_autograd_heads(monkeypatch) -> list[int]:
    calls = [0]
    original = FlatEngine._autograd_head

    def counted(self, *args, **kw):
        calls[0] += 1
        return original(self, *args, **kw)

    monkeypatch.setattr(FlatEngine, "_autograd_head", counted)
    return calls


@pytest.mark.parametrize(("entropy_coef", "act_dim", "m"), [(0.0, 3, 1), (0.01, 3, 1), (0.0, 1, 2)])
def test_whole_update_hand_head_equals_autograd_head(entropy_coef, act_dim, m, monkeypatch):
    """Catches the hand head wired wrongly into the engine (the gradient written to the wrong rows of dy, the
    log-std's gradient not reaching the flat buffer or read from a stale log-std, the entropy bonus applied
    twice or not at all): a whole update (3 passes of 10 minibatches with a large actor lr, so clipping is
    active) with the hand head ends with the weights and metrics of the autograd head to 1e-5, and of the
    autograd engine; and the hand head really ran (no autograd head call). The third case (1 action, a cost
    critic of 2 heads) makes the actor's rows of the stacked output narrower than the widest network, so the
    head writes its gradient into a strided view, and the critics take the per-critic path."""
    calls = _count_autograd_heads(monkeypatch)
    results = []
    for hand, engine in ((True, "flat"), (False, "flat"), (False, "autograd")):
        agent, opt = _optimizer(hand, entropy_coef, engine, gym.spaces.Box(-1, 1, (act_dim,)), m)
        batch = agent_batch(agent, m=m, adv_scale=2.0)
        before = calls[0]
        metrics = opt.run(batch, ppo_clip_loss(0.2))
        assert calls[0] - before == (30 if engine == "flat" and not hand else 0)
        results.append((agent.state_dict(), metrics))
    start = _optimizer(True, act_space=gym.spaces.Box(-1, 1, (act_dim,)), m=m)[0].state_dict()
    (got, m_got), *refs = results
    assert float((got["actor.log_std"] - start["actor.log_std"]).abs().max()) > 1e-4  # the log-std moved
    for ref, m_ref in refs:
        for name in ref:
            np.testing.assert_allclose(got[name].numpy(), ref[name].numpy(), atol=1e-5, err_msg=name)
        for key in m_ref:
            assert m_got[key] == pytest.approx(m_ref[key], rel=1e-4, abs=1e-7), key


def test_losses_without_the_fast_path_keep_autograd(monkeypatch):
    """Catches the engine taking the hand head for a loss that is not PPO's clip (it would silently train
    FOCOPS, CUP's projection or a custom loss on PPO's gradient): FOCOPS' loss and a plain function wrapping
    ppo_clip_loss go through the autograd head on every minibatch, and FOCOPS' update equals the autograd
    engine's; a categorical actor has no hand head at all."""
    calls = _count_autograd_heads(monkeypatch)

    def focops(actor):
        def loss(dist, mb):
            old = actor.distribution_from_params(mb.old_params)
            return focops_loss(dist, old, mb.act, mb.logp, mb.adv, 1.5, 0.02)
        return loss

    results = []
    for engine in ("flat", "autograd"):
        agent, opt = _optimizer(True, engine=engine)
        before = calls[0]
        opt.run(agent_batch(agent, adv_scale=2.0), focops(agent.actor))
        assert calls[0] - before == (30 if engine == "flat" else 0)
        results.append(agent.state_dict())
    for name in results[1]:
        np.testing.assert_allclose(results[0][name].numpy(), results[1][name].numpy(), atol=1e-5, err_msg=name)

    agent, opt = _optimizer(True)
    before = calls[0]
    plain = ppo_clip_loss(0.2)
    opt.run(agent_batch(agent, adv_scale=2.0), lambda dist, mb: plain(dist, mb))
    assert calls[0] - before == 30

    _, opt = _optimizer(True, act_space=gym.spaces.Discrete(4))
    assert opt.fast is not None and opt.fast.log_std is None


def test_ppo_clip_loss_is_still_a_loss_function():
    """Catches the loss object losing its plain call (every algorithm and the autograd engine call
    ``loss(dist, mb)``) or binding the wrong clip: its call equals clipped_surrogate_head's value."""
    mean, log_std, mb, _ = _case(torch.float64, seed=4)
    loss = ppo_clip_loss(0.3)
    assert isinstance(loss, PPOClipLoss) and loss.clip == 0.3
    value = loss(DiagGaussian(mean, log_std), mb)
    hand = clipped_surrogate_head(mean, log_std, mb.act, mb.logp, mb.adv, 0.3)[0]
    assert float(value) == pytest.approx(float(hand), rel=1e-12)
