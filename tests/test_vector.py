"""The native vector envs and the SB3 adapter against single envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import afo_gym  # noqa: F401
from afo_gym import sim as sim_module
from afo_gym.envs.batch import Episode
from afo_gym.envs.sb3 import SB3VecEnv

IDS = ("AFO-HalfCar-v0", "AFO-MassSpringDamper-v0")
KW = {"AFO-HalfCar-v0": dict(road="iso8608", noise_std=1e-3, init_state_std=1.0),
      "AFO-MassSpringDamper-v0": dict(noise_std=1e-3, init_state_std=1.0)}


def actions_for(env_id: str, n: int, steps: int) -> np.ndarray:
    dim = 2 if env_id == "AFO-HalfCar-v0" else 1
    return np.random.default_rng(42).uniform(-1.2, 1.2, (steps, n, dim))


@pytest.mark.parametrize("env_id", IDS)
def test_vector_equals_single_envs_across_autoreset(env_id):
    n, steps, horizon = 3, 25, 10
    acts = actions_for(env_id, n, steps)
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point",
                        max_episode_steps=horizon, **KW[env_id])
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, _ = venv.reset(seed=7)
    vec_obs, vec_rew, vec_done = [obs], [], []
    for a in acts:
        obs, r, term, trunc, _ = venv.step(a)
        vec_obs.append(obs)
        vec_rew.append(r)
        vec_done.append(term | trunc)
    vec_obs, vec_rew = np.array(vec_obs), np.array(vec_rew)

    for i in range(n):
        env = gym.make(env_id, max_episode_steps=horizon, **KW[env_id])
        obs, _ = env.reset(seed=7 + i)
        single_obs, single_rew, pending_reset = [obs], [], False
        for a in acts[:, i]:
            if pending_reset:  # NEXT_STEP: the vector env resets here and ignores the action
                obs, _ = env.reset()
                single_obs.append(obs)
                single_rew.append(0.0)
                pending_reset = False
                continue
            obs, r, term, trunc, _ = env.step(a)
            single_obs.append(obs)
            single_rew.append(r)
            pending_reset = term or trunc
        np.testing.assert_array_equal(vec_obs[:, i], np.array(single_obs))
        np.testing.assert_array_equal(vec_rew[:, i], np.array(single_rew))
    assert np.array(vec_done).sum() == 2 * n  # two truncations per element in 25 steps


def test_same_step_autoreset_reports_final_obs():
    venv = gym.make_vec("AFO-HalfCar-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        max_episode_steps=5, autoreset_mode=AutoresetMode.SAME_STEP)
    venv.reset(seed=0)
    for _ in range(4):
        venv.step(np.zeros((2, 2)))
    obs, _, term, trunc, info = venv.step(np.full((2, 2), 0.5))
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all()
    # final_obs is the observation of the finished episode's last step: what a single env
    # seeded alike gives after the same five actions.
    for i in range(2):
        env = gym.make("AFO-HalfCar-v0", max_episode_steps=5)
        env.reset(seed=i)
        for _ in range(4):
            env.step(np.zeros(2))
        last = env.step(np.full(2, 0.5))[0]
        np.testing.assert_array_equal(info["final_obs"][i], last)
        assert np.abs(last).max() > 0
    np.testing.assert_array_equal(obs, np.zeros((2, 8), np.float32))  # fresh episodes


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_autoreset_steps_give_what_gymnasiums_sync_vector_env_gives(mode):
    """obs, rewards, flags and every info entry with its mask, final_info included, against
    SyncVectorEnv over single envs, through two autoresets (SAME_STEP's final_info holds the
    finished step's values, not the new episode's; NEXT_STEP's reset step carries the reset's
    info, masks set)."""
    env_id, n, horizon = "AFO-MassSpringDamper-v0", 2, 3
    native = gym.make_vec(env_id, num_envs=n, max_episode_steps=horizon, autoreset_mode=mode,
                          **KW[env_id])
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", max_episode_steps=horizon,
                        vector_kwargs={"autoreset_mode": mode}, **KW[env_id])
    assert native.get_attr("observation_space") == sync.get_attr("observation_space")
    assert native.get_attr("action_space") == sync.get_attr("action_space")
    native.reset(seed=3)
    sync.reset(seed=3)
    assert native.get_attr("np_random_seed") == sync.get_attr("np_random_seed") == (3, 4)
    finals = 0
    for a in actions_for(env_id, n, 2 * horizon + 2).astype(np.float32):
        got, want = native.step(a), sync.step(a)
        for g, w in zip(got[:4], want[:4], strict=True):
            np.testing.assert_array_equal(g, w)
        info, ref = got[4], want[4]
        for key in ("TimeLimit.truncated", "_TimeLimit.truncated"):  # added by rl_zoo3's patch
            ref.pop(key, None)  # of Gymnasium's TimeLimit, once imported (not Gymnasium's)
            ref.get("final_info", {}).pop(key, None)
        assert set(info) == set(ref)
        for key in ref.keys() - {"final_info", "final_obs"}:
            np.testing.assert_array_equal(np.asarray(info[key]), np.asarray(ref[key]), key)
        if "final_obs" in ref:  # Sync's is an object array of the finished elements' obs
            np.testing.assert_array_equal(info["final_obs"], np.stack(ref["final_obs"]))
        if "final_info" in ref:
            finals += 1
            assert ref["final_info"]["reward_total"].min() < 0  # a real step's reward
            for key, value in ref["final_info"].items():
                np.testing.assert_array_equal(info["final_info"][key], value, key)
    assert finals == (2 if mode == AutoresetMode.SAME_STEP else 0)


def test_a_single_env_told_its_horizon_charges_a_termination_as_the_vector_env():
    """gym.make does not tell an env its TimeLimit: with horizon=N a single env plans for N
    steps as the vector env of max_episode_steps=N does (the penalty: the steps left of N)."""
    kw = dict(plant="mass_spring_damper", x0=[0.5, 0.0], max_state=[0.45, 10.0],
              termination_penalty=1.0)
    venv = gym.make_vec("AFO-Plant-v0", num_envs=1, max_episode_steps=50, **kw)
    venv.reset(seed=0)
    _, want, term, _, info = venv.step(np.zeros((1, 1)))
    assert term[0] and info["reward_termination"][0] == -49.0  # 50 − 1 steps left
    env = gym.make("AFO-Plant-v0", max_episode_steps=50, horizon=50, **kw)
    env.reset(seed=0)
    _, got, term, _, info = env.step(np.zeros(1))
    assert term and got == want[0] and info["reward_termination"] == -49.0
    untold = gym.make("AFO-Plant-v0", max_episode_steps=50, **kw)
    untold.reset(seed=0)
    assert untold.step(np.zeros(1))[4]["reward_termination"] == -999.0  # of its default 1000


def test_set_attr_checks_the_settings_as_the_constructor_does():
    venv = gym.make_vec("AFO-MassSpringDamper-v0", num_envs=2, max_episode_steps=5)
    venv.set_attr("autoreset_mode", "same_step")
    assert venv.autoreset_mode == venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    with pytest.raises(ValueError, match="autoreset_mode must be one of"):
        venv.set_attr("autoreset_mode", "bogus")
    with pytest.raises(ValueError, match="render_mode must be"):
        venv.set_attr("render_mode", "ascii")
    venv.set_attr("max_episode_steps", 5)  # unchanged: fine
    with pytest.raises(ValueError, match="max_episode_steps is fixed"):
        venv.set_attr("max_episode_steps", 0)
    sb3 = SB3VecEnv("AFO-MassSpringDamper-v0", num_envs=2)
    with pytest.raises(ValueError, match="SAME_STEP"):
        sb3.set_attr("autoreset_mode", AutoresetMode.NEXT_STEP)
    with pytest.raises(ValueError, match="max_episode_steps is fixed"):
        sb3.set_attr("max_episode_steps", 3)


def test_threaded_core_equals_serial(monkeypatch):
    n = 40
    kw = dict(num_envs=n, vectorization_mode="vector_entry_point", **KW["AFO-HalfCar-v0"])
    acts = actions_for("AFO-HalfCar-v0", n, 20)

    def run():
        venv = gym.make_vec("AFO-HalfCar-v0", **kw)
        venv.reset(seed=1)
        return np.array([venv.step(a)[0] for a in acts])

    threaded = run()
    monkeypatch.setattr(sim_module, "PARALLEL_MIN_BATCH", 10 ** 9)
    np.testing.assert_array_equal(threaded, run())


def test_an_episode_start_keeps_the_bound_step_unless_the_road_table_grows(monkeypatch):
    """The compiled step's arguments are bound once; an episode start keeps them (the road
    is written into the same table) and binds again only when a longer road grew the
    table, after which the step reads the new road: the element then equals one that
    started on that road in a fresh env."""
    kw = dict(num_envs=2, vectorization_mode="vector_entry_point")
    acts = actions_for("AFO-HalfCar-v0", 2, 3)
    venv = gym.make_vec("AFO-HalfCar-v0", **kw)
    venv.reset(seed=0)
    venv.step(acts[0])
    batch = venv.unwrapped._batch
    bound = batch._bundle
    venv.reset(seed=5, options={"reset_mask": np.array([True, False])})
    assert batch._bundle is bound

    task_cls = type(batch.task)
    draw = task_cls.sample_episode

    def raised_and_longer(self, rng, horizon):  # 2 cm higher everywhere, twice as long
        e = draw(self, rng, horizon)
        return Episode(e.x0, e.x_hat0, np.full((2 * e.road.shape[0], 2), 0.02), e.plant_params)

    monkeypatch.setattr(task_cls, "sample_episode", raised_and_longer)
    table = batch.sim.road
    venv.reset(seed=5, options={"reset_mask": np.array([True, False])})
    assert batch.sim.road is not table and batch.sim.road.shape[1] == 2 * table.shape[1]
    grown = np.array([venv.step(a)[0][0] for a in acts])
    fresh = gym.make_vec("AFO-HalfCar-v0", **kw)
    fresh.reset(seed=5)
    np.testing.assert_array_equal(grown, np.array([fresh.step(a)[0][0] for a in acts]))
    monkeypatch.setattr(task_cls, "sample_episode", draw)
    venv.reset(seed=5, options={"reset_mask": np.array([True, False])})
    bumped = np.array([venv.step(a)[0][0] for a in acts])
    assert not np.array_equal(grown, bumped)  # the road counts: not vacuous


def test_vector_bad_arguments():
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("AFO-HalfCar-v0", num_envs=0, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="bogus"):
        gym.make_vec("AFO-HalfCar-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     bogus=1)
    venv = gym.make_vec("AFO-HalfCar-v0", num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.array([[0.0, np.nan], [0.0, 0.0]]))


def test_sb3_adapter_matches_vector_env_and_marks_time_limits():
    n, horizon = 2, 6
    kw = dict(max_episode_steps=horizon, **KW["AFO-HalfCar-v0"])
    acts = actions_for("AFO-HalfCar-v0", n, 8)
    sb3 = SB3VecEnv("AFO-HalfCar-v0", num_envs=n, seed=3, **kw)
    obs = sb3.reset()
    singles = [gym.make("AFO-HalfCar-v0", **kw) for _ in range(n)]
    single_obs = np.array([e.reset(seed=3 + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(obs, single_obs)
    for step, a in enumerate(acts):
        obs, rew, dones, infos = sb3.step(a)
        for i, env in enumerate(singles):
            o, r, term, trunc, _ = env.step(a[i])
            assert rew[i] == pytest.approx(r)
            if term or trunc:
                assert dones[i]
                np.testing.assert_array_equal(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] == (trunc and not term)
                o, _ = env.reset()
            np.testing.assert_array_equal(obs[i], o)
        assert dones.all() == (step + 1 == horizon)
    assert sb3.observation_space.shape == (8,) and sb3.num_envs == n
