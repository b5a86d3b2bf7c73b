"""AFO-Plant-v0: any registered plant, regulated to zero from the observer's estimates.

The generic env of the plug-in interface: give it a :class:`~afo_gym.plants.base.PlantSpec`
(or a registered plant's name) and it runs that plant with the plant's default observer
design (or the keyword overrides), a quadratic regulation reward and an envelope, as a
single env and (through :class:`~afo_gym.envs.vector.AFOVectorEnv`) a native vector env.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from afo_gym._checks import check_number
from afo_gym.envs.base import AFOEnv
from afo_gym.envs.batch import (
    MAX_WEIGHT,
    EnvSettings,
    Episode,
    Task,
    resolve_step,
    settings_dataclass,
)
from afo_gym.envs.rendering import Viewport, fill_rect, outline_rect
from afo_gym.metrics import peak, rms
from afo_gym.plants.base import PlantSpec, plant_spec
from afo_gym.sim import Simulator

#: The largest state bound, initial state or envelope (the observer's divergence bound).
MAX_STATE = 1e6


def _vector(name: str, value: Any, size: int, positive: bool | None,
            high: float | None = None) -> np.ndarray:
    """``value`` (a number or ``size`` numbers) as a finite float vector in (0, high]
    (``positive``), [0, high] (False) or (-inf, high] (None), validated."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or {size} numbers, got {value!r}") from None
    if v.ndim == 0:
        v = np.broadcast_to(v, (size,))
    if v.shape != (size,):
        raise ValueError(f"{name} must be a number or {size} numbers, got {value!r}")
    for x in v:
        check_number(name, x, None if positive is None else 0.0, high,
                     strict=bool(positive))
    return v.copy()


@settings_dataclass
class PlantSettings(EnvSettings):
    """Every keyword argument of :class:`PlantEnv` (validated)."""

    plant: str | PlantSpec | None = None
    params: Any = None
    control_period: float = 0.01
    episode_time: float = 10.0
    x0: Any = 0.0
    x_hat0: Any = 0.0
    init_state_std: float = 0.0
    state_high: Any = 10.0
    max_state: Any = None
    w_state: Any = 1.0
    w_effort: float = 0.01

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.plant is None:
            raise ValueError("plant must be given: a PlantSpec or a registered plant's name")
        spec = plant_spec(self.plant)
        spec.params_array(self.params)
        n = spec.n_states
        _vector("state_high", self.state_high, n, True, MAX_STATE)
        if self.max_state is not None:
            _vector("max_state", self.max_state, n, True, MAX_STATE)
        _vector("w_state", self.w_state, n, False, MAX_WEIGHT)
        for name in ("x0", "x_hat0"):
            v = _vector(name, getattr(self, name), n, None, MAX_STATE)
            if not np.all(np.abs(v) <= MAX_STATE):
                raise ValueError(f"{name} must be within ±{MAX_STATE:g}, got {v}")
        check_number("episode_time", self.episode_time, 0.0, 1e6)
        check_number("w_effort", self.w_effort, 0.0, MAX_WEIGHT, strict=False)


@njit(cache=True, _nrt=False)
def _evaluate(t, x, u, w, p, action, tp, ref, out):
    """r = −Σ w_i x_i² − w_u Σ a², and the envelope |x_i| > max_i; tp = [w (n), w_u,
    max (n)]."""
    n = x.shape[0]
    state = 0.0
    outside = False
    for i in range(n):
        state -= tp[i] * x[i] * x[i]
        outside = outside or abs(x[i]) > tp[n + 1 + i]
    effort = 0.0
    for j in range(action.shape[0]):
        effort -= tp[n] * action[j] * action[j]
    out[0], out[1] = state, effort
    out[2] = state + effort
    out[3] = 1.0 if outside else 0.0


class PlantTask(Task):
    """Regulation of any plant to x = 0 (see :class:`PlantEnv`)."""

    kernel = _evaluate
    columns = {"reward_state": (0, 1), "reward_effort": (1, 2), "reward_total": (2, 3),
               "envelope": (3, 4)}

    def __init__(self, settings: PlantSettings) -> None:
        self.settings = s = settings
        self.plant = plant_spec(s.plant)
        self.nominal_params = s.params if s.params is not None else self.plant.params_cls()
        self.observer = self.plant.observer(**s.observer_kwargs())
        self.observe = s.observe
        self.method, self.dt, self.substeps = resolve_step(s, self.observer, s.control_period)
        n = self.plant.n_states
        self.max_force = np.full(self.plant.n_inputs, s.max_force)
        self.noise_std = s.noise_std
        self.termination_penalty = s.termination_penalty
        self.state_high = _vector("state_high", s.state_high, n, True)
        limits = self.state_high if s.max_state is None else \
            _vector("max_state", s.max_state, n, True)
        self.params = np.concatenate([_vector("w_state", s.w_state, n, False), [s.w_effort],
                                      limits])
        self.default_horizon = max(1, int(round(s.episode_time / s.control_period)))
        self._x0 = np.broadcast_to(np.asarray(s.x0, dtype=float), (n,)).copy()
        self._xh0 = np.broadcast_to(np.asarray(s.x_hat0, dtype=float), (n,)).copy()
        self._params = self.plant.params_array(self.nominal_params)
        self._road = np.zeros((1, self.plant.n_exogenous))

    def sample_episode(self, rng: np.random.Generator, horizon: int) -> Episode:
        x0 = self._x0 + (rng.normal(0.0, self.settings.init_state_std, self._x0.size)
                         if self.settings.init_state_std > 0 else 0.0)
        return Episode(x0=x0, x_hat0=self._xh0.copy(), road=self._road,
                       plant_params=self._params)

    def episode_metrics(self, signals: dict[str, np.ndarray], control_period: float
                        ) -> dict[str, float]:
        x = signals["state"]
        return {"rms_state": float(rms(x, axis=None)), "peak_state": float(peak(x, axis=None)),
                "control_effort": float(np.sum(signals["force"] ** 2) * control_period)}

    @property
    def error_scales(self) -> np.ndarray:
        return self.state_high / 10.0

    def render_frame(self, sim: Simulator, i: int) -> np.ndarray:
        """One bar per state, scaled to its bound: the truth filled, the estimate outlined."""
        n = self.plant.n_states
        vp = Viewport(-1.1, 1.1, -0.5, n - 0.5, 400, max(120, 40 * n))
        canvas = vp.canvas((255, 255, 255))
        for k in range(n):
            y = n - 1 - k
            v = float(np.clip(sim.x[i, k] / self.state_high[k], -1, 1))
            e = float(np.clip(sim.x_hat[i, k] / self.state_high[k], -1, 1))
            fill_rect(canvas, vp, (v / 2, y), (abs(v) + 1e-3, 0.5), (70, 110, 200))
            outline_rect(canvas, vp, (e / 2, y), (abs(e) + 1e-3, 0.7), (220, 60, 40))
        return canvas


class PlantEnv(AFOEnv):
    """Any plant of the paper's class, regulated to zero, seen through its observer.

    ## Description
    The plant given by ``plant`` (a :class:`~afo_gym.plants.base.PlantSpec` or a registered
    name) starts at ``x0`` (± ``init_state_std``) with the observer at ``x_hat0``; its
    default observer design (``PlantSpec.default_observer``, overridable by the observer
    keywords) estimates the state from y = the first state of each chain; the agent sees ONLY
    the estimates.  The exogenous input is zero.  ``method=None`` integrates by RK4, or by
    IMEX where κ is stiff or non-smooth; ``dt=None``: one step per control period, refined to
    the method's stable step.

    ## Action Space
    ``Box(-1, 1, (n_inputs,), float32)``, scaled by ``max_force``; clipped, NaN/inf raise.

    ## Observation Space
    ``Box(-state_high, state_high, (n_states,), float32)``: x̂ (``observe="estimate"``) or
    x (``"true"``); y, the first state of each chain (``"measurement"``), in a Box of those
    states' bounds.  An estimate beyond the bounds counts as a
    diverged observer.

    ## Rewards
    r = −Σ_i w_state_i x_i² − w_effort Σ a² (weights in [0, 1e6]), terms in
    ``info["reward_state"]``, ``info["reward_effort"]``, the sum in
    ``info["reward_total"]``; the step that terminates the episode is charged
    ``termination_penalty`` per step it skips (of ``horizon``: as for the half-car), once
    (stepped on without a reset, the episode stays terminated with no further penalty);
    finite always (saturated at ±1e300, which ends the episode).

    ## Starting State
    x(0) = ``x0`` + N(0, ``init_state_std``²), x̂(0) = ``x_hat0``, θ(0) = 0.

    ## Episode End
    Terminated when |x_i| > ``max_state`` (default ``state_high``) or the observer diverges;
    truncated after ``max_episode_steps`` (registered: 1000).

    ## Arguments
    ``plant``, ``params`` (the plant's parameter dataclass), ``control_period`` (0.01 s),
    ``episode_time`` (10 s, at most 1e6), ``x0``, ``x_hat0`` (within ±1e6),
    ``init_state_std``, ``state_high``, ``max_state`` (in (0, 1e6]), ``w_state``,
    ``w_effort``, and the common ones (ranges in :class:`~afo_gym.envs.batch.EnvSettings`):
    ``observe``, ``dt``, ``method``, ``max_force`` (1), ``noise_std``,
    ``termination_penalty``, ``horizon`` (default: ``episode_time`` / ``control_period``),
    the observer's ``kappa``, ``k``, ``mu``, ``k_o``, ``eps0``,
    ``p``, ``c1``, ``c2``, ``sigma``, ``adaptation``.  An unknown name raises
    ``UnexpectedKeywordError`` (a ``TypeError`` and a ``ValueError``); ``reset``'s ``info``
    has a step's keys (the reward terms 0); ``metadata["render_fps"]`` is
    1/``control_period``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}
    settings_cls = PlantSettings
    task_cls = PlantTask
