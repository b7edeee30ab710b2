"""minirl.report: committed runs are found by folder, and the tables say what they hold."""

import numpy as np
import pandas as pd
import pytest
from conftest import read_json, run_cli

from minirl import report, rundir


def train_random(folder, seed, evaluate=True):
    run = folder / f"seed{seed}"
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "3", "--seed", seed,
                   "--run-dir", run) == 0
    if evaluate:
        assert run_cli("evaluate", run, "--episodes", "2") == 0
    return run


def test_a_variant_name_selects_its_own_folder(tmp_path):
    assert report.run_folder("td3", root=tmp_path) == tmp_path / "BipedalWalker-v3" / "td3"
    assert report.run_folder("td3", "tuned", root=tmp_path) == tmp_path / "BipedalWalker-v3" / "td3_tuned"
    assert report.run_folder("ppo", "long", "Pendulum-v1", tmp_path) == tmp_path / "Pendulum-v1" / "ppo_long"


def test_agents_are_every_seed_folder_in_numeric_order(tmp_path):
    folder = report.run_folder("random", env_id="Pendulum-v1", root=tmp_path)
    for seed in (10, 2):
        train_random(folder, seed)
    train_random(folder, 3, evaluate=False)  # trained, not evaluated
    (folder / "seed7").mkdir()  # an empty folder is no run
    (folder / "notes").mkdir()
    runs = report.AlgorithmRuns("random", env_id="Pendulum-v1", root=tmp_path)
    assert [a.seed for a in runs.agents] == [2, 3, 10]
    assert [a.seed for a in runs.evaluated] == [2, 10]
    means = [read_json(folder / f"seed{s}" / rundir.EVAL)["mean"] for s in (2, 10)]
    assert list(runs.eval_means) == pytest.approx(means)
    assert runs.describe_agents() == "2 agents (seeds 2 and 10)"
    table = runs.agents_table(random_level=-1e9)
    assert list(table.index) == [2, 3, 10] and table.loc[3, "note"] == "not evaluated"
    row = runs.table_1_row(reps=200)
    assert row["agents"] == 2 and row["mean"] == pytest.approx(np.mean(means))
    assert row["std"] == pytest.approx(np.std(means, ddof=1))
    assert row["iqm low"] <= row["iqm"] <= row["iqm high"]
    # The random baseline is measured once random agents are committed, else the report's.
    assert report.random_baseline("Pendulum-v1", tmp_path)[0] == pytest.approx(np.mean(means))
    assert report.random_baseline("Pendulum-v1", tmp_path / "none")[0] == report.REPORT_TABLE_1["random"][0]


def test_a_row_without_runs_says_so(tmp_path):
    rows = report.table_1_runs(root=tmp_path)
    assert [r.name for r in rows] == ["Random", "DDPG", "PPO", "TD3", "SAC"]  # no tuned rows
    shown, numbers = report.table_1(rows, reps=100)
    assert (shown["mean ± std between agents"] == "no run committed yet").all()
    assert (numbers["agents"] == 0).all()
    assert "No evaluated DDPG agent" in rows[1].summary(-100.0, "the random level")


def test_tuned_rows_appear_only_when_their_runs_exist(tmp_path):
    folder = report.run_folder("random", "tuned", root=tmp_path)
    train_random(folder, 0)  # a Pendulum run in a BipedalWalker folder: only its place matters
    names = [r.name for r in report.table_1_runs(root=tmp_path)]
    assert names == ["Random", "Random (tuned)", "DDPG", "PPO", "TD3", "SAC"]


def test_reaching_a_level_counts_full_windows_only():
    metrics = pd.DataFrame({"episode": np.arange(1, 8), "return": [10, 0, 0, 4, 4, 4, 9]})
    hit = report.first_full_window(metrics, 4, window=3)
    assert int(hit["episode"]) == 6  # windows end at 3: 3.3, 4: 1.3, 5: 2.7, 6: 4.0
    assert report.first_full_window(metrics, 6, window=3) is None  # the partial window [10] does not count
    assert int(report.first_full_window(metrics, 5.6, window=3)["episode"]) == 7  # (4 + 4 + 9) / 3


def test_table_3_matches_the_report_except_where_it_says_so():
    values, marks = report.table_3()
    differs = {(row, algo) for row in marks.index for algo in marks.columns
               if marks.loc[row, algo] == "differs"}
    assert differs == {("training duration", "PPO")}
    assert values.loc["batch size", ("PPO", "minirl")] == "64"
    assert values.loc["entropy target", ("SAC", "minirl")] == "-4"
    assert values.loc["replay buffer size", ("TD3", "report")] == "200,000"


def test_probability_of_improvement_pairs_neighbouring_rows(tmp_path):
    for algo in ("random", "ddpg"):
        folder = report.run_folder(algo, root=tmp_path)
        for seed in (0, 1):
            train_random(folder, seed)  # random agents in both folders: P is near one half
    table = report.improvement_table(report.table_1_runs(root=tmp_path), reps=200)
    assert list(zip(table["X"], table["Y"], strict=True)) == [("DDPG", "Random")]
    assert 0.0 <= table["95% CI low"].iloc[0] <= table["P(X > Y)"].iloc[0] <= table["95% CI high"].iloc[0]


def test_change_effects_compare_each_change_with_the_last_measured_setting(tmp_path):
    env = "Pendulum-v1"
    for variant, seeds in ((None, (0, 1)), ("tune-a", (100, 101)), ("tune-a-c", (100,))):
        for seed in seeds:
            train_random(report.run_folder("random", variant, env, tmp_path), seed)
    mean = {v: report.AlgorithmRuns("random", v, env, tmp_path).eval_means.mean()
            for v in (None, "tune-a", "tune-a-c")}
    lines = report.change_effects("random", [("tune-a", "change a"), ("tune-a-b", "change b"),
                                             ("tune-a-c", "change c")], env, tmp_path).splitlines()
    assert lines[0].startswith("- **change a** (`tune-a`, seeds 100-101): ")
    assert f"{mean['tune-a'] - mean[None]:+.1f} against the report's settings" in lines[0]
    assert "std between its agents" in lines[0]
    assert lines[1] == "- **change b** (`tune-a-b`): no agent committed yet."
    # b is missing, so c is compared with a; one agent has no spread
    assert f"{mean['tune-a-c'] - mean['tune-a']:+.1f} against `tune-a`" in lines[2]
    assert "std" not in lines[2]
