"""A batch of sampled-data adaptive fuzzy observers on measurements from outside: the hot path.

:class:`ObserverBank` owns one :class:`~afo_gym.sim.Simulator` of ``n`` elements on the
held-measurement plant (:mod:`afo_gym.wrappers.held`) and performs a whole control period
in ONE compiled call (:func:`_step_serial`): read the measurements out of the wrapped env's
observations (entries, or angles ``atan2(sin, cos)`` continued across ±π), write them into
the simulator's true state and the clipped action into the hold controller's input, let the
core integrate the observer (eq. 10) and its PI law (eq. 40) over ``substeps`` steps of
``dt`` with both held, and write the agent's view of x̂ and the ``info`` columns.

Per-call cost is dominated by handing arrays to compiled code, so the simulator's argument
tuples travel in one :class:`~afo_gym.bundle.Bundle` (a numba StructRef) built once per
reset, not as ~25 arrays per step.  Nothing here uses Gymnasium.

Item tables (int64 rows ``(kind, i0, i1)``): a measurement or true-state entry is ``obs[i0]``
(``ITEM_INDEX``), the angle ``atan2(obs[i1], obs[i0])`` (``ITEM_ANGLE``) or the user's
value (``ITEM_USER``); an entry of the agent's view is ``x̂[i0]``, ``cos x̂[i0]``, ``sin x̂[i0]``
or the wrapped ``obs[i0]`` passed through (``VIEW_*``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numba
import numpy as np
from numba import njit

from afo_gym._checks import check_number
from afo_gym.bundle import Bundle, bundle
from afo_gym.control import Controller
from afo_gym.envs.batch import MIN_CONTROL_PERIOD, resolve_step
from afo_gym.integrators import METHODS
from afo_gym.observer import ObserverConfig
from afo_gym.sim import Simulator, Status, _advance_parallel, _advance_range
from afo_gym.wrappers.held import held_measurement_plant

__all__ = ["ObserverBank", "control_steps", "ITEM_INDEX", "ITEM_ANGLE", "ITEM_USER",
           "VIEW_STATE", "VIEW_COS", "VIEW_SIN", "VIEW_OBS"]

ITEM_INDEX, ITEM_ANGLE, ITEM_USER = 0, 1, 2
VIEW_STATE, VIEW_COS, VIEW_SIN, VIEW_OBS = 0, 1, 2, 3
# Modes of a compiled call: read the measurements of a reset; write the outputs; a step.
_RESET, _OUTPUTS, _STEP = 0, 1, 2
# Return codes of a compiled call.
OK, BAD_MEASUREMENT = 0, 1

_HOLD = Controller.hold()


def control_steps(observer: ObserverConfig, method: str, period: float,
                  dt: float | None = None) -> tuple[float, int]:
    """(dt, substeps) filling one control ``period``: ``dt=None`` takes the period, refined to
    the observer's :meth:`~afo_gym.observer.ObserverConfig.stable_step` for ``method``; a
    given ``dt`` must divide the period.  At most :data:`~afo_gym.envs.batch.MAX_SUBSTEPS`
    steps, as in the envs (:func:`~afo_gym.envs.batch.resolve_step`; beyond, a ValueError
    says what to change)."""
    period = check_number("control_period", period, MIN_CONTROL_PERIOD, strict=False)
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    if dt is not None:
        dt = check_number("dt", dt, 0.0, period)
        if abs(period / dt - round(period / dt)) > 1e-9:
            raise ValueError(f"control_period ({period}) must be a whole number of dt ({dt})")
    timing = SimpleNamespace(control_period=period, dt=dt, method=method)
    _, step, substeps = resolve_step(timing, observer, period)
    return step, substeps


# ---------------------------------------------------------------------------------------------
# The compiled control period


@njit(cache=True, inline="always")
def _item(row, obs, user):
    """One measurement or true-state entry (module docstring)."""
    if row[0] == ITEM_INDEX:
        return obs[row[1]]
    if row[0] == ITEM_ANGLE:
        return np.arctan2(obs[row[2]], obs[row[1]])
    return user


@njit(cache=True, inline="always")
def _continued(prev, angle):
    """``angle`` plus the multiple of 2π that puts it within π of ``prev``."""
    return prev + ((angle - prev + np.pi) % (2.0 * np.pi)) - np.pi


@njit(cache=True)
def _measure(bundle, obs, y_user, mode, mask):
    """y and the true state of the elements of ``mask``; angles continued (a step) or
    restarted (a reset).  False if a measurement is not finite."""
    items, wrap, states, _, _, _, _, _, y, truth, _ = bundle.front
    step = mode == _STEP
    for bi in range(obs.shape[0]):
        if not mask[bi]:
            continue
        for j in range(items.shape[0]):
            v = _item(items[j], obs[bi], y_user[bi, j])
            if not np.isfinite(v):
                return False
            y[bi, j] = _continued(y[bi, j], v) if step and wrap[j] else v
        for i in range(states.shape[0]):
            v = _item(states[i], obs[bi], 0.0)
            if step and states[i, 0] == ITEM_ANGLE:
                v = _continued(truth[bi, i], v)
            truth[bi, i] = v
    return True


@njit(cache=True)
def _load(bundle, action, mask):
    """The held measurements into the true state, the clipped actions into the input, the
    mask into ``active`` (the callers checked the actions are finite)."""
    _, state, inputs, _ = bundle.sim
    _, _, _, _, lo, hi, _, _, y, _, measured = bundle.front
    x, u, active = state[0], inputs[0], inputs[2]
    for bi in range(x.shape[0]):
        active[bi] = mask[bi]
        if not mask[bi]:
            continue
        for k in range(u.shape[1]):
            u[bi, k] = min(max(action[bi, k], lo[k]), hi[k])
        for j in range(measured.shape[0]):
            x[bi, measured[j]] = y[bi, j]


@njit(cache=True)
def _outputs(bundle, obs, agent, table):
    """The agent's view of x̂ (clipped to its bounds) and the ``info`` table of every element:
    measurement, [state, estimation_error,] ‖θ‖, diverged (the last two columns)."""
    _, state, _, outputs = bundle.sim
    _, _, states, view, _, _, vlo, vhi, y, truth, _ = bundle.front
    xh, status, tnorm = state[1], state[4], outputs[1]
    p, ns, w = y.shape[1], states.shape[0], table.shape[1]
    for bi in range(xh.shape[0]):
        for c in range(view.shape[0]):
            kind, i = view[c, 0], view[c, 1]
            if kind == VIEW_STATE:
                v = xh[bi, i]
            elif kind == VIEW_COS:
                v = np.cos(xh[bi, i])
            elif kind == VIEW_SIN:
                v = np.sin(xh[bi, i])
            else:
                v = obs[bi, i]
            agent[bi, c] = min(max(v, vlo[c]), vhi[c])
        row = table[bi]
        for j in range(p):
            row[j] = y[bi, j]
        for i in range(ns):
            row[p + i] = truth[bi, i]
            row[p + ns + i] = xh[bi, i] - truth[bi, i]
        row[w - 2] = tnorm[bi]
        row[w - 1] = 0.0 if status[bi] == Status.OK else 1.0


@njit(cache=True)
def _step_serial(bundle, obs, y_user, action, mode, mask, agent, table):
    """One compiled call (module docstring); returns OK or BAD_MEASUREMENT."""
    if mode != _OUTPUTS and not _measure(bundle, obs, y_user, mode, mask):
        return BAD_MEASUREMENT
    if mode == _STEP:
        _load(bundle, action, mask)
        model, state, inputs, outputs = bundle.sim
        plant_tag, ctrl_tag = bundle.tags
        _advance_range(0, obs.shape[0], plant_tag, ctrl_tag, model, state, inputs, outputs,
                       bundle.substeps, 0)
    if mode != _RESET:
        _outputs(bundle, obs, agent, table)
    return OK


@njit(cache=True)
def _step_parallel(threads, bundle, obs, y_user, action, mode, mask, agent, table):
    """:func:`_step_serial` with the core split over ``threads`` (large batches)."""
    if mode != _OUTPUTS and not _measure(bundle, obs, y_user, mode, mask):
        return BAD_MEASUREMENT
    if mode == _STEP:
        _load(bundle, action, mask)
        model, state, inputs, outputs = bundle.sim
        plant_tag, ctrl_tag = bundle.tags
        _advance_parallel(threads, plant_tag, ctrl_tag, model, state, inputs, outputs,
                          bundle.substeps, 0)
    if mode != _RESET:
        _outputs(bundle, obs, agent, table)
    return OK


# ---------------------------------------------------------------------------------------------


class ObserverBank:
    """``n`` observers of one design fed held measurements (module docstring).

    ``items`` (p, 3) and ``states`` (n_states or 0, 3) are the measurement and true-state
    tables, ``wrap`` (p,) which measurements are angles to continue, ``view`` (d', 3) with
    ``view_low``/``view_high`` the agent's view; ``action_low``/``action_high`` clip the
    input; ``truth_columns`` reserves state/error columns the caller fills itself (a truth
    from a function).  x̂ starts at the measurement for the measured states and at zero for
    the others (ẽ1(0) = 0, so θ(0) = θ₀).  An element whose observer leaves its divergence
    bound is frozen at its last finite estimate until it is reset.
    """

    def __init__(self, observer: ObserverConfig, n: int, items: np.ndarray, wrap: np.ndarray,
                 states: np.ndarray, view: np.ndarray, view_low: np.ndarray,
                 view_high: np.ndarray, action_low: np.ndarray, action_high: np.ndarray,
                 period: float, dt: float | None = None, method: str = "rk4",
                 truth_columns: int | None = None) -> None:
        self.observer = observer
        self.dt, self.substeps = control_steps(observer, method, period, dt)
        m = action_low.shape[0]
        self.sim = Simulator(held_measurement_plant(observer.orders, m), observer, n,
                             self.dt, method)
        self.n, nsub = self.sim.n, observer.n_subsystems
        p, ns = items.shape[0], states.shape[0]
        #: Columns of the info table: measurement (p), state and estimation error (the truth's
        #: width each: ``states``' rows, or ``truth_columns`` the caller fills), ‖θ‖, diverged.
        self.width = p + 2 * (ns if truth_columns is None else truth_columns) + 2
        self._u = np.zeros((self.n, m))
        self._noise = np.zeros((self.substeps, self.n, nsub))
        self._active = np.ones(self.n, bool)
        self._theta_norm = np.zeros(self.n)
        self._f_hat = np.zeros((self.n, nsub))
        self.y = np.zeros((self.n, p))
        self.truth = np.zeros((self.n, ns))
        i64, f64 = np.int64, np.float64
        self._front = (np.ascontiguousarray(items, i64), np.ascontiguousarray(wrap, bool),
                       np.ascontiguousarray(states, i64).reshape(ns, 3),
                       np.ascontiguousarray(view, i64).reshape(-1, 3),
                       np.ascontiguousarray(action_low, f64),
                       np.ascontiguousarray(action_high, f64),
                       np.ascontiguousarray(view_low, f64), np.ascontiguousarray(view_high, f64),
                       self.y, self.truth, np.ascontiguousarray(observer.output_index, i64))
        self._all = np.ones(self.n, bool)
        self._bundle: Bundle | None = None

    def _bind(self) -> None:
        """Bundle the simulator's current arrays (again only if it replaced one) and resolve
        the compiled call once."""
        sim = self.sim
        if self._bundle is not None and not sim.replaced_since(self._bound):
            return
        model, state = sim.model_args(), sim.state_args()
        self._bound = model + state
        simargs = (model, state, (self._u, self._noise, self._active),
                   (np.zeros((0, self.n, 0)), self._theta_norm, self._f_hat))
        self._bundle = bundle((sim.plant.tag, _HOLD.spec.tag), simargs, self._front,
                               self.substeps)
        args = (self._bundle, np.zeros((self.n, 1)), np.zeros((self.n, 1)),
                np.zeros((self.n, 1)), 0, self._all, np.zeros((self.n, 1), np.float32),
                np.zeros((self.n, 1)))
        if sim.parallel:
            threads = numba.get_num_threads()
            kernel = sim.kernel(("front", threads), _step_parallel, threads, *args)
            self._call = lambda *a: kernel(threads, *a)
        else:
            self._call = sim.kernel(("front",), _step_serial, *args)

    @property
    def x_hat(self) -> np.ndarray:
        """The estimates (n, n_states), updated in place."""
        return self.sim.x_hat

    def reset(self, obs: np.ndarray, y_user: np.ndarray, mask: np.ndarray | None,
              agent: np.ndarray, table: np.ndarray) -> int:
        """Restart the elements of ``mask`` (all: None) at the wrapped observations ``obs``
        (n, d) (``y_user``: the user's measurements, if any); fills ``agent`` and ``table``
        for all elements.  Returns a code (OK, BAD_MEASUREMENT)."""
        if self._bundle is None:
            self._bind()
        mask = self._all if mask is None else np.ascontiguousarray(mask, bool)
        code = self._call(self._bundle, obs, y_user, self._u, _RESET, mask, agent, table)
        if code != OK:
            return code
        sel = np.flatnonzero(mask)
        x0 = np.zeros((sel.size, self.sim.plant.n_states))
        x0[:, self.observer.output_index] = self.y[sel]
        self.sim.reset(x0, x0, mask=mask)
        norm, _ = self.sim.theta_stats()
        self._theta_norm[sel] = norm[sel]
        self._bind()
        return self._call(self._bundle, obs, y_user, self._u, _OUTPUTS, mask, agent, table)

    def step(self, obs: np.ndarray, y_user: np.ndarray, action: np.ndarray,
             active: np.ndarray | None, agent: np.ndarray, table: np.ndarray) -> int:
        """One control period of the ``active`` elements (all: None), which applied
        ``action`` (n, m) and then observed ``obs`` (n, d); fills ``agent`` and ``table``.
        Returns a code (OK, BAD_MEASUREMENT)."""
        return self._call(self._bundle, obs, y_user, action, _STEP,
                          self._all if active is None else active, agent, table)
