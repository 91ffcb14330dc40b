"""Every implementation of the band search follows the one stencil table, ``core.stencils``.

Each implementation is probed as a black box: on a field whose only zero-cost path goes from
row ``r`` of column ``x - 1`` to row ``y`` of column ``x``, the minimal band costs 0 exactly
when ``r`` is a predecessor of ``(x, y)`` in the table, else at least 1. Probed: the numba
band search ``dp_band`` (its hand-specialised, vectorised interior loops and its general
boundary path), the window search ``dp_tube``, the look-ahead of ``shear_env._lookahead``,
the torch dynamic programme of ``agents.features`` and the forward rule of ``tests/naive.py``;
every lattice, boundary, parity of ``x`` and of ``x + y``.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from naive import successors

from core import kernels as K
from core import stencils as S

CASES = list(itertools.product(("site", "tilted"), ("periodic", "open")))
XS = (1, 2, 3)  # the probed column: both parities of x, with and without columns before x - 1


def probe_field(x: int, y: int, r: int, ly: int) -> np.ndarray:
    """Kernel layout ``f[x, y]``, ``Lx = x + 1``: zeros before column ``x - 1``; column ``x -
    1`` is 1 but for row ``r``, column ``x`` is 1 but for row ``y``."""
    f = np.zeros((x + 1, ly))
    f[x - 1] = 1.0
    f[x - 1, r] = 0.0
    f[x] = 1.0
    f[x, y] = 0.0
    return f


def expected(lattice, boundary, x, y, r, ly) -> bool:
    return r in S.predecessors(x, y, ly, lattice, boundary == "periodic")


def test_the_table_itself():
    assert S.predecessor_offsets("site", 0) == S.predecessor_offsets("site", 1) == (-1, 0, 1)
    assert S.predecessor_offsets("tilted", 0) == (-1, 0)  # x + y even
    assert S.predecessor_offsets("tilted", 1) == (0, 1)  # x + y odd
    for s, p in itertools.product(range(2), range(2)):
        offs = S.PRED_OFFSETS[s, p]
        n = S.PRED_COUNT[s, p]
        assert np.all(np.diff(offs[:n]) > 0) and np.all(offs[n:] == offs[n - 1])
        assert 0 in offs  # every site has a predecessor
        assert [d for d in (-1, 0, 1) if S.IS_PRED[s, p, d + 1]] == list(offs[:n])
    assert not S.PRED_OFFSETS.flags.writeable and not S.IS_PRED.flags.writeable
    with pytest.raises(ValueError, match="lattice must be"):
        S.predecessor_offsets("hierarchical", 0)
    with pytest.raises(ValueError, match="parity must be"):
        S.predecessor_offsets("site", 2)


def test_the_kernels_predecessor_rule_is_the_table():
    for s, p, d in itertools.product(range(2), range(2), (-1, 0, 1)):
        assert K.not_a_predecessor(s, p, d) == (not S.IS_PRED[s, p, d + 1]), (s, p, d)
    assert S.missing_offset("tilted", 0) == 1 and S.missing_offset("tilted", 1) == -1
    with pytest.raises(ValueError, match="lacks 0 offsets"):
        S.missing_offset("site", 0)


@pytest.mark.parametrize("lattice,boundary", CASES)
def test_naive_forward_rule_agrees_with_the_table(lattice, boundary):
    ly = 6
    for x, y, r in itertools.product(range(1, 5), range(ly), range(ly)):
        fwd = y in successors(x - 1, r, ly, lattice, boundary)
        assert fwd == expected(lattice, boundary, x, y, r, ly), (x, y, r)


@pytest.mark.parametrize("ly", [6, 2])
@pytest.mark.parametrize("lattice,boundary", CASES)
def test_dp_band_follows_the_table(lattice, boundary, ly):
    # ly = 6: rows 1..4 take the specialised interior loop, rows 0 and 5 the general path;
    # ly = 2: every row takes the general path
    stencil, periodic = S.STENCIL_OF[lattice], boundary == "periodic"
    for x, y, r in itertools.product(XS, range(ly), range(ly)):
        f = probe_field(x, y, r, ly)
        bp = np.zeros(f.shape, np.int8)
        acc = np.zeros((2, ly))
        band = np.zeros(x + 1, np.int64)
        cost = K.dp_band(f, stencil, periodic, bp, acc, band)
        assert (cost == 0.0) == expected(lattice, boundary, x, y, r, ly), (x, y, r, cost)
        # and the band it returns is a path of the table
        for c in range(1, x + 1):
            assert band[c - 1] in S.predecessors(c, band[c], ly, lattice, periodic)


@pytest.mark.parametrize("lattice,boundary", CASES)
def test_dp_tube_follows_the_table(lattice, boundary):
    ly, w = 7, 3  # a tube of 2w + 1 = 7 rows around row 3 covers the lattice
    stencil, periodic = S.STENCIL_OF[lattice], boundary == "periodic"
    for x, y, r in itertools.product(XS, range(ly), range(ly)):
        f = probe_field(x, y, r, ly)
        bp = np.zeros(f.shape, np.int8)
        acc = np.zeros((2, ly))
        band = np.zeros(x + 1, np.int64)
        center = np.full(x + 1, 3, np.int64)
        cost = K.dp_tube(f, stencil, periodic, bp, acc, band, center, w)
        assert (cost == 0.0) == expected(lattice, boundary, x, y, r, ly), (x, y, r, cost)


@pytest.mark.parametrize("lattice,boundary", CASES)
def test_lookahead_follows_the_table(lattice, boundary):
    from shear_env import _lookahead as LA

    ly = 6
    stencil, periodic = S.STENCIL_OF[lattice], boundary == "periodic"
    q = np.array([1.0])  # the band's elements set to 1: they stay off every zero path
    for x, y, r in itertools.product(XS, range(ly), range(ly)):
        f = probe_field(x, y, r, ly)[None]
        band = np.full((1, x + 1), (r + 3) % ly, np.int64)  # 3 rows from r's predecessors
        band[0, x] = (y + 3) % ly
        out = np.zeros((1, 1))
        LA.lookahead_serial(f, band, q, stencil, periodic, 0, np.zeros((1, 2, ly, 1)), out)
        cost = out[0, 0] * (x + 1)
        assert (cost == 0.0) == expected(lattice, boundary, x, y, r, ly), (x, y, r, cost)


@pytest.mark.parametrize("lattice,boundary", CASES)
def test_torch_features_follow_the_table(lattice, boundary):
    torch = pytest.importorskip("torch")
    from agents.features import min_path_density

    ly = 6
    for x in XS:
        pairs = list(itertools.product(range(ly), range(ly)))
        rho = np.stack([probe_field(x, y, r, ly).T for y, r in pairs])  # (B, Ly, Lx)
        got = min_path_density(torch.tensor(rho), lattice, boundary).numpy() * (x + 1)
        want = [expected(lattice, boundary, x, y, r, ly) for y, r in pairs]
        np.testing.assert_array_equal(got == 0.0, want)
