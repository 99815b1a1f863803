"""The documented departures from the anchors made selectable (docs/algorithms.md): PPO-L's reward-only clip
(Ray et al.), each multiplier rule's own default rate, FOCOPS's and CUP's nu units, and CPO's recovery
epochs logged under their own column. Hand-worked numbers throughout."""

from __future__ import annotations

import copy
import math

import pytest
import torch
from _fixed_batches import box_batch

from cmdp.algorithms import algorithm_class
from cmdp.algorithms.ppo_lag import PPOLagConfig, reward_clipped_lagrangian_loss
from cmdp.config import TrainConfig, build
from cmdp.errors import BadInputError

torch.set_num_threads(1)


def test_reward_only_clip_keeps_the_cost_gradient_where_the_ratio_is_clipped():
    """Ratio e^0.5 > 1 + 0.2 with A = A_c = 1 and lam = 0.5. The combined clip of (A - lam A_c) / (1 + lam)
    = 1/3 > 0 is flat there (zero gradient); Ray et al.'s loss (L_clip(A) + lam mean(ratio A_c)) / (1 + lam)
    keeps the cost term's gradient, d loss / d logp = lam ratio A_c / (n (1 + lam)) = 0.5 e^0.5 / (4 * 1.5)
    per sample (n = 4). A reward-only loss that also clipped the cost term would give 0; one without the
    1 / (1 + lam) would give 1.5 times more."""
    old = torch.zeros(4, dtype=torch.float64)
    ones = torch.ones(4, dtype=torch.float64)
    logp = (old + 0.5).requires_grad_(True)
    reward_clipped_lagrangian_loss(logp, old, ones, ones, lam=0.5, clip=0.2).backward()
    torch.testing.assert_close(logp.grad, torch.full((4,), 0.5 * math.exp(0.5) / (4 * 1.5), dtype=torch.float64))
    assert float(reward_clipped_lagrangian_loss(old, old, ones, ones, lam=0.5, clip=0.2)) == pytest.approx(-1 / 1.5)


def test_ppo_lag_reward_clip_setting_changes_the_update_and_bad_values_are_refused():
    """The setting reaches the update (the two clips move the actor differently where ratios leave the clip
    range) and an unknown value is refused naming the valid ones."""
    batch, agent = box_batch(seed=7)
    cls = algorithm_class("ppo_lag")
    run = TrainConfig(algo="ppo_lag", task="TinyCMDP-v0", total_steps=960, steps_per_epoch=96, cost_limit=0.0)
    moved = {}
    for clip in ("combined", "reward"):
        twin = copy.deepcopy(agent)
        cfg = build(cls.Config, {"lagrangian_clip": clip, "lagrangian_init": 2.0, "actor_lr": 3e-2,
                                 "update_iters": 5, "minibatch_size": 32, "target_kl": 1e9, "clip": 0.05})
        cls(twin, cfg, run).update(batch)
        moved[clip] = torch.cat([p.detach().reshape(-1) for p in twin.actor.parameters()])
    assert (moved["combined"] - moved["reward"]).abs().max() > 1e-3
    with pytest.raises(BadInputError, match="combined"):
        PPOLagConfig(lagrangian_clip="cost").validate()


def test_each_multiplier_rule_has_its_own_default_rate():
    """lagrangian_lr 0 means the rule's default: Adam 0.035 (SafePO/OmniSafe), projected 0.005 (one epoch
    25 over the limit moves lam by 0.125); an explicit rate wins; a negative one is refused. Checked on the
    multiplier's first step: projected lam = 0.001 + lr * 25; Adam's first step is lr whatever the size."""
    for rule, lr in (("adam", 0.035), ("projected", 0.005)):
        m = PPOLagConfig(multiplier_rule=rule).make_multiplier()
        assert m.update(50.0, 25.0) == pytest.approx(0.001 + lr * (25.0 if rule == "projected" else 1.0), rel=1e-6)
    assert PPOLagConfig(multiplier_rule="projected", lagrangian_lr=0.2).make_multiplier().update(26.0, 25.0) == \
        pytest.approx(0.201)
    with pytest.raises(BadInputError, match="lagrangian_lr"):
        PPOLagConfig(lagrangian_lr=-1.0).validate()


@pytest.mark.parametrize("algo", ["focops", "cup"])
@pytest.mark.parametrize("units, cost_form, gamma, expected", [
    ("episode", "undiscounted", 0.99, 0.01 * (7.0 - 2.0)),  # nu_lr (J_c - d)
    ("discounted", "undiscounted", 0.99, 0.01 * (7.0 - 2.0) / 10 / 0.01),  # nu_lr c / (1 - gamma), T = 10
    ("episode", "discounted", 0.9, 0.01 * (3.5 - 2.0)),  # discounted J_c = 3.5 in the hand-made batch
    ("discounted", "discounted", 0.9, 0.01 * (3.5 - 2.0)),  # the same for the discounted form
])
def test_nu_units(algo, units, cost_form, gamma, expected):
    """nu's first step from 0 (nu_lr 0.01) in each unit: the "discounted" units rescale an undiscounted
    episode violation by 1 / (T (1 - gamma)) (here 10x, as 1000-step episodes at gamma 0.99) and leave a
    discounted one alone. A missing 1 / T or 1 / (1 - gamma) factor gives another number."""
    batch, agent = box_batch(seed=8, ep_cost=7.0)  # length 10, discounted cost 3.5
    cls = algorithm_class(algo)
    settings = {"nu_units": units, "update_iters": 1, "nu_max": 100.0}
    if algo == "cup":
        settings["cup_update_iters"] = 1
    cfg = build(cls.Config, settings)
    run = TrainConfig(algo=algo, task="TinyCMDP-v0", total_steps=960, steps_per_epoch=96, cost_limit=2.0,
                      cost_form=cost_form, gamma=gamma)
    assert cls(agent, cfg, run).update(batch)["multiplier"] == pytest.approx(expected, rel=1e-9)


def test_cpo_recovery_epochs_log_the_violation_left_not_a_multiplier():
    """In an infeasible epoch CPO's step is the recovery -sqrt(2 delta / s) H^-1 b, which leaves the
    linearised violation b.x + c = c - sqrt(2 delta s) (s = b'H^-1 b): logged as recovery_violation, with
    multiplier NaN (no cost dual exists). A feasible epoch logs nu >= 0 as multiplier and NaN violation."""
    batch, agent = box_batch(n=256, seed=9, ep_cost=7.0)
    cls = algorithm_class("cpo")
    for limit, infeasible in ((0.0, True), (1e6, False)):
        run = TrainConfig(algo="cpo", task="TinyCMDP-v0", total_steps=2560, steps_per_epoch=256, cost_limit=limit)
        metrics = cls(copy.deepcopy(agent), build(cls.Config, {"cg_iters": 300, "critic_iters": 1}), run).update(batch)
        if infeasible:
            assert metrics["case"] == "infeasible"
            assert math.isnan(metrics["multiplier"])
            expected = metrics["c"] - math.sqrt(2 * 0.01 * metrics["s"])
            assert expected > 0 and metrics["recovery_violation"] == pytest.approx(expected, rel=1e-4)
        else:
            assert metrics["case"] == "cost-inactive" and metrics["multiplier"] == 0.0
            assert math.isnan(metrics["recovery_violation"])


def test_reward_clipped_loss_with_several_multipliers_equals_the_one_constraint_form():
    """With m constraints Ray et al.'s loss is (L_clip(A) + sum_i lam_i (mean(r A_c_i) - mean(A_c_i))) / (1 +
    sum_i lam_i): the one-constraint loss at lam = sum_i lam_i on the lam-weighted mean cost advantage. Catches
    an m-form that divides by the wrong total, drops a column, or weights the columns equally."""
    from cmdp.algorithms.ppo_lag import reward_clipped_lagrangian_loss

    gen = torch.Generator().manual_seed(5)
    logp, old = torch.randn(64, generator=gen) * 0.1, torch.randn(64, generator=gen) * 0.1
    adv, adv_c = torch.randn(64, generator=gen), torch.randn(64, 2, generator=gen)
    lams = (0.3, 1.7)
    mixed = (lams[0] * adv_c[:, 0] + lams[1] * adv_c[:, 1]) / sum(lams)
    expected = reward_clipped_lagrangian_loss(logp, old, adv, mixed, sum(lams), 0.2)
    assert float(reward_clipped_lagrangian_loss(logp, old, adv, adv_c, lams, 0.2)) == pytest.approx(
        float(expected), rel=1e-5)  # float32 arithmetic
