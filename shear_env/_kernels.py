"""Numba kernels of the environment: actions to refresh ranges, and the state to observations,
rewards and info, for all N lattices in one call each (plain arrays in, ``out`` arrays written).

One implementation serves the single env (N = 1) and the vector env, so both compute the same
numbers bit for bit; the arithmetic follows ``core.batch.BatchState`` (``avrho``,
``band_density``) operation by operation.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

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
def _observe_one(
    i, fields, bands, costs, totals, hams, levels, task, limit, weight,
    off, rewards, band_density, avrho, hamming, obs,
):  # fmt: skip
    _, lx, ly = fields.shape
    n_free = lx * ly - lx
    new = totals[i, 0] + totals[i, 1] - costs[i]
    bd = costs[i] / lx
    av = new / n_free
    if levels > 0:
        bd = bd / levels
        av = av / levels
    band_density[i] = bd
    avrho[i] = min(max(av, 0.0), 1.0)  # as core: the sum's last rounding may pass 1
    hamming[i] = hams[i] / lx if hams[i] >= 0 else np.nan
    if rewards.shape[0] > 0:
        c = (new - off[i]) / lx
        if levels > 0:
            c = c / levels
        if task == STRESS_LIMIT:
            rewards[i] = c - weight * max(bd - limit, 0.0)
        else:
            rewards[i] = c - weight * bd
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


_OBSERVE_DOC = """Observations, info scalars and (if ``rewards`` is not empty) the step's rewards.

    ``off[i]`` holds the mass off the band, ``totals - costs``, of the previous call and is
    updated; the compaction is its increase over ``Lx`` (in densities). Rewards:
    ``STRESS_LIMIT``: ``c - weight * max(0, sigma - limit)``; ``SHEAR_WORK``: ``c - weight *
    sigma``, with ``sigma`` the new band density. ``obs[i, 0, y, x] = fields[i, x, y]`` as a
    density in float32, ``obs[i, 1]`` (if present) 1.0 on the band.
    """


@njit(cache=True)
def observe_serial(
    fields, bands, costs, totals, hams, levels, task, limit, weight,
    off, rewards, band_density, avrho, hamming, obs,
):  # fmt: skip
    for i in range(fields.shape[0]):
        _observe_one(
            i, fields, bands, costs, totals, hams, levels, task, limit, weight,
            off, rewards, band_density, avrho, hamming, obs,
        )  # fmt: skip


@njit(cache=True, parallel=True)
def observe_parallel(
    fields, bands, costs, totals, hams, levels, task, limit, weight,
    off, rewards, band_density, avrho, hamming, obs,
):  # fmt: skip
    for i in prange(fields.shape[0]):
        _observe_one(
            i, fields, bands, costs, totals, hams, levels, task, limit, weight,
            off, rewards, band_density, avrho, hamming, obs,
        )  # fmt: skip


observe_serial.__doc__ = observe_parallel.__doc__ = _OBSERVE_DOC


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
