"""The observer in front of a Gymnasium vector env: one batched simulator of ``num_envs``."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

from afo_gym.envs.base import check_options
from afo_gym.envs.batch import check_actions
from afo_gym.envs.vector import autoreset_mode_of
from afo_gym.wrappers.design import Front, settings_from_kwargs

__all__ = ["AdaptiveFuzzyObserverVector"]


def _period_of(env: VectorEnv) -> float | None:
    """The wrapped vector env's control period: its own ``dt``, or its first sub-env's."""
    period = getattr(env.unwrapped, "dt", None)
    if period is None and hasattr(env.unwrapped, "envs"):
        period = getattr(env.unwrapped.envs[0].unwrapped, "dt", None)
    return period


class AdaptiveFuzzyObserverVector(VectorWrapper):
    """:class:`~afo_gym.wrappers.AdaptiveFuzzyObserver` for a vector env (a native one, or
    ``SyncVectorEnv``/``AsyncVectorEnv``): the same keywords, element i equal to a single
    wrapper seeded like sub-env i.

    The observers of all sub-envs are one batched simulator.  The wrapped env's autoreset
    mode is followed: ``NEXT_STEP`` — an element's observer restarts at the observation of
    the step that resets it (its action unused, as the env ignores it); ``SAME_STEP`` — the
    ending step is integrated with ``info["final_obs"]`` (replaced by the estimate's view,
    ``info["final_info"]`` gets the observer's entries), then the observer restarts at the
    returned observation; ``DISABLED`` — restarts come with ``reset(options={"reset_mask":
    ...})``; the mode is read from ``env.metadata["autoreset_mode"]`` (an
    :class:`AutoresetMode`, its value or its name).  ``info`` entries are arrays with the
    usual ``_name`` masks.  ``actions`` are checked like the native vector env's: real
    numbers of shape (num_envs, m) exactly, finite; else ValueError before the wrapped env
    steps.
    """

    def __init__(self, env: VectorEnv, measure: Any, **settings: Any) -> None:
        super().__init__(env)
        self.settings = settings_from_kwargs(type(self).__name__, {"measure": measure,
                                                                    **settings})
        self.front = Front(self.settings, env.single_observation_space,
                           env.single_action_space, env.num_envs, _period_of(env))
        self.single_observation_space = self.front.observation_space
        self.observation_space = batch_space(self.single_observation_space, env.num_envs)
        self._mode = autoreset_mode_of(env.metadata.get("autoreset_mode",
                                                        AutoresetMode.NEXT_STEP))
        self._action_shape = (env.num_envs,) + env.single_action_space.shape
        self._ending = np.zeros(env.num_envs, bool)  # NEXT_STEP: these reset at the next step
        self._started = False

    @property
    def observer(self):
        """The :class:`~afo_gym.observer.ObserverConfig` in use."""
        return self.front.config

    def _info(self, info: dict, table: np.ndarray) -> dict:
        ours = self.front.info(table)
        valid = np.ones(self.num_envs, bool)
        for name, value in ours.items():
            info[name] = value
            info[f"_{name}"] = valid
        return info

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]:
        mask = check_options(options).get("reset_mask")
        obs, info = self.env.reset(seed=seed, options=None if options is None else
                                   dict(options))  # a vector env may pop its reset_mask
        agent, table = self.front.reset(self.front.observations(obs), mask)
        self._ending &= False if mask is None else ~np.asarray(mask, bool)
        self._started = True
        return agent, self._info(info, table)

    def step(self, actions: Any) -> tuple[np.ndarray, Any, Any, Any, dict]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = check_actions("actions", actions, self._action_shape)
        obs, reward, terminated, truncated, info = self.env.step(actions)
        batch = self.front.observations(obs)
        done = np.asarray(terminated, bool) | np.asarray(truncated, bool)
        if self._mode == AutoresetMode.NEXT_STEP and self._ending.any():
            starting = self._ending
            self.front.reset(batch, starting)
            agent, table = self.front.step(batch, a, ~starting)
        elif self._mode == AutoresetMode.SAME_STEP and done.any():
            final = batch.copy()  # the ending elements' last observations
            final[done] = np.stack([np.asarray(info["final_obs"][i], np.float64)
                                    for i in np.flatnonzero(done)])
            agent_end, table_end = self.front.step(final, a)
            self._final(info, done, agent_end, table_end)
            agent, table = self.front.reset(batch, done)
        else:
            agent, table = self.front.step(batch, a)
        if self._mode == AutoresetMode.NEXT_STEP:
            self._ending = done
        return agent, reward, terminated, truncated, self._info(info, table)

    def _final(self, info: dict, done: np.ndarray, agent: np.ndarray, table: np.ndarray
               ) -> None:
        """``final_obs`` as the estimate's view, the observer's entries in ``final_info``."""
        given = info["final_obs"]
        if isinstance(given, np.ndarray) and given.dtype != object:
            info["final_obs"] = np.where(done[:, None], agent, 0).astype(agent.dtype)
        else:
            views = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                views[i] = agent[i]
            info["final_obs"] = views
        final_info = info.setdefault("final_info", {})
        for name, value in self.front.info(table).items():
            final_info[name] = value
            final_info[f"_{name}"] = done
