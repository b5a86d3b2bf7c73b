"""The integrators' Butcher tableaux against the order conditions they claim (docs/model.md §8).

Every method is an additive Runge–Kutta pair (A_E, b_E) / (A_I, b_I) with shared nodes c.  For
order p each tableau alone must satisfy the classical conditions up to p, and for an additive
pair the mixed ones too (Kennedy & Carpenter 2003, Table 1): with c_E = c_I = c,

    order 1:  bᵀ1 = 1                         (b = b_E, b_I)
    order 2:  bᵀc = 1/2
    order 3:  bᵀc² = 1/3,   bᵀ A c = 1/6       (b = b_E, b_I; A = A_E, A_I: all four pairings)
    order 4:  bᵀc³ = 1/4,   bᵀ(c ∘ Ac) = 1/8,   bᵀAc² = 1/12,   bᵀA²c = 1/24   (RK4)

ARS(4,4,3) (Ascher, Ruuth & Spiteri 1997, §2.8) is in addition stiffly accurate (b = last row
of A, for both parts: x̂ₙ₊₁ is the last stage), has the SDIRK diagonal γ = ½ after one explicit
stage, and its implicit part is L-stable: R(z) = 1 + z b_Iᵀ(I − zA_I)⁻¹1 → 0 as z → −∞ and
|R(iy)| ≤ 1.
"""

from __future__ import annotations

import numpy as np
import pytest

from afo_gym.integrators import METHODS


def _conditions(b: np.ndarray, A: np.ndarray, A2: np.ndarray, c: np.ndarray, order: int
                ) -> list[tuple[str, float, float]]:
    """(name, value, exact) of the order conditions up to ``order`` for weights ``b`` and the
    pair of stage matrices (A, A2) (A2 = A for a single tableau)."""
    one = np.ones_like(c)
    out = [("b·1", b @ one, 1.0)]
    if order >= 2:
        out.append(("b·c", b @ c, 0.5))
    if order >= 3:
        out.append(("b·c²", b @ c**2, 1 / 3))
        for name, M in (("A", A), ("A'", A2)):
            out.append((f"b·{name}c", b @ M @ c, 1 / 6))
    if order >= 4:
        out += [("b·c³", b @ c**3, 1 / 4), ("b·(c∘Ac)", b @ (c * (A @ c)), 1 / 8),
                ("b·Ac²", b @ A @ c**2, 1 / 12), ("b·A²c", b @ A @ A @ c, 1 / 24)]
    return out


@pytest.mark.parametrize("name", sorted(METHODS))
def test_each_tableau_meets_the_order_conditions_of_its_order(name):
    m = METHODS[name]
    c = m.nodes
    np.testing.assert_allclose(m.a_implicit.sum(axis=1), c, atol=1e-15)  # shared nodes
    for b, A, A2 in ((m.b_explicit, m.a_explicit, m.a_implicit),
                     (m.b_implicit, m.a_implicit, m.a_explicit)):
        for cond, value, exact in _conditions(b, A, A2, c, m.order):
            assert value == pytest.approx(exact, abs=1e-14), f"{name}: {cond}"


@pytest.mark.parametrize("name", sorted(METHODS))
def test_explicit_tableau_is_strictly_lower_triangular(name):
    m = METHODS[name]
    np.testing.assert_array_equal(np.triu(m.a_explicit), 0.0)
    np.testing.assert_array_equal(np.triu(m.a_implicit, 1), 0.0)  # diagonally implicit


def test_rk4_is_the_classical_method():
    """c = (0, ½, ½, 1), b = (1, 2, 2, 1)/6, and it is not IMEX (A_I = A_E)."""
    m = METHODS["rk4"]
    np.testing.assert_allclose(m.nodes, [0, 0.5, 0.5, 1])
    np.testing.assert_allclose(m.b_explicit, np.array([1, 2, 2, 1]) / 6)
    assert not m.implicit and m.order == 4 and m.stages == 4
    assert not METHODS["euler"].implicit and METHODS["euler"].order == 1


def test_ars443_structure():
    """One explicit stage, then four SDIRK stages with γ = ½; stiffly accurate; nodes
    (0, ½, ⅔, ½, 1)."""
    m = METHODS["imex"]
    assert m.implicit and m.order == 3 and m.stages == 5
    np.testing.assert_allclose(m.nodes, [0, 1 / 2, 2 / 3, 1 / 2, 1], atol=1e-15)
    np.testing.assert_array_equal(np.diag(m.a_implicit), [0, 0.5, 0.5, 0.5, 0.5])
    np.testing.assert_array_equal(m.a_implicit[:, 0], 0.0)
    np.testing.assert_array_equal(m.b_implicit, m.a_implicit[-1])
    np.testing.assert_array_equal(m.b_explicit, m.a_explicit[-1])


def _stability(m, z: np.ndarray) -> np.ndarray:
    """R(z) = 1 + z b_Iᵀ (I − z A_I)⁻¹ 1 of the implicit tableau."""
    s = m.stages
    return np.array([1 + zi * m.b_implicit @ np.linalg.solve(np.eye(s) - zi * m.a_implicit,
                                                              np.ones(s)) for zi in z])


def test_ars443_implicit_part_is_l_stable():
    m = METHODS["imex"]
    y = np.logspace(-3, 6, 200)
    assert np.all(np.abs(_stability(m, 1j * np.concatenate([-y, y]))) <= 1 + 1e-12)
    assert np.all(np.abs(_stability(m, -np.logspace(-3, 3, 100))) < 1)
    assert abs(_stability(m, np.array([-1e9]))[0]) < 1e-7


def test_ars443_converges_at_third_order_on_a_split_linear_problem():
    """y' = λ_E y + λ_I y (the λ_I part through A_I, the rest through A_E): the global error at
    t = 1 falls by 2³ per halving of h."""
    m = METHODS["imex"]
    lam_e, lam_i = 1.3 + 0.4j, -4.0

    def solve(h: float) -> complex:
        y = 1.0 + 0j
        for _ in range(int(round(1 / h))):
            ke, ki = np.zeros(m.stages, complex), np.zeros(m.stages, complex)
            for q in range(m.stages):
                r = y + h * (m.a_explicit[q, :q] @ ke[:q] + m.a_implicit[q, :q] @ ki[:q])
                yq = r / (1 - h * m.a_implicit[q, q] * lam_i)
                ke[q], ki[q] = lam_e * yq, lam_i * yq
            y += h * (m.b_explicit @ ke + m.b_implicit @ ki)
        return y

    exact = np.exp(lam_e + lam_i)
    errors = [abs(solve(h) - exact) for h in (0.05, 0.025, 0.0125)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((rates > 2.7) & (rates < 3.5)), rates


@pytest.mark.parametrize("name", sorted(METHODS))
def test_packed_tableau_is_what_the_core_reads(name):
    """tableau()[0] = [A_E; b_E], tableau()[1] = [A_I; b_I] (the layout sim.py documents)."""
    m = METHODS[name]
    t = m.tableau()
    s = m.stages
    assert t.shape == (2, s + 1, s)
    np.testing.assert_array_equal(t[0, :s], m.a_explicit)
    np.testing.assert_array_equal(t[0, s], m.b_explicit)
    np.testing.assert_array_equal(t[1, :s], m.a_implicit)
    np.testing.assert_array_equal(t[1, s], m.b_implicit)
