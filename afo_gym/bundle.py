"""One numba StructRef of a compiled call's fixed arguments.

Handing an array to compiled code costs ~0.1–0.2 µs; a control step of an env passes ~40 of
them in nested tuples, which is about a quarter of its cost.  The arrays that do not change
between resets travel instead in one :class:`Bundle`, built once (:func:`bundle`) and passed
as a single argument; the kernel unpacks it (``b.tags``, ``b.sim``, ``b.front``,
``b.substeps``) and calls the ``_nrt=False`` core with the tuples.  Nothing here knows a
plant or an env.
"""

from __future__ import annotations

from typing import Any

from numba import njit, types
from numba.experimental import structref
from numba.extending import overload

__all__ = ["Bundle", "bundle"]


@structref.register
class BundleType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Bundle(structref.StructRefProxy):
    """``tags`` (the plug-ins' tags), ``sim`` (the simulator's argument tuples), ``front``
    (the caller's own arrays) and ``substeps``, as one compiled-code object."""


structref.define_boxing(BundleType, Bundle)


def _new_bundle(tags, sim, front, substeps):  # pragma: no cover - compiled only
    raise TypeError("_new_bundle is only callable from compiled code")


@overload(_new_bundle)
def _new_bundle_impl(tags, sim, front, substeps):
    typ = BundleType([("tags", tags), ("sim", sim), ("front", front),
                      ("substeps", types.int64)])

    def impl(tags, sim, front, substeps):
        b = structref.new(typ)
        b.tags = tags
        b.sim = sim
        b.front = front
        b.substeps = substeps
        return b
    return impl


@njit(cache=True)
def _bundle(tags, sim, front, substeps):
    return _new_bundle(tags, sim, front, substeps)


def bundle(tags: tuple, sim: tuple, front: tuple, substeps: int = 0) -> Any:
    """A :class:`Bundle` of the given tuples (the arrays are shared, not copied)."""
    return _bundle(tags, sim, front, substeps)
