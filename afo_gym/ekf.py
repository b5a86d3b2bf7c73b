"""Extended Kalman filter on the nominal half-car: the classical baseline for the fuzzy observer.

The filter knows the nominal model (:class:`HalfCarParams`, the controller's knowledge), the
applied forces u and the measurements y = [x1, x3, x5, x7]; it does not measure the road.  The
two road heights are appended to the state, z = [x1 … x8, z_rf, z_rr], each a random walk
ż_r = ξ, E ξ(t)ξ(s) = q δ(t − s).  This is exactly the ISO 8608 road of waviness 2 (the
default of :class:`afo_gym.roads.ISO8608Road`): G_d(n) = G_d(n0)(n/n0)⁻² makes the road slope
white in space, so at speed v the height rate is white in time with one-sided PSD
v(2π n0)² G_d(n0), i.e. q = 2π² n0² v G_d(n0) — about 1.0e-3 m²/s for class C at 20 m/s.  The
heights enter the wheel accelerations through K_t/m_u, as in the plant.  Front and rear are
modelled as independent (the rear's delayed copy of the front is not used).  A small white
noise on the four accelerations stands for model error (unmodelled forces, a different load).

Each step predicts over dt with u held: RK4 of the nonlinear rhs (the plant's own numba
function, w = the road estimate) for the mean, and for the covariance the RK4 transition
matrix Φ = Σ_{k≤4} (A h)ᵏ/k! of the analytic Jacobian A at the start of the step, with
trapezoidal process noise Q_d = h (Φ Q_c Φᵀ + Q_c) / 2; then a Joseph-form update with y,
symmetrised.  The whole batch goes through one compiled kernel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from afo_gym._checks import as_batch
from afo_gym.plants import half_car
from afo_gym.plants.half_car import HalfCarParams
from afo_gym.roads import ISO8608_GD_N0, ISO8608_N0

__all__ = ["EKFSettings", "HalfCarEKF"]

NX, NY, NZ = 8, 4, 10  # plant states, outputs, filter states (plant + two road heights)


@dataclass(frozen=True)
class EKFSettings:
    """Noise model and discretisation of :class:`HalfCarEKF`.

    ``meas_std``: std of y = [x1, x3, x5, x7] (m, rad, m, m); the project's sensor noise by
    default.  ``road_gd_n0`` (m³) and ``speed`` (m/s): the ISO 8608 road assumed for the
    random-walk intensity of each road height (class C at 20 m/s by default).  ``accel_psd``:
    white-noise intensities on ẋ2, ẋ4, ẋ6, ẋ8 (m²/s³, rad²/s³); 1e-2 is an unmodelled
    acceleration of ~0.2 m/s² RMS correlated over ~0.1 s, and of 1e-4 … 1 the value with the
    best worst case on the bump over sprung-mass scales 0.8 … 1.25.  ``initial_std``: std of
    the initial estimate, the 8 states then the 2 road heights.  ``substeps``: RK4 steps per
    :meth:`HalfCarEKF.step`.  ``params``: the nominal model.
    """

    meas_std: tuple[float, ...] = (1e-3,) * NY
    road_gd_n0: float = ISO8608_GD_N0["C"]
    speed: float = 20.0
    accel_psd: tuple[float, ...] = (1e-2,) * NY
    initial_std: tuple[float, ...] = (0.05, 0.5, 0.05, 0.5, 0.05, 1.0, 0.05, 1.0, 0.05, 0.05)
    substeps: int = 1
    params: HalfCarParams = field(default_factory=HalfCarParams)

    def __post_init__(self) -> None:
        for name, size, zero_ok in (("meas_std", NY, False), ("accel_psd", NY, True),
                                    ("initial_std", NZ, False), ("road_gd_n0", 0, False),
                                    ("speed", 0, False)):
            value = getattr(self, name)
            try:
                v = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                v = np.full(1, np.nan)
            ok = v.shape == ((size,) if size else ()) and np.all(np.isfinite(v))
            if not (ok and np.all(v >= 0 if zero_ok else v > 0)):
                what = f"{size} finite numbers" if size else "a finite number"
                raise ValueError(f"{name} must be {what} {'>=' if zero_ok else '>'} 0, "
                                 f"got {value!r}")
        if not (isinstance(self.substeps, (int, np.integer)) and self.substeps >= 1):
            raise ValueError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if not isinstance(self.params, HalfCarParams):
            raise ValueError(f"params must be a HalfCarParams, got {type(self.params).__name__}")

    @property
    def road_intensity(self) -> float:
        """q of each road-height random walk, 2π² n0² v G_d(n0) (m²/s)."""
        return 2.0 * np.pi**2 * ISO8608_N0**2 * self.speed * self.road_gd_n0

    def process_intensity(self) -> np.ndarray:
        """Diagonal of the continuous process-noise intensity Q_c on z (10,)."""
        q = np.zeros(NZ)
        q[1:NX:2] = self.accel_psd
        q[NX:] = self.road_intensity
        return q


@njit(cache=True)
def _f(z, u, p, out):
    """ż of the filter state: the plant's rhs with w = the road heights, which do not drift."""
    half_car.rhs(0.0, z[:NX], u, z[NX:], p, out[:NX])
    out[NX] = 0.0
    out[NX + 1] = 0.0


@njit(cache=True)
def _rk4(z, u, h, p):
    """One RK4 step of :func:`_f`, in place."""
    k = np.empty((4, NZ))
    s = np.empty(NZ)
    _f(z, u, p, k[0])
    for q, c in ((1, 0.5), (2, 0.5), (3, 1.0)):
        for i in range(NZ):
            s[i] = z[i] + c * h * k[q - 1, i]
        _f(s, u, p, k[q])
    for i in range(NZ):
        z[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])


@njit(cache=True)
def _jacobian(z, u, p, A):
    """∂ż/∂z of :func:`_f`, analytic (checked against differences of the plant's rhs)."""
    ms, muf, mur, Jy, a, b, kf, kr, Bf, Br, Ktf, Ktr = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11])
    c, s = np.cos(z[2]), np.sin(z[2])
    dsf = z[0] - a * s - z[4]
    dsr = z[0] + b * s - z[6]
    ab = a * Bf - b * Br
    A[:] = 0.0
    for i in range(4):
        A[2 * i, 2 * i + 1] = 1.0
    A[1, 0] = -(kf + kr) / ms
    A[1, 1] = -(Bf + Br) / ms
    A[1, 2] = (-ab * z[3] * s + (a * kf - b * kr) * c) / ms
    A[1, 3] = ab * c / ms
    A[1, 4], A[1, 5], A[1, 6], A[1, 7] = kf / ms, Bf / ms, kr / ms, Br / ms
    A[3, 0] = (a * kf - b * kr) * c / Jy
    A[3, 1] = ab * c / Jy
    A[3, 2] = (2.0 * (a * a * Bf + b * b * Br) * z[3] * c * s - ab * z[1] * s
               - (a * a * kf + b * b * kr) * c * c - a * kf * dsf * s + b * kr * dsr * s
               + (a * Bf * z[5] - b * Br * z[7]) * s + (a * u[0] - b * u[1]) * s) / Jy
    A[3, 3] = -(a * a * Bf + b * b * Br) * c * c / Jy
    A[3, 4], A[3, 5] = -a * kf * c / Jy, -a * Bf * c / Jy
    A[3, 6], A[3, 7] = b * kr * c / Jy, b * Br * c / Jy
    A[5, 0], A[5, 1] = kf / muf, Bf / muf
    A[5, 2] = a * (Bf * z[3] * s - kf * c) / muf
    A[5, 3] = -a * Bf * c / muf
    A[5, 4], A[5, 5], A[5, 8] = -(kf + Ktf) / muf, -Bf / muf, Ktf / muf
    A[7, 0], A[7, 1] = kr / mur, Br / mur
    A[7, 2] = b * (kr * c - Br * z[3] * s) / mur
    A[7, 3] = b * Br * c / mur
    A[7, 6], A[7, 7], A[7, 9] = -(kr + Ktr) / mur, -Br / mur, Ktr / mur


@njit(cache=True)
def _mul(a, b, out):
    """out = a @ b for small matrices, skipping the zeros of a (A is sparse); no aliasing."""
    out[:] = 0.0
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            aik = a[i, k]
            if aik != 0.0:
                for j in range(b.shape[1]):
                    out[i, j] += aik * b[k, j]


@njit(cache=True)
def _solve_spd(S, B):
    """S⁻¹ B in place of B for a symmetric positive-definite S (Cholesky; S is overwritten)."""
    n = S.shape[0]
    for j in range(n):
        for k in range(j):
            S[j, j] -= S[j, k] ** 2
        S[j, j] = np.sqrt(S[j, j])
        for i in range(j + 1, n):
            for k in range(j):
                S[i, j] -= S[i, k] * S[j, k]
            S[i, j] /= S[j, j]
    for c in range(B.shape[1]):
        for i in range(n):  # L w = b
            for k in range(i):
                B[i, c] -= S[i, k] * B[k, c]
            B[i, c] /= S[i, i]
        for i in range(n - 1, -1, -1):  # Lᵀ x = w
            for k in range(i + 1, n):
                B[i, c] -= S[k, i] * B[k, c]
            B[i, c] /= S[i, i]


@njit(cache=True)
def _predict(z, P, u, h, p, qc, A, phi, tmp):
    """One RK4 step of the mean and P ← Φ P Φᵀ + h (Φ Q_c Φᵀ + Q_c) / 2, in place."""
    _jacobian(z, u, p, A)
    for i in range(NZ):  # Horner: Φ = I + Ah (I + Ah/2 (I + Ah/3 (I + Ah/4)))
        for j in range(NZ):
            phi[i, j] = A[i, j] * h / 4.0 + (1.0 if i == j else 0.0)
    for k in (3.0, 2.0, 1.0):
        _mul(A, phi, tmp)
        for i in range(NZ):
            for j in range(NZ):
                phi[i, j] = tmp[i, j] * h / k + (1.0 if i == j else 0.0)
    _rk4(z, u, h, p)
    _mul(phi, P, tmp)
    for i in range(NZ):  # tmp = Φ (P + h Q_c / 2), A = Φᵀ
        for k in range(NZ):
            tmp[i, k] += 0.5 * h * qc[k] * phi[i, k]
            A[k, i] = phi[i, k]
    _mul(tmp, A, P)
    for i in range(NZ):
        P[i, i] += 0.5 * h * qc[i]


@njit(cache=True)
def _update(z, P, y, r, S, Kt, M):
    """Kalman update with y = [z0, z2, z4, z6] + noise (variances r), Joseph form, symmetrised."""
    for i in range(NY):
        for j in range(NZ):
            Kt[i, j] = P[2 * i, j]
        for j in range(NY):
            S[i, j] = P[2 * i, 2 * j] + (r[i] if i == j else 0.0)
    _solve_spd(S, Kt)  # Kᵀ = S⁻¹ H P
    for i in range(NY):  # ν = y − H z of the prior (kept in M's first row, scratch here)
        M[0, i] = y[i] - z[2 * i]
    for i in range(NY):
        for j in range(NZ):
            z[j] += Kt[i, j] * M[0, i]
    for i in range(NZ):  # M = (I − KH) P
        for j in range(NZ):
            acc = P[i, j]
            for m in range(NY):
                acc -= Kt[m, i] * P[2 * m, j]
            M[i, j] = acc
    for i in range(NZ):  # P = M (I − KH)ᵀ + K R Kᵀ
        for j in range(NZ):
            acc = M[i, j]
            for m in range(NY):
                acc -= (M[i, 2 * m] - Kt[m, i] * r[m]) * Kt[m, j]
            P[i, j] = acc
    for i in range(NZ):
        for j in range(i):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@njit(cache=True)
def _ekf_step(z, P, y, u, h, n_sub, p, qc, r):
    """Predict every batch element over ``n_sub`` RK4 steps of ``h``, then update with y."""
    A = np.empty((NZ, NZ))
    phi = np.empty((NZ, NZ))
    tmp = np.empty((NZ, NZ))
    S = np.empty((NY, NY))
    Kt = np.empty((NY, NZ))
    for b in range(z.shape[0]):
        for _ in range(n_sub):
            _predict(z[b], P[b], u[b], h, p, qc, A, phi, tmp)
        _update(z[b], P[b], y[b], r, S, Kt, tmp)


class HalfCarEKF:
    """A batch of ``n`` extended Kalman filters on the nominal half-car (module docstring)."""

    def __init__(self, settings: EKFSettings | None = None, n: int = 1) -> None:
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        self.settings = settings or EKFSettings()
        self.n = int(n)
        self._p = self.settings.params.to_array()
        self._qc = self.settings.process_intensity()
        self._r = np.asarray(self.settings.meas_std, dtype=float) ** 2
        self._P0 = np.diag(np.asarray(self.settings.initial_std, dtype=float) ** 2)
        self._z = np.zeros((self.n, NZ))
        self._P = np.broadcast_to(self._P0, (self.n, NZ, NZ)).copy()

    @property
    def x_hat(self) -> np.ndarray:
        """Estimated plant state (n, 8), a copy."""
        return self._z[:, :NX].copy()

    @property
    def road_hat(self) -> np.ndarray:
        """Estimated road heights [z_rf, z_rr] (n, 2), a copy."""
        return self._z[:, NX:].copy()

    @property
    def P(self) -> np.ndarray:
        """Error covariance (n, 10, 10) of [x1 … x8, z_rf, z_rr], a copy."""
        return self._P.copy()

    def reset(self, x_hat0: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Restart the elements selected by ``mask`` (n,) bool (all by default) at ``x_hat0``.

        ``x_hat0`` is (8,) or (n_selected, 8); the road estimate restarts at 0, P at the
        diagonal of ``initial_std``².
        """
        if mask is None:
            sel = np.arange(self.n)
        else:
            mask = np.asarray(mask)
            if mask.shape != (self.n,) or mask.dtype != bool:
                raise ValueError(f"mask must be a boolean array of shape ({self.n},), "
                                 f"got {mask.dtype} {mask.shape}")
            sel = np.flatnonzero(mask)
        x0 = as_batch(x_hat0, len(sel), NX, "x_hat0")
        self._z[sel, :NX] = x0
        self._z[sel, NX:] = 0.0
        self._P[sel] = self._P0

    def step(self, y: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Predict over ``dt`` with ``u`` (n, 2) held, update with ``y`` (n, 4); x̂ (n, 8).

        ``u`` is the force applied over the interval that ended with the measurement ``y``.
        (1-D ``y``/``u`` are broadcast over the batch.)
        """
        if not (isinstance(dt, (int, float, np.integer, np.floating)) and np.isfinite(dt)
                and dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        y = as_batch(y, self.n, NY, "y")
        u = as_batch(u, self.n, half_car.N_INPUTS, "u")
        n_sub = int(self.settings.substeps)
        _ekf_step(self._z, self._P, y, u, float(dt) / n_sub, n_sub, self._p, self._qc, self._r)
        return self.x_hat
