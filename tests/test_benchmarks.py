"""A smoke run of the throughput benchmark at a tiny size, so that it cannot rot unnoticed.

It checks that every algorithm and schedule produces a rate, a floor and (when Stable-Baselines3
is installed, as in CI) a ratio. No timing is asserted: speed is read from `make bench`.
"""

import importlib.util
import json
from pathlib import Path

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmarks" / "throughput.py"


def _load_benchmark():
    spec = importlib.util.spec_from_file_location("throughput", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_throughput_benchmark_smoke(tmp_path):
    sides = "minirl,sb3" if importlib.util.find_spec("stable_baselines3") else "minirl"
    out = tmp_path / "throughput.json"
    code = _load_benchmark().main(["--steps", "150", "--warmup", "150", "--ppo-steps", "4096",
                                   "--repeats", "1", "--sides", sides, "--compile-calls", "2",
                                   "--out", str(out)])
    assert code == 0
    table = json.loads(out.read_text())
    assert {row["algo"] for row in table["rows"]} == {"sac", "td3", "ddpg", "ppo"}
    for row in table["rows"]:
        assert row["minirl_steps_per_s"] > 0
        if row["algo"] != "ppo":
            assert 0 < row["fraction_of_floor"]
        if "sb3" in sides:
            assert row["sb3_steps_per_s"] > 0 and row["ratio"] > 0
    assert table["matmul_flops_per_s"] > 1e8
    assert table["torch_compile"]["eager_ms"] > 0 and table["torch_compile"]["compiled_ms"] > 0


def test_throughput_benchmark_refuses_unknown_names(capsys):
    assert _load_benchmark().main(["--algos", "sac,a2c", "--sides", "minirl"]) == 2
    assert "unknown side or algorithm: a2c" in capsys.readouterr().err
