"""The observer wrappers: a user's own env, the registered tasks, vector envs, baselines, errors."""

from __future__ import annotations

import subprocess
import sys
import warnings
from math import ceil

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import afo_gym.wrappers  # noqa: F401  (registers the tasks)
from afo_gym.envs.batch import MAX_BATCH_BYTES, MAX_SUBSTEPS
from afo_gym.wrappers import (
    AdaptiveFuzzyObserver,
    AdaptiveFuzzyObserverVector,
    Angle,
    FiniteDifference,
    UnexpectedKeywordError,
)
from afo_gym.wrappers.tasks import DESIGNS, stock_env

HAS_MUJOCO = __import__("importlib").util.find_spec("mujoco") is not None
CLASSIC = ("AFO-Pendulum-v0", "AFO-MountainCarContinuous-v0")
TASK_IDS = CLASSIC + (pytest.param("AFO-InvertedPendulum-v0", marks=pytest.mark.skipif(
    not HAS_MUJOCO, reason="needs the mujoco extra: pip install afo-gym[mujoco]")),)
# Gymnasium's checker says this of any wrapper; nothing else may be said.
WRAPPER_NOTICE = "is different from the unwrapped version"


class Cart(gym.Env):
    """A user's own env: a unit mass pushed by the action, ẍ = u, observation [x, v]."""

    dt = 0.02

    def __init__(self, v0: float = 1.0, nan_at: int | None = None) -> None:
        self.observation_space = spaces.Box(np.array([-10, -5], np.float32),
                                            np.array([10, 5], np.float32))
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.v0, self.nan_at = v0, nan_at

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.k = np.array([self.np_random.uniform(-1, 1), self.v0]), 0
        return self.x.astype(np.float32), {"mine": "reset"}

    def step(self, action):
        v = self.x[1] + float(np.clip(action[0], -1, 1)) * self.dt
        self.x, self.k = np.array([self.x[0] + v * self.dt, v]), self.k + 1
        obs = self.x.astype(np.float32)
        if self.k == self.nan_at:
            obs[0] = np.nan
        return obs, -float(self.x[0] ** 2), False, False, {"mine": self.k}


def rollout(env: gym.Env, actions: np.ndarray, seed: int = 0):
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        obs, _, terminated, truncated, info = env.step(a)
        out.append((obs, info))
        if terminated or truncated:
            break
    return out


# --- a user's own env -------------------------------------------------------------------------


def test_a_users_env_in_three_lines_converges_to_the_true_velocity():
    env = Cart(v0=1.0)
    env = AdaptiveFuzzyObserver(env, measure=[0], state=[0, 1], observation="wrapped", k=10.0)
    obs, info = env.reset(seed=0)
    assert obs[1] == 0.0 and info["estimation_error"][1] == -1.0  # v̂(0) = 0, v = 1
    for _ in range(100):
        obs, _, _, _, info = env.step(np.zeros(1, np.float32))
    assert abs(info["estimation_error"][1]) < 0.01  # 1 % of the velocity after 2 s
    assert abs(obs[1] - 1.0) < 0.01
    assert info["mine"] == 100  # the wrapped env's info is kept
    np.testing.assert_allclose(info["state"], env.unwrapped.x, atol=1e-6)


def test_the_agent_sees_estimates_only():
    env = AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1], observation="wrapped")
    for obs, info in rollout(env, np.full((5, 1), 0.5, np.float32)):
        np.testing.assert_allclose(obs, (info["state"] + info["estimation_error"])
                                   .astype(np.float32), atol=1e-6)
    assert abs(info["estimation_error"][1]) > 0.1  # not the truth (after 5 steps)


def test_default_view_is_x_hat_and_universes_come_from_the_space():
    env = AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1])
    parts = env.observer.grid.partitions
    assert [p.universe for p in parts] == [(-10.0, 10.0), (-5.0, 5.0), (-1.0, 1.0)]
    assert env.observation_space == spaces.Box(-1e6, 1e6, (2,), np.float32)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, env.get_wrapper_attr("front").bank.x_hat[0]
                                  .astype(np.float32))


def test_functions_work_like_entries():
    def position(obs):
        return obs[:, :1]

    def truth(obs, y):
        return obs[:, :2]

    acts = np.random.default_rng(0).uniform(-1, 1, (30, 1)).astype(np.float32)
    a = rollout(AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1]), acts)
    b = rollout(AdaptiveFuzzyObserver(Cart(), measure=position, state=truth,
                                      universes=[(-10, 10), (-5, 5), None]), acts)
    for (oa, ia), (ob, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_allclose(ia["estimation_error"], ib["estimation_error"], atol=1e-12)


def test_adaptation_moves_theta_and_its_ablation_freezes_it():
    acts = np.random.default_rng(1).uniform(-1, 1, (50, 1)).astype(np.float32)
    on = rollout(AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1]), acts)
    off = rollout(AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1], adaptation=False),
                  acts)
    assert on[-1][1]["theta_norm"] > 1e-3
    assert all(info["theta_norm"] == 0.0 for _, info in off)


def test_triangles_keep_two_to_the_p_active_rules():
    env = AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1], memberships=(7, 5, 9))
    assert env.observer.grid.n_rules == 315 and env.observer.grid.n_active == 2 ** 3


def test_the_step_is_a_setting_and_imex_lifts_the_stiff_limit():
    stiff = dict(measure=[0], state=[0, 1], kappa="T1.5", mu=1.0, k_o=1000.0, k=10.0)
    rk4 = AdaptiveFuzzyObserver(Cart(), **stiff).get_wrapper_attr("front").bank
    imex = AdaptiveFuzzyObserver(Cart(), method="imex", **stiff).get_wrapper_attr("front").bank
    limit = 2.0 / (2 * 10.0 * (1.0 + 1000.0))  # 2/(n k κ'(0)), κ'(0) = 1 + μ k_o
    assert rk4.dt <= limit and rk4.substeps == ceil(0.02 / limit)
    assert imex.substeps == 1 and imex.dt == 0.02  # 2/k = 0.2 s > the period
    fixed = AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1], dt=0.005) \
        .get_wrapper_attr("front")
    assert fixed.bank.substeps == 4


def test_a_diverging_observer_is_flagged_and_frozen_never_nan():
    env = AdaptiveFuzzyObserver(Cart(v0=3.0), measure=[0], state=[0, 1], k=400.0, dt=0.02,
                                divergence_bound=1e3)  # RK4 far beyond its step limit
    env.reset(seed=0)
    flags, estimates = [], []
    for _ in range(20):
        obs, _, _, _, info = env.step(np.zeros(1, np.float32))
        flags.append(info["observer_diverged"])
        estimates.append(obs)
    first = flags.index(True)
    assert all(flags[first:]) and np.isfinite(estimates).all()
    assert np.all(np.abs(estimates) <= 1e3)
    np.testing.assert_array_equal(estimates[first], estimates[-1])  # frozen
    _, info = env.reset(seed=1)
    assert not info["observer_diverged"]


# --- bad input ----------------------------------------------------------------------------------


def test_an_unknown_keyword_is_a_type_error_and_a_value_error():
    for make in (lambda: AdaptiveFuzzyObserver(Cart(), measure=[0], bogus=1),
                 lambda: gym.make("AFO-Pendulum-v0", bogus=1)):
        with pytest.raises(UnexpectedKeywordError, match="unexpected keyword argument 'bogus'"):
            make()
    assert issubclass(UnexpectedKeywordError, TypeError)
    assert issubclass(UnexpectedKeywordError, ValueError)


@pytest.mark.parametrize("kwargs, name", [
    (dict(measure=[5]), "measure"), (dict(k=0.5), "k"), (dict(kappa="T9.9"), "kappa"),
    (dict(orders=(2, 2)), "orders"), (dict(state=[0]), "state"), (dict(state=[0, 9]), "state"),
    (dict(state=[0, 0]), "state"), (dict(measure=[0, 0], orders=1, state=[0, 1]), "measure"),
    (dict(measure=[Angle(0, 1), Angle(0, 1)], orders=1, state=[0, 1]), "measure"),
    (dict(method="leapfrog"), "method"), (dict(universes=[(1, 0), None, None]), "universes"),
    (dict(universes=[None]), "universes"), (dict(memberships=1), "memberships"),
    (dict(dt=0.03), "dt"), (dict(state=None, observation="wrapped"), "observation"),
    (dict(observation="x"), "observation"), (dict(unwrap="yes"), "unwrap"),
    (dict(sigma=-1.0), "sigma"), (dict(control_period=0.0), "control_period"),
    (dict(eta_index=[7]), "eta_index"), (dict(theta0=np.ones(2)), "theta0"),
    (dict(eta_index=[0, 0]), "eta_index"), (dict(orders=0), "orders"),
    (dict(universes=5), "universes"), (dict(universes="abc"), "universes"),
    (dict(universes=[5, None, None]), "universes"),
    (dict(universes=[(0, 1, 2), None, None]), "universes"),
    (dict(universes=[(0, np.nan), None, None]), "universes"),
    (dict(memberships=(3, 0, 3)), "memberships"), (dict(memberships=10 ** 4), "memberships"),
    (dict(k=1e9), "k"), (dict(dt=1e-5), "dt"),
])
def test_bad_settings_raise_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        AdaptiveFuzzyObserver(Cart(), **{"measure": [0], "state": [0, 1], **kwargs})


def test_a_duplicated_fuzzy_input_is_refused():
    """η̂ = [x̂1, x̂1] would put the rules on a diagonal of the grid, the others never fire."""
    with pytest.raises(ValueError, match="eta_index must not repeat"):
        AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1], eta_index=[0, 0])
    env = AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1], eta_index=[2, 0])
    assert env.observer.eta_index == (2, 0)  # any order, each input once


@pytest.mark.parametrize("kwargs, name", [
    (dict(k=1e9), r"lower k"),  # the reviewer's: 10^9 steps per period of 1 s
    (dict(k=1.1, kappa="T1.4", mu=1e9, k_o=1e9), r"lower k"),  # 10^18 steps, 7.6 EiB of noise
    (dict(k=1.1, dt=1e-4), r"larger dt"),
])
def test_integration_steps_per_period_are_capped_as_in_the_envs(kwargs, name):
    mountain_car = gym.make("MountainCarContinuous-v0")
    with pytest.raises(ValueError, match=rf"MAX_SUBSTEPS = {MAX_SUBSTEPS}; use .*{name}"):
        AdaptiveFuzzyObserver(mountain_car, measure=[0], state=[0, 1], control_period=1.0,
                              **kwargs)
    at_the_cap = AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1],
                                       dt=0.02 / MAX_SUBSTEPS)
    assert at_the_cap.get_wrapper_attr("front").bank.substeps == MAX_SUBSTEPS


def test_the_fuzzy_grid_is_capped_by_the_envs_memory_limit():
    with pytest.raises(ValueError, match=r"memberships: .*MAX_BATCH_BYTES.*fewer memberships"):
        AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1], memberships=10 ** 4)
    # 8.0e7 rules: 2.4 GiB of θ for one observer, twice that (over the limit) for two.
    sizes = (400, 400, 500)
    assert 2 * 8 * 4 * (400 * 400 * 500 + 8) > MAX_BATCH_BYTES
    venv = SyncVectorEnv([Cart] * 2)
    with pytest.raises(ValueError, match=r"memberships: 2 observer.*fewer envs"):
        AdaptiveFuzzyObserverVector(venv, measure=[0], state=[0, 1], memberships=sizes)


def test_what_the_wrapper_cannot_default_is_asked_for():
    class NoClock(Cart):
        dt = None
    with pytest.raises(ValueError, match="control_period"):
        AdaptiveFuzzyObserver(NoClock(), measure=[0], state=[0, 1])
    unbounded = stock_env("AFO-Pendulum-v0")
    unbounded.observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
    with pytest.raises(ValueError, match=r"universes: no finite default.*x_hat\[1\]"):
        AdaptiveFuzzyObserver(unbounded, measure=[Angle(0, 1)], state=[Angle(0, 1), 2])
    with pytest.raises(ValueError, match="action space must be a 1-D Box"):
        AdaptiveFuzzyObserver(gym.make("CartPole-v1"), measure=[0], control_period=0.02)


# What the native envs refuse (AFOEnv.step: real numbers, the exact shape, finite).
BAD_ACTIONS = [0.5, np.float32(0.5), np.zeros((1, 1)), np.zeros(2), "0.5", True, None,
               np.array([1 + 1j]), np.array([True]), np.array(["0.5"]), [0.5, "a"],
               np.array([0.5], dtype=object), [[0.5], [0.1, 0.2]], {"a": 1},
               np.array([np.inf]), [np.nan]]


@pytest.mark.parametrize("action", BAD_ACTIONS, ids=repr)
def test_an_action_the_native_envs_refuse_is_refused_before_the_wrapped_env(action):
    env = AdaptiveFuzzyObserver(Cart(), measure=[0], state=[0, 1])
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))
    native = gym.make("AFO-MassSpringDamper-v0").unwrapped  # the same action space
    native.reset(seed=0)
    assert native.action_space.shape == env.action_space.shape
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning on the way
        with pytest.raises(ValueError, match=r"^action must"):
            env.step(action)
        with pytest.raises(ValueError, match=r"^actions? must"):
            native.step(action)
    assert env.unwrapped.k == 1  # the wrapped env never saw it
    for good in ([0.5], np.array([1], np.int64), np.float64([0.5])):  # real, shape (1,)
        env.step(good)
    assert env.unwrapped.k == 4


def test_the_vector_wrapper_checks_actions_like_the_native_vector_env():
    venv = AdaptiveFuzzyObserverVector(SyncVectorEnv([Cart] * 2), measure=[0], state=[0, 1])
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 1)))
    venv.reset(seed=0)
    for bad in (np.zeros(2), np.zeros((1, 1)), np.zeros((2, 1, 1)), 0.5,
                np.zeros((2, 1), bool), np.zeros((2, 1), complex), [["0.5"], ["0.1"]],
                np.array([[0.0], [np.nan]])):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(ValueError, match=r"^actions must"):
                venv.step(bad)
    assert [e.k for e in venv.unwrapped.envs] == [0, 0]
    venv.step([[0.5], [-0.5]])
    assert [e.k for e in venv.unwrapped.envs] == [1, 1]


def test_finite_difference_asks_for_a_box_like_the_observer():
    for make in (AdaptiveFuzzyObserver, FiniteDifference):
        with pytest.raises(ValueError, match="observation space must be a 1-D Box"):
            make(gym.make("FrozenLake-v1"), measure=[0], state=[0, 1])
    with pytest.raises(ValueError, match="orders"):
        FiniteDifference(Cart(), [0, 1], [0, 1], orders=(0, 2))


@pytest.mark.parametrize("mode", ["SAME_STEP", "SameStep", "same_step",
                                  AutoresetMode.SAME_STEP])
def test_the_tasks_take_the_autoreset_mode_as_the_native_vector_env_does(mode):
    venv = gym.make_vec("AFO-Pendulum-v0", 2, autoreset_mode=mode)
    assert isinstance(venv, AdaptiveFuzzyObserverVector) and venv._mode is AutoresetMode.SAME_STEP
    assert venv.env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    plain = SyncVectorEnv([Cart] * 2)
    plain.metadata = {**plain.metadata, "autoreset_mode": mode}  # a vector env's own string
    wrapped = AdaptiveFuzzyObserverVector(plain, measure=[0], state=[0, 1])
    assert wrapped._mode is AutoresetMode.SAME_STEP


@pytest.mark.parametrize("kwargs, name", [
    (dict(autoreset_mode="sometimes"), "autoreset_mode"), (dict(num_envs=0), "num_envs"),
    (dict(max_episode_steps=0), "max_episode_steps"),
])
def test_bad_vector_task_settings_raise_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make_vec("AFO-Pendulum-v0", **{"num_envs": 2, **kwargs})


def test_bad_actions_and_observations_raise():
    env = AdaptiveFuzzyObserver(Cart(nan_at=2), measure=[0], state=[0, 1])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan]))
    env.step(np.zeros(1))
    with pytest.raises(ValueError, match="non-finite measurement"):
        env.step(np.zeros(1))


# --- the registered tasks -----------------------------------------------------------------------


@pytest.mark.parametrize("env_id", TASK_IDS)
def test_checkers_pass(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(gym.make(env_id), skip_render_check=True)  # rendering needs pygame
        sb3_check_env(gym.make(env_id))
    assert [str(w.message) for w in caught if WRAPPER_NOTICE not in str(w.message)] == []


@pytest.mark.parametrize("env_id", TASK_IDS)
def test_a_tasks_reset_and_step_give_the_same_numpy_info_keys(env_id):
    """As every afo-gym env: torchrl's info reader builds its specs from the reset's info
    (InvertedPendulum-v5 gives ``reward_survive``, a Python int, at a step only)."""
    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    for _ in range(3):
        _, reward, _, _, step_info = env.step(np.zeros(1, np.float32))
        assert set(step_info) == set(info)
        assert [k for k, v in {**info, **step_info}.items()
                if not isinstance(v, (np.ndarray, np.generic))] == []
        if "reward_survive" in step_info:
            assert info["reward_survive"] == 0.0 and step_info["reward_survive"] == reward
            assert isinstance(step_info["reward_survive"], np.float64)


@pytest.mark.parametrize("env_id", TASK_IDS)
def test_seeded_runs_repeat_exactly(env_id):
    acts = np.random.default_rng(3).uniform(-1, 1, (40, 1)).astype(np.float32)
    a, b = (rollout(gym.make(env_id), acts, seed=11) for _ in range(2))
    for (oa, ia), (ob, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ia["estimation_error"], ib["estimation_error"])


def test_pendulum_unwraps_the_angle_and_tracks_the_truth():
    env = gym.make("AFO-Pendulum-v0")
    out = rollout(env, np.ones((200, 1), np.float32), seed=0)  # full torque: it spins
    theta = np.array([info["state"][0] for _, info in out])
    assert theta.max() - theta.min() > 4 * np.pi  # more than two turns, continuously
    assert np.abs(np.diff(theta)).max() < 0.5
    np.testing.assert_allclose(theta[-1], env.unwrapped.state[0], atol=1e-5)
    np.testing.assert_allclose(out[-1][1]["state"][1], env.unwrapped.state[1], atol=1e-5)
    obs, info = out[-1]
    est = info["state"] + info["estimation_error"]
    np.testing.assert_allclose(obs, [np.cos(est[0]), np.sin(est[0]), est[1]], atol=1e-6)
    errors = np.array([info["estimation_error"] for _, info in out[20:]])
    assert np.sqrt(np.mean(errors[:, 0] ** 2)) < 0.1  # rad
    assert np.sqrt(np.mean(errors[:, 1] ** 2)) < 1.5  # rad/s, while spinning at up to 8


def test_the_task_settings_are_gym_make_keywords():
    env = gym.make("AFO-Pendulum-v0", k=5.0, kappa="sliding-arctan", env_kwargs={"g": 9.81})
    assert env.get_wrapper_attr("observer").k == 5.0
    assert env.get_wrapper_attr("observer").kappa == "T1.5"
    assert env.unwrapped.g == 9.81
    assert DESIGNS["AFO-Pendulum-v0"]["k"] == 20.0  # the registered default is untouched


def test_the_tasks_register_without_a_prior_import():
    code = ("import gymnasium as gym; e = gym.make('afo_gym.wrappers:AFO-Pendulum-v0'); "
            "print(e.reset(seed=0)[0].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "(3,)"


@pytest.mark.skipif("afo_gym.wrappers" not in open(  # noqa: SIM115
    __import__("afo_gym").__file__).read(), reason="afo_gym/__init__.py does not import "
    "afo_gym.wrappers yet (the line is the lead's to add)")
def test_the_package_id_prefix_registers_the_tasks():
    code = "import gymnasium as gym; gym.make('afo_gym:AFO-MountainCarContinuous-v0')"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_sb3_trains_on_the_estimate():
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    seen = []

    class Spy(BaseCallback):
        def _on_step(self) -> bool:
            info = self.locals["infos"][0]
            seen.append((self.locals["new_obs"][0], info["state"] + info["estimation_error"],
                         info["estimation_error"]))
            return True
    model = SAC("MlpPolicy", gym.make("AFO-Pendulum-v0"), seed=0, device="cpu",
                learning_starts=20, batch_size=16, policy_kwargs=dict(net_arch=[8]))
    model.learn(40, callback=Spy())
    assert model.replay_buffer.size() == 40 and model._n_updates == 20
    for obs, x_hat, _ in seen:  # what SAC stored is the estimate's view, not the truth
        np.testing.assert_allclose(obs, [np.cos(x_hat[0]), np.sin(x_hat[0]), x_hat[1]],
                                   atol=1e-6)
    assert max(abs(err[1]) for _, _, err in seen) > 0.05


# --- vector envs --------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_equals_single_wrappers_across_autoresets(mode):
    n, steps, horizon = 3, 25, 10
    acts = np.random.default_rng(1).uniform(-1, 1, (steps, n, 1)).astype(np.float32)
    venv = gym.make_vec("AFO-Pendulum-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        max_episode_steps=horizon, autoreset_mode=mode)
    assert isinstance(venv, AdaptiveFuzzyObserverVector)
    obs, info = venv.reset(seed=7)
    vec, finals = [obs], []
    for a in acts:
        obs, _, _, _, info = venv.step(a)
        vec.append(obs)
        if "final_obs" in info:
            finals.append((info["final_obs"], info["final_info"]["estimation_error"]))
    assert info["_state"].all() and info["state"].shape == (n, 2)
    for i in range(n):
        env = gym.make("AFO-Pendulum-v0", max_episode_steps=horizon)
        obs, _ = env.reset(seed=7 + i)
        single, ends, pending = [obs], [], False
        for a in acts[:, i]:
            if pending and mode == AutoresetMode.NEXT_STEP:  # the vector env resets here
                obs, _ = env.reset()
                pending = False
            else:
                obs, _, term, trunc, info = env.step(a)
                pending = term or trunc
                if pending and mode == AutoresetMode.SAME_STEP:
                    ends.append((obs, info["estimation_error"]))
                    obs, _ = env.reset()
                    pending = False
            single.append(obs)
        np.testing.assert_array_equal(np.array(vec)[:, i], np.array(single))
        for (f_obs, f_err), (s_obs, s_err) in zip(finals, ends, strict=True):
            np.testing.assert_array_equal(f_obs[i], s_obs)
            np.testing.assert_array_equal(f_err[i], s_err)
    assert len(finals) == (2 if mode == AutoresetMode.SAME_STEP else 0)


def test_vector_wrapper_over_a_users_sync_vector_env_with_manual_resets():
    venv = SyncVectorEnv([Cart] * 2, autoreset_mode=AutoresetMode.DISABLED)
    venv = AdaptiveFuzzyObserverVector(venv, measure=[0], state=[0, 1], observation="wrapped")
    obs, _ = venv.reset(seed=0)
    for _ in range(5):
        obs, _, _, _, info = venv.step(np.zeros((2, 1), np.float32))
    kept = obs[1].copy()
    obs, info = venv.reset(options={"reset_mask": np.array([True, False])})
    assert obs[0, 1] == 0.0 and info["estimation_error"][0, 1] == -1.0  # element 0 restarted
    np.testing.assert_array_equal(obs[1], kept)  # element 1 untouched


# --- the finite-difference baseline -------------------------------------------------------------


def test_finite_difference_is_the_backward_difference_of_the_unwrapped_angle():
    env = FiniteDifference(stock_env("AFO-Pendulum-v0"), [Angle(0, 1)], [Angle(0, 1), 2])
    out = rollout(gym.wrappers.TimeLimit(env, 200), np.ones((150, 1), np.float32))
    angles = np.unwrap([np.arctan2(float(o[1]), float(o[0])) for o, _ in out])
    assert out[0][0][2] == 0.0  # no history at a reset
    fd = np.array([o[2] for o, _ in out[1:]])
    np.testing.assert_allclose(fd, np.diff(angles) / 0.05, atol=2e-5)
    # Pendulum-v1 integrates θ with the new θ̇ (semi-implicit Euler): the difference IS θ̇.
    assert max(abs(info["estimation_error"][1]) for _, info in out[1:]) < 2e-5


def test_finite_difference_of_higher_order_uses_the_binomial_differences():
    class Quadratic(Cart):  # x = t², observed as [x, ẋ, ẍ]
        def __init__(self):
            super().__init__()
            self.observation_space = spaces.Box(-1e3, 1e3, (3,), np.float64)

        def reset(self, *, seed=None, options=None):
            self.t = 0.0
            return np.array([0.0, 0.0, 2.0]), {}

        def step(self, action):
            self.t += self.dt
            return np.array([self.t ** 2, 2 * self.t, 2.0]), 0.0, False, False, {}
    env = FiniteDifference(Quadratic(), [0], [0, 1, 2], orders=3)
    out = rollout(env, np.zeros((5, 1)))
    t = 5 * 0.02
    assert out[-1][0][2] == pytest.approx(2.0)  # ∇²(t²)/T² = 2 exactly
    assert out[-1][0][1] == pytest.approx((t ** 2 - (t - 0.02) ** 2) / 0.02)


def test_vector_wrapper_over_a_native_vector_env_equals_single_wrappers():
    kw = dict(observe="true", init_state_std=0.5)
    design = dict(measure=[0], state=[0, 1], observation="wrapped", control_period=0.01,
                  universes=[(-2, 2), (-2, 2), None], k=5.0)
    venv = gym.make_vec("AFO-MassSpringDamper-v0", num_envs=2,
                        vectorization_mode="vector_entry_point", max_episode_steps=8, **kw)
    venv = AdaptiveFuzzyObserverVector(venv, **design)
    acts = np.random.default_rng(2).uniform(-1, 1, (12, 2, 1)).astype(np.float32)
    obs, _ = venv.reset(seed=3)
    vec = [obs]
    for a in acts:
        vec.append(venv.step(a)[0])
    for i in range(2):
        env = AdaptiveFuzzyObserver(gym.make("AFO-MassSpringDamper-v0", max_episode_steps=8,
                                             **kw), **design)
        obs, _ = env.reset(seed=3 + i)
        single, pending = [obs], False
        for a in acts[:, i]:
            if pending:  # NEXT_STEP
                obs, _ = env.reset()
                pending = False
            else:
                obs, _, term, trunc, _ = env.step(a)
                pending = term or trunc
            single.append(obs)
        np.testing.assert_array_equal(np.array(vec)[:, i], np.array(single))


# --- the wrapper's observer against eq. (10) and (40) written out by hand -----------------------


class TwoCarts(gym.Env):
    """Two unit masses, ẍ1 = u, ẍ2 = −u/2, observed as [x1, v1, x2, v2] (two chains)."""

    dt = 0.02

    def __init__(self) -> None:
        self.observation_space = spaces.Box(np.array([-10, -5, -10, -5], np.float32),
                                            np.array([10, 5, 10, 5], np.float32))
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = np.array([0.3, 0.8, -0.4, -0.5])
        return self.x.astype(np.float32), {}

    def step(self, action):
        u = float(np.clip(action[0], -1, 1))
        v1, v2 = self.x[1] + u * self.dt, self.x[3] - 0.5 * u * self.dt
        self.x = np.array([self.x[0] + v1 * self.dt, v1, self.x[2] + v2 * self.dt, v2])
        return self.x.astype(np.float32), 0.0, False, False, {}


def test_one_control_period_is_substeps_euler_steps_of_eq10_and_eq40_with_y_and_u_held():
    """The sampled-data observer (module docstring of afo_gym.wrappers.core): over a control
    period of 4 Euler steps, with y = the newest measurement [x1, x2] and u = the action
    clipped to the action space held,

        x̂˙ = A x̂ + B θᵀψ(η̂) − L κ(ẽ1),  ẽ1 = x̂1 − y,  L = [2k, k²],  κ = T1.1   (eq. 10)
        θ = (I − c₂ẽ1ψ)/(1 + c₂σ),  İ = −σc₁θ − c₁ẽ1ψ                        (eq. 40)

    with η̂ = [x̂, u]; x̂(0) = [y1, 0, y2, 0] (ẽ1(0) = 0, so I(0) = (1 + c₂σ)θ₀ = 0).  The
    u universe is wider than the action space, so an unclipped action would change ψ."""
    k, c1, c2, sigma, h = 5.0, 20.0, 2.0, 0.1, 0.005
    env = AdaptiveFuzzyObserver(TwoCarts(), measure=[0, 2], orders=(2, 2), state=[0, 1, 2, 3],
                                universes=[None, None, None, None, (-3.0, 3.0)], method="euler",
                                dt=h, kappa="T1.1", k=k, c1=c1, c2=c2, sigma=sigma)
    obs_cfg, bank = env.observer, env.get_wrapper_attr("front").bank
    assert bank.substeps == 4
    _, info = env.reset(seed=0)
    first = env.unwrapped.x.astype(np.float32).astype(np.float64)  # what the wrapper read
    y = first[[0, 2]]
    xh = np.array([y[0], 0.0, y[1], 0.0])
    np.testing.assert_array_equal(bank.x_hat[0], xh)
    np.testing.assert_array_equal(info["estimation_error"], xh - first)
    I = np.zeros((2, obs_cfg.grid.n_rules))
    L = np.array([2 * k, k**2])
    for action in (2.0, -0.7, 1.5, -4.0):
        view, _, _, _, info = env.step(np.array([action], np.float32))
        obs = env.unwrapped.x.astype(np.float32).astype(np.float64)
        y = obs[[0, 2]]
        u = np.array([np.clip(action, -1.0, 1.0)])
        for _ in range(4):
            psi = obs_cfg.grid.psi(np.concatenate([xh, u])[list(obs_cfg.eta_index)][None])[0]
            e1 = xh[[0, 2]] - y
            theta = (I - c2 * e1[:, None] * psi[None, :]) / (1 + c2 * sigma)
            fhat = theta @ psi
            dxh = np.array([xh[1], fhat[0], xh[3], fhat[1]]) - np.concatenate(
                [L * e1[0], L * e1[1]])
            dI = -sigma * c1 * theta - c1 * e1[:, None] * psi[None, :]
            xh, I = xh + h * dxh, I + h * dI
        np.testing.assert_allclose(bank.x_hat[0], xh, rtol=1e-9, atol=1e-11)  # s·J rounding
        np.testing.assert_allclose(info["estimation_error"], xh - obs, rtol=1e-9, atol=1e-11)
        np.testing.assert_array_equal(view, bank.x_hat[0].astype(np.float32))  # sees x̂
    assert np.abs(I).max() > 1e-3  # θ moved: the law's terms were exercised
    assert abs(xh[3] - first[3]) > 0.05  # and the second chain's estimate


def test_angles_are_continued_to_within_pi_of_the_last_both_ways():
    """θ_k = θ_{k−1} + ((atan2(sin, cos) − θ_{k−1} + π) mod 2π) − π: Pendulum-v1 keeps its
    angle unwrapped, so under random torques (swinging both ways) the wrapper's true state
    (from the observation's cos and sin) is the env's own angle at every step."""
    env = gym.make("AFO-Pendulum-v0")
    acts = np.random.default_rng(4).uniform(-1, 1, (120, 1)).astype(np.float32)
    out = rollout(env, acts, seed=3)
    assert len(out) == 121
    theta = np.array([info["state"][0] for _, info in out])
    assert (np.diff(theta) < 0).any() and (np.diff(theta) > 0).any()  # both directions
    env2 = gym.make("AFO-Pendulum-v0")
    env2.reset(seed=3)
    for k, a in enumerate(acts):
        env2.step(a)
        assert theta[k + 1] == pytest.approx(env2.unwrapped.state[0], abs=1e-5)


def test_an_episode_start_keeps_the_bound_step_and_equals_a_fresh_env():
    """The bank binds the simulator's arrays once; a reset replaces none of them, so the
    compiled step stays bound (Simulator.replaced_since), and the new episode is a fresh
    env's, step for step."""
    actions = np.random.default_rng(3).uniform(-2.0, 2.0, (5, 1)).astype(np.float32)
    env = gym.make("AFO-Pendulum-v0")
    env.reset(seed=0)
    env.step(actions[0])
    wrapper = env
    while not hasattr(wrapper, "front"):
        wrapper = wrapper.env
    bank = wrapper.front.bank
    bound = bank._bundle
    first, _ = env.reset(seed=1)
    assert bank._bundle is bound
    fresh = gym.make("AFO-Pendulum-v0")
    expected, _ = fresh.reset(seed=1)
    np.testing.assert_array_equal(first, expected)
    for a in actions:
        np.testing.assert_array_equal(env.step(a)[0], fresh.step(a)[0])
