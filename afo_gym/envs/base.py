"""The Gymnasium side shared by the single envs: spaces, reset/step, rendering.

:class:`AFOEnv` is generic: a subclass names its settings dataclass and its :class:`Task`
(and documents them); the native vector env (:mod:`afo_gym.envs.vector`) takes the same
class.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from afo_gym.envs.batch import (
    EpisodeBatch,
    Task,
    TaskAccess,
    settings_from_kwargs,
)
from afo_gym.envs.rendering import HumanViewer
from afo_gym.sim import Simulator


class AFOEnv(TaskAccess, gym.Env):
    """A single env: an :class:`EpisodeBatch` of one element (subclasses name the task)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    settings_cls: type
    task_cls: type[Task]

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        self.settings = settings_from_kwargs(self.settings_cls, kwargs)
        self.task = self.task_cls(self.settings)
        high = self.task.obs_high.astype(np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        n_u = self.task.plant.n_inputs
        self.action_space = spaces.Box(-1.0, 1.0, (n_u,), dtype=np.float32)
        self._batch: EpisodeBatch | None = None
        self._viewer: HumanViewer | None = None

    @property
    def simulator(self) -> Simulator:
        """The core simulator (a batch of one) behind this env, after ``reset``."""
        if self._batch is None:
            raise RuntimeError("call reset() first")
        return self._batch.sim

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        spec = self.spec
        horizon = spec.max_episode_steps if spec is not None else None
        if self._batch is None or (horizon and horizon != self._batch.horizon):
            self._batch = EpisodeBatch(self.task, 1, horizon)
        self._batch.rngs[0] = self.np_random
        obs = self._batch.reset()[0]
        sim = self._batch.sim
        info = {"state": sim.x[0].copy(), "measurement": self._batch.measurement[0].copy(),
                "estimation_error": sim.x_hat[0] - sim.x[0]}
        return obs, info

    def step(self, action: np.ndarray):
        if self._batch is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        obs, reward, terminated, table = self._batch.step(a.reshape(1, -1))
        info = self._batch.info(table, 0)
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
