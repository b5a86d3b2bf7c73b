"""The single envs: checkers, determinism, observations, errors, controllers in the loop."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym.paper import example2_observer
from afo_gym.sim import Simulator
from agents import BacksteppingController, PassiveController

IDS = ("AFO-HalfCar-v0", "AFO-MassSpringDamper-v0")


def rollout(env: gym.Env, controller, seed: int = 0, steps: int | None = None):
    obs, _ = env.reset(seed=seed)
    infos, observations = [], [obs]
    while True:
        action, _ = controller.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        observations.append(obs)
        if terminated or truncated or (steps and len(infos) >= steps):
            return np.array(observations), infos


@pytest.mark.parametrize("env_id", IDS)
def test_checkers_pass_without_warnings(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(gym.make(env_id).unwrapped)
        gym_check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(env_id).unwrapped)
    assert [str(w.message) for w in caught] == []


def test_make_with_module_prefix_and_time_limit():
    env = gym.make("afo_gym:AFO-HalfCar-v0")
    assert env.spec.max_episode_steps == 1000
    obs, infos = rollout(env, PassiveController(2))
    assert len(infos) == 1000  # truncated by TimeLimit at 5 s
    assert np.isclose(infos[-1]["t"], 5.0)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_actions_bit_identical(env_id):
    def run():
        env = gym.make(env_id, noise_std=1e-3, init_state_std=1.0)
        env.reset(seed=3)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(60):
            obs, r, *_ , info = env.step(rng.uniform(-1, 1, env.action_space.shape))
            out.append(np.concatenate([obs, [r], info["state"], info["measurement"]]))
        return np.array(out)

    np.testing.assert_array_equal(run(), run())


def test_reset_restores_observer_and_theta():
    env = gym.make("AFO-HalfCar-v0")
    obs0, _ = env.reset(seed=1)
    for _ in range(200):
        _, _, _, _, info = env.step(np.array([0.3, -0.2]))
    assert info["theta_norm"] > 0
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs, obs0)
    _, _, _, _, info = env.step(np.zeros(2))
    sim = env.unwrapped.simulator
    assert sim.t[0] == pytest.approx(0.005)
    # θ restarts from θ₀ = 0: after one step it is as small as after one step of a new env.
    fresh = gym.make("AFO-HalfCar-v0")
    fresh.reset(seed=1)
    _, _, _, _, info_fresh = fresh.step(np.zeros(2))
    assert info["theta_norm"] == info_fresh["theta_norm"]


def test_observation_is_the_core_estimate_not_the_state():
    env = gym.make("AFO-HalfCar-v0")
    env.reset(seed=0)
    infos = []
    for _ in range(200):  # through the front bump
        obs, _, _, _, info = env.step(np.zeros(2))
        infos.append(info)
    sim = env.unwrapped.simulator
    np.testing.assert_array_equal(obs, sim.x_hat[0].astype(np.float32))
    assert np.abs(obs - info["state"]).max() > 1e-4
    np.testing.assert_allclose(info["estimation_error"], sim.x_hat[0] - sim.x[0])

    # The same core run by hand (same observer, same road) gives the same estimate.
    ref = Simulator(sim.plant, example2_observer(), n=1, dt=sim.dt)
    ref.reset(np.zeros(8), np.zeros(8), road=sim.road[:1])
    ref.advance(200 * env.unwrapped.task.substeps, u=np.zeros((1, 2)))
    np.testing.assert_allclose(ref.x_hat[0], sim.x_hat[0], rtol=0, atol=1e-12)


def test_observe_true_and_measurement():
    env = gym.make("AFO-HalfCar-v0", observe="true")
    env.reset(seed=0)
    obs, _, _, _, info = env.step(np.zeros(2))
    np.testing.assert_array_equal(obs, info["state"].astype(np.float32))
    env = gym.make("AFO-HalfCar-v0", observe="measurement", noise_std=1e-3)
    assert env.observation_space.shape == (4,)
    env.reset(seed=0)
    obs, _, _, _, info = env.step(np.zeros(2))
    np.testing.assert_array_equal(obs, info["measurement"].astype(np.float32))
    assert np.abs(info["measurement"] - info["state"][[0, 2, 4, 6]]).max() > 0


def test_info_reward_terms_sum_and_forces():
    env = gym.make("AFO-HalfCar-v0", max_force=1000.0)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([0.5, -2.0]))
    terms = [info[f"reward_{k}"] for k in ("heave_acc", "pitch_acc", "travel", "tire",
                                          "effort")]
    assert reward == pytest.approx(sum(terms))
    np.testing.assert_allclose(info["force"], [500.0, -1000.0])  # clipped to -1
    assert info["n_clipped"] == 1 and info["clip_count"] == 1
    assert info["reward_effort"] == pytest.approx(-0.01 * (0.25 + 1.0))


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([np.inf, 0.0])])
def test_non_finite_action_raises(bad):
    env = gym.make("AFO-HalfCar-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)


def test_wrong_action_shape_raises():
    env = gym.make("AFO-HalfCar-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


@pytest.mark.parametrize("kwargs, name", [
    ({"not_a_kwarg": 1}, "not_a_kwarg"), ({"kappa": "T9.9"}, "kappa"), ({"k": 1.0}, "k"),
    ({"sigma": -1.0}, "sigma"), ({"c1": 0.0}, "c1"), ({"max_force": "big"}, "max_force"),
    ({"dt": 0.003}, "control_period"), ({"road": "cobbles"}, "road"),
    ({"road_class": "Z"}, "road_class"), ({"observe": "x"}, "observe"),
    ({"sprung_mass_scale": (1.2, 0.8)}, "sprung_mass_scale"), ({"noise_std": np.nan},
                                                               "noise_std"),
])
def test_bad_kwargs_raise_naming_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make("AFO-HalfCar-v0", **kwargs)


def test_mass_spring_damper_bad_kwargs():
    with pytest.raises(ValueError, match="reference"):
        gym.make("AFO-MassSpringDamper-v0", reference="ramp")
    with pytest.raises(ValueError, match="mu"):
        gym.make("AFO-MassSpringDamper-v0", mu=0.0)


def test_diverging_observer_terminates_without_nan():
    # A sinh corrective term with a huge gain explodes under explicit Euler.
    env = gym.make("AFO-MassSpringDamper-v0", kappa="T2.3", mu=50.0, method="euler",
                   dt=0.005, control_period=0.01)
    obs, infos = rollout(env, PassiveController(1))
    assert infos[-1]["observer_diverged"]
    assert len(infos) < 1000
    assert np.all(np.isfinite(obs))
    assert env.observation_space.contains(obs[-1])


def test_plant_envelope_terminates():
    env = gym.make("AFO-HalfCar-v0", max_force=20000.0, max_heave=0.05)
    env.reset(seed=0)
    for _ in range(400):
        _, _, terminated, _, info = env.step(np.array([1.0, 1.0]))
        if terminated:
            break
    assert terminated and info["out_of_envelope"] and not info["observer_diverged"]
    assert abs(info["state"][0]) > 0.05


def test_sprung_mass_mismatch_applies_to_plant_only():
    env = gym.make("AFO-HalfCar-v0", sprung_mass_scale=1.2)
    env.reset(seed=0)
    sim = env.unwrapped.simulator
    assert sim.plant_params[0, 0] == pytest.approx(1.2 * 575.0)
    assert env.unwrapped.nominal_params.m_s == 575.0
    ranged = gym.make("AFO-HalfCar-v0", sprung_mass_scale=(0.8, 1.2))
    masses = set()
    for seed in range(4):
        ranged.reset(seed=seed)
        masses.add(ranged.unwrapped.simulator.plant_params[0, 0])
    assert len(masses) == 4 and all(0.8 * 575 <= m <= 1.2 * 575 for m in masses)


def test_a_road_covers_the_horizon_and_an_env_run_past_it_warns():
    """A single env plans its road for ``horizon`` steps (default 1000): told 2000, the ISO
    road goes on varying after step 1000 and equals the 1000-step plan's up to there (to
    rounding); run past its plan, the env says so once."""
    env = gym.make("AFO-HalfCar-v0", road="iso8608", max_episode_steps=2000, horizon=2000)
    env.reset(seed=0)
    long = np.array([env.step(np.zeros(2))[4]["road"] for _ in range(2000)])
    assert long[1000:].std(axis=0).min() > 0.3 * long[:1000].std(axis=0).max()
    short = gym.make("AFO-HalfCar-v0", road="iso8608", max_episode_steps=1100)
    short.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        road = np.array([short.step(np.zeros(2))[4]["road"] for _ in range(1100)])
    np.testing.assert_allclose(road[:1000], long[:1000], rtol=0, atol=1e-12)
    assert np.ptp(road[1001:], axis=0).max() == 0.0  # the table's last height, held
    assert [str(w.message).split(":")[0] for w in caught] == ["HalfCarEnv"]
    assert "horizon=N with max_episode_steps=N" in str(caught[0].message)
    with pytest.raises(ValueError, match="horizon"):
        gym.make("AFO-HalfCar-v0", horizon=0)


def test_iso_road_is_seeded_and_stays_in_bounds():
    env = gym.make("AFO-HalfCar-v0", road="iso8608", road_class="D", speed=25.0)
    obs_a, infos_a = rollout(env, BacksteppingController.from_env(env), seed=5)
    obs_b, infos_b = rollout(env, BacksteppingController.from_env(env), seed=5)
    _, infos_c = rollout(env, BacksteppingController.from_env(env), seed=6, steps=200)
    np.testing.assert_array_equal(obs_a, obs_b)
    assert len(infos_a) == 1000 and not infos_a[-1]["observer_diverged"]
    roads_a = np.array([i["road"] for i in infos_a[:200]])
    roads_c = np.array([i["road"] for i in infos_c])
    assert np.abs(roads_a - roads_c).max() > 1e-3
    # The estimate itself (x + (x̂ − x), before the observation's clipping) stayed inside
    # the bounds, so every observation is x̂ unclipped.
    high = env.observation_space.high
    x_hat = np.array([i["state"] + i["estimation_error"] for i in infos_a])
    assert np.all(np.abs(x_hat) < high)
    np.testing.assert_allclose(obs_a[1:], x_hat.astype(np.float32), rtol=1e-6, atol=1e-9)


def test_backstepping_on_estimate_beats_passive_and_loses_to_true_state():
    """On the paper's bump: RMS heave acceleration passive > law (46) on x̂ > law (46) on x.

    Measured: passive ≈ 1.01 m/s², law (46) fed x̂ ≈ 0.92 m/s², fed x ≈ 0.28 m/s².
    """
    def rms_heave_acc(controller_cls, **kw):
        env = gym.make("AFO-HalfCar-v0", **kw)
        _, infos = rollout(env, controller_cls.from_env(env))
        return np.sqrt(np.mean([i["heave_acc"] ** 2 for i in infos]))

    passive = rms_heave_acc(PassiveController)
    estimate = rms_heave_acc(BacksteppingController)
    true = rms_heave_acc(BacksteppingController, observe="true")
    assert true < 0.5 * estimate
    assert estimate < 0.95 * passive


def test_backstepping_needs_full_state():
    env = gym.make("AFO-HalfCar-v0", observe="measurement")
    with pytest.raises(ValueError, match="full state"):
        BacksteppingController.from_env(env)


def test_render_rgb_array_shows_truth_and_estimate():
    env = gym.make("AFO-HalfCar-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(110):
        env.step(np.zeros(2))
    a = env.render()
    b = env.render()
    assert a.shape == (400, 600, 3) and a.dtype == np.uint8
    assert a is not b
    assert env.metadata["render_fps"] > 0
    msd = gym.make("AFO-MassSpringDamper-v0", render_mode="rgb_array")
    msd.reset(seed=0)
    assert msd.render().shape == (200, 600, 3)


def test_mass_spring_damper_tracking_reference_in_observation():
    env = gym.make("AFO-MassSpringDamper-v0", reference="sine", observe="true")
    env.reset(seed=0)
    obs, _, _, _, info = env.step(np.zeros(1))
    r, rdot = info["reference"]
    np.testing.assert_allclose(obs, (info["state"] - [r, rdot]).astype(np.float32),
                               rtol=1e-6)
    assert info["reward_position"] == pytest.approx(-(info["state"][0] - r) ** 2)


@pytest.mark.parametrize("road", [dict(), dict(road="iso8608", road_class="D", speed=25.0)])
def test_default_substep_matches_a_finer_one(road):
    """RK4 at the default dt = 2.5 ms agrees with dt = 1 ms to < 1e-4 of each signal's range."""
    def run(dt):
        env = gym.make("AFO-HalfCar-v0", dt=dt, **road)
        env.reset(seed=3)
        rng = np.random.default_rng(0)
        rows = []
        for _ in range(600):
            obs, _, _, _, info = env.step(rng.uniform(-0.3, 0.3, 2))
            rows.append(np.concatenate([info["state"], obs, [info["heave_acc"]]]))
        return np.array(rows)

    fine, default = run(1e-3), run(2.5e-3)
    rel = np.abs(fine - default).max(axis=0) / np.abs(fine).max(axis=0)
    assert rel.max() < 1e-4


def test_termination_is_charged_for_the_skipped_steps():
    env = gym.make("AFO-HalfCar-v0", max_force=20000.0, max_heave=0.05,
                   termination_penalty=3.0)
    env.reset(seed=0)
    steps = 0
    while True:
        _, reward, terminated, _, info = env.step(np.array([1.0, 1.0]))
        steps += 1
        if terminated:
            break
    assert info["reward_termination"] == pytest.approx(-3.0 * (1000 - steps))
    others = sum(info[f"reward_{k}"] for k in ("heave_acc", "pitch_acc", "travel", "tire",
                                              "effort"))
    assert reward == pytest.approx(others + info["reward_termination"])
    assert info["reward_termination"] < others  # ending early costs more than a bad step


def test_stiff_corrective_term_gets_imex_or_a_stable_rk4_step():
    """T1.5 (arctan, k_o = 1000) is unstable for RK4 at 2.5 ms (|λ dt| ≈ 75): dt=None picks
    the IMEX integrator at 2.5 ms, method="rk4" refines the step to stable_step(), and RK4
    forced to 2.5 ms sends law (46) out of the envelope.  The default T1.1 keeps RK4."""
    assert gym.make("AFO-HalfCar-v0").unwrapped.task.method == "rk4"
    auto = gym.make("AFO-HalfCar-v0", kappa="T1.5")
    task = auto.unwrapped.task
    assert task.method == "imex" and task.dt == pytest.approx(0.0025)
    explicit = gym.make("AFO-HalfCar-v0", kappa="T1.5", method="rk4")
    task = explicit.unwrapped.task
    assert task.method == "rk4" and task.dt <= task.observer.stable_step()
    assert task.substeps * task.dt == pytest.approx(0.005)
    for env in (auto, explicit):
        _, infos = rollout(env, BacksteppingController.from_env(env))
        assert len(infos) == 1000 and not infos[-1]["observer_diverged"]
    coarse = gym.make("AFO-HalfCar-v0", kappa="T1.5", dt=0.0025, method="rk4")
    _, infos_coarse = rollout(coarse, BacksteppingController.from_env(coarse))
    assert len(infos_coarse) < 1000  # at the coarse step law (46) leaves the envelope


def test_human_render_mode_steps_headless():
    import matplotlib

    matplotlib.use("Agg")
    env = gym.make("AFO-MassSpringDamper-v0", render_mode="human")
    env.reset(seed=0)
    for _ in range(2):
        env.step(np.zeros(1))
    viewer = env.unwrapped._viewer
    assert viewer is not None and env.render() is None
    env.close()
    assert env.unwrapped._viewer is None
