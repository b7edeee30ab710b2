"""Killed runs resume exactly; Ctrl-C checkpoints and exits 130; divergence is caught."""

import os
import signal
import subprocess
import sys

import pytest
import torch
from conftest import TINY, read_metrics, wait_for_rows, without_wall

from minirl import rundir
from minirl.checkpoint import load_weights

MINIRL = [sys.executable, "-m", "minirl.cli"]


def _train_cmd(algo, run_dir, episodes, extra=()):
    return [*MINIRL, "train", algo, "--env", "Pendulum-v1", "--episodes", str(episodes),
            "--checkpoint-every", "2", "--run-dir", str(run_dir), *TINY[algo], *extra]


# The Hardcore recipe's training-only options, with a success threshold Pendulum's returns cross,
# so that the buffer both keeps and drops held-back episodes.
RECIPE = ("--fall-penalty", "-5", "--reward-scale", "5", "--keep-successes", "0.5",
          "--success-return", "-1300")


# One kill between two checkpoints (every second episode), so that the resume cuts metrics.csv
# back to the older one. Every agent's kill loop, with a checkpoint each episode, is in
# test_never_lose_a_run.py; here an off-policy agent, the on-policy one and the Hardcore recipe.
@pytest.mark.parametrize("algo, extra", [("sac", ()), ("ppo", ()), ("td3", RECIPE)],
                         ids=["sac", "ppo", "td3-hardcore-recipe"])
def test_sigkilled_run_resumes_exactly(algo, extra, tmp_path):
    episodes = 40 if algo == "ppo" else 7  # PPO is fast: give the kill time to land mid-run
    reference = tmp_path / "reference"
    subprocess.run(_train_cmd(algo, reference, episodes, extra), check=True, capture_output=True)

    killed = tmp_path / "killed"
    process = subprocess.Popen(_train_cmd(algo, killed, episodes, extra), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    wait_for_rows(killed, 3, process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert len(read_metrics(killed)) < episodes, "the run finished before it could be killed"
    subprocess.run(_train_cmd(algo, killed, episodes, [*extra, "--resume"]), check=True,
                   capture_output=True)

    rows = read_metrics(killed)
    assert [int(r["episode"]) for r in rows] == list(range(1, episodes + 1)), "gap or duplicate"
    assert without_wall(rows) == without_wall(read_metrics(reference))
    final = load_weights(killed / rundir.WEIGHTS)
    expected = load_weights(reference / rundir.WEIGHTS)
    assert all(torch.equal(final[k], expected[k]) for k in expected)


@pytest.mark.parametrize("algo", ["random", "tabular", "ddpg", "td3", "sac", "ppo"])
def test_same_seed_same_metrics(algo, tmp_path):
    for name in ("a", "b"):
        subprocess.run(_train_cmd(algo, tmp_path / name, 2), check=True, capture_output=True)
    assert without_wall(read_metrics(tmp_path / "a")) == without_wall(read_metrics(tmp_path / "b"))


def test_ctrl_c_checkpoints_and_exits_130(tmp_path):
    run = tmp_path / "run"
    process = subprocess.Popen(_train_cmd("td3", run, 50), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    wait_for_rows(run, 1, process)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "Traceback" not in err
    assert "--resume" in err
    finished = len(read_metrics(run))
    assert (run / rundir.CHECKPOINT).exists()
    subprocess.run(_train_cmd("td3", run, finished + 2, ["--resume"]), check=True,
                   capture_output=True)
    assert [int(r["episode"]) for r in read_metrics(run)] == list(range(1, finished + 3))


def test_divergence_stops_with_a_clear_message_and_keeps_the_checkpoint(tmp_path):
    run = tmp_path / "run"
    # A learning rate this large sends the critic to inf within a few episodes.
    cmd = _train_cmd("ddpg", run, 40, ["--critic-lr", "1e30", "--actor-lr", "1e30"])
    result = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ})
    assert result.returncode == 3, result.stderr
    assert "NaN or infinite" in result.stderr and "Traceback" not in result.stderr
    assert len(read_metrics(run)) < 40


def test_corrupt_checkpoint_is_a_clear_error_and_the_previous_one_still_resumes(tmp_path):
    run = tmp_path / "run"
    subprocess.run(_train_cmd("td3", run, 4), check=True, capture_output=True)
    assert (run / rundir.PREVIOUS_CHECKPOINT).exists()
    checkpoint = run / rundir.CHECKPOINT
    checkpoint.write_bytes(checkpoint.read_bytes()[:1000])  # truncated, as by a full disk
    result = subprocess.run(_train_cmd("td3", run, 6, ["--resume"]), capture_output=True, text=True)
    assert result.returncode == 2
    assert "not a readable minirl checkpoint" in result.stderr and "previous checkpoint" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    os.replace(run / rundir.PREVIOUS_CHECKPOINT, checkpoint)
    subprocess.run(_train_cmd("td3", run, 6, ["--resume"]), check=True, capture_output=True)
    assert [int(r["episode"]) for r in read_metrics(run)] == [1, 2, 3, 4, 5, 6]
