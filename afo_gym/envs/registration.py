"""Registering an env: its single class and the generic native vector env over it.

``register_env("AFO-HalfCar-v0", "afo_gym.envs.half_car:HalfCarEnv")`` makes both
``gym.make(id)`` and ``gym.make_vec(id, num_envs, vectorization_mode="vector_entry_point")``
work; the class is imported on first use.  A user's env (e.g. :class:`~afo_gym.envs.plant.
PlantEnv` on their own plant) registers the same way.
"""

from __future__ import annotations

from functools import partial
from typing import Any

from gymnasium.envs.registration import load_env_creator, register, registry

__all__ = ["register_env", "vector_env"]


def vector_env(env_cls: str | type, **kwargs: Any) -> Any:
    """The native vector env over the single env class ``env_cls`` (or its "module:Class")."""
    from afo_gym.envs.vector import AFOVectorEnv

    if isinstance(env_cls, str):
        env_cls = load_env_creator(env_cls)
    return AFOVectorEnv(env_cls, **kwargs)


def register_env(env_id: str, env_cls: str | type, max_episode_steps: int = 1000,
                 **kwargs: Any) -> None:
    """Register ``env_cls`` as ``env_id`` with the native vector env as its vector entry
    point; ``kwargs`` become the spec's default keyword arguments.  Registering an id again
    replaces it."""
    if env_id in registry:
        del registry[env_id]
    register(id=env_id, entry_point=env_cls, vector_entry_point=partial(vector_env, env_cls),
             max_episode_steps=max_episode_steps, kwargs=kwargs)
