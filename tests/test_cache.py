"""Numba's cache stamps span the package: an edit of any module recompiles every kernel; the
test workers' caches (tests/conftest.py) load each other's entries."""

from __future__ import annotations

import numba
import numpy as np
from numba.core import config

import afo_gym  # noqa: F401  (installs the locators)
from afo_gym import _cache, fuzzy, sim


def test_package_kernels_are_stamped_with_every_source_file():
    assert config.CACHE_LOCATOR_CLASSES.startswith("afo_gym._cache.")
    for kernel in (sim._advance_range, fuzzy.cell_memberships):
        locator = kernel._cache._impl._locator
        assert isinstance(locator, _cache._PackageStamp)
        assert locator.get_source_stamp() == _cache.package_stamp()


def test_a_function_outside_the_package_keeps_numbas_stamp(tmp_path):
    @numba.njit(cache=True)
    def outside(x):
        return x + 1

    locator = outside._cache._impl._locator
    assert locator.get_source_stamp() != _cache.package_stamp()
    assert outside(np.int64(1)) == 2


def test_the_stamp_changes_with_any_kernel_source_only(tmp_path, monkeypatch):
    (tmp_path / "a.py").write_text("from numba import njit\nx = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.py").write_text("@njit\ndef y(): return 2\n")
    (tmp_path / "c.py").write_text("z = 3  # plain Python\n")
    monkeypatch.setattr(_cache, "PACKAGE", tmp_path)
    first = _cache.package_stamp()
    assert _cache.package_stamp() == first
    (tmp_path / "c.py").write_text("z = 30  # an edit outside the kernels\n")
    assert _cache.package_stamp() == first
    (tmp_path / "sub" / "b.py").write_text("@njit\ndef y(): return 20\n")  # a called kernel
    assert _cache.package_stamp() != first


PEER_PROBE = """
import os, runpy, sys
os.environ.update(PYTEST_XDIST_WORKER=sys.argv[1], PYTEST_XDIST_WORKER_COUNT="2",
                  NUMBA_CACHE_DIR=sys.argv[2])
runpy.run_path(sys.argv[3])  # the workers' cache setup, as a worker runs it
import numpy as np
import toy
print(toy.f(np.arange(5.0)), sum(toy.f.stats.cache_hits.values()),
      sum(toy.f.stats.cache_misses.values()))
"""


def test_a_worker_loads_what_the_other_compiled_and_writes_only_its_own_cache(tmp_path):
    """tests/conftest.py: each pytest-xdist worker writes its own numba cache folder and, on
    a miss there, loads the other worker's entry instead of compiling it again."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    (tmp_path / "toy.py").write_text("from numba import njit\n\n\n@njit(cache=True)\n"
                                     "def f(x):\n    return (x * x).sum()\n")
    cache = tmp_path / "cache"
    conftest = Path(__file__).with_name("conftest.py")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(tmp_path), *filter(None, [os.environ.get("PYTHONPATH")])]))  # finds toy.py

    def worker(name: str) -> list[str]:
        out = subprocess.run([sys.executable, "-c", PEER_PROBE, name, str(cache),
                              str(conftest)], capture_output=True, text=True, env=env,
                             timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        return out.stdout.split()

    assert worker("gw0") == ["30.0", "0", "1"]  # compiled: a miss, written to gw0
    assert worker("gw1") == ["30.0", "1", "0"]  # gw0's entry loaded: a hit, nothing compiled
    assert list((cache / "gw0").rglob("*.nbc")) and not list((cache / "gw1").rglob("*.nbc"))
