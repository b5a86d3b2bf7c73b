"""Fixed-step simulation of plant + adaptive fuzzy observer (+ controller), batched.

One compiled core, :func:`_advance`, integrates a batch (leading axis) of
independent plant/observer pairs with RK4 or explicit Euler; every caller (the
paper's reproductions, the single env, the vector env, the stand-alone
observer) goes through :class:`Simulator`.

What makes it fast is the structure of the PI law (eq. 40).  Substituting
θ = (I − c₂ẽ1ψ)/(1 + c₂σ) into İ = −σc₁θ − c₁ẽ1ψ gives

    İ = −a I − b ẽ1 ψ(η̂),   a = σc₁/(1 + c₂σ),   b = c₁/(1 + c₂σ),

a uniform linear leak plus a forcing along ψ, which has only 2^p non-zero
entries for triangular partitions.  The core stores I = s·J with a scalar s:
a Runge–Kutta step multiplies s by the method's stability polynomial R(−a h)
and adds the (sparse) stage forcings to J, while every stage value θᵀψ is
assembled from J at the active rules and from ψ_lᵀψ_q products of the earlier
stages (cheap, since ψ is a Kronecker product).  This is the same Runge–Kutta
step as the dense one, in exact arithmetic; tests check the two agree.

The rules active at η̂ form a cell (2^p of them for triangular partitions).  Each
element keeps J on its current cell in a contiguous block that persists between
calls and is written back to J only when η̂ moves to another cell (or J is read).
The block is lane-major (subsystem, rule), so that stage values Σ_r J_r ψ_r and a
step's forcings, added in one pass, run as SIMD loops over the cell's rules.

Timing conventions: the controller is sampled once per step (zero-order hold
over dt); the road is tabulated on a grid of dt/2 so that RK4's stages read it
exactly; measurement noise is held over a step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange

from afo_gym._checks import as_batch
from afo_gym.control import BacksteppingGains, force_scalar
from afo_gym.fuzzy import cell_memberships, kron_rows, kron_weights, psi_dot
from afo_gym.observer import ObserverConfig, chain_starts, kappa_scalar
from afo_gym.plants import half_car, mass_spring_damper

__all__ = ["PlantModel", "Controller", "Simulator", "Records", "METHODS", "PLANTS"]

PLANTS = {"mass_spring_damper": 0, "half_car": 1}
METHODS = {"euler": 0, "rk4": 1}
CTRL_HOLD, CTRL_SQUARE, CTRL_BACKSTEPPING = 0, 1, 2

#: Batches at least this large are split over numba's threads.
PARALLEL_MIN_BATCH = 32

# Status codes of each batch element.
OK, OBSERVER_DIVERGED, PLANT_DIVERGED = 0, 1, 2

# Butcher tableaux: rows of A, weights, nodes (in units of dt).
_RK = {
    0: (np.zeros((1, 1)), np.array([1.0]), np.array([0.0])),
    1: (np.array([[0.0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1.0, 0]]),
        np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]), np.array([0.0, 0.5, 0.5, 1.0])),
}

# Layout of the integer configuration vector ``ci``.
_CI_PLANT, _CI_CTRL, _CI_FEEDBACK, _CI_KAPPA, _CI_ADAPT, _CI_NSUB, _CI_NX, _CI_NU = range(8)
_CI_HEAD = 8  # then orders (nsub), offsets (nsub), eta_index (p)
# Layout of the float configuration vector ``cf``.
_CF_DT, _CF_MU, _CF_KO, _CF_EPS0, _CF_P, _CF_C1, _CF_C2, _CF_SIGMA, _CF_BOUND = range(9)
# Columns of ``aux``: time, scale s, then ‖J_i‖² per subsystem.
_AUX_T, _AUX_S = 0, 1


@njit(cache=True)
def _plant_rhs(plant, t, x, u, w, pp, dx):
    if plant == 0:
        mass_spring_damper.rhs(t, x, u, w, pp, dx)
    else:
        half_car.rhs(t, x, u, w, pp, dx)


@njit(cache=True)
def _plant_f(plant, x, u, pp, out):
    if plant == 0:
        mass_spring_damper.unknown_f(x, u, pp, out)
    else:
        half_car.unknown_f(x, u, pp, out)


@njit(cache=True)
def _rhs_many(plant, t, x, u, w, pp, out):
    for bi in range(x.shape[0]):
        _plant_rhs(plant, t[bi], x[bi], u[bi], w[bi], pp[bi], out[bi])


@njit(cache=True)
def _cell_shape(fzi):
    """Per-input active counts (2 for triangles, m_j otherwise), rules per cell, and the
    split of the inputs for ψ = wa ⊗ wb: (lens, n, split, n_a)."""
    p = fzi.shape[0]
    lens = np.empty(p, np.int64)
    split = p // 2
    n, na = 1, 1
    for j in range(p):
        lens[j] = 2 if fzi[j, 0] == 1 else fzi[j, 1]
        n *= lens[j]
        if j < split:
            na *= lens[j]
    return lens, n, split, na


@njit(cache=True)
def _switch_cell(Jb, block, cell, new, fzi, lens, rows, store):
    """Make ``block`` hold J at the cell ``new``, writing the loaded cell back first when
    ``store`` (the block, not J, is current for the loaded cell's rules)."""
    if store and cell[0] >= 0:
        _move_block(Jb, block, cell, fzi, lens, rows, True)
    cell[:] = new
    _move_block(Jb, block, cell, fzi, lens, rows, False)


@njit(cache=True)
def _flush_blocks(J, blocks, cells, fzi, invalidate):
    """Write every loaded block back into J (and forget it, with ``invalidate``)."""
    lens, n, _, _ = _cell_shape(fzi)
    rows = np.empty(n, np.int64)
    for bi in range(J.shape[0]):
        if cells[bi, 0] >= 0:
            _move_block(J[bi], blocks[bi], cells[bi], fzi, lens, rows, True)
            if invalidate:
                cells[bi, 0] = -1


@njit(cache=True)
def _theta_stats(b0, b1, ci, cf, fzi, fzf, x, xh, J, blocks, cells, aux, u, norm, fhat):
    """‖θ‖ (all subsystems) and θ_iᵀψ(η̂) at the current state of elements b0..b1-1."""
    adapt = ci[_CI_ADAPT] == 1
    nsub, nx = ci[_CI_NSUB], ci[_CI_NX]
    offsets = ci[_CI_HEAD + nsub:_CI_HEAD + 2 * nsub]
    eta_idx = ci[_CI_HEAD + 2 * nsub:]
    c2, sigma = cf[_CF_C2], cf[_CF_SIGMA]
    inv1 = 1.0 / (1.0 + c2 * sigma)
    p = eta_idx.shape[0]
    plen, nact, split, na = _cell_shape(fzi)
    starts = np.zeros(p, np.int64)
    lens = np.zeros(p, np.int64)
    vals = np.zeros((p, fzi.shape[1] - 3))
    rows = np.zeros(nact, np.int64)
    wa = np.zeros((1, na))
    wb = np.zeros((1, nact // na))
    psi = np.zeros((1, nact))
    g = np.zeros(J.shape[2])
    eta = np.empty(p)
    for bi in range(b0, b1):
        for j in range(p):
            k = eta_idx[j]
            eta[j] = xh[bi, k] if k < nx else u[bi, k - nx]
        cell_memberships(fzi, fzf, eta, starts, lens, vals)
        if _cell_moved(cells[bi], starts):
            _switch_cell(J[bi], blocks[bi], cells[bi], starts, fzi, plen, rows, adapt)
        kron_weights(lens[:split], vals[:split], wa[0])
        kron_weights(lens[split:], vals[split:], wb[0])
        _psi_cell(wa, wb, psi, 0)
        _gather_block(blocks[bi], psi, 0, g)
        psq = psi_dot(starts, lens, vals, starts, lens, vals)
        s = aux[bi, _AUX_S]
        th2 = 0.0
        for i in range(nsub):
            if adapt:
                e1 = xh[bi, offsets[i]] - x[bi, offsets[i]]
                fhat[bi, i] = (s * g[i] - c2 * e1 * psq) * inv1
                th2 += (s * s * aux[bi, 2 + i] - 2.0 * c2 * e1 * s * g[i]
                        + (c2 * e1) ** 2 * psq) * inv1 * inv1
            else:
                fhat[bi, i] = g[i]
                th2 += aux[bi, 2 + i]
        norm[bi] = np.sqrt(max(th2, 0.0))


@njit(cache=True)
def _control(ctrl, t, xfb, u_ext, cp, u):
    if ctrl == CTRL_HOLD:
        u[:] = u_ext
    elif ctrl == CTRL_SQUARE:
        u[0] = cp[0] if (t % cp[1]) < 0.5 * cp[1] else -cp[0]
    else:
        force_scalar(xfb, cp[:12], cp[12:15], u)


@njit(cache=True, inline="always")
def _cell_moved(cell, starts):
    """Whether the active cell ``starts`` differs from the loaded one ``cell``."""
    for j in range(cell.shape[0]):
        if cell[j] != starts[j]:
            return True
    return False


@njit(cache=True)
def _move_block(Jb, block, cell, fzi, lens, rows, store):
    """Copy J's rows of ``cell`` into the lane-major ``block`` (or back, with ``store``);
    ``rows`` is scratch for their indices."""
    n = kron_rows(fzi, cell, lens, rows)
    lanes = block.shape[0]
    if store:
        for r in range(n):
            jr = rows[r]
            for g in range(lanes):
                Jb[jr, g] = block[g, r]
    else:
        for r in range(n):
            jr = rows[r]
            for g in range(lanes):
                block[g, r] = Jb[jr, g]


# The block sums below may be reordered (SIMD); they hold no finiteness checks.
_SIMD = {"reassoc", "contract", "nsz"}


@njit(cache=True, fastmath=_SIMD)
def _psi_cell(wa, wb, psi, q):
    """ψ of stage q on the cell, psi[q] = wa[q] ⊗ wb[q] (rule order of :func:`kron_rows`)."""
    nb = wb.shape[1]
    for a in range(wa.shape[1]):
        w = wa[q, a]
        for b in range(nb):
            psi[q, a * nb + b] = w * wb[q, b]


@njit(cache=True, fastmath=_SIMD)
def _gather_block(block, psi, q, out):
    """out[i] = Σ_r block[i, r] psi[q, r] for every lane i (four lanes per pass over ψ)."""
    n = psi.shape[1]
    for g in range(0, block.shape[0], 4):
        s0 = s1 = s2 = s3 = 0.0
        for r in range(n):
            w = psi[q, r]
            s0 += block[g, r] * w
            s1 += block[g + 1, r] * w
            s2 += block[g + 2, r] * w
            s3 += block[g + 3, r] * w
        out[g], out[g + 1], out[g + 2], out[g + 3] = s0, s1, s2, s3


@njit(cache=True, fastmath=_SIMD)
def _add_block(block, psi, coef, m0, m1, dv, jsq):
    """block[i, r] += Σ_{m0 ≤ m < m1} coef[m, i] ψ_m,r; jsq[i] += the change of ‖J_i‖²
    (``dv`` is scratch of the block's shape)."""
    n = psi.shape[1]
    for i in range(jsq.shape[0]):
        d = dv[i]
        c = coef[m0, i]
        p = psi[m0]
        for r in range(n):
            d[r] = c * p[r]
        for m in range(m0 + 1, m1):
            c = coef[m, i]
            p = psi[m]
            for r in range(n):
                d[r] += c * p[r]
        row = block[i]
        q = 0.0
        for r in range(n):
            v = d[r]
            o = row[r]
            row[r] = o + v
            q += v * (2.0 * o + v)
        jsq[i] += q


# "contract" lets LLVM fuse multiply-adds (FMA); it leaves the isfinite guards intact.
@njit(cache=True, fastmath={"contract"})
def _advance_range(b0, b1, ci, cf, pp, cp, fzi, fzf, gains, tab_a, tab_w, tab_c,
             x, xh, J, blocks, cells, aux, status, active, road, road_pos, noise, u_ext,
             u_out, rec, n_steps, rec_every, tnorm, tfhat):
    """Integrate elements b0..b1-1 ``n_steps`` steps in place (see module docstring).

    With non-empty ``tnorm``/``tfhat`` it also leaves ‖θ‖ and θᵀψ(η̂) of the final state there.
    """
    plant, ctrl, feedback, kcode = ci[_CI_PLANT], ci[_CI_CTRL], ci[_CI_FEEDBACK], ci[_CI_KAPPA]
    adapt = ci[_CI_ADAPT] == 1
    nsub, nx, nu = ci[_CI_NSUB], ci[_CI_NX], ci[_CI_NU]
    orders = ci[_CI_HEAD:_CI_HEAD + nsub]
    offsets = ci[_CI_HEAD + nsub:_CI_HEAD + 2 * nsub]
    eta_idx = ci[_CI_HEAD + 2 * nsub:]
    dt, mu, k_o, eps0, pexp = cf[_CF_DT], cf[_CF_MU], cf[_CF_KO], cf[_CF_EPS0], cf[_CF_P]
    c1, c2, sigma, bound = cf[_CF_C1], cf[_CF_C2], cf[_CF_SIGMA], cf[_CF_BOUND]
    leak = sigma * c1 / (1.0 + c2 * sigma)      # a
    force = c1 / (1.0 + c2 * sigma)             # b
    inv1 = 1.0 / (1.0 + c2 * sigma)
    ns = tab_w.shape[0]
    p = eta_idx.shape[0]
    mmax = fzi.shape[1] - 3
    plen, nact, split, na = _cell_shape(fzi)  # ψ on a cell = wa (inputs < split) ⊗ wb
    n_road = road.shape[1]

    # Coefficients of the stage values I_q = alpha[q] I_n + sum_l beta[q, l] F_l and of
    # the derivatives k_q = -a I_q + F_q, where F_l = G[l, i] psi_l for subsystem i.
    alpha = np.empty(ns + 1)
    beta = np.zeros((ns + 1, ns))
    ka = np.empty(ns)
    kb = np.zeros((ns, ns))
    for q in range(ns + 1):
        row = tab_w if q == ns else tab_a[q]
        alpha[q] = 1.0
        for m in range(ns):
            beta[q, m] = 0.0
        for l in range(ns if q == ns else q):
            alpha[q] += dt * row[l] * ka[l]
            for m in range(ns):
                beta[q, m] += dt * row[l] * kb[l, m]
        if q < ns:
            ka[q] = -leak * alpha[q]
            for m in range(ns):
                kb[q, m] = -leak * beta[q, m]
            kb[q, q] += 1.0

    kx = np.empty((ns, nx))
    kxh = np.empty((ns, nx))
    Xq = np.empty(nx)
    XHq = np.empty(nx)
    x_new = np.empty(nx)
    xh_new = np.empty(nx)
    u = np.empty(nu)
    w = np.empty(2)
    eta = np.empty(p)
    full = np.empty(nx + nu)
    starts = np.zeros((ns, p), np.int64)
    lens = np.zeros((ns, p), np.int64)
    vals = np.zeros((ns, p, mmax))
    lanes = J.shape[2]  # nsub padded to a multiple of 4
    rows = np.zeros(nact, np.int64)
    wa = np.zeros((ns, na))
    wb = np.zeros((ns, nact // na))
    psi = np.zeros((ns, nact))
    dv = np.zeros((lanes, nact))
    G = np.zeros((ns, lanes))
    pd = np.zeros(ns)
    e1 = np.empty(nsub)
    fhat = np.empty(nsub)
    gather = np.zeros(lanes)
    ftrue = np.empty(nsub)
    coef = np.zeros((ns, lanes))
    n_rec_cols = rec.shape[2]

    for bi in range(b0, b1):
        if not active[bi]:
            continue
        # J at the element's active cell lives in its contiguous block (see Simulator).
        block, cell = blocks[bi], cells[bi]
        for step in range(n_steps):
            if status[bi] != 0:
                break
            t = aux[bi, _AUX_T]
            s = aux[bi, _AUX_S]
            _control(ctrl, t, x[bi] if feedback == 0 else xh[bi], u_ext[bi], cp, u)
            ok = True
            for q in range(ns):
                for i in range(nx):
                    acc_x = x[bi, i]
                    acc_h = xh[bi, i]
                    for l in range(q):
                        acc_x += dt * tab_a[q, l] * kx[l, i]
                        acc_h += dt * tab_a[q, l] * kxh[l, i]
                    Xq[i] = acc_x
                    XHq[i] = acc_h
                r_i = min(road_pos[bi] + int(2.0 * tab_c[q] + 0.5), n_road - 1)
                w[0] = road[bi, r_i, 0]
                w[1] = road[bi, r_i, 1]
                for i in range(nx):
                    full[i] = XHq[i]
                for i in range(nu):
                    full[nx + i] = u[i]
                for j in range(p):
                    eta[j] = full[eta_idx[j]]
                cell_memberships(fzi, fzf, eta, starts[q], lens[q], vals[q])
                if _cell_moved(cell, starts[q]):
                    _switch_cell(J[bi], block, cell, starts[q], fzi, plen, rows, adapt)
                for i in range(nsub):
                    o = offsets[i]
                    e1[i] = XHq[o] - (Xq[o] + noise[step, bi, i])
                kron_weights(lens[q, :split], vals[q, :split], wa[q])
                kron_weights(lens[q, split:], vals[q, split:], wb[q])
                _psi_cell(wa, wb, psi, q)
                _gather_block(block, psi, q, gather)
                psq = 0.0
                if adapt:
                    psq = psi_dot(starts[q], lens[q], vals[q], starts[q], lens[q], vals[q])
                    for l in range(q):
                        pd[l] = 0.0 if beta[q, l] == 0.0 else beta[q, l] * psi_dot(
                            starts[l], lens[l], vals[l], starts[q], lens[q], vals[q])
                    for i in range(nsub):
                        ipsi = alpha[q] * s * gather[i]
                        for l in range(q):
                            ipsi += pd[l] * G[l, i]
                        fhat[i] = (ipsi - c2 * e1[i] * psq) * inv1
                        G[q, i] = -force * e1[i]
                else:
                    for i in range(nsub):
                        fhat[i] = gather[i]
                for i in range(nsub):
                    o, n = offsets[i], orders[i]
                    kap = kappa_scalar(kcode, e1[i], mu, k_o, eps0, pexp)
                    for l in range(n - 1):
                        kxh[q, o + l] = XHq[o + l + 1] - gains[i, l] * kap
                    kxh[q, o + n - 1] = fhat[i] - gains[i, n - 1] * kap
                _plant_rhs(plant, t + tab_c[q] * dt, Xq, u, w, pp[bi], kx[q])
                if q == 0 and rec_every > 0 and step % rec_every == 0:
                    row = step // rec_every
                    _plant_f(plant, Xq, u, pp[bi], ftrue)
                    rec[row, bi, 0] = t
                    c = 1
                    for i in range(nx):
                        rec[row, bi, c] = Xq[i]
                        rec[row, bi, c + nx] = XHq[i]
                        c += 1
                    c += nx
                    for i in range(nu):
                        rec[row, bi, c] = u[i]
                        c += 1
                    th2 = 0.0
                    for i in range(nsub):
                        rec[row, bi, c] = fhat[i]
                        rec[row, bi, c + nsub] = ftrue[i]
                        c += 1
                        if adapt:
                            th2 += (s * s * aux[bi, 2 + i] - 2.0 * c2 * e1[i] * s * gather[i]
                                    + (c2 * e1[i]) ** 2 * psq) * inv1 * inv1
                        else:
                            th2 += aux[bi, 2 + i]
                    c += nsub
                    if c < n_rec_cols:
                        rec[row, bi, c] = np.sqrt(max(th2, 0.0))
            for i in range(nx):
                acc_x = x[bi, i]
                acc_h = xh[bi, i]
                for l in range(ns):
                    acc_x += dt * tab_w[l] * kx[l, i]
                    acc_h += dt * tab_w[l] * kxh[l, i]
                x_new[i] = acc_x
                xh_new[i] = acc_h
                if not np.isfinite(acc_x):
                    status[bi] = 2
                    ok = False
                elif not (np.isfinite(acc_h) and abs(acc_h) <= bound):
                    status[bi] = 1
                    ok = False
            if not ok:
                break
            for i in range(nx):
                x[bi, i] = x_new[i]
                xh[bi, i] = xh_new[i]
            for i in range(nu):
                u_out[bi, i] = u[i]
            aux[bi, _AUX_T] = t + dt
            road_pos[bi] += 2
            if not adapt:
                continue
            s_new = alpha[ns] * s
            for l in range(ns):
                for i in range(nsub):
                    coef[l, i] = beta[ns, l] * G[l, i] / s_new
            same_cell = True  # all stages share the active cell: one merged update
            for l in range(ns):
                same_cell = same_cell and not _cell_moved(cell, starts[l])
            jsq = aux[bi, 2:]
            if same_cell:
                _add_block(block, psi, coef, 0, ns, dv, jsq)
            else:
                for l in range(ns):
                    if _cell_moved(cell, starts[l]):
                        _switch_cell(J[bi], block, cell, starts[l], fzi, plen, rows, True)
                    _add_block(block, psi, coef, l, l + 1, dv, jsq)
            if s_new < 1e-100:  # fold the scale back into J before it underflows
                _move_block(J[bi], block, cell, fzi, plen, rows, True)
                cell[0] = -1
                for i in range(nsub):
                    aux[bi, 2 + i] = 0.0
                for jr in range(J.shape[1]):
                    for i in range(nsub):
                        J[bi, jr, i] *= s_new
                        aux[bi, 2 + i] += J[bi, jr, i] ** 2
                s_new = 1.0
            aux[bi, _AUX_S] = s_new
            for i in range(nsub):
                if not np.isfinite(s_new * s_new * aux[bi, 2 + i]):
                    status[bi] = 1
    if tnorm.shape[0] > 0:
        _theta_stats(b0, b1, ci, cf, fzi, fzf, x, xh, J, blocks, cells, aux, u_out, tnorm,
                     tfhat)

@njit(cache=True, parallel=True)
def _advance_parallel(n_chunks, ci, cf, pp, cp, fzi, fzf, gains, tab_a, tab_w, tab_c,
                      x, xh, J, blocks, cells, aux, status, active, road, road_pos, noise,
                      u_ext, u_out, rec, n_steps, rec_every, tnorm, tfhat):
    """:func:`_advance_range` over ``n_chunks`` slices of the batch in parallel threads."""
    n = x.shape[0]
    for c in prange(n_chunks):
        _advance_range(c * n // n_chunks, (c + 1) * n // n_chunks, ci, cf, pp, cp, fzi, fzf,
                       gains, tab_a, tab_w, tab_c, x, xh, J, blocks, cells, aux, status, active,
                       road, road_pos, noise, u_ext, u_out, rec, n_steps, rec_every, tnorm,
                       tfhat)


def _advance(*args: object) -> None:
    """Run the core over the whole batch: threads for large batches, serial otherwise."""
    n = args[10].shape[0]
    threads = numba.get_num_threads()
    if n >= PARALLEL_MIN_BATCH and threads > 1:
        _advance_parallel(threads, *args)
    else:
        _advance_range(0, n, *args)


@dataclass(frozen=True)
class PlantModel:
    """A plant of the paper's class: its name, its chain orders and its parameters."""

    name: str
    params: np.ndarray
    orders: tuple[int, ...]
    n_inputs: int

    @classmethod
    def half_car(cls, params: half_car.HalfCarParams | None = None) -> PlantModel:
        p = (params or half_car.HalfCarParams()).to_array()
        return cls("half_car", p, half_car.ORDERS, half_car.N_INPUTS)

    @classmethod
    def mass_spring_damper(cls, params: mass_spring_damper.MassSpringDamperParams | None = None
                           ) -> PlantModel:
        p = (params or mass_spring_damper.MassSpringDamperParams()).to_array()
        return cls("mass_spring_damper", p, mass_spring_damper.ORDERS,
                   mass_spring_damper.N_INPUTS)

    @property
    def n_states(self) -> int:
        return sum(self.orders)

    @property
    def output_index(self) -> np.ndarray:
        """The measured states y = [x_i for the first state of each chain]."""
        return chain_starts(self.orders)


@dataclass(frozen=True)
class Controller:
    """A controller run inside the core at every step: hold, square wave or law (46)."""

    code: int = CTRL_HOLD
    params: np.ndarray = field(default_factory=lambda: np.zeros(1))
    feedback: str = "true"

    @classmethod
    def hold(cls) -> Controller:
        return cls()

    @classmethod
    def square_wave(cls, amplitude: float = 1.0, period: float = 2.0) -> Controller:
        if not (np.isfinite(period) and period > 0 and np.isfinite(amplitude)):
            raise ValueError("square wave needs a finite amplitude and a period > 0")
        return cls(CTRL_SQUARE, np.array([amplitude, period], dtype=float))

    @classmethod
    def backstepping(cls, params: half_car.HalfCarParams | None = None,
                     gains: BacksteppingGains | None = None, feedback: str = "true"
                     ) -> Controller:
        if feedback not in ("true", "estimate"):
            raise ValueError(f"feedback must be 'true' or 'estimate', got {feedback!r}")
        g = gains or BacksteppingGains()
        p = np.concatenate([(params or half_car.HalfCarParams()).to_array(), g.to_array()])
        return cls(CTRL_BACKSTEPPING, p, feedback)


@dataclass
class Records:
    """Trajectories sampled by :meth:`Simulator.advance`, each with a batch axis second."""

    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    u: np.ndarray
    f_hat: np.ndarray
    f: np.ndarray
    theta_norm: np.ndarray


class Simulator:
    """A batch of ``n`` plants, each with its own observer, stepped with a fixed ``dt``."""

    def __init__(self, plant: PlantModel, observer: ObserverConfig, n: int = 1,
                 dt: float = 1e-3, method: str = "rk4") -> None:
        if observer.orders != plant.orders:
            raise ValueError(f"observer orders {observer.orders} do not match the plant's "
                             f"{plant.orders}")
        if max(observer.eta_index) >= plant.n_states + plant.n_inputs:
            raise ValueError("eta_index points past [x_hat, u]")
        if method not in METHODS:
            raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
        if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        if int(n) != n or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n}")
        self.plant, self.observer, self.n, self.dt, self.method = plant, observer, int(n), \
            float(dt), method
        self._tab_a, self._tab_w, self._tab_c = _RK[METHODS[method]]
        #: Parameters of each element's plant (n, n_params): may differ from the nominal.
        self.plant_params = np.tile(plant.params, (self.n, 1))
        self._fzi, self._fzf = observer.grid.tables()
        self._gains = observer.gains()
        nx, nsub, r = plant.n_states, observer.n_subsystems, observer.grid.n_rules
        self.x = np.zeros((self.n, nx))
        self.x_hat = np.zeros((self.n, nx))
        lanes = -(-nsub // 4) * 4  # θ lanes padded to 4s (SIMD)
        self._J = np.zeros((self.n, r, lanes))
        # Each element's J at its active cell, kept contiguous between calls of the core
        # (current there, stale in _J until written back); cell -1: none loaded.
        self._blocks = np.zeros((self.n, lanes, observer.grid.n_active))
        self._cells = np.full((self.n, observer.grid.n_inputs), -1, np.int64)
        self.aux = np.zeros((self.n, 2 + nsub))
        self.status = np.zeros(self.n, np.int8)
        self.road = np.zeros((self.n, 1, 2))
        self.road_pos = np.zeros(self.n, np.int64)
        self.u = np.zeros((self.n, plant.n_inputs))
        self._cf = np.array([self.dt, observer.mu, observer.k_o, observer.eps0, observer.p,
                             observer.c1, observer.c2, observer.sigma,
                             observer.divergence_bound])
        self._empty_rec = np.zeros((0, self.n, 0))
        self._ci_cache: dict[tuple[int, str], np.ndarray] = {}
        self._all = np.ones(self.n, bool)
        self._zero_noise: dict[int, np.ndarray] = {}
        self._out_idx = plant.output_index
        #: ‖θ‖ and θᵀψ(η̂) after the last :meth:`advance_unchecked` (what the envs report).
        self.theta_norm = np.zeros(self.n)
        self.f_hat = np.zeros((self.n, observer.n_subsystems))
        self._no_stats, self._no_stats2 = np.zeros(0), np.zeros((0, observer.n_subsystems))

    def _config_ints(self, ctrl: Controller) -> np.ndarray:
        key = (ctrl.code, ctrl.feedback)
        if key not in self._ci_cache:
            obs = self.observer
            self._ci_cache[key] = np.concatenate([
                [PLANTS[self.plant.name], ctrl.code, int(ctrl.feedback == "estimate"),
                 obs.kappa_code, int(bool(obs.adaptation)), obs.n_subsystems,
                 self.plant.n_states, self.plant.n_inputs],
                obs.orders, self.plant.output_index, obs.eta_index,
            ]).astype(np.int64)
        return self._ci_cache[key]

    def road_now(self) -> np.ndarray:
        """Road heights [z_rf, z_rr] under the wheels at the current time, (n, 2)."""
        pos = np.minimum(self.road_pos, self.road.shape[1] - 1)
        return self.road[np.arange(self.n), pos]

    def derivatives(self) -> np.ndarray:
        """Plant ẋ at the current state, input and road, (n, n_states)."""
        out = np.empty_like(self.x)
        _rhs_many(PLANTS[self.plant.name], self.t, self.x, self.u, self.road_now(),
                  self.plant_params, out)
        return out

    def theta_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """(‖θ‖ over all subsystems (n,), θ_iᵀψ(η̂) (n, n_subsystems)) at the current state."""
        norm = np.empty(self.n)
        fhat = np.empty((self.n, self.observer.n_subsystems))
        _theta_stats(0, self.n, self._config_ints(_HOLD), self._cf, self._fzi, self._fzf,
                     self.x, self.x_hat, self._J, self._blocks, self._cells, self.aux, self.u,
                     norm, fhat)
        return norm, fhat

    @property
    def J(self) -> np.ndarray:
        """The scaled PI state, I = s·J (n, n_rules, lanes), lanes ≥ n_subsystems."""
        _flush_blocks(self._J, self._blocks, self._cells, self._fzi, False)
        return self._J

    @property
    def t(self) -> np.ndarray:
        return self.aux[:, _AUX_T]

    @property
    def outputs(self) -> np.ndarray:
        """Noise-free measurements y = C x, shape (n, n_subsystems)."""
        return self.x[:, self._out_idx]

    def theta(self) -> np.ndarray:
        """θ of every subsystem, (n, n_subsystems, n_rules), at the current state."""
        obs = self.observer
        J = np.transpose(self.J[:, :, :obs.n_subsystems], (0, 2, 1))
        if not obs.adaptation:
            return J.copy()
        e1 = (self.x_hat - self.x)[:, self.plant.output_index]
        psi = self.psi()
        I = self.aux[:, _AUX_S, None, None] * J
        return (I - obs.c2 * e1[:, :, None] * psi[:, None, :]) / (1.0 + obs.c2 * obs.sigma)

    def psi(self, u: np.ndarray | None = None) -> np.ndarray:
        """Dense ψ(η̂) (n, n_rules) at the current estimate and input ``u``."""
        u = self.u if u is None else u
        full = np.concatenate([self.x_hat, u], axis=1)
        return self.observer.grid.psi(full[:, list(self.observer.eta_index)])

    def reset(self, x0: np.ndarray, x_hat0: np.ndarray, road: np.ndarray | None = None,
              mask: np.ndarray | None = None, u0: np.ndarray | None = None,
              plant_params: np.ndarray | None = None) -> None:
        """(Re)start the elements selected by ``mask`` (all by default).

        ``road`` (n_sel, T, 2) is tabulated on the dt/2 grid from t = 0.  θ(0) = θ₀,
        with I(0) = (1 + c₂σ)θ₀ + c₂ẽ1(0)ψ(η̂(0)) (MODEL.md §4).
        """
        sel = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        nx, obs = self.plant.n_states, self.observer
        x0 = as_batch(x0, len(sel), nx, "x0")
        x_hat0 = as_batch(x_hat0, len(sel), nx, "x_hat0")
        u0 = np.zeros((len(sel), self.plant.n_inputs)) if u0 is None else \
            as_batch(u0, len(sel), self.plant.n_inputs, "u0")
        if road is not None:
            road = np.asarray(road, dtype=float)
            if road.ndim != 3 or road.shape[0] != len(sel) or road.shape[2] != 2:
                raise ValueError(f"road must have shape ({len(sel)}, T, 2), got {road.shape}")
            if not np.all(np.isfinite(road)):
                raise ValueError("road must be finite")
            if road.shape[1] > self.road.shape[1]:
                grown = np.zeros((self.n, road.shape[1], 2))
                grown[:, : self.road.shape[1]] = self.road
                grown[:, self.road.shape[1]:] = self.road[:, -1:]
                self.road = grown
            self.road[sel, : road.shape[1]] = road
            self.road[sel, road.shape[1]:] = road[:, -1:]
        else:
            self.road[sel] = 0.0
        if plant_params is not None:
            self.plant_params[sel] = as_batch(plant_params, len(sel), self.plant.params.size,
                                               "plant_params")
        self.x[sel], self.x_hat[sel], self.u[sel] = x0, x_hat0, u0
        self.road_pos[sel] = 0
        self.status[sel] = OK
        self.aux[sel, _AUX_T] = 0.0
        self.aux[sel, _AUX_S] = 1.0
        nsub = obs.n_subsystems
        self._cells[sel, 0] = -1
        self._J[sel] = 0.0
        if obs.theta0 is not None:
            self._J[sel, :, :nsub] = (1.0 + obs.c2 * obs.sigma if obs.adaptation else 1.0) \
                * np.asarray(obs.theta0).T
        self.aux[sel, 2:] = 0.0
        e1 = (x_hat0 - x0)[:, self.plant.output_index]
        # ψ's term: only where ẽ1(0) ≠ 0 (often nowhere: x̂(0) = x(0)).
        moved = np.flatnonzero(np.any(e1 != 0.0, axis=1)) if obs.adaptation else sel[:0]
        if moved.size:
            full = np.concatenate([x_hat0, u0], axis=1)[moved][:, list(obs.eta_index)]
            psi = obs.grid.psi(full)
            self._J[sel[moved], :, :nsub] += obs.c2 * psi[:, :, None] * e1[moved, None, :]
            if obs.theta0 is None:  # ‖J_i‖² = (c₂ ẽ1_i)² ‖ψ‖²
                self.aux[sel[moved], 2:] = (obs.c2 * e1[moved]) ** 2 \
                    * np.sum(psi * psi, axis=1)[:, None]
        if obs.theta0 is not None:
            J = self._J[sel, :, :nsub]
            self.aux[sel, 2:] = np.einsum("nri,nri->ni", J, J)

    def advance_unchecked(self, n_steps: int, u: np.ndarray, noise: np.ndarray | None,
                          active: np.ndarray) -> None:
        """:meth:`advance` with the hold controller and no checks (for validated callers);
        also refreshes :attr:`theta_norm` and :attr:`f_hat`."""
        if noise is None:
            noise = self._zero_noise.get(n_steps)
            if noise is None:
                noise = self._zero_noise[n_steps] = np.zeros((n_steps, self.n,
                                                              self.observer.n_subsystems))
        self._run(_HOLD, u, noise, active, n_steps, self._empty_rec, 0, self.theta_norm,
                  self.f_hat)

    def _run(self, ctrl: Controller, u: np.ndarray, noise: np.ndarray, active: np.ndarray,
             n_steps: int, rec: np.ndarray, record_every: int, tnorm: np.ndarray,
             tfhat: np.ndarray) -> None:
        """One call of the compiled core on this simulator's state."""
        _advance(self._config_ints(ctrl), self._cf, self.plant_params, ctrl.params, self._fzi,
                 self._fzf, self._gains, self._tab_a, self._tab_w, self._tab_c, self.x,
                 self.x_hat, self._J, self._blocks, self._cells, self.aux, self.status, active,
                 self.road, self.road_pos, noise, u, self.u, rec, int(n_steps),
                 int(record_every), tnorm, tfhat)

    def advance(self, n_steps: int, u: np.ndarray | None = None,
                controller: Controller | None = None, noise: np.ndarray | None = None,
                record_every: int = 0, active: np.ndarray | None = None) -> Records | None:
        """Integrate ``n_steps`` steps of ``dt``; returns records when ``record_every`` > 0.

        ``u`` (n, m) is held over the steps (for the hold controller); ``noise``
        (n_steps, n, n_subsystems) is added to the measurements.  Elements whose
        status is not OK, or that ``active`` (bool (n,)) excludes, are left as they are.
        """
        ctrl = controller or Controller.hold()
        nsub, nu = self.observer.n_subsystems, self.plant.n_inputs
        if ctrl.code == CTRL_BACKSTEPPING and self.plant.name != "half_car":
            raise ValueError("the backstepping law (46) is defined for the half-car only")
        u_ext = self.u if u is None else as_batch(u, self.n, nu, "u")
        if noise is None:
            noise = np.zeros((max(n_steps, 1), self.n, nsub))
        elif noise.shape != (n_steps, self.n, nsub) or not np.all(np.isfinite(noise)):
            raise ValueError(f"noise must be finite with shape {(n_steps, self.n, nsub)}")
        nx = self.plant.n_states
        if record_every > 0:
            n_rec = -(-n_steps // record_every)
            rec = np.full((n_rec, self.n, 2 + 2 * nx + nu + 2 * nsub), np.nan)
        else:
            rec = self._empty_rec
        self._run(ctrl, u_ext, noise, self._all if active is None else active, n_steps, rec,
                  record_every, self._no_stats, self._no_stats2)
        if record_every <= 0:
            return None
        c = np.cumsum([1, nx, nx, nu, nsub, nsub, 1])
        return Records(t=rec[:, :, 0], x=rec[:, :, c[0]:c[1]], x_hat=rec[:, :, c[1]:c[2]],
                       u=rec[:, :, c[2]:c[3]], f_hat=rec[:, :, c[3]:c[4]],
                       f=rec[:, :, c[4]:c[5]], theta_norm=rec[:, :, c[5]])


_HOLD = Controller.hold()


def sensor_noise(rng: np.random.Generator, n_steps: int, n: int, n_outputs: int, std: float,
                 dt: float, sensor_period: float = 1e-3) -> np.ndarray:
    """Gaussian measurement noise drawn every ``sensor_period`` and held in between."""
    if not (np.isfinite(std) and std >= 0):
        raise ValueError(f"noise_std must be finite and >= 0, got {std}")
    hold = max(1, int(round(sensor_period / dt)))
    n_draw = -(-n_steps // hold)
    draws = rng.normal(0.0, std, size=(n_draw, n, n_outputs)) if std > 0 else \
        np.zeros((n_draw, n, n_outputs))
    return np.repeat(draws, hold, axis=0)[:n_steps]
