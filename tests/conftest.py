"""Test-session setup: every pytest-xdist worker compiles into a numba cache of its own, and
reads the other workers' caches before it compiles.

Numba's on-disk cache rewrites a function's index and data files without a lock, so two
processes that compile the same function at once can leave one's index naming the other's
code.  The workers of ``python -m pytest`` (``-n 2`` in pyproject.toml) therefore each write
a folder of their own: ``<NUMBA_CACHE_DIR or .pytest_cache/numba>/<worker>`` (kept between
runs).  Reading is safe (numba replaces both files atomically and a missing one is a miss),
so a worker that does not find a kernel in its folder looks in the other workers' before it
compiles: a kernel is compiled about once per run, not once per worker.  A run without
workers keeps numba's cache as it is.
"""

from __future__ import annotations

import copy
import os
import sys
from pathlib import Path

_WORKER = os.environ.get("PYTEST_XDIST_WORKER")


def _read_peers(own: str, peers: list[str]) -> None:
    """On a miss in the cache folder ``own``, numba's cache looks up the same entry in the
    ``peers`` folders (read only; nothing changes if that numba internal is missing)."""
    try:
        from numba.core.caching import IndexDataCacheFile
    except ImportError:
        return
    load = IndexDataCacheFile.load

    def load_or_peer(self, key):
        data = load(self, key)
        if data is None and self._cache_path.startswith(own + os.sep):
            for peer in peers:
                other = copy.copy(self)
                other._cache_path = peer + self._cache_path[len(own):]
                other._index_path = os.path.join(other._cache_path, other._index_name)
                data = load(other, key)
                if data is not None:
                    break
        return data

    IndexDataCacheFile.load = load_or_peer


if _WORKER:
    _BASE = os.environ.get("NUMBA_CACHE_DIR") or \
        Path(__file__).resolve().parents[1] / ".pytest_cache" / "numba"
    _COUNT = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    os.environ["NUMBA_CACHE_DIR"] = str(Path(_BASE) / _WORKER)
    if "numba" in sys.modules:  # imported by a plugin already: read the variable again
        from numba.core import config

        config.reload_config()
    _read_peers(os.environ["NUMBA_CACHE_DIR"],
                [str(Path(_BASE) / f"gw{i}") for i in range(_COUNT) if f"gw{i}" != _WORKER])
