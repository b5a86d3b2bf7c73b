"""The estimate a user writes by hand: velocities as finite differences of the measurements.

The baseline the adaptive fuzzy observer has to beat.  It takes the same declaration of what
the wrapped observation holds as :class:`~afo_gym.wrappers.AdaptiveFuzzyObserver` (``measure``,
``orders``, ``state``, ``control_period``) and estimates chain i as

    x̂_i = [y_k, ∇y_k / T, ∇²y_k / T², …],   ∇y_k = y_k − y_{k−1}  (backward differences)

with T the control period and the history filled with y_0 at a reset (differences start at
0).  The agent sees the wrapped observation with every entry of a derivative replaced by its
difference (the measured entries stay as measured); ``info`` gets ``state`` and
``estimation_error`` in the observer's coordinates, like the observer wrapper's.
"""

from __future__ import annotations

from math import comb
from typing import Any

import gymnasium as gym
import numpy as np

from afo_gym._checks import check_number
from afo_gym.envs.batch import MIN_CONTROL_PERIOD
from afo_gym.observer import chain_starts
from afo_gym.wrappers.core import _continued, _item
from afo_gym.wrappers.design import Angle, _box, _entries, _orders, _table

__all__ = ["FiniteDifference"]


class FiniteDifference(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Backward differences of the measurements in place of the derivatives (module
    docstring); ``state`` lists where every state of the chains sits in the observation
    (the derivatives as indices).  The observation space must be a 1-D Box (any action
    space: actions pass through unchanged); bad settings raise ValueError naming them."""

    def __init__(self, env: gym.Env, measure: Any, state: Any, orders: Any = 2,
                 control_period: float | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, measure=measure, state=state,
                                                 orders=orders, control_period=control_period)
        gym.Wrapper.__init__(self, env)
        d = _box("observation", env.observation_space).shape[0]
        measured = _entries("measure", measure, d)
        self._orders = _orders(orders, len(measured))
        entries = _entries("state", state, d)
        if len(entries) != sum(self._orders):
            raise ValueError(f"state must give {sum(self._orders)} entries, got {len(entries)}")
        self._starts = chain_starts(self._orders)
        self._derivatives = [(i, e) for i, e in enumerate(entries) if i not in self._starts]
        if any(isinstance(e, Angle) for _, e in self._derivatives):
            raise ValueError("state: derivatives must be indices of the observation")
        period = control_period if control_period is not None else \
            getattr(env.unwrapped, "dt", None)
        if period is None:
            raise ValueError("control_period: the wrapped env has no dt attribute; give it")
        self.control_period = check_number("control_period", period, MIN_CONTROL_PERIOD,
                                           strict=False)
        lag = max(self._orders) - 1
        with np.errstate(over="ignore"):
            if not np.isfinite(np.float64(self.control_period) ** -lag):
                raise ValueError(f"control_period ({self.control_period:g} s) is too short for "
                                 f"derivatives of order {lag}: 1/control_period^{lag} overflows")
        self._items, self._states = _table(measured), _table(entries)
        self._history = np.zeros((max(self._orders), len(measured)))  # y_k, y_{k-1}, …
        self._truth = np.zeros(len(entries))

    def _read(self, obs: np.ndarray, restart: bool) -> None:
        """Push the new measurements (angles continued) and the truth."""
        y = np.array([_item(r, obs, 0.0) for r in self._items])
        truth = np.array([_item(r, obs, 0.0) for r in self._states])
        if not (np.isfinite(y).all() and np.isfinite(truth).all()):
            raise ValueError("the wrapped env's observation gave a non-finite measurement")
        if not restart:
            y = np.array([_continued(p, v) if r[0] == 1 else v
                          for p, v, r in zip(self._history[0], y, self._items, strict=True)])
            truth = np.array([_continued(p, v) if r[0] == 1 else v
                              for p, v, r in zip(self._truth, truth, self._states, strict=True)])
            self._history = np.roll(self._history, 1, axis=0)
            self._history[0] = y
        else:
            self._history[:] = y
        self._truth = truth

    def estimate(self) -> np.ndarray:
        """x̂ in the observer's coordinates: each chain's backward differences."""
        x_hat = np.empty(self._truth.size)
        for j, (o, n) in enumerate(zip(self._starts, self._orders, strict=True)):
            for lag in range(n):
                diff = sum((-1) ** i * comb(lag, i) * self._history[i, j] for i in range(lag + 1))
                x_hat[o + lag] = diff / self.control_period ** lag
        return x_hat

    def _result(self, obs: np.ndarray, info: dict) -> tuple[np.ndarray, dict]:
        x_hat = self.estimate()
        out = np.array(obs, copy=True)
        for i, e in self._derivatives:
            out[e] = x_hat[i]
        out = np.clip(out, self.observation_space.low, self.observation_space.high)
        info.update(state=self._truth.copy(), estimation_error=x_hat - self._truth)
        return out, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._read(np.asarray(obs, dtype=np.float64), restart=True)
        return self._result(obs, info)

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._read(np.asarray(obs, dtype=np.float64), restart=False)
        out, info = self._result(obs, info)
        return out, reward, terminated, truncated, info
