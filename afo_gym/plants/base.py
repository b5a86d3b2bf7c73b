"""The plant plug-in interface: a :class:`PlantSpec` per plant, a registry, and the dispatch stubs.

A plant of the paper's class (eq. 1–3) is a stack of integrator chains of ``orders``,

    ẋ = A x + B [f(x, u) + d(t, w)],   y = C x   (one measured first state per chain),

given by two jitted kernels with these exact signatures:

    rhs(t, x, u, w, p, dx)    # writes ẋ (n_states,) at time t, state x, input u,
                              # exogenous input w (n_exogenous,: road, disturbance), params p
    unknown_f(x, u, p, out)   # writes f_i (one per chain): the last-state derivatives
                              # without the exogenous/disturbance terms (what θᵀψ learns)

and a frozen parameter dataclass with ``to_array()`` (its defaults are the nominal plant; when
its fields are ``to_array()``'s entries in order, its checks also validate the parameter
vectors a simulator is given, :meth:`PlantSpec.params_batch`).
The compiled core reaches the kernels through :func:`plant_rhs` / :func:`plant_f` and the
spec's tag (:mod:`afo_gym.plugins`).  A new plant is one file that builds a spec and calls
:func:`register_plant`; nothing else changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, is_dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numba.extending import overload

from afo_gym import plugins
from afo_gym._checks import as_batch, check_int, check_int_tuple, check_kernel, real_array
from afo_gym.observer import ObserverConfig, chain_starts

__all__ = ["PlantSpec", "register_plant", "plant_spec", "PLANTS", "plant_rhs", "plant_f"]


@dataclass(frozen=True, eq=False)
class PlantSpec:
    """Everything the simulator, the envs and the tools need to know about one plant."""

    name: str
    orders: tuple[int, ...]
    n_inputs: int
    rhs: Callable[..., None]
    unknown_f: Callable[..., None]
    params_cls: type
    n_exogenous: int = 0
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    exogenous_names: tuple[str, ...] = ()
    #: ``default_observer(**overrides) -> ObserverConfig``: the plant's observer design.
    default_observer: Callable[..., Any] | None = None
    tag: plugins.Tag = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        object.__setattr__(self, "orders", check_int_tuple("orders", self.orders, 1))
        for name in ("n_inputs", "n_exogenous"):
            object.__setattr__(self, name, check_int(name, getattr(self, name), 0))
        if self.n_inputs < 1:
            raise ValueError(f"n_inputs must be >= 1, got {self.n_inputs}")
        check_kernel("rhs", self.rhs, "rhs(t, x, u, w, p, dx)")
        check_kernel("unknown_f", self.unknown_f, "unknown_f(x, u, p, out)")
        if not isinstance(self.params_cls, type) or not callable(
                getattr(self.params_cls, "to_array", None)):
            raise ValueError(f"params_cls must be a dataclass with a to_array() method, got "
                             f"{self.params_cls!r}")
        if self.default_observer is not None and not callable(self.default_observer):
            raise ValueError(f"default_observer must be None or a callable (**overrides) -> "
                             f"ObserverConfig, got {self.default_observer!r}")
        names = {"state_names": self.n_states, "input_names": self.n_inputs,
                 "exogenous_names": self.n_exogenous}
        for attr, size in names.items():
            value = getattr(self, attr)
            given = tuple(value) if isinstance(value, (tuple, list)) else None
            if given is None or any(not isinstance(g, str) for g in given):
                raise ValueError(f"{attr} must be a tuple of strings, got {value!r}")
            if given and len(given) != size:
                raise ValueError(f"{attr} must have {size} names, got {len(given)}")
            object.__setattr__(self, attr, given or tuple(f"{attr[0]}{i + 1}"
                                                          for i in range(size)))
        tag = plugins.register("plant", self.name, self, self.rhs, self.unknown_f)
        object.__setattr__(self, "tag", tag)

    @property
    def n_states(self) -> int:
        return sum(self.orders)

    @property
    def n_subsystems(self) -> int:
        return len(self.orders)

    @cached_property
    def output_index(self) -> np.ndarray:
        """The measured states: the first state of each chain, y = [x_i, …] (read-only;
        computed once: every episode start reads it)."""
        index = chain_starts(self.orders)
        index.flags.writeable = False
        return index

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(self.state_names[i] for i in self.output_index)

    def params_array(self, params: Any = None) -> np.ndarray:
        """The parameter vector of ``params`` (a ``params_cls`` instance; None: nominal)."""
        if params is None:
            params = self.params_cls()
        if not isinstance(params, self.params_cls):
            raise ValueError(f"params must be a {self.params_cls.__name__}, got {params!r}")
        return real_array(f"{self.params_cls.__name__}.to_array()", params.to_array())

    @cached_property
    def n_params(self) -> int:
        """Length of the parameter vector (the nominal one's)."""
        return self.params_array().size

    @cached_property
    def _rebuilds_params(self) -> bool:
        """Whether ``params_cls(*vector)`` rebuilds a parameter vector (a dataclass whose
        fields are ``to_array()``'s entries in order), so that its checks can validate one."""
        if not is_dataclass(self.params_cls):
            return False
        nominal = self.params_array()
        try:
            rebuilt = self.params_cls(*nominal.tolist()).to_array()
        except (TypeError, ValueError):
            return False
        return np.array_equal(rebuilt, nominal)

    def params_batch(self, values: Any, n: int, name: str = "plant_params") -> np.ndarray:
        """``values`` ((n_params,) or (n, n_params)) as n finite parameter vectors, each
        passed through ``params_cls``'s checks (e.g. M0 > |dM|) where it rebuilds one; else
        ValueError naming ``name``."""
        batch = as_batch(values, n, self.n_params, name)
        if self._rebuilds_params:
            one = np.ndim(values) == 1  # one vector for every element: checked once
            for i, row in enumerate(batch[:1] if one else batch):
                try:
                    self.params_cls(*row.tolist())
                except (TypeError, ValueError) as e:
                    raise ValueError(f"{name if one else f'{name}[{i}]'} is not a valid "
                                     f"{self.params_cls.__name__}: {e}") from None
        return batch

    def observer(self, **overrides: Any) -> ObserverConfig:
        """The plant's default observer design with ``overrides`` applied."""
        if self.default_observer is None:
            raise ValueError(f"plant {self.name!r} has no default observer; give one")
        config = self.default_observer(**overrides)
        if not isinstance(config, ObserverConfig):
            raise ValueError(f"plant {self.name!r}: default_observer must return an "
                             f"ObserverConfig, got {config!r}")
        return config


#: Every registered plant by name.
PLANTS: dict[str, PlantSpec] = {}


def register_plant(spec: PlantSpec) -> PlantSpec:
    """Make ``spec`` known by its name (a later spec of the same name replaces it)."""
    if not isinstance(spec, PlantSpec):
        raise ValueError(f"not a PlantSpec: {spec!r}")
    PLANTS[spec.name] = spec
    return spec


def plant_spec(plant: str | PlantSpec) -> PlantSpec:
    """The spec of a registered plant name, or ``plant`` itself."""
    if isinstance(plant, PlantSpec):
        return plant
    if not isinstance(plant, str) or plant not in PLANTS:
        raise ValueError(f"unknown plant {plant!r}: plant must be a PlantSpec or a registered "
                         f"name; registered: {sorted(PLANTS)}")
    return PLANTS[plant]


# Dispatch stubs: called by the compiled core with a plant's tag first.

def plant_rhs(tag, t, x, u, w, p, dx):  # pragma: no cover - compiled only
    """ẋ of the plant named by ``tag`` (see the module docstring)."""
    raise TypeError("plant_rhs is only callable from compiled code")


def plant_f(tag, x, u, p, out):  # pragma: no cover - compiled only
    """f_i of the plant named by ``tag``."""
    raise TypeError("plant_f is only callable from compiled code")


@overload(plant_rhs, jit_options={"_nrt": False})
def _plant_rhs(tag, t, x, u, w, p, dx):
    spec = plugins.lookup(tag, "plant")
    if spec is not None:
        fn = spec.rhs
        return lambda tag, t, x, u, w, p, dx: fn(t, x, u, w, p, dx)
    return None


@overload(plant_f, jit_options={"_nrt": False})
def _plant_f(tag, x, u, p, out):
    spec = plugins.lookup(tag, "plant")
    if spec is not None:
        fn = spec.unknown_f
        return lambda tag, x, u, p, out: fn(x, u, p, out)
    return None
