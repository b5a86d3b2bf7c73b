"""The compiled core's sizes as compile-time constants.

A :class:`Sizes` travels with the core's arguments (the last entry of
:meth:`afo_gym.sim.Simulator.model_args`).  Its numba type holds the numbers themselves
(states, inputs, subsystems and their chains, fuzzy inputs, the active cell's shape), so
numba compiles the core once per problem size and LLVM sees every small loop's trip count:
it unrolls and schedules them where a run-time bound left a loop (BENCHMARKS.md §2).  The
price is a compilation (cached across processes) for each new size, as for a new plant.  The
method's stage count stays a run-time value: as a constant it sped the core up a little
more, but every method of every plant compiled anew (the test suite took 4 min longer).
Nothing here knows a plant.
"""

from __future__ import annotations

from typing import Any

from numba import types
from numba.extending import NativeValue, models, overload, register_model, typeof_impl, unbox

__all__ = ["Sizes", "SizesType", "core_sizes", "chain_layout", "FIELDS", "GIVEN"]

#: The fields of :func:`core_sizes`, in its order: states, inputs, exogenous inputs,
#: subsystems, fuzzy inputs p, rules of the active cell, the split of the inputs for
#: ψ = wa ⊗ wb and wa's length, θ's lanes (subsystems padded to 4s).
FIELDS = ("n_states", "n_inputs", "n_exogenous", "n_subsystems", "n_fuzzy", "n_active",
          "split", "n_a", "lanes")
#: Their places in :func:`core_sizes` (constants of the compiled code).
NX, NU, NW, NSUB, NFUZZY, NACT, SPLIT, NA, LANES = range(len(FIELDS))
#: The fields a :class:`Sizes` is given; the others follow from the chain orders.
GIVEN = ("n_inputs", "n_exogenous", "n_fuzzy", "n_active", "split", "n_a")


class SizesType(types.Type):
    """The numba type of a :class:`Sizes`: one per set of numbers."""

    def __init__(self, values: tuple[int, ...], orders: tuple[int, ...]) -> None:
        self.values, self.orders = values, orders
        super().__init__(name=f"Sizes{values}{orders}")


register_model(SizesType)(models.OpaqueModel)


@unbox(SizesType)
def _unbox_sizes(typ, obj, c):  # the numbers are in the type, nothing at run time
    return NativeValue(c.context.get_dummy_value())


class Sizes:
    """The core's sizes (:data:`FIELDS`) and the subsystems' chain ``orders``: given the
    orders and :data:`GIVEN`; the states (Σ orders), the subsystems (one per chain) and
    θ's ``lanes`` (the subsystems padded to 4s, for SIMD) follow."""

    def __init__(self, orders: tuple[int, ...], **given: int) -> None:
        if set(given) != set(GIVEN):
            raise TypeError(f"Sizes takes exactly {GIVEN}, got {sorted(given)}")
        self.orders = tuple(int(n) for n in orders)
        n_sub = len(self.orders)
        #: θ's lanes: the subsystems padded to 4s.
        self.lanes = -(-n_sub // 4) * 4
        values = {**given, "n_states": sum(self.orders), "n_subsystems": n_sub,
                  "lanes": self.lanes}
        self.values = tuple(int(values[k]) for k in FIELDS)
        self.numba_type = SizesType(self.values, self.orders)

    def __repr__(self) -> str:
        return f"Sizes(orders={self.orders}, " + ", ".join(
            f"{k}={v}" for k, v in zip(FIELDS, self.values, strict=True)) + ")"


@typeof_impl.register(Sizes)
def _typeof_sizes(val: Sizes, c: Any) -> SizesType:
    return val.numba_type


def core_sizes(sz):  # pragma: no cover - compiled only
    """The :data:`FIELDS` of ``sz`` as a tuple of constants of the compiled code."""
    raise TypeError("core_sizes is only callable from compiled code")


def chain_layout(sz):  # pragma: no cover - compiled only
    """(offsets, sub_of, pos_of, is_last), constant tuples: each subsystem's first state, and
    of each state its subsystem, its place in that chain and whether it ends the chain."""
    raise TypeError("chain_layout is only callable from compiled code")


@overload(core_sizes, inline="always")
def _core_sizes_impl(sz):
    if isinstance(sz, SizesType):
        values = sz.values
        return lambda sz: values


@overload(chain_layout, inline="always")
def _chain_layout_impl(sz):
    if isinstance(sz, SizesType):
        orders = sz.orders
        offsets = tuple(sum(orders[:i]) for i in range(len(orders)))
        sub_of = tuple(i for i, n in enumerate(orders) for _ in range(n))
        pos_of = tuple(l for n in orders for l in range(n))
        is_last = tuple(l == n - 1 for n in orders for l in range(n))
        layout = (offsets, sub_of, pos_of, is_last)
        return lambda sz: layout
