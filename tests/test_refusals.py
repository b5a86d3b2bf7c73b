"""Extreme but finite settings and odd call arguments: refused by name before anything runs,
never a NaN, an inf or a crash deep inside numpy (the cases an outside probe found).

Each test states the value that used to slip through and what it did then.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym.envs.sb3 import SB3VecEnv
from afo_gym.fuzzy import Gaussian, TriangularPartition
from afo_gym.plants import mass_spring_damper
from afo_gym.plants.base import PlantSpec
from afo_gym.wrappers import AdaptiveFuzzyObserver, FiniteDifference

HC, MSD = "AFO-HalfCar-v0", "AFO-MassSpringDamper-v0"
RANGES = [(-0.1, 0.1)] * 8


def car(**kw):
    """MountainCarContinuous-v0 behind the observer: p measured, v estimated."""
    return AdaptiveFuzzyObserver(gym.make("MountainCarContinuous-v0"),
                                 **{"measure": [0], "state": [0, 1], "control_period": 1.0,
                                    **kw})


def test_membership_slopes_that_overflow_are_refused():
    """Centers 1e-310 apart gave slopes of 1e310 = inf, and θ's norm NaN at every step."""
    with pytest.raises(ValueError, match="too close together or too far apart"):
        TriangularPartition((0.0, 1e-310))
    with pytest.raises(ValueError, match="too close together or too far apart"):
        TriangularPartition((-1e308, 1e308))  # the gap itself overflows
    assert TriangularPartition((0.0, 1e-300)).centers == (0.0, 1e-300)  # narrow but finite
    with pytest.raises(ValueError, match="width must be > 0 with a finite reciprocal"):
        Gaussian(0.0, 1e-310)


def test_too_narrow_ranges_and_universes_are_refused_by_their_name():
    narrow = [(1.0, 1.0 + 2.2e-16), *RANGES[1:]]  # three triangles cannot be told apart
    with pytest.raises(ValueError, match=r"^ranges\[0\] = \(1\.0, 1\.0000000000000002\): "):
        gym.make(HC, ranges=narrow)
    with pytest.raises(ValueError, match=r"^ranges\[0\] = .*too close together"):
        gym.make(HC, ranges=[(0.0, 1e-310), *RANGES[1:]])
    with pytest.raises(ValueError, match=r"^universes of x_hat\[0\]: .*too close together"):
        car(universes=[(0.0, 1e-310), None, None])


@pytest.mark.parametrize("period", [5e-324, 1e-300, 1e-7])
def test_control_periods_below_a_microsecond_are_refused(period):
    """A subnormal period crashed with OverflowError in the default horizon (10 s / period);
    1e-300 gave a ValueError quoting a 300-digit step count."""
    for make in (lambda: gym.make(MSD, control_period=period),
                 lambda: gym.make(HC, control_period=period),
                 lambda: gym.make_vec(MSD, num_envs=2, control_period=period),
                 lambda: car(control_period=period)):
        with pytest.raises(ValueError, match=r"^control_period must be >= 1e-06, got "):
            make()
    gym.make(MSD, control_period=1e-3)  # a millisecond: fine


def test_finite_differences_refuse_periods_whose_powers_overflow():
    """y / period^lag gave NaN and inf estimates for period = 1e-200; at the shortest period
    allowed, a chain of order 60 still overflows 1 / period^59."""

    class Chain(gym.Env):
        observation_space = spaces.Box(-np.inf, np.inf, (60,))
        action_space = spaces.Box(-1.0, 1.0, (1,))

    with pytest.raises(ValueError, match=r"^control_period must be >= 1e-06"):
        FiniteDifference(Chain(), measure=[0], state=list(range(3)), orders=3,
                         control_period=1e-200)
    with pytest.raises(ValueError, match=r"too short for derivatives of order 59"):
        FiniteDifference(Chain(), measure=[0], state=list(range(60)), orders=60,
                         control_period=1e-6)
    fd = FiniteDifference(Chain(), measure=[0], state=list(range(50)), orders=50,
                          control_period=1e-6)  # 1e-6^-49 = 1e294: finite
    assert fd.control_period == 1e-6


def test_a_zero_dimensional_array_is_a_number_refused_as_one():
    """np.array(1.2) as a mass scale crashed with 'iteration over a 0-d array'."""
    with pytest.raises(ValueError, match=r"^sprung_mass_scale must be a number, got array"):
        gym.make(HC, sprung_mass_scale=np.array(1.2))
    with pytest.raises(ValueError, match=r"^mass_scale must be a number, got array"):
        gym.make(MSD, mass_scale=np.array(1.0))
    env = gym.make(HC, sprung_mass_scale=np.array([1.0, 1.2]))  # a (lo, hi) array: a range
    assert env.unwrapped.settings.sprung_mass_scale.tolist() == [1.0, 1.2]


def test_the_vector_wrapper_refuses_options_that_are_not_a_dict():
    """A string crashed with AttributeError ('str' object has no attribute 'get')."""
    venv = gym.make_vec("AFO-Pendulum-v0", num_envs=2)
    with pytest.raises(ValueError, match="^options must be a dict or None, got 'x'"):
        venv.reset(options="x")
    obs, _ = venv.reset(seed=0, options={})
    assert obs.shape == (2, 3) and np.isfinite(obs).all()


def test_measurement_functions_must_give_at_least_one_real_column():
    """Zero columns crashed with 'min() arg is an empty sequence'; complex columns lost their
    imaginary part with a ComplexWarning."""
    with pytest.raises(ValueError, match=r"measure must return an array of shape \(1, p\) with "
                                         r"p >= 1, got \(1, 0\)"):
        AdaptiveFuzzyObserver(gym.make("MountainCarContinuous-v0"), control_period=1.0,
                              measure=lambda obs: obs[:, :0])
    with pytest.raises(ValueError, match="measure's result must be real numbers, got dtype "
                                         "complex128"):
        AdaptiveFuzzyObserver(gym.make("MountainCarContinuous-v0"), control_period=1.0,
                              measure=lambda obs: obs[:, :1] + 1j)


def test_set_attr_refuses_what_the_env_was_built_for_and_changes_nothing():
    """num_envs = 5 was taken, and the next reset reseeded two elements, then crashed with an
    IndexError."""
    venv = gym.make_vec(MSD, num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    for name, value in (("num_envs", 5), ("num_envs", 0),
                        ("single_action_space", spaces.Box(-2.0, 2.0, (1,)))):
        with pytest.raises(ValueError, match=f"^{name} is fixed when the env is made"):
            venv.set_attr(name, value)
    venv.set_attr("num_envs", 2)  # unchanged: fine
    assert venv.num_envs == 2 and venv.reset(seed=0)[0].shape == (2, 2)
    sb3 = SB3VecEnv(MSD, num_envs=2)
    with pytest.raises(ValueError, match="^num_envs is fixed when the env is made"):
        sb3.set_attr("num_envs", 3)
    assert sb3.reset().shape == (2, 2)


def test_a_plug_in_s_design_and_parameters_of_the_wrong_type_are_refused_by_name():
    """None from a plug-in's default_observer crashed with "'NoneType' object has no attribute
    'variant'" inside the batch; strings from its parameters' to_array with "could not convert
    string to float"."""
    m = mass_spring_damper
    spec = PlantSpec("msd_no_design", m.SPEC.orders, 1, m.rhs, m.unknown_f,
                     m.MassSpringDamperParams, default_observer=lambda **kw: None)
    with pytest.raises(ValueError, match="^plant 'msd_no_design': default_observer must "
                                         "return an ObserverConfig, got None"):
        gym.make("AFO-Plant-v0", plant=spec)

    class Words:  # a parameter class whose vector is not numbers
        def to_array(self) -> np.ndarray:
            return np.array(["m", "c"])

    with pytest.raises(ValueError, match=r"^Words\.to_array\(\) must be real numbers, got "
                                         r"dtype <U1"):
        PlantSpec("msd_words", m.SPEC.orders, 1, m.rhs, m.unknown_f, Words).params_array()


def test_the_tasks_clip_out_of_range_actions_as_the_native_envs_do():
    """1e200 reached MountainCarContinuous-v0, whose reward charges the raw action, and
    overflowed inside Gymnasium (OverflowError: math range error); its task clips it now.
    Pendulum-v1 clips the torque itself: 7.5 steps as 1.0 does."""
    rewards = []
    for a in (1e200, 1.0):
        env = gym.make("AFO-MountainCarContinuous-v0")
        env.reset(seed=0)
        obs, reward, *_ = env.step(np.array([a]))
        rewards.append(reward)
        assert env.action_space == spaces.Box(-1.0, 1.0, (1,), np.float32)  # not widened
    assert rewards[0] == rewards[1] == pytest.approx(-0.1)
    pend = [gym.make("AFO-Pendulum-v0") for _ in range(2)]
    steps = [(p.reset(seed=1), p.step(np.array([a], np.float32)))[1]
             for p, a in zip(pend, (7.5, 1.0), strict=True)]
    np.testing.assert_array_equal(steps[0][0], steps[1][0])
    assert steps[0][1] == steps[1][1]


def test_observer_arrays_and_bounds_are_refused_by_name():
    """theta0 = "abc" said only "could not convert string to float"; divergence_bound = 1e308
    overflowed the float32 view to ±inf bounds."""
    with pytest.raises(ValueError, match="^theta0 must be real numbers, got dtype <U3"):
        car(theta0="abc")
    with pytest.raises(ValueError, match="^theta0 must be real numbers, got dtype complex128"):
        car(theta0=np.zeros((1, 27)) + 1j)
    with pytest.raises(ValueError, match=r"^divergence_bound must be <= 1e\+38, got 1e\+308"):
        car(divergence_bound=1e308)
    env = car(divergence_bound=1e38)
    assert np.isfinite(env.observation_space.high).all()
