"""Stronger reference searches of ``ShearBand-v1`` and the cheap steps between greedy and the
planner; re-exported by ``shear_env.reference`` and built by its ``build_policy``.

- ``Beam`` (``beam16``, ``beam64``): a beam search over sequences of deterministic refreshes
  ``[v, v]`` (``v`` in ``LOOKAHEAD_VALUES``), planned once from the episode's first state and
  then played. Each node is a simulated state with its reward so far; each step every node is
  expanded by all 21 refreshes, and every child is ranked by its reward so far plus the exact
  return of greedy from it to the end of the budget (its greedy completion); the ``width`` best
  children are kept (ties within 1e-12: a greedy continuation first, then the lower index).
  After the last step the best leaf is the plan; its simulated return is ``predicted`` and is
  bit for bit the return the env pays for the plan. Width 1 is the planner (``Planner``).
- ``RolloutPlanner`` (``rollout_planner``): the one-step rollout over the planner: each step
  every candidate followed by the planner (simulated exactly, as ``beam_from`` of width 1).
- ``PlannerFirstK`` (``planner_first1..3``): the planner for the first ``k`` steps, then greedy.
- ``Shortlist`` (``shortlist_*``): at the first step only, a few candidates (greedy's own
  choice plus a fixed set, or values around the episode's stress limit) are each followed by
  greedy to the end, exactly; the best is played, then greedy.

Decision-time compute is counted per episode in ``dp_count``, in band searches
(``shear_env._search.DP_UNITS``): greedy spends ``K = 21`` per step, ``21 * budget`` per episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _lookahead as LA
from . import _search as S
from .reference import (
    LOOKAHEAD_VALUES,
    TIE,
    EnvView,
    Greedy,
    Planner,
    Policy,
    refresh_actions,
)

#: The hand-made first-step shortlists: each is greedy's own choice plus these value indices
#: (``"mid5"``: 0.30 ... 0.50), or plus the grid value nearest the stress limit and its
#: neighbours (``"limit3"``) or that value alone (``"limit1"``); ``"all"``: all 21 values.
SHORTLISTS = ("all", "mid5", "limit3", "limit1")
MID5 = (0.30, 0.35, 0.40, 0.45, 0.50)


def _check_exact(policy: Policy, view: EnvView) -> None:
    if view.stochastic > 0:
        raise ValueError(
            f"{policy.name} simulates deterministic refreshes exactly; it needs "
            f"stochastic_refresh=0, got {view.stochastic}"
        )


def _spent(sub: Policy, view: EnvView) -> tuple[np.ndarray, np.ndarray]:
    """``sub.choose(view)`` and the band searches it spent per lattice."""
    before = sub.counted(view.n).copy()
    idx = sub.choose(view)  # type: ignore[attr-defined]
    return idx, sub.dp_count - before


def _expander(view: EnvView, values: np.ndarray, parallel: bool) -> S.Expander:
    s = view.state
    _, applied = refresh_actions(values, view.action_mode)
    cand = LA.grid_values(s, applied)
    return S.Expander(s, values, LA.grid_values(s, values), cand, cand, TIE, parallel)


class Beam(Policy):
    """Beam search ranked by reward so far plus greedy's exact completion (module docstring).

    The plan is made at the first ``act`` after ``reset`` (or whenever the env is not where
    the plan left it) from the current state to the end of the budget. After planning:
    ``predicted`` (the plan's simulated return from that state, ``(N,)``), ``plans`` (the
    value indices, ``(N, steps)``, ``-1`` past a lattice's budget) and ``best_scores`` (per
    lattice, the score of the top-ranked child at each depth)."""

    name = "beam"
    needs_exact = True

    def __init__(
        self,
        width: int = 16,
        values: np.ndarray = LOOKAHEAD_VALUES,
        parallel: bool = True,
        name: str | None = None,
    ) -> None:
        if isinstance(width, bool) or not isinstance(width, int | np.integer) or width < 1:
            raise ValueError(f"width must be a whole number >= 1, got {width!r}")
        self.width = int(width)
        self.values = np.asarray(values, np.float64)
        self.parallel = bool(parallel)
        self.name = name or f"beam{self.width}"
        self._greedy = Greedy(self.values)
        self.plans = np.zeros((0, 0), np.int64)
        self.predicted = np.zeros(0)
        self.best_scores: list[list[float]] = []
        self._t0 = np.zeros(0, np.int64)
        self._last_t = np.zeros(0, np.int64)

    def params(self) -> dict[str, Any]:
        return {"width": self.width, "values": int(self.values.size)}

    def reset(self, view: EnvView, seeds: Sequence[int] | None = None) -> None:
        super().reset(view, seeds)
        self.plans = np.zeros((0, 0), np.int64)

    def plan(self, view: EnvView) -> None:
        """Plan every lattice of ``view`` from its current state to the end of its budget."""
        _check_exact(self, view)
        n, w = view.n, self.width
        g0, spent = _spent(self._greedy, view)  # the root's greedy continuation (tie rule)
        dps = spent.astype(np.int64)
        ex = _expander(view, self.values, self.parallel)
        left = np.maximum(view.steps_left, 1).astype(np.int64)
        plans = np.full((n, int(left.max())), -1, np.int64)
        predicted = np.zeros(n)
        self.best_scores = []
        src = LA.source(view.state)
        for i in range(n):
            node = tuple(a[i : i + 1] for a in src)
            out = beam_from(ex, node, int(g0[i]), view.limits[i], view.penalty, int(left[i]), w)
            plans[i, : left[i]], predicted[i], scores, dps_i = out
            dps[i] += dps_i
            self.best_scores.append(scores)
        self.plans, self.predicted = plans, predicted
        self._t0 = (view.budget - view.steps_left).astype(np.int64)
        self._last_t = self._t0 - 1
        self._count(n, dps)

    def choose(self, view: EnvView) -> np.ndarray:
        """The plan's value index for the current step; a new plan where the env is not one
        step past the last call (a new episode, or the first call)."""
        t = (view.budget - view.steps_left).astype(np.int64)
        fresh = self.plans.shape[0] == view.n and np.array_equal(t, self._last_t + 1)
        if not fresh or np.any(t - self._t0 >= self.plans.shape[1]):
            self.plan(view)
        idx = self.plans[np.arange(view.n), t - self._t0]
        self._last_t = t
        return idx

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        return acts[self.choose(view)]


def beam_from(ex: S.Expander, node: tuple, g: int, limit: float, penalty: float, steps: int,
              width: int) -> tuple[np.ndarray, float, list[float], int]:  # fmt: skip
    """The beam search from one lattice state ``node`` (a ``source``-like tuple of one row)
    whose greedy choice is ``g``, over ``steps`` steps: the plan (value indices), its simulated
    return (summed in the env's order), the top score at each depth and the band searches."""
    nk = ex.values.size
    so_far = np.zeros(1)
    prefix = np.zeros((1, 0), np.int64)
    gcont = np.array([g], np.int64)
    scores: list[float] = []
    pick = np.zeros(width, np.int64)
    dps = 0
    for d in range(steps):
        p = so_far.size
        par = np.repeat(np.arange(p), nk)
        cj = np.tile(np.arange(nk), p)
        rest = steps - d - 1
        m = par.size
        first, value, gnext, dp = ex.run(node, par, cj, np.full(m, limit), np.full(m, rest),
                                         penalty, keep=rest > 0)  # fmt: skip
        dps += int(dp.sum())
        score = so_far[par] + value
        k = S.select(score, cj == gcont[par], width if rest > 0 else 1, TIE, pick)
        sel = pick[:k].copy()
        scores.append(float(score[sel[0]]))
        prefix = np.concatenate([prefix[par[sel]], cj[sel, None]], axis=1)
        so_far = so_far[par[sel]] + first[sel]
        if rest > 0:
            assert ex.kids is not None
            node = tuple(a[sel] for a in ex.kids.sim)
            gcont = gnext[sel]
    return prefix[0], float(so_far[0]), scores, dps


class RolloutPlanner(Policy):
    """The one-step rollout over the planner: each step, every candidate ``[v, v]`` followed
    by the planner to the end of the budget (the planner simulated exactly: ``beam_from`` of
    width 1), the best simulated return played. Ties (within 1e-12) go to the planner's own
    choice when it is among them, else to the smallest ``v``; so it is never worse than the
    planner. After each ``act``: ``last_value``, the chosen candidate's simulated return."""

    name = "rollout_planner"
    needs_exact = True

    def __init__(self, values: np.ndarray = LOOKAHEAD_VALUES, parallel: bool = True) -> None:
        self.values = np.asarray(values, np.float64)
        self.parallel = bool(parallel)
        self._greedy = Greedy(self.values)
        self.last_value = np.zeros(0)

    def choose(self, view: EnvView) -> np.ndarray:
        _check_exact(self, view)
        n, nk = view.n, self.values.size
        g0, spent = _spent(self._greedy, view)
        dps = spent.astype(np.int64)
        ex = _expander(view, self.values, self.parallel)
        sub = _expander(view, self.values, self.parallel)
        left = np.maximum(view.steps_left, 1).astype(np.int64)
        src = LA.source(view.state)
        idx = np.zeros(n, np.int64)
        self.last_value = np.zeros(n)
        cj = np.arange(nk)
        for i in range(n):
            rest = int(left[i]) - 1
            first, value, gnext, dp = ex.run(
                src, np.full(nk, i), cj, np.full(nk, view.limits[i]), np.full(nk, rest),
                view.penalty, keep=rest > 0,
            )  # fmt: skip
            dps[i] += int(dp.sum())
            tied = value >= value.max() - TIE  # the planner's own choice, by its rule
            own = int(g0[i]) if tied[g0[i]] else int(np.argmax(tied))
            if rest > 0:
                assert ex.kids is not None
                kids = tuple(a[:nk].copy() for a in ex.kids.sim)
                for j in range(nk):
                    node = tuple(a[j : j + 1] for a in kids)
                    out = beam_from(sub, node, int(gnext[j]), view.limits[i], view.penalty,
                                    rest, 1)  # fmt: skip
                    value[j] = first[j] + out[1]
                    dps[i] += out[3]
            tied = value >= value.max() - TIE
            idx[i] = own if tied[own] else int(np.argmax(tied))
            self.last_value[i] = value[idx[i]]
        self._count(n, dps)
        return idx

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        return acts[self.choose(view)]


class PlannerFirstK(Policy):
    """The planner (``Planner()``) at steps ``t < k`` of the episode, greedy after; ``k = 0``
    is greedy, ``k >= budget`` the planner."""

    needs_exact = True

    def __init__(
        self,
        k: int,
        values: np.ndarray = LOOKAHEAD_VALUES,
        parallel: bool = True,
        name: str | None = None,
    ) -> None:
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
            raise ValueError(f"k must be a whole number >= 0, got {k!r}")
        self.k = int(k)
        self.values = np.asarray(values, np.float64)
        self.name = name or f"planner_first{self.k}"
        self._planner = Planner(values=self.values, parallel=parallel)
        self._greedy = Greedy(self.values)

    def params(self) -> dict[str, Any]:
        return {"k": self.k}

    def choose(self, view: EnvView) -> np.ndarray:
        plan = (view.budget - view.steps_left) < self.k
        idx = np.zeros(view.n, np.int64)
        dps = np.zeros(view.n, np.int64)
        for sub, rows in ((self._planner, plan), (self._greedy, ~plan)):
            if rows.any():  # in a vector env every lattice is at the same step
                j, spent = _spent(sub, view)
                idx[rows] = j[rows]
                dps += spent
        self._count(view.n, dps)
        return idx

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        return acts[self.choose(view)]


class Shortlist(Policy):
    """At the episode's first step: greedy's choice and the shortlist ``kind`` (``SHORTLISTS``)
    each followed by greedy to the end, exactly; the best return is played (ties within 1e-12:
    greedy's choice if tied, else the smallest value). Greedy at every later step."""

    needs_exact = True

    def __init__(
        self,
        kind: str,
        values: np.ndarray = LOOKAHEAD_VALUES,
        parallel: bool = True,
        name: str | None = None,
    ) -> None:
        if kind not in SHORTLISTS:
            raise ValueError(f"unknown shortlist {kind!r}; allowed: {', '.join(SHORTLISTS)}")
        self.kind = kind
        self.values = np.asarray(values, np.float64)
        self.parallel = bool(parallel)
        self.name = name or f"shortlist_{kind}"
        self._greedy = Greedy(self.values)
        self.last_value = np.zeros(0)

    def params(self) -> dict[str, Any]:
        return {"kind": self.kind}

    def candidates(self, g: int, limit: float) -> np.ndarray:
        """The sorted value indices evaluated for greedy's choice ``g`` and stress limit L."""
        v = self.values
        if self.kind == "all":
            return np.arange(v.size)
        near = lambda x: int(np.argmin(np.abs(v - x)))  # noqa: E731
        if self.kind == "mid5":
            extra = [near(x) for x in MID5]
        else:
            lo = near(limit)
            extra = [lo] if self.kind == "limit1" else [lo - 1, lo, lo + 1]
        keep = [j for j in [g, *extra] if 0 <= j < v.size]
        return np.unique(np.array(keep, np.int64))

    def choose(self, view: EnvView) -> np.ndarray:
        g, dps = _spent(self._greedy, view)
        start = view.steps_left == view.budget
        if not start.any():
            self._count(view.n, dps)
            return g
        _check_exact(self, view)
        rows = np.flatnonzero(start)
        cands = [self.candidates(int(g[i]), float(view.limits[i])) for i in rows]
        par = np.concatenate([np.full(c.size, i) for i, c in zip(rows, cands, strict=True)])
        cj = np.concatenate(cands)
        left = np.maximum(view.steps_left, 1).astype(np.int64)
        ex = _expander(view, self.values, self.parallel)
        _, value, _, dp = ex.run(LA.source(view.state), par, cj, view.limits[par],
                                 left[par] - 1, view.penalty, keep=False)  # fmt: skip
        np.add.at(dps, par, dp)
        idx = g.copy()
        self.last_value = np.full(view.n, np.nan)
        lo = 0
        for i, c in zip(rows, cands, strict=True):
            val = value[lo : lo + c.size]
            lo += c.size
            tied = val >= val.max() - TIE
            own = np.flatnonzero(c == g[i])
            j = int(own[0]) if own.size and tied[own[0]] else int(np.argmax(tied))
            idx[i] = c[j]
            self.last_value[i] = val[j]
        self._count(view.n, dps)
        return idx

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        return acts[self.choose(view)]


def dp_beam(budget: int, width: int, nk: int = 21) -> int:
    """Band searches of one ``Beam`` episode: ``nk`` for the root's greedy choice; at depth
    ``d`` each of ``min(width, nk**d)`` nodes has ``nk`` children, each one simulated step plus
    ``(nk + 1)`` per completion step (``budget - d - 1`` of them)."""
    total, nodes = nk, 1
    for d in range(budget):
        total += nodes * nk * (1 + (budget - d - 1) * (nk + 1))
        nodes = min(width, nodes * nk)
    return total
