"""The batched episode core shared by the single envs and the vector envs.

An :class:`EpisodeBatch` owns one :class:`afo_gym.sim.Simulator` of ``n`` elements, one
random generator per element (so element i of a vector env seeded with s behaves exactly like
a single env seeded with s + i), and the episode logic of a :class:`Task`: initial conditions,
exogenous input, reward, envelope, observation.  The single env is a batch of one.

A control step is ONE compiled call (:func:`_step_range`): the actions are clipped and
scaled, the simulator's core integrates the substeps, the task's reward kernel fills its
``info`` columns, and the common columns, termination flags and observations follow.  The
task's kernel is a plug-in like a plant's (:mod:`afo_gym.plugins`): a :class:`Task` subclass
names it in its ``kernel`` attribute,

    kernel(t, x, u, w, p, action, tp, ref, out)

with t the time at the end of the control period, x the true state, u the applied input, w
the exogenous input now, p the plant's parameters, action the clipped normalised action, tp
the task's parameter vector (:attr:`Task.params`); it writes the reference state ``ref``
(observations are x̂ − ref; zeros for regulation) and the task's columns ``out`` (its
``columns``, which hold "reward_total" and "envelope", 1.0 where the plant left its
envelope).

Guarantees of every step, documented in each env: ``info`` and the reward are finite (a value
that overflows is saturated at ±:data:`INFO_LIMIT` and ends the episode as if the plant had
left its envelope); the termination penalty is charged once, on the step that ends the
episode: an episode stepped on after it terminated (no reset) keeps ``terminated`` True, and
its reward is its terms alone (``reward_termination`` 0); a rejected step (a non-finite,
complex or non-numeric action, a wrong shape) changes nothing, random draws included.
:meth:`EpisodeBatch.evaluate` fills the same table at the current state without stepping
(what ``reset`` returns as ``info``: the reward terms 0, the force 0).

Sizes are bounded before anything is allocated: at most :data:`MAX_SUBSTEPS` integration
steps per control period (:func:`resolve_step`), :data:`MAX_TABLE_POINTS` rows of an
element's exogenous-input table and :data:`MAX_BATCH_BYTES` for a batch's tables and
observer state (:func:`check_batch_size`); beyond, a ``ValueError`` says why and what to
change.
"""

from __future__ import annotations

import functools
import operator
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, ClassVar, TypeVar

import numba
import numpy as np
from gymnasium.utils import seeding
from numba import njit, prange
from numba.extending import overload

from afo_gym import plugins
from afo_gym._checks import (
    all_finite,
    check_choice,
    check_int,
    check_keywords,
    check_number,
    is_sequence,
)
from afo_gym.bundle import bundle
from afo_gym.control import Controller
from afo_gym.integrators import METHODS
from afo_gym.observer import DesignSettings, ObserverConfig
from afo_gym.plants.base import PlantSpec
from afo_gym.sim import Simulator, Status, _advance_range, output_index

OBSERVE_MODES = ("estimate", "measurement", "true")
# Kinds of ``info`` entries: arrays, and scalars (float, int or bool).
_VEC, _FLOAT, _INT, _BOOL = range(4)
_HOLD = Controller.hold()
#: dtype kinds an action may have (float, signed and unsigned int): no bool, complex, str.
REAL_KINDS = "fiu"
#: A value of ``info`` or a reward that would overflow is saturated at ± this.
INFO_LIMIT = 1e300
#: Upper bounds of the common settings (module docstring of each env): force scale (N),
#: noise (units of y), initial-state spread (multiples of the env's scales), weights and
#: penalties, the control period (s); the observer's settings: :class:`DesignSettings`.
MAX_FORCE, MAX_NOISE_STD, MAX_INIT_STATE_STD, MAX_WEIGHT = 1e7, 1e3, 100.0, 1e6
MAX_CONTROL_PERIOD = 1.0
#: The shortest control period (s) of an env or a wrapper (shorter: a ValueError).
MIN_CONTROL_PERIOD = 1e-6

_S = TypeVar("_S")


def settings_dataclass(cls: type[_S]) -> type[_S]:
    """``@dataclass(frozen=True)`` whose constructor rejects an unknown keyword with
    :class:`~afo_gym._checks.UnexpectedKeywordError` (a TypeError and a ValueError)."""
    cls = dataclass(frozen=True)(cls)
    init, names, owner = cls.__init__, [f.name for f in fields(cls)], cls.__name__

    @functools.wraps(init)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
        check_keywords(owner, kwargs, names)
        init(self, *args, **kwargs)

    cls.__init__ = __init__  # type: ignore[method-assign]
    return cls


@settings_dataclass
class EnvSettings(DesignSettings):
    """Keyword arguments every env takes: observation, timing, force scale, noise, observer.

    The observer's design settings default to None: the plant's own design (the paper's),
    defined in one place, the plant's ``default_observer``.  Each env's settings subclass
    this, override the defaults that differ and add its own.  Ranges: ``control_period``
    in [1e-6, 1] s, ``max_force`` in (0, 1e7], ``noise_std`` in [0, 1e3],
    ``init_state_std`` in [0, 100], ``termination_penalty`` in [0, 1e6], the observer's
    ``k``, ``mu``, ``k_o``, ``eps0``, ``p``, ``c1``, ``c2``, ``sigma`` in [1e-12, 1e9] (a
    smaller ε₀, μ or k_o would underflow inside the corrective term's solve; k > 1).
    ``horizon`` (an int ≥ 1): the control steps an episode is planned for, its exogenous
    input's table (the road) and the steps a termination is charged for; None: the vector
    env's ``max_episode_steps``, else the task's default (1000).  A single env made by
    ``gym.make`` is not told its TimeLimit: for episodes longer than 1000 steps give both,
    ``gym.make(id, max_episode_steps=N, horizon=N)`` (past its horizon an env warns).
    """

    observe: str = "estimate"
    control_period: float = 0.005
    dt: float | None = None
    method: str | None = None
    max_force: float = 1.0
    noise_std: float = 0.0
    init_state_std: float = 0.0
    termination_penalty: float = 10.0
    horizon: int | None = None

    def __post_init__(self) -> None:
        check_choice("observe", self.observe, OBSERVE_MODES)
        if self.horizon is not None:
            object.__setattr__(self, "horizon", check_int("horizon", self.horizon, 1))
        if self.method is not None:
            check_choice("method", self.method, tuple(METHODS))
        period = check_number("control_period", self.control_period, MIN_CONTROL_PERIOD,
                              MAX_CONTROL_PERIOD, strict=False)
        if self.dt is not None:
            dt = check_number("dt", self.dt, 0.0, period)
            if abs(period / dt - round(period / dt)) > 1e-9:
                raise ValueError(f"control_period ({period}) must be a whole number of dt "
                                 f"({dt})")
        check_number("max_force", self.max_force, 0.0, MAX_FORCE)
        for name, high in (("noise_std", MAX_NOISE_STD), ("init_state_std", MAX_INIT_STATE_STD),
                           ("termination_penalty", MAX_WEIGHT)):
            check_number(name, getattr(self, name), 0.0, high, strict=False)
        super().__post_init__()


#: The most integration steps an env takes per control period (beyond: a clear error).
MAX_SUBSTEPS = 1000
#: The most rows of one element's exogenous-input (road) table: 2 per integration step of
#: an episode, + 3 (beyond: a clear error; 64 MiB per element for the half-car's 2 inputs).
MAX_TABLE_POINTS = 2 ** 22
#: The most bytes of a batch's exogenous-input tables and observer state (θ's rules) together.
MAX_BATCH_BYTES = 2 ** 32


def resolve_step(settings: Any, observer: ObserverConfig, default_dt: float
                 ) -> tuple[str, float, int]:
    """(method, dt, substeps per control period) of an env.

    ``method=None`` (the default) picks the integrator the corrective term needs: ``"imex"``
    (the output injection implicit) when κ is non-smooth or stiffer than RK4 can take at the
    step (:meth:`~afo_gym.observer.ObserverConfig.stable_step` below it), ``"rk4"``
    otherwise.  ``dt=None`` takes ``default_dt`` (at most the control period), refined to the
    chosen method's stable step; the step is rounded so that a whole number of steps fills
    the control period.
    """
    period = settings.control_period
    dt = min(default_dt, period) if settings.dt is None else settings.dt
    method = settings.method
    if method is None:
        stiff = observer.variant.kind == "sliding, non-smooth" or observer.stable_step() < dt
        method = "imex" if stiff else "rk4"
    if settings.dt is None:
        dt = min(dt, observer.stable_step(method))
    substeps = max(1, int(np.ceil(period / dt - 1e-9)))
    if substeps > MAX_SUBSTEPS:
        cause = "dt" if settings.dt is not None else (
            "the observer (its stable step)" if method == "imex" or settings.method
            else "κ's slope")
        fix = "a larger dt or a shorter control_period" if settings.dt is not None else (
            "lower k" if method == "imex" else "lower k (or κ's slope), or method='imex'")
        raise ValueError(f"{cause} needs a step of {dt:.3g} s with method={method!r}: "
                         f"{substeps:.3g} steps per control period of {period:g} s, more "
                         f"than MAX_SUBSTEPS = {MAX_SUBSTEPS}; use {fix}")
    return method, period / substeps, substeps


def observer_bytes(n_subsystems: int, n_rules: int, n_active: int) -> int:
    """Bytes of one element's observer state: θ on every rule and on the active ones, for
    each subsystem's lane (part of :data:`MAX_BATCH_BYTES`)."""
    lanes = -(-n_subsystems // 4) * 4
    return 8 * lanes * (n_rules + n_active)


def check_batch_size(task: Task, n: int, horizon: int) -> None:
    """Raise ``ValueError`` (why, and what to change) if ``n`` episodes of ``horizon`` control
    steps of ``task`` need more than :data:`MAX_TABLE_POINTS` rows of exogenous input per
    element or :data:`MAX_BATCH_BYTES` in all."""
    nw = task.plant.n_exogenous
    points = task.table_points(horizon) if nw else 1
    if points > MAX_TABLE_POINTS:
        raise ValueError(
            f"an episode of {horizon} control steps × {task.substeps} integration steps needs "
            f"{points:.3g} rows of exogenous input (2 per step + 3) per element, more than "
            f"MAX_TABLE_POINTS = {MAX_TABLE_POINTS}; use a longer control_period or dt (fewer "
            f"steps), a lower k, or a shorter episode (max_episode_steps)")
    obs = task.observer
    per = 8 * points * nw + observer_bytes(obs.n_subsystems, obs.grid.n_rules,
                                           obs.grid.n_active)
    if n * per > MAX_BATCH_BYTES:
        raise ValueError(
            f"{n} elements need {n * per / 2 ** 30:.3g} GiB ({per / 2 ** 20:.3g} MiB each: "
            f"{points} rows of exogenous input, θ on {obs.grid.n_rules} rules), more than "
            f"MAX_BATCH_BYTES = {MAX_BATCH_BYTES / 2 ** 30:g} GiB; use fewer elements "
            f"(num_envs), fewer steps per episode or fewer rules")


def check_actions(name: str, action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` of ``shape`` ((n, m), or (m,) for one) as a C float64 batch (n, m) (one
    row for (m,)), or ValueError naming ``name``: not an array of real numbers (complex,
    str, bool, object: :data:`REAL_KINDS`), another shape (a scalar for (1,), a batch of
    one for (m,)) or a non-finite value."""
    try:
        a = np.asarray(action)
    except (TypeError, ValueError):  # a ragged list
        raise ValueError(f"{name} must be an array of real numbers, got {action!r}") from None
    if a.dtype.kind not in REAL_KINDS:
        raise ValueError(f"{name} must be real numbers, got dtype {a.dtype}")
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    a = a.astype(np.float64, order="C", copy=False)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if not all_finite(a):
        raise ValueError(f"{name} must be finite, got {a}")
    return a


#: The range of a plant-mismatch factor (a mass scale).
SCALE_RANGE = (0.1, 10.0)


def scale_range(name: str, value: Any) -> tuple[float, float]:
    """A plant-mismatch factor given as a number or a (lo, hi) range in [0.1, 10],
    validated."""
    pair = tuple(value) if is_sequence(value) else (value, value)
    if len(pair) != 2:
        raise ValueError(f"{name} must be a number or (lo, hi), got {value!r}")
    lo, hi = (check_number(name, v, SCALE_RANGE[0], SCALE_RANGE[1], strict=False)
              for v in pair)
    if lo > hi:
        raise ValueError(f"{name} must have lo <= hi, got {value!r}")
    return lo, hi


def draw_scale(rng: np.random.Generator, name: str, value: Any) -> float:
    """The factor of one episode: fixed, or uniform on the (lo, hi) range."""
    lo, hi = scale_range(name, value)
    return lo if lo == hi else float(rng.uniform(lo, hi))


def settings_from_kwargs(cls: type, kwargs: dict[str, Any], owner: str | None = None) -> Any:
    """Build the frozen settings dataclass ``cls``; an unknown name raises
    :class:`~afo_gym._checks.UnexpectedKeywordError` naming ``owner`` (default: ``cls``)."""
    check_keywords(owner or cls.__name__, kwargs, [f.name for f in fields(cls)])
    return cls(**kwargs)


@dataclass(frozen=True)
class Episode:
    """What a task draws for one episode of one element."""

    x0: np.ndarray
    x_hat0: np.ndarray
    road: np.ndarray  # (T, n_exogenous) on the dt/2 grid
    plant_params: np.ndarray


def task_evaluate(tag, t, x, u, w, p, action, tp, ref, out):  # pragma: no cover
    """The reward kernel of the task named by ``tag`` (module docstring)."""
    raise TypeError("task_evaluate is only callable from compiled code")


@overload(task_evaluate, jit_options={"_nrt": False})
def _task_evaluate(tag, t, x, u, w, p, action, tp, ref, out):
    task = plugins.lookup(tag, "task")
    if task is not None:
        fn = task.kernel
        return lambda tag, t, x, u, w, p, action, tp, ref, out: fn(t, x, u, w, p, action, tp,
                                                                   ref, out)
    return None


class Task(ABC):
    """Plant-specific episode logic: initial state, exogenous input, reward, limits, metrics.

    A subclass sets the class attributes ``kernel`` (its jitted reward kernel) and
    ``columns``; the instance attributes below in ``__init__``.
    """

    kernel: ClassVar[Callable[..., None]]
    #: Named columns of the kernel's output: name → (start, stop); "reward_total" and "envelope".
    columns: ClassVar[dict[str, tuple[int, int]]]
    tag: ClassVar[plugins.Tag]

    plant: PlantSpec
    nominal_params: Any
    observer: ObserverConfig
    observe: str
    dt: float
    method: str
    substeps: int
    max_force: np.ndarray
    noise_std: float
    state_high: np.ndarray  # bounds of x̂ (and of the observation); beyond: diverged
    termination_penalty: float  # reward per control step an early termination skips
    default_horizon: int
    params: np.ndarray  # the kernel's parameter vector tp

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "kernel" in cls.__dict__:
            cls.kernel = staticmethod(cls.__dict__["kernel"])
            cls.tag = plugins.register("task", f"{cls.__module__}.{cls.__qualname__}", cls,
                                       cls.kernel)

    @abstractmethod
    def sample_episode(self, rng: np.random.Generator, horizon: int) -> Episode:
        """Initial conditions, exogenous input table and true plant parameters."""

    def table_points(self, horizon: int) -> int:
        """Rows of the exogenous-input table of an episode of ``horizon`` control steps (on
        the dt/2 grid: 2 per integration step, + 3); 1 for a constant input."""
        return 2 * horizon * self.substeps + 3

    def reference(self, t: np.ndarray) -> np.ndarray:
        """The reference state at times ``t`` (n,), (n, n_states): zeros (regulation)."""
        return np.zeros((len(t), self.plant.n_states))

    @abstractmethod
    def render_frame(self, sim: Simulator, i: int) -> np.ndarray:
        """An RGB frame (H, W, 3) of element ``i``: the truth filled, the estimate outlined."""

    #: What the evaluation harness records per step (``info`` keys) and reports.
    metric_signals: ClassVar[tuple[str, ...]] = ("state", "force", "estimation_error",
                                                 "observer_diverged", "reward_total")

    @property
    def error_scales(self) -> np.ndarray:
        """Per-state scales of the normalised estimation error (1 ≈ as large as the signal)."""
        return np.ones(self.plant.n_states)

    def episode_metrics(self, signals: dict[str, np.ndarray], control_period: float
                        ) -> dict[str, Any]:
        """Task-specific metrics of one episode's finite ``signals`` (per step)."""
        return {}

    @property
    def n_outputs(self) -> int:
        return self.observer.n_subsystems

    @property
    def obs_high(self) -> np.ndarray:
        if self.observe == "measurement":
            return self.state_high[self.plant.output_index]
        return self.state_high


class TaskAccess:
    """What controllers read from an env (single or vector): nominal plant, force scale."""

    task: Task

    @property
    def nominal_params(self) -> Any:
        """The plant's nominal parameters (what a model-based controller should use)."""
        return self.task.nominal_params

    @property
    def max_force(self) -> np.ndarray:
        """Force (N) of a unit action, per input."""
        return self.task.max_force


# Common info columns, in order, before the task's: name, width (None: per state, input or
# output), kind.
_COMMON = (("state", "x", _VEC), ("measurement", "y", _VEC), ("estimation_error", "x", _VEC),
           ("force", "u", _VEC), ("t", 1, _FLOAT), ("theta_norm", 1, _FLOAT),
           ("n_clipped", 1, _INT), ("clip_count", 1, _INT), ("observer_diverged", 1, _BOOL),
           ("out_of_envelope", 1, _BOOL), ("reward_termination", 1, _FLOAT))


class EpisodeBatch:
    """``n`` episodes of a :class:`Task` stepped together by one simulator."""

    def __init__(self, task: Task, n: int, horizon: int | None = None) -> None:
        self.task = task
        self.n = int(n)
        self.horizon = int(horizon or task.default_horizon)
        # Roads cover at least the default horizon, so that a vector env with a shorter
        # max_episode_steps draws the same roads as single envs (Gymnasium 1.x does not tell
        # an env made by gym.make its TimeLimit; a single env assumes the default).
        self._road_horizon = max(self.horizon, task.default_horizon)
        check_batch_size(task, self.n, self._road_horizon)
        self.sim = Simulator(task.plant, task.observer, self.n, task.dt, task.method)
        drawn = [seeding.np_random(None) for _ in range(n)]
        #: Each element's generator and the seed it was made from (``np_random_seed``).
        self.rngs: list[np.random.Generator] = [rng for rng, _ in drawn]
        self.seeds: list[int] = [int(s) for _, s in drawn]
        nx, ny, nu = task.plant.n_states, task.n_outputs, task.plant.n_inputs
        self.steps = np.zeros(self.n, np.int64)
        self.clip_count = np.zeros(self.n, np.int64)
        self.measurement = np.zeros((self.n, ny))
        self.reference = np.zeros((self.n, nx))
        #: Whether each element's episode has terminated (until its next reset).
        self.ended = np.zeros(self.n, bool)
        #: Whether each element has been reset at least once (stepping needs it).
        self.started = np.zeros(self.n, bool)
        self._force = np.zeros((self.n, nu))
        self._clipped = np.zeros((self.n, nu))
        self._noise = np.zeros((task.substeps, self.n, ny))
        self._all = np.ones(self.n, bool)
        self._none = np.zeros(self.n, bool)
        self._zero_action = np.zeros((self.n, nu))
        self._stats = (np.zeros(self.n), np.zeros((self.n, task.observer.n_subsystems)))
        # Scratch of the step kernel: no records, the exogenous input per thread.
        self._scratch = (np.zeros((0, self.n, 0)),
                         np.zeros((self.sim._work[0].shape[0], task.plant.n_exogenous)))
        self.observation_space_dim = task.obs_high.size
        widths = {"x": nx, "y": ny, "u": nu}
        #: (name, first column, last column + 1, kind) of every ``info`` entry.
        self._layout: list[tuple[str, int, int, int]] = []
        c = 0
        for name, width, kind in _COMMON:
            width = widths.get(width, width)
            self._layout.append((name, c, c + width, kind))
            c += width
        self._c_task = c
        self._layout += [(name, c + lo, c + hi, _VEC if hi > lo + 1 else _FLOAT)
                         for name, (lo, hi) in task.columns.items() if name != "envelope"]
        self._width = c + max(hi for _, hi in task.columns.values())
        # The reward columns (terms, total, termination): 0 in a table of no step.
        self._reward_cols = np.array([j for name, lo, hi, _ in self._layout
                                      if name.startswith("reward") for j in range(lo, hi)])
        # What _step_range reads besides the simulator: the task's constants, the episode's.
        self._task_args = (task.params, np.asarray(task.max_force, dtype=float),
                           np.asarray(task.state_high, dtype=float),
                           np.asarray(task.obs_high, dtype=float),
                           np.array([c, c + task.columns["reward_total"][0],
                                     c + task.columns["envelope"][0],
                                     OBSERVE_MODES.index(task.observe), self.horizon],
                                    np.int64),
                           float(task.termination_penalty))
        self._episode = (self.steps, self.clip_count, self.measurement, self.reference,
                         self._force, self._clipped, self.ended)
        self._c_reward = self._task_args[4][1]
        self._action_shape = (self.n, task.plant.n_inputs)
        # The step kernel, its thread split and its arguments that change only at a reset.
        self._threads = numba.get_num_threads() if self.sim.parallel else 0
        self._bundle: Any = None
        self._bound: tuple = ()  # the simulator's arrays the bundle holds
        self._kernel: Any = None  # the step's compiled entry point, found on the first step
        # info of one row (or of the batch, through table.T): one itemgetter over the row,
        # then the int and bool entries typed (by position in its result).
        self._row_names = [name for name, *_ in self._layout]
        self._row_get = operator.itemgetter(*(slice(lo, hi) if kind == _VEC else lo
                                              for _, lo, hi, kind in self._layout))
        self._row_typed = [(j, kind == _BOOL) for j, (*_, kind) in enumerate(self._layout)
                           if kind in (_INT, _BOOL)]
        self._vectors = [j for j, (*_, kind) in enumerate(self._layout) if kind == _VEC]

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (and deep-copied) without the compiled step's bundle, which holds this
        batch's arrays, and its entry point: a copy binds and finds its own on its first
        step."""
        return {**self.__dict__, "_bundle": None, "_bound": (), "_kernel": None}

    def seed(self, i: int, seed: int | None) -> None:
        rng, used = seeding.np_random(seed)
        self.rngs[i], self.seeds[i] = rng, int(used)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start new episodes for the elements in ``mask`` (all by default); :meth:`evaluate`
        gives their observations and ``info`` table."""
        sel = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        if sel.size:
            eps = [self.task.sample_episode(self.rngs[i], self._road_horizon) for i in sel]
            length = max(e.road.shape[0] for e in eps)
            road = np.stack([e.road if e.road.shape[0] == length else
                             np.concatenate([e.road, np.repeat(e.road[-1:], length
                                                               - e.road.shape[0], 0)])
                             for e in eps])
            m = np.zeros(self.n, bool)
            m[sel] = True
            self.sim.reset(np.stack([e.x0 for e in eps]), np.stack([e.x_hat0 for e in eps]),
                           road=road, mask=m, plant_params=np.stack([e.plant_params
                                                                     for e in eps]))
            self.steps[sel] = 0
            self.clip_count[sel] = 0
            self.ended[sel] = False
            self.started[sel] = True
            self.measurement[sel] = self.sim.outputs[sel]
            self.reference[sel] = self.task.reference(self.sim.t[sel])
            if self._bundle is not None and self.sim.replaced_since(self._bound):
                self._bundle = None  # an array was replaced (a longer road grew the table)

    def check_action(self, action: Any) -> np.ndarray:
        """``action`` as a C float64 array of shape (n, m), or ValueError
        (:func:`check_actions`)."""
        return check_actions("actions", action, self._action_shape)

    def step(self, action: np.ndarray, active: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Apply normalised actions (n, m) for one control period to the ``active`` elements.

        Returns (obs, reward, terminated, table): ``table`` (n, n_columns) is a fresh array
        whose named columns (:meth:`info`) make up ``info``.  A rejected action raises
        ``ValueError`` and changes nothing.
        """
        a = np.asarray(action)
        if a.dtype != np.float64:
            if a.dtype.kind not in REAL_KINDS:
                raise ValueError(f"action must be real numbers, got dtype {a.dtype}")
            a = a.astype(np.float64)
        if a.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape}, got {a.shape}")
        if not a.flags.c_contiguous:
            a = np.ascontiguousarray(a)
        act = self._all if active is None else np.ascontiguousarray(active, dtype=bool)
        task = self.task
        if task.noise_std > 0:  # checked before the draws, so that a rejected step draws none
            if not np.isfinite(a).all():
                raise ValueError(f"action must be finite, got {a}")
            for i in np.flatnonzero(act):
                self._noise[:, i] = self.rngs[i].normal(0.0, task.noise_std,
                                                        (task.substeps, task.n_outputs))
        obs, terminated, table, ok = self._run(a, act, task.substeps)
        if not ok:
            raise ValueError(f"action must be finite, got {a}")
        return obs, table[:, self._c_reward], terminated, table

    def evaluate(self) -> tuple[np.ndarray, np.ndarray]:
        """(obs, table) of every element at its current state, without stepping: what the
        task's kernel and the common columns give there with a zero force, the reward
        columns 0 (no step was taken).  Nothing changes."""
        obs, _, table, _ = self._run(self._zero_action, self._none, 0)
        table[:, self._reward_cols] = 0.0
        return obs, table

    def _run(self, a: np.ndarray, act: np.ndarray, substeps: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """One call of the compiled step (``substeps`` 0: no integration) on this batch."""
        sim = self.sim
        if self._bundle is None:  # (again after a reset that replaced an array)
            model, state = sim.model_args(), sim.state_args()
            self._bound = model + state
            self._bundle = bundle(
                (sim.plant.tag, self.task.tag, _HOLD.spec.tag),
                (model, state, self._stats, self._scratch, sim._work),
                (self._force, self._noise, self._episode, self._task_args))
        table = np.empty((self.n, self._width))
        obs = np.empty((self.n, self.observation_space_dim), np.float32)
        terminated = np.empty(self.n, bool)
        args = (self._bundle, substeps, a, act, table, obs, terminated)
        if self._threads:
            if self._kernel is None:
                self._kernel = sim.kernel(("step", self._threads), _step_bundle_parallel,
                                          self._threads, *args)
            ok = self._kernel(self._threads, *args)
        else:
            if self._kernel is None:
                self._kernel = sim.kernel(("step",), _step_bundle, *args)
            ok = self._kernel(*args)
        return obs, terminated, table, ok

    @property
    def info_names(self) -> list[str]:
        """The keys of :meth:`info`."""
        return [name for name, *_ in self._layout]

    def info(self, table: np.ndarray, row: int | None = None) -> dict[str, Any]:
        """``info`` from a step's table: arrays over the batch, or numpy values of one
        ``row`` (vectors are views of the row; float64, int64 and bool scalars)."""
        if row is not None:
            values = list(self._row_get(table[row]))
            for j, is_bool in self._row_typed:  # (np.int64 of a Python int: twice as fast)
                values[j] = values[j] > 0 if is_bool else np.int64(int(values[j]))
            return dict(zip(self._row_names, values))  # noqa: B905 (same length by construction)
        columns = list(self._row_get(table.T))  # (the same getter: rows of table.T)
        for j in self._vectors:
            columns[j] = columns[j].T
        for j, is_bool in self._row_typed:
            columns[j] = columns[j] > 0 if is_bool else columns[j].astype(np.int64)
        return dict(zip(self._row_names, columns))  # noqa: B905 (same length by construction)


# ---------------------------------------------------------------------------------------------
# The compiled control step


@njit(cache=True, _nrt=False)
def _saturate(row, n):
    """Replace the non-finite values of ``row[:n]`` by ±INFO_LIMIT (NaN: −); whether any
    was."""
    bad = False
    for j in range(n):
        v = row[j]
        if not np.isfinite(v):
            bad = True
            row[j] = INFO_LIMIT if v > 0 else -INFO_LIMIT
    return bad


@njit(cache=True, _nrt=False)
def _step_range(b0, b1, chunk, plant_tag, task_tag, ctrl_tag, model, state, inputs, stats,
                substeps, action, episode, task_args, out, scratch):
    """One control step of elements b0..b1-1: actions, the core, the task's kernel, the
    common ``info`` columns, termination and observations (module docstring).  ``chunk``
    picks the thread's row of the exogenous-input scratch.  Inactive elements are not
    integrated; their row is evaluated at their state (no penalty, no termination)."""
    steps, clip_count, measurement, ref, force, clipped, ended = episode
    tp, max_force, state_high, obs_high, cols, penalty_rate = task_args
    table, obs, terminated = out
    no_rec, w_rows = scratch
    active = inputs[2]
    noise = inputs[1]
    x, xh, u, aux, status = state[0], state[1], state[2], state[3], state[4]
    road, road_pos, pp = state[9], state[5], model[2]
    out_idx = output_index(model[0], model[6].shape[0])
    nx, ny, nu = x.shape[1], measurement.shape[1], force.shape[1]
    c_task, c_reward, c_envelope, obs_mode, horizon = cols[0], cols[1], cols[2], cols[3], \
        cols[4]
    for bi in range(b0, b1):  # clip, scale and count the actions
        n = 0
        for j in range(nu):
            c = min(max(action[bi, j], -1.0), 1.0)
            n += c != action[bi, j]
            clipped[bi, j] = c
            force[bi, j] = c * max_force[j]
        if active[bi]:
            steps[bi] += 1
            clip_count[bi] += n
        else:
            n = 0
        table[bi, c_task - 5] = n
        table[bi, c_task - 4] = clip_count[bi]
    _advance_range(b0, b1, plant_tag, ctrl_tag, model, state, inputs,
                   (no_rec, stats[0], stats[1]), substeps, 0)
    w = w_rows[chunk]
    for bi in range(b0, b1):
        pos = min(road_pos[bi], road.shape[1] - 1)  # the exogenous input now
        for j in range(w.shape[0]):
            w[j] = road[bi, pos, j]
        row = table[bi]
        task_evaluate(task_tag, aux[bi, 0], x[bi], u[bi], w, pp[bi], clipped[bi], tp, ref[bi],
                      row[c_task:])
        if active[bi]:
            for k in range(ny):
                measurement[bi, k] = x[bi, out_idx[k]] + noise[substeps - 1, bi, k]
        beyond = False
        for i in range(nx):
            row[i] = x[bi, i]
            row[nx + ny + i] = xh[bi, i] - x[bi, i]
            beyond = beyond or not abs(xh[bi, i]) <= state_high[i]
        for k in range(ny):
            row[nx + k] = measurement[bi, k]
        c = 2 * nx + ny
        for j in range(nu):
            row[c + j] = force[bi, j]
        c += nu
        row[c] = aux[bi, 0]
        row[c + 1] = stats[0][bi]
        row[c + 4] = 0.0
        row[c + 5] = 0.0
        row[c + 6] = 0.0
        overflow = _saturate(row, row.shape[0])
        observer_bad = status[bi] == Status.OBSERVER_DIVERGED or \
            status[bi] == Status.SOLVE_FAILED or beyond
        row[c + 4] = 1.0 if observer_bad else 0.0
        plant_bad = (status[bi] == Status.PLANT_DIVERGED and not observer_bad) \
            or row[c_envelope] > 0 or (overflow and not observer_bad)
        row[c + 5] = 1.0 if plant_bad else 0.0
        now = observer_bad or plant_bad
        if active[bi]:
            if now and not ended[bi]:  # the step that ends the episode: the penalty, once
                penalty = -penalty_rate * max(horizon - steps[bi], 0)
                row[c + 6] = penalty
                row[c_reward] = max(row[c_reward] + penalty, -INFO_LIMIT)
                ended[bi] = True
            terminated[bi] = ended[bi]
        else:
            terminated[bi] = now
        for i in range(obs.shape[1]):
            if obs_mode == 0:
                v = xh[bi, i] - ref[bi, i]
            elif obs_mode == 1:
                v = measurement[bi, i] - ref[bi, out_idx[i]]
            else:
                v = x[bi, i] - ref[bi, i]
            obs[bi, i] = min(max(v, -obs_high[i]), obs_high[i])


@njit(cache=True, _nrt=False)
def _step_serial(plant_tag, task_tag, ctrl_tag, model, state, inputs, stats, substeps, action,
                 episode, task_args, out, scratch):
    """:func:`_step_range` over the whole batch; False (nothing changed) if an action is not
    finite."""
    if not all_finite(action):
        return False
    _step_range(0, action.shape[0], 0, plant_tag, task_tag, ctrl_tag, model, state, inputs,
                stats, substeps, action, episode, task_args, out, scratch)
    return True


@njit(cache=True)
def _step_bundle(b, substeps, action, active, table, obs, terminated):
    """:func:`_step_serial` with the fixed arguments from the bundle ``b``
    (:mod:`afo_gym.bundle`)."""
    tags, sim, front = b.tags, b.sim, b.front
    return _step_serial(tags[0], tags[1], tags[2], sim[0], sim[1], (front[0], front[1], active),
                        sim[2], substeps, action, front[2], front[3], (table, obs, terminated),
                        sim[3])


@njit(cache=True)
def _step_bundle_parallel(threads, b, substeps, action, active, table, obs, terminated):
    """:func:`_step_parallel` over ``threads`` threads, the fixed arguments from ``b``."""
    tags, sim, front = b.tags, b.sim, b.front
    return _step_parallel(threads, tags[0], tags[1], tags[2], sim[0], sim[1],
                          (front[0], front[1], active), sim[2], substeps, action, front[2],
                          front[3], (table, obs, terminated), sim[3], sim[4])


@njit(cache=True, parallel=True, _nrt=False)
def _step_parallel(n_chunks, plant_tag, task_tag, ctrl_tag, model, state, inputs, stats,
                   substeps, action, episode, task_args, out, scratch, work):
    """:func:`_step_serial` with the batch split over ``n_chunks`` threads, each with its own
    scratch row of ``work`` = (wf, wi)."""
    if not all_finite(action):
        return False
    n = action.shape[0]
    for c in prange(n_chunks):
        _step_range(c * n // n_chunks, (c + 1) * n // n_chunks, c, plant_tag, task_tag,
                    ctrl_tag, model, state[:10] + (work[0][c], work[1][c]), inputs, stats,
                    substeps, action, episode, task_args, out, scratch)
    return True
