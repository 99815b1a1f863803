"""Sampling one epoch from vector environments into a ``Batch``.

Per step: normalise the observation (and update the running statistics), one batched forward of the actor
and both critics, step the envs, read reward and the costs ``info[key]`` of each cost key (default ``"cost"``;
with m keys the cost critic has m heads, and GAE and the episode sums run per key). Episodes that end are
bootstrapped from the value of their *normalised* final observation on truncation, and from zero on termination.

Under torch.distributed every rank samples its own envs, and three things are pooled over the ranks so that
every rank computes the same numbers: the observation statistics (every rank's observations, merged in
blocks of steps in rank order, so all ranks normalise identically: ``StatisticsExchange``), the advantage
standardisation (mean and std over all ranks' samples) and the episode statistics (means over all ranks'
finished episodes, so c and the multiplier are the same everywhere).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cmdp import distributed
from cmdp.advantages import gae
from cmdp.batch import Batch, EpisodeStats
from cmdp.envs import check_finite_costs, final_observations, step_cost_matrix
from cmdp.errors import BadInputError, NonFiniteError
from cmdp.policies import ActorCritic, IdentityNormalizer, RunningNormalizer
from cmdp.policies.networks import Critic
from cmdp.policies.numpy_policy import NumpyPolicy
from cmdp.policies.stacked import StackedMLP, actor_distribution, critic_values

# return, cost, length, discounted cost; with m > 1 cost keys the two costs are sums over the keys and the m
# per-key costs and then the m per-key discounted costs follow (4 + 2m entries)
Episode = tuple[float, ...]
# Steps per exchange of observation statistics between ranks. Exchanging every step holds the ranks together:
# on a busy 2-core machine 2 ranks' 4000-step Hopper rollout took 4.4-9.5 s so, 2.9-4.0 s exchanging every 16
# steps and 2.6-3.4 s with no exchange at all (normalisation off).
EXCHANGE_EVERY = 16


@dataclass
class EpochBuffers:
    """One epoch's per-step records, allocated once per epoch: ``T`` steps of ``E`` envs and ``m`` costs."""

    obs: np.ndarray  # [T, E, *obs_shape] float32, normalised
    act: np.ndarray  # [T, E, A] float32 (Box) or [T, E] int64 (Discrete)
    logp: np.ndarray  # [T, E] float32, log pi(a|s) of the collecting policy
    rew: np.ndarray  # [T, E]
    cost: np.ndarray  # [T, E, m]
    val: np.ndarray  # [T, E]
    val_c: np.ndarray  # [T, E, m]
    terminated: np.ndarray  # [T, E] bool
    done: np.ndarray  # [T, E] bool: terminated or truncated
    final_val: np.ndarray  # [T, E]: V of the final observation where an episode ended at step t
    final_val_c: np.ndarray  # [T, E, m]
    mean: np.ndarray | None = None  # [T, E, A] the actor's means (the numpy policy; log-probs after the epoch)
    finished: list[Episode] = field(default_factory=list)  # the episodes finished this epoch, in order

    @classmethod
    def allocate(cls, T: int, E: int, m: int, obs_shape: tuple[int, ...], act_shape: tuple[int, ...],
                 act_dtype: type, means: bool = False) -> EpochBuffers:
        return cls(obs=np.zeros((T, E, *obs_shape), dtype=np.float32), act=np.zeros((T, E, *act_shape), act_dtype),
                   logp=np.zeros((T, E), dtype=np.float32), rew=np.zeros((T, E)), cost=np.zeros((T, E, m)),
                   val=np.zeros((T, E)), val_c=np.zeros((T, E, m)), terminated=np.zeros((T, E), dtype=bool),
                   done=np.zeros((T, E), dtype=bool), final_val=np.zeros((T, E)), final_val_c=np.zeros((T, E, m)),
                   mean=np.zeros((T, E, *act_shape), dtype=np.float32) if means else None)


class RunningEpisodes:
    """The sums of each env's episode in progress: return, cost and discounted cost per cost key, length."""

    def __init__(self, num_envs: int, m: int, gamma: float) -> None:
        self.m, self.gamma = m, gamma
        self.ret = np.zeros(num_envs)
        self.cost = np.zeros((num_envs, m))
        self.disc_cost = np.zeros((num_envs, m))
        self.length = np.zeros(num_envs, dtype=np.int64)
        self._gamma = np.array(float(gamma))
        self._discount = np.zeros((num_envs, 1))  # gamma ** length, and the step's discounted costs: work arrays
        self._disc_step = np.zeros((num_envs, m))

    def add(self, r: np.ndarray, c: np.ndarray) -> None:
        """Add one step's rewards ``[E]`` and costs ``[E, m]``."""
        # disc_cost += c * (gamma ** length)[:, None], the same ufuncs into work arrays
        np.power(self._gamma, self.length[:, None], self._discount)  # 0-d float64 gamma: the same loop
        self.disc_cost += np.multiply(c, self._discount, self._disc_step)
        self.ret += r
        self.cost += c
        self.length += 1

    def close(self, ended: np.ndarray) -> list[Episode]:
        """The episodes of the envs where ``ended [E]`` (in env order), whose sums restart at zero."""
        episodes: list[Episode] = []
        for i in np.flatnonzero(ended):
            episode: Episode = (self.ret[i], self.cost[i].sum(), float(self.length[i]), self.disc_cost[i].sum())
            if self.m > 1:
                episode += (*self.cost[i], *self.disc_cost[i])
            episodes.append(episode)
            self.ret[i] = 0.0
            self.cost[i] = self.disc_cost[i] = 0.0
            self.length[i] = 0
        return episodes

    def in_progress(self) -> np.ndarray:
        """The episodes in progress as rows ``[E, width]`` of the ``Episode`` layout."""
        cost, disc_cost = self.cost, self.disc_cost
        return np.column_stack([self.ret, cost.sum(1), self.length.astype(np.float64), disc_cost.sum(1),
                                *([cost, disc_cost] * (self.m > 1))])


class Collector:
    """Owns the vector env's current observation and the per-env running episode sums between epochs.

    ``collect`` reads top to bottom: allocate the epoch's buffers, ``_step`` T times (normalise, act, step the
    envs, record; ``_end_episodes`` where episodes end), ``_next_values`` (the bootstrap values), ``_assemble``
    (GAE, standardisation, the ``Batch``).
    """

    def __init__(self, envs: gym.vector.VectorEnv, agent: ActorCritic, normalizer: RunningNormalizer,
                 gamma: float, lam: float, lam_c: float, seed: int, window: int = 100,
                 cost_keys: tuple[str, ...] = ("cost",), fast: bool = True, gamma_c: float | None = None) -> None:
        self.envs, self.agent, self.normalizer = envs, agent, normalizer
        self.cost_keys = tuple(cost_keys)
        self.m = m = len(self.cost_keys)
        self.gamma, self.lam, self.lam_c = gamma, lam, lam_c
        self.gamma_c = gamma if gamma_c is None else gamma_c  # the cost GAE's discount (--cost-discount)
        self.num_envs = envs.num_envs
        space = envs.single_action_space
        self.discrete = isinstance(space, gym.spaces.Discrete)
        if self.discrete:
            self.act_shape: tuple[int, ...] = ()
            self.act_dtype: type = np.int64
        else:
            if not isinstance(space, gym.spaces.Box):  # make_actor_critic refused anything else already
                raise BadInputError(f"the action space must be Box or Discrete, got {space}")
            self.act_low, self.act_high = space.low, space.high
            self.act_shape, self.act_dtype = (int(np.prod(space.shape)),), np.float32
        # One batched forward of the actor and both critics per step (see StackedMLP), refreshed each epoch.
        self.stack = StackedMLP([agent.actor.net, agent.reward_critic.net, agent.cost_critic.net])
        # Gaussian actors: the per-step forward in numpy with the epoch's noise drawn up front (docs/speed.md)
        self.fast = NumpyPolicy(agent) if fast and NumpyPolicy.supports(agent) else None
        # the values of ended episodes' final observations: the critics' own torch ops without the module calls
        self.final_values = CriticValues.of(agent) or agent.values
        envs.action_space.seed(seed)
        self.obs, _ = envs.reset(seed=seed)
        self.episodes = RunningEpisodes(self.num_envs, m, gamma)
        self.recent: deque[Episode] = deque(maxlen=window)
        self.last_cost_sum = 0.0  # sum of the step costs of the last collected epoch (this rank's envs)

    def collect(self, steps_per_env: int) -> Batch:
        """Run ``steps_per_env`` steps in every env (``steps_per_env * num_envs`` samples)."""
        T, fast = steps_per_env, self.fast
        self.stack.pack()
        if fast is not None:
            fast.refresh()
            fast.begin_epoch(torch.randn(T, self.num_envs, fast.act_dim).numpy())
        buf = EpochBuffers.allocate(T, self.num_envs, self.m, self.obs.shape[1:], self.act_shape, self.act_dtype,
                                    means=fast is not None)
        exchange = StatisticsExchange(self.normalizer, every=EXCHANGE_EVERY)
        rounds = exchange.rounds(T)
        # outside torch.distributed the exchange's step is the normaliser's own update: called directly
        contribute = exchange.step if exchange.shared else self.normalizer.update
        step = self._step
        for t in range(T):
            contribute(self.obs)
            step(t, buf)
        self._check_finite(buf, self.cost_keys)
        if fast is not None and buf.mean is not None:
            buf.logp[:] = fast.log_prob(buf.act, buf.mean)
        self.last_cost_sum = float(buf.cost.sum())
        for _ in range(T, rounds):
            exchange.step(None)  # a rank with fewer steps this epoch joins the others' exchanges
        exchange.finish()
        next_val, next_val_c = self._next_values(buf)
        return self._assemble(buf, next_val, next_val_c)

    def _step(self, t: int, buf: EpochBuffers) -> None:
        """Step ``t``: normalise the observation, act, step the envs, record into ``buf``."""
        fast = self.fast
        if fast is not None:  # the log-probs follow after the epoch, from the stored means
            assert buf.mean is not None
            # every record written straight into the epoch buffers (same bits: tests/core/test_rollout_fast_paths.py)
            obs_n = self.normalizer.normalize(self.obs, out=buf.obs[t])
            act = buf.act[t]
            fast.step_into(obs_n, t, act, buf.mean[t], buf.val[t], buf.val_c[t])
            env_act = np.maximum(act, self.act_low)  # np.clip's value, without its wrapper
            np.minimum(env_act, self.act_high, out=env_act)
        else:
            obs_n = self.normalizer.normalize(self.obs)
            buf.obs[t] = obs_n
            act, buf.logp[t], v, vc = (x.numpy() for x in self._policy_step(torch.from_numpy(obs_n)))
            env_act = act if self.discrete else np.clip(act, self.act_low, self.act_high)
            buf.act[t], buf.val[t], buf.val_c[t] = act, v, vc.reshape(self.num_envs, self.m)
        self.obs, r, term, trunc, infos = self.envs.step(env_act)
        ended = np.logical_or(term, trunc, out=buf.done[t])
        any_ended = bool(ended.any())
        # rewards and costs are checked for finiteness once per epoch (collect: _check_finite)
        c = step_cost_matrix(infos, ended, self.cost_keys, out=buf.cost[t], any_done=any_ended, check=False)
        buf.rew[t], buf.terminated[t] = r, term
        self.episodes.add(r, c)
        if any_ended:
            self._end_episodes(t, buf, infos, ended)

    @staticmethod
    def _check_finite(buf: EpochBuffers, cost_keys: tuple[str, ...]) -> None:
        """Refuse an epoch with a non-finite reward or cost from the environment (naming the first step)."""
        if not np.isfinite(buf.rew).all():
            t = int(np.flatnonzero(~np.isfinite(buf.rew).all(axis=1))[0])
            raise NonFiniteError(f"non-finite reward from the environment at step {t}: {buf.rew[t]}")
        check_finite_costs(buf.cost, cost_keys)

    def _end_episodes(self, t: int, buf: EpochBuffers, infos: dict, ended: np.ndarray) -> None:
        """The envs where ``ended`` finished an episode at step ``t``: the values of their *normalised* final
        observations (the bootstrap of a truncation; a termination ignores them) and the episode records."""
        last_obs = self.normalizer.normalize(final_observations(infos, ended))
        fv, fvc = self.final_values(torch.from_numpy(last_obs))
        buf.final_val[t, ended], buf.final_val_c[t, ended] = fv.numpy(), fvc.numpy().reshape(-1, self.m)
        episodes = self.episodes.close(ended)
        buf.finished.extend(episodes)
        self.recent.extend(episodes)

    def _next_values(self, buf: EpochBuffers) -> tuple[np.ndarray, np.ndarray]:
        """V(s_{t+1}) ``[T, E]`` and V_c(s_{t+1}) ``[T, E, m]`` of every step: the next step's value, the final
        observation's where an episode ended, the current observation's after the last step."""
        E, m = self.num_envs, self.m
        last_v, last_vc = self.agent.values(torch.from_numpy(self.normalizer.normalize(self.obs)))
        next_val = np.concatenate([buf.val[1:], last_v.numpy()[None]], axis=0)
        next_val_c = np.concatenate([buf.val_c[1:], last_vc.numpy().reshape(1, E, m)], axis=0)
        return np.where(buf.done, buf.final_val, next_val), np.where(buf.done[..., None], buf.final_val_c, next_val_c)

    def _assemble(self, buf: EpochBuffers, next_val: np.ndarray, next_val_c: np.ndarray) -> Batch:
        """GAE per stream, the advantages' standardisation (pooled over ranks), the flattened ``Batch``."""
        T, E, m = buf.rew.shape[0], self.num_envs, self.m
        adv, ret = gae(buf.rew, buf.val, next_val, buf.terminated, buf.done, self.gamma, self.lam)
        # GAE per cost key: the [T, E] masks broadcast over the m columns
        adv_c, ret_c = gae(buf.cost, buf.val_c, next_val_c, buf.terminated[..., None], buf.done[..., None],
                           self.gamma_c, self.lam_c)
        # one constraint keeps the shapes it always had ([N]); m > 1 gives [N, m]
        cost_shape = (-1,) if m == 1 else (-1, m)
        obs_t = torch.from_numpy(buf.obs.reshape(T * E, *buf.obs.shape[2:]))
        with torch.no_grad():
            old_params = self.agent.actor.dist_params(obs_t)
        adv_flat = adv.reshape(-1)
        adv_c_flat = adv_c.reshape(cost_shape)
        adv_mean, adv_std, adv_c_mean = advantage_moments(adv_flat, adv_c_flat)
        return Batch(
            obs=obs_t,
            act=torch.from_numpy(buf.act.reshape(T * E, *buf.act.shape[2:])),
            logp=torch.from_numpy(buf.logp.reshape(-1)),
            old_params=old_params,
            adv=torch.as_tensor((adv_flat - adv_mean) / (adv_std + 1e-8), dtype=torch.float32),
            adv_c=torch.as_tensor(adv_c_flat - adv_c_mean, dtype=torch.float32),
            ret=torch.as_tensor(ret.reshape(-1), dtype=torch.float32),
            ret_c=torch.as_tensor(ret_c.reshape(cost_shape), dtype=torch.float32),
            episodes=self._episode_stats(buf.finished),
        )

    @torch.inference_mode()
    def _policy_step(self, obs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Sample actions: (action, log_prob [E], value [E], cost value [E] or, m > 1, [E, m]); as
        ``ActorCritic.step``."""
        out = self.stack.forward(obs)
        dist = actor_distribution(self.agent.actor, out, self.stack.out_dims[0])
        act = dist.sample()
        return act, dist.log_prob(act), *critic_values(out, self.m)

    def _episode_stats(self, finished: list[Episode]) -> EpisodeStats:
        """Means over the episodes finished this epoch (on all ranks); when none finished, over the last
        ``window`` finished ones (of each rank); when none has ever finished, the running sums of the episodes
        in progress (a lower bound). ``count`` is the number finished this epoch over all ranks."""
        in_progress = self.episodes.in_progress()
        width, m = in_progress.shape[1], self.m
        # One all-reduce of (sums, count) of the three candidate sets; every rank then makes the same choice.
        totals = distributed.all_reduce_sum(torch.from_numpy(np.stack([
            _sums_and_count(np.asarray(finished, dtype=np.float64).reshape(-1, width)),
            _sums_and_count(np.asarray(list(self.recent), dtype=np.float64).reshape(-1, width)),
            _sums_and_count(in_progress)]))).numpy()
        sums, count = next((row[:width], row[width]) for row in totals if row[width] > 0)
        means = sums / count
        ret, cost, length, disc_cost = means[:4]
        costs = tuple(float(v) for v in means[4:4 + m]) if m > 1 else (float(cost),)
        disc_costs = tuple(float(v) for v in means[4 + m:]) if m > 1 else (float(disc_cost),)
        return EpisodeStats(float(ret), float(cost), float(length), float(disc_cost), int(totals[0, width]),
                            costs, disc_costs)


class CriticValues:
    """``agent.values`` (both critics' ``V(s)``) as the same torch ops, ``F.linear`` and the activation, called
    directly: the same kernels on the same inputs, so the same bits, without ~12 ``nn.Module`` calls (the
    rollout evaluates the final observation of every ended episode, one or two rows at a time)."""

    ACTIVATIONS = {nn.Tanh: torch.tanh, nn.ReLU: torch.relu}

    def __init__(self, agent: ActorCritic) -> None:
        self.critics = [(self._plan(c.net), c.outputs) for c in (agent.reward_critic, agent.cost_critic)]

    @classmethod
    def _plan(cls, net: nn.Sequential) -> list:
        return [m if isinstance(m, nn.Linear) else cls.ACTIVATIONS.get(type(m), m) for m in net]

    @classmethod
    def of(cls, agent: ActorCritic) -> CriticValues | None:
        """The fast path for ``agent``, or None where its critics are not plain ``Critic`` MLPs."""
        for critic in (agent.reward_critic, agent.cost_critic):
            if type(critic) is not Critic or not isinstance(critic.net, nn.Sequential) or \
                    any(type(m) not in (nn.Linear, nn.Tanh, nn.ReLU, nn.ELU) for m in critic.net):
                return None
        return cls(agent)

    @torch.inference_mode()
    def __call__(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(value ``[N]``, cost value ``[N]`` or ``[N, m]``) of ``obs [N, obs_dim]``, as ``agent.values``."""
        values = []
        for plan, outputs in self.critics:
            x = obs
            for step in plan:
                x = F.linear(x, step.weight, step.bias) if isinstance(step, nn.Linear) else step(x)
            values.append(x.squeeze(-1) if outputs == 1 else x)
        return values[0], values[1]


def _sums_and_count(episodes: np.ndarray) -> np.ndarray:
    """[sum of each column, number of rows] of ``episodes`` ``[K, width]``."""
    return np.append(episodes.sum(axis=0), float(episodes.shape[0]))


class StatisticsExchange:
    """Keeps every rank's observation statistics identical under torch.distributed, without holding the ranks
    together at every step.

    Each rank pools its observations of ``every`` steps (a block); at the end of a block it starts an
    all-gather of the block's (mean, variance, count) and merges, in rank order, the gathered blocks of the
    block before, which have had a block's time to arrive. The merges happen at the same steps on every
    rank, so every rank normalises every step with the same statistics: those of all ranks' observations up
    to the block before last. ``finish()`` merges what is in flight, so after an epoch the statistics hold
    every observation of every rank. Outside torch.distributed (or without normalisation) ``step`` is the
    normaliser's own per-step ``update``, as before.
    """

    def __init__(self, normalizer: RunningNormalizer, every: int) -> None:
        self.normalizer, self.every = normalizer, every
        self.shared = distributed.active() and not isinstance(normalizer, IdentityNormalizer)
        self._block = RunningNormalizer(normalizer.mean.shape)
        self._steps = 0
        self._in_flight: distributed.PendingGather | None = None

    def rounds(self, steps: int) -> int:
        """How many steps this epoch's exchange spans: the most any rank takes (``steps`` when not shared)."""
        return int(distributed.all_reduce_max(torch.tensor(float(steps))).item()) if self.shared else steps

    def step(self, obs: np.ndarray | None) -> None:
        """Contribute this step's observations ``[E, *shape]`` (None: a rank with fewer steps, nothing)."""
        if not self.shared:
            if obs is not None:
                self.normalizer.update(obs)
            return
        if obs is not None:
            self._block.update(obs)
        self._steps += 1
        if self._steps % self.every == 0:
            self._send_block()

    def finish(self) -> None:
        """Exchange the last (partial) block and merge everything still in flight."""
        if not self.shared:
            return
        if self._steps % self.every:
            self._send_block()
        self._merge_in_flight()

    def _send_block(self) -> None:
        block = self._block
        sent = distributed.all_gather_async(torch.from_numpy(
            np.concatenate([block.mean.ravel(), block.var.ravel(), [block.count]])))
        self._merge_in_flight()
        self._in_flight, self._block = sent, RunningNormalizer(block.mean.shape)

    def _merge_in_flight(self) -> None:
        if self._in_flight is None:
            return
        shape, size = self.normalizer.mean.shape, self.normalizer.mean.size
        for row in self._in_flight.result().numpy():  # rank order: the same merges on every rank
            self.normalizer.merge(row[:size].reshape(shape), row[size:2 * size].reshape(shape),
                                  float(row[-1]))
        self._in_flight = None


def advantage_moments(adv: np.ndarray, adv_c: np.ndarray) -> tuple[float, float, float | np.ndarray]:
    """(mean, population std) of the reward advantages ``[N]`` and the mean of the cost advantages ``[N]`` (a
    float; ``[N, m]``: one mean per cost, ``[m]``), over every rank's samples (numpy's ``mean``/``std`` in a
    single process, to the last bit)."""
    n, total, *total_c = distributed.all_reduce_sum(
        torch.tensor([float(adv.size), np.sum(adv), *np.atleast_1d(np.sum(adv_c, axis=0))],
                     dtype=torch.float64)).tolist()
    mean = total / n
    mean_c = total_c[0] / n if adv_c.ndim == 1 else np.asarray(total_c) / n
    # Two passes, as numpy's std: the squared deviations from the pooled mean, pooled.
    squares = distributed.all_reduce_sum(torch.tensor([np.sum((adv - mean) ** 2)], dtype=torch.float64))
    return mean, math.sqrt(squares.item() / n), mean_c
