"""The unified adaptive fuzzy observer (eq. 7–10) and its PI adaptation law (eq. 25–26, 40).

For a chain of ``n`` integrators (eq. 2–3) with output ``y = x_1``:

    x̂˙ = A x̂ + B θᵀψ(η̂) − k Δ_k⁻¹ S⁻¹ K(ẽ1),   ẽ1 = ŷ − y              (eq. 10)
    Δ_k = diag(1, 1/k, …, 1/k^(n−1))                                     (eq. 7)
    S + AᵀS + SA = CᵀC                                                    (eq. 8)
    K(ẽ1) = [κ(ẽ1), 0, …, 0]ᵀ with ξ κ(ξ) ≥ ½ ξ²                           (eq. 9)

so the corrective term is ``L κ(ẽ1)`` with the gain vector
``L = k Δ_k⁻¹ S⁻¹ Cᵀ = [k·C(n,1), k²·C(n,2), …, kⁿ·C(n,n)]``.  The 15 choices of
κ are Tables 1 and 2 (:data:`KAPPAS`).  The PI law

    θ˙ + c₂ δ˙ = −σ c₁ θ − c₁ ẽ1 ψ(η̂),   δ = σ θ + ẽ1 ψ(η̂)              (eq. 25–26)

is integrated in the loop-free form of eq. (40): ``I˙ = −σc₁θ − c₁ẽ1ψ`` and
``θ = (I − c₂ẽ1ψ)/(1 + c₂σ)``.  Several subsystems (e.g. the half-car's four)
are coupled through a common fuzzy input η̂ and rule grid; each has its own θ.

The corrective terms are rows of one table (:data:`KAPPAS`); :func:`kappa_value` evaluates
them and :func:`kappa_solve` solves the scalar implicit stage e + cκ(e) = r of the IMEX
integrator.  The time integration lives in :mod:`afo_gym.sim` (jointly with the plant).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
from numba import njit
from scipy.linalg import solve_continuous_lyapunov

from afo_gym._checks import check_int_tuple, check_keywords, check_number, real_array
from afo_gym.fuzzy import FuzzyGrid

__all__ = ["KAPPAS", "KAPPA_ALIASES", "KappaVariant", "ObserverConfig", "kappa", "kappa_id",
           "lyapunov_S", "gain_vector", "SINH_ARG_MAX"]

#: |k_o ẽ1| is clipped to this before sinh (T1.4, T2.3): sinh(30) ≈ 5.3e12, never inf.
SINH_ARG_MAX = 30.0

# The shapes g of the corrective terms, κ(ẽ1) = base·ẽ1 + μ g(ẽ1): code and slope g'(0).
_TERM_CODES = {"none": 0, "sign": 1, "tanh": 2, "sinh": 3, "arctan": 4, "sat": 5,
               "fraction": 6, "power": 7}
_TERM_SLOPES = {
    "none": lambda mu, k_o, eps0, p: 0.0,
    "sign": lambda mu, k_o, eps0, p: np.inf,
    "tanh": lambda mu, k_o, eps0, p: mu * k_o,
    "sinh": lambda mu, k_o, eps0, p: mu * k_o,
    "arctan": lambda mu, k_o, eps0, p: mu * k_o,
    "sat": lambda mu, k_o, eps0, p: mu,
    "fraction": lambda mu, k_o, eps0, p: mu / eps0,
    "power": lambda mu, k_o, eps0, p: np.inf if p < 1 else (mu if p == 1 else 0.0),
}


@dataclass(frozen=True)
class KappaVariant:
    """One corrective term of Tables 1–2: κ(ẽ1) = base·ẽ1 + μ·g(ẽ1).

    ``term`` names g (sign, tanh(k_o·), sinh(k_o·), arctan(k_o·), sat, ·/(ε₀ + |·|),
    |·|^p sign ·); ``exponent`` fixes p for the power term (T2.7: ½), None means the
    observer's setting ``p``.
    """

    id: str
    alias: str
    kind: str  # "high-gain", "sliding, smooth" or "sliding, non-smooth"
    base: int  # 1: Table 1 (ẽ1 + μ g), 0: Table 2 (μ g)
    term: str
    exponent: float | None = None

    @property
    def term_code(self) -> int:
        return _TERM_CODES[self.term]

    def exponent_for(self, p: float) -> float:
        return p if self.exponent is None else self.exponent

    def slope(self, mu: float, k_o: float, eps0: float, p: float) -> float:
        """κ'(0): ``base`` + μ g'(0) (inf for the non-smooth terms)."""
        return self.base + _TERM_SLOPES[self.term](mu, k_o, eps0, self.exponent_for(p))


#: The 15 corrective terms (Tables 1 and 2), by id; the one place that defines them.
KAPPAS: dict[str, KappaVariant] = {v.id: v for v in (
    KappaVariant("T1.1", "high-gain", "high-gain", 1, "none"),
    KappaVariant("T1.2", "sliding-sign", "sliding, non-smooth", 1, "sign"),
    KappaVariant("T1.3", "sliding-tanh", "sliding, smooth", 1, "tanh"),
    KappaVariant("T1.4", "sliding-sinh", "sliding, smooth", 1, "sinh"),
    KappaVariant("T1.5", "sliding-arctan", "sliding, smooth", 1, "arctan"),
    KappaVariant("T1.6", "sliding-sat", "sliding, smooth", 1, "sat"),
    KappaVariant("T1.7", "sliding-fraction", "sliding, smooth", 1, "fraction"),
    KappaVariant("T1.8", "sliding-power", "sliding, non-smooth", 1, "power"),
    KappaVariant("T2.1", "pure-sign", "sliding, non-smooth", 0, "sign"),
    KappaVariant("T2.2", "pure-tanh", "sliding, smooth", 0, "tanh"),
    KappaVariant("T2.3", "pure-sinh", "sliding, smooth", 0, "sinh"),
    KappaVariant("T2.4", "pure-arctan", "sliding, smooth", 0, "arctan"),
    KappaVariant("T2.5", "pure-sat", "sliding, smooth", 0, "sat"),
    KappaVariant("T2.6", "pure-fraction", "sliding, smooth", 0, "fraction"),
    KappaVariant("T2.7", "pure-sqrt", "sliding, non-smooth", 0, "power", 0.5),
)}
KAPPA_ALIASES: dict[str, str] = {v.alias: v.id for v in KAPPAS.values()}


def kappa_id(name: str) -> str:
    """Canonical id ("T1.5") of a κ given by id or alias ("sliding-arctan")."""
    if isinstance(name, str):
        if name in KAPPAS:
            return name
        if name in KAPPA_ALIASES:
            return KAPPA_ALIASES[name]
    raise ValueError(f"kappa: unknown corrective term {name!r}; choose one of "
                     f"{list(KAPPAS)} or {list(KAPPA_ALIASES)}")


@njit(cache=True, inline="always")
def _shape(term, z, k_o, eps0, p):
    """(g(z), g'(z)) of the term with code ``term`` at z ≥ 0 (g is odd; g'(0) of sign is 0)."""
    if term == 1:  # sign
        return (1.0 if z > 0.0 else 0.0), 0.0
    if term == 2:  # tanh
        th = np.tanh(k_o * z)
        return th, k_o * (1.0 - th * th)
    if term == 3:  # sinh, argument clipped at SINH_ARG_MAX
        a = k_o * z
        if a >= SINH_ARG_MAX:
            return np.sinh(SINH_ARG_MAX), 0.0
        return np.sinh(a), k_o * np.cosh(a)
    if term == 4:  # arctan
        a = k_o * z
        return np.arctan(a), k_o / (1.0 + a * a)
    if term == 5:  # sat
        return (z, 1.0) if z < 1.0 else (1.0, 0.0)
    if term == 6:  # fraction
        d = eps0 + z
        return z / d, eps0 / (d * d)
    if term == 7:  # power
        if z == 0.0:
            return 0.0, (np.inf if p < 1.0 else (1.0 if p == 1.0 else 0.0))
        zp = z ** p
        return zp, p * zp / z
    return 0.0, 0.0


@njit(cache=True, inline="always")
def kappa_value(base, term, e, mu, k_o, eps0, p):
    """κ(ẽ1) = base·ẽ1 + μ g(ẽ1) of the term with code ``term`` (:class:`KappaVariant`)."""
    if e > 0.0:
        return base * e + mu * _shape(term, e, k_o, eps0, p)[0]
    if e < 0.0:
        return base * e - mu * _shape(term, -e, k_o, eps0, p)[0]
    return 0.0


#: Newton iterations of :func:`kappa_solve` before a solve counts as failed.
SOLVE_MAX_ITER = 100


@njit(cache=True, inline="always")
def kappa_solve(base, term, r, c, mu, k_o, eps0, p):
    """(e, κ, converged): the solution of e + c κ(e) = r for c ≥ 0 (the implicit stage).

    e ↦ e + c κ(e) is increasing, so the solution is unique, has the sign of r and
    |e| ≤ |r|.  Closed forms for the piecewise-linear and fraction terms (for sign, the
    implicit discretisation of sliding modes: e = 0 and κ = r/c when |r| ≤ cμ); Newton,
    started on the side of the root where it converges monotonically and kept inside the
    bracket, for tanh, sinh, arctan and powers.  ``c == 0`` returns (r, κ(r), True).
    """
    if c == 0.0:
        return r, kappa_value(base, term, r, mu, k_o, eps0, p), True
    s = 1.0 if r > 0.0 else (-1.0 if r < 0.0 else 0.0)
    ar = abs(r)
    a = 1.0 + c * base  # a z + m g(z) = |r| with z = |e|
    m = c * mu
    ok = True
    if term == 0:
        z = ar / a
    elif term == 1:
        if ar <= m:
            return 0.0, r / c, True
        z = (ar - m) / a
    elif term == 5:
        z = ar / (a + m) if ar <= a + m else (ar - m) / a
    elif term == 6:  # a z² + (a ε₀ + m − |r|) z − |r| ε₀ = 0, the stable root
        bq = a * eps0 + m - ar
        disc = np.sqrt(bq * bq + 4.0 * a * ar * eps0)
        z = 2.0 * ar * eps0 / (bq + disc) if bq >= 0.0 else (disc - bq) / (2.0 * a)
    else:
        lo, hi = 0.0, ar / a
        g0 = _shape(term, 0.0, k_o, eps0, p)[1]
        z = ar / (a + m * g0) if np.isfinite(g0) else hi  # the linearised root
        if term == 2 or term == 4:  # concave g: start left of the root
            gmax = 1.0 if term == 2 else 0.5 * np.pi
            z = max(z, (ar - m * gmax) / a)
        elif term == 3:  # convex up to the clip: start right of the root
            knee = SINH_ARG_MAX / k_o
            if ar >= a * knee + m * np.sinh(SINH_ARG_MAX):  # root beyond the clip: linear
                return s * (ar - m * np.sinh(SINH_ARG_MAX)) / a, \
                    kappa_value(base, term, s * (ar - m * np.sinh(SINH_ARG_MAX)) / a, mu, k_o,
                                eps0, p), True
            z = min(z, knee, np.arcsinh(ar / m) / k_o)
        z = min(max(z, lo), hi)
        ok = False
        for _ in range(SOLVE_MAX_ITER):
            g, dg = _shape(term, z, k_o, eps0, p)
            phi = a * z + m * g - ar
            if phi == 0.0:
                ok = True
                break
            if phi < 0.0:
                lo = z
            else:
                hi = z
            step = phi / (a + m * dg)
            nz = z - step
            if not (lo < nz < hi):  # outside the bracket (or no slope): bisect
                nz = 0.5 * (lo + hi)
            if abs(nz - z) <= 4e-16 * max(nz, 1e-300) or hi - lo <= 4e-16 * hi:
                z = nz
                ok = True
                break
            z = nz
    e = s * z
    return e, kappa_value(base, term, e, mu, k_o, eps0, p), ok


def kappa(name: str, e: np.ndarray, mu: float = 1.0, k_o: float = 1000.0,
          eps0: float = 0.1, p: float = 0.5) -> np.ndarray:
    """κ(ẽ1) of Tables 1–2 evaluated elementwise (``name`` is an id or alias)."""
    v = KAPPAS[kappa_id(name)]
    e = np.asarray(e, dtype=float)
    if not np.all(np.isfinite(e)):
        raise ValueError("e must be finite")
    return _kappa_many(v.base, v.term_code, e.reshape(-1), mu, k_o, eps0,
                       v.exponent_for(p)).reshape(e.shape)


@njit(cache=True)
def _kappa_many(base, term, e, mu, k_o, eps0, p):
    out = np.empty_like(e)
    for i in range(e.shape[0]):
        out[i] = kappa_value(base, term, e[i], mu, k_o, eps0, p)
    return out


def chain_matrices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A (upper shift), B = e_n, C = e_1ᵀ of eq. (3)."""
    if int(n) != n or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n}")
    n = int(n)
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return A, B, C


def chain_starts(orders: Sequence[int]) -> np.ndarray:
    """First state of each chain when chains of ``orders`` are stacked: the measured states."""
    return np.concatenate([[0], np.cumsum(orders)[:-1]]).astype(np.int64)


def lyapunov_S(n: int) -> np.ndarray:
    """The SPD solution of S + AᵀS + SA = CᵀC (eq. 8)."""
    A, _, C = chain_matrices(n)
    M = A + 0.5 * np.eye(A.shape[0])
    S = solve_continuous_lyapunov(M.T, C.T @ C)
    return 0.5 * (S + S.T)


def gain_vector(n: int, k: float) -> np.ndarray:
    """L = k Δ_k⁻¹ S⁻¹ Cᵀ (eq. 7, 8, 10); equals [k^i C(n, i)]_{i=1..n}."""
    if not (np.isfinite(k) and k > 1):
        raise ValueError(f"k must be a finite number > 1, got {k}")
    _, _, C = chain_matrices(n)
    delta_inv = np.diag(float(k) ** np.arange(n))
    return (k * delta_inv @ np.linalg.solve(lyapunov_S(n), C.T)).ravel()


def _positive(cfg: object, *names: str) -> None:
    for name in names:
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            raise ValueError(f"{name} must be a number, got {v!r}")
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v}")


@dataclass(frozen=True)
class ObserverConfig:
    """Design of a (multi-)subsystem adaptive fuzzy observer.

    ``orders`` gives the order n_i of each subsystem; subsystem i owns the next
    n_i consecutive states and measures the first of them.  ``eta_index`` picks
    the fuzzy input η̂ out of the concatenation [x̂, u] (eq. 12).  ``theta0`` is
    θ(0) with shape (n_subsystems, n_rules); ``None`` means zeros (the paper).
    ``adaptation=False`` freezes θ ≡ θ₀ (the ablation).  An estimate whose
    magnitude exceeds ``divergence_bound`` (or is not finite) counts as diverged.
    """

    orders: tuple[int, ...]
    grid: FuzzyGrid
    eta_index: tuple[int, ...]
    kappa: str = "T1.1"
    k: float = 2.0
    mu: float = 1.0
    k_o: float = 1000.0
    eps0: float = 0.1
    p: float = 0.5
    c1: float = 8.0
    c2: float = 120.0
    sigma: float = 0.3
    adaptation: bool = True
    theta0: np.ndarray | None = field(default=None, compare=False)
    divergence_bound: float = 1e6

    def __post_init__(self) -> None:
        object.__setattr__(self, "kappa", kappa_id(self.kappa))
        object.__setattr__(self, "orders", check_int_tuple("orders", self.orders, 1))
        if not isinstance(self.grid, FuzzyGrid):
            raise ValueError("grid must be a FuzzyGrid")
        eta = check_int_tuple("eta_index", self.eta_index, 0)
        if len(eta) != self.grid.n_inputs:
            raise ValueError(f"eta_index must give {self.grid.n_inputs} indices >= 0, "
                             f"got {self.eta_index}")
        object.__setattr__(self, "eta_index", eta)
        _positive(self, "k", "mu", "k_o", "eps0", "p", "c1", "c2", "sigma", "divergence_bound")
        if not self.k > 1:
            raise ValueError(f"k must be > 1, got {self.k}")
        if not isinstance(self.adaptation, (bool, np.bool_)):
            raise ValueError(f"adaptation must be a bool, got {self.adaptation!r}")
        if self.theta0 is not None:
            th = real_array("theta0", self.theta0)
            shape = (len(self.orders), self.grid.n_rules)
            if th.shape != shape:
                raise ValueError(f"theta0 must have shape {shape}, got {th.shape}")
            if not np.all(np.isfinite(th)):
                raise ValueError("theta0 must be finite")
            th.setflags(write=False)
            object.__setattr__(self, "theta0", th)

    @classmethod
    def design_names(cls) -> tuple[str, ...]:
        """The design settings (κ, gains, PI law, θ₀, bound): every field but the structure."""
        return tuple(f.name for f in fields(cls) if f.name not in ("orders", "grid",
                                                                     "eta_index"))

    def replace(self, **changes: object) -> ObserverConfig:
        """A copy with ``changes`` applied (validated); an unknown name raises
        :class:`~afo_gym._checks.UnexpectedKeywordError` (as ``ObserverConfig(...)`` would)."""
        names = {f.name for f in fields(self)}
        check_keywords("ObserverConfig.replace", changes, names)
        kwargs = {f.name: getattr(self, f.name) for f in fields(self)}
        kwargs.update(changes)
        return ObserverConfig(**kwargs)

    @property
    def n_states(self) -> int:
        return sum(self.orders)

    @property
    def n_subsystems(self) -> int:
        return len(self.orders)

    @property
    def output_index(self) -> np.ndarray:
        """State index measured by each subsystem (its first state)."""
        return chain_starts(self.orders)

    @property
    def variant(self) -> KappaVariant:
        """The row of :data:`KAPPAS` of this observer's corrective term."""
        return KAPPAS[self.kappa]

    def corrective_slope(self) -> float:
        """κ'(0), the slope of the corrective term at ẽ1 = 0 (inf for the non-smooth ones)."""
        return self.variant.slope(self.mu, self.k_o, self.eps0, self.p)

    def stable_step(self, method: str = "rk4") -> float:
        """A step that keeps ``method`` stable on the linearised error dynamics.

        Explicit methods: the corrective term contributes an eigenvalue ≈ −L_1 κ'(0)
        (L_1 = n·k, the first gain); RK4's real stability limit is |λ dt| < 2.78, so this
        returns 2 / (L_1 κ'(0)).  Non-smooth terms (sign, powers < 1) have no such step:
        they chatter by design (``inf`` is returned).  ``"imex"`` treats the corrective term
        implicitly, which removes κ'(0) from the limit; what is left is the explicit chain
        shift on the observer's time scale 1/k: stable for dt·k < 2.85 for chains of order
        ≤ 4 whatever κ'(0) (tests/test_imex.py), so this returns 2/k (inf for chains of
        order 1, which are unconditionally stable).  See docs/model.md §7–8.
        """
        if method == "imex":
            return 2.0 / self.k if max(self.orders) > 1 else np.inf
        stiffness = max(self.orders) * self.k * self.corrective_slope()
        return 2.0 / stiffness if np.isfinite(stiffness) else np.inf

    def gains(self) -> np.ndarray:
        """Gain vectors L_i padded to (n_subsystems, max order)."""
        out = np.zeros((self.n_subsystems, max(self.orders)))
        for i, n in enumerate(self.orders):
            out[i, :n] = gain_vector(n, self.k)
        return out


#: The range a numeric design override must lie in (a smaller ε₀, μ or k_o would underflow
#: inside the corrective term's solve; the rest, e.g. k > 1, is ObserverConfig's check).
MIN_OBSERVER_SETTING, MAX_OBSERVER_SETTING = 1e-12, 1e9


@dataclass(frozen=True, kw_only=True)
class DesignSettings:
    """The observer design of eq. (10) and (40) as keyword overrides, the part every front end
    (env, wrapper) shares: None keeps the default design's value, which lives in one place
    (a plant's ``default_observer``, or :class:`ObserverConfig`'s defaults).  Numbers must
    lie in [:data:`MIN_OBSERVER_SETTING`, :data:`MAX_OBSERVER_SETTING`]."""

    kappa: str | None = None
    k: float | None = None
    mu: float | None = None
    k_o: float | None = None
    eps0: float | None = None
    p: float | None = None
    c1: float | None = None
    c2: float | None = None
    sigma: float | None = None
    adaptation: bool | None = None

    def __post_init__(self) -> None:
        for name in ("k", "mu", "k_o", "eps0", "p", "c1", "c2", "sigma"):
            value = getattr(self, name)
            if value is not None:
                check_number(name, value, MIN_OBSERVER_SETTING, MAX_OBSERVER_SETTING,
                             strict=False)
        if not (self.kappa is None or isinstance(self.kappa, str)):
            raise ValueError(f"kappa must be a corrective term's id or alias (a str), got "
                             f"{self.kappa!r}")

    def observer_kwargs(self) -> dict[str, object]:
        """The design settings given (not None), for :class:`ObserverConfig` (which validates
        them together)."""
        return {n: getattr(self, n) for n in ObserverConfig.design_names()
                if getattr(self, n, None) is not None}
