"""The rollout's in-place fast paths against the plain computations they replace, bit for bit: a fixed seed's
progress.csv depends on every bit of the per-step numbers (docs/speed.md, "The rollout's step")."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from cmdp.envs import check_finite_costs, step_cost_matrix
from cmdp.errors import NonFiniteError
from cmdp.policies import IdentityNormalizer, RunningNormalizer, make_actor_critic
from cmdp.policies.numpy_policy import NumpyPolicy
from cmdp.rollout import Collector, RunningEpisodes


def _policy(hidden, m, activation="tanh"):
    space = gym.spaces.Box(-np.inf, np.inf, (5,), np.float64)
    agent = make_actor_critic(space, gym.spaces.Box(-1, 1, (3,), np.float32), hidden=hidden, n_costs=m,
                              activation=activation)
    with torch.no_grad():
        agent.actor.log_std.copy_(torch.tensor([0.3, -0.5, 0.1]))
        for p in agent.parameters():
            p.add_(0.1 * torch.randn_like(p))
    return NumpyPolicy(agent)


@pytest.mark.parametrize(("hidden", "m", "activation"), [
    ((), 1, "tanh"), ((8,), 1, "tanh"), ((16, 16), 1, "tanh"), ((16, 16), 2, "tanh"), ((16, 16, 16), 3, "relu"),
    ((16, 16), 1, "elu")])
def test_step_into_equals_step_bit_for_bit(hidden, m, activation):
    """Catches ``step_into`` (pre-allocated layer buffers, ``out=`` matmuls) departing from ``step`` by a bit,
    a buffer reused across steps leaking the previous step's numbers (the stored records must not alias the
    layer buffers), a wrong row / column for the value heads, buffers of one row count used for another, and a
    plan keeping the weights of an earlier epoch after ``refresh``."""
    torch.manual_seed(0)
    policy = _policy(hidden, m, activation)
    T = 6
    for E in (2, 1, 2, 4, 2):
        if E == 4:  # the next epoch's weights: the plans of the last epoch must not be reused
            with torch.no_grad():
                for p in policy.agent.parameters():
                    p.add_(0.1 * torch.randn_like(p))
            policy.refresh()
        policy.begin_epoch(torch.randn(T, E, 3).numpy())
        obs = torch.randn(T, E, 5).numpy()
        act, mean = np.zeros((T, E, 3), np.float32), np.zeros((T, E, 3), np.float32)
        val, val_c = np.zeros((T, E)), np.zeros((T, E, m))
        for t in range(T):
            policy.step_into(obs[t], t, act[t], mean[t], val[t], val_c[t])
        for t in range(T):
            a, mu, v, vc = policy.step(obs[t], t)
            np.testing.assert_array_equal(act[t], a)
            np.testing.assert_array_equal(mean[t], mu)
            np.testing.assert_array_equal(val[t], v)
            np.testing.assert_array_equal(val_c[t], np.asarray(vc).reshape(E, m))
    # a float64 observation takes the plain forward (the buffers are float32)
    obs64 = np.random.default_rng(0).normal(size=(2, 5))
    policy.begin_epoch(torch.randn(1, 2, 3).numpy())
    a64 = np.zeros((2, 3), np.float32)
    policy.step_into(obs64, 0, a64, np.zeros((2, 3), np.float32), np.zeros(2), np.zeros((2, m)))
    np.testing.assert_array_equal(a64, policy.step(obs64, 0)[0].astype(np.float32))


def _plain_merge(norm: RunningNormalizer, mean, var, count):
    """The parallel-variance merge as the formula reads (the normaliser's arithmetic before its work arrays)."""
    total = norm.count + count
    delta = mean - norm.mean
    m2 = norm.var * norm.count + var * count + delta**2 * norm.count * count / total
    norm.mean = norm.mean + delta * count / total
    norm.var = m2 / total
    norm.count = total


def test_update_merge_and_normalize_into_equal_the_plain_formulas_bit_for_bit():
    """Catches the work-array update / merge reordering a product or sum of the parallel-variance formula (one
    bit off changes a fixed seed's run), a work array of one batch shape reused for another, the merge
    aliasing the caller's arrays (``mean`` / ``var`` kept by reference and overwritten at the next update), and
    ``normalize(out=)`` rounding or clipping (infinities, NaN) differently from ``normalize``."""
    rng = np.random.default_rng(2)
    fast, plain = RunningNormalizer((11,)), RunningNormalizer((11,))
    for step in range(300):
        batch = rng.normal(rng.normal(size=11), 3.0, size=(1 + step % 3, 11)) * 10.0 ** rng.integers(-3, 4)
        kept_mean = fast.mean
        fast.update(batch)
        _plain_merge(plain, batch.mean(axis=0), batch.var(axis=0), float(batch.shape[0]))
        np.testing.assert_array_equal(fast.mean, plain.mean)
        np.testing.assert_array_equal(fast.var, plain.var)
        assert fast.count == plain.count
        assert fast.mean is not kept_mean  # the statistics are new arrays, as before (no one's view changes)
        out = np.full(batch.shape, np.nan, np.float32)
        assert fast.normalize(batch, out=out) is out
        np.testing.assert_array_equal(out, plain.normalize(batch))
        np.testing.assert_array_equal(fast.normalize(batch.astype(np.float32), out=out),
                                      plain.normalize(batch.astype(np.float32)))
    odd = np.array([[np.inf, -np.inf, np.nan, 1e300, 0.0, 1.0, -1.0, 2.0, 3.0, 4.0, 5.0]])
    np.testing.assert_array_equal(fast.normalize(odd, out=np.zeros((1, 11), np.float32)), plain.normalize(odd))
    ident = IdentityNormalizer((11,))
    odd = odd[:, [0, 1, 2, 4, 5]]  # (1e300 overflows the float32 cast, with a warning)
    np.testing.assert_array_equal(ident.normalize(odd, out=np.zeros((1, 5), np.float32)), ident.normalize(odd))


def test_running_episodes_add_equals_the_plain_sums_bit_for_bit():
    """Catches the work-array ``add`` discounting with the wrong power of gamma (length before / after the
    step), broadcasting the per-env discount over the wrong axis, or a reused work array carried between steps."""
    rng = np.random.default_rng(3)
    E, m, gamma = 3, 2, 0.97
    eps = RunningEpisodes(E, m, gamma)
    ret, cost, disc, length = np.zeros(E), np.zeros((E, m)), np.zeros((E, m)), np.zeros(E, dtype=np.int64)
    for _ in range(200):
        r, c = rng.normal(size=E), rng.exponential(size=(E, m))
        eps.add(r, c)
        disc += c * (gamma ** length)[:, None]
        ret += r
        cost += c
        length += 1
        ended = rng.random(E) < 0.1
        closed = eps.close(ended)
        assert len(closed) == int(ended.sum())
        for i, ep in zip(np.flatnonzero(ended), closed, strict=True):
            assert ep[:4] == (ret[i], cost[i].sum(), float(length[i]), disc[i].sum())
            ret[i], cost[i], disc[i], length[i] = 0.0, 0.0, 0.0, 0
        np.testing.assert_array_equal(eps.disc_cost, disc)
        np.testing.assert_array_equal(eps.ret, ret)


def test_cost_matrix_into_a_buffer_and_the_epoch_check():
    """Catches ``step_cost_matrix(out=, any_done=, check=False)`` differing from the plain call (a stale
    ``final_info`` read when no episode ended, a column left from an earlier step), and the epoch-wide check
    missing a non-finite cost or naming the wrong key."""
    done = np.array([False, True, False, True])
    infos = {"a": np.array([1.0, 2.0, 3.0, 4.0]), "_a": np.array([True, True, False, True]),
             "b": np.array([1, 0, 1, 1]),
             "final_info": {"a": np.array([0.0, 7.0, 0.0, 8.0]), "c": np.array([0.0, 5.0, 0.0, 6.0])}}
    keys = ("a", "b", "c", "missing")
    buf = np.zeros((3, 4, 4))
    for t, d in enumerate((done, np.zeros(4, dtype=bool), done)):
        out = step_cost_matrix(infos, d, keys, out=buf[t], any_done=bool(d.any()), check=False)
        assert out is buf[t] or np.shares_memory(out, buf[t])
        np.testing.assert_array_equal(buf[t], step_cost_matrix(infos, d, keys))
    check_finite_costs(buf, keys)
    buf[1, 2, 1] = np.inf
    with pytest.raises(NonFiniteError, match="'b'"):
        check_finite_costs(buf, keys)


class NanReward(gym.Env):
    """Reward NaN at step 4 of every episode, finite otherwise."""

    observation_space = gym.spaces.Box(-100, 100, (1,), np.float64)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0]), {}

    def step(self, action):
        self.t += 1
        return np.array([float(self.t)]), (np.nan if self.t == 4 else 0.0), False, self.t == 10, {"cost": 0.0}


def test_a_non_finite_reward_is_still_refused():
    """Catches the once-per-epoch check letting a NaN reward through (the per-step check it replaces
    refused it), and naming the wrong step."""
    envs = gym.vector.SyncVectorEnv([NanReward] * 2, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, hidden=(4,))
    collector = Collector(envs, agent, RunningNormalizer((1,)), 0.9, 0.9, 0.9, seed=0)
    with pytest.raises(NonFiniteError, match="reward from the environment at step 3"):
        collector.collect(6)


@pytest.mark.parametrize(("activation", "m"), [("tanh", 1), ("tanh", 2), ("relu", 1), ("elu", 3)])
def test_critic_values_equal_agent_values_bit_for_bit(activation, m):
    """Catches the module-free value path of ended episodes (``CriticValues``) skipping a layer or a bias,
    using the wrong activation, squeezing an m-head output, or reading weights copied at construction
    instead of the live parameters (which the update changes every epoch)."""
    from cmdp.rollout import CriticValues

    space = gym.spaces.Box(-np.inf, np.inf, (5,), np.float64)
    agent = make_actor_critic(space, gym.spaces.Box(-1, 1, (3,), np.float32), hidden=(16, 16), n_costs=m,
                              activation=activation)
    values = CriticValues.of(agent)
    assert values is not None
    for rows in (1, 2, 7):
        with torch.no_grad():
            for p in agent.parameters():
                p.add_(0.1 * torch.randn_like(p))
        obs = torch.randn(rows, 5)
        for fast, plain in zip(values(obs), agent.values(obs), strict=True):
            assert fast.shape == plain.shape
            torch.testing.assert_close(fast, plain, rtol=0, atol=0)
