"""afo-gym bench-imex: its measures, written from their definitions, and its report."""

from __future__ import annotations

import numpy as np

from afo_gym.commands import bench_imex


def test_deviation_is_the_worst_estimate_error_over_its_range():
    ref = np.stack([np.linspace(0.0, 2.0, 5), np.full(5, 3.0), np.linspace(1.0, 0.0, 5)], 1)
    est = ref.copy()
    est[2, 0] += 0.1   # 5 % of a range of 2
    est[4, 2] -= 0.08  # 8 % of a range of 1
    est[1, 1] += 9.0   # a state without a range is left out
    assert bench_imex._deviation(est, ref) == np.float64(0.08)


def test_flips_count_sign_changes_between_non_zero_values():
    e1 = np.array([0.0, 1e-9, 2e-9, 0.0, -1e-9, 0.0, 0.0, -2e-9, 1e-9, 3e-9])
    assert bench_imex._flips(e1, 2.0) == 1.0  # + → − once, − → + once: 2 flips in 2 s


def test_fine_step_divides_the_period_inside_the_stable_step():
    dt = bench_imex._fine_step(6.6e-5, 2.5e-3, 5e-4)
    assert dt <= 6.6e-5 / 4 and abs(2.5e-3 / dt - round(2.5e-3 / dt)) < 1e-9
    assert bench_imex._fine_step(1.0, 2.5e-3, 5e-4) == 5e-4


def test_report_says_met_only_below_the_targets():
    rows = [{"kappa": "T1.5", "alias": "sliding-arctan", "smooth": True, "example1": 0.005,
             "example1_reference": "rk4", "example2_passive": 0.001, "bump": 0.03,
             "met": False},
            {"kappa": "T1.4", "alias": "sliding-sinh", "smooth": True, "example1": 0.004,
             "example1_reference": "imex", "example2_passive": 0.001, "bump": 0.01,
             "met": True},
            {"kappa": "T2.1", "alias": "pure-sign", "smooth": False, "rms_change": 0.02,
             "flips_rk4": 90.0, "flips_imex": 2.0, "met": True}]
    text = bench_imex.tables(rows, ["bump"])
    assert "| T1.5 | sliding-arctan | 0.50% | 0.10% | 3.00% | NO |" in text
    assert "| T2.1 | pure-sign | 2.0% | 90.0 | 2.0 | yes |" in text
    assert "| T1.4 | sliding-sinh | 0.40%† | 0.10% | 1.00% | yes |" in text  # IMEX reference
    assert "† sinh" in text
