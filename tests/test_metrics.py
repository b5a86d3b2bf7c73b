"""Ride metrics against ISO 2631-1 (the Wk weighting: its table and its Annex A formulas),
RMS, peak and the dynamic tire load ratio against their definitions."""

import numpy as np
import pytest
from scipy import signal

from afo_gym.metrics import (
    dynamic_tire_load_ratio,
    iso2631_wk_filter,
    peak,
    rms,
    weighted_rms,
)

# ISO 2631-1:1997 Table 3, Wk weighting factors (x 1000 in the standard) at the nominal
# one-third-octave bands; the standard evaluates them at the exact centres 10^(n/10) Hz.
WK_TABLE = {
    0.5: 0.418,
    0.63: 0.459,
    0.8: 0.477,
    1.0: 0.482,
    1.25: 0.484,
    1.6: 0.494,
    2.0: 0.531,
    2.5: 0.631,
    3.15: 0.804,
    4.0: 0.967,
    5.0: 1.039,
    6.3: 1.054,
    8.0: 1.036,
    10.0: 0.988,
    12.5: 0.902,
    16.0: 0.768,
    20.0: 0.636,
    25.0: 0.513,
    31.5: 0.405,
    40.0: 0.314,
    50.0: 0.246,
    63.0: 0.186,
    80.0: 0.132,
}


def _exact_centre(nominal: float) -> float:
    return 10.0 ** (np.round(10.0 * np.log10(nominal)) / 10.0)


def _gain(fs: float, f: float) -> float:
    _, h = signal.sosfreqz(iso2631_wk_filter(fs), worN=[f], fs=fs)
    return float(np.abs(h[0]))


def test_wk_filter_matches_iso2631_table():
    fs = 1000.0
    sos = iso2631_wk_filter(fs)
    assert sos.shape == (4, 6)
    np.testing.assert_array_equal(sos[:, 3], 1.0)
    nominal = np.array(list(WK_TABLE))
    _, h = signal.sosfreqz(sos, worN=_exact_centre(nominal), fs=fs)
    np.testing.assert_allclose(np.abs(h), list(WK_TABLE.values()), rtol=0.05)


def test_wk_filter_is_stable_and_band_limited():
    sos = iso2631_wk_filter(1000.0)
    _, poles, _ = signal.sos2zpk(sos)
    assert np.all(np.abs(poles) < 1.0)
    assert _gain(1000.0, 0.01) < 1e-3
    assert _gain(1000.0, 400.0) < 0.02


@pytest.mark.parametrize("fs", [200.0, 500.0])
def test_wk_filter_at_lower_rates(fs):
    for nominal in (0.5, 1.0, 2.0, 4.0, 8.0):
        assert _gain(fs, _exact_centre(nominal)) == pytest.approx(WK_TABLE[nominal], rel=0.05)


@pytest.mark.parametrize("f", [1.0, 4.0, 8.0])
def test_weighted_rms_of_sinusoid(f):
    fs, amplitude = 1000.0, 2.0
    t = np.arange(int(60 * fs)) / fs
    acc = amplitude * np.sin(2.0 * np.pi * f * t)
    # Steady state: the last half, free of the start-up transient, gives |Wk(f)| A / sqrt(2).
    steady = rms(signal.sosfilt(iso2631_wk_filter(fs), acc)[t.size // 2 :])
    assert steady == pytest.approx(_gain(fs, f) * amplitude / np.sqrt(2.0), rel=1e-3)
    assert steady == pytest.approx(WK_TABLE[f] * amplitude / np.sqrt(2.0), rel=0.05)
    # Over the whole 60 s record the transient is negligible.
    assert weighted_rms(acc, fs) == pytest.approx(steady, rel=0.01)


def test_weighted_rms_removes_static_offset():
    fs = 500.0
    acc = np.full(int(120 * fs), 9.81)
    assert weighted_rms(acc, fs) < 0.1 * 9.81


def test_rms_and_peak():
    assert rms(np.full(50, -3.0)) == pytest.approx(3.0)
    t = np.arange(1000) / 1000.0
    sine = 1.5 * np.sin(2.0 * np.pi * 5.0 * t)
    assert rms(sine) == pytest.approx(1.5 / np.sqrt(2.0))
    assert peak(sine) == pytest.approx(1.5)
    x = np.array([[1.0, -4.0], [-2.0, 3.0]])
    np.testing.assert_allclose(rms(x), [np.sqrt(2.5), np.sqrt(12.5)])
    np.testing.assert_allclose(peak(x), [2.0, 4.0])
    np.testing.assert_allclose(peak(x, axis=1), [4.0, 3.0])
    assert rms(x, axis=None) == pytest.approx(np.sqrt(7.5))
    assert peak([0.5, -0.7]) == pytest.approx(0.7)


def test_dynamic_tire_load_ratio():
    t = np.arange(2000) / 1000.0
    force = np.stack([400.0 * np.sin(2 * np.pi * 10 * t), 300.0 * np.cos(2 * np.pi * 10 * t)], 1)
    static = np.array([4000.0, 3000.0])
    np.testing.assert_allclose(dynamic_tire_load_ratio(force, static), 0.1 / np.sqrt(2.0))
    assert dynamic_tire_load_ratio(force[:, 0], 2000.0) == pytest.approx(0.2 / np.sqrt(2.0))


@pytest.mark.parametrize("fs", [0.0, -100.0, np.nan, np.inf])
def test_bad_fs(fs):
    with pytest.raises(ValueError, match="fs"):
        iso2631_wk_filter(fs)
    with pytest.raises(ValueError, match="fs"):
        weighted_rms(np.zeros(10), fs)


def test_bad_inputs():
    with pytest.raises(ValueError, match="acc"):
        weighted_rms(np.array([0.0, np.nan]), 100.0)
    with pytest.raises(ValueError, match="acc"):
        weighted_rms(np.zeros((10, 2)), 100.0)
    with pytest.raises(ValueError, match="x"):
        rms(np.array([1.0, np.inf]))
    with pytest.raises(ValueError, match="x"):
        peak(np.array([]))
    with pytest.raises(ValueError, match="tire_deflection_force"):
        dynamic_tire_load_ratio(np.array([np.nan]), 1.0)
    with pytest.raises(ValueError, match="static_load"):
        dynamic_tire_load_ratio(np.ones(3), 0.0)
    with pytest.raises(ValueError, match="static_load"):
        dynamic_tire_load_ratio(np.ones(3), np.nan)


def _wk_analog(f: np.ndarray) -> np.ndarray:
    """|Wk(j2πf)| of ISO 2631-1:1997 Annex A: band limits H_h, H_l, the acceleration–velocity
    transition H_t and the upward step H_s, with the standard's constants for Wk."""
    p = 2j * np.pi * f
    w1, w2, w3, w4, w5, w6 = (2 * np.pi * v for v in (0.4, 100.0, 12.5, 12.5, 2.37, 3.35))
    q1 = q2 = 1 / np.sqrt(2)
    q4, q5, q6 = 0.63, 0.91, 0.91
    h_h = 1 / (1 + w1 / (q1 * p) + (w1 / p) ** 2)
    h_l = 1 / (1 + p / (q2 * w2) + (p / w2) ** 2)
    h_t = (1 + p / w3) / (1 + p / (q4 * w4) + (p / w4) ** 2)
    h_s = (1 + p / (q5 * w5) + (p / w5) ** 2) / (1 + p / (q6 * w6) + (p / w6) ** 2) \
        * (w5 / w6) ** 2
    return np.abs(h_h * h_l * h_t * h_s)


@pytest.mark.parametrize("fs", [200.0, 1000.0])
def test_wk_filter_is_the_bilinear_image_of_annex_a(fs):
    """The bilinear transform without pre-warping maps the analogue frequency
    f_a = (fs/π) tan(π f/fs) to f: the digital gain at f equals |Wk(j2πf_a)| exactly."""
    f = np.geomspace(0.05, 0.45 * fs, 60)
    _, h = signal.sosfreqz(iso2631_wk_filter(fs), worN=f, fs=fs)
    f_a = fs / np.pi * np.tan(np.pi * f / fs)
    np.testing.assert_allclose(np.abs(h), _wk_analog(f_a), rtol=1e-8)
