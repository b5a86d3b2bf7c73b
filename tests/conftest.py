"""Test-session setup: every pytest-xdist worker compiles into a numba cache of its own.

Numba's on-disk cache rewrites a function's index and data files without a lock, so two
processes that compile the same function at once can leave one's index naming the other's
code.  The workers of ``python -m pytest`` (``-n 2`` in pyproject.toml) therefore each get
``.pytest_cache/numba/<worker>`` (kept between runs); a run without workers, or with
``NUMBA_CACHE_DIR`` set, keeps its cache.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _WORKER and "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = str(Path(__file__).resolve().parents[1] / ".pytest_cache"
                                        / "numba" / _WORKER)
    if "numba" in sys.modules:  # imported by a plugin already: read the variable again
        from numba.core import config

        config.reload_config()
