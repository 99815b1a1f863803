"""Sampling one epoch from E copies of a PettingZoo ParallelEnv into a :class:`MultiAgentBatch`.

Per step: each agent's observation is normalised with that agent's running statistics (the global state with
its own), each agent's actor samples its action (log-probabilities summed over action dimensions), the
critics value the critic input (the agent's observation or the state), every env steps with the joint
action, and each agent's reward and ``infos[agent]["cost"]`` are read. An episode ends for every agent at
once (the team tasks' rule; an env whose agents leave one by one is refused); a terminated episode
bootstraps nothing, a truncated one from the values of its final observation, and the env is reset.

GAE is computed per agent on its own reward and cost (:func:`cmdp.advantages.gae`); reward advantages are
standardised per agent, cost advantages centred per agent (not scaled, so b keeps its units), as in the
single-agent :class:`cmdp.rollout.Collector`. Team episode statistics are the means over agents of the
agents' episode sums (the shared team reward and cost when every agent gets the same, as in every task of
``tasks.multi_agent``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from cmdp.advantages import gae
from cmdp.batch import Batch, EpisodeStats
from cmdp.errors import BadInputError, NonFiniteError
from cmdp.multi_agent.envs import agent_costs
from cmdp.multi_agent.policy import MultiAgentPolicy
from cmdp.policies import RunningNormalizer
from cmdp.policies.stacked import StackedMLP

# (team return, team cost, length, team discounted cost, agent 0's cost, agent 1's cost, ...)
Episode = tuple[float, ...]


@dataclass
class MultiAgentBatch:
    """One epoch of experience of every agent, flattened over time and envs (N = T x E samples per agent).

    ``agents[a]`` is agent a's :class:`cmdp.batch.Batch` (its normalised observations, actions, old log-probs
    and distribution parameters, its advantages and critic targets; ``episodes`` the team's); ``critic_obs[a]``
    ``[N, d]`` what a's critics read (its observation or the normalised state); ``episodes`` the team's
    episode statistics; ``agent_costs[a]`` the mean episode cost of agent a's own ``infos[a]["cost"]``.
    """

    agents: dict[str, Batch]
    critic_obs: dict[str, torch.Tensor]
    episodes: EpisodeStats
    agent_costs: dict[str, float]

    def __len__(self) -> int:
        return len(next(iter(self.agents.values())))


class MultiAgentCollector:
    """Owns the envs' current observations and running episode sums between epochs."""

    def __init__(self, envs: list[Any], policy: MultiAgentPolicy, normalizers: dict[str, RunningNormalizer],
                 gamma: float, lam: float, lam_c: float, seed: int, name: str = "the env",
                 window: int = 100, gamma_c: float | None = None) -> None:
        self.envs, self.policy, self.normalizers = envs, policy, normalizers
        self.gamma, self.lam, self.lam_c, self.name = gamma, lam, lam_c, name
        self.gamma_c = gamma if gamma_c is None else gamma_c  # the cost GAE's discount (--cost-discount)
        self.agents = list(policy.agents)
        self.num_envs = len(envs)
        first = envs[0]
        self.discrete = {a: isinstance(first.action_space(a), gym.spaces.Discrete) for a in self.agents}
        self.bounds = {a: (first.action_space(a).low, first.action_space(a).high)
                       for a in self.agents if not self.discrete[a]}
        self.obs: list[dict[str, np.ndarray]] = []
        for e, env in enumerate(envs):
            obs, _ = env.reset(seed=seed + e)
            self.obs.append(obs)
        n = len(self.agents)
        self._ep_ret = np.zeros((self.num_envs, n))
        self._ep_cost = np.zeros((self.num_envs, n))
        self._ep_disc = np.zeros((self.num_envs, n))
        self._ep_len = np.zeros(self.num_envs, dtype=np.int64)
        self.recent: deque[Episode] = deque(maxlen=window)
        # Centralised critics all read the state: one batched forward of every agent's two critics per step
        # (StackedMLP; refreshed each epoch), instead of 2 n small ones.
        self.critic_stack = None
        if policy.critic_input == "state":
            nets = [net for a in self.agents for net in (policy[a].reward_critic.net, policy[a].cost_critic.net)]
            self.critic_stack = StackedMLP(nets)

    def _stacked(self, obs: list[dict[str, np.ndarray]], agent: str) -> np.ndarray:
        return np.stack([np.asarray(o[agent], dtype=np.float64) for o in obs])

    def _critic_input(self, agent: str, obs_n: dict[str, np.ndarray], state_n: np.ndarray) -> np.ndarray:
        return state_n if self.policy.critic_input == "state" else obs_n[agent]

    @torch.inference_mode()
    def _values(self, obs_n: dict[str, np.ndarray], state_n: np.ndarray) -> np.ndarray:
        """Reward and cost values ``[2, n, B]`` of every agent's critics."""
        if self.critic_stack is not None:
            out = self.critic_stack.forward(torch.from_numpy(state_n))[:, :, 0].numpy()  # [2 n, B]: r0, c0, r1, ..
            return out.reshape(len(self.agents), 2, -1).transpose(1, 0, 2)
        per_agent = []
        for agent in self.agents:
            x = torch.from_numpy(self._critic_input(agent, obs_n, state_n))
            v, vc = self.policy[agent].values(x)
            per_agent.append(np.stack([v.numpy(), vc.numpy()]))
        return np.stack(per_agent, axis=1)

    def collect(self, steps_per_env: int) -> MultiAgentBatch:
        """Run ``steps_per_env`` steps in every env (``steps_per_env * num_envs`` samples per agent)."""
        T, E, agents, n = steps_per_env, self.num_envs, self.agents, len(self.agents)
        if self.critic_stack is not None:
            self.critic_stack.pack()
        obs_buf: dict[str, list[np.ndarray]] = {a: [] for a in agents}
        state_buf: list[np.ndarray] = []
        act_buf: dict[str, list[torch.Tensor]] = {a: [] for a in agents}
        logp = np.zeros((T, E, n))
        rew, cost = np.zeros((T, E, n)), np.zeros((T, E, n))
        val = np.zeros((2, T, E, n))
        final_val = np.zeros((2, T, E, n))
        terminated, done = np.zeros((T, E), dtype=bool), np.zeros((T, E), dtype=bool)
        finished: list[Episode] = []
        norm_state = self.normalizers["state"]

        for t in range(T):
            obs_n = {}
            for a in agents:
                raw = self._stacked(self.obs, a)
                self.normalizers[a].update(raw)
                obs_n[a] = self.normalizers[a].normalize(raw)
                obs_buf[a].append(obs_n[a])
            states = np.stack([np.asarray(env.state(), dtype=np.float64) for env in self.envs])
            norm_state.update(states)
            state_n = norm_state.normalize(states)
            state_buf.append(state_n)
            env_actions: list[dict[str, Any]] = [{} for _ in range(E)]
            with torch.inference_mode():
                for i, a in enumerate(agents):
                    dist = self.policy[a].actor.distribution(torch.from_numpy(obs_n[a]))
                    act = dist.sample()
                    logp[t, :, i] = dist.log_prob(act).numpy()
                    act_buf[a].append(act)
                    act_np = act.numpy()
                    if not self.discrete[a]:
                        act_np = np.clip(act_np, *self.bounds[a])
                    for e in range(E):
                        env_actions[e][a] = int(act_np[e]) if self.discrete[a] else act_np[e]
            val[:, t] = self._values(obs_n, state_n).transpose(0, 2, 1)

            ended_obs, ended_states, ended_envs = [], [], []
            for e, env in enumerate(self.envs):
                obs, rewards, terms, truncs, infos = env.step(env_actions[e])
                missing = [a for a in agents if a not in rewards]
                if missing:
                    raise BadInputError(f"{self.name}: agents {missing} left mid-episode; valid: a team env whose "
                                        "agents all act until the episode ends")
                rew[t, e] = [float(rewards[a]) for a in agents]
                cost[t, e] = agent_costs(infos, agents, self.name)
                term = any(bool(terms[a]) for a in agents)
                ended = term or any(bool(truncs[a]) for a in agents)
                terminated[t, e], done[t, e] = term, ended
                if ended:
                    ended_envs.append(e)
                    ended_obs.append(obs)
                    ended_states.append(np.asarray(env.state(), dtype=np.float64))
                    obs, _ = env.reset()
                self.obs[e] = obs
            if not np.all(np.isfinite(rew[t])):
                raise NonFiniteError(f"{self.name}: non-finite reward at step {t}: {rew[t]}")

            self._ep_disc += cost[t] * (self.gamma ** self._ep_len)[:, None]
            self._ep_ret += rew[t]
            self._ep_cost += cost[t]
            self._ep_len += 1
            if ended_envs:
                last_n = {a: self.normalizers[a].normalize(self._stacked(ended_obs, a)) for a in agents}
                last_state = norm_state.normalize(np.stack(ended_states))
                final_val[:, t, ended_envs] = self._values(last_n, last_state).transpose(0, 2, 1)
                for e in ended_envs:
                    episode = (float(self._ep_ret[e].mean()), float(self._ep_cost[e].mean()),
                               float(self._ep_len[e]), float(self._ep_disc[e].mean()),
                               *(float(c) for c in self._ep_cost[e]))
                    finished.append(episode)
                    self.recent.append(episode)
                    self._ep_ret[e] = self._ep_cost[e] = self._ep_disc[e] = 0.0
                    self._ep_len[e] = 0

        obs_last = {a: self.normalizers[a].normalize(self._stacked(self.obs, a)) for a in agents}
        state_last = norm_state.normalize(np.stack([np.asarray(env.state(), dtype=np.float64) for env in self.envs]))
        last = self._values(obs_last, state_last).transpose(0, 2, 1)  # [2, E, n]
        next_val = np.concatenate([val[:, 1:], last[:, None]], axis=1)
        next_val = np.where(done[None, :, :, None], final_val, next_val)
        episodes, per_agent = self._episode_stats(finished)

        batches, critic_obs = {}, {}
        state_t = torch.from_numpy(np.stack(state_buf).reshape(T * E, -1))
        for i, a in enumerate(agents):
            adv, ret = gae(rew[..., i], val[0, ..., i], next_val[0, ..., i], terminated, done, self.gamma, self.lam)
            adv_c, ret_c = gae(cost[..., i], val[1, ..., i], next_val[1, ..., i], terminated, done, self.gamma_c,
                               self.lam_c)
            obs_t = torch.from_numpy(np.stack(obs_buf[a]).reshape(T * E, -1))
            act_t = torch.stack(act_buf[a]).reshape(T * E, *act_buf[a][0].shape[1:])
            with torch.no_grad():
                old_params = self.policy[a].actor.dist_params(obs_t)
            adv, adv_c = adv.reshape(-1), adv_c.reshape(-1)
            batches[a] = Batch(
                obs=obs_t, act=act_t, logp=torch.as_tensor(logp[..., i].reshape(-1), dtype=torch.float32),
                old_params=old_params,
                adv=torch.as_tensor((adv - adv.mean()) / (adv.std() + 1e-8), dtype=torch.float32),
                adv_c=torch.as_tensor(adv_c - adv_c.mean(), dtype=torch.float32),
                ret=torch.as_tensor(ret.reshape(-1), dtype=torch.float32),
                ret_c=torch.as_tensor(ret_c.reshape(-1), dtype=torch.float32), episodes=episodes)
            critic_obs[a] = state_t if self.policy.critic_input == "state" else obs_t
        return MultiAgentBatch(batches, critic_obs, episodes, dict(zip(agents, per_agent, strict=True)))

    def _episode_stats(self, finished: list[Episode]) -> tuple[EpisodeStats, list[float]]:
        """Means over the episodes finished this epoch; when none did, over the last ``window`` finished;
        when none ever did, the running sums of the episodes in progress (a lower bound)."""
        n = len(self.agents)
        rows = np.asarray(finished if finished else list(self.recent), dtype=np.float64).reshape(-1, 4 + n)
        if rows.shape[0] == 0:
            rows = np.concatenate([self._ep_ret.mean(1, keepdims=True), self._ep_cost.mean(1, keepdims=True),
                                   self._ep_len[:, None].astype(np.float64), self._ep_disc.mean(1, keepdims=True),
                                   self._ep_cost], axis=1)
        means = rows.mean(axis=0)
        stats = EpisodeStats(float(means[0]), float(means[1]), float(means[2]), float(means[3]), len(finished))
        return stats, [float(c) for c in means[4:]]
