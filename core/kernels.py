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

Tables read from elsewhere: the stencil (which rows of column ``x - 1`` lead to ``(x, y)``) is
``core.stencils`` (``dp_band``'s vectorised interior loops are specialisations of it, held to
it by ``tests/test_stencil.py``); the observables and the recording buffers are
``core.observables`` (the buffers arrive as one ``RecordingBuffers`` NamedTuple).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .observables import N_REC_SCALARS, RecordingBuffers, scalar_column
from .stencils import HIERARCHICAL, SITE, TILTED, missing_offset

# Column indices of the recorded scalar observables in ``rec_scalars[i, k, :]`` (the order of
# ``core.observables.SCALARS``).
REC_AVRHO = scalar_column("avrho")
REC_BAND_DENSITY = scalar_column("band_density")
REC_HAMMING = scalar_column("hamming")
REC_WIDTH = scalar_column("width")


# The offsets the tilted stencil lacks, by parity, from the table ``core.stencils`` (numba
# freezes them into the kernels as constants: the same machine code as literals).
_TILTED_MISSING_EVEN = missing_offset("tilted", 0)
_TILTED_MISSING_ODD = missing_offset("tilted", 1)


@njit(cache=True, inline="always")
def not_a_predecessor(stencil, odd, d):
    """Whether row ``y + d`` of column ``x - 1`` does NOT lead to cell ``(x, y)``, ``odd = (x + y)
    & 1``, ``d`` in {-1, 0, 1}: ``core.stencils``' table (the site stencil has every ``d``)."""
    return stencil == TILTED and d == (_TILTED_MISSING_ODD if odd else _TILTED_MISSING_EVEN)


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
        if not_a_predecessor(stencil, odd, d):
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
        prev, cur = (a0, a1) if x & 1 else (a1, a0)  # the two columns' buffers, in turn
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
def dp_hier(flat, choice, buf, band):
    """Minimal band of the diamond hierarchical lattice of generation ``n`` (``4**n`` bonds).

    ``flat``: the bonds; generation ``k`` is the concatenation ``[A, B, C, D]`` of four
    generation-``(k-1)`` blocks, branch one is ``A`` then ``B`` in series, branch two ``C``
    then ``D``; ties go to branch one. ``choice`` (int8, ``>= 4**n / 3``) and ``buf``
    (``>= 4**(n-1)``, the accumulation dtype) are scratch. Writes the ``2**n`` bond indices of
    the band into ``band`` in increasing order (which is also their order in series) and
    returns its cost.
    """
    m = flat.shape[0]
    nb = band.shape[0]
    if m == 1:
        band[0] = 0
        return flat[0] + 0 * buf[0]
    size = m // 4
    for j in range(size):
        s1 = flat[4 * j] + flat[4 * j + 1]
        s2 = flat[4 * j + 2] + flat[4 * j + 3]
        lt = s2 < s1
        buf[j] = s2 if lt else s1
        choice[j] = lt
    off = size
    while size > 1:
        size //= 4
        for j in range(size):
            s1 = buf[4 * j] + buf[4 * j + 1]
            s2 = buf[4 * j + 2] + buf[4 * j + 3]
            lt = s2 < s1
            buf[j] = s2 if lt else s1
            choice[off + j] = lt
        off += size
    # top-down: expand the chosen branch of every node, level by level, in place
    band[0] = 0
    count = 1
    width = 1  # nodes on the current level
    off -= 1  # offset of the top level (one node)
    while count < nb:
        for q in range(count - 1, -1, -1):
            j = band[q]
            c = choice[off + j]
            band[2 * q] = 4 * j + 2 * c
            band[2 * q + 1] = 4 * j + 2 * c + 1
        count *= 2
        width *= 4
        off -= width
    return buf[0]


@njit(cache=True)
def band_sum(flat, band, ly, hier):
    """The band's density sum in float64, summed left to right (exact for integer fields).

    ``flat`` is the field's flat buffer: element ``(x, y)`` of a 2-D lattice sits at
    ``x * ly + y``; a hierarchical band holds flat bond indices.
    """
    s = 0.0
    for x in range(band.shape[0]):
        s += float(flat[band[x] if hier else x * ly + band[x]])
    return s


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


@njit(cache=True, inline="always")
def avrho_of(total, comp, cost, n_free, inv):
    """The mean density off the band from the compensated field sum ``total + comp``, the band's
    sum ``cost`` and ``n_free = Lx * Ly - Lx`` (NaN when 0); ``inv = 1 / levels`` (1 for float
    fields).

    Clamped to ``[0, 1]``, where every density lies: a field of densities 1 (refresh
    ``(1, 1)``) would otherwise read ``1.0000000000000002`` from the sum's last rounding. The
    clamp changes nothing inside ``[0, 1]``, so every other value is bit for bit the plain
    ``(total + comp - cost) / n_free * inv``.
    """
    if n_free <= 0:
        return np.nan
    v = (total + comp - cost) / n_free * inv
    if v > 1.0:
        return 1.0
    if v < 0.0:
        return 0.0
    return v


@njit(cache=True, inline="always")
def band_density_of(cost, lx, inv):
    """The band's mean density from its sum ``cost`` (grid units times ``inv = 1 / levels``)."""
    return cost / lx * inv


@njit(cache=True, inline="always")
def hamming_of(d, lx):
    """The normalised Hamming distance ``d / Lx`` of the last step; NaN when undefined (``d <
    0``, at t = 0)."""
    return d / lx if d >= 0 else np.nan


# The state arrays of a batch in the order of the ``lattices`` tuple every advance kernel
# takes (``BatchState.lattices``, see ``advance_one``). Not ``core.config``'s lattice kinds.
STATE_ARRAYS = ("fields", "bands", "prevs", "costs", "totals", "ts", "hams", "bp", "acc")
# The fields of the recording argument, a ``core.observables.RecordingBuffers``.
RECORDING = RecordingBuffers._fields

# Layout of the int64 ``params`` vector every advance kernel takes.
P_STENCIL, P_PERIODIC, P_LEVELS, P_SEARCH, P_WINDOW, P_EXACT_EVERY, P_X0, P_WIDTH = range(8)
N_PARAMS = 8
SEARCH_EXACT = 0
SEARCH_WINDOW = 1


@njit(cache=True, inline="always")
def _wrap(r, ly):
    """``r mod ly`` for ``-ly <= r < 2 ly`` without a division."""
    if r < 0:
        return r + ly
    if r >= ly:
        return r - ly
    return r


@njit(cache=True)
def dp_tube(field, stencil, periodic, bp, acc, band, center, w):
    """Minimal band restricted to the tube of rows ``center[x] - w ... center[x] + w``.

    The approximate ``search="window"`` mode: ``O(Lx * (2w + 1))`` instead of ``O(Lx * Ly)``.
    Same tie rule as ``dp_band`` (smallest row index among equal minima). Needs
    ``2w + 1 <= Ly``; uses the first ``2w + 1`` entries of each ``bp`` column and ``acc`` row
    (``bp == -128`` marks cells outside an open lattice). A cell's offset in its column's tube
    is ``(row - base) mod Ly`` with ``base = center[x] - w``, so a periodic tube may cross the
    wrap. ``band`` must not alias ``center``.
    """
    lx, ly = field.shape
    nw = 2 * w + 1
    a0 = acc[0]
    a1 = acc[1]
    base_prev = center[0] - w
    for o in range(nw):
        r = base_prev + o
        if r < 0 or r >= ly:
            if not periodic:
                bp[0, o] = -128
                continue
            r = _wrap(r, ly)
        a0[o] = field[0, r]
        bp[0, o] = 0
    for x in range(1, lx):
        base = center[x] - w
        prev, cur = (a0, a1) if x & 1 else (a1, a0)  # the two columns' buffers, in turn
        # the tube moves by dc in {-1, 0, 1} rows (its centre is a band): row r + d of the
        # previous column sits at offset o + d - dc there, no modular arithmetic per cell
        dc = _wrap(base - base_prev + ly, ly) if periodic else base - base_prev
        if dc > 1:
            dc -= ly
        for o in range(nw):
            r = base + o
            if r < 0 or r >= ly:
                if not periodic:
                    bp[x, o] = -128
                    continue
                r = _wrap(r, ly)
            odd = (x + r) & 1
            best_row = -1
            best_val = prev[0]
            best_d = 0
            for d in range(-1, 2):
                if not_a_predecessor(stencil, odd, d):
                    continue
                op = o + d + dc  # (rr - base_prev) mod ly, for a tube that may wrap onto itself
                if op < 0:
                    op += ly
                elif op >= ly:
                    op -= ly
                if op >= nw:
                    continue
                rr = r + d
                if rr < 0 or rr >= ly:
                    if not periodic:
                        continue
                    rr = _wrap(rr, ly)
                if bp[x - 1, op] == -128:  # outside an open lattice, or unreachable
                    continue
                v = prev[op]
                if best_row < 0 or v < best_val or (v == best_val and rr < best_row):
                    best_row = rr
                    best_val = v
                    best_d = d
            if best_row < 0:
                bp[x, o] = -128
                continue
            cur[o] = field[x, r] + best_val
            bp[x, o] = best_d
        base_prev = base
    last = a1 if (lx - 1) & 1 else a0
    best_o = -1
    best_row = -1
    best = last[0]
    for o in range(nw):
        if bp[lx - 1, o] == -128:
            continue
        r = _wrap(base_prev + o, ly)
        v = last[o]
        if best_o < 0 or v < best or (v == best and r < best_row):
            best_o = o
            best_row = r
            best = v
    r = best_row
    band[lx - 1] = r
    for x in range(lx - 1, 0, -1):
        o = _wrap(r - (center[x] - w), ly)
        r = _wrap(r + bp[x, o], ly)
        band[x - 1] = r
    return best


@njit(cache=True)
def advance_one(i, nsteps, lattices, u, ab, params, rec):
    """Advance sample ``i`` by ``nsteps`` steps; record observables at the requested times.

    Each iteration first records what time ``t`` asks for (idempotent, pointer-guarded, so the
    final time can be recorded too), then refreshes the band ``P*_t`` and finds ``P*_{t+1}``.
    Disabled observables are passed as empty arrays. Integer fields (``levels > 0``) hold
    ``k`` for the density ``k / levels``; ``ab`` then holds the grid range ``(ka, kb)``.

    Parameters
    ----------
    i : int
        The lattice (row of every array) to advance.
    nsteps : int
        Steps to take; the observables of the final time are recorded too.
    lattices : tuple
        The state of the batch, ``STATE_ARRAYS`` in order (``BatchState.lattices``): ``fields``
        ``(n, Lx, Ly)`` in the field's dtype, ``bands`` and ``prevs`` ``(n, Lx)`` int64 (the
        current and previous band), ``costs`` ``(n,)`` float64 (band sums), ``totals``
        ``(n, 2)`` float64 (compensated field sums), ``ts`` ``(n,)`` int64 (times), ``hams``
        ``(n,)`` int64 (last Hamming distance, -1 at t = 0), ``bp`` ``(n, Lx, Ly)`` int8
        (back-pointers) and ``acc`` ``(n, 2, m)`` (the search's accumulators). Updated.
    u : ndarray, float64, shape (n, >= nsteps, Lx)
        Uniforms in [0, 1) of the refreshes, step ``k`` of lattice ``i`` in ``u[i, k]``.
    ab : ndarray, float64, shape (n, 1, 2) or (n, nsteps, 2)
        Refresh ranges ``(a, b)``, one per lattice or one per lattice and step.
    params : ndarray, int64, shape (N_PARAMS,)
        ``P_STENCIL`` ... ``P_WIDTH``: the lattice, boundary, quantisation and search.
    rec : RecordingBuffers
        The recording buffers (a NamedTuple, ``Recording.buffers``): ``act``
        ``(n, Ly)`` int64 (rows the band crossed column ``x0`` in), ``rec_times`` ``(T,)``,
        ``rec_ptr`` ``(n,)``, ``rec_scalars`` ``(n, T, N_REC_SCALARS)`` float64, ``rec_act``
        ``(n, T, Ly)``, ``snap_times`` ``(S,)``, ``snap_ptr`` ``(n,)``, ``snap_fields``
        ``(n, S, Lx, Ly)`` float64, ``snap_bands`` ``(n, S, Lx)``, ``win_edges`` ``(W,)``,
        ``win_ptr`` ``(n,)`` and ``hist`` ``(n, W - 1, Lx + 1)`` int64. A disabled
        observable is an empty array. Updated.
    """
    fields, bands, prevs, costs, totals, ts, hams, bp, acc = lattices
    act, rec_times, rec_ptr, rec_scalars, rec_act = (
        rec.act, rec.rec_times, rec.rec_ptr, rec.rec_scalars, rec.rec_act
    )  # fmt: skip
    snap_times, snap_ptr, snap_fields, snap_bands = (
        rec.snap_times, rec.snap_ptr, rec.snap_fields, rec.snap_bands
    )  # fmt: skip
    win_edges, win_ptr, hist = rec.win_edges, rec.win_ptr, rec.hist
    stencil = params[P_STENCIL]
    periodic = params[P_PERIODIC] != 0
    levels = params[P_LEVELS]
    search = params[P_SEARCH]
    w = params[P_WINDOW]
    exact_every = params[P_EXACT_EVERY]
    x0 = params[P_X0]
    want_width = params[P_WIDTH] != 0
    inv = 1.0 / levels if levels > 0 else 1.0
    hier = stencil == HIERARCHICAL
    field = fields[i]
    band = bands[i]
    prev = prevs[i]
    lx, ly = field.shape
    flat = field.reshape(lx * ly)
    n_free = lx * ly - lx
    for k in range(nsteps + 1):
        t = ts[i]
        # --- record observables of time t (band P*_t on the field after t refreshes)
        rp = rec_ptr[i]
        if rp < rec_times.shape[0] and rec_times[rp] == t:
            rec_scalars[i, rp, REC_AVRHO] = avrho_of(
                totals[i, 0], totals[i, 1], costs[i], n_free, inv
            )
            rec_scalars[i, rp, REC_BAND_DENSITY] = band_density_of(costs[i], lx, inv)
            rec_scalars[i, rp, REC_HAMMING] = hamming_of(hams[i], lx)
            if want_width:
                rec_scalars[i, rp, REC_WIDTH] = band_width(band, ly, periodic)
            if rec_act.shape[0] > 0:
                for y in range(ly):
                    rec_act[i, rp, y] = act[i, y]
            rec_ptr[i] = rp + 1
        sp = snap_ptr[i]
        if sp < snap_times.shape[0] and snap_times[sp] == t:
            for x in range(lx):
                for y in range(ly):
                    snap_fields[i, sp, x, y] = field[x, y] * inv
            snap_bands[i, sp] = band
            snap_ptr[i] = sp + 1
        if k == nsteps:
            break
        # --- per-step accumulations
        if act.shape[0] > 0:
            act[i, band[x0]] += 1
        # --- refresh P*_t from U[a, b] (or uniformly from the grid range [ka, kb])
        j = k if ab.shape[1] > 1 else 0
        a = ab[i, j, 0]
        s_new = 0.0
        if levels > 0:
            nk = ab[i, j, 1] - a + 1.0
            kb = ab[i, j, 1]
            for x in range(lx):
                e = band[x] if hier else x * ly + band[x]
                q = a + np.floor(u[i, k, x] * nk)
                flat[e] = q if q <= kb else kb
                s_new += float(flat[e])
        else:
            width = ab[i, j, 1] - a
            for x in range(lx):
                e = band[x] if hier else x * ly + band[x]
                flat[e] = a + width * u[i, k, x]
                s_new += float(flat[e])  # the value as stored, in the field's dtype
        s, c = _neumaier(totals[i, 0], totals[i, 1], s_new)
        s, c = _neumaier(s, c, -float(costs[i]))
        totals[i, 0] = s
        totals[i, 1] = c
        # --- find P*_{t+1}
        for x in range(lx):
            prev[x] = band[x]
        if hier:
            dp_hier(flat, bp[i].reshape(lx * ly), acc[i, 0], band)
        elif search == SEARCH_WINDOW and (t + 1) % exact_every != 0 and 2 * w + 1 <= ly:
            dp_tube(field, stencil, periodic, bp[i], acc[i], band, prev, w)
        else:
            dp_band(field, stencil, periodic, bp[i], acc[i], band)
        # the band's sum in float64, consistent with the float64 running total (a float32
        # accumulator's rounding would otherwise leak into avrho)
        costs[i] = band_sum(flat, band, ly, hier)
        d = 0
        for x in range(lx):
            if prev[x] != band[x]:
                d += 1
        hams[i] = d
        ts[i] = t + 1
        if hist.shape[0] > 0:  # d of time t + 1, counted once, in the window holding t + 1
            wp = win_ptr[i]
            while wp < win_edges.shape[0] - 1 and t + 1 >= win_edges[wp + 1]:
                wp += 1
            win_ptr[i] = wp
            if wp < win_edges.shape[0] - 1 and t + 1 >= win_edges[wp]:
                hist[i, wp, d] += 1


@njit(cache=True, parallel=True)
def advance_parallel(nsteps, lattices, u, ab, params, rec):
    """``advance_one`` (see there for the arguments) for every lattice, spread over the cores."""
    for i in prange(lattices[0].shape[0]):
        advance_one(i, nsteps, lattices, u, ab, params, rec)


@njit(cache=True)
def advance_serial(nsteps, lattices, u, ab, params, rec):
    """``advance_one`` for every lattice on the calling thread (no thread start-up cost)."""
    for i in range(lattices[0].shape[0]):
        advance_one(i, nsteps, lattices, u, ab, params, rec)


@njit(cache=True)
def no_recording(n):
    """Recording buffers that record nothing (every observable disabled) for ``n`` lattices."""
    e1 = np.zeros((0,), np.int64)
    e2 = np.zeros((0, 0), np.int64)
    e3 = np.zeros((0, 0, 0), np.int64)
    rs = np.zeros((0, 0, N_REC_SCALARS))
    sf = np.zeros((0, 0, 0, 0))
    ptr = np.zeros(n, np.int64)
    return RecordingBuffers(
        act=e2,
        rec_times=e1,
        rec_ptr=ptr,
        rec_scalars=rs,
        rec_act=e3,
        snap_times=e1,
        snap_ptr=ptr,
        snap_fields=sf,
        snap_bands=e3,
        win_edges=e1,
        win_ptr=ptr,
        hist=e3,
    )


@njit(cache=True)
def advance_unrecorded(nsteps, lattices, u, ab, params):
    """``advance_serial`` without observables: fewer arguments to unbox per call, which is
    most of the Python-side cost of one small step (``ShearModel.step``, single envs)."""
    rec = no_recording(lattices[0].shape[0])
    for i in range(lattices[0].shape[0]):
        advance_one(i, nsteps, lattices, u, ab, params, rec)


@njit(cache=True)
def advance_unrecorded_parallel(nsteps, lattices, u, ab, params):
    """``advance_parallel`` without observables (vector envs): the empty recording is made
    here, not unboxed from Python at every call. (A parfor cannot build the NamedTuple
    itself: its outlined body does not see the class.)"""
    advance_parallel(nsteps, lattices, u, ab, params, no_recording(lattices[0].shape[0]))


def drop_stale_caches(kernels, sources, tag: str) -> None:
    """Numba's on-disk cache of a kernel is keyed by the kernel's own file, but a kernel
    compiles the njit functions it calls into itself. For kernels that call functions of other
    files (``sources``): when one of those files changes, empty the kernels' cache index (once;
    a stamp named after ``tag`` is kept next to the cache) so that they are compiled afresh.
    Call it at import, after the kernels are defined."""
    import hashlib
    from pathlib import Path

    try:
        h = hashlib.sha256()
        for src in sources:
            h.update(Path(src).read_bytes())
        stamp = h.hexdigest()
        path = Path(kernels[0]._cache._cache_path) / f"{tag}.sources.sha256"
        if path.is_file() and path.read_text() == stamp:
            return
        for k in kernels:
            k._cache.flush()
        path.write_text(stamp)
    except (OSError, AttributeError):  # no cache folder, or another numba: compile as usual
        return


# numba caches a kernel by its own file: these read the tables of core.stencils and
# core.observables (RecordingBuffers, the scalar columns) as compile-time constants, so a
# change there must recompile them
def table_sources() -> tuple[str, ...]:
    from . import observables, stencils

    return (stencils.__file__, observables.__file__)


drop_stale_caches(
    (dp_band, dp_tube, advance_one, advance_parallel, advance_serial, no_recording,
     advance_unrecorded, advance_unrecorded_parallel),
    table_sources(),
    "core_kernels",
)  # fmt: skip
