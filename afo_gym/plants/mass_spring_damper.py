"""Example 1: the uncertain mass–spring–damper (eq. 41).

    ẋ1 = x2
    ẋ2 = (−f_k(x) − f_B(x) + u + d(t)) / M(x)
    f_k = K0 x1 + ΔK x1³,  f_B = B0 x2 + ΔB x2²,  M = M0 + ΔM sin(x1)
    d(t) = d_amp sin(d_freq t) exp(−d_decay t)

The "unknown function" the observer learns (Fig. 4c) is the ẋ2 right-hand side
without d(t).  One subsystem of order 2, output y = x1.  The default observer design is the
paper's (42): the arctan sliding term T1.5 and five memberships on each of η̂ = [x̂1, x̂2, u].
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import numpy as np
from numba import njit

from afo_gym.fuzzy import FuzzyGrid, Gaussian, Sigmoid, SmoothPartition
from afo_gym.observer import ObserverConfig
from afo_gym.plants.base import PlantSpec, register_plant

ORDERS = (2,)
N_STATES, N_INPUTS = 2, 1
#: μ of observer (42) (not given in the paper; the project's default).
OBSERVER_MU = 1.0


@dataclass(frozen=True)
class MassSpringDamperParams:
    """Physical constants of eq. (41) (the paper's values by default)."""

    M0: float = 1.0
    K0: float = 2.0
    B0: float = 2.0
    dK: float = 0.5
    dB: float = 0.5
    dM: float = 0.1
    d_amp: float = 0.2
    d_freq: float = 2.0
    d_decay: float = 0.1

    def __post_init__(self) -> None:
        for name, v in zip(self.__dataclass_fields__, astuple(self), strict=True):
            if not np.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
        if not self.M0 > abs(self.dM):
            raise ValueError(f"M0 must exceed |dM| so that M(x) > 0, got M0={self.M0}")

    def to_array(self) -> np.ndarray:
        return np.array(astuple(self), dtype=float)


@njit(cache=True, _nrt=False)
def _acceleration(x, u, p):
    """f(x, u): the ẋ2 right-hand side without the disturbance, and the mass M(x)."""
    M = p[0] + p[5] * np.sin(x[0])
    fk = p[1] * x[0] + p[3] * x[0] ** 3
    fb = p[2] * x[1] + p[4] * x[1] ** 2
    return (-fk - fb + u[0]) / M, M


@njit(cache=True, _nrt=False)
def acceleration(t, x, u, p):
    """ẋ2 of eq. (41): f(x, u) plus the disturbance d(t) over M(x)."""
    f, M = _acceleration(x, u, p)
    return f + p[6] * np.sin(p[7] * t) * np.exp(-p[8] * t) / M


@njit(cache=True, _nrt=False)
def unknown_f(x, u, p, out):
    """f(x, u): the ẋ2 right-hand side without the disturbance."""
    out[0] = _acceleration(x, u, p)[0]


@njit(cache=True, _nrt=False)
def rhs(t, x, u, w, p, dx):
    """ẋ of eq. (41); ``w`` (exogenous input) is unused."""
    dx[0] = x[1]
    dx[1] = acceleration(t, x, u, p)


def observer_grid() -> FuzzyGrid:
    """Five membership functions A1…A5 on each of η̂ = [x̂1, x̂2, u] (125 rules)."""
    mfs = (Sigmoid(-0.75, -18.38), Gaussian(-0.5, 0.09), Gaussian(0.0, 0.09),
           Gaussian(0.5, 0.09), Sigmoid(0.75, 18.38))
    return FuzzyGrid((SmoothPartition(mfs),) * 3)


def default_observer(**overrides: object) -> ObserverConfig:
    """Observer (42): arctan sliding term T1.5, c₁ = 8, c₂ = 120, σ = 0.3, k_o = 1000, k = 2."""
    base = ObserverConfig(orders=ORDERS, grid=observer_grid(), eta_index=(0, 1, 2),
                          kappa="T1.5", k=2.0, mu=OBSERVER_MU, k_o=1000.0, c1=8.0, c2=120.0,
                          sigma=0.3)
    return base.replace(**overrides)


SPEC = register_plant(PlantSpec(
    "mass_spring_damper", ORDERS, N_INPUTS, rhs, unknown_f, MassSpringDamperParams,
    state_names=("x1", "x2"), input_names=("u",), default_observer=default_observer))
