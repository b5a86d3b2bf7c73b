"""The paper's two simulation studies with its constants (docs/model.md §5–6).

Defaults the paper does not give, configurable here:
- Example 1, μ of the arctan corrective term: :data:`EXAMPLE1_MU`.
- Example 2, the bump amplitude l_r: 0.05 m (a 10 cm bump), ``road_amplitude``.
- Example 2, initial conditions: rest, x(0) = x̂(0) = 0.
- Example 2, measurement noise: Gaussian, std 1e-3 (m, rad) at 1 kHz, held.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from afo_gym._checks import check_choice, check_int, check_keywords, check_number
from afo_gym.control import SQUARE_WAVE, BacksteppingGains, Controller
from afo_gym.fuzzy import FuzzyGrid, Gaussian, Sigmoid, SmoothPartition
from afo_gym.observer import ObserverConfig
from afo_gym.plants import half_car, mass_spring_damper
from afo_gym.plants.half_car import HalfCarParams
from afo_gym.plants.mass_spring_damper import MassSpringDamperParams
from afo_gym.roads import BumpRoad
from afo_gym.sim import Simulator, sensor_noise

__all__ = ["SimulationResult", "simulate_example1", "simulate_example2", "example1_observer",
           "example2_observer", "example1_grid", "example1_input", "EXAMPLE1_MU",
           "EXAMPLE2_RANGES", "EXAMPLE2_NOISE_STD", "TUNED_EXAMPLE1", "TUNED_HALF_CAR"]

#: μ of Example 1 (not given in the paper; the project's default).
EXAMPLE1_MU = mass_spring_damper.OBSERVER_MU
#: Universes of the three triangles on each fuzzy input of Example 2 (x̂1 … x̂8).
EXAMPLE2_RANGES = half_car.OBSERVER_RANGES
#: Measurement-noise standard deviation of Example 2's noisy case (m, rad).
EXAMPLE2_NOISE_STD = 1e-3

#: Example 1's inputs u(t) by name (``input=`` of :func:`simulate_example1`).
EXAMPLE1_INPUTS = {"square": Controller.square_wave, "sine": Controller.sine_wave}
EXAMPLE1_INPUT_KEYS = ("input", "amplitude", "period", "noise_std", "seed")

#: NOT THE PAPER'S: Example 1's design, overrides of :func:`simulate_example1` (also taken by
#: ``gym.make("AFO-MassSpringDamper-v0", **TUNED_EXAMPLE1)``), found by (docs/tuning.md)
#: ``afo-gym tune --problem example1 --trials 500 --no-universes --out results/tune/example1_final``
#: RMS ẽ2 on t ≥ 5 s 0.0022 on the paper's input (paper's design 0.274), 0.034 adaptation off.
TUNED_EXAMPLE1: dict[str, Any] = {
    "kappa": "T1.1", "k": 57.26647149974207, "c1": 151108.42317976145,
    "c2": 0.003001267056880512, "sigma": 6.986934658588702e-08, "dt": 0.001, "method": "imex"}
#: NOT THE PAPER'S: the half-car design for law (46) fed x̂, for
#: ``gym.make("AFO-HalfCar-v0", **TUNED_HALF_CAR)`` and :func:`simulate_example2`, found by
#: ``afo-gym tune --problem half-car --trials 150 --out results/tune/half_car_final``
#: (docs/tuning.md): the universes of the positions × 3.21, of the velocities × 0.267.
#: Price of estimation 1.18 on average (EKF 1.20, the paper's design 2.24); adaptation off
#: gives the same: its gain is the high gain k, not the fuzzy model.
TUNED_HALF_CAR: dict[str, Any] = {
    "kappa": "T2.6", "k": 992.1841086597949, "mu": 0.0016863677975783187,
    "eps0": 0.05978415060061113, "c1": 25725.799856319587, "c2": 0.004789246906426976,
    "sigma": 5.6168123727789164e-08,
    "ranges": [[-0.1283158020964777, 0.1283158020964777],
               [-0.10686342134036726, 0.10686342134036726],
               [-0.1283158020964777, 0.1283158020964777],
               [-0.10686342134036726, 0.10686342134036726],
               [-0.6415790104823884, 0.384947406289433],
               [-0.4007378300263772, 0.4007378300263772],
               [-0.6415790104823884, 0.384947406289433],
               [-0.4007378300263772, 0.4007378300263772]]}

_OBSERVER_KEYS = set(ObserverConfig.design_names())
#: Observer (42) of Example 1 and (47) of Example 2: the plants' default designs.
example1_observer = mass_spring_damper.default_observer
example2_observer = half_car.default_observer


@dataclass
class SimulationResult:
    """Trajectories of one simulation; ``f``/``f_hat`` are the true unknown function and θᵀψ(η̂).

    For Example 1 ``f`` and ``f_hat`` have shape (T,); for Example 2, (T, 4).
    """

    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    u: np.ndarray
    theta_norm: np.ndarray
    f: np.ndarray
    f_hat: np.ndarray
    road: np.ndarray
    status: int
    wall_time: float
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def error(self) -> np.ndarray:
        """Estimation error x̂ − x, (T, n)."""
        return self.x_hat - self.x


def _split(owner: str, overrides: dict[str, Any], allowed: set[str]) -> tuple[dict, dict]:
    """(observer settings, the rest) of ``overrides``; an unknown name raises
    :class:`~afo_gym._checks.UnexpectedKeywordError`."""
    check_keywords(owner, overrides, allowed | _OBSERVER_KEYS)
    obs = {k: v for k, v in overrides.items() if k in _OBSERVER_KEYS}
    rest = {k: v for k, v in overrides.items() if k not in _OBSERVER_KEYS}
    return obs, rest


def _n_steps(t_final: float, dt: float) -> int:
    t_final, dt = check_number("t_final", t_final, 0.0), check_number("dt", dt, 0.0)
    if dt > t_final:
        raise ValueError(f"dt must be <= t_final ({t_final}), got {dt}")
    return int(round(t_final / dt))


def _record_every(kw: dict[str, Any], default: int) -> int:
    return check_int("record_every", kw.get("record_every", default), 1)


def _seed(kw: dict[str, Any]) -> np.random.Generator:
    """The noise generator of ``seed`` (an integer >= 0, default 0)."""
    return np.random.default_rng(check_int("seed", kw.get("seed", 0), 0))


def _typed(kw: dict[str, Any], name: str, cls: type) -> Any:
    value = kw.get(name)
    value = cls() if value is None else value
    if not isinstance(value, cls):
        raise ValueError(f"{name} must be a {cls.__name__}, got {value!r}")
    return value


def _run(sim: Simulator, n: int, controller: Controller, noise: np.ndarray | None,
         record_every: int, road: np.ndarray, settings: dict, squeeze: bool
         ) -> SimulationResult:
    start = time.perf_counter()
    rec = sim.advance(n + 1, controller=controller, noise=noise, record_every=record_every)
    wall = time.perf_counter() - start
    rows = slice(0, n // record_every + 1)
    f, f_hat = rec.f[rows, 0], rec.f_hat[rows, 0]
    return SimulationResult(
        t=rec.t[rows, 0], x=rec.x[rows, 0], x_hat=rec.x_hat[rows, 0], u=rec.u[rows, 0],
        theta_norm=rec.theta_norm[rows, 0], f=f[:, 0] if squeeze else f,
        f_hat=f_hat[:, 0] if squeeze else f_hat, road=road[: 2 * n + 1: 2 * record_every],
        status=int(sim.status[0]), wall_time=wall, settings=settings)


def simulate_example1(**overrides: Any) -> SimulationResult:
    """Example 1: the mass–spring–damper under a square-wave force, observed by (42).

    Overrides: any :class:`ObserverConfig` setting (``mu``, ``kappa``, ``k``, ``c1``,
    ``c2``, ``sigma``, ``adaptation``, …) and ``t_final`` (20 s), ``dt`` (1e-4 s; the
    arctan term with k_o = 1000 needs dt < ~7e-4 for RK4), ``method`` ("rk4"/"euler"/
    "imex"), ``record_every`` (steps, default 10), ``x0``, ``x_hat0``, ``params``; the
    input ``input`` ("square", the paper's, or "sine"), ``amplitude`` (1 N), ``period``
    (2 s); ``noise_std`` (0: Gaussian noise on y, drawn at 1 kHz and held) and ``seed`` (0);
    ``membership_scale`` (3 factors for x̂1, x̂2, u, default 1: :func:`example1_grid`).
    """
    obs_kw, kw = _split("simulate_example1", overrides, {
        "t_final", "dt", "method", "record_every", "x0", "x_hat0", "params", "membership_scale",
        *EXAMPLE1_INPUT_KEYS})
    t_final, dt = kw.get("t_final", 20.0), kw.get("dt", 1e-4)
    record_every = _record_every(kw, 10)
    n = _n_steps(t_final, dt)
    obs = example1_observer(**obs_kw)
    if "membership_scale" in kw:
        obs = obs.replace(grid=example1_grid(kw["membership_scale"]))
    sim = Simulator(mass_spring_damper.SPEC, obs, n=1, dt=dt, method=kw.get("method", "rk4"),
                    params=_typed(kw, "params", MassSpringDamperParams))
    ctrl = example1_input(kw.get("input", "square"), kw.get("amplitude", 1.0),
                          kw.get("period", 2.0))
    noise = sensor_noise(_seed(kw), n + 1, 1, 1, kw.get("noise_std", 0.0), dt)
    sim.reset(kw.get("x0", [0.5, 0.0]), kw.get("x_hat0", [1.0, 4.0]),
              u0=[ctrl.params[0] if ctrl.spec is SQUARE_WAVE else 0.0])
    settings = dict(kw, example=1, t_final=t_final, dt=dt, observer=obs)
    return _run(sim, n, ctrl, noise, record_every, np.zeros((2 * n + 3, 2)), settings, True)


def example1_grid(scale: Sequence[float]) -> FuzzyGrid:
    """Observer (42)'s memberships on η̂ = [x̂1, x̂2, u] with input j's stretched by
    ``scale[j]`` (centres and universe × s, Gaussian widths × s², sigmoid slopes / s; all
    ones: the paper's grid)."""
    try:
        scale = np.asarray(scale, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"membership_scale must be 3 finite numbers > 0, got {scale!r}") \
            from None
    if scale.shape != (3,) or not np.all(np.isfinite(scale) & (scale > 0)):
        raise ValueError(f"membership_scale must be 3 finite numbers > 0, got {scale!r}")
    parts = []
    for s, part in zip(scale, mass_spring_damper.observer_grid().partitions, strict=True):
        mfs = tuple(Gaussian(m.center * s, m.width * s * s) if isinstance(m, Gaussian)
                    else Sigmoid(m.center * s, m.slope / s) for m in part.mfs)
        parts.append(SmoothPartition(mfs, (part.universe[0] * s, part.universe[1] * s)))
    return FuzzyGrid(tuple(parts))


def example1_input(name: str, amplitude: float, period: float) -> Controller:
    """Example 1's force u(t): the paper's square wave (``"square"``) or a sine (``"sine"``)."""
    return EXAMPLE1_INPUTS[check_choice("input", name, tuple(EXAMPLE1_INPUTS))](amplitude,
                                                                                 period)


def simulate_example2(controller: str = "passive", feedback: str = "true",
                      noise_std: float = 0.0, **overrides: Any) -> SimulationResult:
    """Example 2: the half-car on the paper's bump, observed by (47).

    ``controller``: "passive" (u = 0) or "backstepping" (law 46, fed the true state or,
    with ``feedback="estimate"``, the observer's x̂).  ``noise_std``: Gaussian noise on
    y (1 kHz, held).  Overrides: any :class:`ObserverConfig` setting and ``t_final``
    (5 s), ``dt`` (1e-3 s), ``method``, ``record_every`` (1), ``road_amplitude``
    (0.05 m), ``params`` (:class:`HalfCarParams` of the plant), ``gains``
    (:class:`BacksteppingGains`), ``ranges`` (fuzzy universes), ``seed`` (noise).
    """
    check_choice("controller", controller, ("passive", "backstepping"))
    check_choice("feedback", feedback, ("true", "estimate"))
    obs_kw, kw = _split("simulate_example2", overrides, {
        "t_final", "dt", "method", "record_every", "road_amplitude", "params", "gains",
        "ranges", "seed"})
    t_final, dt = kw.get("t_final", 5.0), kw.get("dt", 1e-3)
    record_every = _record_every(kw, 1)
    n = _n_steps(t_final, dt)
    obs = example2_observer(kw.get("ranges", EXAMPLE2_RANGES), **obs_kw)
    params = _typed(kw, "params", HalfCarParams)
    sim = Simulator(half_car.SPEC, obs, n=1, dt=dt, method=kw.get("method", "rk4"),
                    params=params)
    amplitude = check_number("road_amplitude", kw.get("road_amplitude", 0.05), 0.0,
                             strict=False)
    road = BumpRoad(amplitude=amplitude).sample(
        np.arange(2 * n + 3) * (dt / 2))
    sim.reset(np.zeros(8), np.zeros(8), road=road[None])
    ctrl = Controller.hold() if controller == "passive" else \
        Controller.backstepping(HalfCarParams(), _typed(kw, "gains", BacksteppingGains), feedback)
    noise = sensor_noise(_seed(kw), n + 1, 1, 4, noise_std, dt)
    settings = dict(kw, example=2, controller=controller, feedback=feedback,
                    noise_std=noise_std, t_final=t_final, dt=dt, observer=obs)
    return _run(sim, n, ctrl, noise, record_every, road, settings, False)
