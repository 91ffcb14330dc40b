"""Tuning of the open-loop and fixed-parameter ``ShearBand-v1`` solvers of
``shear_env.reference`` (``constant``, ``guard``, ``openloop``, ``percondition``) on exact
simulations of the tuning episodes; re-exported by ``shear_env.reference``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _lookahead as LA
from .policies import constant_grid
from .reference import (
    CONDITION_CELLS,
    CONSTANT_STEP,
    GUARD_DELTAS,
    LOOKAHEAD_VALUES,
    MAX_SIM_BYTES,
    TIE,
    Bench,
    ConstantRange,
    EnvView,
    StressGuard,
    env_view,
    refresh_actions,
    run_episodes,
)


# --- exact simulation of open-loop schedules ---------------------------------------------------
class ScheduleSim:
    """Returns of open-loop schedules on a fixed set of episodes (their initial states), exact."""

    def __init__(self, view: EnvView, values: np.ndarray = LOOKAHEAD_VALUES, parallel=True):
        if view.stochastic > 0:
            raise ValueError("open-loop tuning needs stochastic_refresh=0")
        s = view.state
        self.state = s
        self.n = s.n
        self.src = tuple(a.copy() for a in LA.source(s))
        self.limits = view.limits.copy()
        self.penalty = view.penalty
        _, applied = refresh_actions(values, view.action_mode)
        self.q = LA.grid_values(s, applied)
        per = max(1, MAX_SIM_BYTES // LA.SimBatch.slot_bytes(s))
        self.chunk = max(1, min(per // self.n, 4 * len(values)))
        self.sim = LA.SimBatch(s, self.chunk * self.n)
        self.kernel = LA.schedule_parallel if parallel else LA.schedule_serial

    def returns(self, schedules: np.ndarray, src: tuple | None = None) -> np.ndarray:
        """``(A, N)`` returns of the value-index schedules ``(A, T)`` from ``src`` (default:
        the episodes' initial states)."""
        src = self.src if src is None else src
        sched = np.atleast_2d(np.asarray(schedules, np.int64))
        out = np.zeros((sched.shape[0], self.n))
        for lo in range(0, sched.shape[0], self.chunk):
            part = self.q[sched[lo : lo + self.chunk]]
            self.kernel(src, self.sim.sim, self.sim.work, part, self.limits, self.penalty,
                        self.state.levels, out[lo : lo + part.shape[0]])  # fmt: skip
        return out

    def advance(self, src: tuple, k: int) -> tuple:
        """The states after the refresh with value index ``k`` from ``src``."""
        self.kernel(src, self.sim.sim, self.sim.work, self.q[[[k]]], self.limits, self.penalty,
                    self.state.levels, np.zeros((1, self.n)))  # fmt: skip
        return self.sim.slots(0, self.n)


def tune_schedule(sim: ScheduleSim, budget: int, max_sweeps: int = 8, progress=None) -> dict:
    """The best two-phase schedule ``[1, 1] x k, then [w, w]``, improved by coordinate descent
    over every step (each step's 21 values against the mean return, the rest kept)."""
    nv = sim.q.size
    top = nv - 1  # the index of v = 1
    rows = [[top] * k + [w] * (budget - k) for k in range(budget + 1) for w in range(nv)]
    two = np.unique(np.array(rows, np.int64), axis=0)
    mean = sim.returns(two).mean(axis=1)
    best = int(np.argmax(mean >= mean.max() - TIE))
    cur = two[best].copy()
    start = float(mean[best])
    history = [start]
    if progress is not None:
        progress.update(1)
    for _ in range(max_sweeps):
        changed = False
        src = sim.src
        for t in range(budget):
            alts = np.repeat(cur[None, t:], nv, axis=0)
            alts[:, 0] = np.arange(nv)
            m = sim.returns(alts, src).mean(axis=1)
            k = int(np.argmax(m >= m.max() - TIE))
            if m[k] > m[cur[t]] + TIE:
                cur[t] = k
                changed = True
            src = sim.advance(src, int(cur[t]))
        history.append(float(sim.returns(cur).mean()))
        if progress is not None:
            progress.update(1)
        if not changed:
            break
    return {
        "schedule": cur.tolist(),
        "two_phase": two[best].tolist(),
        "two_phase_return": start,
        "tuning_return": history[-1],
        "sweeps": history,
    }


# --- tuning ------------------------------------------------------------------------------------
def _initial_view(bench: Bench, seeds: Sequence[int], options=None) -> EnvView:
    env = bench.make(len(seeds))
    bench.reset(env, seeds, options)
    return env_view(env)


def tune(bench: Bench, seeds: Sequence[int], which: Sequence[str], progress=None) -> dict:
    """Tuned parameters of the policies in ``which`` (a subset of ``TUNED``) on ``seeds``."""
    out: dict[str, Any] = {}
    if "constant" in which:
        grid = constant_grid(CONSTANT_STEP)
        means = []
        for a, b in grid:
            r = run_episodes(bench, ConstantRange(a, b), seeds)["return"]
            means.append(float(r.mean()))
            if progress is not None:
                progress.update(1)
        k = int(np.argmax(means))
        out["constant"] = {"range": list(grid[k]), "tuning_return": means[k]}
    if "guard" in which:
        means = []
        for d in GUARD_DELTAS:
            means.append(float(run_episodes(bench, StressGuard(d), seeds)["return"].mean()))
            if progress is not None:
                progress.update(1)
        k = int(np.argmax(means))
        out["guard"] = {"delta": float(GUARD_DELTAS[k]), "tuning_return": means[k]}
    view = None
    if "openloop" in which:
        view = _initial_view(bench, seeds)
        out["openloop"] = tune_schedule(ScheduleSim(view), view.budget, progress=progress)
    if "percondition" in which:
        (r0, r1), (l0, l1) = bench.ranges()
        re = np.linspace(r0, r1, CONDITION_CELLS + 1)
        le = np.linspace(l0, l1, CONDITION_CELLS + 1)
        table = []
        for i in range(CONDITION_CELLS):
            row = []
            for j in range(CONDITION_CELLS):
                opts = {
                    "rho_init": 0.5 * (re[i] + re[i + 1]),
                    "stress_limit": 0.5 * (le[j] + le[j + 1]),
                }
                v = _initial_view(bench, seeds, opts)
                res = tune_schedule(ScheduleSim(v), v.budget, progress=progress)
                row.append({**opts, **res})
            table.append(row)
        out["percondition"] = {
            "rho_init_edges": re.tolist(),
            "stress_limit_edges": le.tolist(),
            "cells": table,
        }
    return out
