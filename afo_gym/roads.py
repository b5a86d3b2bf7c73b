"""Road profiles for a half-car: vertical road height under the front and rear wheels."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import njit
from scipy.special import exprel

__all__ = [
    "ISO8608_GD_N0",
    "ISO8608_N0",
    "BumpRoad",
    "FlatRoad",
    "ISO8608Road",
    "Road",
    "make_road",
]

ISO8608_N0 = 0.1
"""Reference spatial frequency n0 of ISO 8608, cycles/m."""

ISO8608_GD_N0: Mapping[str, float] = MappingProxyType(
    {
        "A": 16e-6,
        "B": 64e-6,
        "C": 256e-6,
        "D": 1024e-6,
        "E": 4096e-6,
        "F": 16384e-6,
        "G": 65536e-6,
        "H": 262144e-6,
    }
)
"""ISO 8608 geometric-mean displacement PSD G_d(n0) of each road class, m^3."""

_CHUNK = 8192  # rows of the (points, waves) phase matrix evaluated at once on a non-uniform grid


@runtime_checkable
class Road(Protocol):
    """Anything that gives the road height under both wheels on a time grid."""

    def sample(self, t: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Road heights (len(t), 2): column 0 under the front wheel, column 1 the rear, metres."""
        ...


def _check_finite(name: str, value: float) -> None:
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")


def _check_positive(name: str, value: float) -> None:
    _check_finite(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _as_time(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"t must be one-dimensional, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t must contain only finite values")
    return t


@dataclass(frozen=True)
class FlatRoad:
    """A perfectly flat road: zero height under both wheels."""

    def sample(self, t: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Zeros (len(t), 2); rng is ignored."""
        return np.zeros((_as_time(t).size, 2))


@dataclass(frozen=True)
class BumpRoad:
    """One-cosine bump met by the front wheel, then by the rear (Boulkroune et al. 2014, Ex. 2).

    Under each wheel z(t) = amplitude (1 - cos(2 pi (t - start) / duration)) on
    [start, start + duration] and zero elsewhere, so the bump is 2 * amplitude high.
    The defaults give the paper's z = l_r (1 - cos 8 pi t) on [0.5, 0.75] s (front) and
    [3, 3.25] s (rear), with l_r = 0.05 m, which the paper leaves unstated.
    """

    amplitude: float = 0.05
    front_start: float = 0.5
    rear_start: float = 3.0
    duration: float = 0.25

    def __post_init__(self) -> None:
        _check_finite("amplitude", self.amplitude)
        if self.amplitude < 0:
            raise ValueError(f"amplitude must be >= 0, got {self.amplitude!r}")
        _check_finite("front_start", self.front_start)
        _check_finite("rear_start", self.rear_start)
        _check_positive("duration", self.duration)

    def sample(self, t: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Road heights (len(t), 2), metres; deterministic, rng is ignored."""
        t = _as_time(t)
        out = np.zeros((t.size, 2))  # the cosine only inside: an env's table is ~95 % flat
        for col, start in enumerate((self.front_start, self.rear_start)):
            inside = _inside(t, start, start + self.duration)
            out[inside, col] = self.amplitude * (1.0 - np.cos(2.0 * np.pi * (t[inside] - start)
                                                              / self.duration))
        return out


@njit(cache=True)
def _inside(t, lo, hi):
    """Indices of the entries of ``t`` in [lo, hi], in order (one pass; an episode start
    draws a bump, so this is on the vector env's reset path)."""
    idx = np.empty(t.shape[0], np.int64)
    n = 0
    for i in range(t.shape[0]):
        if t[i] >= lo and t[i] <= hi:
            idx[n] = i
            n += 1
    return idx[:n]


@dataclass(frozen=True)
class ISO8608Road:
    """Random road of ISO 8608 class A-H driven at constant speed; the rear wheel follows the front.

    The profile is h(x) = sum_k a_k cos(2 pi n_k x + phi_k) over ``n_waves`` log-spaced bins of
    [n_min, n_max] cycles/m: n_k is uniform in bin k, phi_k uniform in [0, 2 pi), and
    a_k = sqrt(2 * integral of psd over bin k), so the variance of h equals the integral of the
    target PSD over the band. The front wheel is at distance x = speed * t, the rear at
    x - wheelbase on the same realisation (negative distances included). Each call to ``sample``
    draws a new realisation from ``rng``, which is required (None raises ValueError); the same
    seed gives the same road for any time grid. Time sampling should satisfy
    speed * n_max < fs / 2 to avoid aliasing. The height at t = 0 is not zero.
    """

    road_class: str = "C"
    speed: float = 20.0
    wheelbase: float = 2.74
    n_min: float = 0.011
    n_max: float = 2.83
    n_waves: int = 200
    waviness: float = 2.0

    def __post_init__(self) -> None:
        if not isinstance(self.road_class, str) or self.road_class.upper() not in ISO8608_GD_N0:
            raise ValueError(
                f"road_class must be one of {', '.join(ISO8608_GD_N0)}, got {self.road_class!r}"
            )
        _check_positive("speed", self.speed)
        _check_positive("wheelbase", self.wheelbase)
        _check_positive("n_min", self.n_min)
        _check_finite("n_max", self.n_max)
        if self.n_max <= self.n_min:
            raise ValueError(f"n_max must be > n_min ({self.n_min!r}), got {self.n_max!r}")
        if not isinstance(self.n_waves, (int, np.integer)) or self.n_waves < 1:
            raise ValueError(f"n_waves must be an integer >= 1, got {self.n_waves!r}")
        _check_positive("waviness", self.waviness)

    @property
    def gd_n0(self) -> float:
        """G_d(n0) of this road's class, m^3."""
        return ISO8608_GD_N0[self.road_class.upper()]

    def psd(self, n: np.ndarray) -> np.ndarray:
        """Target one-sided displacement PSD G_d(n) = G_d(n0) (n / n0)^-w, m^3, for n > 0 cycles/m.

        This is the unbounded ISO formula; realisations carry power only on [n_min, n_max].
        """
        n = np.asarray(n, dtype=float)
        if not np.all(np.isfinite(n) & (n > 0)):
            raise ValueError("n must contain only finite values > 0")
        return self.gd_n0 * (n / ISO8608_N0) ** (-self.waviness)

    def _waves(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Draw (spatial frequencies, amplitudes, phases) of one realisation."""
        edges = np.geomspace(self.n_min, self.n_max, self.n_waves + 1)
        freq = rng.uniform(edges[:-1], edges[1:])
        phase = rng.uniform(0.0, 2.0 * np.pi, self.n_waves)
        # Bin power: G(n0) n0 * integral of u^-w du over the bin, u = n / n0, done in log u.
        u_lo = edges[:-1] / ISO8608_N0
        dlog = np.diff(np.log(edges))
        gamma = 1.0 - self.waviness
        power = self.gd_n0 * ISO8608_N0 * u_lo**gamma * dlog * exprel(gamma * dlog)
        return freq, np.sqrt(2.0 * power), phase

    def sample(self, t: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Road heights (len(t), 2), metres, for a realisation drawn from rng (required).

        A uniform grid (to rounding) is evaluated by a factorised matrix product; any other grid
        point by point. Both are exact sums of the sinusoids.
        """
        t = _as_time(t)
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator, got {rng!r}")
        freq, amp, phase = self._waves(rng)
        omega = 2.0 * np.pi * freq
        offsets = np.array([0.0, -self.wheelbase])
        step = _uniform_step(t)
        if step is None:
            x = (self.speed * t[:, None] + offsets).ravel()
            heights = np.empty(x.size)
            for i in range(0, x.size, _CHUNK):
                chunk = x[i : i + _CHUNK]
                # einsum, not BLAS: the same bits whatever the thread count
                heights[i : i + _CHUNK] = np.einsum(
                    "pk,k->p", np.cos(np.multiply.outer(chunk, omega) + phase), amp)
            return heights.reshape(t.size, 2)
        # x_j = x0 + (q B + r) h: cos(theta_q + psi_r) = cos theta cos psi - sin theta sin psi.
        n_points = t.size
        block = math.isqrt(n_points - 1) + 1
        n_blocks = -(-n_points // block)
        heights = np.empty((2, n_blocks, block))
        _wave_sums(self.speed * t[0] + offsets, self.speed * step, omega, amp, phase, heights)
        return heights.reshape(2, n_blocks * block)[:, :n_points].T.copy()


@njit(cache=True, fastmath={"reassoc", "contract", "nsz"})
def _wave_sums(x0, h, omega, amp, phase, out):
    """out[s, q, r] = Σ_k amp_k cos(ω_k x + φ_k) at x = x0[s] + (q B + r) h, B = out.shape[2].

    The angles of the block starts (θ_q) and of the offsets inside a block (ψ_r) advance by
    rotations, so only a few sines and cosines per wave are evaluated; the rounding of the
    recurrences grows like q + r ulps (≈ 1e-15 m on a 5 s road).  Computed the same way whatever
    the thread count (a BLAS product would not be).
    """
    n_off, n_blocks, block = out.shape
    waves = omega.shape[0]
    cos_psi = np.empty((block, waves))
    sin_psi = np.empty((block, waves))
    lc = np.empty(waves)  # amp cos θ_q
    ls = np.empty(waves)  # amp sin θ_q
    cos_b = np.cos(omega * (h * block))  # the rotation from θ_q to θ_{q+1}
    sin_b = np.sin(omega * (h * block))
    for k in range(waves):
        cd, sd = np.cos(omega[k] * h), np.sin(omega[k] * h)
        c, sn = 1.0, 0.0
        for r in range(block):
            cos_psi[r, k], sin_psi[r, k] = c, sn
            c, sn = c * cd - sn * sd, sn * cd + c * sd
    for s in range(n_off):
        for k in range(waves):
            theta = omega[k] * x0[s] + phase[k]
            lc[k], ls[k] = amp[k] * np.cos(theta), amp[k] * np.sin(theta)
        for q in range(n_blocks):
            for r in range(block):
                acc = 0.0
                for k in range(waves):
                    acc += lc[k] * cos_psi[r, k] - ls[k] * sin_psi[r, k]
                out[s, q, r] = acc
            for k in range(waves):
                lc[k], ls[k] = (lc[k] * cos_b[k] - ls[k] * sin_b[k],
                                ls[k] * cos_b[k] + lc[k] * sin_b[k])


def _uniform_step(t: np.ndarray) -> float | None:
    """The step of t if it is a uniform grid to within rounding, else None."""
    if t.size < 2:
        return None
    step = (t[-1] - t[0]) / (t.size - 1)
    deviation = np.max(np.abs(t - (t[0] + step * np.arange(t.size))))
    tolerance = 64.0 * np.finfo(float).eps * np.max(np.abs(t))
    return float(step) if deviation <= tolerance else None


_ROADS = ("bump", "flat", "iso8608")


def make_road(spec: str | Road | None, **kwargs: Any) -> Road:
    """Build a road from a name ("bump", "iso8608", "flat"; None means flat) or pass a Road through.

    Keyword arguments go to BumpRoad or ISO8608Road; they are rejected for "flat", None and
    Road instances.
    """
    if isinstance(spec, Road):
        if kwargs:
            raise ValueError("kwargs are only accepted when spec is a road name")
        return spec
    if spec is None:
        spec = "flat"
    if not isinstance(spec, str):
        raise TypeError(f"spec must be a road name, a Road or None, got {type(spec).__name__}")
    name = spec.lower()
    if name not in _ROADS:
        raise ValueError(f"spec must be one of {', '.join(_ROADS)}, got {spec!r}")
    if name == "bump":
        return BumpRoad(**kwargs)
    if name == "iso8608":
        return ISO8608Road(**kwargs)
    if kwargs:
        raise ValueError("kwargs are not accepted for the flat road")
    return FlatRoad()
