"""Greedy's exact completion of chosen candidates, and a simulator state from an observation.

The search of a learned agent (``agents.shortlist``) works from the observation alone:
``state_from_obs`` rebuilds a ``core.batch.BatchState`` from ``ShearBand-v1``'s float32
``field`` (the densities, channel 0, and the band, channel 1), and ``Completions.returns``
simulates, for chosen ``(lattice, value)`` pairs, the deterministic refresh ``[v, v]``
followed by greedy to the end of the budget, with the kernels of ``shear_env.reference``'s
``Planner`` (the same numbers as ``Planner.values_of`` for those pairs).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core import kernels as K
from core.batch import BatchState

from . import _lookahead as LA
from .reference import LOOKAHEAD_VALUES, TIE, refresh_actions

__all__ = ["Completions", "state_from_obs"]


def state_from_obs(field: np.ndarray, config: Any) -> BatchState:
    """A ``core.batch.BatchState`` of ``config`` holding the observed lattices: densities from
    channel 0 of ``field`` ``(n, C, Ly, Lx)`` (float32; on a quantised dtype's grid by
    rounding), the band from channel 1 (one 1.0 per column, else a ValueError); the band sums
    and field totals recomputed from them."""
    field = np.asarray(field)
    if field.ndim != 4 or field.shape[1] < 2 or field.shape[2:] != (config.ly, config.lx):
        raise ValueError(
            f"field must have shape (n, 2, {config.ly}, {config.lx}) (densities and band "
            f"channels), got {field.shape}"
        )
    n = field.shape[0]
    s = BatchState(config, n)
    rho = field[:, 0].astype(np.float64)
    band_ch = field[:, 1]
    on = band_ch == 1.0
    if not (np.all(on.sum(axis=1) == 1) and np.all((band_ch == 0.0) | on)):
        raise ValueError(
            "observation['field'] channel 1 must hold the band: exactly one 1.0 per column, "
            "0.0 elsewhere"
        )
    bands = on.argmax(axis=1)  # (n, Lx)
    for i in range(n):
        pub = np.rint(rho[i] * s.levels) if s.levels else rho[i]
        s.set_field(i, pub.astype(s.dtype))
        s.bands[i] = bands[i]
        s.prevs[i] = bands[i]
        s.costs[i] = K.band_sum(s.fields[i].reshape(-1), s.bands[i], config.ly, False)
    return s


class Completions:
    """Greedy's exact completion of chosen candidates: ``returns(state, limits, steps_left,
    idx)`` with ``idx`` ``(n, c)`` value indices (-1: none, ``-inf`` returned, nothing
    simulated) gives the ``(n, c)`` simulated returns (the refresh ``[v, v]``, then greedy
    until the budget is spent), as ``shear_env.reference.Planner.values_of`` computes them for
    all candidates."""

    def __init__(self, penalty: float, action_mode: str) -> None:
        self.values = np.asarray(LOOKAHEAD_VALUES, np.float64)
        self.penalty = float(penalty)
        _, self.applied = refresh_actions(self.values, action_mode)
        self._sim: LA.SimBatch | None = None

    def returns(
        self, s: BatchState, limits: np.ndarray, steps_left: np.ndarray, idx: np.ndarray
    ) -> np.ndarray:
        idx = np.asarray(idx, np.int64)
        n, c = idx.shape
        out = np.full((n, c), -np.inf)
        if n == 0 or c == 0:
            return out
        cand = LA.grid_values(s, self.applied)
        lq = LA.grid_values(s, self.values)
        nk = self.values.size
        sim = self._sim
        if sim is None or sim.m < n * c or sim.config != s.config:
            sim = self._sim = LA.SimBatch(s, n * c, nk)
        src_all = LA.source(s)
        left = np.maximum(np.asarray(steps_left, np.int64), 1)
        limits = np.asarray(limits, np.float64)
        for k in np.unique(idx[idx >= 0]):
            rows, cols = np.nonzero(idx == k)
            src = tuple(np.ascontiguousarray(a[rows]) for a in src_all)
            lr = left[rows].copy()
            look = (lq, self.values, cand, sim.scratch, sim.lout, lr, TIE, s.stencil, s.periodic)
            first = np.zeros((rows.size, 1))
            value = np.zeros((rows.size, 1))
            LA.rollout_serial(
                src, sim.sim, sim.work, look, cand[k : k + 1], limits[rows], lr, self.penalty,
                s.levels, False, first, value,
            )  # fmt: skip
            out[rows, cols] = value[:, 0]
        return out
