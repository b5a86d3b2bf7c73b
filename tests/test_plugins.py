"""The plug-in dispatch (afo_gym/plugins.py, afo_gym/plants/base.py): a tag's type names its
plug-in and the source it was compiled from; the core calls the plug-in's own kernels with the
arguments of the documented signatures."""

from __future__ import annotations

import importlib.util
from dataclasses import astuple, dataclass

import numpy as np
import pytest
from numba import njit

from afo_gym import plugins
from afo_gym.control import Controller, ControllerSpec
from afo_gym.fuzzy import FuzzyGrid, TriangularPartition
from afo_gym.observer import ObserverConfig
from afo_gym.plants.base import PlantSpec, plant_spec, register_plant
from afo_gym.sim import Simulator

KERNEL_SOURCE = "from numba import njit\n\n@njit\ndef kernel(x):\n    return {} * x\n"


def _load(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.kernel


def test_fingerprint_follows_the_kernel_source(tmp_path):
    """Editing the file of a kernel changes its fingerprint (so its tag gets a new numba type
    and no cached core with the old kernel is reused); the same module and source give the
    same one (a new process finds its cache), the same source in another module another."""
    a, b = tmp_path / "plug_a.py", tmp_path / "plug_b.py"
    a.write_text(KERNEL_SOURCE.format(2.0))
    b.write_text(KERNEL_SOURCE.format(2.0))
    ka, kb = _load(a, "plug_a"), _load(b, "plug_b")
    assert plugins.fingerprint(ka) == plugins.fingerprint(_load(a, "plug_a"))
    assert plugins.fingerprint(ka) != plugins.fingerprint(kb)
    before = plugins.fingerprint(ka)
    a.write_text(KERNEL_SOURCE.format(3.0))
    assert plugins.fingerprint(ka) != before
    t1 = plugins.register("plant", "fp_probe", object(), kb)
    t2 = plugins.register("plant", "fp_probe", object(), ka)
    assert t1.numba_type != t2.numba_type


def test_lookup_returns_the_plugin_of_that_kind_only():
    probe = object()
    tag = plugins.register("controller", "lookup_probe", probe, _probe_law)
    assert plugins.lookup(tag.numba_type, "controller") is probe
    assert plugins.lookup(tag.numba_type, "plant") is None


@dataclass(frozen=True)
class _LinearParams:
    a: float = -3.0
    b: float = 2.0
    c: float = 5.0
    d: float = 0.7

    def to_array(self) -> np.ndarray:
        return np.array(astuple(self))


@njit
def _linear_f(x, u, p, out):
    out[0] = p[0] * x[0] + p[1] * u[0]


@njit
def _linear_rhs(t, x, u, w, p, dx):
    """ẋ1 = x2, ẋ2 = a x1 + b u + c w + d t."""
    dx[0] = x[1]
    dx[1] = p[0] * x[0] + p[1] * u[0] + p[2] * w[0] + p[3] * t


@njit
def _probe_law(t, x, u_ext, p, u):
    """u = p0 + p1 t + p2 x2 + u_ext: every argument of the law's signature shows."""
    u[0] = p[0] + p[1] * t + p[2] * x[1] + u_ext[0]


LINEAR = register_plant(PlantSpec("test_linear", (2,), 1, _linear_rhs, _linear_f, _LinearParams,
                                  n_exogenous=1))
PROBE = ControllerSpec("test_probe_law", _probe_law)


def test_core_calls_the_plugins_own_kernels_with_their_arguments():
    """Two Euler steps of a user's plant and controller through the core: ẋ at (t, x, u, w, p)
    and u at (t, x, u_ext, p) exactly as the kernels' signatures say (t = 0 and t = h)."""
    assert plant_spec("test_linear") is LINEAR
    grid = FuzzyGrid((TriangularPartition.uniform(-1.0, 1.0, 3),))
    obs = ObserverConfig(orders=(2,), grid=grid, eta_index=(0,), kappa="T1.1", k=2.0,
                         adaptation=False)
    h, w, p = 0.01, 0.3, _LinearParams(a=-1.5, b=0.5, c=2.0, d=4.0)
    sim = Simulator(LINEAR, obs, 1, h, "euler", params=p)
    sim.reset([0.2, -0.1], [0.2, -0.1], road=np.full((1, 10, 1), w))
    ctrl = Controller(PROBE, np.array([0.4, 3.0, -2.0]))
    rec = sim.advance(2, u=np.array([[0.25]]), controller=ctrl, record_every=1)
    x, t = np.array([0.2, -0.1]), 0.0
    for k in range(2):
        u = 0.4 + 3.0 * t - 2.0 * x[1] + 0.25
        assert rec.u[k, 0, 0] == pytest.approx(u, rel=1e-14)
        assert rec.f[k, 0, 0] == pytest.approx(p.a * x[0] + p.b * u, rel=1e-14)
        x = x + h * np.array([x[1], p.a * x[0] + p.b * u + p.c * w + p.d * t])
        t += h
    np.testing.assert_allclose(sim.x[0], x, rtol=1e-14)
