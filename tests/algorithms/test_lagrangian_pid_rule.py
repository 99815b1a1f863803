"""``--multiplier-rule pid`` of PPO-L and TRPO-L: Stooke et al.'s PID Lagrangian with CPPO-PID's gains.

Checked against CPPO-PID itself (the same multiplier sequence, and for PPO-L the same update, bit for bit),
against hand-worked PID steps (which no other rule gives), through the command line, and through a
checkpoint and a resumed run (the integral, both EMAs and the derivative's history come back)."""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses

import pytest
import torch

import tasks  # noqa: F401  (registers the tabular ids)
from cmdp.algorithms import algorithm_class
from cmdp.algorithms.cppo_pid import CPPOPID, CPPOPIDConfig
from cmdp.algorithms.ppo_lag import PID_GAIN_SETTINGS, PIDGains, PPOLag, PPOLagConfig
from cmdp.algorithms.trpo_lag import TRPOLagConfig
from cmdp.batch import EpisodeStats
from cmdp.checkpoint import list_checkpoints, load_checkpoint
from cmdp.commands.train import add_arguments, configs_from_args
from cmdp.config import TrainConfig
from cmdp.errors import BadInputError
from cmdp.solvers.multipliers import PIDMultiplier
from cmdp.trainer import train
from tests.algorithms._fixed_batches import box_batch

# Gains away from every default, a short derivative window (so D is live within the sequence) and a nonzero
# init; both EMAs on, so a swapped or dropped setting changes the values.
GAINS = dict(pid_kp=0.07, pid_ki=0.004, pid_kd=0.02, pid_d_delay=3, pid_delta_p_ema_alpha=0.5,
             pid_delta_d_ema_alpha=0.8, lagrangian_init=0.05)
COSTS = (2.0, 10.0, 41.5, 31.0, 22.0, 27.25, 18.0, 35.0, 25.0, 24.0, 26.0, 12.0)  # limit 25: under, over, ...
LIMIT = 25.0


def _parse(argv: list[str]):
    parser = argparse.ArgumentParser()
    add_arguments(parser, argv)
    return configs_from_args(parser.parse_args(argv))


@pytest.mark.parametrize("config_cls", [PPOLagConfig, TRPOLagConfig])
def test_the_pid_rule_is_cppo_pids_multiplier_bit_for_bit(config_cls):
    """The same gains give exactly CPPO-PID's (sum norm) multiplier sequence on a fixed sequence of episode
    costs. Fails if a gain were passed to the wrong argument (kp for ki, the two EMA factors swapped), if
    the init did not reach the integral, or if the rule built its own, differently computed controller."""
    ours = config_cls(multiplier_rule="pid", **GAINS).make_multiplier()
    theirs = CPPOPIDConfig(**GAINS).make_multiplier()
    assert isinstance(ours, PIDMultiplier)
    seq_ours = [ours.update(c, LIMIT) for c in COSTS]
    seq_theirs = [theirs.update(c, LIMIT) for c in COSTS]
    assert seq_ours == seq_theirs
    assert len({v for v in seq_ours if v > 0}) >= 8  # a live sequence, not a constant or a clamped 0


def test_the_pid_rule_follows_hand_worked_pid_steps():
    """kp 0.1, ki 0.01, kd 0, raw error (EMA 0), init 0: errors +10, -5, +2 give I = 0.1, 0.05, 0.07 and
    lam = max(0, kp e + I) = 1.1, 0, 0.27. Adam from init 0 would step by about its lr (0.035) and the
    projected rule by lr e (0.05): a rule that fell back to either fails here."""
    for config_cls in (PPOLagConfig, TRPOLagConfig):
        m = config_cls(multiplier_rule="pid", pid_kp=0.1, pid_ki=0.01, pid_kd=0.0, pid_delta_p_ema_alpha=0.0,
                       lagrangian_init=0.0).make_multiplier()
        lams = [m.update(LIMIT + e, LIMIT) for e in (10.0, -5.0, 2.0)]
        assert lams == pytest.approx([1.1, 0.0, 0.27], abs=1e-12)


def test_the_flags_reach_the_multiplier():
    """``--multiplier-rule pid --pid-kp ...`` on the command line builds a PID multiplier with those gains
    (for PPO-L and TRPO-L, whose flags come from the same fields as CPPO-PID's), and the algorithm holds it."""
    for algo in ("ppo_lag", "trpo_lag"):
        _, cfg = _parse(["--algo", algo, "--multiplier-rule", "pid", "--pid-kp", "0.3", "--pid-ki", "0.02",
                         "--pid-d-delay", "4", "--lagrangian-init", "0.2"])
        cfg.validate()
        m = cfg.make_multiplier()
        assert (m.kp, m.ki, m.d_delay, m.value, m.sum_norm, m.diff_norm) == (0.3, 0.02, 4, 0.2, True, False)
    batch, agent = box_batch(ep_cost=35.0)
    run = TrainConfig(algo="ppo_lag", task="TinyCMDP-v0", total_steps=96, steps_per_epoch=96, cost_limit=LIMIT)
    config = PPOLagConfig(multiplier_rule="pid", pid_kp=0.1, pid_ki=0.01, pid_kd=0.0, pid_delta_p_ema_alpha=0.0,
                          lagrangian_init=0.0, update_iters=1, minibatch_size=32)
    metrics = PPOLag(agent, config, run).update(batch)
    assert metrics["multiplier"] == pytest.approx(1.1, abs=1e-12)  # kp 10 + ki 10, the hand-worked step above
    trpo = algorithm_class("trpo_lag")
    metrics = trpo(agent, TRPOLagConfig(multiplier_rule="pid", pid_kp=0.1, pid_ki=0.01, pid_kd=0.0,
                                        pid_delta_p_ema_alpha=0.0, lagrangian_init=0.0),
                   dataclasses.replace(run, algo="trpo_lag")).update(batch)
    assert metrics["multiplier"] == pytest.approx(1.1, abs=1e-12)


def test_ppo_lag_with_the_pid_rule_is_cppo_pid_update_for_update():
    """PPO-L with the pid rule and the default (combined) clip is CPPO-PID with its sum norm: four updates on
    batches of changing episode cost give the same multipliers and the same parameters, bit for bit. Fails
    if PPO-L mixed the advantages differently under the pid rule, or its multiplier saw another cost."""
    settings = dict(GAINS, update_iters=2, minibatch_size=32)
    run = TrainConfig(algo="ppo_lag", task="TinyCMDP-v0", total_steps=96, steps_per_epoch=96, cost_limit=LIMIT)
    batch, agent = box_batch()
    twin_agent = copy.deepcopy(agent)
    ours = PPOLag(agent, PPOLagConfig(multiplier_rule="pid", **settings), run)
    theirs = CPPOPID(twin_agent, CPPOPIDConfig(**settings), dataclasses.replace(run, algo="cppo_pid"))
    seen = []
    for cost in (40.0, 33.0, 18.0, 29.0):
        fixed = dataclasses.replace(batch, episodes=EpisodeStats(ret=1.0, cost=cost, length=10.0,
                                                                 discounted_cost=cost / 2, count=5))
        torch.manual_seed(7)
        a = ours.update(fixed)
        torch.manual_seed(7)
        b = theirs.update(fixed)
        assert a["multiplier"] == b["multiplier"]
        seen.append(a["multiplier"])
        for p, q in zip(agent.parameters(), twin_agent.parameters(), strict=True):
            assert torch.equal(p, q)
    assert len(set(seen)) == 4


def test_gains_of_a_rule_that_is_off_and_a_rate_the_pid_rule_ignores_are_refused():
    """A PID gain with the adam or projected rule, and ``--lagrangian-lr`` with the pid rule, would be silently
    ignored: both are refused, naming the setting and the valid choice; a bad gain is refused by name."""
    for name in PID_GAIN_SETTINGS:
        default = PIDGains.__dataclass_fields__[name].default
        with pytest.raises(BadInputError, match=name.replace("_", "-")):
            PPOLagConfig(**{name: default + 1}).validate()
    with pytest.raises(BadInputError, match="pid-ki"):
        PPOLagConfig(multiplier_rule="pid", lagrangian_lr=0.01).validate()
    with pytest.raises(BadInputError, match="d_delay"):
        TRPOLagConfig(multiplier_rule="pid", pid_d_delay=0).validate()
    with pytest.raises(BadInputError, match="pid_delta_p_ema_alpha"):
        PPOLagConfig(multiplier_rule="pid", pid_delta_p_ema_alpha=1.0).validate()
    with pytest.raises(BadInputError, match="valid: adam, pid, projected"):
        PPOLagConfig(multiplier_rule="pi").validate()


@pytest.mark.parametrize("algo", ["ppo_lag", "trpo_lag"])
def test_the_pid_state_survives_a_state_dict_round_trip(algo):
    """After two updates, a fresh instance loaded from the (deep-copied) state continues exactly: the same
    third update, multiplier and parameters. Fails if the integral, an EMA or the derivative's cost history
    were left out of the state (the derivative window is 3 updates, so the history matters)."""
    cls = algorithm_class(algo)
    extra = dict(update_iters=2, minibatch_size=16) if algo == "ppo_lag" else {}
    cfg = cls.Config(multiplier_rule="pid", **GAINS, **extra)
    run = TrainConfig(algo=algo, task="TinyCMDP-v0", total_steps=96, steps_per_epoch=96, cost_limit=LIMIT)
    batch, agent = box_batch(ep_cost=40.0)
    first = cls(agent, cfg, run)
    first.update(batch)
    first.update(dataclasses.replace(batch, episodes=EpisodeStats(1.0, 12.0, 10.0, 6.0, 5)))
    twin_agent = copy.deepcopy(agent)
    twin = cls(twin_agent, cfg, run)
    twin.load_state_dict(copy.deepcopy(first.state_dict()))
    fresh = cls(copy.deepcopy(agent), cfg, run)  # the same weights, the multiplier's state lost
    torch.manual_seed(3)
    a = first.update(batch)
    torch.manual_seed(3)
    b = twin.update(batch)
    assert a.keys() == b.keys()
    for key in a:  # every column but the timings; NaN columns (TRPO's unused ones) as NaN
        if not key.startswith("time_"):
            assert a[key] == b[key] or (a[key] != a[key] and b[key] != b[key]), key
    assert fresh.update(batch)["multiplier"] != a["multiplier"]
    for p, q in zip(agent.parameters(), twin_agent.parameters(), strict=True):
        assert torch.equal(p, q)


def test_a_resumed_run_continues_the_pid_multiplier(tmp_path):
    """A 2-epoch PPO-L run with the pid rule, resumed to 3 epochs: the resumed run keeps the rule (from its
    config.json), and epoch 3's multiplier is the epoch-2 checkpoint's PID state stepped once on epoch 3's
    measured cost, not a fresh controller's step (it would be if the trainer dropped the multiplier's state)."""
    tiny = dict(algo="ppo_lag", task="TinyCMDP-v0", steps_per_epoch=400, num_envs=4, hidden=(8,),
                cost_limit=2.0, checkpoint_every=1, tensorboard=False, progress_bar=False, out=str(tmp_path / "r"))
    settings = dict(multiplier_rule="pid", pid_kp=0.1, pid_ki=0.05, pid_kd=0.05, pid_d_delay=2,
                    pid_delta_p_ema_alpha=0.5, pid_delta_d_ema_alpha=0.5, lagrangian_init=0.1, update_iters=2)
    run_dir = train(TrainConfig(total_steps=800, **tiny), PPOLagConfig(**settings))
    _, cli_algo = _parse(["--algo", "ppo_lag", "--out", str(run_dir), "--resume"])  # what --resume reads back
    assert cli_algo == PPOLagConfig(**settings)
    train(TrainConfig(total_steps=1200, **tiny), cli_algo, resume=True)
    saved = dict(list_checkpoints(run_dir))
    after2 = load_checkpoint(saved[2])["algorithm"]["multiplier"]
    after3 = load_checkpoint(saved[3])["algorithm"]["multiplier"]
    assert after2["kind"] == after3["kind"] == "pid"
    with open(run_dir / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    cost3 = float(rows[2]["ep_cost"])
    continued = PPOLagConfig(**settings).make_multiplier()
    continued.load_state_dict(after2)
    expected = continued.update(cost3, 2.0)
    assert float(rows[2]["multiplier"]) == expected == after3["lam"]
    assert PPOLagConfig(**settings).make_multiplier().update(cost3, 2.0) != expected
