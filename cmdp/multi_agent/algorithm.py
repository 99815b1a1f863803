"""What the multi-agent algorithms share: the per-agent critics, the random stream of the update order, the
checkpointed state and the per-agent metric columns."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

import torch

from cmdp.algorithms.base import Algorithm
from cmdp.errors import BadInputError
from cmdp.multi_agent.critics import AgentCritics
from cmdp.multi_agent.policy import MultiAgentPolicy
from cmdp.multi_agent.sampler import MultiAgentBatch

if TYPE_CHECKING:  # annotations only
    from cmdp.config import TrainConfig


class MultiAgentAlgorithm(Algorithm):
    """An update of every agent's actor (``update_actors``), then every agent's critics.

    ``critic_input`` is "state" (centralised critics) or "obs" (IPPO); ``sequential`` says whether the agents
    update in a random order with the factor M (HAPPO and its kin) or simultaneously (IPPO, MAPPO). The
    config must have ``critic_lr``, ``critic_iters`` and ``critic_minibatch``.
    """

    multi_agent: ClassVar[bool] = True
    critic_input: ClassVar[str] = "state"
    sequential: ClassVar[bool] = False

    def __init__(self, policy: MultiAgentPolicy, config: Any, train: TrainConfig) -> None:
        super().__init__(policy, config, train)  # type: ignore[arg-type]
        self.policy = policy
        self.generator = torch.Generator().manual_seed(train.seed + 7919)
        self.critics = AgentCritics(policy, config.critic_lr, config.critic_iters, config.critic_minibatch,
                                    self.generator)

    def update_actors(self, batch: MultiAgentBatch) -> dict[str, Any]:
        raise NotImplementedError

    def update(self, batch: MultiAgentBatch) -> dict[str, Any]:  # type: ignore[override]
        metrics = self.update_actors(batch)
        return {**metrics, **self.critics.fit(batch)}

    def state_dict(self) -> dict[str, Any]:
        return {"critics": self.critics.state_dict(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.critics.load_state_dict(state["critics"])
        self.generator.set_state(state["generator"])


def per_agent(metrics: dict[str, dict[str, Any]], keys: tuple[str, ...]) -> dict[str, Any]:
    """Columns ``<key>_<agent>`` from {agent: {key: value}}."""
    return {f"{key}_{agent}": values[key] for agent, values in metrics.items() for key in keys if key in values}


def multi_agent_class(name: str) -> type[MultiAgentAlgorithm]:
    """The class behind a multi-agent algorithm name (:func:`cmdp.algorithms.algorithm_class`, narrowed)."""
    from cmdp.algorithms import algorithm_class

    cls = algorithm_class(name)
    if not issubclass(cls, MultiAgentAlgorithm):
        raise BadInputError(f"{name!r} is a single-agent algorithm; valid: a multi-agent one")
    return cls
