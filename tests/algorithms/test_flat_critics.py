"""FlatCriticFitter (the second-order methods' critic fitting on the flat engine's parts) against
second_order.CriticFitter (autograd and torch.optim.Adam) on the same batch and minibatches; checkpoints of
either fitter read by the other (or refused); which fitter each algorithm gets per --engine; and --engine
autograd keeping the progress.csv of cmdp before the flat fitter."""

from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import types

import gymnasium as gym
import numpy as np
import pytest
import torch
from _fixed_batches import box_batch

from cmdp.algorithms import algorithm_class
from cmdp.algorithms.flat_critics import FlatCriticFitter
from cmdp.algorithms.second_order import CriticFitter
from cmdp.batch import Batch, EpisodeStats
from cmdp.cli import main
from cmdp.config import TrainConfig, build
from cmdp.errors import BadInputError
from cmdp.policies import Critic, make_actor_critic


def agent_and_batch(n_costs: int, n: int = 500, seed: int = 0):
    torch.manual_seed(seed)
    agent = make_actor_critic(gym.spaces.Box(-1, 1, (6,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32),
                              (16, 16), n_costs=n_costs)
    obs = torch.randn(n, 6)
    shape = (n,) if n_costs == 1 else (n, n_costs)
    batch = Batch(obs=obs, act=torch.randn(n, 2), logp=torch.zeros(n), old_params=torch.zeros(n, 4),
                  adv=torch.zeros(n), adv_c=torch.zeros(shape), ret=3 * torch.randn(n) + 1,
                  ret_c=2 * torch.randn(shape), episodes=EpisodeStats(0.0, 0.0, 1.0, 0.0, 1))
    return agent, batch


def params(agent) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for m in (agent.reward_critic, agent.cost_critic)
                      for p in m.parameters()])


@pytest.mark.parametrize("n_costs", [1, 2])
@pytest.mark.parametrize("l2", [0.0, 1e-3])
def test_flat_critic_fitter_follows_the_autograd_fitter(n_costs, l2):
    """Catches a wrong critic gradient (a missing 2 / B, the m-head cost critic's columns, the L2 term),
    other minibatches than CriticFitter's, or Adam state that does not carry from one fit to the next."""
    config = types.SimpleNamespace(critic_lr=1e-3, critic_minibatch=128, critic_iters=3, critic_l2=l2)
    agent_a, batch = agent_and_batch(n_costs)
    agent_b, _ = agent_and_batch(n_costs)
    start = params(agent_a)
    plain = CriticFitter(agent_a, config, torch.Generator().manual_seed(1))
    flat = FlatCriticFitter(agent_b, config, torch.Generator().manual_seed(1))
    assert FlatCriticFitter.supports(agent_b)
    for _ in range(2):  # two fits: Adam's moments and step count carry over
        losses_a, losses_b = plain.fit(batch), flat.fit(batch)
        for key in ("loss_v", "loss_vc"):
            assert losses_b[key] == pytest.approx(losses_a[key], rel=1e-5)
    moved = (params(agent_a) - start).abs().max()
    assert moved > 1e-3  # 24 Adam steps of lr 1e-3 moved the weights
    torch.testing.assert_close(params(agent_b), params(agent_a), rtol=0, atol=2e-5 * float(moved))


# ---------------------------------------------------------------- checkpoints, fitter level


def _fitter_agent(n_costs: int, hidden: tuple[int, ...]):
    torch.manual_seed(0)
    return make_actor_critic(gym.spaces.Box(-1, 1, (6,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32),
                             hidden, n_costs=n_costs)


@pytest.mark.parametrize(("n_costs", "hidden"), [(1, (16, 16)), (2, (16, 16)), (3, (12,)), (2, ())])
def test_torch_adam_state_converts_into_the_flat_fitter(n_costs, hidden):
    """Catches a mis-mapped conversion of CriticFitter's torch.optim.Adam state (what every checkpoint before
    the flat fitter holds) into the flat layout: a weight moment not transposed (the 16 x 16 layers would take
    it silently), the two critics swapped, the m-head cost critic's columns put in the reward critic's padding,
    or the step count (Adam's bias correction) lost. The next fit from the converted state equals CriticFitter's
    own next fit to float32 rounding, while the same fit from fresh moments is visibly off (the test can tell)."""
    config = types.SimpleNamespace(critic_lr=3e-3, critic_minibatch=128, critic_iters=2, critic_l2=1e-3)
    _, batch = agent_and_batch(n_costs)
    agent_a = _fitter_agent(n_costs, hidden)
    plain = CriticFitter(agent_a, config, torch.Generator().manual_seed(1))
    plain.fit(batch)
    saved, generator_state = copy.deepcopy(plain.state_dict()), plain.generator.get_state()
    start = params(agent_a)
    agent_state = copy.deepcopy(agent_a.state_dict())
    plain.fit(batch)  # the reference: CriticFitter's next fit
    reference = params(agent_a)
    moved = float((reference - start).abs().max())
    errors = {}
    for convert in (True, False):
        agent_b = _fitter_agent(n_costs, hidden)
        agent_b.load_state_dict(agent_state)
        flat = FlatCriticFitter(agent_b, config, torch.Generator().manual_seed(1))
        flat.generator.set_state(generator_state)  # the same minibatches as the reference's next fit
        if convert:
            flat.load_state_dict(copy.deepcopy(saved))
            assert flat.adam.steps == 2 * 4  # 2 passes x 4 minibatches (500 samples, 128 per minibatch)
        flat.fit(batch)
        errors[convert] = float((params(agent_b) - reference).abs().max())
    assert errors[True] <= 2e-5 * moved, errors
    assert errors[False] > 20 * errors[True] + 1e-6, errors  # fresh moments: the comparison can fail


def test_torch_adam_state_saved_before_any_step_gives_fresh_moments():
    """Catches the conversion failing on (or inventing moments from) the state of an Adam that never stepped,
    which a checkpoint written before the first update holds, and refuses an optimiser of other networks."""
    agent = _fitter_agent(1, (8,))
    config = types.SimpleNamespace(critic_lr=1e-3, critic_minibatch=64, critic_iters=1, critic_l2=0.0)
    flat = FlatCriticFitter(agent, config, torch.Generator().manual_seed(0))
    flat.load_state_dict(CriticFitter(agent, config, torch.Generator()).state_dict())
    assert flat.adam.steps == 0 and not flat.adam.exp_avg.any() and not flat.adam.exp_avg_sq.any()
    other = CriticFitter(_fitter_agent(1, (8, 8)), config, torch.Generator())
    with pytest.raises(BadInputError, match="other networks"):
        flat.load_state_dict(other.state_dict())


# ---------------------------------------------------------------- the algorithms: wiring and checkpoints


def algorithm(algo: str, engine: str | None = None, agent=None, **settings):
    """(algorithm, batch): ``algo`` on box_batch's Gaussian agent (or ``agent``), with its Config's defaults
    but short critic fitting, and ``engine`` if given."""
    batch, fresh = box_batch(n=300)
    cls = algorithm_class(algo)
    values = {"critic_iters": 3, "critic_minibatch": 64, **settings}
    if engine is not None:
        values["engine"] = engine
    train = TrainConfig(algo=algo, task="TinyCMDP-v0", seed=0, cost_limit=5.0)
    return cls(agent or fresh, build(cls.Config, values), train), batch


@pytest.mark.parametrize("algo", ["trpo", "trpo_lag", "cpo", "pcpo"])
def test_each_second_order_algorithm_gets_the_fitter_of_its_engine(algo):
    """Catches the wiring: the flat fitter by default and under --engine flat, CriticFitter under --engine
    autograd, and CriticFitter (not a crash or a wrong stack) for critics the flat stack cannot hold."""
    assert algorithm_class(algo).Config().engine == "flat"
    assert isinstance(algorithm(algo)[0].critics, FlatCriticFitter)
    assert isinstance(algorithm(algo, "flat")[0].critics, FlatCriticFitter)
    assert type(algorithm(algo, "autograd")[0].critics) is CriticFitter
    _, agent = box_batch(n=300)
    agent.cost_critic = Critic(5, (8, 8), "tanh")  # other hidden sizes than the reward critic's (8,)
    assert type(algorithm(algo, "flat", agent=agent)[0].critics) is CriticFitter


def test_engine_setting_is_validated_and_absent_from_the_multi_agent_trust_region_methods():
    """Catches a typo'd engine silently running the default, and HATRPO / MACPO offering an --engine that
    would do nothing (their per-agent critics are fitted by cmdp/multi_agent/critics.py's autograd Adam)."""
    with pytest.raises(BadInputError, match="engine"):
        algorithm_class("cpo").Config(engine="fast").validate()
    for algo in ("hatrpo", "macpo"):
        assert "engine" not in {f.name for f in dataclasses.fields(algorithm_class(algo).Config)}


def _update_metrics(alg, batch) -> dict:
    return {k: v for k, v in alg.update(batch).items() if not k.startswith("time") and k != "solve_time"}


@pytest.mark.parametrize("algo", ["cpo", "trpo_lag"])
def test_flat_fitter_run_resumes_bitwise_from_its_own_checkpoint(algo):
    """Catches flat-fitter state left out of the checkpoint (Adam's moments or step count, the generator):
    a fresh algorithm loaded from the state after one update makes the same next update bit for bit
    (every weight and every metric)."""
    alg, batch = algorithm(algo)
    alg.update(batch)
    state = copy.deepcopy(alg.state_dict())
    assert state["critic_optimizer"]["engine"] == "flat"
    twin, _ = algorithm(algo)
    twin.agent.load_state_dict(alg.agent.state_dict())
    twin.load_state_dict(state)
    want, got = _update_metrics(alg, batch), _update_metrics(twin, batch)
    assert got.keys() == want.keys()
    for key, value in want.items():
        assert (got[key] == value) or (got[key] != got[key] and value != value), key  # NaN equals NaN here
    for name, value in alg.agent.state_dict().items():
        assert torch.equal(twin.agent.state_dict()[name], value), name


def test_autograd_checkpoint_resumes_with_the_flat_fitter():
    """Catches a checkpoint of the autograd fitter (every cmdp before the flat one) not resuming under the
    default engine, or resuming with its Adam moments dropped: CPO's next update from it is the autograd
    engine's own next update, the actor bit for bit (the critics do not enter the policy step) and the
    critics to float32 rounding."""
    alg_a, batch = algorithm("cpo", "autograd")
    alg_a.update(batch)
    state = copy.deepcopy(alg_a.state_dict())
    assert "engine" not in state["critic_optimizer"]  # torch.optim.Adam's state_dict
    alg_f, _ = algorithm("cpo", "flat")
    alg_f.agent.load_state_dict(alg_a.agent.state_dict())
    alg_f.load_state_dict(state)
    start = params(alg_a.agent)
    alg_a.update(batch)
    alg_f.update(batch)
    for name, value in alg_a.agent.actor.state_dict().items():
        assert torch.equal(alg_f.agent.actor.state_dict()[name], value), name
    moved = float((params(alg_a.agent) - start).abs().max())
    assert moved > 1e-3
    torch.testing.assert_close(params(alg_f.agent), params(alg_a.agent), rtol=0, atol=2e-5 * moved)


def test_autograd_engine_refuses_a_flat_checkpoint():
    """Catches --engine autograd given a flat fitter's checkpoint crashing inside torch.optim.Adam (or loading
    nonsense) instead of saying what to do."""
    alg, batch = algorithm("cpo")
    alg.update(batch)
    state = alg.state_dict()
    other, _ = algorithm("cpo", "autograd")
    with pytest.raises(BadInputError, match="--engine flat"):
        other.load_state_dict(state)


# ---------------------------------------------------------------- --engine autograd keeps the old numbers

# sha256 of progress.csv without its timing columns (see _progress_hash) of the two runs below, recorded on main
# at 3364d41 (CriticFitter only, before the flat fitter), torch 2.13.0+cpu, numpy 2.4.6, clarabel 0.11.1.
RECORDED_TORCH = "2.13.0+cpu"
GOLDEN_RUNS = {
    "cpo_tiny": (["--task", "TinyCMDP-v0"], "6f2de8716ef87b9e528b9b0a966bec3af68fa0606fef20c16e561ddc7afcd7ad"),
    "cpo_fork": (["--task", "TwoCostFork-v0", "--cost-keys", "cost_a,cost_b", "--cost-limit", "0.5,0.5",
                  "--solver", "clarabel"], "4beb2000970731a1aec8f99ed5017503c7cdff5bdb44b107dd7369c3f9086b7a"),
}
COMMON = ["train", "--algo", "cpo", "--total-steps", "2000", "--steps-per-epoch", "500", "--num-envs", "2",
          "--seed", "3", "--no-tensorboard", "--no-progress-bar"]


# columns logged since the recording (their values are not part of the old arithmetic): left out of the hash
ADDED_COLUMNS = ("cost_optimism",)


def _progress_hash(path) -> str:
    """sha256 over progress.csv's rows without the wall-clock columns (time_*, solve_time, steps_per_s,
    wall_time) and the columns added since the recording (ADDED_COLUMNS), every other value as written."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, k in enumerate(rows[0])
            if not (k.startswith("time") or k in ("solve_time", "steps_per_s", "wall_time") or k in ADDED_COLUMNS)]
    h = hashlib.sha256()
    for row in rows:
        h.update(("\x1f".join(row[i] for i in keep) + "\n").encode())
    return h.hexdigest()


@pytest.mark.skipif(torch.__version__ != RECORDED_TORCH, reason="the golden hashes hold for the recorded torch")
@pytest.mark.parametrize("name", sorted(GOLDEN_RUNS))
def test_autograd_engine_reproduces_the_progress_csv_from_before_the_flat_fitter(name, tmp_path):
    """Catches --engine autograd not being the old arithmetic (the flat fitter used anyway, or any change to
    CriticFitter or the update around it): a fixed-seed CPO run, one constraint on TinyCMDP-v0 and two (a cost
    critic with 2 heads) on TwoCostFork-v0, writes the same progress.csv as cmdp before the flat fitter; the
    default engine's differs (float32 rounding of the flat fitter, docs/speed.md), so the hash can tell."""
    flags, golden = GOLDEN_RUNS[name]
    hashes = {}
    for engine in ("autograd", "flat"):
        out = tmp_path / engine
        assert main([*COMMON, *flags, "--engine", engine, "--out", str(out)]) == 0
        hashes[engine] = _progress_hash(out / "progress.csv")
    assert hashes["autograd"] == golden
    assert hashes["flat"] != golden
