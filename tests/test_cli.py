"""The command line: one clear line and exit code 2 on bad input, nothing overwritten."""

import dataclasses

import pytest
from conftest import read_metrics, run_cli

from minirl import algorithms
from minirl.config import field_docs


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "nosuchalgo"], "unknown algorithm 'nosuchalgo'"),
        (["train", "random", "--no-such-option", "1"], "unrecognized arguments"),
        (["train", "random", "--seed", "abc"], "--seed expects int"),
        (["train", "random", "--episodes", "0"], "episodes must be positive"),
        (["train", "random", "--total-steps", "-5"], "total_steps must be positive"),
        (["train", "sac", "--gamma", "1.5"], "gamma must be in (0, 1]"),
        (["train", "td3", "--actor-lr", "nan"], "actor_lr must be a finite number"),
        (["train", "random", "--env", "CartPole-v1"], "Discrete action space"),
        (["train", "random", "--env", "NoSuchEnv-v0"], "cannot make environment"),
        (["evaluate", "/nonexistent/run"], "is not a run directory"),
        (["nosuchcommand"], "unknown command"),
        (["train", "sac", "--preset", "nope"], "no preset 'nope'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_cli(*args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("minirl: error:") and message in err, err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "runs").exists(), "a refused command must not write a run directory"


def test_existing_run_dir_is_not_overwritten(tmp_path, capsys):
    run = tmp_path / "run"
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "2", "--run-dir", run) == 0
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "3", "--run-dir", run) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


def test_resume_with_a_different_config_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "2", "--run-dir", run) == 0
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--seed", "7", "--episodes", "2",
                   "--run-dir", run, "--resume") == 2
    assert "different config" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


def test_resume_can_extend_the_budget(tmp_path):
    run = tmp_path / "run"
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "2", "--run-dir", run) == 0
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "4", "--run-dir", run,
                   "--resume") == 0
    assert [int(r["episode"]) for r in read_metrics(run)] == [1, 2, 3, 4]


def test_a_run_from_before_a_field_existed_resumes_with_the_field_at_its_default(tmp_path, capsys):
    import json

    from minirl import random_agent
    from minirl.checkpoint import load_state, save_state
    from minirl.config import config_differences
    from minirl.training import fields_digest

    run = tmp_path / "run"
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "2", "--run-dir", run) == 0
    record = json.loads((run / "config.json").read_text())
    del record["config"]["reward_scale"]  # as written by the code before reward_scale was added
    (run / "config.json").write_text(json.dumps(record))
    # ... whose checkpoint carried the digest of the config without the field
    checkpoint = run / "checkpoint.safetensors"
    old_identity = {"algo": "random", "seed": 0, "config": fields_digest(record["config"])}
    save_state(checkpoint, load_state(checkpoint), identity=old_identity)
    assert run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "3", "--run-dir", run,
                   "--resume") == 0, capsys.readouterr().err
    assert [int(r["episode"]) for r in read_metrics(run)] == [1, 2, 3]
    # ... but only at its default: the old run did not scale its rewards
    new = {**record["config"], "reward_scale": 5.0}
    assert config_differences(record["config"], new, random_agent.Config) == {
        "reward_scale": (1.0, 5.0)}  # the old side shows the default the run trained with
    refused = run_cli("train", "random", "--env", "Pendulum-v1", "--episodes", "4", "--run-dir",
                      run, "--resume", "--reward-scale", "5")
    assert refused == 2 and "reward_scale: 1.0 -> 5.0" in capsys.readouterr().err


@pytest.mark.parametrize("algo", list(algorithms.MODULES))
def test_every_config_field_is_documented_and_settable(algo, capsys):
    config_cls = algorithms.get(algo).Config
    docs = field_docs(config_cls)
    missing = [f.name for f in dataclasses.fields(config_cls) if not docs.get(f.name)]
    assert not missing, f"{algo}.Config fields without a docstring: {missing}"
    with pytest.raises(SystemExit):
        run_cli("train", algo, "--help")
    out = capsys.readouterr().out
    for f in dataclasses.fields(config_cls):
        assert f"--{f.name.replace('_', '-')}" in out


def test_a_preset_sets_its_values_and_options_beside_it_win():
    from minirl import sac
    from minirl.cli import _train_parser  # noqa: F401  (the parser lists the presets)
    from minirl.config import config_from_dict, preset_values

    values = {**preset_values(sac, "report-hardcore"), "actor_lr": 1e-4}
    config = config_from_dict(sac.Config, values)
    assert config.env_id == "BipedalWalkerHardcore-v3" and config.buffer_size == 1_000_000
    assert config.target_entropy == -3.0 and config.actor_lr == 1e-4


@pytest.mark.parametrize("algo", list(algorithms.MODULES))
def test_every_preset_names_real_fields_and_makes_a_valid_config(algo):
    from minirl.config import config_from_dict, preset_values, presets

    module = algorithms.get(algo)
    field_names = {f.name for f in dataclasses.fields(module.Config)}
    for name in presets(module):
        values = preset_values(module, name)
        assert set(values) <= field_names, f"{algo} preset {name!r}: {set(values) - field_names}"
        config = config_from_dict(module.Config, values)  # __post_init__ checks every value
        for field, value in values.items():
            assert getattr(config, field) == (tuple(value) if isinstance(value, list) else value)
