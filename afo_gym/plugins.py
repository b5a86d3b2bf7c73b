"""Compile-time plug-ins: how a plant, an in-loop controller or a task reaches the compiled core.

The core (:mod:`afo_gym.sim`) is written once against small kernel interfaces (a plant's
right-hand side, a controller's law, a task's reward).  Each plug-in carries a :class:`Tag`,
a Python object whose numba type names the plug-in; the core calls a *dispatch stub* such as
:func:`afo_gym.plants.base.plant_rhs` with the tag as first argument, and numba resolves the
stub to the plug-in's own jitted function while it compiles the core for that tag type (an
``@overload`` that looks the tag up in the registry).  So a new plant is one file, the core
keeps its per-call cost, and the compiled core is cached across processes.

A tag's type includes a fingerprint of the source of the module(s) that define the plug-in's
kernels: editing a plug-in gives a new type, so numba compiles anew instead of reusing a
cached core with the old kernel inlined (numba's own cache check only looks at the file of
the cached function).

:func:`entry_point` resolves a dispatcher to its compiled function for a fixed set of argument
types once, so that a hot loop (an env step) skips numba's per-call type dispatch.
"""

from __future__ import annotations

import hashlib
import inspect
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
from numba import types
from numba.core import event
from numba.extending import NativeValue, models, register_model, typeof_impl, unbox

__all__ = ["Tag", "TagType", "compile_notice", "entry_point", "fingerprint", "lookup",
           "register"]


class TagType(types.Type):
    """The numba type of a :class:`Tag`: one per (kind, name, fingerprint)."""

    def __init__(self, kind: str, name: str, digest: str) -> None:
        self.kind, self.plugin, self.digest = kind, name, digest
        super().__init__(name=f"Tag[{kind}:{name}:{digest}]")


register_model(TagType)(models.OpaqueModel)


@unbox(TagType)
def _unbox_tag(typ, obj, c):  # a tag carries no run-time data
    return NativeValue(c.context.get_dummy_value())


class Tag:
    """The compile-time identity of a plug-in (``kind`` "plant", "controller" or "task")."""

    def __init__(self, kind: str, name: str, digest: str) -> None:
        self.kind, self.name, self.digest = kind, name, digest
        self.numba_type = TagType(kind, name, digest)

    def __repr__(self) -> str:
        return f"Tag({self.kind!r}, {self.name!r}, {self.digest!r})"

    def __reduce__(self):
        return Tag, (self.kind, self.name, self.digest)


@typeof_impl.register(Tag)
def _typeof_tag(val: Tag, c: Any) -> TagType:
    return val.numba_type


_REGISTRY: dict[tuple[str, str, str], Any] = {}


def fingerprint(*kernels: Callable) -> str:
    """A short hash of the source files (or code) that define ``kernels`` (jitted or not)."""
    h = hashlib.sha1()
    for k in kernels:
        fn = getattr(k, "py_func", k)
        try:
            h.update(Path(inspect.getsourcefile(fn) or "").read_bytes())
        except (OSError, TypeError):
            code = fn.__code__
            h.update(code.co_code + repr(code.co_consts).encode())
        h.update(f"{fn.__module__}.{fn.__qualname__}".encode())  # cached cores name it
    return h.hexdigest()[:12]


def register(kind: str, name: str, plugin: Any, *kernels: Callable) -> Tag:
    """Register ``plugin`` (an object with the kernels as attributes) and return its tag."""
    tag = Tag(kind, name, fingerprint(*kernels))
    _REGISTRY[(kind, name, tag.digest)] = plugin
    return tag


def lookup(tag_type: Any, kind: str) -> Any:
    """The plug-in registered for ``tag_type`` (a :class:`TagType` of ``kind``), or None."""
    if isinstance(tag_type, TagType) and tag_type.kind == kind:
        return _REGISTRY.get((kind, tag_type.plugin, tag_type.digest))
    return None


def _tags_in(typ: Any) -> list[TagType]:
    """The tag types in a numba type, in order: itself, or inside its tuples and the fields
    of a StructRef (an env step's one argument, :mod:`afo_gym.bundle`)."""
    if isinstance(typ, TagType):
        return [typ]
    if isinstance(typ, tuple | types.BaseTuple):
        inner = typ if isinstance(typ, tuple) else typ.types
    elif isinstance(typ, types.StructRef):
        inner = list(typ.field_dict.values())
    else:
        return []
    return [t for item in inner for t in _tags_in(item)]


def compile_notice(dispatcher: Any, sig: tuple) -> str:
    """The line :func:`entry_point` prints when it compiles ``dispatcher`` for ``sig``:
    what (function and plug-ins), roughly how long, and where numba caches the result."""
    fn = dispatcher.py_func
    tags = ", ".join(f"{t.kind} {t.plugin}" for t in _tags_in(sig))
    where = getattr(dispatcher._cache, "_cache_path", None)
    return (f"afo-gym: compiling {fn.__module__}.{fn.__qualname__}" + (f" ({tags})" if tags
            else "") + " with numba, once: about 0.5-2 min; "
            + (f"cached in {where} (set NUMBA_CACHE_DIR to move it)" if where
               else "not cached"))


class _CompileNotice(event.Listener):
    """Prints :func:`compile_notice` when numba starts compiling ``dispatcher`` for ``sig``:
    its "numba:compile" event fires only after a cache miss."""

    def __init__(self, dispatcher: Any, sig: tuple) -> None:
        self.dispatcher, self.sig = dispatcher, sig

    def on_start(self, ev: event.Event) -> None:
        if ev.data["dispatcher"] is self.dispatcher:
            print(compile_notice(self.dispatcher, self.sig), file=sys.stderr, flush=True)

    def on_end(self, ev: event.Event) -> None:
        pass


def entry_point(dispatcher: Any, *args: Any) -> Callable:
    """The compiled function of ``dispatcher`` for the types of ``args`` (compiled, or loaded
    from numba's cache, on the first request).

    A cache miss (the first use after an install, or after an edit of the kernels) compiles
    for a minute or so: :func:`compile_notice` goes to stderr first; a cache hit is silent.
    Calling the result skips numba's per-call typing of every argument, so every later call
    MUST pass arguments of exactly these types (same dtypes, dimensions, layouts, tags).
    """
    sig = tuple(numba.typeof(a) for a in args)
    if sig not in dispatcher.overloads:
        with event.install_listener("numba:compile", _CompileNotice(dispatcher, sig)):
            dispatcher.compile(sig)
    return dispatcher.overloads[sig].entry_point
