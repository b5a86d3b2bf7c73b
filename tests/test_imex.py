"""The IMEX integrator (method="imex"): its tableau, its scalar solve, its stability and its
trajectories against explicit RK4 at a step well inside RK4's stability limit."""

from __future__ import annotations

from math import comb

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import brentq

import afo_gym  # noqa: F401
from afo_gym._reference import DenseReference
from afo_gym.control import Controller
from afo_gym.integrators import METHODS
from afo_gym.observer import KAPPAS, kappa, kappa_solve
from afo_gym.paper import example1_observer, example2_observer, simulate_example1
from afo_gym.plants import HALF_CAR, MASS_SPRING_DAMPER
from afo_gym.roads import BumpRoad
from afo_gym.sim import Simulator, Status

IMEX = METHODS["imex"]
SMOOTH = [k for k, v in KAPPAS.items() if v.kind != "sliding, non-smooth"]
NON_SMOOTH = [k for k, v in KAPPAS.items() if v.kind == "sliding, non-smooth"]


def test_ars443_order_conditions_and_l_stability():
    """Order 3 for the explicit and the implicit tableau and for their coupling (Hairer–
    Wanner's conditions with the shared nodes c), and R(∞) = 0 for the implicit part."""
    aE, bE, aI, bI = IMEX.a_explicit, IMEX.b_explicit, IMEX.a_implicit, IMEX.b_implicit
    c = aE.sum(axis=1)
    np.testing.assert_allclose(aI.sum(axis=1), c, atol=1e-15)
    for b, a in ((bE, aE), (bI, aI)):
        assert b.sum() == pytest.approx(1.0)
        assert b @ c == pytest.approx(1 / 2)
        assert b @ c**2 == pytest.approx(1 / 3)
        assert b @ a @ c == pytest.approx(1 / 6)
    for b, a in ((bE, aI), (bI, aE)):
        assert b @ a @ c == pytest.approx(1 / 6)
    assert np.all(np.triu(aE) == 0) and np.all(np.triu(aI, 1) == 0)
    # Stiffly accurate: b is the last row of A, for both (x̂ₙ₊₁ is the last stage value).
    np.testing.assert_array_equal(bE, aE[-1])
    np.testing.assert_array_equal(bI, aI[-1])
    # R(z) = 1 + z bᵀ(I − zA)⁻¹1 → 0 as z → −∞ (the implicit part alone, L-stability).
    for z in (-1e6, -1e9):
        r = 1 + z * bI @ np.linalg.solve(np.eye(5) - z * aI, np.ones(5))
        assert abs(r) < 1e-5


@pytest.mark.parametrize("kid", list(KAPPAS))
def test_kappa_solve_satisfies_its_equation(kid):
    """e + cκ(e) = r for r, c over many magnitudes; sign(e) = sign(r), |e| ≤ |r|; the
    same root as brentq (independent); sign's set-valued case e = 0, κ = r/c."""
    v = KAPPAS[kid]
    mu, k_o, eps0, p = 1.0, 1000.0, 0.1, v.exponent_for(0.5)
    for r in (-3.0, -1e-2, -1e-7, 0.0, 2e-9, 4e-4, 0.5, 7.0):
        for c in (1e-4, 0.3, 37.5, 1e4):
            e, kap, ok = kappa_solve(v.base, v.term_code, r, c, mu, k_o, eps0, p)
            assert ok and np.isfinite(e) and np.isfinite(kap)
            assert e + c * kap == pytest.approx(r, rel=1e-12, abs=1e-15)
            assert abs(e) <= abs(r) and e * r >= 0
            if v.term == "sign" and abs(r) <= c * mu:
                assert e == 0.0 and kap == pytest.approx(r / c)
                continue
            assert kap == pytest.approx(kappa(kid, np.array([e]), mu, k_o, eps0, p)[0],
                                        rel=1e-12, abs=1e-300)
            if r != 0.0:
                def residual(z, r=r, c=c):
                    return z + c * kappa(kid, np.array([z]), mu, k_o, eps0, p)[0] - r

                root = brentq(residual, -abs(r), abs(r), xtol=1e-300,
                              rtol=4 * np.finfo(float).eps)
                assert e == pytest.approx(root, rel=1e-10, abs=1e-300)


def test_kappa_solve_without_a_slope_is_the_explicit_value():
    e, kap, ok = kappa_solve(1, KAPPAS["T1.5"].term_code, 0.02, 0.0, 1.0, 1000.0, 0.1, 0.5)
    assert ok and e == 0.02 and kap == pytest.approx(0.02 + np.arctan(20.0))


def _amplification(method, hk, slope, n):
    """Spectral radius of one step on the linearised error dynamics of a chain of order n
    with binomial gains, in the time scale 1/k: z' = shift z − slope·[C(n,i)] z₁, the shift
    explicit, the corrective term as the method treats it."""
    m = METHODS[method]
    shift = np.eye(n, k=1)
    corr = -slope * np.outer([comb(n, i) for i in range(1, n + 1)], np.eye(n)[0])
    stages = []
    for q in range(m.stages):
        rhs = np.eye(n) + sum((hk * (m.a_explicit[q, l] * shift + m.a_implicit[q, l] * corr)
                               @ stages[l] for l in range(q)), np.zeros((n, n)))
        stages.append(np.linalg.solve(np.eye(n) - hk * m.a_implicit[q, q] * corr, rhs))
    step = np.eye(n) + sum(hk * (m.b_explicit[l] * shift + m.b_implicit[l] * corr) @ stages[l]
                           for l in range(m.stages))
    return np.abs(np.linalg.eigvals(step)).max()


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_imex_stable_step_holds_whatever_the_slope(n):
    """stable_step("imex") = 2/k keeps the linearised error dynamics stable for every κ'(0)
    from 1 to 1e6, where RK4 needs dt < 2/(n k κ'(0)) (and fails at 5× that when stiff)."""
    cfg = example1_observer(kappa="T1.1", k=10.0).replace(orders=(n,))
    limit = cfg.stable_step("imex") * cfg.k  # in units of 1/k
    assert limit == (2.0 if n > 1 else np.inf)
    for slope in (1.0, 30.0, 1e3, 1e6):
        for hk in np.geomspace(1e-3, min(limit, 1e3), 25):
            assert _amplification("imex", hk, slope, n) <= 1 + 1e-9
        if slope >= 1e3:
            assert _amplification("rk4", 10.0 / (n * slope), slope, n) > 1


def test_core_imex_matches_the_dense_reference():
    """The compiled IMEX step against the plain dense implementation (brentq solves), with a
    stiff smooth κ and the set-valued sign term, adaptation on, x̂(0) ≠ x(0)."""
    for kid in ("T1.5", "T1.2", "T2.7"):
        obs = example1_observer(kappa=kid)
        ctrl = Controller.square_wave(1.0, 2.0)
        sim = Simulator(MASS_SPRING_DAMPER, obs, 1, 5e-3, "imex")
        sim.reset([0.5, 0.0], [1.0, 4.0], u0=[1.0])
        fast = sim.advance(120, controller=ctrl, record_every=1)
        ref = DenseReference(MASS_SPRING_DAMPER, obs, 5e-3, "imex")
        ref.reset([0.5, 0.0], [1.0, 4.0], u0=[1.0])
        slow = ref.run(120, controller=ctrl)
        for name in ("x", "x_hat", "f_hat"):
            a, b = getattr(fast, name), getattr(slow, name)
            assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), (kid, name)
        # ‖θ‖ from ‖J‖², Jᵀψ and ψᵀψ cancels where θ ≈ 0: error ≈ √ε‖c₂ẽ1ψ‖ (test_sim).
        np.testing.assert_allclose(fast.theta_norm, slow.theta_norm, rtol=1e-7, atol=1e-7)


def test_imex_converges_at_third_order():
    """Example 1 with the high-gain term (smooth, not stiff) over 0.9 s (before the input
    switches): the error against RK4 at 1e-4 s falls ≈ 8× per halving of dt."""
    ref = simulate_example1(kappa="T1.1", t_final=0.9, dt=1e-4, record_every=1)
    errors = []
    for dt in (0.03, 0.015, 0.0075):
        res = simulate_example1(kappa="T1.1", t_final=0.9, dt=dt, method="imex",
                                record_every=1)
        errors.append(np.abs(res.x_hat[-1] - ref.x_hat[-1]).max())
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > 2.6), rates


def test_example1_imex_at_10ms_matches_rk4_at_its_stable_step():
    """The paper's Example 1 (arctan, k_o = 1000: RK4 needs dt < 6.5e-4) by IMEX at 10 ms:
    every estimate within 2 % of its range of RK4 at 1e-4 s."""
    ref = simulate_example1(dt=1e-4, record_every=100)
    res = simulate_example1(dt=1e-2, method="imex", record_every=1)
    assert res.status == Status.OK
    dev = np.abs(res.x_hat - ref.x_hat).max(axis=0) / np.ptp(ref.x_hat, axis=0)
    assert np.all(dev < 0.02), dev


def _passive_bump(kid: str, dt: float, method: str, t_final: float = 1.5):
    """Example 2 passive over the front bump, observer ``kid``, states every 2.5 ms."""
    obs = example2_observer(kappa=kid)
    n = int(round(t_final / dt))
    road = BumpRoad().sample(np.arange(2 * n + 3) * (dt / 2))
    sim = Simulator(HALF_CAR, obs, 1, dt, method)
    sim.reset(np.zeros(8), np.zeros(8), road=road[None])
    rec = sim.advance(n, record_every=int(round(2.5e-3 / dt)))
    assert sim.status[0] == Status.OK
    return rec.x[:, 0], rec.x_hat[:, 0]


def _flips_per_second(e1: np.ndarray, t_final: float) -> float:
    """Sign changes of ẽ1 per second, between non-zero values (an exact 0 is sliding)."""
    s = np.sign(e1)
    s = s[s != 0]
    return float(np.sum(np.diff(s) != 0)) / t_final


@pytest.mark.parametrize("kid", SMOOTH)
def test_smooth_kappa_imex_matches_rk4_at_a_stable_step(kid):
    """IMEX at the env's 2.5 ms against RK4 at a quarter of its stable step (≤ 0.5 ms):
    every estimate within 2 % of its range."""
    obs = example2_observer(kappa=kid)
    fine = 2.5e-3 / int(np.ceil(2.5e-3 / min(obs.stable_step() / 4, 5e-4)))
    x_ref, xh_ref = _passive_bump(kid, fine, "rk4")
    x, xh = _passive_bump(kid, 2.5e-3, "imex")
    dev = np.abs(xh - xh_ref).max(axis=0) / np.ptp(xh_ref, axis=0)
    assert np.all(dev < 0.02), dev


@pytest.mark.parametrize("kid", NON_SMOOTH)
def test_non_smooth_kappa_imex_keeps_the_error_and_stops_chattering(kid):
    """Sign and power terms: IMEX at 2.5 ms against RK4 at 1e-5 s.  The RMS estimation error
    of the unmeasured (velocity) states within 10 %; the sign terms, which chatter even at
    1e-5 s with RK4 (≈ 35–95 sign flips of ẽ1 per second), at least ten times fewer flips
    (IMEX lands on ẽ1 = 0 and stays); the power-½ terms, which do not chatter there, no more
    flips than the fine reference."""
    t_final = 1.5
    x_ref, xh_ref = _passive_bump(kid, 1e-5, "rk4", t_final)
    x, xh = _passive_bump(kid, 2.5e-3, "imex", t_final)
    velocities = [1, 3, 5, 7]
    rms_ref = np.sqrt(np.mean((xh_ref - x_ref)[:, velocities] ** 2, axis=0))
    rms = np.sqrt(np.mean((xh - x)[:, velocities] ** 2, axis=0))
    np.testing.assert_array_less(np.abs(rms / rms_ref - 1.0), 0.10)
    measured = (0, 2, 4, 6)
    flips_ref = np.array([_flips_per_second((xh_ref - x_ref)[:, i], t_final) for i in measured])
    flips = np.array([_flips_per_second((xh - x)[:, i], t_final) for i in measured])
    if KAPPAS[kid].term == "sign":
        assert np.all(flips_ref >= 10 * np.maximum(flips, 1.0)), (flips_ref, flips)
        assert np.mean(xh[:, measured] == x[:, measured]) > 0.95  # sliding: ẽ1 = 0 exactly
    else:
        assert np.all(flips <= flips_ref + 1.0), (flips_ref, flips)


def test_a_non_finite_stage_is_flagged_never_a_nan():
    """A stage value that overflows (the plant blown up by a huge input) stops the element
    with a status, its state left finite at the last good step."""
    obs = example1_observer(kappa="T1.5")
    sim = Simulator(MASS_SPRING_DAMPER, obs, 1, 0.05, "imex")
    sim.reset([1e100, 0.0], [1e100, 0.0], u0=[0.0])
    sim.advance(20, u=np.array([[1e300]]))
    assert sim.status[0] != Status.OK
    assert np.all(np.isfinite(sim.x)) and np.all(np.isfinite(sim.x_hat))


def test_env_vector_equals_single_with_imex():
    """T1.5 picks IMEX in the env; the vector env's element i equals a single env seeded
    i, bit for bit."""
    venv = gym.make_vec("AFO-HalfCar-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        kappa="T1.5", road="iso8608")
    assert venv.unwrapped.task.method == "imex"
    obs, _ = venv.reset(seed=10)
    singles = [gym.make("AFO-HalfCar-v0", kappa="T1.5", road="iso8608") for _ in range(3)]
    single_obs = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.uniform(-1, 1, (3, 2))
        obs, *_ = venv.step(a)
        single_obs = [e.step(a[i])[0] for i, e in enumerate(singles)]
        np.testing.assert_array_equal(obs, np.stack(single_obs))
