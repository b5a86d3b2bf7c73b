"""ISO 8608 and bump roads against their definitions (PSD, variance, geometry, seeding)."""

import numpy as np
import pytest
from scipy import integrate, signal

from afo_gym.roads import (
    ISO8608_GD_N0,
    ISO8608_N0,
    BumpRoad,
    FlatRoad,
    ISO8608Road,
    Road,
    make_road,
)

# ---------------------------------------------------------------- BumpRoad


def test_bump_defaults_match_paper_formula():
    t = np.linspace(0.0, 5.0, 50_001)
    z = BumpRoad().sample(t)
    paper = 0.05 * (1.0 - np.cos(8.0 * np.pi * t))
    front = (t >= 0.5) & (t <= 0.75)
    rear = (t >= 3.0) & (t <= 3.25)
    np.testing.assert_allclose(z[:, 0], np.where(front, paper, 0.0), atol=1e-12)
    np.testing.assert_allclose(z[:, 1], np.where(rear, paper, 0.0), atol=1e-12)
    # The generalised phase 2 pi (t - start) / duration differs from 8 pi t by a multiple of 2 pi.
    for start in (0.5, 3.0):
        assert (8.0 * np.pi * start / (2.0 * np.pi)) % 1.0 == 0.0


def test_bump_is_the_formula_bit_for_bit_on_an_env_grid():
    """The cosine is evaluated only inside each bump; the values are the formula's exactly
    (an env's road table, hence its numbers, must not move), 0 outside."""
    t = np.arange(4003) * 1.25e-3
    road = BumpRoad(amplitude=0.037, front_start=0.61, rear_start=3.11, duration=0.25)
    z = road.sample(t)
    for col, start in ((0, 0.61), (1, 3.11)):
        inside = (t >= start) & (t <= start + 0.25)
        formula = np.where(inside, 0.037 * (1.0 - np.cos(2.0 * np.pi * (t - start) / 0.25)),
                           0.0)
        assert np.array_equal(z[:, col], formula) and inside.sum() > 150  # not vacuous


def test_bump_on_an_unordered_grid_includes_both_ends():
    """Any time array: the values follow the times, the bump's first and last instants
    included (the closed interval of the definition)."""
    road = BumpRoad(amplitude=0.1, front_start=1.0, rear_start=2.0, duration=0.5)
    t = np.array([1.5, 0.2, 2.5, 1.25, 1.0, 2.0, 2.25, 3.0])
    order = np.argsort(t)
    z = road.sample(t)
    np.testing.assert_array_equal(z[order], road.sample(t[order]))
    np.testing.assert_allclose(z, [[0, 0], [0, 0], [0, 0], [0.2, 0], [0, 0], [0, 0], [0, 0.2],
                                   [0, 0]], atol=1e-15)
    ends = road.sample(np.array([1.0, 1.5]))[:, 0]  # cos(0) and cos(2π): both inside
    np.testing.assert_array_equal(ends, 0.1 * (1.0 - np.cos(2.0 * np.pi * np.array([0.0, 0.5])
                                                            / 0.5)))
    assert road.sample(np.array([1.5 + 1e-12]))[0, 0] == 0.0


def test_bump_shape():
    road = BumpRoad(amplitude=0.1, front_start=1.0, rear_start=2.0, duration=0.5)
    z = road.sample(np.array([0.99, 1.0, 1.25, 1.5, 1.51, 2.25]))
    np.testing.assert_allclose(z[:, 0], [0.0, 0.0, 0.2, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(z[:, 1], [0.0, 0.0, 0.0, 0.0, 0.0, 0.2], atol=1e-15)
    assert isinstance(road, Road)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"amplitude": -0.01}, "amplitude"),
        ({"amplitude": np.nan}, "amplitude"),
        ({"duration": 0.0}, "duration"),
        ({"duration": np.inf}, "duration"),
        ({"front_start": np.nan}, "front_start"),
        ({"rear_start": np.inf}, "rear_start"),
    ],
)
def test_bump_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        BumpRoad(**kwargs)


def test_time_validation():
    with pytest.raises(ValueError, match="t "):
        BumpRoad().sample(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="t "):
        FlatRoad().sample(np.array([0.0, np.nan]))


def test_flat_road():
    z = FlatRoad().sample(np.linspace(0.0, 1.0, 11))
    assert z.shape == (11, 2)
    assert not np.any(z)


# ------------------------------------------------------------- ISO8608Road


def test_class_constants():
    assert list(ISO8608_GD_N0) == list("ABCDEFGH")
    assert ISO8608_GD_N0["A"] == 16e-6
    assert ISO8608_GD_N0["C"] == 256e-6
    assert ISO8608_GD_N0["H"] == 262144e-6
    values = np.array(list(ISO8608_GD_N0.values()))
    np.testing.assert_allclose(values[1:] / values[:-1], 4.0)
    with pytest.raises(TypeError):
        ISO8608_GD_N0["A"] = 1.0  # type: ignore[index]


def test_psd_formula():
    road = ISO8608Road(road_class="d")
    assert road.psd(ISO8608_N0) == pytest.approx(1024e-6)
    assert road.psd(1.0) == pytest.approx(1024e-6 / 100.0)
    with pytest.raises(ValueError, match="n "):
        road.psd(np.array([0.1, 0.0]))


def _band_averages(road, seed):
    """Welch PSD of a 52 km front-wheel track, averaged over octave bands, and the target."""
    dx = 0.05
    t = np.arange(2**20) * dx / road.speed
    z = road.sample(t, np.random.default_rng(seed))[:, 0]
    f, pxx = signal.welch(z, fs=1.0 / dx, nperseg=2**14)
    centres = 0.02 * 2.0 ** np.arange(7)
    measured, target = [], []
    for c in centres:
        lo, hi = c / np.sqrt(2.0), c * np.sqrt(2.0)
        band = (f >= lo) & (f < hi)
        measured.append(pxx[band].sum() * f[1] / (hi - lo))
        target.append(integrate.quad(road.psd, lo, hi)[0] / (hi - lo))
    return centres, np.array(measured), np.array(target)


@pytest.mark.parametrize("waviness", [1.0, 2.0, 3.0])
def test_spatial_psd_matches_iso8608(waviness):
    road = ISO8608Road(road_class="C", waviness=waviness)
    centres, measured, target = _band_averages(road, seed=7)
    np.testing.assert_allclose(measured, target, rtol=0.2)
    slope, intercept = np.polyfit(np.log(centres / ISO8608_N0), np.log(measured), 1)
    assert slope == pytest.approx(-waviness, abs=0.1)
    assert np.exp(intercept) == pytest.approx(ISO8608_GD_N0["C"], rel=0.3)


def test_variance_is_band_integral_of_psd():
    road = ISO8608Road(road_class="B")
    t = np.arange(2**20) * 0.05 / road.speed
    z = road.sample(t, np.random.default_rng(3))
    expected = integrate.quad(road.psd, road.n_min, road.n_max)[0]
    np.testing.assert_allclose(z.var(axis=0), expected, rtol=0.05)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=0.05 * np.sqrt(expected))


def test_rear_follows_front_by_wheelbase():
    road = ISO8608Road(speed=15.0, wheelbase=2.5)
    t = np.linspace(0.0, 4.0, 4001)
    z = road.sample(t, np.random.default_rng(11))
    delayed = road.sample(t - 2.5 / 15.0, np.random.default_rng(11))
    np.testing.assert_allclose(z[:, 1], delayed[:, 0], atol=1e-12)
    assert not np.allclose(z[:, 0], z[:, 1])


def test_seeding():
    road = make_road("iso8608", road_class="E")
    t = np.linspace(0.0, 2.0, 201)
    a = road.sample(t, np.random.default_rng(5))
    b = road.sample(t, np.random.default_rng(5))
    c = road.sample(t, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    with pytest.raises(ValueError, match="rng"):
        road.sample(t)


def test_uniform_and_irregular_grids_agree():
    road = ISO8608Road()
    t = np.linspace(0.0, 20.0, 20_001)
    order = np.random.default_rng(0).permutation(t.size)
    fast = road.sample(t, np.random.default_rng(2))
    direct = road.sample(t[order], np.random.default_rng(2))
    np.testing.assert_allclose(direct, fast[order], rtol=0.0, atol=1e-12)
    single = road.sample(t[5:6], np.random.default_rng(2))
    np.testing.assert_allclose(single, fast[5:6], rtol=0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"road_class": "Z"}, "road_class"),
        ({"road_class": 3}, "road_class"),
        ({"speed": 0.0}, "speed"),
        ({"speed": np.nan}, "speed"),
        ({"wheelbase": -1.0}, "wheelbase"),
        ({"n_min": 0.0}, "n_min"),
        ({"n_max": 0.01}, "n_max"),
        ({"n_max": np.inf}, "n_max"),
        ({"n_waves": 0}, "n_waves"),
        ({"n_waves": 2.5}, "n_waves"),
        ({"waviness": 0.0}, "waviness"),
    ],
)
def test_iso_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ISO8608Road(**kwargs)


# ---------------------------------------------------------------- make_road


def test_make_road():
    assert make_road("bump") == BumpRoad()
    assert make_road("Bump", amplitude=0.02) == BumpRoad(amplitude=0.02)
    assert make_road("iso8608", road_class="A") == ISO8608Road(road_class="A")
    assert make_road("flat") == FlatRoad()
    assert make_road(None) == FlatRoad()
    road = ISO8608Road(speed=10.0)
    assert make_road(road) is road


def test_make_road_errors():
    with pytest.raises(ValueError, match="bump, flat, iso8608"):
        make_road("cobbles")
    with pytest.raises(ValueError, match="kwargs"):
        make_road(BumpRoad(), amplitude=0.1)
    with pytest.raises(ValueError, match="kwargs"):
        make_road("flat", amplitude=0.1)
    with pytest.raises(TypeError, match="spec"):
        make_road(3)  # type: ignore[arg-type]


@pytest.mark.parametrize("waviness", [1.0, 2.0, 2.5])
def test_each_wave_carries_the_psd_of_its_bin(waviness):
    """n_k uniform in the k-th of n_waves log-spaced bins of [n_min, n_max], φ_k uniform in
    [0, 2π), a_k²/2 (the variance of a_k cos(·)) = ∫ G_d over bin k (the ISO 8608 bin power)."""
    road = ISO8608Road(road_class="D", waviness=waviness, n_waves=40)
    freq, amp, phase = road._waves(np.random.default_rng(4))
    edges = np.geomspace(road.n_min, road.n_max, road.n_waves + 1)
    assert np.all((edges[:-1] <= freq) & (freq < edges[1:]))
    assert np.all((0.0 <= phase) & (phase < 2 * np.pi))
    bins = np.array([integrate.quad(road.psd, lo, hi, epsrel=1e-13)[0]
                     for lo, hi in zip(edges[:-1], edges[1:], strict=True)])
    np.testing.assert_allclose(amp**2 / 2, bins, rtol=1e-10)


def test_bump_height_and_timing():
    """2·l_r at the middle of each bump (t = 0.625 s front, 3.125 s rear), 0 at the ends and
    outside; l_r = 0.05 m by default (the project's choice, docs/model.md §6)."""
    z = BumpRoad().sample(np.array([0.49, 0.5, 0.625, 0.75, 0.76, 2.99, 3.0, 3.125, 3.25, 3.3]))
    np.testing.assert_allclose(z[:, 0], [0, 0, 0.1, 0, 0, 0, 0, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(z[:, 1], [0, 0, 0, 0, 0, 0, 0, 0.1, 0, 0], atol=1e-15)
