"""The SB3 adapter against SB3's own ``DummyVecEnv`` over single envs with the same seeds."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym.envs.sb3 import DEFAULT_INFO_KEYS, ElementMethod, SB3VecEnv

MSD = "AFO-MassSpringDamper-v0"
KW = dict(noise_std=1e-3, init_state_std=1.0)
#: Keys whose values change every step (the done-step comparisons see the final step's).
KEYS = ("t", "reward_total", "state", "theta_norm", "observer_diverged")


def pair(n: int = 2, horizon: int = 4, keys: tuple[str, ...] = KEYS
         ) -> tuple[SB3VecEnv, DummyVecEnv]:
    """The adapter and a DummyVecEnv of Monitor-wrapped single envs, same settings."""
    sb3 = SB3VecEnv(MSD, num_envs=n, max_episode_steps=horizon, info_keys=keys, **KW)
    dummy = DummyVecEnv([lambda: Monitor(gym.make(MSD, max_episode_steps=horizon, **KW))
                         for _ in range(n)])
    return sb3, dummy


def actions(n: int, steps: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-1.0, 1.0, (steps, n, 1))


def assert_same(a: object, b: object) -> None:
    """Equal values (arrays element-wise, dicts key by key, ``episode["t"]`` aside)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (sorted(a), sorted(b))
        for k in a:
            if not (k == "t" and "r" in a):  # the episode's wall time
                assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    else:
        np.testing.assert_array_equal(a, b)


def select(info: dict, keys: tuple[str, ...]) -> dict:
    return {k: info[k] for k in keys}


# -- 1. get_attr / has_attr ----------------------------------------------------------------

def test_get_attr_and_has_attr_return_attributes_without_calling_them():
    sb3, dummy = pair()
    ref = SB3VecEnv(MSD, num_envs=2, max_episode_steps=4, info_keys=KEYS, **KW)
    for env in (sb3, ref, dummy):
        env.seed(5)
        env.reset()
        env.step(np.zeros((2, 1)))
    assert sb3.has_attr("reset") and dummy.has_attr("reset") and not sb3.has_attr("no_such")
    methods = sb3.get_attr("reset")
    assert len(methods) == 2 and all(isinstance(m, ElementMethod) for m in methods)
    assert len(sb3.get_attr("render", indices=[1])) == 1
    for a in actions(2, 4):  # the episodes went on: has_attr/get_attr reset nothing
        assert_same(sb3.step(a), ref.step(a))
    assert sb3.get_attr("observation_space") == dummy.get_attr("observation_space")
    assert sb3.get_attr("action_space", indices=1) == dummy.get_attr("action_space", 1)
    assert sb3.get_attr("render_mode") == dummy.get_attr("render_mode") == [None, None]
    rngs = sb3.get_attr("np_random")
    assert len(rngs) == 2 and rngs[0] is not rngs[1]
    assert sb3.get_attr("np_random_seed") == dummy.get_attr("np_random_seed") == [5, 6]
    assert sb3.get_attr("np_random_seed", indices=[1]) == [6]
    with pytest.raises(AttributeError):
        sb3.get_attr("no_such")
    with pytest.raises(IndexError, match="indices"):
        sb3.get_attr("render_mode", indices=[2])


def test_a_method_from_get_attr_acts_on_its_element_only():
    sb3, dummy = pair()
    for env in (sb3, dummy):
        env.seed(1)
        env.reset()
        env.step(np.zeros((2, 1)))
    assert_same(sb3.get_attr("reset")[1](seed=9), dummy.get_attr("reset")[1](seed=9))
    for a in actions(2, 5):
        assert_same(sb3.step(a)[:3], dummy.step(a)[:3])


# -- 2. env_method / set_attr with indices -------------------------------------------------

@pytest.mark.parametrize("indices", [[1], 0, [0, 1], None])
def test_env_method_reset_resets_the_targeted_elements_and_their_statistics(indices):
    """Same results as DummyVecEnv (one (obs, info) per target; the episode lengths and
    returns in ``infos[i]["episode"]`` restart), before the done step and across it."""
    sb3, dummy = pair(n=2, horizon=5)
    for env in (sb3, dummy):
        env.seed(3)
        env.reset()
    acts = actions(2, 12)
    for step, a in enumerate(acts):
        if step == 2:
            got = sb3.env_method("reset", indices=indices, seed=11)
            want = dummy.env_method("reset", indices=indices, seed=11)
            assert len(got) == len(want) == len(list(dummy._get_indices(indices)))
            assert_same(got, want)
        obs, rew, dones, infos = sb3.step(a)
        obs_d, rew_d, dones_d, infos_d = dummy.step(a)
        np.testing.assert_array_equal(obs, obs_d)
        np.testing.assert_array_equal(rew, rew_d)
        np.testing.assert_array_equal(dones, dones_d)
        for got_i, want_i in zip(infos, infos_d, strict=True):
            assert got_i.get("episode", {}).get("l") == want_i.get("episode", {}).get("l")
            if "episode" in want_i:
                assert got_i["episode"]["r"] == pytest.approx(want_i["episode"]["r"])


def test_env_method_reset_before_the_first_reset_counts_as_a_reset():
    sb3, _ = pair()
    sb3.env_method("reset", indices=[0])
    with pytest.raises(RuntimeError, match="reset"):
        sb3.step(np.zeros((2, 1)))
    sb3.env_method("reset", indices=[1])
    sb3.step(np.zeros((2, 1)))


def test_element_wise_calls_without_a_meaning_for_a_batch_raise():
    sb3, _ = pair()
    sb3.reset()
    with pytest.raises(NotImplementedError, match="every element"):
        sb3.set_attr("my_flag", 1, indices=[0])
    with pytest.raises(NotImplementedError, match="every element"):
        sb3.env_method("close", indices=[1])
    with pytest.raises(NotImplementedError, match="step"):
        sb3.env_method("step", np.zeros((2, 1)), indices=[0])
    with pytest.raises(NotImplementedError, match="step"):
        sb3.get_attr("step")[0](np.zeros(1))
    with pytest.raises(ValueError, match="repeat"):
        sb3.env_method("reset", indices=[0, 0])
    with pytest.raises(ValueError, match="reset_mask"):
        sb3.env_method("reset", indices=[0], options={"reset_mask": np.ones(2, bool)})
    with pytest.raises(ValueError, match="bogus"):  # the vector env's own check
        sb3.env_method("reset", indices=[0], options={"bogus": 1})
    with pytest.raises(AttributeError):
        sb3.env_method("no_such")
    sb3.set_attr("my_flag", [1, 2])  # one value for every element, as in SB3 (a list too)
    assert sb3.get_attr("my_flag") == [[1, 2], [1, 2]]
    sb3.set_attr("my_flag", 3, indices=[1, 0])
    assert sb3.get_attr("my_flag", indices=[1]) == [3] and sb3.venv.my_flag == 3
    assert sb3.env_method("render", indices=[1]) == [None]  # no render_mode: None, as SB3's
    assert sb3.env_method("reset", indices=[]) == []


# -- 3. set_options ------------------------------------------------------------------------

def test_set_options_reach_the_next_reset_only(monkeypatch):
    sb3, dummy = pair()
    seen = []
    real = sb3.venv.reset

    def spy(*, seed=None, options=None):
        seen.append(options)
        return real(seed=seed)

    monkeypatch.setattr(sb3.venv, "reset", spy)
    sb3.set_options({"level": 2})
    sb3.reset()
    sb3.reset()
    sb3.set_options([{"level": 1}, {"level": 1}])
    sb3.reset()
    assert seen == [{"level": 2}, None, {"level": 1}]


def test_an_unknown_option_raises_at_reset_as_the_element_does():
    sb3, dummy = pair()
    for env in (sb3, dummy):
        env.set_options({"bogus": 1})
        with pytest.raises(ValueError, match="bogus"):
            env.reset()
        env.set_options(None)
        env.reset()
    with pytest.raises(NotImplementedError, match="same options"):
        sb3.set_options([{"a": 1}, {"a": 2}])
    with pytest.raises(ValueError, match="list of 2"):
        sb3.set_options([{}])
    with pytest.raises(ValueError, match="reset_mask"):
        sb3.set_options({"reset_mask": np.ones(2, bool)})


# -- 4., 5. reset_infos and seed -----------------------------------------------------------

def test_reset_infos_hold_each_elements_reset_info():
    sb3, dummy = pair(horizon=3)
    for env in (sb3, dummy):
        env.seed(4)
        env.reset()
    assert_same(sb3.reset_infos, [select(i, KEYS) for i in dummy.reset_infos])
    for a in actions(2, 7):
        sb3.step(a)
        dummy.step(a)
        assert_same(sb3.reset_infos, [select(i, KEYS) for i in dummy.reset_infos])


def test_seed_none_draws_a_seed_like_sb3():
    sb3, dummy = pair()
    np.random.seed(0)  # noqa: NPY002  (SB3 draws the seed from numpy's global generator)
    seeds = sb3.seed()
    np.random.seed(0)  # noqa: NPY002
    assert seeds == dummy.seed() and all(isinstance(s, int) for s in seeds)
    assert seeds[1] == seeds[0] + 1
    obs = sb3.reset()
    ref, _ = pair()
    ref.seed(seeds[0])
    np.testing.assert_array_equal(obs, ref.reset())
    again = SB3VecEnv(MSD, num_envs=2, max_episode_steps=4, seed=seeds[0], **KW)
    np.testing.assert_array_equal(obs, again.reset())
    with pytest.raises(ValueError, match="seed"):
        sb3.seed(-1)


# -- 6. the done step's infos --------------------------------------------------------------

def test_done_step_infos_are_the_final_steps_and_match_dummy_vec_env():
    """Needs the vector env's SAME_STEP ``final_info`` to hold the final step's values."""
    sb3, dummy = pair(horizon=3)
    for env in (sb3, dummy):
        env.seed(6)
        env.reset()
    for a in actions(2, 7):
        obs, _, dones, infos = sb3.step(a)
        obs_d, _, _, infos_d = dummy.step(a)
        np.testing.assert_array_equal(obs, obs_d)
        for got, want in zip(infos, infos_d, strict=True):
            extra = ("TimeLimit.truncated",) + (("terminal_observation", "episode")
                                                if "episode" in want else ())
            assert_same(got, select(want, KEYS + extra))
        if dones.any():
            assert all(infos[i]["t"] == pytest.approx(0.03) for i in np.flatnonzero(dones))


# -- 7. bad arguments ----------------------------------------------------------------------

@pytest.mark.parametrize("keys, match", [
    ("theta_norm", r"info_keys must be a list.*\('theta_norm',\)"),
    (None, "info_keys must be a list"),
    (3, "info_keys must be a list"),
    (["thetanorm"], r"info_keys: unknown key\(s\) 'thetanorm'; valid: .*'theta_norm'"),
    (["theta_norm", 1], r"info_keys: unknown key\(s\) 1"),
])
def test_bad_info_keys_are_refused_by_name(keys, match):
    with pytest.raises(ValueError, match=match):
        SB3VecEnv(MSD, num_envs=2, info_keys=keys)


def test_num_envs_must_agree_with_a_given_env():
    venv = gym.make_vec(MSD, num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP)
    with pytest.raises(ValueError, match="num_envs=7 differs"):
        SB3VecEnv(venv, num_envs=7)
    with pytest.raises(ValueError, match="num_envs"):
        SB3VecEnv(venv, num_envs="2")
    assert SB3VecEnv(venv).num_envs == SB3VecEnv(venv, num_envs=2).num_envs == 2
    assert SB3VecEnv(MSD).num_envs == 1 and SB3VecEnv(MSD).info_keys == DEFAULT_INFO_KEYS
