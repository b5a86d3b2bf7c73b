"""Observer design (eq. 7–10): Lyapunov matrix S, gains, the κ family (Tables 1–2), config."""

from math import atanh, comb, tan

import numpy as np
import pytest

from afo_gym._checks import UnexpectedKeywordError
from afo_gym.fuzzy import FuzzyGrid, TriangularPartition
from afo_gym.observer import (
    KAPPA_ALIASES,
    KAPPAS,
    SINH_ARG_MAX,
    ObserverConfig,
    chain_matrices,
    gain_vector,
    kappa,
    lyapunov_S,
)
from afo_gym.paper import example2_observer

ORDERS = range(1, 7)
TABLE1 = [k for k in KAPPAS if k.startswith("T1")]
WIDE = np.concatenate([-np.logspace(-8, 3, 400), [0.0], np.logspace(-8, 3, 400)])


def _cond9(kid: str, xi: np.ndarray, **design: float) -> np.ndarray:
    """ξκ(ξ) − ½ξ² (condition 9 holds where this is ≥ 0)."""
    return xi * kappa(kid, xi, **design) - 0.5 * xi**2


@pytest.mark.parametrize("n", ORDERS)
def test_lyapunov_solution_is_spd(n):
    A, _, C = chain_matrices(n)
    S = lyapunov_S(n)
    np.testing.assert_allclose(S + A.T @ S + S @ A, C.T @ C, atol=1e-10)
    np.testing.assert_array_equal(S, S.T)
    assert np.linalg.eigvalsh(S).min() > 0


def test_lyapunov_n2_matches_paper():
    np.testing.assert_allclose(lyapunov_S(2), [[1.0, -1.0], [-1.0, 2.0]], atol=1e-12)


@pytest.mark.parametrize("n", ORDERS)
@pytest.mark.parametrize("k", [1.5, 2.0, 15.0])
def test_gain_vector_is_binomial(n, k):
    expected = [k**i * comb(n, i) for i in range(1, n + 1)]
    np.testing.assert_allclose(gain_vector(n, k), expected, rtol=1e-9)


def test_gain_vector_n2_is_eq42():
    np.testing.assert_allclose(gain_vector(2, 2.0), [4.0, 4.0])
    np.testing.assert_allclose(gain_vector(2, 15.0), [30.0, 225.0])


@pytest.mark.parametrize("k", [1.0, 0.5, -3.0, np.nan, np.inf])
def test_gain_vector_rejects_bad_k(k):
    with pytest.raises(ValueError, match="k"):
        gain_vector(2, k)


@pytest.mark.parametrize("kid", TABLE1)
@pytest.mark.parametrize("design", [dict(), dict(mu=0.01, k_o=5.0, eps0=1.0, p=2.0),
                                    dict(mu=50.0, k_o=1e4, eps0=1e-3, p=0.2)])
def test_table1_satisfies_condition9_globally(kid, design):
    """κ = ξ + μ g(ξ) with ξ g(ξ) ≥ 0 for every g of Table 1, so ξκ ≥ ξ² ≥ ½ξ² everywhere."""
    assert np.all(_cond9(kid, WIDE, **design) >= 0)
    assert np.all(WIDE * kappa(kid, WIDE, **design) >= WIDE**2 * (1 - 1e-12))


# Regions where Table 2 satisfies condition (9), derived for μ, k_o, ε₀ > 0:
#   T2.1 μ sign ξ:          μ|ξ| ≥ ½ξ²  ⇔  |ξ| ≤ 2μ                     (exact).
#   T2.2 μ tanh(k_o ξ), T2.4 μ arctan(k_o ξ): g concave on ξ ≥ 0, so g(k_o|ξ|) ≥ g(k_o μ)|ξ|/μ on
#        |ξ| ≤ μ; hence (9) holds on |ξ| ≤ μ once 2 g(k_o μ) ≥ 1, i.e. k_o μ ≥ atanh ½ (tanh)
#        or k_o μ ≥ tan ½ (arctan).
#   T2.3 μ sinh(k_o ξ): sinh s ≥ s gives ξκ ≥ μk_o ξ², so (9) holds wherever μk_o ≥ ½; the
#        clip at SINH_ARG_MAX limits it to |ξ| ≤ 2μ sinh(SINH_ARG_MAX) ≈ 1e13 μ (exact with
#        μk_o = ½ and k_o|ξ| past the clip).
#   T2.5 μ sat ξ:           with μ ≥ ½, (9) ⇔ |ξ| ≤ 2μ                   (exact).
#   T2.6 μ ξ/(ε₀+|ξ|):      μ/(ε₀+|ξ|) ≥ ½  ⇔  |ξ| ≤ 2μ − ε₀             (exact).
#   T2.7 μ|ξ|^½ sign ξ:     μ|ξ|^1.5 ≥ ½ξ²  ⇔  |ξ| ≤ 4μ²                 (exact).
TABLE2_REGIONS = {
    "T2.1": (dict(mu=0.7), 1.4, True),
    "T2.2": (dict(mu=0.3, k_o=atanh(0.5) / 0.3), 0.3, False),
    "T2.3": (dict(mu=0.5, k_o=1.0), 2 * 0.5 * np.sinh(SINH_ARG_MAX), True),
    "T2.4": (dict(mu=2.0, k_o=tan(0.5) / 2.0), 2.0, False),
    "T2.5": (dict(mu=0.8), 1.6, True),
    "T2.6": (dict(mu=1.0, eps0=0.5), 1.5, True),
    "T2.7": (dict(mu=0.6), 4 * 0.36, True),
}


@pytest.mark.parametrize("kid", sorted(TABLE2_REGIONS))
def test_table2_satisfies_condition9_on_its_region(kid):
    """Table 2 κ's satisfy (9) on the derived region (see the comment above); where the bound is
    exact, the condition fails just outside it."""
    design, radius, exact = TABLE2_REGIONS[kid]
    unit = np.concatenate([np.linspace(-1, 1, 20001), np.logspace(-12, 0, 200)])
    xi = radius * np.concatenate([unit, -unit])
    assert np.all(_cond9(kid, xi, **design) >= -1e-12 * xi**2)
    if exact:
        out = radius * np.array([-1.001, 1.001, 1.5, -3.0])
        assert np.all(_cond9(kid, out, **design) < 0)


def test_table2_sinh_holds_far_out_and_tanh_fails_near_zero_with_small_gain():
    assert np.all(_cond9("T2.3", WIDE, mu=0.5, k_o=1.0) >= 0)
    # μ k_o < ½: the slope at 0 is too small for (9), for tanh and arctan alike.
    xi = np.array([-1e-4, 1e-4])
    assert np.all(_cond9("T2.2", xi, mu=0.1, k_o=4.0) < 0)
    assert np.all(_cond9("T2.4", xi, mu=0.1, k_o=4.0) < 0)


@pytest.mark.parametrize("kid", ["T1.4", "T2.3"])
def test_sinh_never_overflows(kid):
    xi = np.array([-1e300, -1e6, -1.0, 0.0, 1.0, 1e6, 1e300])
    out = kappa(kid, xi, mu=1.0, k_o=1e6)
    assert np.all(np.isfinite(out))
    cap = np.sinh(SINH_ARG_MAX)
    base = xi if kid == "T1.4" else 0.0
    np.testing.assert_allclose((out - base)[[1, 5]], [-cap, cap], rtol=1e-9)
    np.testing.assert_array_equal(np.sign(out), np.sign(xi))


@pytest.mark.parametrize("kid", list(KAPPAS))
def test_kappa_values_and_aliases(kid):
    """Each κ is odd, vanishes at 0, and equals its closed form; an alias gives the same."""
    xi = np.array([-2.0, -0.3, -1e-3, 0.0, 1e-3, 0.3, 2.0])
    mu, k_o, eps0, p = 0.7, 10.0, 0.2, 1.5
    g = {"1": xi, "2": np.sign(xi), "3": np.tanh(k_o * xi), "4": np.sinh(k_o * xi),
         "5": np.arctan(k_o * xi), "6": np.clip(xi, -1, 1), "7": xi / (eps0 + np.abs(xi)),
         "8": np.abs(xi) ** p * np.sign(xi)}
    table, row = kid[1], kid[3]
    if table == "1":
        expected = xi if row == "1" else xi + mu * g[row]
    else:
        expected = mu * (g[str(int(row) + 1)] if row != "7" else np.sqrt(np.abs(xi)) * np.sign(xi))
    out = kappa(kid, xi, mu=mu, k_o=k_o, eps0=eps0, p=p)
    np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(out, -out[::-1])
    alias = KAPPAS[kid].alias
    assert KAPPA_ALIASES[alias] == kid
    np.testing.assert_array_equal(kappa(alias, xi, mu=mu, k_o=k_o, eps0=eps0, p=p), out)


def test_kappa_rejects_unknown_id_and_nonfinite_error():
    with pytest.raises(ValueError, match="unknown corrective term"):
        kappa("T3.1", np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        kappa("T1.1", np.array([np.nan]))


def _config(**kw) -> ObserverConfig:
    grid = FuzzyGrid((TriangularPartition.uniform(-1, 1, 3),) * 2)
    return ObserverConfig(**{"orders": (2,), "grid": grid, "eta_index": (0, 1), **kw})


@pytest.mark.parametrize("name, value", [
    ("k", 1.0), ("k", 0.5), ("k", np.nan), ("sigma", 0.0), ("sigma", -1.0), ("c1", 0.0),
    ("c2", -2.0), ("c1", np.nan), ("mu", np.nan), ("k_o", np.inf), ("eps0", 0.0), ("p", -1.0),
    ("divergence_bound", 0.0), ("sigma", "0.1")])
def test_config_rejects_bad_parameter_naming_it(name, value):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        _config(**{name: value})


def test_config_validation_of_structure():
    with pytest.raises(ValueError, match="unknown corrective term"):
        _config(kappa="T9")
    with pytest.raises(ValueError, match="theta0"):
        _config(theta0=np.zeros((2, 9)))
    with pytest.raises(ValueError, match="theta0"):
        _config(theta0=np.full((1, 9), np.nan))
    with pytest.raises(ValueError, match="eta_index"):
        _config(eta_index=(0,))
    with pytest.raises(ValueError, match="orders"):
        _config(orders=(0,))
    with pytest.raises(UnexpectedKeywordError,  # a TypeError, as ObserverConfig(gain=3.0)
                       match=r"ObserverConfig.replace\(\) got an unexpected keyword argument "
                             r"'gain'"):
        _config().replace(gain=3.0)
    with pytest.raises(ValueError, match="orders must be a non-empty sequence"):
        _config(orders=2)
    with pytest.raises(ValueError, match="eta_index must be a non-empty sequence"):
        _config(eta_index=("x",))
    assert _config(kappa="sliding-arctan").kappa == "T1.5"
    assert _config().replace(k=5.0).k == 5.0


@pytest.mark.parametrize("kid", ["T1.1", "T1.3", "T1.5", "T1.6", "T1.7", "T2.2", "T2.4",
                                 "T2.5", "T2.6"])
@pytest.mark.parametrize("k", [2.0, 15.0])
def test_stable_step_keeps_rk4_stable_on_the_linearised_error(kid, k):
    """With g = κ'(0), ẽ = [ẽ1, ẽ2] obeys ẽ˙ = [[−L1 g, 1], [−L2 g, 0]] ẽ near 0; RK4's
    amplification |R(λ dt)| must stay ≤ 1 at dt = stable_step(), and exceed 1 at 2× it
    for the stiff terms (so the step is not needlessly small)."""
    design = dict(mu=1.0, k_o=1000.0, eps0=0.1, p=0.5)
    cfg = example2_observer().replace(kappa=kid, k=k, **design)
    g = _central_slope(kid, design)  # κ'(0) of κ itself, not the table's slope
    L1, L2 = gain_vector(2, k)
    lam = np.linalg.eigvals(np.array([[-L1 * g, 1.0], [-L2 * g, 0.0]]))

    def amplification(dt):
        z = lam * dt
        return np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24).max()

    dt = cfg.stable_step()
    assert amplification(dt) <= 1.0
    if g > 100:
        assert amplification(2 * dt) > 1.0


@pytest.mark.parametrize("kid", ["T1.2", "T1.8", "T2.1", "T2.7"])
def test_non_smooth_terms_have_no_stable_step(kid):
    assert example2_observer().replace(kappa=kid).stable_step() == np.inf


# ---------------------------------------------------------------------------------------------
# Slopes κ'(0) and the implicit stage, from the definitions of Tables 1–2

SMOOTH = [kid for kid, v in KAPPAS.items() if v.kind != "sliding, non-smooth"]
# Designs with no coincidences (μ/ε₀ ≠ με₀, μk_o ≠ k_o, …).
DESIGNS = [dict(mu=0.7, k_o=13.0, eps0=0.2, p=1.0), dict(mu=3.0, k_o=1000.0, eps0=0.05, p=2.0)]


def _central_slope(kid: str, design: dict, at: float = 0.0) -> float:
    """(κ(e + δ) − κ(e − δ)) / 2δ with δ far below every scale of κ (1/k_o, ε₀, 1)."""
    d = 1e-7 * min(1.0 / design["k_o"], design["eps0"], 1.0)
    lo, hi = kappa(kid, np.array([at - d, at + d]), **design)
    return (hi - lo) / (2 * d)


@pytest.mark.parametrize("design", DESIGNS)
@pytest.mark.parametrize("kid", SMOOTH + ["T1.8"])
def test_slope_at_zero_is_the_derivative_of_kappa(kid, design):
    """KappaVariant.slope = κ'(0), compared with a central difference of κ itself (T1.8 with
    p ≥ 1 is smooth at 0: slope 1 + μ for p = 1, 1 for p > 1)."""
    slope = KAPPAS[kid].slope(**design)
    assert np.isfinite(slope)
    assert slope == pytest.approx(_central_slope(kid, design), rel=1e-5)
    cfg = _config(kappa=kid, **design)
    assert cfg.corrective_slope() == pytest.approx(_central_slope(kid, design), rel=1e-5)


@pytest.mark.parametrize("kid", ["T1.2", "T1.8", "T2.1", "T2.7"])
def test_non_smooth_slopes_are_infinite_and_kappa_is_steep_at_zero(kid):
    """sign and |e|^p with p < 1: the difference quotient at 0 grows without bound."""
    design = dict(mu=0.7, k_o=13.0, eps0=0.2, p=0.5)
    assert KAPPAS[kid].slope(**design) == np.inf
    q = [kappa(kid, np.array([d]), **design)[0] / d for d in (1e-4, 1e-8)]
    assert q[1] > 50 * q[0] > 0


@pytest.mark.parametrize("kid", SMOOTH)
@pytest.mark.parametrize("k", [2.0, 15.0])
def test_stable_step_is_two_over_first_gain_times_slope(kid, k):
    """§7: stable_step = 2 / (L₁ κ'(0)), L₁ = n k the first gain, κ'(0) by differences."""
    design = dict(mu=0.7, k_o=1000.0, eps0=0.1, p=0.5)
    cfg = example2_observer().replace(kappa=kid, k=k, **design)
    L1 = gain_vector(2, k)[0]
    assert L1 == pytest.approx(2 * k)
    assert cfg.stable_step() == pytest.approx(2.0 / (L1 * _central_slope(kid, design)),
                                              rel=1e-5)


@pytest.mark.parametrize("kid", [k for k in SMOOTH if KAPPAS[k].term != "none"])
def test_newton_derivative_of_each_shape_is_the_derivative_of_kappa(kid):
    """The g'(z) the implicit solve's Newton iteration uses is dκ/de (up to base) at z > 0."""
    from afo_gym.observer import _shape

    v = KAPPAS[kid]
    design = dict(mu=0.7, k_o=13.0, eps0=0.2, p=1.7)
    for z in (1e-3, 0.05, 0.4, 0.9, 1.6):
        g, dg = _shape(v.term_code, z, design["k_o"], design["eps0"], v.exponent_for(1.7))
        assert g == pytest.approx((kappa(kid, np.array([z]), **design)[0] - v.base * z)
                                  / design["mu"], rel=1e-12)
        assert v.base + design["mu"] * dg == pytest.approx(_central_slope(kid, design, z),
                                                           rel=1e-5, abs=1e-6)
