"""A Stable-Baselines3 ``VecEnv`` over the native vector envs (SB3 takes no Gymnasium VectorEnv).

SB3 resets finished episodes in the same step and keeps the last observation in
``infos[i]["terminal_observation"]``; the adapter runs the vector env with
Gymnasium's ``SAME_STEP`` autoreset, which has exactly that meaning, and marks
time-limit ends with ``infos[i]["TimeLimit.truncated"]``.  Like SB3's ``Monitor``, it
records each finished episode's return, length and wall time in ``infos[i]["episode"]``
(``{"r", "l", "t"}``), so SB3's ``ep_info_buffer`` (``rollout/ep_rew_mean``) fills without a
``VecMonitor`` (one on top overwrites the entry with the same numbers).  Stepping before
``reset`` raises ``RuntimeError``; a bad action raises ``ValueError`` and changes nothing.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from afo_gym._checks import check_int
from afo_gym.envs.vector import AFOVectorEnv

#: Per-step ``info`` entries copied into SB3's per-env info dicts by default.
DEFAULT_INFO_KEYS = ("theta_norm", "observer_diverged")


class SB3VecEnv(VecEnv):
    """SB3 view of an :class:`AFOVectorEnv` (built here from an id, or given)."""

    def __init__(self, env: str | AFOVectorEnv, num_envs: int = 1, seed: int | None = None,
                 info_keys: Iterable[str] = DEFAULT_INFO_KEYS, **env_kwargs: Any) -> None:
        if seed is not None:
            seed = check_int("seed", seed, 0)
        if isinstance(env, str):
            env = gym.make_vec(env, num_envs=num_envs, vectorization_mode="vector_entry_point",
                               autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
        elif env_kwargs:
            raise ValueError("env_kwargs are only accepted together with an env id")
        if not isinstance(env, AFOVectorEnv):
            raise ValueError(f"env must be an AFOVectorEnv or an afo_gym env id, got {env!r}")
        if env.metadata["autoreset_mode"] != AutoresetMode.SAME_STEP:
            raise ValueError("the vector env must use autoreset_mode=SAME_STEP")
        self.venv = env
        self.info_keys = tuple(info_keys)
        self._seed = seed
        self._actions: tuple[Any] | None = None  # (actions,) of step_async, pending
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self.render_mode = env.render_mode
        self.metadata = {**self.metadata, "render_fps": env.metadata["render_fps"]}
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, np.int64)
        self._t_start = time.time()
        self._started = False

    def reset(self) -> np.ndarray:
        obs, _ = self.venv.reset(seed=self._seed)
        self._seed = None
        self._started = True
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = (actions,)  # checked by the vector env in step_wait

    def step_wait(self):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self._actions is None:
            raise RuntimeError("call step_async(actions) before step_wait()")
        (actions,), self._actions = self._actions, None
        obs, reward, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        self._returns += reward
        self._lengths += 1
        infos: list[dict[str, Any]] = [
            {k: info[k][i] for k in self.info_keys if k in info} for i in range(self.num_envs)]
        if dones.any():
            elapsed = round(time.time() - self._t_start, 6)
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["episode"] = {"r": round(float(self._returns[i]), 6),
                                       "l": int(self._lengths[i]), "t": elapsed}
            self._returns[dones] = 0.0
            self._lengths[dones] = 0
        return obs, reward.astype(np.float32), dones, infos

    def seed(self, seed: int | None = None) -> Sequence[None | int]:
        self._seed = None if seed is None else check_int("seed", seed, 0)
        return [None if seed is None else self._seed + i for i in range(self.num_envs)]

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.call("render")
        return [frames[i] for i in range(self.num_envs)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        values = self.venv.get_attr(attr_name)
        return [values[i] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))
