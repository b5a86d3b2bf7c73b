"""The Gymnasium side shared by the single envs: spaces, reset/step, rendering.

:class:`AFOEnv` is generic: a subclass names its settings dataclass and its :class:`Task`
(and documents them); the native vector env (:mod:`afo_gym.envs.vector`) takes the same
class.

Conventions every env follows (tested in ``tests/test_conventions.py``): an unknown keyword
raises :class:`~afo_gym._checks.UnexpectedKeywordError` (a TypeError in Python's words and a
ValueError); ``metadata["render_fps"]`` is 1/``control_period`` (a video plays in real
time); ``reset`` returns the same ``info`` keys as ``step`` (:meth:`EpisodeBatch.evaluate
<afo_gym.envs.batch.EpisodeBatch.evaluate>`: the state after the reset, the reward terms 0);
every ``info`` value is a numpy value (arrays, ``np.float64``, ``np.int64``, ``np.bool_``).
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from afo_gym._checks import check_int
from afo_gym.envs.batch import (
    EpisodeBatch,
    Task,
    TaskAccess,
    check_batch_size,
    settings_from_kwargs,
)
from afo_gym.envs.rendering import HumanViewer
from afo_gym.sim import Simulator


class AFOEnv(TaskAccess, gym.Env):
    """A single env: an :class:`EpisodeBatch` of one element (subclasses name the task)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}
    settings_cls: type
    task_cls: type[Task]

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        self.settings = settings_from_kwargs(self.settings_cls, kwargs, type(self).__name__)
        self.task = self.task_cls(self.settings)
        self._horizon = self.settings.horizon or self.task.default_horizon
        check_batch_size(self.task, 1, self._horizon)
        self.metadata = {**type(self).metadata,
                         "render_fps": render_fps(self.settings.control_period)}
        high = self.task.obs_high.astype(np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        n_u = self.task.plant.n_inputs
        self.action_space = spaces.Box(-1.0, 1.0, (n_u,), dtype=np.float32)
        self._action_shape = self.action_space.shape
        self._batch: EpisodeBatch | None = None
        self._viewer: HumanViewer | None = None

    @property
    def simulator(self) -> Simulator:
        """The core simulator (a batch of one) behind this env, after ``reset``."""
        if self._batch is None:
            raise RuntimeError("call reset() first")
        return self._batch.sim

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new episode; ``info`` has the keys of a step's (the reward terms 0)."""
        if seed is not None:
            seed = check_int("seed", seed, 0)
        check_options(options, ())
        batch = self._batch
        if batch is None:
            batch = EpisodeBatch(self.task, 1, self._horizon)
        super().reset(seed=seed)
        self._batch = batch
        batch.rngs[0], batch.seeds[0] = self.np_random, self.np_random_seed
        batch.reset()
        obs, table = batch.evaluate()
        if self.render_mode == "human":
            self.render()
        return obs[0], batch.info(table, 0)

    def step(self, action: np.ndarray):
        """One control period; a rejected action (wrong shape, not real, not finite) raises
        ``ValueError`` and changes nothing.  After termination, without a reset, the episode
        keeps ``terminated`` True and is charged no further penalty."""
        batch = self._batch
        if batch is None:
            raise RuntimeError("call reset() before step()")
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):  # a ragged list
            raise ValueError(f"action must be an array of real numbers, got {action!r}") from None
        if a.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape}, got {a.shape}")
        obs, reward, terminated, table = batch.step(a.reshape(1, -1))
        if batch.steps[0] == batch.horizon + 1:
            warnings.warn(f"{type(self).__name__}: this episode has run past the {batch.horizon} "
                          f"control steps it was planned for (its exogenous input holds its "
                          f"last value, a termination is charged no steps left); gym.make does "
                          f"not tell an env its max_episode_steps: give horizon=N with "
                          f"max_episode_steps=N", stacklevel=2)
        info = batch.info(table, 0)
        if self.render_mode == "human":
            self.render()
        return obs[0], float(reward[0]), bool(terminated[0]), False, info

    def render(self):
        if self.render_mode is None or self._batch is None:
            return None
        frame = self.task.render_frame(self._batch.sim, 0)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = HumanViewer(fps=self.metadata["render_fps"],
                                       title=type(self).__name__)
        self._viewer.show(frame)
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def render_fps(control_period: float) -> float | int:
    """Frames per second of a video that plays in real time: 1/``control_period`` (an int
    where it is whole)."""
    fps = 1.0 / control_period
    return int(round(fps)) if abs(fps - round(fps)) < 1e-9 * fps else fps


def check_options(options: Any, valid: tuple[str, ...] | None = None) -> dict:
    """``options`` of ``reset`` as a dict (None: empty) with keys among ``valid`` (None: any
    keys, for an env that passes them on); else ValueError."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict or None, got {options!r}")
    bad = [] if valid is None else sorted(map(repr, set(options) - set(valid)))
    if bad:
        raise ValueError(f"options: unknown key(s) {', '.join(bad)}; valid: {list(valid)}")
    return options
