"""Plant right-hand sides: half-car (eq. 43–45) and mass–spring–damper (eq. 41)."""

import numpy as np
import pytest

from afo_gym.plants import half_car, mass_spring_damper
from afo_gym.plants.half_car import HalfCarParams
from afo_gym.plants.mass_spring_damper import MassSpringDamperParams

P = HalfCarParams()


def _hc_rhs(x, u, w, params=P) -> np.ndarray:
    dx = np.empty(8)
    half_car.rhs(0.0, np.asarray(x, float), np.asarray(u, float), np.asarray(w, float),
                 params.to_array(), dx)
    return dx


def _hc_restated(x, u, w, p=P) -> np.ndarray:
    """docs/model.md §6 written out again; the wheels in the paper's form (eq. 44)."""
    z, zd, th, thd, zuf, zufd, zur, zurd = x
    f_f, f_r = u
    z_rf, z_rr = w
    c, s = np.cos(th), np.sin(th)
    z_sf, z_sr = z - p.a * s, z + p.b * s
    zdd = (-(p.B_f + p.B_r) * zd + (p.a * p.B_f - p.b * p.B_r) * thd * c
           - p.k_f * (z_sf - zuf) - p.k_r * (z_sr - zur) + p.B_f * zufd + p.B_r * zurd
           + f_f + f_r) / p.m_s
    thdd = (-(p.a**2 * p.B_f + p.b**2 * p.B_r) * thd * c**2 + (p.a * p.B_f - p.b * p.B_r) * zd * c
            + p.a * p.k_f * (z_sf - zuf) * c - p.b * p.k_r * (z_sr - zur) * c
            - (p.a * p.B_f * zufd - p.b * p.B_r * zurd) * c - p.a * f_f * c + p.b * f_r * c) / p.J_y
    zufdd = (p.B_f * (zd - p.a * thd * c - zufd) + (p.k_f + p.K_tf) * (z_sf - zuf) - p.K_tf * z
             + p.a * p.K_tf * s + p.K_tf * z_rf - f_f) / p.m_uf
    zurdd = (p.B_r * (zd + p.b * thd * c - zurd) + (p.k_r + p.K_tr) * (z_sr - zur) - p.K_tr * z
             - p.b * p.K_tr * s + p.K_tr * z_rr - f_r) / p.m_ur
    return np.array([zd, zdd, thd, thdd, zufd, zufdd, zurd, zurdd])


def _random_states(rng, n=50):
    scale = np.array([0.05, 0.5, 0.05, 0.5, 0.05, 2.0, 0.05, 2.0])
    x = rng.normal(size=(n, 8)) * scale
    x[:5, 2] = rng.uniform(-1.4, 1.4, 5)  # large pitch: the model is not small-angle
    return x, rng.normal(size=(n, 2)) * 2000.0, rng.uniform(0, 0.1, (n, 2))


def test_half_car_rest_on_flat_road_stays_at_rest():
    np.testing.assert_array_equal(_hc_rhs(np.zeros(8), np.zeros(2), np.zeros(2)), np.zeros(8))


def test_half_car_matches_restated_model():
    rng = np.random.default_rng(0)
    params = HalfCarParams(m_s=400.0, J_y=600.0, a=1.1, b=1.5, k_f=20000.0, B_r=1500.0,
                           K_tr=150000.0)
    for x, u, w in zip(*_random_states(rng), strict=True):
        for p in (P, params):
            np.testing.assert_allclose(_hc_rhs(x, u, w, p), _hc_restated(x, u, w, p),
                                       rtol=1e-10, atol=1e-9)


def test_half_car_momentum_balance_is_tire_forces():
    """m_s z̈ + m_uf z̈_uf + m_ur z̈_ur = K_tf(z_rf − z_uf) + K_tr(z_rr − z_ur): suspension and
    actuator forces are internal."""
    for x, u, w in zip(*_random_states(np.random.default_rng(1)), strict=True):
        dx = _hc_rhs(x, u, w)
        lhs = P.m_s * dx[1] + P.m_uf * dx[5] + P.m_ur * dx[7]
        tire = np.empty(2)
        half_car.tire_forces(x, w, P.to_array(), tire)
        np.testing.assert_allclose(tire, [P.K_tf * (w[0] - x[4]), P.K_tr * (w[1] - x[6])])
        np.testing.assert_allclose(lhs, tire.sum(), rtol=1e-9, atol=1e-6)


def test_half_car_unknown_f_is_rhs_without_road():
    """eq. (45): the road enters the wheel subsystems only, as d = K_t z_r / m_u."""
    for x, u, w in zip(*_random_states(np.random.default_rng(2)), strict=True):
        f = np.empty(4)
        half_car.unknown_f(x, u, P.to_array(), f)
        dx = _hc_rhs(x, u, w)
        d = np.array([0.0, 0.0, P.K_tf * w[0] / P.m_uf, P.K_tr * w[1] / P.m_ur])
        np.testing.assert_allclose(dx[1::2], f + d, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(dx[0::2], x[1::2])


def test_half_car_rhs_batch_matches_scalar():
    x, u, w = _random_states(np.random.default_rng(3), 10)
    batch = half_car.rhs_batch(0.0, x, u, w)
    np.testing.assert_array_equal(batch, np.stack([_hc_rhs(*a) for a in zip(x, u, w,
                                                                             strict=True)]))


def test_msd_matches_eq41():
    p = MassSpringDamperParams()
    rng = np.random.default_rng(4)
    for _ in range(50):
        x, u, t = rng.normal(size=2) * 2, rng.normal(size=1), rng.uniform(0, 20)
        M = 1.0 + 0.1 * np.sin(x[0])
        f = (-(2.0 * x[0] + 0.5 * x[0] ** 3) - (2.0 * x[1] + 0.5 * x[1] ** 2) + u[0]) / M
        d = 0.2 * np.sin(2 * t) * np.exp(-0.1 * t)
        out, dx = np.empty(1), np.empty(2)
        mass_spring_damper.unknown_f(x, u, p.to_array(), out)
        mass_spring_damper.rhs(t, x, u, np.zeros(2), p.to_array(), dx)
        np.testing.assert_allclose(out[0], f, rtol=1e-12)
        np.testing.assert_allclose(dx, [x[1], f + d / M], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("field, value", [("m_s", 0.0), ("K_tf", -1.0), ("a", np.nan)])
def test_half_car_params_validation(field, value):
    with pytest.raises(ValueError, match=field):
        HalfCarParams(**{field: value})
    with pytest.raises(ValueError, match="sprung_mass_scale"):
        P.scaled(0.0)


def test_msd_params_validation():
    with pytest.raises(ValueError, match="M0"):
        MassSpringDamperParams(M0=0.05, dM=0.1)
    with pytest.raises(ValueError, match="K0"):
        MassSpringDamperParams(K0=np.inf)


def test_half_car_scaled_keeps_radius_of_gyration():
    q = P.scaled(1.3)
    assert q.m_s == pytest.approx(1.3 * P.m_s)
    assert q.J_y / q.m_s == pytest.approx(P.J_y / P.m_s)
    assert q.K_tf == P.K_tf


# ---------------------------------------------------------------------------------------------
# The paper's constants (docs/model.md §5–6, Table 3) and the default observer designs (42), (47)


def test_half_car_defaults_are_table3():
    """m_s = 575 kg, m_uf = m_ur = 60 kg, J_y = 769 kg m², a = 1.38 m, b = 1.36 m,
    k_f = k_r = 16 812 N/m, B_f = B_r = 1000 N s/m, K_tf = K_tr = 190 000 N/m."""
    assert HalfCarParams() == HalfCarParams(
        m_s=575.0, m_uf=60.0, m_ur=60.0, J_y=769.0, a=1.38, b=1.36, k_f=16812.0, k_r=16812.0,
        B_f=1000.0, B_r=1000.0, K_tf=190000.0, K_tr=190000.0)
    np.testing.assert_array_equal(P.to_array(), [575.0, 60.0, 60.0, 769.0, 1.38, 1.36, 16812.0,
                                                 16812.0, 1000.0, 1000.0, 190000.0, 190000.0])


def test_msd_defaults_are_eq41():
    """M0 = 1, K0 = 2, B0 = 2, ΔK = 0.5, ΔB = 0.5, ΔM = 0.1 sin x1, d = 0.2 sin(2t) e^(−0.1t)."""
    p = MassSpringDamperParams()
    assert (p.M0, p.K0, p.B0, p.dK, p.dB, p.dM) == (1.0, 2.0, 2.0, 0.5, 0.5, 0.1)
    assert (p.d_amp, p.d_freq, p.d_decay) == (0.2, 2.0, 0.1)


def test_msd_pieces_of_eq41_one_at_a_time():
    """Each uncertain term of eq. (41) on its own: the cubic spring, the quadratic damper,
    the mass M0 + ΔM sin x1 and the decaying disturbance."""
    p = MassSpringDamperParams(M0=2.0, K0=3.0, B0=0.7, dK=0.4, dB=0.9, dM=0.5, d_amp=0.3,
                               d_freq=1.7, d_decay=0.2).to_array()

    def accel(x, u=0.0, t=0.0):
        dx = np.empty(2)
        mass_spring_damper.rhs(t, np.asarray(x, float), np.array([u]), np.zeros(0), p, dx)
        return dx[1]

    d = lambda t: 0.3 * np.sin(1.7 * t) * np.exp(-0.2 * t)  # noqa: E731
    x1 = 0.8
    M = 2.0 + 0.5 * np.sin(x1)
    assert accel([x1, 0.0]) == pytest.approx(-(3.0 * x1 + 0.4 * x1**3) / M, rel=1e-13)
    assert accel([0.0, -1.3]) == pytest.approx(-(0.7 * -1.3 + 0.9 * 1.69) / 2.0, rel=1e-13)
    assert accel([0.0, 0.0], u=1.5) == pytest.approx(0.75, rel=1e-13)
    assert accel([0.0, 0.0], t=2.2) == pytest.approx(d(2.2) / 2.0, rel=1e-13)
    assert accel([x1, 0.0], t=2.2) - accel([x1, 0.0]) == pytest.approx(d(2.2) / M, rel=1e-12)


def test_half_car_road_enters_each_wheel_alone():
    """A road height under one wheel accelerates only that wheel: K_t z_r / m_u (eq. 45)."""
    params = HalfCarParams(m_uf=55.0, m_ur=70.0, K_tf=180000.0, K_tr=210000.0)
    for j, (k_t, m_u, row) in enumerate(((180000.0, 55.0, 5), (210000.0, 70.0, 7))):
        w = np.zeros(2)
        w[j] = 0.01
        d = _hc_rhs(np.zeros(8), np.zeros(2), w, params)
        expected = np.zeros(8)
        expected[row] = k_t * 0.01 / m_u
        np.testing.assert_allclose(d, expected, rtol=1e-13, atol=1e-12)


def test_default_observer_42_is_the_papers():
    """Example 1: T1.5, k = 2, k_o = 1000, c₁ = 8, c₂ = 120, σ = 0.3, μ = 1 (the project's
    default), η̂ = [x̂1, x̂2, u], five memberships A1…A5 per input (eq. 42)."""
    from afo_gym.paper import EXAMPLE1_MU

    obs = mass_spring_damper.default_observer()
    assert (obs.kappa, obs.k, obs.k_o, obs.c1, obs.c2, obs.sigma) == ("T1.5", 2.0, 1000.0, 8.0,
                                                                      120.0, 0.3)
    assert obs.mu == EXAMPLE1_MU == 1.0
    assert obs.orders == (2,) and obs.eta_index == (0, 1, 2) and obs.theta0 is None
    eta = np.linspace(-1.2, 1.2, 49)
    raw = np.stack([1 / (1 + np.exp(18.38 * (eta + 0.75))), np.exp(-(eta + 0.5) ** 2 / 0.09),
                    np.exp(-eta**2 / 0.09), np.exp(-(eta - 0.5) ** 2 / 0.09),
                    1 / (1 + np.exp(-18.38 * (eta - 0.75)))], axis=1)
    for part in obs.grid.partitions:
        np.testing.assert_allclose(part.memberships(eta), raw / raw.sum(axis=1, keepdims=True),
                                   rtol=1e-12)


def test_default_observer_47_is_the_papers():
    """Example 2: four T1.1 subsystems of order 2, k = 15, c₁ = c₂ = 50, σ = 0.1, η̂ = x̂,
    three triangles per input on [−0.04, 0.04] (x̂1, x̂3), [−0.4, 0.4] (x̂2, x̂4),
    [−0.2, 0.12] (x̂5, x̂7), [−1.5, 1.5] (x̂6, x̂8)."""
    obs = half_car.default_observer()
    assert (obs.kappa, obs.k, obs.c1, obs.c2, obs.sigma) == ("T1.1", 15.0, 50.0, 50.0, 0.1)
    assert obs.orders == (2, 2, 2, 2) and obs.eta_index == tuple(range(8))
    ranges = [(-0.04, 0.04), (-0.4, 0.4), (-0.04, 0.04), (-0.4, 0.4), (-0.2, 0.12), (-1.5, 1.5),
              (-0.2, 0.12), (-1.5, 1.5)]
    for part, (lo, hi) in zip(obs.grid.partitions, ranges, strict=True):
        assert part.centers == pytest.approx((lo, (lo + hi) / 2, hi), abs=1e-15)
    assert obs.grid.n_rules == 6561


def test_defaults_where_the_paper_is_silent():
    """docs/model.md: μ of Example 1 = 1; bump amplitude l_r = 0.05 m; Example 2 starts at rest
    with θ(0) = 0; its noise std is 1e-3 (m, rad), drawn at 1 kHz and held."""
    from afo_gym.paper import EXAMPLE1_MU, EXAMPLE2_NOISE_STD, simulate_example2
    from afo_gym.roads import BumpRoad
    from afo_gym.sim import sensor_noise

    assert EXAMPLE1_MU == 1.0 and BumpRoad().amplitude == 0.05 and EXAMPLE2_NOISE_STD == 1e-3
    res = simulate_example2("passive", t_final=0.01)
    np.testing.assert_array_equal(res.x[0], 0.0)
    np.testing.assert_array_equal(res.x_hat[0], 0.0)
    assert res.theta_norm[0] == 0.0
    held = sensor_noise(np.random.default_rng(0), 40, 1, 4, 1e-3, dt=2.5e-4)
    assert [len(np.unique(held[:, 0, 0][i:i + 4])) for i in range(0, 40, 4)] == [1] * 10
    assert len(np.unique(held[:, 0, 0])) == 10  # a new draw every 1 ms


def test_measured_states_are_each_chains_first_read_only():
    """y = [x_1, x_3, …]: the first state of each chain (eq. 1), one read-only array."""
    for spec, expected in ((half_car.SPEC, [0, 2, 4, 6]), (mass_spring_damper.SPEC, [0])):
        idx = spec.output_index
        np.testing.assert_array_equal(idx, expected)
        assert spec.output_index is idx and not idx.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            idx[0] = 1
