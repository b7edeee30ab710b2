"""The pieces of DDPG, TD3 and SAC, each checked against a hand computation or a reference."""

import copy

import numpy as np
import pytest
import torch
from conftest import TINY, run_cli
from torch.distributions import Normal, TanhTransform, TransformedDistribution

from minirl import ddpg, rundir, sac, td3
from minirl.checkpoint import load_state
from minirl.nets import CriticEnsemble, EnsembleLinear, adam, polyak_update
from minirl.replay import Batch, ReplayBuffer

LOW, HIGH = -np.ones(2, np.float32), np.ones(2, np.float32)


def _batch(n=5, obs_dim=3, act_dim=2, terminated=None):
    g = torch.Generator().manual_seed(0)
    term = torch.zeros(n) if terminated is None else torch.tensor(terminated, dtype=torch.float32)
    return Batch(torch.randn(n, obs_dim, generator=g), torch.rand(n, act_dim, generator=g) * 2 - 1,
                 torch.randn(n, generator=g), torch.randn(n, obs_dim, generator=g), term)


def test_polyak_update_moves_target_by_tau():
    source, target = torch.nn.Linear(4, 4), torch.nn.Linear(4, 4)
    before = [p.clone() for p in target.parameters()]
    polyak_update(target, source, 0.1)
    for new, old, src in zip(target.parameters(), before, source.parameters(), strict=True):
        assert torch.allclose(new, 0.9 * old + 0.1 * src)


def test_ensemble_members_are_independent_linear_layers():
    layer = EnsembleLinear(2, 3, 4)
    x = torch.randn(5, 3)
    out = layer(x)
    for i in range(2):
        assert torch.allclose(out[i], x @ layer.weight[i] + layer.bias[i], atol=1e-6)


def _adam_steps(make_optimizer, steps=6, lr_schedule=(3e-4, 1e-4), state=None):
    """Train a small critic ensemble a few steps; returns (parameters, optimizer)."""
    torch.manual_seed(0)
    net = CriticEnsemble(3, 2, (8,), n=2)
    optimizer = make_optimizer(net.parameters())
    if state is not None:
        optimizer.load_state_dict(state)
    for step in range(steps):
        optimizer.param_groups[0]["lr"] = lr_schedule[step % 2]  # a changing rate is honoured
        optimizer.zero_grad(set_to_none=True)
        net(torch.randn(16, 3), torch.randn(16, 2)).pow(2).mean().backward()
        optimizer.step()
    return [p.detach().clone() for p in net.parameters()], optimizer


def test_fused_adam_fast_path_matches_torch_adam():
    ours, ours_opt = _adam_steps(lambda params: adam(params, 1e-3))
    torch_, torch_opt = _adam_steps(lambda params: torch.optim.Adam(params, lr=1e-3, fused=True))
    assert ours_opt._state_lists is not None  # the fast path was taken after the first step
    assert all(torch.equal(a, b) for a, b in zip(ours, torch_, strict=True))
    # Its state is Adam's own: torch's optimiser resumes from it, and it from torch's.
    assert all(torch.equal(a["exp_avg"], b["exp_avg"]) for a, b in
               zip(ours_opt.state_dict()["state"].values(),
                   torch_opt.state_dict()["state"].values(), strict=True))
    saved = torch_opt.state_dict()  # copied for each: loading shares, and steps mutate, tensors
    resumed, _ = _adam_steps(lambda params: adam(params, 1e-3), state=copy.deepcopy(saved))
    reference, _ = _adam_steps(lambda params: torch.optim.Adam(params, lr=1e-3, fused=True),
                               state=copy.deepcopy(saved))
    assert all(torch.equal(a, b) for a, b in zip(resumed, reference, strict=True))


def test_clipped_double_q_target_takes_the_smaller_critic():
    batch = _batch(terminated=[0, 0, 1, 0, 0])
    actor = td3.Actor(3, 2, (8,), LOW, HIGH)
    critic = CriticEnsemble(3, 2, (8,), n=2)
    torch.manual_seed(1)
    y = td3.td_target(batch, actor, critic, 0.9, policy_noise=0.0, noise_clip=0.5)
    q = critic(batch.next_obs, actor(batch.next_obs))
    expected = batch.rewards + 0.9 * (1 - batch.terminated) * torch.minimum(q[0], q[1])
    assert torch.allclose(y, expected, atol=1e-6)
    assert not torch.allclose(y, batch.rewards + 0.9 * (1 - batch.terminated) * q.max(0).values)


@pytest.mark.parametrize("module", [ddpg, td3])
def test_termination_stops_the_bootstrap_truncation_does_not(module):
    # The buffer stores only `terminated`: a truncated transition is stored like any other.
    buffer = ReplayBuffer(3, 2, capacity=4)
    obs, action = np.zeros(3, np.float32), np.zeros(2, np.float32)
    buffer.add(obs, action, 1.0, obs + 1, terminated=True)
    buffer.add(obs, action, 1.0, obs + 1, terminated=False)  # e.g. cut by the time limit
    rows = buffer._storage[:2]
    batch = Batch(rows[:, :3], rows[:, 3:5], rows[:, 5], rows[:, 6:9], rows[:, 9])
    actor = module.Actor(3, 2, (8,), LOW, HIGH)
    critic = CriticEnsemble(3, 2, (8,), n=1 if module is ddpg else 2)
    extra = {} if module is ddpg else {"policy_noise": 0.0, "noise_clip": 0.5}
    y = module.td_target(batch, actor, critic, 0.99, **extra)
    assert y[0].item() == pytest.approx(1.0)  # terminated: the reward alone
    next_q = critic(batch.next_obs[1:], actor(batch.next_obs[1:])).min(0).values
    assert y[1].item() == pytest.approx(1.0 + 0.99 * next_q.item(), abs=1e-5)


def test_sac_target_subtracts_the_entropy_term():
    batch = _batch(terminated=[0, 1, 0, 0, 0])
    actor, critic = sac.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=2)
    torch.manual_seed(3)
    y = sac.soft_td_target(batch, actor, critic, torch.tensor(0.5), 0.9)
    torch.manual_seed(3)
    a, logp = actor.sample(batch.next_obs)
    v = critic(batch.next_obs, a).min(0).values - 0.5 * logp
    assert torch.allclose(y, batch.rewards + 0.9 * (1 - batch.terminated) * v, atol=1e-5)


def test_td3_smoothing_noise_stays_within_its_clip():
    actor = td3.Actor(3, 2, (8,), LOW, HIGH)
    obs = torch.randn(4096, 3)
    clean = actor(obs)
    noisy = td3.smoothed_target_action(actor, obs, policy_noise=5.0, noise_clip=0.1)
    assert (noisy - clean).abs().max() <= 0.1 + 1e-6
    assert (noisy - clean).abs().max() > 0.09  # large sigma: the clip is reached
    assert noisy.min() >= -1 and noisy.max() <= 1


def test_sac_squashed_log_prob_matches_torch_distributions():
    actor = sac.Actor(3, 2, (16,), LOW, HIGH)
    obs = torch.randn(64, 3)
    torch.manual_seed(0)
    action, log_prob = actor.sample(obs)
    mean, log_std = actor.net(obs).chunk(2, dim=-1)
    reference = TransformedDistribution(Normal(mean, log_std.clamp(-20, 2).exp()),
                                        [TanhTransform(cache_size=1)])
    expected = reference.log_prob(action.clamp(-1 + 1e-6, 1 - 1e-6)).sum(-1)
    assert torch.allclose(log_prob, expected, atol=1e-3)


def test_sac_actor_rescales_to_the_action_bounds():
    low, high = np.array([-2.0], np.float32), np.array([4.0], np.float32)
    actor = sac.Actor(3, 1, (8,), low, high)
    a, _ = actor.sample(torch.randn(1000, 3) * 10)
    assert a.min() >= -2 and a.max() <= 4
    assert actor(torch.zeros(1, 3)).shape == (1, 1)


def test_critic_loss_sums_the_members_mse():
    batch = _batch()
    critic = CriticEnsemble(3, 2, (8,), n=2)
    target = torch.zeros(5)
    q = critic(batch.obs, batch.actions)
    assert torch.allclose(td3.critic_loss(batch, critic, target), (q ** 2).mean(1).sum())


def test_actor_loss_leaves_critic_gradients_alone():
    batch = _batch()
    actor, critic = ddpg.Actor(3, 2, (8,), LOW, HIGH), CriticEnsemble(3, 2, (8,), n=1)
    ddpg.actor_loss(batch, actor, critic).backward()
    assert all(p.grad is None for p in critic.parameters())
    assert all(p.grad is not None for p in actor.parameters())


def test_td3_policy_delay_counts(tmp_path):
    run = tmp_path / "td3"
    assert run_cli("train", "td3", "--env", "Pendulum-v1", "--episodes", "2", "--run-dir", run,
                   *TINY["td3"], "--policy-delay", "3") == 0
    components = load_state(run / rundir.CHECKPOINT)["components"]
    critic_steps = components["critic_optimizer"]["state"][0]["step"].item()
    actor_steps = components["actor_optimizer"]["state"][0]["step"].item()
    assert critic_steps == 400 - 50
    assert actor_steps == -(-critic_steps // 3)  # ceil: the first critic update also updates the actor


def test_sac_does_two_critic_updates_per_actor_update(tmp_path):
    run = tmp_path / "sac"
    assert run_cli("train", "sac", "--env", "Pendulum-v1", "--episodes", "1", "--run-dir", run,
                   *TINY["sac"]) == 0
    components = load_state(run / rundir.CHECKPOINT)["components"]
    updates = 200 - 50 + 1  # learning starts once the buffer holds 50 transitions
    assert components["critic_optimizer"]["state"][0]["step"].item() == 2 * updates
    assert components["actor_optimizer"]["state"][0]["step"].item() == updates


def test_replay_buffer_wraps_and_restores():
    buffer = ReplayBuffer(2, 1, capacity=3)
    for i in range(5):
        buffer.add(np.full(2, i), np.full(1, i), float(i), np.full(2, i + 1), False)
    assert len(buffer) == 3
    assert sorted(buffer._storage[:, 3].tolist()) == [2.0, 3.0, 4.0]  # rewards of the newest 3
    clone = ReplayBuffer(2, 1, capacity=3)
    clone.load_state_dict(copy.deepcopy(buffer.state_dict()))
    torch.manual_seed(0)
    a = buffer.sample(8)
    torch.manual_seed(0)
    b = clone.sample(8)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
