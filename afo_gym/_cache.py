"""Numba's on-disk cache, told that afo-gym's compiled kernels span files.

Numba reuses a cached function as long as the source file that defines it is unchanged; it
does not look at the files of the functions it calls and inlines.  afo-gym's kernels are
built from several modules (the core in ``sim.py`` inlines ``fuzzy.py``'s memberships and
``observer.py``'s corrective terms, an env's step inlines its task's reward), so an edit of
one of those would leave stale machine code in use.  The locators below stamp every
function defined inside the package with a hash of all the package's kernel sources (the
modules that define compiled functions) instead: an edit of any of them recompiles every
kernel, never a stale one; an edit elsewhere (the envs' Python side, the commands) compiles
nothing.  Functions outside the package (a
user's plug-in) keep numba's own stamp; the tags of plug-ins carry a fingerprint of their
source anyway (:mod:`afo_gym.plugins`).  In a cache directory (``NUMBA_CACHE_DIR``, the
per-user folder) a module's kernels live in a folder named by its place in the package, so
that every install of the same sources finds them.  A user's own
``NUMBA_CACHE_LOCATOR_CLASSES`` wins.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

from numba.core import caching, config

PACKAGE = Path(__file__).resolve().parent


#: What marks a kernel source: a module that compiles functions or overloads.
KERNEL_MARKERS = (b"njit", b"overload")


@lru_cache(maxsize=8)
def _digest(stamps: tuple[tuple[str, int, int], ...]) -> bytes:
    """sha256 over the kernel sources' names (relative to the package) and contents;
    memoised on their (path, mtime, size) so that an unchanged tree is hashed once."""
    h = hashlib.sha256()
    for path, _, _ in stamps:
        text = Path(path).read_bytes()
        if any(m in text for m in KERNEL_MARKERS):
            h.update(str(Path(path).relative_to(PACKAGE)).encode())
            h.update(text)
    return h.digest()


def package_stamp() -> bytes:
    """A hash of the package's kernel sources (re-hashed when a file changes)."""
    stats = ((f, f.stat()) for f in sorted(PACKAGE.rglob("*.py")))
    return _digest(tuple((str(f), st.st_mtime_ns, st.st_size) for f, st in stats))


def _in_package(py_file: str) -> bool:
    """Whether ``py_file`` is one of the package's modules."""
    return Path(py_file).resolve().is_relative_to(PACKAGE)


class _PackageStamp:
    """Stamp functions defined inside the package with :func:`package_stamp`, and name their
    folder in a cache directory by the module's place in the package, not by where the
    package is installed."""

    _py_file: str

    def get_source_stamp(self):
        if _in_package(self._py_file):
            return package_stamp()
        return super().get_source_stamp()

    @classmethod
    def get_suitable_cache_subpath(cls, py_file: str) -> str:
        """``afo_gym_envs`` for ``afo_gym/envs/*.py`` (numba: the folder's name and a hash of
        its absolute path): two installs of the same sources, a checkout and its wheel, share
        one ``NUMBA_CACHE_DIR``; installs of other sources replace each other's entries (the
        stamp tells them apart), never load them."""
        if _in_package(py_file):
            return "_".join(Path(py_file).resolve().parent.relative_to(PACKAGE.parent).parts)
        return super().get_suitable_cache_subpath(py_file)


class UserProvidedLocator(_PackageStamp, caching.UserProvidedCacheLocator):
    """``NUMBA_CACHE_DIR``, package-stamped."""


class InTreeLocator(_PackageStamp, caching.InTreeCacheLocator):
    """``__pycache__`` beside the module, package-stamped."""


class UserWideLocator(_PackageStamp, caching.UserWideCacheLocator):
    """The per-user cache folder (read-only installs), package-stamped."""


def install() -> None:
    """Use these locators (numba's own order) for every cached function defined from now on,
    unless the user chose locators of their own."""
    if not config.CACHE_LOCATOR_CLASSES:
        config.CACHE_LOCATOR_CLASSES = ",".join(
            [f"{__name__}.{cls.__name__}" for cls in (UserProvidedLocator, InTreeLocator,
                                                      UserWideLocator)]
            + ["IPythonCacheLocator", "ZipCacheLocator"])


install()  # on import: afo_gym/__init__.py imports this module before any kernel
