"""The paper's two simulation studies (Section 5) with the project's defaults.

Bounds below are the largest values measured with the defaults (adaptation on and off; noise
seeds 0–5), times 1.5, rounded up; docs/reproduction.md lists the measured values.  Windows:
t ≥ 5 s for Example 1, t ≥ 1 s for Example 2 (the rear bump at 3–3.25 s is inside it: the
road is an input the observer does not know, so Example 2's errors do not vanish).
"""

import numpy as np
import pytest

from afo_gym._checks import UnexpectedKeywordError
from afo_gym.paper import simulate_example1, simulate_example2

EX1_T0, EX2_T0 = 5.0, 1.0
EX1_BOUND = {"rms": [1.1e-4, 0.42], "max": [1.6e-4, 0.61]}
# Per-state bounds for x = [z, ż, θ, θ̇, z_uf, ż_uf, z_ur, ż_ur] (m, m/s, rad, rad/s).
EX2_BOUND = {
    "passive": {"rms": [3.6e-3, 0.12, 3.2e-3, 0.11, 7.2e-4, 0.021, 0.011, 0.44],
                "max": [0.011, 0.37, 0.011, 0.35, 5.1e-3, 0.21, 0.067, 2.5]},
    "true": {"rms": [4.1e-4, 0.015, 4.0e-4, 0.014, 1.6e-3, 0.095, 0.013, 0.52],
             "max": [2.4e-3, 0.090, 2.3e-3, 0.079, 0.012, 0.65, 0.071, 3.0]},
    "noise": {"rms": [4.9e-4, 0.015, 4.8e-4, 0.015, 1.7e-3, 0.095, 0.013, 0.52],
              "max": [2.7e-3, 0.091, 2.8e-3, 0.083, 0.012, 0.65, 0.071, 3.0]},
    "estimate": {"rms": [1.7e-3, 0.057, 2.0e-3, 0.070, 5.1e-4, 0.014, 0.013, 0.48],
                 "max": [8.9e-3, 0.34, 0.012, 0.42, 4.3e-3, 0.15, 0.076, 2.9]},
}
EX2_CASES = {"passive": ("passive", "true", 0.0), "true": ("backstepping", "true", 0.0),
             "noise": ("backstepping", "true", 1e-3),
             "estimate": ("backstepping", "estimate", 0.0)}


def _errors(res, t0):
    e = res.error[res.t >= t0]
    return np.sqrt(np.mean(e**2, axis=0)), np.abs(e).max(axis=0)


@pytest.fixture(scope="module")
def ex1():
    return {ad: simulate_example1(adaptation=ad) for ad in (True, False)}


@pytest.fixture(scope="module")
def ex2():
    return {(case, ad): simulate_example2(*args, adaptation=ad)
            for case, args in EX2_CASES.items() for ad in (True, False)}


@pytest.mark.parametrize("adaptation", [True, False])
def test_example1_errors_after_transient(ex1, adaptation):
    res = ex1[adaptation]
    assert res.status == 0 and res.t[-1] == pytest.approx(20.0)
    np.testing.assert_allclose(res.error[0], [0.5, 4.0])
    rms, mx = _errors(res, EX1_T0)
    assert np.all(rms <= EX1_BOUND["rms"]) and np.all(mx <= EX1_BOUND["max"])


@pytest.mark.parametrize("case", sorted(EX2_CASES))
@pytest.mark.parametrize("adaptation", [True, False])
def test_example2_errors_after_transient(ex2, case, adaptation):
    res = ex2[case, adaptation]
    assert res.status == 0 and res.t[-1] == pytest.approx(5.0)
    rms, mx = _errors(res, EX2_T0)
    assert np.all(rms <= EX2_BOUND[case]["rms"]), rms
    assert np.all(mx <= EX2_BOUND[case]["max"]), mx


def test_adaptation_ablation(ex1, ex2):
    """θ moves when adapted and stays θ₀ = 0 when frozen; adapting never costs more than 5 % of
    any state's RMS error.  (It does not gain more either: docs/reproduction.md.)"""
    pairs = [(ex1[True], ex1[False], EX1_T0)] + [
        (ex2[c, True], ex2[c, False], EX2_T0) for c in EX2_CASES]
    for on, off, t0 in pairs:
        assert on.theta_norm.max() > 1e-4
        np.testing.assert_array_equal(off.theta_norm, 0.0)
        np.testing.assert_array_equal(off.f_hat, 0.0)
        assert np.all(_errors(on, t0)[0] <= 1.05 * _errors(off, t0)[0])


def test_noise_barely_changes_estimation_error(ex2):
    """Case 3 of the paper: with σ = 1e-3 noise on y the errors stay within 1.5× of case 2."""
    quiet, noisy = _errors(ex2["true", True], EX2_T0)[0], _errors(ex2["noise", True], EX2_T0)[0]
    assert np.all(noisy <= 1.5 * quiet)
    assert not np.array_equal(ex2["true", True].x_hat, ex2["noise", True].x_hat)
    np.testing.assert_array_equal(ex2["true", True].x, ex2["noise", True].x)  # law sees true x


def test_estimate_feedback_sits_between_passive_and_true_state(ex2):
    peak = {c: np.abs(ex2[c, True].x[:, 0]).max() for c in ("passive", "true", "estimate")}
    assert peak["true"] < peak["estimate"] < peak["passive"]


def test_example2_rk4_step_converged_passive():
    """Passive (no sampled controller): RK4 at the default 1e-3 s equals 1e-4 s to 1e-6."""
    coarse = simulate_example2("passive")
    fine = simulate_example2("passive", dt=1e-4, record_every=10)
    np.testing.assert_allclose(coarse.t, fine.t, atol=1e-9)
    assert np.abs(coarse.x - fine.x).max() < 1e-6
    assert np.abs(coarse.x_hat - fine.x_hat).max() < 1e-6


@pytest.mark.parametrize("feedback", ["true", "estimate"])
def test_example2_active_converges_first_order_in_control_hold(feedback):
    """Law (46) is sampled once per step and held: halving dt halves the difference (order 1),
    the integrator's own error being far below it."""
    runs = [simulate_example2("backstepping", feedback, dt=dt, record_every=int(round(1e-3 / dt)))
            for dt in (1e-3, 5e-4, 2.5e-4)]
    d1, d2 = (np.abs(a.x - b.x).max() for a, b in zip(runs, runs[1:], strict=False))
    assert 1.7 < d1 / d2 < 2.3


def _ex1_dt_check(dt, t_final=8.0):
    """max |ẽ1(dt) − ẽ1(dt/2)| and the share of equal signs of ẽ1 for t ≥ 5 s."""
    a = simulate_example1(dt=dt, t_final=t_final, record_every=1)
    b = simulate_example1(dt=dt / 2, t_final=t_final, record_every=2)
    m = a.t >= EX1_T0
    np.testing.assert_allclose(a.t, b.t, atol=1e-9)
    e_a, e_b = a.error[m, 0], b.error[m, 0]
    return np.abs(e_a - e_b).max(), np.mean(np.sign(e_a) == np.sign(e_b))


def test_example1_default_step_is_converged_and_large_step_is_not():
    """MODEL.md §7: arctan with k_o μ = 1000 limits RK4 to dt ≲ 7e-4.  At the default 1e-4 the
    sliding error ẽ1 (≈7e-5) agrees with dt/2 to 1e-6 with the same sign; at 1e-3 it does not
    (a smooth but false equilibrium, ẽ1 of the wrong sign ~40 % of the time)."""
    diff, same_sign = _ex1_dt_check(1e-4)
    assert diff < 1e-6 and same_sign > 0.99
    diff, same_sign = _ex1_dt_check(1e-3)
    assert diff > 1e-5 and same_sign < 0.9


@pytest.mark.parametrize("call, kwargs, match", [
    (simulate_example1, dict(t_final=-1.0), "t_final"),
    (simulate_example1, dict(dt=0.0), "dt"),
    (simulate_example1, dict(dt=30.0), "dt"),
    (simulate_example1, dict(method="rk45"), "method"),
    (simulate_example1, dict(record_every=0), "record_every"),
    (simulate_example1, dict(x0=[1.0, 2.0, 3.0]), "x0"),
    (simulate_example1, dict(x_hat0=[np.nan, 0.0]), "x_hat0"),
    (simulate_example1, dict(k=1.0), "k"),
    (simulate_example1, dict(mu=-1.0), "mu"),
    (simulate_example1, dict(kappa="T9.9"), "corrective"),
    (simulate_example1, dict(params="heavy"), "params"),
    (simulate_example2, dict(controller="lqr"), "controller"),
    (simulate_example2, dict(feedback="noisy"), "feedback"),
    (simulate_example2, dict(noise_std=-1.0), "noise_std"),
    (simulate_example2, dict(road_amplitude=-0.1), "amplitude"),
    (simulate_example2, dict(ranges=((-1, 1),) * 7), "ranges"),
    (simulate_example2, dict(record_every=2.5), "record_every"),
    (simulate_example2, dict(sigma=0.0), "sigma"),
    (simulate_example2, dict(controller="backstepping", gains=(1, 1, 3e-6)), "gains"),
])
def test_bad_overrides_raise(call, kwargs, match):
    with pytest.raises(ValueError, match=match):
        call(**{"t_final": 0.01, **kwargs})


@pytest.mark.parametrize("call", [simulate_example1, simulate_example2])
@pytest.mark.parametrize("kwargs, match", [
    (dict(dt="1"), "dt must be a number, got '1'"),
    (dict(t_final="1"), "t_final must be a number"),
    (dict(noise_std="a"), "noise_std must be a number"),
    (dict(seed=-1), "seed must be an integer >= 0"),
    (dict(seed="a"), "seed must be an integer"),
    (dict(seed=1.0), "seed must be an integer"),
    (dict(record_every="1"), "record_every must be an integer"),
    (dict(method=["rk4"]), "method must be one of"),
    (dict(params=0), "params must be a"),
])
def test_bad_setting_types_name_the_argument(call, kwargs, match):
    """A setting of the wrong type raises ValueError naming it (before: numpy's ufunc or
    SeedSequence errors, or params=0 silently read as the nominal plant)."""
    with pytest.raises(ValueError, match=match):
        call(**{"t_final": 0.01, **kwargs})


@pytest.mark.parametrize("kwargs, match", [
    (dict(amplitude="1"), "amplitude must be a number"),
    (dict(period="2"), "period must be a number"),
    (dict(input=["sine"]), "input must be one of"),
    (dict(membership_scale="abc"), "membership_scale must be 3 finite numbers"),
])
def test_bad_example1_input_names_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate_example1(t_final=0.01, **kwargs)


@pytest.mark.parametrize("call, name", [(simulate_example1, "simulate_example1"),
                                        (simulate_example2, "simulate_example2")])
def test_unknown_override_is_an_unexpected_keyword(call, name):
    """An unknown override is a TypeError in Python's words (and a ValueError), as for the
    envs: rule of afo_gym/_checks.py."""
    with pytest.raises(UnexpectedKeywordError,
                       match=rf"{name}\(\) got an unexpected keyword argument 'foo'"):
        call(t_final=0.01, foo=1)
    with pytest.raises(TypeError):
        call(t_final=0.01, gain=3.0)
