"""The native vector env: N episodes in one :class:`EpisodeBatch` (one compiled call per step).

One generic class serves every task: ``AFOVectorEnv(HalfCarEnv, num_envs=N, **kwargs)``
takes a single env class and its keyword arguments;
``gym.make_vec("AFO-HalfCar-v0", num_envs=N, vectorization_mode="vector_entry_point")``
builds it (:func:`afo_gym.envs.registration.register_env`).  Element i seeded with
``seed + i`` equals a single env seeded with ``seed + i`` (same actions → bit-identical
trajectories).  Autoreset follows
Gymnasium: ``NEXT_STEP`` by default (the step after an episode ends resets that
element, ignores its action and returns reward 0), ``SAME_STEP`` on request
(the final observation and info go into ``info["final_obs"]``/``info["final_info"]``;
the SB3 adapter uses this mode).  Episodes are truncated after ``max_episode_steps``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from afo_gym.envs.base import AFOEnv
from afo_gym.envs.batch import EpisodeBatch, TaskAccess, settings_from_kwargs


class AFOVectorEnv(TaskAccess, VectorEnv):
    """A Gymnasium VectorEnv of ``num_envs`` episodes of the single env class ``env_cls``
    (same keyword arguments), integrated by one batched core."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, env_cls: type[AFOEnv], num_envs: int = 1,
                 max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, **kwargs: Any) -> None:
        if not (isinstance(env_cls, type) and issubclass(env_cls, AFOEnv)):
            raise ValueError(f"env_cls must be an AFOEnv subclass, got {env_cls!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (not isinstance(max_episode_steps, (int, np.integer))
                                              or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be an integer >= 1, got "
                             f"{max_episode_steps!r}")
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode DISABLED is not supported; use NEXT_STEP or "
                             "SAME_STEP")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env_cls = env_cls
        self.metadata = {**self.metadata, "render_fps": env_cls.metadata["render_fps"],
                         "autoreset_mode": mode}
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        self.settings = settings_from_kwargs(env_cls.settings_cls, kwargs)
        self.task = env_cls.task_cls(self.settings)
        self.max_episode_steps = max_episode_steps
        self._batch = EpisodeBatch(self.task, self.num_envs, max_episode_steps)
        high = self.task.obs_high.astype(np.float32)
        self.single_observation_space = spaces.Box(-high, high, dtype=np.float32)
        n_u = self.task.plant.n_inputs
        self.single_action_space = spaces.Box(-1.0, 1.0, (n_u,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._needs_reset = np.zeros(self.num_envs, bool)
        self._mask_keys = [f"_{name}" for name in self._batch.info_names]  # info's masks

    @property
    def simulator(self):
        return self._batch.sim

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or {self.num_envs} seeds, got {seed!r}")
            for i, s in enumerate(seeds):
                self._batch.seed(i, s)
            self._np_random, self._np_random_seed = self._batch.rngs[0], seeds[0]
        mask = None if options is None else options.get("reset_mask")
        obs = self._batch.reset(mask)
        self._needs_reset[:] = False if mask is None else self._needs_reset & ~np.asarray(mask)
        return obs, {}

    def step(self, actions: np.ndarray):
        mode = self.metadata["autoreset_mode"]
        batch = self._batch
        starting = self._needs_reset.copy()
        if starting.any():  # NEXT_STEP: these elements reset now instead of stepping
            batch.reset(starting)
        obs, reward, terminated, table = batch.step(np.asarray(actions, dtype=np.float64),
                                                    active=~starting)
        info = batch.info(table)
        truncated = np.zeros(self.num_envs, bool)
        if self.max_episode_steps is not None:
            truncated = (batch.steps >= self.max_episode_steps) & ~terminated
        reward = np.where(starting, 0.0, reward)
        terminated &= ~starting
        truncated &= ~starting
        done = terminated | truncated
        valid = ~starting
        info.update(dict.fromkeys(self._mask_keys, valid))
        if mode == AutoresetMode.SAME_STEP and done.any():
            info["final_obs"] = np.where(done[:, None], obs, 0.0).astype(np.float32)
            info["_final_obs"] = done
            info["final_info"] = {k: v for k, v in info.items() if not k.startswith("final")}
            info["_final_info"] = done
            obs = batch.reset(done)
        else:
            self._needs_reset = done
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """A frame of the first element (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        return self.task.render_frame(self._batch.sim, 0)
