"""A smoke run of the throughput benchmark at a tiny size, so that it cannot rot unnoticed.

It checks that every algorithm and schedule produces a rate and a floor, and, in a test skipped
(visibly) where Stable-Baselines3 is not installed, a ratio against it. The torch.compile comparison is left to `make bench`: its compile
alone takes a minute. No timing is asserted: speed is read from `make bench`.
"""

import copy
import importlib.util
import json
from pathlib import Path

import pytest
import torch

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmarks" / "throughput.py"


def _load_benchmark():
    spec = importlib.util.spec_from_file_location("throughput", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _has_stable_baselines3() -> bool:
    return importlib.util.find_spec("stable_baselines3") is not None


@pytest.fixture(scope="module")
def smoke_table(tmp_path_factory) -> dict:
    """One tiny run of the benchmark for both tests below: both sides where SB3 is installed
    (the minirl side is the same either way), minirl alone where it is not."""
    out = tmp_path_factory.mktemp("throughput") / "throughput.json"
    sides = "minirl,sb3" if _has_stable_baselines3() else "minirl"
    code = _load_benchmark().main(["--steps", "150", "--warmup", "150", "--ppo-steps", "4096",
                                   "--repeats", "1", "--sides", sides, "--compile-calls", "2", "--no-compile",
                                   "--env-steps", "40",
                                   "--out", str(out)])
    assert code == 0
    return json.loads(out.read_text())


def test_throughput_benchmark_smoke(smoke_table):
    table = smoke_table
    assert {row["algo"] for row in table["rows"]} == {"sac", "td3", "ddpg", "ppo"}
    for row in table["rows"]:
        assert row["minirl_steps_per_s"] > 0
        if row["algo"] != "ppo":
            assert 0 < row["fraction_of_floor"]
        # The one-thread bound can be no faster than the environment alone.
        assert 0 < row["bound_steps_per_s"] <= row["env_steps_per_s"]
    assert table["matmul_flops_per_s"] > 1e8
    assert table["torch_compile"] is None  # skipped: its compile alone takes a minute
    assert table["bf16_autocast"]["float32_ms"] > 0 and table["bf16_autocast"]["bf16_autocast_ms"] > 0
    split = table["sac_time_split"]
    assert 0 < split["matmul_ms"] and split["other_ms"] >= 0


def test_throughput_benchmark_against_stable_baselines3(smoke_table):
    pytest.importorskip("stable_baselines3", reason="the benchmark's peer; `make bench` installs it")
    for row in smoke_table["rows"]:
        assert row["sb3_steps_per_s"] > 0 and row["ratio"] > 0
        assert row["goal_steps_per_s"] == row["goal_ratio"] * row["sb3_steps_per_s"]


def test_the_cached_fused_adam_is_torchs_fused_adam_bit_for_bit():
    """The appendix's point of comparison (the agents' former optimiser) computes what the
    agents' public torch.optim.Adam(fused=True) computes, and their states are interchangeable."""
    benchmark = _load_benchmark()

    def steps(make, n=6, state=None):
        torch.manual_seed(0)
        net = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.ReLU(), torch.nn.Linear(8, 1))
        optimizer = make(net.parameters())
        if state is not None:
            optimizer.load_state_dict(copy.deepcopy(state))
        for step in range(n):
            optimizer.param_groups[0]["lr"] = (3e-4, 1e-4)[step % 2]  # a changing rate is honoured
            optimizer.zero_grad(set_to_none=True)
            net(torch.randn(16, 3)).pow(2).mean().backward()
            optimizer.step()
        return [p.detach().clone() for p in net.parameters()], optimizer

    cached, cached_opt = steps(lambda p: benchmark.CachedFusedAdam(p, 1e-3))
    public, public_opt = steps(lambda p: torch.optim.Adam(p, lr=1e-3, fused=True))
    assert cached_opt._state_lists is not None  # the cached path was taken after the first step
    assert all(torch.equal(a, b) for a, b in zip(cached, public, strict=True))
    resumed, _ = steps(lambda p: torch.optim.Adam(p, lr=1e-3, fused=True), state=cached_opt.state_dict())
    reference, _ = steps(lambda p: benchmark.CachedFusedAdam(p, 1e-3), state=public_opt.state_dict())
    assert all(torch.equal(a, b) for a, b in zip(resumed, reference, strict=True))


def test_bound_adds_environment_and_floor_times():
    benchmark = _load_benchmark()
    row = {"algo": "sac", "minirl_flops_per_step": 2e9, "sb3_steps_per_s": 10.0}
    # 1 ms per environment step plus 2 GFLOP at 1 TFLOP/s (2 ms): at best 1 / 3 ms.
    benchmark.add_bounds(row, env_steps_per_s=1000.0, matmul_flops_per_s=1e12)
    assert abs(row["bound_steps_per_s"] - 1000.0 / 3) < 1e-9
    assert row["goal_steps_per_s"] == 30.0 and abs(row["goal_share_of_bound"] - 0.09) < 1e-12
    ppo = {"algo": "ppo", "minirl_flops_per_step": None, "sb3_steps_per_s": 1000.0}
    benchmark.add_bounds(ppo, env_steps_per_s=4000.0, matmul_flops_per_s=1e12)
    assert ppo["bound_steps_per_s"] == 4000.0 and ppo["goal_share_of_bound"] == 0.5


def test_throughput_benchmark_refuses_unknown_names(capsys):
    assert _load_benchmark().main(["--algos", "sac,a2c", "--sides", "minirl"]) == 2
    assert "unknown side or algorithm: a2c" in capsys.readouterr().err


def test_mechanisms_benchmark_smoke(tmp_path):
    """Every mechanism the appendix shows gets a time for itself and for its plain peer."""
    spec = importlib.util.spec_from_file_location("mechanisms", BENCHMARK.parent / "mechanisms.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "mechanisms.json"
    assert module.main(["--repeats", "1", "--calls", "2", "--batch", "16", "--out", str(out)]) == 0
    table = json.loads(out.read_text())
    for name in ("replay", "ensemble", "polyak", "subnormal"):
        assert len(table[name]) >= 2 and all(us > 0 for us in table[name].values())
    assert len(table["adam"]["us_per_call"]) == 4 and table["adam"]["sac_update_us"] > 0
    assert list(table["threads"]["ms_per_env_step"]) == ["1 thread", "2 threads"]
    assert next(iter(table["shapes"].values())) == 1.0  # the square layer is the unit
    assert "[16, 256]" in next(iter(table["shapes"]))  # the batch it was asked for
    assert table["provenance"]["git_commit"]
    assert module.main(["--calls", "0", "--out", str(out)]) == 2  # bad input: one line, exit 2


def test_tqc_cost_benchmark_smoke(tmp_path):
    """The TQC chapter's cost per step against SAC comes out of this script: one time per variant."""
    spec = importlib.util.spec_from_file_location("tqc_cost", BENCHMARK.parent / "tqc_cost.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "tqc_cost.json"
    assert module.main(["--calls", "1", "--repeats", "1", "--out", str(out)]) == 0
    table = json.loads(out.read_text())
    assert table["provenance"]["git_commit"]
    assert module.main(["--calls", "0", "--out", str(out)]) == 2
    assert json.loads(out.read_text()) == table  # the refused call wrote nothing over it


def _load_quick():
    spec = importlib.util.spec_from_file_location("quick_bench", BENCHMARK.parent / "quick.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quick_benchmark_times_the_report_settings_presets_and_quick_settings(tmp_path):
    """Which settings benchmarks/quick.py times, found from the committed runs (no training)."""
    module = _load_quick()
    group = tmp_path / "BipedalWalker-v3"

    def run(name, algo, seeds, **config):
        for seed in seeds:
            folder = group / name / f"seed{seed}"
            folder.mkdir(parents=True)
            (folder / "config.json").write_text(json.dumps(
                {"algo": algo, "config": {"env_id": "BipedalWalker-v3", "seed": seed,
                                          "episodes": 500, **config}, "provenance": {}}))

    run("ppo", "ppo", range(5))
    run("ppo_tuned", "ppo", range(5), fall_penalty=-10.0, anneal_lr=False, hidden_sizes=[64, 64])
    run("ppo_long", "ppo", [0], episodes=5000)  # one agent: not a preset of five
    run("ppo_tune-fp10", "ppo", [100, 101, 102], fall_penalty=-10.0)  # tuning, not quick
    run("td3", "td3", range(5))
    run("td3_tune-quick-ar3", "td3", [100, 101], action_repeat=3, gamma=0.98,
        until_return=300.0, total_steps=500_000, snapshot_every=50_000)
    run("random", "random", range(5))
    settings = module.committed_settings(tmp_path)
    assert [(s.algo, s.variant) for s in settings] == [
        ("td3", "report"), ("td3", "tune-quick-ar3"), ("ppo", "report"), ("ppo", "tuned")]
    quick_td3, ppo_tuned = settings[1], settings[3]
    assert quick_td3.options == ["--action-repeat", "3", "--gamma", "0.98"]  # no budgets
    options = dict(zip(ppo_tuned.options[::2], ppo_tuned.options[1::2], strict=True))
    assert options == {"--fall-penalty": "-10.0", "--anneal-lr": "False", "--hidden-sizes": "64,64"}
    config = ppo_tuned.config()
    assert config.hidden_sizes == (64, 64) and config.anneal_lr is False
    assert quick_td3.config().learning_starts * quick_td3.config().action_repeat == 3000
    assert [(s.algo, s.variant) for s in module.select(settings, "ppo")] == [
        ("ppo", "report"), ("ppo", "tuned")]
    assert [(s.algo, s.variant) for s in module.select(settings, "ppo:tuned,td3:report")] == [
        ("td3", "report"), ("ppo", "tuned")]
    with pytest.raises(SystemExit, match="no such committed setting"):
        module.select(settings, "sac")


def test_quick_benchmark_window_spans_the_steps_asked_from_its_start():
    import pandas as pd

    module = _load_quick()
    metrics = pd.DataFrame({"env_steps": [500, 2900, 3100, 4000, 7000, 9000, 12000],
                            "wall_seconds": [1, 2, 3, 4, 5, 6, 7]})
    first, last = module.window(metrics, 3000, 4000)
    assert (first["env_steps"], last["env_steps"]) == (3100, 9000)  # the first end 4,000 on
    first, last = module.window(metrics, 3000, 50_000)
    assert last["env_steps"] == 12000  # stopped short: the last end
    with pytest.raises(RuntimeError, match="fewer than two episodes"):
        module.window(metrics, 11_000, 1000)
