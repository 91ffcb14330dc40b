"""Numba kernels of the environment: actions to refresh ranges, and the state to observations,
rewards and info, for all N lattices in one call each (plain arrays in, ``out`` arrays written).

One implementation serves the single env (N = 1) and the vector env, so both compute the same
numbers bit for bit; the arithmetic follows ``core.batch.BatchState`` (``avrho``,
``band_density``) through the core's own helpers (``core.kernels.avrho_of``, ...).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from core import kernels as K

CENTER_WIDTH, ENDPOINTS = 0, 1
STRESS_LIMIT, SHEAR_WORK = 0, 1


@njit(cache=True)
def map_actions(x, mode, out):
    """Refresh ranges ``out[i] = (a, b)`` of actions ``x[i]`` (float64, ``(n, 2)``).

    Returns the first sub-env whose action is not finite (``out`` then incomplete), else -1.
    Values outside [-1, 1] are clipped. ``CENTER_WIDTH``: ``m = (x0 + 1) / 2``,
    ``f = (x1 + 1) / 2``, ``(a, b) = m -+ f * min(m, 1 - m)``; ``ENDPOINTS``: ``(x0 + 1) / 2``
    and ``(x1 + 1) / 2`` sorted. Both keep ``0 <= a <= b <= 1`` under rounding: ``f <= 1`` gives
    ``r <= min(m, 1 - m)``, and ``1 - m`` is exact for ``m >= 1/2``.
    """
    for i in range(x.shape[0]):
        x0 = x[i, 0]
        x1 = x[i, 1]
        if not (np.isfinite(x0) and np.isfinite(x1)):
            return i
        u0 = (min(max(x0, -1.0), 1.0) + 1.0) * 0.5
        u1 = (min(max(x1, -1.0), 1.0) + 1.0) * 0.5
        if mode == CENTER_WIDTH:
            r = u1 * min(u0, 1.0 - u0)
            out[i, 0] = u0 - r
            out[i, 1] = u0 + r
        else:
            out[i, 0] = min(u0, u1)
            out[i, 1] = max(u0, u1)
    return -1


@njit(cache=True, inline="always")
def reward_of(new, off, bd, lx, inv, task, limit, weight):
    """The step's reward from the mass off the band now (``new``) and at the last observation
    (``off``), both in grid units times ``inv``, and the new band density ``bd``.

    The compaction is ``c = (new - off) / Lx`` in densities; ``STRESS_LIMIT``: ``c - weight *
    max(0, bd - limit)``; ``SHEAR_WORK``: ``c - weight * bd``.
    """
    c = (new - off) / lx * inv
    if task == STRESS_LIMIT:
        return c - weight * max(bd - limit, 0.0)
    return c - weight * bd


@njit(cache=True, inline="always")
def _observe_one(i, lattices, levels, task, out):
    fields, bands, _, costs, totals, _, hams, _, _ = lattices
    inv = 1.0 / levels if levels > 0 else 1.0  # as BatchState.inv
    off, rewards, band_density, avrho, hamming, obs = out
    kind, limit, weight = task
    _, lx, ly = fields.shape
    new = totals[i, 0] + totals[i, 1] - costs[i]
    bd = K.band_density_of(costs[i], lx, inv)
    band_density[i] = bd
    avrho[i] = K.avrho_of(totals[i, 0], totals[i, 1], costs[i], lx * ly - lx, inv)
    hamming[i] = K.hamming_of(hams[i], lx)
    if rewards.shape[0] > 0:
        rewards[i] = reward_of(new, off[i], bd, lx, inv, kind, limit, weight)
    off[i] = new
    f = fields[i]
    o = obs[i, 0]
    if levels > 0:  # the division of BatchState.public_field
        unit = float(levels)
        for y in range(ly):
            for x in range(lx):
                o[y, x] = f[x, y] / unit
    else:
        for y in range(ly):
            for x in range(lx):
                o[y, x] = f[x, y]
    if obs.shape[1] > 1:
        ob = obs[i, 1]
        for y in range(ly):
            for x in range(lx):
                ob[y, x] = 0.0
        for x in range(lx):
            ob[bands[i, x], x] = 1.0


@njit(cache=True)
def observe_serial(lattices, levels, task, out):
    """Observations, info scalars and (if ``rewards`` is not empty) the step's rewards.

    Parameters
    ----------
    lattices : tuple
        ``core.batch.BatchState.lattices`` (``core.kernels.STATE_ARRAYS`` order); read only.
    levels : int
        The grid of a quantised dtype (densities ``k / levels``), 0 for float fields.
    task : tuple (int, float, float)
        ``(STRESS_LIMIT or SHEAR_WORK, limit, weight)``: the reward (see ``reward_of``).
    out : tuple of arrays
        ``(off, rewards, band_density, avrho, hamming, obs)``, written: ``off`` ``(n,)`` holds
        the mass off the band, ``totals - costs``, of the previous call and is updated;
        ``rewards`` ``(n,)`` or empty (none computed); the info scalars ``(n,)``; ``obs``
        ``(n, C, Ly, Lx)`` float32: ``obs[i, 0, y, x]`` the density ``fields[i, x, y]``,
        ``obs[i, 1]`` (if ``C = 2``) 1.0 on the band.
    """
    for i in range(lattices[0].shape[0]):
        _observe_one(i, lattices, levels, task, out)


@njit(cache=True, parallel=True)
def observe_parallel(lattices, levels, task, out):
    """``observe_serial`` with the lattices spread over the cores."""
    for i in prange(lattices[0].shape[0]):
        _observe_one(i, lattices, levels, task, out)


@njit(cache=True)
def next_rows(buf, ptr, skip, out):
    """``out[i, 0] = buf[i, ptr[i]]`` and ``ptr[i] += 1`` for every sub-env not in ``skip``."""
    for i in range(buf.shape[0]):
        if skip[i]:
            continue
        p = ptr[i]
        for x in range(buf.shape[2]):
            out[i, 0, x] = buf[i, p, x]
        ptr[i] = p + 1


@njit(cache=True, inline="always")
def _reset_one(j, lattices, stencil, periodic, levels, idx, u, lo, ka, kb):
    fields, bands, _, costs, totals, ts, hams, bp, acc = lattices
    i = idx[j]
    f = fields[i]
    lx, ly = f.shape
    uj = u[j]
    if levels > 0:  # BatchState.draw on a grid: ka + floor(u (kb - ka + 1)), capped at kb
        a = ka[j]
        b = kb[j]
        w = b - a + 1.0
        for y in range(ly):
            for x in range(lx):
                f[x, y] = min(a + np.floor(uj[y, x] * w), b)
    else:  # BatchState.draw: lo + (1 - lo) u, rounded to the field's dtype
        a = lo[j]
        d = 1.0 - a
        for y in range(ly):
            for x in range(lx):
                f[x, y] = a + d * uj[y, x]
    K.dp_band(f, stencil, periodic, bp[i], acc[i], bands[i])
    total, comp = K.field_sum(f)
    totals[i, 0] = total
    totals[i, 1] = comp
    ts[i] = 0
    hams[i] = -1
    band = bands[i]
    cost = 0.0  # K.band_sum of a 2-D lattice: left to right
    for x in range(lx):
        cost += float(f[x, band[x]])
    costs[i] = cost


@njit(cache=True)
def reset_serial(lattices, stencil, periodic, levels, idx, u, lo, ka, kb):
    """New fields for the lattices ``idx``: ``BatchState.reset`` (``draw`` then
    ``set_field``) for each, bit for bit, from the uniforms ``u[j]`` (``(Ly, Lx)``, row-major,
    as the generator drew them) with the lower bound ``lo[j]`` (float fields) or the grid range
    ``[ka[j], kb[j]]`` (quantised ones); then the band, the sums, the clock and the Hamming
    marker, as ``set_field``."""
    for j in range(idx.shape[0]):
        _reset_one(j, lattices, stencil, periodic, levels, idx, u, lo, ka, kb)


@njit(cache=True, parallel=True)
def reset_parallel(lattices, stencil, periodic, levels, idx, u, lo, ka, kb):
    """``reset_serial`` with the lattices spread over the cores."""
    for j in prange(idx.shape[0]):
        _reset_one(j, lattices, stencil, periodic, levels, idx, u, lo, ka, kb)


# numba caches a kernel by its own file: these compile core.kernels' helpers into themselves
K.drop_stale_caches(
    (observe_serial, observe_parallel, reset_serial, reset_parallel),
    (K.__file__, *K.table_sources()),
    "shear_env_kernels",
)
