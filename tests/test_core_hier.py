"""The diamond hierarchical lattice against brute force, and its dynamics."""

from __future__ import annotations

import numpy as np
import pytest
from naive import brute_force_hier_band, hier_bands

import core


@pytest.mark.parametrize("n", [0, 1, 2, 3])
def test_hierarchical_band_equals_brute_force_with_ties(n):
    rng = np.random.default_rng(n)
    assert len(hier_bands(n)) == {0: 1, 1: 2, 2: 8, 3: 128}[n]
    for trial in range(40):
        rho = rng.integers(0, 3, 4**n) / 2.0 if trial % 2 else rng.random(4**n)
        ys, cost = core.minimal_band(rho, lattice="hierarchical")
        ref, ref_cost = brute_force_hier_band(rho)
        if trial % 2:  # dyadic: exact sums, the tie rule is checked too
            np.testing.assert_array_equal(ys, ref)
            assert cost == ref_cost
        else:
            assert cost == pytest.approx(ref_cost, abs=1e-12)
            np.testing.assert_array_equal(ys, ref)


def test_hierarchical_band_is_sorted_series_of_2n_bonds():
    rho = np.random.default_rng(0).random(4**6)
    ys, cost = core.minimal_band(rho, lattice="hierarchical")
    assert ys.shape == (64,) and np.all(np.diff(ys) > 0)
    assert cost == pytest.approx(rho[ys].sum(), abs=1e-12)


def test_hierarchical_rejects_bad_sizes_and_fields():
    with pytest.raises(ValueError, match="4\\*\\*n bonds"):
        core.minimal_band(np.ones(8), lattice="hierarchical")
    with pytest.raises(ValueError, match="flat array"):
        core.minimal_band(np.ones((4, 4)), lattice="hierarchical")
    with pytest.raises(ValueError, match="generation must be"):
        core.ModelConfig(lattice="hierarchical")
    with pytest.raises(ValueError, match="derived from generation"):
        core.ModelConfig(lattice="hierarchical", generation=3, lx=16)
    with pytest.raises(ValueError, match="only to lattice='hierarchical'"):
        core.ModelConfig(generation=3)


def test_hierarchical_model_follows_a_naive_rollout():
    cfg = core.ModelConfig(lattice="hierarchical", generation=3)
    assert (cfg.lx, cfg.ly, cfg.shape) == (8, 8, (64,))
    m = core.ShearModel(cfg, seed=3)
    rng = np.random.default_rng(3)
    rho = rng.random(64)
    prev = None
    for _ in range(60):
        ys, _ = brute_force_hier_band(rho)  # continuous values: no ties
        rec = m.step()
        np.testing.assert_array_equal(rec.band, ys)
        if prev is not None:
            assert rec.hamming == (8 - len(set(ys) & set(prev))) / 8
        prev = ys
        rho[ys] = rng.random(8)
    np.testing.assert_array_equal(m.rho, rho)


@pytest.mark.parametrize("dtype", ["float64", "float32", "uint16"])
def test_hierarchical_ensemble_invariants(dtype):
    cfg = core.ModelConfig(lattice="hierarchical", generation=4, dtype=dtype)
    r = core.run_ensemble(cfg, 2000, 4, seed=0, observables=("avrho", "band_density", "hamming"))
    av = r.raw("avrho")
    assert np.all(np.diff(av, axis=1) >= -1e-12)
    assert np.all((r.raw("hamming")[:, 1:] >= 0) & (r.raw("hamming")[:, 1:] <= 1))
    assert r.mean("avrho")[-1] > r.mean("avrho")[0] + 0.2
    m = core.ShearModel(cfg, seed=core.sample_seeds(0, 4)[2])
    m.run(2000)
    assert m.avrho == av[2, -1]


def test_hierarchical_rejects_observables_without_meaning():
    cfg = core.ModelConfig(lattice="hierarchical", generation=2)
    with pytest.raises(ValueError, match="not defined on the hierarchical"):
        core.run_ensemble(cfg, 10, 1, observables=("width",))
