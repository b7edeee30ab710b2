"""`minirl sweep`: runs land with their executed notebooks, are skipped once finished, resume
after the sweep is killed, run on a Ray cluster joined by address, and refuse bad input."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import torch
from conftest import read_metrics, run_cli, without_wall
from safetensors.torch import load_file

from minirl.sweep import notebook_overrides, parse_seeds, progress_of

MINIRL = [sys.executable, "-m", "minirl.cli"]
TINY_OFF_POLICY = ["--env", "Pendulum-v1", "--hidden-size", "16", "--batch-size", "16",
                   "--learning-starts", "50"]


def sweep(results, *args, check=True, **kwargs):
    cmd = [*MINIRL, "sweep", *args, "--results", str(results), "--eval-episodes", "2"]
    result = subprocess.run(cmd, capture_output=True, text=True, **kwargs)
    if check:
        assert result.returncode == 0, result.stdout + result.stderr
    return result


def _snapshot(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    results = tmp_path_factory.mktemp("results")
    first = sweep(results, "td3,sac", "--seeds", "0-1", "--episodes", "3", *TINY_OFF_POLICY)
    return results, first


def test_a_sweep_lands_every_run_with_its_executed_notebook(swept):
    results, first = swept
    for algo in ("td3", "sac"):
        for seed in (0, 1):
            folder = results / "Pendulum-v1" / algo / f"seed{seed}"
            for name in ("config.json", "metrics.csv", "eval.json", "policy.safetensors",
                         "run.ipynb"):
                assert (folder / name).is_file(), f"{folder} lacks {name}"
            notebook = json.loads((folder / "run.ipynb").read_text())
            outputs = [o for c in notebook["cells"] if c["cell_type"] == "code"
                       for o in c.get("outputs", [])]
            assert any("image/png" in o.get("data", {}) for o in outputs), "no learning curve"
            assert len((folder / "run.ipynb").read_bytes()) < 1_000_000
            record = json.loads((folder / "config.json").read_text())
            assert record["provenance"]["sweep"]["ray"], "provenance lacks the Ray version"
            assert record["provenance"]["command"].startswith(f"minirl train {algo}")
            assert json.loads((folder / "eval.json").read_text())["episodes"] == 2
    assert "sweep finished" in first.stdout and "td3 seed0" in first.stdout


def test_the_same_sweep_again_skips_everything_and_rewrites_nothing(swept):
    results, _ = swept
    before = _snapshot(results)
    again = sweep(results, "td3,sac", "--seeds", "0-1", "--episodes", "3", *TINY_OFF_POLICY)
    assert again.stdout.count("skipped (finished)") == 4, again.stdout
    assert _snapshot(results) == before


def test_a_finished_run_with_another_config_is_refused_unless_a_variant_is_named(swept):
    results, _ = swept
    before = _snapshot(results)
    refused = sweep(results, "td3", "--seeds", "0", "--episodes", "3", *TINY_OFF_POLICY,
                    "--actor-lr", "0.01", check=False)
    assert refused.returncode == 2
    assert refused.stderr.startswith("minirl: error:") and "--variant" in refused.stderr
    assert _snapshot(results) == before


def test_check_results_reruns_a_run_and_records_the_code_that_reproduced_it(swept, tmp_path):
    from minirl import code_identity

    results = tmp_path / "results"
    shutil.copytree(swept[0], results)
    done = subprocess.run([*MINIRL, "check-results", "td3", "--env", "Pendulum-v1", "--seeds", "0",
                           "--episodes", "2", "--results", str(results)],
                          capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "td3 seed0  reproduces (2 of 2 rows identical)" in done.stdout
    verified = code_identity.read_verified(results)["Pendulum-v1/td3/seed0"]
    assert [e["sha256"] for e in verified] == [code_identity.working_tree_hash("td3")]
    assert verified[0]["episodes"] == 2 and verified[0]["command"].startswith("minirl check-results")


def _refactored_repository(tmp_path, swept, edit):
    """A git repository holding the package as committed (td3.py the bytes that trained the
    swept run), its td3.py then edited in the working tree by `edit`; and a copy of the swept
    td3 run as if trained without the CPU settings on another CPU, its first row changed as that
    CPU would have changed it, so that no rerun here reproduces it."""
    from minirl import code_identity, rundir

    repo = tmp_path / "repo"
    package = repo / "src" / "minirl"
    shutil.copytree(code_identity.PACKAGE, package, ignore=shutil.ignore_patterns("__pycache__"))
    git = ["git", "-C", str(repo), "-c", "user.name=test", "-c", "user.email=test@example.org"]
    for args in (["init", "-q"], ["add", "src"], ["commit", "-q", "-m", "the runs' code"]):
        subprocess.run([*git, *args], check=True, capture_output=True)
    td3 = package / "td3.py"
    old = code_identity.sha256(td3.read_bytes())
    td3.write_text(edit(td3.read_text()))
    results = tmp_path / "results"
    run = results / "Pendulum-v1" / "td3" / "seed0"
    shutil.copytree(swept[0] / "Pendulum-v1" / "td3" / "seed0", run)
    record = json.loads((run / rundir.CONFIG).read_text())
    assert record["provenance"]["code"]["td3.py"] == old
    record["provenance"]["cpu_settings"] = None
    record["provenance"]["host"]["cpu"] = "Another CPU (the one that trained the run)"
    rundir.write_json(run / rundir.CONFIG, record)
    lines = (run / rundir.METRICS).read_text().splitlines()
    header, first = lines[0].split(","), lines[1].split(",")
    first[header.index("return")] = str(float(first[header.index("return")]) + 1e-9)
    (run / rundir.METRICS).write_text("\n".join([lines[0], ",".join(first), *lines[2:]]) + "\n")
    return repo, results, old, code_identity.sha256(td3.read_bytes())


def _check_by_equivalence(repo, results):
    environ = {**os.environ, "PYTHONPATH": str(repo / "src")}
    return subprocess.run([*MINIRL, "check-results", "td3", "--env", "Pendulum-v1", "--seeds", "0",
                           "--episodes", "2", "--results", str(results), "--by-equivalence"],
                          capture_output=True, text=True, cwd=results.parent, env=environ)


def test_check_results_accepts_a_refactor_by_equivalence_with_the_runs_code(swept, tmp_path,
                                                                             monkeypatch):
    from minirl import code_identity

    repo, results, old, new = _refactored_repository(
        tmp_path, swept, lambda source: source + "\n# a comment: the same computation\n")
    done = _check_by_equivalence(repo, results)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "td3 seed0  equivalent: its rerun differs from episode 1" in done.stdout, done.stdout
    assert f"your td3.py and {old[:10]} (accepted for its group" in done.stdout
    assert "give the same first 2 episodes (2 of 2 rows identical)" in done.stdout
    entry, = code_identity.read_verified(results)["Pendulum-v1/td3/seed0"]
    assert entry["sha256"] == new and entry["file"] == "td3.py" and entry["equivalent_to"] == old
    assert entry["method"].startswith(f"equivalent to {old} on ")
    assert entry["method"].endswith(": the same first 2 episodes") and entry["episodes"] == 2
    monkeypatch.setattr(code_identity, "PACKAGE", repo / "src" / "minirl")
    assert code_identity.check_runs("td3", [results / "Pendulum-v1" / "td3" / "seed0"], results).same


def test_check_results_refuses_by_equivalence_a_change_of_what_is_computed(swept, tmp_path):
    from minirl import code_identity

    repo, results, old, _ = _refactored_repository(
        tmp_path, swept, lambda source: source.replace(".min(dim=0).values", ".max(dim=0).values", 1))
    done = _check_by_equivalence(repo, results)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "td3 seed0  not equivalent: its rerun differs from episode 1" in done.stdout, done.stdout
    assert ": yours differs from episode" in done.stdout
    assert code_identity.read_verified(results) == {}


def test_check_results_by_equivalence_needs_an_accepted_version_in_git_history(swept, tmp_path):
    repo, results, _, _ = _refactored_repository(tmp_path, swept, lambda source: source + "# x\n")
    shutil.rmtree(repo / ".git")
    done = _check_by_equivalence(repo, results)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == ("minirl: error: --by-equivalence: td3 seed0 has no version of td3.py in "
                           "git history that its group accepts (recorded or verified)\n")


def test_check_results_finds_a_variants_runs_in_their_own_folder(tmp_path):
    from minirl import reproduce, rundir

    run = tmp_path / "Pendulum-v1" / "td3_fast" / "seed0"
    run.mkdir(parents=True)
    (run / rundir.CONFIG).write_text(json.dumps({"algo": "td3", "config": {"seed": 0, "episodes": 3}}))
    (run / rundir.WEIGHTS).write_bytes(b"not read here")
    specs, verdicts = reproduce.specs_for(tmp_path, "Pendulum-v1", ["td3"], [0, 1], 2, "fast")
    assert [s.key for s in specs] == ["Pendulum-v1/td3_fast/seed0"]
    assert specs[0].name == "td3_fast seed0" and verdicts == {"td3_fast seed1": "no committed run"}
    assert reproduce.specs_for(tmp_path, "Pendulum-v1", ["td3"], [0], 2)[1] == {
        "td3 seed0": "no committed run"}  # without the variant: results/Pendulum-v1/td3/


def test_check_results_compares_only_the_columns_the_committed_run_has(tmp_path):
    from minirl import reproduce, rundir

    def metrics(name, header, rows):
        folder = tmp_path / name
        folder.mkdir()
        (folder / rundir.METRICS).write_text("\n".join([header, *rows]) + "\n")
        return folder

    # Trained before the agent logged clip_fraction and approx_kl; rerun by today's agent.
    committed = metrics("committed", "episode,env_steps,return,length,wall_seconds,log_std",
                        ["1,100,-5.0,100,1.0,0.0", "2,200,-4.0,100,2.0,0.0"])
    fresh = metrics("fresh", "episode,env_steps,return,length,wall_seconds,log_std,"
                    "clip_fraction,approx_kl",
                    ["1,100,-5.0,100,3.0,0.0,0.0,0.0", "2,200,-4.0,100,4.0,0.0,0.1,0.002"])
    assert reproduce.compare(committed, fresh, 2) == "reproduces (2 of 2 rows identical)"
    other = metrics("other", "episode,env_steps,return,length,wall_seconds,log_std,clip_fraction",
                    ["1,100,-5.0,100,3.0,0.0,0.0", "2,200,-4.5,100,4.0,0.0,0.1"])
    assert reproduce.compare(committed, other, 2) == "differs from episode 2 (return -4.0 vs -4.5)"
    lacking = metrics("lacking", "episode,env_steps,return,length,wall_seconds",
                      ["1,100,-5.0,100,3.0", "2,200,-4.0,100,4.0"])
    assert reproduce.compare(committed, lacking, 2).startswith("differs from episode 1 (log_std"), (
        "a column of the committed run that the rerun lacks is a difference")


def test_a_killed_sweep_resumes_every_run_exactly(tmp_path):
    # The tasks send their results to the driver every second here (5 s by default), so that the
    # kill after three episodes comes long before the twentieth.
    episodes, options = 20, ["--checkpoint-every", "1", *TINY_OFF_POLICY]
    results = tmp_path / "results"
    cmd = [*MINIRL, "sweep", "td3", "--seeds", "0-1", "--episodes", str(episodes), *options,
           "--results", str(results), "--eval-episodes", "2"]
    process = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True,
                               env={**os.environ, "MINIRL_SWEEP_SYNC_SECONDS": "1"})
    # The uninterrupted references train meanwhile: the sweep spends much of its time waiting
    # for Ray and its kernels to start.
    references = {seed: tmp_path / f"reference{seed}" for seed in (0, 1)}
    logs = {seed: tmp_path / f"reference{seed}.log" for seed in references}
    trainers = {}
    for seed, folder in references.items():
        with logs[seed].open("w") as log:  # the child keeps its own copy of the file
            trainers[seed] = subprocess.Popen(
                [*MINIRL, "train", "td3", "--seed", str(seed), "--episodes", str(episodes),
                 *options, "--run-dir", str(folder)], stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 240
    metrics = results / "Pendulum-v1" / "td3" / "seed0" / "metrics.csv"
    while time.monotonic() < deadline and process.poll() is None:
        if metrics.exists() and len(read_metrics(metrics.parent)) >= 3:
            break
        time.sleep(0.1)
    os.killpg(process.pid, signal.SIGKILL)  # the driver and every process it started
    process.wait()
    assert len(read_metrics(metrics.parent)) < episodes, "the sweep ended before the kill"
    assert not (metrics.parent / "policy.safetensors").exists()

    resumed = sweep(results, "td3", "--seeds", "0-1", "--episodes", str(episodes), *options)
    assert "resuming at episode" in resumed.stdout
    for seed, trainer in trainers.items():
        assert trainer.wait(timeout=240) == 0, logs[seed].read_text()
    for seed, reference in references.items():
        folder = results / "Pendulum-v1" / "td3" / f"seed{seed}"
        assert without_wall(read_metrics(folder)) == without_wall(read_metrics(reference))
        # The tensors, not the bytes: safetensors writes its metadata in no fixed order.
        ours, theirs = (load_file(str(f / "policy.safetensors")) for f in (folder, reference))
        assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)


def _descendants(pid: int) -> list[int]:
    """Every process below `pid` (from /proc: Ray's workers are its grandchildren)."""
    children = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


@pytest.mark.parametrize("target", ["kernel", "driver"])
def test_a_run_stopped_by_sigterm_keeps_the_checkpoint_of_the_signal_and_resumes_exactly(
        tmp_path, target):
    # No periodic checkpoint after the first, and no periodic send to the driver: all the results
    # can hold of the episodes trained is the checkpoint the run writes when SIGTERM reaches its
    # kernel, sent when the task ends. The signal goes to the kernel (as a scheduler would send
    # it) or to the sweep's driver, which passes it on; there, seed 1 waits behind seed 0 for the
    # one slot (--parallel 1) and must not start.
    episodes, options = 12, ["--checkpoint-every", "1000", *TINY_OFF_POLICY]
    seeds = "0" if target == "kernel" else "0-1"
    # The tasks' scratch folders, found through TMPDIR; short, since Ray's sockets go there too.
    results, scratch = tmp_path / "results", Path(tempfile.mkdtemp(prefix="sw", dir="/tmp"))
    cmd = [*MINIRL, "sweep", "td3", "--seeds", seeds, "--episodes", str(episodes), *options,
           "--results", str(results), "--eval-episodes", "2", "--parallel", "1"]
    process = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True, env={**os.environ, "TMPDIR": str(scratch),
                                    "MINIRL_SWEEP_SYNC_SECONDS": "3600"})
    try:
        deadline, signalled = time.monotonic() + 240, None
        while time.monotonic() < deadline and process.poll() is None:
            trained = list(scratch.glob("minirl-sweep-*/results/Pendulum-v1/td3/seed0/metrics.csv"))
            if trained and len(read_metrics(trained[0].parent)) >= 3:
                signalled = process.pid if target == "driver" else next(
                    pid for pid in _descendants(process.pid)
                    if b"ipykernel" in Path(f"/proc/{pid}/cmdline").read_bytes())
                os.kill(signalled, signal.SIGTERM)
                break
            time.sleep(0.2)
        assert signalled is not None, "the run did not get going in time"
        out, _ = process.communicate(timeout=240)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        shutil.rmtree(scratch, ignore_errors=True)
    # A signal to the driver ends it as a shell reports a signal: 128 + 15.
    assert process.returncode == (1 if target == "kernel" else 143), out
    assert "stopped (resumable)" in out, out
    folder = results / "Pendulum-v1" / "td3" / "seed0"
    assert len(read_metrics(folder)) >= 3, "the signal's checkpoint did not reach the results"
    assert not (folder / "policy.safetensors").exists()
    if target == "kernel":
        return  # what resumes is the same checkpoint either way: checked once, for the driver
    assert "seed1: not started" in out, out
    assert not (results / "Pendulum-v1" / "td3" / "seed1" / "metrics.csv").exists()

    resumed = sweep(results, "td3", "--seeds", seeds, "--episodes", str(episodes), *options)
    assert "resuming at episode" in resumed.stdout
    reference = tmp_path / "reference"
    subprocess.run([*MINIRL, "train", "td3", "--seed", "0", "--episodes", str(episodes), *options,
                    "--run-dir", str(reference)], check=True, capture_output=True)
    assert without_wall(read_metrics(folder)) == without_wall(read_metrics(reference))
    ours, theirs = (load_file(str(f / "policy.safetensors")) for f in (folder, reference))
    assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_sweep_joins_a_ray_cluster_by_address(tmp_path):
    port = _free_port()
    ray = Path(sys.executable).with_name("ray")
    env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
    head = subprocess.Popen([str(ray), "start", "--head", f"--port={port}",
                             "--node-ip-address=127.0.0.1", "--num-cpus=1",
                             "--include-dashboard=false", "--block"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.5)
        time.sleep(3)  # the head's raylet comes up after its GCS port
        result = sweep(tmp_path, "td3", "--seeds", "0", "--episodes", "2", *TINY_OFF_POLICY,
                       "--address", f"127.0.0.1:{port}", timeout=300)
        assert (tmp_path / "Pendulum-v1" / "td3" / "seed0" / "run.ipynb").is_file()
        assert "td3 seed0" in result.stdout
    finally:
        head.send_signal(signal.SIGTERM)  # `ray start --block` stops what it started
        head.wait(timeout=60)


@pytest.mark.parametrize("args, message", [
    (["nosuchalgo", "--seeds", "0"], "unknown algorithm"),
    (["td3", "--seeds", "4-1"], "--seeds"),
    (["td3", "--seeds", "x"], "--seeds"),
    (["td3", "--seeds", "0", "--no-such-field", "1"], "unrecognized arguments"),
    (["td3,ppo", "--seeds", "0", "--actor-lr", "1e-3"], "ppo has no hyperparameter actor_lr"),
    (["td3", "--seeds", "0", "--actor-lr", "fast"], "--actor-lr expects float"),
    (["td3", "--seeds", "0", "--gamma", "2"], "gamma must be in"),
    (["td3", "--seeds", "0", "--variant", "Bad Name"], "--variant"),
    (["td3", "--seeds", "0", "--env", "CartPole-v1"], "continuous"),
    (["td3", "--seeds", "0", "--address", "127.0.0.1:1"], "cannot reach a Ray cluster"),
    (["sac", "--seeds", "0", "--preset", "nope"], "no preset 'nope'"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message, capsys):
    # In this process (a new one costs seconds of imports), but for the unreachable cluster:
    # a failed connection may leave Ray's state behind.
    results = tmp_path / "results"
    if "--address" in args:
        result = sweep(results, *args, check=False)
        status, err = result.returncode, result.stderr
    else:
        status = run_cli("sweep", *args, "--results", results, "--eval-episodes", "2")
        err = capsys.readouterr().err
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("minirl: error:"), err
    assert message in lines[0]
    assert not results.exists(), "bad input wrote something"


def test_seed_specs():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0,3,7") == [0, 3, 7]
    assert parse_seeds("0 3 7") == [0, 3, 7]
    assert parse_seeds("0-2,9,1") == [0, 1, 2, 9]


def test_progress_ignores_a_half_written_row():
    text = "episode,env_steps,return,length,wall_seconds\n1,10,-5.0,10,0.5\n2,20,-3.0,10,1.0\n3,2"
    assert progress_of(text) == {"episodes": 2, "env_steps": 20, "ma50": -4.0, "wall": 1.0,
                                 "seconds_per_episode": 0.5, "seconds_per_step": 0.05}


def test_time_left_goes_at_the_pace_of_the_last_episodes_and_stops_at_either_budget():
    from minirl.sweep import Reporter, RunSpec

    # Ten short episodes (1 s each), then two of 10 s: the pace now is 10 s an episode.
    rows = [f"{i},{10 * i},-100.0,10,{i}.0" for i in range(1, 11)]
    rows += ["11,150,5.0,50,20.0", "12,200,6.0,50,30.0"]
    text = "episode,env_steps,return,length,wall_seconds\n" + "\n".join(rows) + "\n"
    info = progress_of(text, window=2)
    assert info["seconds_per_episode"] == 10.0 and info["seconds_per_step"] == 0.2
    by_episodes = RunSpec("td3", {"env_id": "Pendulum-v1", "seed": 0, "episodes": 18}, "k/td3/seed0")
    assert Reporter.time_left(by_episodes, 18, info) == ", about 1.0 min left"  # 6 x 10 s
    by_steps = RunSpec("td3", {"env_id": "Pendulum-v1", "seed": 0, "episodes": 1000,
                               "total_steps": 350}, "k/td3/seed0")
    assert Reporter.time_left(by_steps, 1000, info) == ", about 0.5 min left"  # 150 steps x 0.2 s


def test_every_config_value_reaches_the_run_notebook_as_itself():
    from papermill.translators import PythonTranslator

    from minirl import ppo
    from minirl.config import config_from_dict

    values = {"env_id": "Pendulum-v1", "seed": 0, "episodes": 3, "hidden_sizes": (256, 256),
              "fall_penalty": -10.0, "normalize_obs": False, "learning_rate": 1e-3}
    source = PythonTranslator.codify({"overrides": notebook_overrides(values)})
    namespace = {}
    exec(source, namespace)  # what the notebook's injected parameters cell does
    config = config_from_dict(ppo.Config, namespace["overrides"])
    assert config.hidden_sizes == (256, 256) and config.fall_penalty == -10.0
    assert config.normalize_obs is False and config.learning_rate == 1e-3
