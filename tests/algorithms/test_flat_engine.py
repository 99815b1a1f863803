"""The fast first-order engine (cmdp/algorithms/flat_engine.py, cmdp/policies/flatstack.py) against the plain
autograd path: trunk gradients to 1e-6 (float64 references), one Adam step against torch.optim.Adam, a
whole update on a fixed batch against the autograd engine, the light Gaussian against torch's, and the
optimiser state of either engine resuming in the flat one."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch
from _fixed_batches import agent_batch
from torch import nn
from torch.distributions import Independent, Normal, kl_divergence

from cmdp.algorithms.base import ppo_clip_loss
from cmdp.algorithms.first_order import FirstOrderConfig, MinibatchOptimizer
from cmdp.algorithms.flat_engine import FlatAdam, PackedBatch, load_torch_adam_state
from cmdp.config import TrainConfig
from cmdp.policies import make_actor_critic
from cmdp.policies.diag_gaussian import DiagGaussian
from cmdp.policies.flatstack import FlatStack
from cmdp.policies.networks import mlp


def _nets(k: int, sizes: list[int], outs: list[int], activation: str, seed: int = 0) -> list[nn.Sequential]:
    torch.manual_seed(seed)
    nets = [mlp([*sizes, out], activation, output_gain=1.0) for out in outs[:k]]
    with torch.no_grad():  # non-zero biases, so a bias bug shows
        for net in nets:
            for m in net:
                if isinstance(m, nn.Linear):
                    m.bias.normal_(0.0, 0.3)
    return nets


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu"])
@pytest.mark.parametrize("hidden", [(), (16,), (16, 8), (8, 8, 8)])
@pytest.mark.parametrize("outs", [[3, 1, 1], [2, 1, 1, 1]])  # m = 1 and m = 2 cost critics
def test_trunk_forward_and_gradient_match_autograd(activation, hidden, outs):
    """Catches a wrong transpose, a missing bias, a wrong activation derivative or a mis-laid layer in the
    hand-derived forward/backward: every network's output and every weight's gradient equal autograd's
    through the modules themselves (both in float64) to 1e-6."""
    nets = [net.double() for net in _nets(len(outs), [5, *hidden], outs, activation)]
    stack = FlatStack(nets)
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(7, 5, generator=gen, dtype=torch.float64)
    dy = torch.randn(len(outs), 7, max(outs), generator=gen, dtype=torch.float64)
    for k, width in enumerate(outs):
        dy[k, :, width:] = 0.0  # padding: no loss reads it (as in the engine)
    out = stack.forward(x, keep=True)
    stack.backward(dy)
    ref = [copy.deepcopy(net).double() for net in nets]
    total = sum((r(x) * dy[k, :, : outs[k]]).sum() for k, r in enumerate(ref))
    total.backward()
    for k, r in enumerate(ref):
        np.testing.assert_allclose(out[k, :, : outs[k]].numpy(), r(x).detach().numpy(), atol=1e-6)
        lins = [m for m in r if isinstance(m, nn.Linear)]
        for layer, lin in enumerate(lins):
            w, b = stack._layer_views(layer, k)
            gw, gb = _grad_views(stack, layer, k)
            np.testing.assert_allclose(gw[:, : lin.out_features].numpy(), lin.weight.grad.T.numpy(), atol=1e-6)
            np.testing.assert_allclose(gb[: lin.out_features].numpy(), lin.bias.grad.numpy(), atol=1e-6)
            assert torch.equal(w[:, : lin.out_features], nets[k][2 * layer].weight.detach().T)
    # per-network squared norms: the sum of that network's squared gradient entries
    expected = [sum(float(p.grad.pow(2).sum()) for p in r.parameters()) for r in ref]
    np.testing.assert_allclose(stack.network_sq_norms().numpy(), expected, rtol=1e-5)


def _grad_views(stack: FlatStack, layer: int, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    gw, gb = stack.gw[layer], stack.gb[layer]
    if gw.dim() == 2:
        h = stack.sizes[1]
        return gw[:, k * h:(k + 1) * h], gb[k * h:(k + 1) * h]
    return gw[k], gb[k, 0]


def test_pack_unpack_round_trip_and_extras():
    """Catches unpack writing the wrong slice back (or the extras not following the flat buffer)."""
    nets = _nets(3, [4, 6, 6], [2, 1, 1], "tanh")
    extra = nn.Parameter(torch.tensor([0.5, -0.25]))
    before = [copy.deepcopy(n.state_dict()) for n in nets]
    stack = FlatStack(nets, [extra])
    stack.flat.mul_(2.0)
    stack.unpack()
    for net, old in zip(nets, before, strict=True):
        for name, value in net.state_dict().items():
            assert torch.equal(value, 2.0 * old[name]), name
    assert torch.equal(extra.detach(), torch.tensor([1.0, -0.5]))


def test_flat_adam_matches_torch_adam_per_network_lr():
    """Catches a wrong bias correction, moment update or per-entry learning rate: three steps of FlatAdam on
    one buffer with two learning rates equal torch.optim.Adam with two parameter groups to 1e-7."""
    gen = torch.Generator().manual_seed(0)
    a, b = torch.randn(50, generator=gen), torch.randn(30, generator=gen)
    pa, pb = nn.Parameter(a.clone()), nn.Parameter(b.clone())
    ref = torch.optim.Adam([{"params": [pa], "lr": 3e-3}, {"params": [pb], "lr": 1e-3}])
    flat = torch.cat([a, b])
    lr = torch.cat([torch.full((50,), 3e-3), torch.full((30,), 1e-3)])
    adam = FlatAdam(flat)
    for _ in range(3):
        ga, gb = torch.randn(50, generator=gen), torch.randn(30, generator=gen)
        pa.grad, pb.grad = ga.clone(), gb.clone()
        ref.step()
        adam.step(torch.cat([ga, gb]), lr)
    np.testing.assert_allclose(flat.numpy(), torch.cat([pa.detach(), pb.detach()]).numpy(), atol=1e-7)


def _transposed_flat(tensors: list[torch.Tensor]) -> torch.Tensor:
    """A flat layout of per-parameter tensors that is not their plain concatenation: matrices transposed."""
    return torch.cat([(t.T if t.dim() == 2 else t).reshape(-1) for t in tensors])


def test_torch_adam_state_loads_into_flat_adam_and_continues_as_torch_adam():
    """Catches the shared conversion of torch.optim.Adam's state into FlatAdam mis-copying it: a moment lost
    or the two swapped, the step count (Adam's bias correction) dropped, or the parameters read in the state
    dict's key order instead of its param groups' order (the ids are relabelled here so the two differ). A real
    torch.optim.Adam (two groups, two rates) takes 2 steps; its state is converted; one more step of FlatAdam
    equals torch's Adam continuing to 1e-7, moments included, while each of those mis-copies is visibly off."""
    gen = torch.Generator().manual_seed(0)
    shapes, rates = [(3, 4), (4,), (2, 5)], [1e-2, 1e-2, 3e-3]
    params = [nn.Parameter(torch.randn(shape, generator=gen)) for shape in shapes]
    ref = torch.optim.Adam([{"params": params[:2], "lr": 1e-2}, {"params": params[2:], "lr": 3e-3}])
    assert not load_torch_adam_state(FlatAdam(torch.zeros(26)), ref.state_dict(), _transposed_flat)

    def grads() -> list[torch.Tensor]:
        return [torch.randn(shape, generator=gen) for shape in shapes]

    for _ in range(2):
        for p, g in zip(params, grads(), strict=True):
            p.grad = g
        ref.step()
    saved = copy.deepcopy(ref.state_dict())
    relabel = {i: len(params) - 1 - i for i in range(len(params))}  # the same state under other ids
    saved = {"state": {relabel[i]: s for i, s in saved["state"].items()},
             "param_groups": [{**g, "params": [relabel[i] for i in g["params"]]} for g in saved["param_groups"]]}
    start = _transposed_flat([p.detach() for p in params])
    lr = _transposed_flat([torch.full(shape, rate) for shape, rate in zip(shapes, rates, strict=True)])
    g3 = grads()
    for p, g in zip(params, g3, strict=True):
        p.grad = g
    ref.step()
    expected = _transposed_flat([p.detach() for p in params])
    moments = [_transposed_flat([ref.state[p][key] for p in params]) for key in ("exp_avg", "exp_avg_sq")]
    assert float((expected - start).abs().max()) > 1e-3  # the step moved the parameters

    errors = {}
    for variant in ("loaded", "moments swapped", "first moment lost", "step count lost"):
        adam = FlatAdam(start.clone())
        adam.exp_avg.fill_(1.0)  # what the conversion must overwrite
        assert load_torch_adam_state(adam, saved, _transposed_flat)
        assert adam.steps == 2 or variant != "loaded"
        if variant == "moments swapped":
            adam.exp_avg, adam.exp_avg_sq = adam.exp_avg_sq, adam.exp_avg
        elif variant == "first moment lost":
            adam.exp_avg.zero_()
        elif variant == "step count lost":
            adam.steps = 0
        adam.step(_transposed_flat(g3), lr)
        errors[variant] = float((adam.params - expected).abs().nan_to_num(nan=float("inf")).max())  # NaN: off
        if variant == "loaded":
            np.testing.assert_allclose(adam.params.numpy(), expected.numpy(), atol=1e-7)
            for got, want in zip((adam.exp_avg, adam.exp_avg_sq), moments, strict=True):
                np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=1e-6, atol=1e-9)
    assert all(errors[v] > 1e-5 for v in errors if v != "loaded"), errors  # the comparison can fail


def _engine(engine: str, entropy: float = 0.0, max_grad_norm: float = 40.0, m: int = 1):
    torch.manual_seed(0)
    agent = make_actor_critic(gym.spaces.Box(-np.inf, np.inf, (11,)), gym.spaces.Box(-1, 1, (3,)), n_costs=m)
    cfg = FirstOrderConfig(engine=engine, update_iters=3, target_kl=1e9, minibatch_size=64,
                           entropy_coef=entropy, max_grad_norm=max_grad_norm, critic_lr=1e-3)
    return agent, MinibatchOptimizer(agent, cfg, TrainConfig(total_steps=4000, steps_per_epoch=2000))


@pytest.mark.parametrize(("entropy", "max_grad_norm", "m"), [(0.0, 40.0, 1), (0.01, 0.05, 1), (0.0, 40.0, 3)])
def test_whole_update_matches_autograd_engine(entropy, max_grad_norm, m):
    """Catches any divergence of the fast engine from the autograd one over a whole update (3 passes of
    10 minibatches, lr decay, per-network clipping active in the second case, the entropy bonus, a cost
    critic with m = 3 value heads in the third): the same minibatches, final weights equal to 1e-5, the same
    reported losses and KL."""
    results = []
    for engine in ("autograd", "flat"):
        agent, opt = _engine(engine, entropy, max_grad_norm, m)
        assert (opt.fast is not None) == (engine == "flat")
        batch = agent_batch(agent, m=m)
        metrics = opt.run(batch, ppo_clip_loss(0.2))
        results.append((agent.state_dict(), metrics))
    (ref, m_ref), (got, m_got) = results
    moved = max(float((ref[k] - _engine("autograd", m=m)[0].state_dict()[k]).abs().max()) for k in ref)
    assert moved > 1e-3  # the update did something
    for name in ref:
        np.testing.assert_allclose(got[name].numpy(), ref[name].numpy(), atol=1e-5, err_msg=name)
    for key in m_ref:
        assert m_got[key] == pytest.approx(m_ref[key], rel=1e-4, abs=1e-7), key


def test_autograd_checkpoint_resumes_in_flat_engine():
    """Catches a mis-mapped optimiser state when a checkpoint of the autograd engine (every cmdp before the
    flat engine) resumes with the flat one: the next update from the converted state equals the autograd
    engine's own next update."""
    agent_a, opt_a = _engine("autograd")
    batch = agent_batch(agent_a)
    loss = ppo_clip_loss(0.2)
    opt_a.run(batch, loss)
    agent_f, opt_f = _engine("flat")
    agent_f.load_state_dict(agent_a.state_dict())
    opt_f.load_state_dict(copy.deepcopy(opt_a.state_dict()))
    opt_a.run(batch, loss)
    opt_f.run(batch, loss)
    for name, value in agent_a.state_dict().items():
        np.testing.assert_allclose(agent_f.state_dict()[name].numpy(), value.numpy(), atol=1e-5, err_msg=name)


def test_flat_checkpoint_round_trip():
    """Catches optimiser state lost in the flat engine's own state_dict (a resumed run restarting Adam)."""
    agent, opt = _engine("flat")
    batch = agent_batch(agent)
    loss = ppo_clip_loss(0.2)
    opt.run(batch, loss)
    agent2, opt2 = _engine("flat")
    agent2.load_state_dict(agent.state_dict())
    opt2.load_state_dict(copy.deepcopy(opt.state_dict()))
    opt.run(batch, loss)
    opt2.run(batch, loss)
    for name, value in agent.state_dict().items():
        assert torch.equal(agent2.state_dict()[name], value), name


def test_packed_batch_minibatch_equals_plain_indexing():
    """Catches a column mix-up in the packed minibatch (obs, act, logp, params, advantages, returns)."""
    agent, _ = _engine("flat")
    batch = agent_batch(agent, n=50)
    idx = torch.tensor([3, 1, 49, 0, 7])
    got, want = PackedBatch(batch).minibatch(idx), batch.minibatch(idx)
    for name in ("obs", "act", "logp", "old_params", "adv", "adv_c", "ret", "ret_c"):
        assert torch.equal(getattr(got, name), getattr(want, name)), name
    assert got.episodes is batch.episodes


def test_diag_gaussian_equals_independent_normal():
    """Catches a wrong constant, sign or sum in the light Gaussian: log_prob, entropy, KL (both ways and
    against torch's form) and their gradients equal Independent(Normal)'s."""
    gen = torch.Generator().manual_seed(0)
    mean = torch.randn(6, 3, generator=gen, dtype=torch.float64, requires_grad=True)
    log_std = torch.randn(3, generator=gen, dtype=torch.float64, requires_grad=True)
    act = torch.randn(6, 3, generator=gen, dtype=torch.float64)
    other = Independent(Normal(torch.randn(6, 3, dtype=torch.float64, generator=gen),
                               torch.rand(6, 3, dtype=torch.float64, generator=gen) + 0.5), 1)
    light = DiagGaussian(mean, log_std)
    ref = Independent(Normal(mean, log_std.exp().expand(6, 3)), 1)
    pairs = [(light.log_prob(act), ref.log_prob(act)), (light.entropy(), ref.entropy()),
             (kl_divergence(light, other), kl_divergence(ref, other)),
             (kl_divergence(other, light), kl_divergence(other, ref)),
             (kl_divergence(light, DiagGaussian(mean.detach() + 0.3, log_std.detach() - 0.2)),
              kl_divergence(ref, Independent(Normal(mean.detach() + 0.3, (log_std.detach() - 0.2).exp()), 1)))]
    for got, want in pairs:
        np.testing.assert_allclose(got.detach().numpy(), want.detach().numpy(), rtol=1e-12, atol=1e-12)
        g1 = torch.autograd.grad(got.sum(), [mean, log_std], allow_unused=True, retain_graph=True)
        g2 = torch.autograd.grad(want.sum(), [mean, log_std], allow_unused=True, retain_graph=True)
        for a, b in zip(g1, g2, strict=True):
            if a is None or b is None:
                assert (a is None or float(a.abs().max()) == 0) and (b is None or float(b.abs().max()) == 0)
            else:
                np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-10, atol=1e-12)


def test_engine_setting_refuses_unknown_value():
    """Catches a typo'd engine silently running the default."""
    from cmdp.errors import BadInputError

    with pytest.raises(BadInputError, match="engine"):
        FirstOrderConfig(engine="fast").validate()
