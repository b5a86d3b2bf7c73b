"""Three registered tasks: stock Gymnasium envs seen through the adaptive fuzzy observer.

``AFO-Pendulum-v0`` (Pendulum-v1, the angle measured), ``AFO-MountainCarContinuous-v0``
(MountainCarContinuous-v0, the position measured) and ``AFO-InvertedPendulum-v0`` (MuJoCo's
InvertedPendulum-v5, both joint positions measured; ``pip install afo-gym[mujoco]``): each is
one :class:`~afo_gym.wrappers.AdaptiveFuzzyObserver` over the stock env with the settings
below (:data:`DESIGNS`), every one of them a keyword of ``gym.make`` (``env_kwargs`` go to
the stock env); ``gym.make_vec(id, num_envs, vectorization_mode="vector_entry_point")`` is
one :class:`~afo_gym.wrappers.AdaptiveFuzzyObserverVector` over a ``SyncVectorEnv``.

The agent sees the estimate in the stock env's own observation layout, so an agent, its
hyperparameters and the true-state baseline carry over unchanged.  Actions are normalised to
[-1, 1] (``RescaleAction``); an out-of-range action is clipped, as in the native envs (by the
stock env, or by the task: :data:`CLIPPED`).  The gains k were chosen by the RMS velocity
error under exploratory actions (docs/wrapped.md).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import register as gym_register
from gymnasium.envs.registration import registry
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import RescaleAction

from afo_gym._checks import check_int
from afo_gym.envs.vector import autoreset_mode_of
from afo_gym.wrappers.design import Angle
from afo_gym.wrappers.single import AdaptiveFuzzyObserver
from afo_gym.wrappers.vector import AdaptiveFuzzyObserverVector

__all__ = ["CLIPPED", "DESIGNS", "STEP_INFO", "STOCK", "TASKS", "ClipToSpace", "StepInfoAtReset",
           "inverted_pendulum", "mountain_car", "pendulum", "register", "stock_env", "vector"]

#: The stock env under each task.
STOCK = {"AFO-Pendulum-v0": "Pendulum-v1",
         "AFO-MountainCarContinuous-v0": "MountainCarContinuous-v0",
         "AFO-InvertedPendulum-v0": "InvertedPendulum-v5"}

#: The tasks whose stock env does not clip an out-of-range action everywhere, so the task
#: clips it (:class:`ClipToSpace`), as the native envs do: MountainCarContinuous-v0 clips the
#: force but charges the raw action (and overflows at |a| ≳ 1e154).  Pendulum-v1 clips the
#: torque, and MuJoCo the InvertedPendulum-v5 control.
CLIPPED = frozenset({"AFO-MountainCarContinuous-v0"})

#: Each task's observer settings (keywords of AdaptiveFuzzyObserver).
DESIGNS: dict[str, dict[str, Any]] = {
    "AFO-Pendulum-v0": dict(
        measure=[Angle(0, 1)], state=[Angle(0, 1), 2], observation="wrapped",
        universes=[None, (-8.0, 8.0), None], memberships=(5, 3, 3), kappa="T1.1", k=20.0),
    "AFO-MountainCarContinuous-v0": dict(
        measure=[0], state=[0, 1], observation="wrapped", control_period=1.0,
        kappa="T1.1", k=1.1),
    "AFO-InvertedPendulum-v0": dict(
        measure=[0, 1], orders=(2, 2), state=[0, 2, 1, 3], observation="wrapped",
        universes=[(-1.0, 1.0), (-3.0, 3.0), (-0.2, 0.2), (-3.0, 3.0), None],
        kappa="T1.1", k=25.0),
}


#: The ``info`` entries a stock env gives at a step only (InvertedPendulum-v5's
#: ``reward_survive``, a Python int), with their value at a reset: a task gives them at both,
#: as float64, so that its reset and step have the same numpy-valued keys as every afo-gym
#: env's (torchrl's info reader builds its specs from the reset and needs a ``dtype``).
STEP_INFO: dict[str, dict[str, float]] = {"AFO-InvertedPendulum-v0": {"reward_survive": 0.0}}


class StepInfoAtReset(gym.Wrapper):
    """``defaults`` (name → value at a reset) in the reset's ``info``, and those entries of a
    step's ``info`` as ``np.float64``."""

    def __init__(self, env: gym.Env, defaults: dict[str, float]) -> None:
        super().__init__(env)
        self.defaults = dict(defaults)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        return obs, {**{k: np.float64(v) for k, v in self.defaults.items()}, **info}

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        for k in self.defaults.keys() & info.keys():
            info[k] = np.float64(info[k])
        return obs, reward, terminated, truncated, info


class ClipToSpace(gym.ActionWrapper):
    """Actions clipped to the action space, which stays the same (Gymnasium's
    ``ClipAction`` widens it to ±inf)."""

    def action(self, action: Any) -> Any:
        return np.clip(action, self.action_space.low, self.action_space.high)


def stock_env(env_id: str, render_mode: str | None = None,
              env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """The stock env under ``env_id`` (bare: the task adds the time limit), actions
    normalised to [-1, 1] and, for the tasks of :data:`CLIPPED`, clipped to it, its
    step-only ``info`` entries given at a reset too (:data:`STEP_INFO`)."""
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs must be a dict, got {env_kwargs!r}")
    env = gym.make(STOCK[env_id], render_mode=render_mode, **(env_kwargs or {})).unwrapped
    if env_id in STEP_INFO:
        env = StepInfoAtReset(env, STEP_INFO[env_id])
    if not (np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)):
        env = RescaleAction(env, np.float32(-1.0), np.float32(1.0))
    return ClipToSpace(env) if env_id in CLIPPED else env


def _task(env_id: str, render_mode: str | None, env_kwargs: dict[str, Any] | None,
          settings: dict[str, Any]) -> AdaptiveFuzzyObserver:
    return AdaptiveFuzzyObserver(stock_env(env_id, render_mode, env_kwargs),
                                 **{**DESIGNS[env_id], **settings})


def pendulum(render_mode: str | None = None, env_kwargs: dict[str, Any] | None = None,
             **settings: Any) -> AdaptiveFuzzyObserver:
    """``AFO-Pendulum-v0``: swing-up of Pendulum-v1 from the measured angle alone.

    ## Description
    Gymnasium's Pendulum-v1 (θ̈ = 3g/(2l) sin θ + 3/(ml²) τ, semi-implicit Euler at 0.05 s)
    with one second-order chain: y = θ = atan2(sin θ, cos θ), continued across ±π, and θ̇
    estimated by the high-gain observer T1.1 (k = 20, one RK4 step per period) with a fuzzy
    model on η̂ = [θ̂, θ̂̇, u] (5 × 3 × 3 triangles, 8 active rules).

    ## Action Space
    Box(-1, 1, (1,)): the torque is 2·a N·m (an out-of-range a is clipped).

    ## Observation Space
    Box([-1, -1, -8], [1, 1, 8]): [cos θ̂, sin θ̂, θ̂̇], the stock layout filled with estimates.

    ## Rewards
    Pendulum-v1's: −(θ² + 0.1 θ̇² + 0.001 τ²) with the true state, θ normalised to [−π, π].

    ## Starting State
    Pendulum-v1's: θ, θ̇ uniform in [−π, π] × [−1, 1]; x̂ = [θ, 0], θ(0) = 0.

    ## Episode End
    Truncated after 200 steps (Pendulum-v1's limit); never terminated.

    ``info`` holds ``state`` = [θ (unwrapped), θ̇], ``estimation_error``, ``measurement``,
    ``theta_norm`` and ``observer_diverged``.
    """
    return _task("AFO-Pendulum-v0", render_mode, env_kwargs, settings)


def mountain_car(render_mode: str | None = None, env_kwargs: dict[str, Any] | None = None,
                 **settings: Any) -> AdaptiveFuzzyObserver:
    """``AFO-MountainCarContinuous-v0``: the car on the hill from its measured position.

    ## Description
    Gymnasium's MountainCarContinuous-v0 (v ← v + 0.0015 a − 0.0025 cos 3p, p ← p + v, one
    unit of time per step) with one chain: y = p, the velocity estimated by T1.1 (k = 1.1 per
    step, two RK4 steps per env step) with a fuzzy model on η̂ = [p̂, v̂, a] (3 × 3 × 3
    triangles on the stock observation bounds).

    ## Action Space
    Box(-1, 1, (1,)): the stock env's (an out-of-range a is clipped).

    ## Observation Space
    Box([-1.2, -0.07], [0.6, 0.07]): [p̂, v̂].

    ## Rewards
    The stock env's: +100 at the goal, −0.1 a² per step.

    ## Starting State
    The stock env's: p uniform in [−0.6, −0.4], v = 0; x̂ = [p, 0].

    ## Episode End
    Terminated at the goal (p ≥ 0.45); truncated after 999 steps.
    """
    return _task("AFO-MountainCarContinuous-v0", render_mode, env_kwargs, settings)


def inverted_pendulum(render_mode: str | None = None, env_kwargs: dict[str, Any] | None = None,
                      **settings: Any) -> AdaptiveFuzzyObserver:
    """``AFO-InvertedPendulum-v0``: MuJoCo's cart-pole from its measured joint positions.

    ## Description
    Gymnasium's InvertedPendulum-v5 (MuJoCo, 0.04 s per step) with two chains, cart
    [x, ẋ] and pole [θ, θ̇]: the joint positions are measured, the velocities estimated by
    T1.1 (k = 25, one RK4 step per period) with a fuzzy model on η̂ = [x̂, ẋ̂, θ̂, θ̂̇, a]
    (3⁵ = 243 triangles, 32 active).  Needs ``pip install afo-gym[mujoco]``.

    ## Action Space
    Box(-1, 1, (1,)): the cart force is 3·a (an out-of-range a is clipped).

    ## Observation Space
    Box(-1e6, 1e6, (4,)): [x̂, θ̂, ẋ̂, θ̂̇], the stock layout filled with estimates (the stock
    ±inf bounds cut to ±``divergence_bound``).

    ## Rewards
    The stock env's: +1 per step while the pole is up.

    ## Starting State
    The stock env's: qpos, qvel uniform in ±0.01; x̂ = [x, 0, θ, 0].

    ## Episode End
    Terminated when |θ| > 0.2 (true state); truncated after 1000 steps.

    ``info`` holds the stock env's ``reward_survive`` as a float, 0 at a reset
    (:data:`STEP_INFO`), besides the observer's entries.
    """
    return _task("AFO-InvertedPendulum-v0", render_mode, env_kwargs, settings)


def vector(env_id: str, num_envs: int, max_episode_steps: int | None = None,
           render_mode: str | None = None, env_kwargs: dict[str, Any] | None = None,
           autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
           **settings: Any) -> AdaptiveFuzzyObserverVector:
    """``num_envs`` stock envs of the task ``env_id`` in a ``SyncVectorEnv`` (each with the
    time limit), seen through one batched observer; ``autoreset_mode`` as the native vector
    env takes it (an :class:`AutoresetMode`, its value or its name: ``"SAME_STEP"``)."""
    num_envs = check_int("num_envs", num_envs, 1)
    mode = autoreset_mode_of(autoreset_mode)
    steps = dict((t, s) for t, _, s in TASKS)[env_id] if max_episode_steps is None else \
        check_int("max_episode_steps", max_episode_steps, 1)

    def one() -> gym.Env:
        return gym.wrappers.TimeLimit(stock_env(env_id, render_mode, env_kwargs), steps)
    venv = SyncVectorEnv([one] * num_envs, autoreset_mode=mode)
    return AdaptiveFuzzyObserverVector(venv, **{**DESIGNS[env_id], **settings})


#: Each task's id, entry point and time limit (the stock env's).
TASKS = (("AFO-Pendulum-v0", pendulum, 200),
         ("AFO-MountainCarContinuous-v0", mountain_car, 999),
         ("AFO-InvertedPendulum-v0", inverted_pendulum, 1000))


def register() -> None:
    """Register the three tasks (again: replaced)."""
    for env_id, entry, steps in TASKS:
        if env_id in registry:
            del registry[env_id]
        gym_register(id=env_id, entry_point=f"{__name__}:{entry.__name__}",
                     vector_entry_point=partial(vector, env_id), max_episode_steps=steps)


register()
