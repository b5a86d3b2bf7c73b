"""Controllers run inside the compiled core, as plug-ins; and the backstepping law (46).

An in-loop controller is a :class:`ControllerSpec`: a name and one jitted law

    law(t, x, u_ext, p, u)   # writes the input u at time t from the fed-back state x
                             # (true or estimated), the external input u_ext (what the
                             # caller passes, e.g. an env's action) and parameters p
                             # (``n_params`` of them, when the spec declares it)

registered like a plant (:mod:`afo_gym.plugins`).  :class:`Controller` pairs a spec with its
parameter vector and says what it is fed.  The four built in: ``hold`` (u = u_ext, what the
envs use), ``square_wave`` (Example 1's input), ``sine_wave`` (a held-out input of Example 1)
and ``backstepping`` (law 46).  A user's own
state-feedback law is one more spec, written anywhere.

Law (46) of Lin & Huang, as used in the paper's Example 2 (signs re-derived,
docs/model.md §6): with a flat road and the true state, the closed loop satisfies
ż1 = −c₁z1 + z2 and ż2 = −z1 − c₂z2, where

    z1 = x1 + κ (m_s x2 + m_uf x6 + m_ur x8)
    z2 = x2 − κ [(K_tf+K_tr) x1 − (aK_tf − bK_tr) sin x3 − K_tf(z_sf − x5) − K_tr(z_sr − x7)]
         + c₁ z1

The law regulates heave only: every constant pitch angle is an equilibrium.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numba.extending import overload

from afo_gym import plugins
from afo_gym._checks import as_floats, check_int, check_kernel, check_number
from afo_gym.plants.half_car import HalfCarParams

__all__ = ["BacksteppingGains", "Controller", "ControllerSpec", "CONTROLLERS",
           "backstepping_errors", "backstepping_force", "register_controller", "control_law"]


@dataclass(frozen=True, eq=False)
class ControllerSpec:
    """A controller law for the core; ``n_states``/``n_inputs`` restrict the plants it fits,
    ``n_params`` is the length of the parameter vector it reads (checked by
    :class:`Controller`; None: not declared, any non-empty vector is passed on)."""

    name: str
    law: Callable[..., None]
    n_states: int | None = None
    n_inputs: int | None = None
    n_params: int | None = None
    tag: plugins.Tag = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        check_kernel("law", self.law, "law(t, x, u_ext, p, u)")
        for attr in ("n_states", "n_inputs", "n_params"):
            if getattr(self, attr) is not None:
                object.__setattr__(self, attr, check_int(attr, getattr(self, attr), 1))
        object.__setattr__(self, "tag", plugins.register("controller", self.name, self,
                                                         self.law))

    def check_plant(self, n_states: int, n_inputs: int) -> None:
        """ValueError unless this law fits a plant of these sizes."""
        if (self.n_states not in (None, n_states)) or (self.n_inputs not in (None, n_inputs)):
            raise ValueError(f"controller {self.name!r} needs a plant with {self.n_states} "
                             f"states and {self.n_inputs} inputs, got {n_states} and "
                             f"{n_inputs}")


#: Every registered controller by name.
CONTROLLERS: dict[str, ControllerSpec] = {}


def register_controller(spec: ControllerSpec) -> ControllerSpec:
    """Make ``spec`` known by its name."""
    CONTROLLERS[spec.name] = spec
    return spec


def control_law(tag, t, x, u_ext, p, u):  # pragma: no cover - compiled only
    """The law of the controller named by ``tag`` (see the module docstring)."""
    raise TypeError("control_law is only callable from compiled code")


@overload(control_law, jit_options={"_nrt": False})
def _control_law(tag, t, x, u_ext, p, u):
    spec = plugins.lookup(tag, "controller")
    if spec is not None:
        fn = spec.law
        return lambda tag, t, x, u_ext, p, u: fn(t, x, u_ext, p, u)
    return None


@dataclass(frozen=True)
class BacksteppingGains:
    """Design constants c₁, c₂, κ of law (46) (the paper's: 1, 1, 3e-6)."""

    c1: float = 1.0
    c2: float = 1.0
    kappa: float = 3e-6

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "kappa"):
            check_number(name, getattr(self, name), 0.0)

    def to_array(self) -> np.ndarray:
        return np.array([self.c1, self.c2, self.kappa])


@njit(cache=True, _nrt=False)
def errors_scalar(x, p, g):
    """Backstepping errors (z1, z2) of law (46) at state ``x``."""
    ms, muf, mur, a, b, Ktf, Ktr = p[0], p[1], p[2], p[4], p[5], p[10], p[11]
    c1, kap = g[0], g[2]
    s3 = np.sin(x[2])
    z1 = x[0] + kap * (ms * x[1] + muf * x[5] + mur * x[7])
    z2 = (x[1] - kap * ((Ktf + Ktr) * x[0] - (a * Ktf - b * Ktr) * s3
                        - Ktf * (x[0] - a * s3 - x[4]) - Ktr * (x[0] + b * s3 - x[6]))
          + c1 * z1)
    return z1, z2


@njit(cache=True, _nrt=False)
def force_scalar(x, p, g, u):
    """Actuator forces [u1, u2] (N) of law (46) at state ``x``."""
    ms, a, b, kf, kr, Bf, Br, Ktf, Ktr = (p[0], p[4], p[5], p[6], p[7], p[8], p[9], p[10],
                                          p[11])
    c1, c2, kap = g[0], g[1], g[2]
    z1, z2 = errors_scalar(x, p, g)
    c3 = np.cos(x[2])
    s3 = np.sin(x[2])
    u[0] = (ms * (kap * (Ktf + Ktr) * x[1] - kap * Ktf * (x[1] - a * x[3] * c3 - x[5])
                  + (c1 * c1 - 1.0) * z1)
            + (Bf + Br) * x[1] + kf * (x[0] - a * s3 - x[4]) - Bf * x[5])
    u[1] = (ms * (-kap * (a * Ktf - b * Ktr) * x[3] * c3 - kap * Ktr * (x[1] + b * x[3] * c3 - x[7])
                  - (c1 + c2) * z2)
            - (a * Bf - b * Br) * x[3] * c3 + kr * (x[0] + b * s3 - x[6]) - Br * x[7])


def _apply(kernel: Callable, x: np.ndarray, params: HalfCarParams | None,
           gains: BacksteppingGains | None) -> np.ndarray:
    """Evaluate a per-state ``kernel`` (giving 2 values) over states (..., 8)."""
    x = np.asarray(x, dtype=float)
    if x.ndim not in (1, 2) or x.shape[-1] != 8:
        raise ValueError(f"x must have shape (8,) or (batch, 8), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x must be finite")
    p = (params or HalfCarParams()).to_array()
    g = (gains or BacksteppingGains()).to_array()
    xb = np.atleast_2d(x)
    out = np.empty((xb.shape[0], 2))
    for i in range(xb.shape[0]):
        kernel(xb[i], p, g, out[i])
    return out.reshape(x.shape[:-1] + (2,))


@njit(cache=True)
def _errors_into(x, p, g, out):
    out[0], out[1] = errors_scalar(x, p, g)


def backstepping_force(x: np.ndarray, params: HalfCarParams | None = None,
                       gains: BacksteppingGains | None = None) -> np.ndarray:
    """Law (46): forces (..., 2) in newtons for states (..., 8)."""
    return _apply(force_scalar, x, params, gains)


def backstepping_errors(x: np.ndarray, params: HalfCarParams | None = None,
                        gains: BacksteppingGains | None = None) -> np.ndarray:
    """(z1, z2) of law (46) for states (..., 8)."""
    return _apply(_errors_into, x, params, gains)


# The built-in in-loop laws.

@njit(cache=True, _nrt=False)
def _hold(t, x, u_ext, p, u):
    """u = u_ext (held over the step)."""
    for i in range(u.shape[0]):
        u[i] = u_ext[i]


@njit(cache=True, _nrt=False)
def _square_wave(t, x, u_ext, p, u):
    """u = ±p[0], +p[0] for the first half of each period p[1] (Example 1's input)."""
    u[0] = p[0] if (t % p[1]) < 0.5 * p[1] else -p[0]


@njit(cache=True, _nrt=False)
def _sine_wave(t, x, u_ext, p, u):
    """u = p[0] sin(2π t / p[1]) (a held-out input of Example 1)."""
    u[0] = p[0] * np.sin(2.0 * np.pi * t / p[1])


@njit(cache=True, _nrt=False)
def _backstepping(t, x, u_ext, p, u):
    """Law (46) with plant constants p[:12] and gains p[12:15]."""
    force_scalar(x, p[:12], p[12:15], u)


HOLD = register_controller(ControllerSpec("hold", _hold, n_params=1))  # p: one unused entry
SQUARE_WAVE = register_controller(ControllerSpec("square_wave", _square_wave, n_inputs=1,
                                                 n_params=2))
SINE_WAVE = register_controller(ControllerSpec("sine_wave", _sine_wave, n_inputs=1,
                                               n_params=2))
BACKSTEPPING = register_controller(ControllerSpec("backstepping", _backstepping, n_states=8,
                                                  n_inputs=2, n_params=15))


@dataclass(frozen=True, eq=False)
class Controller:
    """A controller run inside the core at every step: a spec, its parameters, its feedback
    ("true": the plant's state, "estimate": the observer's x̂)."""

    spec: ControllerSpec = HOLD
    params: np.ndarray = field(default_factory=lambda: np.zeros(1))
    feedback: str = "true"

    def __post_init__(self) -> None:
        if not isinstance(self.spec, ControllerSpec):
            raise ValueError(f"spec must be a ControllerSpec, got {self.spec!r}")
        if self.feedback not in ("true", "estimate"):
            raise ValueError(f"feedback must be 'true' or 'estimate', got {self.feedback!r}")
        p = as_floats("params", self.params, "a vector").reshape(-1).copy()  # (not the caller's)
        if p.size == 0 or not np.all(np.isfinite(p)):
            raise ValueError("params must be a non-empty finite vector")
        n = self.spec.n_params
        if n is not None and p.size != n:
            raise ValueError(f"params of controller {self.spec.name!r} must have {n} "
                             f"entries, got {p.size}")
        object.__setattr__(self, "params", p)

    @classmethod
    def hold(cls) -> Controller:
        return cls()

    @classmethod
    def square_wave(cls, amplitude: float = 1.0, period: float = 2.0) -> Controller:
        """u = ±amplitude, + for the first half of each period (> 0)."""
        return cls(SQUARE_WAVE, np.array([check_number("amplitude", amplitude),
                                          check_number("period", period, 0.0)]))

    @classmethod
    def sine_wave(cls, amplitude: float = 1.0, period: float = 2.0) -> Controller:
        """u = amplitude sin(2π t / period), period > 0."""
        return cls(SINE_WAVE, np.array([check_number("amplitude", amplitude),
                                        check_number("period", period, 0.0)]))

    @classmethod
    def backstepping(cls, params: HalfCarParams | None = None,
                     gains: BacksteppingGains | None = None, feedback: str = "true"
                     ) -> Controller:
        g = gains or BacksteppingGains()
        p = np.concatenate([(params or HalfCarParams()).to_array(), g.to_array()])
        return cls(BACKSTEPPING, p, feedback)
