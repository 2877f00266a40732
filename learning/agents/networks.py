"""DDPG's networks and the hand-written passes and optimiser step that train them fast on CPU.

:class:`Actor` and :class:`Critic` are :class:`MLP` s; :class:`MLPPass` is an MLP's forward and
backward pass in tensors allocated once, :class:`FlatAdam` one fused Adam kernel over parameters
moved into one flat tensor (:func:`flatten_`). :class:`learning.agents.ddpg.DDPG` uses them for its
gradient steps; tests/test_ddpg.py checks them against autograd and ``torch.optim.Adam``.
"""

from __future__ import annotations

from typing import cast

import torch
from torch import nn

LAYERNORM_EPS = 1e-5


class MLP(nn.Module):
    """Linear layers with ReLU between them (optionally LayerNorm before each ReLU), callable with its own
    or with other (e.g. detached) weights."""

    def __init__(self, sizes: tuple[int, ...] | list[int], layernorm: bool = False) -> None:
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(sizes[i], sizes[i + 1]) for i in range(len(sizes) - 1))
        self.layernorm = layernorm

    def flat_params(self) -> list[torch.Tensor]:
        linears = [cast(nn.Linear, layer) for layer in self.layers]
        return [p for layer in linears for p in (layer.weight, layer.bias)]

    def frozen_params(self) -> list[torch.Tensor]:
        """The weights detached: the net as a function whose gradients reach only its input."""
        return [p.detach() for p in self.flat_params()]

    def forward(self, x: torch.Tensor, params: list[torch.Tensor] | None = None) -> torch.Tensor:
        ps = params if params is not None else self.flat_params()
        n = len(ps) // 2
        for i in range(n):
            x = nn.functional.linear(x, ps[2 * i], ps[2 * i + 1])
            if i < n - 1:
                if self.layernorm:
                    x = nn.functional.layer_norm(x, x.shape[-1:], eps=LAYERNORM_EPS)
                x = torch.relu_(x)  # in place: linear's backward needs its input, not its output
        return x


def relu_backward_(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """grad where the ReLU's output is > 0, else 0, in place: autograd's ReluBackward kernel, without
    the mask that grad * (out > 0) would allocate (~5x slower)."""
    return torch.ops.aten.threshold_backward.grad_input(grad, out, 0.0, grad_input=grad)


def flatten_(params: list[nn.Parameter]) -> torch.Tensor:
    """Move ``params`` into one new flat tensor, each parameter becoming a view of it (values kept),
    and return it.

    Why: an optimiser step or a soft target update on one tensor is one kernel call, not one per
    parameter; the parameters stay the same Python objects (modules and optimisers hold them).
    """
    flat = params[0].new_empty(sum(p.numel() for p in params))
    offset = 0
    for p in params:
        view = flat[offset : offset + p.numel()].view_as(p)
        view.copy_(p.detach())
        p.data = view
        offset += p.numel()
    return flat


def flat_grads_(params: list[nn.Parameter]) -> torch.Tensor:
    """Give each of ``params`` a zero ``.grad`` that is a view of one new flat tensor, and return it."""
    flat = params[0].new_zeros(sum(p.numel() for p in params))
    offset = 0
    for p in params:
        p.grad = flat[offset : offset + p.numel()].view_as(p)
        offset += p.numel()
    return flat


# A stretch of the flat tensors as torch._fused_adam_ takes it: params, grads, exp_avgs, exp_avg_sqs, steps.
Span = tuple[
    list[torch.Tensor], list[torch.Tensor], list[torch.Tensor], list[torch.Tensor], list[torch.Tensor]
]


class FlatAdam:
    """Steps a fused :class:`torch.optim.Adam` whose parameters are consecutive views of one flat
    tensor (see :func:`flatten_`) with one ``torch._fused_adam_`` call per parameter group, or one in
    all when the groups' hyper-parameters agree: the kernel ``Adam.step()`` runs, on flat tensors.

    Why: ``Adam.step()`` spends ~0.3 ms of Python per call (grouping and checking a dozen small
    tensors) around a ~20 us kernel, a sixth of a 64x64 DDPG gradient step. The optimiser keeps its
    per-parameter state, as views of the flat moments, so its ``state_dict`` is torch's usual one
    (checkpoints of either layout load into the other) and ``opt.step()`` (the autograd path) works
    on the same numbers. Call :meth:`adopt_state` after ``opt.load_state_dict``. Where the kernel does
    not apply (Adam not fused, e.g. on MPS), :meth:`step` is ``opt.step()``.
    """

    def __init__(self, opt: torch.optim.Adam, flat: torch.Tensor, grad: torch.Tensor) -> None:
        self.opt = opt
        self._kernel = getattr(torch, "_fused_adam_", None)
        groups = opt.param_groups
        self.fast = self._kernel is not None and all(
            g["fused"]
            and not (g["amsgrad"] or g["differentiable"] or g["capturable"])
            and not g.get("decoupled_weight_decay", False)
            for g in groups
        )
        self._params = [p for g in groups for p in g["params"]]
        self._offsets: list[int] = []
        self._exp_avg, self._exp_avg_sq = torch.zeros_like(flat), torch.zeros_like(flat)
        self._steps = torch.zeros(len(self._params), dtype=torch.float32, device=flat.device)
        self._one = self._steps.new_tensor(1.0)  # a tensor: adding a Python 1 costs a conversion

        def span(start: int, end: int, k: int) -> Span:
            m, v = self._exp_avg, self._exp_avg_sq
            return [flat[start:end]], [grad[start:end]], [m[start:end]], [v[start:end]], [self._steps[k]]

        self._spans: list[Span] = []
        bounds = []
        # Per group: the range of its parameters' indices (k) and its range in the flat tensor.
        self._groups: list[tuple[int, int, int, int]] = []
        for g in groups:
            k, start = len(self._offsets), self._offset(g["params"][0], flat)
            end = start
            for p in g["params"]:
                if self._offset(p, flat) != end:
                    raise ValueError(
                        "FlatAdam: the optimiser's parameters must tile the flat tensor in order"
                    )
                self._offsets.append(end)
                end += p.numel()
            self._spans.append(span(start, end, k))
            bounds.append((start, end))
            self._groups.append((k, len(self._offsets), start, end))
        # All groups as one stretch, for when their hyper-parameters agree and so do their steps (they
        # do unless a group was restarted, :meth:`restart_group`).
        adjacent = all(a[1] == b[0] for a, b in zip(bounds, bounds[1:], strict=False))
        self._all = span(bounds[0][0], bounds[-1][1], 0) if adjacent else None
        self._steps_agree = True
        self.adopt_state()

    @staticmethod
    def _offset(p: torch.Tensor, flat: torch.Tensor) -> int:
        if p.untyped_storage().data_ptr() != flat.untyped_storage().data_ptr():
            return -1
        return int(p.storage_offset() - flat.storage_offset())

    def adopt_state(self) -> None:
        """Move the optimiser's per-parameter state (e.g. just loaded) into the flat moments and make it
        views of them again; a parameter without state starts from zeros, as ``Adam`` would."""
        if not self.fast:
            return
        for k, (p, start) in enumerate(zip(self._params, self._offsets, strict=True)):
            m = self._exp_avg[start : start + p.numel()].view_as(p)
            v = self._exp_avg_sq[start : start + p.numel()].view_as(p)
            st = self.opt.state.get(p) or {}
            if "exp_avg" in st:
                m.copy_(st["exp_avg"])
                v.copy_(st["exp_avg_sq"])
                self._steps[k].fill_(st["step"])
            else:
                m.zero_()
                v.zero_()
                self._steps[k].zero_()
            self.opt.state[p] = {"step": self._steps[k], "exp_avg": m, "exp_avg_sq": v}
        # One kernel call for all groups takes the first parameter's step count for every parameter.
        self._steps_agree = bool((self._steps == self._steps[0]).all())

    def restart_group(self, i: int) -> None:
        """Forget parameter group ``i``'s Adam state: its moments and step counts become a fresh Adam's
        (zero), so that its next step is Adam's first, bias correction included. DDPG's critic warm-up
        restarts the actor's group after each of its steps: its gradients were zero, its moments still
        are, but its step count would otherwise have run on, and with it the bias correction that keeps
        Adam's first steps at the learning rate (a counter run on makes them several times larger)."""
        if not self.fast:
            for p in self.opt.param_groups[i]["params"]:
                self.opt.state.pop(p, None)  # Adam starts a parameter without state afresh
            return
        k0, k1, start, end = self._groups[i]
        self._exp_avg[start:end].zero_()
        self._exp_avg_sq[start:end].zero_()
        self._steps[k0:k1].zero_()
        self._steps_agree = len(self._groups) == 1

    def step(self) -> None:
        """One Adam step of every parameter from its ``.grad`` (the flat gradient tensor)."""
        if not self.fast:
            self.opt.step()
            return
        self._steps.add_(self._one)
        hyper = [
            (g["lr"], g["betas"], g["eps"], g["weight_decay"], g["maximize"]) for g in self.opt.param_groups
        ]
        runs = zip(self._spans, hyper)
        if self._all is not None and self._steps_agree and hyper.count(hyper[0]) == len(hyper):
            runs = zip([self._all], hyper)
        for (params, grads, exp_avgs, exp_avg_sqs, steps), (lr, (beta1, beta2), eps, decay, maximize) in runs:
            self._kernel(  # type: ignore[misc]
                params,
                grads,
                exp_avgs,
                exp_avg_sqs,
                [],
                steps,
                lr=lr,
                beta1=beta1,
                beta2=beta2,
                weight_decay=decay,
                eps=eps,
                amsgrad=False,
                maximize=maximize,
                grad_scale=None,
                found_inf=None,
            )


class MLPPass:
    """An :class:`MLP`'s forward and hand-written backward pass on up to ``rows`` rows, in tensors
    allocated once; :meth:`bind` fixes the input and output-gradient tensors of a minibatch size.

    Why not autograd: it allocates every activation and gradient anew at each step (a fresh 256x256
    float tensor costs page faults, ~1 ms per DDPG step at 256x256) and its per-op bookkeeping is
    most of the step at 64x64. DDPG's graph never changes, so we write it out. The gradients are
    autograd's up to floating-point reassociation (tests/test_ddpg.py checks against autograd).
    The parameters' ``.grad`` (written in place) must exist unless the pass is forward only. With
    ``like``, the pass works in that pass's tensors (for a target network, whose pass is over before
    its online twin's begins).
    """

    def __init__(self, mlp: MLP, rows: int, like: MLPPass | None = None) -> None:
        params = mlp.flat_params()
        self.weights, self.biases = params[0::2], params[1::2]
        self.layernorm = mlp.layernorm
        # Constants as tensors of the parameters' dtype: a Python float costs a conversion per op.
        self.eps = self.weights[0].new_tensor(LAYERNORM_EPS)
        self.outs: list[torch.Tensor]  # layer outputs (after ReLU)
        self.grads: list[torch.Tensor]  # dLoss/d each hidden layer's linear output
        self.normed: list[torch.Tensor]
        self.row_stats: list[torch.Tensor]
        self.row_mean: list[torch.Tensor]
        self.scratch: list[torch.Tensor]
        if like is not None:
            self.outs, self.grads, self.normed = like.outs, like.grads, like.normed
            self.row_stats, self.row_mean, self.scratch = like.row_stats, like.row_mean, like.scratch
            return
        self.outs = [w.new_empty(rows, w.shape[0]) for w in self.weights]
        self.grads = [w.new_empty(rows, w.shape[0]) for w in self.weights[:-1]]
        hidden = self.weights[:-1] if mlp.layernorm else []
        # LayerNorm from matrix products (row means) and in-place ops into these tensors: nothing is
        # allocated or copied per step, and over a whole step it is as fast as native_layer_norm and
        # its backward or faster. Per hidden layer: the linear output, normalised in place (kept for
        # the backward pass), and row statistics; one scratch per width.
        self.normed = [w.new_empty(rows, w.shape[0]) for w in hidden]
        self.row_stats = [w.new_empty(rows, 3) for w in hidden]  # mean, 1/std, a second mean
        self.row_mean = [w.new_full((w.shape[0], 1), 1.0 / w.shape[0]) for w in hidden]
        scratch = {w.shape[0]: w.new_empty(rows, w.shape[0]) for w in hidden}
        self.scratch = [scratch[w.shape[0]] for w in hidden]

    def bind(self, x: torch.Tensor, grad_out: torch.Tensor | None = None, weight_rows: int = 0) -> BoundPass:
        """The pass on input ``x`` (all its rows); ``grad_out``: where the caller writes dLoss/d output
        before :meth:`BoundPass.backward`, which takes the weight gradients from the first
        ``weight_rows`` rows (``None``: forward only)."""
        return BoundPass(self, x, grad_out, weight_rows)


class BoundPass:
    """An :class:`MLPPass` on fixed tensors, every view it uses taken once: slicing the buffers at
    each step was ~70 small ops per DDPG step."""

    def __init__(
        self, net: MLPPass, x: torch.Tensor, grad_out: torch.Tensor | None, weight_rows: int
    ) -> None:
        n, r, last = len(x), weight_rows, len(net.weights) - 1
        outs = [o[:n] for o in net.outs]
        inputs = [x, *outs[:-1]]
        self.out = outs[-1]
        self.layernorm = net.layernorm
        self._eps = net.eps
        self._forward = [
            (b, w.t(), h, out) for w, b, h, out in zip(net.weights, net.biases, inputs, outs, strict=True)
        ]
        self._norm = [
            (y[:n], s[:n], st[:n, 0:1], st[:n, 1:2], st[:n, 2:3], avg)
            for y, s, st, avg in zip(net.normed, net.scratch, net.row_stats, net.row_mean, strict=True)
        ]
        self._backward: list[tuple[torch.Tensor, ...]] = []
        if grad_out is None:
            return
        grads = [*(g[:n] for g in net.grads), grad_out]  # dLoss/d each layer's linear output
        for i in reversed(range(last + 1)):
            w, b, g, h = net.weights[i], net.biases[i], grads[i], inputs[i]
            assert w.grad is not None and b.grad is not None
            below = (grads[i - 1], inputs[i]) if i > 0 else (g, h)  # (unused for the first layer)
            self._backward.append((g[:r].t(), h[:r], w.grad, g[:r], b.grad, g, w, *below))
        self.first_grad = grads[0]

    def forward(self) -> torch.Tensor:
        """The MLP on the bound input (as :meth:`MLP.forward`), keeping the activations for backward."""
        last = len(self._forward) - 1
        for i, (b, wt, h, out) in enumerate(self._forward):
            if i == last:
                return torch.addmm(b, h, wt, out=out)  # = nn.functional.linear(h, w, b)
            if not self.layernorm:
                torch.relu_(torch.addmm(b, h, wt, out=out))
                continue
            y, sq, mean, rstd, _, avg = self._norm[i]
            torch.addmm(b, h, wt, out=y)
            y.sub_(torch.mm(y, avg, out=mean))
            # mean((z - mean)^2 + eps): the biased variance plus eps, as layer_norm's.
            torch.mm(torch.addcmul(self._eps, y, y, out=sq), avg, out=rstd)
            torch.clamp_min(y.mul_(rstd.rsqrt_()), 0.0, out=out)  # ReLU(LayerNorm(z))
        return self.out

    def backward(self) -> torch.Tensor:
        """Backpropagate the bound output gradient to every layer, writing the parameters' ``.grad``;
        returns dLoss/d the first layer's linear output (all rows), from which the caller takes the
        gradient w.r.t. the input it needs."""
        last = len(self._backward) - 1
        for i, (g_t, h, w_grad, g_rows, b_grad, g, w, g_below, out_below) in enumerate(self._backward):
            torch.mm(g_t, h, out=w_grad)
            torch.sum(g_rows, 0, out=b_grad)
            if i == last:
                break
            relu_backward_(torch.mm(g, w, out=g_below), out_below)
            if self.layernorm:
                # LayerNorm's backward without affine: (g - mean(g) - y mean(g y)) / std, in place.
                y, sq, mean, rstd, mean_gy, avg = self._norm[last - 1 - i]
                torch.mm(g_below, avg, out=mean)
                torch.mm(torch.mul(g_below, y, out=sq), avg, out=mean_gy)
                g_below.sub_(mean).addcmul_(y, mean_gy, value=-1.0).mul_(rstd)
        return self.first_grad


class Actor(nn.Module):
    """Deterministic policy s -> a in [-act_limit, act_limit]^act_dim."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], act_limit: float, output: str
    ) -> None:
        super().__init__()
        self.act_limit = act_limit
        self.output = output
        self.net = MLP([obs_dim, *hidden, act_dim])
        self.norm = nn.LayerNorm(act_dim) if output == "layernorm" else None

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.squash(self.net(obs))

    def squash(self, z: torch.Tensor) -> torch.Tensor:
        """The action of pre-activation ``z`` (the network's output)."""
        if self.norm is not None:
            # The authors' actor: LayerNorm outputs of ~+-1 clipped to the bound, i.e. mostly saturated.
            return self.norm(z).clamp(-self.act_limit, self.act_limit)
        return torch.tanh(z) * self.act_limit


class Critic(nn.Module):
    """Action value (s, a) -> Q; ``params`` evaluates it with other weights (the actor's loss uses detached ones)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        layernorm: bool = False,
        action_scale: float = 1.0,
    ) -> None:
        super().__init__()
        self.net = MLP([obs_dim + act_dim, *hidden, 1], layernorm=layernorm)
        self.action_scale = action_scale  # the network sees action * action_scale

    def forward(
        self, obs: torch.Tensor, act: torch.Tensor, params: list[torch.Tensor] | None = None
    ) -> torch.Tensor:
        return self.net(torch.cat([obs, act * self.action_scale], dim=-1), params).squeeze(-1)
