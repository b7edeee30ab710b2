"""Environment steps per second of each committed setting alone on a core: the report's
settings, the presets and the quick settings.

    python benchmarks/quick.py [--steps N] [--repeats R] [--only ALGO[:VARIANT],...]
                               [--results DIR] [--out FILE]
    python benchmarks/quick.py --steps 3000 --repeats 1 --out /tmp/quick.json   # smoke
    python benchmarks/quick.py --steps 2000 --repeats 1 --only ppo:tuned,td3:report --out /tmp/q.json

The settings (`committed_settings`): for every algorithm with committed agents on seeds 0-4, its
report settings (variant "report", no options) and each variant with agents on seeds 0-4 (the
presets, "tuned"), and every quick setting (tune-quick-*, the quick preset) with a committed run;
a variant's options are the learning settings its recorded config changes from the defaults.

Each setting trains its agent on BipedalWalker-v3, one torch thread, in a process of its own; the
settings are run in turn, R times over (A, B, C, A, B, C, ...), so that all see the same machine.
The rate is environment steps per training second between two episode ends, read from
metrics.csv (`rate`): for an off-policy agent from the first episode end after its learning start
over N more steps; for PPO, which learns from the start in rollouts, from its first episode end
over a whole number of rollouts (at least two), so that the window holds as many updates as
rollouts collected. Run it with nothing else on the machine: the book divides each agent's
environment steps by its setting's rate here to give the minutes it takes on one otherwise idle
core. The table, with each rate's ratio to the report's settings of the same algorithm (where
that was measured), is written as JSON (results/bench/quick.json by default).
"""

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import NamedTuple

import pandas as pd

from minirl.book.quick import REPORT, REPORTING_SEEDS
from minirl.provenance import provenance

TRAINED = ("ddpg", "td3", "sac", "ppo")  # the algorithms that learn (not "random")


class Setting(NamedTuple):
    """One setting to time: an algorithm, a variant name (the results folder's; "report" for the
    defaults) and the Config values it changes from the defaults."""

    algo: str
    variant: str
    changes: dict

    @property
    def options(self) -> list[str]:
        """The `minirl train` options that set `changes`."""
        def text(v):
            return ",".join(map(str, v)) if isinstance(v, (list, tuple)) else str(v)
        return [w for k, v in self.changes.items() for w in (f"--{k.replace('_', '-')}", text(v))]

    def config(self):
        """The agent's full Config under this setting."""
        from minirl import algorithms
        from minirl.config import config_from_dict

        return config_from_dict(algorithms.get(self.algo).Config, dict(self.changes))


def committed_settings(root: Path) -> list[Setting]:
    """Every setting timed, from the committed runs under `root` (minirl.rundir.committed_runs):
    for each algorithm with report-settings agents on seeds 0-4, its report settings (variant
    "report", no options) followed by each of its variants with agents on seeds 0-4 (the presets)
    and each of its quick settings (variant with "quick" in its name, any seeds), in path order.
    A variant's changes are those of its first seed's recorded config (book.quick.config_changes:
    learning settings only, not budgets or stop rules)."""
    from minirl import rundir
    from minirl.book.quick import config_changes

    seeds, first_runs = {}, {}
    for key in rundir.committed_runs(root):  # in path order: a group's first seed comes first
        if key.env_id == "BipedalWalker-v3" and key.algo in TRAINED:
            group = (key.algo, key.variant or REPORT)
            seeds.setdefault(group, set()).add(key.seed)
            first_runs.setdefault(group, key.path(root))

    def wanted(algo, variant):
        if variant == REPORT or set(REPORTING_SEEDS) <= seeds[(algo, variant)]:
            return True
        return "quick" in variant

    settings = []
    for algo in TRAINED:
        if set(REPORTING_SEEDS) <= seeds.get((algo, REPORT), set()) or any(
                a == algo and wanted(a, v) for a, v in first_runs):
            settings.append(Setting(algo, REPORT, {}))
        for (a, variant), run in first_runs.items():
            if a == algo and variant != REPORT and wanted(a, variant):
                config = rundir.RunDir(run).read_config()["config"]
                settings.append(Setting(algo, variant, config_changes(algo, config)))
    return settings


def select(settings: list[Setting], only: str | None) -> list[Setting]:
    """The settings `only` names ("ppo,td3:tuned": every setting of PPO, TD3's tuned preset);
    all of them without `only`. A name that matches nothing is an error."""
    if not only:
        return settings
    chosen = []
    for name in (n.strip() for n in only.split(",") if n.strip()):
        algo, _, variant = name.partition(":")
        hits = [s for s in settings if s.algo == algo and variant in ("", s.variant)]
        if not hits:
            known = ", ".join(f"{s.algo}:{s.variant}" for s in settings)
            raise SystemExit(f"--only {name}: no such committed setting (there are {known})")
        chosen += [s for s in hits if s not in chosen]
    return [s for s in settings if s in chosen]  # in the table's order


def window(metrics: pd.DataFrame, start: int, steps: int) -> tuple[pd.Series, pd.Series]:
    """The two episode ends a rate is measured between: the first at or past `start`
    environment steps, and the first at least `steps` further on (the last one if the run
    stopped short of that)."""
    after = metrics[metrics["env_steps"] >= start]
    if len(after) < 2:
        raise RuntimeError(f"fewer than two episodes ended past {start} environment steps: "
                           "give the run more steps")
    first = after.iloc[0]
    later = after[after["env_steps"] >= first["env_steps"] + steps]
    return first, (later.iloc[0] if len(later) else after.iloc[-1])


def rate(setting: Setting, steps: int, folder: Path) -> float:
    """Environment steps per training second of one short run of `setting` (see the module's
    docstring for the window measured)."""
    config = setting.config()
    run = folder / f"{setting.algo}-{setting.variant}"
    if setting.algo == "ppo":
        # No learning start: it learns after every rollout. The window starts at the first
        # episode end and spans `rollouts` whole rollouts (each a collection and an update);
        # two more rollouts leave room for the episode end that closes it.
        rollouts = max(2, math.ceil(steps / config.rollout_steps))
        start, span = 0, rollouts * config.rollout_steps
        total = (rollouts + 2) * config.rollout_steps
    else:
        # Past the learning start (learning_starts decisions: learning_starts x action_repeat
        # environment steps) every decision takes its updates; the rate is measured from there.
        start, span = config.learning_starts * config.action_repeat, steps
        total = start + steps + 2000  # room for the episode end that closes the window
    command = [sys.executable, "-m", "minirl.cli", "train", setting.algo, "--episodes", "100000",
               "--total-steps", str(total), "--run-dir", str(run), *setting.options]
    subprocess.run(command, check=True, capture_output=True)
    first, last = window(pd.read_csv(run / "metrics.csv"), start, span)
    return float((last["env_steps"] - first["env_steps"])
                 / (last["wall_seconds"] - first["wall_seconds"]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", default="results/bench/quick.json")
    parser.add_argument("--results", default="results", help="the committed runs")
    parser.add_argument("--only", default=None, metavar="ALGO[:VARIANT],...",
                        help="time only these settings (ppo: all of PPO's; td3:tuned: one)")
    args = parser.parse_args(argv)
    settings = select(committed_settings(Path(args.results)), args.only)
    rates: dict[tuple, list[float]] = {(s.algo, s.variant): [] for s in settings}
    with tempfile.TemporaryDirectory() as scratch:
        for repeat in range(args.repeats):
            for s in settings:
                folder = Path(scratch) / f"r{repeat}"
                folder.mkdir(exist_ok=True)
                rates[(s.algo, s.variant)].append(rate(s, args.steps, folder))
                print(f"{s.algo} {s.variant}: {rates[(s.algo, s.variant)][-1]:.0f} steps/s",
                      flush=True)
    changes = {(s.algo, s.variant): s.changes for s in settings}
    rows = []
    for (algo, variant), values in rates.items():
        base = rates.get((algo, REPORT))
        value = statistics.median(values)
        rows.append({"algo": algo, "variant": variant, "steps_per_s": value, "runs": values,
                     "ratio_to_report": value / statistics.median(base) if base else None,
                     "changes": changes[(algo, variant)]})
    print(pd.DataFrame(rows).drop(columns="runs").to_string(index=False))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"steps": args.steps, "repeats": args.repeats, "rows": rows,
                               "provenance": provenance()}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
