"""Example 2: the nonlinear half-car active suspension (eq. 43–45).

State x = [z, ż, θ, θ̇, z_uf, ż_uf, z_ur, ż_ur] (heave, pitch, front and rear
wheel), inputs u = [f_f, f_r] (actuator forces, N), road w = [z_rf, z_rr] (m).
Body corners z_sf = x1 − a sin x3, z_sr = x1 + b sin x3.  Signs re-derived from
force balance (see docs/model.md §6).  Four subsystems of order 2 with
outputs y = [x1, x3, x5, x7]; the road enters the wheel subsystems as the
disturbances d1 = K_tf z_rf / m_uf, d2 = K_tr z_rr / m_ur (eq. 45).  Gravity is
omitted, as in the paper: x = 0 is the static equilibrium.

The default observer design is the paper's (47): four coupled high-gain observers, three
triangular memberships on each of the eight estimates.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import numpy as np
from numba import njit

from afo_gym.fuzzy import FuzzyGrid, TriangularPartition
from afo_gym.observer import ObserverConfig
from afo_gym.plants.base import PlantSpec, register_plant

ORDERS = (2, 2, 2, 2)
N_STATES, N_INPUTS = 8, 2
STATE_NAMES = ("z", "z_dot", "theta", "theta_dot", "z_uf", "z_uf_dot", "z_ur", "z_ur_dot")
#: Universes of the three triangles on each fuzzy input of observer (47) (x̂1 … x̂8).
OBSERVER_RANGES = ((-0.04, 0.04), (-0.4, 0.4), (-0.04, 0.04), (-0.4, 0.4),
                   (-0.2, 0.12), (-1.5, 1.5), (-0.2, 0.12), (-1.5, 1.5))


@dataclass(frozen=True)
class HalfCarParams:
    """Half-car constants (Table 3; the paper's values by default)."""

    m_s: float = 575.0
    m_uf: float = 60.0
    m_ur: float = 60.0
    J_y: float = 769.0
    a: float = 1.38
    b: float = 1.36
    k_f: float = 16812.0
    k_r: float = 16812.0
    B_f: float = 1000.0
    B_r: float = 1000.0
    K_tf: float = 190000.0
    K_tr: float = 190000.0

    def __post_init__(self) -> None:
        for name, v in zip(self.__dataclass_fields__, astuple(self), strict=True):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v}")

    def to_array(self) -> np.ndarray:
        return np.array(astuple(self), dtype=float)

    def scaled(self, sprung_mass_scale: float) -> HalfCarParams:
        """Parameters with m_s and J_y scaled (a loaded/unloaded body, same radius of gyration)."""
        s = float(sprung_mass_scale)
        if not (np.isfinite(s) and s > 0):
            raise ValueError(f"sprung_mass_scale must be finite and > 0, got {s}")
        d = dict(zip(self.__dataclass_fields__, astuple(self), strict=True))
        d["m_s"] *= s
        d["J_y"] *= s
        return HalfCarParams(**d)


@njit(cache=True, _nrt=False)
def accelerations(x, u, p):
    """f_1..f_4 of eq. (45): the accelerations without the road disturbances."""
    ms, muf, mur, Jy, a, b, kf, kr, Bf, Br, Ktf, Ktr = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11])
    c3 = np.cos(x[2])
    s3 = np.sin(x[2])
    dsf = x[0] - a * s3 - x[4]  # front suspension deflection z_sf − z_uf
    dsr = x[0] + b * s3 - x[6]  # rear suspension deflection  z_sr − z_ur
    f1 = (-(Bf + Br) * x[1] + (a * Bf - b * Br) * x[3] * c3 - kf * dsf - kr * dsr
          + Bf * x[5] + Br * x[7] + u[0] + u[1]) / ms
    f2 = (-(a * a * Bf + b * b * Br) * x[3] * c3 * c3 + (a * Bf - b * Br) * x[1] * c3
          + a * kf * dsf * c3 - b * kr * dsr * c3 - (a * Bf * x[5] - b * Br * x[7]) * c3
          - a * u[0] * c3 + b * u[1] * c3) / Jy
    f3 = (Bf * (x[1] - a * x[3] * c3 - x[5]) + kf * dsf - Ktf * x[4] - u[0]) / muf
    f4 = (Br * (x[1] + b * x[3] * c3 - x[7]) + kr * dsr - Ktr * x[6] - u[1]) / mur
    return f1, f2, f3, f4


@njit(cache=True, _nrt=False)
def unknown_f(x, u, p, out):
    """f_1..f_4 of eq. (45): the accelerations without the road disturbances."""
    out[0], out[1], out[2], out[3] = accelerations(x, u, p)


@njit(cache=True, _nrt=False)
def rhs(t, x, u, w, p, dx):
    """ẋ of eq. (44) with road heights ``w = [z_rf, z_rr]``."""
    f1, f2, f3, f4 = accelerations(x, u, p)
    dx[0], dx[1], dx[2], dx[3] = x[1], f1, x[3], f2
    dx[4], dx[5] = x[5], f3 + p[10] * w[0] / p[1]
    dx[6], dx[7] = x[7], f4 + p[11] * w[1] / p[2]


@njit(cache=True, _nrt=False)
def tire_forces(x, w, p, out):
    """Dynamic tire forces K_t (z_r − z_u), front and rear (N, positive pushes the wheel up)."""
    out[0] = p[10] * (w[0] - x[4])
    out[1] = p[11] * (w[1] - x[6])


def rhs_batch(t: float, x: np.ndarray, u: np.ndarray, w: np.ndarray,
              params: HalfCarParams | None = None) -> np.ndarray:
    """ẋ for a batch: x (B, 8), u (B, 2), w (B, 2) → (B, 8)."""
    p = (params or HalfCarParams()).to_array()
    x, u, w = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (x, u, w))
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        rhs(t, x[i], u[i], w[i], p, out[i])
    return out


def observer_grid(ranges: tuple[tuple[float, float], ...] = OBSERVER_RANGES,
                  m: int = 3) -> FuzzyGrid:
    """``m`` uniform triangles on each of the eight estimates (3⁸ = 6561 rules for the
    paper's m = 3)."""
    if len(ranges) != N_STATES:
        raise ValueError(f"ranges must give {N_STATES} (lo, hi) pairs, got {len(ranges)}")
    parts = []
    for i, (lo, hi) in enumerate(ranges):
        try:
            parts.append(TriangularPartition.uniform(lo, hi, m))
        except ValueError as err:
            raise ValueError(f"ranges[{i}] = ({lo}, {hi}): {err}") from None
    return FuzzyGrid(tuple(parts))


def default_observer(ranges: tuple[tuple[float, float], ...] = OBSERVER_RANGES, m: int = 3,
                     **overrides: object) -> ObserverConfig:
    """Observer (47): four high-gain (T1.1) subsystems, c₁ = c₂ = 50, σ = 0.1, k = 15, three
    triangles per input (``m``)."""
    base = ObserverConfig(orders=ORDERS, grid=observer_grid(ranges, m),
                          eta_index=tuple(range(N_STATES)), kappa="T1.1", k=15.0, c1=50.0,
                          c2=50.0, sigma=0.1)
    return base.replace(**overrides)


SPEC = register_plant(PlantSpec(
    "half_car", ORDERS, N_INPUTS, rhs, unknown_f, HalfCarParams, n_exogenous=2,
    state_names=STATE_NAMES, input_names=("f_f", "f_r"), exogenous_names=("z_rf", "z_rr"),
    default_observer=default_observer))
