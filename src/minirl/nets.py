"""Network pieces the agents share: MLPs, a batched critic ensemble, and Polyak averaging."""

import math
from contextlib import contextmanager

import torch
from torch import nn


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, activation=nn.ReLU) -> nn.Sequential:
    """in_dim -> hidden[0] -> ... -> out_dim, with `activation` between layers (none at the end)."""
    sizes = [in_dim, *hidden, out_dim]
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


class EnsembleLinear(nn.Module):
    """`n` independent linear layers applied as one batched matrix multiply.

    Input [n, B, in] (or [B, in], shared by all members), output [n, B, out]. Each member is
    initialised like `nn.Linear`, so an ensemble of one is an ordinary layer.
    """

    def __init__(self, n: int, in_dim: int, out_dim: int):
        super().__init__()
        bound = 1.0 / math.sqrt(in_dim)  # nn.Linear's default initialisation range
        self.weight = nn.Parameter(torch.empty(n, in_dim, out_dim).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n, 1, out_dim).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            x = x.expand(self.weight.shape[0], *x.shape)
        return torch.baddbmm(self.bias, x, self.weight)


class CriticEnsemble(nn.Module):
    """`n` Q-networks Q_i(s, a), each obs+act -> hidden -> 1, evaluated together.

    DDPG uses n=1; TD3 and SAC use n=2 (twin critics). Computing the members as one batched
    ensemble, rather than n separate networks, does the same arithmetic in fewer, larger kernels.
    forward(obs [B, obs_dim], act [B, act_dim]) -> Q-values [n, B].
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], n: int):
        super().__init__()
        sizes = [obs_dim + act_dim, *hidden, 1]
        self.layers = nn.ModuleList(EnsembleLinear(n, a, b) for a, b in zip(sizes, sizes[1:], strict=False))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], dim=-1)
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x.squeeze(-1)


@torch.no_grad()
def polyak_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * source, for every parameter (one fused kernel)."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


@contextmanager
def frozen(module: nn.Module):
    """Compute gradients through `module` but not for its parameters (the actor's critic pass)."""
    params = list(module.parameters())
    for p in params:
        p.requires_grad_(False)
    try:
        yield module
    finally:
        for p in params:
            p.requires_grad_(True)


def gradient_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    """One step of `optimizer` down the gradient of `loss` (gradients cleared first)."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


class FusedAdam(torch.optim.Adam):
    """torch's fused Adam, stepped through tensor lists gathered once instead of on every step.

    `torch.optim.Adam.step` regroups every parameter and its state by device and dtype on each
    call. For these small networks that Python bookkeeping costs about as much as the fused
    kernel itself, and it is repeated three or four times per environment step. The tensors never
    change between steps, so they are gathered after the first step (which torch's own code does,
    creating the state) and handed to the same kernel, `torch._fused_adam_`, directly. The
    arithmetic, `state_dict()` and `load_state_dict()` are Adam's own, so results and checkpoints
    are unchanged (tests/test_offpolicy.py checks both).
    """

    def __init__(self, params, lr: float):
        super().__init__(params, lr=lr, fused=True)
        self._state_lists = None  # per param group: (params, exp_avgs, exp_avg_sqs, steps)

    def load_state_dict(self, state_dict: dict) -> None:
        super().load_state_dict(state_dict)
        self._state_lists = None  # the state tensors were replaced: gather them again

    @torch.no_grad()
    def step(self, closure=None):
        if closure is not None or self._state_lists is None or any(
                p.grad is None for group in self.param_groups for p in group["params"]):
            loss = super().step(closure)
            self._gather_state()
            return loss
        for group, (params, exp_avgs, exp_avg_sqs, steps) in zip(
                self.param_groups, self._state_lists, strict=True):
            beta1, beta2 = group["betas"]
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(params, [p.grad for p in params], exp_avgs, exp_avg_sqs, [], steps,
                               amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2,
                               weight_decay=group["weight_decay"], eps=group["eps"],
                               maximize=False, grad_scale=None, found_inf=None)
        return None

    def _gather_state(self) -> None:
        lists = []
        for group in self.param_groups:
            params = group["params"]
            if group["amsgrad"] or group["maximize"] or not all(p in self.state for p in params):
                self._state_lists = None  # a case the fast path does not cover: stay on torch's
                return
            states = [self.state[p] for p in params]
            lists.append((params, [s["exp_avg"] for s in states],
                          [s["exp_avg_sq"] for s in states], [s["step"] for s in states]))
        self._state_lists = lists


def adam(params, lr: float) -> FusedAdam:
    """Adam with the fused kernel (CPU and CUDA) and the cached fast path of `FusedAdam`."""
    return FusedAdam(params, lr=lr)
