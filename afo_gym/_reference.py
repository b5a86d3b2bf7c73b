"""A dense, deliberately plain numpy reference of plant + observer + PI law (for tests, bench).

Plant, observer (eq. 10) and adaptation (eq. 40) are one ODE in the state
``[x, x̂, I]`` with I dense, shape (n_subsystems, n_rules):

    ẋ = plant rhs(t, x, u, w)
    x̂˙ = A x̂ + B θᵀψ(η̂) − L κ(ẽ1),   L = gain_vector(n, k)          (eq. 10)
    θ = (I − c₂ẽ1ψ)/(1 + c₂σ),   İ = −σc₁θ − c₁ẽ1ψ                   (eq. 40)

integrated with any method of :data:`afo_gym.integrators.METHODS` written out as a plain
additive Runge–Kutta loop over the dense state (the IMEX stages' scalar equations solved by
``scipy.optimize.brentq``, independently of the core's Newton).  Conventions are those of
:mod:`afo_gym.sim`: the controller is sampled once per step at the step's start and held;
the road is tabulated on the dt/2 grid (linear interpolation off it); noise is held over a
step; t advances by ``t += dt``; I(0) = (1 + c₂σ)θ₀ + c₂ẽ1(0)ψ(η̂(0)) with the noise-free
ẽ1(0).  One trajectory in plain numpy; the model functions it shares with the core (plant
right-hand sides, κ, the controllers' laws) are tested on their own.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from afo_gym.control import Controller
from afo_gym.integrators import METHODS
from afo_gym.observer import ObserverConfig, gain_vector, kappa
from afo_gym.plants.base import PlantSpec, plant_spec
from afo_gym.sim import Records, Status

__all__ = ["DenseReference"]

class DenseReference:
    """One plant/observer pair integrated as a single dense ODE (see module docstring)."""

    def __init__(self, plant: PlantSpec | str, observer: ObserverConfig, dt: float = 1e-3,
                 method: str = "rk4", params: object = None) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
        plant = plant_spec(plant)
        self.plant, self.obs, self.dt, self.method = plant, observer, float(dt), METHODS[method]
        self.params = plant.params_array(params)
        nx, n_sub = plant.n_states, observer.n_subsystems
        # Block-diagonal chain matrices A, B and gains L of eq. (3), (10).
        self.A = np.zeros((nx, nx))
        self.B = np.zeros((nx, n_sub))
        self.L = np.zeros((nx, n_sub))
        self.out_idx = observer.output_index
        for i, (o, n) in enumerate(zip(self.out_idx, observer.orders, strict=True)):
            self.A[o:o + n, o:o + n] = np.eye(n, k=1)
            self.B[o + n - 1, i] = 1.0
            self.L[o:o + n, i] = gain_vector(n, observer.k)
        self.theta0 = np.zeros((n_sub, observer.grid.n_rules)) if observer.theta0 is None \
            else np.array(observer.theta0, dtype=float)

    def reset(self, x0: np.ndarray, x_hat0: np.ndarray, road: np.ndarray | None = None,
              u0: np.ndarray | None = None) -> None:
        """Start at (x0, x̂0); ``road`` (T, 2) on the dt/2 grid; θ(0) = θ₀."""
        o = self.obs
        self.t, self.status, self.road_pos = 0.0, Status.OK, 0
        self.x = np.array(x0, dtype=float)
        self.x_hat = np.array(x_hat0, dtype=float)
        self.u = np.zeros(self.plant.n_inputs) if u0 is None else np.array(u0, dtype=float)
        self.road = np.zeros((1, self.plant.n_exogenous)) if road is None else \
            np.asarray(road, dtype=float)
        if o.adaptation:
            e1 = (self.x_hat - self.x)[self.out_idx]
            self.I = (1 + o.c2 * o.sigma) * self.theta0 + o.c2 * e1[:, None] * self._psi(
                self.x_hat, self.u)[None, :]
        else:
            self.I = self.theta0.copy()

    def _psi(self, x_hat: np.ndarray, u: np.ndarray) -> np.ndarray:
        eta = np.concatenate([x_hat, u])[list(self.obs.eta_index)]
        return self.obs.grid.psi(eta[None, :])[0]  # dense ψ(η̂), eq. (6)

    def theta(self, x: np.ndarray, x_hat: np.ndarray, I: np.ndarray, u: np.ndarray,
              noise: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ (eq. 40), ψ(η̂) and ẽ1 at a state."""
        o = self.obs
        psi = self._psi(x_hat, u)
        e1 = x_hat[self.out_idx] - (x[self.out_idx] + noise)
        if not o.adaptation:
            return I, psi, e1
        return (I - o.c2 * e1[:, None] * psi[None, :]) / (1 + o.c2 * o.sigma), psi, e1

    def corrective(self, e1: np.ndarray) -> np.ndarray:
        """The output injection −L κ(ẽ1) (eq. 10), per state."""
        o = self.obs
        return -self.L @ kappa(o.kappa, e1, o.mu, o.k_o, o.eps0, o.p)

    def explicit(self, t: float, x: np.ndarray, x_hat: np.ndarray, I: np.ndarray,
                 u: np.ndarray, w: np.ndarray, noise: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ẋ, the observer's x̂˙ without the corrective term, İ) of the joint ODE."""
        o = self.obs
        theta, psi, e1 = self.theta(x, x_hat, I, u, noise)
        dxh = self.A @ x_hat + self.B @ (theta @ psi)  # eq. (10)
        dI = -o.sigma * o.c1 * theta - o.c1 * e1[:, None] * psi[None, :] if o.adaptation \
            else np.zeros_like(I)  # eq. (40)
        dx = np.empty_like(x)
        self.plant.rhs(t, x, u, w, self.params, dx)
        return dx, dxh, dI

    def control(self, controller: Controller, u_ext: np.ndarray) -> np.ndarray:
        """The input of this step (sampled at its start, held over it)."""
        state = self.x_hat if controller.feedback == "estimate" else self.x
        u = np.empty(self.plant.n_inputs)
        controller.spec.law(self.t, state, np.asarray(u_ext, dtype=float), controller.params, u)
        return u

    def _road(self, node: float) -> np.ndarray:
        pos = self.road_pos + 2.0 * node
        i0 = min(int(pos), len(self.road) - 1)
        frac = pos - int(pos)
        if frac == 0.0 or i0 == len(self.road) - 1:
            return self.road[i0]
        return self.road[i0] + frac * (self.road[i0 + 1] - self.road[i0])

    def _solve(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        """ẽ1 with ẽ1 + c κ(ẽ1) = r per subsystem (brentq on [−|r|, |r|])."""
        o = self.obs
        out = np.empty_like(r)
        for i, (ri, ci) in enumerate(zip(r, c, strict=True)):
            if ri == 0.0:
                out[i] = 0.0
                continue
            def g(e, ri=ri, ci=ci):
                return e + ci * kappa(o.kappa, np.array([e]), o.mu, o.k_o, o.eps0, o.p)[0] - ri
            if o.variant.term == "sign" and abs(ri) <= ci * o.mu:
                out[i] = 0.0  # sign's set-valued root
            else:
                out[i] = brentq(g, -abs(ri), abs(ri), xtol=1e-300,
                                rtol=4 * np.finfo(float).eps, maxiter=500)
        return out

    def step(self, u: np.ndarray, noise: np.ndarray) -> None:
        """One step of dt of the additive Runge–Kutta method, u and noise held."""
        m, dt, t = self.method, self.dt, self.t
        s = m.stages

        def combine(start: np.ndarray, weights: np.ndarray, ks: list) -> np.ndarray:
            """start + dt Σ_l weights[l] ks[l] over the non-zero weights."""
            out = start
            for w, k in zip(weights, ks, strict=False):
                if w != 0.0:
                    out = out + (dt * w) * k
            return out

        kx, kxe, kxi, kI = [], [], [], []
        for q in range(s):
            X = combine(self.x, m.a_explicit[q], kx)
            R = combine(combine(self.x_hat, m.a_explicit[q], kxe), m.a_implicit[q], kxi)
            II = combine(self.I, m.a_explicit[q], kI)
            y = X[self.out_idx] + noise
            g = dt * m.a_implicit[q, q]
            r = R[self.out_idx] - y
            if g:  # κ from the stage equation e + c κ = r itself (set-valued sign: e = 0)
                c = g * self.L[self.out_idx].diagonal()
                e1 = self._solve(r, c)
                fi = -self.L @ ((r - e1) / c)
            else:
                e1 = r
                fi = self.corrective(e1)
            XH = R + g * fi
            node = m.nodes[q]
            dx, dxh, dI = self.explicit(t + node * dt, X, XH, II, u, self._road(node), noise)
            kx.append(dx)
            kxe.append(dxh)
            kxi.append(fi)
            kI.append(dI)
        x = combine(self.x, m.b_explicit, kx)
        x_hat = combine(combine(self.x_hat, m.b_explicit, kxe), m.b_implicit, kxi)
        I = combine(self.I, m.b_explicit, kI)
        if not np.all(np.isfinite(x)):
            self.status = Status.PLANT_DIVERGED
            return
        if not (np.all(np.isfinite(x_hat)) and np.max(np.abs(x_hat)) <= self.obs.divergence_bound
                and np.all(np.isfinite(I))):
            self.status = Status.OBSERVER_DIVERGED
            return
        self.x, self.x_hat, self.I = x, x_hat, I
        self.u = u
        self.t = t + dt
        self.road_pos += 2

    def run(self, n_steps: int, controller: Controller | None = None,
            u: np.ndarray | None = None, noise: np.ndarray | None = None,
            record_every: int = 1) -> Records:
        """``n_steps`` steps; ``noise`` (n_steps, n_subsystems); records at step starts.

        Records have the layout of :class:`afo_gym.sim.Records` with a batch axis of 1.
        """
        ctrl = controller or Controller.hold()
        n_sub = self.obs.n_subsystems
        u_ext = self.u if u is None else np.asarray(u, dtype=float)
        noise = np.zeros((n_steps, n_sub)) if noise is None else np.asarray(noise, dtype=float)
        rows: dict[str, list] = {k: [] for k in ("t", "x", "x_hat", "u", "f_hat", "f", "th")}
        for step in range(n_steps):
            if self.status != Status.OK:
                break
            u_now = self.control(ctrl, u_ext)
            if step % record_every == 0:
                theta, psi, _ = self.theta(self.x, self.x_hat, self.I, u_now, noise[step])
                f = np.empty(n_sub)
                self.plant.unknown_f(self.x, u_now, self.params, f)
                for key, val in zip(rows, (self.t, self.x, self.x_hat, u_now, theta @ psi, f,
                                           np.linalg.norm(theta)), strict=True):
                    rows[key].append(np.array(val, dtype=float))
            self.step(u_now, noise[step])
        arr = {k: np.array(v)[:, None] for k, v in rows.items()}
        return Records(t=arr["t"], x=arr["x"], x_hat=arr["x_hat"], u=arr["u"],
                       f_hat=arr["f_hat"], f=arr["f"], theta_norm=arr["th"])
