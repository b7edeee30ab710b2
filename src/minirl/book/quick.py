"""The quick walker: how soon each committed run walked, the tuning rule's verdict, and what an
algorithm gives per minute of CPU. Numbers and tables only; the chapter writes the sentences.

A run *walks* at the first episode where the mean environment return of the last 50 episodes
(the `until_return` window) reaches 300, BipedalWalker's "solved" line. Its *minutes to walk*
are the training seconds recorded in metrics.csv at that episode; on a machine shared by two
runs (one per core) they are the minutes of that core.
"""

import json
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from minirl import rundir, stats
from minirl.book import runs
from minirl.config import UNTIL_RETURN_WINDOW
from minirl.envs import DEFAULT_ENV_ID, SOLVED_RETURN

WALK_RETURN = SOLVED_RETURN[DEFAULT_ENV_ID]
TUNING_SEEDS = (100, 101, 102, 103, 104)  # five: three-seed tuning did not survive fresh seeds
REPORTING_SEEDS = (0, 1, 2, 3, 4)
QUICK_TUNING_PREFIX = "tune-quick"


@dataclass(frozen=True)
class Walk:
    """One run: whether, and after how many environment steps and training minutes, it walked."""

    seed: int
    walked: bool
    steps: int | None  # environment steps at the end of the episode that walked
    minutes: float | None  # training minutes at that episode
    episodes: int  # episodes trained
    total_steps: int
    total_minutes: float
    eval_mean: float | None  # the final policy's deterministic evaluation (100 episodes)
    eval_std: float | None
    eval_at_300: float | None  # share of evaluation episodes returning 300 or more
    steps_per_second: float  # environment steps per training second over the whole run
    peak: float | None = None  # the highest full-window moving average of training returns


def first_walk(returns: np.ndarray, level: float = WALK_RETURN,
               window: int = UNTIL_RETURN_WINDOW) -> int | None:
    """The index of the first episode whose full window's mean return reaches `level`."""
    if len(returns) < window:
        return None
    means = np.convolve(returns, np.ones(window) / window, mode="valid")
    hits = np.flatnonzero(means >= level)
    return int(hits[0]) + window - 1 if len(hits) else None


def walk_of(folder: Path, seed: int) -> Walk | None:
    """The Walk of the finished run in `folder` (None while it has no evaluation)."""
    folder = Path(folder)
    if not (folder / rundir.EVAL).is_file():
        return None
    metrics = pd.read_csv(folder / rundir.METRICS)
    evaluation = json.loads((folder / rundir.EVAL).read_text())
    returns = metrics["return"].to_numpy(float)
    at = first_walk(returns)
    wall = metrics["wall_seconds"].to_numpy(float)
    steps = metrics["env_steps"].to_numpy(int)
    eval_returns = np.asarray(evaluation["returns"], float)
    return Walk(seed=seed, walked=at is not None,
                steps=None if at is None else int(steps[at]),
                minutes=None if at is None else float(wall[at]) / 60,
                episodes=len(metrics), total_steps=int(steps[-1]),
                total_minutes=float(wall[-1]) / 60,
                eval_mean=float(evaluation["mean"]), eval_std=float(evaluation["std"]),
                eval_at_300=float(np.mean(eval_returns >= WALK_RETURN)),
                steps_per_second=float(steps[-1] / wall[-1]),
                peak=None if len(returns) < UNTIL_RETURN_WINDOW else float(np.convolve(
                    returns, np.ones(UNTIL_RETURN_WINDOW) / UNTIL_RETURN_WINDOW, mode="valid").max()))


@dataclass(frozen=True)
class Setting:
    """The runs of one variant (a setting tried, or the adopted preset) on a set of seeds."""

    algo: str
    variant: str
    changes: dict  # the Config values that differ from the agent's defaults
    walks: tuple[Walk, ...]

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(w.seed for w in self.walks)

    @property
    def walked(self) -> int:
        return sum(w.walked for w in self.walks)

    @property
    def all_walked(self) -> bool:
        return bool(self.walks) and self.walked == len(self.walks)

    def median(self, field: str) -> float | None:
        values = [getattr(w, field) for w in self.walks if w.walked]
        return float(statistics.median(values)) if values else None

    @property
    def slowest_minutes(self) -> float | None:
        values = [w.minutes for w in self.walks if w.walked]
        return max(values) if values else None

    @property
    def eval_mean(self) -> float:
        return float(np.mean([w.eval_mean for w in self.walks]))

    @property
    def core_hours(self) -> float:
        return sum(w.total_minutes for w in self.walks) / 60


# Budgets and stop rules every quick run shares (set by the sweep command, not the setting).
BUDGET_FIELDS = frozenset({"episodes", "total_steps", "until_return", "snapshot_every"})


def config_changes(algo: str, config: dict) -> dict:
    """The learning settings of a recorded config that differ from the agent's defaults
    (`minirl.book.runs.config_changes` without the budgets and stop rules)."""
    return {k: v for k, v in runs.config_changes(algo, config).items() if k not in BUDGET_FIELDS}


def setting(algo: str, variant: str, seeds, root: Path = Path("results"),
            env_id: str = DEFAULT_ENV_ID) -> Setting:
    """The finished runs of `algo`_`variant` on `seeds` under `root`."""
    group = runs.run_folder(algo, variant, env_id, root)  # `root` relative to the repository
    walks, changes = [], {}
    for seed in seeds:
        walk = walk_of(group / f"seed{seed}", seed)
        if walk is not None:
            walks.append(walk)
            changes = config_changes(algo, rundir.RunDir(group / f"seed{seed}").read_config()["config"])
    return Setting(algo, variant, changes, tuple(walks))


def tuning_settings(algo: str, root: Path = Path("results"), env_id: str = DEFAULT_ENV_ID) -> list[Setting]:
    """Every quick setting tried for `algo` on the tuning seeds, in the order of their names."""
    return [setting(algo, variant, TUNING_SEEDS, root, env_id)
            for variant in runs.committed_variants(algo, QUICK_TUNING_PREFIX, env_id, root)]


def idle_minutes(s: Setting, rates: dict[str, float]) -> float | None:
    """The median minutes to walk of a setting on one otherwise idle core: its median steps to
    walk divided by its steps per second measured alone (`rates`, by variant; benchmarks/quick.py)."""
    steps, rate = s.median("steps"), rates.get(s.variant)
    return None if steps is None or rate is None else steps / rate / 60


def verdict(settings: list[Setting], rates: dict[str, float]) -> Setting | None:
    """The tuning rule, fixed before the runs: a setting is adopted only if all five tuning seeds
    walk; among those, the lowest median minutes to walk on an idle core wins. None when no
    setting qualifies (or a qualifying setting's rate alone has not been measured). The same rule
    holds for TD3 and SAC. A setting's seeds are trained in order (100, 101, ...), and once one of
    them has not walked the setting cannot be adopted, so its remaining seeds may be left
    untrained; the chapter lists each setting with the seeds it has."""
    qualified = [s for s in settings if len(s.walks) == len(TUNING_SEEDS) and s.all_walked]
    if not qualified or any(idle_minutes(s, rates) is None for s in qualified):
        return None
    return min(qualified, key=lambda s: idle_minutes(s, rates))


def bench_rates(path: Path = Path("results/bench/quick.json"), algo: str | None = "td3") -> dict:
    """{variant: environment steps per second alone} of `algo` from benchmarks/quick.py's table;
    with algo=None, those of every algorithm, {(algo, variant): steps per second} (variant
    "report" for the report's settings). A preset whose own agents were not timed trains at the
    rate of the tuning setting it adopted (its [NAME.tuning] `chosen`, value for value:
    tests/test_presets.py checks it), so it gets that rate under its own name. Empty while the
    table has not been written. A relative `path` is relative to the repository, as the results
    roots are (chapters run in chapters/)."""
    from minirl import algorithms
    from minirl.config import preset_records

    path = Path(path) if Path(path).is_absolute() else rundir.repo_root() / path
    if not path.is_file():
        return {}
    rows = json.loads(path.read_text())["rows"]
    rates = {(r["algo"], r["variant"]): float(r["steps_per_s"]) for r in rows}
    for a in {a for a, _ in rates}:
        for name, record in preset_records(algorithms.get(a)).items():
            chosen = record.get("tuning", {}).get("chosen")
            if (a, chosen) in rates and (a, name) not in rates:
                rates[(a, name)] = rates[(a, chosen)]
    if algo is None:
        return rates
    return {variant: rate for (a, variant), rate in rates.items() if a == algo}


def settings_table(settings: list[Setting], rates: dict[str, float]) -> pd.DataFrame:
    """One row per setting: what it changes, seeds walked, median minutes to walk on an idle
    core, median and slowest training minutes to walk as recorded (on a shared machine), median
    steps to walk, the final policies' mean evaluation and the core-hours spent."""
    rows = []
    for s in settings:
        rows.append({"setting": s.variant,
                     "changes": ", ".join(f"{k}={v}" for k, v in s.changes.items()),
                     "walked": f"{s.walked} of {len(s.walks)}",
                     "median idle-core min to walk": idle_minutes(s, rates),
                     "median min to walk (recorded)": s.median("minutes"),
                     "slowest min": s.slowest_minutes,
                     "median steps to walk": s.median("steps"),
                     "eval mean": s.eval_mean,
                     "core-hours": s.core_hours})
    return pd.DataFrame(rows).set_index("setting")


def walks_table(s: Setting) -> pd.DataFrame:
    """One row per run of a setting."""
    return pd.DataFrame([{"seed": w.seed, "walked": w.walked, "steps to walk": w.steps,
                          "minutes to walk": w.minutes, "eval mean": w.eval_mean,
                          "eval std": w.eval_std, "eval episodes >= 300": w.eval_at_300,
                          "steps/s": w.steps_per_second} for w in s.walks]).set_index("seed")


def ranked_steps(s: Setting) -> np.ndarray:
    """Each run's environment steps to walk, a run that never walked ranked after every run that
    did (as infinitely many steps): the order a rank test needs, with nothing invented."""
    return np.array([w.steps if w.walked else np.inf for w in s.walks], dtype=float)


def compare_with(mine: Setting, ours: Setting) -> tuple[pd.DataFrame, float]:
    """Your runs' steps to walk beside the committed agents', seed by seed, and the two-sided
    exact Mann-Whitney p-value of the two groups' steps to walk (runs that never walked rank
    last): how often a split at least this uneven comes from exchangeable runs."""
    table = pd.DataFrame({"your steps to walk": pd.Series({w.seed: w.steps for w in mine.walks}),
                          "committed steps to walk": pd.Series({w.seed: w.steps for w in ours.walks})})
    table.index.name = "seed"
    return table, stats.mann_whitney_p_value(ranked_steps(mine), ranked_steps(ours))


def smallest_p_value(n_mine: int, n_ours: int) -> float:
    """The smallest two-sided p-value a rank test of `n_mine` runs against `n_ours` can give:
    every one of one group's runs ahead of every one of the other's, 2 / C(n_mine + n_ours, n_mine)."""
    return 2 / math.comb(n_mine + n_ours, n_mine)


# ---------------------------------------------------------------------------------------------
# Return per minute of CPU: every setting's agents against minutes of one idle core
# ---------------------------------------------------------------------------------------------

REPORT = "report"  # the variant name of the report's settings (the folder without a suffix)
MINUTE_MARKS = (5, 10, 20, 40)
EVALUATION, TRAINING_AVERAGE = "evaluation", "training average"


def setting_rate(rates: dict, algo: str, variant: str | None) -> float:
    """The environment steps per second alone of `algo` `variant` in `rates` ({(algo, variant):
    rate}, bench_rates(algo=None)); variant None or "report" is the report's settings. A
    setting whose rate has not been measured is an error: its minutes would be invented."""
    key = (algo, variant or REPORT)
    if key not in rates:
        raise KeyError(f"no rate alone for {algo} {variant or REPORT}: time it with "
                       f"benchmarks/quick.py (measured: {', '.join(' '.join(k) for k in rates) or 'none'})")
    return float(rates[key])


def run_curve(folder: Path, window: int = UNTIL_RETURN_WINDOW) -> pd.DataFrame:
    """One finished run's return against its environment steps: columns env_steps, return,
    episodes (evaluation episodes behind each value; 0 for a training average) and source.

    Where the run has snapshot evaluations (snapshots-eval.json: each snapshot's mean return
    over its deterministic episodes, 20), those, ended by the final policy's evaluation
    (eval.json, 100 episodes) at the run's last step in place of any snapshot there; source
    "evaluation". Otherwise the mean training return of the last `window` episodes at each
    episode end, full windows only (none before episode `window`); source "training average"."""
    folder = Path(folder)
    metrics = pd.read_csv(folder / rundir.METRICS)
    last = int(metrics["env_steps"].iloc[-1])
    snapshots = folder / rundir.SNAPSHOTS_EVAL
    if snapshots.is_file():
        record = json.loads(snapshots.read_text())
        points = [(int(s["env_steps"]), float(s["mean"]), len(s["returns"]))
                  for s in record["snapshots"] if int(s["env_steps"]) < last]
        final = json.loads((folder / rundir.EVAL).read_text())
        points.append((last, float(final["mean"]), len(final["returns"])))
        curve = pd.DataFrame(points, columns=["env_steps", "return", "episodes"])
        curve["source"] = EVALUATION
        return curve
    ma = metrics["return"].rolling(window, min_periods=window).mean()
    full = ma.notna()
    return pd.DataFrame({"env_steps": metrics["env_steps"][full].to_numpy(int),
                         "return": ma[full].to_numpy(float), "episodes": 0,
                         "source": TRAINING_AVERAGE})


def minute_curves(algo: str, variant: str | None, seeds, rates: dict,
                  root: Path = Path("results"), env_id: str = DEFAULT_ENV_ID,
                  window: int = UNTIL_RETURN_WINDOW) -> pd.DataFrame:
    """Every finished run (one with eval.json) of `algo` `variant` on `seeds`: its return
    against minutes of one otherwise idle core, minutes = environment steps / the setting's steps
    per second alone (`rates`, {(algo, variant): steps/s}; see setting_rate) / 60. One row per
    point: algo, variant ("report" for the report's settings), seed, env_steps, minutes, return,
    episodes, source ("evaluation" or "training average", run_curve), and end_minutes (the minute
    the run stopped training)."""
    rate = setting_rate(rates, algo, variant)
    group = runs.run_folder(algo, None if variant in (None, REPORT) else variant, env_id, root)
    frames = []
    for seed in seeds:
        folder = group / f"seed{seed}"
        if not (folder / rundir.EVAL).is_file():
            continue
        curve = run_curve(folder, window)
        end = float(pd.read_csv(folder / rundir.METRICS)["env_steps"].iloc[-1]) / rate / 60
        curve.insert(0, "seed", seed)
        curve.insert(0, "variant", variant or REPORT)
        curve.insert(0, "algo", algo)
        curve.insert(4, "minutes", curve["env_steps"] / rate / 60)
        curve["end_minutes"] = end
        frames.append(curve)
    columns = ["algo", "variant", "seed", "env_steps", "minutes", "return", "episodes", "source",
               "end_minutes"]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=columns)


def _curves(curves) -> pd.DataFrame:
    return curves if isinstance(curves, pd.DataFrame) else pd.concat(list(curves), ignore_index=True)


def value_at(curve: pd.DataFrame, minute: float) -> float:
    """The return of one run at `minute`: its last value at or before it (a run that has stopped
    keeps its last value); NaN where its first value comes later."""
    before = curve[curve["minutes"] <= minute]
    return float(before["return"].iloc[-1]) if len(before) else float("nan")


def returns_after(curves, minutes=MINUTE_MARKS) -> pd.DataFrame:
    """What each setting gives after each of `minutes` of one idle core, from minute_curves (one
    frame, or several to concatenate). One row per setting, indexed by (algorithm, setting), in
    the order the curves come; columns: (source, ""), (agents, ""), (trained min, shortest /
    longest: the minutes its agents trained), then for each mark ("5 min", mean / min / max /
    agents): the mean, lowest and highest over its agents of the value at that mark
    (value_at), and how many agents have one there. Empty (NaN) where no agent has a value yet;
    an agent without one is left out of the mean, not counted as anything."""
    curves = _curves(curves)
    rows, index = [], []
    for (algo, variant), group in curves.groupby(["algo", "variant"], sort=False):
        runs_ = [run.sort_values("minutes") for _, run in group.groupby("seed", sort=True)]
        ends = [float(run["end_minutes"].iloc[0]) for run in runs_]
        row = {("source", ""): " and ".join(sorted(group["source"].unique())),
               ("agents", ""): len(runs_),
               ("trained min", "shortest"): min(ends), ("trained min", "longest"): max(ends)}
        for m in minutes:
            values = np.array([value_at(run, m) for run in runs_])
            values = values[~np.isnan(values)]
            label = f"{m:g} min"
            row[(label, "mean")] = float(values.mean()) if len(values) else np.nan
            row[(label, "min")] = float(values.min()) if len(values) else np.nan
            row[(label, "max")] = float(values.max()) if len(values) else np.nan
            row[(label, "agents")] = len(values)
        rows.append(row)
        index.append((algo, variant))
    if not rows:
        return pd.DataFrame()
    table = pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["algorithm", "setting"]))
    table.columns = pd.MultiIndex.from_tuples(table.columns)
    return table


def _linestyle(variant: str, seen: dict) -> str:
    """Solid for the report's settings, dashed for the tuned preset, dotted and dash-dot in turn
    for the others of one algorithm."""
    if variant == REPORT:
        return "-"
    if variant == "tuned":
        return "--"
    others = (":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)))
    seen[variant] = seen.get(variant, len(seen))
    return others[seen[variant] % len(others)]


def plot_minute_curves(curves, ax=None, marks=MINUTE_MARKS, xmax: float | None = None,
                       log_x: bool = False, points: int = 400):
    """For each setting of `curves` (minute_curves, one frame or several), each agent's return
    against minutes of one idle core (thin, as steps: a value holds until the next), and their
    mean (thick) where every agent has a value; an agent that stopped keeps its last value in the
    mean, as in returns_after. Colour by algorithm, line style by setting; the legend, outside the
    axes, names each setting with its agents and its source. The marks of returns_after are
    faint verticals; BipedalWalker's solved line is drawn. `xmax` cuts the minutes axis (at the
    longest agent's end by default); with `log_x` it is logarithmic, ticked at the marks and at
    their doublings. Returns the axes."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator

    from minirl.book.plots import ALGORITHM_COLORS

    curves = _curves(curves)
    if ax is None:
        _, ax = plt.subplots(figsize=(10, 5))
    right = xmax or float(curves["end_minutes"].max())
    grid = np.linspace(0, right, points)
    seen = {}
    for i, ((algo, variant), group) in enumerate(curves.groupby(["algo", "variant"], sort=False)):
        color = ALGORITHM_COLORS.get(algo, f"C{i}")
        style = _linestyle(variant, seen.setdefault(algo, {}))
        on_grid = []
        for _, run in group.groupby("seed", sort=True):
            run = run.sort_values("minutes")
            ax.plot(run["minutes"], run["return"], color=color, alpha=0.35, linewidth=0.8,
                    drawstyle="steps-post")
            on_grid.append([value_at(run, m) for m in grid])
        on_grid = np.array(on_grid)
        every = ~np.isnan(on_grid).any(axis=0) & (grid <= float(group["end_minutes"].max()))
        n = len(on_grid)
        source = " and ".join(sorted(group["source"].unique()))
        ax.plot(grid[every], on_grid[:, every].mean(axis=0), color=color, linewidth=2.2,
                linestyle=style, label=f"{algo} {variant}: mean of {n} agent{'s' if n > 1 else ''} ({source})")
    for m in marks:
        ax.axvline(m, color="grey", linewidth=0.6, alpha=0.4)
    ax.axhline(WALK_RETURN, color="grey", linestyle="--", linewidth=1,
               label=f"solved ({WALK_RETURN:g})")
    if log_x:
        ax.set_xscale("log")
        left = min(marks) / 2
        ax.set_xlim(left, right)
        ticks, t = [], float(min(marks))
        while t <= right:
            ticks.append(t)
            t *= 2
        ax.xaxis.set_major_locator(FixedLocator(sorted({*ticks, *marks})))
        ax.xaxis.set_minor_locator(FixedLocator([]))
    else:
        ax.set_xlim(0, right)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=10, steps=[1, 2, 5, 10]))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    ax.set_xlabel("minutes of one otherwise idle core")
    ax.set_ylabel("return")
    ax.set_title("Return against minutes of one idle core")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return ax
