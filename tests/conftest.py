"""Test-session setup: every pytest-xdist worker compiles into a numba cache of its own.

Numba's on-disk cache rewrites a function's index and data files without a lock, so two
processes that compile the same function at once can leave one's index naming the other's
code.  The workers of ``python -m pytest`` (``-n 2`` in pyproject.toml) therefore each get a
folder of their own: ``<NUMBA_CACHE_DIR or .pytest_cache/numba>/<worker>`` (kept between
runs).  A run without workers keeps numba's cache as it is.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _WORKER:
    _BASE = os.environ.get("NUMBA_CACHE_DIR") or \
        Path(__file__).resolve().parents[1] / ".pytest_cache" / "numba"
    os.environ["NUMBA_CACHE_DIR"] = str(Path(_BASE) / _WORKER)
    if "numba" in sys.modules:  # imported by a plugin already: read the variable again
        from numba.core import config

        config.reload_config()
