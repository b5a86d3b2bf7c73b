"""The compiled core against the model's equations written out by hand (docs/model.md §3–4).

tests/test_sim.py compares the core with the dense reference (afo_gym/_reference.py); a slip
made in both at once passes that comparison.  These tests restate the equations here instead:

    x̂˙ = A x̂ + B θᵀψ(η̂) − L κ(ẽ1),   ẽ1 = ŷ − y,   L = [C(n,1) k, …, C(n,n) kⁿ]  (eq. 10)
    θ = (I − c₂ẽ1ψ)/(1 + c₂σ),  İ = −σc₁θ − c₁ẽ1ψ,  I(0) = (1 + c₂σ)θ₀ + c₂ẽ1(0)ψ(0)  (eq. 40)
    θ˙ + c₂δ˙ = −σc₁θ − c₁ẽ1ψ,   δ = σθ + ẽ1ψ                                       (eq. 25–26)

and check explicit Euler steps of the core (one stage: every term appears once, unmixed by a
tableau) against them, and the PI law's direction with ẽ1 and η̂ held.
"""

from __future__ import annotations

from math import comb

import numpy as np
import pytest

from afo_gym.fuzzy import FuzzyGrid, TriangularPartition
from afo_gym.observer import ObserverConfig
from afo_gym.paper import example1_observer, example2_observer
from afo_gym.plants import HALF_CAR, MASS_SPRING_DAMPER
from afo_gym.sim import Simulator

# Closed forms of the corrective terms used here (Table 1).
KAPPA = {"T1.1": lambda e, o: e, "T1.5": lambda e, o: e + o.mu * np.arctan(o.k_o * e),
         "T1.7": lambda e, o: e + o.mu * e / (o.eps0 + np.abs(e))}


def _hand_euler(plant, obs: ObserverConfig, t, x, xh, I, u, w, noise, h, params):
    """One explicit Euler step from time t of plant + observer (eq. 10) + PI law (eq. 40);
    returns the new x, x̂, I and the step's θᵀψ."""
    psi = obs.grid.psi(np.concatenate([xh, u])[list(obs.eta_index)][None])[0]
    out = plant.output_index
    e1 = xh[out] - (x[out] + noise)
    theta = (I - obs.c2 * e1[:, None] * psi[None, :]) / (1 + obs.c2 * obs.sigma)
    fhat = theta @ psi
    dxh = np.zeros_like(xh)
    for i, (o, n) in enumerate(zip(out, obs.orders, strict=True)):
        dxh[o:o + n - 1] = xh[o + 1:o + n]             # A x̂: the chain shift
        dxh[o + n - 1] = fhat[i]                        # B θᵀψ
        L = np.array([comb(n, j) * obs.k**j for j in range(1, n + 1)])
        dxh[o:o + n] -= L * KAPPA[obs.kappa](e1[i], obs)  # − L κ(ẽ1)
    dI = -obs.sigma * obs.c1 * theta - obs.c1 * e1[:, None] * psi[None, :]
    dx = np.empty_like(x)
    plant.rhs(t, x, u, w, params, dx)  # both plants' rhs tested on their own (test_plants)
    return x + h * dx, xh + h * dxh, I + h * dI, fhat


def _theta_of(obs, plant, x, xh, I, u):
    """θ (eq. 40) at a state, with the noise-free ẽ1."""
    psi = obs.grid.psi(np.concatenate([xh, u])[list(obs.eta_index)][None])[0]
    e1 = (xh - x)[plant.output_index]
    return (I - obs.c2 * e1[:, None] * psi[None, :]) / (1 + obs.c2 * obs.sigma)


# plant, observer(θ₀), x(0), x̂(0) − x(0), u, road w, step h
CASES = {
    "half_car-T1.1": (
        HALF_CAR, lambda th0: example2_observer(theta0=th0, c1=70.0, c2=3.0, sigma=0.4),
        np.array([0.01, -0.05, 0.008, 0.04, -0.02, 0.3, 0.015, -0.2]),
        np.array([0.004, -0.01, -0.003, 0.02, 0.006, -0.05, -0.002, 0.04]),
        np.array([150.0, -220.0]), np.array([0.012, -0.007]), 1e-4),
    "msd-T1.5": (
        MASS_SPRING_DAMPER, lambda th0: example1_observer(theta0=th0, mu=0.6, k_o=30.0),
        np.array([0.5, -0.2]), np.array([0.3, 1.1]), np.array([0.4]), np.zeros(0), 1e-4),
    "msd-T1.7": (
        MASS_SPRING_DAMPER,
        lambda th0: example1_observer(kappa="T1.7", theta0=th0, mu=0.8, eps0=0.3, c1=20.0,
                                      sigma=0.05),
        np.array([-0.3, 0.6]), np.array([-0.25, -0.4]), np.array([-0.7]), np.zeros(0), 1e-4),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_euler_steps_of_the_core_are_the_equations(case):
    """Three Euler steps of the core with measurement noise: x, x̂, θᵀψ at each step and θ at
    the end equal the hand computation of eq. (10) and (40), from θ(0) = θ₀ ≠ 0."""
    plant, make_obs, x0, dx0, u, w, h = CASES[case]
    rng = np.random.default_rng(5)
    probe = make_obs(None)
    theta0 = 0.3 * rng.normal(size=(probe.n_subsystems, probe.grid.n_rules))
    obs = make_obs(theta0)
    n_steps = 3
    noise = 1e-3 * rng.normal(size=(n_steps, 1, obs.n_subsystems))
    sim = Simulator(plant, obs, 1, h, "euler")
    road = None if plant.n_exogenous == 0 else np.broadcast_to(w, (1, 8, w.size)).copy()
    x_hat0 = x0 + dx0
    sim.reset(x0, x_hat0, road=road, u0=u)
    rec = sim.advance(n_steps, u=u[None], noise=noise, record_every=1)

    params = plant.params_array()
    e10 = (x_hat0 - x0)[plant.output_index]
    psi0 = obs.grid.psi(np.concatenate([x_hat0, u])[list(obs.eta_index)][None])[0]
    I = (1 + obs.c2 * obs.sigma) * theta0 + obs.c2 * e10[:, None] * psi0[None, :]
    x, xh = x0.copy(), x_hat0.copy()
    w_now = w if w.size else np.zeros(2)
    for k in range(n_steps):
        x, xh, I, fhat = _hand_euler(plant, obs, k * h, x, xh, I, u, w_now, noise[k, 0], h,
                                     params)
        np.testing.assert_allclose(rec.f_hat[k, 0], fhat, rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(sim.x[0], x, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(sim.x_hat[0], xh, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sim.theta()[0], _theta_of(obs, plant, x, xh, I, u),
                               rtol=1e-10, atol=1e-13)
    # Not vacuous: the estimate, and θ, moved from where they started.
    assert np.abs(xh - x_hat0).max() > 1e-6 and np.abs(sim.theta()[0] - theta0).max() > 1e-6


@pytest.mark.parametrize("case", sorted(CASES))
def test_theta_starts_at_theta0(case):
    """I(0) = (1 + c₂σ)θ₀ + c₂ẽ1(0)ψ(η̂(0)) makes θ(0) = θ₀ although ẽ1(0) ≠ 0 (§4)."""
    plant, make_obs, x0, dx0, u, w, _ = CASES[case]
    probe = make_obs(None)
    theta0 = np.random.default_rng(1).normal(size=(probe.n_subsystems, probe.grid.n_rules))
    sim = Simulator(plant, make_obs(theta0), 1, 1e-4)
    sim.reset(x0, x0 + dx0, u0=u)
    np.testing.assert_allclose(sim.theta()[0], theta0, rtol=1e-12, atol=1e-12)
    # The first step's record: θᵀψ = θ₀ᵀψ(η̂(0)) and ‖θ‖ = ‖θ₀‖; after it, the statistics
    # of the new state (stats=True) are θᵀψ(η̂) and ‖θ‖ of θ = (I − c₂ẽ1ψ)/(1 + c₂σ).
    rec = sim.advance(1, u=u[None], record_every=1, stats=True)
    psi0 = probe.grid.psi(np.concatenate([x0 + dx0, u])[list(probe.eta_index)][None])[0]
    np.testing.assert_allclose(rec.f_hat[0, 0], theta0 @ psi0, rtol=1e-12, atol=1e-12)
    assert rec.theta_norm[0, 0] == pytest.approx(np.linalg.norm(theta0), rel=1e-10)
    theta = sim.theta()[0]
    np.testing.assert_allclose(sim.f_hat[0], theta @ sim.psi()[0], rtol=1e-10, atol=1e-12)
    assert sim.theta_norm[0] == pytest.approx(np.linalg.norm(theta), rel=1e-9)


THETA_STATS_SCRIPT = """
import numpy as np
from afo_gym.paper import example2_observer
from afo_gym.plants import HALF_CAR
from afo_gym.sim import Simulator
theta0 = np.random.default_rng(1).normal(size=(4, 6561))
obs = example2_observer(theta0=theta0)
sim = Simulator(HALF_CAR, obs, 1, 1e-4)
sim.reset(np.zeros(8), np.full(8, 0.004))
sim.advance(3)
norm, fhat = sim.theta_stats()
psi = sim.psi()[0]
assert np.allclose(fhat[0], sim.theta()[0] @ psi, rtol=1e-10, atol=1e-12), fhat
junk = [np.zeros(1000) for _ in range(3000)]
print("ok")
"""


def test_theta_stats_after_a_step_is_theta_psi_and_leaves_memory_intact():
    """Simulator.theta_stats() = θᵀψ(η̂) of the current state, in a fresh process (a heap
    corruption aborts it) with glibc's heap checks on."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, MALLOC_CHECK_="3")
    run = subprocess.run([sys.executable, "-c", THETA_STATS_SCRIPT], capture_output=True,
                         text=True, env=env, timeout=600)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-2000:]


def _held_error_run(e1: float, n_steps: int, h: float, c1=100.0, c2=1.0, sigma=0.5, u=0.3):
    """The mass–spring–damper observed with η̂ = u (held, so ψ is frozen) and ẽ1 held at
    ``e1`` by choosing the measurement noise of every Euler step; θᵀψ per step."""
    grid = FuzzyGrid((TriangularPartition.uniform(-1.0, 1.0, 3),))
    obs = ObserverConfig(orders=(2,), grid=grid, eta_index=(2,), kappa="T1.1", k=2.0, c1=c1,
                         c2=c2, sigma=sigma)
    sim = Simulator(MASS_SPRING_DAMPER, obs, 1, h, "euler")
    sim.reset([0.1, 0.0], [0.1 + e1, 0.0], u0=[u])
    fhat = []
    for _ in range(n_steps):
        # ẽ1 = x̂1 − (x1 + noise) = e1
        noise = np.array([[[sim.x_hat[0, 0] - sim.x[0, 0] - e1]]])
        rec = sim.advance(1, u=np.array([[u]]), noise=noise, record_every=1)
        fhat.append(rec.f_hat[0, 0, 0])
    psi = grid.psi(np.array([[u]]))[0]
    return np.array(fhat), psi


@pytest.mark.parametrize("e1", [0.2, -0.05])
def test_pi_law_drives_theta_against_the_held_error(e1):
    """Eq. (25–26) with ẽ1ψ held: δ˙ = σθ˙, so θ˙ = −(σc₁θ + c₁ẽ1ψ)/(1 + c₂σ).  From θ₀ = 0,
    θᵀψ moves against ẽ1 (falls for ẽ1 > 0) monotonically, each Euler step exactly
    F ← F − h(σc₁F + c₁ẽ1‖ψ‖²)/(1 + c₂σ), to the σ-modification's equilibrium −ẽ1‖ψ‖²/σ."""
    c1, c2, sigma, h, n = 100.0, 1.0, 0.5, 1e-3, 400
    fhat, psi = _held_error_run(e1, n, h, c1, c2, sigma)
    psq = psi @ psi
    expected = [0.0]
    for _ in range(n - 1):
        F = expected[-1]
        expected.append(F - h * (sigma * c1 * F + c1 * e1 * psq) / (1 + c2 * sigma))
    np.testing.assert_allclose(fhat, expected, rtol=1e-11, atol=1e-15)
    steps = np.diff(fhat)
    assert np.all(np.sign(steps) == -np.sign(e1))
    assert fhat[-1] == pytest.approx(-e1 * psq / sigma, rel=1e-4)


def test_sigma_leak_alone_pulls_theta_to_zero():
    """With ẽ1 = 0 held, eq. (40) is θ˙ = −σc₁θ/(1 + c₂σ): θᵀψ decays geometrically by
    1 − hσc₁/(1 + c₂σ) per Euler step from θ₀ ≠ 0."""
    grid = FuzzyGrid((TriangularPartition.uniform(-1.0, 1.0, 3),))
    c1, c2, sigma, h = 40.0, 2.0, 0.25, 1e-3
    theta0 = np.array([[0.5, -1.0, 2.0]])
    obs = ObserverConfig(orders=(2,), grid=grid, eta_index=(2,), kappa="T1.1", k=2.0, c1=c1,
                         c2=c2, sigma=sigma, theta0=theta0)
    sim = Simulator(MASS_SPRING_DAMPER, obs, 1, h, "euler")
    u = 0.6
    sim.reset([0.2, 0.0], [0.2, 0.0], u0=[u])
    psi = grid.psi(np.array([[u]]))[0]
    fhat = []
    for _ in range(50):
        noise = np.array([[[sim.x_hat[0, 0] - sim.x[0, 0]]]])  # ẽ1 = 0
        fhat.append(sim.advance(1, u=np.array([[u]]), noise=noise, record_every=1).f_hat[0, 0, 0])
    ratio = 1 - h * sigma * c1 / (1 + c2 * sigma)
    np.testing.assert_allclose(fhat, theta0[0] @ psi * ratio ** np.arange(50), rtol=1e-11)
