"""The look-ahead densities of ``ShearBand-v1``: ``f(v)`` for every lattice and value at once.

``f(v)`` is the minimal-path density (band sum / Lx) of the field obtained by setting every
element of the current band to ``v``: the band density a deterministic refresh ``[v, v]`` leads
to, so the one-step reward of ``[v, v]`` is ``v - f(v) - stress_penalty * max(0, f(v) - L)``.

One sum-only dynamic programme (no back-pointers; the tie rule does not change a minimum) runs
over each lattice for all ``K`` values together: the accumulator is ``(Ly, K)`` with the values
contiguous, so the inner loop over values vectorises. It sums in float64 in the field's own
units (grid integers for quantised dtypes, exact below ``2**53``), in the order of
``core.kernels.dp_band`` and ``band_sum``, so for float64 and quantised fields ``f(v)`` is
bit for bit the ``band_density`` the refresh ``[v, v]`` produces; for float32 fields it is the
exact float64 minimum over the float32 values (the core's float32-accumulated search may pick a
band within float32 rounding of it).
"""

from __future__ import annotations

import weakref

import numpy as np
from numba import njit, prange

from core import kernels as K
from core.batch import BatchState
from core.observables import RecordingBuffers
from core.stencils import PRED_OFFSETS
from core.tuning import LOOKAHEAD_GRID_CACHE

from . import _kernels as KK

# The predecessor offsets of the stencil table (``core.stencils.PRED_OFFSETS``, a set of fewer
# than three repeating one), as tuples of ints that numba freezes into the kernel as constants.
_SITE = tuple(int(d) for d in PRED_OFFSETS[K.SITE, 0])
_TILTED_EVEN = tuple(int(d) for d in PRED_OFFSETS[K.TILTED, 0])
_TILTED_ODD = tuple(int(d) for d in PRED_OFFSETS[K.TILTED, 1])


@njit(cache=True, inline="always")
def _pred_row(r, y, ly, periodic):
    """Row ``r`` of the previous column wrapped onto ``[0, ly)``, or ``y`` off an open one."""
    if r < 0:
        return r + ly if periodic else y
    if r >= ly:
        return r - ly if periodic else y
    return r


@njit(cache=True, inline="always")
def _look_one(field, band, q, stencil, periodic, levels, acc, out_row):
    """``out_row[k] = f(q[k])`` for one lattice ``field`` (``(Lx, Ly)``, column-contiguous).

    ``q``: the values in the field's units (float64), ``acc``: float64 scratch ``(2, Ly, K)``.
    """
    lx, ly = field.shape
    nk = q.shape[0]
    inv = 1.0 / levels if levels > 0 else 1.0  # as core.batch.BatchState.inv
    a0 = acc[0]
    a1 = acc[1]
    yb = band[0]
    for y in range(ly):
        fv = float(field[0, y])
        for k in range(nk):
            a0[y, k] = fv
    for k in range(nk):
        a0[yb, k] = q[k]
    for x in range(1, lx):
        prev, cur = (a0, a1) if x & 1 else (a1, a0)  # as core.kernels.dp_band
        yb = band[x]
        for y in range(ly):
            # the predecessor rows (core.stencils); a row off an open lattice repeats row y
            # (offset 0 is in every set)
            if stencil == K.SITE:
                d0, d1, d2 = _SITE
            elif (x + y) & 1:
                d0, d1, d2 = _TILTED_ODD
            else:
                d0, d1, d2 = _TILTED_EVEN
            r0 = _pred_row(y + d0, y, ly, periodic)
            r1 = _pred_row(y + d1, y, ly, periodic)
            r2 = _pred_row(y + d2, y, ly, periodic)
            p0 = prev[r0]
            p1 = prev[r1]
            p2 = prev[r2]
            c = cur[y]
            if y == yb:
                for k in range(nk):
                    c[k] = q[k] + min(min(p0[k], p1[k]), p2[k])
            else:
                fv = float(field[x, y])
                for k in range(nk):
                    c[k] = fv + min(min(p0[k], p1[k]), p2[k])
    last = a1 if (lx - 1) & 1 else a0
    for k in range(nk):
        best = last[0, k]
        for y in range(1, ly):
            if last[y, k] < best:
                best = last[y, k]
        out_row[k] = K.band_density_of(best, lx, inv)


@njit(cache=True)
def lookahead_serial(fields, bands, q, stencil, periodic, levels, scratch, out):
    """``_look_one`` for every lattice on the calling thread (``scratch[0]`` is used)."""
    for i in range(fields.shape[0]):
        _look_one(fields[i], bands[i], q, stencil, periodic, levels, scratch[0], out[i])


@njit(cache=True, parallel=True)
def lookahead_parallel(fields, bands, q, stencil, periodic, levels, scratch, out):
    """``_look_one`` for every lattice, lattices spread over the cores (``scratch[i]``)."""
    for i in prange(fields.shape[0]):
        _look_one(fields[i], bands[i], q, stencil, periodic, levels, scratch[i], out[i])


def grid_values(state: BatchState, values: np.ndarray) -> np.ndarray:
    """The values a deterministic refresh ``[v, v]`` writes, in the field's units (float64).

    Float dtypes: ``v`` rounded to the field's dtype; quantised dtypes: the grid integer that
    ``BatchState.ranges`` maps the range ``(v, v)`` to (``ceil(v m) == floor(v m)`` on the
    grid, else the nearest grid point, ``m = levels``).
    """
    v = np.asarray(values, np.float64)
    if not state.levels:
        return v.astype(state.dtype).astype(np.float64)
    m = float(state.levels)
    ka, kb = np.ceil(v * m), np.floor(v * m)
    return np.where(ka > kb, np.rint(0.5 * (v + v) * m), ka)


_SCRATCH: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_GRID: dict[tuple, np.ndarray] = {}


def check_values(values) -> np.ndarray:
    """Look-ahead values as a 1-D float64 array in [0, 1], or a ValueError."""
    try:
        v = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"values must be a 1-D array of numbers in [0, 1], got {values!r}"
        ) from None
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values must be a non-empty 1-D array, got shape {v.shape}")
    if not np.all((v >= 0.0) & (v <= 1.0)):  # also rejects NaN
        raise ValueError(f"values must lie in [0, 1] (finite), got {v.tolist()}")
    return v


def lookahead(
    state: BatchState, values: np.ndarray, out: np.ndarray, parallel: bool = False
) -> None:
    """Write ``out[i, k] = f(values[k])`` for every lattice ``i`` of ``state``.

    ``f(v)``: the minimal-path density (band sum / Lx) of lattice ``i``'s field with every
    element of its current band set to ``v`` (in the field's dtype; on the grid of a quantised
    dtype as ``BatchState.ranges`` maps ``(v, v)``); site and tilted lattices, periodic or
    open. ``out``: float64, C-contiguous, ``(state.n, len(values))``. No allocation per call
    after the first for a given state and set of values; ``parallel`` spreads the lattices
    over the cores.
    """
    if not isinstance(state, BatchState):
        raise ValueError(f"state must be a core.batch.BatchState, got {type(state).__name__}")
    if state.hier:
        raise ValueError("lookahead supports the site and tilted lattices, not 'hierarchical'")
    if not isinstance(values, np.ndarray) or values.dtype != np.float64:
        values = check_values(values)
    key = (values.tobytes(), state.dtype.str, state.levels)
    q = _GRID.get(key)
    if q is None:
        check_values(values)
        if len(_GRID) > LOOKAHEAD_GRID_CACHE:
            _GRID.clear()
        q = _GRID[key] = grid_values(state, values)
    nk = q.shape[0]
    if (
        not isinstance(out, np.ndarray)
        or out.dtype != np.float64
        or out.shape != (state.n, nk)
        or not out.flags.c_contiguous
        or not out.flags.writeable
    ):
        raise ValueError(
            f"out must be a writeable C-contiguous float64 array of shape ({state.n}, {nk}), "
            f"got {type(out).__name__} "
            f"{getattr(out, 'dtype', '')} {getattr(out, 'shape', '')}".rstrip()
        )
    ly = state.config.ly
    par = bool(parallel) and state.n > 1
    rows = state.n if par else 1
    scratch = _SCRATCH.get(state)
    if scratch is None or scratch.shape[0] < rows or scratch.shape[2:] != (ly, nk):
        scratch = np.empty((rows, 2, ly, nk), np.float64)
        _SCRATCH[state] = scratch
    kernel = lookahead_parallel if par else lookahead_serial
    kernel(state.fields, state.bands, q, state.stencil, state.periodic, state.levels, scratch, out)


# --- exact simulation of deterministic refreshes, for the solvers ----------------------------
#
# A "sim batch" is a set of M slots, each a copy of one lattice (the BatchState arrays with M
# rows). A step refreshes a slot's band with one value (``ab[m, 0] = (q, q)``, in the kernel's
# units) through the core's own ``advance_one``, so the simulated bands, ties and running
# totals are exactly the env's, and the reward is computed with the arithmetic of
# ``shear_env._kernels._observe_one``. A deterministic refresh ignores its uniforms (``a + 0 *
# u``, resp. ``ka + floor(u)``), so the slots need no random numbers.


@njit(cache=True, inline="always")
def _copy_slot(m, i, src, sim):
    """Copy lattice ``i`` of the arrays ``src`` into slot ``m`` of ``sim`` (same tuples)."""
    sf, sb, sp, sc, st, sts, sh = src
    df, db, dp, dc, dt, dts, dh = sim
    lx, ly = sf.shape[1], sf.shape[2]
    for x in range(lx):
        for y in range(ly):
            df[m, x, y] = sf[i, x, y]
        db[m, x] = sb[i, x]
        dp[m, x] = sp[i, x]
    dc[m] = sc[i]
    dt[m, 0] = st[i, 0]
    dt[m, 1] = st[i, 1]
    dts[m] = sts[i]
    dh[m] = sh[i]


@njit(cache=True, inline="always")
def _off_band(m, costs, totals):
    return totals[m, 0] + totals[m, 1] - costs[m]


@njit(cache=True, inline="always")
def _sim_step(m, q, sim, work, off, limit, penalty, levels):
    """Refresh slot ``m``'s band with the value ``q`` and find the next band; returns
    ``(reward, cost, new off-band mass, hamming)`` as the env computes them."""
    fields, bands, prevs, costs, totals, ts, hams = sim
    params, bp, acc, u, ab = work[0], work[1], work[2], work[3], work[4]
    # flat in ``work`` (a parfor cannot take a tuple inside a tuple): the kernel's NamedTuple
    rec = RecordingBuffers(*work[5:])
    ab[m, 0, 0] = q
    ab[m, 0, 1] = q
    lattices = (fields, bands, prevs, costs, totals, ts, hams, bp, acc)
    K.advance_one(m, 1, lattices, u, ab, params, rec)
    lx = fields.shape[1]
    inv = 1.0 / levels if levels > 0 else 1.0
    new = _off_band(m, costs, totals)
    bd = K.band_density_of(costs[m], lx, inv)
    reward = KK.reward_of(new, off, bd, lx, inv, KK.STRESS_LIMIT, limit, penalty)
    return reward, max(bd - limit, 0.0), new, hams[m]


@njit(cache=True, inline="always")
def greedy_pick(f_row, values, limit, penalty, tol):
    """Index of the value maximising ``g(v) = v - f(v) - penalty * max(0, f(v) - limit)``;
    ties (``g`` within ``tol`` of the maximum) go to the first (smallest) value."""
    nk = values.shape[0]
    gmax = -np.inf
    for k in range(nk):
        f = f_row[k]
        g = values[k] - f - penalty * max(f - limit, 0.0)
        if g > gmax:
            gmax = g
    for k in range(nk):
        f = f_row[k]
        g = values[k] - f - penalty * max(f - limit, 0.0)
        if g >= gmax - tol:
            return k, gmax
    return 0, gmax


@njit(cache=True)  # not inlined: parfor lowering must not see the tuple unpacking
def _rollout_one(m, src, sim, work, look, cand, limits, steps, penalty, levels, tail, first,
                 value):  # fmt: skip
    """Slot ``m`` = lattice ``i = m // nc`` and candidate ``j = m % nc`` (``nc =
    len(cand)``); refresh with ``cand[j]``, then greedy for ``steps[i] - 1``
    more steps; ``tail``: add greedy's one-step value ``max g`` of the final state (when steps
    remain in the episode, ``steps`` being a horizon cap). Writes ``first[i, j]`` (the first
    step's reward) and ``value[i, j]`` (the simulated return)."""
    i, j = m // value.shape[1], m % value.shape[1]
    lq, lv, lab, scratch, lout, left, tol, stencil, periodic = look
    fields, bands, prevs, costs, totals, ts, hams = sim
    _copy_slot(m, i, src, sim)
    off = _off_band(m, costs, totals)
    r, _, off, _ = _sim_step(m, cand[j], sim, work, off, limits[i], penalty, levels)
    first[i, j] = r
    total = r
    for _ in range(1, steps[i]):
        _look_one(fields[m], bands[m], lq, stencil, periodic, levels, scratch[m], lout[m])
        k, _ = greedy_pick(lout[m], lv, limits[i], penalty, tol)
        r, _, off, _ = _sim_step(m, lab[k], sim, work, off, limits[i], penalty, levels)
        total += r
    if tail and left[i] > steps[i]:
        _look_one(fields[m], bands[m], lq, stencil, periodic, levels, scratch[m], lout[m])
        _, g = greedy_pick(lout[m], lv, limits[i], penalty, tol)
        total += g
    value[i, j] = total


@njit(cache=True, parallel=True)
def rollout_parallel(src, sim, work, look, cand, limits, steps, penalty, levels, tail, first,
                     value):  # fmt: skip
    """``_rollout_one`` for every (lattice, candidate) pair, spread over the cores."""
    for m in prange(value.size):
        _rollout_one(m, src, sim, work, look, cand, limits, steps, penalty, levels, tail, first,
                     value)  # fmt: skip


@njit(cache=True)
def rollout_serial(src, sim, work, look, cand, limits, steps, penalty, levels, tail, first,
                   value):  # fmt: skip
    for m in range(value.size):
        _rollout_one(m, src, sim, work, look, cand, limits, steps, penalty, levels, tail, first,
                     value)  # fmt: skip


rollout_serial.__doc__ = "``rollout_parallel`` on the calling thread."


@njit(cache=True)  # not inlined (see _rollout_one)
def _schedule_one(m, a, i, src, sim, work, plan, limits, penalty, levels, out):
    _copy_slot(m, i, src, sim)
    costs, totals = sim[3], sim[4]
    off = _off_band(m, costs, totals)
    total = 0.0
    for t in range(plan.shape[1]):
        r, _, off, _ = _sim_step(m, plan[a, t], sim, work, off, limits[i], penalty, levels)
        total += r
    out[a, i] = total


@njit(cache=True, parallel=True)
def schedule_parallel(src, sim, work, plan, limits, penalty, levels, out):
    """``out[a, i]``: the return of lattice ``i`` under the schedule ``plan[a]`` (one value
    per step, in the kernel's units); slot ``a * n + i`` holds the final state."""
    na, n = out.shape
    for m in prange(na * n):
        _schedule_one(m, m // n, m % n, src, sim, work, plan, limits, penalty, levels, out)


@njit(cache=True)
def schedule_serial(src, sim, work, plan, limits, penalty, levels, out):
    """``schedule_parallel`` on the calling thread."""
    na, n = out.shape
    for m in range(na * n):
        _schedule_one(m, m // n, m % n, src, sim, work, plan, limits, penalty, levels, out)


def source(state: BatchState) -> tuple:
    """The arrays of ``state`` that a sim batch copies lattices from."""
    return (
        state.fields, state.bands, state.prevs, state.costs, state.totals, state.ts, state.hams
    )  # fmt: skip


class SimBatch:
    """``m`` simulation slots for lattices of ``config`` (and look-ahead scratch for ``nlook``
    values): the arrays the rollout and schedule kernels step."""

    def __init__(self, state: BatchState, m: int, nlook: int = 1) -> None:
        cfg = state.config
        lx, ly = cfg.lx, cfg.ly
        self.m = m
        self.config = cfg
        self.sim = (
            np.zeros((m, lx, ly), state.dtype),
            np.zeros((m, lx), np.int64),
            np.zeros((m, lx), np.int64),
            np.zeros(m, np.float64),
            np.zeros((m, 2), np.float64),
            np.zeros(m, np.int64),
            np.zeros(m, np.int64),
        )
        self.work = (
            state.params.copy(),
            np.zeros((m, lx, ly), np.int8),
            np.zeros((m, 2, ly), cfg.accumulator_dtype()),
            np.zeros((m, 1, lx), np.float64),
            np.zeros((m, 1, 2), np.float64),
            *K.no_recording(m),
        )
        self.scratch = np.zeros((m, 2, ly, nlook), np.float64)
        self.lout = np.zeros((m, nlook), np.float64)

    @staticmethod
    def slot_bytes(state: BatchState, nlook: int = 1) -> int:
        """Memory of one slot, in bytes."""
        cfg = state.config
        n_el = cfg.lx * cfg.ly
        return n_el * (state.dtype.itemsize + 1) + 16 * cfg.ly * (nlook + 1) + 8 * (4 * cfg.lx)

    def slots(self, lo: int, hi: int) -> tuple:
        """Copies of slots ``lo:hi`` of the simulated arrays (a ``source``-like tuple)."""
        return tuple(a[lo:hi].copy() for a in self.sim)


@njit(cache=True)
def greedy_pick_all(f, values, limits, penalty, tol, idx):
    """``idx[i]``: greedy's choice for lattice ``i`` from its look-ahead row ``f[i]``."""
    for i in range(f.shape[0]):
        k, _ = greedy_pick(f[i], values, limits[i], penalty, tol)
        idx[i] = k


# numba caches a kernel by its own file: these compile core.kernels' and shear_env._kernels'
# functions into themselves, so a change there must recompile them
K.drop_stale_caches(
    (
        lookahead_serial, lookahead_parallel, rollout_serial, rollout_parallel,
        schedule_serial, schedule_parallel, _rollout_one, _schedule_one, greedy_pick_all,
    ),
    (K.__file__, KK.__file__, *K.table_sources()),
    "_lookahead",
)  # fmt: skip
