"""Stable-Baselines3 helpers: vectorised training envs and saved policies as controllers.

A training run (``afo-gym train``) writes ``model.zip``, ``vecnormalize.pkl``
(observation statistics) and ``settings.json`` into one folder;
:func:`load_policy` turns that folder back into a controller with ``predict``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from afo_gym.envs.sb3 import SB3VecEnv

ALGOS: dict[str, type[BaseAlgorithm]] = {"PPO": PPO, "SAC": SAC, "TD3": TD3}
MODEL_FILE, NORMALIZE_FILE, SETTINGS_FILE = "model.zip", "vecnormalize.pkl", "settings.json"


def make_vec_env(env_id: str, n_envs: int, seed: int, env_kwargs: dict[str, Any] | None = None,
                 normalize: bool = True, training: bool = True) -> VecNormalize | VecMonitor:
    """The native vector env through the SB3 adapter, with episode statistics and
    (optionally) observation/reward normalisation."""
    venv = VecMonitor(SB3VecEnv(env_id, num_envs=n_envs, seed=seed, **(env_kwargs or {})))
    if not normalize:
        return venv
    return VecNormalize(venv, training=training, norm_obs=True, norm_reward=training)


@dataclass
class SB3Policy:
    """A trained SB3 model as a controller (observation normalisation applied)."""

    model: BaseAlgorithm
    settings: dict[str, Any]
    obs_mean: np.ndarray | None = None
    obs_var: np.ndarray | None = None
    clip_obs: float = 10.0
    epsilon: float = 1e-8

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_mean is None:
            return obs
        z = (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        action, state = self.model.predict(self.normalize(np.asarray(obs, np.float32)), state,
                                           episode_start, deterministic)
        return action, state


def load_policy(model_dir: str | Path, device: str = "cpu") -> SB3Policy:
    """Load ``model.zip`` (+ ``vecnormalize.pkl``, ``settings.json``) written by afo-gym train."""
    model_dir = Path(model_dir)
    settings_path = model_dir / SETTINGS_FILE
    if not (model_dir / MODEL_FILE).exists() or not settings_path.exists():
        raise ValueError(f"{model_dir} holds no {MODEL_FILE} and {SETTINGS_FILE}")
    settings = json.loads(settings_path.read_text())
    algo = settings.get("algo")
    if algo not in ALGOS:
        raise ValueError(f"settings.json names an unknown algo {algo!r}")
    model = ALGOS[algo].load(model_dir / MODEL_FILE, device=device)
    policy = SB3Policy(model, settings)
    norm_path = model_dir / NORMALIZE_FILE
    if norm_path.exists():
        import pickle

        with norm_path.open("rb") as f:
            stats = pickle.load(f)
        policy.obs_mean, policy.obs_var = stats.obs_rms.mean, stats.obs_rms.var
        policy.clip_obs, policy.epsilon = stats.clip_obs, stats.epsilon
    return policy
