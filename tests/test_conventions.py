"""The RL ecosystem's conventions, and the defects found by fuzzing (issue #13), one test each.

Every front end: the single envs (``gym.make``), the native vector env (``gym.make_vec``) and
the SB3 adapter.  The configurations are few (each new plant/task/batch size can cost a
numba compile); settings that only change values share the compiled kernels.
"""

from __future__ import annotations

import copy
import importlib.util
import pickle
import re
import runpy
import shlex
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym._checks import UnexpectedKeywordError
from afo_gym.envs import batch as batch_module
from afo_gym.envs.batch import INFO_LIMIT, MAX_TABLE_POINTS, _saturate
from afo_gym.envs.half_car import HalfCarEnv, HalfCarSettings
from afo_gym.envs.mass_spring_damper import MassSpringDamperEnv, MassSpringDamperSettings
from afo_gym.envs.plant import PlantSettings
from afo_gym.envs.sb3 import SB3VecEnv
from afo_gym.envs.vector import AFOVectorEnv
from afo_gym.roads import BumpRoad

HC, MSD, PLANT = "AFO-HalfCar-v0", "AFO-MassSpringDamper-v0", "AFO-Plant-v0"
PLANT_KW = {"plant": "mass_spring_damper"}
IDS = ((HC, {}), (MSD, {}), (PLANT, PLANT_KW))
DIM = {HC: 2, MSD: 1, PLANT: 1}


def _numpy_values(info: dict) -> list[str]:
    """The keys of ``info`` whose value is not a numpy value (array or numpy scalar)."""
    return [k for k, v in info.items() if not isinstance(v, (np.ndarray, np.generic))]


def _finite(info: dict) -> bool:
    return all(np.all(np.isfinite(v)) for v in info.values()
               if np.asarray(v).dtype.kind in "fc")


# -- clients: keyword probing ----------------------------------------------------------------

@pytest.mark.parametrize("make", [
    lambda: gym.make(HC, frameskip=4),
    lambda: gym.make(MSD, frameskip=4),
    lambda: gym.make(PLANT, frameskip=4, **PLANT_KW),
    lambda: HalfCarEnv(frameskip=4),
    lambda: gym.make_vec(HC, num_envs=2, frameskip=4),
    lambda: AFOVectorEnv(MassSpringDamperEnv, 2, frameskip=4),
    lambda: SB3VecEnv(HC, num_envs=2, frameskip=4),
    lambda: HalfCarSettings(frameskip=4),
    lambda: MassSpringDamperSettings(frameskip=4),
    lambda: PlantSettings(plant="mass_spring_damper", frameskip=4),
], ids=["make-hc", "make-msd", "make-plant", "class", "make_vec", "vector-class", "sb3",
        "settings-hc", "settings-msd", "settings-plant"])
def test_unknown_keyword_is_a_type_error_in_pythons_words_and_a_value_error(make):
    """torchrl's GymEnv probes ``frameskip`` and drops it on a TypeError saying
    "unexpected keyword argument 'frameskip'"; everything else here raises ValueError."""
    with pytest.raises(UnexpectedKeywordError) as caught:
        make()
    assert isinstance(caught.value, TypeError) and isinstance(caught.value, ValueError)
    assert "unexpected keyword argument 'frameskip'" in str(caught.value)


def test_several_unknown_keywords_are_all_named():
    with pytest.raises(UnexpectedKeywordError, match="'frameskip' \\(and 'bogus'\\)"):
        gym.make(HC, frameskip=4, bogus=1)


# -- clients: info -----------------------------------------------------------------------------

@pytest.mark.parametrize("env_id, kw", IDS)
def test_reset_info_has_the_step_keys_as_numpy_values(env_id, kw):
    env = gym.make(env_id, **kw)
    obs, info = env.reset(seed=0)
    sim = env.unwrapped.simulator
    error0 = sim.x_hat[0] - sim.x[0]
    _, reward, _, _, step_info = env.step(np.zeros(DIM[env_id]))
    assert set(info) == set(step_info) and len(info) > 10
    assert _numpy_values(info) == [] and _numpy_values(step_info) == []
    assert _finite(info) and _finite(step_info)
    assert "reward" not in step_info and step_info["reward_total"] == reward
    # At the reset state: no step taken, no force, no reward; the state is the simulator's.
    assert all(v == 0 for k, v in info.items() if k.startswith("reward"))
    assert info["t"] == 0 and not info["force"].any() and info["n_clipped"] == 0
    assert not info["observer_diverged"] and not info["out_of_envelope"]
    assert info["theta_norm"] == 0.0  # θ(0) = θ₀ = 0
    np.testing.assert_array_equal(info["estimation_error"], error0)
    assert isinstance(info["t"], np.float64) and isinstance(info["clip_count"], np.int64)
    assert isinstance(info["observer_diverged"], np.bool_)


def test_reset_info_of_the_half_car_is_its_state_after_reset():
    env = gym.make(HC, init_state_std=1.0, paper_episode=True)
    obs, info = env.reset(seed=4)
    sim = env.unwrapped.simulator
    np.testing.assert_array_equal(info["state"], sim.x[0])
    np.testing.assert_array_equal(info["measurement"], sim.x[0, [0, 2, 4, 6]])
    np.testing.assert_array_equal(obs, np.zeros(8, np.float32))  # x̂(0) = 0
    assert info["heave_acc"] != 0.0  # evaluated at the (displaced) reset state
    np.testing.assert_array_equal(info["road"], [0.0, 0.0])


def test_vector_reset_info_has_the_step_keys_and_masks():
    venv = gym.make_vec(MSD, num_envs=3)
    _, info = venv.reset(seed=0)
    _, _, _, _, step_info = venv.step(np.zeros((3, 1)))
    assert set(info) == set(step_info)
    assert info["_state"].all() and info["state"].shape == (3, 2)
    _, info = venv.reset(options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(info["_t"], [False, True, False])
    assert info["t"][1] == 0.0 and info["t"][0] > 0.0


def test_harness_signals_are_info_keys():
    for env_id, kw in IDS[:2]:
        env = gym.make(env_id, **kw)
        env.reset(seed=0)
        info = env.step(np.zeros(DIM[env_id]))[4]
        assert set(env.unwrapped.task.metric_signals) <= set(info)


# -- clients: the vector API -------------------------------------------------------------------

def test_vector_env_has_gymnasiums_vector_api():
    venv = gym.make_vec(HC, num_envs=3, render_mode="rgb_array",
                        autoreset_mode=AutoresetMode.SAME_STEP)
    assert venv.autoreset_mode == AutoresetMode.SAME_STEP == venv.metadata["autoreset_mode"]
    assert set(venv.metadata["render_modes"]) == {"human", "rgb_array"}
    assert venv.render() == (None, None, None)  # before reset, as a SyncVectorEnv's
    venv.reset(seed=0)
    frames = venv.render()
    assert isinstance(frames, tuple) and len(frames) == 3
    assert all(f.shape == frames[0].shape and f.dtype == np.uint8 for f in frames)
    assert all(np.array_equal(a, b) for a, b in zip(venv.call("render"), frames, strict=True))
    assert venv.get_attr("render_mode") == ("rgb_array",) * 3
    rngs = venv.get_attr("np_random")
    assert len(rngs) == 3 and rngs[0] is not rngs[1]
    assert venv.call("max_episode_steps") == (1000,) * 3
    np.testing.assert_array_equal(venv.call("nominal_params")[2].to_array(),
                                  venv.unwrapped.nominal_params.to_array())
    venv.set_attr("my_flag", [7, 7, 7])
    assert venv.get_attr("my_flag") == (7, 7, 7)
    venv.set_attr("my_flag", 8)
    assert venv.unwrapped.my_flag == 8
    with pytest.raises(ValueError, match="different values"):
        venv.set_attr("my_flag", [1, 2, 3])
    with pytest.raises(AttributeError):
        venv.call("no_such_attribute")


def test_vector_human_rendering_shows_the_first_elements(monkeypatch):
    shown = []
    monkeypatch.setattr("afo_gym.envs.rendering.HumanViewer.show",
                        lambda self, frame: shown.append(frame))
    venv = gym.make_vec(MSD, num_envs=2, render_mode="human")
    venv.reset(seed=0)
    venv.step(np.zeros((2, 1)))
    assert venv.render() is None and len(shown) == 3  # reset, step and render(): a frame each
    single = gym.make(MSD, render_mode="rgb_array")
    single.reset(seed=0)
    width = single.render().shape[1]
    assert shown[0].shape[1] == 2 * width  # the elements side by side
    venv.close()


def test_make_vec_takes_the_vector_settings_as_keywords():
    venv = gym.make_vec(MSD, num_envs=2, autoreset_mode="SAME_STEP", copy=True)
    assert venv.autoreset_mode == AutoresetMode.SAME_STEP
    # What Gymnasium itself refuses for any vector entry point (documented in vector.py):
    with pytest.raises(gym.error.Error, match="vector_kwargs"):
        gym.make_vec(MSD, num_envs=2, vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})
    # ... and the way that takes vector_kwargs: Gymnasium's own vector env of single envs.
    sync = gym.make_vec(MSD, num_envs=2, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})
    sync.reset(seed=0)
    assert sync.step(np.zeros((2, 1)))[0].shape == (2, 2)


@pytest.mark.parametrize("env_id, kw, period", [(HC, {}, 0.005), (MSD, {}, 0.01),
                                                (PLANT, PLANT_KW, 0.01),
                                                (HC, {"control_period": 0.02}, 0.02)])
def test_render_fps_is_one_over_the_control_period(env_id, kw, period):
    env = gym.make(env_id, **kw)
    assert env.metadata["render_fps"] == pytest.approx(1.0 / period)
    venv = gym.make_vec(env_id, num_envs=2, **kw)
    assert venv.metadata["render_fps"] == env.metadata["render_fps"]


def test_sb3_adapter_records_episode_statistics():
    sb3 = SB3VecEnv(MSD, num_envs=2, seed=0, max_episode_steps=4)
    sb3.reset()
    total = np.zeros(2)
    for step in range(4):
        _, rew, dones, infos = sb3.step(np.zeros((2, 1)))
        total += rew
        assert dones.all() == (step == 3)
    for i in range(2):
        ep = infos[i]["episode"]
        assert ep["l"] == 4 and ep["r"] == pytest.approx(total[i], rel=1e-5) and ep["t"] >= 0
    assert "episode" not in sb3.step(np.zeros((2, 1)))[3][0]  # the next episode's start
    assert sb3.metadata["render_fps"] == 100


def test_sb3_ep_info_buffer_fills_without_vec_monitor():
    from stable_baselines3 import PPO

    sb3 = SB3VecEnv(MSD, num_envs=2, seed=0, max_episode_steps=5)
    model = PPO("MlpPolicy", sb3, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=16)
    assert len(model.ep_info_buffer) >= 2
    assert all(ep["l"] == 5 and np.isfinite(ep["r"]) for ep in model.ep_info_buffer)


# -- clients: seeded episodes ------------------------------------------------------------------

def _passive_run(env, seed: int, steps: int) -> np.ndarray:
    """[state, road] after each of ``steps`` passive steps from ``reset(seed)``."""
    env.reset(seed=seed)
    zero = np.zeros(env.action_space.shape)
    out = []
    for _ in range(steps):
        info = env.step(zero)[4]
        out.append(np.concatenate([info["state"], info["road"]]))
    return np.array(out)


def test_default_half_car_episodes_vary_with_the_seed_and_paper_episode_is_the_papers():
    env = gym.make(HC)
    a, b = _passive_run(env, 0, 150), _passive_run(env, 1, 150)
    assert np.abs(a - b).max() > 1e-3
    np.testing.assert_array_equal(a, _passive_run(env, 0, 150))  # seeded: reproducible
    paper = gym.make(HC, paper_episode=True)
    p0, p1 = _passive_run(paper, 0, 150), _passive_run(paper, 1, 150)
    np.testing.assert_array_equal(p0, p1)
    t = 0.005 * (np.arange(150) + 1)
    np.testing.assert_allclose(p0[:, 8:], BumpRoad(amplitude=0.05).sample(t), atol=1e-12)


def test_default_bumps_span_the_documented_heights_and_times():
    env = gym.make(HC).unwrapped
    env.reset(seed=0)
    task = env.task
    peaks, starts = [], []
    for seed in range(20):
        road = task.sample_episode(np.random.default_rng(seed), 1000).road
        t = np.arange(road.shape[0]) * task.dt / 2
        peaks.append(road[:, 0].max() / 0.1)  # the paper's bump is 2 × 0.05 m high
        starts.append(t[np.argmax(road[:, 0] > 0)])
        rear = t[np.argmax(road[:, 1] > 0)]
        assert rear - starts[-1] == pytest.approx(2.5, abs=2 * task.dt)
    assert 0.5 <= min(peaks) < max(peaks) <= 1.5 and max(peaks) - min(peaks) > 0.4
    assert 0.25 <= min(starts) < max(starts) <= 1.0 + task.dt


def test_default_mass_spring_damper_episodes_vary_and_paper_episode_starts_at_the_papers():
    env = gym.make(MSD)
    x0 = [env.reset(seed=s)[1]["state"] for s in range(5)]
    assert len({tuple(x) for x in x0}) == 5
    assert all(abs(x[0] - 0.5) <= 0.25 and abs(x[1]) <= 0.25 for x in x0)
    paper = gym.make(MSD, paper_episode=True)
    for s in range(3):
        np.testing.assert_array_equal(paper.reset(seed=s)[1]["state"], [0.5, 0.0])


def test_the_largest_default_bump_does_not_end_the_episode():
    """The drawn bumps stay inside the envelope for the passive car (the highest, 1.5×)."""
    env = gym.make(HC, road_amplitude=0.075, paper_episode=True)
    env.reset(seed=0)
    for _ in range(1000):
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
        assert not terminated
        if truncated:
            break


# -- D1: step before reset ---------------------------------------------------------------------

def test_step_before_reset_is_a_clear_error_on_every_front_end():
    for make in (lambda: gym.make(MSD).unwrapped, lambda: gym.make_vec(MSD, num_envs=2),
                 lambda: SB3VecEnv(MSD, num_envs=2)):
        env = make()
        action = np.zeros(env.action_space.shape)
        with pytest.raises(RuntimeError, match="reset"):
            env.step(action)


def test_vector_step_after_a_partial_first_reset_is_a_clear_error():
    venv = gym.make_vec(MSD, num_envs=2)
    venv.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 1)))


# -- D2: a rejected step changes nothing --------------------------------------------------------

def _trajectory(venv, actions) -> list[np.ndarray]:
    return [np.concatenate([o.ravel(), r]) for o, r, *_ in (venv.step(a) for a in actions)]


@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_rejected_action_on_the_autoreset_step_leaves_the_vector_env_unchanged(noise):
    """The pending reset draws the next episode's start (``init_state_std``): a refused step
    must not draw it, or the next episode differs."""
    acts = np.random.default_rng(0).uniform(-1, 1, (8, 2, 1))
    runs = []
    for reject in (False, True):
        venv = gym.make_vec(MSD, num_envs=2, max_episode_steps=3, noise_std=noise,
                            init_state_std=0.5)
        venv.reset(seed=5)
        out = _trajectory(venv, acts[:3])  # the episodes end: the next step resets
        if reject:
            with pytest.raises(ValueError, match="finite"):
                venv.step(np.array([[np.nan], [0.0]]))
        runs.append(out + _trajectory(venv, acts[3:]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_rejected_action_leaves_a_noisy_single_env_unchanged():
    """A rejected step draws no noise: the episode goes on as if it had not been tried."""
    runs = []
    for reject in (False, True):
        env = gym.make(HC, noise_std=1e-3)
        env.reset(seed=2)
        out = []
        for k in range(6):
            if reject and k == 3:
                for bad in ([np.nan, 0.0], [np.inf, 0.0], [1 + 1j, 0.0], ["0.5", "0.1"]):
                    with pytest.raises(ValueError):
                        env.step(np.array(bad))
            out.append(env.step(np.full(2, 0.3))[0])
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])


# -- D3: sizes are bounded -----------------------------------------------------------------------

@pytest.mark.parametrize("env_id, kw, match", [
    (HC, {"k": 1e7}, "MAX_SUBSTEPS"), (HC, {"k": 1e9}, "MAX_SUBSTEPS"),
    (HC, {"control_period": 1e-6}, "MAX_TABLE_POINTS"),  # the shortest period allowed
    (HC, {"dt": 1e-8}, "MAX_SUBSTEPS"),
])
def test_huge_step_counts_and_tables_are_refused_before_allocating(env_id, kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make(env_id, **kw)


def test_a_vector_env_too_large_for_memory_is_refused_before_allocating():
    with pytest.raises(ValueError, match="MAX_BATCH_BYTES"):
        gym.make_vec(HC, num_envs=10 ** 6)
    with pytest.raises(ValueError, match="MAX_TABLE_POINTS"):  # a long episode of T1.5's steps
        gym.make_vec(HC, num_envs=2, kappa="T1.5", method="rk4", max_episode_steps=10 ** 6)


def test_a_horizon_too_long_for_its_table_is_refused_when_the_env_is_made():
    with pytest.raises(ValueError, match="MAX_TABLE_POINTS"):
        gym.make(HC, horizon=MAX_TABLE_POINTS)
    with pytest.raises(ValueError, match="MAX_TABLE_POINTS"):
        gym.make_vec(HC, num_envs=1, max_episode_steps=MAX_TABLE_POINTS)


@pytest.mark.parametrize("eps0", [1e-300, 1e-13, 0.0, -1.0])
def test_eps0_below_its_range_is_refused(eps0):
    """ε₀ = 1e-300 used to crash inside the compiled solve (ZeroDivisionError)."""
    with pytest.raises(ValueError, match="eps0"):
        gym.make(HC, kappa="T2.6", eps0=eps0)


@pytest.mark.parametrize("env_id, kw", [(HC, {"kappa": "T2.6", "eps0": 1e-12}),
                                        (MSD, {"k_o": 1e7}), (HC, {"kappa": "T1.4",
                                                                   "k_o": 1e7})])
def test_stiff_corrective_terms_run_with_imex_in_few_steps(env_id, kw):
    env = gym.make(env_id, **kw)
    task = env.unwrapped.task
    assert task.method == "imex" and task.substeps <= 10
    env.reset(seed=0)
    for _ in range(20):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all() and np.isfinite(reward) and _finite(info)


# -- D4: huge finite settings --------------------------------------------------------------------

@pytest.mark.parametrize("env_id, kw, name", [
    (HC, {"w_heave_acc": 1e308}, "w_heave_acc"), (HC, {"termination_penalty": 1e308},
                                                  "termination_penalty"),
    (HC, {"init_state_std": 1e300}, "init_state_std"), (MSD, {"ref_period": 1e-300},
                                                        "ref_period"),
    (HC, {"max_force": 1e308}, "max_force"), (HC, {"noise_std": 1e308}, "noise_std"),
    (HC, {"sprung_mass_scale": 1e-300}, "sprung_mass_scale"), (HC, {"speed": 1e308}, "speed"),
    (MSD, {"ref_amplitude": 1e308}, "ref_amplitude"), (HC, {"c2": 1e308}, "c2"),
    (PLANT, {**PLANT_KW, "w_state": 1e308}, "w_state"),
    (PLANT, {**PLANT_KW, "x0": [1e300, 0.0]}, "x0"),
])
def test_settings_beyond_their_documented_range_are_refused(env_id, kw, name):
    with pytest.raises(ValueError, match=name):
        gym.make(env_id, **kw)


@pytest.mark.parametrize("env_id, kw", [
    (HC, dict(w_heave_acc=1e6, w_pitch_acc=1e6, w_travel=1e6, w_tire=1e6, w_effort=1e6,
              termination_penalty=1e6, init_state_std=100.0, max_force=1e7, noise_std=1e3)),
    (MSD, dict(w_position=1e6, w_velocity=1e6, termination_penalty=1e6, init_state_std=100.0,
               max_force=1e7, c1=1e9, c2=1e9, sigma=1e9)),
])
def test_settings_at_the_edges_of_their_ranges_give_finite_outcomes(env_id, kw):
    env = gym.make(env_id, **kw)
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(5):
            obs, reward, terminated, _, info = env.step(np.ones(env.action_space.shape))
            assert np.isfinite(obs).all() and np.isfinite(reward) and _finite(info)


def test_overflowing_values_are_saturated_and_flagged():
    row = np.array([1.0, np.inf, -np.inf, np.nan, -2.0])
    assert _saturate(row, row.size)
    np.testing.assert_array_equal(row, [1.0, INFO_LIMIT, -INFO_LIMIT, -INFO_LIMIT, -2.0])
    assert not _saturate(np.array([0.0, 1e300]), 2)


# -- D5: errors name the argument ----------------------------------------------------------------

@pytest.mark.parametrize("env_id, kw, name", [
    (HC, {"ranges": 0.1}, "ranges"), (HC, {"kappa": ["T1.1"]}, "kappa"),
    (MSD, {"kappa": ["T1.1"]}, "kappa"), (HC, {"ranges": ((0, 0),) * 8}, "ranges"),
    (HC, {"ranges": ((-1e308, 1e308),) * 8}, "ranges"), (HC, {"ranges": ((0, 1),) * 7}, "ranges"),
    (HC, {"ranges": [(0, "1")] * 8}, "ranges"), (HC, {"ranges": [(0, 1, 2)] * 8}, "ranges"),
    (HC, {"paper_episode": "yes"}, "paper_episode"), (MSD, {"disturbance": 1}, "disturbance"),
    (HC, {"k": "15"}, "k"), (PLANT, {**PLANT_KW, "w_state": "a"}, "w_state"),
    (PLANT, {**PLANT_KW, "x0": [[1.0]]}, "x0"),
])
def test_bad_values_raise_value_errors_naming_the_argument(env_id, kw, name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy overflow warnings on the way
        with pytest.raises(ValueError, match=name) as caught:
            gym.make(env_id, **kw)
    assert not isinstance(caught.value, TypeError)


def test_ranges_accept_an_array_and_keep_the_default_design():
    ranges = np.array(HalfCarSettings().ranges)
    env = gym.make(HC, ranges=ranges)
    assert env.unwrapped.settings.ranges == HalfCarSettings().ranges


# -- D6: vector reset arguments ------------------------------------------------------------------

def _snapshot(venv) -> list[np.ndarray]:
    sim = venv.unwrapped.simulator
    rng = [r.bit_generator.state["state"]["state"] for r in venv.unwrapped._batch.rngs]
    return [sim.x.copy(), sim.x_hat.copy(), sim.aux.copy(), np.array(rng, dtype=object)]


def test_vector_reset_seed_may_be_a_numpy_integer():
    venv = gym.make_vec(MSD, num_envs=2)
    a = venv.reset(seed=np.int64(3))[1]["state"]
    b = venv.reset(seed=3)[1]["state"]
    c = venv.reset(seed=[np.int64(3), 4])[1]["state"]
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize("kwargs, match", [
    ({"options": {"reset_mask": np.ones(3, bool)}}, "reset_mask"),
    ({"options": {"reset_mask": [1, 0]}}, "reset_mask"),
    ({"options": {"reset_mask": np.ones((2, 1), bool)}}, "reset_mask"),
    ({"options": []}, "options"), ({"options": {"bogus": 1}}, "bogus"),
    ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"seed": [0, -1]}, "seed"),
    ({"seed": [0]}, "seed"), ({"seed": "0"}, "seed"), ({"seed": True}, "seed"),
    ({"seed": [0, 1], "options": []}, "options"),
])
def test_bad_vector_reset_arguments_are_refused_before_any_change(kwargs, match):
    venv = gym.make_vec(MSD, num_envs=2)
    venv.reset(seed=0)
    venv.step(np.full((2, 1), 0.5))
    before = _snapshot(venv)
    with pytest.raises(ValueError, match=match):
        venv.reset(**kwargs)
    for a, b in zip(before, _snapshot(venv), strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_partial_reset_seeds_only_the_elements_it_resets():
    venv = gym.make_vec(MSD, num_envs=2)
    venv.reset(seed=0)
    rng1 = venv.unwrapped._batch.rngs[1].bit_generator.state
    venv.reset(seed=[10, 11], options={"reset_mask": np.array([True, False])})
    assert venv.unwrapped._batch.rngs[1].bit_generator.state == rng1
    single = gym.make(MSD)
    np.testing.assert_array_equal(venv.unwrapped.simulator.x[0],
                                  single.reset(seed=10)[1]["state"])


def test_bad_single_reset_arguments_are_value_errors():
    env = gym.make(MSD)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="options"):
        env.reset(options=[])
    np.testing.assert_array_equal(env.reset(seed=np.int64(2))[1]["state"],
                                  env.reset(seed=2)[1]["state"])


# -- stepping on after termination ---------------------------------------------------------------

def _terminating_env(**kw):
    return gym.make(HC, max_force=20000.0, max_heave=0.05, **kw)


def test_stepping_a_terminated_episode_charges_the_penalty_once():
    env = _terminating_env()
    env.reset(seed=0)
    ended_at = None
    for step in range(1, 1001):
        _, reward, terminated, _, info = env.step(np.ones(2))
        if terminated:
            ended_at = step
            break
    assert ended_at is not None
    assert info["reward_termination"] == pytest.approx(-10.0 * (1000 - ended_at))
    for _ in range(5):  # without a reset
        _, reward, terminated, truncated, info = env.step(np.ones(2))
        assert terminated and info["reward_termination"] == 0.0
        terms = sum(v for n, v in info.items() if n.startswith("reward_")
                    and n not in ("reward_total", "reward_termination"))
        assert reward == pytest.approx(terms)
    env.reset(seed=0)
    assert not env.step(np.zeros(2))[2]  # a reset starts afresh


def test_vector_env_without_autoreset_keeps_finished_elements_terminated():
    venv = gym.make_vec(HC, num_envs=2, autoreset_mode="DISABLED", max_force=20000.0,
                        max_heave=0.05)
    venv.reset(seed=0)
    act = np.array([[1.0, 1.0], [0.0, 0.0]])
    charged = 0
    for _ in range(60):
        _, reward, terminated, truncated, info = venv.step(act)
        charged += int(info["reward_termination"][0] < 0)
        assert not terminated[1]
    assert terminated[0] and charged == 1 and not truncated.any()
    obs, _ = venv.reset(options={"reset_mask": np.array([True, False])})
    assert not venv.step(act * 0)[2].any()


# -- minor ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("road", ["bump", "iso8608"])
@pytest.mark.parametrize("value", ["ABC", "", "AB", "Z", 3])
def test_road_class_is_one_letter(value, road):
    """Checked whatever the road (it was a substring test: "ABC" and "" passed)."""
    with pytest.raises(ValueError, match="road_class"):
        gym.make(HC, road=road, road_class=value)
    gym.make(HC, road=road, road_class="c")  # one letter, either case


@pytest.mark.parametrize("action", [np.array([0.5 + 0.1j, 0.0]), np.array(["0.5", "0.1"]),
                                    ["0.5", "0.1"], np.array([True, False]),
                                    np.array([0.5, None], dtype=object)])
def test_complex_string_bool_and_object_actions_are_refused_without_warnings(action):
    for env in (gym.make(HC).unwrapped, gym.make_vec(HC, num_envs=1)):
        env.reset(seed=0)
        single = isinstance(env, HalfCarEnv)
        a = action if single else np.asarray(action)[None]
        name = "action" if single else "actions"  # the error names step's argument
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(ValueError, match=f"^{name} must be real numbers"):
                env.step(a)


@pytest.mark.parametrize("scale", [0.05, 0.1, (0.05, 1.0), (0.1, 2.0)])
def test_mass_scale_keeps_the_mass_positive(scale):
    with pytest.raises(ValueError, match="mass_scale"):
        gym.make(MSD, mass_scale=scale)


def test_mass_scale_just_above_the_limit_runs():
    env = gym.make(MSD, mass_scale=0.11, paper_episode=True)
    env.reset(seed=0)
    for _ in range(50):
        assert np.isfinite(env.step(np.ones(1))[1])


def test_module_limits_are_documented_constants():
    assert batch_module.MAX_SUBSTEPS == 1000 and batch_module.MAX_TABLE_POINTS >= 4 * 10 ** 6
    assert batch_module.MAX_BATCH_BYTES == 2 ** 32


# -- the ecosystem's libraries: the snippets of docs/ecosystem.md and docs/examples/ ---------

ROOT = Path(__file__).resolve().parents[1]
ECOSYSTEM = ROOT / "docs" / "ecosystem.md"


def _snippet(language: str, marker: str) -> str:
    """The fenced ``language`` block of docs/ecosystem.md that contains ``marker``."""
    blocks = [b for b in re.findall(rf"```{language}\n(.*?)```", ECOSYSTEM.read_text(), re.S)
              if marker in b]
    assert len(blocks) == 1, f"one {language} block with {marker!r} in {ECOSYSTEM}"
    return blocks[0]


def _run_snippet(code: str) -> dict:
    namespace: dict = {"__name__": "snippet"}
    exec(compile(code, str(ECOSYSTEM), "exec"), namespace)
    return namespace


def _example(name: str):
    """The module docs/examples/<name>.py, imported."""
    spec = importlib.util.spec_from_file_location(f"example_{name}",
                                                  ROOT / "docs" / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_torchrl_gymenv_passes_check_env_specs_and_reads_every_info_entry():
    """The README/ecosystem snippet: ``GymEnv`` by id (its ``frameskip`` probe refused as
    Python would), ``check_env_specs``, a rollout with ``info`` read: numpy values, the same
    keys at reset (θ = 0 there) and the reward total under its own name."""
    pytest.importorskip("torchrl")
    ns = _run_snippet(_snippet("python", "GymEnv("))
    rollout = ns["rollout"]
    assert rollout.batch_size == (100,)
    np.testing.assert_allclose(rollout["next", "reward"][:, 0].double(),
                               rollout["next", "reward_total"], rtol=1e-6)
    assert rollout["theta_norm"][0] == 0 and rollout["next", "theta_norm"][-1] > 0
    assert rollout["next", "state"].shape == (100, 8)


def test_torchrl_reads_every_info_entry_of_the_wrapped_inverted_pendulum():
    """The stock InvertedPendulum-v5 fails torchrl's default info reader (``reward_survive``
    is an int, and absent at reset); the task gives it as a float at reset too."""
    pytest.importorskip("torchrl")
    pytest.importorskip("mujoco")
    from torchrl.envs.libs.gym import GymEnv, default_info_dict_reader
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("AFO-InvertedPendulum-v0")
    env.set_info_dict_reader(default_info_dict_reader())
    check_env_specs(env)
    env.set_seed(0)
    rollout = env.rollout(20)
    np.testing.assert_array_equal(rollout["next", "reward_survive"].flatten().numpy(),
                                  rollout["next", "reward"].flatten().double().numpy())
    assert rollout["reward_survive"][0] == 0 and rollout["next", "theta_norm"][-1] > 0


def test_torchrl_wraps_the_native_vector_env():
    pytest.importorskip("torchrl")
    ns = _run_snippet(_snippet("python", "GymWrapper("))
    rollout = ns["rollout"]
    assert rollout.batch_size == (16, 100) and not rollout["next", "done"].any()
    assert rollout["next", "observation"].isfinite().all()


@pytest.mark.parametrize("mode", ["DISABLED", "SAME_STEP"])
def test_torchrl_resets_finished_vector_elements(mode):
    """docs/examples/torchrl_rollout.py: 30 steps of 10-step episodes: three episodes per
    element, torchrl resetting them (DISABLED) or the env (SAME_STEP)."""
    pytest.importorskip("torchrl")
    example = _example("torchrl_rollout")
    td = example.vector(num_envs=4, steps=30, max_episode_steps=10, autoreset_mode=mode)
    done = td["next", "done"][..., 0]
    assert td.batch_size == (4, 30) and done.sum() == 12 and done[:, 9::10].all()
    t = td["next", "t"]
    assert (t <= 10 * 0.005 + 1e-12).all() and (t[:, 10] == 0.005).all()
    single = example.single(steps=20)
    assert single.batch_size == (20,)


def test_skrl_renders_the_vector_env():
    pytest.importorskip("skrl")
    ns = _run_snippet(_snippet("python", "wrap_env("))
    frames = ns["frames"]
    assert isinstance(frames, tuple) and len(frames) == 8
    assert all(f.shape == (400, 600, 3) and f.dtype == np.uint8 for f in frames)


def test_skrl_ppo_trains_and_renders_as_it_goes(tmp_path, monkeypatch):
    """docs/examples/skrl_ppo.py: the trainer renders every ``render_interval`` steps (one
    frame per element each time) and trains; frames of the final state come back."""
    pytest.importorskip("skrl")
    from afo_gym.envs.vector import AFOVectorEnv

    calls = []
    render = AFOVectorEnv.call
    monkeypatch.setattr(AFOVectorEnv, "call", lambda self, name, *a, **k: calls.append(
        name) or render(self, name, *a, **k))
    frames = _example("skrl_ppo").train(num_envs=3, timesteps=32, rollouts=16,
                                        render_interval=8, directory=str(tmp_path))
    assert len(frames) == 3 and all(f.shape == (400, 600, 3) and f.std() > 0 for f in frames)
    assert calls.count("render") == 32 // 8 + 1  # the trainer's, then ours


def _zoo_commands() -> list[list[str]]:
    """The rl-zoo3 command lines of docs/ecosystem.md, split."""
    lines = _snippet("bash", "rl_zoo3.train").strip().splitlines()
    return [shlex.split(line) for line in lines if line.startswith("python ")]


def _run_command(argv: list[str], monkeypatch) -> None:
    """``python -m MODULE ARGS`` or ``python -c CODE ARGS``, in this process (no second
    start of torch)."""
    flag, target, *args = argv[1:]
    monkeypatch.setattr(sys, "argv", [target if flag == "-m" else "-c", *args])
    if flag == "-m":
        runpy.run_module(target, run_name="__main__", alter_sys=True)
    else:
        exec(compile(target, "<python -c>", "exec"), {"__name__": "__main__"})


def test_rl_zoo3_trains_enjoys_and_records_a_real_time_video(tmp_path, monkeypatch):
    """The three command lines of docs/ecosystem.md (shortened: fewer steps), in order."""
    for name in ("rl_zoo3", "requests", "moviepy"):
        pytest.importorskip(name)
    monkeypatch.chdir(tmp_path)  # `-f logs` below it
    short = {"rl_zoo3.train": ["-n", "128", "--eval-freq", "-1", "--hyperparams", "n_envs:2",
                               "n_steps:64", "n_epochs:1", "batch_size:64"],
             "rl_zoo3.enjoy": ["-n", "20"], "record_video": ["-n", "20"]}
    commands = _zoo_commands()
    assert [next(k for k in short if k in " ".join(c)) for c in commands] == list(short)
    for argv, extra in zip(commands, short.values(), strict=True):
        argv = [str(ROOT / a) if a.startswith("docs/") else a for a in argv]
        _run_command(argv + extra, monkeypatch)
    run = tmp_path / "logs" / "ppo" / "AFO-HalfCar-v0_1"
    assert (run / "AFO-HalfCar-v0.zip").is_file()
    videos = list((run / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    from moviepy.video.io.ffmpeg_reader import ffmpeg_parse_infos

    assert ffmpeg_parse_infos(str(videos[0]))["video_fps"] == 200  # one frame per 5 ms


@pytest.mark.parametrize("clone", [copy.deepcopy, lambda env: pickle.loads(pickle.dumps(env))],
                         ids=["deepcopy", "pickle"])
def test_a_running_env_copies_and_its_copy_steps_alike(clone):
    """Mid-episode, a copy (single env through gym.make, and the vector env) goes on exactly
    as the original, and stepping one leaves the other alone."""
    env = gym.make(HC, road="iso8608", noise_std=1e-3)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.full(2, 0.3, np.float32))
    twin = clone(env)
    first = twin.step(np.full(2, 0.7, np.float32))[0]
    for k in range(5):
        a = np.full(2, 0.1 * k, np.float32)
        obs = env.step(a)[0]
        if k == 0:
            assert not np.array_equal(obs, first)  # the twin's step did not move env
            twin = clone(env)  # (again from here)
            continue
        np.testing.assert_array_equal(obs, twin.step(a)[0])
    venv = gym.make_vec(MSD, num_envs=3, noise_std=1e-3)
    venv.reset(seed=1)
    venv.step(np.zeros((3, 1), np.float32))
    vtwin = clone(venv)
    a = np.full((3, 1), 0.2, np.float32)
    np.testing.assert_array_equal(venv.step(a)[0], vtwin.step(a)[0])
