"""Tabular Q-learning: discretisation, the update by hand, learning on Pendulum, CLI round trip."""

import json
import math
import random

import numpy as np
import pandas as pd
import pytest
import torch

from minirl import tabular
from minirl.checkpoint import load_weights
from minirl.cli import main
from minirl.envs import make_env
from minirl.errors import UserError
from minirl.evaluation import evaluate, load_run_policy
from minirl.random_agent import UniformActions

# --- discretisation ----------------------------------------------------------------------------


def test_bounds_and_out_of_range_values_map_to_edge_bins():
    grid = tabular.UniformGrid([-1.0, -8.0], [1.0, 8.0], bins=4)
    assert grid.index([-1.0, -8.0]).tolist() == [0, 0]  # lower bounds: first bin
    assert grid.index([1.0, 8.0]).tolist() == [3, 3]  # upper bounds: last bin, not bin 4
    assert grid.index([np.nextafter(1.0, 0), 7.999]).tolist() == [3, 3]
    assert grid.index([-5.0, 100.0]).tolist() == [0, 3]  # outside the box: clamped
    assert grid.index([-0.5, 0.0]).tolist() == [1, 2]  # -0.5 starts bin 1; 0 starts bin 2
    assert grid.index([-0.5 - 1e-9, -1e-9]).tolist() == [0, 1]
    assert grid.index([0.3, 1.0]).dtype == np.int32


def test_infinite_and_huge_bounds_are_clipped():
    big = float(np.finfo(np.float32).max)
    grid = tabular.UniformGrid([-np.inf, -big], [np.inf, big], bins=10, clip=5.0)
    assert grid.low.tolist() == [-5.0, -5.0] and grid.high.tolist() == [5.0, 5.0]
    assert grid.index([0.0, 4.99]).tolist() == [5, 9]
    assert grid.index([1e30, -1e30]).tolist() == [9, 0]
    assert grid.index([np.inf, -np.inf]).tolist() == [9, 0]


def test_degenerate_and_single_bin_grids():
    assert tabular.UniformGrid([2.0], [2.0], bins=5).index([7.0]).tolist() == [0]  # no width
    assert tabular.UniformGrid([-1.0, 0.0], [1.0, 1.0], bins=1).index([0.9, -3.0]).tolist() == [0, 0]


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "BipedalWalker-v3"])
def test_real_observation_spaces_give_valid_bins(env_id):
    env = make_env(env_id)
    space = env.observation_space
    grid = tabular.UniformGrid(space.low, space.high, bins=10)
    assert np.isfinite(grid.low).all() and np.isfinite(grid.high).all()
    assert (grid.high > grid.low).all()  # every variable gets bins of positive width
    space.seed(0)
    samples = [space.low, space.high, *(space.sample() for _ in range(200))]
    for obs in samples:
        index = grid.index(obs)
        assert index.shape == space.shape and index.min() >= 0 and index.max() <= 9
    assert grid.n_states == 10 ** space.shape[0]
    obs, _ = env.reset(seed=0)
    assert np.frombuffer(grid.key(obs), dtype=np.int32).tolist() == grid.index(obs).tolist()
    env.close()


def test_cell_centres_lie_in_their_cells():
    grid = tabular.UniformGrid([-1.0, -8.0], [1.0, 8.0], bins=4)
    assert grid.centre([0, 3]).tolist() == [-0.75, 6.0]
    assert grid.index(grid.centre([2, 1])).tolist() == [2, 1]


def test_action_grid():
    actions = tabular.action_grid([-1.0, -2.0], [1.0, 2.0], bins=3)
    assert actions.shape == (9, 2) and actions.dtype == np.float32
    assert actions[0].tolist() == [-1.0, -2.0] and actions[-1].tolist() == [1.0, 2.0]
    assert [0.0, 0.0] in actions.tolist()
    assert tabular.action_grid([-2.0], [2.0], bins=1).tolist() == [[0.0]]
    assert tabular.action_grid(-np.ones(4), np.ones(4), bins=3).shape == (81, 4)


def test_table_entries_are_exact():
    assert tabular.table_entries(24, 10) == 10 ** 24
    assert tabular.table_entries(24, 10, 4, 3) == 81 * 10 ** 24
    assert tabular.table_entries(3, 13, 1, 5) == 13 ** 3 * 5


# --- the table and the Q-learning update -------------------------------------------------------

A, B = np.array([0], np.int32).tobytes(), np.array([1], np.int32).tobytes()


def test_q_update_matches_hand_computation_on_two_states():
    # Two states, two actions. Q(B, .) = [2, 5]; from A, action 0, reward 1, next state B.
    table = tabular.SparseQTable(obs_dims=1, n_actions=2)
    table.q[table.row(B)] = [2.0, 5.0]
    # target = 1 + 0.9 * max(2, 5) = 5.5; Q(A, 0) = 0 + 0.5 * (5.5 - 0) = 2.75
    td = tabular.q_learning_update(table, A, 0, 1.0, B, False, learning_rate=0.5, gamma=0.9)
    assert td == pytest.approx(5.5)
    assert table.values(A).tolist() == [2.75, 0.0]
    # Again: target 5.5, Q(A, 0) = 2.75 + 0.5 * (5.5 - 2.75) = 4.125
    tabular.q_learning_update(table, A, 0, 1.0, B, False, learning_rate=0.5, gamma=0.9)
    assert table.values(A)[0] == pytest.approx(4.125)
    # From B, action 1, reward -1, terminated: no bootstrap; Q(B, 1) = 5 + 0.5 * (-1 - 5) = 2
    tabular.q_learning_update(table, B, 1, -1.0, A, True, learning_rate=0.5, gamma=0.9)
    assert table.values(B).tolist() == [2.0, 2.0]
    # From A, action 1, truncated (not terminated) into B: 0 + 0.5 * (0 + 0.9 * 2) = 0.9
    tabular.q_learning_update(table, A, 1, 0.0, B, False, learning_rate=0.5, gamma=0.9)
    assert table.values(A)[1] == pytest.approx(0.9)
    assert table.updates[table.row(A)].tolist() == [2, 1]
    assert table.updates[table.row(B)].tolist() == [0, 1]


def test_unvisited_states_read_q_init_without_being_stored():
    table = tabular.SparseQTable(obs_dims=1, n_actions=3, q_init=-1.0)
    assert table.values(A).tolist() == [-1.0, -1.0, -1.0] and len(table) == 0
    # Bootstrapping from a never-visited B reads q_init = -1 and does not store B.
    tabular.q_learning_update(table, A, 2, 0.0, B, False, learning_rate=1.0, gamma=0.5)
    assert table.values(A).tolist() == [-1.0, -1.0, -0.5]
    assert len(table) == 1 and B not in table.rows


def test_visits_count_and_report_revisits():
    table = tabular.SparseQTable(obs_dims=1, n_actions=2)
    assert table.visit(A) == (0, False)
    assert table.visit(B) == (1, False)
    assert table.visit(A) == (0, True)
    assert table.visits[:2].tolist() == [2, 1]


def test_table_grows_and_survives_a_state_dict_round_trip():
    table = tabular.SparseQTable(obs_dims=2, n_actions=3, capacity=4)
    keys = [np.array([i, -i], np.int32).tobytes() for i in range(10)]
    for i, key in enumerate(keys):
        table.visit(key)
        tabular.q_learning_update(table, key, i % 3, float(i), keys[0], False, 1.0, 0.0)
    state = table.state_dict()
    assert state["states"].shape == (10, 2) and state["q"].shape == (10, 3)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    copy = tabular.SparseQTable(obs_dims=2, n_actions=3)
    copy.load_state_dict(state)
    assert len(copy) == 10
    for i, key in enumerate(keys):
        assert copy.values(key).tolist() == table.values(key).tolist()
        assert copy.values(key)[i % 3] == i
    assert copy.visits[:10].tolist() == [1] * 10
    assert copy.updates[:10].sum() == 10


def test_greedy_breaks_ties_at_random_and_epsilon_schedule():
    rng = random.Random(0)
    assert tabular.epsilon_greedy(np.array([0.0, 3.0, 1.0]), 0.0, rng) == 1
    picks = {tabular.greedy(np.array([1.0, 0.0, 1.0]), rng) for _ in range(50)}
    assert picks == {0, 2}
    picks = {tabular.epsilon_greedy(np.array([0.0, 3.0, 1.0]), 1.0, rng) for _ in range(100)}
    assert picks == {0, 1, 2}
    config = tabular.Config(epsilon_start=1.0, epsilon_end=0.1, epsilon_decay=0.5)
    assert [tabular.epsilon_at(config, e) for e in range(5)] == [1.0, 0.5, 0.25, 0.125, 0.1]


@pytest.mark.parametrize("field,value", [
    ("state_bins", 0), ("action_bins", 0), ("obs_clip", 0.0), ("learning_rate", 0.0),
    ("learning_rate", 1.5), ("gamma", 0.0), ("epsilon_start", 1.5), ("epsilon_end", -0.1),
    ("epsilon_decay", 0.0),
])
def test_config_refuses_bad_values(field, value):
    with pytest.raises(UserError, match=field):
        tabular.Config(**{field: value})


def test_too_many_actions_are_refused(tmp_path):
    config = tabular.Config(action_bins=20, episodes=1, run_dir=str(tmp_path / "run"))
    with pytest.raises(UserError, match="actions"):
        tabular.train(config)  # 20 ** 4 = 160,000 actions on BipedalWalker


# --- training ----------------------------------------------------------------------------------

PENDULUM = dict(env_id="Pendulum-v1", state_bins=13, action_bins=5, gamma=0.97, learning_rate=0.2)


def test_learns_pendulum_better_than_random(tmp_path):
    """About 5 s: 500 episodes (100,000 steps), then 20 evaluation episodes each."""
    config = tabular.Config(**PENDULUM, episodes=500, run_dir=str(tmp_path / "run"))
    tabular.train(config)
    _, _, policy = load_run_policy(tmp_path / "run")
    learned = evaluate(policy, "Pendulum-v1", episodes=20, seed=1000, progress=False)
    actions = UniformActions(np.array([-2.0]), np.array([2.0]))
    baseline = evaluate(lambda obs: actions.sample(), "Pendulum-v1", episodes=20, seed=1000,
                        progress=False)
    assert baseline["mean"] < -1000  # random torques: the pendulum hangs and swings
    assert learned["mean"] > baseline["mean"] + 300, (learned["mean"], baseline["mean"])


def test_walker_table_stays_sparse(tmp_path):
    config = tabular.Config(episodes=1, total_steps=300, run_dir=str(tmp_path / "run"))
    tabular.train(config)
    weights = load_weights(tmp_path / "run" / "policy.safetensors")
    steps = int(weights["visits"].sum())
    assert 0 < len(weights["states"]) <= steps <= 300
    assert weights["q"].shape == (len(weights["states"]), 81)  # 3 values on each of 4 joints
    assert weights["actions"].shape == (81, 4)


def test_cli_train_and_evaluate_round_trip(tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", "tabular", "--env", "Pendulum-v1", "--episodes", "3", "--state-bins", "7",
            "--action-bins", "3", "--run-dir", str(run)]
    assert main(args) == 0
    metrics = pd.read_csv(run / "metrics.csv")
    assert len(metrics) == 3
    assert {"epsilon", "states_visited", "revisit_fraction"} <= set(metrics.columns)
    assert metrics["epsilon"].tolist() == pytest.approx([1.0, 0.99, 0.99 ** 2])
    assert metrics["states_visited"].is_monotonic_increasing
    assert json.loads((run / "config.json").read_text())["config"]["state_bins"] == 7
    assert main(["evaluate", str(run), "--episodes", "2", "--seed", "5"]) == 0
    result = json.loads((run / "eval.json").read_text())
    assert result["algo"] == "tabular" and result["episodes"] == 2
    assert all(math.isfinite(r) for r in result["returns"])
    assert "tabular on Pendulum-v1" in capsys.readouterr().out
    # Evaluation is reproducible: same seeds, same returns (ties are broken by seeded torch).
    assert main(["evaluate", str(run), "--episodes", "2", "--seed", "5"]) == 0
    assert json.loads((run / "eval.json").read_text())["returns"] == result["returns"]


def test_resume_gives_the_same_run(tmp_path):
    common = ["train", "tabular", "--env", "Pendulum-v1", "--state-bins", "7",
              "--checkpoint-every", "2"]
    assert main([*common, "--episodes", "5", "--run-dir", str(tmp_path / "a")]) == 0
    assert main([*common, "--episodes", "3", "--run-dir", str(tmp_path / "b")]) == 0
    assert main([*common, "--episodes", "5", "--run-dir", str(tmp_path / "b"), "--resume"]) == 0
    a, b = (pd.read_csv(tmp_path / r / "metrics.csv") for r in ("a", "b"))
    columns = ["episode", "env_steps", "return", "epsilon", "states_visited", "revisit_fraction"]
    pd.testing.assert_frame_equal(a[columns], b[columns])
    wa, wb = (load_weights(tmp_path / r / "policy.safetensors") for r in ("a", "b"))
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
