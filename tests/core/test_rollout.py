"""The collector: truncation bootstraps from the NORMALISED final observation, termination from nothing, and the
cost of an episode's last step (which the vector env moves into final_info) is counted."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from cmdp.policies import RunningNormalizer, make_actor_critic
from cmdp.rollout import Collector


class Counter(gym.Env):
    """obs = [t]; reward 0; cost 1 on the last step of an episode; ends at t == length (truncated or terminated)."""

    observation_space = gym.spaces.Box(-100, 100, (1,), np.float64)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, length: int = 3, terminate: bool = False):
        self.length, self.terminate = length, terminate

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0]), {}

    def step(self, action):
        self.t += 1
        end = self.t == self.length
        return np.array([float(self.t)]), 0.0, end and self.terminate, end and not self.terminate, {
            "cost": 1.0 if end else 0.0}


class FixedNormalizer(RunningNormalizer):
    def __init__(self):
        super().__init__((1,))
        self.mean[:] = 1.0
        self.var[:] = 4.0 - self.eps

    def update(self, batch):
        pass


def make_collector(terminate: bool, gamma=0.5):
    envs = gym.vector.SyncVectorEnv([lambda: Counter(3, terminate)] * 2,
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    # no hidden layer: each critic is one Linear layer, set to V(obs) = obs
    agent = make_actor_critic(envs.single_observation_space, envs.single_action_space, hidden=())
    with torch.no_grad():
        for critic in (agent.reward_critic, agent.cost_critic):
            critic.net[0].weight.fill_(1.0)
            critic.net[0].bias.zero_()
    return Collector(envs, agent, FixedNormalizer(), gamma=gamma, lam=0.0, lam_c=0.0, seed=0)


@pytest.mark.parametrize("terminate", [False, True])
def test_bootstrap_at_episode_end(terminate):
    gamma = 0.5
    batch = make_collector(terminate, gamma).collect(6)
    ret = batch.ret.reshape(6, 2)[:, 0].numpy()
    # steps 0..2 are one episode; step 2 ends it with final obs [3] -> normalised (3 - 1) / 2 = 1
    expected_last = 0.0 if terminate else gamma * 1.0
    assert ret[2] == pytest.approx(expected_last, abs=1e-6)
    assert ret[2] != pytest.approx(gamma * 3.0)  # not the raw final observation
    # within the episode: r + gamma V(next normalised obs): next obs of step 0 is [1] -> 0
    assert ret[0] == pytest.approx(gamma * 0.0, abs=1e-6)
    assert ret[1] == pytest.approx(gamma * 0.5, abs=1e-6)


def test_last_step_cost_is_counted_and_episode_statistics():
    batch = make_collector(False).collect(6)
    assert batch.episodes.count == 4
    assert batch.episodes.cost == pytest.approx(1.0)
    assert batch.episodes.length == pytest.approx(3.0)
    assert batch.episodes.discounted_cost == pytest.approx(0.5**2)
    # every third cost-return target carries the unit cost of the last step
    ret_c = batch.ret_c.reshape(6, 2)[:, 0].numpy()
    assert ret_c[2] == pytest.approx(1.0 + 0.5 * 1.0, abs=1e-6)


def test_batch_shapes_and_old_params():
    batch = make_collector(False).collect(5)
    assert batch.obs.shape == (10, 1) and batch.act.shape == (10, 1) and batch.logp.shape == (10,)
    dist = make_collector(False).agent.actor.distribution_from_params(batch.old_params)
    assert dist.batch_shape == (10,)
    assert torch.isclose(batch.adv.mean(), torch.tensor(0.0), atol=1e-5)


def test_stacked_policy_step_equals_actor_critic_step():
    collector = make_collector(False)
    collector.agent = make_actor_critic(collector.envs.single_observation_space,
                                        collector.envs.single_action_space)
    from cmdp.policies.stacked import StackedMLP

    agent = collector.agent
    collector.stack = StackedMLP([agent.actor.net, agent.reward_critic.net, agent.cost_critic.net])
    obs = torch.randn(5, 1)
    torch.manual_seed(0)
    stacked = collector._policy_step(obs)
    torch.manual_seed(0)
    plain = agent.step(obs)
    for a, b in zip(stacked, plain, strict=True):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize(("hidden", "m"), [((), 1), ((8,), 1), ((16, 16), 1), ((16, 16), 2)])
def test_numpy_policy_step_equals_actor_critic(hidden, m):
    """Catches the numpy rollout policy drifting from the torch modules (a wrong layer, a missing bias, the
    log-std or log-prob constant): with the same standard-normal noise it gives the action mu + sigma noise,
    Independent(Normal)'s log-prob of that action and both critics' values, to float32 rounding."""
    from cmdp.policies.numpy_policy import NumpyPolicy

    space = gym.spaces.Box(-np.inf, np.inf, (5,), np.float64)
    agent = make_actor_critic(space, gym.spaces.Box(-1, 1, (3,), np.float32), hidden=hidden, n_costs=m)
    with torch.no_grad():
        agent.actor.log_std.copy_(torch.tensor([0.3, -0.5, 0.1]))
        for p in agent.parameters():
            p.add_(0.1 * torch.randn_like(p))
    policy = NumpyPolicy(agent)
    obs = torch.randn(4, 5)
    noise = torch.randn(4, 3)
    policy.begin_epoch(noise.numpy()[None])
    act, mean, v, vc = policy.step(obs.numpy(), 0)
    logp = policy.log_prob(act, mean)
    dist = agent.actor.distribution(obs)
    expected_act = dist.mean + dist.stddev * noise
    np.testing.assert_allclose(act, expected_act.detach().numpy(), atol=1e-6)
    np.testing.assert_allclose(logp, dist.log_prob(torch.from_numpy(act)).detach().numpy(), atol=1e-5)
    v_ref, vc_ref = agent.values(obs)
    np.testing.assert_allclose(v, v_ref.numpy(), atol=1e-6)
    np.testing.assert_allclose(vc, vc_ref.numpy(), atol=1e-6)


def test_fast_collect_stores_the_actions_log_probs():
    """Catches the fast rollout path storing a log-prob of a different action or policy than it took: every
    stored logp equals the collecting policy's log-prob of the stored action (the PPO ratio starts at 1)."""
    collector = make_collector(False)
    assert collector.fast is not None
    batch = collector.collect(6)
    dist = collector.agent.actor.distribution_from_params(batch.old_params)
    np.testing.assert_allclose(batch.logp.numpy(), dist.log_prob(batch.act).numpy(), atol=1e-5)
    assert float(batch.act.std()) > 0.1  # actions were sampled, not the mean


def test_numpy_policy_epoch_log_probs_equal_step_by_step_ones():
    """Catches the epoch-at-once log-probs (and sigma * noise formed for the whole epoch) differing from one
    call per step, the arithmetic of the rollout before: bit for bit, so a fixed seed's run is unchanged."""
    from cmdp.policies.numpy_policy import NumpyPolicy

    space = gym.spaces.Box(-np.inf, np.inf, (5,), np.float64)
    agent = make_actor_critic(space, gym.spaces.Box(-1, 1, (3,), np.float32), hidden=(16, 16))
    with torch.no_grad():
        agent.actor.log_std.copy_(torch.tensor([0.3, -0.5, 0.1]))
    policy = NumpyPolicy(agent)
    T, E = 50, 2
    noise = torch.randn(T, E, 3).numpy()
    obs = torch.randn(T, E, 5).numpy()
    policy.begin_epoch(noise)
    acts, means = zip(*(policy.step(obs[t], t)[:2] for t in range(T)), strict=True)
    epoch_logp = policy.log_prob(np.stack(acts), np.stack(means))
    for t in range(T):  # the per-step formulas of the rollout before
        mean = policy.forward(obs[t])[0, :, :3]
        act = (mean + policy.std * noise[t]).astype(np.float32)
        z = (act - mean) / policy.std
        logp = (-0.5 * np.einsum("ij,ij->i", z, z) - policy.logp_const).astype(np.float32)
        np.testing.assert_array_equal(acts[t], act)
        np.testing.assert_array_equal(epoch_logp[t], logp)


def test_step_cost_matrix_equals_step_costs_per_key():
    """Catches the one-pass cost matrix departing from ``step_costs`` key by key: masked entries (``_key``),
    the cost of an ended episode's last step in ``final_info``, a key missing from the step, a key given only
    by ``final_info``, and a non-finite cost named by its key."""
    from cmdp.envs import step_cost_matrix, step_costs

    done = np.array([False, True, False, True])
    infos = {"a": np.array([1.0, 2.0, 3.0, 4.0]), "_a": np.array([True, True, False, True]),
             "b": np.array([1, 0, 1, 1]),
             "final_info": {"a": np.array([0.0, 7.0, 0.0, 8.0]), "c": np.array([0.0, 5.0, 0.0, 6.0])}}
    keys = ("a", "b", "c", "missing")
    expected = np.stack([step_costs(infos, done, k) for k in keys], axis=1)
    np.testing.assert_array_equal(step_cost_matrix(infos, done, keys), expected)
    not_done = np.zeros(4, dtype=bool)
    np.testing.assert_array_equal(step_cost_matrix(infos, not_done, keys),
                                  np.stack([step_costs(infos, not_done, k) for k in keys], axis=1))
    with pytest.raises(FloatingPointError, match="'b'"):
        step_cost_matrix({"a": np.ones(4), "b": np.array([0.0, np.nan, 0.0, 0.0])}, not_done, ("a", "b"))


@pytest.mark.parametrize("m", [1, 2])
def test_stacked_output_readers(m):
    """Catches the one reader of a stacked output taking the wrong rows or columns: the actor's distribution
    from row 0's first columns, the value from row 1, the cost value(s) from row 2, for torch and numpy."""
    from cmdp.policies.stacked import actor_distribution, critic_values

    space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)
    agent = make_actor_critic(space, gym.spaces.Box(-1, 1, (2,), np.float32), hidden=(8,), n_costs=m)
    obs = torch.randn(6, 4)
    with torch.no_grad():
        width = 3  # the actor's 2 columns, padded
        out = torch.zeros(3, 6, width)
        out[0, :, :2] = agent.actor.net(obs)
        out[1, :, :1] = agent.reward_critic.net(obs)
        out[2, :, :m] = agent.cost_critic.net(obs)
        dist, plain = actor_distribution(agent.actor, out, 2), agent.actor.distribution(obs)
        torch.testing.assert_close(dist.mean, plain.mean, rtol=0, atol=0)
        torch.testing.assert_close(dist.stddev, plain.stddev, rtol=0, atol=0)
        for values in (critic_values(out, m), critic_values(out.numpy(), m)):
            np.testing.assert_array_equal(values[0], agent.reward_critic(obs).numpy())
            np.testing.assert_array_equal(values[1], agent.cost_critic(obs).numpy())
