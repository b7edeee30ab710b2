"""Proximal Policy Optimization (PPO): on-policy policy gradient with a clipped surrogate.

Schulman et al., "Proximal Policy Optimization Algorithms" (2017), with advantages from
Generalized Advantage Estimation (Schulman et al., ICLR 2016). The report's PPO (its Section 3.3
and Table 3): gamma 0.99, GAE lambda 0.95, batches of 4,096 steps, 10 epochs of minibatches of 64,
clip ratio 0.2, an entropy bonus, a Gaussian policy whose mean comes from the actor network and
whose log standard deviation is a learned parameter, and two hidden layers (64 and 128 units).

Beyond the report, the implementation details that make PPO work well in practice, each a Config
switch, as catalogued by Huang et al., "The 37 Implementation Details of PPO" (ICLR blog, 2022):
observation normalisation, reward scaling, advantage normalisation, gradient clipping,
orthogonal initialisation, learning-rate annealing and several environments stepped together.

Read top to bottom: Config -> networks -> advantages and losses -> update -> training loop.
"""

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from minirl.config import RunConfig
from minirl.envs import space_dims, training_reward
from minirl.errors import require
from minirl.evaluation import load_checked, torch_policy
from minirl.normalize import RewardScaler, RunningMeanStd
from minirl.training import TrainingRun
from minirl.vecenv import SeededVectorEnv


# ANCHOR: config
@dataclass
class Config(RunConfig):
    """PPO hyperparameters; the defaults are the report's where it gives them (Table 3)."""

    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE's lambda: 0 is the one-step TD advantage, 1 the Monte Carlo return minus V(s)."""
    rollout_steps: int = 4096
    """Environment steps per batch (over all environments together)."""
    epochs: int = 10
    """Passes over each batch."""
    minibatch_size: int = 64
    """Transitions per gradient step."""
    clip_ratio: float = 0.2
    """epsilon of the clipped surrogate: the ratio pi/pi_old is clipped to [1 - eps, 1 + eps]."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus in the loss (the report adds one but does not give its weight)."""
    vf_coef: float = 0.5
    """Weight of the value loss in the loss."""
    learning_rate: float = 3e-4
    """Adam learning rate of policy and value networks (the PPO paper's MuJoCo value)."""
    hidden_sizes: tuple[int, ...] = (64, 128)
    """Hidden layer widths of policy and value networks (the report: 64-128, two layers)."""
    initial_log_std: float = 0.0
    """Initial log standard deviation of the Gaussian policy."""
    num_envs: int = 4
    """Environments stepped together (gymnasium.vector); rollout_steps is split among them."""
    normalize_obs: bool = True
    """Normalise observations by their running mean and std (Huang et al. detail 'obs norm')."""
    normalize_reward: bool = True
    """Divide rewards by the running std of the discounted return ('reward scaling')."""
    normalize_advantages: bool = True
    """Standardise advantages within each minibatch."""
    max_grad_norm: float = 0.5
    """Clip the global gradient norm to this (0 disables clipping)."""
    orthogonal_init: bool = True
    """Orthogonal weight initialisation, gain sqrt(2) in hidden layers, 0.01 policy head, 1 value head."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to zero over the training budget."""

    def __post_init__(self):
        super().__post_init__()
        require(0 < self.gamma <= 1, f"gamma must be in (0, 1], got {self.gamma}")
        require(0 <= self.gae_lambda <= 1, f"gae_lambda must be in [0, 1], got {self.gae_lambda}")
        require(self.action_repeat == 1, "PPO does not repeat actions (its vector environment "
                "counts one step per decision): action_repeat must be 1")
        require(0 < self.clip_ratio < 1, f"clip_ratio must be in (0, 1), got {self.clip_ratio}")
        require(self.learning_rate > 0, f"learning_rate must be positive, got {self.learning_rate}")
        for name in ("ent_coef", "vf_coef", "max_grad_norm"):
            require(getattr(self, name) >= 0, f"{name} must be non-negative")
        for name in ("rollout_steps", "epochs", "minibatch_size", "num_envs"):
            require(getattr(self, name) > 0, f"{name} must be positive, got {getattr(self, name)}")
        require(self.rollout_steps % self.num_envs == 0, "rollout_steps must be a multiple of num_envs")
        require(self.keep_successes == 1, "keep_successes filters a replay buffer; PPO learns from its own rollouts")
        require(self.hidden_sizes and all(h > 0 for h in self.hidden_sizes),
                "hidden_sizes must be positive widths")
# ANCHOR_END: config


# ANCHOR: networks
def _mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, out_gain: float, orthogonal: bool):
    sizes, layers = [in_dim, *hidden, out_dim], []
    for i in range(len(sizes) - 1):
        layer = nn.Linear(sizes[i], sizes[i + 1])
        if orthogonal:  # Huang et al. 2022, detail 2: orthogonal weights, zero biases
            last = i == len(sizes) - 2
            nn.init.orthogonal_(layer.weight, gain=out_gain if last else np.sqrt(2))
            nn.init.zeros_(layer.bias)
        layers += [layer] if i == len(sizes) - 2 else [layer, nn.Tanh()]
    return nn.Sequential(*layers)


class GaussianPolicy(nn.Module):
    """pi(a|s) = N(mu(s), diag(exp(log_std))^2): the mean from a network, log_std a parameter.

    The observation normaliser is part of the policy, so evaluation normalises as training did.
    """

    def __init__(self, obs_dim: int, act_dim: int, config: Config):
        super().__init__()
        self.obs_norm = RunningMeanStd((obs_dim,))
        self.normalize = config.normalize_obs
        self.mean = _mlp(obs_dim, config.hidden_sizes, act_dim, 0.01, config.orthogonal_init)
        self.log_std = nn.Parameter(torch.full((act_dim,), config.initial_log_std))

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return self.obs_norm(obs).float() if self.normalize else obs

    def distribution(self, features: torch.Tensor) -> torch.distributions.Normal:
        # validate_args=False: skip the argument checks torch repeats on every construction.
        return torch.distributions.Normal(self.mean(features), self.log_std.exp(),
                                          validate_args=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action used for evaluation: the mean (clipped by the caller)."""
        return self.mean(self.features(obs))
# ANCHOR_END: networks


# ANCHOR: losses
def gae(rewards, values, next_values, terminated, done, gamma: float, lam: float):
    """Generalized Advantage Estimation (Schulman et al. 2016, Eq. 16), all tensors [T, N].

    next_values[t] is V(s_{t+1}) for the state the step really reached, also where the episode
    ended there. Where it was truncated by the time limit, that value is bootstrapped; where it
    terminated, it is not (delta = r - V(s)). `done` (terminated or truncated) stops the
    accumulation, so no advantage leaks from one episode into the next.
    Returns (advantages, returns = advantages + values).
    """
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in reversed(range(rewards.shape[0])):
        delta = rewards[t] + gamma * (1.0 - terminated[t]) * next_values[t] - values[t]
        running = delta + gamma * lam * (1.0 - done[t]) * running
        advantages[t] = running
    return advantages, advantages + values


def clipped_surrogate(log_prob, old_log_prob, advantages, clip_ratio: float) -> torch.Tensor:
    """-E[min(r A, clip(r, 1 - eps, 1 + eps) A)], r = pi(a|s) / pi_old(a|s) (PPO paper, Eq. 7)."""
    ratio = torch.exp(log_prob - old_log_prob)
    clipped = ratio.clamp(1.0 - clip_ratio, 1.0 + clip_ratio)
    return -torch.min(ratio * advantages, clipped * advantages).mean()


def policy_change(log_ratio: torch.Tensor, clip_ratio: float) -> tuple[float, float]:
    """How far the policy has moved from pi_old, from samples of log r = log pi - log pi_old.

    Returns the clip fraction, the share of samples whose ratio r lies outside [1 - eps, 1 + eps],
    and the approximate KL divergence, the mean of (r - 1) - log r: an unbiased estimator of
    KL(pi_old || pi) that is never negative and has a low variance (J. Schulman, "Approximating
    KL Divergence", 2020), the one CleanRL logs as approx_kl.
    """
    ratio = log_ratio.exp()
    clip_fraction = ((ratio - 1.0).abs() > clip_ratio).double().mean()
    approx_kl = ((ratio - 1.0) - log_ratio).double().mean()
    return float(clip_fraction), float(approx_kl)
# ANCHOR_END: losses


# ANCHOR: update
def update(batch: dict, policy: GaussianPolicy, value: nn.Module, optimizer, config: Config) -> dict:
    """`epochs` passes of minibatch gradient steps over one batch; returns the last losses and,
    over every sample of every epoch, how far the policy moved (`policy_change`)."""
    params = [*policy.parameters(), *value.parameters()]
    n = batch["features"].shape[0]
    log_ratios = []  # log pi - log pi_old of each sample as its minibatch saw it, for the logs
    for _ in range(config.epochs):
        for index in torch.randperm(n).split(config.minibatch_size):
            features, advantages = batch["features"][index], batch["advantages"][index]
            if config.normalize_advantages and len(index) > 1:
                advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
            dist = policy.distribution(features)
            log_prob = dist.log_prob(batch["actions"][index]).sum(-1)
            policy_loss = clipped_surrogate(log_prob, batch["log_probs"][index], advantages,
                                            config.clip_ratio)
            with torch.no_grad():  # recorded only: no part of the loss
                log_ratios.append(log_prob - batch["log_probs"][index])
            value_loss = 0.5 * (value(features).squeeze(-1) - batch["returns"][index]).pow(2).mean()
            entropy = dist.entropy().sum(-1).mean()
            loss = policy_loss + config.vf_coef * value_loss - config.ent_coef * entropy
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if config.max_grad_norm > 0:  # Huang et al. 2022, detail 11
                nn.utils.clip_grad_norm_(params, config.max_grad_norm)
            optimizer.step()
    clip_fraction, approx_kl = policy_change(torch.cat(log_ratios), config.clip_ratio)
    return {"policy_loss": policy_loss.item(), "value_loss": value_loss.item(),
            "entropy": entropy.item(), "clip_fraction": clip_fraction, "approx_kl": approx_kl}
# ANCHOR_END: update


# ANCHOR: train
def train(config: Config, resume: bool = False):
    """Train PPO on `config.env_id`; returns the run directory."""
    with TrainingRun("ppo", config, resume) as run:
        obs_dim, act_dim = space_dims(run.env)
        low, high = run.env.action_space.low, run.env.action_space.high
        envs = SeededVectorEnv(config.env_id, config.num_envs, config.seed)
        policy = GaussianPolicy(obs_dim, act_dim, config)
        value = _mlp(obs_dim, config.hidden_sizes, 1, 1.0, config.orthogonal_init)
        reward_scaler = RewardScaler(config.num_envs, config.gamma)
        optimizer = torch.optim.Adam([*policy.parameters(), *value.parameters()],
                                     lr=config.learning_rate, eps=1e-5)  # eps 1e-5: Huang et al. 2022, detail 3
        episode_returns = EpisodeTotals(config.num_envs)
        last_update = LastUpdate()
        run.start(extra_metrics=("log_std", "clip_fraction", "approx_kl"), policy=policy,
                  value=value, optimizer=optimizer, reward_scaler=reward_scaler, envs=envs,
                  episode_returns=episode_returns, last_update=last_update)
        obs = envs.obs if envs.obs is not None else envs.reset()
        steps = config.rollout_steps // config.num_envs

        while run.budget_left():
            if config.anneal_lr:  # Huang et al. 2022, detail 4: linear decay to 0 over the budget
                done_fraction = run.episode / config.episodes
                if config.total_steps:
                    done_fraction = max(done_fraction, run.env_steps / config.total_steps)
                optimizer.param_groups[0]["lr"] = config.learning_rate * (1.0 - done_fraction)
            rollout = {k: [] for k in ("features", "actions", "log_probs", "rewards", "terminated",
                                       "done", "next_features")}
            for _ in range(steps):  # collect a batch with the current policy
                obs_t = torch.as_tensor(obs, dtype=torch.float32)
                if config.normalize_obs:
                    policy.obs_norm.update(obs_t)
                with torch.no_grad():
                    features = policy.features(obs_t)
                    dist = policy.distribution(features)
                    actions = dist.sample()
                    log_probs = dist.log_prob(actions).sum(-1)
                # The env gets the action clipped to its bounds; the batch keeps the sample.
                obs, rewards, terminated, truncated, final_obs = envs.step(
                    np.clip(actions.numpy(), low, high))
                done = terminated | truncated
                # What the agent learns from (metrics.csv keeps the environment's rewards).
                rewards_t = torch.as_tensor(training_reward(rewards, terminated, config),
                                            dtype=torch.float32)
                for i in np.flatnonzero(done):
                    total, length = episode_returns.end(i, float(rewards[i]))
                    # Every episode within the budget is recorded, also past an early stop, so
                    # that the checkpoint at the end of this rollout is a consistent point.
                    if run.budget_left(ignore_stop=True):  # env_steps: this step, counted below
                        run.end_episode(total, length, may_checkpoint=False,
                                        env_steps=run.env_steps + config.num_envs,
                                        log_std=float(policy.log_std.mean().detach()),
                                        **last_update.metrics())
                episode_returns.add(rewards, done)
                if config.normalize_reward:
                    rewards_t = reward_scaler(rewards_t, torch.as_tensor(done))
                with torch.no_grad():
                    rollout["next_features"].append(policy.features(
                        torch.as_tensor(final_obs, dtype=torch.float32)))
                rollout["features"].append(features)
                rollout["actions"].append(actions)
                rollout["log_probs"].append(log_probs)
                rollout["rewards"].append(rewards_t)
                rollout["terminated"].append(torch.as_tensor(terminated, dtype=torch.float32))
                rollout["done"].append(torch.as_tensor(done, dtype=torch.float32))
                run.count_step(config.num_envs)

            batch = {k: torch.stack(v) for k, v in rollout.items()}  # each [T, N, ...]
            with torch.no_grad():
                values = value(batch["features"]).squeeze(-1)
                next_values = value(batch["next_features"]).squeeze(-1)
            advantages, returns = gae(batch["rewards"], values, next_values, batch["terminated"],
                                      batch["done"], config.gamma, config.gae_lambda)
            flat = {"features": batch["features"].flatten(0, 1),
                    "actions": batch["actions"].flatten(0, 1),
                    "log_probs": batch["log_probs"].flatten(0, 1),
                    "advantages": advantages.flatten(), "returns": returns.flatten()}
            last_update.record(update(flat, policy, value, optimizer, config))
            run.checkpoint_if_due()  # a safe point: everything is in the checkpointed components
        envs.close()
        return run.finish(policy)
# ANCHOR_END: train


class EpisodeTotals(nn.Module):
    """Return and length of each environment's current episode (raw rewards, for metrics.csv)."""

    def __init__(self, num_envs: int):
        super().__init__()
        self.register_buffer("returns", torch.zeros(num_envs, dtype=torch.float64))
        self.register_buffer("lengths", torch.zeros(num_envs, dtype=torch.int64))

    def end(self, i: int, last_reward: float) -> tuple[float, int]:
        return float(self.returns[i]) + last_reward, int(self.lengths[i]) + 1

    def add(self, rewards: np.ndarray, done: np.ndarray) -> None:
        done_t = torch.as_tensor(done)
        self.returns.add_(torch.as_tensor(rewards, dtype=torch.float64)).masked_fill_(done_t, 0.0)
        self.lengths.add_(1).masked_fill_(done_t, 0)


class LastUpdate(nn.Module):
    """The clip fraction and approximate KL of the latest update, written into every episode's
    metrics row until the next update (0 before the first: the policy has not moved yet); a
    module, so that a checkpoint holds them and a resumed run writes the same rows."""

    def __init__(self):
        super().__init__()
        self.register_buffer("clip_fraction", torch.zeros((), dtype=torch.float64))
        self.register_buffer("approx_kl", torch.zeros((), dtype=torch.float64))

    def record(self, stats: dict) -> None:
        self.clip_fraction.fill_(stats["clip_fraction"])
        self.approx_kl.fill_(stats["approx_kl"])

    def metrics(self) -> dict:
        return {"clip_fraction": float(self.clip_fraction), "approx_kl": float(self.approx_kl)}


def load_policy(config: Config, weights: dict, env):
    """The deterministic policy (the Gaussian's mean, clipped to the bounds), for evaluation."""
    obs_dim, act_dim = space_dims(env)
    policy = load_checked(GaussianPolicy(obs_dim, act_dim, config), weights)
    low = torch.as_tensor(env.action_space.low)
    high = torch.as_tensor(env.action_space.high)
    return torch_policy(lambda obs: torch.clamp(policy.eval()(obs), low, high))
