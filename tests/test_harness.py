"""The evaluation harness and the EKF-fed controller against hand computations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from afo_gym.envs.half_car import G, HalfCarTask
from afo_gym.metrics import weighted_rms
from agents.classic import BacksteppingController
from agents.estimators import EKFController
from agents.harness import (
    backstepping,
    episode_metrics,
    evaluate,
    passive,
    rollout,
    with_ekf,
)

HC, MSD = "AFO-HalfCar-v0", "AFO-MassSpringDamper-v0"
HALF_CAR_SCALES = HalfCarTask.error_scales
ISO = dict(road="iso8608", road_class="C", speed=20.0, noise_std=1e-3)


def manual_rollout(env_id: str, kwargs: dict, seed: int, steps: int, controller) -> dict:
    """A single env driven by hand, collecting the info keys the harness uses."""
    env = gym.make(env_id, max_episode_steps=steps, **kwargs)
    obs, _ = env.reset(seed=seed)
    keys = ("state", "heave_acc", "suspension_travel", "tire_deflection", "force",
            "estimation_error", "reward_total") if env_id == HC else (
        "state", "reference", "force", "estimation_error", "reward_total")
    out: dict[str, list] = {k: [] for k in keys}
    done = False
    while not done:
        action, _ = controller.predict(obs)
        obs, _, term, trunc, info = env.step(action)
        for k in keys:
            out[k].append(info[k])
        done = term or trunc
    return {k: np.array(v) for k, v in out.items()}


def test_metrics_equal_hand_computations_on_a_short_episode():
    steps, seed = 150, 3
    env = gym.make(HC, **ISO)
    ctrl = BacksteppingController(env.unwrapped.nominal_params, env.unwrapped.max_force)
    ref = manual_rollout(HC, ISO, seed, steps, ctrl)
    m = evaluate(HC, ISO, backstepping, [seed], max_episode_steps=steps)[0]
    p, dt = env.unwrapped.nominal_params, 0.005
    assert m["length"] == steps and not m["terminated"] and not m["diverged"]
    assert m["return"] == pytest.approx(np.sum(ref["reward_total"]), rel=1e-12)
    acc = ref["heave_acc"]
    assert m["rms_heave_acc"] == pytest.approx(np.sqrt(np.mean(acc**2)), rel=1e-12)
    assert m["peak_heave_acc"] == pytest.approx(np.abs(acc).max(), rel=1e-12)
    assert m["wk_rms_heave_acc"] == pytest.approx(weighted_rms(acc, 200.0), rel=1e-12)
    assert m["rms_travel"] == pytest.approx(np.sqrt(np.mean(ref["suspension_travel"] ** 2)))
    front_load = (p.m_s * p.b / (p.a + p.b) + p.m_uf) * G
    assert m["dtl_front"] == pytest.approx(
        np.sqrt(np.mean((p.K_tf * ref["tire_deflection"][:, 0]) ** 2)) / front_load)
    assert m["control_effort"] == pytest.approx(np.sum(ref["force"] ** 2) * dt)
    x = ref["state"]
    v_rel_rear = x[:, 1] + p.b * x[:, 3] * np.cos(x[:, 2]) - x[:, 7]
    v_rel_front = x[:, 1] - p.a * x[:, 3] * np.cos(x[:, 2]) - x[:, 5]
    assert m["control_energy"] == pytest.approx(
        dt * np.sum(np.abs(ref["force"][:, 0] * v_rel_front)
                    + np.abs(ref["force"][:, 1] * v_rel_rear)))
    err = np.sqrt(np.mean(ref["estimation_error"] ** 2, axis=0))
    assert m["est_err_z_uf_dot"] == pytest.approx(err[5])
    assert m["rms_estimation_error"] == pytest.approx(
        np.sqrt(np.mean((err / HALF_CAR_SCALES) ** 2)))


def test_mass_spring_damper_metrics():
    steps = 120
    env = gym.make(MSD)
    ref = manual_rollout(MSD, {}, 0, steps, passive(env))
    m = evaluate(MSD, {}, passive, [0], max_episode_steps=steps)[0]
    e = ref["state"][:, 0] - ref["reference"][:, 0]
    assert m["rms_regulation_error"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-12)
    assert m["control_effort"] == 0.0
    assert m["return"] == pytest.approx(np.sum(ref["reward_total"]), rel=1e-12)
    assert m["est_err_x2"] == pytest.approx(np.sqrt(np.mean(ref["estimation_error"][:, 1] ** 2)))


def test_vector_evaluation_equals_single_env_evaluation():
    seeds = [0, 1, 2]
    kw = {**ISO, "observe": "measurement"}
    together = evaluate(HC, kw, with_ekf(backstepping), seeds, max_episode_steps=80)
    alone = evaluate(HC, kw, with_ekf(backstepping), seeds, n_envs=1, max_episode_steps=80)
    assert together == alone
    assert len({m["rms_heave_acc"] for m in together}) == 3  # the seeds differ


def test_ekf_controller_error_is_bounded_and_far_below_the_initial_error():
    kw = dict(observe="measurement", init_state_std=2.0, paper_episode=True)
    rec = rollout(HC, kw, with_ekf(backstepping), [0])[0]
    assert rec.length == 1000 and not rec.terminated
    err = np.abs(rec.signals["estimation_error"]) / HALF_CAR_SCALES
    x0 = gym.make(HC, **kw).reset(seed=0)[1]["state"]  # x̂(0) = 0: the initial error is -x(0)
    initial = (np.abs(x0) / HALF_CAR_SCALES).max()
    assert initial > 1.0
    assert np.isfinite(err).all() and err.max() < 2.0 * initial  # bounded, bumps included
    # after the transient (0.1 s), away from the bumps' own transients (0.5 s and 3 s)
    assert err[20:100].max() < 0.01 * initial and err[200:600].max() < 0.01 * initial


def test_ekf_controller_single_observation_and_episode_start():
    env = gym.make(HC, observe="measurement", init_state_std=1.0)
    base = env.unwrapped
    ctrl = EKFController(BacksteppingController(base.nominal_params, base.max_force), env)
    obs, _ = env.reset(seed=0)
    action, _ = ctrl.predict(obs)
    assert action.shape == (2,) and ctrl.estimate.shape == (1, 8)
    for _ in range(30):
        obs, *_ = env.step(action)
        action, _ = ctrl.predict(obs, episode_start=np.array([False]))
    assert np.abs(ctrl.estimate).max() > 0
    ctrl.predict(np.zeros(4), episode_start=np.array([True]))  # restarted at rest: stays there
    np.testing.assert_allclose(ctrl.estimate, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="measurement"):
        EKFController(ctrl.controller, gym.make(HC))


def test_diverged_observer_is_flagged_and_cut_before_non_finite_samples():
    m = evaluate(HC, {"kappa": "T1.4", "dt": 0.0025, "method": "rk4"}, passive, [0],
                 max_episode_steps=300)[0]
    assert m["terminated"] and m["diverged"] and m["length"] < 300
    assert all(np.isfinite(v) for k, v in m.items() if k.startswith("rms_"))


def test_episode_metrics_of_records_match_evaluate():
    recs = rollout(HC, {}, passive, [0, 1], max_episode_steps=40)
    assert [episode_metrics(r) for r in recs] == evaluate(HC, {}, passive, [0, 1],
                                                          max_episode_steps=40)
    assert all(r.signals["observation"].shape == (40, 8) for r in recs)
