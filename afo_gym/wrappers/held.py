"""The "held measurement" plant: the observer-only path of the compiled core.

A wrapped Gymnasium env has no plant model the core could integrate; what the observer needs
from a plant is only its measurement y = x[first state of each chain].  This plant is
ẋ = 0 with f = 0: the wrapper writes each new measurement into the simulator's true state at
the measured indices before a control period, so the core integrates the observer (eq. 10,
40) with ẽ1 = x̂1 − y and y held over the period: a sampled-data observer.

Every spec made here has the same name and the same kernels, so the same tag (name + source
fingerprint, :mod:`afo_gym.plugins`): one compiled core serves every chain order and input
count.  The specs are not put in the plant registry (they are no plants of the paper's class
for :class:`~afo_gym.envs.plant.PlantEnv`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numba import njit

from afo_gym.plants.base import PlantSpec

__all__ = ["held_measurement_plant"]

#: The name (and so the compiled core) shared by every held-measurement spec.
NAME = "held_measurement"


@dataclass(frozen=True)
class NoParams:
    """The held-measurement plant has no parameters (the core wants a vector: one zero)."""

    def to_array(self) -> np.ndarray:
        return np.zeros(1)


@njit(cache=True)
def _rhs(t, x, u, w, p, dx):
    """ẋ = 0: the true state is the held measurement."""
    for i in range(dx.shape[0]):
        dx[i] = 0.0


@njit(cache=True)
def _unknown_f(x, u, p, out):
    """f = 0: there is no model to learn from."""
    for i in range(out.shape[0]):
        out[i] = 0.0


@cache
def held_measurement_plant(orders: tuple[int, ...], n_inputs: int) -> PlantSpec:
    """The held-measurement spec for chains of ``orders`` and ``n_inputs`` inputs."""
    return PlantSpec(NAME, tuple(orders), int(n_inputs), _rhs, _unknown_f, NoParams)
