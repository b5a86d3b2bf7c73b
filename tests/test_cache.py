"""Numba's cache stamps span the package: an edit of any module recompiles every kernel."""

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
