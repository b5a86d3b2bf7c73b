"""afo-gym tune (Ray Tune + Optuna), Ray as the sweep backend of afo-gym benchmark and train,
the tuned designs of afo_gym.paper and Example 1's inputs.

The Ray tests need the ``tune`` extra (skipped without it) and share one local Ray of 2 CPUs
(:func:`ray_local`): ``ray.init`` costs ~10-15 s on a loaded 2-core machine, and each
command's first task a few seconds more (a worker process starts and loads the compiled
kernels, or torch).
"""

from __future__ import annotations

import csv
import json
import sys

import gymnasium as gym
import numpy as np
import pytest

from afo_gym.commands import benchmark, train, tune
from afo_gym.paper import (
    EXAMPLE2_NOISE_STD,
    TUNED_EXAMPLE1,
    TUNED_HALF_CAR,
    simulate_example1,
    simulate_example2,
)


def _rms_x2(res, t0=tune.EX1_T0):
    return float(np.sqrt(np.mean(res.error[res.t >= t0, 1] ** 2)))


def _read(path):
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def ray_local():
    """One local Ray for this module; the commands find it running and leave it so."""
    ray = pytest.importorskip("ray")
    pytest.importorskip("optuna")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, ray_local):
    out = tmp_path_factory.mktemp("tune")
    tune.main(["--smoke", "--no-universes", "--out", str(out), "--no-progress"])
    return out, _read(out / "trials.csv")


def test_smoke_writes_every_trial_the_design_the_report_and_the_plot(smoke):
    out, rows = smoke
    assert [int(r["trial"]) for r in rows] == [0, 1, 2]
    assert len({r["trial_id"] for r in rows}) == 3
    paper = [r for r in rows if r["kappa"] == "T1.5" and float(r["k"]) == 2.0]
    assert paper and float(paper[0]["c1"]) == 8.0  # the paper's design is always tried
    best = json.loads((out / "best.json").read_text())
    assert best["objective"] == min(float(r["objective"]) for r in rows)
    assert best["design"] == json.loads((out / "design.json").read_text())
    assert set(best["tuned"]) == {s.name for s in tune._problems()["example1"].train
                                  + tune._problems()["example1"].held_out}
    report = (out / "report.md").read_text()
    assert all(name in report for name in best["held_out"])
    assert (out / "search.png").stat().st_size > 10_000


def test_the_best_design_reproduces_its_metric_through_simulate_example1(smoke):
    out, rows = smoke
    design = json.loads((out / "design.json").read_text())
    best = min(rows, key=lambda r: float(r["objective"]))
    problem = tune._problems()["example1"]
    per = [_rms_x2(simulate_example1(**design, **s.kwargs, t_final=tune.EX1_T0 + 0.5))
           for s in problem.train]
    assert np.mean(per) == pytest.approx(float(best["objective"]), rel=1e-12)
    env = gym.make("AFO-MassSpringDamper-v0", **design)  # the env takes the same keywords
    env.reset(seed=0)
    env.close()


def test_missing_extra_names_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(SystemExit, match=r'pip install "afo-gym\[tune\]"'):
        tune.load_ray("tune")


def test_bad_states_and_kappas_are_named(capsys):
    with pytest.raises(SystemExit):
        tune.parse_args(["--states", "x9"])
    assert "unknown state(s) ['x9']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tune.parse_args(["--kappas", "T9.9"])
    assert "T9.9" in capsys.readouterr().err


def test_search_space_has_only_the_constants_of_each_kappa():
    optuna = pytest.importorskip("optuna")
    problem = tune._problems()["half-car"]
    for kappa in ("T1.1", "T1.5", "T1.8", "T2.6", "T2.7"):  # one study each: κ's choices
        trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
        tune.suggest(trial, problem, (kappa,))
        names = set(trial.params) - {"kappa", "k", "c1", "c2", "sigma", "scale_position",
                                     "scale_velocity"}
        assert names == {"T1.1": set(), "T1.5": {"mu", "k_o"}, "T1.8": {"mu", "p"},
                         "T2.6": {"mu", "eps0"}, "T2.7": {"mu"}}[kappa]
        lo, hi = problem.k_range
        assert lo <= trial.params["k"] <= hi


def test_example1_design_scales_the_memberships_through_simulate_example1():
    problem = tune._problems()["example1"]
    params = {"kappa": "T1.1", "k": 20.0, "c1": 1e4, "c2": 1.0, "sigma": 1e-6}
    plain = problem.design(params)
    scaled = problem.design({**params, "scale_x1": 2.0, "scale_x2": 0.5, "scale_u": 1.0})
    assert scaled == {**plain, "membership_scale": [2.0, 0.5, 1.0]}
    assert plain["dt"] == tune.EX1_DT and plain["method"] == tune.EX1_METHOD
    kw = dict(t_final=2.0, record_every=1)
    ones = simulate_example1(**plain, **kw, membership_scale=[1.0, 1.0, 1.0])
    assert np.array_equal(ones.x_hat, simulate_example1(**plain, **kw).x_hat)
    grid = simulate_example1(**scaled, t_final=1e-3).settings["observer"].grid
    eta = np.array([[0.3, -0.2, 0.5]])
    np.testing.assert_allclose(grid.psi(eta * [2.0, 0.5, 1.0]),
                               ones.settings["observer"].grid.psi(eta), atol=1e-15)
    with pytest.raises(ValueError, match="membership_scale"):
        simulate_example1(membership_scale=[1.0, -1.0, 1.0])


def test_half_car_design_scales_the_universes_and_every_entry_point_takes_it():
    problem = tune._problems()["half-car"]
    design = problem.design({"kappa": "T1.1", "k": 40.0, "c1": 10.0, "c2": 1.0, "sigma": 1e-3,
                             "scale_position": 2.0, "scale_velocity": 0.5})
    from afo_gym.plants.half_car import OBSERVER_RANGES

    for i, (lo, hi) in enumerate(OBSERVER_RANGES):
        assert design["ranges"][i] == [lo * (2.0 if i % 2 == 0 else 0.5),
                                       hi * (2.0 if i % 2 == 0 else 0.5)]
    json.dumps(design)  # JSON as it stands
    env = gym.make("AFO-HalfCar-v0", **design)
    env.reset(seed=0)
    assert env.unwrapped.settings.ranges == tuple(tuple(r) for r in design["ranges"])
    env.close()
    assert simulate_example2("passive", t_final=0.05, **design).status == 0


def test_half_car_price_is_heave_acceleration_fed_xhat_over_fed_x():
    from agents.harness import backstepping, episode_metrics, rollout

    problem = tune._problems()["half-car"]
    bump = problem.train[0]
    design = problem.design(dict(problem.known[1]))  # T1.1, k = 30
    price = tune.objective(problem, design, (bump,), ("price",), smoke=True)[0]
    acc = [episode_metrics(rollout(tune.ENV_ID, {**bump.kwargs, **kw}, backstepping, (0,),
                                   max_episode_steps=tune.SMOKE_STEPS)[0])["rms_heave_acc"]
           for kw in (design, {"observe": "true"})]
    assert price == pytest.approx(acc[0] / acc[1], rel=1e-12)
    both = tune.objective(problem, design, (bump,), ("z", "price"), smoke=True)[0]
    z = tune.objective(problem, design, (bump,), ("z",), smoke=True)[0]
    assert both == pytest.approx(np.sqrt((price**2 + z**2) / 2), rel=1e-12)


# Example 1's extra inputs and noise (simulate_example1 keywords)

def test_example1_defaults_are_the_paper_input_bit_for_bit():
    kw = dict(t_final=1.0, dt=1e-3, method="imex")
    a, b = simulate_example1(**kw), simulate_example1(**kw, input="square", amplitude=1.0,
                                                      period=2.0, noise_std=0.0, seed=7)
    assert np.array_equal(a.x_hat, b.x_hat) and np.array_equal(a.u, b.u)


def test_example1_sine_input_amplitude_and_noise():
    res = simulate_example1(t_final=3.0, dt=1e-3, method="imex", record_every=1,
                            input="sine", amplitude=0.7, period=1.5)
    np.testing.assert_allclose(res.u[:, 0], 0.7 * np.sin(2 * np.pi * res.t / 1.5), atol=1e-12)
    sq = simulate_example1(t_final=3.0, dt=1e-3, record_every=1, amplitude=0.5, method="imex")
    assert set(np.round(np.unique(sq.u), 12)) == {-0.5, 0.5}
    kw = dict(t_final=2.0, dt=1e-3, method="imex")
    clean, noisy = simulate_example1(**kw), simulate_example1(**kw, noise_std=1e-2, seed=3)
    assert np.array_equal(clean.x[:2], noisy.x[:2]) and not np.array_equal(clean.x_hat,
                                                                            noisy.x_hat)
    again = simulate_example1(**kw, noise_std=1e-2, seed=3)
    assert np.array_equal(noisy.x_hat, again.x_hat)
    with pytest.raises(ValueError, match="input must be one of"):
        simulate_example1(input="triangle")
    with pytest.raises(ValueError, match="noise_std"):
        simulate_example1(noise_std=-1.0)


# The committed tuned designs

def test_tuned_example1_meets_the_targets_and_adaptation_does_the_work():
    on = simulate_example1(**TUNED_EXAMPLE1)
    off = simulate_example1(**TUNED_EXAMPLE1, adaptation=False)
    assert on.status == 0 and _rms_x2(on) <= 0.03  # the paper's design: 0.274
    assert _rms_x2(off) >= 2 * _rms_x2(on)
    problem = tune._problems()["example1"]
    train = np.mean([_rms_x2(simulate_example1(**TUNED_EXAMPLE1, **s.kwargs))
                     for s in problem.train])
    held = [_rms_x2(simulate_example1(**TUNED_EXAMPLE1, **s.kwargs)) for s in problem.held_out]
    assert max(held) <= 2 * train  # generalises to inputs and noise it was not tuned on
    win = on.t >= tune.EX1_T0
    f_err_on = np.sqrt(np.mean((on.f_hat - on.f)[win] ** 2))
    assert f_err_on < 0.5 * np.sqrt(np.mean(on.f[win] ** 2))  # θᵀψ follows f (Fig. 4c)
    paper = simulate_example1(t_final=6.0, dt=1e-3, method="imex")
    assert TUNED_EXAMPLE1 and paper.settings["observer"].kappa == "T1.5"  # default untouched
    env = gym.make("AFO-MassSpringDamper-v0", **TUNED_EXAMPLE1)
    env.reset(seed=0)
    assert env.unwrapped.settings.k == TUNED_EXAMPLE1["k"]
    env.close()


def test_tuned_half_car_is_accepted_by_the_env_and_simulate_example2():
    json.dumps(TUNED_HALF_CAR)
    env = gym.make("AFO-HalfCar-v0", **TUNED_HALF_CAR)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(2))
    assert np.all(np.isfinite(obs))
    env.close()
    assert simulate_example2("backstepping", "estimate", t_final=0.1, **TUNED_HALF_CAR
                             ).status == 0


def test_tuned_half_car_fed_xhat_beats_the_ekfs_price_on_the_paper_bump():
    from afo_gym.commands.reproduce import Case, metrics

    def rms_heave_acc(*args, **kwargs):
        case = Case("run", "run", 2, args, kwargs)
        return metrics(case, True, case.run(True))["rms_heave_acc"]

    # the EKF's price on the bump, without and with noise (docs/benchmark.md)
    for noise, ekf_price in ((0.0, 1.36), (EXAMPLE2_NOISE_STD, 1.44)):
        fed_x = rms_heave_acc("backstepping", "true", noise)
        assert rms_heave_acc("backstepping", "estimate", noise, **TUNED_HALF_CAR) <= \
            ekf_price * fed_x
        assert rms_heave_acc("backstepping", "estimate", noise) >= 3 * fed_x  # the paper's


def test_reproduce_adds_the_tuned_rows_and_figures_beside_the_papers(tmp_path):
    from afo_gym.commands import reproduce

    out = reproduce.main(["--no-progress", "--out", str(tmp_path)])
    rows = {(r["case"], r["adaptation"]): r for r in _read(out / "metrics.csv")}
    paper, on, off = (float(rows[key]["rms_e_x2"]) for key in
                      (("ex1", "True"), ("tuned_ex1", "True"), ("tuned_ex1", "False")))
    assert paper == pytest.approx(0.2735, abs=5e-4)  # the paper's row is unchanged
    assert on <= 0.03 and off >= 2 * on
    assert rows["tuned_ex2_estimate", "True"]["paper"] == "False"
    assert "| TUNED (NOT PAPER): Ex. 1, TUNED_EXAMPLE1 | on |" in (out / "metrics.md").read_text()
    assert all((out / f).stat().st_size > 10_000 for f in ("tune_ex1_fig4c.png",
                                                           "tune_ex2_estimate.png"))


# Ray as the sweep backend

def test_benchmark_rows_on_ray_are_the_process_pools_bit_for_bit(tmp_path, ray_local):
    common = ["--smoke", "--no-progress", "--workers", "2"]
    pool = benchmark.main([*common, "--out", str(tmp_path / "pool")])
    on_ray = benchmark.main([*common, "--backend", "ray", "--out", str(tmp_path / "ray")])
    rows, ray_rows = _read(pool / "benchmark.csv"), _read(on_ray / "benchmark.csv")
    assert len(rows) == 14 and ray_rows == rows  # every column as written, in job order
    assert ray_local.is_initialized()  # the caller's Ray is left running


def test_train_seeds_on_ray_are_the_single_runs(tmp_path, ray_local):
    tiny = ["--total-timesteps", "128", "--n-envs", "2", "--no-progress", "--eval-freq",
            "100000", "--checkpoint-freq", "100000",
            "--algo-kwargs", '{"n_steps": 64, "batch_size": 64, "n_epochs": 1}']
    train.main([*tiny, "--seeds", "0,1", "--backend", "ray", "--workers", "2", "--out",
                str(tmp_path / "ray")])
    single = train.main([*tiny, "--seed", "1", "--out", str(tmp_path / "single")])
    from stable_baselines3 import PPO

    params = {name: PPO.load(path / "model.zip", device="cpu").policy.state_dict()
              for name, path in (("ray", tmp_path / "ray" / "seed_1"), ("single", single))}
    assert params["ray"].keys() == params["single"].keys()
    assert all(np.array_equal(params["ray"][k], params["single"][k]) for k in params["ray"])
    for seed in (0, 1):
        settings = json.loads((tmp_path / "ray" / f"seed_{seed}" / "settings.json").read_text())
        assert settings["seed"] == seed
