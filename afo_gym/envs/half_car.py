"""AFO-HalfCar-v0: active suspension control from the adaptive fuzzy observer's estimates."""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from afo_gym._checks import check_bool, check_choice, check_number
from afo_gym.envs.base import AFOEnv
from afo_gym.envs.batch import (
    MAX_WEIGHT,
    EnvSettings,
    Episode,
    Task,
    draw_scale,
    resolve_step,
    scale_range,
    settings_dataclass,
)
from afo_gym.envs.rendering import render_half_car
from afo_gym.metrics import dynamic_tire_load_ratio, peak, rms, weighted_rms
from afo_gym.plants import half_car
from afo_gym.plants.half_car import HalfCarParams, accelerations
from afo_gym.roads import BumpRoad, FlatRoad, ISO8608Road
from afo_gym.sim import Simulator

#: Bounds of x̂ and of the observation: [z, ż, θ, θ̇, z_uf, ż_uf, z_ur, ż_ur] (m, m/s, rad, rad/s).
STATE_HIGH = np.array([0.5, 5.0, 0.5, 5.0, 0.5, 20.0, 0.5, 20.0])
ROADS = ("bump", "iso8608", "flat")
ROAD_CLASSES = tuple("ABCDEFGH")
#: Unless ``paper_episode``: each episode's bump is ``road_amplitude`` times a factor drawn
#: uniformly from this range, and both bumps come this many seconds (uniform) after the
#: paper's 0.5 s and 3 s.
BUMP_SCALE, BUMP_SHIFT = (0.5, 1.5), (-0.25, 0.5)
#: The largest magnitude of a membership universe's bound (``ranges``).
MAX_UNIVERSE = 1e6
#: RK4 step when ``dt=None``: two per 5 ms control period (< 2e-5 of a 1 ms run's range).
DEFAULT_DT = 2.5e-3
# Reward normalisations: 1 m/s², 1 rad/s², 5 cm of suspension travel, 1 cm of tire deflection.
_ACC_SCALE, _PITCH_SCALE, _TRAVEL_SCALE, _TIRE_SCALE = 1.0, 1.0, 0.05, 0.01
_RAMP_TIME = 0.5  # random roads fade in over this time so that the wheels start on them
G = 9.81  # for the static wheel loads of the dynamic tire load ratio


def check_ranges(name: str, value: Any, n: int) -> tuple[tuple[float, float], ...]:
    """``value`` as ``n`` (lo, hi) pairs of finite numbers, lo < hi, |lo|, |hi| <= 1e6 (the
    membership universes of the fuzzy inputs); else ValueError naming ``name``."""
    try:
        pairs = [tuple(pair) for pair in value]
    except TypeError:
        raise ValueError(f"{name} must be {n} (lo, hi) pairs, got {value!r}") from None
    if len(pairs) != n or any(len(pair) != 2 for pair in pairs):
        raise ValueError(f"{name} must be {n} (lo, hi) pairs, got {value!r}")
    out = []
    for i, pair in enumerate(pairs):
        lo, hi = (check_number(f"{name}[{i}]", v, -MAX_UNIVERSE, MAX_UNIVERSE, strict=False)
                  for v in pair)
        if not lo < hi:
            raise ValueError(f"{name}[{i}] must have lo < hi, got {pair!r}")
        out.append((lo, hi))
    return tuple(out)


@settings_dataclass
class HalfCarSettings(EnvSettings):
    """Every keyword argument of :class:`HalfCarEnv` (validated; see its docstring)."""

    control_period: float = 0.005
    max_force: float = 4000.0
    paper_episode: bool = False
    road: str = "bump"
    road_amplitude: float = 0.05
    road_class: str = "C"
    speed: float = 20.0
    sprung_mass_scale: float | tuple[float, float] = 1.0
    ranges: tuple[tuple[float, float], ...] = half_car.OBSERVER_RANGES
    w_heave_acc: float = 1.0
    w_pitch_acc: float = 0.5
    w_travel: float = 0.1
    w_tire: float = 0.1
    w_effort: float = 0.01
    max_travel: float = 0.2
    max_pitch: float = 0.3
    max_heave: float = 0.3

    def __post_init__(self) -> None:
        super().__post_init__()
        check_bool("paper_episode", self.paper_episode)
        check_choice("road", self.road, ROADS)
        check_number("speed", self.speed, 0.0, 100.0)
        for name in ("max_travel", "max_pitch", "max_heave"):
            check_number(name, getattr(self, name), 0.0, 1e3)
        check_number("road_amplitude", self.road_amplitude, 0.0, 1.0, strict=False)
        for name in ("w_heave_acc", "w_pitch_acc", "w_travel", "w_tire", "w_effort"):
            check_number(name, getattr(self, name), 0.0, MAX_WEIGHT, strict=False)
        scale_range("sprung_mass_scale", self.sprung_mass_scale)
        if not isinstance(self.road_class, str) or self.road_class.upper() not in ROAD_CLASSES:
            raise ValueError(f"road_class must be one of {''.join(ROAD_CLASSES)}, got "
                             f"{self.road_class!r}")
        object.__setattr__(self, "ranges", check_ranges("ranges", self.ranges,
                                                        half_car.N_STATES))

    def observer(self):
        return half_car.SPEC.observer(ranges=self.ranges, **self.observer_kwargs())


@njit(cache=True, _nrt=False)
def _evaluate(t, x, u, w, p, action, tp, ref, out):
    """Reward terms (see HalfCarEnv), reward, envelope flag and diagnostics of one element;
    tp = reward weights (5), limits (heave, pitch, travel)."""
    z_acc, pitch_acc, _, _ = accelerations(x, u, p)  # the body's: the road does not enter
    s3 = np.sin(x[2])
    tf = x[0] - p[4] * s3 - x[4]
    tr = x[0] + p[5] * s3 - x[6]
    df, dr = x[4] - w[0], x[6] - w[1]
    out[0] = -tp[0] * (z_acc / _ACC_SCALE) ** 2
    out[1] = -tp[1] * (pitch_acc / _PITCH_SCALE) ** 2
    out[2] = -tp[2] * ((tf / _TRAVEL_SCALE) ** 2 + (tr / _TRAVEL_SCALE) ** 2)
    out[3] = -tp[3] * ((df / _TIRE_SCALE) ** 2 + (dr / _TIRE_SCALE) ** 2)
    out[4] = -tp[4] * (action[0] ** 2 + action[1] ** 2)
    out[5] = out[0] + out[1] + out[2] + out[3] + out[4]
    outside = abs(x[0]) > tp[5] or abs(x[2]) > tp[6] or abs(tf) > tp[7] or abs(tr) > tp[7]
    out[6] = 1.0 if outside else 0.0
    out[7], out[8] = z_acc, pitch_acc
    out[9], out[10], out[11], out[12] = tf, tr, df, dr
    out[13], out[14] = w[0], w[1]


class HalfCarTask(Task):
    """Episode logic of the half-car (see :class:`HalfCarEnv`)."""

    kernel = _evaluate
    columns = {"reward_heave_acc": (0, 1), "reward_pitch_acc": (1, 2), "reward_travel": (2, 3),
               "reward_tire": (3, 4), "reward_effort": (4, 5), "reward_total": (5, 6),
               "envelope": (6, 7), "heave_acc": (7, 8), "pitch_acc": (8, 9),
               "suspension_travel": (9, 11), "tire_deflection": (11, 13), "road": (13, 15)}
    metric_signals = ("state", "heave_acc", "pitch_acc", "suspension_travel",
                      "tire_deflection", "force", "estimation_error", "observer_diverged",
                      "reward_total")

    def __init__(self, settings: HalfCarSettings) -> None:
        self.settings = s = settings
        self.nominal_params = HalfCarParams()
        self.plant = half_car.SPEC
        self.observer = s.observer()
        self.observe = s.observe
        self.method, self.dt, self.substeps = resolve_step(s, self.observer, DEFAULT_DT)
        self.max_force = np.full(2, s.max_force)
        self.noise_std = s.noise_std
        self.termination_penalty = s.termination_penalty
        self.state_high = STATE_HIGH
        self.default_horizon = int(round(5.0 / s.control_period))
        p = self.nominal_params
        self.wheelbase = p.a + p.b
        if s.road == "bump":
            bump = BumpRoad(amplitude=s.road_amplitude)
            self.road_model = bump
            self.road_speed = self.wheelbase / (bump.rear_start - bump.front_start)
        elif s.road == "iso8608":
            self.road_model = ISO8608Road(road_class=s.road_class, speed=s.speed,
                                          wheelbase=self.wheelbase)
            self.road_speed = s.speed
        else:
            self.road_model, self.road_speed = FlatRoad(), s.speed
        self._state_scale = np.array([0.02, 0.1, 0.01, 0.1, 0.005, 0.1, 0.005, 0.1])
        self.params = np.array([s.w_heave_acc, s.w_pitch_acc, s.w_travel, s.w_tire,
                                s.w_effort, s.max_heave, s.max_pitch, s.max_travel])
        self._grids: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}
        lo, hi = scale_range("sprung_mass_scale", s.sprung_mass_scale)
        self._fixed_params = self.nominal_params.scaled(lo).to_array() if lo == hi else None

    def sample_episode(self, rng: np.random.Generator, horizon: int) -> Episode:
        s = self.settings
        t, fixed_road = self._time_grid(horizon)
        if s.road == "iso8608":  # a new random road
            ramp = np.clip(t / _RAMP_TIME, 0.0, 1.0)
            road = self.road_model.sample(t, rng) * (ramp * ramp * (3 - 2 * ramp))[:, None]
        elif fixed_road is None:  # a bump of this episode's height and time
            paper = self.road_model
            shift = rng.uniform(*BUMP_SHIFT)
            road = BumpRoad(amplitude=paper.amplitude * rng.uniform(*BUMP_SCALE),
                            front_start=paper.front_start + shift,
                            rear_start=paper.rear_start + shift,
                            duration=paper.duration).sample(t)
        else:
            road = fixed_road
        mass = draw_scale(rng, "sprung_mass_scale", s.sprung_mass_scale)
        x0 = rng.normal(0.0, 1.0, 8) * self._state_scale * s.init_state_std \
            if s.init_state_std > 0 else np.zeros(8)
        params = self._fixed_params if self._fixed_params is not None else \
            self.nominal_params.scaled(mass).to_array()
        return Episode(x0=x0, x_hat0=np.zeros(8), road=road, plant_params=params)

    def _time_grid(self, horizon: int) -> tuple[np.ndarray, np.ndarray | None]:
        """The road's dt/2 grid for ``horizon`` control steps, and the road table on it when
        it is the same every episode (``paper_episode`` bump, flat); both cached (episode
        starts are frequent)."""
        if horizon not in self._grids:
            t = np.arange(self.table_points(horizon)) * (self.dt / 2)
            s = self.settings
            random = s.road == "iso8608" or (s.road == "bump" and not s.paper_episode)
            fixed = None if random else self.road_model.sample(t)
            for a in (t, fixed):
                if a is not None:
                    a.flags.writeable = False  # shared by every episode
            self._grids[horizon] = (t, fixed)
        return self._grids[horizon]

    #: Per-state scales of ``rms_estimation_error``: about the RMS of each state of the
    #: passive half-car on the paper's bump (1 cm, 0.1 m/s, 0.01 rad, 0.1 rad/s, 1 cm,
    #: 0.25 m/s, ...).
    error_scales = np.array([0.01, 0.1, 0.01, 0.1, 0.01, 0.25, 0.01, 0.25])

    def episode_metrics(self, signals: dict[str, np.ndarray], control_period: float
                        ) -> dict[str, float]:
        """Ride metrics of one episode (definitions in :mod:`agents.harness`)."""
        p, dt, s = self.nominal_params, control_period, signals
        x, u = s["state"], s["force"]
        corner = np.stack([x[:, 1] - p.a * x[:, 3] * np.cos(x[:, 2]),
                           x[:, 1] + p.b * x[:, 3] * np.cos(x[:, 2])], axis=1)
        v_rel = corner - x[:, [5, 7]]
        static = np.array([p.m_s * p.b / (p.a + p.b) + p.m_uf,
                           p.m_s * p.a / (p.a + p.b) + p.m_ur])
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
        }

    def render_frame(self, sim: Simulator, i: int) -> np.ndarray:
        """The car of element ``i`` on the road ahead and behind it."""
        rx = np.linspace(-3.0, 3.0, 301)
        a = self.nominal_params.a
        t_front = sim.t[i] + (rx - a) / self.road_speed
        idx = np.clip(np.round(2 * t_front / self.dt).astype(int), 0, sim.road.shape[1] - 1)
        rz = np.where(t_front >= 0, sim.road[i, idx, 0], sim.road[i, 0, 0])
        return render_half_car(sim.x[i], sim.x_hat[i], rx, rz, float(sim.t[i]))


class HalfCarEnv(AFOEnv):
    """Active half-car suspension (Boulkroune et al. 2014, Example 2) seen through the observer.

    ## Description
    The nonlinear half-car of eq. (43)–(45) (heave, pitch, two wheels) drives over a road.
    Four coupled adaptive fuzzy observers (eq. 47, high-gain T1.1 by default) estimate
    the state from the measured heave, pitch and wheel displacements
    y = [x1, x3, x5, x7]; the agent sees ONLY those estimates x̂ (``observe="estimate"``).
    Plant and observer are integrated together by RK4 in two substeps of ``dt`` = 2.5 ms
    inside each control period (5 ms), the force held over it; against ``dt`` = 1 ms the
    trajectories differ by < 2e-5 of their range (tests/test_envs.py).  With ``method=None``
    (the default) a stiff or non-smooth corrective term gets ``method="imex"`` (the output
    injection implicit), whose step is bounded by the observer's own time scale, 2/k
    (``ObserverConfig.stable_step``); at most 1000 steps per control period
    (``MAX_SUBSTEPS``: beyond, a ``ValueError`` says what to change).

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: front and rear actuator forces as fractions of
    ``max_force`` (4000 N by default, which covers law (46) on the paper's bump, ~2.8 kN).
    Out-of-range actions are clipped (``info["n_clipped"]``, ``info["clip_count"]``);
    NaN/inf, complex, string or bool actions and a wrong shape raise ``ValueError`` and
    change nothing.

    ## Observation Space
    ``Box(-high, high, (8,), float32)`` with high = [0.5 m, 5 m/s, 0.5 rad, 5 rad/s,
    0.5 m, 20 m/s, 0.5 m, 20 m/s]: x̂ = [z, ż, θ, θ̇, z_uf, ż_uf, z_ur, ż_ur].
    ``observe="true"`` gives the true state instead, ``"measurement"`` the noisy
    y (4 values, the matching bounds).  An estimate beyond the bounds counts as a
    diverged observer (below); the observation is clipped and never NaN.

    ## Rewards
    r = −[w_heave_acc (z̈/1 m s⁻²)² + w_pitch_acc (θ̈/1 rad s⁻²)²
          + w_travel Σ_{f,r} ((z_s − z_u)/0.05 m)² + w_tire Σ_{f,r} ((z_u − z_r)/0.01 m)²
          + w_effort Σ a²]
    at the end of the control period; defaults 1, 0.5, 0.1, 0.1, 0.01 (each in [0, 1e6]).
    The step that terminates the episode also gets −``termination_penalty`` (10, in
    [0, 1e6]) × the control steps the episode had left, so that ending early never pays
    (left of ``horizon``: by default ``max_episode_steps`` in the vector env and 1000 in a
    single env, which Gymnasium 1.x's ``gym.make`` does not tell its TimeLimit).  Each term is in
    ``info["reward_<term>"]`` (``reward_termination`` for the last one), their sum in
    ``info["reward_total"]``.  Reward and ``info`` are always finite: a value that would
    overflow is saturated at ±1e300 and ends the episode (``out_of_envelope``).

    ## Starting State
    Rest, x(0) = x̂(0) = 0 and θ(0) = 0 (the paper's defaults); ``init_state_std`` > 0
    (at most 100) draws x(0) ~ N(0, std · [2 cm, 0.1 m/s, 0.01 rad, 0.1 rad/s, 5 mm,
    0.1 m/s, 5 mm, 0.1 m/s]) while x̂(0) stays 0.  Road (``road``): ``"bump"`` (default),
    the paper's cosine bump met by the front wheel, then 2.5 s later by the rear, whose
    height and time are drawn per episode from ``np_random`` so that episodes vary with the
    seed: ``road_amplitude`` (0.05 m, i.e. 10 cm high, in [0, 1]) × U(0.5, 1.5), the front
    bump at 0.5 s + U(−0.25, 0.5) s; ``paper_episode=True`` gives the paper's exact episode
    (the bump of ``road_amplitude`` at 0.5 s and 3 s, nothing drawn but what other settings
    ask for).  ``"iso8608"``: an ISO 8608 random road (``road_class`` one of A–H, ``speed``
    in (0, 100] m/s, drawn from ``np_random``, faded in over 0.5 s); ``"flat"``.
    ``sprung_mass_scale`` (a number or a (lo, hi) range in [0.1, 10], drawn per episode)
    scales the TRUE body mass and inertia; the observer and ``nominal_params`` (what a
    controller should use) stay nominal.

    ## Episode End
    Terminated when the plant leaves its envelope (|z| > ``max_heave`` 0.3 m,
    |θ| > ``max_pitch`` 0.3 rad or a suspension travel beyond ``max_travel`` 0.2 m) or
    the observer diverges (non-finite, or an estimate beyond the observation bounds),
    with ``info["observer_diverged"] = True``.  Truncated by TimeLimit after 1000 steps
    (5 s, the paper's simulation length).  Stepped on after it terminated (no reset), an
    episode keeps ``terminated`` True; its reward is then its terms alone, never the
    penalty again.

    ## Arguments
    ``observe``, ``control_period`` (in [1e-6, 1] s), ``dt``, ``method`` ("rk4"/"euler"/
    "imex"), ``max_force`` (in (0, 1e7] N), ``paper_episode``, ``road``,
    ``road_amplitude``, ``road_class``, ``speed``, ``noise_std`` (m, rad, in [0, 1e3];
    drawn every dt), ``sprung_mass_scale``, ``init_state_std``; observer: ``kappa`` (id
    "T1.1"… "T2.7" or alias), ``k``, ``mu``, ``k_o``, ``eps0``, ``p``, ``c1``, ``c2``,
    ``sigma`` (each at most 1e9), ``adaptation``, ``ranges`` (8 membership universes
    (lo, hi), lo < hi, |lo|, |hi| <= 1e6); reward weights ``w_*``;
    ``termination_penalty``, ``horizon`` (the steps an episode's road and penalty are
    planned for: Rewards); envelope ``max_heave``, ``max_pitch``, ``max_travel`` (in
    (0, 1e3]).  A bad type or value raises ``ValueError`` naming it; an unknown name
    raises ``UnexpectedKeywordError`` (a ``TypeError`` in Python's words and a
    ``ValueError``).

    ``info`` (the same keys after ``reset``, where the reward terms are 0 and the force 0)
    holds the true ``state``, the ``measurement``, ``estimation_error`` (x̂ − x),
    ``theta_norm`` (‖θ‖), ``road`` (z_rf, z_rr), ``force`` (N), ``heave_acc``,
    ``pitch_acc``, ``suspension_travel``, ``tire_deflection``, ``t``, ``n_clipped``,
    ``clip_count``, ``observer_diverged``, ``out_of_envelope`` and the reward terms, as
    numpy values.  ``metadata["render_fps"]`` is 1/``control_period`` (200).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 200}
    settings_cls = HalfCarSettings
    task_cls = HalfCarTask
