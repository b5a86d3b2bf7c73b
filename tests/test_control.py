"""The backstepping suspension law (46)."""

import numpy as np
import pytest

from afo_gym.control import (
    BACKSTEPPING,
    HOLD,
    SINE_WAVE,
    SQUARE_WAVE,
    BacksteppingGains,
    Controller,
    backstepping_errors,
    backstepping_force,
)
from afo_gym.paper import simulate_example2
from afo_gym.plants import half_car
from afo_gym.plants.half_car import HalfCarParams

CASES = [(HalfCarParams(), BacksteppingGains()),
         (HalfCarParams(m_s=450.0, a=1.2, b=1.5, K_tr=170000.0),
          BacksteppingGains(c1=2.0, c2=3.0, kappa=1e-5))]


def _closed_loop(x, params, gains):
    u = backstepping_force(x, params, gains)
    dx = np.empty(8)
    half_car.rhs(0.0, x, u, np.zeros(2), params.to_array(), dx)
    return dx


@pytest.mark.parametrize("params, gains", CASES)
def test_error_dynamics_on_flat_road(params, gains):
    """With the true state and a flat road: ż1 = −c₁z1 + z2, ż2 = −z1 − c₂z2 (chain rule with a
    central difference along ẋ)."""
    rng = np.random.default_rng(0)
    scale = np.array([0.05, 0.5, 0.05, 0.5, 0.02, 1.0, 0.02, 1.0])
    for _ in range(30):
        x = rng.normal(size=8) * scale
        x[2] = rng.uniform(-0.6, 0.6)
        dx = _closed_loop(x, params, gains)
        h = 1e-6 / np.linalg.norm(dx)
        zdot = (backstepping_errors(x + h * dx, params, gains)
                - backstepping_errors(x - h * dx, params, gains)) / (2 * h)
        z1, z2 = backstepping_errors(x, params, gains)
        expected = [-gains.c1 * z1 + z2, -z1 - gains.c2 * z2]
        np.testing.assert_allclose(zdot, expected, rtol=1e-5,
                                   atol=1e-6 * (abs(z1) + abs(z2)))


def test_law_vanishes_at_rest_and_is_batched():
    np.testing.assert_array_equal(backstepping_force(np.zeros(8)), np.zeros(2))
    x = np.random.default_rng(1).normal(size=(5, 8)) * 0.01
    batched = backstepping_force(x)
    assert batched.shape == (5, 2)
    np.testing.assert_array_equal(batched, np.stack([backstepping_force(r) for r in x]))
    np.testing.assert_array_equal(backstepping_errors(x).shape, (5, 2))


def test_law_lowers_peak_heave_on_the_bump():
    passive = simulate_example2("passive")
    active = simulate_example2("backstepping", "true")
    peak_p, peak_a = np.abs(passive.x[:, 0]).max(), np.abs(active.x[:, 0]).max()
    assert peak_a < 0.5 * peak_p
    # It acts against the body motion: nonzero forces while the bumps are crossed.
    assert np.abs(active.u).max() > 100.0


@pytest.mark.parametrize("bad", [np.zeros(7), np.zeros((2, 9)), np.zeros((1, 2, 8, 1)),
                                 np.full(8, np.nan), np.array([0, 0, np.inf, 0, 0, 0, 0, 0.0])])
def test_bad_state_raises(bad):
    with pytest.raises(ValueError, match="x"):
        backstepping_force(bad)
    with pytest.raises(ValueError, match="x"):
        backstepping_errors(bad)


@pytest.mark.parametrize("name, value", [("c1", 0.0), ("c2", -1.0), ("kappa", np.nan),
                                         ("c1", "1")])
def test_gains_validation(name, value):
    with pytest.raises(ValueError, match=name):
        BacksteppingGains(**{name: value})


def _law46_restated(x, p: HalfCarParams, g: BacksteppingGains) -> np.ndarray:
    """docs/model.md §6, law (46), written out term by term."""
    kap, c1, c2 = g.kappa, g.c1, g.c2
    c, s = np.cos(x[2]), np.sin(x[2])
    z_sf, z_sr = x[0] - p.a * s, x[0] + p.b * s
    z1 = x[0] + kap * (p.m_s * x[1] + p.m_uf * x[5] + p.m_ur * x[7])
    z2 = x[1] - kap * ((p.K_tf + p.K_tr) * x[0] - (p.a * p.K_tf - p.b * p.K_tr) * s
                       - p.K_tf * (z_sf - x[4]) - p.K_tr * (z_sr - x[6])) + c1 * z1
    u1 = p.m_s * (kap * (p.K_tf + p.K_tr) * x[1] - kap * p.K_tf * (x[1] - p.a * x[3] * c - x[5])
                  + (c1**2 - 1) * z1) + (p.B_f + p.B_r) * x[1] + p.k_f * (z_sf - x[4]) \
        - p.B_f * x[5]
    u2 = p.m_s * (-kap * (p.a * p.K_tf - p.b * p.K_tr) * x[3] * c
                  - kap * p.K_tr * (x[1] + p.b * x[3] * c - x[7]) - (c1 + c2) * z2) \
        - (p.a * p.B_f - p.b * p.B_r) * x[3] * c + p.k_r * (z_sr - x[6]) - p.B_r * x[7]
    return np.array([z1, z2, u1, u2])


@pytest.mark.parametrize("params, gains", CASES)
def test_law46_is_the_restated_formula(params, gains):
    """Each force on its own (the error dynamics above fix only u1 + u2)."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = rng.normal(size=8) * [0.05, 0.5, 0.2, 0.5, 0.02, 1.0, 0.02, 1.0]
        expected = _law46_restated(x, params, gains)
        np.testing.assert_allclose(backstepping_errors(x, params, gains), expected[:2],
                                   rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(backstepping_force(x, params, gains), expected[2:],
                                   rtol=1e-10, atol=1e-8)


def test_gains_default_to_the_papers():
    """c₁ = c₂ = 1, κ = 0.000003 (Example 2)."""
    g = BacksteppingGains()
    assert (g.c1, g.c2, g.kappa) == (1.0, 1.0, 3e-6)


def test_square_wave_is_example1s_input():
    """u = +A for (t mod P) < P/2, else −A (docs/model.md §5: A = 1, P = 2 s), run in the core."""
    from afo_gym.control import Controller
    from afo_gym.paper import example1_observer
    from afo_gym.plants import MASS_SPRING_DAMPER
    from afo_gym.sim import Simulator

    amp, period, dt = 0.7, 0.3, 1e-3
    sim = Simulator(MASS_SPRING_DAMPER, example1_observer(kappa="T1.1"), 1, dt)
    sim.reset([0.0, 0.0], [0.0, 0.0])
    rec = sim.advance(900, controller=Controller.square_wave(amp, period), record_every=1)
    t = rec.t[:, 0]
    expected = np.where((t % period) < period / 2, amp, -amp)
    np.testing.assert_array_equal(rec.u[:, 0, 0], expected)
    assert np.mean(expected > 0) == pytest.approx(0.5, abs=0.01)  # three whole periods


@pytest.mark.parametrize("spec, n", [(HOLD, 1), (SQUARE_WAVE, 2), (SINE_WAVE, 2),
                                     (BACKSTEPPING, 15)])
def test_builtin_laws_declare_and_check_their_parameter_count(spec, n):
    """Each built-in law says how many parameters it reads; a Controller with another count
    raises naming the law (a short vector was read past its end by the compiled law)."""
    assert spec.n_params == n
    Controller(spec, np.ones(n))
    for bad in (n - 1, n + 1):
        if bad < 1:
            continue
        with pytest.raises(ValueError, match=f"params of controller '{spec.name}' must have "
                                             f"{n} entries, got {bad}"):
            Controller(spec, np.ones(bad))
    assert Controller.backstepping().params.size == BACKSTEPPING.n_params


@pytest.mark.parametrize("make, args, match", [
    (Controller.square_wave, (1.0, "2"), "period must be a number"),
    (Controller.square_wave, (np.nan, 2.0), "amplitude must be finite"),
    (Controller.sine_wave, (1.0, -2.0), "period must be > 0"),
    (Controller.sine_wave, ("1", 2.0), "amplitude must be a number"),
])
def test_wave_inputs_name_the_bad_argument(make, args, match):
    with pytest.raises(ValueError, match=match):
        make(*args)
