"""The plug-in dispatch (afo_gym/plugins.py, afo_gym/plants/base.py): a tag's type names its
plug-in and the source it was compiled from; the core calls the plug-in's own kernels with the
arguments of the documented signatures."""

from __future__ import annotations

import importlib.util
from dataclasses import astuple, dataclass

import gymnasium as gym
import numpy as np
import pytest
from numba import njit

from afo_gym import plugins
from afo_gym._checks import UnexpectedKeywordError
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


@njit
def _rhs_no_w(t, x, u, dx):
    dx[0] = x[1]


@njit
def _f_extra(x, u, p, out, extra):
    out[0] = 0.0


@njit
def _law_no_t(x, u_ext, p, u):
    u[0] = 0.0


def _linear_spec(**changes):
    kw = dict(name="test_bad_spec", orders=(2,), n_inputs=1, rhs=_linear_rhs,
              unknown_f=_linear_f, params_cls=_LinearParams, n_exogenous=1)
    return PlantSpec(**{**kw, **changes})


@pytest.mark.parametrize("changes, match", [
    (dict(rhs=_rhs_no_w), r"rhs must have the signature rhs\(t, x, u, w, p, dx\), got "
                          r"_rhs_no_w\(t, x, u, dx\)"),
    (dict(unknown_f=_f_extra), r"unknown_f must have the signature unknown_f\(x, u, p, out\)"),
    (dict(rhs=_linear_rhs.py_func), "rhs must be a numba-jitted function"),
    (dict(orders=2), "orders must be a non-empty sequence of integers >= 1"),
    (dict(orders=("x",)), "orders must be a non-empty sequence"),
    (dict(orders=(None,)), "orders must be a non-empty sequence"),
    (dict(orders=(1.5,)), "orders must be a non-empty sequence"),
    (dict(orders=()), "orders must be a non-empty sequence"),
    (dict(default_observer=5), "default_observer must be None or a callable"),
    (dict(params_cls=5), "params_cls must be a dataclass"),
    (dict(n_inputs="1"), "n_inputs must be an integer"),
    (dict(state_names="x"), "state_names must be a tuple of strings"),
    (dict(state_names=(1, 2)), "state_names must be a tuple of strings"),
])
def test_plant_spec_rejects_bad_fields_when_built(changes, match):
    """A kernel of the wrong signature, bad orders or a default observer that is no callable
    raise naming the field when the spec is built (a wrong kernel was found by numba's typing
    of the core, after ~40 s, in 2200 characters); nothing is registered."""
    with pytest.raises(ValueError, match=match):
        _linear_spec(**changes)
    assert not any(key[1] == "test_bad_spec" for key in plugins._REGISTRY)


def test_plant_spec_keeps_integral_orders_and_validates_parameter_vectors():
    spec = _linear_spec(name="test_orders_spec", orders=[2.0])
    assert spec.orders == (2,) and spec.n_params == 4
    np.testing.assert_array_equal(spec.params_batch([1.0, 2.0, 3.0, 4.0], 2),
                                  [[1.0, 2.0, 3.0, 4.0]] * 2)
    with pytest.raises(ValueError, match="plant_params must have shape"):
        spec.params_batch(np.ones(5), 1)


@pytest.mark.parametrize("plant", [["mass_spring_damper"], 3, "no_such_plant"])
def test_unknown_plant_names_the_registered_ones(plant):
    with pytest.raises(ValueError, match="unknown plant.*registered: .*'mass_spring_damper'"):
        plant_spec(plant)
    with pytest.raises(ValueError, match="unknown plant.*registered"):
        gym.make("AFO-Plant-v0", plant=plant)


@pytest.mark.parametrize("changes, match", [
    (dict(law=_law_no_t), r"law must have the signature law\(t, x, u_ext, p, u\)"),
    (dict(law=_probe_law.py_func), "law must be a numba-jitted function"),
    (dict(n_params=0), "n_params must be an integer >= 1"),
    (dict(n_params=2.0), "n_params must be an integer"),
    (dict(n_states="2"), "n_states must be an integer"),
    (dict(name=""), "name must be a non-empty string"),
])
def test_controller_spec_rejects_bad_fields_when_built(changes, match):
    with pytest.raises(ValueError, match=match):
        ControllerSpec(**{"name": "test_bad_law", "law": _probe_law, **changes})


def test_a_users_law_declares_its_parameter_count():
    """n_params is optional (a spec without it passes any non-empty vector on, as before);
    declared, a Controller of another length raises."""
    Controller(PROBE, np.ones(2))
    counted = ControllerSpec("test_probe_law_counted", _probe_law, n_params=3)
    Controller(counted, np.array([0.4, 3.0, -2.0]))
    with pytest.raises(ValueError, match="must have 3 entries, got 2"):
        Controller(counted, np.ones(2))


def test_unknown_keyword_of_a_plants_default_observer_is_a_type_error():
    with pytest.raises(UnexpectedKeywordError, match="unexpected keyword argument 'foo'"):
        plant_spec("mass_spring_damper").observer(foo=1)
