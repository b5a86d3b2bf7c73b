"""Property-based tests (hypothesis) of every env front end: the single envs, the native vector
env and the SB3 adapter, over actions, keyword arguments, reset seeds and options, and the
order of calls.

The properties: a call either succeeds with finite, in-space results, or raises a clear
error (``ValueError``; ``RuntimeError`` for stepping before ``reset``; an unknown keyword's
``UnexpectedKeywordError``) that names what was wrong, and a refused call changes nothing.
Bounded examples and ``deadline=None``; the envs are few and reused (every configuration
here shares its compiled kernels with ``tests/test_conventions.py``), so the whole file
runs in seconds once compiled.  ``derandomize=True`` makes CI runs repeatable.
"""

from __future__ import annotations

import warnings
from functools import cache
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym._checks import UnexpectedKeywordError
from afo_gym.envs.half_car import HalfCarEnv
from afo_gym.envs.mass_spring_damper import MassSpringDamperEnv
from afo_gym.envs.plant import PlantEnv
from afo_gym.envs.sb3 import SB3VecEnv

FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FEW = settings(FUZZ, max_examples=20)

HC, MSD = "AFO-HalfCar-v0", "AFO-MassSpringDamper-v0"
SINGLE = {"half_car": (HalfCarEnv, {}), "msd": (MassSpringDamperEnv, {}),
          "plant": (PlantEnv, {"plant": "mass_spring_damper"})}


@cache
def single(name: str):
    cls, kw = SINGLE[name]
    return cls(**kw)


@cache
def vector(env_id: str, n: int, mode: str, horizon: int):
    return gym.make_vec(env_id, num_envs=n, autoreset_mode=mode, max_episode_steps=horizon)


@cache
def sb3_adapter(env_id: str, n: int, horizon: int) -> SB3VecEnv:
    return SB3VecEnv(env_id, num_envs=n, max_episode_steps=horizon)


def _finite_info(info: dict) -> bool:
    return all(np.all(np.isfinite(v)) for k, v in info.items()
               if not k.startswith("_") and isinstance(v, (np.ndarray, np.generic, float))
               and np.asarray(v).dtype.kind == "f")


def _snapshot(batch) -> tuple:
    sim = batch.sim
    return (sim.x.copy(), sim.x_hat.copy(), sim.aux.copy(), sim.status.copy(),
            batch.steps.copy(), batch.ended.copy(),
            tuple(repr(r.bit_generator.state) for r in batch.rngs))


def _same(a: tuple, b: tuple) -> bool:
    return all(np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
               for x, y in zip(a, b, strict=True))


# -- strategies ------------------------------------------------------------------------------

FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, 1.0, -1.0, 1e308, -1e308, 5e-324, 1.5, -2.0]))


def actions(shape: tuple[int, ...]) -> st.SearchStrategy:
    """Anything a caller might pass as an action of ``shape``: mostly numbers of that shape
    (finite, huge, NaN, ±inf, out of range), and wrong shapes, dtypes and types."""
    good = hnp.arrays(np.float64, shape, elements=st.floats(-3, 3))
    real = st.one_of(hnp.arrays(np.float64, shape, elements=FLOATS),
                     hnp.arrays(np.float32, shape, elements=st.floats(-1e6, 1e6, width=32)),
                     hnp.arrays(np.int64, shape, elements=st.integers(-5, 5)))
    wrong_shape = hnp.arrays(np.float64, hnp.array_shapes(min_dims=0, max_dims=3, max_side=3),
                             elements=st.floats(-1, 1))
    wrong_type = st.one_of(
        hnp.arrays(np.complex128, shape, elements=st.complex_numbers(max_magnitude=2)),
        hnp.arrays(np.bool_, shape), hnp.arrays("U3", shape, elements=st.sampled_from(
            ["0.5", "a", "nan"])), st.none(), st.text(max_size=3),
        st.lists(st.one_of(st.floats(-1, 1), st.text(max_size=2)), min_size=1, max_size=3),
        st.just({"a": 1}))
    return st.one_of(good, good.map(lambda a: a.tolist()), real, wrong_shape, wrong_type)


def _acceptable(action: Any, shape: tuple[int, ...]) -> bool:
    """Whether an action must be accepted: real numbers (not bool) of the shape, finite."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.asarray(action)
    except Exception:  # noqa: BLE001
        return False
    return a.dtype.kind in "fiu" and a.shape == shape and bool(np.isfinite(a).all())


# -- actions -----------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["half_car", "msd"])
@FUZZ
@given(data=st.data())
def test_single_env_step_accepts_exactly_the_valid_actions(name, data):
    env = single(name)
    env.reset(seed=data.draw(st.integers(0, 3)))
    for _ in range(data.draw(st.integers(0, 3))):
        env.step(np.zeros(env.action_space.shape))
    action = data.draw(actions(env.action_space.shape))
    before = _snapshot(env._batch)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning, no overflow on the way
        if not _acceptable(action, env.action_space.shape):
            with pytest.raises(ValueError, match="action"):
                env.step(action)
            assert _same(before, _snapshot(env._batch))  # refused: nothing changed
            return
        obs, reward, terminated, truncated, info = env.step(action)
    assert env.observation_space.contains(obs) and np.isfinite(reward) and _finite_info(info)
    assert not truncated and isinstance(terminated, bool)
    clipped = np.clip(np.asarray(action, dtype=float), -1, 1)
    np.testing.assert_allclose(info["force"], clipped * env.max_force)
    assert info["n_clipped"] == np.sum(np.abs(np.asarray(action, dtype=float)) > 1)


@FUZZ
@given(data=st.data())
def test_vector_env_step_accepts_exactly_the_valid_actions(data):
    venv = vector(HC, 3, "NextStep", 4)
    venv.reset(seed=data.draw(st.integers(0, 3)))
    for _ in range(data.draw(st.integers(0, 5))):  # an autoreset may be pending
        venv.step(np.zeros((3, 2)))
    action = data.draw(actions((3, 2)))
    batch = venv.unwrapped._batch
    before, pending = _snapshot(batch), venv.unwrapped._needs_reset.copy()
    if not _acceptable(action, (3, 2)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(ValueError, match="action"):
                venv.step(action)
        assert _same(before, _snapshot(batch))
        np.testing.assert_array_equal(pending, venv.unwrapped._needs_reset)
        return
    obs, reward, terminated, truncated, info = venv.step(action)
    assert venv.observation_space.contains(obs) and np.isfinite(reward).all()
    assert _finite_info(info)
    np.testing.assert_array_equal(reward[pending], 0.0)  # the autoreset step
    assert not (terminated | truncated)[pending].any()


@FUZZ
@given(data=st.data())
def test_sb3_adapter_step_accepts_exactly_the_valid_actions(data):
    """SB3's ``step_async``/``step_wait``: a refused action raises ``ValueError`` in
    ``step_wait`` and changes nothing, the episode statistics included."""
    sb3 = sb3_adapter(MSD, 2, 3)
    sb3.seed(data.draw(st.integers(0, 3)))
    sb3.reset()
    for _ in range(data.draw(st.integers(0, 4))):
        sb3.step(np.zeros((2, 1)))
    action = data.draw(actions((2, 1)))
    batch = sb3.venv._batch
    before, stats = _snapshot(batch), (sb3._returns.copy(), sb3._lengths.copy())
    sb3.step_async(action)
    if not _acceptable(action, (2, 1)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(ValueError, match="action"):
                sb3.step_wait()
        assert _same(before, _snapshot(batch)) and _same(stats, (sb3._returns, sb3._lengths))
        return
    obs, reward, dones, infos = sb3.step_wait()
    assert obs.shape == (2, 2) and np.isfinite(obs).all() and np.isfinite(reward).all()
    assert reward.dtype == np.float32 and len(infos) == 2
    for i in np.flatnonzero(dones):
        assert infos[i]["episode"]["l"] == stats[1][i] + 1


# -- keyword arguments -------------------------------------------------------------------------

VALUES = st.one_of(FLOATS, st.integers(-10, 10 ** 6), st.booleans(), st.none(),
                   st.sampled_from(["estimate", "true", "measurement", "rk4", "imex", "euler",
                                    "T1.5", "T2.6", "pure-sqrt", "bump", "iso8608", "flat",
                                    "C", "ABC", "", "sine", "square", "zero", "x"]),
                   st.tuples(st.floats(0.05, 3), st.floats(0.05, 3)),
                   st.lists(st.floats(-1, 1), max_size=3), st.just([[0.1, 0.2]] * 8))


def _names(cls: type) -> list[str]:
    from dataclasses import fields

    return [f.name for f in fields(cls.settings_cls)]


@pytest.mark.parametrize("name", ["half_car", "msd", "plant"])
@FUZZ
@given(data=st.data())
def test_keyword_arguments_build_a_working_env_or_are_refused_by_name(name, data):
    cls, base = SINGLE[name]
    names = [n for n in _names(cls) if n not in base] + ["frameskip", "bogus"]
    kwargs = data.draw(st.dictionaries(st.sampled_from(names), VALUES, min_size=1,
                                       max_size=3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy warnings on the way to an error
        try:
            env = cls(**base, **kwargs)
        except UnexpectedKeywordError as err:
            assert isinstance(err, TypeError) and "unexpected keyword argument" in str(err)
            assert {"frameskip", "bogus"} & set(kwargs)
            return
        except ValueError as err:
            assert any(k in str(err) for k in (*kwargs, "MAX_", "control_period", "dt")), err
            return
    for seed in range(2):
        obs, info = env.reset(seed=seed)
        assert env.observation_space.contains(obs) and _finite_info(info)
        for _ in range(3):
            obs, reward, terminated, _, info = env.step(np.ones(env.action_space.shape))
            assert env.observation_space.contains(obs) and np.isfinite(reward)
            assert _finite_info(info), info


VECTOR_VALUES = st.one_of(st.integers(-2, 6), st.none(), st.booleans(), st.floats(-1, 5),
                         st.sampled_from(["NextStep", "SAME_STEP", "Disabled", "disabled",
                                          "rgb_array", "human", "x", "T1.1"]))
VECTOR_NAMES = ["num_envs", "max_episode_steps", "autoreset_mode", "render_mode", "copy",
                "noise_std", "kappa", "frameskip"]


@pytest.mark.parametrize("front", ["vector", "sb3"])
@FUZZ
@given(data=st.data())
def test_vector_and_sb3_keyword_arguments_build_a_working_env_or_are_refused_by_name(front,
                                                                                   data):
    """The vector env's own keywords (``num_envs``, ``max_episode_steps``, ``autoreset_mode``,
    ``render_mode``, ``copy``) and the env's, through ``gym.make_vec`` and the SB3 adapter
    (which also takes ``seed``)."""
    names = VECTOR_NAMES + (["seed"] if front == "sb3" else [])
    kwargs = data.draw(st.dictionaries(st.sampled_from(names), VECTOR_VALUES, min_size=1,
                                       max_size=3))
    kwargs.setdefault("num_envs", 2)
    if front == "sb3":
        kwargs.pop("autoreset_mode", None)  # the adapter's own: SAME_STEP
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            env = (SB3VecEnv(MSD, **kwargs) if front == "sb3" else
                   gym.make_vec(MSD, vectorization_mode="vector_entry_point", **kwargs))
        except UnexpectedKeywordError as err:
            assert "frameskip" in kwargs and "unexpected keyword argument 'frameskip'" in str(err)
            return
        except ValueError as err:
            assert any(k in str(err) for k in kwargs), err
            return
    n = env.num_envs
    if front == "sb3" and kwargs["num_envs"] is None:  # the adapter's default for an env id
        kwargs["num_envs"] = 1
    assert n == kwargs["num_envs"] >= 1
    obs = env.reset() if front == "sb3" else env.reset(seed=0)[0]
    assert np.isfinite(obs).all() and obs.shape == (n, 2)
    for _ in range(3):
        out = env.step(np.ones((n, 1)))
        assert np.isfinite(out[0]).all() and np.isfinite(out[1]).all()
    env.close()


# -- reset seeds and options -------------------------------------------------------------------

SEEDS = st.one_of(st.none(), st.integers(-3, 2 ** 70), st.integers(0, 5).map(np.int64),
                  st.floats(-1, 10), st.text(max_size=2), st.booleans(),
                  st.lists(st.one_of(st.none(), st.integers(-1, 5)), max_size=4))
OPTIONS = st.one_of(st.none(), st.just({}), st.just([]), st.just("x"),
                    st.dictionaries(st.sampled_from(["reset_mask", "bogus"]), st.one_of(
                        hnp.arrays(np.bool_, st.integers(0, 4)),
                        hnp.arrays(np.int64, 3, elements=st.integers(0, 1)),
                        st.lists(st.booleans(), max_size=4), st.none()), max_size=2))


def _seed_ok(seed: Any, n: int | None) -> bool:
    def one(s):
        return s is None or (isinstance(s, (int, np.integer))
                             and not isinstance(s, (bool, np.bool_)) and s >= 0)

    if n is None or seed is None or (one(seed) and not isinstance(seed, list)):
        return one(seed)
    return isinstance(seed, list) and len(seed) == n and all(one(s) for s in seed)


@FUZZ
@given(seed=SEEDS, options=OPTIONS)
def test_single_reset_takes_valid_seeds_and_refuses_the_rest_unchanged(seed, options):
    env = single("msd")
    env.reset(seed=0)
    env.step(np.zeros(1))
    before = _snapshot(env._batch)
    ok = _seed_ok(seed, None) and options in (None, {})
    if not ok:
        with pytest.raises(ValueError, match="seed|options"):
            env.reset(seed=seed, options=options)
        assert _same(before, _snapshot(env._batch))
        return
    obs, info = env.reset(seed=seed, options=options)
    assert env.observation_space.contains(obs) and info["t"] == 0.0


@FUZZ
@given(seed=SEEDS, options=OPTIONS)
def test_vector_reset_takes_valid_seeds_and_masks_and_refuses_the_rest_unchanged(seed,
                                                                                 options):
    venv = vector(MSD, 3, "SameStep", 6)
    venv.reset(seed=0)
    venv.step(np.zeros((3, 1)))
    batch = venv.unwrapped._batch
    before = _snapshot(batch)
    mask = options.get("reset_mask") if isinstance(options, dict) else None
    mask_ok = mask is None or (isinstance(mask, np.ndarray) and mask.dtype == bool
                               and mask.shape == (3,))
    ok = _seed_ok(seed, 3) and (options is None or (isinstance(options, dict)
                                                    and set(options) <= {"reset_mask"}
                                                    and mask_ok))
    if not ok:
        with pytest.raises(ValueError, match="seed|options|reset_mask"):
            venv.reset(seed=seed, options=options)
        assert _same(before, _snapshot(batch))
        return
    t_before = batch.sim.t.copy()
    obs, info = venv.reset(seed=seed, options=options)
    assert venv.observation_space.contains(obs) and _finite_info(info)
    reset = np.ones(3, bool) if mask is None else mask
    np.testing.assert_array_equal(batch.sim.t, np.where(reset, 0.0, t_before))
    np.testing.assert_array_equal(info["_t"], reset)


# -- the order of calls ------------------------------------------------------------------------

OPS = st.lists(st.one_of(st.tuples(st.just("reset"), st.integers(0, 3)),
                         st.tuples(st.just("step"), st.sampled_from(["zero", "one", "big",
                                                                     "nan"])),
                         st.tuples(st.just("mask"), st.lists(st.booleans(), min_size=2,
                                                             max_size=2))),
               min_size=1, max_size=12)
ACTION = {"zero": 0.0, "one": 1.0, "big": 7.0, "nan": np.nan}


@FEW
@given(ops=OPS)
def test_single_env_in_any_order_of_calls(ops):
    """``gym.make``'s env: steps before the first reset are refused; time advances one control
    period per accepted step and restarts at a reset (a seed repeats its episode); truncated
    at 3 steps; a refused action changes nothing."""
    env = gym.make(MSD, max_episode_steps=3)
    period = env.unwrapped.settings.control_period
    started, length, first = False, 0, {}
    for op, arg in ops:
        if op in ("reset", "mask"):
            seed = arg if op == "reset" else None
            obs, info = env.reset(seed=seed)
            assert info["t"] == 0.0 and env.observation_space.contains(obs)
            if seed is not None:  # the same seed, the same start
                np.testing.assert_array_equal(first.setdefault(seed, info["state"]),
                                              info["state"])
            started, length = True, 0
            continue
        if not started:
            with pytest.raises((RuntimeError, gym.error.ResetNeeded), match="reset"):
                env.step(np.zeros(1))
            continue
        if arg == "nan":
            before = _snapshot(env.unwrapped._batch)
            with pytest.raises(ValueError, match="finite"):
                env.step(np.full(1, np.nan))
            assert _same(before, _snapshot(env.unwrapped._batch))
            continue
        obs, reward, terminated, truncated, info = env.step(np.full(1, ACTION[arg]))
        length += 1
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        assert _finite_info(info) and info["t"] == pytest.approx(length * period)
        assert truncated == (length >= 3) and not terminated


@FUZZ
@given(seed=SEEDS)
def test_sb3_adapter_seed_takes_valid_seeds_and_refuses_the_rest(seed):
    """``VecEnv.seed``: an int >= 0 (or None) seeds the next reset, element i with seed + i,
    like the vector env; anything else raises ``ValueError`` naming the seed."""
    sb3 = sb3_adapter(MSD, 2, 3)
    ok = seed is None or (isinstance(seed, (int, np.integer))
                          and not isinstance(seed, (bool, np.bool_)) and seed >= 0)
    if not ok:
        with pytest.raises(ValueError, match="seed"):
            sb3.seed(seed)
        return
    seeds = sb3.seed(seed)  # None: a drawn seed, as SB3's VecEnv.seed
    first = seeds[0] if seed is None else int(seed)
    assert isinstance(first, int) and seeds == [first + i for i in range(2)]
    sb3.reset()
    reference = vector(MSD, 2, "SameStep", 3)  # the drawn starts x(0) (x̂(0) is fixed)
    reference.reset(seed=first)
    np.testing.assert_array_equal(sb3.venv.simulator.x, reference.unwrapped.simulator.x)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])
@FEW
@given(ops=OPS)
def test_vector_env_in_any_order_of_calls(mode, ops):
    """Steps before the first reset are refused; an episode ends after at most 3 steps;
    autoreset follows the mode; every result is finite and in its space."""
    venv = gym.make_vec(MSD, num_envs=2, autoreset_mode=mode, max_episode_steps=3)
    started, length, pending = False, np.zeros(2, int), np.zeros(2, bool)
    for op, arg in ops:
        if op == "reset":
            venv.reset(seed=arg)
            started, length, pending = True, np.zeros(2, int), np.zeros(2, bool)
        elif op == "mask":
            mask = np.array(arg)
            venv.reset(options={"reset_mask": mask})
            length[mask], pending[mask] = 0, False
            started = started or mask.all()
        elif not started:
            with pytest.raises(RuntimeError, match="reset"):
                venv.step(np.zeros((2, 1)))
        elif arg == "nan":
            with pytest.raises(ValueError, match="finite"):
                venv.step(np.full((2, 1), np.nan))
        else:
            obs, reward, terminated, truncated, info = venv.step(np.full((2, 1), ACTION[arg]))
            assert venv.observation_space.contains(obs) and np.isfinite(reward).all()
            assert _finite_info(info)
            done = terminated | truncated
            np.testing.assert_array_equal(reward[pending], 0.0)
            length = np.where(pending, 0, length + 1)
            if mode == "Disabled":
                assert (truncated == (length >= 3)).all() or terminated.any()
            else:
                assert not (length > 3).any()
                np.testing.assert_array_equal(done & ~terminated, length == 3)
            if mode == "SameStep":
                if done.any():
                    np.testing.assert_array_equal(info["_final_obs"], done)
                    np.testing.assert_array_equal(info["t"][done], 0.0)
                length[done] = 0
                pending = np.zeros(2, bool)
            elif mode == "NextStep":
                pending = done


@FEW
@given(ops=OPS)
def test_sb3_adapter_in_any_order_of_calls(ops):
    """SB3's view: refused before reset; episodes of 3 steps reported with their return and
    length; a refused action changes nothing."""
    sb3 = SB3VecEnv(MSD, num_envs=2, max_episode_steps=3)
    started, length, total = False, np.zeros(2, int), np.zeros(2)
    for op, arg in ops:
        if op in ("reset", "mask"):
            sb3.seed(arg if op == "reset" else 0)
            obs = sb3.reset()
            assert sb3.observation_space.contains(obs[0])
            started, length, total = True, np.zeros(2, int), np.zeros(2)
            continue
        sb3.step_async(np.full((2, 1), ACTION[arg]))
        if not started:
            with pytest.raises(RuntimeError, match="reset"):
                sb3.step_wait()
            continue
        if arg == "nan":
            with pytest.raises(ValueError, match="finite"):
                sb3.step_wait()
            continue
        obs, reward, dones, infos = sb3.step_wait()
        length += 1
        total += reward
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        np.testing.assert_array_equal(dones, length == 3)
        for i in np.flatnonzero(dones):
            assert infos[i]["episode"]["l"] == 3 and "terminal_observation" in infos[i]
            assert infos[i]["episode"]["r"] == pytest.approx(total[i], rel=1e-4, abs=1e-4)
            length[i], total[i] = 0, 0.0
