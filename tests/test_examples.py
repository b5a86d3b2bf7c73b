"""docs/examples/custom_plant.py: a plant written outside the package, end to end."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import afo_gym

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "custom_plant.py"


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("custom_plant_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve annotations through it
    spec.loader.exec_module(module)
    return module


def test_the_package_knows_nothing_of_the_example_plant(example):
    """The plug-in lives in the example alone: no file of afo_gym names it."""
    assert afo_gym.PLANTS["duffing"] is example.DUFFING
    for path in (ROOT / "afo_gym").rglob("*.py"):
        assert "duffing" not in path.read_text().lower(), path


def test_observer_tracks_the_user_plant_and_its_law_regulates(example):
    """With the compiled observer in the loop, x̂ converges to x (y is measured, the velocity
    estimated within a quarter of its RMS), and the user's PD law fed x̂ damps the forced
    oscillator well below its uncontrolled motion."""
    res = example.simulate("estimate")
    assert res["status"] == 0
    late = res["t"] >= 20.0
    x, err = res["x"][late], (res["x_hat"] - res["x"])[late]
    rms = np.sqrt(np.mean(x**2, axis=0))
    rms_err = np.sqrt(np.mean(err**2, axis=0))
    assert rms_err[0] < 1e-2 * rms[0] and rms_err[1] < 0.25 * rms[1]
    sim = example.Simulator(example.DUFFING, example.duffing_observer(), 1, 0.01, "imex")
    sim.reset([1.5, 0.0], [0.0, 0.0])
    open_loop = sim.advance(3000, record_every=1).x[:, 0]  # u = 0
    assert rms[0] < 0.5 * np.sqrt(np.mean(open_loop[late, 0] ** 2))


def test_user_plant_as_a_gymnasium_env_observes_only_the_estimate(example):
    obs, infos = example.env_rollout(seed=3, steps=200)
    assert len(infos) == 200
    estimates = np.array([i["state"] + i["estimation_error"] for i in infos])
    np.testing.assert_allclose(obs[1:], estimates.astype(np.float32), rtol=1e-6, atol=1e-6)
    # The reward is the documented quadratic regulation: −Σ x_i² − 0.01 a².
    x = np.array([i["state"] for i in infos])
    np.testing.assert_allclose([i["reward_state"] for i in infos], -np.sum(x**2, axis=1),
                               rtol=1e-12)


def test_user_plant_vector_env_equals_single_envs(example):
    vec = example.vector_rollout(seed=5, num_envs=3, steps=150)
    for i in range(3):
        obs, infos = example.env_rollout(seed=5 + i, steps=150)
        n = len(obs)
        np.testing.assert_array_equal(vec[:n, i], obs)
