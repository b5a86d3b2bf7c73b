"""A user's own plant on the unified adaptive fuzzy observer: the forced Duffing oscillator.

Nothing in ``afo_gym`` is edited.  The plant is written in this file (two jitted kernels, a
parameter dataclass, a default observer design), registered as a plug-in, and then

1. simulated with the compiled observer (:class:`afo_gym.Simulator`), with an in-loop
   state-feedback law that is also written here (:class:`afo_gym.ControllerSpec`);
2. run as a Gymnasium env through the generic env class (``AFO-Plant-v0``);
3. run as a native vector env of the same class (``gym.make_vec``).

    python docs/examples/custom_plant.py

The Duffing oscillator, ẍ = −δẋ − αx − βx³ + u + γ cos(ωt), is a chain of order 2 measured
at y = x (eq. 1 of the paper): f(x, u) = −δẋ − αx − βx³ + u is what the fuzzy system θᵀψ
learns, the forcing γ cos ωt is the disturbance d(t).

The kernels are plain ``@njit``: afo-gym caches the compiled core for each plug-in itself
(keyed by the kernels' source and module), so a script's own kernels need no numba cache.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass

import gymnasium as gym
import numpy as np
from numba import njit

import afo_gym
from afo_gym import (
    Controller,
    ControllerSpec,
    FuzzyGrid,
    ObserverConfig,
    PlantSpec,
    Simulator,
    TriangularPartition,
    register_controller,
    register_plant,
)


@dataclass(frozen=True)
class DuffingParams:
    """δ damping, α and β the linear and cubic stiffness, γ and ω the forcing."""

    delta: float = 0.3
    alpha: float = -1.0
    beta: float = 1.0
    gamma: float = 0.5
    omega: float = 1.2

    def to_array(self) -> np.ndarray:
        return np.array(astuple(self), dtype=float)


@njit
def duffing_f(x, u, p, out):
    """f(x, u) = −δẋ − αx − βx³ + u: the last-state derivative without the forcing."""
    out[0] = -p[0] * x[1] - p[1] * x[0] - p[2] * x[0] ** 3 + u[0]


@njit
def duffing_rhs(t, x, u, w, p, dx):
    """ẋ = [ẋ, f(x, u) + γ cos ωt]."""
    duffing_f(x, u, p, dx[1:])
    dx[1] += p[3] * np.cos(p[4] * t)
    dx[0] = x[1]


def duffing_observer(**overrides: object) -> ObserverConfig:
    """Five triangles on each of η̂ = [x̂, x̂˙, u] (125 rules, 8 active), the arctan sliding
    term (its stiffness is taken implicitly by the envs' default integrator)."""
    grid = FuzzyGrid((TriangularPartition.uniform(-2.0, 2.0, 5),
                      TriangularPartition.uniform(-2.0, 2.0, 5),
                      TriangularPartition.uniform(-1.0, 1.0, 5)))
    design = dict(kappa="T1.5", k=20.0, mu=0.2, k_o=100.0, c1=20.0, c2=1.0, sigma=0.05)
    return ObserverConfig(orders=(2,), grid=grid, eta_index=(0, 1, 2),
                          **{**design, **overrides})


DUFFING = register_plant(PlantSpec(
    "duffing", orders=(2,), n_inputs=1, rhs=duffing_rhs, unknown_f=duffing_f,
    params_cls=DuffingParams, state_names=("x", "x_dot"), input_names=("u",),
    default_observer=duffing_observer))


@njit
def pd_law(t, x, u_ext, p, u):
    """A saturated PD law on the fed-back state: u = clip(−p0 x − p1 ẋ, ±p2)."""
    u[0] = min(max(-p[0] * x[0] - p[1] * x[1], -p[2]), p[2])


PD = register_controller(ControllerSpec("duffing_pd", pd_law, n_states=2, n_inputs=1,
                                        n_params=3))  # Controller checks p's length


def simulate(feedback: str = "estimate", t_final: float = 30.0, dt: float = 0.01,
             method: str = "imex") -> dict[str, np.ndarray]:
    """The Duffing oscillator from x(0) = [1.5, 0] (x̂(0) = 0) under the PD law fed x̂ (or x),
    with the compiled observer: trajectories every step."""
    sim = Simulator(DUFFING, duffing_observer(), n=1, dt=dt, method=method)
    sim.reset([1.5, 0.0], [0.0, 0.0])
    law = Controller(PD, np.array([1.0, 1.5, 1.0]), feedback=feedback)
    rec = sim.advance(int(round(t_final / dt)), controller=law, record_every=1)
    return {"t": rec.t[:, 0], "x": rec.x[:, 0], "x_hat": rec.x_hat[:, 0],
            "f": rec.f[:, 0, 0], "f_hat": rec.f_hat[:, 0, 0], "status": int(sim.status[0])}


#: The env's settings: start near x = 1.5 with the observer at the measured position (a
#: high-gain observer started far from y peaks by ~k·ẽ1(0) and would leave the bounds).
ENV_KWARGS = dict(x0=[1.5, 0.0], x_hat0=[1.5, 0.0], init_state_std=0.2,
                  state_high=[5.0, 10.0])


def env_rollout(seed: int = 0, steps: int = 300) -> tuple[np.ndarray, list[dict]]:
    """The plant as a Gymnasium env (observation = x̂), driven by random actions."""
    env = gym.make("AFO-Plant-v0", plant=DUFFING, **ENV_KWARGS)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    observations, infos = [obs], []
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 1))
        observations.append(obs)
        infos.append(info)
        if terminated or truncated:
            break
    return np.array(observations), infos


def vector_rollout(seed: int = 0, num_envs: int = 4, steps: int = 300) -> np.ndarray:
    """The same env as a native vector env: element i equals a single env seeded seed + i."""
    venv = gym.make_vec("AFO-Plant-v0", num_envs=num_envs,
                        vectorization_mode="vector_entry_point", plant=DUFFING, **ENV_KWARGS)
    obs, _ = venv.reset(seed=seed)
    rngs = [np.random.default_rng(seed + i) for i in range(num_envs)]
    out = [obs]
    for _ in range(steps):
        obs, *_ = venv.step(np.stack([r.uniform(-1, 1, 1) for r in rngs]))
        out.append(obs)
    return np.array(out)


def main() -> None:
    print(f"afo-gym {afo_gym.__version__}: plant {DUFFING.name!r} registered "
          f"({DUFFING.n_states} states, y = {DUFFING.output_names})")
    for feedback in ("estimate", "true"):
        res = simulate(feedback)
        late = res["t"] >= 20.0
        err = np.sqrt(np.mean((res["x_hat"] - res["x"])[late] ** 2, axis=0))
        f_err = np.sqrt(np.mean((res["f_hat"] - res["f"])[late] ** 2))
        print(f"PD fed {feedback:8s}: |x| at 30 s {abs(res['x'][-1, 0]):.3f}, RMS x̂ − x "
              f"(t ≥ 20 s) {err.round(4)}, RMS θᵀψ − f {f_err:.3f}")
    obs, infos = env_rollout()
    print(f"env: {len(infos)} steps, RMS estimation error "
          f"{np.sqrt(np.mean([i['estimation_error'] ** 2 for i in infos], axis=0)).round(4)}")
    print(f"vector env: observations {vector_rollout().shape}")


if __name__ == "__main__":
    main()
