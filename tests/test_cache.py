"""Numba's cache stamps span the package: an edit of any module recompiles every kernel; the
test workers' caches (tests/conftest.py) load each other's entries."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
from numba.core import config

import afo_gym  # noqa: F401  (installs the locators)
from afo_gym import _cache, fuzzy, sim


def run_probe(probe: str, *args: str, env: dict[str, str], cwd: Path | None = None
              ) -> list[str]:
    """The words ``probe`` (Python code run with ``args``) prints in a fresh process."""
    out = subprocess.run([sys.executable, "-c", probe, *args], capture_output=True, text=True,
                         env=env, cwd=cwd, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.split()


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
    (tmp_path / "toy.py").write_text("from numba import njit\n\n\n@njit(cache=True)\n"
                                     "def f(x):\n    return (x * x).sum()\n")
    cache = tmp_path / "cache"
    conftest = Path(__file__).with_name("conftest.py")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(tmp_path), *filter(None, [os.environ.get("PYTHONPATH")])]))  # finds toy.py

    def worker(name: str) -> list[str]:
        return run_probe(PEER_PROBE, name, str(cache), str(conftest), env=env)

    assert worker("gw0") == ["30.0", "0", "1"]  # compiled: a miss, written to gw0
    assert worker("gw1") == ["30.0", "1", "0"]  # gw0's entry loaded: a hit, nothing compiled
    assert list((cache / "gw0").rglob("*.nbc")) and not list((cache / "gw1").rglob("*.nbc"))


INSTALL_PROBE = """
import sys
import numpy as np
import afo_gym
from afo_gym import fuzzy
assert afo_gym.__file__.startswith(sys.argv[1]), afo_gym.__file__  # this copy, not the checkout
idx = np.zeros(2, np.int64)
n = fuzzy.kron_rows(np.array([[1, 3, 1, 0]]), np.array([0]), np.array([2]), idx)
print(n, *idx, sum(fuzzy.kron_rows.stats.cache_hits.values()),
      sum(fuzzy.kron_rows.stats.cache_misses.values()))
"""


def test_two_installs_of_the_same_sources_share_a_cache_directory(tmp_path):
    """The package's kernels are cached under a folder named by their module's place in the
    package (afo_gym/_cache.py), so a second install elsewhere (the wheel of a checkout, a
    second venv) loads what the first compiled instead of compiling it again."""
    cache = tmp_path / "cache"

    def install_and_run(where: str) -> list[str]:
        root = tmp_path / where
        shutil.copytree(Path(afo_gym.__file__).parent, root / "afo_gym",
                        ignore=shutil.ignore_patterns("__pycache__"))
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(root))
        return run_probe(INSTALL_PROBE, str(root), env=env, cwd=tmp_path)

    assert install_and_run("first") == ["2", "0", "1", "0", "1"]  # compiled: a miss
    assert install_and_run("second") == ["2", "0", "1", "1", "0"]  # loaded: a hit
    package = Path(afo_gym.__file__).parent  # folders named by the package's own folders
    names = {"_".join(d.relative_to(package.parent).parts) for d in package.rglob("*")
             if d.is_dir()} | {"afo_gym"}
    folders = {p.name for p in cache.iterdir()}
    assert "afo_gym" in folders and folders <= names  # no install path in any name
