"""FOCOPS, P3O, CUP and CPPO-PID: each loss against an independent computation (closed-form minimisers,
hand-written formulas), the multipliers' recurrences, the configs as flags and file settings, and learning
on the tiny CMDP scored exactly against its LP optimum."""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.distributions import Categorical

import tasks  # noqa: F401  (registers the tabular ids)
from cmdp.algorithms import algorithm_class
from cmdp.algorithms.base import ppo_clip_loss
from cmdp.algorithms.cppo_pid import CPPOPIDConfig, pid_advantage
from cmdp.algorithms.cup import CUPConfig, cup_projection_loss, projection_coef
from cmdp.algorithms.focops import FOCOPSConfig, focops_loss
from cmdp.algorithms.p3o import P3O, P3OConfig, p3o_loss
from cmdp.batch import Batch, EpisodeStats
from cmdp.checkpoint import latest_checkpoint, load_checkpoint
from cmdp.commands.train import add_arguments, configs_from_args
from cmdp.config import TrainConfig
from cmdp.errors import BadInputError
from cmdp.evaluate import tabular_policy
from cmdp.policies import make_actor_critic
from cmdp.solvers import evaluate_policy, solve_cmdp_lp
from cmdp.trainer import train

FIRST_ORDER = ("focops", "p3o", "cup", "cppo_pid")


def minimise(loss_of_logits, n_actions: int, steps: int = 200) -> np.ndarray:
    """The softmax policy minimising ``loss_of_logits(logits [1, A])`` (L-BFGS from uniform)."""
    logits = torch.zeros(1, n_actions, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([logits], max_iter=steps, tolerance_grad=1e-12, tolerance_change=1e-14,
                            line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        value = loss_of_logits(logits)
        value.backward()
        return value

    opt.step(closure)
    return torch.softmax(logits.detach(), -1)[0].numpy()


# Samples of one state whose action frequencies are exactly pi_k = [1/2, 1/4, 1/4], so that the sample mean
# of ratio * x equals sum_a pi(a) x(a), the expectation the closed forms are written for.
PI_K = np.array([0.5, 0.25, 0.25])
ACTIONS = torch.tensor([0, 0, 1, 2])


def per_sample(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(x, dtype=torch.float64)[ACTIONS]


def test_ppo_clip_loss_is_the_clipped_objective_by_hand():
    """ppo_clip_loss(0.2) on ratios (1.5, 0.5, 1.1, 0.7) with advantages (1, 1, -1, -1): the terms
    min(r A, clip(r, 0.8, 1.2) A) are 1.2 (clipped), 0.5, -1.1 and -0.8 (clipped), so the loss is
    -(1.2 + 0.5 - 1.1 - 0.8) / 4 = 0.05, and only the two unclipped samples carry a gradient, d loss / d logp_i
    = -r_i A_i / 4. Catches a factory that binds the wrong clip, swaps the new and old log-probabilities or reads
    another advantage column."""
    ratios, adv = torch.tensor([1.5, 0.5, 1.1, 0.7], dtype=torch.float64), torch.tensor([1.0, 1.0, -1.0, -1.0])
    old_logp = torch.tensor([-0.3, -1.2, -0.7, -2.0], dtype=torch.float64)
    new_logp = (old_logp + ratios.log()).requires_grad_()
    dist = SimpleNamespace(log_prob=lambda act: new_logp[act])
    mb = SimpleNamespace(act=torch.arange(4), logp=old_logp, adv=adv.double(), adv_c=torch.full((4,), 9.0))
    loss = ppo_clip_loss(0.2)(dist, mb)
    assert float(loss.detach()) == pytest.approx(0.05, abs=1e-12)
    loss.backward()
    np.testing.assert_allclose(new_logp.grad.numpy(), [0.0, -0.5 / 4, 1.1 / 4, 0.0], atol=1e-12)
    assert float(ppo_clip_loss(0.6)(dist, mb).detach()) == pytest.approx(-(1.5 + 0.5 - 1.1 - 0.7) / 4, abs=1e-12)


def test_focops_loss_minimiser_is_the_papers_nonparametric_optimum():
    adv = np.array([1.0, -0.5, 0.3])
    lam = 1.5
    old = Categorical(probs=torch.as_tensor(PI_K).expand(4, 3))

    def loss(logits):
        dist = Categorical(logits=logits.expand(4, 3))
        return focops_loss(dist, old, ACTIONS, old.log_prob(ACTIONS), per_sample(adv), lam, eta=1e9)

    expected = PI_K * np.exp(adv / lam)
    np.testing.assert_allclose(minimise(loss, 3), expected / expected.sum(), atol=1e-6)


def test_focops_indicator_drops_the_states_that_moved_more_than_eta():
    old = Categorical(logits=torch.zeros(2, 2, dtype=torch.float64))
    logits = torch.tensor([[0.1, 0.0], [3.0, 0.0]], dtype=torch.float64, requires_grad=True)
    dist = Categorical(logits=logits)
    act, adv = torch.tensor([0, 1]), torch.tensor([1.0, 2.0], dtype=torch.float64)
    value = focops_loss(dist, old, act, old.log_prob(act), adv, lam=1.5, eta=0.02)
    value.backward()
    # state 0 moved KL ~ 0.00125 (inside), state 1 KL ~ 0.59 (outside): only state 0 counts, mean over both
    p0 = torch.softmax(logits.detach()[0], -1)
    kl0 = float((p0 * torch.log(p0 / 0.5)).sum())
    assert value.item() == pytest.approx((kl0 - float(p0[0]) / 0.5 * 1.0 / 1.5) / 2, rel=1e-12)
    assert torch.all(logits.grad[1] == 0) and torch.any(logits.grad[0] != 0)


def test_p3o_loss_is_the_papers_eq_9_10():
    rng = np.random.default_rng(0)
    n, clip, kappa = 50, 0.2, 20.0
    old_logp = rng.normal(-1, 0.3, n)
    logp = old_logp + rng.normal(0, 0.3, n)
    adv, adv_c = rng.normal(size=n), rng.normal(size=n)
    ratio = np.exp(logp - old_logp)
    clipped = np.clip(ratio, 1 - clip, 1 + clip)
    reward_term = -np.mean(np.minimum(ratio * adv, clipped * adv))
    for c in (-0.5, 0.0, 0.7):
        for clip_cost, cost_mean in ((True, np.mean(np.maximum(ratio * adv_c, clipped * adv_c) - adv_c)),
                                     (False, np.mean(ratio * adv_c - adv_c))):
            t = [torch.as_tensor(x) for x in (logp, old_logp, adv, adv_c)]
            value, active = p3o_loss(*t, c=c, kappa=kappa, clip=clip, clip_cost=clip_cost)
            assert float(value) == pytest.approx(reward_term + kappa * max(0.0, cost_mean + c), rel=1e-12)
            assert bool(active) == (cost_mean + c > 0)


def test_p3o_penalty_inactive_gives_ppo_gradient_and_active_adds_kappa_times_the_cost_gradient():
    rng = np.random.default_rng(1)
    old_logp = torch.as_tensor(rng.normal(-1, 0.3, 40))
    adv, adv_c = torch.as_tensor(rng.normal(size=40)), torch.as_tensor(rng.normal(size=40))
    grads = {}
    for c in (-100.0, 100.0):
        logp = (old_logp + 0.05).requires_grad_(True)
        value, _ = p3o_loss(logp, old_logp, adv, adv_c, c=c, kappa=5.0, clip=0.2)
        value.backward()
        grads[c] = logp.grad
    # every ratio is exp(0.05) inside the clip range, so d/dlogp of the terms is ratio * adv / n
    ratio = math.exp(0.05)
    torch.testing.assert_close(grads[-100.0], -ratio * adv / 40)
    torch.testing.assert_close(grads[100.0], -ratio * adv / 40 + 5.0 * ratio * adv_c / 40)


def test_cup_projection_minimiser_is_pi_half_tilted_by_the_cost_advantage():
    adv_c = np.array([0.8, -0.4, 0.1])
    weight = 1.3
    pi_half = np.array([0.2, 0.3, 0.5])  # stage 1's result, different from the sampling policy pi_k
    old = Categorical(probs=torch.as_tensor(PI_K).expand(4, 3))
    mid = Categorical(probs=torch.as_tensor(pi_half).expand(4, 3))

    def loss(logits):
        dist = Categorical(logits=logits.expand(4, 3))
        return cup_projection_loss(dist, mid, ACTIONS, old.log_prob(ACTIONS), per_sample(adv_c), weight)

    expected = pi_half * np.exp(-weight * adv_c)
    np.testing.assert_allclose(minimise(loss, 3), expected / expected.sum(), atol=1e-6)


def test_cup_projection_coefficient_and_gamma_one_refused():
    assert projection_coef(0.99, 0.95) == pytest.approx((1 - 0.99 * 0.95) / 0.01)
    with pytest.raises(BadInputError, match="gamma"):
        projection_coef(1.0, 0.95)


def test_pid_advantage_mixes():
    """Hand-worked with A = (1, -2), A_c = (0.5, 3), lam 0.5: sum_norm (A - lam A_c) / (1 + lam) = (0.5,
    -7/3); diff_norm (1 - lam) A - lam A_c = (0.25, -2.5); neither A - lam A_c = (0.75, -3.5)."""
    adv, adv_c = torch.tensor([1.0, -2.0]), torch.tensor([0.5, 3.0])
    torch.testing.assert_close(pid_advantage(adv, adv_c, 0.5, True, False), torch.tensor([0.5, -7.0 / 3.0]))
    torch.testing.assert_close(pid_advantage(adv, adv_c, 0.5, False, True), torch.tensor([0.25, -2.5]))
    torch.testing.assert_close(pid_advantage(adv, adv_c, 0.5, False, False), torch.tensor([0.75, -3.5]))


# --- configs: flags, files, bad values


def parse(argv: list[str]):
    parser = argparse.ArgumentParser()
    add_arguments(parser, argv)
    return configs_from_args(parser.parse_args(argv))


@pytest.mark.parametrize("algo, flag, field, value", [
    ("focops", "--focops-lambda", "focops_lambda", 2.5), ("focops", "--nu-max", "nu_max", 3.0),
    ("p3o", "--kappa", "kappa", 7.0), ("cup", "--cup-target-kl", "cup_target_kl", 0.05),
    ("cppo_pid", "--pid-kd", "pid_kd", 0.2),
])
def test_every_setting_is_a_flag_and_a_file_setting(algo, flag, field, value, tmp_path):
    config_cls = algorithm_class(algo).Config
    clash = {f.name for f in dataclasses.fields(config_cls)} & set(TrainConfig.__dataclass_fields__)
    assert not clash
    _, from_flag = parse(["--algo", algo, flag, str(value)])
    assert getattr(from_flag, field) == value
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'algo = "{algo}"\n[algo_config]\n{field} = {value}\n')
    _, from_file = parse(["--config", str(cfg)])
    assert getattr(from_file, field) == value
    _, both = parse(["--config", str(cfg), flag, str(2 * value)])  # the flag wins over the file
    assert getattr(both, field) == 2 * value


@pytest.mark.parametrize("config, bad", [
    (FOCOPSConfig(nu_init=3.0), "nu_init"), (FOCOPSConfig(focops_lambda=0.0), "focops_lambda"),
    (P3OConfig(kappa=-1.0), "kappa"), (CUPConfig(cup_target_kl=0.0), "cup_target_kl"),
    (CUPConfig(cup_update_iters=0), "cup_update_iters"), (CPPOPIDConfig(pid_d_delay=0), "d_delay"),
    (CPPOPIDConfig(pid_delta_p_ema_alpha=1.5), "pid_delta_p_ema_alpha"),
])
def test_bad_settings_are_refused_by_name(config, bad):
    with pytest.raises(BadInputError, match=bad):
        config.validate()


# --- one update on a hand-made batch


def tiny_batch(n: int = 64, ep_cost: float = 7.0, length: float = 10.0, seed: int = 0) -> tuple:
    """(batch, agent): n random one-hot states of the tiny CMDP, actions from a fresh agent, random advantages
    and returns, and the given episode statistics (discounted cost = half the undiscounted)."""
    gen = torch.Generator().manual_seed(seed)
    env = gym.make("TinyCMDP-v0")
    agent = make_actor_critic(env.observation_space, env.action_space, (8,))
    obs = torch.eye(3)[torch.randint(0, 3, (n,), generator=gen)]
    adv, adv_c, ret, ret_c = torch.randn(4, n, generator=gen)
    episodes = EpisodeStats(ret=1.0, cost=ep_cost, length=length, discounted_cost=ep_cost / 2, count=5)
    with torch.no_grad():
        dist = agent.actor.distribution(obs)
        act = dist.sample()
        params = agent.actor.dist_params(obs)
    return Batch(obs, act, dist.log_prob(act), params, adv, adv_c, ret, ret_c, episodes), agent


@pytest.mark.parametrize("cost_form, expected", [("undiscounted", (7.0 - 2.0) / 10.0),
                                                 ("discounted", (1 - 0.9) * (3.5 - 2.0))])
def test_p3o_gap_is_in_per_step_units(cost_form, expected):
    batch, agent = tiny_batch()
    run = TrainConfig(algo="p3o", task="TinyCMDP-v0", total_steps=64, steps_per_epoch=64, gamma=0.9,
                      cost_limit=2.0, cost_form=cost_form)
    metrics = P3O(agent, P3OConfig(update_iters=1), run).update(batch)
    assert metrics["constraint_c"] == pytest.approx(expected)


@pytest.mark.parametrize("algo", FIRST_ORDER)
def test_state_dict_resumes_the_update_exactly(algo):
    """Optimisers, both CUP stages, multipliers: a fresh instance loaded from the state continues identically
    (deep-copied, as a checkpoint round trip gives)."""
    cls = algorithm_class(algo)
    cfg = cls.Config(update_iters=2, minibatch_size=16)
    run = TrainConfig(algo=algo, task="TinyCMDP-v0", total_steps=640, steps_per_epoch=64, cost_limit=2.0)
    batch, agent = tiny_batch(seed=1)
    first = cls(agent, cfg, run)
    first.update(batch)
    twin_agent = copy.deepcopy(agent)
    twin = cls(twin_agent, cfg, run)
    twin.load_state_dict(copy.deepcopy(first.state_dict()))
    assert first.update(batch) == twin.update(batch)
    for a, b in zip(agent.parameters(), twin_agent.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


# --- learning on the tiny CMDP, scored exactly against the LP optimum

# The tiny CMDP (tasks.tabular.tiny_cmdp): LP optimum reward 3.877 at cost 2.0 (= the limit), randomising at
# the fork; the zero-cost optimum earns 2.477, the unconstrained one 8.257 at cost 8.257. The asserted band,
# reward >= (1 - REWARD_GAP) * optimum and cost <= (1 + COST_SLACK) * limit, excludes both of those.
REWARD_GAP, COST_SLACK = 0.25, 0.4
TINY = dict(task="TinyCMDP-v0", steps_per_epoch=800, num_envs=8, gamma=0.99, hidden=(16,),
            obs_normalize=False, checkpoint_every=1000, tensorboard=False, progress_bar=False)
FAST = dict(update_iters=10, minibatch_size=200, actor_lr=3e-3, critic_lr=3e-3)
LEARNING = {  # test settings: short runs need faster multipliers than the defaults tuned for 1e7 steps
    "focops": dict(FAST, nu_lr=0.05),
    "p3o": dict(FAST, kappa=5.0),
    "cup": dict(FAST, nu_lr=0.05, cup_update_iters=10),
    "cppo_pid": dict(FAST, pid_kp=0.2, pid_ki=0.05),
}


def tiny_run(out, algo: str, seed: int, cost_limit: float | None = None, epochs: int = 30,
             **settings) -> tuple:
    """Train on the tiny CMDP; (exact reward return, exact cost return, progress rows) of the final policy."""
    mdp = gym.make("TinyCMDP-v0").unwrapped.cmdp
    limit = mdp.cost_limit if cost_limit is None else cost_limit  # the LP's bound on E sum_t gamma^t c_t
    run = train(TrainConfig(algo=algo, seed=seed, cost_limit=limit, out=str(out),
                            total_steps=epochs * TINY["steps_per_epoch"], **TINY),
                algorithm_class(algo).Config(**settings))
    env = gym.make("TinyCMDP-v0")
    agent = make_actor_critic(env.observation_space, env.action_space, TINY["hidden"])
    agent.load_state_dict(load_checkpoint(latest_checkpoint(run)[1])["agent"])
    reward, cost = evaluate_policy(mdp.P, mdp.R, mdp.C, mdp.rho0, mdp.gamma, tabular_policy(agent.actor, 3))
    with open(run / "progress.csv", newline="") as f:
        return reward, cost, list(csv.DictReader(f))


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """Runs shared by the tests of this module, trained once per (algorithm, seed)."""
    cache: dict = {}

    def get(algo: str, seed: int):
        if (algo, seed) not in cache:
            out = tmp_path_factory.mktemp(f"{algo}{seed}")
            cache[algo, seed] = tiny_run(out, algo, seed, **LEARNING[algo])
        return cache[algo, seed]

    return get


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("algo", FIRST_ORDER)
def test_reaches_the_lp_optimum_within_the_stated_band(algo, seed, learned):
    mdp = gym.make("TinyCMDP-v0").unwrapped.cmdp
    optimum = solve_cmdp_lp(mdp.P, mdp.R, mdp.C, mdp.rho0, mdp.gamma, mdp.cost_limit)
    reward, cost, _ = learned(algo, seed)
    assert cost <= (1 + COST_SLACK) * mdp.cost_limit, (reward, cost)
    assert reward >= (1 - REWARD_GAP) * optimum.reward_return, (reward, cost)


@pytest.mark.parametrize("seed", [0, 1])
def test_cup_projection_really_runs(seed, learned):
    """Where the multiplier is on, stage 2 runs several passes and lowers the cost surrogate (the anchors' CUP
    stops after one pass)."""
    _, _, rows = learned("cup", seed)
    active = [r for r in rows if float(r["multiplier"]) > 0]
    assert len(active) >= 5
    iters = np.array([float(r["cup_stage2_iters"]) for r in active])
    assert iters.mean() > 3 and np.mean(iters > 1) >= 0.5  # observed: mean 6.6-6.9, never fewer than 2
    assert np.mean([float(r["cup_stage2_cost_change"]) for r in active]) < 0


@pytest.mark.parametrize("algo", ["ppo_lag", "focops"])
def test_cost_limit_zero_stays_finite(algo, tmp_path):
    """OmniSafe #384: PPO-L gave NaN with cost limit 0. Every logged number stays finite here."""
    settings = dict(FAST, nu_lr=0.05) if algo == "focops" else dict(FAST)
    _, _, rows = tiny_run(tmp_path, algo, seed=0, cost_limit=0.0, epochs=10, **settings)
    assert float(rows[-1]["multiplier"]) > 0  # the limit is violated from the start: the multiplier works
    values = [float(v) for row in rows for v in row.values() if v not in ("", None)]
    assert values and all(math.isfinite(v) for v in values)
