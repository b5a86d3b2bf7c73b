"""The batched episode core shared by the single envs and the vector envs.

An :class:`EpisodeBatch` owns one :class:`afo_gym.sim.Simulator` of ``n``
elements, one random generator per element (so element i of a vector env seeded
with s behaves exactly like a single env seeded with s + i), and the episode
logic of a :class:`Task`: initial conditions, road/reference, reward, envelope,
observation.  The single env is a batch of one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numba import njit

from afo_gym._checks import check_choice, check_number
from afo_gym.observer import ObserverConfig
from afo_gym.sim import METHODS, PlantModel, Simulator

OBSERVE_MODES = ("estimate", "measurement", "true")
# Kinds of ``info`` entries: arrays, and scalars converted to float, int or bool.
_VEC, _FLOAT, _INT, _BOOL = range(4)
_SCALAR = {_FLOAT: float, _INT: int, _BOOL: bool}


@dataclass(frozen=True)
class EnvSettings:
    """Keyword arguments every env takes: observation, timing, force scale, noise, observer.

    Each env's settings subclass this, override the defaults that differ and add its own.
    """

    observe: str = "estimate"
    control_period: float = 0.005
    dt: float | None = None
    method: str = "rk4"
    max_force: float = 1.0
    noise_std: float = 0.0
    init_state_std: float = 0.0
    termination_penalty: float = 10.0
    kappa: str = "T1.1"
    k: float = 2.0
    mu: float = 1.0
    k_o: float = 1000.0
    eps0: float = 0.1
    p: float = 0.5
    c1: float = 8.0
    c2: float = 120.0
    sigma: float = 0.3
    adaptation: bool = True

    def __post_init__(self) -> None:
        check_choice("observe", self.observe, OBSERVE_MODES)
        check_choice("method", self.method, tuple(METHODS))
        period = check_number("control_period", self.control_period, 0.0)
        if self.dt is not None:
            dt = check_number("dt", self.dt, 0.0, period)
            if abs(period / dt - round(period / dt)) > 1e-9:
                raise ValueError(f"control_period ({period}) must be a whole number of dt "
                                 f"({dt})")
        check_number("max_force", self.max_force, 0.0)
        for name in ("noise_std", "init_state_std", "termination_penalty"):
            check_number(name, getattr(self, name), 0.0, strict=False)

    def observer_kwargs(self) -> dict[str, Any]:
        """The :class:`~afo_gym.observer.ObserverConfig` settings among these (validated there)."""
        own = {f.name for f in fields(self)}
        return {n: getattr(self, n) for n in ObserverConfig.design_names() if n in own}


def resolve_step(settings: Any, observer: ObserverConfig, default_dt: float) -> tuple[float, int]:
    """(dt, substeps per control period).  ``dt=None`` picks ``default_dt``, refined to the
    observer's :meth:`~afo_gym.observer.ObserverConfig.stable_step` for stiff corrective
    terms, rounded so that a whole number of steps fills the control period."""
    period = settings.control_period
    dt = settings.dt
    if dt is None:
        dt = min(default_dt, observer.stable_step())
    substeps = max(1, int(np.ceil(period / dt - 1e-9)))
    return period / substeps, substeps


def scale_range(name: str, value: Any) -> tuple[float, float]:
    """A plant-mismatch factor given as a number or a (lo, hi) range, validated."""
    pair = value if isinstance(value, (tuple, list)) else (value, value)
    if len(pair) != 2:
        raise ValueError(f"{name} must be a number or (lo, hi), got {value!r}")
    lo, hi = (check_number(name, v, 0.0) for v in pair)
    if lo > hi:
        raise ValueError(f"{name} must have lo <= hi, got {value!r}")
    return lo, hi


def draw_scale(rng: np.random.Generator, name: str, value: Any) -> float:
    """The factor of one episode: fixed, or uniform on the (lo, hi) range."""
    lo, hi = scale_range(name, value)
    return lo if lo == hi else float(rng.uniform(lo, hi))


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


def single_action(action: Any, m: int) -> np.ndarray:
    """A single env's action as a batch of one; a wrong shape raises ValueError."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (m,):
        raise ValueError(f"action must have shape ({m},), got {a.shape}")
    return a[None]


def settings_from_kwargs(cls: type, kwargs: dict[str, Any]) -> Any:
    """Build the frozen settings dataclass ``cls``; unknown names raise ValueError."""
    names = {f.name for f in fields(cls)}
    bad = sorted(set(kwargs) - names)
    if bad:
        raise ValueError(f"unknown keyword argument(s) {bad}; valid: {sorted(names)}")
    return cls(**kwargs)


@dataclass(frozen=True)
class Episode:
    """What a task draws for one episode of one element."""

    x0: np.ndarray
    x_hat0: np.ndarray
    road: np.ndarray  # (T, 2) on the dt/2 grid
    plant_params: np.ndarray


class Task(ABC):
    """Plant-specific episode logic (initial state, exogenous input, reward, limits)."""

    plant: PlantModel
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

    @abstractmethod
    def sample_episode(self, rng: np.random.Generator, horizon: int) -> Episode:
        """Initial conditions, road table and true plant parameters of a new episode."""

    #: Named columns of :meth:`evaluate`'s output: name → (start, stop); it must hold
    #: "reward" and "envelope" (1.0 where the plant left its envelope).
    columns: dict[str, tuple[int, int]]

    @abstractmethod
    def evaluate(self, sim: Simulator, action: np.ndarray, out: np.ndarray) -> None:
        """Write reward terms, reward, envelope flag and diagnostics into ``out`` (n, cols)."""

    def shift_observation(self, sim: Simulator, obs: np.ndarray) -> np.ndarray:
        """Hook to express the observation relative to a reference (identity here)."""
        return obs

    @abstractmethod
    def render_frame(self, sim: Simulator, i: int) -> np.ndarray:
        """An RGB frame (H, W, 3) of element ``i``: the truth filled, the estimate outlined."""

    @property
    def n_outputs(self) -> int:
        return self.observer.n_subsystems

    @property
    def obs_high(self) -> np.ndarray:
        if self.observe == "measurement":
            return self.state_high[self.plant.output_index]
        return self.state_high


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
        self.sim = Simulator(task.plant, task.observer, self.n, task.dt, task.method)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self.steps = np.zeros(self.n, np.int64)
        self.clip_count = np.zeros(self.n, np.int64)
        self.measurement = np.zeros((self.n, task.n_outputs))
        self._force = np.zeros((self.n, task.plant.n_inputs))
        self._noise = np.zeros((task.substeps, self.n, task.n_outputs))
        self._all = np.ones(self.n, bool)
        self._zero_y = np.zeros((self.n, task.n_outputs))
        self._out_idx = task.plant.output_index
        self._obs_mode = OBSERVE_MODES.index(task.observe)
        self.observation_space_dim = task.obs_high.size
        self._shifts = type(task).shift_observation is not Task.shift_observation
        nx, ny, nu = task.plant.n_states, task.n_outputs, task.plant.n_inputs
        common = [("state", nx, _VEC), ("measurement", ny, _VEC),
                  ("estimation_error", nx, _VEC), ("force", nu, _VEC), ("t", 1, _FLOAT),
                  ("theta_norm", 1, _FLOAT), ("n_clipped", 1, _INT), ("clip_count", 1, _INT),
                  ("observer_diverged", 1, _BOOL), ("out_of_envelope", 1, _BOOL),
                  ("reward_termination", 1, _FLOAT)]
        #: (name, first column, last column + 1, kind) of every ``info`` entry.
        self._layout: list[tuple[str, int, int, int]] = []
        c = 0
        for name, width, kind in common:
            self._layout.append((name, c, c + width, kind))
            c += width
        self._c_clip, self._c_task = c - 5, c
        self._layout += [(name, c + lo, c + hi, _VEC if hi > lo + 1 else _FLOAT)
                         for name, (lo, hi) in task.columns.items() if name != "envelope"]
        self._width = c + max(hi for _, hi in task.columns.values())
        # Columns _post_step fills: θ norm, termination penalty, reward, envelope flag.
        self._columns = np.array([c - 6, c - 1, c + task.columns["reward"][0],
                                  c + task.columns["envelope"][0]])

    def seed(self, i: int, seed: int | None) -> None:
        self.rngs[i] = seeding.np_random(seed)[0]

    def reset(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes for the elements in ``mask`` (all by default); returns obs."""
        sel = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        if sel.size:
            eps = [self.task.sample_episode(self.rngs[i], self._road_horizon) for i in sel]
            length = max(e.road.shape[0] for e in eps)
            road = np.stack([np.concatenate([e.road, np.repeat(e.road[-1:], length
                                                               - e.road.shape[0], 0)])
                             for e in eps])
            m = np.zeros(self.n, bool)
            m[sel] = True
            self.sim.reset(np.stack([e.x0 for e in eps]), np.stack([e.x_hat0 for e in eps]),
                           road=road, mask=m, plant_params=np.stack([e.plant_params
                                                                     for e in eps]))
            self.steps[sel] = 0
            self.clip_count[sel] = 0
            self.measurement[sel] = self.sim.outputs[sel]
        return self.observation()

    def observation(self) -> np.ndarray:
        """The observation of every element: x̂ (default), y or x, clipped to the bounds."""
        mode = self.task.observe
        src = self.sim.x_hat if mode == "estimate" else (
            self.measurement if mode == "measurement" else self.sim.x)
        high = self.task.obs_high
        return np.clip(self.task.shift_observation(self.sim, src), -high, high).astype(
            np.float32)

    def step(self, action: np.ndarray, active: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Apply normalised actions (n, m) for one control period to the ``active`` elements.

        Returns (obs, reward, terminated, table): ``table`` (n, n_columns) is a fresh array
        whose named columns (:meth:`info`) make up ``info``.
        """
        a = np.asarray(action, dtype=np.float64)
        task, sim = self.task, self.sim
        if a.shape != (self.n, task.plant.n_inputs):
            raise ValueError(f"actions must have shape {(self.n, task.plant.n_inputs)}, "
                             f"got {a.shape}")
        act = self._all if active is None else active
        table = np.empty((self.n, self._width))
        clipped = np.empty_like(a)
        if not _apply_action(a, task.max_force, act, self._force, clipped, self.clip_count,
                             self.steps, table, self._c_clip):
            raise ValueError(f"action must be finite, got {a}")
        noise = None
        if task.noise_std > 0:
            for i in np.flatnonzero(act):
                self._noise[:, i] = self.rngs[i].normal(0.0, task.noise_std,
                                                        (task.substeps, task.n_outputs))
            noise = self._noise
        sim.advance_unchecked(task.substeps, self._force, noise, act)
        task.evaluate(sim, clipped, table[:, self._c_task:])
        obs = np.empty((self.n, self.observation_space_dim), np.float32)
        terminated = np.empty(self.n, bool)
        _post_step(sim.x, sim.x_hat, sim.status, sim.aux, sim.theta_norm, self._out_idx,
                   self._zero_y if noise is None else noise[-1], act, task.state_high,
                   self._obs_mode, task.obs_high, self._force, self.measurement, self.steps,
                   self.horizon, task.termination_penalty, table, obs, self._columns,
                   terminated)
        if self._shifts:
            obs = self.observation()
        return obs, table[:, self._columns[2]], terminated, table

    @property
    def info_names(self) -> list[str]:
        """The keys of :meth:`info`."""
        return [name for name, *_ in self._layout]

    def info(self, table: np.ndarray, row: int | None = None) -> dict[str, Any]:
        """``info`` from a step's table: arrays over the batch, or scalars of one ``row``."""
        if row is not None:
            r = table[row]
            values = r.tolist()
            return {name: r[lo:hi] if kind == _VEC else _SCALAR[kind](values[lo])
                    for name, lo, hi, kind in self._layout}
        out = {}
        for name, lo, hi, kind in self._layout:
            col = table[:, lo:hi] if kind == _VEC else table[:, lo]
            out[name] = col > 0 if kind == _BOOL else (col.astype(np.int64) if kind == _INT
                                                       else col)
        return out


@njit(cache=True)
def _apply_action(a, max_force, active, force, clipped, clip_count, steps, table, c_clip):
    """Clip actions to [-1, 1], scale to forces, count clips and steps; False if not finite."""
    for bi in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not np.isfinite(a[bi, j]):
                return False
    for bi in range(a.shape[0]):
        n = 0
        for j in range(a.shape[1]):
            c = min(max(a[bi, j], -1.0), 1.0)
            n += c != a[bi, j]
            clipped[bi, j] = c
            force[bi, j] = c * max_force[j]
        if not active[bi]:
            n = 0
        else:
            steps[bi] += 1
        clip_count[bi] += n
        table[bi, c_clip] = n
        table[bi, c_clip + 1] = clip_count[bi]
    return True


@njit(cache=True)
def _post_step(x, xh, status, aux, theta_norm, out_idx, noise_y, active, state_high, obs_mode,
               obs_high, force, measurement, steps, horizon, penalty_rate, table, obs,
               columns, terminated):
    """Measurements, the common info columns, termination flags (a terminated episode is
    charged ``penalty_rate`` per step it skips: ending early must not pay) and observations."""
    nx, ny, nu = x.shape[1], out_idx.shape[0], force.shape[1]
    c_theta, c_penalty, c_reward, c_envelope = columns[0], columns[1], columns[2], columns[3]
    for bi in range(x.shape[0]):
        if active[bi]:
            for k in range(ny):
                measurement[bi, k] = x[bi, out_idx[k]] + noise_y[bi, k]
        c = 0
        beyond = False
        for i in range(nx):
            table[bi, c + i] = x[bi, i]
            table[bi, c + nx + ny + i] = xh[bi, i] - x[bi, i]
            beyond = beyond or not abs(xh[bi, i]) <= state_high[i]
        for k in range(ny):
            table[bi, nx + k] = measurement[bi, k]
        c = 2 * nx + ny
        for j in range(nu):
            table[bi, c + j] = force[bi, j]
        c += nu
        table[bi, c] = aux[bi, 0]
        table[bi, c_theta] = theta_norm[bi]
        observer_bad = status[bi] == 1 or beyond
        table[bi, c + 4] = 1.0 if observer_bad else 0.0
        plant_bad = (status[bi] == 2 and not observer_bad) or table[bi, c_envelope] > 0
        table[bi, c + 5] = 1.0 if plant_bad else 0.0
        terminated[bi] = observer_bad or plant_bad
        penalty = -penalty_rate * max(horizon - steps[bi], 0) if terminated[bi] else 0.0
        table[bi, c_penalty] = penalty
        table[bi, c_reward] += penalty
        src = xh[bi] if obs_mode == 0 else (measurement[bi] if obs_mode == 1 else x[bi])
        for i in range(obs.shape[1]):
            obs[bi, i] = min(max(src[i], -obs_high[i]), obs_high[i])
