"""Yardsticks and baselines for ``bench_core.py``: tuned reference DPs, NumPy and networkx.

Every band search here solves the problem of ``core.kernels.dp_band`` for the periodic
``site`` lattice (rows ``y-1, y, y+1`` in the next column, rows wrap, free band ends) and
returns the same band on fields without exact ties (the benchmark asserts it).

* ``ref_dp_*``: hand-tuned single-core numba programmes on a column-contiguous ``(Lx, Ly)``
  buffer with int8 back-pointers, branch-free selects and rolling accumulator rows; several
  formulations, the benchmark times all and takes the fastest at each size as the yardstick.
  ``make_ref_steps`` wraps one into a whole time step (refresh the band, find the next one)
  looped inside numba, so that no Python call is counted.
  ``ref_tilted_*``: the same for the periodic ``tilted`` lattice (even ``Ly``).
* ``numpy_band``: what a user would write with NumPy, vectorised over each column.
* ``networkx_graph`` / ``networkx_band``: the lattice as a weighted DAG with a source and a
  sink, searched with ``networkx.dijkstra_path``.

Run as a script (``python benchmarks/_reference.py --probe-512 L ...``) it times the ghost-cell
reference compiled with LLVM's default vector width against the same code compiled with
``-force-vector-width=8`` (512-bit vectors on AVX-512 CPUs). The option is process-wide, so
the benchmark runs this probe in a child process.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# ---------------------------------------------------------------------------------------------
# Tuned reference programmes (periodic site lattice).
# Signature: (field (Lx, Ly) float64 C-contiguous, bp int8 (Lx, Ly), scratch float64, band
# int64 (Lx,)) -> cost; ``scratch`` is ``(2, Ly + 2)`` (it fits every formulation).
# Back-pointer ``bp[x, y] = d``: the band's row in column ``x - 1`` is ``(y + d) mod Ly``.
# Ties: the smallest row among equal minima, as in core, except where a formulation says so.
# ---------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _backtrack(bp, last, band, ly):
    lx = band.shape[0]
    best = last[0]
    yb = 0
    for y in range(1, ly):
        if last[y] < best:
            best = last[y]
            yb = y
    band[lx - 1] = yb
    for x in range(lx - 1, 0, -1):
        r = band[x] + bp[x, band[x]]
        if r < 0:
            r += ly
        elif r >= ly:
            r -= ly
        band[x - 1] = r
    return best


@njit(cache=True, fastmath={"nnan", "ninf"}, boundscheck=False)
def ref_dp_padded(field, bp, scratch, band):
    """Ghost cells: the two rolling rows have ``Ly + 2`` entries, the wrapped neighbours copied
    to both ends before each column, so one branch-free body covers all ``Ly`` rows.

    (At the wrap, row ``Ly-1`` is seen before row 0, so an exact tie there would go the other
    way than in core; continuous fields have none.)
    """
    lx, ly = field.shape
    p = scratch[0]
    q = scratch[1]
    col = field[0]
    for y in range(ly):
        p[y + 1] = col[y]
    for x in range(1, lx):
        col = field[x]
        b = bp[x]
        p[0] = p[ly]
        p[ly + 1] = p[1]
        for y in range(ly):
            lo = p[y]
            mid = p[y + 1]
            hi = p[y + 2]
            lt = mid < lo
            m = mid if lt else lo
            lt2 = hi < m
            m = hi if lt2 else m
            q[y + 1] = col[y] + m
            b[y] = np.int8(lt2) - np.int8(not (lt or lt2))
        p, q = q, p
    return _backtrack(bp, p[1 : ly + 1], band, ly)


@njit(cache=True, fastmath={"nnan", "ninf"}, boundscheck=False)
def ref_dp_parity(field, bp, scratch, band):
    """Ghost cells as ``ref_dp_padded``; the rolling rows are picked by the column's parity
    (``scratch[(x-1) & 1]``) instead of swapped."""
    lx, ly = field.shape
    col = field[0]
    for y in range(ly):
        scratch[0, y + 1] = col[y]
    for x in range(1, lx):
        s = (x - 1) & 1
        p = scratch[s]
        q = scratch[1 - s]
        col = field[x]
        b = bp[x]
        p[0] = p[ly]
        p[ly + 1] = p[1]
        for y in range(ly):
            lo = p[y]
            mid = p[y + 1]
            hi = p[y + 2]
            lt = mid < lo
            m = mid if lt else lo
            lt2 = hi < m
            m = hi if lt2 else m
            q[y + 1] = col[y] + m
            b[y] = np.int8(lt2) - np.int8(not (lt or lt2))
    p = scratch[(lx - 1) & 1]
    return _backtrack(bp, p[1 : ly + 1], band, ly)


@njit(cache=True, fastmath={"nnan", "ninf"}, boundscheck=False)
def ref_dp_mineq(field, bp, scratch, band):
    """Ghost cells; the minimum with ``min`` (a packed min instruction) and the back-pointer from
    equalities with it (``y-1`` first, then ``y``, then ``y+1``: the smallest row wins)."""
    lx, ly = field.shape
    p = scratch[0]
    q = scratch[1]
    col = field[0]
    for y in range(ly):
        p[y + 1] = col[y]
    for x in range(1, lx):
        col = field[x]
        b = bp[x]
        p[0] = p[ly]
        p[ly + 1] = p[1]
        for y in range(ly):
            lo = p[y]
            mid = p[y + 1]
            hi = p[y + 2]
            m = min(lo, min(mid, hi))
            q[y + 1] = col[y] + m
            is_lo = lo == m
            b[y] = np.int8(hi == m and not (is_lo or mid == m)) - np.int8(is_lo)
        p, q = q, p
    return _backtrack(bp, p[1 : ly + 1], band, ly)


@njit(cache=True, fastmath={"nnan", "ninf"}, boundscheck=False)
def ref_dp_inplace(field, bp, scratch, band):
    """One accumulator row updated in place; the old value of row ``y-1`` rides in a scalar."""
    lx, ly = field.shape
    p = scratch[0]
    col = field[0]
    for y in range(ly):
        p[y] = col[y]
    for x in range(1, lx):
        col = field[x]
        b = bp[x]
        first = p[0]
        lo = p[ly - 1]
        for y in range(ly):
            mid = p[y]
            hi = p[y + 1] if y + 1 < ly else first
            lt = mid < lo
            m = mid if lt else lo
            lt2 = hi < m
            m = hi if lt2 else m
            p[y] = col[y] + m
            b[y] = np.int8(lt2) - np.int8(not (lt or lt2))
            lo = mid
    return _backtrack(bp, p[:ly], band, ly)


REFERENCES = {
    "padded": ref_dp_padded,
    "parity": ref_dp_parity,
    "mineq": ref_dp_mineq,
    "inplace": ref_dp_inplace,
}


# Periodic tilted lattice (even Ly): cell (x, y) with (x + y) odd continues from rows {y, y+1}
# of column x - 1, with (x + y) even from rows {y-1, y} (the parity rule of docs/model.md).


@njit(cache=True, fastmath={"nnan", "ninf"}, boundscheck=False)
def ref_tilted_padded(field, bp, scratch, band):
    """Ghost cells; each row selects its two candidates by parity (one body for all rows).
    (At the wrap an exact tie would go to row ``Ly-1`` rather than row 0.)"""
    lx, ly = field.shape
    p = scratch[0]
    q = scratch[1]
    col = field[0]
    for y in range(ly):
        p[y + 1] = col[y]
    for x in range(1, lx):
        col = field[x]
        b = bp[x]
        p[0] = p[ly]
        p[ly + 1] = p[1]
        for y in range(ly):
            odd = ((x + y) & 1) == 1
            lo = p[y + 1] if odd else p[y]  # row y (odd) or y - 1 (even)
            hi = p[y + 2] if odd else p[y + 1]  # row y + 1 (odd) or y (even)
            lt = hi < lo
            q[y + 1] = col[y] + (hi if lt else lo)
            b[y] = np.int8(lt) - np.int8(not odd)
        p, q = q, p
    return _backtrack(bp, p[1 : ly + 1], band, ly)


@njit(cache=True, fastmath={"nnan", "ninf"}, boundscheck=False)
def ref_tilted_pairs(field, bp, scratch, band):
    """Ghost cells; rows in (even, odd) pairs with one loop per column parity, so every load
    has a constant offset and no select."""
    lx, ly = field.shape
    p = scratch[0]
    q = scratch[1]
    col = field[0]
    for y in range(ly):
        p[y + 1] = col[y]
    for x in range(1, lx):
        col = field[x]
        b = bp[x]
        p[0] = p[ly]
        p[ly + 1] = p[1]
        if x & 1:  # row 2h: (x + y) odd, candidates rows {y, y+1}; row 2h+1: even, {y-1, y}
            for h in range(ly // 2):
                y0 = 2 * h
                a0 = p[y0 + 1]
                c0 = p[y0 + 2]
                a1 = p[y0 + 1]
                c1 = p[y0 + 2]
                l0 = c0 < a0
                l1 = c1 < a1
                q[y0 + 1] = col[y0] + (c0 if l0 else a0)
                q[y0 + 2] = col[y0 + 1] + (c1 if l1 else a1)
                b[y0] = np.int8(l0)
                b[y0 + 1] = np.int8(l1) - np.int8(1)
        else:  # row 2h: even, candidates {y-1, y}; row 2h+1: odd, {y, y+1}
            for h in range(ly // 2):
                y0 = 2 * h
                a0 = p[y0]
                c0 = p[y0 + 1]
                a1 = p[y0 + 2]
                c1 = p[y0 + 3]
                l0 = c0 < a0
                l1 = c1 < a1
                q[y0 + 1] = col[y0] + (c0 if l0 else a0)
                q[y0 + 2] = col[y0 + 1] + (c1 if l1 else a1)
                b[y0] = np.int8(l0) - np.int8(1)
                b[y0 + 1] = np.int8(l1)
        p, q = q, p
    return _backtrack(bp, p[1 : ly + 1], band, ly)


TILTED_REFERENCES = {
    "padded": ref_tilted_padded,
    "pairs": ref_tilted_pairs,
}


def make_ref_steps(dp):
    """``steps(field, band, bp, scratch, u) -> cost``: ``u.shape[0]`` whole time steps of the
    paper's model (refresh every band element from ``U[0, 1]`` as ``u[k, x]``, then find the
    next band with ``dp``), looped inside numba. The starting ``band`` must be the minimal band
    of ``field``."""

    @njit(fastmath={"nnan", "ninf"}, boundscheck=False)
    def steps(field, band, bp, scratch, u):
        cost = 0.0
        for k in range(u.shape[0]):
            uk = u[k]
            for x in range(field.shape[0]):
                field[x, band[x]] = uk[x]
            cost = dp(field, bp, scratch, band)
        return cost

    return steps


# ---------------------------------------------------------------------------------------------
# Baselines a user might write: NumPy vectorised per column, networkx shortest path.
# Both take the public array ``rho`` of shape (Ly, Lx).
# ---------------------------------------------------------------------------------------------


def numpy_band(rho: np.ndarray) -> tuple[np.ndarray, float]:
    """Minimal band of the periodic site lattice, one NumPy vector operation per column."""
    ly, lx = rho.shape
    acc = rho[:, 0].astype(np.float64)
    bp = np.zeros((lx, ly), np.int8)
    rows = np.arange(ly)
    for x in range(1, lx):
        cand = np.stack((np.roll(acc, 1), acc, np.roll(acc, -1)))  # prev[y-1], prev[y], prev[y+1]
        k = np.argmin(cand, axis=0)
        bp[x] = k - 1
        acc = rho[:, x] + cand[k, rows]
    band = np.empty(lx, np.int64)
    band[-1] = np.argmin(acc)
    for x in range(lx - 1, 0, -1):
        band[x - 1] = (band[x] + bp[x, band[x]]) % ly
    return band, float(acc[band[-1]])


def networkx_graph(rho: np.ndarray):
    """The periodic site lattice as a weighted ``networkx.DiGraph``: nodes ``(x, y)``, a source
    ``"s"`` and a sink ``"t"``; an edge into ``(x, y)`` weighs ``rho[y, x]``."""
    import networkx as nx

    ly, lx = rho.shape
    g = nx.DiGraph()
    edges = [("s", (0, y), float(rho[y, 0])) for y in range(ly)]
    for x in range(lx - 1):
        nxt = rho[:, x + 1]
        for y in range(ly):
            for d in (-1, 0, 1):
                r = (y + d) % ly
                edges.append(((x, y), (x + 1, r), float(nxt[r])))
    edges.extend(((lx - 1, y), "t", 0.0) for y in range(ly))
    g.add_weighted_edges_from(edges)
    return g


def networkx_band(g, lx: int) -> np.ndarray:
    """The band from ``networkx.dijkstra_path`` between the source and the sink."""
    import networkx as nx

    path = nx.dijkstra_path(g, "s", "t", weight="weight")
    band = np.array([node[1] for node in path[1:-1]], np.int64)
    assert band.shape == (lx,)
    return band


# ---------------------------------------------------------------------------------------------
# The 512-bit probe (child process; see the module docstring).
# ---------------------------------------------------------------------------------------------


def _probe_512(sizes: list[int], rounds: int, min_time: float) -> dict:
    """Ghost-cell site reference steps compiled twice in this process, with LLVM's default
    vector width and then with ``-force-vector-width=8``; timed interleaved, best of rounds.
    Returns ``{L: {"default": s, "512bit": s}}`` in seconds per step."""
    import time

    import llvmlite.binding as llvm

    flags = {"fastmath": {"nnan", "ninf"}, "boundscheck": False}
    dp_default = njit(**flags)(ref_dp_padded.py_func)
    dp_wide = njit(**flags)(ref_dp_padded.py_func)
    variants = {"default": make_ref_steps(dp_default), "512bit": make_ref_steps(dp_wide)}
    rng = np.random.default_rng(7)
    L0 = sizes[0]
    args0 = (rng.random((L0, L0)), np.zeros(L0, np.int64), np.zeros((L0, L0), np.int8))
    variants["default"](*args0, np.zeros((2, L0 + 2)), rng.random((1, L0)))  # compile now
    llvm.set_option("bench", "-force-vector-width=8")  # affects what is compiled from here on
    variants["512bit"](*args0, np.zeros((2, L0 + 2)), rng.random((1, L0)))
    out = {}
    for L in sizes:
        rho = rng.random((L, L))
        expect, _ = numpy_band(rho)
        n = max(1, int(1e6 // (L * L)))
        u = rng.random((n, L))
        state = {}
        for name in variants:
            field = np.ascontiguousarray(rho.T)
            bp = np.zeros((L, L), np.int8)
            scratch = np.zeros((2, L + 2))
            band = np.zeros(L, np.int64)
            (dp_default if name == "default" else dp_wide)(field, bp, scratch, band)
            if not np.array_equal(band, expect):
                raise AssertionError(f"{name} reference disagrees with numpy_band at L={L}")
            state[name] = (field, band, bp, scratch, u)
        best = {name: float("inf") for name in variants}
        for _ in range(rounds):
            for name, steps in variants.items():
                reps = 0
                t0 = time.perf_counter()
                while True:
                    steps(*state[name])
                    reps += n
                    dt = time.perf_counter() - t0
                    if dt >= min_time:
                        break
                best[name] = min(best[name], dt / reps)
        out[str(L)] = best
    return out


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--probe-512", type=int, nargs="+", required=True, metavar="L")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--min-time", type=float, default=0.02)
    args = ap.parse_args()
    print(json.dumps(_probe_512(args.probe_512, args.rounds, args.min_time)))
