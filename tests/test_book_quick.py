"""The quick walker's numbers (minirl.book.quick) on fake run folders: when a run walked, the
tuning rule's verdict, and the return per minute of an idle core."""

import json

import numpy as np
import pytest

from minirl.book import quick


def fake_run(folder, returns, seconds_per_episode=6.0, steps_per_episode=1000, config=None,
             eval_returns=(310.0, 290.0), snapshots=None):
    """A finished run's files in the committed runs' formats; `snapshots`, {env_steps: mean},
    writes snapshots-eval.json (20 episodes each, all at the mean)."""
    folder.mkdir(parents=True)
    if snapshots is not None:
        (folder / "snapshots-eval.json").write_text(json.dumps(
            {"algo": "td3", "episodes": 20, "seed": 1000, "provenance": {},
             "snapshots": [{"env_steps": steps, "mean": mean, "std": 0.0, "returns": [mean] * 20}
                           for steps, mean in snapshots.items()]}))
    rows = ["episode,env_steps,return,length,wall_seconds"]
    for i, r in enumerate(returns, start=1):
        rows.append(f"{i},{i * steps_per_episode},{r},{steps_per_episode},{i * seconds_per_episode}")
    (folder / "metrics.csv").write_text("\n".join(rows) + "\n")
    (folder / "config.json").write_text(json.dumps(
        {"algo": "td3", "config": {"action_repeat": 3, "gamma": 0.98, **(config or {})},
         "provenance": {}}))
    (folder / "eval.json").write_text(json.dumps(
        {"returns": list(eval_returns), "mean": float(np.mean(eval_returns)),
         "std": float(np.std(eval_returns))}))


def test_a_run_walks_at_the_first_full_window_at_300():
    returns = np.r_[np.full(60, 100.0), np.full(60, 320.0)]
    # A window holding k episodes at 320 and 50 - k at 100 averages 100 + 4.4 k: 300 first for
    # k = 46, the window that ends with the 46th episode at 320, episode 106 (index 105).
    assert quick.first_walk(returns) == 105
    assert quick.first_walk(np.full(49, 400.0)) is None  # no full window yet
    assert quick.first_walk(np.full(200, 299.9)) is None


def test_walk_of_a_run_reads_steps_minutes_and_evaluation(tmp_path):
    fake_run(tmp_path / "seed100", [100.0] * 60 + [320.0] * 60)
    walk = quick.walk_of(tmp_path / "seed100", 100)
    assert walk.walked and walk.steps == 106 * 1000 and walk.minutes == pytest.approx(106 * 6 / 60)
    assert walk.eval_mean == 300.0 and walk.eval_at_300 == 0.5
    assert walk.steps_per_second == pytest.approx(1000 / 6)
    assert walk.peak == pytest.approx(320.0)  # the last 50 episodes all returned 320
    fake_run(tmp_path / "seed101", [100.0] * 60 + [250.0] * 10)
    assert quick.walk_of(tmp_path / "seed101", 101).peak == pytest.approx(100 + 150 * 10 / 50)


def test_the_rule_needs_all_five_seeds_to_walk_then_takes_the_lowest_median(tmp_path):
    root = tmp_path / "results"
    group = root / "BipedalWalker-v3"
    walking, slow, never = [100.0] * 10 + [320.0] * 50, [100.0] * 40 + [320.0] * 50, [100.0] * 90
    for seed in quick.TUNING_SEEDS:
        fake_run(group / "td3_tune-quick-a" / f"seed{seed}", slow)
        fake_run(group / "td3_tune-quick-b" / f"seed{seed}", walking,
                 config={"hidden_size": 128})
        fake_run(group / "td3_tune-quick-c" / f"seed{seed}", never if seed == 104 else walking)
    settings = quick.tuning_settings("td3", root)
    assert [s.variant for s in settings] == ["tune-quick-a", "tune-quick-b", "tune-quick-c"]
    assert [s.walked for s in settings] == [5, 5, 4]
    # c walks as fast as b on four seeds, but one seed never walks: it is not adopted.
    rates = {"tune-quick-a": 500.0, "tune-quick-b": 250.0, "tune-quick-c": 500.0}
    assert quick.idle_minutes(settings[1], rates) == pytest.approx(56_000 / 250 / 60)
    # b walks in fewer steps than a, but at half a's rate alone a is quicker on an idle core.
    assert quick.verdict(settings, rates).variant == "tune-quick-a"
    assert quick.verdict(settings, {**rates, "tune-quick-b": 1000.0}).variant == "tune-quick-b"
    assert quick.verdict(settings, {"tune-quick-a": 500.0}) is None  # b's rate not measured
    minutes = {s.variant: s.median("minutes") for s in settings}
    assert minutes == {"tune-quick-a": pytest.approx(86 * 6 / 60),
                       "tune-quick-b": pytest.approx(56 * 6 / 60),
                       "tune-quick-c": pytest.approx(56 * 6 / 60)}
    assert settings[1].changes == {"action_repeat": 3, "gamma": 0.98, "hidden_size": 128}
    table = quick.settings_table(settings, rates)
    assert list(table.index) == ["tune-quick-a", "tune-quick-b", "tune-quick-c"]
    assert table.loc["tune-quick-c", "walked"] == "4 of 5"


def test_no_verdict_while_a_tuning_seed_is_missing(tmp_path):
    root = tmp_path / "results"
    for seed in quick.TUNING_SEEDS[:4]:
        fake_run(root / "BipedalWalker-v3" / "td3_tune-quick-a" / f"seed{seed}",
                 [320.0] * 60)
    assert quick.verdict(quick.tuning_settings("td3", root), {"tune-quick-a": 500.0}) is None


def minute_fixture(root):
    """Two quick agents with snapshot evaluations, two report agents with none; 1,000
    environment steps an episode."""
    group = root / "BipedalWalker-v3"
    # Seed 100: snapshots at 20k and 50k, 80 episodes (80k steps), final evaluation 300.
    fake_run(group / "td3_tune-quick-a" / "seed100", np.arange(80.0),
             snapshots={20_000: 10.0, 50_000: 100.0})
    # Seed 101: a first snapshot at 40k; one at its last step (100k), where the final policy's
    # 100-episode evaluation (200) stands instead.
    fake_run(group / "td3_tune-quick-a" / "seed101", np.arange(100.0),
             snapshots={40_000: 50.0, 100_000: -999.0}, eval_returns=(200.0, 200.0))
    # The report's agents: return k at episode k, so the 50-episode average at episode k >= 50
    # is k - 24.5; 120 and 60 episodes.
    fake_run(group / "td3" / "seed0", np.arange(1.0, 121.0))
    fake_run(group / "td3" / "seed1", np.arange(1.0, 61.0))
    fake_run(group / "td3" / "seed2", np.arange(1.0, 61.0))
    (group / "td3" / "seed2" / "eval.json").unlink()  # unfinished: left out
    return {("td3", "tune-quick-a"): 100.0, ("td3", "report"): 200.0}


def test_minutes_are_environment_steps_over_the_rate_alone(tmp_path):
    rates = minute_fixture(tmp_path)
    quick_ = quick.minute_curves("td3", "tune-quick-a", quick.TUNING_SEEDS, rates, tmp_path)
    assert set(quick_["source"]) == {"evaluation"}
    seed100 = quick_[quick_["seed"] == 100]
    assert list(seed100["env_steps"]) == [20_000, 50_000, 80_000]
    assert list(seed100["minutes"]) == pytest.approx([20_000 / 100 / 60, 50_000 / 100 / 60,
                                                      80_000 / 100 / 60])
    assert list(seed100["return"]) == [10.0, 100.0, 300.0]  # the final policy's evaluation last
    assert list(seed100["episodes"]) == [20, 20, 2]
    seed101 = quick_[quick_["seed"] == 101]
    assert list(seed101["return"]) == [50.0, 200.0]  # the snapshot at its last step replaced
    assert seed101["end_minutes"].iloc[0] == pytest.approx(100_000 / 100 / 60)
    report = quick.minute_curves("td3", "report", range(5), rates, tmp_path)
    assert set(report["seed"]) == {0, 1} and set(report["source"]) == {"training average"}
    seed0 = report[report["seed"] == 0]
    assert seed0["env_steps"].iloc[0] == 50_000  # the first full window
    assert seed0["return"].iloc[0] == pytest.approx(50 - 24.5)
    assert seed0["minutes"].iloc[-1] == pytest.approx(120_000 / 200 / 60)  # at its own rate
    with pytest.raises(KeyError, match="no rate alone for td3 tuned"):
        quick.minute_curves("td3", "tuned", range(5), rates, tmp_path)


def test_an_evaluation_is_preferred_to_the_training_average(tmp_path):
    minute_fixture(tmp_path)
    curve = quick.run_curve(tmp_path / "BipedalWalker-v3" / "td3_tune-quick-a" / "seed100")
    assert list(curve["return"]) == [10.0, 100.0, 300.0]  # not the returns 0..79 it trained on
    (tmp_path / "BipedalWalker-v3" / "td3_tune-quick-a" / "seed100" / "snapshots-eval.json").unlink()
    curve = quick.run_curve(tmp_path / "BipedalWalker-v3" / "td3_tune-quick-a" / "seed100")
    assert set(curve["source"]) == {"training average"}
    assert curve["return"].iloc[-1] == pytest.approx(np.mean(np.arange(30.0, 80.0)))


def test_returns_after_a_mark_take_the_last_value_at_or_before_it(tmp_path):
    rates = minute_fixture(tmp_path)
    curves = [quick.minute_curves("td3", "report", range(5), rates, tmp_path),
              quick.minute_curves("td3", "tune-quick-a", quick.TUNING_SEEDS, rates, tmp_path)]
    table = quick.returns_after(curves, minutes=(2, 5, 10, 20))
    assert list(table.index) == [("td3", "report"), ("td3", "tune-quick-a")]
    q = table.loc[("td3", "tune-quick-a")]
    assert q[("source", "")] == "evaluation" and q[("agents", "")] == 2
    assert q[("trained min", "shortest")] == pytest.approx(80_000 / 100 / 60)
    assert q[("trained min", "longest")] == pytest.approx(100_000 / 100 / 60)
    # 2 min: neither agent has been evaluated yet (first at 3.3 and 6.7 min): empty, not zero.
    assert q[("2 min", "agents")] == 0 and np.isnan(q[("2 min", "mean")])
    assert np.isnan(q[("2 min", "min")]) and np.isnan(q[("2 min", "max")])
    # 5 min: seed 100's snapshot at 3.3 min (10); seed 101 has none yet and is left out.
    assert q[("5 min", "agents")] == 1
    assert (q[("5 min", "mean")], q[("5 min", "min")], q[("5 min", "max")]) == (10.0, 10.0, 10.0)
    # 10 min: seed 100's at 8.3 min (100), seed 101's at 6.7 min (50).
    assert q[("10 min", "agents")] == 2
    assert (q[("10 min", "mean")], q[("10 min", "min")], q[("10 min", "max")]) == (75.0, 50.0, 100.0)
    # 20 min: both have stopped (13.3 and 16.7 min) and keep their final evaluations.
    assert (q[("20 min", "mean")], q[("20 min", "min")], q[("20 min", "max")]) == (250.0, 200.0, 300.0)
    r = table.loc[("td3", "report")]
    assert r[("source", "")] == "training average" and r[("agents", "")] == 2
    # At 200 steps/s episode k ends at k / 12 minutes: the first full window (episode 50) at
    # 4.2 min. 5 min: episode 60, both agents: 35.5. 10 min: seed 0 at episode 120 (95.5),
    # seed 1 stopped at episode 60 (35.5).
    assert r[("2 min", "agents")] == 0
    assert r[("5 min", "agents")] == 2 and r[("5 min", "mean")] == pytest.approx(35.5)
    assert r[("10 min", "mean")] == pytest.approx((95.5 + 35.5) / 2)
    assert (r[("10 min", "min")], r[("10 min", "max")]) == (pytest.approx(35.5), pytest.approx(95.5))


def test_bench_rates_of_every_algorithm(tmp_path):
    path = tmp_path / "quick.json"
    path.write_text(json.dumps({"rows": [
        {"algo": "td3", "variant": "report", "steps_per_s": 150.0},
        {"algo": "td3", "variant": "tune-quick-ar3", "steps_per_s": 300.0},
        {"algo": "ppo", "variant": "tuned", "steps_per_s": 1500.0}]}))
    assert quick.bench_rates(path) == {"report": 150.0, "tune-quick-ar3": 300.0}
    assert quick.bench_rates(path, algo=None) == {("td3", "report"): 150.0,
                                                  ("td3", "tune-quick-ar3"): 300.0,
                                                  ("ppo", "tuned"): 1500.0}
    assert quick.bench_rates(tmp_path / "none.json", algo=None) == {}


def test_the_minutes_plot_draws_every_agent_and_each_mean(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    rates = minute_fixture(tmp_path)
    curves = [quick.minute_curves("td3", "report", range(5), rates, tmp_path),
              quick.minute_curves("td3", "tune-quick-a", quick.TUNING_SEEDS, rates, tmp_path)]
    for log_x in (False, True):
        ax = quick.plot_minute_curves(curves, log_x=log_x)
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert labels == ["td3 report: mean of 2 agents (training average)",
                          "td3 tune-quick-a: mean of 2 agents (evaluation)", "solved (300)"]
        assert len(ax.lines) == 2 + 1 + 2 + 1 + 4 + 1  # agents, means, marks, solved line


def _walks(steps):
    return quick.Setting("td3", "x", {}, tuple(
        quick.Walk(seed=i, walked=s is not None, steps=s, minutes=None, episodes=1, total_steps=1,
                   total_minutes=1.0, eval_mean=0.0, eval_std=0.0, eval_at_300=0.0,
                   steps_per_second=1.0) for i, s in enumerate(steps)))


def test_a_run_that_never_walked_ranks_after_every_run_that_did():
    assert list(quick.ranked_steps(_walks([200, None, 100]))) == [200, np.inf, 100]


def test_four_runs_against_five_give_a_rank_test_no_smaller_than_2_in_126():
    assert quick.smallest_p_value(4, 5) == pytest.approx(2 / 126)
    ours = _walks([500, 600, 700, 800, 900])
    table, p = quick.compare_with(_walks([100, 200, 300, 400]), ours)
    assert p == pytest.approx(2 / 126)  # every one of yours walked sooner than every one of ours
    assert list(table["your steps to walk"].iloc[:4]) == [100, 200, 300, 400]
    _, p = quick.compare_with(_walks([100, 200, 300, None]), ours)
    assert p > 0.05  # one of four never walking is enough to leave it open


def test_a_preset_not_timed_itself_gets_the_rate_of_the_setting_it_adopted(tmp_path):
    """td3's quick preset records tune-quick-ar2 as its adopted setting (presets/td3.toml)."""
    path = tmp_path / "quick.json"
    path.write_text(json.dumps({"rows": [
        {"algo": "td3", "variant": "tune-quick-ar2", "steps_per_s": 318.0},
        {"algo": "td3", "variant": "tuned", "steps_per_s": 149.0}]}))
    assert quick.bench_rates(path) == {"tune-quick-ar2": 318.0, "tuned": 149.0, "quick": 318.0}
    path.write_text(json.dumps({"rows": [
        {"algo": "td3", "variant": "tune-quick-ar2", "steps_per_s": 318.0},
        {"algo": "td3", "variant": "quick", "steps_per_s": 320.0}]}))
    assert quick.bench_rates(path)["quick"] == 320.0  # its own timing wins
