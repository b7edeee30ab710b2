"""`minirl check-results`: do the committed runs still come out of today's code?

    minirl check-results [ALGO ...] [--episodes N] [--results DIR] [--seed N]

For each algorithm with a committed run (seed 0 by default), the sweep trains the same config
again, with the run's own full budget (so that budget-dependent schedules such as PPO's
learning-rate annealing match) but stopped after N episodes (20 by default), into a scratch
folder. The first N rows of both metrics.csv files are then compared on every column but the wall
time: episode, env_steps, return, length (and the agent's extra columns). Exit status 0 when every
run reproduces, 1 when one does not.
"""

import argparse
import csv
import io
import shutil
import sys
from pathlib import Path

from minirl import algorithms, rundir
from minirl.errors import UserError
from minirl.sweep import LOCATION_FIELDS, RunSpec, run_key, run_sweep

ENV_ID = "BipedalWalker-v3"
SCRATCH = Path("build") / "check-results"


def _rows(path: Path, n: int) -> list[dict]:
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))[:n]
    return [{k: v for k, v in row.items() if k != "wall_seconds"} for row in rows]


def compare(committed: Path, fresh: Path, n: int) -> str:
    """'reproduces' or where the two runs' first `n` metrics rows part."""
    old, new = _rows(committed / rundir.METRICS, n), _rows(fresh / rundir.METRICS, n)
    if len(new) < n:
        return f"the new run stopped after {len(new)} episodes"
    for i, (a, b) in enumerate(zip(old, new, strict=False)):
        if a != b:
            diff = ", ".join(f"{k} {a.get(k)} vs {b.get(k)}" for k in a if a.get(k) != b.get(k))
            return f"differs from episode {i + 1} ({diff})"
    return f"reproduces ({n} of {n} rows identical)"


def specs_for(results: Path, algos: list[str], seed: int, episodes: int) -> tuple[list, dict]:
    specs, verdicts = [], {}
    for algo in algos:
        folder = results / ENV_ID / algo / f"seed{seed}"
        if not (folder / rundir.CONFIG).exists():
            verdicts[algo] = "no committed run"
            continue
        record = rundir.RunDir(folder).read_config()
        known = {f for f in algorithms.get(algo).Config.__dataclass_fields__}
        values = {k: v for k, v in record["config"].items() if k not in LOCATION_FIELDS}
        gone = sorted(set(values) - known)
        if gone:
            verdicts[algo] = f"cannot be rerun: the code no longer has {', '.join(gone)}"
            continue
        specs.append(RunSpec(algo, values, run_key(ENV_ID, algo, seed), eval_episodes=0,
                             stop_after_episodes=episodes))
    return specs, verdicts


def main(argv: list[str]) -> int:
    class Parser(argparse.ArgumentParser):
        def error(self, message):
            raise UserError(message)

    parser = Parser(prog="minirl check-results", description=__doc__.strip().splitlines()[0])
    parser.add_argument("algos", nargs="*", default=["random", "ddpg", "td3", "sac", "ppo"])
    parser.add_argument("--episodes", type=int, default=20, help="episodes compared (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="the committed seed rerun (default 0)")
    parser.add_argument("--results", default="results", help="the committed runs (results/)")
    args = parser.parse_args(argv)
    if args.episodes <= 0:
        raise UserError(f"--episodes must be positive, got {args.episodes}")
    for algo in args.algos:
        algorithms.get(algo)
    results = Path(args.results)
    specs, verdicts = specs_for(results, args.algos, args.seed, args.episodes)
    shutil.rmtree(SCRATCH, ignore_errors=True)
    log = io.StringIO()  # the sweep's own lines are kept out of the verdict table
    if specs:
        run_sweep(specs, SCRATCH, out=log)
    for spec in specs:
        committed = rundir.RunDir(results / spec.key).read_config()
        verdicts[spec.algo] = (compare(results / spec.key, SCRATCH / spec.key, args.episodes)
                               + f"; trained at {committed['provenance'].get('git_commit', '?')[:10]}")
    width = max(len(a) for a in verdicts)
    for algo in args.algos:
        print(f"{algo.ljust(width)}  {verdicts[algo]}")
    return 0 if all(v.startswith(("reproduces", "no committed run")) for v in verdicts.values()) \
        else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
