"""The wrapper's settings, and the batched front end that turns observations into estimates.

:class:`ObserverSettings` holds every keyword of the wrappers (validated on its own);
:class:`Front` resolves them against a wrapped env's spaces into an
:class:`~afo_gym.wrappers.core.ObserverBank` of ``n`` elements and runs each control period:
measure → observer → the agent's view and the ``info`` entries.  The single and the vector
wrapper are thin shells over one :class:`Front` (a batch of one, or of ``num_envs``).

What the wrapped observation holds is declared with entries — an index, or :class:`Angle`
(cos, sin) — and then runs compiled; the general form is a batched function, run in Python:
``measure(obs (n, d)) -> y (n, p)``, ``state(obs, y) -> x (n, n_states)`` (y: the unwrapped
measurements), ``observation(x_hat (n, n_states)) -> (n, d')``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from math import prod
from typing import Any

import numpy as np
from gymnasium import spaces

from afo_gym._checks import (
    UnexpectedKeywordError,
    check_keywords,
    check_number,
    is_sequence,
    real_array,
)
from afo_gym.envs.batch import MAX_BATCH_BYTES, MIN_CONTROL_PERIOD, observer_bytes
from afo_gym.fuzzy import FuzzyGrid, TriangularPartition
from afo_gym.integrators import METHODS
from afo_gym.observer import DesignSettings, ObserverConfig, chain_starts
from afo_gym.wrappers import core
from afo_gym.wrappers.core import ObserverBank

__all__ = ["Angle", "Front", "ObserverSettings", "UnexpectedKeywordError",
           "settings_from_kwargs", "OBSERVATIONS"]

#: The agent's view of x̂ by name (or a function): x̂ itself, or x̂ in the wrapped layout.
OBSERVATIONS = ("estimate", "wrapped")
#: The largest ``divergence_bound`` of a wrapper: the agent's float32 view must hold it.
MAX_DIVERGENCE_BOUND = 1e38


@dataclass(frozen=True)
class Angle:
    """An angle held in the observation as its cosine and sine: ``atan2(obs[sin], obs[cos])``,
    continued across ±π from step to step (so the observer sees a smooth, unwrapped angle)."""

    cos: int
    sin: int

    def __post_init__(self) -> None:
        for name in ("cos", "sin"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"Angle {name} must be an index >= 0, got {v!r}")
        if self.cos == self.sin:
            raise ValueError(f"Angle needs two different indices, got {self.cos} twice")


Entry = int | Angle


def _entries(name: str, value: Any, d: int | None = None) -> tuple[Entry, ...]:
    """A non-empty tuple of distinct observation entries (indices < ``d``, or
    :class:`Angle`)."""
    try:
        out = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of indices or Angle(cos, sin), or a "
                         f"function, got {value!r}") from None

    def ok(e: Any) -> bool:
        if isinstance(e, Angle):
            return d is None or max(e.cos, e.sin) < d
        return isinstance(e, (int, np.integer)) and not isinstance(e, (bool, np.bool_)) \
            and 0 <= e and (d is None or e < d)
    if not out or not all(ok(e) for e in out):
        limit = f" below {d}" if d is not None else ""
        raise ValueError(f"{name} must be a non-empty sequence of indices or Angle(cos, sin)"
                         f"{limit}, got {value!r}")
    out = tuple(e if isinstance(e, Angle) else int(e) for e in out)
    if len(set(out)) != len(out):
        raise ValueError(f"{name} must not repeat an entry, got {value!r}")
    return out


def _indices(name: str, value: Any, bound: int) -> tuple[int, ...]:
    """Distinct indices below ``bound``."""
    out = _entries(name, value, bound)
    if any(isinstance(e, Angle) for e in out):
        raise ValueError(f"{name} must hold indices only, got {value!r}")
    return out


def _per_item(name: str, value: Any, size: int, kind: type) -> tuple:
    """``value`` (one, or ``size`` of them) as a tuple of ``size`` items of ``kind``."""
    items = tuple(value) if isinstance(value, (tuple, list, np.ndarray)) else (value,) * size
    if len(items) != size:
        raise ValueError(f"{name} must be one value or {size} values, got {value!r}")
    for v in items:
        is_bool = isinstance(v, (bool, np.bool_))
        if is_bool != (kind is bool) or not isinstance(v, (int, np.integer, np.bool_)):
            raise ValueError(f"{name} must hold {kind.__name__}s, got {value!r}")
    return tuple(kind(v) for v in items)


def _orders(value: Any, p: int) -> tuple[int, ...]:
    """The chain orders (one int, or ``p``), each >= 1."""
    orders = _per_item("orders", value, p, int)
    if min(orders) < 1:
        raise ValueError(f"orders must be integers >= 1, got {value!r}")
    return orders


def _universe(name: str, value: Any) -> tuple[float, float] | None:
    """A fuzzy input's universe: None, or (lo, hi) finite (lo < hi: checked by the partition)."""
    if value is None:
        return None
    if not is_sequence(value) or len(value) != 2:
        raise ValueError(f"universes: {name} needs a (lo, hi) pair or None, got {value!r}")
    return check_number("universes", value[0]), check_number("universes", value[1])


@dataclass(frozen=True)
class ObserverSettings(DesignSettings):
    """Every keyword of :class:`~afo_gym.wrappers.AdaptiveFuzzyObserver` (see its docstring).

    The design settings (κ, k, μ, k_o, ε₀, p, c₁, c₂, σ, adaptation, θ₀, divergence bound)
    default to None: :class:`~afo_gym.observer.ObserverConfig`'s own defaults.
    """

    measure: Sequence[Entry] | Callable[[np.ndarray], np.ndarray]
    orders: int | Sequence[int] = 2
    unwrap: bool | Sequence[bool] = False
    state: Sequence[Entry] | Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    observation: str | Callable[[np.ndarray], np.ndarray] = "estimate"
    observation_space: spaces.Box | None = None
    eta_index: Sequence[int] | None = None
    universes: Sequence[tuple[float, float] | None] | None = None
    memberships: int | Sequence[int] = 3
    control_period: float | None = None
    dt: float | None = None
    method: str = "rk4"
    theta0: np.ndarray | None = None
    divergence_bound: float | None = None

    def __post_init__(self) -> None:
        if not callable(self.measure):
            _entries("measure", self.measure)
        if self.state is not None and not callable(self.state):
            _entries("state", self.state)
        if not callable(self.observation) and self.observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS} or a function of "
                             f"x_hat, got {self.observation!r}")
        if self.observation == "wrapped" and (self.state is None or callable(self.state)):
            raise ValueError("observation='wrapped' needs state given as entries (indices, "
                             "Angle) of the wrapped observation")
        if self.observation_space is not None and not (
                isinstance(self.observation_space, spaces.Box)
                and len(self.observation_space.shape) == 1):
            raise ValueError(f"observation_space must be a 1-D Box, got "
                             f"{self.observation_space!r}")
        if self.observation_space is not None and not callable(self.observation):
            raise ValueError("observation_space is only for an observation function")
        if self.control_period is not None:
            check_number("control_period", self.control_period, MIN_CONTROL_PERIOD, strict=False)
        if self.divergence_bound is not None:  # (the agent's float32 view holds it)
            check_number("divergence_bound", self.divergence_bound, 0.0, MAX_DIVERGENCE_BOUND)
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {list(METHODS)}, got {self.method!r}")
        super().__post_init__()


def settings_from_kwargs(owner: str, kwargs: dict[str, Any]) -> ObserverSettings:
    """:class:`ObserverSettings` from keyword arguments; an unknown name raises
    :class:`UnexpectedKeywordError` in Python's words."""
    check_keywords(owner, kwargs, [f.name for f in fields(ObserverSettings)])
    return ObserverSettings(**kwargs)


def _box(name: str, space: Any) -> spaces.Box:
    """``space`` if it is a 1-D Box; else ValueError (``name``: "observation", "action")."""
    if not (isinstance(space, spaces.Box) and len(space.shape) == 1):
        raise ValueError(f"the wrapped env's {name} space must be a 1-D Box (a continuous "
                         f"{name}), got {space!r}")
    return space


def _range_of(entry: Entry | None, space: spaces.Box) -> tuple[float, float] | None:
    """The default universe of an observer state held at ``entry`` of the observation."""
    if isinstance(entry, Angle):
        return -np.pi, np.pi
    if entry is None:
        return None
    lo, hi = float(space.low[entry]), float(space.high[entry])
    return (lo, hi) if np.isfinite(lo) and np.isfinite(hi) and hi > lo else None


def _table(entries: Sequence[Entry | None]) -> np.ndarray:
    """Item rows (kind, i0, i1) of :mod:`afo_gym.wrappers.core` (None: the user's value)."""
    rows = [(core.ITEM_USER, 0, 0) if e is None else
            (core.ITEM_ANGLE, e.cos, e.sin) if isinstance(e, Angle) else
            (core.ITEM_INDEX, e, 0) for e in entries]
    return np.array(rows, np.int64).reshape(-1, 3)


def _wrapped_view(state: tuple[Entry, ...], d: int) -> np.ndarray:
    """View rows placing x̂ back into the wrapped layout (entries that are no state pass)."""
    rows = [(core.VIEW_OBS, c, 0) for c in range(d)]
    for i, e in enumerate(state):
        if isinstance(e, Angle):
            rows[e.cos], rows[e.sin] = (core.VIEW_COS, i, 0), (core.VIEW_SIN, i, 0)
        else:
            rows[e] = (core.VIEW_STATE, i, 0)
    return np.array(rows, np.int64)


class Front:
    """Settings resolved against the wrapped spaces, and the batched path obs → estimate.

    ``n`` elements; ``observation_space``/``action_space`` are the wrapped env's single
    spaces (1-D Boxes); ``default_period`` the wrapped env's ``dt`` if it has one.
    """

    def __init__(self, settings: ObserverSettings, observation_space: Any, action_space: Any,
                 n: int, default_period: float | None) -> None:
        s = self.settings = settings
        obs_space = _box("observation", observation_space)
        act_space = _box("action", action_space)
        d, m = obs_space.shape[0], act_space.shape[0]
        self.n = n
        self._obs_shape = (n, d)
        # Measurements: entries of the observation, or the user's function (probed once).
        self._measure = s.measure if callable(s.measure) else None
        if self._measure is not None:
            probe = np.clip(np.zeros((1, d)), obs_space.low, obs_space.high)
            p = self._checked("measure", s.measure(probe), 1, None).shape[1]
            measured: tuple[Entry | None, ...] = (None,) * p
        else:
            measured = _entries("measure", s.measure, d)
            p = len(measured)
        orders = _orders(s.orders, p)
        wrap = np.array(_per_item("unwrap", s.unwrap, p, bool)) | \
            np.array([isinstance(e, Angle) for e in measured])
        nx = sum(orders)
        starts = chain_starts(orders)
        # The truth in the observer's coordinates: entries of the observation, or a function.
        self._state = s.state if callable(s.state) else None
        held: list[Entry | None] = [None] * nx  # where each state sits in the observation
        if s.state is None or callable(s.state):
            for i, e in zip(starts, measured, strict=True):
                held[i] = e
            state_entries: tuple[Entry, ...] = ()
        else:
            state_entries = _entries("state", s.state, d)
            if len(state_entries) != nx:
                raise ValueError(f"state must give {nx} entries (one per observer state, "
                                 f"chain by chain), got {len(state_entries)}")
            held = list(state_entries)
        self.n_outputs, self.n_states, self.has_state = p, nx, s.state is not None
        # The fuzzy system: inputs η̂ (indices into [x̂, u]), universes, triangles (eq. 5, 12).
        eta = tuple(range(nx + m)) if s.eta_index is None else \
            _indices("eta_index", s.eta_index, nx + m)
        names = [f"x_hat[{i}]" for i in range(nx)] + [f"u[{j}]" for j in range(m)]
        defaults = [_range_of(e, obs_space) for e in held]
        defaults += [(float(lo), float(hi)) for lo, hi in zip(act_space.low, act_space.high,
                                                              strict=True)]
        given = (None,) * len(eta) if s.universes is None else s.universes
        if not is_sequence(given) or len(given) != len(eta):
            raise ValueError(f"universes must give {len(eta)} (lo, hi) pairs or None, one per "
                             f"fuzzy input {[names[e] for e in eta]}, got {s.universes!r}")
        sizes = _per_item("memberships", s.memberships, len(eta), int)
        if min(sizes) < 2:
            raise ValueError(f"memberships must be integers >= 2, got {s.memberships!r}")
        per = observer_bytes(len(orders), prod(sizes), 2 ** len(sizes))
        if n * per > MAX_BATCH_BYTES:  # θ on every rule, checked before it is allocated
            raise ValueError(
                f"memberships: {n} observer(s) need {n * per / 2 ** 30:.3g} GiB ("
                f"{per / 2 ** 20:.3g} MiB each: θ on {prod(sizes):.3g} rules), more than "
                f"MAX_BATCH_BYTES = {MAX_BATCH_BYTES / 2 ** 30:g} GiB; use fewer memberships "
                f"or fuzzy inputs (eta_index){', or fewer envs' if n > 1 else ''}")
        parts = []
        for e, u, size in zip(eta, given, sizes, strict=True):
            u = defaults[e] if u is None else _universe(names[e], u)
            if u is None:
                raise ValueError(f"universes: no finite default for the fuzzy input "
                                 f"{names[e]} (unbounded in the wrapped space, or not an "
                                 f"entry of it); give universes=")
            try:
                parts.append(TriangularPartition.uniform(*u, size))
            except ValueError as err:
                raise ValueError(f"universes of {names[e]}: {err}") from None
        self.config = ObserverConfig(orders, FuzzyGrid(tuple(parts)), eta, **s.observer_kwargs())
        period = s.control_period if s.control_period is not None else default_period
        if period is None:
            raise ValueError("control_period: the wrapped env has no dt attribute; give the "
                             "time between two of its steps")
        # What the agent sees: a compiled view (x̂, or x̂ in the wrapped layout), or a function.
        bound = np.float32(self.config.divergence_bound)
        if callable(s.observation):
            self._view = s.observation
            self.observation_space = s.observation_space or obs_space
            view, vlo, vhi = np.zeros((0, 3), np.int64), np.zeros(0), np.zeros(0)
        elif s.observation == "wrapped":
            self._view = None
            view = _wrapped_view(state_entries, d)
            vlo = np.maximum(obs_space.low, -bound).astype(np.float32)  # finite bounds: x̂
            vhi = np.minimum(obs_space.high, bound).astype(np.float32)  # stays within ±bound
            self.observation_space = spaces.Box(vlo, vhi, dtype=np.float32)
        else:
            self._view = None
            view = np.array([(core.VIEW_STATE, i, 0) for i in range(nx)], np.int64)
            vhi = np.full(nx, bound, np.float32)
            vlo = -vhi
            self.observation_space = spaces.Box(vlo, vhi, dtype=np.float32)
        self.bank = ObserverBank(self.config, n, _table(measured), wrap, _table(state_entries),
                                 view, vlo, vhi, act_space.low, act_space.high, period, s.dt,
                                 s.method, nx if self._state is not None else None)
        self.control_period = period
        self._no_y = np.zeros((n, p))
        self._d_view = view.shape[0]
        ns = nx if self.has_state else 0
        #: (name, columns) of the ``info`` entries in a step's table.
        self.columns = [("measurement", slice(0, p))]
        if ns:
            self.columns += [("state", slice(p, p + ns)),
                             ("estimation_error", slice(p + ns, p + 2 * ns))]

    @staticmethod
    def _checked(name: str, value: Any, n: int, width: int | None) -> np.ndarray:
        """``value`` as a finite (n, width) C float64 array (width None: at least one column) of
        real numbers; else ValueError naming ``name``."""
        out = np.ascontiguousarray(real_array(f"{name}'s result", value))
        if (out.ndim != 2 or out.shape[0] != n
                or (out.shape[1] != width if width is not None else out.shape[1] < 1)):
            want = f"({n}, {width})" if width is not None else f"({n}, p) with p >= 1"
            raise ValueError(f"{name} must return an array of shape {want}, got {out.shape}")
        if not np.isfinite(out).all():
            raise ValueError(f"{name} returned a non-finite value: {out}")
        return out

    def observations(self, obs: Any) -> np.ndarray:
        """The wrapped observations as the (n, d) C float64 batch the compiled call takes (a
        fresh copy)."""
        out = np.array(obs, dtype=np.float64, ndmin=2)
        if out.shape != self._obs_shape:
            raise ValueError(f"the wrapped env's observations must have shape "
                             f"{self._obs_shape}, got {out.shape}")
        return out

    def _user_y(self, obs: np.ndarray) -> np.ndarray:
        if self._measure is None:
            return self._no_y
        return self._checked("measure", self._measure(obs), self.n, self.n_outputs)

    def reset(self, obs: np.ndarray, mask: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """Restart the elements of ``mask`` (all by default) at the wrapped observations
        ``obs`` (n, d); returns (agent observations, table) of every element (:meth:`info`)."""
        agent, table = self._buffers()
        code = self.bank.reset(obs, self._user_y(obs), mask, agent, table)
        return self._finish(code, obs, agent, table)

    def step(self, obs: np.ndarray, action: np.ndarray, active: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """One control period of the ``active`` elements (all by default), which applied
        ``action`` (n, m) and then observed ``obs`` (n, d): the newest measurement and the
        action (clipped to the action space) are held over the period."""
        agent, table = self._buffers()
        code = self.bank.step(obs, self._user_y(obs), action, active, agent, table)
        return self._finish(code, obs, agent, table)

    def info(self, table: np.ndarray, row: int | None = None) -> dict[str, Any]:
        """``info`` entries of a table: arrays over the batch, or one ``row``'s (numpy
        float64 and bool scalars for ‖θ‖ and the divergence flag)."""
        if row is not None:
            r = table[row]
            out = {name: r[cols] for name, cols in self.columns}
            out["theta_norm"] = r[-2]
            out["observer_diverged"] = np.bool_(r[-1] > 0)
            return out
        out = {name: table[:, cols] for name, cols in self.columns}
        out["theta_norm"] = table[:, -2]
        out["observer_diverged"] = table[:, -1] > 0
        return out

    def _buffers(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.empty((self.n, self._d_view), np.float32),
                np.empty((self.n, self.bank.width)))

    def _finish(self, code: int, obs: np.ndarray, agent: np.ndarray, table: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Raise on a bad call; run the user's state and observation functions."""
        if code == core.BAD_MEASUREMENT:
            raise ValueError("the wrapped env's observation gave a non-finite measurement")
        if self._state is not None:
            p, nx = self.n_outputs, self.n_states
            x = self._checked("state", self._state(obs, table[:, :p]), self.n, nx)
            table[:, p:p + nx] = x
            table[:, p + nx:p + 2 * nx] = self.bank.x_hat - x
        if self._view is not None:
            space = self.observation_space
            view = self._checked("observation", self._view(self.bank.x_hat.copy()), self.n,
                                 space.shape[0])
            agent = np.clip(view, space.low, space.high).astype(space.dtype)
        return agent, table
