"""The extended Kalman filter baseline on the half-car (afo_gym.ekf)."""

from __future__ import annotations

import numpy as np
import pytest

from afo_gym.ekf import EKFSettings, HalfCarEKF, _jacobian
from afo_gym.paper import example2_observer
from afo_gym.plants import HALF_CAR, half_car
from afo_gym.plants.half_car import HalfCarParams
from afo_gym.roads import BumpRoad, ISO8608Road
from afo_gym.sim import Simulator, sensor_noise

DT, HOLD = 1e-3, 5  # plant step and steps per control period
CTRL_DT = DT * HOLD
NOISE_STD = 1e-3
# A wrong start: one initial-std of every state, signs mixed.
X_HAT0 = np.array([0.05, -0.5, 0.05, 0.5, -0.05, 1.0, 0.05, -1.0])
T_TRANSIENT = 0.5  # s; the front bump starts here
# Per-state RMS bounds on the bump after the transient (measured ≤ 0.73 × these, seeds 0–4).
EKF_RMS_BOUND = np.array([6e-4, 1.3e-2, 6e-4, 1.3e-2, 1.2e-3, 0.15, 1.2e-3, 0.15])


def _simulate(road: np.ndarray, x0: np.ndarray, x_hat0: np.ndarray, t_final: float,
              noise_std: float, u=None, settings: EKFSettings | None = None, seed: int = 0,
              params: HalfCarParams | None = None) -> dict[str, np.ndarray]:
    """True plant + fuzzy observer (Simulator, 1 ms RK4) and the EKF fed every 5 ms."""
    n = int(round(t_final / DT))
    sim = Simulator(HALF_CAR, example2_observer(), n=1, dt=DT, params=params)
    sim.reset(x0, x_hat0, road=road[None])
    noise = sensor_noise(np.random.default_rng(seed), n + HOLD, 1, 4, noise_std, DT)
    ekf = HalfCarEKF(settings)
    ekf.reset(x_hat0)
    out = {k: [] for k in ("t", "x", "ekf", "fuzzy", "road_hat", "P")}
    for k in range(n // HOLD):
        uk = np.zeros(2) if u is None else u(k * CTRL_DT)
        sim.advance(HOLD, u=uk[None], noise=noise[k * HOLD:(k + 1) * HOLD])
        y = sim.outputs + noise[(k + 1) * HOLD]  # the sample held from t_{k+1}
        out["ekf"].append(ekf.step(y, uk, CTRL_DT)[0])
        out["t"].append(sim.t[0])
        out["x"].append(sim.x[0].copy())
        out["fuzzy"].append(sim.x_hat[0].copy())
        out["road_hat"].append(ekf.road_hat[0])
        out["P"].append(ekf.P[0])
    res = {k: np.array(v) for k, v in out.items()}
    res["road"] = road[2 * HOLD::2 * HOLD][: len(res["t"])]
    return res


def _bump_road(t_final: float) -> np.ndarray:
    n = int(round(t_final / DT))
    return BumpRoad().sample(np.arange(2 * n + 3) * (DT / 2))


def _rms(e: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(e**2, axis=0))


def _print_rms(title: str, ekf: np.ndarray, fuzzy: np.ndarray) -> None:
    print(f"\nper-state RMS error, {title}")
    print("state      " + " ".join(f"{s:>10}" for s in half_car.STATE_NAMES))
    print("EKF        " + " ".join(f"{v:10.2e}" for v in ekf))
    print("fuzzy obs. " + " ".join(f"{v:10.2e}" for v in fuzzy))


@pytest.fixture(scope="module")
def bump_run() -> dict[str, np.ndarray]:
    return _simulate(_bump_road(5.0), np.zeros(8), X_HAT0, 5.0, NOISE_STD)


def test_error_shrinks_from_a_wrong_start(bump_run):
    t, err = bump_run["t"], bump_run["ekf"] - bump_run["x"]
    scale = np.asarray(EKFSettings().initial_std[:8])
    initial = np.linalg.norm(X_HAT0 / scale)
    window = (t > T_TRANSIENT - 0.1) & (t <= T_TRANSIENT)  # the noise floor, before the bump
    late = np.sqrt(np.mean(np.sum((err[window] / scale) ** 2, axis=1)))
    assert late < 0.1 * initial
    # Positions are measured: they settle to the noise level.
    assert np.all(_rms(err[window][:, ::2]) < 2 * NOISE_STD)


def test_rms_error_on_the_bump_vs_fuzzy_observer(bump_run):
    keep = bump_run["t"] > T_TRANSIENT
    ekf = _rms((bump_run["ekf"] - bump_run["x"])[keep])
    fuzzy = _rms((bump_run["fuzzy"] - bump_run["x"])[keep])
    _print_rms("bump, noise 1e-3, t > 0.5 s", ekf, fuzzy)
    road = _rms((bump_run["road_hat"] - bump_run["road"])[keep])
    print(f"EKF road-height RMS error: front {road[0]:.2e} m, rear {road[1]:.2e} m")
    assert np.all(ekf < EKF_RMS_BOUND)


@pytest.mark.parametrize("mass_scale", [0.8, 1.25])
def test_a_different_load_is_still_tracked(mass_scale):
    """The plant's body is lighter/heavier than the EKF's nominal model."""
    res = _simulate(_bump_road(5.0), np.zeros(8), X_HAT0, 5.0, NOISE_STD,
                    params=HalfCarParams().scaled(mass_scale))
    keep = res["t"] > T_TRANSIENT
    ekf = _rms((res["ekf"] - res["x"])[keep])
    _print_rms(f"bump, sprung mass x{mass_scale}", ekf,
               _rms((res["fuzzy"] - res["x"])[keep]))
    assert np.all(ekf < 1.5 * EKF_RMS_BOUND)


def test_covariance_is_consistent_on_the_modelled_road():
    """On an ISO 8608 class-C road at 20 m/s (the road the noise model assumes) the mean NEES
    of [x, z_r] is near its 10 degrees of freedom (measured ≈ 7.2: the acceleration noise makes
    the filter a little conservative)."""
    n = int(round(5.0 / DT))
    road = ISO8608Road().sample(np.arange(2 * n + 3) * (DT / 2), rng=np.random.default_rng(0))
    road -= road[0]  # start at rest
    res = _simulate(road, np.zeros(8), np.zeros(8), 5.0, NOISE_STD)
    keep = res["t"] > T_TRANSIENT
    err = np.concatenate([res["ekf"] - res["x"], res["road_hat"] - res["road"]], axis=1)[keep]
    nees = np.einsum("ti,tij,tj->t", err, np.linalg.inv(res["P"][keep]), err)
    _print_rms("ISO 8608 class C at 20 m/s, noise 1e-3, t > 0.5 s",
               _rms((res["ekf"] - res["x"])[keep]), _rms((res["fuzzy"] - res["x"])[keep]))
    print(f"mean NEES {nees.mean():.2f} (10 dof)")
    assert 4.0 < nees.mean() < 13.0


def test_covariance_stays_symmetric_positive_definite(bump_run):
    P = bump_run["P"]
    np.testing.assert_array_equal(P, np.transpose(P, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_exact_outputs_on_a_flat_road_track_closely():
    """No noise, a known force, a wrong start: x̂ converges to the truth."""
    t_final = 3.0
    road = np.zeros((2 * int(round(t_final / DT)) + 3, 2))
    x0 = np.array([0.03, 0.0, 0.02, 0.0, 0.01, 0.0, -0.01, 0.0])

    def force(t: float) -> np.ndarray:
        return np.array([400.0 * np.sin(2 * np.pi * 1.5 * t), -300.0 * np.cos(2 * np.pi * t)])

    res = _simulate(road, x0, np.zeros(8), t_final, 0.0, u=force)
    err = np.abs(res["ekf"] - res["x"])[res["t"] > 1.0]
    assert np.max(err[:, ::2]) < 1e-8  # measured 2e-10
    assert np.max(err[:, 1::2]) < 1e-5  # measured 1.2e-6 (wheel speeds reach 0.75 m/s)
    assert np.max(np.abs(res["road_hat"][res["t"] > 1.0])) < 1e-7


def test_prediction_follows_the_nonlinear_plant():
    """With a huge R the update is inert and the mean is RK4 of the plant's rhs (large pitch)."""
    t_final, x0 = 1.0, np.array([0.05, 0.2, 0.3, -0.5, 0.02, 0.1, -0.02, 0.3])
    road = np.zeros((2 * int(round(t_final / DT)) + 3, 2))
    errors = []
    for substeps in (1, 2, 5):
        settings = EKFSettings(meas_std=(1e3,) * 4, substeps=substeps)
        res = _simulate(road, x0, x0, t_final, 0.0, u=lambda t: np.array([800.0, -500.0]),
                        settings=settings)
        errors.append(np.max(np.abs(res["ekf"] - res["x"])))
    assert errors[0] < 1e-3  # one 5 ms RK4 step; velocities reach 2.6 m/s
    assert errors[1] < errors[0] / 10  # fourth order
    assert errors[2] < 1e-12  # the same 1 ms RK4 steps as the plant


@pytest.mark.parametrize("params", [HalfCarParams(), "asymmetric"], ids=["nominal", "asymmetric"])
def test_jacobian_matches_differences_of_the_plant_rhs(params):
    """∂ż/∂z by central differences of the plant's rhs, also with front ≠ rear constants (the
    nominal car has m_uf = m_ur, K_tf = K_tr, k_f = k_r, B_f = B_r: a swapped index hides)."""
    params = ASYMMETRIC if params == "asymmetric" else params
    p, rng = params.to_array(), np.random.default_rng(3)
    for _ in range(5):
        z = rng.normal(size=10) * [0.05, 0.5, 0.3, 1.0, 0.05, 1.0, 0.05, 1.0, 0.05, 0.05]
        u = rng.normal(size=2) * 500.0
        A = np.empty((10, 10))
        _jacobian(z, u, p, A)

        def f(zz, u=u):
            return np.concatenate([half_car.rhs_batch(0.0, zz[:8], u, zz[8:], params)[0],
                                   [0.0, 0.0]])

        h = 1e-6
        num = np.stack([(f(z + h * e) - f(z - h * e)) / (2 * h) for e in np.eye(10)], axis=1)
        np.testing.assert_allclose(A, num, rtol=0, atol=1e-7)


def _random_inputs(rng: np.random.Generator, n: int, steps: int) -> tuple[np.ndarray, ...]:
    y = 0.02 * np.cumsum(rng.normal(size=(steps, n, 4)), axis=0) / np.sqrt(steps)
    return y, 300.0 * rng.normal(size=(steps, n, 2))


def test_batch_equals_singles():
    rng, n, steps = np.random.default_rng(7), 3, 60
    x0 = 0.01 * rng.normal(size=(n, 8))
    y, u = _random_inputs(rng, n, steps)
    batch = HalfCarEKF(n=n)
    batch.reset(x0)
    singles = [HalfCarEKF() for _ in range(n)]
    for i, s in enumerate(singles):
        s.reset(x0[i])
    for k in range(steps):
        xb = batch.step(y[k], u[k], CTRL_DT)
        for i, s in enumerate(singles):
            np.testing.assert_array_equal(xb[i], s.step(y[k, i][None], u[k, i][None], CTRL_DT)[0])
    for i, s in enumerate(singles):
        np.testing.assert_array_equal(batch.P[i], s.P[0])
        np.testing.assert_array_equal(batch.road_hat[i], s.road_hat[0])


def test_masked_reset_restarts_only_the_selected():
    rng = np.random.default_rng(8)
    y, u = _random_inputs(rng, 3, 10)
    ekf = HalfCarEKF(n=3)
    ekf.reset(np.zeros(8))
    for k in range(10):
        ekf.step(y[k], u[k], CTRL_DT)
    before_x, before_P = ekf.x_hat, ekf.P
    ekf.reset(np.ones((1, 8)), mask=np.array([False, True, False]))
    fresh = HalfCarEKF()
    fresh.reset(np.ones(8))
    np.testing.assert_array_equal(ekf.x_hat[1], fresh.x_hat[0])
    np.testing.assert_array_equal(ekf.P[1], fresh.P[0])
    np.testing.assert_array_equal(ekf.road_hat[1], 0.0)
    np.testing.assert_array_equal(ekf.x_hat[[0, 2]], before_x[[0, 2]])
    np.testing.assert_array_equal(ekf.P[[0, 2]], before_P[[0, 2]])


def test_step_returns_a_fresh_array():
    ekf = HalfCarEKF()
    x = ekf.step(np.zeros(4), np.zeros(2), CTRL_DT)
    x[:] = 1.0
    assert np.all(ekf.x_hat == 0.0)


@pytest.mark.parametrize("y, u, dt", [
    (np.zeros((2, 3)), np.zeros((2, 2)), CTRL_DT),
    (np.zeros((3, 4)), np.zeros((2, 2)), CTRL_DT),
    (np.zeros((2, 4)), np.zeros((2, 3)), CTRL_DT),
    (np.zeros((2, 4, 1)), np.zeros((2, 2)), CTRL_DT),
    (np.array([[0.0, np.nan, 0, 0]] * 2), np.zeros((2, 2)), CTRL_DT),
    (np.zeros((2, 4)), np.array([[np.inf, 0.0]] * 2), CTRL_DT),
    (np.zeros((2, 4)), np.zeros((2, 2)), 0.0),
    (np.zeros((2, 4)), np.zeros((2, 2)), -CTRL_DT),
    (np.zeros((2, 4)), np.zeros((2, 2)), np.nan),
    (np.zeros((2, 4)), np.zeros((2, 2)), np.inf),
])
def test_bad_step_inputs_raise_and_leave_the_state(y, u, dt):
    ekf = HalfCarEKF(n=2)
    ekf.reset(0.01 * np.ones(8))
    x, P = ekf.x_hat, ekf.P
    with pytest.raises(ValueError):
        ekf.step(y, u, dt)
    np.testing.assert_array_equal(ekf.x_hat, x)
    np.testing.assert_array_equal(ekf.P, P)


@pytest.mark.parametrize("x_hat0, mask", [
    (np.zeros(7), None),
    (np.zeros((3, 8)), None),
    (np.full(8, np.nan), None),
    (np.zeros(8), np.array([True, False, True])),
    (np.zeros(8), np.array([1, 0])),
])
def test_bad_reset_inputs_raise(x_hat0, mask):
    with pytest.raises(ValueError):
        HalfCarEKF(n=2).reset(x_hat0, mask)


@pytest.mark.parametrize("kwargs, name", [
    ({"meas_std": (1e-3,) * 3}, "meas_std"),
    ({"meas_std": (1e-3, 0.0, 1e-3, 1e-3)}, "meas_std"),
    ({"accel_psd": (1e-2, -1.0, 1e-2, 1e-2)}, "accel_psd"),
    ({"accel_psd": (1e-2, np.nan, 1e-2, 1e-2)}, "accel_psd"),
    ({"initial_std": (0.1,) * 8}, "initial_std"),
    ({"road_gd_n0": 0.0}, "road_gd_n0"),
    ({"speed": np.inf}, "speed"),
    ({"substeps": 0}, "substeps"),
    ({"substeps": 1.5}, "substeps"),
    ({"params": "nominal"}, "params"),
])
def test_bad_settings_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        EKFSettings(**kwargs)


@pytest.mark.parametrize("n", [0, -1, 1.5])
def test_bad_batch_size_raises(n):
    with pytest.raises(ValueError, match="n must"):
        HalfCarEKF(n=n)


def test_settings_defaults():
    s = EKFSettings()
    assert s.road_intensity == pytest.approx(1.0106e-3, rel=1e-3)  # ISO 8608 class C, 20 m/s
    q = s.process_intensity()
    assert q.shape == (10,) and np.all(q[[0, 2, 4, 6]] == 0) and np.all(q[8:] == s.road_intensity)
    np.testing.assert_array_equal(HalfCarEKF(s, n=2).P[1], np.diag(np.square(s.initial_std)))


# ---------------------------------------------------------------------------------------------
# One predict and one update, against the textbook formulas (module docstring of afo_gym.ekf)

ASYMMETRIC = HalfCarParams(m_s=500.0, m_uf=55.0, m_ur=70.0, J_y=700.0, a=1.2, b=1.5,
                           k_f=15000.0, k_r=19000.0, B_f=900.0, B_r=1300.0, K_tf=180000.0,
                           K_tr=210000.0)


def _random_spd(rng: np.random.Generator, n: int = 10) -> np.ndarray:
    M = rng.normal(size=(n, n)) * 0.05
    return M @ M.T + np.diag(rng.uniform(1e-4, 1e-2, n))


def _f10(z: np.ndarray, u: np.ndarray, params: HalfCarParams) -> np.ndarray:
    """ż of the filter state: the plant's rhs with w = the road estimate; the road constant."""
    return np.concatenate([half_car.rhs_batch(0.0, z[:8], u, z[8:], params)[0], [0.0, 0.0]])


@pytest.mark.parametrize("params", [HalfCarParams(), ASYMMETRIC], ids=["nominal", "asymmetric"])
def test_one_predict_step_is_rk4_and_the_trapezoidal_covariance(params):
    """z ← RK4 of ż = f(z, u); P ← Φ P Φᵀ + h (Φ Q_c Φᵀ + Q_c)/2 with Φ = Σ_{k≤4} (A h)ᵏ/k!
    and A the Jacobian at the step's start."""
    from afo_gym.ekf import _predict

    rng = np.random.default_rng(11)
    p = params.to_array()
    z0 = rng.normal(size=10) * [0.03, 0.3, 0.2, 0.5, 0.02, 0.8, 0.02, 0.8, 0.02, 0.02]
    u, h = rng.normal(size=2) * 400.0, 2e-3
    P0 = _random_spd(rng)
    qc = EKFSettings(params=params).process_intensity()
    z, P = z0.copy(), P0.copy()
    _predict(z, P, u, h, p, qc, np.empty((10, 10)), np.empty((10, 10)), np.empty((10, 10)))

    k1 = _f10(z0, u, params)
    k2 = _f10(z0 + h / 2 * k1, u, params)
    k3 = _f10(z0 + h / 2 * k2, u, params)
    k4 = _f10(z0 + h * k3, u, params)
    np.testing.assert_allclose(z, z0 + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-13,
                               atol=1e-15)
    A = np.empty((10, 10))
    _jacobian(z0, u, p, A)  # tested against differences of the plant's rhs below
    Ah = A * h
    phi = sum(np.linalg.matrix_power(Ah, k) / np.prod(np.arange(1, k + 1)) for k in range(5))
    Qc = np.diag(qc)
    expected = phi @ P0 @ phi.T + h * (phi @ Qc @ phi.T + Qc) / 2
    np.testing.assert_allclose(P, expected, rtol=1e-12, atol=1e-16)
    assert np.all(qc[[1, 3, 5, 7]] == EKFSettings().accel_psd[0]) and np.all(qc[8:] > 0)


def _one_update(seed: int = 12):
    """(z0, P0, y, r, z, P): a random prior, a measurement and _update's posterior."""
    from afo_gym.ekf import _update

    rng = np.random.default_rng(seed)
    z0, P0 = rng.normal(size=10) * 0.02, _random_spd(rng)
    y = rng.normal(size=4) * 0.02
    r = np.array([1e-6, 4e-6, 2e-6, 9e-6])
    z, P = z0.copy(), P0.copy()
    _update(z, P, y, r, np.empty((4, 4)), np.empty((4, 10)), np.empty((10, 10)))
    return z0, P0, y, r, z, P


def _gain(P0: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """H picking [x1, x3, x5, x7] and K = P Hᵀ(H P Hᵀ + R)⁻¹."""
    H = np.zeros((4, 10))
    H[np.arange(4), [0, 2, 4, 6]] = 1.0
    return H, P0 @ H.T @ np.linalg.inv(H @ P0 @ H.T + np.diag(r))


def test_one_update_covariance_is_the_joseph_form():
    """P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ, symmetric."""
    _, P0, _, r, _, P = _one_update()
    H, K = _gain(P0, r)
    IKH = np.eye(10) - K @ H
    np.testing.assert_allclose(P, IKH @ P0 @ IKH.T + K @ np.diag(r) @ K.T, rtol=1e-8,
                               atol=1e-14)
    np.testing.assert_array_equal(P, P.T)


def test_one_update_mean_is_the_kalman_update():
    """z ← z + K (y − H z), one innovation vector from the prior mean."""
    z0, P0, y, r, z, _ = _one_update()
    H, K = _gain(P0, r)
    np.testing.assert_allclose(z, z0 + K @ (y - H @ z0), rtol=1e-10, atol=1e-15)


def test_public_step_is_substeps_of_predict_then_one_update():
    """HalfCarEKF.step(y, u, dt) with substeps = 2: two predictions of dt/2 from the reset
    state (z = [x̂0, 0, 0], P = diag(initial_std²)), then one update with y and R =
    diag(meas_std²)."""
    from afo_gym.ekf import _predict, _update

    settings = EKFSettings(substeps=2, meas_std=(1e-3, 2e-3, 1.5e-3, 3e-3))
    x_hat0 = np.array([0.01, -0.1, 0.02, 0.3, -0.01, 0.5, 0.015, -0.4])
    y, u, dt = np.array([0.012, 0.018, -0.008, 0.02]), np.array([300.0, -150.0]), 5e-3
    ekf = HalfCarEKF(settings)
    ekf.reset(x_hat0)
    ekf.step(y, u, dt)
    z = np.concatenate([x_hat0, [0.0, 0.0]])
    P = np.diag(np.square(settings.initial_std))
    p, qc = settings.params.to_array(), settings.process_intensity()
    scratch = [np.empty((10, 10)) for _ in range(3)]
    for _ in range(2):
        _predict(z, P, u, dt / 2, p, qc, *scratch)
    _update(z, P, y, np.square(settings.meas_std), np.empty((4, 4)), np.empty((4, 10)),
            np.empty((10, 10)))
    np.testing.assert_array_equal(ekf.x_hat[0], z[:8])
    np.testing.assert_array_equal(ekf.road_hat[0], z[8:])
    np.testing.assert_array_equal(ekf.P[0], P)


def test_road_intensity_is_the_iso8608_slope_spectrum():
    """q = 2π² n0² v G_d(n0): the height rate of a waviness-2 road at speed v is white with
    one-sided PSD v (2π n0)² G_d(n0), i.e. two-sided intensity half of it."""
    for gd, v in ((256e-6, 20.0), (1024e-6, 7.5)):
        s = EKFSettings(road_gd_n0=gd, speed=v)
        assert s.road_intensity == pytest.approx(v * (2 * np.pi * 0.1) ** 2 * gd / 2, rel=1e-14)
