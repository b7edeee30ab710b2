"""Each off-policy agent learns Pendulum-v1 from a fixed seed in a small budget.

The report's hyperparameters are kept; only the networks are smaller (64 units) to keep the test
quick. A broken update (a sign, a missing target, a wrong bootstrap) fails these.
"""

import pytest
from conftest import read_json, run_cli


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_agent_learns_pendulum(algo, tmp_path):
    run = tmp_path / algo
    assert run_cli("train", algo, "--env", "Pendulum-v1", "--episodes", "40", "--hidden-size", "64",
                   "--run-dir", run) == 0
    assert run_cli("evaluate", run, "--episodes", "10") == 0
    assert read_json(run / "eval.json")["mean"] > -300
