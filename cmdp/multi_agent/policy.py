"""The agents' networks: one :class:`cmdp.policies.ActorCritic` per agent.

Agent i's actor reads agent i's observation; its reward and cost critics read either the same observation
(``critic_input="obs"``, IPPO) or the global ``state()`` (``"state"``, the centralised critics of MAPPO,
HAPPO, HATRPO, MAPPO-L and MACPO). ``share_actors=True`` gives every agent the same actor module (parameter
sharing; it needs identical observation and action spaces); critics stay per agent.
"""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import torch
from torch import nn

from cmdp.errors import BadInputError
from cmdp.policies import Actor, ActorCritic, Critic, make_actor_critic

CRITIC_INPUTS = ("obs", "state")


class MultiAgentPolicy(nn.Module):
    """``members[agent]`` is agent's ActorCritic (actor on its observation, critics on ``critic_input``)."""

    def __init__(self, members: dict[str, ActorCritic], critic_input: str, shared_actor: bool) -> None:
        super().__init__()
        self.agents = list(members)
        self.members = nn.ModuleDict(members)
        self.critic_input = critic_input
        self.shared_actor = shared_actor

    def __getitem__(self, agent: str) -> ActorCritic:
        # nn.ModuleDict is typed as holding any Module; this one holds the ActorCritics given to __init__.
        return cast(ActorCritic, self.members[agent])

    def distinct_actors(self) -> list[tuple[list[str], Actor]]:
        """(agents, actor) for each distinct actor: one entry per agent, or one for all when shared."""
        if self.shared_actor:
            return [(self.agents, self[self.agents[0]].actor)]
        return [([a], self[a].actor) for a in self.agents]


def make_multi_agent_policy(env: Any, hidden: tuple[int, ...], activation: str, log_std_init: float,
                            critic_input: str = "state", share_actors: bool = False) -> MultiAgentPolicy:
    """The networks for the agents of ParallelEnv ``env`` (see the module docstring)."""
    if critic_input not in CRITIC_INPUTS:
        raise BadInputError(f"bad value for critic_input: {critic_input!r}; valid: {', '.join(CRITIC_INPUTS)}")
    agents = list(env.possible_agents)
    if share_actors:
        first = (env.observation_space(agents[0]), env.action_space(agents[0]))
        for agent in agents[1:]:
            if (env.observation_space(agent), env.action_space(agent)) != first:
                raise BadInputError(
                    f"share_actors needs the same observation and action spaces for every agent; {agent!r} has "
                    f"{env.observation_space(agent)} / {env.action_space(agent)}, {agents[0]!r} {first[0]} / "
                    f"{first[1]}; valid: --no-share-actors for this task")
    members, shared = {}, None
    for agent in agents:
        obs_space = env.observation_space(agent)
        net = make_actor_critic(obs_space, env.action_space(agent), hidden, activation, log_std_init)
        if critic_input == "state":
            state_dim = int(torch.Size(state_space_of(env).shape).numel())
            net = ActorCritic(net.actor, Critic(state_dim, hidden, activation), Critic(state_dim, hidden, activation))
        if share_actors:
            shared = shared or net.actor
            net.actor = shared
        members[agent] = net
    return MultiAgentPolicy(members, critic_input, share_actors)


def state_space_of(env: Any) -> gym.spaces.Box:
    space = getattr(env, "state_space", None)
    if space is None:
        env.reset(seed=0)
        state = env.state()
        space = gym.spaces.Box(-float("inf"), float("inf"), state.shape)
    return space
