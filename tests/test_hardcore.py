"""minirl.hardcore: the Hardcore chapter's course, tables and sentences, on fake run folders.

The fake runs are tiny folders in tmp_path with the files a committed run has (config.json,
metrics.csv, eval.json, a weights file, eval-BipedalWalkerHardcore-v3.json); nothing is trained.
"""

import dataclasses
import json
import shlex
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from minirl import algorithms, code_identity, hardcore, random_agent, rundir, stats, sweep
from minirl.envs import FALL_REWARD, make_env, training_reward
from minirl.report import HARDCORE_ENV_ID, REPORT_HARDCORE_STOPPED_AT, load_agents

ROOT = Path(__file__).resolve().parents[1]
STANDARD = "BipedalWalker-v3"


def fake_run(folder: Path, algo: str, seed: int, eval_mean: float | None, config: dict | None = None,
             episodes: int = 60, steps_per_episode: int = 500, hours: float = 1.0, threads: int = 1,
             hardcore_mean: float | None = None, finished: bool = True, code: str | None = "tree"):
    """One fake run in folder/seed<seed>: a rising training curve, an evaluation of 100 episodes
    around `eval_mean` (none when None), a weights file when `finished`, and with
    `hardcore_mean` an evaluation on Hardcore. `code`: "tree" records the working tree's agent
    file, None records nothing, anything else is recorded as the file's hash."""
    module = algorithms.get(algo)
    values = {**dataclasses.asdict(module.Config()), **(config or {}), "seed": seed,
              "torch_threads": threads}
    run = folder / f"seed{seed}"
    run.mkdir(parents=True)
    name = code_identity.agent_file(algo)
    recorded = {} if code is None else {
        name: code_identity.working_tree_hash(algo) if code == "tree" else code}
    record = {"algo": algo, "config": json.loads(json.dumps(values)),
              "provenance": {"git_commit": "0123456789abcdef", "code": recorded}}
    (run / rundir.CONFIG).write_text(json.dumps(record))
    episode = np.arange(1, episodes + 1)
    pd.DataFrame({"episode": episode, "env_steps": episode * steps_per_episode,
                  "return": np.linspace(-110, 0 if eval_mean is None else eval_mean, episodes),
                  "length": steps_per_episode,
                  "wall_seconds": episode / episodes * hours * 3600,
                  "noise_std": values.get("exploration_noise", 0.0)  # as TD3 logs it
                  * values.get("noise_decay", 1.0) ** (episode - 1)}).to_csv(run / rundir.METRICS,
                                                                             index=False)
    rng = np.random.default_rng(seed)
    for mean, file in ((eval_mean, rundir.EVAL), (hardcore_mean, rundir.eval_file(HARDCORE_ENV_ID))):
        if mean is not None:
            returns = mean + rng.normal(0, 5, 100)
            returns += mean - returns.mean()  # exactly `mean`, so tests can check it
            (run / file).write_text(json.dumps({"episodes": 100, "returns": returns.tolist(),
                                                "mean": float(returns.mean()),
                                                "std": float(returns.std())}))
    if finished:
        (run / rundir.WEIGHTS).write_bytes(b"not read by these tests")
    return run


def recipe_config(**changes) -> dict:
    return {**algorithms.get("td3").PRESETS["hardcore"], **changes}


def sweep_specs(command: str) -> list:
    """The runs a `minirl sweep` command would train, as the sweep builds them."""
    argv = shlex.split(command)[2:]
    args = sweep._sweep_parser([argv[0]]).parse_args(argv[1:])
    options = {k: v for k, v in vars(args).items()
               if v is not None and k not in ("seeds", "variant", "preset", "results",
                                              "eval_episodes", "report_every")}
    return sweep.build_specs([argv[0]], sweep.parse_seeds(args.seeds), options, args.variant, 100,
                             preset=args.preset)


def sweep_config(command: str) -> tuple[list, dict]:
    """The keys of the runs a sweep command would train, and the first one's config."""
    specs = sweep_specs(command)
    return [s.key for s in specs], dataclasses.asdict(specs[0].config())


def fake_results(root: Path) -> Path:
    """A results folder with every kind of run the chapter reads (used by the chapter test)."""
    for k, algo in enumerate(hardcore.TRANSFER_ALGORITHMS):
        for seed in range(3):
            fake_run(root / STANDARD / algo, algo, seed, eval_mean=50.0 * k + seed,
                     hardcore_mean=-100.0 + 20 * k + seed if seed < 2 else None)
    hard = root / HARDCORE_ENV_ID
    fake_run(hard / "sac_report-hardcore", "sac", 0, eval_mean=-20.0, episodes=REPORT_HARDCORE_STOPPED_AT,
             config={**algorithms.get("sac").PRESETS["report-hardcore"],
                     "episodes": REPORT_HARDCORE_STOPPED_AT}, hours=5.0)
    for seed, mean in enumerate((250.0, 280.0, 310.0)):
        fake_run(hard / "td3_hardcore", "td3", seed, eval_mean=mean, config=recipe_config(),
                 steps_per_episode=1000, hours=6.0)
    fake_run(hard / "td3_hardcore", "td3", 3, eval_mean=None, config=recipe_config(),
             finished=False, hours=2.0)
    for seed, mean in enumerate((100.0, 120.0, 90.0)):  # as far as the recipe's runs here
        fake_run(hard / "td3_hardcore-no-keep", "td3", seed, eval_mean=mean, steps_per_episode=1000,
                 config=recipe_config(keep_successes=1.0, total_steps=60 * 1000), hours=3.0)
    fake_tuning(root, {100: 100.0, 101: 120.0, 102: 80.0}, {100: 150.0})  # the lean one half done
    return root


# --- the course -------------------------------------------------------------------------------


def test_obstacles_are_read_back_as_the_generator_builds_them():
    from gymnasium.envs.box2d.bipedal_walker import TERRAIN_STEP

    env = make_env(HARDCORE_ENV_ID)
    kinds = set()
    for seed in range(1000, 1010):
        env.reset(seed=seed)
        obstacles = hardcore.course_obstacles(env)
        polygons = sum(len(b.fixtures[0].shape.vertices) == 4 for b in env.unwrapped.terrain)
        stairs = [o for o in obstacles if o.kind == "stairs"]
        steps = [(o.end - o.start) / (4 * TERRAIN_STEP) for o in stairs]  # each step is 4 wide
        assert all(round(n) in (3, 4) and abs(n - round(n)) < 1e-3 for n in steps)
        # a stump is one polygon, a pit two walls, a staircase one polygon per step
        assert polygons == (sum(o.kind == "stump" for o in obstacles)
                            + 2 * sum(o.kind == "pit" for o in obstacles) + round(sum(steps)))
        assert all(a.end < b.start for a, b in zip(obstacles, obstacles[1:], strict=False))
        assert obstacles[0].start > hardcore.hull_x(env)
        kinds |= {o.kind for o in obstacles}
    assert kinds == {"stump", "pit", "stairs"}
    env.close()
    census = hardcore.obstacle_census(STANDARD, range(3))
    assert (census["obstacles"] == 0).all() and census["first obstacle ahead (m)"].isna().all()


def random_policy():
    """The random walker's policy, its generator started afresh."""
    env = make_env(HARDCORE_ENV_ID)
    policy = random_agent.load_policy(random_agent.Config(), {}, env)
    env.close()
    return policy


def test_a_walk_says_how_it_ended_and_where():
    walked = hardcore.walk(random_policy(), HARDCORE_ENV_ID, 1000, frame_steps=9, every=2)
    assert len(walked.frames) == len(walked.captions) == min(5, (walked.length + 1) // 2)
    assert walked.frames[0].shape == (400, 600, 3)
    assert walked.outcome in ("fell", "ran out of time")  # the random walker never finishes
    if walked.outcome == "fell":
        assert walked.episode_return < FALL_REWARD + 50
    assert walked.passed == [] and walked.stopped_at == walked.obstacles[0]
    again = hardcore.walk(random_policy(), HARDCORE_ENV_ID, 1000, frame_steps=0)  # no frames,
    # the same episode: rendering leaves the physics alone
    assert (again.length, again.episode_return) == (walked.length, walked.episode_return)
    assert again.frames == []


def test_the_best_standard_walker_is_the_best_committed_seed_0(tmp_path):
    assert hardcore.best_standard_walker(tmp_path) is None
    fake_run(tmp_path / STANDARD / "td3", "td3", 0, eval_mean=200.0)
    fake_run(tmp_path / STANDARD / "sac", "sac", 0, eval_mean=250.0)
    fake_run(tmp_path / STANDARD / "sac", "sac", 1, eval_mean=320.0)  # not seed 0
    fake_run(tmp_path / STANDARD / "ppo", "ppo", 0, eval_mean=300.0, finished=False)
    algo, path = hardcore.best_standard_walker(tmp_path)
    assert (algo, path.name) == ("sac", "seed0")


# --- the standard agents on Hardcore ----------------------------------------------------------


def test_the_transfer_table_reads_each_agents_hardcore_evaluation(tmp_path):
    shown, numbers = hardcore.transfer_table(tmp_path, reps=200)
    assert (shown["Hardcore: mean ± std between agents"] == "not evaluated yet").all()
    assert "make hardcore-transfer" in hardcore.transfer_summary(numbers)
    for seed, (standard, hard) in enumerate([(300.0, -50.0), (280.0, 350.0), (260.0, None)]):
        fake_run(tmp_path / STANDARD / "td3", "td3", seed, eval_mean=standard, hardcore_mean=hard)
    shown, numbers = hardcore.transfer_table(tmp_path, reps=200)
    assert shown.loc["TD3", "agents"] == "2 of 3"
    assert numbers.loc["TD3", "mean"] == pytest.approx(150.0)
    assert numbers.loc["TD3", "std"] == pytest.approx(np.std([-50.0, 350.0], ddof=1))
    assert numbers.loc["TD3", "standard mean"] == pytest.approx(290.0)  # the same two agents
    assert numbers.loc["TD3", "solved share"] == pytest.approx(0.5, abs=0.05)
    assert numbers.loc["TD3", "iqm low"] <= numbers.loc["TD3", "iqm"] <= numbers.loc["TD3", "iqm high"]
    text = hardcore.transfer_summary(numbers)
    assert "TD3" in text and "150.0" in text and "290.0" in text
    assert "not evaluated on Hardcore yet" in text  # seed 2


# --- runs on Hardcore -------------------------------------------------------------------------


def test_without_runs_every_sentence_gives_the_command(tmp_path):
    baseline, recipe = hardcore.baseline_runs(tmp_path), hardcore.recipe_runs(tmp_path)
    assert hardcore.BASELINE_COMMAND in hardcore.baseline_summary(baseline)
    assert hardcore.RECIPE_COMMAND in hardcore.recipe_summary(recipe)
    ablation = hardcore.ablation_summary(recipe, hardcore.ablation_runs(tmp_path))
    assert all(hardcore.ablation_command(i) in ablation for i in hardcore.INGREDIENTS)
    assert hardcore.plot_against_steps([baseline, recipe], []) is None
    shown, _ = hardcore.summary_table([recipe, baseline], reps=100)
    assert shown.loc["TD3 (hardcore)", "mean ± std between agents"] == "no run committed yet"
    assert hardcore.runs_table([recipe, baseline]).empty


def test_the_recipes_row_is_over_its_evaluated_agents(tmp_path):
    root = fake_results(tmp_path)
    recipe = hardcore.recipe_runs(root)
    numbers = hardcore.group_numbers(recipe, reps=500)
    assert numbers["agents"] == 3  # seed 3 is still training
    assert numbers["mean"] == pytest.approx(280.0)
    assert numbers["std"] == pytest.approx(30.0)
    assert numbers["iqm low"] <= numbers["iqm"] <= numbers["iqm high"]
    assert numbers["core-hours"] == pytest.approx(3 * 6.0 + 2.0)  # every run, finished or not
    # 20 core-hours for 3 x 60,000 + 30,000 steps: twelve runs of 2M steps at that pace
    assert hardcore.full_ablation_cost(recipe) == "about 2286 core-hours at the pace of the recipe's runs"
    text = hardcore.recipe_summary(recipe, reps=500)
    assert "280.0 ± 30.0" in text
    assert ("The mean is 286.9 above the report's SAC (-6.9), 44.8 above the zoo's TQC (235.2) and "
            "20.0 below the solved threshold (300).") in text
    assert ("the agents score from 250.0 (seed 0) to 310.0 (seed 2): 3 of 3 beat the zoo's TQC "
            "on their own, and 1 of 3 reaches 300.") in text
    # three agents: with enough replicates (one in 27 is seed 0 alone, against the 2.5% cut at
    # each end) the interval's ends are the worst and the best agent alone
    many = hardcore.group_numbers(recipe, reps=5000)
    assert many["iqm low"] == pytest.approx(stats.iqm(recipe.evaluated[0].eval_returns))
    assert many["iqm high"] == pytest.approx(stats.iqm(recipe.evaluated[-1].eval_returns))
    assert ("With 3 agents, one bootstrap draw in 27 is seed 0's agent 3 times over, more often "
            "than the 2.5% each end of the interval leaves out: the interval runs from that "
            "agent's own IQM to the best agent's (seed 2), and says no more than how far apart "
            "the seeds are.") in hardcore.recipe_summary(recipe, reps=5000)
    assert "still training" in text and hardcore.RECIPE_COMMAND in text
    table = hardcore.runs_table([recipe])
    assert table.loc[("TD3 (hardcore)", 3), "note"] == "still training"
    assert table.loc[("TD3 (hardcore)", 0), "env steps"] == 60 * 1000
    baseline = hardcore.baseline_summary(hardcore.baseline_runs(root))
    assert f"{REPORT_HARDCORE_STOPPED_AT} episodes" in baseline and "-13.1 against" in baseline
    assert "It does not reach the solved threshold" in baseline


def test_an_interval_wider_than_the_agents_gets_no_such_sentence(tmp_path):
    recipe = hardcore.recipe_runs(fake_results(tmp_path))
    own = [stats.iqm(a.eval_returns) for a in recipe.evaluated]
    assert hardcore.few_agents_interval(recipe, {"iqm low": min(own), "iqm high": max(own)})
    assert hardcore.few_agents_interval(recipe, {"iqm low": min(own) + 1, "iqm high": max(own)}) == []


def set_lengths(run: Path, lengths: list[int]) -> None:
    evaluation = json.loads((run / rundir.EVAL).read_text())
    (run / rundir.EVAL).write_text(json.dumps({**evaluation, "lengths": lengths}))


def test_the_fall_reading_is_tested_by_how_episodes_end(tmp_path, monkeypatch):
    from minirl import evaluation

    root = fake_results(tmp_path)
    limit = hardcore.time_limit(HARDCORE_ENV_ID)
    recipe_folder = root / HARDCORE_ENV_ID / "td3_hardcore"
    for seed, stood in enumerate((0, 3, 0)):
        set_lengths(recipe_folder / f"seed{seed}", [400] * (100 - stood) + [limit] * stood)
    reshape = fake_run(root / HARDCORE_ENV_ID / "td3_hardcore-no-reshape", "td3", 0, eval_mean=-60.0,
                       config=recipe_config(fall_penalty=FALL_REWARD, reward_scale=1.0))
    recipe = hardcore.recipe_runs(root)
    assert hardcore.fall_reading(recipe, hardcore.ablation_runs(root)) == ""  # no lengths recorded
    set_lengths(reshape, [limit] * 90 + [300] * 10)
    # the walks of its agent, faked: it stays 0.3-0.4 m from the start, the first obstacle 4.7 m on
    monkeypatch.setattr(evaluation, "load_run_policy", lambda path: ("td3", None, None))
    monkeypatch.setattr(hardcore, "walk", lambda policy, env_id, reset_seed, frame_steps: hardcore.Walk(
        [], [], -60.0, limit, "ran out of time", 0.3 + 0.05 * (reset_seed - 1000), [
            hardcore.Obstacle("stump", 14.7, 15.0)], 10.0))
    text = hardcore.fall_reading(recipe, hardcore.ablation_runs(root))
    assert (f"the recipe's agents run to the {limit:,}-step limit in 0, 3 and 0 of their 100 "
            "evaluation episodes (seeds 0-2), and the recipe trained on the environment's own "
            "reward, its -100 fall included, in 90 of its 100 evaluation episodes (seed 0).") in text
    assert ("runs out of time on 3 of them, 0.3 to 0.4 m from where it started, the next obstacle "
            "lying 4.7 m from the start: it does not even walk the grass up to the first "
            "obstacle.") in text
    set_lengths(reshape, [300] * 100)  # stands less often than the recipe: no reading
    text = hardcore.fall_reading(recipe, hardcore.ablation_runs(root))
    assert text.endswith("so this does not bear the reading out.") and "Walked" not in text


def test_the_baseline_says_how_its_episodes_end(tmp_path):
    limit = hardcore.time_limit(HARDCORE_ENV_ID)
    folder = tmp_path / HARDCORE_ENV_ID / "sac_report-hardcore"
    run = fake_run(folder, "sac", 0, eval_mean=-109.0, episodes=200,
                   config=algorithms.get("sac").PRESETS["report-hardcore"])
    evaluation = json.loads((run / rundir.EVAL).read_text())
    evaluation["lengths"] = [60] * 90 + [80] * 5 + [limit] * 5
    (run / rundir.EVAL).write_text(json.dumps(evaluation))
    metrics = pd.read_csv(run / rundir.METRICS)
    metrics["length"] = [limit] * 50 + [100] * 100 + [limit] * 25 + [100] * 25  # blocks of 50
    metrics.to_csv(run / rundir.METRICS, index=False)
    agent = load_agents(folder)[0]
    text = hardcore.how_episodes_end(agent)
    assert f"95 of its 100 evaluation episodes end before the {limit}-step limit" in text
    assert "a median of 60 steps, and 5 run to it" in text
    assert "ranged from 0% to 100% over blocks of 50 episodes, and was 50% in the last" in text
    assert text in hardcore.baseline_summary(hardcore.baseline_runs(tmp_path))


def test_ablations_are_found_by_name_and_set_against_the_recipe(tmp_path):
    root = fake_results(tmp_path)
    recipe, ablations = hardcore.recipe_runs(root), hardcore.ablation_runs(root)
    assert [a.variant for a in ablations] == ["hardcore-no-keep"]
    assert hardcore.changes_from_recipe(ablations[0].agents[0].config) == {"keep_successes": 1.0}
    # both over their 60 episodes to step 60,000, on the seeds both have (recipe's seed 3 has
    # not got there): a straight line from -110 to M has mean (M - 110) / 2 -> 85 and -3.3
    table = hardcore.ablation_table(recipe, ablations, reps=500)
    row = table.loc["hardcore-no-keep"]
    assert row["budget (steps)"] == "60,000" and row["seeds compared"] == "seeds 0-2"
    assert row["training return: recipe"] == "85.0 ± 15.0" and row["recipe − ablation"] == "+88.3"
    assert row["evaluated at its budget"] == "103.3 ± 15.3 (seeds 0-2)"
    assert row["P(recipe > ablation) [95% CI]"].startswith("1.00")
    text = hardcore.ablation_summary(recipe, ablations, reps=500)
    assert text.startswith("Measured as the mean training return of the last 100 episodes by step "
                           "60,000, on seeds 0-2: turning off keep (the buffer keeps mostly the "
                           "episodes that went wrong) moves the mean by -88.3.")
    assert ("a run of the recipe beats a run of this ablation more often than not (P = 1.00, "
            "interval [1.00, 1.00]; with 3 seeds, each group can be drawn again in only 10 ways, "
            "so the interval is rough).") in text
    assert "hardcore-no-keep" not in text.split("Not measured yet")[1]
    assert hardcore.ablation_command(hardcore.INGREDIENTS[0]) in text


def test_an_ablation_of_one_seed_is_an_anecdote(tmp_path):
    root = fake_results(tmp_path)
    for seed in (1, 2):
        shutil.rmtree(root / HARDCORE_ENV_ID / "td3_hardcore-no-keep" / f"seed{seed}")
    recipe, ablations = hardcore.recipe_runs(root), hardcore.ablation_runs(root)
    row = hardcore.ablation_table(recipe, ablations, reps=500).loc["hardcore-no-keep"]
    assert row["seeds compared"] == "seed 0" and row["evaluated at its budget"] == "100.0 (seed 0)"
    assert row["P(recipe > ablation) [95% CI]"] == "– (one seed)"  # of one pair, P is 0 or 1
    text = hardcore.ablation_summary(recipe, ablations, reps=500)
    assert "on seed 0: turning off keep" in text and "That is one seed: an anecdote" in text
    assert "P = " not in text and "P(recipe > ablation)" not in text


def test_the_other_ablations_say_their_seeds_where_they_differ(tmp_path):
    root = fake_results(tmp_path)
    fake_run(root / HARDCORE_ENV_ID / "td3_hardcore-no-noise", "td3", 0, eval_mean=240.0,
             steps_per_episode=1000,
             config=recipe_config(exploration_noise=0.3, noise_decay=0.99, total_steps=60 * 1000))
    recipe, ablations = hardcore.recipe_runs(root), hardcore.ablation_runs(root)
    text = hardcore.ablation_summary(recipe, ablations, reps=500)
    # keep (seeds 0-2, -88.3) costs the most; noise, on seed 0 only: 65.0 against the recipe's 70.0
    assert "on seeds 0-2: turning off keep (the buffer keeps mostly the episodes that went wrong) " \
           "costs the most: it moves the mean by -88.3." in text
    assert "The others move it by -5.0 (noise, seed 0)." in text


def fake_noise_ablation(root: Path, eval_means: dict[int, float]) -> None:
    for seed, mean in eval_means.items():  # its training curve climbs to its evaluation
        fake_run(root / HARDCORE_ENV_ID / "td3_hardcore-no-noise", "td3", seed, eval_mean=mean,
                 steps_per_episode=1000,
                 config=recipe_config(exploration_noise=0.3, noise_decay=0.99, total_steps=60 * 1000))


def test_an_ablation_that_raises_the_mean_is_said_to(tmp_path):
    root = fake_results(tmp_path)
    fake_noise_ablation(root, {0: 300.0})  # its 60 episodes average 95.0, the recipe's 70.0
    recipe, ablations = hardcore.recipe_runs(root), hardcore.ablation_runs(root)
    text = hardcore.ablation_summary(recipe, ablations, reps=500)
    assert "turning off keep (the buffer keeps mostly the episodes that went wrong) costs the " \
           "most" in text and "The others move it by +25.0 (noise, seed 0)." in text
    assert ("Turning off noise raises the mean instead of lowering it. For noise that rests on "
            "one seed (seed 0): an anecdote until the other seeds are in.") in text
    alone = hardcore.ablation_summary(recipe, [hardcore.ablation_of(ablations, "noise")])
    assert alone.startswith("Measured as the mean training return of the last 100 episodes by "
                            "step 60,000, turning off no ingredient has lowered the mean yet: "
                            "the ablations move it by +25.0 (noise, seed 0). Turning off noise "
                            "raises the mean")
    assert "costs the most" not in alone and "moves the mean" not in alone
    fake_run(root / HARDCORE_ENV_ID / "td3_hardcore-no-updates", "td3", 0, eval_mean=290.0,
             steps_per_episode=1000, config=recipe_config(tau=0.05, batch_size=128,
                                                           buffer_size=200_000, total_steps=60_000))
    text = hardcore.ablation_summary(recipe, hardcore.ablation_runs(root), reps=500)
    assert ("The others move it by +20.0 (updates, seed 0) and +25.0 (noise, seed 0). Turning "
            "off updates or noise raises the mean instead of lowering it. For updates that rests "
            "on one seed (seed 0): an anecdote until the other seeds are in. For noise that rests "
            "on one seed") in text


def test_an_ablation_that_raises_the_mean_on_several_seeds_gets_its_interval(tmp_path):
    root = fake_results(tmp_path)
    # its 60 episodes average 145, 155 and 165 on seeds 0-2, above the recipe's on every seed
    fake_noise_ablation(root, {0: 400.0, 1: 420.0, 2: 440.0})
    text = hardcore.ablation_summary(hardcore.recipe_runs(root), hardcore.ablation_runs(root),
                                     reps=500)
    assert ("Turning off noise raises the mean instead of lowering it. For noise (seeds 0-2), "
            "P(recipe > ablation) is 0.00 [0.00, 0.00]: its interval stays below one half, so at "
            "this budget the recipe does better without it (with 3 seeds the interval is rough). "
            "Moreover, the training return flatters the noise "
            "ablation: the evaluations below are the fairer test. Not measured yet") in text
    single = hardcore.ablation_summary(hardcore.recipe_runs(root),
                                       [hardcore.ablation_of(hardcore.ablation_runs(root), "keep")],
                                       reps=500)
    assert "P(recipe > ablation) is" not in single and "flatters" not in single


@pytest.mark.parametrize(("eval_means", "verdict"), [
    ({0: 300.0}, "With fewer steps it scores higher: on this evidence the constant noise holds "
                 "the recipe back, but that is one seed, an anecdote."),
    ({0: 300.0, 1: 290.0}, "With fewer steps, it scores higher on every seed compared: on this "
                           "evidence the constant noise holds the recipe back."),
    ({0: 240.0, 1: 200.0}, "The recipe's agents score higher on every seed compared, which their "
                           "extra steps alone could explain."),
    ({0: 260.0, 1: 200.0, 3: 400.0}, "The seeds disagree: the ablation's agent scores higher on 1 "
                                     "of 2. Over those seeds the ablation's agents average 230.0, "
                                     "the recipe's 265.0."),  # the recipe's seed 3 has no evaluation
])
def test_the_noise_reading_sets_evaluations_side_by_side(tmp_path, eval_means, verdict):
    root = fake_results(tmp_path)
    recipe = hardcore.recipe_runs(root)
    assert hardcore.noise_reading(recipe, hardcore.ablation_runs(root)) == ""  # no noise ablation
    fake_noise_ablation(root, eval_means)
    text = hardcore.noise_reading(recipe, hardcore.ablation_runs(root))
    # the recipe (its preset: 0.1, never decaying) trains for its preset's budget, each fake run
    # for 60 episodes, so the ablation's noise ends at 0.3 * 0.99 ** 59
    assert text.startswith("The training return flatters the noise ablation: by its last training "
                           "episode its exploration noise had decayed from a standard deviation of "
                           "0.3 to 0.2, while the recipe's stays at 0.1.")
    assert f"trained for {hardcore.budget_of(recipe):,} steps, the ablation's for 60,000." in text
    first = eval_means[0]
    assert f"the ablation's agent scores {first:.1f} against the recipe's 250.0 on seed 0" in text
    assert text.endswith(verdict)


def test_ablations_come_in_the_order_of_the_ingredients_one_panel_each(tmp_path):
    root = fake_results(tmp_path)
    hard = root / HARDCORE_ENV_ID
    for variant in ("hardcore-no-reshape", "hardcore-no-aardvark"):  # known, then unknown
        fake_run(hard / f"td3_{variant}", "td3", 0, eval_mean=0.0, steps_per_episode=1000,
                 config=recipe_config(fall_penalty=-100.0, total_steps=60 * 1000))
    recipe, ablations = hardcore.recipe_runs(root), hardcore.ablation_runs(root)
    assert [a.variant for a in ablations] == ["hardcore-no-reshape", "hardcore-no-keep",
                                              "hardcore-no-aardvark"]
    fig = hardcore.plot_ablations(recipe, ablations)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown) == 3 and len(fig.axes) == 4  # a 2 x 2 grid, its last panel hidden
    assert shown[0].get_title().startswith("without reshape\n(a fall costs little")
    assert shown[2].get_title() == "without aardvark"
    assert all(ax.get_xlim() == pytest.approx((0, 62_400)) for ax in shown)  # the 60,000 budget
    assert hardcore.plot_ablations(recipe, []) is None
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_an_evaluation_beyond_the_plotted_steps_is_neither_drawn_nor_named(tmp_path):
    import matplotlib.pyplot as plt

    recipe = hardcore.recipe_runs(fake_results(tmp_path))  # evaluated at step 60,000
    labels = {}
    for up_to in (None, 30_000, 60_000):
        ax = hardcore.plot_against_steps([recipe], [], up_to=up_to)
        labels[up_to] = ax.get_legend_handles_labels()[1]
        diamonds = [line for line in ax.lines if line.get_marker() == "D"]
        assert len(diamonds) == (0 if up_to == 30_000 else 3)
        if up_to:
            assert ax.get_xlim() == pytest.approx((0, up_to))
        plt.close(ax.figure)
    assert "each run, evaluated" in labels[None] and "each run, evaluated" in labels[60_000]
    assert "each run, evaluated" not in labels[30_000]


def test_the_keep_reading_counts_the_episodes_the_ingredient_can_thin_out(tmp_path):
    recipe = hardcore.recipe_runs(fake_results(tmp_path))
    # returns climb in a straight line from -110 to 250, 280 and 310 over 60 episodes of 1,000
    # steps: 1, 5 and 9 of them reach 250 (seed 3 has not got to step 60,000)
    text = hardcore.keep_reading(recipe, steps=60_000)
    assert ("Up to step 60,000, the recipe's runs (seeds 0-2) had 1, 5 and 9 such training "
            "episodes, 1.7%, 8.3% and 15.0% of the transitions they collected.") in text
    assert "probability 0.2" in text and "only in when" not in text
    early = hardcore.keep_reading(recipe, steps=30_000)  # none has reached 250 by then
    assert "the recipe's runs (seeds 0-3) had not one such training episode. So up to that " \
           "step the ablation differs from the recipe only in when a transition" in early
    assert hardcore.keep_reading(recipe, steps=10**9) == ""  # no run has got that far
    # the keep ablation's runs climb to 100, 120 and 90: their means over the 60 episodes are
    # -5, 5 and -10, the recipe's 70, 85 and 100
    ablations = hardcore.ablation_runs(tmp_path)
    text = hardcore.keep_reading(recipe, ablations, steps=60_000)
    assert text.endswith("minus the keep ablation's is +75.0 on seed 0 (1 episode to thin out), "
                         "+80.0 on seed 1 (5 episodes to thin out) and +110.0 on seed 2 (9 "
                         "episodes to thin out).")
    assert hardcore.keep_reading(recipe, ablations) == text  # at the ablation's budget
    with pytest.raises(ValueError, match="budget of 60,000 steps, not at 30,000"):
        hardcore.keep_reading(recipe, ablations, steps=30_000)


def test_a_run_is_compared_only_where_it_has_got_to(tmp_path):
    run = fake_run(tmp_path, "td3", 0, eval_mean=280.0, steps_per_episode=1000)
    (agent,) = load_agents(run.parent)
    first_half = np.linspace(-110, 280, 60)[:30]  # episodes ending by step 30,000
    assert hardcore.return_before(agent, 30_000) == pytest.approx(first_half.mean())
    assert hardcore.return_before(agent, 30_000, episodes=10) == pytest.approx(first_half[-10:].mean())
    assert np.isnan(hardcore.return_before(agent, 60_001))  # the run stops at step 60,000


@pytest.mark.parametrize("ingredient", hardcore.INGREDIENTS, ids=lambda i: i.name)
def test_each_ablation_command_turns_off_exactly_its_ingredient(ingredient):
    specs = sweep_specs(hardcore.ablation_command(ingredient))
    assert len(specs) == 3 and specs[0].key == f"{HARDCORE_ENV_ID}/td3_{ingredient.variant}/seed0"
    config = dataclasses.asdict(specs[0].config())
    changed = hardcore.changes_from_recipe(config)
    assert set(changed) == set(ingredient.fields)
    assert config["total_steps"] == hardcore.ABLATION_STEPS
    report_td3 = algorithms.get("td3").Config()
    for name, value in changed.items():
        if name == "fall_penalty":  # -100 is the environment's own fall: the default's None
            fell = training_reward(FALL_REWARD, True, specs[0].config())
            assert fell == FALL_REWARD and training_reward(0.5, False, specs[0].config()) == 0.5
        else:
            assert value == getattr(report_td3, name)


def test_the_baseline_and_recipe_commands_fill_the_folders_the_chapter_reads():
    for command, runs in ((hardcore.BASELINE_COMMAND, hardcore.baseline_runs()),
                          (hardcore.RECIPE_COMMAND, hardcore.recipe_runs())):
        argv = shlex.split(command)[2:]
        args = sweep._sweep_parser([argv[0]]).parse_args(argv[1:])
        options = {"episodes": str(args.episodes)} if args.episodes is not None else {}
        specs = sweep.build_specs([argv[0]], sweep.parse_seeds(args.seeds), options,
                                  args.variant or args.preset, 100, preset=args.preset)
        assert {s.key.rsplit("/", 1)[0] for s in specs} == {
            runs.folder.relative_to(runs.folder.parents[1]).as_posix()}
    assert specs[0].config().total_steps == 2_000_000 and len(specs) == 3
    baseline = sweep.build_specs(["sac"], [0], {"episodes": str(REPORT_HARDCORE_STOPPED_AT)},
                                 "report-hardcore", 100, preset="report-hardcore")[0].config()
    assert baseline.episodes == REPORT_HARDCORE_STOPPED_AT and baseline.actor_lr == 3e-5


def test_the_texts_name_what_the_presets_change():
    text = hardcore.preset_changes("sac", "report-hardcore")
    assert "`actor_lr` from 0.0003 to 3e-05" in text
    assert "`target_entropy` from -4 to -3" in text  # SAC's None is minus the 4 joints
    assert "`buffer_size` from 200,000 to 1,000,000" in text and "env_id" not in text
    table = hardcore.ingredients_table()
    assert table.loc[hardcore.INGREDIENTS[1].what, "recipe"] == "keep_successes = 0.2"
    assert table.loc[hardcore.INGREDIENTS[1].what, "report's TD3"] == "keep_successes = 1"


def test_a_note_appears_when_the_agent_file_did_not_train_the_runs(tmp_path):
    folder = tmp_path / HARDCORE_ENV_ID / "td3_hardcore"
    fake_run(folder, "td3", 0, eval_mean=1.0, config=recipe_config())
    assert hardcore.code_note(hardcore.recipe_runs(tmp_path)) == ""
    fake_run(folder, "td3", 1, eval_mean=1.0, config=recipe_config(), code="0" * 64)
    assert "is not the code that trained these runs" in hardcore.code_note(hardcore.recipe_runs(tmp_path))
    other = tmp_path / "other"
    fake_run(other / HARDCORE_ENV_ID / "td3_hardcore", "td3", 0, eval_mean=1.0, code=None)
    assert "is not recorded" in hardcore.code_note(hardcore.recipe_runs(other))


@pytest.mark.slow
def test_the_chapter_runs_on_fake_results(tmp_path):
    """The chapter with every kind of run committed (nbval covers the state without runs)."""
    import nbformat
    from nbclient import NotebookClient
    from papermill.parameterize import parameterize_notebook
    from prepare_chapters import prepare

    # the chapter with its fast parameters (as nbval runs it), pointed at the fake results; a
    # second injection replaces the first, so it carries the fast parameters too
    fast = json.loads((ROOT / "tests" / "chapter_parameters" / "09_hardcore.json").read_text())
    notebook = nbformat.read(prepare(ROOT / "chapters" / "09_hardcore.md", tmp_path), as_version=4)
    results = fake_results(tmp_path / "results")
    fake_reported(results, {0: 300.0, 1: 320.0, 2: None})  # shown, though the rule has not chosen it
    notebook = parameterize_notebook(notebook, {**fast, "results_root": str(results)})
    NotebookClient(notebook, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT)}}).execute()
    outputs = json.dumps([cell.get("outputs", []) for cell in notebook.cells], ensure_ascii=False)
    assert "Traceback" not in outputs
    assert "280.0 ± 30.0" in outputs  # the recipe's row, in its sentence and in the closing note
    assert "turning off keep (" in outputs
    assert "no run committed yet" not in outputs
    assert "interim numbers, not a verdict" in outputs and "tune-hardcore-lean" in outputs
    assert "not adopted" in outputs and "The lean recipe's row, on the same seeds" in outputs


def test_the_updates_reading_names_the_settings_and_sets_evaluations_side_by_side(tmp_path):
    root = fake_results(tmp_path)
    recipe = hardcore.recipe_runs(root)
    assert hardcore.updates_reading(recipe, hardcore.ablation_runs(root)) == ""  # none committed
    for seed, mean in ((0, 300.0), (1, 260.0)):  # against the recipe's 250.0 and 280.0
        fake_run(root / HARDCORE_ENV_ID / "td3_hardcore-no-updates", "td3", seed, eval_mean=mean,
                 steps_per_episode=1000, config=recipe_config(
                     tau=0.05, batch_size=128, buffer_size=200_000, total_steps=60_000))
    text = hardcore.updates_reading(recipe, hardcore.ablation_runs(root))
    ours = recipe_config()
    # in the order of the Config, as the ablation table lists them
    assert text.startswith(f"The updates ablation trains with batch_size = 128 instead of "
                           f"{ours['batch_size']}, tau = 0.05 instead of {ours['tau']:g} and "
                           f"buffer_size = 200,000 instead of {ours['buffer_size']:,}.")
    assert ("the ablation's agent scores 300.0 against the recipe's 250.0 on seed 0 and 260.0 "
            "against the recipe's 280.0 on seed 1.") in text
    assert text.endswith("Over those seeds the ablation's agents average 280.0, the recipe's 265.0.")
    reason = hardcore.candidate_reason(recipe, hardcore.ablation_runs(root))
    assert "on seeds 0-1 its agents, trained for 60,000 steps, evaluate at 280.0 against 265.0" in reason


# --- a change the ablations suggest, tried on tuning seeds ----------------------------------


def test_the_tuning_commands_train_the_recipe_and_the_candidate_on_tuning_seeds():
    lean = hardcore.CANDIDATES[0]
    keys, config = sweep_config(hardcore.tuning_command())
    assert keys == [f"{HARDCORE_ENV_ID}/td3_tune-hardcore/seed{s}" for s in (100, 101, 102)]
    assert hardcore.changes_from_recipe(config) == {}
    assert config["total_steps"] == hardcore.TUNING_STEPS
    keys, config = sweep_config(hardcore.tuning_command(lean))
    assert keys[0] == f"{HARDCORE_ENV_ID}/td3_tune-hardcore-lean/seed100" and len(keys) == 3
    changed = hardcore.changes_from_recipe(config)
    assert set(changed) == set(lean.ingredient.fields) and config["total_steps"] == hardcore.TUNING_STEPS
    assert changed["tau"] == algorithms.get("td3").Config().tau  # the report's, as its ablation
    keys, config = sweep_config(hardcore.reporting_command(lean))
    assert keys == [f"{HARDCORE_ENV_ID}/td3_hardcore-lean/seed{s}" for s in (0, 1, 2)]
    assert set(hardcore.changes_from_recipe(config)) == set(lean.ingredient.fields)
    assert config["total_steps"] == hardcore.recipe_values()["total_steps"]


def fake_tuning(root: Path, recipe: dict[int, float], lean: dict[int, float],
                lean_training: float = 0.0) -> None:
    """Tuning runs of 1.2M steps evaluating at the given means; the lean runs' training curve
    ends `lean_training` above their evaluation, the recipe's at it."""
    hard = root / HARDCORE_ENV_ID
    for seed, mean in recipe.items():
        fake_run(hard / "td3_tune-hardcore", "td3", seed, eval_mean=mean, steps_per_episode=20_000,
                 config=recipe_config(total_steps=hardcore.TUNING_STEPS))
    for seed, mean in lean.items():
        run = fake_run(hard / "td3_tune-hardcore-lean", "td3", seed, eval_mean=mean,
                       steps_per_episode=20_000, config=recipe_config(
                           total_steps=hardcore.TUNING_STEPS, tau=0.05, batch_size=128,
                           buffer_size=200_000))
        metrics = pd.read_csv(run / rundir.METRICS)
        metrics["return"] += lean_training
        metrics.to_csv(run / rundir.METRICS, index=False)


def test_the_tuning_rule_waits_for_every_seed_then_names_the_next_command(tmp_path):
    text = hardcore.tuning_summary(*hardcore.tuning_runs(tmp_path), reps=200)
    assert text.count("minirl sweep") == 2 and "train what is missing" in text
    fake_tuning(tmp_path, {100: 100.0, 101: 120.0, 102: 80.0}, {100: 150.0, 101: 160.0})
    reference, candidates = hardcore.tuning_runs(tmp_path)
    text = hardcore.tuning_summary(reference, candidates, reps=200)
    assert "On seeds 100-101" in text and "interim numbers, not a verdict" in text
    assert text.endswith("core-hours so far.")
    assert "155.0 and the recipe's at 110.0" in text
    assert hardcore.tuning_command(hardcore.CANDIDATES[0]) in text
    assert hardcore.tuning_command() not in text  # the recipe's seeds are all done
    fake_tuning(tmp_path, {}, {102: 170.0})
    reference, candidates = hardcore.tuning_runs(tmp_path)
    verdict = hardcore.tuning_verdict(reference, candidates[0])
    assert verdict.complete and verdict.wins
    text = hardcore.tuning_summary(reference, candidates, reps=200)
    assert hardcore.reporting_command(hardcore.CANDIDATES[0]) in text and "waits" not in text
    assert "P(lean > recipe) by evaluation is 1.00" in text
    assert text.endswith(f"The tuning runs took {6 * 1.0:.1f} core-hours.")  # 6 runs of an hour
    table = hardcore.tuning_table(reference, candidates)
    assert list(table.index) == ["tune-hardcore", "tune-hardcore-lean"]
    assert table.loc["tune-hardcore", "changes against the recipe"] == "none"
    assert "tau = 0.05" in table.loc["tune-hardcore-lean", "changes against the recipe"]


def test_the_candidate_must_win_on_both_measures(tmp_path):
    """Higher evaluations with a lower training return keep the recipe as it is."""
    fake_tuning(tmp_path, {100: 100.0, 101: 120.0, 102: 80.0},
                {100: 150.0, 101: 160.0, 102: 170.0}, lean_training=-200.0)
    reference, candidates = hardcore.tuning_runs(tmp_path)
    verdict = hardcore.tuning_verdict(reference, candidates[0])
    assert verdict.complete and not verdict.wins
    assert verdict.candidate_eval.mean() > verdict.recipe_eval.mean()
    text = hardcore.tuning_summary(reference, candidates, reps=200)
    assert "the recipe stays as it is: the lean recipe's training return is not higher" in text
    assert "minirl sweep" not in text


def test_the_recipe_on_two_sets_of_seeds_says_what_seeds_alone_do(tmp_path):
    hard = tmp_path / HARDCORE_ENV_ID
    for seed, mean in enumerate((40.0, 60.0, 80.0)):  # 1.2M steps of 2M, past TUNING_STEPS
        fake_run(hard / "td3_hardcore", "td3", seed, eval_mean=mean, config=recipe_config(),
                 steps_per_episode=20_000)
    recipe = hardcore.recipe_runs(tmp_path)
    fake_tuning(tmp_path, {100: 100.0, 101: 120.0}, {})
    reference, _ = hardcore.tuning_runs(tmp_path)
    assert hardcore.seed_spread(recipe, reference) == ""  # a tuning seed is missing
    fake_tuning(tmp_path, {102: 140.0}, {})
    reference, _ = hardcore.tuning_runs(tmp_path)
    # the training curves end at the evaluation, so the last 100 episodes before 1M steps
    # (episodes 1-50 of a curve rising from -110) lie well below it
    want = np.mean([hardcore.return_before(a, hardcore.TUNING_STEPS) for a in reference.evaluated])
    text = hardcore.seed_spread(recipe, reference)
    assert f"is {want:.1f} on seeds 100-102" in text and "on seeds 0-2" in text
    assert "evaluate at 120.0 after 1,000,000 steps" in text and "at 60.0 after 2,000,000" in text  # the budget
    gap = want - np.mean([hardcore.return_before(a, hardcore.TUNING_STEPS) for a in recipe.evaluated])
    assert f"A gap of {gap:.1f} between two sets of 3 seeds" in text
    short = hardcore.recipe_runs(fake_results(tmp_path / "short"))  # 60,000 steps: not that far
    assert hardcore.seed_spread(short, reference) == ""


def fake_reported(root: Path, means: dict[int, float | None]) -> None:
    """The lean recipe's runs on the reporting seeds, 6,000 steps of 1,000 each and 4 hours; a
    mean of None is a run still training."""
    for seed, mean in means.items():
        fake_run(root / HARDCORE_ENV_ID / "td3_hardcore-lean", "td3", seed, eval_mean=mean,
                 steps_per_episode=1000, hours=4.0, finished=mean is not None,
                 config=recipe_config(tau=0.05, batch_size=128, buffer_size=200_000))


def test_a_chosen_candidate_is_reported_beside_the_recipe_on_its_seeds(tmp_path):
    lean = hardcore.CANDIDATES[0]
    root = fake_results(tmp_path)  # the lean recipe's tuning runs are half done
    recipe = hardcore.recipe_runs(root)

    def read():
        reported, tuning = hardcore.reported_runs(root), hardcore.tuning_runs(root)
        return (hardcore.reported_summary(recipe, reported, *tuning, reps=200),
                hardcore.closing_note(recipe, reported, hardcore.hardcore_groups(root), reps=200))

    text, note = read()
    assert text == ""  # no run on the reporting seeds: nothing to say
    assert note.startswith("Its row: 3 agents (seeds 0-2), 280.0 ± 30.0 between agents, IQM")
    assert "lean recipe's row" not in note
    # baseline 5 h, recipe 3 x 6 h + 2 h still training, keep ablation 3 x 3 h, tuning 4 x 1 h
    assert note.endswith("from the baseline to the tuning runs, took 38.0 core-hours.")

    fake_reported(root, {0: 300.0, 1: 320.0, 2: None})  # before the rule has chosen it
    text, note = read()
    assert text.startswith("Runs of the lean recipe on the reporting seeds are committed, but its "
                           "tuning runs have not won by the rule: they are shown here, not adopted.")
    assert "2 agents (seeds 0-1) of the lean recipe are evaluated: 310.0 ± 14.1 between agents" in text
    assert f"1 run is still training (seed 2, 60,000 steps so far); `{hardcore.reporting_command(lean)}`" in text
    assert ("its agents evaluate at 300.0 against 250.0 on seed 0 and 320.0 against 280.0 on seed "
            "1: 310.0 on average against 265.0.") in text
    assert "P(lean > recipe) by evaluation is 1.00" in text
    assert "The lean recipe's runs took 12.0 core-hours in all." in text
    assert "The lean recipe's row, on the same seeds: 2 agents (seeds 0-1), 310.0 ± 14.1" in note
    assert note.endswith("took 50.0 core-hours.")

    fake_tuning(root, {}, {101: 160.0, 102: 170.0})  # now the rule chooses it
    text, _ = read()
    assert "not adopted" not in text and text.startswith("2 agents (seeds 0-1) of the lean recipe")
