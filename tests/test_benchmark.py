"""afo-gym benchmark (smoke matrix), evaluate (on a tiny trained model) and bench-envs."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numba
import numpy as np
import pytest

from afo_gym.commands import bench_core, bench_envs, benchmark, evaluate, train
from agents.harness import backstepping
from agents.harness import evaluate as harness_evaluate

RIDE = ("rms_heave_acc", "peak_heave_acc", "wk_rms_heave_acc", "rms_pitch_acc", "rms_travel",
        "max_travel", "dtl_front", "dtl_rear")


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    return benchmark.main(["--smoke", "--out", str(tmp_path_factory.mktemp("smoke")),
                           "--no-progress"])


@pytest.fixture(scope="module")
def rows(smoke) -> list[dict[str, str]]:
    return read_csv(smoke / "benchmark.csv")


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny")
    return train.main([
        "--total-timesteps", "512", "--n-envs", "4", "--out", str(out), "--no-progress",
        "--eval-freq", "100000", "--checkpoint-freq", "100000",
        "--algo-kwargs", '{"n_steps": 64, "batch_size": 64, "n_epochs": 1}'])


def test_smoke_writes_one_row_per_cell(smoke, rows):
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
    for name in ("summary.md", "price_of_estimation.png", *(f"traces_{s}.png" for s in scen)):
        assert (smoke / name).stat().st_size > 0
    summary = (smoke / "summary.md").read_text()
    assert "afo-gym benchmark --smoke" in summary
    assert all(f"## Scenario `{s}`" in summary for s in scen)


def test_price_is_the_ratio_of_the_paired_rows(rows):
    truth = {(r["controller"].removesuffix("-true"), r["scenario"], r["seed"]): r
             for r in rows if r["feed"] == "true"}
    estimate = [r for r in rows if r["feed"] == "estimate"]
    assert len(estimate) == 2 * 3  # backstepping-est under 3 observers on 2 scenarios
    for r in estimate:
        ref = truth[(r["controller"].removesuffix("-est"), r["scenario"], r["seed"])]
        for m in benchmark.PRICE_METRICS:
            assert float(r[f"price_{m}"]) == pytest.approx(float(r[m]) / float(ref[m]),
                                                           rel=1e-12)
    for r in rows:
        if r["feed"] != "estimate":
            assert all(math.isnan(float(r[f"price_{m}"])) for m in benchmark.PRICE_METRICS)


def test_passive_has_no_force_and_ignores_the_estimate(rows):
    for scenario in benchmark.SMOKE["scenarios"]:
        passive = [r for r in rows if r["controller"] == "passive" and r["scenario"] == scenario]
        assert len(passive) == len(benchmark.SMOKE["observers"])
        assert all(float(r["control_effort"]) == float(r["control_energy"]) == 0.0
                   for r in passive)
        # the observer changes what passive is shown, never what it does
        assert len({tuple(r[m] for m in RIDE) for r in passive}) == 1
        assert len({r["rms_estimation_error"] for r in passive}) == len(passive)
        active = [r for r in rows if r["controller"] != "passive" and r["scenario"] == scenario]
        assert all(float(r["control_effort"]) > 0 and float(r["control_energy"]) > 0
                   for r in active)
        # law (46) on the true state is the most comfortable row
        best = min(active, key=lambda r: float(r["rms_heave_acc"]))
        assert best["controller"] == "backstepping-true"


def test_price_of_estimation_on_the_bump(rows):
    bump = {(r["controller"], r["observer"]): r for r in rows if r["scenario"] == "bump"}
    est = bump[("backstepping-est", benchmark.DEFAULT_OBSERVER)]
    price = float(est["price_rms_heave_acc"])
    assert price > 1.0  # fed x̂, law (46) does not beat itself fed x
    assert 1.0 < float(bump[("backstepping-est", "ekf")]["price_rms_heave_acc"]) < price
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
    rows = evaluate.main(["--model", str(tiny_model), "--seeds", "2", "--no-progress",
                          "--scenarios", "bump,iso_C_25", "--max-episode-steps", "40",
                          "--out", str(tmp_path)])
    assert len(read_csv(tmp_path / "evaluation.csv")) == len(rows) == 2 * 3 * 2
    assert {r["controller"] for r in rows} == {"policy", "passive", "backstepping"}
    mine = [r for r in rows if r["controller"] == "backstepping" and r["scenario"] == "iso_C_25"]
    direct = harness_evaluate("AFO-HalfCar-v0", benchmark.SCENARIOS["iso_C_25"], backstepping,
                              [0, 1], max_episode_steps=40)
    assert [{k: r[k] for k in d} for r, d in zip(mine, direct, strict=True)] == direct
    assert all(math.isfinite(r["rms_heave_acc"]) for r in rows)


def test_train_names_the_algorithms_of_agents_sb3():
    from agents.sb3 import ALGOS

    assert set(train.ALGO_NAMES) == set(ALGOS)


def test_bench_envs_ratios_are_medians_of_paired_rounds(tmp_path, capsys):
    res = bench_envs.main(["--seconds", "0.02", "--rounds", "3", "--no-progress",
                           "--out", str(tmp_path)])
    vec, single = res["samples"]["half_car_vec_256"], res["samples"]["half_car"]
    pend = res["samples"]["pendulum"]
    assert len(vec) == len(single) == 3 and min(vec + single) > 0
    paired = sorted(v / s for v, s in zip(vec, single, strict=True))
    assert res["vec256_vs_single"] == pytest.approx(paired[1])
    paired = sorted(v / p for v, p in zip(vec, pend, strict=True))
    assert res["vec256_vs_pendulum"] == pytest.approx(paired[1])
    serial = res["samples"]["half_car_vec_256_serial"]
    paired = sorted(v / s for v, s in zip(vec, serial, strict=True))
    assert res["vec256_thread_scaling"] == pytest.approx(paired[1])
    fma, fma_serial = res["samples"]["fma"], res["samples"]["fma_serial"]
    paired = sorted(v / s for v, s in zip(fma, fma_serial, strict=True))
    assert res["machine_thread_scaling"] == pytest.approx(paired[1]) and paired[0] > 0
    if res["pinned_cpus"]:  # the one-thread env on the second CPU against the first
        c0, c1 = res["samples"]["half_car_vec_256_cpu0"], res["samples"]["half_car_vec_256_cpu1"]
        paired = sorted(b / a for a, b in zip(c0, c1, strict=True))
        assert res["second_cpu_vs_first"] == pytest.approx(paired[1]) and paired[0] > 0
    assert res["numba_threads"] == numba.get_num_threads()
    assert res["omp_wait_policy"] == os.environ.get("OMP_WAIT_POLICY")  # "PASSIVE" unless set
    # the printed verdict follows the measured ratio, whichever way it went
    out = capsys.readouterr().out
    for key, (what, target) in bench_envs.TARGETS.items():
        if key in res:
            met = res[key] >= target
            assert f"{what} ≥ {target:g}: {res[key]:.2f} ({'met' if met else 'MISSED'})" in out
    assert (tmp_path / "bench_envs.json").stat().st_size > 0


def test_bench_envs_one_thread_meter_steps_serially():
    threads = numba.get_num_threads()
    meter = bench_envs.serial_vector_rate("AFO-HalfCar-v0", 256)
    assert numba.get_num_threads() == threads
    assert meter.venv.unwrapped._batch._threads == 0  # kept after the count is restored
    assert meter(0.01) > 0


@pytest.mark.skipif(len(bench_envs.first_two_cpus()) < 2, reason="needs two settable CPUs")
def test_bench_envs_pinned_meter_runs_on_its_cpu_and_restores_the_set():
    cpus, seen = os.sched_getaffinity(0), []

    class Probe:
        def __call__(self, seconds):
            seen.append(os.sched_getaffinity(0))
            return 1.0

    cpu = bench_envs.first_two_cpus()[1]
    assert bench_envs.PinnedRate(Probe(), cpu)(0.0) == 1.0
    assert seen == [{cpu}] and os.sched_getaffinity(0) == cpus


def test_bench_envs_fma_loop_computes_its_recurrence():
    """Each of the 16 chains is x ← a x + b from 1 (eight) or 2 (eight): in closed form
    x_n = aⁿ x₀ + b (1 − aⁿ)/(1 − a); the threaded meter runs one chunk per thread."""
    a, b, n = 0.9, 0.5, 37
    closed = sum(a**n * x0 + b * (1 - a**n) / (1 - a) for x0 in (1.0, 2.0)) * 8
    assert bench_envs._fma_chains(n, a, b) == pytest.approx(closed, rel=1e-12)
    c = bench_envs._fma_chains(n, *bench_envs.FMA_AB)
    assert bench_envs._fma_parallel(n, *bench_envs.FMA_AB, 3) == pytest.approx(3 * c, rel=1e-12)
    assert bench_envs.FMARate(0)(0.01) > 0 and bench_envs.FMARate(2)(0.01) > 0


@pytest.mark.parametrize("key, value, expected", [
    ("vec256_vs_pendulum", 2.99, "MISSED"), ("vec256_vs_pendulum", 3.0, "met"),
    ("half_car_vs_pendulum", 0.59, "MISSED"), ("half_car_vs_pendulum", 0.6, "met")])
def test_bench_envs_verdict_is_the_target_comparison(key, value, expected):
    assert bench_envs.verdict({key: value}, key) == expected


def test_bench_core_compares_the_core_with_the_dense_reference():
    step = bench_core.bench_step(n_steps=20, repeats=2, rounds=3)
    assert step["steps"] == 20 and step["max_abs_x_hat"] > 1e-3  # x̂ moved: not vacuous
    assert step["max_abs_diff_x"] < 1e-12 and step["max_abs_diff_x_hat"] < 1e-12
    assert step["max_abs_diff_theta_final"] < 1e-9
    ref, core = (np.array(step["rounds_s"][k]) for k in ("reference", "core"))
    assert len(ref) == len(core) == 3  # the ratio is the median of the paired rounds' ratios
    assert step["ratio"] == pytest.approx(float(np.median(ref / core)))
    assert step["core_s_per_substep"] == pytest.approx(float(np.median(core)) / 20)
