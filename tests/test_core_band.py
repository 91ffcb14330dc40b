"""The band search against a naive twin and brute force; validity, ties, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from hypothesis_profiles import examples
from naive import (
    all_bands,
    band_cost,
    brute_force_band,
    is_valid_band,
    naive_band,
)

import core

LATTICES = [("site", "periodic"), ("site", "open"), ("tilted", "periodic"), ("tilted", "open")]


def _shape_ok(ly, lattice, boundary):
    return not (lattice == "tilted" and boundary == "periodic" and ly % 2)


@pytest.mark.parametrize("lattice,boundary", LATTICES)
def test_band_equals_brute_force_on_all_tiny_lattices(lattice, boundary):
    rng = np.random.default_rng(1)
    for ly in range(1, 6):
        if not _shape_ok(ly, lattice, boundary):
            continue
        for lx in range(1, 6):
            for _ in range(6):
                rho = rng.random((ly, lx))
                ys, cost = core.minimal_band(rho, lattice, boundary)
                ys_b, cost_b = brute_force_band(rho, lattice, boundary)
                np.testing.assert_array_equal(ys, ys_b)
                assert cost == cost_b  # both sum left to right in float64


@pytest.mark.parametrize("lattice,boundary", LATTICES)
def test_band_equals_naive_twin_on_larger_lattices(lattice, boundary):
    rng = np.random.default_rng(2)
    for ly, lx in [(8, 12), (16, 9), (10, 30), (3, 17), (2, 11)]:
        if not _shape_ok(ly, lattice, boundary):
            continue
        rho = rng.random((ly, lx))
        ys, cost = core.minimal_band(rho, lattice, boundary)
        ys_n, cost_n = naive_band(rho, lattice, boundary)
        np.testing.assert_array_equal(ys, ys_n)
        assert cost == pytest.approx(cost_n, rel=0, abs=1e-12)


@pytest.mark.parametrize("lattice,boundary", LATTICES)
def test_exact_ties_follow_the_documented_rule(lattice, boundary):
    """Dyadic values make every sum exact, so ties are real ties; the rule picks the band with
    the lexicographically smallest (ys[Lx-1], ..., ys[0])."""
    rng = np.random.default_rng(3)
    n_ties = 0
    for _ in range(300):
        ly = int(rng.integers(1, 6))
        if not _shape_ok(ly, lattice, boundary):
            ly += 1
        lx = int(rng.integers(1, 6))
        rho = rng.integers(0, 3, (ly, lx)) / 2.0
        ys, cost = core.minimal_band(rho, lattice, boundary)
        costs = [band_cost(rho, b) for b in all_bands(ly, lx, lattice, boundary)]
        n_ties += sum(c == cost for c in costs) > 1
        np.testing.assert_array_equal(ys, brute_force_band(rho, lattice, boundary)[0])
    assert n_ties > 50  # the test really exercised ties


@pytest.mark.parametrize("lattice,boundary", LATTICES)
def test_uniform_field_tie_is_the_all_zero_band_when_allowed(lattice, boundary):
    ly, lx = 6, 9
    ys, cost = core.minimal_band(np.full((ly, lx), 0.5), lattice, boundary)
    assert cost == 0.5 * lx
    # the smallest reversed sequence: ys[Lx-1] = 0, then the smallest row reachable backwards
    assert ys[-1] == 0
    np.testing.assert_array_equal(
        ys, brute_force_band(np.full((ly, lx), 0.5), lattice, boundary)[0]
    )


@st.composite
def _fields(draw):
    lattice, boundary = draw(st.sampled_from(LATTICES))
    ly = draw(st.integers(1, 6))
    if not _shape_ok(ly, lattice, boundary):
        ly += 1
    lx = draw(st.integers(1, 6))
    rho = draw(arrays(np.float64, (ly, lx), elements=st.floats(0, 1, allow_nan=False, width=64)))
    return rho, lattice, boundary


@settings(max_examples=examples(300), deadline=None)
@given(_fields())
def test_property_band_valid_cost_matches_and_none_cheaper(case):
    rho, lattice, boundary = case
    ly, lx = rho.shape
    ys, cost = core.minimal_band(rho, lattice, boundary)
    assert ys.shape == (lx,) and ys.dtype == np.int64
    assert is_valid_band(ys, ly, lattice, boundary)
    assert cost == band_cost(rho, ys)
    assert all(band_cost(rho, b) >= cost for b in all_bands(ly, lx, lattice, boundary))


def test_first_band_density_on_tilted_lattice_is_about_0_22():
    """The paper: e* ~ 0.22 on the tilted lattice at t = 0 (directed-polymer ground state)."""
    cfg = core.ModelConfig(lattice="tilted", lx=64, ly=64)
    dens = [core.ShearModel(cfg, seed=s).band_density for s in range(200)]
    m, sem = np.mean(dens), np.std(dens) / np.sqrt(len(dens))
    assert abs(m - 0.22) < 0.015, (m, sem)


def test_site_lattice_first_band_is_lower_than_tilted():
    """Three predecessors instead of two: the site lattice's ground state is cheaper."""
    site = np.mean(
        [core.ShearModel(core.ModelConfig(lx=64, ly=64), seed=s).band_density for s in range(50)]
    )
    assert 0.05 < site < 0.2


@pytest.mark.parametrize(
    "rho,match",
    [
        (np.ones(5), "2-D"),
        (np.ones((2, 2, 2)), "2-D"),
        (np.array([[0.5, np.nan]]), "finite"),
        (np.array([[0.5, np.inf]]), "finite"),
        (np.array([[0.5, -0.1]]), "non-negative"),
        (np.zeros((0, 3)), "Ly >= 1"),
        (np.array([["a", "b"]]), "real numbers"),
    ],
)
def test_minimal_band_rejects_bad_arrays(rho, match):
    with pytest.raises(ValueError, match=match):
        core.minimal_band(rho)


def test_minimal_band_rejects_bad_lattice_boundary_and_odd_periodic_tilted():
    with pytest.raises(ValueError, match="lattice must be one of"):
        core.minimal_band(np.ones((2, 2)), lattice="hexagonal")
    with pytest.raises(ValueError, match="boundary must be one of"):
        core.minimal_band(np.ones((2, 2)), boundary="twisted")
    with pytest.raises(ValueError, match="even number of rows"):
        core.minimal_band(np.ones((3, 2)), lattice="tilted")


def test_minimal_band_does_not_modify_input():
    rho = np.random.default_rng(0).random((5, 7))
    before = rho.copy()
    core.minimal_band(rho, "tilted", "open")
    np.testing.assert_array_equal(rho, before)
