"""Fixed-step simulation of plant + adaptive fuzzy observer (+ in-loop controller), batched.

One compiled core, :func:`_advance_range`, integrates a batch (leading axis) of independent
plant/observer pairs; every caller (the paper's reproductions, the single env, the vector
env) goes through :class:`Simulator`.  The core is written once against the plug-in kernels
of :mod:`afo_gym.plugins`: the plant (:class:`~afo_gym.plants.base.PlantSpec`), the in-loop
controller (:class:`~afo_gym.control.ControllerSpec`), the corrective term κ (a row of
:data:`afo_gym.observer.KAPPAS`) and the method (:data:`afo_gym.integrators.METHODS`), and
compiled for the problem's sizes (:mod:`afo_gym.sizes`: states, chains, fuzzy inputs, the
active cell), which makes every small loop's trip count a constant of its code.

Integration.  Every method is an additive Runge–Kutta scheme: an explicit tableau for the
plant, θᵀψ(η̂), the chain shift and the PI law, and a diagonally implicit one for the output
injection −Lκ(ẽ1) (explicit methods use the same tableau twice).  A stage q

1. forms the plant's stage value X_q and the observer's R_q from the earlier stages;
2. solves ẽ1 + h a^I_qq L₁ κ(ẽ1) = R_q,1 − y_q per subsystem (:func:`kappa_solve`; a plain
   evaluation when a^I_qq = 0) and sets x̂_q = R_q − h a^I_qq L κ(ẽ1);
3. evaluates the fuzzy system at η̂_q and the derivatives.

What makes it fast is the structure of the PI law (eq. 40).  Substituting
θ = (I − c₂ẽ1ψ)/(1 + c₂σ) into İ = −σc₁θ − c₁ẽ1ψ gives

    İ = −a I − b ẽ1 ψ(η̂),   a = σc₁/(1 + c₂σ),   b = c₁/(1 + c₂σ),

a uniform linear leak plus a forcing along ψ, which has only 2^p non-zero entries for
triangular partitions.  The core stores I = s·J with a scalar s: a step multiplies s by the
explicit method's stability polynomial R(−a h) and adds the (sparse) stage forcings to J,
while every stage value θᵀψ is assembled from J at the active rules and from ψ_lᵀψ_q products
of the earlier stages (cheap, since ψ is a Kronecker product).  This is the same Runge–Kutta
step as the dense one, in exact arithmetic; tests check the two agree
(:mod:`afo_gym._reference`).

The rules active at η̂ form a cell (2^p of them for triangular partitions).  Each element
keeps J on its current cell in a contiguous lane-major block (subsystem, rule) that persists
between calls and is written back to J only when η̂ moves to another cell (or J is read), so
stage sums and a step's forcings run as SIMD loops over the cell's rules.

Timing conventions: the controller is sampled once per step (zero-order hold over dt); the
exogenous input (road) is tabulated on a grid of dt/2 and read at the stage times (linear
interpolation between grid points for a node off the grid); measurement noise is held over
a step.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numba
import numpy as np
from numba import njit, prange

from afo_gym._checks import (
    as_batch,
    as_floats,
    check_bool,
    check_bool_array,
    check_choice,
    check_int,
    check_number,
)
from afo_gym.control import Controller, control_law
from afo_gym.fuzzy import cell_memberships, kron_rows, kron_weights, psi_dot
from afo_gym.integrators import METHODS
from afo_gym.observer import ObserverConfig, kappa_solve
from afo_gym.plants.base import PlantSpec, plant_f, plant_rhs, plant_spec
from afo_gym.plugins import entry_point
from afo_gym.sizes import LANES, NA, NACT, NFUZZY, NSUB, NX, SPLIT, Sizes, chain_layout, core_sizes

__all__ = ["Status", "Simulator", "Records", "METHODS", "PARALLEL_MIN_BATCH", "sensor_noise"]

#: Batches at least this large are split over numba's threads.
PARALLEL_MIN_BATCH = 32


class Status(IntEnum):
    """What became of each batch element; a non-OK element is frozen at its last good state."""

    OK = 0
    OBSERVER_DIVERGED = 1  # x̂ (or θ) left the divergence bound or became non-finite
    PLANT_DIVERGED = 2     # the plant's state became non-finite
    SOLVE_FAILED = 3       # the implicit corrective-term equation did not converge


# Layout of the integer configuration vector ``ci``: flags, then the measured states (nsub)
# and the fuzzy inputs' indices into [x̂, u] (p).  The chains' orders and the other sizes
# are constants of the compiled code (:mod:`afo_gym.sizes`).
_CI_ADAPT, _CI_FEEDBACK, _CI_KBASE, _CI_KTERM = range(4)
_CI_HEAD = 4
# Layout of the float configuration vector ``cf``.
_CF_DT, _CF_MU, _CF_KO, _CF_EPS0, _CF_P, _CF_C1, _CF_C2, _CF_SIGMA, _CF_BOUND = range(9)
# Columns of ``aux``: time, scale s, then ‖J_i‖² per subsystem.
_AUX_T, _AUX_S = 0, 1

# The block sums below may be reordered (SIMD); they hold no finiteness checks.
_SIMD = {"reassoc", "contract", "nsz"}



@njit(cache=True, inline="always")
def output_index(ci, nsub):
    """The measured state of each subsystem, read from the configuration vector ``ci``."""
    return ci[_CI_HEAD:_CI_HEAD + nsub]


# ---------------------------------------------------------------------------------------------
# Active-cell blocks of J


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


@njit(cache=True, inline="always", _nrt=False)
def _cell_moved(cell, starts, q):
    """Whether the active cell ``starts[q]`` differs from the loaded one ``cell``."""
    for j in range(cell.shape[0]):
        if cell[j] != starts[q, j]:
            return True
    return False


@njit(cache=True, _nrt=False)
def _move_block(Jb, block, cell, fzi, lens, rows, store):
    """Copy J's rows of ``cell`` into the lane-major ``block`` (or back, with ``store``);
    ``rows`` is scratch for their indices."""
    n = kron_rows(fzi, cell, lens, rows)
    for g in range(0, block.shape[0], 4):  # four lanes a pass, unrolled: 2.5-3.5x a lane loop
        if store:
            for r in range(n):
                jr = rows[r]
                Jb[jr, g], Jb[jr, g + 1] = block[g, r], block[g + 1, r]
                Jb[jr, g + 2], Jb[jr, g + 3] = block[g + 2, r], block[g + 3, r]
        else:
            for r in range(n):
                jr = rows[r]
                block[g, r], block[g + 1, r] = Jb[jr, g], Jb[jr, g + 1]
                block[g + 2, r], block[g + 3, r] = Jb[jr, g + 2], Jb[jr, g + 3]


@njit(cache=True, _nrt=False)
def _switch_cell(Jb, block, cell, starts, q, fzi, lens, rows, store):
    """Make ``block`` hold J at the cell ``starts[q]``, writing the loaded cell back first
    when ``store`` (the block, not J, is current for the loaded cell's rules)."""
    if store and cell[0] >= 0:
        _move_block(Jb, block, cell, fzi, lens, rows, True)
    for j in range(cell.shape[0]):
        cell[j] = starts[q, j]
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


@njit(cache=True, fastmath=_SIMD, _nrt=False)
def _psi_cell(sz, wa, wb, psi, q):
    """ψ of stage q on the cell, psi[q] = wa[q] ⊗ wb[q] (rule order of :func:`kron_rows`)."""
    na, nb = core_sizes(sz)[NA], core_sizes(sz)[NACT] // core_sizes(sz)[NA]
    for a in range(na):
        w = wa[q, a]
        for b in range(nb):
            psi[q, a * nb + b] = w * wb[q, b]


@njit(cache=True, fastmath=_SIMD, _nrt=False)
def _gather_block(sz, block, psi, q, out):
    """out[i] = Σ_r block[i, r] psi[q, r] for every lane i (four lanes per pass over ψ)."""
    n, lanes = core_sizes(sz)[NACT], core_sizes(sz)[LANES]
    for g in range(0, lanes, 4):
        s0 = s1 = s2 = s3 = 0.0
        for r in range(n):
            w = psi[q, r]
            s0 += block[g, r] * w
            s1 += block[g + 1, r] * w
            s2 += block[g + 2, r] * w
            s3 += block[g + 3, r] * w
        out[g], out[g + 1], out[g + 2], out[g + 3] = s0, s1, s2, s3


@njit(cache=True, inline="always", _nrt=False)
def _four(v, ca, cb, cc, cd, psi, ma, mb, mc, md, r):
    """v + the four stages' terms c·ψ_m,r, in stage order."""
    v += ca * psi[ma, r]
    v += cb * psi[mb, r]
    v += cc * psi[mc, r]
    return v + cd * psi[md, r]


@njit(cache=True, inline="always", _nrt=False)
def _bump(block, i, r, v):
    """block[i, r] += v; returns the change of block[i, r]²."""
    o = block[i, r]
    block[i, r] = o + v
    return v * (2.0 * o + v)


@njit(cache=True, fastmath=_SIMD, _nrt=False)
def _add_block(sz, block, psi, coef, m0, m1, dv, aux, bi):
    """block[i, r] += Σ_{m0 ≤ m < m1} coef[m, i] ψ_m,r; aux[bi, 2 + i] (‖J_i‖²) += the
    change.  Four stages a pass, summed in registers (a pass short of four adds 0·ψ); with
    more than four, the sum so far waits in ``dv`` (scratch of the block's shape)."""
    n = core_sizes(sz)[NACT]
    for i in range(core_sizes(sz)[NSUB]):
        q = 0.0
        for m in range(m0, m1, 4):
            last = min(m + 4, m1) - 1
            ma, mb, mc, md = m, min(m + 1, last), min(m + 2, last), min(m + 3, last)
            ca = coef[ma, i]
            cb = coef[mb, i] if mb > ma else 0.0
            cc = coef[mc, i] if mc > mb else 0.0
            cd = coef[md, i] if md > mc else 0.0
            if m1 - m0 <= 4:  # one pass: straight into the block
                for r in range(n):
                    q += _bump(block, i, r, _four(0.0, ca, cb, cc, cd, psi, ma, mb, mc, md, r))
            else:
                for r in range(n):
                    dv[i, r] = _four(dv[i, r] if m > m0 else 0.0, ca, cb, cc, cd, psi, ma, mb,
                                     mc, md, r)
        if m1 - m0 > 4:
            for r in range(n):
                q += _bump(block, i, r, dv[i, r])
        aux[bi, 2 + i] += q


# ---------------------------------------------------------------------------------------------
# The step, stage by stage.  Hot loops index whole arrays (a view costs two atomic
# reference-count updates in numba, more than the arithmetic it serves).


@njit(cache=True)
def _pi_table(tab, dt, leak):
    """Stage values of the PI state: I_q = alpha[q] I_n + Σ_l beta[q, l] F_l (row ns: the
    step's result) for the explicit tableau, with F_l the stage forcings (module docstring);
    [alpha | beta] as one (ns + 1, ns + 1) array."""
    ns = tab.shape[2]
    out = np.zeros((ns + 1, ns + 1))
    alpha, beta = out[:, 0], out[:, 1:]
    ka = np.empty(ns)
    kb = np.zeros((ns, ns))
    for q in range(ns + 1):
        alpha[q] = 1.0
        for l in range(ns if q == ns else q):
            a = dt * tab[0, q, l]
            alpha[q] += a * ka[l]
            for m in range(ns):
                beta[q, m] += a * kb[l, m]
        if q < ns:
            ka[q] = -leak * alpha[q]
            for m in range(ns):
                kb[q, m] = -leak * beta[q, m]
            kb[q, q] += 1.0
    return out


def _work_sizes(ns: int, nx: int, nu: int, nw: int, nsub: int, p: int, mmax: int, nact: int,
                na: int, lanes: int, npp: int) -> tuple[tuple[int, ...], int]:
    """Float sizes of the scratch arrays :func:`_carve` cuts (in its order), and the ints."""
    floats = (ns * nx, ns * nx, ns * nx, nx, nx, nx, nu, nw, p, ns * p * mmax, ns * na,
              ns * (nact // na), ns * nact, lanes * nact, ns * lanes, ns, nsub, nsub, lanes,
              nsub, ns * lanes, nx, nx, nu, npp, nsub)
    return floats, 2 * ns * p + nact


@njit(cache=True, _nrt=False)
def _carve(wf, wi, ns, nx, nu, nw, nsub, p, mmax, nact, na, lanes, npp):
    """The scratch arrays of one call of the core, cut from the float and int buffers
    ``wf``, ``wi`` (sizes of :func:`_work_sizes`).  Per stage q: kx, kxe, kxi (the plant's,
    the observer's explicit and implicit derivatives), the fuzzy factors and ψ, the forcing
    G; per step: X, R, XH (stage values), u, w, η̂, ẽ1, θᵀψ, Jᵀψ, f, the PI update's coef
    and dv, DX/XF/UX/pb (the plug-ins' arguments), κ(ẽ1)."""
    o = 0
    kx = wf[o:o + ns * nx].reshape((ns, nx))
    o += ns * nx
    kxe = wf[o:o + ns * nx].reshape((ns, nx))
    o += ns * nx
    kxi = wf[o:o + ns * nx].reshape((ns, nx))
    o += ns * nx
    X, R, XH = wf[o:o + nx], wf[o + nx:o + 2 * nx], wf[o + 2 * nx:o + 3 * nx]
    o += 3 * nx
    u, w, eta = wf[o:o + nu], wf[o + nu:o + nu + nw], wf[o + nu + nw:o + nu + nw + p]
    o += nu + nw + p
    vals = wf[o:o + ns * p * mmax].reshape((ns, p, mmax))
    o += ns * p * mmax
    wa = wf[o:o + ns * na].reshape((ns, na))
    o += ns * na
    nb = nact // na
    wb = wf[o:o + ns * nb].reshape((ns, nb))
    o += ns * nb
    psi = wf[o:o + ns * nact].reshape((ns, nact))
    o += ns * nact
    dv = wf[o:o + lanes * nact].reshape((lanes, nact))
    o += lanes * nact
    G = wf[o:o + ns * lanes].reshape((ns, lanes))
    o += ns * lanes
    pd = wf[o:o + ns]
    o += ns
    e1, fhat = wf[o:o + nsub], wf[o + nsub:o + 2 * nsub]
    o += 2 * nsub
    gather = wf[o:o + lanes]
    o += lanes
    ftrue = wf[o:o + nsub]
    o += nsub
    coef = wf[o:o + ns * lanes].reshape((ns, lanes))
    o += ns * lanes
    DX, XF, UX, pb = wf[o:o + nx], wf[o + nx:o + 2 * nx], wf[o + 2 * nx:o + 2 * nx + nu], \
        wf[o + 2 * nx + nu:o + 2 * nx + nu + npp]
    o += 2 * nx + nu + npp
    kap = wf[o:o + nsub]
    starts = wi[:ns * p].reshape((ns, p))
    lens = wi[ns * p:2 * ns * p].reshape((ns, p))
    rows = wi[2 * ns * p:2 * ns * p + nact]
    return ((kx, kxe, kxi, X, R, XH, u, w, eta, vals, wa, wb, psi, dv, G, pd, e1, fhat, gather,
             ftrue, coef, DX, XF, UX, pb, kap), (starts, lens, rows))


@njit(cache=True, inline="always", _nrt=False)
def _stage_values(q, nx, dt, tab, x, xh, bi, kx, kxe, kxi, X, R):
    """Stage q's plant state X and the observer's R (before its implicit correction)."""
    for i in range(nx):
        acc_x = x[bi, i]
        acc_h = xh[bi, i]
        for l in range(q):
            ae = dt * tab[0, q, l]
            acc_x += ae * kx[l, i]
            acc_h += ae * kxe[l, i] + dt * tab[1, q, l] * kxi[l, i]
        X[i] = acc_x
        R[i] = acc_h


@njit(cache=True, inline="always", _nrt=False)
def _stage_correction(q, sz, ci, cf, gains, tab, X, R, XH, noise, step, bi, e1, kap, kxi):
    """Solve the implicit corrective term of stage q per subsystem (module docstring, 2.);
    returns False if a solve did not converge."""
    base, term = ci[_CI_KBASE], ci[_CI_KTERM]
    mu, k_o, eps0, pexp = cf[_CF_MU], cf[_CF_KO], cf[_CF_EPS0], cf[_CF_P]
    g = cf[_CF_DT] * tab[1, q, q]
    nx, nsub = core_sizes(sz)[NX], core_sizes(sz)[NSUB]
    offsets, sub_of, pos_of, _ = chain_layout(sz)
    ok = True
    for i in range(nsub):
        o = offsets[i]
        e, kap[i], conv = kappa_solve(base, term, R[o] - (X[o] + noise[step, bi, i]),
                                      g * gains[i, 0], mu, k_o, eps0, pexp)
        ok = ok and conv
        e1[i] = e
    for k in range(nx):  # state l of chain i: −L_i,l κ_i
        i = sub_of[k]
        kxi[q, k] = -gains[i, pos_of[k]] * kap[i]
        XH[k] = R[k] + g * kxi[q, k] if g != 0.0 else R[k]
    return ok


@njit(cache=True, inline="always", _nrt=False)
def _stage_exogenous(road, bi, pos, w):
    """The exogenous input at half-step position ``pos`` of the table (clamped at its end)."""
    last = road.shape[1] - 1
    i0 = min(int(pos), last)
    frac = pos - int(pos)
    if frac == 0.0 or i0 == last:
        for j in range(w.shape[0]):
            w[j] = road[bi, i0, j]
    else:
        for j in range(w.shape[0]):
            w[j] = road[bi, i0, j] + frac * (road[bi, i0 + 1, j] - road[bi, i0, j])


@njit(cache=True, inline="always", _nrt=False)
def _stage_fuzzy(sz, q, s, adapt, c2, inv1, force, alpha, beta, fzi, fzf, eta, Jb, block,
                 cell, plen, rows, starts, lens, vals, wa, wb, psi, gather, pd, G, e1, fhat):
    """θᵀψ(η̂_q) of every subsystem from the PI state (eq. 5, 12, 40): memberships, the
    active cell (loaded into ``block``), ψ on it, Jᵀψ and the earlier stages' forcings;
    sets the stage's forcing G[q] and returns ψᵀψ."""
    nsub, p, split = core_sizes(sz)[NSUB], core_sizes(sz)[NFUZZY], core_sizes(sz)[SPLIT]
    cell_memberships(fzi, fzf, eta, q, starts, lens, vals, p)
    if _cell_moved(cell, starts, q):
        _switch_cell(Jb, block, cell, starts, q, fzi, plen, rows, adapt)
    kron_weights(lens, vals, q, 0, split, wa)
    kron_weights(lens, vals, q, split, p, wb)
    _psi_cell(sz, wa, wb, psi, q)
    _gather_block(sz, block, psi, q, gather)
    if not adapt:
        for i in range(nsub):
            fhat[i] = gather[i]
        return 0.0
    psq = psi_dot(starts, lens, vals, q, q, p)
    for l in range(q):
        pd[l] = 0.0 if beta[q, l] == 0.0 else beta[q, l] * psi_dot(starts, lens, vals, l, q, p)
    for i in range(nsub):
        ipsi = alpha[q] * s * gather[i]
        for l in range(q):
            ipsi += pd[l] * G[l, i]
        fhat[i] = (ipsi - c2 * e1[i] * psq) * inv1
        G[q, i] = -force * e1[i]
    return psq


@njit(cache=True, fastmath={"contract"}, _nrt=False)
def _advance_range(b0, b1, plant_tag, ctrl_tag, model, state, inputs, outputs, n_steps,
                   rec_every):
    """Integrate elements b0..b1-1 ``n_steps`` steps in place (module docstring).

    ``model`` = (ci, cf, pp, cp, fzi, fzf, gains, tab, pi, plen, sz): configuration, plant
    and controller parameters, fuzzy tables, gain vectors L_i, the method's tableau, the PI
    law's stage coefficients [alpha | beta], the cell's per-input counts and the sizes
    (:mod:`afo_gym.sizes`: compile-time constants, so every small loop's trip count is).
    ``state`` = (x, xh, u, aux, status, road_pos, J, blocks, cells, road, wf, wi): the state,
    then float and int scratch buffers.  ``inputs`` = (u_ext, noise, active).  ``outputs`` =
    (rec, tnorm, tfhat): records every ``rec_every`` steps (if > 0), and ‖θ‖ and θᵀψ(η̂) of
    the final state (if non-empty).  Allocates nothing and runs without numba's reference
    counting (``_nrt=False``): every array it touches is the caller's.
    """
    ci, cf, pp, cp, fzi, fzf, gains, tab, pi, plen, sz = model
    x, xh, u_out, aux, status, road_pos, J, blocks, cells, road, wf, wi = state
    u_ext, noise, active = inputs
    rec, tnorm, tfhat = outputs
    adapt = ci[_CI_ADAPT] == 1
    feedback = ci[_CI_FEEDBACK]
    # ψ on a cell = wa (inputs < split, na values) ⊗ wb; all constants of the compiled code
    nx, nu, nw, nsub, p, nact, split, na, lanes = core_sizes(sz)
    ns = tab.shape[2]
    sub_of, last = chain_layout(sz)[1], chain_layout(sz)[3]
    eta_idx = ci[_CI_HEAD + nsub:]
    dt, c1, c2, sigma, bound = cf[_CF_DT], cf[_CF_C1], cf[_CF_C2], cf[_CF_SIGMA], cf[_CF_BOUND]
    inv1 = 1.0 / (1.0 + c2 * sigma)
    force = c1 * inv1          # b of the module docstring
    alpha, beta = pi[:, 0], pi[:, 1:]
    fw, iw = _carve(wf, wi, ns, nx, nu, nw, nsub, p, fzi.shape[1] - 3, nact, na, lanes,
                    pp.shape[1])
    (kx, kxe, kxi, X, R, XH, u, w, eta, vals, wa, wb, psi, dv, G, pd, e1, fhat, gather,
     ftrue, coef, DX, XF, UX, pb, kap) = fw
    starts, lens, rows = iw

    for bi in range(b0, b1):
        if not active[bi]:
            continue
        block, cell, Jb = blocks[bi], cells[bi], J[bi]
        for j in range(pb.shape[0]):
            pb[j] = pp[bi, j]
        for step in range(n_steps):
            if status[bi] != Status.OK:
                break
            t = aux[bi, _AUX_T]
            s = aux[bi, _AUX_S]
            for i in range(nx):
                XF[i] = x[bi, i] if feedback == 0 else xh[bi, i]
            for i in range(nu):
                UX[i] = u_ext[bi, i]
            control_law(ctrl_tag, t, XF, UX, cp, u)
            ok = True
            for q in range(ns):
                _stage_values(q, nx, dt, tab, x, xh, bi, kx, kxe, kxi, X, R)
                if not _stage_correction(q, sz, ci, cf, gains, tab, X, R, XH, noise, step, bi,
                                         e1, kap, kxi):
                    status[bi] = Status.SOLVE_FAILED
                    ok = False
                    break
                node = 0.0
                for l in range(ns):
                    node += tab[0, q, l]
                _stage_exogenous(road, bi, road_pos[bi] + 2.0 * node, w)
                for j in range(p):
                    k = eta_idx[j]
                    eta[j] = XH[k] if k < nx else u[k - nx]
                psq = _stage_fuzzy(sz, q, s, adapt, c2, inv1, force, alpha, beta, fzi, fzf,
                                   eta, Jb, block, cell, plen, rows, starts, lens, vals, wa, wb,
                                   psi, gather, pd, G, e1, fhat)
                for k in range(nx):  # explicit derivatives: the chain shift plus θᵀψ (eq. 10)
                    kxe[q, k] = fhat[sub_of[k]] if last[k] else XH[k + 1]
                plant_rhs(plant_tag, t + node * dt, X, u, w, pb, DX)
                for i in range(nx):
                    kx[q, i] = DX[i]
                if q == 0 and rec_every > 0 and step % rec_every == 0:
                    plant_f(plant_tag, X, u, pb, ftrue)
                    th2 = 0.0
                    for i in range(nsub):
                        if adapt:
                            th2 += (s * s * aux[bi, 2 + i] - 2.0 * c2 * e1[i] * s * gather[i]
                                    + (c2 * e1[i]) ** 2 * psq) * inv1 * inv1
                        else:
                            th2 += aux[bi, 2 + i]
                    _record(rec, step // rec_every, bi, t, X, XH, u, fhat, ftrue, th2)
            if not ok:
                break
            if not _commit(bi, ns, nx, dt, tab, x, xh, kx, kxe, kxi, bound, status, X, R):
                break
            for i in range(nu):
                u_out[bi, i] = u[i]
            aux[bi, _AUX_T] = t + dt
            road_pos[bi] += 2
            if adapt:
                _adapt(sz, bi, s, alpha, beta, G, psi, starts, Jb, block, cell, fzi, plen, rows,
                       coef, dv, aux, status)
    if tnorm.shape[0] > 0:
        for bi in range(b0, b1):
            _theta_element(bi, model, state, eta, starts, lens, vals, rows, wa, wb, psi,
                           gather, tnorm, tfhat)


@njit(cache=True, _nrt=False)
def _record(rec, row, bi, t, X, XH, u, fhat, ftrue, th2):
    """One record: t, x, x̂, u, θᵀψ, f, ‖θ‖ (the last if the row has room)."""
    nx, nu, nsub = X.shape[0], u.shape[0], fhat.shape[0]
    rec[row, bi, 0] = t
    for i in range(nx):
        rec[row, bi, 1 + i] = X[i]
        rec[row, bi, 1 + nx + i] = XH[i]
    c = 1 + 2 * nx
    for i in range(nu):
        rec[row, bi, c + i] = u[i]
    c += nu
    for i in range(nsub):
        rec[row, bi, c + i] = fhat[i]
        rec[row, bi, c + nsub + i] = ftrue[i]
    c += 2 * nsub
    if c < rec.shape[2]:
        rec[row, bi, c] = np.sqrt(max(th2, 0.0))


@njit(cache=True, inline="always", _nrt=False)
def _commit(bi, ns, nx, dt, tab, x, xh, kx, kxe, kxi, bound, status, xn, xhn):
    """x, x̂ at the end of the step from the stage derivatives (``xn``, ``xhn``: scratch);
    False (and the status set, the state left as it was) if the plant or the observer left
    the finite/bounded range."""
    for i in range(nx):
        acc_x = x[bi, i]
        acc_h = xh[bi, i]
        for l in range(ns):
            be = dt * tab[0, ns, l]
            acc_x += be * kx[l, i]
            acc_h += be * kxe[l, i] + dt * tab[1, ns, l] * kxi[l, i]
        if not np.isfinite(acc_x):
            status[bi] = Status.PLANT_DIVERGED
            return False
        if not (np.isfinite(acc_h) and abs(acc_h) <= bound):
            status[bi] = Status.OBSERVER_DIVERGED
            return False
        xn[i] = acc_x
        xhn[i] = acc_h
    for i in range(nx):
        x[bi, i] = xn[i]
        xh[bi, i] = xhn[i]
    return True


@njit(cache=True, inline="always", _nrt=False)
def _adapt(sz, bi, s, alpha, beta, G, psi, starts, Jb, block, cell, fzi, plen, rows, coef, dv,
           aux, status):
    """The PI law's step: s ← R(−a h) s and J += the stage forcings / s (module docstring)."""
    ns, nsub = alpha.shape[0] - 1, core_sizes(sz)[NSUB]
    s_new = alpha[ns] * s
    for l in range(ns):
        for i in range(nsub):
            coef[l, i] = beta[ns, l] * G[l, i] / s_new
    same_cell = True  # all stages share the active cell: one merged update
    for l in range(ns):
        same_cell = same_cell and not _cell_moved(cell, starts, l)
    if same_cell:
        _add_block(sz, block, psi, coef, 0, ns, dv, aux, bi)
    else:
        for l in range(ns):
            if _cell_moved(cell, starts, l):
                _switch_cell(Jb, block, cell, starts, l, fzi, plen, rows, True)
            _add_block(sz, block, psi, coef, l, l + 1, dv, aux, bi)
    if s_new < 1e-100:  # fold the scale back into J before it underflows
        _move_block(Jb, block, cell, fzi, plen, rows, True)
        cell[0] = -1
        for i in range(nsub):
            aux[bi, 2 + i] = 0.0
        for jr in range(Jb.shape[0]):
            for i in range(nsub):
                Jb[jr, i] *= s_new
                aux[bi, 2 + i] += Jb[jr, i] ** 2
        s_new = 1.0
    aux[bi, _AUX_S] = s_new
    for i in range(nsub):
        if not np.isfinite(s_new * s_new * aux[bi, 2 + i]):
            status[bi] = Status.OBSERVER_DIVERGED


@njit(cache=True, _nrt=False)
def _theta_element(bi, model, state, eta, starts, lens, vals, rows, wa, wb, psi, g, norm,
                   fhat):
    """‖θ‖ (all subsystems) and θ_iᵀψ(η̂) at the current state of element ``bi`` (row 0 of
    the fuzzy scratch arrays is used)."""
    ci, cf, fzi, fzf, plen, sz = model[0], model[1], model[4], model[5], model[9], model[10]
    x, xh, u, aux, J, blocks, cells = state[0], state[1], state[2], state[3], state[6], \
        state[7], state[8]
    adapt = ci[_CI_ADAPT] == 1
    nx, nsub = core_sizes(sz)[NX], core_sizes(sz)[NSUB]
    p, split = core_sizes(sz)[NFUZZY], core_sizes(sz)[SPLIT]
    offsets = chain_layout(sz)[0]
    eta_idx = ci[_CI_HEAD + nsub:]
    c2, sigma = cf[_CF_C2], cf[_CF_SIGMA]
    inv1 = 1.0 / (1.0 + c2 * sigma)
    for j in range(p):
        k = eta_idx[j]
        eta[j] = xh[bi, k] if k < nx else u[bi, k - nx]
    cell_memberships(fzi, fzf, eta, 0, starts, lens, vals, p)
    if _cell_moved(cells[bi], starts, 0):
        _switch_cell(J[bi], blocks[bi], cells[bi], starts, 0, fzi, plen, rows, adapt)
    kron_weights(lens, vals, 0, 0, split, wa)
    kron_weights(lens, vals, 0, split, p, wb)
    _psi_cell(sz, wa, wb, psi, 0)
    _gather_block(sz, blocks[bi], psi, 0, g)
    psq = psi_dot(starts, lens, vals, 0, 0, p)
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


@njit(cache=True, _nrt=False)
def _theta_stats(b0, b1, model, state, norm, fhat):
    """‖θ‖ and θ_iᵀψ(η̂) at the current state of elements b0..b1-1 (scratch: the state's)."""
    fzi, pp, sz = model[4], model[2], model[10]
    wf, wi = state[10], state[11]
    nx, nu, nw, nsub, p, nact, _, na, lanes = core_sizes(sz)
    fw, iw = _carve(wf, wi, model[7].shape[2], nx, nu, nw, nsub, p, fzi.shape[1] - 3, nact, na,
                    lanes, pp.shape[1])
    for bi in range(b0, b1):
        _theta_element(bi, model, state, fw[8], iw[0], iw[1], fw[9], iw[2], fw[10], fw[11],
                       fw[12], fw[18], norm, fhat)


@njit(cache=True, parallel=True, _nrt=False)
def _advance_parallel(n_chunks, plant_tag, ctrl_tag, model, state, inputs, outputs, n_steps,
                      rec_every, work):
    """:func:`_advance_range` over ``n_chunks`` slices of the batch in parallel threads, each
    with its own scratch row of ``work`` = (wf, wi) (2-D)."""
    n = state[0].shape[0]
    for c in prange(n_chunks):
        _advance_range(c * n // n_chunks, (c + 1) * n // n_chunks, plant_tag, ctrl_tag, model,
                       state[:10] + (work[0][c], work[1][c]), inputs, outputs, n_steps,
                       rec_every)


@njit(cache=True)
def _rhs_many(plant_tag, t, x, u, w, pp, out):
    for bi in range(x.shape[0]):
        plant_rhs(plant_tag, t[bi], x[bi], u[bi], w[bi], pp[bi], out[bi])


# ---------------------------------------------------------------------------------------------
# Python side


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
    """A batch of ``n`` plants, each with its own observer, stepped with a fixed ``dt``.

    ``plant`` is a registered :class:`~afo_gym.plants.base.PlantSpec` (or its name);
    ``params`` its parameter dataclass (nominal by default; :meth:`reset` may give each
    element its own); ``method`` one of :data:`METHODS`.
    """

    def __init__(self, plant: PlantSpec | str, observer: ObserverConfig, n: int = 1,
                 dt: float = 1e-3, method: str = "rk4", params: Any = None) -> None:
        plant = plant_spec(plant)
        if not isinstance(observer, ObserverConfig):
            raise ValueError(f"observer must be an ObserverConfig, got {observer!r}")
        if observer.orders != plant.orders:
            raise ValueError(f"observer orders {observer.orders} do not match the plant's "
                             f"{plant.orders}")
        if max(observer.eta_index) >= plant.n_states + plant.n_inputs:
            raise ValueError("eta_index points past [x_hat, u]")
        check_choice("method", method, tuple(METHODS))
        self.plant, self.observer, self.n, self.dt, self.method = plant, observer, \
            check_int("n", n, 1), check_number("dt", dt, 0.0), method
        self._tab = METHODS[method].tableau()
        #: Parameters of each element's plant (n, n_params): may differ from the nominal.
        self.plant_params = np.tile(plant.params_array(params), (self.n, 1))
        self._fzi, self._fzf = observer.grid.tables()
        self._gains = observer.gains()
        nx, nsub, r = plant.n_states, observer.n_subsystems, observer.grid.n_rules
        plen, n_active, split, na = _cell_shape(self._fzi)
        self._plen = plen
        #: The core's sizes, compile-time constants of its code (:mod:`afo_gym.sizes`).
        self.sizes = Sizes(observer.orders, n_inputs=plant.n_inputs,
                           n_exogenous=plant.n_exogenous, n_fuzzy=observer.grid.n_inputs,
                           n_active=n_active, split=split, n_a=na)
        lanes = self.sizes.lanes
        self.x = np.zeros((self.n, nx))
        self.x_hat = np.zeros((self.n, nx))
        self._J = np.zeros((self.n, r, lanes))
        # Each element's J at its active cell, kept contiguous between calls of the core
        # (current there, stale in _J until written back); cell -1: none loaded.
        self._blocks = np.zeros((self.n, lanes, observer.grid.n_active))
        self._cells = np.full((self.n, observer.grid.n_inputs), -1, np.int64)
        self.aux = np.zeros((self.n, 2 + nsub))
        self.status = np.zeros(self.n, np.int8)
        self.road = np.zeros((self.n, 1, plant.n_exogenous))
        self.road_pos = np.zeros(self.n, np.int64)
        self.u = np.zeros((self.n, plant.n_inputs))
        v = observer.variant
        self._cf = np.array([self.dt, observer.mu, observer.k_o, observer.eps0,
                             v.exponent_for(observer.p), observer.c1, observer.c2,
                             observer.sigma, observer.divergence_bound])
        self._ci = {fb: np.concatenate([
            [int(bool(observer.adaptation)), fb, v.base, v.term_code],
            plant.output_index, observer.eta_index]).astype(np.int64)
            for fb in (0, 1)}
        leak = observer.sigma * observer.c1 / (1.0 + observer.c2 * observer.sigma)
        self._pi = _pi_table(self._tab, self.dt, leak)
        # Scratch of the core, one row per thread (the core allocates nothing).
        floats, ints = _work_sizes(self._tab.shape[2], nx, plant.n_inputs, plant.n_exogenous,
                                   nsub, observer.grid.n_inputs, self._fzi.shape[1] - 3,
                                   n_active, na, lanes, self.plant_params.shape[1])
        rows = max(1, numba.config.NUMBA_NUM_THREADS)
        self._work = (np.zeros((rows, sum(floats))), np.zeros((rows, ints), np.int64))
        self._work_first = (self._work[0][0], self._work[1][0])  # one view each: state_args
        self._kernels: dict[Any, Any] = {}
        self._all = np.ones(self.n, bool)
        self._no_rec = np.zeros((0, self.n, 0))
        self._no_stats = (np.zeros(0), np.zeros((0, nsub)))
        #: ‖θ‖ and θᵀψ(η̂) after the last :meth:`advance` with ``stats=True``.
        self.theta_norm = np.zeros(self.n)
        self.f_hat = np.zeros((self.n, nsub))

    # The compiled core's grouped arguments (see _advance_range).

    def model_args(self, controller: Controller | None = None) -> tuple:
        """(ci, cf, pp, cp, fzi, fzf, gains, tab, pi, plen, sizes) for ``controller`` (hold
        by default)."""
        ctrl = controller or _HOLD
        return (self._ci[int(ctrl.feedback == "estimate")], self._cf, self.plant_params,
                ctrl.params, self._fzi, self._fzf, self._gains, self._tab, self._pi,
                self._plen, self.sizes)

    def state_args(self) -> tuple:
        """(x, xh, u, aux, status, road_pos, J, blocks, cells, road, wf, wi), updated in
        place (wf, wi: the first scratch row)."""
        return (self.x, self.x_hat, self.u, self.aux, self.status, self.road_pos, self._J,
                self._blocks, self._cells, self.road, *self._work_first)

    def replaced_since(self, bound: tuple) -> bool:
        """Whether an array of :meth:`model_args` + :meth:`state_args` is no longer the one
        in ``bound`` (that tuple, taken when a caller bundled them: :mod:`afo_gym.bundle`);
        a reset replaces one only to grow it (the road table)."""
        return any(a is not b for a, b in zip(self.model_args() + self.state_args(), bound,
                                              strict=True))

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (and deep-copied) without its compiled entry points: found again on use."""
        return {**self.__dict__, "_kernels": {}}

    def kernel(self, key: Any, dispatcher: Any, *args: Any) -> Any:
        """The compiled entry point of ``dispatcher`` for the types of ``args``, resolved once
        per simulator and ``key`` (:func:`afo_gym.plugins.entry_point`): the caller keeps
        the argument types of one key fixed (the arrays are this simulator's own, or made
        C-contiguous float64 by the checks)."""
        kernel = self._kernels.get(key)
        if kernel is None:
            kernel = self._kernels[key] = entry_point(dispatcher, *args)
        return kernel

    @property
    def parallel(self) -> bool:
        """Whether the core splits this batch over numba's threads."""
        return self.n >= PARALLEL_MIN_BATCH and numba.get_num_threads() > 1

    def _run(self, ctrl: Controller, u: np.ndarray, noise: np.ndarray, active: np.ndarray,
             n_steps: int, rec: np.ndarray, record_every: int, stats: tuple) -> None:
        """One call of the compiled core on this simulator's state."""
        args = (self.plant.tag, ctrl.spec.tag, self.model_args(ctrl), self.state_args(),
                (u, noise, active), (rec,) + stats, int(n_steps), int(record_every))
        if self.parallel:
            threads = numba.get_num_threads()
            self.kernel(("advance", ctrl.spec, threads), _advance_parallel, threads, *args,
                        self._work)(threads, *args, self._work)
        else:
            self.kernel(("advance", ctrl.spec), _advance_range, 0, self.n, *args)(0, self.n,
                                                                                  *args)

    def road_now(self) -> np.ndarray:
        """The exogenous input under each element at the current time, (n, n_exogenous)."""
        pos = np.minimum(self.road_pos, self.road.shape[1] - 1)
        return self.road[np.arange(self.n), pos]

    def derivatives(self) -> np.ndarray:
        """Plant ẋ at the current state, input and exogenous input, (n, n_states)."""
        out = np.empty_like(self.x)
        _rhs_many(self.plant.tag, self.t, self.x, self.u, self.road_now(), self.plant_params,
                  out)
        return out

    def theta_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """(‖θ‖ over all subsystems (n,), θ_iᵀψ(η̂) (n, n_subsystems)) at the current state."""
        norm = np.empty(self.n)
        fhat = np.empty((self.n, self.observer.n_subsystems))
        _theta_stats(0, self.n, self.model_args(), self.state_args(), norm, fhat)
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
        return self.x[:, self.plant.output_index]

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
        """(Re)start the elements selected by ``mask`` (bool (n,); all by default).

        ``road`` (n_sel, T, n_exogenous) is tabulated on the dt/2 grid from t = 0.
        ``plant_params`` ((n_params,) or (n_sel, n_params)) must pass the plant's checks
        (:meth:`~afo_gym.plants.base.PlantSpec.params_batch`).  Every argument is checked
        before anything changes.
        θ(0) = θ₀, with I(0) = (1 + c₂σ)θ₀ + c₂ẽ1(0)ψ(η̂(0)) (docs/model.md §4).
        """
        sel = np.arange(self.n) if mask is None else \
            np.flatnonzero(check_bool_array("mask", mask, self.n))
        nx, nw, obs = self.plant.n_states, self.plant.n_exogenous, self.observer
        x0 = as_batch(x0, len(sel), nx, "x0")
        x_hat0 = as_batch(x_hat0, len(sel), nx, "x_hat0")
        u0 = np.zeros((len(sel), self.plant.n_inputs)) if u0 is None else \
            as_batch(u0, len(sel), self.plant.n_inputs, "u0")
        if plant_params is not None:
            plant_params = self.plant.params_batch(plant_params, len(sel))
        if road is not None:
            road = as_floats("road", road)
            if road.ndim != 3 or road.shape[0] != len(sel) or road.shape[2] != nw:
                raise ValueError(f"road must have shape ({len(sel)}, T, {nw}), got "
                                 f"{road.shape}")
            if not np.all(np.isfinite(road)):
                raise ValueError("road must be finite")
            if road.shape[1] > self.road.shape[1]:
                grown = np.zeros((self.n, road.shape[1], nw))
                grown[:, : self.road.shape[1]] = self.road
                grown[:, self.road.shape[1]:] = self.road[:, -1:]
                self.road = grown
            self.road[sel, : road.shape[1]] = road
            self.road[sel, road.shape[1]:] = road[:, -1:]
        else:
            self.road[sel] = 0.0
        if plant_params is not None:
            self.plant_params[sel] = plant_params
        self.x[sel], self.x_hat[sel], self.u[sel] = x0, x_hat0, u0
        self.road_pos[sel] = 0
        self.status[sel] = Status.OK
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

    def advance(self, n_steps: int, u: np.ndarray | None = None,
                controller: Controller | None = None, noise: np.ndarray | None = None,
                record_every: int = 0, active: np.ndarray | None = None,
                stats: bool = False) -> Records | None:
        """Integrate ``n_steps`` steps of ``dt``; returns records when ``record_every`` > 0.

        ``u`` (n, m) is held over the steps (for the hold controller); ``noise``
        (n_steps, n, n_subsystems) is added to the measurements.  Elements whose status is
        not OK, or that ``active`` (bool (n,)) excludes, are left as they are.  ``stats``
        refreshes :attr:`theta_norm` and :attr:`f_hat` at the end.  ``record_every``: an
        integer >= 0 (0: no records).
        """
        ctrl = _HOLD if controller is None else controller
        if not isinstance(ctrl, Controller):
            raise ValueError(f"controller must be a Controller, got {ctrl!r}")
        ctrl.spec.check_plant(self.plant.n_states, self.plant.n_inputs)
        nsub, nu = self.observer.n_subsystems, self.plant.n_inputs
        n_steps = check_int("n_steps", n_steps, 0)
        record_every = check_int("record_every", record_every, 0)
        stats = check_bool("stats", stats)
        u_ext = self.u.copy() if u is None else as_batch(u, self.n, nu, "u")
        if noise is None:
            noise = np.zeros((max(n_steps, 1), self.n, nsub))
        else:
            noise = as_floats("noise", noise)
            if noise.shape != (n_steps, self.n, nsub) or not np.all(np.isfinite(noise)):
                raise ValueError(f"noise must be finite with shape {(n_steps, self.n, nsub)}")
            noise = np.ascontiguousarray(noise)
        active = self._all if active is None else check_bool_array("active", active, self.n)
        nx = self.plant.n_states
        if record_every > 0:
            n_rec = -(-n_steps // record_every)
            rec = np.full((n_rec, self.n, 2 + 2 * nx + nu + 2 * nsub), np.nan)
        else:
            rec = self._no_rec
        self._run(ctrl, u_ext, noise, active, n_steps, rec, record_every,
                  (self.theta_norm, self.f_hat) if stats else self._no_stats)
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
    std = check_number("noise_std", std, 0.0, strict=False)
    hold = max(1, int(round(sensor_period / dt)))
    n_draw = -(-n_steps // hold)
    draws = rng.normal(0.0, std, size=(n_draw, n, n_outputs)) if std > 0 else \
        np.zeros((n_draw, n, n_outputs))
    return np.repeat(draws, hold, axis=0)[:n_steps]

