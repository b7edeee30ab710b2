"""What the chapters use to show results: committed runs, learning curves, results tables.

Chapters import these so that every plot of a run looks the same and every number shown is read
from a run directory (its metrics.csv, eval.json and config.json), never typed in.
"""

import json
from pathlib import Path

import numpy as np
import pandas as pd

# The report's Table 1: mean and standard deviation of 100 deterministic evaluation episodes,
# over five agents per algorithm, each trained for 500 episodes. These are the published numbers
# we compare against; every other number in the book is computed by this repository's code.
REPORT_TABLE_1 = {
    "random": (-100.3, 0.9),
    "ddpg": (80.0, 180.6),
    "ppo": (227.3, 43.1),
    "td3": (262.5, 17.9),
    "sac": (312.2, 10.5),
}
# Two more of the report's published numbers about PPO, quoted in chapter 6.
REPORT_PPO_TABLE_3_STEPS = 80_000  # its Table 3 gives PPO "80,000 timesteps" of training
REPORT_PPO_FINAL_MA = 150  # its Section 5: PPO's 50-episode moving average ends near 150


def repo_root(start: Path | None = None) -> Path:
    """The repository root: the nearest folder above `start` (or the cwd) holding src/minirl,
    else the checkout this package was installed from (an editable install)."""
    here = Path(start or Path.cwd()).resolve()
    package_checkout = Path(__file__).resolve().parents[2]
    for folder in (here, *here.parents, package_checkout):
        if (folder / "pyproject.toml").exists() and (folder / "src" / "minirl").is_dir():
            return folder
    raise FileNotFoundError(f"no minirl repository above {here}")


def committed_run(algo: str, seed: int = 0, env_id: str = "BipedalWalker-v3") -> Path:
    """The folder of a committed run under results/ (it may not exist yet)."""
    return repo_root() / "results" / env_id / algo / f"seed{seed}"


def has_run(path: Path) -> bool:
    return (Path(path) / "metrics.csv").exists() and (Path(path) / "config.json").exists()


def load_metrics(path: Path) -> pd.DataFrame:
    return pd.read_csv(Path(path) / "metrics.csv")


def load_eval(path: Path) -> dict | None:
    file = Path(path) / "eval.json"
    return json.loads(file.read_text()) if file.exists() else None


def load_config(path: Path) -> dict:
    return json.loads((Path(path) / "config.json").read_text())


def glue_value(name: str, value) -> None:
    """Keep `value` for a chapter's text (the {glue:text} and {glue:md} roles of MyST-NB).

    A number is kept as a plain float, so that a format spec such as `:.1f` applies to it; a
    string or an IPython Markdown object is kept as it is.
    """
    from myst_nb import glue  # the book's notebook layer; only chapters call this

    keep = isinstance(value, str) or hasattr(value, "_repr_markdown_")
    glue(name, value if keep else float(value), display=False)


def moving_average(values, window: int = 50) -> np.ndarray:
    """Mean of the last `window` values at each point (fewer at the start), as in the report's plots."""
    return pd.Series(values).rolling(window, min_periods=1).mean().to_numpy()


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


def run_summary(path: Path) -> dict:
    """One row about a run: episodes, env steps, wall time, evaluation mean and std, commit."""
    metrics = load_metrics(path)
    config = load_config(path)
    evaluation = load_eval(path)
    last = metrics.iloc[-1]
    return {
        "algorithm": config["algo"],
        "seed": config["config"]["seed"],
        "episodes": int(last["episode"]),
        "env steps": int(last["env_steps"]),
        "train minutes": round(float(last["wall_seconds"]) / 60, 1),
        "eval mean": None if evaluation is None else round(evaluation["mean"], 1),
        "eval std": None if evaluation is None else round(evaluation["std"], 1),
        "eval episodes": None if evaluation is None else evaluation["episodes"],
        "commit": (config.get("provenance", {}).get("git_commit") or "")[:10],
    }


SEEDS_SUMMARY_ROW = "over seeds: mean, std of the means"


def committed_seeds(algo: str, seeds=range(10), env_id: str = "BipedalWalker-v3") -> pd.DataFrame:
    """run_summary of every committed, evaluated run of `algo` among `seeds`, one row per seed.

    With its last line, the mean and the standard deviation of the evaluation means: the spread
    between agents, the quantity the report's Table 1 gives for its five.
    """
    summaries = (run_summary(path) for path in (committed_run(algo, s, env_id) for s in seeds)
                 if has_run(path))
    rows = [summary for summary in summaries if summary["eval mean"] is not None]
    table = pd.DataFrame(rows, columns=["seed", "eval mean", "eval std", "episodes", "env steps",
                                        "train minutes", "commit"]).set_index("seed")
    if len(table) >= 2:
        table.loc[SEEDS_SUMMARY_ROW] = {"eval mean": table["eval mean"].mean(),
                                        "eval std": table["eval mean"].std()}
    return table


def seed_means(table: pd.DataFrame) -> pd.Series:
    """The evaluation mean of each seed in a `committed_seeds` table, without its summary row."""
    return table["eval mean"].drop(SEEDS_SUMMARY_ROW, errors="ignore")


def seeds_sentence(table: pd.DataFrame, report_mean: float, report_std: float) -> str:
    """One sentence on a `committed_seeds` table: the range, mean and spread of its seeds' means."""
    means = seed_means(table)
    if len(means) == 0:
        return "No evaluated run is committed yet."
    if len(means) == 1:
        return "Only one seed is committed so far, so there is no spread between agents to show."
    return (f"Over {len(means)} seeds the evaluation means run from {means.min():.1f} to "
            f"{means.max():.1f}; their mean is {means.mean():.1f} with a standard deviation of "
            f"{means.std():.1f} between them, against the report's {report_mean} ± {report_std} "
            "over five agents.")


def chapter_run(algo: str, seed: int, use_committed: bool, live_episodes: int,
                env_id: str = "BipedalWalker-v3", run_dir: str | Path | None = None,
                **overrides) -> Path:
    """The run a chapter shows: the committed full run if asked for and present, else a live one.

    A live run trains `algo` for `live_episodes` episodes (with any Config `overrides`) into
    `run_dir`. By default a short run goes to a fresh temporary folder, so that two executions of
    one chapter (a book build and a test, say) never write into the same run; a full-budget run
    (the Config's default episodes or more) goes where `minirl train` would put it,
    runs/<env_id>/<algo>/seed<seed>, and resumes there if it was interrupted.
    """
    import tempfile

    from minirl import algorithms

    committed = committed_run(algo, seed, env_id)
    if use_committed and has_run(committed):
        return committed
    module = algorithms.get(algo)
    full_budget = live_episodes >= module.Config.episodes
    if run_dir is None and full_budget:
        run_dir = repo_root() / "runs" / env_id / algo / f"seed{seed}"
    elif run_dir is None:
        run_dir = Path(tempfile.mkdtemp(prefix=f"minirl-{algo}-seed{seed}-")) / "run"
    config = module.Config(env_id=env_id, seed=seed, episodes=live_episodes,
                           run_dir=str(run_dir), **overrides)
    return Path(module.train(config, resume=full_budget))


def display_path(path: Path) -> str:
    """`path` relative to the repository when it lies inside it (results/..., runs/...), else as is."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(repo_root()))
    except ValueError:
        return str(path)
