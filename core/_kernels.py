"""Numba kernels: the band search (dynamic programme), the refresh, and in-kernel observables.

Layout: a field is stored column-contiguous, ``buf[x, y]`` with shape ``(Lx, Ly)`` (the public
array is ``buf.T``), so the column-by-column programme reads and writes contiguous memory.
Back-pointers are int8 offsets ``d`` in ``{-1, 0, 1}``: the band's row in column ``x - 1`` is
``(y + d) mod Ly``.

Tie rule (identical in every kernel and precision): among bands of equal cost the band whose
row sequence read from the last column backwards, ``(ys[Lx-1], ys[Lx-2], ..., ys[0])``, is
lexicographically smallest. The programme realises it by taking the smallest row index among
equal minima, both for the end row and for every predecessor.

Kernels are plain functions of arrays (no Python objects), generic over the field's dtype
(numba compiles one specialisation per dtype) and cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

SITE = 0
TILTED = 1

# Column indices of the recorded scalar observables in ``rec_scalars[i, k, :]``.
REC_AVRHO, REC_BAND_DENSITY, REC_HAMMING, REC_WIDTH = 0, 1, 2, 3
N_REC_SCALARS = 4


@njit(cache=True, inline="always")
def _best_pred(prev, x, y, ly, stencil, periodic):
    """Best predecessor of cell ``(x, y)`` in column ``x - 1``: (value, offset).

    The general (slow) path, used for boundary rows and tiny lattices.
    """
    best_row = -1
    best_val = prev[0]
    best_off = 0
    odd = (x + y) & 1
    for d in range(-1, 2):
        if stencil == TILTED:
            # Receiving cell with (x + y) odd is reached from rows {y, y+1}; even from {y-1, y}.
            if odd and d == -1:
                continue
            if (not odd) and d == 1:
                continue
        r = y + d
        if r < 0 or r >= ly:
            if not periodic:
                continue
            r = (r + ly) % ly
        v = prev[r]
        if best_row < 0 or v < best_val or (v == best_val and r < best_row):
            best_row = r
            best_val = v
            best_off = d
    return best_val, best_off


@njit(cache=True, fastmath={"nnan", "ninf"})
def dp_band(field, stencil, periodic, bp, acc, band):
    """Minimal band of ``field`` (shape ``(Lx, Ly)``, finite); writes ``band``, returns the cost.

    ``bp`` (int8, ``(Lx, Ly)``) and ``acc`` (``(2, Ly)``, the accumulation dtype) are scratch.
    The interior loop is written branch-free (selects, candidates in increasing row order,
    strict '<' so the smallest row wins ties) so that LLVM vectorises it.
    """
    lx, ly = field.shape
    a0 = acc[0]
    a1 = acc[1]
    col = field[0]
    for y in range(ly):
        a0[y] = col[y]
    prev = a0
    for x in range(1, lx):
        col = field[x]
        b = bp[x]
        if x & 1:
            prev = a0
            cur = a1
        else:
            prev = a1
            cur = a0
        if ly <= 2:
            for y in range(ly):
                m, k = _best_pred(prev, x, y, ly, stencil, periodic)
                cur[y] = col[y] + m
                b[y] = k
            continue
        n = ly - 2
        if stencil == SITE:
            for j in range(n):  # row y = j + 1
                lo = prev[j]
                mid = prev[j + 1]
                hi = prev[j + 2]
                lt = mid < lo
                m = mid if lt else lo
                lt2 = hi < m
                m = hi if lt2 else m
                cur[j + 1] = col[j + 1] + m
                b[j + 1] = np.int8(lt2) - np.int8(not (lt or lt2))
        else:
            par = x & 1
            for j in range(n):
                odd = ((j + par) & 1) == 0  # (x + y) odd for row y = j + 1: rows {y, y+1}
                lo = prev[j + 1] if odd else prev[j]
                hi = prev[j + 2] if odd else prev[j + 1]
                lt = hi < lo
                cur[j + 1] = col[j + 1] + (hi if lt else lo)
                b[j + 1] = np.int8(lt) - np.int8(not odd)
        m, k = _best_pred(prev, x, 0, ly, stencil, periodic)
        cur[0] = col[0] + m
        b[0] = k
        m, k = _best_pred(prev, x, ly - 1, ly, stencil, periodic)
        cur[ly - 1] = col[ly - 1] + m
        b[ly - 1] = k
    prev = a1 if (lx - 1) & 1 else a0
    best = prev[0]
    yb = 0
    for y in range(1, ly):
        if prev[y] < best:
            best = prev[y]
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


@njit(cache=True)
def band_width(band, ly, periodic):
    """Standard deviation of the band's rows over x, periodic jumps unwrapped."""
    lx = band.shape[0]
    pos = float(band[0])
    s = pos
    s2 = pos * pos
    half = ly / 2.0
    for x in range(1, lx):
        d = float(band[x] - band[x - 1])
        if periodic:
            if d > half:
                d -= ly
            elif d < -half:
                d += ly
        pos += d
        s += pos
        s2 += pos * pos
    mean = s / lx
    var = s2 / lx - mean * mean
    return np.sqrt(var) if var > 0.0 else 0.0


@njit(cache=True)
def field_sum(field):
    s = 0.0
    c = 0.0
    for x in range(field.shape[0]):
        for y in range(field.shape[1]):
            s, c = _neumaier(s, c, float(field[x, y]))
    return s, c


@njit(cache=True, inline="always")
def _neumaier(s, c, v):
    t = s + v
    if abs(s) >= abs(v):
        c += (s - t) + v
    else:
        c += (v - t) + s
    return t, c


@njit(cache=True)
def _advance_one(
    i,
    nsteps,
    fields,
    bands,
    prevs,
    costs,
    totals,
    ts,
    hams,
    u,
    ab,
    stencil,
    periodic,
    bp,
    acc,
    x0,
    act,
    rec_times,
    rec_ptr,
    want_width,
    rec_scalars,
    rec_act,
    snap_times,
    snap_ptr,
    snap_fields,
    snap_bands,
    win_edges,
    win_ptr,
    hist,
):
    """Advance sample ``i`` by ``nsteps`` steps; record observables at the requested times.

    Each iteration first records what time ``t`` asks for (idempotent, pointer-guarded, so the
    final time can be recorded too), then refreshes the band ``P*_t`` and finds ``P*_{t+1}``.
    Disabled observables are passed as empty arrays.
    """
    field = fields[i]
    band = bands[i]
    prev = prevs[i]
    lx, ly = field.shape
    n_free = lx * ly - lx
    for k in range(nsteps + 1):
        t = ts[i]
        # --- record observables of time t (band P*_t on the field after t refreshes)
        rp = rec_ptr[i]
        if rp < rec_times.shape[0] and rec_times[rp] == t:
            tot = totals[i, 0] + totals[i, 1]
            rec_scalars[i, rp, REC_AVRHO] = (tot - costs[i]) / n_free if n_free > 0 else np.nan
            rec_scalars[i, rp, REC_BAND_DENSITY] = costs[i] / lx
            rec_scalars[i, rp, REC_HAMMING] = hams[i] / lx if hams[i] >= 0 else np.nan
            if want_width:
                rec_scalars[i, rp, REC_WIDTH] = band_width(band, ly, periodic)
            if rec_act.shape[0] > 0:
                for y in range(ly):
                    rec_act[i, rp, y] = act[i, y]
            rec_ptr[i] = rp + 1
        sp = snap_ptr[i]
        if sp < snap_times.shape[0] and snap_times[sp] == t:
            snap_fields[i, sp] = field
            snap_bands[i, sp] = band
            snap_ptr[i] = sp + 1
        if k == nsteps:
            break
        # --- per-step accumulations
        if act.shape[0] > 0:
            act[i, band[x0]] += 1
        # --- refresh P*_t from U[a, b]
        j = k if ab.shape[1] > 1 else 0
        a = ab[i, j, 0]
        width = ab[i, j, 1] - a
        s_new = 0.0
        for x in range(lx):
            field[x, band[x]] = a + width * u[i, k, x]
            s_new += float(field[x, band[x]])  # the value as stored, in the field's dtype
        s, c = _neumaier(totals[i, 0], totals[i, 1], s_new)
        s, c = _neumaier(s, c, -float(costs[i]))
        totals[i, 0] = s
        totals[i, 1] = c
        # --- find P*_{t+1}
        for x in range(lx):
            prev[x] = band[x]
        costs[i] = dp_band(field, stencil, periodic, bp[i], acc[i], band)
        d = 0
        for x in range(lx):
            if prev[x] != band[x]:
                d += 1
        hams[i] = d
        ts[i] = t + 1
        if hist.shape[0] > 0:  # d of time t + 1, counted once, in the window holding t + 1
            w = win_ptr[i]
            while w < win_edges.shape[0] - 1 and t + 1 >= win_edges[w + 1]:
                w += 1
            win_ptr[i] = w
            if w < win_edges.shape[0] - 1 and t + 1 >= win_edges[w]:
                hist[i, w, d] += 1


@njit(cache=True, parallel=True)
def advance_parallel(
    nsteps,
    fields,
    bands,
    prevs,
    costs,
    totals,
    ts,
    hams,
    u,
    ab,
    stencil,
    periodic,
    bp,
    acc,
    x0,
    act,
    rec_times,
    rec_ptr,
    want_width,
    rec_scalars,
    rec_act,
    snap_times,
    snap_ptr,
    snap_fields,
    snap_bands,
    win_edges,
    win_ptr,
    hist,
):
    """``_advance_one`` for every sample, samples spread over the cores."""
    for i in prange(fields.shape[0]):
        _advance_one(
            i,
            nsteps,
            fields,
            bands,
            prevs,
            costs,
            totals,
            ts,
            hams,
            u,
            ab,
            stencil,
            periodic,
            bp,
            acc,
            x0,
            act,
            rec_times,
            rec_ptr,
            want_width,
            rec_scalars,
            rec_act,
            snap_times,
            snap_ptr,
            snap_fields,
            snap_bands,
            win_edges,
            win_ptr,
            hist,
        )


@njit(cache=True)
def advance_serial(
    nsteps,
    fields,
    bands,
    prevs,
    costs,
    totals,
    ts,
    hams,
    u,
    ab,
    stencil,
    periodic,
    bp,
    acc,
    x0,
    act,
    rec_times,
    rec_ptr,
    want_width,
    rec_scalars,
    rec_act,
    snap_times,
    snap_ptr,
    snap_fields,
    snap_bands,
    win_edges,
    win_ptr,
    hist,
):
    """``_advance_one`` for every sample on the calling thread (no thread start-up cost)."""
    for i in range(fields.shape[0]):
        _advance_one(
            i,
            nsteps,
            fields,
            bands,
            prevs,
            costs,
            totals,
            ts,
            hams,
            u,
            ab,
            stencil,
            periodic,
            bp,
            acc,
            x0,
            act,
            rec_times,
            rec_ptr,
            want_width,
            rec_scalars,
            rec_act,
            snap_times,
            snap_ptr,
            snap_fields,
            snap_bands,
            win_edges,
            win_ptr,
            hist,
        )
