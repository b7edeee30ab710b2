"""The report's published numbers, and what the chapters use to show our runs beside them.

The first half holds every number the book quotes from the report, each with the table or
section it comes from: nothing from the report is typed anywhere else. The second half reads the
committed runs under results/ (their config.json, metrics.csv and eval.json) and turns them into
the tables, figures and sentences of the chapters, so that every number about our runs is read
from a run directory, never typed in.
"""

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from minirl import rundir, stats
from minirl.envs import DEFAULT_ENV_ID, SOLVED_RETURN

# ---------------------------------------------------------------------------------------------
# The report's numbers
# ---------------------------------------------------------------------------------------------

# Table 1: mean and standard deviation of the returns of 100 deterministic evaluation episodes,
# for five agents per algorithm, each trained for 500 episodes. Its rows, in its order.
REPORT_TABLE_1 = {
    "random": (-100.3, 0.9),
    "ddpg": (80.0, 180.6),
    "ppo": (227.3, 43.1),
    "td3": (262.5, 17.9),
    "sac": (312.2, 10.5),
}
REPORT_AGENTS = 5  # Table 1's caption: five agents per algorithm
REPORT_EVAL_EPISODES = 100  # Table 1's caption: 100 deterministic episodes per agent
REPORT_EPISODES = 500  # Section 3: every agent trains for 500 episodes
REPORT_CHAPTER_ORDER = ("ddpg", "td3", "ppo", "sac")  # Sections 2.2-2.5, 3.1-3.4 and 4.1-4.4
REPORT_GRID_VALUES = 10  # Section 1.4: "just 10 possible values to each of the 24 state variables"

# What the report says about each algorithm's training curve, the 50-episode moving average of
# the mean over its five agents (its Sections 4 and 5 and Figures 1 and 4-7). A missing key: the
# report does not say.
REPORT_CURVES = {
    "ddpg": {"peak": 20,  # Section 4.1: "reaching a peak of around +20 for the moving-average curve"
             "beats_random": 150},  # Section 5: "with DDPG taking around 150 episodes"
    "td3": {"peak": 250},  # Section 5: "peaking around 250"
    "sac": {"peak": 280},  # Sections 4.4 and 5: "the moving average peaks at ... 280"
    "ppo": {"final": 150},  # Section 5: "ending with a moving average reward of approximately 150"
}
REPORT_OFF_POLICY_BEATS_RANDOM = 100  # Section 5: the off-policy agents "required at least 100 episodes"
REPORT_SLOW_START = 100  # Section 4.1: DDPG's reward barely changes "up to episode 100"; 4.2: TD3 likewise
REPORT_TD3_END = 250  # Section 4.2: TD3's "rewards exceeding +250 by episode 500"
REPORT_SAC_FLATTENS = 250  # Section 4.4: "After episode 250, the reward curve begins to flatten"
REPORT_SAC_SOLVED_FROM = 320  # Section 4.4: raw returns consistently above 300 "around episode 320"
REPORT_PPO_PLATEAU = 200  # Section 5: PPO "begins to plateau at around episode 200"
REPORT_PPO_TABLE_3_STEPS = 80_000  # Table 3: PPO's training duration, "80,000 timesteps"
REPORT_PPO_PRIOR_STUDY = (181.3, 10)  # Section 2.4: a cited study's PPO, mean reward over 10 trials

# Table 3: the hyperparameters of each agent. None is the table's "_": not given. Epochs per batch
# is blank in the table for every agent; PPO's 10 is from Section 3.3.
REPORT_TABLE_3 = {
    "actor learning rate": {"sac": 3e-4, "td3": 1e-4, "ddpg": 1e-4, "ppo": None},
    "critic learning rate": {"sac": 3e-4, "td3": 1e-3, "ddpg": 1e-3, "ppo": None},
    "alpha learning rate": {"sac": 3e-4, "td3": None, "ddpg": None, "ppo": None},
    "batch size": {"sac": 128, "td3": 128, "ddpg": 128, "ppo": 64},
    "discount factor (γ)": {"sac": 0.99, "td3": 0.99, "ddpg": 0.99, "ppo": 0.99},
    "soft update rate (τ / β)": {"sac": 0.005, "td3": 0.05, "ddpg": 0.05, "ppo": None},
    "entropy target": {"sac": -4, "td3": None, "ddpg": None, "ppo": None},
    "replay buffer size": {"sac": 200_000, "td3": 200_000, "ddpg": 200_000, "ppo": None},
    "noise std. dev. (σ)": {"sac": None, "td3": 0.3, "ddpg": 0.3, "ppo": None},
    "policy delay": {"sac": 2, "td3": 2, "ddpg": None, "ppo": None},
    "exploration noise decay rate": {"sac": None, "td3": 0.99, "ddpg": 0.99, "ppo": None},
    "training start delay (steps)": {"sac": None, "td3": 1000, "ddpg": 1000, "ppo": None},
    "hidden dimensions": {"sac": "256", "td3": "256", "ddpg": "256", "ppo": "64-128 (2 layers)"},
    "training duration": {"sac": "500 episodes", "td3": "500 episodes", "ddpg": "500 episodes",
                          "ppo": "80,000 timesteps"},
    "GAE (λ)": {"sac": None, "td3": None, "ddpg": None, "ppo": 0.95},
    "clip ratio": {"sac": None, "td3": None, "ddpg": None, "ppo": 0.2},
    "batch timesteps": {"sac": None, "td3": None, "ddpg": None, "ppo": 4096},
    "epochs per batch": {"sac": None, "td3": None, "ddpg": None, "ppo": 10},
}

# Section 6 (Future Work) and Appendix C: the report's SAC on BipedalWalkerHardcore-v3, with the
# hyperparameters of its Table 4 (`sac.PRESETS["report-hardcore"]`).
HARDCORE_ENV_ID = "BipedalWalkerHardcore-v3"
REPORT_HARDCORE_SAC = -6.9  # Section 6: mean of 100 deterministic evaluation episodes
REPORT_HARDCORE_STOPPED_AT = 694  # Section 6: the checkpoint evaluated, "where the training curve appeared to stabilise"
REPORT_HARDCORE_EPISODES = 1500  # Table 4: training episodes planned
REPORT_HARDCORE_STEP_LIMIT = 2000  # Section 6: "a reward of 300 within 2000 time steps"

ALGORITHM_NAMES = {"random": "Random", "ddpg": "DDPG", "td3": "TD3", "sac": "SAC", "ppo": "PPO"}
TABLE_1_VARIANTS = ("tuned",)  # variants shown as extra rows of Table 1 once their runs exist

# ---------------------------------------------------------------------------------------------
# Small helpers the chapters share
# ---------------------------------------------------------------------------------------------


def repo_root(start: Path | None = None) -> Path:
    """The repository root: the nearest folder above `start` (or the cwd) holding src/minirl,
    else the checkout this package was installed from (an editable install)."""
    here = Path(start or Path.cwd()).resolve()
    package_checkout = Path(__file__).resolve().parents[2]
    for folder in (here, *here.parents, package_checkout):
        if (folder / "pyproject.toml").exists() and (folder / "src" / "minirl").is_dir():
            return folder
    raise FileNotFoundError(f"no minirl repository above {here}")


def display_path(path: Path) -> str:
    """`path` relative to the repository when it lies inside it (results/..., runs/...), else as is."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(repo_root()))
    except ValueError:
        return str(path)


def glue_value(name: str, value) -> None:
    """Keep `value` for a chapter's text (the {glue:text} and {glue:md} roles of MyST-NB).

    A number is kept as a plain float, so that a format spec such as `:.1f` applies to it; a
    string or an IPython Markdown object is kept as it is.
    """
    from myst_nb import glue  # the book's notebook layer; only chapters call this

    keep = isinstance(value, str) or hasattr(value, "_repr_markdown_")
    glue(name, value if keep else float(value), display=False)


def scientific(x: float) -> str:
    """`x` for the text as a power of ten: 8.1e+25 -> "8.1 × 10²⁵", and 1e+24 -> "10²⁴"."""
    mantissa, exponent = f"{float(x):.1e}".split("e")
    power = "10" + str(int(exponent)).translate(str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻"))
    return power if mantissa == "1.0" else f"{mantissa} × {power}"


def moving_average(values, window: int = 50) -> np.ndarray:
    """Mean of the last `window` values at each point (fewer at the start), as in the report's plots."""
    return pd.Series(values).rolling(window, min_periods=1).mean().to_numpy()


def first_full_window(metrics: pd.DataFrame, level: float, window: int = 50) -> pd.Series | None:
    """The metrics row of the first episode whose last `window` episodes average `level` or more.

    Only full windows count: a "moving average" over the first few episodes is the mean of a
    handful of returns and crosses any level by luck. This is the book's one definition of when a
    training curve "reaches" a level (the random agent's, 250, 300). None if it never does.
    """
    full = metrics["return"].rolling(window, min_periods=window).mean()
    hits = np.flatnonzero(full.to_numpy() >= level)
    return None if len(hits) == 0 else metrics.iloc[hits[0]]


def load_metrics(path: Path) -> pd.DataFrame:
    """The metrics.csv of the run in `path`: one row per training episode."""
    return pd.read_csv(Path(path) / rundir.METRICS)


def load_eval(path: Path) -> dict | None:
    """The eval.json of the run in `path`, or None when it has not been evaluated."""
    file = Path(path) / rundir.EVAL
    return json.loads(file.read_text()) if file.exists() else None


def plot_learning_curve(ax, metrics: pd.DataFrame, label: str, window: int = 50, color=None,
                        solved: float | None = None):
    """Raw episode returns (faint) and their `window`-episode moving average, against episodes."""
    import seaborn as sns

    color = color or sns.color_palette()[0]
    ax.plot(metrics["episode"], metrics["return"], color=color, alpha=0.25, linewidth=0.8)
    ax.plot(metrics["episode"], moving_average(metrics["return"], window), color=color,
            linewidth=2, label=f"{label} (MA {window})")
    if solved is not None:
        ax.axhline(solved, color="grey", linestyle="--", linewidth=1, label=f"solved ({solved:g})")
    ax.set_xlabel("training episode")
    ax.set_ylabel("episode return")
    ax.legend(loc="lower right")
    return ax


def live_run(algo: str, seed: int, episodes: int, env_id: str = "Pendulum-v1", **overrides) -> Path:
    """Train a short run for a chapter, in a fresh temporary folder, and return that folder.

    `overrides` are Config fields. The run's progress bar is kept off the page. A fresh folder
    per call means that two executions of a chapter (a book build and a test) never share a run.
    """
    import tempfile

    from IPython.utils.capture import capture_output

    from minirl import algorithms

    module = algorithms.get(algo)
    run_dir = Path(tempfile.mkdtemp(prefix=f"minirl-{algo}-seed{seed}-")) / "run"
    config = module.Config(env_id=env_id, seed=seed, episodes=episodes, run_dir=str(run_dir),
                           **overrides)
    with capture_output():
        return Path(module.train(config))


# ---------------------------------------------------------------------------------------------
# Committed runs
# ---------------------------------------------------------------------------------------------


def run_folder(algo: str, variant: str | None = None, env_id: str = DEFAULT_ENV_ID,
               root: str | Path = "results") -> Path:
    """Where the runs of `algo` live: <root>/<env_id>/<algo>/seed<N>/, or, for a variant of it
    (for example "tuned" or "long"), <root>/<env_id>/<algo>_<variant>/seed<N>/.

    `root` is relative to the repository unless absolute: "results" holds the committed runs,
    "runs" the ones `minirl train` writes by default.
    """
    base = Path(root) if Path(root).is_absolute() else repo_root() / root
    return base / env_id / (algo if variant is None else f"{algo}_{variant}")


@dataclass(frozen=True)
class Agent:
    """One training run: its seed, configuration, training metrics and evaluation (if any)."""

    path: Path
    algo: str
    seed: int
    config: dict
    provenance: dict
    metrics: pd.DataFrame
    evaluation: dict | None
    finished: bool  # the policy's weights are written, which training does when its budget is spent

    @property
    def eval_mean(self) -> float | None:
        return None if self.evaluation is None else float(self.evaluation["mean"])

    @property
    def eval_returns(self) -> np.ndarray:
        return np.asarray(self.evaluation["returns"], dtype=float)


def load_agent(path: Path) -> Agent | None:
    """The run in `path`, or None when it holds no run (no metrics.csv or config.json)."""
    path = Path(path)
    if not ((path / rundir.METRICS).exists() and (path / rundir.CONFIG).exists()):
        return None
    record = json.loads((path / rundir.CONFIG).read_text())
    return Agent(path=path, algo=record["algo"], seed=int(record["config"]["seed"]),
                 config=record["config"], provenance=record.get("provenance", {}),
                 metrics=load_metrics(path), evaluation=load_eval(path),
                 finished=(path / rundir.WEIGHTS).exists())


def load_agents(folder: Path) -> list[Agent]:
    """Every run in the seed<N>/ subfolders of `folder`, in the order of N."""
    seeds = sorted((int(m.group(1)), p) for p in Path(folder).glob("seed*")
                   if (m := re.fullmatch(r"seed(\d+)", p.name)))
    return [agent for agent in (load_agent(p) for _, p in seeds) if agent is not None]


def join_names(names, last: str = "and") -> str:
    """"A", "A and B", "A, B and C" ("A or B" with last="or")."""
    names = list(names)
    if len(names) <= 1:
        return "".join(names)
    return ", ".join(names[:-1]) + f" {last} " + names[-1]


def seeds_label(seeds) -> str:
    """"seed 0", "seeds 0-4" or "seeds 0, 2 and 5"."""
    seeds = sorted(seeds)
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"seeds {seeds[0]}-{seeds[-1]}"
    return "seeds " + ", ".join(map(str, seeds[:-1])) + f" and {seeds[-1]}"


class AlgorithmRuns:
    """The committed agents of one algorithm (or of one variant of it) on one environment.

    What a chapter and the results part show about them: their table, their training curves, the
    statistics over agents and the sentences that compare them with the report.
    """

    def __init__(self, algo: str, variant: str | None = None, env_id: str = DEFAULT_ENV_ID,
                 root: str | Path = "results", folder: Path | None = None):
        """The runs of `run_folder(algo, variant, env_id, root)`, or of `folder` if given (an
        ablation's runs, say)."""
        self.algo, self.variant, self.env_id = algo, variant, env_id
        self.folder = Path(folder) if folder is not None else run_folder(algo, variant, env_id, root)
        self.agents = load_agents(self.folder)
        self.evaluated = [a for a in self.agents if a.evaluation is not None and a.finished]

    @property
    def name(self) -> str:
        base = ALGORITHM_NAMES.get(self.algo, self.algo.upper())
        return base if self.variant is None else f"{base} ({self.variant})"

    @property
    def eval_means(self) -> np.ndarray:
        return np.array([a.eval_mean for a in self.evaluated])

    def episode_returns(self) -> np.ndarray:
        """[agents, evaluation episodes]: the returns of every evaluated agent's episodes."""
        return np.array([a.eval_returns for a in self.evaluated])

    def describe_agents(self) -> str:
        """"5 agents (seeds 0-4)"."""
        n = len(self.evaluated)
        if n == 0:
            return "no evaluated agent"
        return f"{n} agent{'s' if n > 1 else ''} ({seeds_label(a.seed for a in self.evaluated)})"

    # -- statistics over agents ----------------------------------------------------------------

    def mean_interval(self, reps: int = stats.INTERVAL_REPS, seed: int = 0):
        """Mean of the agents' evaluation means, and its 95% bootstrap interval over agents."""
        means = self.eval_means
        replicates = stats.stratified_bootstrap(lambda b: b.mean(axis=(1, 2)), means[:, None],
                                                reps, seed)
        low, high = stats.percentile_interval(replicates)
        return float(means.mean()), float(low), float(high)

    def iqm_interval(self, reps: int = stats.INTERVAL_REPS, seed: int = 0):
        """IQM over all evaluation episodes of all agents, and its 95% interval over agents."""
        return stats.iqm_interval(self.episode_returns(), reps=reps, seed=seed)

    def ma_curves(self, window: int = 50) -> np.ndarray:
        """[agents, episodes]: every evaluated agent's moving average, cut to the shortest run."""
        length = min(len(a.metrics) for a in self.evaluated)
        return np.array([moving_average(a.metrics["return"], window)[:length]
                         for a in self.evaluated])

    def raw_curves(self) -> np.ndarray:
        length = min(len(a.metrics) for a in self.evaluated)
        return np.array([a.metrics["return"].to_numpy()[:length] for a in self.evaluated])

    # -- what the chapters show ----------------------------------------------------------------

    def agents_table(self, random_level: float, window: int = 50) -> pd.DataFrame:
        """One row per agent: evaluation, how its training curve went, what it cost."""
        rows = []
        for a in self.agents:
            m = a.metrics
            ma = moving_average(m["return"], window)
            crossing = first_full_window(m, random_level, window)
            rows.append({
                "seed": a.seed,
                "eval mean": a.eval_mean,
                "eval std (episodes)": None if a.evaluation is None else a.evaluation["std"],
                f"best MA {window}": ma.max(),
                "at episode": int(m["episode"].iloc[int(np.argmax(ma))]),
                f"last {window} training episodes": m["return"].tail(window).mean(),
                "beats random from episode": None if crossing is None else int(crossing["episode"]),
                "episodes": len(m),
                "env steps": int(m["env_steps"].iloc[-1]),
                "train minutes": m["wall_seconds"].iloc[-1] / 60,
                "commit": (a.provenance.get("git_commit") or "")[:7],
                "note": "" if a.finished and a.evaluation else
                        ("not finished" if not a.finished else "not evaluated"),
            })
        table = pd.DataFrame(rows)
        return table.set_index("seed") if len(table) else table

    def plot(self, random_level: float, random_label: str, window: int = 50, extra: str | None = None,
             extra_label: str | None = None, log_extra: bool = False, ax=None):
        """Every agent's moving average (faint) and their mean with a 95% band (the report's
        Figures 4-7), each agent's evaluation as a marker; with `extra`, a second panel of that
        metrics column (SAC's alpha, PPO's log std) for every agent."""
        import matplotlib.pyplot as plt
        import seaborn as sns

        if not self.evaluated:
            return None
        color = ALGORITHM_COLORS.get(self.algo, sns.color_palette()[0])
        if ax is None:
            fig, axes = plt.subplots(1, 2 if extra else 1, figsize=(12 if extra else 9, 4.2),
                                     squeeze=False)
            ax = axes[0, 0]
        else:
            fig, axes = ax.figure, None
        ma = self.ma_curves(window)
        episodes = np.arange(1, ma.shape[1] + 1)
        for curve in ma:
            ax.plot(episodes, curve, color=color, alpha=0.35, linewidth=0.9)
        mean, low, high = stats.mean_band(ma)
        ax.fill_between(episodes, low, high, color=color, alpha=0.2, linewidth=0,
                        label="95% band of the mean")
        ax.plot(episodes, self.raw_curves().mean(axis=0), color=color, alpha=0.3, linewidth=0.7)
        ax.plot(episodes, mean, color=color, linewidth=2.5,
                label=f"mean of {len(ma)} agents (MA {window})")
        ax.plot(np.full(len(self.evaluated), episodes[-1] + 8), self.eval_means, "D", color="black",
                markersize=4, label="each agent, evaluated")
        ax.axhline(random_level, color="tab:red", linestyle=":", linewidth=1, label=random_label)
        solved = SOLVED_RETURN.get(self.env_id)
        if solved is not None:
            ax.axhline(solved, color="grey", linestyle="--", linewidth=1, label=f"solved ({solved:g})")
        ax.set_xlabel("training episode")
        ax.set_ylabel("episode return")
        ax.set_title(f"{self.name} on {self.env_id}: {self.describe_agents()}")
        ax.legend(loc="upper left", fontsize=8)
        if extra and axes is not None:
            right = axes[0, 1]
            for a in self.evaluated:
                right.plot(a.metrics["episode"], a.metrics[extra], color=color, alpha=0.6,
                           linewidth=0.9)
            if log_extra:
                right.set_yscale("log")
            right.set_xlabel("training episode")
            right.set_ylabel(extra_label or extra)
            right.set_title(f"{self.name}: {extra_label or extra}, every agent")
        fig.tight_layout()
        return fig

    def summary(self, random_level: float, random_label: str, window: int = 50,
                reps: int = stats.INTERVAL_REPS) -> str:
        """A paragraph, in Markdown, on the agents against the report; true whatever they scored."""
        name, n = self.name, len(self.evaluated)
        if n == 0:
            return (f"No evaluated {name} agent is committed yet, so there is nothing of ours to "
                    "set beside the report here.")
        report_mean, report_std = REPORT_TABLE_1.get(self.algo, (None, None))
        means = self.eval_means
        episodes = {len(a.metrics) for a in self.evaluated}
        eval_episodes = {a.evaluation["episodes"] for a in self.evaluated}
        text = [f"{n} {name} agent{'s are' if n > 1 else ' is'} committed "
                f"({seeds_label(a.seed for a in self.evaluated)}), trained for "
                f"{' or '.join(map(str, sorted(episodes)))} episodes and evaluated over "
                f"{' or '.join(map(str, sorted(eval_episodes)))} deterministic episodes each."]
        if n < REPORT_AGENTS:
            text.append(f"The report's row rests on {REPORT_AGENTS} agents, so ours is less certain.")
        if n == 1:
            text.append(f"It evaluates at {means[0]:.1f}.")
        else:
            mean, low, high = self.mean_interval(reps=reps)
            text.append(f"Their evaluation means run from {means.min():.1f} to {means.max():.1f}. "
                        f"Their mean is {mean:.1f}, with a standard deviation of "
                        f"{means.std(ddof=1):.1f} between agents.")
            if report_mean is not None:
                inside = low <= report_mean <= high
                text.append(f"The report's row is {report_mean} ± {report_std}. A 95% bootstrap "
                            f"interval for our mean, drawing the agents again, is "
                            f"[{low:.1f}, {high:.1f}], and the report's mean lies "
                            + ("inside it: with this many agents our mean is consistent with the "
                               "report's." if inside else
                               f"{'below' if report_mean < low else 'above'} it."))
        if report_mean is not None and n == 1:
            text.append(f"The report's agents averaged {report_mean} ± {report_std}.")
        text.append(self._curve_sentences(random_level, random_label, window))
        above_peak = sum(a.eval_mean > moving_average(a.metrics["return"], window).max()
                         for a in self.evaluated)
        peak = self.ma_curves(window).mean(axis=0).max()
        text.append("The report says that for all its trained agents the average evaluated return "
                    f"exceeds the training peak (its Section 5). Here the mean evaluation, "
                    f"{means.mean():.1f}, lies {'above' if means.mean() > peak else 'below'} the "
                    f"peak of the mean moving average, {peak:.1f}"
                    + (f", and {_count(above_peak, n).lower() if above_peak in (0, n) else _count(above_peak, n)} "
                       f"evaluate{'s' if above_peak == 1 else ''} above the peak of "
                       f"{'its' if above_peak == 1 else 'their'} own curve." if n > 1 else "."))
        solved = SOLVED_RETURN.get(self.env_id)
        if solved is not None and n == 1:
            text.append(f"It {'reaches' if means[0] >= solved else 'does not reach'} the "
                        f"solved threshold of {solved:g}.")
        elif solved is not None:
            reached = int((means >= solved).sum())
            text.append(f"{_count(reached, n)} reach{'es' if reached == 1 else ''} the solved "
                        f"threshold of {solved:g} in evaluation.")
        return " ".join(text)

    def _curve_sentences(self, random_level: float, random_label: str, window: int) -> str:
        claims = REPORT_CURVES.get(self.algo, {})
        mean = self.ma_curves(window).mean(axis=0)
        peak = int(np.argmax(mean))
        parts = [f"The mean of the agents' {window}-episode moving averages peaked at "
                 f"{mean[peak]:.1f} in episode {peak + 1} and ended at {mean[-1]:.1f}"]
        if "peak" in claims:
            parts[-1] += f"; the report's peaked at about {claims['peak']}."
        elif "final" in claims:
            parts[-1] += f"; the report's ended near {claims['final']}."
        else:
            parts[-1] += "."
        curve = pd.DataFrame({"episode": np.arange(1, len(mean) + 1),
                              "return": self.raw_curves().mean(axis=0)})
        crossing = first_full_window(curve, random_level, window)
        report_crossing = claims.get("beats_random")
        if report_crossing is not None:
            report_crossing = f"about {report_crossing}"
        elif self.algo in ("ddpg", "td3", "sac"):
            report_crossing = f"at least {REPORT_OFF_POLICY_BEATS_RANDOM}"
        compare = "" if report_crossing is None else f" (the report's: {report_crossing})"
        if crossing is None:
            parts.append(f"No full {window}-episode window of the mean curve reached {random_label} "
                         f"({random_level:.1f}){compare}.")
        else:
            parts.append(f"The first full {window}-episode window of the mean curve to reach "
                         f"{random_label} ({random_level:.1f}) ends at episode "
                         f"{int(crossing['episode'])}{compare}.")
        return " ".join(parts)

    def table_1_row(self, reps: int = stats.INTERVAL_REPS, seed: int = 0) -> dict:
        """This algorithm's row of our Table 1, as numbers and as the strings it is shown with."""
        report = REPORT_TABLE_1.get(self.algo) if self.variant is None else None
        row = {"agents": len(self.evaluated), "mean": np.nan, "std": np.nan, "iqm": np.nan,
               "iqm low": np.nan, "iqm high": np.nan,
               "report mean": report[0] if report else np.nan,
               "report std": report[1] if report else np.nan}
        if self.evaluated:
            means = self.eval_means
            row.update(mean=means.mean(), std=means.std(ddof=1) if len(means) > 1 else np.nan)
            row["iqm"], row["iqm low"], row["iqm high"] = self.iqm_interval(reps=reps, seed=seed)
        row["difference"] = row["mean"] - row["report mean"]
        return row


def _count(k: int, n: int) -> str:
    """"All 5 agents", "3 of 5 agents" or "None of the 5 agents" (for n of 2 or more)."""
    if k == n:
        return f"All {n} agents"
    if k == 0:
        return f"None of the {n} agents"
    return f"{k} of {n} agents"


ALGORITHM_COLORS = {"random": "tab:red", "ddpg": "tab:blue", "ppo": "tab:green",
                    "td3": "tab:orange", "sac": "tab:purple"}


def random_baseline(env_id: str = DEFAULT_ENV_ID, root: str | Path = "results") -> tuple[float, str]:
    """The level a learning curve has to beat: our random agents' mean evaluation once they are
    committed, else the report's random row. Returns (level, how the text names it)."""
    runs = AlgorithmRuns("random", env_id=env_id, root=root)
    if runs.evaluated:
        return float(runs.eval_means.mean()), "our random agents' level"
    return REPORT_TABLE_1["random"][0], "the report's random agent's level"


# ---------------------------------------------------------------------------------------------
# The results part: every algorithm side by side
# ---------------------------------------------------------------------------------------------


def table_1_runs(env_id: str = DEFAULT_ENV_ID, root: str | Path = "results") -> list[AlgorithmRuns]:
    """The rows of Table 1 in the report's order: each algorithm with the report's settings, and
    after it each variant of TABLE_1_VARIANTS that has committed runs (a tuned preset, say)."""
    rows = []
    for algo in REPORT_TABLE_1:
        rows.append(AlgorithmRuns(algo, env_id=env_id, root=root))
        for variant in TABLE_1_VARIANTS:
            runs = AlgorithmRuns(algo, variant, env_id=env_id, root=root)
            if runs.agents:
                rows.append(runs)
    return rows


def table_1(rows: list[AlgorithmRuns], reps: int = stats.INTERVAL_REPS, seed: int = 0):
    """Our Table 1 as it is shown (strings), and the numbers behind it, one row per entry of `rows`."""
    numbers = pd.DataFrame({runs.name: runs.table_1_row(reps=reps, seed=seed) for runs in rows}).T
    shown = {}
    for name, row in numbers.iterrows():
        n = int(row["agents"])
        agents = str(n) if n >= REPORT_AGENTS else f"{n} of {REPORT_AGENTS}"
        if n == 0:
            ours, iqm, difference, agents = "no run committed yet", "–", "–", "0"
        else:
            ours = (f"{row['mean']:.1f} ± {row['std']:.1f}" if n > 1 else f"{row['mean']:.1f} (one agent)")
            iqm = f"{row['iqm']:.1f} [{row['iqm low']:.1f}, {row['iqm high']:.1f}]"
            difference = "–" if np.isnan(row["difference"]) else f"{row['difference']:+.1f}"
        report = ("–" if np.isnan(row["report mean"]) else
                  f"{row['report mean']:.1f} ± {row['report std']:.1f}")
        shown[name] = {"agents": agents, "mean ± std between agents": ours, "report's Table 1": report,
                       "difference of means": difference, "IQM [95% CI]": iqm}
    return pd.DataFrame(shown).T.rename_axis("agent"), numbers


def _steps_curve(agent: Agent, grid: np.ndarray, window: int) -> np.ndarray:
    return np.interp(grid, agent.metrics["env_steps"], moving_average(agent.metrics["return"], window))


def plot_training_curves(rows: list[AlgorithmRuns], random_runs: AlgorithmRuns, x: str = "episode",
                         window: int = 50, ax=None):
    """Figure 1: for each algorithm, the mean over its agents of the raw returns (thin) and of
    their moving average (thick) with a 95% band, and the random baseline; against training
    episodes, or with x="env_steps" against environment steps (each agent's moving average at
    the steps where its episodes ended, averaged on a common grid up to the shortest run)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(10, 5))
    for runs in rows:
        if not runs.evaluated:
            continue
        color = ALGORITHM_COLORS.get(runs.algo)
        label = f"{runs.name}, {len(runs.evaluated)} agent{'s' if len(runs.evaluated) > 1 else ''}"
        if x == "episode":
            xs = np.arange(1, runs.ma_curves(window).shape[1] + 1)
            curves = runs.ma_curves(window)
            ax.plot(xs, runs.raw_curves().mean(axis=0), color=color, alpha=0.3, linewidth=0.6)
        else:
            shortest = min(a.metrics["env_steps"].iloc[-1] for a in runs.evaluated)
            xs = np.linspace(0, shortest, 400)
            curves = np.array([_steps_curve(a, xs, window) for a in runs.evaluated])
        mean, low, high = stats.mean_band(curves)
        ax.fill_between(xs, low, high, color=color, alpha=0.18, linewidth=0)
        ax.plot(xs, mean, color=color, linewidth=2.2, label=f"{label} (MA {window})",
                linestyle="--" if runs.variant else "-")  # a variant (tuned): dashed, same colour
    if not random_runs.evaluated:
        level = REPORT_TABLE_1["random"][0]
        ax.axhline(level, color=ALGORITHM_COLORS["random"], linestyle=":", linewidth=1.2,
                   label=f"random, the report's Table 1 ({level})")
    solved = SOLVED_RETURN.get(rows[0].env_id) if rows else None
    if solved is not None:
        ax.axhline(solved, color="grey", linestyle="--", linewidth=1, label=f"solved ({solved:g})")
    ax.set_xlabel("training episode" if x == "episode" else "environment steps")
    ax.set_ylabel("episode return")
    ax.legend(loc="upper left", fontsize=8)
    return ax


def sample_efficiency(rows: list[AlgorithmRuns], levels=(250, 300), window: int = 50) -> pd.DataFrame:
    """Per agent: environment steps and wall time until its moving average first reaches each
    level (full windows, `first_full_window`), or "never"; and its training speed."""
    table = []
    for runs in rows:
        for a in runs.evaluated:
            row = {"agent": runs.name, "seed": a.seed}
            for level in levels:
                hit = first_full_window(a.metrics, level, window)
                row[f"steps to {level:g}"] = "never" if hit is None else f"{int(hit['env_steps']):,}"
                row[f"minutes to {level:g}"] = ("never" if hit is None else
                                               f"{hit['wall_seconds'] / 60:.0f}")
            last = a.metrics.iloc[-1]
            row["env steps per second"] = last["env_steps"] / last["wall_seconds"]
            row["trained on"] = (f"{a.provenance.get('host', {}).get('cpu', '?')}, "
                                 f"{a.config.get('torch_threads', '?')} thread")
            table.append(row)
    return pd.DataFrame(table).set_index(["agent", "seed"]) if table else pd.DataFrame()


def train_eval_gap(rows: list[AlgorithmRuns], window: int = 50) -> pd.DataFrame:
    """Per agent: the mean return of its last `window` training episodes, its deterministic
    evaluation, and the difference (evaluation minus training)."""
    table = [{"agent": runs.name, "seed": a.seed,
              f"last {window} training episodes": a.metrics["return"].tail(window).mean(),
              "evaluation": a.eval_mean,
              "evaluation − training": a.eval_mean - a.metrics["return"].tail(window).mean()}
             for runs in rows for a in runs.evaluated]
    return pd.DataFrame(table).set_index(["agent", "seed"]) if table else pd.DataFrame()


def _our_table_3_value(row: str, algo: str, config, act_dim: int):
    """The value of Table 3's `row` in minirl's `Config` defaults of `algo` (None: no such setting)."""
    c = config
    on_policy = algo == "ppo"
    hidden = (f"{'-'.join(map(str, c.hidden_sizes))} ({len(c.hidden_sizes)} layers)" if on_policy
              else f"{c.hidden_size}")
    budget = (f"{c.episodes} episodes" if c.total_steps is None else f"{c.total_steps:,} timesteps")
    values = {
        "actor learning rate": c.learning_rate if on_policy else getattr(c, "actor_lr", None),
        "critic learning rate": c.learning_rate if on_policy else getattr(c, "critic_lr", None),
        "alpha learning rate": getattr(c, "alpha_lr", None),
        "batch size": c.minibatch_size if on_policy else c.batch_size,
        "discount factor (γ)": c.gamma,
        "soft update rate (τ / β)": getattr(c, "tau", None),
        "entropy target": ((c.target_entropy if c.target_entropy is not None else -act_dim)
                           if algo == "sac" else None),
        "replay buffer size": getattr(c, "buffer_size", None),
        "noise std. dev. (σ)": getattr(c, "exploration_noise", None),
        "policy delay": (getattr(c, "policy_delay", None) if algo != "sac" else
                         c.critic_updates_per_step / c.actor_updates_per_step),
        "exploration noise decay rate": getattr(c, "noise_decay", None),
        "training start delay (steps)": getattr(c, "learning_starts", None),
        "hidden dimensions": hidden,
        "training duration": budget,
        "GAE (λ)": getattr(c, "gae_lambda", None),
        "clip ratio": getattr(c, "clip_ratio", None),
        "batch timesteps": getattr(c, "rollout_steps", None),
        "epochs per batch": getattr(c, "epochs", None),
    }
    return values[row]


def _table_3_text(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, int) or (isinstance(value, float) and value.is_integer() and abs(value) >= 1000):
        return f"{int(value):,}"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _same(ours, theirs) -> bool:
    if isinstance(ours, int | float) and isinstance(theirs, int | float):
        return bool(np.isclose(float(ours), float(theirs)))
    return str(ours) == str(theirs)


def table_3(env_id: str = DEFAULT_ENV_ID) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The report's Table 3 beside the defaults of each agent's `Config`.

    Returns (values, marks): `values` has a (report, minirl) pair of columns per algorithm;
    `marks` says per cell pair whether they agree ("" ), differ ("differs") or whether only one
    side gives a value ("report only", "minirl only").
    """
    from minirl import algorithms
    from minirl.envs import make_env, space_dims

    env = make_env(env_id)
    _, act_dim = space_dims(env)
    env.close()
    algos = list(next(iter(REPORT_TABLE_3.values())))
    values, marks = {}, {}
    for row, theirs_by_algo in REPORT_TABLE_3.items():
        values[row], marks[row] = {}, {}
        for algo in algos:
            config = algorithms.get(algo).Config()
            ours, theirs = _our_table_3_value(row, algo, config, act_dim), theirs_by_algo[algo]
            values[row][(ALGORITHM_NAMES[algo], "report")] = _table_3_text(theirs)
            values[row][(ALGORITHM_NAMES[algo], "minirl")] = _table_3_text(ours)
            if ours is None and theirs is None:
                mark = ""
            elif theirs is None:
                mark = "minirl only"
            elif ours is None:
                mark = "report only"
            else:
                mark = "" if _same(ours, theirs) else "differs"
            marks[row][ALGORITHM_NAMES[algo]] = mark
    values = pd.DataFrame(values).T
    values.columns = pd.MultiIndex.from_tuples(values.columns)
    return values.rename_axis("hyperparameter"), pd.DataFrame(marks).T


def improvement_table(rows: list[AlgorithmRuns], reps: int = stats.INTERVAL_REPS,
                      seed: int = 0) -> pd.DataFrame:
    """P(X > Y) with its 95% interval for neighbouring rows of Table 1 (each algorithm against
    the one before it, a variant against its algorithm), over agents' evaluation means."""
    pairs, previous, by_algo = [], None, {}
    for runs in rows:
        if not runs.evaluated:
            continue
        if runs.variant is None:
            if previous is not None:
                pairs.append((runs, previous))
            previous, by_algo[runs.algo] = runs, runs
        elif runs.algo in by_algo:
            pairs.append((runs, by_algo[runs.algo]))
    table = []
    for x, y in pairs:
        p, low, high = stats.improvement_interval(x.eval_means, y.eval_means, reps=reps, seed=seed)
        table.append({"X": x.name, "Y": y.name, "agents (X, Y)": f"{len(x.evaluated)}, {len(y.evaluated)}",
                      "P(X > Y)": p, "95% CI low": low, "95% CI high": high})
    return pd.DataFrame(table)


@dataclass
class AgentsSection:
    """What `show_agents` showed, for the chapter's text: the runs, the random baseline, a summary."""

    runs: AlgorithmRuns
    random_level: float
    random_label: str
    summary: str


AGENT_TABLE_FORMATS = {"eval mean": "{:.1f}", "eval std (episodes)": "{:.1f}", "best MA 50": "{:.1f}",
                       "last 50 training episodes": "{:.1f}", "beats random from episode": "{:.0f}",
                       "env steps": "{:,.0f}", "train minutes": "{:.0f}"}


def show_agents(algo: str, variant: str | None = None, env_id: str = DEFAULT_ENV_ID,
                root: str | Path = "results", extra: str | None = None, extra_label: str | None = None,
                log_extra: bool = False) -> AgentsSection:
    """The section of an algorithm's chapter on its committed agents (chapters 3-6): the figure
    of every agent's training curve and their mean (the report's Figures 4-7), the table of
    agents, and a summary paragraph against the report, returned for the chapter's text.

    Above the figure, a note when the agent file in the working tree is not the code that trained
    these runs (`minirl.code_identity`), with its diff and the command that trains the reader's
    version into the variant "mine"; below them, that variant's runs once they exist."""
    import matplotlib.pyplot as plt
    from IPython.display import display

    runs = AlgorithmRuns(algo, variant, env_id, root)
    level, label = random_baseline(env_id, root)
    mine = AlgorithmRuns(algo, MINE, env_id, root) if variant is None else None
    groups = [runs] + ([mine] if mine is not None and mine.agents else [])
    show_code_notice(algo, runs, mine=groups[1] if len(groups) > 1 else None)
    for group in groups:
        figure = group.plot(level, label, extra=extra, extra_label=extra_label, log_extra=log_extra)
        if figure is not None:
            plt.show()
        table = group.agents_table(level)
        if len(table):
            display(table.style.format(AGENT_TABLE_FORMATS, na_rep="–"))
    return AgentsSection(runs, level, label, runs.summary(level, label))


MINE = "mine"  # the variant a reader trains their edited agent into (`make sweep ... VARIANT=mine`)


def show_code_notice(algo: str, runs: AlgorithmRuns, mine: AlgorithmRuns | None = None) -> bool:
    """Display the note of `minirl.code_identity` when the working tree's agent file did not
    train `runs` (nothing otherwise); True when it did. `mine`: the reader's variant, if shown."""
    from IPython.display import HTML, display

    from minirl import code_identity

    if not runs.agents:
        return True
    results = runs.folder.parents[1]  # <results>/<env>/<algo>
    check = code_identity.check_runs(algo, [a.path for a in runs.agents], results)
    if not check.same:
        yours = (code_identity.check_runs(algo, [a.path for a in mine.agents], results)
                 if mine is not None else None)
        display(HTML(code_identity.notice_html(check, seeds="0", variant=MINE, yours=yours)))
    return check.same


def show_code_notices(rows: list[AlgorithmRuns]) -> None:
    """The results part's version: one note per algorithm whose agent file differs."""
    for runs in rows:
        show_code_notice(runs.algo, runs)


# ---------------------------------------------------------------------------------------------
# Tuning runs (variants named tune-<setting>, on tuning seeds 100 and up)
# ---------------------------------------------------------------------------------------------
TUNING_PREFIX = "tune-"
TUNING_SEEDS_FROM = 100  # settings are chosen on seeds >= 100; seeds 0-4 report the chosen one


def config_changes(algo: str, config: dict) -> dict:
    """The fields of a run's config that differ from the agent's defaults (the report's settings),
    leaving out where and how long it ran."""
    from minirl import algorithms

    defaults = algorithms.get(algo).Config()
    skip = {"seed", "run_dir", "checkpoint_every", "device", "torch_threads", "stop_after_episodes"}
    changes = {}
    for name, value in config.items():
        if name in skip or not hasattr(defaults, name):
            continue
        default = getattr(defaults, name)
        if (list(default) if isinstance(default, tuple) else default) != value:
            changes[name] = value
    return changes


def tuning_table(algo: str, env_id: str = DEFAULT_ENV_ID, root: str | Path = "results") -> pd.DataFrame:
    """Every committed tuning setting of `algo`: what it changes, on which seeds, and how its
    agents evaluated; the report's settings on the committed seeds 0-4 come first, for reference."""
    groups = [AlgorithmRuns(algo, env_id=env_id, root=root), *tuning_groups(algo, env_id, root)]
    rows = []
    for runs in groups:
        if not runs.evaluated:
            continue
        changes = config_changes(algo, runs.evaluated[0].config)
        means = runs.eval_means
        rows.append({"setting": runs.variant or "report's settings",
                     "changes": ", ".join(f"{k}={v}" for k, v in changes.items()) or "–",
                     "seeds": seeds_label(a.seed for a in runs.evaluated),
                     "agents": len(means), "mean": means.mean(),
                     "std between agents": means.std(ddof=1) if len(means) > 1 else np.nan,
                     "worst agent": means.min(), "each agent": ", ".join(f"{m:.0f}" for m in means)})
    return pd.DataFrame(rows).set_index("setting") if rows else pd.DataFrame()


def change_effects(algo: str, chain: list[tuple[str, str]], env_id: str = DEFAULT_ENV_ID,
                   root: str | Path = "results") -> str:
    """What each change of a chain buys: `chain` lists (variant, what it adds to the setting
    before it), starting from the report's settings. One Markdown bullet per change, with the mean
    of its agents, the difference to the last measured setting before it, and the spread between
    its agents (a difference smaller than the spread is within the luck of a few seeds)."""
    previous = AlgorithmRuns(algo, None, env_id, root)
    previous_label = "the report's settings"
    lines = []
    for variant, change in chain:
        runs = AlgorithmRuns(algo, variant, env_id, root)
        if not runs.evaluated:
            lines.append(f"- **{change}** (`{variant}`): no agent committed yet.")
            continue
        means = runs.eval_means
        against = (f", {means.mean() - previous.eval_means.mean():+.1f} against "
                   f"{previous_label} ({previous.eval_means.mean():.1f})" if previous.evaluated else "")
        spread = f"; std between its agents {means.std(ddof=1):.1f}" if len(means) > 1 else ""
        lines.append(f"- **{change}** (`{variant}`, {seeds_label(a.seed for a in runs.evaluated)}): "
                     f"{means.mean():.1f}{against}{spread}.")
        previous, previous_label = runs, f"`{variant}`"
    return "\n".join(lines)


TUNED = "tuned"  # the variant of the tuned preset's agents on seeds 0-4 (`--preset tuned`)


def tuning_groups(algo: str, env_id: str = DEFAULT_ENV_ID, root: str | Path = "results") -> list[AlgorithmRuns]:
    """Every committed tuning setting of `algo` (variants tune-*), in name order."""
    folders = sorted(run_folder(algo, None, env_id, root).parent.glob(f"{algo}_{TUNING_PREFIX}*"))
    return [AlgorithmRuns(algo, f.name[len(algo) + 1:], env_id, root) for f in folders]


def tuning_cost(algo: str, env_id: str = DEFAULT_ENV_ID, root: str | Path = "results") -> dict:
    """How much tuning lies behind the preset: settings tried, tuning runs, their CPU hours (each
    run trains on one thread, so its wall time is its CPU time)."""
    groups = [g for g in tuning_groups(algo, env_id, root) if g.evaluated]
    agents = [a for g in groups for a in g.evaluated]
    seconds = sum(float(a.metrics["wall_seconds"].iloc[-1]) for a in agents)
    return {"settings": len(groups), "runs": len(agents), "cpu_hours": seconds / 3600}


def steps_to(agent: Agent, level: float, window: int = 50) -> int | None:
    """Environment steps until the agent's full `window`-episode moving average first reaches
    `level` (None: never)."""
    hit = first_full_window(agent.metrics, level, window)
    return None if hit is None else int(hit["env_steps"])


def tuned_comparison(algo: str, env_id: str = DEFAULT_ENV_ID, root: str | Path = "results",
                     reps: int = stats.INTERVAL_REPS, seed: int = 0, window: int = 50) -> pd.DataFrame:
    """The report's settings against the tuned preset, both on seeds 0-4: the statistics of
    Table 1, how many agents pass 200 and 300, and the steps until each agent's moving average
    first reaches 300."""
    rows = {}
    for runs in (AlgorithmRuns(algo, None, env_id, root), AlgorithmRuns(algo, TUNED, env_id, root)):
        if not runs.evaluated:
            continue
        means, n = runs.eval_means, len(runs.evaluated)
        iqm, low, high = runs.iqm_interval(reps=reps, seed=seed)
        steps = [steps_to(a, 300, window) for a in runs.evaluated]
        reached = sorted(s for s in steps if s is not None)
        rows["report's settings" if runs.variant is None else f"preset {runs.variant!r}"] = {
            "agents": n,
            "mean ± std between agents": f"{means.mean():.1f} ± {means.std(ddof=1):.1f}" if n > 1
            else f"{means[0]:.1f}",
            "IQM [95% CI]": f"{iqm:.1f} [{low:.1f}, {high:.1f}]",
            "agents above 200": f"{int((means > 200).sum())} of {n}",
            "agents above 300": f"{int((means > 300).sum())} of {n}",
            f"reach MA {window} ≥ 300": f"{len(reached)} of {n}",
            "median steps to 300": f"{int(np.median(reached)):,}" if reached else "never",
            "each agent's steps to 300": ", ".join("never" if s is None else f"{s / 1000:.0f}k"
                                                   for s in steps),
        }
    return pd.DataFrame(rows).T


@dataclass
class TuningSection:
    """What `show_tuning` showed, for the chapter's text."""

    cost: dict
    report_settings: AlgorithmRuns
    tuned: AlgorithmRuns
    text: str


def show_tuning(algo: str, env_id: str = DEFAULT_ENV_ID, root: str | Path = "results",
                reps: int = stats.INTERVAL_REPS) -> TuningSection:
    """The tuned-preset section of an algorithm's chapter: every tuning setting tried (on tuning
    seeds), then, once they are committed, the tuned preset's five fresh agents against the
    report's settings, against environment steps, with the statistics of Table 1."""
    import matplotlib.pyplot as plt
    from IPython.display import display

    from minirl import algorithms
    from minirl.config import presets

    cost = tuning_cost(algo, env_id, root)
    table = tuning_table(algo, env_id, root)
    if len(table):
        display(table.style.format({"mean": "{:.1f}", "std between agents": "{:.1f}",
                                    "worst agent": "{:.1f}"}, na_rep="–"))
    base = AlgorithmRuns(algo, None, env_id, root)
    tuned = AlgorithmRuns(algo, TUNED, env_id, root)
    name = ALGORITHM_NAMES.get(algo, algo)
    settings, runs = cost["settings"], cost["runs"]
    text = [f"{settings} setting{' was' if settings == 1 else 's were'} tried on tuning seeds (from "
            f"{TUNING_SEEDS_FROM} up): {runs} tuning run{'' if runs == 1 else 's'}, "
            f"{cost['cpu_hours']:.1f} CPU hours of training, every one listed above."]
    if TUNED not in presets(algorithms.get(algo)):
        text.append(f"No {name} preset is chosen yet: `{TUNED}` is added to the agent file once a "
                    "setting has done well on three tuning seeds.")
        return TuningSection(cost, base, tuned, " ".join(text))
    if not tuned.evaluated:
        text.append(f"No agent of the tuned {name} preset is committed yet: it is trained on seeds "
                    f"0-4 with `make sweep ALGOS={algo} VARIANT={TUNED} SWEEP_ARGS=\"--preset "
                    f"{TUNED}\"`, and this section then shows them beside the report's settings.")
        return TuningSection(cost, base, tuned, " ".join(text))
    random_runs = AlgorithmRuns("random", env_id=env_id, root=root)
    _, ax = plt.subplots(figsize=(9, 4.2))
    plot_training_curves([base, tuned], random_runs, x="env_steps", ax=ax)
    ax.set_title(f"{name}: the report's settings and the tuned preset, seeds 0-4")
    plt.show()
    display(tuned_comparison(algo, env_id, root, reps=reps))
    means = tuned.eval_means
    text.append(f"The tuned preset's {tuned.describe_agents()} evaluate at {means.mean():.1f} on "
                f"average (from {means.min():.1f} to {means.max():.1f}), against "
                f"{base.eval_means.mean():.1f} with the report's settings on the same seeds."
                if base.evaluated and len(means) > 1 else
                f"The tuned preset's {tuned.describe_agents()} "
                f"{'evaluates' if len(means) == 1 else 'evaluate'} at {means.mean():.1f}.")
    return TuningSection(cost, base, tuned, " ".join(text))
