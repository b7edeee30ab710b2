"""Shared helpers for the tests: small, fast runs on small environments."""

import csv
import json
import time
from pathlib import Path

import pytest

from minirl.cli import main


def run_cli(*args: str) -> int:
    return main([str(a) for a in args])


def read_metrics(run_dir: Path) -> list[dict]:
    with open(Path(run_dir) / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def wait_for_rows(run_dir: Path, rows: int, process, timeout: float = 120) -> None:
    """Wait until the run writing `run_dir` has `rows` metrics rows, or its process has ended."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            return
        try:
            if len(read_metrics(run_dir)) >= rows:
                return
        except (OSError, KeyError):
            pass
        time.sleep(0.01)
    raise TimeoutError("the run wrote no rows in time")


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


# Tiny networks and budgets: enough to exercise every code path on Pendulum-v1 in seconds.
TINY = {
    "ddpg": ["--hidden-size", "16", "--batch-size", "16", "--learning-starts", "50"],
    "td3": ["--hidden-size", "16", "--batch-size", "16", "--learning-starts", "50"],
    "sac": ["--hidden-size", "16", "--batch-size", "16", "--learning-starts", "50"],
    "ppo": ["--hidden-sizes", "16,16", "--rollout-steps", "256", "--num-envs", "2", "--epochs", "2"],
    "random": [],
    "tabular": [],
}


@pytest.fixture
def tiny_args():
    return TINY
