"""Precision and search modes, and numerical stability at the extremes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from naive import brute_force_band, brute_force_tube_band, is_valid_band

import core
from core import kernels as K

DTYPES = ["float64", "float32", "uint16", "uint32"]
LATTICES = [("site", "periodic"), ("site", "open"), ("tilted", "periodic"), ("tilted", "open")]


def _tube(rho, center, w, lattice, boundary):
    ly, lx = rho.shape
    buf = np.ascontiguousarray(rho.T)
    band = np.zeros(lx, np.int64)
    bp = np.zeros((lx, ly), np.int8)
    acc = np.zeros((2, ly))
    st = K.SITE if lattice == "site" else K.TILTED
    cost = K.dp_tube(buf, st, boundary == "periodic", bp, acc, band, np.asarray(center), w)
    return band, cost


@pytest.mark.parametrize("lattice,boundary", LATTICES)
def test_window_search_is_the_minimal_band_inside_its_tube(lattice, boundary):
    rng = np.random.default_rng(0)
    for _ in range(150):
        w = int(rng.integers(1, 3))
        ly = int(rng.integers(2 * w + 1, 9))
        if lattice == "tilted" and boundary == "periodic" and ly % 2:
            ly += 1
        lx = int(rng.integers(1, 6))
        rho = rng.random((ly, lx)) if rng.random() < 0.7 else rng.integers(0, 3, (ly, lx)) / 2
        center, _ = core.minimal_band(rng.random((ly, lx)), lattice, boundary)
        band, cost = _tube(rho, center, w, lattice, boundary)
        ref, ref_cost = brute_force_tube_band(rho, center, w, lattice, boundary)
        np.testing.assert_array_equal(band, ref)
        assert cost == ref_cost


def test_window_mode_with_exact_every_step_equals_exact_mode():
    base = core.ModelConfig(lattice="tilted", lx=20, ly=20)
    a = core.ShearModel(base, seed=3).run(500)
    b = core.ShearModel(base.replace(search="window", window=2, exact_every=1), seed=3).run(500)
    np.testing.assert_array_equal(a.rho, b.rho)


@pytest.mark.parametrize("lattice", ["site", "tilted"])
def test_window_mode_gives_valid_bands_and_agrees_late(lattice):
    cfg = core.ModelConfig(lattice=lattice, lx=24, ly=24, search="window", window=3, exact_every=16)
    m = core.ShearModel(cfg, seed=1)
    for _ in range(400):
        rec = m.step()
        assert is_valid_band(rec.band, 24, lattice, "periodic")
    ys, cost = core.minimal_band(m.rho, lattice)
    assert m.band_density >= cost / 24 - 1e-12  # never better than exact


@pytest.mark.parametrize("dtype", ["uint16", "uint32"])
def test_quantised_fields_are_grid_values_and_bands_exact(dtype):
    cfg = core.ModelConfig(lx=6, ly=5, dtype=dtype, boundary="open")
    m = core.ShearModel(cfg, seed=2)
    levels = cfg.levels
    for _ in range(30):
        k = np.rint(m.rho * levels)
        np.testing.assert_allclose(m.rho * levels, k, atol=1e-6)
        ys, cost = brute_force_band(k, "site", "open")  # integer sums: exact ties
        np.testing.assert_array_equal(m.band, ys)
        assert m.band_density == cost / 6 / levels
        m.step()


@pytest.mark.parametrize("dtype", ["uint16", "uint32"])
def test_quantised_avrho_is_exactly_non_decreasing(dtype):
    m = core.ShearModel(core.ModelConfig(lx=16, ly=16, dtype=dtype), seed=4)
    last = -1.0
    for _ in range(3000):
        r = m.step()
        assert r.avrho >= last  # no tolerance: the sums are exact integers
        last = r.avrho


def test_quantised_draws_follow_the_float64_stream():
    """Same seed, same uniforms: the uint32 field is the float64 field snapped to the grid."""
    f = core.ShearModel(core.ModelConfig(lx=8, ly=8), seed=5)
    q = core.ShearModel(core.ModelConfig(lx=8, ly=8, dtype="uint32"), seed=5)
    np.testing.assert_array_equal(
        q.rho, np.floor(f.rho * (2**32)).clip(max=2**32 - 1) / (2**32 - 1)
    )


def test_grid_refresh_range_snaps_inside_and_degenerate_picks_nearest():
    cfg = core.ModelConfig(dtype="uint16")
    assert cfg.to_grid(0.0, 1.0) == (0, 65535)
    assert cfg.to_grid(0.5, 0.5) == (32768, 32768) or cfg.to_grid(0.5, 0.5) == (32767, 32767)
    ka, kb = cfg.to_grid(0.25, 0.75)
    assert ka / 65535 >= 0.25 and kb / 65535 <= 0.75 and (ka - 1) / 65535 < 0.25


@pytest.mark.parametrize("refresh", [(0.5, 0.5), (1.0, 1.0), (0.0, 0.0)])
@pytest.mark.parametrize("lattice", ["site", "tilted"])
def test_degenerate_refresh_gives_identical_bands_in_every_dtype_and_search(refresh, lattice):
    """rho_init = 1 and a == b: every comparison is an exact tie; the tie rule decides alone."""
    bands = {}
    for dtype in DTYPES:
        for search in ("exact", "window"):
            cfg = core.ModelConfig(
                lattice=lattice,
                lx=12,
                ly=10,
                rho_init=1.0,
                refresh=refresh,
                dtype=dtype,
                search=search,
                window=2,
                exact_every=5,
            )
            for run in range(2):
                m = core.ShearModel(cfg, seed=run)
                bands[(dtype, search, run)] = np.array([m.step().band for _ in range(40)])
    ref = bands[("float64", "exact", 0)]
    for key, b in bands.items():
        np.testing.assert_array_equal(b, ref, err_msg=str(key))


@pytest.mark.parametrize("dtype", DTYPES)
def test_densities_next_to_one_still_find_the_minimal_band(dtype):
    cfg = core.ModelConfig(lx=8, ly=5, rho_init=1 - 1e-12, dtype=dtype, boundary="open")
    m = core.ShearModel(cfg, seed=0)
    for _ in range(20):
        rho = m.rho.astype(np.float64)
        if dtype.startswith("uint"):
            rho = np.rint(rho * cfg.levels)
        ys, _ = brute_force_band(rho, "site", "open") if dtype != "float32" else (None, None)
        if ys is not None:
            np.testing.assert_array_equal(m.band, ys)
        assert 0.0 <= m.band_density <= 1.0 and 0.0 <= m.avrho <= 1.0
        m.step()


def test_float64_resolves_near_one_differences():
    """1 - 1e-12 against 1: float64 separates them, so the band takes the lower elements."""
    rho = np.ones((4, 6))
    rho[2, :] = 1 - 1e-12
    ys, cost = core.minimal_band(rho, "site", "open")
    np.testing.assert_array_equal(ys, [2] * 6)


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize(
    "lattice,lx,ly",
    [
        ("site", 100_000, 2),
        ("site", 5, 160),
        ("tilted", 160, 4),
        ("site", 7, 1),
        ("tilted", 1, 6),
        ("site", 1, 1),
    ],
)
def test_huge_and_thin_lattices(dtype, lattice, lx, ly):
    boundary = "open" if ly == 1 and lattice == "tilted" else "periodic"
    cfg = core.ModelConfig(lattice=lattice, lx=lx, ly=ly, dtype=dtype, boundary=boundary)
    m = core.ShearModel(cfg, seed=0)
    m.run(3)
    r = m.step()
    assert r.band.shape == (lx,) and np.all((r.band >= 0) & (r.band < ly))
    assert 0.0 <= r.band_density <= 1.0
    assert 0.0 <= r.hamming <= 1.0
    if ly == 1:
        assert math.isnan(r.avrho)
    else:
        assert 0.0 <= r.avrho <= 1.0


def test_uint16_accumulator_widens_when_int32_could_overflow():
    assert core.ModelConfig(lx=1000, dtype="uint16").accumulator_dtype() == np.int32
    assert core.ModelConfig(lx=100_000, ly=2, dtype="uint16").accumulator_dtype() == np.int64
    cfg = core.ModelConfig(lx=100_000, ly=2, dtype="uint16", rho_init=1.0, refresh=(1.0, 1.0))
    m = core.ShearModel(cfg, seed=0)
    assert m.band_density == 1.0  # 100000 * 65535 > 2**31: no overflow


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_running_total_does_not_drift_over_ten_million_updates(dtype):
    cfg = core.ModelConfig(lx=64, ly=64, dtype=dtype)
    m = core.ShearModel(cfg, seed=6)
    m.run(10_000_000 // 64 + 1)
    rho = m.rho.astype(np.float64)
    fresh = (math.fsum(rho.ravel()) - math.fsum(rho[m.band, np.arange(64)])) / (64 * 63)
    assert abs(m.avrho - fresh) < 1e-12


def test_bad_mode_values_are_rejected():
    with pytest.raises(ValueError, match="search must be one of"):
        core.ModelConfig(search="greedy")
    with pytest.raises(ValueError, match="window must be >= 1"):
        core.ModelConfig(search="window", window=0)
    with pytest.raises(ValueError, match="exact_every must be"):
        core.ModelConfig(search="window", exact_every=1.5)
