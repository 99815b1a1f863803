"""torch.distributed helpers. Every function is the identity in a single process, so algorithms call them
unconditionally; under torchrun they keep every rank's model and decisions identical.

The process group comes from torchrun's environment (RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT):
``init_from_env`` joins it with gloo for CPU tensors (and NCCL for CUDA tensors where GPUs exist) and a
timeout on every collective, so a rank that dies or hangs takes the run down with a ``PeerFailure`` naming
what happened instead of leaving the others waiting for ever.

Reductions are done in float64 and every rank receives the same bytes, so what the ranks compute from a
reduced value (a step, a line-search decision, a multiplier) is bitwise the same on all of them.

How the ranks share an epoch's update (``--dist-update``, ``shared_update``; docs/speed.md, "Ranks"):

- ``learner`` (default): every rank samples, rank 0 alone runs the algorithm's update on every rank's samples
  (the one-process update on the pooled batch, exactly), then sends the agent's and the algorithm's state to
  the others: two exchanges per epoch, none per minibatch;
- ``allreduce``: every rank updates on its own samples and the algorithms all-reduce inside the update (one
  gradient all-reduce per minibatch, the Fisher-vector products, the line-search decisions); ``minibatch_size``
  is then per rank.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import os
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import TYPE_CHECKING, Any

import torch
import torch.distributed as dist

from cmdp.errors import BadInputError, CmdpError

if TYPE_CHECKING:
    from cmdp.batch import Batch

DEFAULT_TIMEOUT_S = 300.0  # seconds a collective waits for the other ranks before the run stops
_timeout_s = DEFAULT_TIMEOUT_S
DIST_UPDATES = ("learner", "allreduce")  # how the ranks share an epoch's update (see the module docstring)
# The ranks that wait for the learner's update wait as long as it takes (a dead learner is still noticed at
# once: its connections close); a group of their own carries this long timeout.
LEARNER_WAIT_S = 7 * 24 * 3600.0
_alone = False  # inside ``alone()``: this process acts as a single process
_learner_group: Any = None


class PeerFailure(CmdpError, RuntimeError):
    """A collective failed: another rank died, raised, or did not answer within the timeout."""


def active() -> bool:
    """Whether collectives reach other processes (False in a single process and inside ``alone()``)."""
    return not _alone and dist.is_available() and dist.is_initialized()


@contextlib.contextmanager
def alone() -> Iterator[None]:
    """Inside, this process acts as a single process: every helper here is the identity and ``rank()`` is 0.
    The learner runs the algorithm's update so (``shared_update``) while the other ranks wait."""
    global _alone
    previous, _alone = _alone, True
    try:
        yield
    finally:
        _alone = previous


def rank() -> int:
    return dist.get_rank() if active() else 0


def world_size() -> int:
    return dist.get_world_size() if active() else 1


def is_main() -> bool:
    return rank() == 0


def launched_by_torchrun() -> bool:
    """Whether this process was started by torchrun (or anything else that sets its environment)."""
    return "WORLD_SIZE" in os.environ and "RANK" in os.environ


def backend() -> str:
    """gloo for CPU tensors; with CUDA also NCCL for CUDA tensors (torch picks by the tensor's device)."""
    return "cpu:gloo,cuda:nccl" if torch.cuda.is_available() and dist.is_nccl_available() else "gloo"


def init_from_env(timeout_s: float = DEFAULT_TIMEOUT_S) -> bool:
    """Join the process group torchrun's environment describes; False (and nothing done) outside torchrun.

    ``timeout_s`` bounds how long any collective waits for the other ranks.
    """
    global _timeout_s
    if not launched_by_torchrun() or active():
        return False
    if not timeout_s > 0:
        raise BadInputError(f"the collective timeout must be > 0 seconds, got {timeout_s!r}")
    _timeout_s = float(timeout_s)
    if torch.cuda.is_available():
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local % torch.cuda.device_count())
    dist.init_process_group(backend(), timeout=datetime.timedelta(seconds=timeout_s))
    return True


def shutdown() -> None:
    """Leave the process group (a no-op in a single process)."""
    global _learner_group
    if active():
        dist.destroy_process_group()
    _learner_group = None


@contextlib.contextmanager
def _collective(name: str) -> Iterator[None]:
    # The backends' errors ("Connection closed by peer", "Timed out waiting ...") do not say what they mean.
    try:
        yield
    except RuntimeError as err:
        raise PeerFailure(
            f"rank {rank()} of {world_size()}: {name} failed: another process of this run died, raised an "
            f"error or did not answer within {_timeout_s:g} s; the run stops (its last checkpoint is intact: "
            f"continue it with --resume). Backend error: {err}") from err


def all_reduce_sum(values: torch.Tensor) -> torch.Tensor:
    """The elementwise sum over ranks (a new float64 tensor; unchanged in a single process)."""
    out = values.detach().to(torch.float64).clone()
    if active():
        with _collective("all_reduce(sum)"):
            dist.all_reduce(out, op=dist.ReduceOp.SUM)
    return out


def all_reduce_max(values: torch.Tensor) -> torch.Tensor:
    """The elementwise maximum over ranks (a new float64 tensor)."""
    out = values.detach().to(torch.float64).clone()
    if active():
        with _collective("all_reduce(max)"):
            dist.all_reduce(out, op=dist.ReduceOp.MAX)
    return out


class PendingGather:
    """An ``all_gather`` in flight (see ``all_gather_async``); ``result()`` waits for it."""

    def __init__(self, work: Any, parts: list[torch.Tensor]) -> None:
        self._work, self._parts = work, parts

    def result(self) -> torch.Tensor:
        """Every rank's values stacked in rank order: ``[world_size, *shape]`` float64."""
        if self._work is not None:
            with _collective("all_gather"):
                self._work.wait()
            self._work = None
        return torch.stack(self._parts)


def all_gather_async(values: torch.Tensor) -> PendingGather:
    """Start ``all_gather(values)`` and return at once, so the exchange overlaps with other work."""
    out = values.detach().to(torch.float64).contiguous()
    if not active():
        return PendingGather(None, [out])
    parts = [torch.empty_like(out) for _ in range(world_size())]
    with _collective("all_gather"):
        work = dist.all_gather(parts, out, async_op=True)
    return PendingGather(work, parts)


def all_gather_object(obj: Any) -> list[Any]:
    """Every rank's picklable ``obj`` in rank order (``[obj]`` in a single process)."""
    if not active():
        return [obj]
    out: list[Any] = [None] * world_size()
    with _collective("all_gather_object"):
        dist.all_gather_object(out, obj)
    return out


def broadcast_object(obj: Any, src: int = 0) -> Any:
    """Rank ``src``'s picklable ``obj`` on every rank (``obj`` itself in a single process)."""
    if not active():
        return obj
    box = [obj]
    with _collective("broadcast_object"):
        dist.broadcast_object_list(box, src=src)
    return box[0]


def weighted_mean(values: torch.Tensor, weight: float) -> torch.Tensor:
    """Mean over ranks of ``values`` weighted by each rank's ``weight`` (its sample count)."""
    if not active():
        return values
    packed = torch.cat([values.detach().to(torch.float64).reshape(-1) * weight,
                        torch.tensor([weight], dtype=torch.float64)])
    total = all_reduce_sum(packed)
    return (total[:-1] / total[-1]).reshape(values.shape).to(values.dtype)


def average_gradients(params: Iterable[torch.Tensor], weight: float) -> None:
    """Replace each gradient by the sample-weighted mean of the ranks' gradients (one flat all-reduce).

    With per-rank losses that are means over ``weight`` samples, the result is the gradient of the mean loss
    over all ranks' samples, whatever the split (3 + 1 samples weighs the first rank three times).
    """
    if not active():
        return
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    flat = weighted_mean(flat, weight)
    offset = 0
    for g in grads:
        g.copy_(flat[offset:offset + g.numel()].view_as(g))
        offset += g.numel()


def broadcast_module(module: torch.nn.Module, src: int = 0) -> None:
    """Copy rank ``src``'s parameters and buffers to every rank."""
    if not active():
        return
    with _collective("broadcast"):
        for tensor in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(tensor.data, src=src)


def minibatch_count(n: int, minibatch_size: int) -> int:
    """How many minibatches each rank splits its ``n`` samples into: as many as the largest rank needs, so every
    rank takes the same number of gradient steps (each step all-reduces) even when the batches differ."""
    largest = int(all_reduce_max(torch.tensor(float(n))))
    return max(1, -(-largest // minibatch_size))


def concat_batches(parts: list[Batch]) -> Batch:
    """The ranks' batches as one, in rank order: every per-sample tensor (first dimension the part's length)
    concatenated; everything else (the pooled episode statistics, the same on every rank) from the first."""
    first = parts[0]
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(first):
        values = [getattr(part, f.name) for part in parts]
        per_sample = all(isinstance(v, torch.Tensor) and v.dim() > 0 and v.shape[0] == len(part)
                         for v, part in zip(values, parts, strict=True))
        if per_sample:
            fields[f.name] = torch.cat(values)
    return dataclasses.replace(first, **fields)


def _learner_wait_group() -> Any:
    global _learner_group
    if _learner_group is None:  # every rank reaches its first shared_update at the same point of the run
        _learner_group = dist.new_group(backend="gloo",
                                        timeout=datetime.timedelta(seconds=max(_timeout_s, LEARNER_WAIT_S)))
    return _learner_group


def shared_update(update: Callable[[Batch], Mapping[str, float | str]], batch: Batch, agent: torch.nn.Module,
                  algorithm: Any, mode: str = "learner") -> Mapping[str, float | str]:
    """``update(batch)`` (an algorithm's update; returns its metrics) as the ranks share it under ``mode``.

    ``allreduce``: every rank calls ``update`` on its own batch (the algorithm's collectives do the rest).
    ``learner``: the batches are gathered to rank 0, which calls ``update`` on them concatenated in rank order
    with the other ranks out of reach (``alone()``), so it is the one-process update on the pooled batch; then
    rank 0's agent state, algorithm state (``state_dict`` / ``load_state_dict``: optimiser moments,
    multipliers, counters) and metrics are sent to every rank, so all ranks hold the same bytes. In a single
    process both are ``update(batch)``.
    """
    if mode not in DIST_UPDATES:
        raise BadInputError(f"bad value for dist_update: {mode!r}; valid: {', '.join(DIST_UPDATES)}")
    if not active() or mode == "allreduce":
        return update(batch)
    parts: list[Batch] | None = [batch] * world_size() if is_main() else None
    with _collective("gather_object(batch)"):
        dist.gather_object(batch, parts, dst=0)
    sent: list[Any] = [None]
    if is_main():
        assert parts is not None
        with alone():
            metrics = update(concat_batches(parts))
        sent = [(agent.state_dict(), algorithm.state_dict(), metrics)]
    with _collective("broadcast_object(learner state)"):
        dist.broadcast_object_list(sent, src=0, group=_learner_wait_group())
    agent_state, algorithm_state, metrics = sent[0]
    if not is_main():
        agent.load_state_dict(agent_state)
        algorithm.load_state_dict(algorithm_state)
    return metrics
