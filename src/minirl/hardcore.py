"""What the Hardcore chapter shows: the course's obstacles, the standard agents on it, the
report's baseline and our recipe, each read from committed runs when the page is built.

The chapter (chapters/09_hardcore.md) keeps its reasoning in front of the reader and its
bookkeeping here: which folders hold which runs, the tables over agents, the sentences that say
what has been measured and, where nothing has been, the command that measures it.

Three groups of runs live under results/BipedalWalkerHardcore-v3/:

- sac_report-hardcore/seed<N>/  the report's SAC (its Table 4, `sac.PRESETS["report-hardcore"]`),
  trained as far as the report trained it;
- td3_hardcore/seed<N>/         our recipe (`td3.PRESETS["hardcore"]`);
- td3_hardcore-no-<ingredient>/ the recipe with one ingredient turned off (an ablation);
- td3_tune-hardcore[-<change>]/  the recipe, and the recipe with a change, on tuning seeds (100+).

The standard walker's committed agents (results/BipedalWalker-v3/<algo>/seed<N>/) are evaluated on
Hardcore by `make hardcore-transfer`, into eval-BipedalWalkerHardcore-v3.json beside eval.json.
"""

import json
import math
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd

from minirl import rundir, stats
from minirl.envs import FALL_REWARD, SOLVED_RETURN
from minirl.report import (
    ALGORITHM_NAMES,
    HARDCORE_ENV_ID,
    REPORT_HARDCORE_SAC,
    REPORT_HARDCORE_STOPPED_AT,
    TUNING_PREFIX,
    TUNING_SEEDS_FROM,
    AlgorithmRuns,
    join_names,
    load_agents,
    moving_average,
    run_folder,
    seeds_label,
)

SOLVED = SOLVED_RETURN[HARDCORE_ENV_ID]
TRANSFER_ALGORITHMS = ("random", "ddpg", "td3", "sac", "ppo")  # the report's agents, Table 1's rows
TRANSFER_COMMAND = "make hardcore-transfer"
BASELINE = ("sac", "report-hardcore")  # (algorithm, preset): the report's Table 4
RECIPE = ("td3", "hardcore")  # (algorithm, preset): our recipe, after TD3-FORK
RECIPE_SEEDS = range(3)  # the issue asks for at least three seeds of the recipe
RECIPE_SEEDS_OPTION = f"{RECIPE_SEEDS[0]}-{RECIPE_SEEDS[-1]}"  # as `--seeds` takes them
ABLATION_PREFIX = "hardcore-no-"  # variant hardcore-no-<ingredient>: the recipe without it
# An ablation trains half the recipe's budget: four ingredients on the recipe's three seeds at
# the full 2M steps would take days of this project's two cores (`full_ablation_cost`). Each
# ablation is set against the same seeds of the recipe at the same step, on their training curves.
ABLATION_STEPS = 1_000_000
ABLATION_WINDOW = 100  # training episodes before that step whose mean return compares the runs
BASELINE_COMMAND = (f"minirl sweep {BASELINE[0]} --preset {BASELINE[1]} --seeds 0 "
                    f"--episodes {REPORT_HARDCORE_STOPPED_AT}")
RECIPE_COMMAND = f"minirl sweep {RECIPE[0]} --preset {RECIPE[1]} --seeds {RECIPE_SEEDS_OPTION}"


@dataclass(frozen=True)
class PublishedResult:
    """A result on BipedalWalkerHardcore-v3 published elsewhere: one agent, evaluated
    deterministically; `std` is over its evaluation episodes, not over agents."""

    algorithm: str
    mean: float
    std: float
    steps: int  # environment steps of training
    episodes: int  # evaluation episodes behind mean and std


# RL Baselines3 Zoo (Raffin 2020), benchmark.md, "Performance of trained agents": one trained
# agent per row ("not a quantitative benchmark as it corresponds to only one run").
ZOO_HARDCORE = {
    "tqc": PublishedResult("TQC", 235.226, 110.569, 2_000_000, 131),
    "sac": PublishedResult("SAC", 4.423, 103.910, 10_000_000, 88),
    "td3": PublishedResult("TD3", -98.116, 16.087, 10_000_000, 75),
}
ZOO_TARGET = ZOO_HARDCORE["tqc"]  # the target for our recipe's mean over agents


# ---------------------------------------------------------------------------------------------
# The course
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Obstacle:
    """One obstacle of a Hardcore course: its kind and where it lies along the course (metres)."""

    kind: str  # "stump", "pit" or "stairs"
    start: float
    end: float


def course_obstacles(env) -> list[Obstacle]:
    """The obstacles of the course that `env` (a BipedalWalker) was last reset to, in order.

    The ground is a chain of edges; each obstacle adds static polygons, which is what is read
    here. Their shapes tell them apart (in units of the terrain's step): a stump is a square
    block (1 or 2 steps), a pit is bounded by two walls 1 step wide and 4 deep, and a staircase
    is a row of steps 4 wide and 1 high, each starting where the one before it ends.
    """
    from gymnasium.envs.box2d.bipedal_walker import TERRAIN_STEP

    pieces = []
    for body in env.unwrapped.terrain:
        vertices = np.asarray(body.fixtures[0].shape.vertices)
        if len(vertices) != 4:  # an edge of the ground
            continue
        width, height = np.ptp(vertices[:, 0]), np.ptp(vertices[:, 1])
        kind = "pit" if height > 1.5 * width else "stairs" if width > 1.5 * height else "stump"
        pieces.append((float(vertices[:, 0].min()), float(vertices[:, 0].max()), kind))
    obstacles, open_pit = [], None
    for start, end, kind in sorted(pieces):
        if kind == "pit":  # the first wall opens a pit, the second closes it
            if open_pit is None:
                open_pit = start
            else:
                obstacles.append(Obstacle("pit", open_pit, end))
                open_pit = None
        elif (kind == "stairs" and obstacles and obstacles[-1].kind == "stairs"
              and abs(obstacles[-1].end - start) < TERRAIN_STEP / 10):
            obstacles[-1] = Obstacle("stairs", obstacles[-1].start, end)
        else:
            obstacles.append(Obstacle(kind, start, end))
    return obstacles


def hull_x(env) -> float:
    """The walker's position along the course (metres)."""
    return float(env.unwrapped.hull.position[0])


def obstacle_census(env_id: str, seeds) -> pd.DataFrame:
    """One row per course (reset seed): how many obstacles of each kind it holds, how far apart
    they start on average, and how far the first one lies ahead of the walker's start."""
    from minirl.envs import make_env

    env = make_env(env_id)
    rows = []
    for seed in seeds:
        env.reset(seed=int(seed))
        obstacles = course_obstacles(env)
        kinds = [o.kind for o in obstacles]
        rows.append({"seed": int(seed), "stumps": kinds.count("stump"), "pits": kinds.count("pit"),
                     "staircases": kinds.count("stairs"), "obstacles": len(obstacles),
                     "mean spacing (m)": (np.diff([o.start for o in obstacles]).mean()
                                          if len(obstacles) > 1 else np.nan),
                     "first obstacle ahead (m)": (obstacles[0].start - hull_x(env)
                                                  if obstacles else np.nan)})
    env.close()
    return pd.DataFrame(rows).set_index("seed")


@dataclass
class Walk:
    """One episode of a policy, with frames of its start: how it ended and how far it got."""

    frames: list
    captions: list
    episode_return: float
    length: int
    outcome: str  # "fell", "reached the far end" or "ran out of time"
    distance: float  # metres from the starting position at the end
    obstacles: list  # the course's obstacles
    start: float

    @property
    def passed(self) -> list[Obstacle]:
        return [o for o in self.obstacles if o.end <= self.start + self.distance]

    @property
    def stopped_at(self) -> Obstacle | None:
        """The first obstacle the walker did not get past (None: it passed them all)."""
        ahead = [o for o in self.obstacles if o.end > self.start + self.distance]
        return ahead[0] if ahead else None


def walk(policy, env_id: str, reset_seed: int, frame_steps: int, every: int = 2) -> Walk:
    """Play one whole episode of `policy` from `reset(seed=reset_seed)`, keeping a frame every
    `every` steps of the first `frame_steps` steps (a stochastic policy draws from torch's
    global generator, seeded here)."""
    import torch

    from minirl.envs import make_env

    env = make_env(env_id, render_mode="rgb_array")
    torch.manual_seed(reset_seed)
    obs, _ = env.reset(seed=reset_seed)
    start, obstacles = hull_x(env), course_obstacles(env)
    frames, captions, total, length = [], [], 0.0, 0
    while True:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total, length = total + float(reward), length + 1
        if length <= frame_steps and (length - 1) % every == 0:
            frames.append(env.render())
            captions.append(f"step {length}, return so far {total:.1f}")
        if terminated or truncated:
            break
    outcome = ("ran out of time" if truncated and not terminated else
               "fell" if reward == FALL_REWARD else "reached the far end")
    walked = Walk(frames, captions, total, length, outcome, hull_x(env) - start, obstacles, start)
    env.close()
    return walked


def best_standard_walker(root: str | Path = "results") -> tuple[str, Path] | None:
    """(algorithm, run folder) of the committed seed-0 standard-walker agent with the best
    deterministic evaluation on BipedalWalker-v3, or None when none is committed."""
    best = None
    for algo in TRANSFER_ALGORITHMS:
        if algo == "random":
            continue
        runs = AlgorithmRuns(algo, root=root)
        for agent in runs.evaluated:
            if agent.seed == 0 and (best is None or agent.eval_mean > best[2]):
                best = (algo, agent.path, agent.eval_mean)
    return None if best is None else best[:2]


# ---------------------------------------------------------------------------------------------
# The standard agents on Hardcore
# ---------------------------------------------------------------------------------------------


def transfer_eval(agent_path: Path) -> dict | None:
    """The agent's evaluation on Hardcore (eval-BipedalWalkerHardcore-v3.json), or None."""
    file = Path(agent_path) / rundir.eval_file(HARDCORE_ENV_ID)
    return json.loads(file.read_text()) if file.exists() else None


def _mean_std(values) -> str:
    values = np.asarray(values, dtype=float)
    if len(values) == 1:
        return f"{values[0]:.1f} (one agent)"
    return f"{values.mean():.1f} ± {values.std(ddof=1):.1f}"


def _evaluations(means) -> str:
    """Mean ± std of agents' evaluations, or the one agent's, whose seed the caller names."""
    return f"{means[0]:.1f}" if len(means) == 1 else _mean_std(means)


def _iqm_text(returns: np.ndarray, reps: int, seed: int) -> tuple[str, tuple[float, float, float]]:
    """IQM of every episode of every agent ([agents, episodes]) and its 95% interval over agents."""
    iqm, low, high = stats.iqm_interval(returns, reps=reps, seed=seed)
    if len(returns) == 1:
        return f"{iqm:.1f} (one agent: no interval)", (iqm, np.nan, np.nan)
    return f"{iqm:.1f} [{low:.1f}, {high:.1f}]", (iqm, low, high)


def transfer_table(root: str | Path = "results", reps: int = stats.INTERVAL_REPS,
                   seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Each algorithm's committed standard-walker agents evaluated on Hardcore, beside the same
    agents on the walker they trained on. Returns (the table as shown, the numbers behind it)."""
    shown, numbers = {}, {}
    for algo in TRANSFER_ALGORITHMS:
        agents = load_agents(run_folder(algo, root=root))
        pairs = [(a, e) for a in agents if (e := transfer_eval(a.path)) is not None]
        name = ALGORITHM_NAMES[algo]
        row = {"committed": len(agents), "on Hardcore": len(pairs), "mean": np.nan, "std": np.nan,
               "iqm": np.nan, "iqm low": np.nan, "iqm high": np.nan, "solved share": np.nan,
               "standard mean": np.nan, "best": np.nan}
        if not pairs:
            shown[name] = {"agents": f"0 of {len(agents)}", "BipedalWalker-v3": "–",
                           "Hardcore: mean ± std between agents": "not evaluated yet",
                           "Hardcore: IQM [95% CI]": "–", f"Hardcore episodes ≥ {SOLVED:g}": "–"}
            numbers[name] = row
            continue
        hard = np.array([e["mean"] for _, e in pairs])
        returns = np.array([e["returns"] for _, e in pairs], dtype=float)
        standard = [a.eval_mean for a, _ in pairs if a.evaluation is not None]
        iqm_shown, (iqm, low, high) = _iqm_text(returns, reps, seed)
        row.update({"mean": hard.mean(), "std": hard.std(ddof=1) if len(hard) > 1 else np.nan,
                    "iqm": iqm, "iqm low": low, "iqm high": high,
                    "solved share": float((returns >= SOLVED).mean()),
                    "standard mean": np.mean(standard) if standard else np.nan, "best": hard.max()})
        numbers[name] = row
        shown[name] = {"agents": f"{len(pairs)} of {len(agents)}",
                       "BipedalWalker-v3": _mean_std(standard) if standard else "–",
                       "Hardcore: mean ± std between agents": _mean_std(hard),
                       "Hardcore: IQM [95% CI]": iqm_shown,
                       f"Hardcore episodes ≥ {SOLVED:g}": f"{100 * row['solved share']:.0f}%"}
    return (pd.DataFrame(shown).T.rename_axis("algorithm"),
            pd.DataFrame(numbers).T.rename_axis("algorithm"))


def transfer_summary(numbers: pd.DataFrame) -> str:
    """What the transfer table shows, or which command fills it."""
    learners = numbers.drop(index="Random", errors="ignore")
    measured = learners[learners["on Hardcore"] > 0]
    missing = [name for name, row in numbers.iterrows() if row["on Hardcore"] < row["committed"]]
    if measured.empty:
        return ("No standard-walker agent has been evaluated on Hardcore yet; "
                f"`{TRANSFER_COMMAND}` evaluates every committed agent deterministically on "
                "the Hardcore course.")
    best = measured["mean"].astype(float).idxmax()
    text = [f"On Hardcore the best of these algorithms is {best}, whose agents average "
            f"{measured.loc[best, 'mean']:.1f}, against {measured.loc[best, 'standard mean']:.1f} "
            "for the same agents on the course they trained on."]
    drops = (measured["standard mean"] - measured["mean"]).astype(float)
    text.append(f"Every algorithm loses between {drops.min():.0f} and {drops.max():.0f} points on "
                "the way from one course to the other." if len(drops) > 1 else
                f"It loses {drops.iloc[0]:.0f} points on the way from one course to the other.")
    solved = measured["solved share"].astype(float)
    text.append(f"{100 * solved.max():.0f}% of {solved.idxmax()}'s Hardcore episodes reach "
                f"{SOLVED:g}, the most of any algorithm." if solved.max() > 0 else
                f"Not one of their Hardcore episodes reaches {SOLVED:g}.")
    if "Random" in numbers.index and numbers.loc["Random", "on Hardcore"] > 0:
        text.append(f"The random walker scores {numbers.loc['Random', 'mean']:.1f} there.")
    if missing:
        text.append(f"Some committed agents of {join_names(missing)} are not evaluated on "
                    f"Hardcore yet; `{TRANSFER_COMMAND}` adds them.")
    return " ".join(text)


# ---------------------------------------------------------------------------------------------
# Runs trained on Hardcore: the report's baseline, the recipe, its ablations
# ---------------------------------------------------------------------------------------------


def hardcore_runs(algo: str, variant: str, root: str | Path = "results") -> AlgorithmRuns:
    return AlgorithmRuns(algo, variant, env_id=HARDCORE_ENV_ID, root=root)


def baseline_runs(root: str | Path = "results") -> AlgorithmRuns:
    return hardcore_runs(*BASELINE, root=root)


def recipe_runs(root: str | Path = "results") -> AlgorithmRuns:
    return hardcore_runs(*RECIPE, root=root)


def ablation_runs(root: str | Path = "results") -> list[AlgorithmRuns]:
    """Every committed ablation of the recipe (variants hardcore-no-*), in the order of
    INGREDIENTS, then any other by name."""
    order = [i.variant for i in INGREDIENTS]
    groups = [g for g in hardcore_groups(root)
              if g.algo == RECIPE[0] and g.variant.startswith(ABLATION_PREFIX) and g.agents]
    return sorted(groups, key=lambda g: (order.index(g.variant) if g.variant in order
                                         else len(order), g.variant))


def hardcore_groups(root: str | Path = "results") -> list[AlgorithmRuns]:
    """Every group of runs trained on Hardcore (baseline, recipe, ablations, tuning runs, any
    other), by folder name."""
    parent = run_folder(RECIPE[0], env_id=HARDCORE_ENV_ID, root=root).parent
    folders = sorted(f.name for f in parent.iterdir() if f.is_dir()) if parent.is_dir() else []
    return [hardcore_runs(*name.split("_", 1), root=root) for name in folders if "_" in name]


def wall_hours(agent) -> float:
    """Wall-clock hours the run trained (resumed runs count every stretch, not the pauses)."""
    return float(agent.metrics["wall_seconds"].iloc[-1]) / 3600


def core_hours(runs: AlgorithmRuns) -> float:
    """Core-hours behind every run of the group, finished or not: wall time times torch threads
    (one run per core, one thread each, is how the sweep trains)."""
    return sum(wall_hours(a) * int(a.config.get("torch_threads", 1)) for a in runs.agents)


def runs_table(groups: list[AlgorithmRuns]) -> pd.DataFrame:
    """One row per run: evaluation, experience, time and the commit that trained it."""
    rows = []
    for runs in groups:
        for a in runs.agents:
            last = a.metrics.iloc[-1]
            rows.append({
                "run": runs.name, "seed": a.seed,
                "eval mean": a.eval_mean if a.finished else None,
                "eval std (episodes)": a.evaluation["std"] if a.finished and a.evaluation else None,
                f"episodes ≥ {SOLVED:g}": (f"{100 * float((a.eval_returns >= SOLVED).mean()):.0f}%"
                                           if a.finished and a.evaluation else "–"),
                "training episodes": int(last["episode"]), "env steps": int(last["env_steps"]),
                "wall hours": wall_hours(a),
                "commit": (a.provenance.get("git_commit") or "")[:7],
                "note": "" if a.finished and a.evaluation else
                        ("still training" if not a.finished else "not evaluated"),
            })
    return pd.DataFrame(rows).set_index(["run", "seed"]) if rows else pd.DataFrame()


RUNS_TABLE_FORMATS = {"eval mean": "{:.1f}", "eval std (episodes)": "{:.1f}",
                      "env steps": "{:,.0f}", "wall hours": "{:.1f}"}


def group_numbers(runs: AlgorithmRuns, reps: int = stats.INTERVAL_REPS, seed: int = 0) -> dict:
    """The statistics of one group's evaluated agents, as numbers (NaN where there are none)."""
    row = {"agents": len(runs.evaluated), "mean": np.nan, "std": np.nan, "iqm": np.nan,
           "iqm low": np.nan, "iqm high": np.nan, "env steps": np.nan,
           "core-hours": core_hours(runs)}
    if runs.evaluated:
        means = runs.eval_means
        iqm, low, high = stats.iqm_interval(runs.episode_returns(), reps=reps, seed=seed)
        several = len(means) > 1  # one agent has no spread between agents and no interval
        row.update({"mean": means.mean(), "std": means.std(ddof=1) if several else np.nan,
                    "iqm": iqm, "iqm low": low if several else np.nan,
                    "iqm high": high if several else np.nan,
                    "env steps": np.mean([a.metrics["env_steps"].iloc[-1] for a in runs.evaluated])})
    return row


def summary_table(groups: list[AlgorithmRuns], reps: int = stats.INTERVAL_REPS, seed: int = 0,
                  published: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One row per group over its evaluated agents (mean ± std between agents, IQM with its 95%
    interval, steps and core-hours), then, with `published`, the report's and the zoo's rows.
    Returns (the table as shown, the numbers behind our rows)."""
    shown, numbers = {}, {}
    for runs in groups:
        row = group_numbers(runs, reps, seed)
        numbers[runs.name] = row
        if not runs.evaluated:
            shown[runs.name] = {"agents": "0", "mean ± std between agents": "no run committed yet",
                                "IQM [95% CI]": "–", "env steps per agent": "–",
                                "core-hours": f"{row['core-hours']:.1f}" if runs.agents else "–"}
            continue
        returns = runs.episode_returns()
        shown[runs.name] = {"agents": f"{row['agents']} ({seeds_label(a.seed for a in runs.evaluated)})",
                            "mean ± std between agents": _mean_std(runs.eval_means),
                            "IQM [95% CI]": _iqm_text(returns, reps, seed)[0],
                            "env steps per agent": f"{row['env steps']:,.0f}",
                            "core-hours": f"{row['core-hours']:.1f}"}
    if published:
        shown["the report's SAC (its Section 6)"] = {
            "agents": "1", "mean ± std between agents": f"{REPORT_HARDCORE_SAC} (one agent)",
            "IQM [95% CI]": "–", "env steps per agent": f"{REPORT_HARDCORE_STOPPED_AT} episodes",
            "core-hours": "–"}
        for result in ZOO_HARDCORE.values():
            shown[f"the zoo's {result.algorithm}"] = {
                "agents": "1", "mean ± std between agents":
                    f"{result.mean:.1f} (one agent; ± {result.std:.1f} over its episodes)",
                "IQM [95% CI]": "–", "env steps per agent": f"{result.steps:,}", "core-hours": "–"}
    return pd.DataFrame(shown).T.rename_axis("agents of"), pd.DataFrame(numbers).T


def plot_against_steps(groups: list[AlgorithmRuns], levels: list[tuple[float, str, str]],
                       window: int = 50, ax=None, title: str | None = None,
                       mark_episode: int | None = None, up_to: int | None = None):
    """Every run's training return against environment steps: raw (faint) and its `window`-episode
    moving average, one colour per group; each finished run's evaluation as a diamond at its last
    step; `levels` are horizontal lines (value, label, line style). With `mark_episode`, a dot
    where each run's episode of that number ended. With `up_to`, the x axis ends at that step,
    and an evaluation beyond it is neither drawn nor named in the legend. Returns the axes, or
    None without runs."""
    import matplotlib.pyplot as plt
    import seaborn as sns

    groups = [g for g in groups if g.agents]
    if not groups:
        return None
    if ax is None:
        _, ax = plt.subplots(figsize=(11, 4.4))
    palette, eval_labelled, mark_labelled = sns.color_palette("tab10"), False, False
    for colour, runs in zip(palette, groups, strict=False):
        for k, a in enumerate(runs.agents):
            m = a.metrics
            label = f"{runs.name}, {runs.describe_agents() if runs.evaluated else 'training'}"
            ax.plot(m["env_steps"], m["return"], color=colour, alpha=0.12, linewidth=0.5)
            ax.plot(m["env_steps"], moving_average(m["return"], window), color=colour,
                    linewidth=1.6, label=f"{label} (MA {window}, each run)" if k == 0 else None)
            shown = up_to is None or m["env_steps"].iloc[-1] <= up_to
            if a.finished and a.evaluation is not None and shown:
                ax.plot(m["env_steps"].iloc[-1], a.eval_mean, "D", color=colour,
                        markeredgecolor="black", markersize=6,
                        label=None if eval_labelled else "each run, evaluated")
                eval_labelled = True
            if mark_episode is not None and len(m) >= mark_episode:
                row = m.iloc[mark_episode - 1]
                ax.plot(row["env_steps"], moving_average(m["return"], window)[mark_episode - 1],
                        "o", color="black", markersize=5,
                        label=None if mark_labelled else f"episode {mark_episode} of each run")
                mark_labelled = True
    for value, label, style in levels:
        ax.axhline(value, color="grey", linestyle=style, linewidth=1, label=label)
    from matplotlib.ticker import FuncFormatter

    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1e6:g}M" if x else "0"))
    if up_to is not None:
        ax.set_xlim(0, up_to)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    if title:
        ax.set_title(title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8)  # beside the curves
    ax.figure.tight_layout()
    return ax


def time_limit(env_id: str) -> int:
    """The environment's own time limit in steps, as Gymnasium registers it."""
    return gym.spec(env_id).max_episode_steps


def how_episodes_end(agent, window: int = 50) -> str:
    """How an agent's episodes end, in evaluation and over training: how many stop before the
    time limit (a fall, or the far end reached) and how many run to it (the walker stays up but
    does not get to the end, as when it stands in front of an obstacle). Empty where nothing
    records lengths."""
    limit = time_limit(agent.config["env_id"])  # the run's environment, trained and evaluated
    lengths = np.asarray(agent.evaluation.get("lengths", []))
    parts = []
    if len(lengths):
        short = lengths[lengths < limit]
        parts.append(f"{len(short)} of its {len(lengths)} evaluation episodes end before the "
                     f"{limit}-step limit"
                     + (f", after a median of {np.median(short):.0f} steps" if len(short) else "")
                     + f", and {len(lengths) - len(short)} run to it")
    full = (agent.metrics["length"] >= limit).to_numpy(float)
    if len(full) >= 2 * window:
        shares = 100 * full[: len(full) // window * window].reshape(-1, window).mean(axis=1)
        parts.append(f"in training, the share of episodes that ran to the limit ranged from "
                     f"{shares.min():.0f}% to {shares.max():.0f}% over blocks of {window} "
                     f"episodes, and was {shares[-1]:.0f}% in the last block")
    return "; ".join(parts)


def baseline_summary(runs: AlgorithmRuns) -> str:
    """Our runs of the report's Hardcore SAC beside its -6.9, or how to make them."""
    if not runs.agents:
        return ("No run of the report's Hardcore SAC is committed yet, so its "
                f"{REPORT_HARDCORE_SAC} has no measured counterpart here; `{BASELINE_COMMAND}` "
                f"trains one as far as the report did ({REPORT_HARDCORE_STOPPED_AT} episodes) and "
                "evaluates it over 100 deterministic episodes.")
    if not runs.evaluated:
        a = runs.agents[0]
        return (f"A run of the report's Hardcore SAC is still training: {len(a.metrics)} of its "
                f"episodes are committed so far. `{BASELINE_COMMAND}` resumes it from its checkpoint.")
    parts = []
    for a in runs.evaluated:
        m = a.metrics
        parts.append(f"seed {a.seed} trained {len(m)} episodes ({int(m['env_steps'].iloc[-1]):,} "
                     f"environment steps, {wall_hours(a):.1f} hours) and evaluates at "
                     f"{a.eval_mean:.1f}, {a.eval_mean - REPORT_HARDCORE_SAC:+.1f} against the "
                     f"report's {REPORT_HARDCORE_SAC}")
    text = "Our run of the report's configuration: " + "; ".join(parts) + "."
    for a in runs.evaluated:
        if endings := how_episodes_end(a):
            text += f" Seed {a.seed}: {endings}."
    means = runs.eval_means
    if len(means) > 1:
        text += f" Over the {len(means)} agents the mean is {means.mean():.1f} ± {means.std(ddof=1):.1f}."
    solved = sum(float(a.eval_mean) >= SOLVED for a in runs.evaluated)
    if len(means) == 1:
        text += (f" It {'reaches' if solved else 'does not reach'} the solved threshold of "
                 f"{SOLVED:g}. With one agent here and one in the report, the difference says how "
                 "far apart two agents of this configuration can end up, not which of them is "
                 "typical.")
    else:
        text += f" {solved} of {len(means)} reach the solved threshold of {SOLVED:g}."
    return text


def few_agents_interval(runs: AlgorithmRuns, row: dict) -> list[str]:
    """A sentence where the IQM's interval is no more than the range of the agents' own IQMs.

    The bootstrap draws n agents from n, so one draw in n**n is the same agent n times over:
    for three agents that is 1 in 27, more than the 2.5% each end of a 95% interval leaves out,
    and the interval's ends are the worst and the best agent alone. Checked on the numbers, not
    assumed, since it depends on how the agents' episodes overlap."""
    own = np.array([stats.iqm(a.eval_returns) for a in runs.evaluated])
    if len(own) < 2 or not (np.isclose(row["iqm low"], own.min())
                            and np.isclose(row["iqm high"], own.max())):
        return []
    n, tail = len(own), (1 - stats.CONFIDENCE) / 2
    seeds = [a.seed for a in runs.evaluated]
    return [f"With {n} agents, one bootstrap draw in {n ** n:,} is seed {seeds[int(own.argmin())]}'s "
            f"agent {n} times over, more often than the {tail:.1%} each end of the interval leaves "
            f"out: the interval runs from that agent's own IQM to the best agent's (seed "
            f"{seeds[int(own.argmax())]}), and says no more than how far apart the seeds are."]


def recipe_summary(runs: AlgorithmRuns, reps: int = stats.INTERVAL_REPS, seed: int = 0,
                   name: str = "the recipe", command: str = RECIPE_COMMAND) -> str:
    """The measured row of the recipe (or of another recipe, `name`, that `command` trains on
    the same seeds) against its targets, or how to make it."""
    if not runs.agents:
        return (f"No run of {name} is committed yet; `{command}` trains its {len(RECIPE_SEEDS)} "
                "agents (each resumes from its checkpoint when the sweep is cut off and run again).")
    evaluated = {a.path for a in runs.evaluated}
    training = [a for a in runs.agents if a.path not in evaluated]
    text = []
    if runs.evaluated:
        row = group_numbers(runs, reps, seed)
        n = row["agents"]
        text.append(f"{runs.describe_agents().capitalize()} of {name} "
                    f"{'are' if n > 1 else 'is'} evaluated: "
                    + (f"{row['mean']:.1f} ± {row['std']:.1f} between agents, IQM {row['iqm']:.1f} "
                       f"with a 95% interval of [{row['iqm low']:.1f}, {row['iqm high']:.1f}]."
                       if n > 1 else f"{row['mean']:.1f}, IQM {row['iqm']:.1f}."))
        gaps = [f"{abs(row['mean'] - target):.1f} {'above' if row['mean'] > target else 'below'} "
                f"{name}"
                for target, name in ((REPORT_HARDCORE_SAC, f"the report's SAC ({REPORT_HARDCORE_SAC})"),
                                     (ZOO_TARGET.mean, f"the zoo's {ZOO_TARGET.algorithm} ({ZOO_TARGET.mean:.1f})"),
                                     (SOLVED, f"the solved threshold ({SOLVED:g})"))]
        text.append(f"The mean is {join_names(gaps)}.")
        if n > 1:  # the mean of few agents hides how far apart they are; of one, it is the agent
            means = runs.eval_means
            beat_zoo = int((means > ZOO_TARGET.mean).sum())
            solved = int((means >= SOLVED).sum())
            seeds = [a.seed for a in runs.evaluated]
            low, high = int(np.argmin(means)), int(np.argmax(means))
            text.append(f"One by one, the agents score from {means[low]:.1f} (seed {seeds[low]}) "
                        f"to {means[high]:.1f} (seed {seeds[high]}): {beat_zoo} of {n} beat the "
                        f"zoo's {ZOO_TARGET.algorithm} on their own, and {solved} of {n} "
                        f"reach{'es' if solved == 1 else ''} {SOLVED:g}.")
            text.extend(few_agents_interval(runs, row))
    if training:
        text.append(f"{len(training)} run{'s are' if len(training) > 1 else ' is'} still training "
                    f"({seeds_label(a.seed for a in training)}, "
                    + ", ".join(f"{int(a.metrics['env_steps'].iloc[-1]):,} steps" for a in training)
                    + f" so far); `{command}` resumes {'them' if len(training) > 1 else 'it'}.")
    text.append(f"{name[0].upper()}{name[1:]}'s runs took {core_hours(runs):.1f} core-hours in all.")
    return " ".join(text)


# ---------------------------------------------------------------------------------------------
# The recipe's ingredients and their ablations
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ingredient:
    """One ingredient of the recipe: the Config fields that make it, and its ablation's name."""

    name: str  # the ablation is variant hardcore-no-<name>
    what: str
    fields: tuple[str, ...]

    @property
    def variant(self) -> str:
        return ABLATION_PREFIX + self.name


def ablated(variant: str) -> str:
    """The ingredient an ablation turns off: "keep" for variant hardcore-no-keep."""
    return variant[len(ABLATION_PREFIX):]


def ablation_of(ablations: list[AlgorithmRuns], name: str) -> AlgorithmRuns | None:
    """The committed ablation that turns off ingredient `name`, or None."""
    return next((runs for runs in ablations if ablated(runs.variant) == name), None)


INGREDIENTS = (
    Ingredient("reshape", "a fall costs little, every other reward counts more",
               ("fall_penalty", "reward_scale")),
    Ingredient("keep", "the buffer keeps mostly the episodes that went wrong",
               ("keep_successes",)),
    Ingredient("noise", "constant exploration noise instead of a decaying one",
               ("exploration_noise", "noise_decay")),
    Ingredient("updates", "TD3-FORK's target rate, batch and buffer",
               ("tau", "batch_size", "buffer_size")),
)


def ingredient_named(name: str) -> Ingredient:
    return next(i for i in INGREDIENTS if i.name == name)


def recipe_values() -> dict:
    """Every Config field of the recipe: the agent's defaults with its preset on top."""
    import dataclasses

    from minirl import algorithms

    module = algorithms.get(RECIPE[0])
    config = module.Config(**module.PRESETS[RECIPE[1]])
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}


def ingredient_off(ingredient: Ingredient) -> dict:
    """The values that turn `ingredient` off: the agent's defaults (the report's settings); the
    fall penalty becomes the environment's own -100, since a command line cannot pass None."""
    from minirl import algorithms

    defaults = algorithms.get(RECIPE[0]).Config()
    off = {name: getattr(defaults, name) for name in ingredient.fields}
    if off.get("fall_penalty", 0.0) is None:
        off["fall_penalty"] = FALL_REWARD
    return off


def _option(value) -> str:
    """A Config value as a command line takes it: 0.02, 1000000, -5."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def _shown(value) -> str:
    """A Config value for the text: 1,000,000 rather than 1000000."""
    return f"{value:,}" if isinstance(value, int) and abs(value) >= 10_000 else _option(value)


def _off_options(ingredient: Ingredient | None) -> str:
    """The command-line options that turn `ingredient` off (" --keep-successes 1"; "" for None)."""
    values = ingredient_off(ingredient) if ingredient else {}
    return "".join(f" --{name.replace('_', '-')} {_option(value)}" for name, value in values.items())


def ablation_command(ingredient: Ingredient) -> str:
    """The sweep that trains the recipe without `ingredient`, into its own variant."""
    return (f"minirl sweep {RECIPE[0]} --preset {RECIPE[1]} --variant {ingredient.variant}"
            f"{_off_options(ingredient)} --total-steps {ABLATION_STEPS} --seeds {RECIPE_SEEDS_OPTION}")


def preset_changes(algo: str, preset: str) -> str:
    """What a preset changes against the agent's defaults, for the text: "`batch_size` from 128
    to 256 and ..." (the environment left out)."""
    from minirl import algorithms
    from minirl.envs import make_env, space_dims

    module = algorithms.get(algo)
    defaults = module.Config()

    def default(name):
        value = getattr(defaults, name)
        if name == "target_entropy" and value is None:  # SAC's None is minus the action size
            env = make_env(defaults.env_id)
            value = float(-space_dims(env)[1])
            env.close()
        return "none" if value is None else _shown(value)

    changes = [f"`{name}` from {default(name)} to {_shown(value)}"
               for name, value in module.PRESETS[preset].items()
               if name != "env_id" and getattr(defaults, name) != value]
    return join_names(changes) or "nothing"


def ingredients_table() -> pd.DataFrame:
    """Each ingredient: the recipe's values, the report's (the agent's defaults), its ablation."""
    recipe = recipe_values()
    rows = []
    for ingredient in INGREDIENTS:
        off = ingredient_off(ingredient)
        rows.append({"ingredient": ingredient.what,
                     "recipe": ", ".join(f"{n} = {_shown(recipe[n])}" for n in ingredient.fields),
                     "report's TD3": ", ".join(f"{n} = {_shown(off[n])}" for n in ingredient.fields),
                     "ablation (variant)": ingredient.variant})
    return pd.DataFrame(rows).set_index("ingredient")


LOCATION_FIELDS = {"seed", "run_dir", "checkpoint_every", "device", "torch_threads",
                   "stop_after_episodes", "flush_denormal"}
BUDGET_FIELDS = {"episodes", "total_steps"}  # how long a run trains, shown as its own column


def changes_from_recipe(config: dict) -> dict:
    """The fields of a run's config that differ from the recipe's, leaving out where and how it
    ran (seed, folder, threads) and how long (its budget)."""
    recipe = recipe_values()
    changes = {}
    for name, value in config.items():
        if name in LOCATION_FIELDS | BUDGET_FIELDS or name not in recipe:
            continue
        ours = list(recipe[name]) if isinstance(recipe[name], tuple) else recipe[name]
        if ours != value:
            changes[name] = value
    return changes


def budget_of(runs: AlgorithmRuns) -> int:
    """The environment steps a group of runs trains for: its step budget, else its longest run."""
    steps = runs.agents[0].config.get("total_steps")
    return int(steps) if steps else int(max(a.metrics["env_steps"].iloc[-1] for a in runs.agents))


def full_ablation_cost(recipe: AlgorithmRuns) -> str:
    """What every ablation at the recipe's full budget would cost, at the recipe's measured pace:
    "about N core-hours at the pace of the recipe's runs"."""
    steps = sum(int(a.metrics["env_steps"].iloc[-1]) for a in recipe.agents)
    if not steps:
        return "many hours of this project's two cores"
    runs = len(INGREDIENTS) * len(RECIPE_SEEDS)
    hours = core_hours(recipe) / steps * recipe_values()["total_steps"] * runs
    return f"about {hours:.0f} core-hours at the pace of the recipe's runs"


def return_before(agent, steps: int, episodes: int = ABLATION_WINDOW) -> float:
    """The mean training return (the environment's own reward) of the last `episodes` episodes
    that ended by environment step `steps`; NaN while the run has not got that far."""
    m = agent.metrics
    if int(m["env_steps"].iloc[-1]) < steps:
        return float("nan")
    return float(m.loc[m["env_steps"] <= steps, "return"].tail(episodes).mean())


@dataclass
class Comparison:
    """An ablation against the recipe at the ablation's budget, on the seeds both have there."""

    steps: int
    seeds: list[int]
    recipe: np.ndarray  # per seed: return_before(steps) of the recipe's run ...
    ablation: np.ndarray  # ... and of the ablation's

    @property
    def difference(self) -> float:
        return float(self.recipe.mean() - self.ablation.mean())


def compare_with_recipe(recipe: AlgorithmRuns, runs: AlgorithmRuns) -> Comparison:
    steps = budget_of(runs)
    ours = {a.seed: return_before(a, steps) for a in recipe.agents}
    theirs = {a.seed: return_before(a, steps) for a in runs.agents}
    seeds = sorted(s for s in ours.keys() & theirs.keys()
                   if np.isfinite(ours[s]) and np.isfinite(theirs[s]))
    return Comparison(steps, seeds, np.array([ours[s] for s in seeds]),
                      np.array([theirs[s] for s in seeds]))


def _window_text(steps: int) -> str:
    return f"mean training return of the last {ABLATION_WINDOW} episodes by step {steps:,}"


def ablation_table(recipe: AlgorithmRuns, ablations: list[AlgorithmRuns],
                   reps: int = stats.INTERVAL_REPS, seed: int = 0) -> pd.DataFrame:
    """Each committed ablation against the recipe: what it changes (read from its runs' config),
    its budget and its own evaluation there, then both groups' training return just before that
    budget on the seeds both reached it with, their difference, and P(recipe > ablation) with
    its 95% interval over those seeds."""
    rows = []
    for runs in ablations:
        changes = changes_from_recipe(runs.agents[0].config)
        c = compare_with_recipe(recipe, runs)
        row = {"ablation": runs.variant,
               "changes": ", ".join(f"{k} = {_option(v)}" for k, v in changes.items()) or "nothing",
               "budget (steps)": f"{c.steps:,}",
               "evaluated at its budget": (f"{_evaluations(runs.eval_means)} "
                                           f"({seeds_label(a.seed for a in runs.evaluated)})"
                                           if runs.evaluated else "–"),
               "seeds compared": seeds_label(c.seeds) if c.seeds else "none yet"}
        if c.seeds:
            row["training return: recipe"] = _mean_std(c.recipe)
            row["training return: ablation"] = _mean_std(c.ablation)
            row["recipe − ablation"] = f"{c.difference:+.1f}"
            if len(c.seeds) > 1:  # of one pair of runs, P is 0 or 1 and its interval a point
                p, low, high = stats.improvement_interval(c.recipe, c.ablation, reps=reps, seed=seed)
                row["P(recipe > ablation) [95% CI]"] = f"{p:.2f} [{low:.2f}, {high:.2f}]"
            else:
                row["P(recipe > ablation) [95% CI]"] = "– (one seed)"
        rows.append(row)
    return pd.DataFrame(rows).set_index("ablation").fillna("–") if rows else pd.DataFrame()


def _ingredient_text(variant: str, between: str = " ") -> str:
    """"keep (the buffer keeps mostly ...)" for variant hardcore-no-keep, `between` the two; its
    bare name for an ablation of something INGREDIENTS does not list."""
    name = ablated(variant)
    known = {i.name: i.what for i in INGREDIENTS}
    return f"{name}{between}({known[name]})" if name in known else name


def ablation_summary(recipe: AlgorithmRuns, ablations: list[AlgorithmRuns],
                     reps: int = stats.INTERVAL_REPS, seed: int = 0) -> str:
    """Which ingredient mattered, as far as the committed ablations tell, or what is missing."""
    done = {runs.variant for runs in ablations}
    missing = [i for i in INGREDIENTS if i.variant not in done]
    text = []
    compared = [(compare_with_recipe(recipe, runs), runs) for runs in ablations]
    compared = sorted(((c, runs) for c, runs in compared if c.seeds), key=lambda p: -p[0].difference)

    def moved(c, runs, named_seeds=None):  # its seeds too, where they are not ones named before
        seeds = "" if c.seeds == named_seeds else f", {seeds_label(c.seeds)}"
        return f"{-c.difference:+.1f} ({ablated(runs.variant)}{seeds})"

    if ablations and not compared:
        text.append("No ablation and run of the recipe have reached the same step on the same "
                    "seed yet, so there is nothing to compare.")
    if compared and compared[0][0].difference <= 0:
        text.append(f"Measured as the {_window_text(compared[0][0].steps)}, turning off no "
                    "ingredient has lowered the mean yet: the ablations move it by "
                    + join_names(moved(c, runs) for c, runs in compared) + ".")
    elif compared:
        c, worst = compared[0]
        text.append(f"Measured as the {_window_text(c.steps)}, on {seeds_label(c.seeds)}: "
                    f"turning off {_ingredient_text(worst.variant)} "
                    + ("costs the most: it moves" if len(compared) > 1 else "moves")
                    + f" the mean by {-c.difference:+.1f}.")
        if len(c.seeds) == 1:
            text.append("That is one seed: an anecdote, not yet evidence; the ablation's other "
                        "seeds will tell whether it holds.")
        else:
            p, low, high = stats.improvement_interval(c.recipe, c.ablation, reps=reps, seed=seed)
            n = len(c.seeds)
            rough = (f"; with {n} seeds, each group can be drawn again in only "
                     f"{math.comb(2 * n - 1, n)} ways, so the interval is rough")
            text.append("Even with the seeds drawn again, a run of the recipe beats a run of this "
                        f"ablation more often than not (P = {p:.2f}, interval [{low:.2f}, "
                        f"{high:.2f}]{rough})."
                        if low > 0.5 else
                        "With so few seeds that is not a sure difference: P(recipe > ablation) "
                        f"is {p:.2f} with an interval of [{low:.2f}, {high:.2f}], which reaches "
                        f"down to one half{rough}.")
        if len(compared) > 1:
            text.append("The others move it by " + join_names(
                moved(other, runs, named_seeds=c.seeds) for other, runs in compared[1:]) + ".")
    raised = [(c, runs) for c, runs in compared if c.difference < 0]
    if raised:
        names = join_names((ablated(runs.variant) for _, runs in raised), last="or")
        text.append(f"Turning off {names} raises the mean instead of lowering it.")
        for c, runs in raised:  # each on its own evidence: a seed, or several with an interval
            name, seeds = ablated(runs.variant), seeds_label(c.seeds)
            if len(c.seeds) == 1:
                text.append(f"For {name} that rests on one seed ({seeds}): an anecdote until the "
                            "other seeds are in.")
            else:
                p, low, high = stats.improvement_interval(c.recipe, c.ablation, reps=reps,
                                                          seed=seed)
                rough = f" (with {len(c.seeds)} seeds the interval is rough)"
                sure = ("its interval stays below one half, so at this budget the recipe does "
                        "better without it" + rough if high < 0.5 else
                        "not a sure difference, its interval reaches above one half")
                text.append(f"For {name} ({seeds}), P(recipe > ablation) is {p:.2f} [{low:.2f}, "
                            f"{high:.2f}]: {sure}.")
            if name == "noise":  # its noise has all but decayed by the budget, the recipe's not
                text.append("Moreover, the training return flatters the noise ablation: the "
                            "evaluations below are the fairer test.")
    if missing:
        commands = "; ".join(f"without {i.name}, `{ablation_command(i)}`" for i in missing)
        text.append(("No ablation is committed yet. Each" if not ablations else
                     f"Not measured yet: {join_names(i.name for i in missing)}. Each")
                    + " would train the recipe with one ingredient set back to the report's "
                    f"settings, on the recipe's seeds, for {ABLATION_STEPS:,} steps: {commands}.")
    return " ".join(text)


def plot_ablations(recipe: AlgorithmRuns, ablations: list[AlgorithmRuns],
                   levels: list[tuple[float, str, str]] = (), window: int = 50):
    """One panel per ablation: its runs against the recipe's, up to the ablation's budget, with
    a dotted line at the step where the two are compared. Returns the figure, or None without
    ablations."""
    import matplotlib.pyplot as plt

    if not ablations:
        return None
    columns = min(2, len(ablations))
    rows = math.ceil(len(ablations) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(11, 3.8 * rows), sharey=True, squeeze=False)
    for ax, runs in zip(axes.flat, ablations, strict=False):
        budget = budget_of(runs)
        # the recipe trains on; only its first `budget` steps count
        plot_against_steps([recipe, runs], list(levels), window, ax=ax, up_to=budget * 1.04,
                           title="without " + _ingredient_text(runs.variant, between="\n"))
        ax.axvline(budget, color="black", linestyle=":", linewidth=1)
        ax.title.set_fontsize(9)
        ax.legend(loc="upper left", fontsize=7)  # inside: the curves start low on the left
        if ax.get_subplotspec().colspan.start:  # the panels share the y axis of the first column
            ax.set_ylabel("")
    for ax in axes.flat[len(ablations):]:
        ax.set_visible(False)
    for _ in range(2):  # tight_layout starts from the current layout, made for outside legends
        fig.tight_layout()
    return fig


def _limit_counts(runs: AlgorithmRuns) -> list[tuple[int, int, int]]:
    """(seed, evaluation episodes that ran to the time limit, evaluation episodes) of each
    evaluated agent that records episode lengths."""
    limit = time_limit(HARDCORE_ENV_ID)
    return [(a.seed, int((np.asarray(a.evaluation["lengths"]) >= limit).sum()),
             len(a.evaluation["lengths"])) for a in runs.evaluated if a.evaluation.get("lengths")]


def _runs_to_limit(counts: list[tuple[int, int, int]]) -> str:
    """"0, 3 and 0 of their 100 evaluation episodes (seeds 0-2)", from `_limit_counts`."""
    their = "their" if len(counts) > 1 else "its"
    seeds = seeds_label(seed for seed, _, _ in counts)
    totals = {total for _, _, total in counts}
    if len(totals) == 1:
        return (f"{join_names(str(n) for _, n, _ in counts)} of {their} {totals.pop()} "
                f"evaluation episodes ({seeds})")
    return (join_names(f"{n} of {total}" for _, n, total in counts)
            + f" of {their} evaluation episodes ({seeds})")


def _span(metres) -> str:
    """"0.3 to 0.4 m", or "0.4 m" where both ends round alike."""
    low, high = f"{np.nanmin(metres):.1f}", f"{np.nanmax(metres):.1f}"
    return f"{low} m" if low == high else f"{low} to {high} m"


def fall_reading(recipe: AlgorithmRuns, ablations: list[AlgorithmRuns], courses: int = 3,
                 first_course: int = 1000) -> str:
    """The reading of the -100 fall (the walker learns to stand still) set against how the
    evaluation episodes of the recipe and of its no-reshape ablation end, and, where the
    ablation's agents stand more often, how far its first agent gets on `courses` courses
    (reset seeds from `first_course`); empty until that ablation has an evaluated agent that
    records episode lengths."""
    reshape = ablation_of(ablations, "reshape")
    recipe_counts, reshape_counts = _limit_counts(recipe), _limit_counts(reshape) if reshape else []
    if not recipe_counts or not reshape_counts:
        return ""

    def share(counts):  # of all the group's evaluation episodes, the part that ran to the limit
        return sum(n for _, n, _ in counts) / sum(total for _, _, total in counts)

    text = (f"How the evaluation episodes end tests our reading of the {FALL_REWARD:g} fall: the "
            f"recipe's agents run to the {time_limit(HARDCORE_ENV_ID):,}-step limit in "
            f"{_runs_to_limit(recipe_counts)}, and the recipe trained on the environment's own "
            f"reward, its {FALL_REWARD:g} fall included, in {_runs_to_limit(reshape_counts)}.")
    if share(reshape_counts) <= share(recipe_counts):
        return text + (" The ablation does not stay on its feet more often, so this does not "
                       "bear the reading out.")
    from minirl.evaluation import load_run_policy

    agent = reshape.evaluated[0]
    policy = load_run_policy(agent.path)[2]
    walks = [walk(policy, HARDCORE_ENV_ID, first_course + k, frame_steps=0) for k in range(courses)]
    ahead = [min((o.start - w.start for o in w.obstacles if o.start > w.start + w.distance),
                 default=np.nan) for w in walks]
    distances = [w.distance for w in walks]
    timed_out = sum(w.outcome == "ran out of time" for w in walks)
    short_of_first = all(not w.passed for w in walks) and max(distances) < np.nanmin(ahead)
    return text + (
        f" Such an episode ends with the walker on its feet and short of the far end. Walked "
        f"over {courses} courses, the ablation's agent of seed {agent.seed} runs out of time on "
        f"{timed_out} of them, {_span(distances)} from where it started, the next obstacle "
        f"lying {_span(ahead)} from the start"
        + (": it does not even walk the grass up to the first obstacle." if short_of_first else "."))


def keep_reading(recipe: AlgorithmRuns, ablations: list[AlgorithmRuns] = (),
                 steps: int | None = None) -> str:
    """What the keep ablation can show by step `steps`: keep_successes only thins out episodes
    that return at least success_return, so count those in the recipe's training episodes that
    ended by then, and, where `ablations` hold the keep ablation's runs, set each seed's count
    beside how far the recipe leads the ablation there (compare_with_recipe's numbers, so
    `steps` is the ablation's budget, by default ABLATION_STEPS without one); empty until a run
    of the recipe has got that far."""
    ablation = ablation_of(ablations, "keep")
    comparison = compare_with_recipe(recipe, ablation) if ablation else None
    if comparison and steps not in (None, comparison.steps):
        raise ValueError(f"the keep ablation's runs are compared at their budget of "
                         f"{comparison.steps:,} steps, not at {steps:,}")
    steps = comparison.steps if comparison else steps or ABLATION_STEPS
    reached = [a for a in recipe.agents if int(a.metrics["env_steps"].iloc[-1]) >= steps]
    if not reached:
        return ""
    config = reached[0].config
    threshold, keep = config["success_return"], config["keep_successes"]
    counts, shares = [], []
    for a in reached:
        m = a.metrics.loc[a.metrics["env_steps"] <= steps]
        good = m["return"] >= threshold
        counts.append(int(good.sum()))
        shares.append(float(m.loc[good, "length"].sum() / m["length"].sum()))
    they = "they" if len(reached) > 1 else "it"
    text = (f"The keep ingredient acts only on an episode that returns at least {threshold:g}: "
            f"it stores such an episode with probability {keep:g}, and every other one always. "
            f"Up to step {steps:,}, the recipe's runs ({seeds_label(a.seed for a in reached)}) had ")
    if not any(counts):
        text += "not one such training episode. "
        where = "So"
    else:
        text += (f"{join_names(str(n) for n in counts)} such training episodes, "
                 f"{join_names(f'{100 * x:.1f}%' for x in shares)} of the transitions {they} "
                 "collected.")
        none = [a.seed for a, n in zip(reached, counts, strict=True) if n == 0]
        where = f" On {seeds_label(none)} the ingredient has had no episode to thin out, so" if none else ""
    if where:
        text += (f"{where} up to that step the ablation differs from the recipe only in when a "
                 "transition enters the buffer: at once, instead of when its episode ends. There "
                 "the keep ablation at this budget measures that difference and the luck of the "
                 "draw, not the ingredient.")
    count_of = {a.seed: n for a, n in zip(reached, counts, strict=True)}
    pairs = ([(seed, count_of[seed], ours - theirs) for seed, ours, theirs
              in zip(comparison.seeds, comparison.recipe, comparison.ablation, strict=True)]
             if comparison else [])
    if pairs:
        text += (f" Seed by seed, the recipe's {_window_text(steps)} minus the keep ablation's is "
                 + join_names(f"{d:+.1f} on seed {seed} ({n} episode{'s' if n != 1 else ''} to "
                              "thin out)" for seed, n, d in pairs) + ".")
    return text


def _common_evaluations(recipe: AlgorithmRuns, runs: AlgorithmRuns) -> list[tuple[int, float, float]]:
    """(seed, evaluation of `runs`' agent, evaluation of the recipe's) on each seed both evaluated."""
    theirs = {a.seed: a.eval_mean for a in recipe.evaluated}
    return [(a.seed, a.eval_mean, theirs[a.seed]) for a in runs.evaluated if a.seed in theirs]


def _evaluations_side_by_side(recipe: AlgorithmRuns, runs: AlgorithmRuns, blamed: str) -> str:
    """Seed by seed, each evaluated agent of the ablation `runs` (trained for its budget) against
    the recipe's agent of the same seed (trained for the recipe's), then a verdict; `blamed` names
    what the ablation turns off, with its verb ("the constant noise holds"). Empty until both
    have an evaluated agent on a common seed."""
    pairs = _common_evaluations(recipe, runs)
    if not pairs:
        return ""
    text = (f"What bias the evaluations have should favour the recipe: its agents trained for "
            f"{budget_of(recipe):,} steps, the ablation's for {budget_of(runs):,}. Evaluated over "
            f"{len(runs.evaluated[0].eval_returns)} deterministic episodes, the ablation's agent "
            "scores " + join_names(f"{ours:.1f} against the recipe's {recipe_mean:.1f} on seed "
                                   f"{seed}" for seed, ours, recipe_mean in pairs) + ".")
    ahead = sum(ours > recipe_mean for _, ours, recipe_mean in pairs)
    if ahead == len(pairs):
        if len(pairs) == 1:
            return text + (f" With fewer steps it scores higher: on this evidence {blamed} the "
                           "recipe back, but that is one seed, an anecdote.")
        return text + (" With fewer steps, it scores higher on every seed compared: on this "
                       f"evidence {blamed} the recipe back.")
    if ahead == 0:
        return text + (" The recipe's agents score higher on every seed compared, which their "
                       "extra steps alone could explain.")
    ablation_mean = np.mean([ours for _, ours, _ in pairs])
    recipe_mean = np.mean([theirs for _, _, theirs in pairs])
    return text + (f" The seeds disagree: the ablation's agent scores higher on {ahead} of "
                   f"{len(pairs)}. Over those seeds the ablation's agents average "
                   f"{ablation_mean:.1f}, the recipe's {recipe_mean:.1f}.")


def noise_reading(recipe: AlgorithmRuns, ablations: list[AlgorithmRuns]) -> str:
    """Why the evaluations, not the training return, decide the noise ablation: by its budget
    its decaying noise is all but gone while the recipe's stays, and an evaluation episode has
    none. Then its evaluated agents against the recipe's, seed by seed; empty until both have an
    evaluated agent on a common seed."""
    noise = ablation_of(ablations, "noise")
    side_by_side = (_evaluations_side_by_side(recipe, noise, "the constant noise holds")
                    if noise else "")
    if not side_by_side:
        return ""
    start = noise.agents[0].config["exploration_noise"]
    left = max(float(a.metrics["noise_std"].iloc[-1]) for a in noise.evaluated)
    kept = float(recipe.agents[0].metrics["noise_std"].iloc[-1])
    return (f"The training return flatters the noise ablation: by its last training episode its "
            f"exploration noise had decayed from a standard deviation of {start:g} to {left:.1g}, "
            f"while the recipe's stays at {kept:g}. An evaluation episode has no noise at all, so "
            "the evaluations are the fairer test. " + side_by_side)


def updates_reading(recipe: AlgorithmRuns, ablations: list[AlgorithmRuns]) -> str:
    """The updates ablation's evaluated agents against the recipe's, seed by seed: a second
    measure beside the training return, with the noise the same in both; empty until both have
    an evaluated agent on a common seed."""
    updates = ablation_of(ablations, "updates")
    what = ingredient_named("updates").what  # "TD3-FORK's target rate, batch and buffer"
    side_by_side = _evaluations_side_by_side(recipe, updates, f"{what} hold") if updates else ""
    if not side_by_side:
        return ""
    changes = changes_from_recipe(updates.agents[0].config)
    ours = recipe.agents[0].config
    return ("The updates ablation trains with "
            + join_names(f"{k} = {_shown(v)} instead of {_shown(ours[k])}"
                         for k, v in changes.items())
            + ". Its training noise is the recipe's, so its training return is a fair measure; "
            "the evaluations are a second one. " + side_by_side)


# ---------------------------------------------------------------------------------------------
# A change the ablations suggest, tried on tuning seeds before it is reported
# ---------------------------------------------------------------------------------------------
# An ablation measured on the reporting seeds may point at a better recipe; adopting it there
# would count those seeds' luck twice. So the change is trained again on tuning seeds, beside
# the recipe on the same seeds, and it replaces the recipe only by a rule fixed before the runs
# (`TuningVerdict.wins`).
TUNING_SEEDS = range(TUNING_SEEDS_FROM, TUNING_SEEDS_FROM + len(RECIPE_SEEDS))  # 100-102
TUNING_SEEDS_OPTION = f"{TUNING_SEEDS[0]}-{TUNING_SEEDS[-1]}"
TUNING_STEPS = ABLATION_STEPS  # each tuning run trains as long as an ablation
TUNING_REFERENCE = TUNING_PREFIX + RECIPE[1]  # "tune-hardcore": the recipe itself, on tuning seeds


@dataclass(frozen=True)
class Candidate:
    """A change to the recipe that an ablation suggests: the recipe with ingredient `off` set
    back to the report's settings, trained as variant tune-hardcore-<name>."""

    name: str
    off: str  # the ingredient it turns off, as its ablation did

    @property
    def variant(self) -> str:
        return f"{TUNING_REFERENCE}-{self.name}"

    @property
    def reported_variant(self) -> str:  # its runs on the reporting seeds, should it win
        return f"{RECIPE[1]}-{self.name}"

    @property
    def ingredient(self) -> Ingredient:
        return ingredient_named(self.off)


CANDIDATES = (Candidate("lean", "updates"),)  # the report's target rate, batch and buffer


def candidate_reason(recipe: AlgorithmRuns, ablations: list[AlgorithmRuns],
                     candidate: Candidate = CANDIDATES[0]) -> str:
    """Why the candidate is worth trying, from its ablation on the reporting seeds: training
    return and evaluations against the recipe's; empty until that ablation is compared."""
    runs = ablation_of(ablations, candidate.off)
    c = compare_with_recipe(recipe, runs) if runs else None
    if not c or not c.seeds:
        return ""
    text = (f"On {seeds_label(c.seeds)}, the {candidate.off} ablation's {_window_text(c.steps)} is "
            f"{c.ablation.mean():.1f} against the recipe's {c.recipe.mean():.1f}")
    if pairs := _common_evaluations(recipe, runs):
        ablation_mean = np.mean([ours for _, ours, _ in pairs])
        recipe_mean = np.mean([theirs for _, _, theirs in pairs])
        seeds = seeds_label(seed for seed, _, _ in pairs)
        text += (f", and on {seeds} its agents, trained for {budget_of(runs):,} steps, evaluate "
                 f"at {ablation_mean:.1f} against {recipe_mean:.1f} for the recipe's, trained for "
                 f"{budget_of(recipe):,}")
    return text + "."


def tuning_command(candidate: Candidate | None = None) -> str:
    """The sweep that trains the recipe (candidate None) or a candidate on the tuning seeds."""
    variant = candidate.variant if candidate else TUNING_REFERENCE
    return (f"minirl sweep {RECIPE[0]} --preset {RECIPE[1]} --variant {variant}"
            f"{_off_options(candidate and candidate.ingredient)} --total-steps {TUNING_STEPS} "
            f"--seeds {TUNING_SEEDS_OPTION}")


def reporting_command(candidate: Candidate) -> str:
    """The sweep that trains a candidate that won on the tuning seeds on the recipe's seeds, for
    the recipe's full budget, into variant hardcore-<name>."""
    return (f"minirl sweep {RECIPE[0]} --preset {RECIPE[1]} --variant {candidate.reported_variant}"
            f"{_off_options(candidate.ingredient)} --seeds {RECIPE_SEEDS_OPTION}")


def tuning_runs(root: str | Path = "results") -> tuple[AlgorithmRuns, list[AlgorithmRuns]]:
    """The recipe on the tuning seeds, and each candidate's runs there (empty groups included)."""
    return (hardcore_runs(RECIPE[0], TUNING_REFERENCE, root),
            [hardcore_runs(RECIPE[0], c.variant, root) for c in CANDIDATES])


@dataclass
class TuningVerdict:
    """A candidate against the recipe on the tuning seeds where both have an evaluated agent:
    per seed, the evaluation and the training return by TUNING_STEPS of each."""

    seeds: list[int]
    recipe_eval: np.ndarray
    candidate_eval: np.ndarray
    recipe_return: np.ndarray
    candidate_return: np.ndarray

    @property
    def complete(self) -> bool:
        return self.seeds == list(TUNING_SEEDS)

    @property
    def wins(self) -> bool:
        """The rule fixed before the runs: with every tuning seed done by both, the candidate's
        agents evaluate higher on average AND train to a higher mean return by TUNING_STEPS.
        The first measures the final policy without noise, the second the run's last stretch
        with it; a win on both is harder to get by luck than a win on either."""
        return (self.complete and self.candidate_eval.mean() > self.recipe_eval.mean()
                and self.candidate_return.mean() > self.recipe_return.mean())


def tuning_verdict(reference: AlgorithmRuns, candidate: AlgorithmRuns) -> TuningVerdict:
    ours = {a.seed: a for a in reference.evaluated if a.seed in TUNING_SEEDS}
    theirs = {a.seed: a for a in candidate.evaluated if a.seed in TUNING_SEEDS}
    seeds = sorted(ours.keys() & theirs.keys())

    def column(agents, read):
        return np.array([read(agents[s]) for s in seeds], dtype=float)

    def trained(a):
        return return_before(a, TUNING_STEPS)

    return TuningVerdict(seeds, column(ours, lambda a: a.eval_mean),
                         column(theirs, lambda a: a.eval_mean), column(ours, trained),
                         column(theirs, trained))


def tuning_table(reference: AlgorithmRuns, candidates: list[AlgorithmRuns]) -> pd.DataFrame:
    """One row per tuning setting with runs: what it changes against the recipe, its seeds, and
    per agent the training return by TUNING_STEPS and the evaluation of its final policy."""
    rows = []
    for runs in (reference, *candidates):
        if not runs.agents:
            continue
        changes = changes_from_recipe(runs.agents[0].config)
        evaluated = runs.evaluated
        rows.append({
            "setting": runs.variant,
            "changes against the recipe": ", ".join(f"{k} = {_option(v)}"
                                                    for k, v in changes.items()) or "none",
            "steps trained": ", ".join(f"{int(a.metrics['env_steps'].iloc[-1]):,} (seed {a.seed})"
                                       for a in runs.agents),
            "seeds evaluated": seeds_label(a.seed for a in evaluated) if evaluated else "none yet",
            f"training return by {TUNING_STEPS:,}": (_mean_std([return_before(a, TUNING_STEPS)
                                                                for a in evaluated])
                                                     if evaluated else "–"),
            "evaluation": _evaluations(runs.eval_means) if evaluated else "–",
            "each agent": ", ".join(f"{a.eval_mean:.1f} (seed {a.seed})" for a in evaluated) or "–",
            "core-hours": f"{core_hours(runs):.1f}"})
    return pd.DataFrame(rows).set_index("setting") if rows else pd.DataFrame()


def _improvement_sentence(candidate: Candidate, ours: np.ndarray, theirs: np.ndarray,
                          reps: int, seed: int) -> list[str]:
    """P(candidate > recipe) by evaluation with its interval, seed against seed; none for one seed."""
    if len(ours) < 2:
        return []
    p, low, high = stats.improvement_interval(ours, theirs, reps=reps, seed=seed)
    return [f"P({candidate.name} > recipe) by evaluation is {p:.2f} [{low:.2f}, {high:.2f}] "
            f"(with {len(ours)} seeds the interval is rough)."]


def tuning_summary(reference: AlgorithmRuns, candidates: list[AlgorithmRuns],
                   reps: int = stats.INTERVAL_REPS, seed: int = 0) -> str:
    """What the tuning runs decide, by the rule of `TuningVerdict.wins`, or what is missing."""
    text, waiting = [], False
    for candidate, runs in zip(CANDIDATES, candidates, strict=True):
        missing = [c for c, group in ((None, reference), (candidate, runs))
                   if not set(TUNING_SEEDS) <= {a.seed for a in group.evaluated}]
        waiting = waiting or bool(missing)
        verdict = tuning_verdict(reference, runs)
        n = len(verdict.seeds)
        if n:
            pairs = zip(verdict.seeds, verdict.candidate_eval, verdict.recipe_eval, strict=True)
            each = join_names(f"{c:.1f} against {r:.1f} on seed {s}" for s, c, r in pairs)
            text.append(f"On {seeds_label(verdict.seeds)}, after {TUNING_STEPS:,} steps each, "
                        f"the {candidate.name} recipe's agents evaluate at "
                        f"{verdict.candidate_eval.mean():.1f} and the recipe's at "
                        f"{verdict.recipe_eval.mean():.1f} ({each}); their {_window_text(TUNING_STEPS)} "
                        f"is {verdict.candidate_return.mean():.1f} against "
                        f"{verdict.recipe_return.mean():.1f}.")
            text.extend(_improvement_sentence(candidate, verdict.candidate_eval,
                                              verdict.recipe_eval, reps, seed))
        if missing:
            commands = join_names(f"`{tuning_command(c)}`" for c in missing)
            text.append(f"The rule waits for all {len(TUNING_SEEDS)} tuning seeds of both"
                        + (" (interim numbers, not a verdict)" if n else "") + f": {commands} "
                        + ("train what is missing." if len(missing) > 1 else "trains what is missing."))
            continue
        if verdict.wins:
            text.append(f"By the rule, the {candidate.name} recipe goes on to the reporting seeds: "
                        f"`{reporting_command(candidate)}` trains it there for the recipe's "
                        f"{recipe_values()['total_steps']:,} steps.")
        else:
            lower = [name for name, c, r in (("evaluation", verdict.candidate_eval,
                                              verdict.recipe_eval),
                                             ("training return", verdict.candidate_return,
                                              verdict.recipe_return)) if c.mean() <= r.mean()]
            text.append(f"By the rule the recipe stays as it is: the {candidate.name} recipe's "
                        f"{join_names(lower)} {'is' if len(lower) == 1 else 'are'} not higher. "
                        f"What the {candidate.off} ablation showed on the reporting seeds did not "
                        "hold on fresh ones.")
    hours = core_hours(reference) + sum(core_hours(g) for g in candidates)
    if hours:
        text.append(f"The tuning runs have taken {hours:.1f} core-hours so far." if waiting else
                    f"The tuning runs took {hours:.1f} core-hours.")
    return " ".join(text)


def seed_spread(recipe: AlgorithmRuns, reference: AlgorithmRuns) -> str:
    """The recipe on the tuning seeds against the recipe on the reporting seeds, by the training
    return each run had reached at TUNING_STEPS: the same settings, only the seeds differ, so
    the gap is a measure of what seeds alone do. Empty until every tuning seed is evaluated."""
    tuned = [a for a in reference.evaluated if a.seed in TUNING_SEEDS]
    reported = [a for a in recipe.evaluated if not np.isnan(return_before(a, TUNING_STEPS))]
    if len(tuned) < len(TUNING_SEEDS) or not reported:
        return ""

    def returns(agents):
        values = np.array([return_before(a, TUNING_STEPS) for a in agents])
        return values, join_names(f"{v:.1f}" for v in values) + ", seed by seed"

    ours, ours_each = returns(tuned)
    theirs, theirs_each = returns(reported)
    gap = abs(ours.mean() - theirs.mean())
    return (f"The recipe's own tuning runs show how far the seeds alone move it. Its "
            f"{_window_text(TUNING_STEPS)} is {ours.mean():.1f} on {seeds_label(a.seed for a in tuned)} "
            f"({ours_each}) and {theirs.mean():.1f} on {seeds_label(a.seed for a in reported)} "
            f"({theirs_each}), with the same settings. The agents of the tuning seeds evaluate at "
            f"{np.mean([a.eval_mean for a in tuned]):.1f} after {TUNING_STEPS:,} steps, those of "
            f"the reporting seeds at {np.mean([a.eval_mean for a in reported]):.1f} after {budget_of(recipe):,}. "
            f"A gap of {gap:.1f} between two sets of {len(tuned)} seeds of one recipe is the "
            "scale to read this chapter's three-seed comparisons on: a difference of that size "
            "or smaller may be the seeds' doing.")


# ---------------------------------------------------------------------------------------------
# A candidate that won on the tuning seeds, trained on the reporting seeds
# ---------------------------------------------------------------------------------------------


def reported_runs(root: str | Path = "results") -> list[AlgorithmRuns]:
    """Each candidate's runs on the recipe's seeds (variant hardcore-<name>), empty groups
    included, in the order of CANDIDATES."""
    return [hardcore_runs(RECIPE[0], c.reported_variant, root) for c in CANDIDATES]


def reported_summary(recipe: AlgorithmRuns, reported: list[AlgorithmRuns],
                     reference: AlgorithmRuns, candidates: list[AlgorithmRuns],
                     reps: int = stats.INTERVAL_REPS, seed: int = 0) -> str:
    """What each candidate measures on the reporting seeds, beside the recipe's agents of the
    same seeds; nothing for a candidate without such runs. `reference` and `candidates` are the
    tuning runs (`tuning_runs`), which say whether the rule chose the candidate."""
    text = []
    for candidate, runs, tuned in zip(CANDIDATES, reported, candidates, strict=True):
        if not runs.agents:
            continue
        name = f"the {candidate.name} recipe"
        if not tuning_verdict(reference, tuned).wins:
            text.append(f"Runs of {name} on the reporting seeds are committed, but its tuning runs "
                        "have not won by the rule: they are shown here, not adopted.")
        text.append(recipe_summary(runs, reps, seed, name=name,
                                   command=reporting_command(candidate)))
        if pairs := _common_evaluations(recipe, runs):
            ours = np.array([p[1] for p in pairs])
            theirs = np.array([p[2] for p in pairs])
            each = join_names(f"{o:.1f} against {t:.1f} on seed {s}" for s, o, t in pairs)
            text.append(f"Seed by seed, with {budget_of(runs):,} steps of training against the "
                        f"recipe's {budget_of(recipe):,}, its agents evaluate at {each}: "
                        f"{ours.mean():.1f} on average against {theirs.mean():.1f}.")
            text.extend(_improvement_sentence(candidate, ours, theirs, reps, seed))
    return " ".join(text)


def row_sentence(runs: AlgorithmRuns, reps: int = stats.INTERVAL_REPS, seed: int = 0) -> str:
    """A group's row in one sentence: agents, mean (± std between agents), IQM (with its 95%
    interval), the targets, and the core-hours behind it."""
    row = group_numbers(runs, reps, seed)
    several = row["agents"] > 1
    spread = f" ± {row['std']:.1f} between agents" if several else ""
    interval = f" (95% interval [{row['iqm low']:.1f}, {row['iqm high']:.1f}])" if several else ""
    return (f"{runs.describe_agents()}, {row['mean']:.1f}{spread}, IQM {row['iqm']:.1f}{interval}, "
            f"against the zoo's {ZOO_TARGET.algorithm} at {ZOO_TARGET.mean:.1f} and the solved "
            f"threshold at {SOLVED:g}; {row['core-hours']:.1f} core-hours of training behind it")


def closing_note(recipe: AlgorithmRuns, reported: list[AlgorithmRuns],
                 all_groups: list[AlgorithmRuns], reps: int = stats.INTERVAL_REPS,
                 seed: int = 0) -> str:
    """The Summary's rows: the recipe's, each candidate's trained on the reporting seeds, and the
    core-hours of every Hardcore run in `all_groups` (`hardcore_groups`)."""
    if recipe.evaluated:
        text = [f"Its row: {row_sentence(recipe, reps, seed)}."]
    else:
        text = [f"Its row is not measured yet: `{RECIPE_COMMAND}` trains its agents"
                + (f" ({core_hours(recipe):.1f} core-hours of training committed so far)."
                   if recipe.agents else ".")]
    for candidate, runs in zip(CANDIDATES, reported, strict=True):
        if runs.evaluated:
            text.append(f"The {candidate.name} recipe's row, on the same seeds: "
                        f"{row_sentence(runs, reps, seed)}.")
    if hours := sum(core_hours(g) for g in all_groups):
        text.append(f"Every Hardcore run of this chapter together, from the baseline to the "
                    f"tuning runs, took {hours:.1f} core-hours.")
    return " ".join(text)


def code_note(runs: AlgorithmRuns) -> str:
    """A sentence when the agent file in the working tree may not be the code that trained
    these runs ("" when it is: the hash each run recorded is the file's)."""
    from minirl import code_identity

    if not runs.agents:
        return ""
    results = runs.folder.parents[1]
    check = code_identity.check_runs(runs.algo, [a.path for a in runs.agents], results)
    these = "these runs" if len(runs.agents) > 1 else "this run"
    if check.differing:
        return (f"Note: your `src/minirl/{check.file}` is not the code that trained {these} (their "
                "config.json records the hash of the file that did), so what is shown is theirs, "
                "not your version's.")
    if check.unknown:
        return (f"Note: the code that trained {these} is not recorded, so this page cannot tell "
                f"whether it is your `src/minirl/{check.file}`.")
    return ""
