"""AFO-MassSpringDamper-v0: force control of Example 1's plant from the observer's estimates."""

from __future__ import annotations

from dataclasses import replace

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
from afo_gym.envs.rendering import render_mass_spring_damper
from afo_gym.metrics import peak, rms
from afo_gym.plants import mass_spring_damper
from afo_gym.plants.mass_spring_damper import MassSpringDamperParams, acceleration
from afo_gym.sim import Simulator

#: Bounds of x̂ and of the observation: position (m), velocity (m/s).
STATE_HIGH = np.array([10.0, 40.0])
REFERENCES = ("zero", "square", "sine")
#: RK4 step when ``dt=None`` and the corrective term is not stiffer (docs/model.md §7).
DEFAULT_DT = 5e-3
#: The paper's x(0); unless ``paper_episode``, each episode's x(0) is this plus a uniform
#: draw in ±``X0_SPREAD`` (m, m/s).
X0, X0_SPREAD = np.array([0.5, 0.0]), np.array([0.25, 0.25])


@settings_dataclass
class MassSpringDamperSettings(EnvSettings):
    """Every keyword argument of :class:`MassSpringDamperEnv` (validated)."""

    control_period: float = 0.01
    max_force: float = 5.0
    paper_episode: bool = False
    reference: str = "zero"
    ref_amplitude: float = 0.5
    ref_period: float = 4.0
    disturbance: bool = True
    mass_scale: float | tuple[float, float] = 1.0
    w_position: float = 1.0
    w_velocity: float = 0.1
    w_effort: float = 0.01
    max_position: float = 5.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_bool("paper_episode", self.paper_episode)
        check_choice("reference", self.reference, REFERENCES)
        check_number("max_position", self.max_position, 0.0, 1e3)
        check_number("ref_period", self.ref_period, None, 1e6)
        if not self.ref_period >= 2 * self.control_period:
            raise ValueError(f"ref_period must be at least two control periods "
                             f"({2 * self.control_period:g} s), got {self.ref_period!r}")
        if check_number("ref_amplitude", self.ref_amplitude, 0.0, strict=False) \
                > self.max_position:
            raise ValueError(f"ref_amplitude must be <= max_position ({self.max_position:g}), "
                             f"got {self.ref_amplitude!r}")
        for name in ("w_position", "w_velocity", "w_effort"):
            check_number(name, getattr(self, name), 0.0, MAX_WEIGHT, strict=False)
        check_bool("disturbance", self.disturbance)
        for scale in scale_range("mass_scale", self.mass_scale):
            nominal = MassSpringDamperParams()
            try:  # the plant's own check: M0 > |dM|, so that M(x) > 0
                replace(nominal, M0=nominal.M0 * scale)
            except ValueError as err:
                raise ValueError(f"mass_scale {scale:g} leaves the mass no longer positive "
                                 f"({err})") from None


@njit(cache=True, _nrt=False)
def _reference(t, tp, ref):
    """Reference position and velocity at time t: tp[4] = 0 zero, 1 square, 2 sine, of
    amplitude tp[5] and period tp[6]."""
    kind, amp, period = tp[4], tp[5], tp[6]
    ref[0] = ref[1] = 0.0
    if kind == 1.0:
        ref[0] = amp if (t % period) < period / 2 else -amp
    elif kind == 2.0:
        w = 2 * np.pi / period
        ref[0], ref[1] = amp * np.sin(w * t), amp * w * np.cos(w * t)


@njit(cache=True)
def _references(t, tp):
    out = np.zeros((t.shape[0], 2))
    for i in range(t.shape[0]):
        _reference(t[i], tp, out[i])
    return out


@njit(cache=True, _nrt=False)
def _evaluate(t, x, u, w, p, action, tp, ref, out):
    """Reward terms, reward, envelope flag, acceleration and reference of one element; tp =
    weights (position, velocity, effort), max position, reference (kind, amplitude, period)."""
    _reference(t, tp, ref)
    out[0] = -tp[0] * (x[0] - ref[0]) ** 2
    out[1] = -tp[1] * (x[1] - ref[1]) ** 2
    out[2] = -tp[2] * action[0] ** 2
    out[3] = out[0] + out[1] + out[2]
    out[4] = 1.0 if abs(x[0]) > tp[3] else 0.0
    out[5] = acceleration(t, x, u, p)
    out[6], out[7] = ref[0], ref[1]


class MassSpringDamperTask(Task):
    """Episode logic of the mass–spring–damper (see :class:`MassSpringDamperEnv`)."""

    kernel = _evaluate
    columns = {"reward_position": (0, 1), "reward_velocity": (1, 2), "reward_effort": (2, 3),
               "reward_total": (3, 4), "envelope": (4, 5), "acceleration": (5, 6),
               "reference": (6, 8)}
    metric_signals = ("state", "reference", "force", "estimation_error", "observer_diverged",
                      "reward_total")

    def __init__(self, settings: MassSpringDamperSettings) -> None:
        self.settings = s = settings
        self.nominal_params = MassSpringDamperParams(
            d_amp=MassSpringDamperParams.d_amp if s.disturbance else 0.0)
        self.plant = mass_spring_damper.SPEC
        self.observer = self.plant.observer(**s.observer_kwargs())
        self.observe = s.observe
        self.method, self.dt, self.substeps = resolve_step(s, self.observer, DEFAULT_DT)
        self.max_force = np.full(1, s.max_force)
        self.noise_std = s.noise_std
        self.termination_penalty = s.termination_penalty
        self.state_high = STATE_HIGH
        self.default_horizon = int(round(10.0 / s.control_period))
        self.params = np.array([s.w_position, s.w_velocity, s.w_effort, s.max_position,
                                float(REFERENCES.index(s.reference)), s.ref_amplitude,
                                s.ref_period])

    def reference(self, t: np.ndarray) -> np.ndarray:
        """Reference state [r, ṙ] at times ``t``, (n, 2)."""
        return _references(np.asarray(t, dtype=float), self.params)

    def sample_episode(self, rng: np.random.Generator, horizon: int) -> Episode:
        s = self.settings
        params = self.nominal_params.to_array()
        params[0] *= draw_scale(rng, "mass_scale", s.mass_scale)
        x0 = X0 if s.paper_episode else X0 + rng.uniform(-1.0, 1.0, 2) * X0_SPREAD
        if s.init_state_std > 0:
            x0 = x0 + rng.normal(0.0, s.init_state_std, 2) * np.array([0.5, 1.0])
        return Episode(x0=x0, x_hat0=np.array([1.0, 4.0]), road=np.zeros((1, 0)),
                       plant_params=params)

    def episode_metrics(self, signals: dict[str, np.ndarray], control_period: float
                        ) -> dict[str, float]:
        """Regulation metrics of one episode (definitions in :mod:`agents.harness`)."""
        e = signals["state"][:, 0] - signals["reference"][:, 0]
        return {"rms_regulation_error": float(rms(e)),
                "peak_regulation_error": float(peak(e)),
                "control_effort": float(np.sum(signals["force"] ** 2) * control_period)}

    def render_frame(self, sim: Simulator, i: int) -> np.ndarray:
        return render_mass_spring_damper(sim.x[i], sim.x_hat[i], float(sim.t[i]))


class MassSpringDamperEnv(AFOEnv):
    """The uncertain mass–spring–damper (Boulkroune et al. 2014, Example 1) seen through (42).

    ## Description
    ẋ1 = x2, ẋ2 = (−K0x1 − ΔKx1³ − B0x2 − ΔBx2² + u + d(t)) / (M0 + ΔM sin x1), with the
    paper's constants and disturbance d(t) = 0.2 sin(2t) e^(−0.1t).  The position is
    measured; the adaptive fuzzy observer (42) (arctan sliding term T1.5, η̂ = [x̂1, x̂2, u],
    125 rules) estimates the state, and the agent sees only the estimate.  Inside a 10 ms
    control period, ``method=None`` (default) integrates with ``method="imex"`` when the
    corrective term is stiffer than RK4 can take at 5 ms (the arctan term with k_o = 1000,
    μ = 1 is), else RK4; at most 1000 steps per control period.

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: the force as a fraction of ``max_force`` (5 N, in
    (0, 1e7]).  Out-of-range actions are clipped and counted (``info["n_clipped"]``);
    NaN/inf, complex, string or bool actions and a wrong shape raise ``ValueError`` and
    change nothing.

    ## Observation Space
    ``Box(-[10, 40], [10, 40], (2,), float32)``: x̂ − [r, ṙ], the estimated tracking
    error (with the default ``reference="zero"``, simply x̂ = [position, velocity]).
    ``observe="true"`` uses x, ``"measurement"`` the noisy position (1 value).

    ## Rewards
    r = −[w_position (x1 − r)² + w_velocity (x2 − ṙ)² + w_effort a²], defaults 1, 0.1,
    0.01 (each in [0, 1e6]), and on the terminating step −``termination_penalty`` (10, in
    [0, 1e6]) × the steps left (as for the half-car: of ``horizon``, by default
    ``max_episode_steps`` in the vector env and 1000 in a single env); terms in
    ``info["reward_<term>"]``, their sum in ``info["reward_total"]``; always finite
    (saturated at ±1e300, which ends the episode).  ``reference``: "zero" (regulation),
    "square" or "sine" (``ref_amplitude`` m, in [0, ``max_position``]; ``ref_period`` s, at
    least two control periods, at most 1e6).

    ## Starting State
    x̂(0) = [1, 4] and θ(0) = 0 (the paper's); x(0) = [0.5, 0] + U(−0.25, 0.25)² drawn
    from ``np_random``, so that episodes vary with the seed; ``paper_episode=True`` gives
    the paper's x(0) = [0.5, 0] exactly.  ``init_state_std`` > 0 (at most 100) adds
    N(0, std · [0.5 m, 1 m/s]) to x(0).  ``mass_scale`` (number or (lo, hi) in
    (0.1, 10], drawn per episode) scales the TRUE M0 only; M0 must stay above |ΔM| = 0.1
    (the plant's own check), so the scale must exceed 0.1.

    ## Episode End
    Terminated when |x1| > ``max_position`` (5 m, in (0, 1e3]) or the observer diverges
    (``info["observer_diverged"]``); truncated after 1000 steps (10 s).  Stepped on after
    it terminated (no reset), an episode keeps ``terminated`` True and is charged no
    further penalty.

    ## Arguments
    ``observe``, ``control_period``, ``dt``, ``method``, ``max_force``, ``paper_episode``,
    ``reference``, ``ref_amplitude``, ``ref_period``, ``disturbance``, ``noise_std``,
    ``mass_scale``, ``init_state_std``, observer settings (``kappa``, ``k``, ``mu`` — not
    given in the paper, default 1 — ``k_o``, ``eps0``, ``p``, ``c1``, ``c2``, ``sigma``,
    each at most 1e9, ``adaptation``), reward weights ``w_*``, ``termination_penalty``,
    ``horizon`` (the steps an episode is planned for: Rewards), ``max_position``.  Bad
    values raise ``ValueError`` naming the argument; an unknown name raises
    ``UnexpectedKeywordError`` (a ``TypeError`` in Python's words and a
    ``ValueError``).  ``info`` (the same keys after ``reset``, with the reward terms 0)
    holds numpy values; ``metadata["render_fps"]`` is 1/``control_period`` (100).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}
    settings_cls = MassSpringDamperSettings
    task_cls = MassSpringDamperTask
