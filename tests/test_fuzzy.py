"""Fuzzy basis functions ψ (eq. 5–6): dense, batched and the compiled sparse path."""

import itertools

import numpy as np
import pytest

from afo_gym.fuzzy import (
    FuzzyGrid,
    Gaussian,
    Sigmoid,
    SmoothPartition,
    TriangularPartition,
    cell_memberships,
    kron_rows,
    kron_weights,
    psi_dot,
)
from afo_gym.paper import EXAMPLE2_RANGES
from afo_gym.plants.half_car import observer_grid as example2_grid
from afo_gym.plants.mass_spring_damper import observer_grid as example1_grid

GRIDS = {"ex1_smooth": example1_grid, "ex2_triangular": example2_grid}


def _samples(grid: FuzzyGrid, rng: np.random.Generator, n: int = 200) -> np.ndarray:
    """Random inputs inside and around the universes, plus extreme values and grid points."""
    lo = np.array([p.universe[0] for p in grid.partitions])
    hi = np.array([p.universe[1] for p in grid.partitions])
    inside = rng.uniform(lo - 0.5 * (hi - lo), hi + 0.5 * (hi - lo), (n, grid.n_inputs))
    extreme = rng.choice([-1e6, 1e6, -1e3, 0.0, 1e3], (20, grid.n_inputs))
    on_nodes = np.stack([rng.choice(np.asarray(getattr(p, "centers", p.universe)), 20)
                         for p in grid.partitions], axis=1)
    return np.concatenate([inside, extreme, on_nodes])


def _membership(part, e: float) -> np.ndarray:
    """Raw membership degrees of one input, restated from the definitions."""
    if isinstance(part, TriangularPartition):
        c = part.centers
        e = min(max(e, c[0]), c[-1])
        out = []
        for i, ci in enumerate(c):
            if i == 0:
                v = 1.0 if e <= ci else (c[1] - e) / (c[1] - ci)
            elif i == len(c) - 1:
                v = 1.0 if e >= ci else (e - c[i - 1]) / (ci - c[i - 1])
            elif e <= ci:
                v = (e - c[i - 1]) / (ci - c[i - 1])
            else:
                v = (c[i + 1] - e) / (c[i + 1] - ci)
            out.append(max(v, 0.0))
        return np.array(out)
    e = min(max(e, part.universe[0]), part.universe[1])
    return np.array([np.exp(-((e - m.center) ** 2) / m.width) if isinstance(m, Gaussian)
                     else 1.0 / (1.0 + np.exp(-m.slope * (e - m.center))) for m in part.mfs])


def _psi_bruteforce(grid: FuzzyGrid, eta: np.ndarray) -> np.ndarray:
    """Eq. (6) literally: product over inputs per rule, divided by the sum over all rules."""
    mus = [_membership(p, e) for p, e in zip(grid.partitions, eta, strict=True)]
    num = np.array([np.prod([mus[j][i] for j, i in enumerate(rule)])
                    for rule in itertools.product(*(range(len(m)) for m in mus))])
    return num / num.sum()


def _sparse(grid: FuzzyGrid, eta: np.ndarray) -> tuple[np.ndarray, tuple]:
    """Dense ψ assembled from the compiled active-rule list, and the per-input factors."""
    fzi, fzf = grid.tables()
    p, mmax = grid.n_inputs, fzi.shape[1] - 3
    starts, lens = np.zeros((1, p), np.int64), np.zeros((1, p), np.int64)
    vals = np.zeros((1, p, mmax))
    idx, w = np.zeros(grid.n_active, np.int64), np.zeros((1, grid.n_active))
    cell_memberships(fzi, fzf, eta, 0, starts, lens, vals, p)
    n = kron_rows(fzi, starts[0], lens[0], idx)
    assert kron_weights(lens, vals, 0, 0, p, w) == n == grid.n_active
    w = w[0]
    assert len(set(idx[:n])) == n
    dense = np.zeros(grid.n_rules)
    dense[idx[:n]] = w[:n]
    return dense, (starts, lens, vals)


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_psi_is_partition_of_unity(name):
    grid = GRIDS[name]()
    psi = grid.psi(_samples(grid, np.random.default_rng(0)))
    assert psi.shape[1] == grid.n_rules
    assert np.all(np.isfinite(psi))
    assert np.all(psi >= 0)
    np.testing.assert_allclose(psi.sum(axis=1), 1.0, rtol=1e-12)


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_psi_batched_equals_loop(name):
    grid = GRIDS[name]()
    eta = _samples(grid, np.random.default_rng(1), 30)
    batched = grid.psi(eta)
    looped = np.stack([grid.psi(e[None])[0] for e in eta])
    np.testing.assert_array_equal(batched, looped)


@pytest.mark.parametrize("name, n_check", [("ex1_smooth", 60), ("ex2_triangular", 12)])
def test_psi_equals_bruteforce_restatement(name, n_check):
    grid = GRIDS[name]()
    eta = _samples(grid, np.random.default_rng(2), n_check)[::3]
    psi = grid.psi(eta)
    for e, row in zip(eta, psi, strict=True):
        np.testing.assert_allclose(row, _psi_bruteforce(grid, e), rtol=1e-10, atol=1e-15)


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_compiled_cell_rules_equal_dense_and_bruteforce(name):
    grid = GRIDS[name]()
    eta = _samples(grid, np.random.default_rng(3), 60)
    psi = grid.psi(eta)
    for k, (e, row) in enumerate(zip(eta, psi, strict=True)):
        sparse, _ = _sparse(grid, e)
        np.testing.assert_allclose(sparse, row, rtol=1e-12, atol=1e-15)
        if k % 10 == 0:
            np.testing.assert_allclose(sparse, _psi_bruteforce(grid, e), rtol=1e-10, atol=1e-15)


def test_triangular_grid_has_at_most_two_active_per_input():
    grid = example2_grid()
    psi = grid.psi(_samples(grid, np.random.default_rng(4)))
    assert grid.n_rules == 3**8 and grid.n_active == 2**8
    assert np.all((psi > 0).sum(axis=1) <= 2**8)


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_psi_dot_equals_dense_product(name):
    grid = GRIDS[name]()
    eta = _samples(grid, np.random.default_rng(5), 40)
    psi = grid.psi(eta)
    # Pairs of nearby and of unrelated inputs (nearby pairs share active rules).
    for a in range(0, len(eta) - 1, 2):
        for b, eb in ((a + 1, eta[a + 1]), (a, eta[a] + 1e-3)):
            pb = psi[b] if b != a else grid.psi(eb[None])[0]
            _, fa = _sparse(grid, eta[a])
            _, fb = _sparse(grid, eb)
            rows = [np.concatenate([x, y]) for x, y in zip(fa, fb, strict=True)]
            np.testing.assert_allclose(psi_dot(*rows, 0, 1, grid.n_inputs), psi[a] @ pb,
                                       rtol=1e-12, atol=1e-15)


def test_out_of_universe_inputs_saturate():
    """Beyond the universe ψ equals its value at the edge (the clipping documented in fuzzy)."""
    for grid in (example1_grid(), example2_grid()):
        hi = np.array([p.universe[1] for p in grid.partitions])
        np.testing.assert_array_equal(grid.psi(hi[None] + 1e6), grid.psi(hi[None]))


def test_example2_universes_are_the_papers():
    grid = example2_grid()
    assert [p.universe for p in grid.partitions] == [tuple(r) for r in EXAMPLE2_RANGES]
    assert grid.partitions[4].centers == pytest.approx((-0.2, -0.04, 0.12))


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((2, 4)), np.array([[0.0, np.nan, 0.0]]),
                                 np.array([[np.inf, 0.0, 0.0]])])
def test_psi_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="eta"):
        example1_grid().psi(bad)


def test_partition_validation():
    with pytest.raises(ValueError, match="increasing"):
        TriangularPartition((0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="width"):
        Gaussian(0.0, 0.0)
    with pytest.raises(ValueError, match="slope"):
        Sigmoid(0.0, 0.0)
    with pytest.raises(ValueError, match="uncovered"):
        SmoothPartition((Gaussian(0.0, 1e-4),), universe=(-3.0, 3.0))
    with pytest.raises(ValueError, match="finite"):
        Gaussian(np.nan, 1.0)
