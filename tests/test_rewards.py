"""Every reward term and observation of the envs against the formula in the env's docstring.

Each check recomputes a term from ``info``'s true state, force and time only (the road from
its own formula, the accelerations from the plant's right-hand side with the TRUE plant
parameters), with weights that differ from each other and from the defaults, so that a term
scaled, swapped or fed the wrong signal shows.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym.plants import half_car, mass_spring_damper
from afo_gym.plants.half_car import HalfCarParams
from afo_gym.plants.mass_spring_damper import MassSpringDamperParams
from afo_gym.roads import BumpRoad

HC_WEIGHTS = dict(w_heave_acc=0.7, w_pitch_acc=0.3, w_travel=0.11, w_tire=0.13, w_effort=0.017)


def _steps(env: gym.Env, n: int, seed: int = 0, scale: float = 1.2):
    """``n`` steps of random actions (some beyond ±1, so clipping shows); (action, info)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    out = []
    for _ in range(n):
        a = rng.uniform(-scale, scale, env.action_space.shape)
        obs, reward, terminated, _, info = env.step(a)
        out.append((a, obs, reward, info))
        if terminated:
            break
    return out


def _close(a, b, what):
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12, err_msg=what)


def test_half_car_reward_terms_are_the_documented_formula():
    """r = −[w_heave (z̈/1)² + w_pitch (θ̈/1)² + w_travel Σ((z_s − z_u)/0.05)²
    + w_tire Σ((z_u − z_r)/0.01)² + w_effort Σa²]: z_sf = z − a sin θ, z_sr = z + b sin θ;
    z̈, θ̈ of the true (mass-scaled) plant; the road the paper's bump; through both bumps."""
    max_force, scale = 3000.0, 1.1
    env = gym.make("AFO-HalfCar-v0", max_force=max_force, sprung_mass_scale=scale,
                   paper_episode=True, **HC_WEIGHTS)
    p = HalfCarParams().scaled(scale)
    bump = BumpRoad(amplitude=0.05)
    seen = {"travel": False, "tire": False}
    for a, _, reward, info in _steps(env, 720):  # 3.6 s: front bump at 0.5 s, rear at 3 s
        x, u, t = info["state"], info["force"], info["t"]
        action = np.clip(a, -1.0, 1.0)
        _close(u, action * max_force, "force = clipped action × max_force")
        w = bump.sample(np.array([t]))[0]
        _close(info["road"], w, "road")
        dx = half_car.rhs_batch(0.0, x, u, w, p)[0]
        z_sf, z_sr = x[0] - p.a * np.sin(x[2]), x[0] + p.b * np.sin(x[2])
        travel = np.array([z_sf - x[4], z_sr - x[6]])
        tire = np.array([x[4] - w[0], x[6] - w[1]])
        terms = {
            "heave_acc": -HC_WEIGHTS["w_heave_acc"] * (dx[1] / 1.0) ** 2,
            "pitch_acc": -HC_WEIGHTS["w_pitch_acc"] * (dx[3] / 1.0) ** 2,
            "travel": -HC_WEIGHTS["w_travel"] * np.sum((travel / 0.05) ** 2),
            "tire": -HC_WEIGHTS["w_tire"] * np.sum((tire / 0.01) ** 2),
            "effort": -HC_WEIGHTS["w_effort"] * np.sum(action**2),
        }
        for name, value in terms.items():
            _close(info[f"reward_{name}"], value, name)
        _close(reward, sum(terms.values()), "reward = Σ terms")
        _close(info["heave_acc"], dx[1], "heave_acc")
        _close(info["pitch_acc"], dx[3], "pitch_acc")
        _close(info["suspension_travel"], travel, "suspension_travel")
        _close(info["tire_deflection"], tire, "tire_deflection")
        # Front and rear differ (a rear term computed from the front would show).
        seen["travel"] |= abs(travel[0] - travel[1]) > 1e-3
        seen["tire"] |= abs(abs(tire[0]) - abs(tire[1])) > 1e-3
    assert all(seen.values()) and t > 3.1


@pytest.mark.parametrize("binding", ["max_heave", "max_pitch", "max_travel"])
def test_half_car_envelope_is_the_documented_limits(binding):
    """Terminated exactly when |z| > max_heave, |θ| > max_pitch or a travel > max_travel;
    each limit in turn set tight (and distinct from the others) so that it is the one hit."""
    limits = dict(max_heave=0.3, max_pitch=0.25, max_travel=0.2)
    limits[binding] = {"max_heave": 0.01, "max_pitch": 0.004, "max_travel": 0.02}[binding]
    env = gym.make("AFO-HalfCar-v0", max_force=4000.0, **limits)
    p = HalfCarParams()
    hit = False
    for seed in range(2):
        for _, _, _, info in _steps(env, 400, seed=seed, scale=1.0):
            x = info["state"]
            travel = max(abs(x[0] - p.a * np.sin(x[2]) - x[4]),
                         abs(x[0] + p.b * np.sin(x[2]) - x[6]))
            size = {"max_heave": abs(x[0]), "max_pitch": abs(x[2]), "max_travel": travel}
            outside = any(size[k] > limits[k] for k in limits)
            assert info["out_of_envelope"] == outside
            hit |= size[binding] > limits[binding]
    assert hit


def _msd_reference(kind: str, t: float, amp: float, period: float) -> np.ndarray:
    """[r, ṙ]: zero; square (±amp, +amp for the first half of each period); sine."""
    if kind == "zero":
        return np.zeros(2)
    if kind == "square":
        return np.array([amp if (t % period) < period / 2 else -amp, 0.0])
    w = 2 * np.pi / period
    return np.array([amp * np.sin(w * t), amp * w * np.cos(w * t)])


@pytest.mark.parametrize("kind", ["sine", "square", "zero"])
def test_mass_spring_damper_reward_and_observation_are_the_documented_formula(kind):
    """r = −[w_position (x1 − r)² + w_velocity (x2 − ṙ)² + w_effort a²]; observation
    x̂ − [r, ṙ]; acceleration the true plant's ẋ2 (mass-scaled), at the end of the period."""
    weights = dict(w_position=0.6, w_velocity=0.25, w_effort=0.03)
    amp, period, max_force, scale = 0.4, 0.7, 4.0, 1.3
    env = gym.make("AFO-MassSpringDamper-v0", reference=kind, ref_amplitude=amp,
                   ref_period=period, max_force=max_force, mass_scale=scale, **weights)
    p = MassSpringDamperParams().to_array()
    p[0] *= scale
    for a, obs, reward, info in _steps(env, 150):
        x, u, t = info["state"], info["force"], info["t"]
        action = np.clip(a, -1.0, 1.0)
        _close(u, action * max_force, "force")
        ref = _msd_reference(kind, t, amp, period)
        _close(info["reference"], ref, "reference")
        terms = {"position": -weights["w_position"] * (x[0] - ref[0]) ** 2,
                 "velocity": -weights["w_velocity"] * (x[1] - ref[1]) ** 2,
                 "effort": -weights["w_effort"] * action[0] ** 2}
        for name, value in terms.items():
            _close(info[f"reward_{name}"], value, name)
        _close(reward, sum(terms.values()), "reward")
        dx = np.empty(2)
        mass_spring_damper.rhs(t, x, u, np.zeros(0), p, dx)
        _close(info["acceleration"], dx[1], "acceleration")
        x_hat = x + info["estimation_error"]
        np.testing.assert_allclose(obs, np.clip(x_hat - ref, -env.observation_space.high,
                                                env.observation_space.high).astype(np.float32))


def test_mass_spring_damper_first_observation_is_estimate_minus_reference():
    """At reset (t = 0): x̂(0) − [r(0), ṙ(0)] = [1, 4] − [0, 2π·amp/period] (sine)."""
    amp, period = 0.4, 0.7
    env = gym.make("AFO-MassSpringDamper-v0", reference="sine", ref_amplitude=amp,
                   ref_period=period)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs, np.array([1.0, 4.0 - 2 * np.pi * amp / period],
                                             np.float32))


@pytest.mark.parametrize("plant, w_state", [("mass_spring_damper", [0.6, 0.15]),
                                            ("half_car", [3.0, 0.2, 5.0, 0.3, 7.0, 0.05,
                                                          11.0, 0.07])])
def test_generic_plant_env_reward_is_the_documented_formula(plant, w_state):
    """AFO-Plant-v0: r = −Σ_i w_state_i x_i² − w_effort Σ a², envelope |x_i| > max_state."""
    n = len(w_state)
    x0 = 0.3 if plant == "mass_spring_damper" else [0.02, 0.0, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0]
    env = gym.make("AFO-Plant-v0", plant=plant, w_state=w_state, w_effort=0.04, max_force=2.0,
                   x0=x0, control_period=0.01 if plant == "mass_spring_damper" else 0.005)
    for a, obs, reward, info in _steps(env, 40):
        x = info["state"]
        action = np.clip(a, -1.0, 1.0)
        _close(info["force"], 2.0 * action, "force")
        state_term = -np.sum(np.asarray(w_state) * x**2)
        effort_term = -0.04 * np.sum(action**2)
        _close(info["reward_state"], state_term, "reward_state")
        _close(info["reward_effort"], effort_term, "reward_effort")
        _close(reward, state_term + effort_term, "reward")
        x_hat = x + info["estimation_error"]
        high = env.observation_space.high
        np.testing.assert_array_equal(obs, np.clip(x_hat, -high, high).astype(np.float32))
    assert len(info["state"]) == n and abs(x).max() > 0


def test_generic_plant_env_envelope():
    """A start beyond max_state ends the first step with out_of_envelope."""
    env = gym.make("AFO-Plant-v0", plant="mass_spring_damper", x0=[2.0, 0.0],
                   max_state=[1.0, 10.0])
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.zeros(1))
    assert terminated and info["out_of_envelope"] and not info["observer_diverged"]
    inside = gym.make("AFO-Plant-v0", plant="mass_spring_damper", x0=[0.5, 0.0],
                      max_state=[1.0, 10.0])
    inside.reset(seed=0)
    assert not inside.step(np.zeros(1))[2]


# ---------------------------------------------------------------------------------------------
# The observation: x̂ − ref (or y − r, or x − ref), clipped to the bounds; the measurement


def test_measurement_is_the_true_output_plus_the_sensor_noise():
    """y = [x1, x3, x5, x7] exactly without noise; with noise_std = σ, y − Cx is zero-mean
    with standard deviation σ and independent from step to step."""
    out = [0, 2, 4, 6]
    quiet = gym.make("AFO-HalfCar-v0", observe="measurement")
    for _, obs, _, info in _steps(quiet, 50):
        np.testing.assert_array_equal(info["measurement"], info["state"][out])
        np.testing.assert_array_equal(obs, info["state"][out].astype(np.float32))
    sigma = 2e-3
    noisy = gym.make("AFO-HalfCar-v0", noise_std=sigma)
    e = np.array([info["measurement"] - info["state"][out] for *_, info in _steps(noisy, 600)])
    assert np.std(e) == pytest.approx(sigma, rel=0.05)
    assert abs(np.mean(e)) < 4 * sigma / np.sqrt(e.size)
    assert abs(np.corrcoef(e[:-1].ravel(), e[1:].ravel())[0, 1]) < 0.1


def test_measurement_observation_is_output_minus_reference():
    """observe="measurement" with a reference: y − r (the position's reference)."""
    amp, period = 0.3, 0.9
    env = gym.make("AFO-MassSpringDamper-v0", observe="measurement", reference="sine",
                   ref_amplitude=amp, ref_period=period)
    for _, obs, _, info in _steps(env, 30):
        r = _msd_reference("sine", info["t"], amp, period)[0]
        np.testing.assert_allclose(obs, np.float32(info["state"][0] - r), rtol=1e-6)


def test_estimate_beyond_the_bounds_is_clipped_in_the_observation():
    """An estimate beyond ±state_high is observed as clip(x̂, −high, high), at reset and after
    a step (which then counts as a diverged observer)."""
    high = np.array([10.0, 40.0])
    env = gym.make("AFO-Plant-v0", plant="mass_spring_damper", x0=[0.5, 0.0],
                   x_hat0=[25.0, -3.0], state_high=high, max_state=[5.0, 40.0])
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, np.array([10.0, -3.0], np.float32))
    obs, _, terminated, _, info = env.step(np.zeros(1))
    x_hat = info["state"] + info["estimation_error"]
    assert x_hat[0] > high[0] and terminated and info["observer_diverged"]
    np.testing.assert_array_equal(obs, np.clip(x_hat, -high, high).astype(np.float32))
