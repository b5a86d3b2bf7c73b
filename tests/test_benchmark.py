"""scripts/benchmark.py (smoke matrix) and scripts/evaluate.py (on a tiny trained model)."""

from __future__ import annotations

import csv
import importlib
import math
import sys
from pathlib import Path

import pytest

from agents.harness import backstepping, evaluate

SCRIPTS = str(Path(__file__).resolve().parents[1] / "scripts")


def load_script(name: str):
    """A script as a module; importable by name, as spawned workers need."""
    if SCRIPTS not in sys.path:
        sys.path.insert(0, SCRIPTS)
    return importlib.import_module(name)


benchmark = load_script("benchmark")


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    return benchmark.main(["--smoke", "--out", str(tmp_path_factory.mktemp("smoke")),
                           "--no-progress"])


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny")
    return load_script("train_sb3").main([
        "--total-timesteps", "512", "--n-envs", "4", "--out", str(out), "--no-progress",
        "--eval-freq", "100000", "--checkpoint-freq", "100000",
        "--algo-kwargs", '{"n_steps": 64, "batch_size": 64, "n_epochs": 1}'])


def test_smoke_csv_has_one_finite_row_per_cell(smoke):
    rows = read_csv(smoke / "benchmark.csv")
    required = {"controller", "observer", "scenario", "seed", "rms_heave_acc",
                "rms_estimation_error", *benchmark.METRIC_COLUMNS,
                *(f"price_{m}" for m in benchmark.PRICE_METRICS)}
    assert required <= set(rows[0])
    keys = [(r["controller"], r["observer"], r["scenario"], r["seed"]) for r in rows]
    assert len(set(keys)) == len(keys)
    scen, obs = benchmark.SMOKE["scenarios"], benchmark.SMOKE["observers"]
    expected = {(c, o, s, "0") for s in scen for o in obs
                for c in ("passive", "backstepping-est")}
    expected |= {("backstepping-true", benchmark.DEFAULT_OBSERVER, s, "0") for s in scen}
    assert set(keys) == expected
    for r in rows:
        assert r["terminated"] == "False" and int(r["length"]) == benchmark.SMOKE["steps"]
        assert all(math.isfinite(float(r[m])) for m in benchmark.METRIC_COLUMNS
                   if m not in ("terminated", "diverged"))
        prices = [float(r[f"price_{m}"]) for m in benchmark.PRICE_METRICS]
        assert all(map(math.isfinite, prices)) == (r["feed"] == "estimate")
    for name in ("summary.md", "price_of_estimation.png", *(f"traces_{s}.png" for s in scen)):
        assert (smoke / name).stat().st_size > 0


def test_price_of_estimation_on_the_bump(smoke):
    rows = read_csv(smoke / "benchmark.csv")
    bump = {(r["controller"], r["observer"]): r for r in rows if r["scenario"] == "bump"}
    est = bump[("backstepping-est", benchmark.DEFAULT_OBSERVER)]
    true = bump[("backstepping-true", benchmark.DEFAULT_OBSERVER)]
    price = float(est["price_rms_heave_acc"])
    assert price == pytest.approx(float(est["rms_heave_acc"]) / float(true["rms_heave_acc"]))
    assert price > 1.0  # fed x̂, law (46) does not beat itself fed x
    assert 1.0 < float(bump[("backstepping-est", "ekf")]["price_rms_heave_acc"]) < price
    # the passive rows differ only in the estimate they ignore
    assert bump[("passive", "ekf")]["rms_heave_acc"] == \
        bump[("passive", benchmark.DEFAULT_OBSERVER)]["rms_heave_acc"]
    assert float(bump[("passive", "ekf")]["rms_estimation_error"]) < \
        float(bump[("passive", benchmark.DEFAULT_OBSERVER)]["rms_estimation_error"])


def test_smoke_is_deterministic_and_independent_of_workers(smoke, tmp_path):
    again = benchmark.main(["--smoke", "--out", str(tmp_path), "--no-progress",
                            "--workers", "1"])
    assert (again / "benchmark.csv").read_bytes() == (smoke / "benchmark.csv").read_bytes()


def test_benchmark_with_a_model_and_unknown_names(tiny_model, tmp_path):
    out = benchmark.main(["--scenarios", "bump", "--observers", "ekf", "--seeds", "1",
                          "--max-episode-steps", "30", "--models", str(tiny_model),
                          "--workers", "1", "--out", str(tmp_path), "--no-progress"])
    rows = read_csv(out / "benchmark.csv")
    name = f"sb3-{tiny_model.name}"
    assert {(r["controller"], r["observer"]) for r in rows if r["controller"].startswith(
        "sb3")} == {(f"{name}-est", "T1.1"), (f"{name}-est", "ekf"), (f"{name}-true", "T1.1")}
    with pytest.raises(SystemExit):
        benchmark.parse_args(["--observers", "T9.9"])


def test_evaluate_scores_a_policy_next_to_the_baselines(tiny_model, tmp_path):
    out = tmp_path / "eval.csv"
    rows = load_script("evaluate").main(["--model", str(tiny_model), "--seeds", "2",
                                         "--scenarios", "bump,iso_C_25",
                                         "--max-episode-steps", "40", "--out", str(out)])
    assert len(read_csv(out)) == len(rows) == 2 * 3 * 2
    assert {r["controller"] for r in rows} == {"policy", "passive", "backstepping"}
    mine = [r for r in rows if r["controller"] == "backstepping" and r["scenario"] == "iso_C_25"]
    direct = evaluate("AFO-HalfCar-v0", benchmark.SCENARIOS["iso_C_25"], backstepping, [0, 1],
                      max_episode_steps=40)
    assert [{k: r[k] for k in d} for r, d in zip(mine, direct, strict=True)] == direct
    assert all(math.isfinite(r["rms_heave_acc"]) for r in rows)


def test_bench_envs_ratios_are_medians_of_paired_rounds(capsys):
    res = load_script("bench_envs").main(["--seconds", "0.02", "--rounds", "3"])
    vec, single = res["samples"]["half_car_vec_256"], res["samples"]["half_car"]
    assert len(vec) == len(single) == 3 and min(vec + single) > 0
    paired = sorted(v / s for v, s in zip(vec, single, strict=True))
    assert res["vec256_vs_single"] == pytest.approx(paired[1])
    assert "vector N=256 ≥ 5× single" in capsys.readouterr().out
