"""The one evaluation harness: episodes of a controller on the native vector env, and metrics.

:func:`rollout` runs one episode per seed (element i of the vector env seeded ``seeds[i]``,
exactly a single env seeded so) and keeps each element's record up to its first
``terminated``/``truncated`` (NEXT_STEP autoreset: what follows is ignored).
:func:`episode_metrics` turns a record into numbers; :func:`evaluate` does both.

Metric definitions (half-car; every RMS is over the control steps of the episode):

* ``rms_heave_acc``, ``peak_heave_acc``, ``wk_rms_heave_acc`` (ISO 2631-1 Wk weighted,
  fs = 1/control_period), ``rms_pitch_acc``: body accelerations, m/s² and rad/s².
* ``rms_travel``, ``max_travel``: suspension travel z_s − z_u of both corners, m.
* ``dtl_front``, ``dtl_rear``: RMS of K_t (z_u − z_r) over the static wheel load
  (m_s b/(a+b) + m_uf) g, resp. (m_s a/(a+b) + m_ur) g, nominal masses, g = 9.81.
* ``control_effort`` = ∫ Σ u² dt (N² s); ``control_energy`` = ∫ Σ |u v_rel| dt (J), the
  actuator's absolute mechanical work, v_rel = ż_s − ż_u at the end of each period.
* ``est_err_<state>``: RMS of x̂ − x per state (the observer's, or the controller's own
  ``estimate`` when it has one, e.g. :class:`agents.estimators.EKFController`);
  ``rms_estimation_error`` = sqrt(mean_i (est_err_i / s_i)²), dimensionless, with the
  per-state scales s of the task's ``error_scales`` (1.0 ≈ an error as large as the signal).
* ``terminated``, ``diverged`` (observer), ``length`` (control steps), ``duration`` (s),
  ``return``: the sum of the env's rewards (termination penalty included).

Mass–spring–damper: ``rms_regulation_error`` (x1 − r, m), ``peak_regulation_error``,
``control_effort`` (N² s), per-state and ``rms_estimation_error`` (scales 1 m, 1 m/s).
Any other task: what its :meth:`~afo_gym.envs.batch.Task.episode_metrics` returns.

The harness asks the task for everything plant-specific: the signals to record
(``metric_signals``), the state names, the error scales and the metrics.  A diverged
episode's record is cut before its first non-finite sample.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym.envs.batch import Task
from afo_gym.metrics import rms
from agents.classic import BacksteppingController, PassiveController
from agents.estimators import EKFController

ControllerFactory = Callable[[Any], Any]

_ROAD = dict(road="bump", paper_episode=True, noise_std=0.0, sprung_mass_scale=1.0,
             init_state_std=0.0)
#: Half-car evaluation scenarios: env keyword arguments that fix road, noise and load
#: (``paper_episode=True``: the paper's bump, not one drawn per episode).
SCENARIOS: dict[str, dict[str, Any]] = {
    "bump": _ROAD,
    "bump_noise": {**_ROAD, "noise_std": 1e-3},
    **{f"iso_{c}_{v}": {**_ROAD, "road": "iso8608", "road_class": c, "speed": float(v)}
       for c in "BCD" for v in (10, 25)},
    "mass_0.8": {**_ROAD, "sprung_mass_scale": 0.8},
    "mass_1.2": {**_ROAD, "sprung_mass_scale": 1.2},
}


@dataclass
class Record:
    """One episode: per-step signals (first axis = control step) and how it ended."""

    seed: int
    task: Task  # what the episode ran (plant, metrics, error scales)
    control_period: float
    signals: dict[str, np.ndarray]
    terminated: bool

    @property
    def plant(self) -> str:
        return self.task.plant.name

    @property
    def length(self) -> int:
        return len(self.signals["state"])


def passive(env: Any) -> PassiveController:
    """Factory of u = 0."""
    return PassiveController.from_env(env)


def backstepping(env: Any) -> BacksteppingController:
    """Factory of law (46) on the env's observation, from the nominal parameters."""
    base = env.unwrapped
    return BacksteppingController(base.nominal_params, base.max_force)


def with_ekf(factory: ControllerFactory) -> ControllerFactory:
    """The controller of ``factory`` fed an EKF estimate (env with observe="measurement")."""
    return lambda env: EKFController(factory(env), env)


def rollout(env_id: str, env_kwargs: dict[str, Any], controller_factory: ControllerFactory,
            seeds: Sequence[int], n_envs: int | None = None,
            max_episode_steps: int | None = None) -> list[Record]:
    """One episode per seed, ``n_envs`` (default: all) elements of the vector env at a time."""
    seeds = [int(s) for s in seeds]
    n_envs = n_envs or len(seeds)
    records: list[Record] = []
    for lo in range(0, len(seeds), n_envs):
        records += _rollout_batch(env_id, env_kwargs, controller_factory, seeds[lo:lo + n_envs],
                                  max_episode_steps)
    return records


def _rollout_batch(env_id: str, env_kwargs: dict[str, Any], factory: ControllerFactory,
                   seeds: list[int], max_episode_steps: int | None) -> list[Record]:
    extra = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    env = gym.make_vec(env_id, num_envs=len(seeds), vectorization_mode="vector_entry_point",
                       **env_kwargs, **extra)
    base = env.unwrapped
    keys = base.task.metric_signals
    n = len(seeds)
    controller = factory(env)
    obs, _ = env.reset(seed=seeds)
    action, state = controller.predict(obs, None, np.ones(n, bool), True)
    steps: dict[str, list[np.ndarray]] = {k: [] for k in (*keys, "observation")}
    length, terminated, alive = np.zeros(n, int), np.zeros(n, bool), np.ones(n, bool)
    done = np.zeros(n, bool)
    while alive.any():
        restarted = done  # NEXT_STEP: an element done last step restarts in this one
        obs, _, term, trunc, info = env.step(action)
        action, state = controller.predict(obs, state, restarted, True)
        done = term | trunc
        estimate = getattr(controller, "estimate", None)
        if estimate is not None:
            info["estimation_error"] = estimate - info["state"]
        for k in keys:
            steps[k].append(np.asarray(info[k]))
        steps["observation"].append(obs)
        length += alive
        terminated |= alive & term
        alive &= ~done
    env.close()
    stacked = {k: np.stack(v, axis=1) for k, v in steps.items()}
    return [Record(seed=s, task=base.task, control_period=base.task.settings.control_period,
                   signals={k: v[i, :length[i]] for k, v in stacked.items()},
                   terminated=bool(terminated[i]))
            for i, s in enumerate(seeds)]


def _finite_prefix(signals: dict[str, np.ndarray]) -> int:
    """Steps before the first non-finite sample of any signal."""
    bad = np.zeros(len(signals["state"]), bool)
    for v in signals.values():
        if v.dtype.kind == "f":
            bad |= ~np.isfinite(v.reshape(len(v), -1)).all(axis=1)
    return int(np.argmax(bad)) if bad.any() else len(bad)


def episode_metrics(record: Record) -> dict[str, Any]:
    """The metrics of one episode (module docstring); NaN where nothing finite is left."""
    sig = record.signals
    out: dict[str, Any] = {"seed": record.seed, "length": record.length,
                           "duration": record.length * record.control_period,
                           "terminated": record.terminated,
                           "diverged": bool(sig["observer_diverged"].any()),
                           "return": float(np.sum(sig["reward_total"]))}
    end = _finite_prefix(sig)
    task = record.task
    names = task.plant.state_names
    err = np.full(len(names), np.nan)
    if end:
        finite = {k: v[:end] for k, v in sig.items()}
        out.update(task.episode_metrics(finite, record.control_period))
        err = rms(finite["estimation_error"])
    out.update({f"est_err_{name}": float(e) for name, e in zip(names, err, strict=True)})
    out["rms_estimation_error"] = float(np.sqrt(np.mean((err / task.error_scales) ** 2)))
    return out


def evaluate(env_id: str, env_kwargs: dict[str, Any], controller_factory: ControllerFactory,
             seeds: Sequence[int], n_envs: int | None = None,
             max_episode_steps: int | None = None) -> list[dict[str, Any]]:
    """One metrics dict per seed (see :func:`rollout` and :func:`episode_metrics`)."""
    return [episode_metrics(r) for r in rollout(env_id, env_kwargs, controller_factory, seeds,
                                                n_envs, max_episode_steps)]
