"""The compiled batched core against the dense reference; batching, status flags, validation."""

from dataclasses import astuple, dataclass

import numpy as np
import pytest
from numba import njit

from afo_gym._reference import DenseReference
from afo_gym.control import SQUARE_WAVE, Controller
from afo_gym.fuzzy import FuzzyGrid, TriangularPartition
from afo_gym.observer import ObserverConfig
from afo_gym.paper import example1_observer, example2_observer
from afo_gym.plants import HALF_CAR, MASS_SPRING_DAMPER, PlantSpec, register_plant
from afo_gym.roads import BumpRoad
from afo_gym.sim import PARALLEL_MIN_BATCH, Simulator, Status, sensor_noise
from afo_gym.sizes import FIELDS as SIZE_FIELDS
from afo_gym.sizes import Sizes

OK, OBSERVER_DIVERGED, PLANT_DIVERGED = Status.OK, Status.OBSERVER_DIVERGED, \
    Status.PLANT_DIVERGED

FIELDS = ("t", "x", "x_hat", "u", "f_hat", "f", "theta_norm")


def _setup(example: int, n: int, dt: float, rng: np.random.Generator):
    """Plant, controller, initial states (x̂0 ≠ x0 so that θ adapts), road on the dt/2 grid."""
    if example == 1:
        return (MASS_SPRING_DAMPER, Controller.square_wave(1.0, 2.0),
                np.array([0.5, 0.0]), np.array([1.0, 4.0]), None, np.array([1.0]))
    road = BumpRoad(amplitude=0.03, front_start=0.02, rear_start=0.08, duration=0.05).sample(
        np.arange(2 * n + 3) * (dt / 2))
    x0 = rng.normal(size=8) * 0.01
    return (HALF_CAR, Controller.backstepping(feedback="estimate"), x0,
            x0 + rng.normal(size=8) * 0.01, road, None)


def _run_both(example, method, observer, n, dt, noise_std):
    rng = np.random.default_rng(example)
    plant, ctrl, x0, xh0, road, u0 = _setup(example, n, dt, rng)
    noise = sensor_noise(rng, n, 1, observer.n_subsystems, noise_std, dt)
    sim = Simulator(plant, observer, 1, dt, method)
    sim.reset(x0, xh0, road=None if road is None else road[None], u0=u0)
    fast = sim.advance(n, controller=ctrl, noise=noise, record_every=1)
    ref = DenseReference(plant, observer, dt, method)
    ref.reset(x0, xh0, road=road, u0=u0)
    slow = ref.run(n, controller=ctrl, noise=noise[:, 0])
    return sim, fast, ref, slow


def _assert_match(fast, slow, rtol=1e-9):
    """Every record equal to ``rtol`` of its range.  ‖θ‖ gets an absolute 1e-9 more: the core
    forms ‖θ‖² from ‖J‖², Jᵀψ and ψᵀψ, which cancel where θ ≈ 0 (error ≈ √ε‖c₂ẽ1ψ‖)."""
    for name in FIELDS:
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape, name
        err = np.abs(a - b).max(axis=0)
        tol = rtol * np.abs(b).max(axis=0) + (1e-9 if name == "theta_norm" else 1e-14)
        assert np.all(err <= tol), f"{name}: max error {err} above {tol}"


@pytest.mark.parametrize("method", ["rk4", "euler"])
@pytest.mark.parametrize("adaptation", [True, False])
@pytest.mark.parametrize("example", [1, 2])
def test_core_matches_dense_reference(example, method, adaptation):
    """Same trajectories, θᵀψ and ‖θ‖ to 1e-9 relative, with noise and a random θ₀."""
    base = example1_observer if example == 1 else example2_observer
    probe = base()
    theta0 = np.random.default_rng(7).normal(size=(probe.n_subsystems, probe.grid.n_rules))
    obs = base(adaptation=adaptation, theta0=0.5 * theta0)
    n, dt = (800, 1e-4) if example == 1 else (120, 1e-3)
    sim, fast, ref, slow = _run_both(example, method, obs, n, dt, noise_std=1e-3)
    _assert_match(fast, slow)
    np.testing.assert_allclose(sim.x_hat[0], ref.x_hat, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(sim.theta()[0], ref.theta(ref.x, ref.x_hat, ref.I, sim.u[0],
                                                         np.zeros(obs.n_subsystems))[0],
                               rtol=1e-9, atol=1e-12)
    if adaptation:  # the comparison is not vacuous: θ moved away from θ₀
        assert abs(slow.theta_norm[-1, 0] - slow.theta_norm[0, 0]) > 1e-3


@dataclass(frozen=True)
class _ChainsParams:
    a: float = 0.5
    b: float = 0.3

    def to_array(self) -> np.ndarray:
        return np.array(astuple(self))


@njit
def _chains_f(x, u, p, out):
    out[0] = -x[0] + p[0] * np.sin(x[1]) + u[0]
    out[1] = -x[1] - 2.0 * x[2] - 1.5 * x[3] + p[1] * np.cos(x[0]) + u[0]


@njit
def _chains_rhs(t, x, u, w, p, dx):
    """A chain of order 1 (x1) beside one of order 3 (x2, x3, x4), coupled through f (the
    core allocates nothing: dx[:2] holds f first)."""
    _chains_f(x, u, p, dx)
    dx[3] = dx[1]
    dx[1], dx[2] = x[2], x[3]


CHAINS = register_plant(PlantSpec("test_unequal_chains", (1, 3), 1, _chains_rhs, _chains_f,
                                  _ChainsParams))


@pytest.mark.parametrize("method", ["rk4", "imex"])
def test_core_matches_dense_reference_on_unequal_chains(method):
    """Chains of orders 1 and 3: the core's compile-time chain layout (which state belongs to
    which chain, where each chain starts and ends) gives the dense reference's trajectories,
    θᵀψ and ‖θ‖ to 1e-9, with adaptation on (θ moves) and x̂(0) ≠ x(0) on the unmeasured
    states (ẽ1(0) = 0: no cancellation at θ = 0, see _assert_match)."""
    grid = FuzzyGrid((TriangularPartition.uniform(-1.0, 1.0, 3),
                      TriangularPartition.uniform(-1.0, 1.0, 3)))
    obs = ObserverConfig(orders=(1, 3), grid=grid, eta_index=(0, 1), kappa="T1.1", k=4.0,
                         c1=20.0, c2=1.0)
    dt, n, ctrl = 2e-3, 1000, Controller.square_wave(1.0, 1.0)
    x0, xh0 = np.array([0.3, -0.2, 0.1, 0.0]), np.array([0.3, -0.2, -0.3, 0.4])
    sim = Simulator(CHAINS, obs, 1, dt, method)
    assert sim.sizes.orders == (1, 3)
    sim.reset(x0, xh0, u0=[1.0])
    fast = sim.advance(n, controller=ctrl, record_every=1)
    ref = DenseReference(CHAINS, obs, dt, method)
    ref.reset(x0, xh0, u0=[1.0])
    slow = ref.run(n, controller=ctrl)
    _assert_match(fast, slow)
    assert slow.theta_norm[-1, 0] > 0.1  # θ moved (from θ₀ = 0)
    assert np.abs(slow.x_hat - slow.x).max() > 0.1  # the estimate is not the state


def test_sizes_are_the_problems_and_name_their_compiled_core():
    """The core's compile-time sizes come from the plant and the grid; another grid shape
    gives another numba type (another compiled core), while the batch size, dt, the method
    and a grid of the same cell shape do not; Sizes takes no other keyword."""
    half = Simulator(HALF_CAR, example2_observer(), 1, 1e-3, "rk4")
    assert half.sizes.orders == (2, 2, 2, 2)
    assert dict(zip(SIZE_FIELDS, half.sizes.values, strict=True)) == dict(
        n_states=8, n_inputs=2, n_exogenous=2, n_subsystems=4, n_fuzzy=8, n_active=256,
        split=4, n_a=16, lanes=4)
    five = Simulator(HALF_CAR, example2_observer(m=5), 1, 1e-3, "rk4")
    assert five.sizes.numba_type == half.sizes.numba_type  # 5 triangles: the same 2⁸ cell
    msd = Simulator(MASS_SPRING_DAMPER, example1_observer(), 1, 1e-3, "rk4")
    assert msd.sizes.numba_type != half.sizes.numba_type
    for other in (Simulator(MASS_SPRING_DAMPER, example1_observer(), 3, 1e-2, "imex"),
                  Simulator(MASS_SPRING_DAMPER, example1_observer(), 1, 1e-3, "euler")):
        assert other.sizes.numba_type == msd.sizes.numba_type
    with pytest.raises(TypeError, match="exactly"):
        Sizes((2,), n_states=2)


def test_core_matches_reference_through_scale_folding():
    """A strong leak (a = σc₁/(1+c₂σ) = 1000 s⁻¹, R(−a dt) = 3/8 per RK4 step) drives the scale
    s of I = s·J below 1e-100 within 240 steps; the core folds it back into J and still agrees."""
    obs = example2_observer(sigma=1.0, c1=2000.0, c2=1.0)
    n = 300
    sim, fast, ref, slow = _run_both(2, "rk4", obs, n, 1e-3, noise_std=0.0)
    assert 0.375**n < 1e-100 < sim.aux[0, 1]  # the scale was folded at least once
    _assert_match(fast, slow)


@pytest.mark.parametrize("size", [3, PARALLEL_MIN_BATCH + 1])  # serial and threaded paths
def test_batch_equals_single_runs(size):
    obs = example2_observer()
    n, dt, rng = 300, 1e-3, np.random.default_rng(3)
    x0 = rng.normal(size=(size, 8)) * 0.01
    xh0 = x0 + rng.normal(size=(size, 8)) * 0.01
    road = np.stack([BumpRoad(amplitude=a, front_start=0.05, rear_start=0.15).sample(
        np.arange(2 * n + 3) * dt / 2) for a in np.linspace(0.0, 0.05, size)])
    noise = sensor_noise(rng, n, size, 4, 1e-3, dt)
    ctrl = Controller.backstepping(feedback="estimate")
    batch = Simulator(HALF_CAR, obs, size, dt)
    batch.reset(x0, xh0, road=road)
    rec = batch.advance(n, controller=ctrl, noise=noise, record_every=7)
    for i in range(size):
        one = Simulator(HALF_CAR, obs, 1, dt)
        one.reset(x0[i], xh0[i], road=road[i:i + 1])
        single = one.advance(n, controller=ctrl, noise=noise[:, i:i + 1], record_every=7)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(rec, name)[:, i], getattr(single, name)[:, 0])
        np.testing.assert_array_equal(batch.J[i], one.J[0])
    assert not np.array_equal(rec.x[:, 0], rec.x[:, 1])


def test_split_advance_equals_one_advance():
    obs = example1_observer()
    whole = Simulator(MASS_SPRING_DAMPER, obs, 1, 1e-4)
    parts = Simulator(MASS_SPRING_DAMPER, obs, 1, 1e-4)
    for s in (whole, parts):
        s.reset([0.5, 0.0], [1.0, 4.0], u0=[1.0])
    whole.advance(3000, controller=Controller.square_wave())
    for _ in range(3):
        parts.advance(1000, controller=Controller.square_wave())
    np.testing.assert_array_equal(whole.x_hat, parts.x_hat)
    np.testing.assert_array_equal(whole.J, parts.J)


def test_diverging_observer_is_flagged_and_contained():
    """|1 − k dt| = 9 per Euler step: element 1, started with an estimation error, diverges;
    element 0 starts exact on a flat road and stays at rest."""
    obs = example2_observer(k=1e4)
    sim = Simulator(HALF_CAR, obs, 2, 1e-3, "euler")
    sim.reset(np.zeros((2, 8)), np.stack([np.zeros(8), np.full(8, 0.01)]))
    sim.advance(200)
    assert sim.status[1] == OBSERVER_DIVERGED and sim.status[0] == OK
    assert np.all(np.isfinite(sim.x_hat)) and np.all(np.isfinite(sim.J))
    assert 1.0 < np.abs(sim.x_hat[1]).max() <= obs.divergence_bound
    frozen, t_frozen = sim.x_hat[1].copy(), sim.t[1]
    sim.advance(10)
    np.testing.assert_array_equal(sim.x_hat[1], frozen)
    assert sim.t[1] == t_frozen and sim.t[0] > t_frozen
    np.testing.assert_array_equal(sim.x_hat[0], 0.0)


def test_sinh_with_huge_mu_is_flagged_without_nan():
    """T2.3 with μ = 1e6: the clipped sinh term throws x̂ past the divergence bound."""
    obs = example1_observer(kappa="T2.3", mu=1e6)
    sim = Simulator(MASS_SPRING_DAMPER, obs, 1, 1e-4)
    sim.reset([0.5, 0.0], [1.0, 4.0], u0=[1.0])
    rec = sim.advance(200, controller=Controller.square_wave(), record_every=1)
    assert sim.status[0] == OBSERVER_DIVERGED
    assert np.all(np.isfinite(sim.x_hat)) and np.all(np.isfinite(sim.J))
    done = np.isfinite(rec.t[:, 0])
    assert 0 < done.sum() < 200 and np.all(np.isfinite(rec.x_hat[done]))


def test_diverging_plant_is_flagged():
    """Euler with a large step on the cubic spring of eq. (41) overflows the plant."""
    obs = example1_observer(divergence_bound=np.finfo(float).max, kappa="T1.1")
    sim = Simulator(MASS_SPRING_DAMPER, obs, 1, 0.5, "euler")
    sim.reset([50.0, 0.0], [50.0, 0.0], u0=[0.0])
    sim.advance(50)
    assert sim.status[0] == PLANT_DIVERGED
    assert np.all(np.isfinite(sim.x)) and np.all(np.isfinite(sim.x_hat))


def test_sensor_noise_is_held_and_seeded():
    a = sensor_noise(np.random.default_rng(0), 95, 2, 4, 1e-3, 1e-4)
    b = sensor_noise(np.random.default_rng(0), 95, 2, 4, 1e-3, 1e-4)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (95, 2, 4)
    np.testing.assert_array_equal(a[:10], np.broadcast_to(a[0], (10, 2, 4)))
    assert not np.array_equal(a[9], a[10])
    np.testing.assert_array_equal(sensor_noise(np.random.default_rng(0), 5, 1, 4, 0.0, 1e-3), 0)
    with pytest.raises(ValueError, match="noise_std"):
        sensor_noise(np.random.default_rng(0), 5, 1, 4, -1.0, 1e-3)


def _hc_sim(**kw):
    return Simulator(HALF_CAR, example2_observer(), **kw)


@pytest.mark.parametrize("kwargs, match", [
    (dict(dt=0.0), "dt"), (dict(dt=np.nan), "dt"), (dict(dt=-1e-3), "dt"),
    (dict(method="rk45"), "method"), (dict(n=0), "n"), (dict(n=1.5), "n")])
def test_simulator_rejects_bad_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        _hc_sim(**kwargs)


def test_simulator_rejects_mismatched_observer():
    with pytest.raises(ValueError, match="orders"):
        Simulator(MASS_SPRING_DAMPER, example2_observer())
    with pytest.raises(ValueError, match="eta_index"):
        Simulator(HALF_CAR, example2_observer().replace(eta_index=(0,) * 7 + (10,)))


def test_simulator_rejects_bad_reset_and_advance():
    sim = _hc_sim(n=2)
    with pytest.raises(ValueError, match="x0"):
        sim.reset(np.zeros(7), np.zeros(8))
    with pytest.raises(ValueError, match="x0"):
        sim.reset(np.full(8, np.nan), np.zeros(8))
    with pytest.raises(ValueError, match="x_hat0"):
        sim.reset(np.zeros(8), np.zeros((3, 8)))
    with pytest.raises(ValueError, match="road"):
        sim.reset(np.zeros(8), np.zeros(8), road=np.zeros((2, 10, 3)))
    with pytest.raises(ValueError, match="road"):
        sim.reset(np.zeros(8), np.zeros(8), road=np.full((2, 10, 2), np.nan))
    sim.reset(np.zeros(8), np.zeros(8))
    with pytest.raises(ValueError, match="noise"):
        sim.advance(5, noise=np.zeros((4, 2, 4)))
    with pytest.raises(ValueError, match="noise"):
        sim.advance(5, noise=np.full((5, 2, 4), np.nan))
    with pytest.raises(ValueError, match="u"):
        sim.advance(5, u=np.zeros(3))
    msd = Simulator(MASS_SPRING_DAMPER, example1_observer())
    with pytest.raises(ValueError, match="backstepping.*8 states"):
        msd.advance(1, controller=Controller.backstepping())


def test_controller_validation():
    with pytest.raises(ValueError, match="period"):
        Controller.square_wave(1.0, 0.0)
    with pytest.raises(ValueError, match="period must be a number, got '2'"):
        Controller.square_wave(1.0, "2")
    with pytest.raises(ValueError, match="amplitude must be a number"):
        Controller.sine_wave("1", 2.0)
    with pytest.raises(ValueError, match="params must be a vector of numbers"):
        Controller(SQUARE_WAVE, ["a", "b"])
    with pytest.raises(ValueError, match="feedback"):
        Controller.backstepping(feedback="noisy")


@pytest.mark.parametrize("kwargs, match", [
    (dict(plant_params=np.zeros(9)), "plant_params is not a valid MassSpringDamperParams.*M0"),
    (dict(plant_params=np.array([[1.0] + [0.0] * 8, [0.05] + [0.0] * 4 + [0.1] + [0.0] * 3])),
     r"plant_params\[1\] is not a valid MassSpringDamperParams.*M0"),
    (dict(plant_params=np.ones(8)), "plant_params must have shape"),
    (dict(plant_params=np.full(9, np.nan)), "plant_params must be finite"),
    (dict(plant_params=["a"] * 9), "plant_params must be an array of numbers"),
    (dict(mask=np.array([True])), r"mask must be a boolean array of shape \(2,\)"),
    (dict(mask=[0, 1]), "mask must be a boolean array"),
    (dict(mask=np.ones(3, bool)), "mask must be a boolean array"),
])
def test_reset_rejects_bad_plant_params_and_mask_and_changes_nothing(kwargs, match):
    """A bad reset raises naming the argument before it changes anything: the simulator still
    runs from its last state (before the checks, plant_params with M0 = 0 divided by zero in
    the core and a short mask was read as a selection)."""
    sim = Simulator(MASS_SPRING_DAMPER, example1_observer(), n=2, dt=1e-4)
    sim.reset([0.5, 0.0], [1.0, 4.0])
    before = sim.plant_params.copy()
    with pytest.raises(ValueError, match=match):
        sim.reset([0.5, 0.0], [1.0, 4.0], **kwargs)
    np.testing.assert_array_equal(sim.plant_params, before)
    sim.advance(10)
    assert np.all(sim.status == OK)


def test_reset_takes_valid_per_element_plant_params():
    sim = Simulator(MASS_SPRING_DAMPER, example1_observer(), n=2, dt=1e-4)
    heavy = MASS_SPRING_DAMPER.params_array()
    heavy[0] = 2.0
    sim.reset([0.5, 0.0], [1.0, 4.0], mask=np.array([False, True]), plant_params=heavy)
    np.testing.assert_array_equal(sim.plant_params[:, 0], [1.0, 2.0])


@pytest.mark.parametrize("every, match", [
    (1.5, "record_every must be an integer"), ("1", "record_every must be an integer"),
    (-1, "record_every must be an integer >= 0"), (True, "record_every must be an integer")])
def test_advance_rejects_bad_record_every(every, match):
    sim = _hc_sim()
    sim.reset(np.zeros(8), np.zeros(8))
    with pytest.raises(ValueError, match=match):
        sim.advance(5, record_every=every)


def test_advance_rejects_a_controller_of_the_wrong_type_and_short_params():
    sim = Simulator(MASS_SPRING_DAMPER, example1_observer(), dt=1e-4)
    sim.reset([0.5, 0.0], [1.0, 4.0])
    with pytest.raises(ValueError, match="controller must be a Controller"):
        sim.advance(1, controller=SQUARE_WAVE)
    with pytest.raises(ValueError, match="params of controller 'square_wave' must have 2"):
        sim.advance(10, controller=Controller(SQUARE_WAVE, np.array([1.0])))
    with pytest.raises(ValueError, match="stats must be a bool"):
        sim.advance(1, stats=1)
