"""Exact search kernels of the stronger ``ShearBand-v1`` reference solvers (``shear_env.search``).

They step simulation slots (``shear_env._lookahead.SimBatch``) with ``_lookahead``'s own step and
look-ahead kernels, so every simulated reward is bit for bit the reward the env pays for the same
refresh from the same state, and a simulated return summed in the order the env pays it is bit
for bit the env's return.

``expand``: for each slot ``m``, copy the parent lattice ``par[m]`` into it, refresh its band with
the candidate value ``cand[cj[m]]`` (one simulated step), optionally keep a copy of that child
state, then follow greedy for ``steps[m]`` more steps (the exact greedy completion). It returns
per slot the first reward, the return of the child plus its completion (summed from the first
reward on, as ``_lookahead``'s rollout kernel sums it), greedy's first choice in the completion
(the child's greedy continuation, ``-1`` without completion) and the number of band searches it
ran (see ``DP_UNITS``).

``select``: the indices of the ``width`` best scores, in rank order, by the planner's tie rule
applied repeatedly: among the unpicked entries within ``tol`` of the best unpicked score, a greedy
continuation first, else the first (lowest index).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from core import kernels as K

from . import _kernels as KK
from . import _lookahead as LA

#: How decision-time compute is counted: one unit per band search of one lattice after one
#: candidate refresh. A look-ahead over ``K`` values (``_lookahead.lookahead``) is ``K`` units
#: (greedy: ``K`` per step); a simulated step (``_lookahead._sim_step``) is one unit.
DP_UNITS = "band searches (one per look-ahead value, one per simulated step)"


@njit(cache=True)  # not inlined: parfor lowering must not see the tuple unpacking
def _expand_one(m, nodes, par, cj, sim, work, kids, keep, look, cand, lim, steps, penalty, levels,
                first, value, gnext, dps):  # fmt: skip
    lq, lv, lab, scratch, lout, tol, stencil, periodic = look
    fields, bands, costs, totals = sim[0], sim[1], sim[3], sim[4]
    LA._copy_slot(m, par[m], nodes, sim)
    off = LA._off_band(m, costs, totals)
    r, _, off, _ = LA._sim_step(m, cand[cj[m]], sim, work, off, lim[m], penalty, levels)
    first[m] = r
    if keep:
        LA._copy_slot(m, m, sim, kids)
    total = r
    n_dp = 1
    g = -1
    nk = lv.shape[0]
    for t in range(steps[m]):
        LA._look_one(fields[m], bands[m], lq, stencil, periodic, levels, scratch[m], lout[m])
        k, _ = LA.greedy_pick(lout[m], lv, lim[m], penalty, tol)
        if t == 0:
            g = k
        r, _, off, _ = LA._sim_step(m, lab[k], sim, work, off, lim[m], penalty, levels)
        total += r
        n_dp += nk + 1
    value[m] = total
    gnext[m] = g
    dps[m] = n_dp


@njit(cache=True, parallel=True)
def expand_parallel(nodes, par, cj, sim, work, kids, keep, look, cand, lim, steps, penalty,
                    levels, first, value, gnext, dps):  # fmt: skip
    """``_expand_one`` for every slot ``m < par.size``, spread over the cores."""
    for m in prange(par.shape[0]):
        _expand_one(m, nodes, par, cj, sim, work, kids, keep, look, cand, lim, steps, penalty,
                    levels, first, value, gnext, dps)  # fmt: skip


@njit(cache=True)
def expand_serial(nodes, par, cj, sim, work, kids, keep, look, cand, lim, steps, penalty,
                  levels, first, value, gnext, dps):  # fmt: skip
    """``expand_parallel`` on the calling thread."""
    for m in range(par.shape[0]):
        _expand_one(m, nodes, par, cj, sim, work, kids, keep, look, cand, lim, steps, penalty,
                    levels, first, value, gnext, dps)  # fmt: skip


@njit(cache=True)
def select(score, greedy, width, tol, out):
    """Write the indices of the ``min(width, score.size)`` best entries of ``score`` into
    ``out`` in rank order and return their number. Each pick: the best unpicked score ``s*``;
    among the unpicked entries with ``score >= s* - tol``, the first with ``greedy`` set, else
    the first."""
    n = score.shape[0]
    taken = np.zeros(n, np.bool_)
    count = min(width, n)
    for r in range(count):
        best = -np.inf
        for m in range(n):
            if not taken[m] and score[m] > best:
                best = score[m]
        pick = -1
        for m in range(n):
            if not taken[m] and greedy[m] and score[m] >= best - tol:
                pick = m
                break
        if pick < 0:
            for m in range(n):
                if not taken[m] and score[m] >= best - tol:
                    pick = m
                    break
        taken[pick] = True
        out[r] = pick
    return count


class Expander:
    """Runs ``expand`` on up to ``m`` slots of lattices like ``state`` (grows when asked for
    more), for the candidate values ``cand`` (kernel units) and greedy's look-ahead values
    ``values`` (``lab``: their applied values, kernel units)."""

    def __init__(self, state, values, lq, lab, cand, tol, parallel=False) -> None:
        self.state = state
        self.values = np.asarray(values, np.float64)
        self.lq, self.lab, self.cand = lq, lab, cand
        self.tol = float(tol)
        self.kernel = expand_parallel if parallel else expand_serial
        self.m = 0
        self.batch: LA.SimBatch | None = None
        self.kids: LA.SimBatch | None = None

    def _grow(self, m: int) -> None:
        if m > self.m:
            nk = self.values.size
            self.m = max(m, 2 * self.m)
            self.batch = LA.SimBatch(self.state, self.m, nk)
            self.kids = LA.SimBatch(self.state, self.m, 1)

    def run(self, nodes, par, cj, lim, steps, penalty, keep):
        """``(first, value, gnext, dps)`` per slot (``par.size`` slots); with ``keep`` the child
        states are in ``self.kids.sim[:, :par.size]`` afterwards."""
        m = par.size
        self._grow(m)
        b, kids = self.batch, self.kids
        assert b is not None and kids is not None
        s = self.state
        first, value = np.zeros(m), np.zeros(m)
        gnext, dps = np.zeros(m, np.int64), np.zeros(m, np.int64)
        look = (self.lq, self.values, self.lab, b.scratch, b.lout, self.tol, s.stencil,
                s.periodic)  # fmt: skip
        self.kernel(nodes, par.astype(np.int64), cj.astype(np.int64), b.sim, b.work, kids.sim,
                    bool(keep), look, self.cand, lim.astype(np.float64), steps.astype(np.int64),
                    float(penalty), s.levels, first, value, gnext, dps)  # fmt: skip
        return first, value, gnext, dps


# numba caches a kernel by its own file: these compile core.kernels', shear_env._kernels' and
# shear_env._lookahead's functions into themselves, so a change there must recompile them
K.drop_stale_caches(
    (expand_serial, expand_parallel, _expand_one, select),
    (K.__file__, KK.__file__, LA.__file__, *K.table_sources()),
    "_search",
)
