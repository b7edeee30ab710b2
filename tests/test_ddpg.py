"""DDPG's ideas, one test each (`make check ALGO=ddpg` runs them, the learning test and chapter 3).

Each test is named after what `src/minirl/ddpg.py` must do, and its failure message says which
idea of the algorithm an edit broke.
"""

import copy

import numpy as np
import pytest
import torch
from conftest import HIGH, LOW, learns_pendulum, make_batch, stored_transition

from minirl import ddpg
from minirl.nets import CriticEnsemble


def test_the_target_bootstraps_through_the_target_networks():
    batch = make_batch()
    actor, critic = ddpg.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=1)
    actor_target, critic_target = copy.deepcopy(actor), copy.deepcopy(critic)
    with torch.no_grad():  # the targets lag behind: make them differ from the live networks
        for p in [*actor_target.parameters(), *critic_target.parameters()]:
            p.add_(0.5)
    y = ddpg.td_target(batch, actor_target, critic_target, 0.9)
    expected = batch.rewards + 0.9 * critic_target(batch.next_obs, actor_target(batch.next_obs))[0]
    assert torch.allclose(y, expected.detach(), atol=1e-5), (
        "DDPG's target is r + gamma Q'(s', mu'(s')): it must read the target critic at the "
        "target actor's action, the slow copies that keep the bootstrap from chasing itself")
    assert not y.requires_grad, "the target is a constant for the critic's loss (no gradient)"


@pytest.mark.parametrize("terminated, bootstraps", [(True, False), (False, True)])
def test_a_fall_stops_the_bootstrap_a_time_limit_does_not(terminated, bootstraps):
    batch = stored_transition(terminated)
    actor, critic = ddpg.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=1)
    y = ddpg.td_target(batch, actor, critic, 0.99).item()
    next_q = critic(batch.next_obs, actor(batch.next_obs)).item()
    expected = 1.0 + 0.99 * next_q if bootstraps else 1.0
    assert y == pytest.approx(expected, abs=1e-5), (
        "only a real termination (the walker fell) ends the return; a time-limit truncation "
        "must still bootstrap from the next state's value" if bootstraps else
        "a terminated transition's target is its reward alone: no value after a fall")


def test_the_actor_climbs_the_critic():
    batch = make_batch()
    actor, critic = ddpg.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=1)
    loss = ddpg.actor_loss(batch, actor, critic)
    expected = -critic(batch.obs, actor(batch.obs)).mean()
    assert torch.allclose(loss, expected), (
        "the actor's loss is -Q(s, mu(s)): minimising it moves mu(s) uphill on the critic "
        "(the deterministic policy gradient)")


def test_the_actor_step_leaves_the_critic_alone():
    batch = make_batch()
    actor, critic = ddpg.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=1)
    ddpg.actor_loss(batch, actor, critic).backward()
    assert all(p.grad is None for p in critic.parameters()), (
        "the actor's loss must not train the critic (it would learn to flatter the actor)")
    assert all(p.grad is not None for p in actor.parameters()), "the actor's loss must reach the actor"


def test_the_actor_stays_inside_the_action_bounds():
    low, high = np.array([-2.0], np.float32), np.array([4.0], np.float32)
    actor = ddpg.Actor(3, 1, (8,), low, high)
    a = actor(torch.randn(1000, 3) * 100)
    assert a.min() >= -2 and a.max() <= 4, "tanh, scaled and shifted, keeps mu(s) in [low, high]"


@pytest.mark.slow
def test_ddpg_learns_pendulum(tmp_path):
    learns_pendulum("ddpg", tmp_path / "ddpg", "--episodes", "40", "--hidden-size", "64")
