"""Does an exact incremental recomputation of the band search pay? (It does not: see below.)

    python benchmarks/bench_incremental.py [--L 64 128 256] [--steps 2000]

After a refresh only the band's elements change, one per column. The forward costs
``C[x, y]`` can change only downstream of a changed cell, so an incremental programme keeps
the whole table ``C`` (8 bytes per site instead of two rolling rows) and, column by column,
recomputes only the interval of rows whose predecessors changed (plus the refreshed row),
then trims the interval to the rows whose cost really changed. It is exact: the bands are
asserted equal to the full programme's at every step. Site lattice, open rows (a periodic
interval would wrap; the measured fraction is what matters).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from numba import njit

import core
from core import kernels as K


@njit(cache=True)
def _cell(C, field, x, y, ly):
    best = C[x - 1, y]
    k = 0
    if y > 0 and C[x - 1, y - 1] <= best:
        best = C[x - 1, y - 1]
        k = -1
    if y + 1 < ly and C[x - 1, y + 1] < best:
        best = C[x - 1, y + 1]
        k = 1
    return field[x, y] + best, k


@njit(cache=True)
def full_table(field, C, bp):
    lx, ly = field.shape
    for y in range(ly):
        C[0, y] = field[0, y]
    for x in range(1, lx):
        for y in range(ly):
            C[x, y], bp[x, y] = _cell(C, field, x, y, ly)


@njit(cache=True)
def incremental(field, C, bp, band_old):
    """Update ``C``/``bp`` after the elements ``(x, band_old[x])`` changed; returns the number
    of cells recomputed."""
    lx, ly = field.shape
    y0 = band_old[0]
    changed_lo, changed_hi = y0, y0  # rows of column x - 1 whose C changed (hull)
    C[0, y0] = field[0, y0]
    work = 1
    for x in range(1, lx):
        lo, hi = ly, -1
        if changed_hi >= changed_lo:
            lo, hi = max(0, changed_lo - 1), min(ly - 1, changed_hi + 1)
        b = band_old[x]
        lo, hi = min(lo, b), max(hi, b)
        new_lo, new_hi = ly, -1
        for y in range(lo, hi + 1):
            v, k = _cell(C, field, x, y, ly)
            work += 1
            bp[x, y] = k
            if v != C[x, y]:  # only a changed cost propagates downstream
                C[x, y] = v
                new_lo = min(new_lo, y)
                new_hi = max(new_hi, y)
        changed_lo, changed_hi = new_lo, new_hi
    return work


@njit(cache=True)
def backtrack(C, bp, band):
    lx, ly = C.shape
    yb = 0
    for y in range(1, ly):
        if C[lx - 1, y] < C[lx - 1, yb]:
            yb = y
    band[lx - 1] = yb
    for x in range(lx - 1, 0, -1):
        band[x - 1] = band[x] + bp[x, band[x]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--L", type=int, nargs="+", default=[64, 128, 256])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument(
        "--age",
        type=float,
        nargs="+",
        default=[0, 100],
        help="start from fields aged t/L (0: the initial field)",
    )
    args = ap.parse_args()
    print(
        "| L | start t/L | steps | cells recomputed (mean fraction) | incremental ms/step | "
        "full kernel ms/step | ratio |"
    )
    print("|---|---|---|---|---|---|---|")
    for L, age in [(L, a) for L in args.L for a in args.age]:
        rng = np.random.default_rng(0)
        model = core.ShearModel(core.ModelConfig(lx=L, ly=L, boundary="open"), seed=0)
        model.run(int(age * L))
        field = np.array(model.rho.T, order="C")
        C = np.zeros((L, L))
        bp = np.zeros((L, L), np.int8)
        full_table(field, C, bp)
        band = np.zeros(L, np.int64)
        backtrack(C, bp, band)
        acc = np.zeros((2, L))
        bp2 = np.zeros((L, L), np.int8)
        ref = np.zeros(L, np.int64)
        fracs, t_inc, t_full = [], 0.0, 0.0
        incremental(field, C, bp, band)  # compile
        for _ in range(args.steps):
            old = band.copy()
            field[np.arange(L), old] = rng.random(L)
            t0 = time.perf_counter()
            work = incremental(field, C, bp, old)
            backtrack(C, bp, band)
            t1 = time.perf_counter()
            K.dp_band(field, K.SITE, False, bp2, acc, ref)
            t2 = time.perf_counter()
            t_inc += t1 - t0
            t_full += t2 - t1
            fracs.append(work / (L * L))
            assert np.array_equal(band, ref), "incremental band differs from the full search"
        print(
            f"| {L} | {age:g} | {args.steps} | {np.mean(fracs):.2f} | "
            f"{1e3 * t_inc / args.steps:.4f} | {1e3 * t_full / args.steps:.4f} | "
            f"{t_inc / t_full:.2f} |"
        )


if __name__ == "__main__":
    main()
