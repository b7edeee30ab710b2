"""Running statistics for normalising observations and scaling rewards (used by PPO).

Both are `nn.Module`s whose statistics are buffers, so they are saved in checkpoints and, for
the observation normaliser, in the policy weights: evaluation must normalise the same way.
"""

import torch
from torch import nn


class RunningMeanStd(nn.Module):
    """Mean and variance of everything seen so far, merged batch by batch (Chan et al., 1979)."""

    def __init__(self, shape: tuple[int, ...], clip: float = 10.0, epsilon: float = 1e-8):
        super().__init__()
        self.clip, self.epsilon = clip, epsilon
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(epsilon, dtype=torch.float64))

    @torch.no_grad()
    def update(self, batch: torch.Tensor) -> None:
        batch = batch.to(torch.float64).reshape(-1, *self.mean.shape)
        batch_mean, batch_var, n = batch.mean(0), batch.var(0, unbiased=False), batch.shape[0]
        delta, total = batch_mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var.copy_((self.var * self.count + batch_var * n + delta.pow(2) * self.count * n / total)
                       / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(x - mean) / std, clipped to [-clip, clip]."""
        z = (x - self.mean.to(x.dtype)) / torch.sqrt(self.var.to(x.dtype) + self.epsilon)
        return z.clamp(-self.clip, self.clip)


class RewardScaler(nn.Module):
    """Divides rewards by the running std of the discounted return (Engstrom et al., 2020).

    Each copy of the environment keeps its own discounted return, reset when its episode ends.
    """

    def __init__(self, num_envs: int, gamma: float, clip: float = 10.0):
        super().__init__()
        self.gamma, self.clip = gamma, clip
        self.returns = RunningMeanStd((), clip=float("inf"))
        self.register_buffer("discounted", torch.zeros(num_envs, dtype=torch.float64))

    @torch.no_grad()
    def forward(self, rewards: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        self.discounted.mul_(self.gamma).add_(rewards.to(torch.float64))
        self.returns.update(self.discounted)
        self.discounted.masked_fill_(done, 0.0)
        scaled = rewards / torch.sqrt(self.returns.var.to(rewards.dtype) + 1e-8)
        return scaled.clamp(-self.clip, self.clip)
