"""PPO's ideas, one test each (`make check ALGO=ppo` runs them, the learning test and chapter 6).

Each test is named after one piece of `src/minirl/ppo.py` (GAE, the clipped surrogate, the
Gaussian policy, the vector environment), checked against a hand computation or a reference;
its failure message says which idea an edit broke.
"""

import numpy as np
import pytest
import torch
from conftest import TINY, read_json, read_metrics, run_cli, without_wall

from minirl import ppo
from minirl.evaluation import evaluate
from minirl.vecenv import SeededVectorEnv


def test_gae_matches_a_hand_computed_trajectory():
    # One environment, three steps: the episode is truncated by the time limit after step 1
    # (bootstrap from V(final obs) = 0.9) and a new one terminates after step 2 (no bootstrap).
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [0.6], [0.7]])
    next_values = torch.tensor([[0.6], [0.9], [0.4]])
    terminated = torch.tensor([[0.0], [0.0], [1.0]])
    done = torch.tensor([[0.0], [1.0], [1.0]])
    advantages, returns = ppo.gae(rewards, values, next_values, terminated, done, gamma=0.9, lam=0.8)
    # t=2: 3 - 0.7 = 2.3;  t=1: 2 + 0.9 * 0.9 - 0.6 = 2.21 (done: nothing from t=2);
    # t=0: 1 + 0.9 * 0.6 - 0.5 + 0.9 * 0.8 * 2.21 = 2.6312
    assert advantages.squeeze(1).tolist() == pytest.approx([2.6312, 2.21, 2.3]), (
        "GAE: A_t = delta_t + gamma lambda A_{t+1}, restarted at every episode end, with "
        "delta_t = r_t + gamma V(s_{t+1}) - V(s_t) bootstrapped after a time limit but not after "
        "a termination (Schulman et al., 2016, Eq. 16)")
    assert returns.squeeze(1).tolist() == pytest.approx([3.1312, 2.81, 3.0]), (
        "the value function's targets are advantages plus values, A_t + V(s_t)")


def test_gae_with_lambda_one_is_the_discounted_return_minus_value():
    rewards = torch.ones(4, 1)
    values = torch.zeros(4, 1)
    terminated = torch.tensor([[0.0], [0.0], [0.0], [1.0]])
    advantages, _ = ppo.gae(rewards, values, torch.zeros(4, 1), terminated, terminated, 0.5, 1.0)
    assert advantages.squeeze(1).tolist() == pytest.approx([1.875, 1.75, 1.5, 1.0]), (
        "GAE with lambda = 1 is the discounted return minus the value (Monte Carlo advantage)")


@pytest.mark.parametrize("ratio, advantage, zero_gradient", [
    (1.5, 1.0, True),    # above 1 + eps with a positive advantage: clipped
    (0.5, -1.0, True),   # below 1 - eps with a negative advantage: clipped
    (1.1, 1.0, False),   # inside the range
    (0.5, 1.0, False),   # below the range, positive advantage: the min keeps the unclipped term
    (1.5, -1.0, False),  # above the range, negative advantage: likewise
])
def test_clipped_objective_gradient_vanishes_only_where_clipped(ratio, advantage, zero_gradient):
    log_prob = torch.tensor([np.log(ratio)], requires_grad=True)
    loss = ppo.clipped_surrogate(log_prob, torch.zeros(1), torch.tensor([advantage]), 0.2)
    loss.backward()
    assert (log_prob.grad.abs().item() == 0.0) == zero_gradient, (
        "the clipped surrogate min(rho A, clip(rho, 1 - eps, 1 + eps) A) must stop the gradient "
        "exactly where the ratio has left the range in the advantage's direction, and nowhere "
        "else (PPO paper, Eq. 7)")


def test_clip_fraction_and_approx_kl_match_a_hand_computation():
    ratios = torch.tensor([0.5, 1.0, 1.1, 1.5])
    clip_fraction, approx_kl = ppo.policy_change(ratios.log(), clip_ratio=0.2)
    assert clip_fraction == 0.5, (
        "the clip fraction is the share of ratios outside [1 - eps, 1 + eps]: here 0.5 and 1.5 "
        "of four")
    by_hand = np.mean([r - 1 - np.log(r) for r in (0.5, 1.0, 1.1, 1.5)])  # 0.0673...
    assert approx_kl == pytest.approx(by_hand, rel=1e-6), (
        "the approximate KL is the mean of (r - 1) - log r (Schulman, 'Approximating KL "
        "Divergence', 2020)")
    assert isinstance(clip_fraction, float) and isinstance(approx_kl, float)


def _one_batch(n=32, seed=0, **overrides):
    """A fresh policy, value and optimiser, and a batch of `n` samples from that policy."""
    torch.manual_seed(seed)
    config = ppo.Config(env_id="Pendulum-v1", hidden_sizes=(8,), **overrides)
    policy = ppo.GaussianPolicy(3, 1, config)
    value = ppo._mlp(3, config.hidden_sizes, 1, 1.0, config.orthogonal_init)
    optimizer = torch.optim.Adam([*policy.parameters(), *value.parameters()], lr=1e-2)
    features = torch.randn(n, 3)
    with torch.no_grad():
        dist = policy.distribution(features)
        actions = dist.sample()
        log_probs = dist.log_prob(actions).sum(-1)
    batch = {"features": features, "actions": actions, "log_probs": log_probs,
             "advantages": torch.randn(n), "returns": torch.randn(n)}
    return batch, policy, value, optimizer, config


def test_update_reports_no_policy_change_on_the_first_minibatch():
    batch, *rest, config = _one_batch(epochs=1, minibatch_size=32)
    stats = ppo.update(batch, *rest, config)
    assert stats["clip_fraction"] == 0.0 and stats["approx_kl"] == pytest.approx(0.0, abs=1e-10), (
        "a single minibatch of a single epoch is scored by the policy that collected it: every "
        "ratio is 1, so nothing is clipped and the KL is 0")


def test_update_reports_the_policy_change_of_all_its_epochs():
    batch, *rest, config = _one_batch(epochs=10, minibatch_size=8)
    stats = ppo.update(batch, *rest, config)
    assert 0.0 < stats["clip_fraction"] <= 1.0 and stats["approx_kl"] > 0.0, (
        "after several gradient steps the policy has moved: some ratios leave the clip range "
        f"and the approximate KL is positive (got {stats})")


def test_gaussian_policy_log_prob():
    config = ppo.Config(env_id="Pendulum-v1", hidden_sizes=(8,), initial_log_std=-0.5)
    policy = ppo.GaussianPolicy(3, 2, config)
    obs, actions = torch.randn(10, 3), torch.randn(10, 2)
    features = policy.features(obs)
    mean = policy.mean(features)
    std = torch.exp(torch.tensor(-0.5))
    by_hand = (-0.5 * ((actions - mean) / std) ** 2 - torch.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1)
    assert torch.allclose(policy.distribution(features).log_prob(actions).sum(-1), by_hand,
                          atol=1e-5), ("the policy is a diagonal Gaussian with a state-independent "
                                       "log-std: log pi(a|s) is the sum of per-dimension log-densities")


def test_vector_env_state_replays_exactly():
    envs = SeededVectorEnv("Pendulum-v1", 2, base_seed=3)
    envs.reset()
    rng = np.random.default_rng(0)
    for _ in range(250):  # past one episode end (200 steps), so a reset happened
        envs.step(rng.uniform(-2, 2, (2, 1)).astype(np.float32))
    state = envs.state_dict()
    clone = SeededVectorEnv("Pendulum-v1", 2, base_seed=3)
    clone.load_state_dict(state)
    assert np.allclose(clone.obs, envs.obs)
    actions = rng.uniform(-2, 2, (2, 1)).astype(np.float32)
    assert np.allclose(clone.step(actions)[0], envs.step(actions)[0])


@pytest.mark.slow
def test_ppo_clearly_beats_random_on_pendulum(tmp_path):
    run = tmp_path / "ppo"
    # Pendulum's reward is dense and immediate: a short horizon (gamma 0.9) suits it, as in the
    # RL Baselines3 Zoo's PPO settings for this task.
    assert run_cli("train", "ppo", "--env", "Pendulum-v1", "--episodes", "300", "--gamma", "0.9",
                   "--learning-rate", "1e-3", "--run-dir", run) == 0
    assert run_cli("evaluate", run, "--episodes", "10") == 0
    trained = read_json(run / "eval.json")["mean"]
    random_policy = lambda obs: np.random.default_rng(0).uniform(-2, 2, 1).astype(np.float32)  # noqa: E731
    baseline = evaluate(random_policy, "Pendulum-v1", episodes=10, progress=False)["mean"]
    assert trained > baseline + 300, (
        f"PPO did not learn Pendulum-v1: it evaluates at {trained:.0f} against random torques' "
        f"{baseline:.0f}. Its unit tests above say which piece to look at first.")


def test_tiny_ppo_runs(tmp_path):
    assert run_cli("train", "ppo", "--env", "Pendulum-v1", "--episodes", "3", "--run-dir",
                   tmp_path / "r", *TINY["ppo"]) == 0


# Two environments of 256 steps per batch: Pendulum's episodes (200 steps) end in pairs, the first
# pair before the first update, the next between the first and second.
POLICY_CHANGE_RUN = ["--env", "Pendulum-v1", "--hidden-sizes", "16,16", "--rollout-steps", "512",
                     "--num-envs", "2", "--epochs", "2"]


def test_training_logs_the_last_updates_clip_fraction_and_approx_kl(tmp_path):
    assert run_cli("train", "ppo", "--episodes", "6", "--run-dir", tmp_path / "r",
                   *POLICY_CHANGE_RUN) == 0
    rows = read_metrics(tmp_path / "r")
    clip = [float(r["clip_fraction"]) for r in rows]
    kl = [float(r["approx_kl"]) for r in rows]
    assert clip[:2] == [0.0, 0.0] and kl[:2] == [0.0, 0.0], (
        "before the first update the policy has not moved: both columns are 0")
    assert all(0.0 <= c <= 1.0 for c in clip) and all(k >= 0.0 for k in kl)
    assert kl[2] > 0.0 and kl[2] == kl[3] and kl[4] != kl[2], (
        "every episode carries the statistics of the latest update, one value per batch")


def test_a_resumed_run_logs_the_same_clip_fraction_and_approx_kl(tmp_path):
    assert run_cli("train", "ppo", "--episodes", "6", "--run-dir", tmp_path / "whole",
                   *POLICY_CHANGE_RUN) == 0
    # Stopped after the second update (episodes 3 and 4 end before it), so that episodes 5 and 6
    # carry statistics that only the checkpoint holds.
    assert run_cli("train", "ppo", "--episodes", "6", "--stop-after-episodes", "4", "--run-dir",
                   tmp_path / "resumed", *POLICY_CHANGE_RUN) == 0
    assert len(read_metrics(tmp_path / "resumed")) == 4
    assert run_cli("train", "ppo", "--episodes", "6", "--stop-after-episodes", "6", "--resume",
                   "--run-dir",
                   tmp_path / "resumed", *POLICY_CHANGE_RUN) == 0
    assert without_wall(read_metrics(tmp_path / "resumed")) == without_wall(
        read_metrics(tmp_path / "whole"))
