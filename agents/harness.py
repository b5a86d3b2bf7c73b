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
  per-state scales s of :data:`ERROR_SCALES` (1.0 ≈ an error as large as the signal).
* ``terminated``, ``diverged`` (observer), ``length`` (control steps), ``duration`` (s),
  ``return``: the sum of the env's rewards (termination penalty included).

Mass–spring–damper: ``rms_regulation_error`` (x1 − r, m), ``peak_regulation_error``,
``control_effort`` (N² s), per-state and ``rms_estimation_error`` (scales 1 m, 1 m/s).
A diverged episode's record is cut before its first non-finite sample.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym.envs.half_car import HalfCarTask
from afo_gym.metrics import dynamic_tire_load_ratio, peak, rms, weighted_rms
from afo_gym.plants import half_car
from agents.classic import BacksteppingController, PassiveController
from agents.estimators import EKFController

G = 9.81
#: Per-state scales of ``rms_estimation_error``: about the RMS of each state of the passive
#: half-car on the paper's bump (1 cm, 0.1 m/s, 0.01 rad, 0.1 rad/s, 1 cm, 0.25 m/s, ...).
ERROR_SCALES = {
    "half_car": np.array([0.01, 0.1, 0.01, 0.1, 0.01, 0.25, 0.01, 0.25]),
    "mass_spring_damper": np.array([1.0, 1.0]),
}
STATE_NAMES = {"half_car": half_car.STATE_NAMES, "mass_spring_damper": ("x1", "x2")}
_KEYS = {
    "half_car": ("state", "heave_acc", "pitch_acc", "suspension_travel", "tire_deflection",
                 "force", "estimation_error", "observer_diverged", "reward"),
    "mass_spring_damper": ("state", "reference", "force", "estimation_error",
                           "observer_diverged", "reward"),
}
ControllerFactory = Callable[[Any], Any]

_ROAD = dict(road="bump", noise_std=0.0, sprung_mass_scale=1.0, init_state_std=0.0)
#: Half-car evaluation scenarios: env keyword arguments that fix road, noise and load.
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
    plant: str  # "half_car" or "mass_spring_damper"
    control_period: float
    signals: dict[str, np.ndarray]
    terminated: bool
    params: Any  # the nominal plant parameters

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
    plant = "half_car" if isinstance(base.task, HalfCarTask) else "mass_spring_damper"
    keys = _KEYS[plant]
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
    return [Record(seed=s, plant=plant, control_period=base.task.settings.control_period,
                   signals={k: v[i, :length[i]] for k, v in stacked.items()},
                   terminated=bool(terminated[i]), params=base.nominal_params)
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
                           "return": float(np.sum(sig["reward"]))}
    end = _finite_prefix(sig)
    names = STATE_NAMES[record.plant]
    values = (_half_car if record.plant == "half_car" else _mass_spring_damper)(
        record, {k: v[:end] for k, v in sig.items()}) if end else {}
    err = values.pop("est_err", np.full(len(names), np.nan))
    out.update(values)
    out.update({f"est_err_{name}": float(e) for name, e in zip(names, err, strict=True)})
    out["rms_estimation_error"] = float(np.sqrt(np.mean((err / ERROR_SCALES[record.plant])
                                                        ** 2)))
    return out


def _half_car(record: Record, s: dict[str, np.ndarray]) -> dict[str, Any]:
    p, dt = record.params, record.control_period
    x, u = s["state"], s["force"]
    corner = np.stack([x[:, 1] - p.a * x[:, 3] * np.cos(x[:, 2]),
                       x[:, 1] + p.b * x[:, 3] * np.cos(x[:, 2])], axis=1)
    v_rel = corner - x[:, [5, 7]]
    static = np.array([p.m_s * p.b / (p.a + p.b) + p.m_uf, p.m_s * p.a / (p.a + p.b) + p.m_ur])
    dtl = dynamic_tire_load_ratio(s["tire_deflection"] * np.array([p.K_tf, p.K_tr]),
                                  static * G)
    return {
        "rms_heave_acc": float(rms(s["heave_acc"])),
        "peak_heave_acc": float(peak(s["heave_acc"])),
        "wk_rms_heave_acc": weighted_rms(s["heave_acc"], 1.0 / dt),
        "rms_pitch_acc": float(rms(s["pitch_acc"])),
        "rms_travel": float(rms(s["suspension_travel"], axis=None)),
        "max_travel": float(peak(s["suspension_travel"], axis=None)),
        "dtl_front": float(dtl[0]),
        "dtl_rear": float(dtl[1]),
        "control_effort": float(np.sum(u**2) * dt),
        "control_energy": float(np.sum(np.abs(u * v_rel)) * dt),
        "est_err": rms(s["estimation_error"]),
    }


def _mass_spring_damper(record: Record, s: dict[str, np.ndarray]) -> dict[str, Any]:
    e = s["state"][:, 0] - s["reference"][:, 0]
    return {
        "rms_regulation_error": float(rms(e)),
        "peak_regulation_error": float(peak(e)),
        "control_effort": float(np.sum(s["force"] ** 2) * record.control_period),
        "est_err": rms(s["estimation_error"]),
    }


def evaluate(env_id: str, env_kwargs: dict[str, Any], controller_factory: ControllerFactory,
             seeds: Sequence[int], n_envs: int | None = None,
             max_episode_steps: int | None = None) -> list[dict[str, Any]]:
    """One metrics dict per seed (see :func:`rollout` and :func:`episode_metrics`)."""
    return [episode_metrics(r) for r in rollout(env_id, env_kwargs, controller_factory, seeds,
                                                n_envs, max_episode_steps)]
