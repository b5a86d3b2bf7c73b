"""Fuzzy basis functions ψ(η) of eq. (5)–(6) on a full rule grid.

Singleton fuzzifier, product inference and centre-average defuzzifier give
``f̂(η) = θᵀψ(η)`` (eq. 5, 12) with

    ψ_i(η) = Π_j μ_{A_ij}(η_j) / Σ_l Π_j μ_{A_lj}(η_j)                      (eq. 6)

When the rules are the full grid of per-input membership functions, the
denominator factorises, so ψ is the Kronecker product of the per-input
memberships normalised to sum to one.  That makes ψ a partition of unity by
construction and lets the simulator work with the few active rules only:
with triangular partitions each input has at most two non-zero memberships, so
only 2^p of the Π m_j rules are active.

Out-of-universe inputs: every partition has a universe ``[lo, hi]`` and the
input is clipped to it before the memberships are evaluated.  For triangular
partitions the outer functions are shoulders, so clipping changes nothing; for
smooth partitions the default universe is wide enough that the outer sigmoids
are saturated to machine precision.  Hence ψ is finite, nonnegative and sums to
one for every finite η (±1e6 included).  Non-finite η raises ``ValueError``.

Rule order is row-major over inputs (input 0 varies slowest), i.e. the order of
``np.kron(m_0, np.kron(m_1, ...))``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.special import expit

__all__ = [
    "Gaussian",
    "Sigmoid",
    "SmoothPartition",
    "TriangularPartition",
    "FuzzyGrid",
    "Partition",
]

# Membership-function kind codes shared with the compiled simulator core.
MF_GAUSSIAN, MF_SIGMOID = 0, 1
PART_SMOOTH, PART_TRIANGULAR = 0, 1


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


@dataclass(frozen=True)
class Gaussian:
    """μ(η) = exp(−(η − center)² / width)  (the paper writes width = 0.09)."""

    center: float
    width: float

    def __post_init__(self) -> None:
        _finite("center", self.center)
        if not _finite("width", self.width) > 0 or not np.isfinite(1.0 / self.width):
            raise ValueError(f"width must be > 0 with a finite reciprocal, got {self.width}")

    def __call__(self, eta: np.ndarray) -> np.ndarray:
        return np.exp(-((eta - self.center) ** 2) / self.width)


@dataclass(frozen=True)
class Sigmoid:
    """μ(η) = 1 / (1 + exp(−slope (η − center))); slope < 0 gives a left shoulder."""

    center: float
    slope: float

    def __post_init__(self) -> None:
        _finite("center", self.center)
        if _finite("slope", self.slope) == 0:
            raise ValueError("slope must be non-zero")

    def __call__(self, eta: np.ndarray) -> np.ndarray:
        return expit(self.slope * (eta - self.center))


@dataclass(frozen=True)
class SmoothPartition:
    """Membership functions of one input given explicitly (Gaussians, sigmoids)."""

    mfs: tuple[Gaussian | Sigmoid, ...]
    universe: tuple[float, float] = (-3.0, 3.0)

    def __post_init__(self) -> None:
        if len(self.mfs) < 1 or not all(isinstance(m, (Gaussian, Sigmoid)) for m in self.mfs):
            raise ValueError("mfs must be a non-empty tuple of Gaussian/Sigmoid")
        lo, hi = (_finite("universe", v) for v in self.universe)
        if not lo < hi:
            raise ValueError(f"universe must have lo < hi, got {self.universe}")
        object.__setattr__(self, "mfs", tuple(self.mfs))
        object.__setattr__(self, "universe", (lo, hi))
        probe = self._raw(np.linspace(lo, hi, 2001))
        if not np.all(probe.sum(axis=-1) > 1e-12):
            raise ValueError("mfs leave part of the universe uncovered (all memberships ~0)")

    @property
    def size(self) -> int:
        return len(self.mfs)

    def _raw(self, eta: np.ndarray) -> np.ndarray:
        return np.stack([mf(eta) for mf in self.mfs], axis=-1)

    def memberships(self, eta: np.ndarray) -> np.ndarray:
        """Normalised memberships (..., m) of the clipped input."""
        raw = self._raw(np.clip(eta, *self.universe))
        return raw / raw.sum(axis=-1, keepdims=True)


@dataclass(frozen=True)
class TriangularPartition:
    """Triangles peaking at sorted ``centers``; the outer two are saturating shoulders."""

    centers: tuple[float, ...]

    def __post_init__(self) -> None:
        c = tuple(_finite("centers", v) for v in self.centers)
        if len(c) < 2 or not all(b > a for a, b in zip(c, c[1:], strict=False)):
            raise ValueError("centers must be at least two strictly increasing values")
        if not all(np.isfinite(1.0 / (b - a)) and np.isfinite(b - a)
                   for a, b in zip(c, c[1:], strict=False)):
            raise ValueError(f"centers {c} are too close together or too far apart: each "
                             "gap and its reciprocal (the triangles' slopes) must be finite")
        object.__setattr__(self, "centers", c)

    @classmethod
    def uniform(cls, lo: float, hi: float, m: int = 3) -> TriangularPartition:
        """``m`` triangles uniformly spread on ``[lo, hi]`` (the paper's Example 2)."""
        if int(m) != m or m < 2:
            raise ValueError(f"m must be an integer >= 2, got {m}")
        if not hi > lo:
            raise ValueError(f"need lo < hi, got [{lo}, {hi}]")
        return cls(tuple(np.linspace(lo, hi, int(m)).tolist()))

    @property
    def size(self) -> int:
        return len(self.centers)

    @property
    def universe(self) -> tuple[float, float]:
        return self.centers[0], self.centers[-1]

    def memberships(self, eta: np.ndarray) -> np.ndarray:
        """Memberships (..., m); they already sum to one (no normalisation needed)."""
        c = np.asarray(self.centers)
        e = np.clip(eta, c[0], c[-1])[..., None]
        left = np.concatenate([[c[0] - 1.0], c[:-1]])
        right = np.concatenate([c[1:], [c[-1] + 1.0]])
        up = (e - left) / (c - left)
        down = (right - e) / (right - c)
        mu = np.clip(np.minimum(up, down), 0.0, 1.0)
        mu[..., 0] = np.where(e[..., 0] <= c[0], 1.0, mu[..., 0])
        mu[..., -1] = np.where(e[..., 0] >= c[-1], 1.0, mu[..., -1])
        return mu


Partition = SmoothPartition | TriangularPartition


@dataclass(frozen=True)
class FuzzyGrid:
    """The full grid of rules over ``partitions`` (one per input η_j)."""

    partitions: tuple[Partition, ...]

    def __post_init__(self) -> None:
        if len(self.partitions) < 1:
            raise ValueError("partitions must not be empty")
        for p in self.partitions:
            if not isinstance(p, (SmoothPartition, TriangularPartition)):
                raise ValueError(f"not a partition: {p!r}")
        object.__setattr__(self, "partitions", tuple(self.partitions))

    @property
    def n_inputs(self) -> int:
        return len(self.partitions)

    @property
    def sizes(self) -> tuple[int, ...]:
        return tuple(p.size for p in self.partitions)

    @property
    def n_rules(self) -> int:
        return int(np.prod(self.sizes))

    @property
    def n_active(self) -> int:
        """Upper bound on the number of rules with ψ_i > 0 at any η."""
        return int(np.prod([2 if isinstance(p, TriangularPartition) else p.size
                            for p in self.partitions]))

    def _check(self, eta: np.ndarray) -> np.ndarray:
        eta = np.asarray(eta, dtype=float)
        if eta.ndim != 2 or eta.shape[1] != self.n_inputs:
            raise ValueError(f"eta must have shape (batch, {self.n_inputs}), got {eta.shape}")
        if not np.all(np.isfinite(eta)):
            raise ValueError("eta must be finite")
        return eta

    def memberships(self, eta: np.ndarray) -> list[np.ndarray]:
        """Per-input normalised memberships, a list of (batch, m_j) arrays."""
        eta = self._check(eta)
        return [p.memberships(eta[:, j]) for j, p in enumerate(self.partitions)]

    def psi(self, eta: np.ndarray) -> np.ndarray:
        """Dense fuzzy basis functions ψ(η), shape (batch, n_rules) (eq. 6)."""
        out = None
        for m in self.memberships(eta):
            out = m if out is None else (out[:, :, None] * m[:, None, :]).reshape(len(m), -1)
        return out

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The grid packed for the compiled core: ints (p, 3 + m) and floats (p, 2 + 2m).

        Integer columns: partition kind, size m_j, rule stride, MF kinds; float
        columns: universe lo, hi, then MF parameters a (centre) and b: 1/width of a
        Gaussian, the slope of a sigmoid, 1/(c_{i+1} − c_i) after triangle i (the core
        multiplies where it would divide).
        """
        p, mmax = self.n_inputs, max(self.sizes)
        ints = np.zeros((p, 3 + mmax), np.int64)
        flts = np.zeros((p, 2 + 2 * mmax))
        stride = 1
        for j in range(p - 1, -1, -1):
            part = self.partitions[j]
            ints[j, 1], ints[j, 2] = part.size, stride
            stride *= part.size
            flts[j, 0], flts[j, 1] = part.universe
            if isinstance(part, TriangularPartition):
                ints[j, 0] = PART_TRIANGULAR
                flts[j, 2 : 2 + part.size] = part.centers
                flts[j, 2 + mmax : 1 + mmax + part.size] = 1.0 / np.diff(part.centers)
                continue
            ints[j, 0] = PART_SMOOTH
            for i, mf in enumerate(part.mfs):
                gauss = isinstance(mf, Gaussian)
                ints[j, 3 + i] = MF_GAUSSIAN if gauss else MF_SIGMOID
                flts[j, 2 + i] = mf.center
                flts[j, 2 + mmax + i] = 1.0 / mf.width if gauss else mf.slope
        return ints, flts


# ---------------------------------------------------------------------------
# Compiled helpers used by the simulator core.  They take whole arrays and a row index
# rather than views: a view costs numba two atomic reference-count updates, which in the
# core's inner loops cost more than the arithmetic.


@njit(cache=True, inline="always", _nrt=False)
def input_memberships(fzi, fzf, j, eta_j, vals, q):
    """Normalised memberships of input j into ``vals[q, j]`` (vals: (rows, p, m_max));
    returns the first active index.

    The active memberships are ``vals[q, j, :2]`` for a triangular partition, all m_j
    otherwise.
    """
    e = min(max(eta_j, fzf[j, 0]), fzf[j, 1])
    m = fzi[j, 1]
    mmax = fzi.shape[1] - 3
    if fzi[j, 0] == PART_TRIANGULAR:
        i = 0
        while i < m - 2 and e > fzf[j, 3 + i]:
            i += 1
        w = (e - fzf[j, 2 + i]) * fzf[j, 2 + mmax + i]
        vals[q, j, 0] = 1.0 - w
        vals[q, j, 1] = w
        return i
    total = 0.0
    for i in range(m):
        c, wb = fzf[j, 2 + i], fzf[j, 2 + mmax + i]
        if fzi[j, 3 + i] == MF_GAUSSIAN:
            v = np.exp(-((e - c) ** 2) * wb)
        else:
            v = 1.0 / (1.0 + np.exp(-wb * (e - c)))
        vals[q, j, i] = v
        total += v
    for i in range(m):
        vals[q, j, i] /= total
    return 0


@njit(cache=True, inline="always", _nrt=False)
def cell_memberships(fzi, fzf, eta, q, starts, lens, vals, p):
    """Per-input factors of ψ(η) into row q: first active index, count and values of each
    of the ``p`` inputs.

    ``starts[q]``, ``lens[q]`` (rows, p) and ``vals[q]`` (rows, p, m_max) are filled; the
    active rules of ψ(η) are the Kronecker product of the ``vals[q, j, :lens[q, j]]`` (see
    :func:`kron_rows`).
    """
    for j in range(p):
        starts[q, j] = input_memberships(fzi, fzf, j, eta[j], vals, q)
        lens[q, j] = 2 if fzi[j, 0] == PART_TRIANGULAR else fzi[j, 1]


@njit(cache=True, _nrt=False)
def kron_rows(fzi, starts, lens, idx):
    """Rule indices of the cell (Kronecker order, last input fastest); returns their count."""
    n = 1
    idx[0] = 0
    for j in range(starts.shape[0]):
        lj, stride = lens[j], fzi[j, 2]
        if lj == 2:  # triangular: unrolled
            for r in range(n - 1, -1, -1):
                base = idx[r] + starts[j] * stride
                idx[2 * r + 1] = base + stride
                idx[2 * r] = base
        else:
            for r in range(n - 1, -1, -1):
                base = idx[r] + starts[j] * stride
                for c in range(lj - 1, -1, -1):
                    idx[r * lj + c] = base + c * stride
        n *= lj
    return n


@njit(cache=True, inline="always", _nrt=False)
def kron_weights(lens, vals, q, j0, j1, w):
    """ψ at the cell's rules over inputs j0..j1-1 of row q (same order as
    :func:`kron_rows`) into ``w[q]``: products of the factors; returns their count."""
    n = 1
    w[q, 0] = 1.0
    for j in range(j0, j1):
        lj = lens[q, j]
        if lj == 2:  # triangular: unrolled
            v0, v1 = vals[q, j, 0], vals[q, j, 1]
            for r in range(n - 1, -1, -1):
                base = w[q, r]
                w[q, 2 * r + 1] = base * v1
                w[q, 2 * r] = base * v0
        else:
            for r in range(n - 1, -1, -1):
                base = w[q, r]
                for c in range(lj - 1, -1, -1):
                    w[q, r * lj + c] = base * vals[q, j, c]
        n *= lj
    return n


@njit(cache=True, inline="always", _nrt=False)
def psi_dot(starts, lens, vals, a, b, p):
    """ψ(η_a)ᵀψ(η_b) from the per-input factors (``p`` inputs) of rows a and b (ψ is a
    Kronecker product)."""
    prod = 1.0
    for j in range(p):
        d = starts[a, j] - starts[b, j]
        if lens[a, j] == 2 and lens[b, j] == 2:  # triangles: the two cells overlap in 2, 1, 0
            if d == 0:
                s = vals[a, j, 0] * vals[b, j, 0] + vals[a, j, 1] * vals[b, j, 1]
            elif d == 1:
                s = vals[a, j, 0] * vals[b, j, 1]
            elif d == -1:
                s = vals[a, j, 1] * vals[b, j, 0]
            else:
                return 0.0
        else:
            s = 0.0
            for c1 in range(lens[a, j]):
                c2 = c1 + d
                if 0 <= c2 < lens[b, j]:
                    s += vals[a, j, c1] * vals[b, j, c2]
        prod *= s
    return prod
