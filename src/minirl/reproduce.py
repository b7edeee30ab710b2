"""`minirl check-results`: do the committed runs still come out of today's code?

    minirl check-results [ALGO ...] [--episodes N] [--results DIR] [--seeds SPEC] [--env ENV]
                         [--variant NAME]

For each algorithm's committed runs (seed 0 by default), the sweep trains the same config
again, with the run's own full budget (so that budget-dependent schedules such as PPO's
learning-rate annealing match) but stopped after N episodes (20 by default), into a scratch
folder. The first N rows of both metrics.csv files are then compared on every column of the
committed file but the wall time: episode, env_steps, return, length (and the agent's extra
columns). A column the agent logs only since the run was trained (PPO's clip_fraction and
approx_kl) is not compared: the committed run has no values to compare it with. Exit status 0
when every run reproduces, 1 when one does not.

A run trained without the CPU settings (`minirl.cpu_settings`) reproduces bit for bit only on a
CPU like the one that trained it. Where its rerun differs and the CPU recorded in its provenance
is another model than this machine's, that may be the CPU rather than the code: its committed
policy is then evaluated again, with the seeds and episodes of its eval.json, and passes when the
mean return is within EVAL_TOLERANCE of the committed one (the agent file is not recorded as
verified: its training was not reproduced). The line says which of the two checks a run had.

A run that reproduces has the hash of the agent file that reproduced it recorded in
results/verified_code.json (`minirl.code_identity`): the chapters then count that file as the
run's code, so a refactor or a new preset does not make them say that their runs came from other
code. Commit the file after a check.

`--by-equivalence` (asked for, never automatic) verifies a refactor of the agent file on a CPU
where the run itself cannot be reproduced. For a run trained without the CPU settings on another
CPU whose rerun differs, when the working tree's agent file is not yet accepted for the run's
group (`minirl.code_identity`: its recorded hash or one in results/verified_code.json), the
newest version of the file in git history that is accepted is found, and the run's first N
episodes are trained again with it, here, with the same CPU settings (a copy of the package with
that file in it, first on PYTHONPATH of a subprocess, which checks that it imported the copy).
When its rows and those of the working tree's rerun are identical on every column the old rows
have, the working tree's bytes are accepted too (transitivity: B_old is the run's code, B_new
computes what B_old computes), recorded with "method" and "equivalent_to" saying how. Such a run
is not re-evaluated. A run with no accepted version in git history is refused (exit status 2).
"""

import dataclasses
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from minirl import algorithms, code_identity, cpu_settings, rundir
from minirl.envs import DEFAULT_ENV_ID
from minirl.errors import ArgumentParser, UserError
from minirl.provenance import cpu_model, now_utc
from minirl.sweep import (
    LOCATION_FIELDS,
    RunSpec,
    check_evaluation,
    check_variant,
    parse_seeds,
    run_key,
    run_name,
    run_sweep,
)

SCRATCH = Path("build") / "check-results"
# How far the mean return of a re-evaluation on another CPU may be from eval.json's. The policy's
# actions differ there in their last bits, and in a long episode such a difference can decide a
# fall: one episode of 100 changed by a fall moves the mean by about 1 to 3. Five allows a couple;
# other weights or other evaluation code move it by tens.
EVAL_TOLERANCE = 5.0


def _rows(folder: Path, n: int) -> list[dict]:
    rows = rundir.RunDir(folder).read_metrics()[:n]
    return [{k: v for k, v in row.items() if k != "wall_seconds"} for row in rows]


def compare(committed: Path, fresh: Path, n: int) -> str:
    """'reproduces' or where the two runs' first `n` metrics rows part, on the committed run's
    columns (a column added to the agent since it was trained is not in them)."""
    old, new = _rows(committed, n), _rows(fresh, n)
    new = [{k: v for k, v in row.items() if k in a} for row, a in zip(new, old, strict=False)]
    if len(old) < n:
        return f"cannot be compared: the committed metrics.csv has {len(old)} of the {n} rows"
    if len(new) < n:
        return f"the new run stopped after {len(new)} episodes"
    for i, (a, b) in enumerate(zip(old, new, strict=False)):
        if a != b:
            diff = ", ".join(f"{k} {a.get(k)} vs {b.get(k)}" for k in a if a.get(k) != b.get(k))
            return f"differs from episode {i + 1} ({diff})"
    return f"reproduces ({n} of {n} rows identical)"


def trained_elsewhere(provenance: dict) -> str | None:
    """The CPU model that trained a run without the CPU settings, where it is not this
    machine's (its training then cannot be rerun bit for bit here); None otherwise."""
    recorded = provenance.get("cpu_settings") or {}
    if any((recorded.get("settings") or {}).values()):
        return None  # trained with the settings: the same bits on any x86 CPU
    cpu = (provenance.get("host") or {}).get("cpu")
    return cpu if cpu and cpu != cpu_model() else None


def reevaluate(folder: Path) -> tuple[float, float]:
    """(the committed mean return, the mean of the committed policy evaluated again here, with
    eval.json's episodes, seed and action repeat)."""
    from minirl.evaluation import evaluate, load_run_policy

    check_evaluation(folder)
    committed = rundir.read_json(folder / rundir.EVAL)
    try:
        episodes, seed = int(committed["episodes"]), int(committed["seed"])
        repeat = int(committed.get("action_repeat", 1))
    except (KeyError, TypeError, ValueError):
        raise UserError(f"{folder / rundir.EVAL} does not say its episodes and seed") from None
    _, config, policy = load_run_policy(folder)
    result = evaluate(policy, committed.get("env_id", config.env_id), episodes=episodes,
                      seed=seed, progress=False, action_repeat=repeat)
    return float(committed["mean"]), result["mean"]


def specs_for(results: Path, env_id: str, algos: list[str], seeds: list[int],
              episodes: int, variant: str | None = None,
              elsewhere: dict | None = None) -> tuple[list, dict]:
    """The reruns of the committed runs, and a verdict for each run not rerun; a run trained
    without the CPU settings on another CPU also goes into `elsewhere` (name -> (key, its CPU)),
    to be re-evaluated if its rerun differs."""
    specs, verdicts = [], {}
    for algo in algos:
        for seed in seeds:
            key = run_key(env_id, algo, seed, variant)
            name, folder = run_name(key), results / key
            if not (folder / rundir.WEIGHTS).exists():
                verdicts[name] = "no committed run" if not (folder / rundir.CONFIG).exists() \
                    else "not finished"
                continue
            record = rundir.RunDir(folder).read_config()
            known = {f for f in algorithms.get(algo).Config.__dataclass_fields__}
            values = {k: v for k, v in record["config"].items() if k not in LOCATION_FIELDS}
            gone = sorted(set(values) - known)
            if gone:
                verdicts[name] = f"cannot be rerun: the code no longer has {', '.join(gone)}"
                continue
            cpu = trained_elsewhere(record.get("provenance") or {})
            if cpu is not None and elsewhere is not None:
                elsewhere[name] = (key, cpu)
            # Rerun with the CPU settings it trained with (none for the runs before them).
            environment = cpu_settings.environment_of(
                (record.get("provenance") or {}).get("cpu_settings"))
            specs.append(RunSpec(algo, values, key, eval_episodes=0, stop_after_episodes=episodes,
                                 cpu_environment=environment))
    return specs, verdicts


def record_reproduction(results: Path, spec: RunSpec, episodes: int, command: str,
                        **how) -> None:
    """Note in results/verified_code.json that the agent file of the fresh run reproduced it
    (`how`: further fields of the entry, e.g. the method of `--by-equivalence`)."""
    fresh = rundir.RunDir(SCRATCH / spec.key).read_config()["provenance"]
    name = code_identity.agent_file(spec.algo)
    code_identity.record_verified(results, spec.key, {
        "file": name, "sha256": fresh["code"][name], "commit": fresh.get("git_commit"),
        "git_dirty": fresh.get("git_dirty"), "episodes": episodes, "checked_utc": now_utc(),
        "command": command, **how})


# --- --by-equivalence: a refactor verified against an accepted version, on this CPU ------------
EQUIVALENCE_SCRATCH = Path("build") / "check-results-equivalence"
RERUN = "_rerun"  # `python -m minirl.reproduce _rerun ...`: the subprocess of `rerun_with`


@dataclasses.dataclass
class Accepted:
    """A version of the agent file in git history that a run's group accepts."""

    commit: str
    sha256: str
    data: bytes


def accepted_version(run: code_identity.RunCode) -> Accepted | None:
    """The newest version of the agent file in git history whose hash `run`'s group accepts (its
    recorded hash, or one check-results verified); None when there is none."""
    log = code_identity._git("log", "--format=%H", "--", f"src/minirl/{run.file}")
    for commit in (log or b"").decode().split():
        data = code_identity.file_at(commit, run.file)
        if data is not None and run.accepts(code_identity.sha256(data)):
            return Accepted(commit, code_identity.sha256(data), data)
    return None


def equivalence_plan(results: Path, specs: list, elsewhere: dict) -> dict[str, Accepted]:
    """For each run trained elsewhere whose group does not accept the working tree's agent
    file, the accepted version to compare it with; UserError where git history has none."""
    verified, plan = code_identity.read_verified(results), {}
    for spec in specs:
        if spec.name not in elsewhere:
            continue
        run = code_identity.run_code(results / spec.key, results, spec.algo, verified)
        if run.accepts(code_identity.working_tree_hash(spec.algo)):
            continue  # already accepted: nothing to verify
        accepted = accepted_version(run)
        if accepted is None:
            raise UserError(f"--by-equivalence: {spec.name} has no version of {run.file} in git "
                            "history that its group accepts (recorded or verified)")
        plan[spec.name] = accepted
    return plan


def rerun_with(accepted: Accepted, specs: list, scratch: Path) -> str | None:
    """Rerun `specs` into `scratch` with the agent file's bytes `accepted.data` instead of the
    working tree's: a copy of the package with that file, first on PYTHONPATH of a subprocess
    that runs the same sweep as check-results. None when done, else why not (one line)."""
    name = code_identity.agent_file(specs[0].algo)
    with tempfile.TemporaryDirectory(prefix="minirl-equivalence-") as tmp:
        package = Path(tmp) / "src" / "minirl"
        shutil.copytree(code_identity.PACKAGE, package,
                        ignore=shutil.ignore_patterns("__pycache__"))
        (package / name).write_bytes(accepted.data)
        paths = [str(package.parent), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
        environ = {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}
        request = {"package": str(package), "scratch": str(Path(scratch).resolve()),
                   "specs": [dataclasses.asdict(spec) for spec in specs]}
        done = subprocess.run([sys.executable, "-m", "minirl.reproduce", RERUN, json.dumps(request)],
                              cwd=tmp, env=environ, capture_output=True, text=True)
    if done.returncode != 0:
        lines = (done.stderr or done.stdout).strip().splitlines()
        return lines[-1] if lines else f"exit status {done.returncode}"
    for spec in specs:  # what the kernels imported, as their runs recorded it
        ran = rundir.RunDir(Path(scratch) / spec.key).read_config()["provenance"]["code"].get(name)
        if ran != accepted.sha256:
            return f"the rerun of {spec.name} ran {name} {str(ran)[:10]}, not {accepted.sha256[:10]}"
    return None


def rerun_main(argv: list[str]) -> int:
    """The subprocess of `rerun_with`: check that minirl is the copy, then rerun the specs."""
    import importlib

    request = json.loads(argv[0])
    package = Path(request["package"]).resolve()
    specs = [RunSpec(**spec) for spec in request["specs"]]
    for module in ("minirl", algorithms.MODULES[specs[0].algo]):
        loaded = Path(importlib.import_module(module).__file__).resolve().parent
        if loaded != package:
            print(f"{module} was imported from {loaded}, not from the copy {package}", file=sys.stderr)
            return 2
    log = io.StringIO()
    try:
        run_sweep(specs, Path(request["scratch"]), out=log)
    except Exception as exc:  # noqa: BLE001 (reported to the parent in one line)
        # The run's own error, as the sweep's FAILED line gives it (e.g. an accepted version that
        # calls a shared module as it was then, which today's package no longer matches).
        failed = [line.partition("FAILED ")[2].partition(": ")[2]  # after "FAILED <run>: "
                  for line in log.getvalue().splitlines() if "FAILED " in line]
        print(log.getvalue(), file=sys.stderr)
        why = failed[0] if failed else f"{type(exc).__name__}: {exc}".splitlines()[0]
        print(f"its rerun failed with today's other modules: {why}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str]) -> int:
    parser = ArgumentParser(prog="minirl check-results", description=__doc__.strip().splitlines()[0])
    parser.add_argument("algos", nargs="*", default=["random", "ddpg", "td3", "sac", "ppo"])
    parser.add_argument("--episodes", type=int, default=20, help="episodes compared (default 20)")
    parser.add_argument("--seeds", default="0", help="the committed seeds rerun, e.g. 0-4 (default 0)")
    parser.add_argument("--results", default="results", help="the committed runs (results/)")
    parser.add_argument("--env", default=DEFAULT_ENV_ID, help=f"their environment ({DEFAULT_ENV_ID})")
    parser.add_argument("--variant", help="the runs of a variant: results/ENV/ALGO_VARIANT/ (the "
                        "Hardcore recipe's is `--env BipedalWalkerHardcore-v3 --variant hardcore`)")
    parser.add_argument("--by-equivalence", action="store_true",
                        help="(never automatic) for a run trained without the CPU settings on "
                        "another CPU whose rerun differs, when your agent file is not yet accepted "
                        "for its group: rerun the newest accepted version of the file from git "
                        "history here too, and accept your file when both give the same first "
                        "episodes (recorded as equivalent_to; the run is not re-evaluated)")
    args = parser.parse_args(argv)
    if args.episodes <= 0:
        raise UserError(f"--episodes must be positive, got {args.episodes}")
    for algo in args.algos:
        algorithms.get(algo)
    check_variant(args.variant)
    _check_env(args.env)
    results = Path(args.results)
    if not results.is_dir():
        raise UserError(f"--results {results} is not a folder of committed runs")
    elsewhere: dict = {}
    specs, verdicts = specs_for(results, args.env, args.algos, parse_seeds(args.seeds), args.episodes,
                                args.variant, elsewhere)
    plan = equivalence_plan(results, specs, elsewhere) if args.by_equivalence else {}
    shutil.rmtree(SCRATCH, ignore_errors=True)
    shutil.rmtree(EQUIVALENCE_SCRATCH, ignore_errors=True)
    log = io.StringIO()  # the sweep's own lines are kept out of the verdict table
    if specs:
        run_sweep(specs, SCRATCH, out=log)
    command = " ".join(["minirl check-results", *argv])
    compared = {s.name: compare(results / s.key, SCRATCH / s.key, args.episodes) for s in specs}
    # The accepted versions to rerun: each one once, for every run that compares with it.
    todo = [s for s in specs if s.name in plan and not compared[s.name].startswith("reproduces")]
    reruns = {accepted.sha256: rerun_with(accepted, [s for s in todo if plan[s.name] == accepted],
                                          EQUIVALENCE_SCRATCH / accepted.sha256[:16])
              for accepted in {plan[s.name].sha256: plan[s.name] for s in todo}.values()}
    for spec in specs:
        committed = rundir.RunDir(results / spec.key).read_config()
        verdict = compared[spec.name]
        if verdict.startswith("reproduces"):
            record_reproduction(results, spec, args.episodes, command)
        elif spec.name in plan:
            accepted, (_, cpu) = plan[spec.name], elsewhere[spec.name]
            why = (f"its rerun {verdict}, as it was trained without the CPU settings on {cpu}, not "
                   f"this CPU ({cpu_model()}); your {code_identity.agent_file(spec.algo)} and "
                   f"{accepted.sha256[:10]} (accepted for its group, from commit "
                   f"{accepted.commit[:10]}), both rerun here")
            failed = reruns[accepted.sha256]
            same = None if failed else compare(EQUIVALENCE_SCRATCH / accepted.sha256[:16] / spec.key,
                                               SCRATCH / spec.key, args.episodes)
            if failed:
                verdicts[spec.name] = f"cannot be checked by equivalence: {why}: {failed}"
            elif same.startswith("reproduces"):
                record_reproduction(
                    results, spec, args.episodes, command,
                    method=f"equivalent to {accepted.sha256} on {cpu_model()}: the same first "
                           f"{args.episodes} episodes",
                    equivalent_to=accepted.sha256, equivalent_to_commit=accepted.commit)
                verdicts[spec.name] = (f"equivalent: {why}, give the same first {args.episodes} "
                                       f"episodes ({args.episodes} of {args.episodes} rows identical)")
            else:
                verdicts[spec.name] = f"not equivalent: {why}: yours {same}"
            continue
        elif spec.name in elsewhere:
            key, cpu = elsewhere[spec.name]
            committed_mean, again = reevaluate(results / key)
            within = abs(again - committed_mean) <= EVAL_TOLERANCE
            verdicts[spec.name] = (
                f"{'re-evaluates' if within else 'does not re-evaluate'}: its rerun {verdict}, "
                f"and it was trained without the CPU settings on {cpu}, not this CPU "
                f"({cpu_model()}), so its policy was evaluated again: mean {again:.3f} against "
                f"eval.json's {committed_mean:.3f} (tolerance {EVAL_TOLERANCE:g})")
            continue
        verdicts[spec.name] = (verdict + "; trained at "
                               + (committed["provenance"].get("git_commit") or "?")[:10])
    width = max(len(a) for a in verdicts)
    for name, verdict in verdicts.items():
        print(f"{name.ljust(width)}  {verdict}")
    fine = ("reproduces", "re-evaluates", "equivalent", "no committed run", "not finished")
    return 0 if all(v.startswith(fine) for v in verdicts.values()) else 1


def _check_env(env_id: str) -> None:
    """An environment id Gymnasium knows (a `module:Env` id, which would import a module, is
    refused here: committed runs use registered ids)."""
    import gymnasium

    try:
        if ":" in env_id:
            raise gymnasium.error.Error(env_id)
        gymnasium.spec(env_id)
    except gymnasium.error.Error:
        raise UserError(f"--env {env_id!r} is not a registered Gymnasium environment") from None


if __name__ == "__main__":
    sys.exit(rerun_main(sys.argv[2:]) if sys.argv[1:2] == [RERUN] else main(sys.argv[1:]))
