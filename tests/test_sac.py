"""SAC's ideas, one test each (`make check ALGO=sac` runs them, the learning test and chapter 5).

SAC (Haarnoja et al., 2018) keeps TD3's twin critics and changes what is maximised: reward plus
the policy's entropy, weighted by a learned temperature. Each test is named after one piece of
`src/minirl/sac.py`, and its failure message says which idea an edit broke.
"""

import numpy as np
import pytest
import torch
from conftest import HIGH, LOW, learns_pendulum, make_batch, optimizer_steps
from torch.distributions import Normal, TanhTransform, TransformedDistribution

from minirl import sac
from minirl.nets import CriticEnsemble


def test_the_soft_target_subtracts_the_entropy_term_from_the_smaller_critic():
    batch = make_batch(terminated=[0, 1, 0, 0, 0])
    actor, critic = sac.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=2)
    torch.manual_seed(3)
    y = sac.soft_td_target(batch, actor, critic, torch.tensor(0.5), 0.9)
    torch.manual_seed(3)
    a, logp = actor.sample(batch.next_obs)
    v = critic(batch.next_obs, a).min(0).values - 0.5 * logp
    assert torch.allclose(y, batch.rewards + 0.9 * (1 - batch.terminated) * v, atol=1e-5), (
        "the soft target is r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s')) "
        "with a' sampled from the current policy: the entropy bonus enters the value, and the "
        "smaller critic counters overestimation as in TD3")


def test_the_squashed_log_prob_matches_torch_distributions():
    actor = sac.Actor(3, 2, (16,), LOW, HIGH)
    obs = torch.randn(64, 3)
    torch.manual_seed(0)
    action, log_prob = actor.sample(obs)
    mean, log_std = actor.net(obs).chunk(2, dim=-1)
    reference = TransformedDistribution(Normal(mean, log_std.clamp(-20, 2).exp()),
                                        [TanhTransform(cache_size=1)])
    expected = reference.log_prob(action.clamp(-1 + 1e-6, 1 - 1e-6)).sum(-1)
    assert torch.allclose(log_prob, expected, atol=1e-3), (
        "log pi(a|s) of a tanh-squashed Gaussian needs the change-of-variables term "
        "-sum log(1 - tanh(u)^2) (SAC paper, Appendix C); without it the entropy is wrong")


def test_the_actor_rescales_to_the_action_bounds():
    low, high = np.array([-2.0], np.float32), np.array([4.0], np.float32)
    actor = sac.Actor(3, 1, (8,), low, high)
    a, _ = actor.sample(torch.randn(1000, 3) * 10)
    assert a.min() >= -2 and a.max() <= 4, "a sampled action must lie in [low, high]"
    assert actor(torch.zeros(1, 3)).shape == (1, 1)


def test_the_actor_gradient_flows_through_the_sampled_action():
    batch = make_batch()
    actor, critic = sac.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=2)
    actions, _ = actor.sample(batch.obs)
    critic(batch.obs, actions).min(0).values.mean().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters()), (
        "the reparameterisation trick: a = tanh(mu + sigma * eps) must keep its graph, so that "
        "the actor's loss -Q(s, a) reaches the actor's mean and spread through the action")
    critic.zero_grad(set_to_none=True)
    actor_loss, _ = sac.actor_and_alpha_loss(batch, actor, critic, sac.Temperature(0.2), -2.0)
    actor_loss.backward()
    assert all(p.grad is None for p in critic.parameters()), "the actor's loss must not train the critics"


@pytest.mark.parametrize("entropy_above_target", [True, False])
def test_the_temperature_falls_when_entropy_is_above_its_target(entropy_above_target):
    batch = make_batch()
    actor, critic = sac.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=2)
    torch.manual_seed(0)
    _, log_prob = actor.sample(batch.obs)
    entropy = -log_prob.mean().item()
    target = entropy - 5 if entropy_above_target else entropy + 5
    temperature = sac.Temperature(1.0)
    torch.manual_seed(0)
    _, alpha_loss = sac.actor_and_alpha_loss(batch, actor, critic, temperature, target)
    alpha_loss.backward()
    # Gradient descent moves log alpha against its gradient.
    falls = temperature.log_alpha.grad.item() > 0
    assert falls == entropy_above_target, (
        "the temperature's loss -log(alpha) (log pi + H_target) must lower alpha when the "
        "policy's entropy is above its target and raise it when below (SAC paper, Eq. 18)")


def test_two_critic_updates_per_actor_update(tmp_path):
    steps = optimizer_steps("sac", tmp_path / "sac", 1)
    updates = 200 - 50 + 1  # learning starts once the buffer holds 50 transitions
    assert steps["critic"] == 2 * updates, (
        "the report's SAC takes critic_updates_per_step = 2 critic steps per environment step")
    assert steps["actor"] == updates, (
        "and one actor-and-temperature step per environment step")


@pytest.mark.slow
def test_sac_learns_pendulum(tmp_path):
    learns_pendulum("sac", tmp_path / "sac", "--episodes", "40", "--hidden-size", "64")
