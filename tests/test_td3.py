"""TD3's ideas, one test each (`make check ALGO=td3` runs them, the learning test and chapter 4).

TD3 is DDPG with three changes (Fujimoto et al., 2018): clipped double-Q targets, target policy
smoothing and delayed policy updates. Each has a test named after it, whose failure message
says which of the three an edit of `src/minirl/td3.py` broke.
"""

import pytest
import torch
from conftest import HIGH, LOW, learns_pendulum, make_batch, optimizer_steps, stored_transition

from minirl import td3
from minirl.nets import CriticEnsemble


def test_clipped_double_q_the_target_uses_the_smaller_of_the_two_critics():
    batch = make_batch(terminated=[0, 0, 1, 0, 0])
    actor = td3.Actor(3, 2, (8,), LOW, HIGH)
    critic = CriticEnsemble(3, 2, (8,), n=2)
    y = td3.td_target(batch, actor, critic, 0.9, policy_noise=0.0, noise_clip=0.5)
    q = critic(batch.next_obs, actor(batch.next_obs))
    expected = batch.rewards + 0.9 * (1 - batch.terminated) * torch.minimum(q[0], q[1])
    assert torch.allclose(y, expected, atol=1e-6), (
        "clipped double-Q (TD3 idea 1): the target must use the smaller of the two critics, "
        "min(Q'_1, Q'_2), which counters the overestimation that a maximising actor causes")


@pytest.mark.parametrize("terminated, bootstraps", [(True, False), (False, True)])
def test_a_fall_stops_the_bootstrap_a_time_limit_does_not(terminated, bootstraps):
    batch = stored_transition(terminated)
    actor, critic = td3.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=2)
    with torch.no_grad():  # twin critics that agree: this test is about the bootstrap alone
        for p in critic.parameters():
            p[1] = p[0]
    y = td3.td_target(batch, actor, critic, 0.99, policy_noise=0.0, noise_clip=0.5).item()
    next_q = critic(batch.next_obs, actor(batch.next_obs))[0].item()
    expected = 1.0 + 0.99 * next_q if bootstraps else 1.0
    assert y == pytest.approx(expected, abs=1e-5), (
        "only a real termination (the walker fell) ends the return; a time-limit truncation "
        "must still bootstrap" if bootstraps else "a terminated transition's target is its reward alone")


def test_target_policy_smoothing_noise_stays_within_its_clip():
    actor = td3.Actor(3, 2, (8,), LOW, HIGH)
    obs = torch.randn(4096, 3)
    clean = actor(obs)
    noisy = td3.smoothed_target_action(actor, obs, policy_noise=5.0, noise_clip=0.1)
    gap = (noisy - clean).abs().max()
    assert gap <= 0.1 + 1e-6, ("target policy smoothing (TD3 idea 3): the target action's noise "
                               "must be clipped to [-noise_clip, noise_clip]")
    assert gap > 0.09, ("target policy smoothing (TD3 idea 3): the target action must carry noise "
                        "(with sigma = 5 the clip of 0.1 is reached)")
    assert noisy.min() >= -1 and noisy.max() <= 1, "the smoothed action must stay in the action bounds"


def test_the_target_is_read_at_a_smoothed_action():
    batch = make_batch()
    actor, critic = td3.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=2)
    torch.manual_seed(0)
    noisy = td3.td_target(batch, actor, critic, 0.9, policy_noise=0.2, noise_clip=0.5)
    clean = td3.td_target(batch, actor, critic, 0.9, policy_noise=0.0, noise_clip=0.5)
    assert not torch.allclose(noisy, clean), (
        "target policy smoothing (TD3 idea 3): td_target must evaluate the critics at "
        "smoothed_target_action(...), not at the target actor's clean action")


def test_the_actor_climbs_the_first_critic_only():
    batch = make_batch()
    actor, critic = td3.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=2)
    loss = td3.actor_loss(batch, actor, critic)
    expected = -critic(batch.obs, actor(batch.obs))[0].mean()
    assert torch.allclose(loss, expected), (
        "the actor's loss is -Q_1(s, mu(s)) (the TD3 paper's choice): the minimum is for the "
        "target, where overestimation compounds")


def test_delayed_policy_updates_the_actor_learns_every_policy_delay_steps(tmp_path):
    steps = optimizer_steps("td3", tmp_path / "td3", 2, "--policy-delay", "3")
    critic_steps, actor_steps = steps["critic"], steps["actor"]
    assert critic_steps == 400 - 50, "one critic step per environment step once learning starts"
    # ceil: the first critic update also updates the actor
    assert actor_steps == -(-critic_steps // 3), (
        f"delayed policy updates (TD3 idea 2): with policy_delay=3 the actor must take one step "
        f"per 3 critic steps ({-(-critic_steps // 3)}), not {actor_steps}")


@pytest.mark.slow
def test_td3_learns_pendulum(tmp_path):
    learns_pendulum("td3", tmp_path / "td3", "--episodes", "40", "--hidden-size", "64")
