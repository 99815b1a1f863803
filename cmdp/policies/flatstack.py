"""K same-shaped MLPs in one flat parameter buffer, with a hand-derived forward and backward.

The first-order update trains the actor's MLP, the reward critic and ``m >= 1`` cost critics together on
64-sample minibatches, where a step costs the launch of its kernels, not their arithmetic. ``FlatStack``
holds all their weights (and the actor's other parameters, such as a Gaussian's log-std) in one flat float32
buffer ``flat [P]`` with a gradient buffer ``grad [P]`` of the same layout, and evaluates the trunk without
autograd: the first layer, which every network reads from the same input, is one ``addmm`` over the
concatenated weights ``[in, K*H1]``; every later layer is one ``baddbmm`` over ``[K, H, H']``; the output
layers are zero-padded to the widest. ``backward(dy)`` writes the exact gradient of the trunk into ``grad``
from the output gradient ``dy [K, B, out]`` (which the caller gets from autograd on its loss head), a handful
of batched matmuls and the activation's derivative. ``owner [P]`` names the network of every entry, so
per-network gradient norms and learning rates are one ``index_add`` / one gather.

Layout of ``flat`` (float32), layer-major: ``W0 [in, K*H1] | b0 [K*H1] | W1 [K, H1, H2] | b1 [K, 1, H2] | ...
| W_L [K, H_L, out] | b_L [K, 1, out] | extras...``. Activations with a derivative written here: tanh, relu,
elu (``SUPPORTED_ACTIVATIONS``); ``FlatStack.supports`` says whether a set of networks fits.
"""

from __future__ import annotations

import torch
from torch import nn

from cmdp.errors import BadInputError

SUPPORTED_ACTIVATIONS: dict[type[nn.Module], str] = {nn.Tanh: "tanh", nn.ReLU: "relu", nn.ELU: "elu"}


def _linears(net: nn.Sequential) -> list[nn.Linear]:
    return [m for m in net if isinstance(m, nn.Linear)]


class FlatStack:
    """``nets`` (``nn.Sequential`` of Linear and one activation, equal hidden sizes and input) and ``extras``
    (parameters of the first network outside its MLP, e.g. a log-std), in one flat buffer.

    ``pack()`` copies the modules' values in, ``unpack()`` copies ``flat`` back into the modules; between
    the two, ``flat`` is the truth. Shapes: ``x [B, in]``, outputs ``[K, B, out]`` (network k's own output is
    ``[:, :out_dims[k]]`` of row k).
    """

    def __init__(self, nets: list[nn.Sequential], extras: list[nn.Parameter] | tuple = ()) -> None:
        if not self.supports(nets):
            raise BadInputError("FlatStack needs networks of Linear layers with the same hidden sizes, the same "
                             f"input and one activation among {sorted(SUPPORTED_ACTIVATIONS.values())}")
        self.nets, self.extras = list(nets), list(extras)
        self.layers = [_linears(net) for net in nets]
        acts = {type(m) for net in nets for m in net if not isinstance(m, nn.Linear)}
        self.activation = SUPPORTED_ACTIVATIONS[acts.pop()] if acts else "identity"
        self.K = K = len(nets)
        self.out_dims = [layers[-1].out_features for layers in self.layers]
        first = self.layers[0]
        self.sizes = [first[0].in_features] + [lin.out_features for lin in first[:-1]] + [max(self.out_dims)]
        depth = len(first)
        # (shape of W, shape of b) per layer; layer 0 reads one shared input, so its K weights sit side by side
        shapes: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
        for layer in range(depth):
            n_in, n_out = self.sizes[layer], self.sizes[layer + 1]
            if layer == 0 and depth > 1:
                shapes.append(((n_in, K * n_out), (K * n_out,)))
            else:
                shapes.append(((K, n_in, n_out), (K, 1, n_out)))
        total = sum(_numel(w) + _numel(b) for w, b in shapes) + sum(p.numel() for p in self.extras)
        dtype = first[0].weight.dtype
        self.flat = torch.zeros(total, dtype=dtype)
        self.grad = torch.zeros(total, dtype=dtype)
        self.owner = torch.zeros(total, dtype=torch.long)
        self.w: list[torch.Tensor] = []  # views into flat / grad, one per layer
        self.b: list[torch.Tensor] = []
        self.gw: list[torch.Tensor] = []
        self.gb: list[torch.Tensor] = []
        offset = 0
        for layer, (ws, bs) in enumerate(shapes):
            for shape, vals, grads in ((ws, self.w, self.gw), (bs, self.b, self.gb)):
                n = _numel(shape)
                vals.append(self.flat[offset:offset + n].view(shape))
                grads.append(self.grad[offset:offset + n].view(shape))
                own = self.owner[offset:offset + n].view(shape)
                if layer == 0 and depth > 1:  # columns k*H1 .. (k+1)*H1 belong to network k
                    own.copy_(torch.arange(K).repeat_interleave(self.sizes[1]).expand(shape))
                else:
                    own.copy_(torch.arange(K).view(K, 1, 1).expand(shape))
                offset += n
        self.extra_views, self.extra_grads = [], []
        for p in self.extras:
            self.extra_views.append(self.flat[offset:offset + p.numel()].view(p.shape))
            self.extra_grads.append(self.grad[offset:offset + p.numel()].view(p.shape))
            offset += p.numel()  # owner 0: the first network's (the actor's)
        self._saved: list[torch.Tensor] = []
        # one-hot [K, P] of owner: per-network sums of squares and per-network scales are one mv each
        self.onehot = torch.zeros(K, total, dtype=dtype)
        self.onehot[self.owner, torch.arange(total)] = 1.0
        self.pack()

    @staticmethod
    def supports(nets: list[nn.Sequential]) -> bool:
        """Whether ``nets`` can be stacked: Linear layers with one supported activation, same hidden sizes."""
        if not nets:
            return False
        layers = [_linears(net) for net in nets]
        if any(not ls for ls in layers):
            return False
        acts = {type(m) for net in nets for m in net if not isinstance(m, nn.Linear)}
        if len(acts) > 1 or any(a not in SUPPORTED_ACTIVATIONS for a in acts):
            return False
        for net, ls in zip(nets, layers, strict=True):  # Linear, act, Linear, act, ..., Linear
            if len(net) != 2 * len(ls) - 1 or any(not isinstance(net[2 * i], nn.Linear) for i in range(len(ls))):
                return False
            if any(lin.bias is None for lin in ls):
                return False
        shapes = {tuple((lin.in_features, lin.out_features) for lin in ls[:-1]) for ls in layers}
        return len(shapes) == 1 and len({ls[-1].in_features for ls in layers}) == 1 and \
            len({ls[0].in_features for ls in layers}) == 1

    def _layer_views(self, layer: int, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Network k's (weight [in, out], bias [out]) views of layer ``layer`` (padded columns included)."""
        w, b = self.w[layer], self.b[layer]
        if w.dim() == 2:
            h = self.sizes[1]
            return w[:, k * h:(k + 1) * h], b[k * h:(k + 1) * h]
        return w[k], b[k, 0]

    @torch.no_grad()
    def pack(self) -> None:
        """Copy the modules' current values into ``flat`` (padding stays zero)."""
        for k, layers in enumerate(self.layers):
            for layer, lin in enumerate(layers):
                w, b = self._layer_views(layer, k)
                w[:, : lin.out_features] = lin.weight.T
                b[: lin.out_features] = lin.bias
        for view, p in zip(self.extra_views, self.extras, strict=True):
            view.copy_(p)

    @torch.no_grad()
    def unpack(self) -> None:
        """Copy ``flat`` back into the modules."""
        for k, layers in enumerate(self.layers):
            for layer, lin in enumerate(layers):
                w, b = self._layer_views(layer, k)
                lin.weight.copy_(w[:, : lin.out_features].T)
                lin.bias.copy_(b[: lin.out_features])
        self.sync_extras()

    @torch.no_grad()
    def sync_extras(self) -> None:
        """Copy the extras' values from ``flat`` into their parameters (after an optimiser step)."""
        for view, p in zip(self.extra_views, self.extras, strict=True):
            p.copy_(view)

    def _act(self, z: torch.Tensor) -> torch.Tensor:
        if self.activation == "tanh":  # tanh z = 2 sigmoid(2z) - 1: the same function, ~3x faster here
            return z.mul_(2.0).sigmoid_().mul_(2.0).sub_(1.0)
        if self.activation == "relu":
            return z.relu_()
        return torch.nn.functional.elu(z, inplace=True)

    def _act_grad(self, dh: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """d loss / d pre-activation from d loss / d h and h = act(z) (in place on ``dh``)."""
        if self.activation == "tanh":
            return dh.mul_(1.0 - h * h)
        if self.activation == "relu":
            return dh.mul_(h > 0)
        return dh.mul_(torch.where(h > 0, 1.0, h + 1.0))  # elu (alpha 1): d/dz = 1 (z > 0), e^z = h + 1

    @torch.no_grad()
    def forward(self, x: torch.Tensor, keep: bool = False) -> torch.Tensor:
        """``x [B, in] -> [K, B, out]`` with no autograd graph; ``keep`` saves what ``backward`` needs."""
        K, depth = self.K, len(self.w)
        B = x.shape[0]
        saved = [x] if keep else []
        if depth == 1:
            if keep:
                self._saved = saved
            return torch.baddbmm(self.b[0], x.expand(K, *x.shape), self.w[0])
        h = self._act(torch.addmm(self.b[0], x, self.w[0]))  # [B, K*H1]
        if keep:
            saved.append(h)
        h = h.view(B, K, self.sizes[1]).transpose(0, 1)  # [K, B, H1] (a view)
        for layer in range(1, depth):
            z = torch.baddbmm(self.b[layer], h, self.w[layer])
            if layer < depth - 1:
                h = self._act(z)
                if keep:
                    saved.append(h)
            else:
                h = z
        if keep:
            self._saved = saved
        return h

    @torch.no_grad()
    def backward(self, dy: torch.Tensor) -> None:
        """Write the trunk's gradient into ``grad`` (weights and biases; extras are the caller's) from
        ``dy = d loss / d out [K, B, out]`` of the last ``forward(..., keep=True)``."""
        x, *hs = self._saved
        K, depth = self.K, len(self.w)
        B = x.shape[0]
        if depth == 1:
            torch.bmm(x.T.expand(K, *x.T.shape), dy, out=self.gw[0])
            torch.sum(dy, dim=1, keepdim=True, out=self.gb[0])
            return
        h1 = hs[0].view(B, K, self.sizes[1]).transpose(0, 1)
        stacked = [h1] + hs[1:]  # the input of layers 1 .. depth-1, each [K, B, H]
        d = dy
        for layer in range(depth - 1, 0, -1):
            h_in = stacked[layer - 1]
            torch.bmm(h_in.transpose(1, 2), d, out=self.gw[layer])
            torch.sum(d, dim=1, keepdim=True, out=self.gb[layer])
            d = self._act_grad(torch.bmm(d, self.w[layer].transpose(1, 2)), h_in)
        d = d.transpose(0, 1).reshape(B, K * self.sizes[1])  # [B, K*H1]
        torch.mm(x.T, d, out=self.gw[0])
        torch.sum(d, dim=0, out=self.gb[0])

    def from_stacked(self, weights: list[torch.Tensor], biases: list[torch.Tensor],
                     extras: list[torch.Tensor]) -> torch.Tensor:
        """A flat ``[P]`` tensor from per-layer tensors in ``StackedMLP``'s layout (weights ``[K, in, out]``,
        biases ``[K, 1, out]``) and the extras: to read optimiser state saved by the autograd engine."""
        out = torch.zeros_like(self.flat)
        offset = 0
        for layer, (w, b) in enumerate(zip(weights, biases, strict=True)):
            if self.w[layer].dim() == 2:  # [K, in, H1] -> [in, K*H1]
                w = w.permute(1, 0, 2).reshape(self.w[layer].shape)
            for t in (w, b):
                n = t.numel()
                out[offset:offset + n] = t.reshape(-1)
                offset += n
        for t in extras:
            out[offset:offset + t.numel()] = t.reshape(-1)
            offset += t.numel()
        if offset != out.numel():
            raise BadInputError(f"stacked tensors hold {offset} entries, the flat layout {out.numel()}")
        return out

    def network_sq_norms(self) -> torch.Tensor:
        """Squared gradient norm of each network ``[K]`` (extras counted with network 0)."""
        return torch.mv(self.onehot, self.grad * self.grad)

    def per_entry(self, values: torch.Tensor) -> torch.Tensor:
        """Spread per-network ``values [K]`` over the entries ``[P]`` (each entry gets its network's)."""
        return torch.mv(self.onehot.T, values)


def _numel(shape: tuple[int, ...]) -> int:
    n = 1
    for s in shape:
        n *= s
    return n
