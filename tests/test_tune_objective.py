"""The tuner's objective (afo_gym/commands/tune.py) against the formula its docstring states.

    objective(design) = mean over the scenarios s of score_s
    score_s = √( mean over the chosen states i of (RMS_i / scale_i)² )      (a failed run: 1e3)
    RMS_i   = √( mean over t ≥ 5 s of ẽ_i(t)² )     (Example 1; error scales 1 m and 1 m/s)

No Ray here: the objective is plain Python around simulate_example1 (tests/test_tune.py runs
the search itself).
"""

from __future__ import annotations

import numpy as np
import pytest

from afo_gym.commands import tune
from afo_gym.paper import simulate_example1


def test_score_is_the_rms_over_states_of_each_error_over_its_scale():
    """√(mean_i (e_i/scale_i)²) over the chosen states only, one value per run, averaged;
    a run that failed (None) or gave a non-finite error counts FAILED = 1e3."""
    problem = tune._problems()["half-car"]
    assert problem.states[:8] == ("z", "z_dot", "theta", "theta_dot", "z_uf", "z_uf_dot",
                                  "z_ur", "z_ur_dot") and problem.states[8] == "price"
    scale = dict(zip(problem.states, problem.scales, strict=True))
    e1 = np.linspace(0.002, 0.3, 9)
    e2 = np.linspace(0.5, 0.01, 9)
    states = ("z", "theta_dot", "price")
    idx = [problem.states.index(s) for s in states]

    def by_hand(e):
        return np.sqrt(sum((e[i] / scale[s]) ** 2 for i, s in zip(idx, states, strict=True))
                       / len(states))

    assert problem.score([e1], states) == pytest.approx(by_hand(e1), rel=1e-14)
    assert problem.score([e1, e2], states) == pytest.approx(
        (by_hand(e1) + by_hand(e2)) / 2, rel=1e-14)
    assert problem.score([e1], ("z_dot",)) == pytest.approx(e1[1] / scale["z_dot"], rel=1e-14)
    assert problem.score([e1, None], states) == pytest.approx((by_hand(e1) + 1e3) / 2)
    bad = e1.copy()
    bad[idx[1]] = np.nan
    assert problem.score([bad, e2], states) == pytest.approx((1e3 + by_hand(e2)) / 2)
    assert problem.score([np.full(9, np.inf)], states) == 1e3
    assert tune.FAILED == 1e3


def test_example1_objective_is_the_rms_error_after_the_transient_in_metres_and_m_per_s():
    """The objective of the paper's design on the training scenarios equals the RMS of
    simulate_example1's estimation errors over t ≥ 5 s (EX1_T0), over the scales 1 m and
    1 m/s, recomputed here from the records; the window matters (the transient is large)."""
    problem = tune._problems()["example1"]
    assert tune.EX1_T0 == 5.0 and problem.scales == (1.0, 1.0)
    design = problem.design(dict(problem.known[0]))
    value, each = tune.objective(problem, design, problem.train, ("x1", "x2"), smoke=True)
    mine = []
    for s in problem.train:
        res = simulate_example1(**design, **s.kwargs, t_final=tune.EX1_T0 + 0.5)
        assert res.settings["method"] == "imex" and res.status == 0
        late = res.t >= 5.0
        rms = np.sqrt(np.mean(res.error[late] ** 2, axis=0))  # [m, m/s]
        expected = np.sqrt((rms[0] ** 2 + rms[1] ** 2) / 2)
        assert each[s.name] == pytest.approx(expected, rel=1e-12)
        whole = np.sqrt(np.mean(np.sum(res.error ** 2, axis=1) / 2))
        assert whole > 1.5 * expected  # not vacuous: x̂(0) = [1, 4] against x(0) = [0.5, 0]
        mine.append(expected)
    assert value == pytest.approx(np.mean(mine), rel=1e-12)
    only_x2, _ = tune.objective(problem, design, problem.train[:1], ("x2",), smoke=True)
    res = simulate_example1(**design, **problem.train[0].kwargs, t_final=tune.EX1_T0 + 0.5)
    assert only_x2 == pytest.approx(np.sqrt(np.mean(res.error[res.t >= 5.0, 1] ** 2)),
                                    rel=1e-12)


def test_half_car_run_is_each_states_rms_error_and_the_price_fed_xhat_over_fed_x(monkeypatch):
    """Per episode: the eight RMS estimation errors, then the price of estimation = RMS heave
    acceleration of law (46) fed x̂ / that fed x (the same seed); a terminated episode: None.
    The episodes are stubbed: this checks the formula, tests/test_tune.py the rollouts."""
    from afo_gym.plants import half_car

    def metrics(acc, terminated=False, err=0.0):
        return {"rms_heave_acc": acc, "terminated": terminated,
                **{f"est_err_{s}": err + i for i, s in enumerate(half_car.STATE_NAMES)}}

    monkeypatch.setattr(tune, "_fed_true_heave", lambda scenario, smoke: [2.0, 4.0, 5.0])
    monkeypatch.setattr(tune, "_episodes", lambda design, scenario, smoke, feed="estimate": [
        metrics(3.0, err=0.5), metrics(5.0, err=0.25), metrics(1.0, terminated=True)])
    scenario = tune.Scenario("stub", {}, (0, 1, 2))
    runs = tune._run_half_car({}, scenario, False)
    np.testing.assert_array_equal(runs[0], [0.5 + i for i in range(8)] + [3.0 / 2.0])
    np.testing.assert_array_equal(runs[1], [0.25 + i for i in range(8)] + [5.0 / 4.0])
    assert runs[2] is None


def test_designs_keep_the_tuners_step_and_stretch_the_right_universes():
    """Example 1's designs keep IMEX at 1e-3 s (EX1_DT, EX1_METHOD); the half-car's
    scale_position multiplies the universes of x̂1, x̂3, x̂5, x̂7 (observer (47)'s positions)
    and scale_velocity those of x̂2, x̂4, x̂6, x̂8."""
    from afo_gym.plants.half_car import OBSERVER_RANGES

    ex1 = tune._problems()["example1"].design({"kappa": "T1.1", "k": 3.0, "c1": 1.0,
                                               "c2": 1.0, "sigma": 0.1})
    assert (ex1["dt"], ex1["method"]) == (1e-3, "imex") == (tune.EX1_DT, tune.EX1_METHOD)
    car = tune._problems()["half-car"].design({"kappa": "T1.1", "k": 15.0, "c1": 50.0,
                                               "c2": 50.0, "sigma": 0.1,
                                               "scale_position": 3.0, "scale_velocity": 0.5})
    for i, (lo, hi) in enumerate(OBSERVER_RANGES):
        factor = 3.0 if i in (0, 2, 4, 6) else 0.5
        assert car["ranges"][i] == [factor * lo, factor * hi]
    assert "scale_position" not in car and "scale_velocity" not in car
