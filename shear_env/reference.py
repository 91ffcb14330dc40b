"""Reference solvers of ``ShearBand-v1`` (and, where they apply, ``ShearBand-v0``) and their table.

    python -m shear_env.reference --env ShearBand-v1 --seeds 100000:100200
    python -m shear_env.reference --env ShearBand-v1 --lx 32 --ly 32 --json --out FILE
    python -m shear_env.reference --help

Every policy acts on a vector env through its exact float64 state (``env.state``, the
``core.batch.BatchState``; ``env.stress_limits``, ``env.steps_left``, ...), never the float32
observation, and returns Box actions for the env's ``action_mode``
(``shear_env.action_from_refresh``):

- ``noop``: the paper's ``[0, 1]``; ``random``: uniform actions (seeded per episode).
- ``constant``: the best constant range on a 0.05 grid of ``0 <= a <= b <= 1``.
- ``guard`` (StressGuard): ``[1, 1]`` while ``sigma < L - delta``, else ``[L, L]``.
- ``openloop``: the best fixed sequence of deterministic refreshes ``[v_t, v_t]``
  (``v_t`` in ``LOOKAHEAD_VALUES``), the same for every episode; ``percondition``: one such
  sequence per cell of a 3 x 3 grid of ``(rho_init, stress_limit)``.
- ``greedy``: ``[v, v]`` maximising ``g(v) = v - f(v) - stress_penalty * max(0, f(v) - L)``.
- ``greedy2``: two-step greedy, ``g(v) + max_w g(w)`` after ``[v, v]`` (exactly simulated).
- ``planner``: the one-step rollout over greedy: each candidate ``[v, v]`` followed by greedy to
  the end of the budget, simulated exactly; the best simulated return wins.

Tuned parameters come from the tuning seeds (``--tune-seeds``, default ``0:64``, drawn from the
env's default condition distribution whatever ``--options`` say, so one tuned policy is
evaluated on every condition) and are cached in the ``--out`` JSON. See ``docs/benchmark.md``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core import __version__
from core.batch import BatchState
from core.config import MAX_SIDE, count_arg
from core.ensemble.storage import atomic_write_text
from core.strict_json import json_safe

from . import _lookahead as LA
from .checks import check_output, check_output_dir, check_seed_range
from .logs import configure_logging
from .params import action_from_refresh, refresh_from_action
from .policies import constant_grid

log = logging.getLogger("shear_env.reference")  # also when run as __main__

ENV_V0, ENV_V1 = "ShearBand-v0", "ShearBand-v1"
ENVS = (ENV_V0, ENV_V1)
try:
    from .v1 import LOOKAHEAD_VALUES
except ImportError:  # the env is not there yet: the contract's values
    LOOKAHEAD_VALUES = np.linspace(0.0, 1.0, 21)
TIE = 1e-12  # g values (or returns) within this of the best count as ties: smallest v wins
CONSTANT_STEP = 0.05
GUARD_DELTAS = np.round(np.arange(0.0, 0.3001, 0.01), 10)
CONDITION_CELLS = 3
DEFAULT_RHO_INIT_RANGE = (0.0, 0.3)
DEFAULT_STRESS_LIMIT_RANGE = (0.45, 0.6)
V0_STEPS = 256
V0_LIMIT = 0.5
MAX_SIM_BYTES = 256 * 2**20  # memory for simulation slots, per planner / tuning call
POLICIES = (
    "noop",
    "random",
    "constant",
    "guard",
    "openloop",
    "percondition",
    "greedy",
    "greedy2",
    "planner",
)
V0_POLICIES = ("noop", "random", "constant", "guard", "greedy", "greedy2", "planner")
TUNED = ("constant", "guard", "openloop", "percondition")


# --- the env's exact state ---------------------------------------------------------------------
@dataclass
class EnvView:
    """What the solvers read: the exact state of a v1 (or v0) env, single or vector."""

    state: BatchState
    limits: np.ndarray  # float64 (N,)
    rho_inits: np.ndarray  # float64 (N,)
    steps_left: np.ndarray  # int64 (N,)
    budget: int
    penalty: float
    action_mode: str
    version: int
    vector: bool
    stochastic: float  # v1's stochastic_refresh (0: deterministic refreshes are exact)

    @property
    def n(self) -> int:
        return self.state.n

    def sigma(self) -> np.ndarray:
        """The band densities, as ``BatchState.band_density``."""
        s = self.state
        v = s.costs / s.config.lx
        return v / s.levels if s.levels else v

    def avrho(self) -> np.ndarray:
        return np.array([self.state.avrho(i) for i in range(self.n)])


def env_view(env: Any) -> EnvView:
    """The exact state of a ``ShearBand-v1`` env (public accessors) or a ``ShearBand-v0`` one."""
    from gymnasium.vector import VectorEnv

    from .shear_band import MAX_EPISODE_STEPS, ShearBandEnv, ShearBandVectorEnv

    u = getattr(env, "unwrapped", env)
    vector = isinstance(u, VectorEnv)
    if hasattr(u, "stress_limits"):
        p = u.params
        view = EnvView(
            u.state,
            np.asarray(u.stress_limits, np.float64),
            np.asarray(u.rho_inits, np.float64),
            np.asarray(u.steps_left, np.int64),
            int(u.budget),
            float(p.stress_penalty),
            str(p.action_mode),
            1,
            vector,
            float(getattr(p, "stochastic_refresh", 0.0)),
        )
    elif isinstance(u, ShearBandEnv | ShearBandVectorEnv):
        p = u.params
        if p.task != "stress_limit":
            raise ValueError(f"the solvers need task='stress_limit', got {p.task!r}")
        s = u._engine.state
        if vector:
            steps = u.max_episode_steps
        else:
            spec = getattr(env, "spec", None)
            steps = getattr(spec, "max_episode_steps", None) or MAX_EPISODE_STEPS
        if steps is None:
            raise ValueError("a v0 vector env needs max_episode_steps for the solvers")
        view = EnvView(
            s,
            np.full(s.n, p.stress_limit),
            np.full(s.n, p.model.rho_init),
            np.maximum(int(steps) - s.ts, 0),
            int(steps),
            float(p.stress_penalty),
            str(p.action_mode),
            0,
            vector,
            0.0,
        )
    else:
        raise ValueError(f"env must be a ShearBand-v1 or ShearBand-v0 env, got {type(u).__name__}")
    if view.action_mode not in ("center_width", "endpoints"):
        raise ValueError(
            f"the solvers choose refresh ranges: action_mode must be 'center_width' or "
            f"'endpoints', got {view.action_mode!r}"
        )
    return view


def refresh_actions(values: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """The Box actions of the deterministic refreshes ``[v, v]`` (float32, ``(K, 2)``) and the
    value the env then writes (float64, ``(K,)``; ``v`` up to the float32 action's rounding)."""
    acts = np.stack([action_from_refresh(v, v, mode) for v in values])
    ab = refresh_from_action(acts, mode)
    assert np.array_equal(ab[:, 0], ab[:, 1])
    return acts, ab[:, 0].copy()


# --- policies ----------------------------------------------------------------------------------
class Policy:
    """A reference policy: ``reset(view, seeds)`` at each reset, ``act(view)`` each step;
    ``policy(env)`` gives the actions for a v1 (or v0) env directly: ``(num_envs, 2)`` float32
    for a vector env, ``(2,)`` for a single env."""

    name = "policy"
    needs_exact = False  # True: simulates deterministic refreshes (no stochastic_refresh)

    def reset(self, view: EnvView, seeds: Sequence[int] | None = None) -> None:
        pass

    def act(self, view: EnvView) -> np.ndarray:
        raise NotImplementedError

    def params(self) -> dict[str, Any]:
        return {}

    def __call__(self, env: Any) -> np.ndarray:
        view = env_view(env)
        a = self.act(view)
        return a if view.vector else a[0]


class ConstantRange(Policy):
    """Always ``U[a, b]``; ``noop`` is the paper's ``[0, 1]``."""

    def __init__(self, a: float, b: float, name: str = "constant") -> None:
        self.a, self.b, self.name = float(a), float(b), name
        self._act: dict[str, np.ndarray] = {}

    def act(self, view: EnvView) -> np.ndarray:
        x = self._act.get(view.action_mode)
        if x is None:
            x = self._act[view.action_mode] = action_from_refresh(self.a, self.b, view.action_mode)
        return np.repeat(x[None], view.n, axis=0)

    def params(self) -> dict[str, Any]:
        return {"range": [self.a, self.b]}


class RandomPolicy(Policy):
    """Uniform Box actions, from one generator per episode seeded with ``(seed, episode)``."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)
        self.rngs: list[np.random.Generator] = []

    def reset(self, view: EnvView, seeds: Sequence[int] | None = None) -> None:
        seeds = range(view.n) if seeds is None else seeds
        self.rngs = [np.random.default_rng([self.seed, int(s)]) for s in seeds]

    def act(self, view: EnvView) -> np.ndarray:
        if len(self.rngs) != view.n:
            self.reset(view)
        return np.stack([g.uniform(-1.0, 1.0, 2) for g in self.rngs]).astype(np.float32)


class StressGuard(Policy):
    """``[1, 1]`` while the band density is below ``L - delta``, else ``[L, L]`` (L: the
    episode's stress limit)."""

    name = "guard"

    def __init__(self, delta: float) -> None:
        self.delta = float(delta)

    def act(self, view: EnvView) -> np.ndarray:
        push = action_from_refresh(1.0, 1.0, view.action_mode)
        hold = np.stack([action_from_refresh(L, L, view.action_mode) for L in view.limits])
        low = view.sigma() < view.limits - self.delta
        return np.where(low[:, None], push, hold).astype(np.float32)

    def params(self) -> dict[str, Any]:
        return {"delta": self.delta}


class OpenLoop(Policy):
    """The deterministic refresh ``[v_t, v_t]`` at step ``t = budget - steps_left``, with
    ``v_t = LOOKAHEAD_VALUES[schedule[t]]``; one schedule for every episode."""

    name = "openloop"

    def __init__(self, schedule: Sequence[int], values: np.ndarray = LOOKAHEAD_VALUES) -> None:
        self.schedule = np.asarray(schedule, np.int64)
        self.values = np.asarray(values, np.float64)

    def _index(self, view: EnvView, sched: np.ndarray) -> np.ndarray:
        t = np.clip(view.budget - view.steps_left, 0, sched.shape[-1] - 1)
        return sched[t] if sched.ndim == 1 else sched[np.arange(view.n), t]

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        return acts[self._index(view, self.schedule)]

    def params(self) -> dict[str, Any]:
        return {"schedule": [float(self.values[k]) for k in self.schedule]}


class PerCondition(OpenLoop):
    """One open-loop schedule per cell of a grid over ``(rho_init, stress_limit)``; each
    episode follows the schedule of the cell holding its conditions."""

    name = "percondition"

    def __init__(self, table: np.ndarray, rho_edges, limit_edges, values=LOOKAHEAD_VALUES):
        self.table = np.asarray(table, np.int64)  # (cells_rho, cells_limit, T)
        self.rho_edges = np.asarray(rho_edges, np.float64)
        self.limit_edges = np.asarray(limit_edges, np.float64)
        self.values = np.asarray(values, np.float64)

    @staticmethod
    def cell(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
        k = edges.size - 1
        lo, hi = edges[0], edges[-1]
        if hi <= lo:
            return np.zeros(np.shape(x), np.int64)
        return np.clip(np.floor((np.asarray(x) - lo) / (hi - lo) * k), 0, k - 1).astype(np.int64)

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        ci = self.cell(view.rho_inits, self.rho_edges)
        cj = self.cell(view.limits, self.limit_edges)
        return acts[self._index(view, self.table[ci, cj])]

    def params(self) -> dict[str, Any]:
        v = self.values
        return {
            "rho_init_edges": self.rho_edges.tolist(),
            "stress_limit_edges": self.limit_edges.tolist(),
            "schedules": [[[float(v[k]) for k in s] for s in row] for row in self.table],
        }


class Greedy(Policy):
    """``[v, v]`` maximising ``g(v) = v - f(v) - stress_penalty * max(0, f(v) - L)`` over
    ``v`` in ``LOOKAHEAD_VALUES``, ``f`` from ``shear_env._lookahead.lookahead``; ties (within
    1e-12) go to the smallest ``v``."""

    name = "greedy"

    def __init__(self, values: np.ndarray = LOOKAHEAD_VALUES, parallel: bool = False) -> None:
        self.values = np.asarray(values, np.float64)
        self.parallel = parallel
        self._f = np.zeros((0, self.values.size))
        self._idx = np.zeros(0, np.int64)

    def choose(self, view: EnvView) -> np.ndarray:
        """Greedy's value index per lattice, ``(N,)``."""
        n = view.n
        if self._f.shape[0] != n:
            self._f = np.zeros((n, self.values.size))
            self._idx = np.zeros(n, np.int64)
        LA.lookahead(view.state, self.values, self._f, parallel=self.parallel)
        LA.greedy_pick_all(self._f, self.values, view.limits, view.penalty, TIE, self._idx)
        return self._idx

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        return acts[self.choose(view)]


class Planner(Policy):
    """The one-step rollout over greedy: for each candidate ``[v, v]``, simulate it and then
    greedy until the budget is spent (or ``horizon`` steps), exactly, on copies of the state;
    pick the best simulated return. Ties (within 1e-12) go to greedy's own choice when it is
    among them (the planner departs from greedy only where that is strictly better), else to
    the smallest ``v``.

    ``tail=True`` adds greedy's one-step value ``max g`` of the last simulated state when the
    episode goes on beyond the horizon (``horizon=1, tail=True`` is the two-step greedy).
    After each ``act``: ``last_value`` (the chosen candidate's simulated return-to-go) and
    ``last_reward`` (its simulated first reward, which is the reward the env then pays).
    """

    name = "planner"
    needs_exact = True

    def __init__(
        self,
        horizon: int | None = None,
        tail: bool = False,
        values: np.ndarray = LOOKAHEAD_VALUES,
        parallel: bool = True,
        name: str | None = None,
    ) -> None:
        if horizon is not None and (isinstance(horizon, bool) or int(horizon) < 1):
            raise ValueError(f"horizon must be None or a whole number >= 1, got {horizon!r}")
        self.horizon = None if horizon is None else int(horizon)
        self.tail = bool(tail)
        self.values = np.asarray(values, np.float64)
        self.parallel = parallel
        if name is not None:
            self.name = name
        self._sim: LA.SimBatch | None = None
        self._greedy = Greedy(self.values)
        self.last_value = np.zeros(0)
        self.last_reward = np.zeros(0)

    def params(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "tail": self.tail}

    def values_of(self, view: EnvView) -> tuple[np.ndarray, np.ndarray]:
        """Simulated ``(first reward, return)`` of every candidate, ``(N, K)`` each."""
        if view.stochastic > 0:
            raise ValueError(
                f"{self.name} simulates deterministic refreshes exactly; it needs "
                f"stochastic_refresh=0, got {view.stochastic}"
            )
        s = view.state
        n, nk = s.n, self.values.size
        _, applied = refresh_actions(self.values, view.action_mode)
        cand = LA.grid_values(s, applied)
        lq = LA.grid_values(s, self.values)
        left = np.maximum(view.steps_left, 1).astype(np.int64)
        steps = left if self.horizon is None else np.minimum(left, self.horizon)
        per = max(1, MAX_SIM_BYTES // (nk * LA.SimBatch.slot_bytes(s, nk)))
        chunk = min(n, per)
        sim = self._sim
        if sim is None or sim.m != chunk * nk or sim.config != s.config:
            sim = self._sim = LA.SimBatch(s, chunk * nk, nk)
        first = np.zeros((n, nk))
        value = np.zeros((n, nk))
        src = LA.source(s)
        kernel = LA.rollout_parallel if self.parallel else LA.rollout_serial
        for lo in range(0, n, chunk):
            hi = min(n, lo + chunk)
            look = (lq, self.values, cand, sim.scratch, sim.lout, left[lo:hi], TIE,
                    s.stencil, s.periodic)  # fmt: skip
            kernel(
                tuple(a[lo:hi] for a in src), sim.sim, sim.work, look, cand,
                view.limits[lo:hi], steps[lo:hi], view.penalty, s.levels, self.tail,
                first[lo:hi], value[lo:hi],
            )  # fmt: skip
        return first, value

    def choose(self, view: EnvView) -> np.ndarray:
        first, value = self.values_of(view)
        best = value.max(axis=1, keepdims=True)
        tied = value >= best - TIE
        rows = np.arange(view.n)
        g = self._greedy.choose(view)
        j = np.where(tied[rows, g], g, np.argmax(tied, axis=1))
        self.last_value, self.last_reward = value[rows, j], first[rows, j]
        return j

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        return acts[self.choose(view)]


def two_step_greedy() -> Planner:
    """``g(v)`` plus greedy's best ``g`` after ``[v, v]``: the planner cut to one step, with a
    one-step greedy tail."""
    return Planner(horizon=1, tail=True, name="greedy2")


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
    two = [[top] * k + [w] * (budget - k) for k in range(budget + 1) for w in range(nv)]
    two = np.unique(np.array(two, np.int64), axis=0)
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


# --- running episodes --------------------------------------------------------------------------
@dataclass
class Bench:
    """One benchmark configuration: the env id and its keywords."""

    env_id: str
    kwargs: dict[str, Any]

    def make(self, n: int):
        if self.env_id == ENV_V1:
            from .v1 import ShearBandV1VectorEnv

            return ShearBandV1VectorEnv(n, **self.kwargs)
        from .shear_band import ShearBandVectorEnv

        return ShearBandVectorEnv(n, max_episode_steps=V0_STEPS, **self.kwargs)

    def ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        if self.env_id == ENV_V0:
            r = float(self.kwargs.get("rho_init", 0.0))
            L = float(self.kwargs.get("stress_limit", V0_LIMIT))
            return (r, r), (L, L)
        return (
            tuple(self.kwargs.get("rho_init_range", DEFAULT_RHO_INIT_RANGE)),
            tuple(self.kwargs.get("stress_limit_range", DEFAULT_STRESS_LIMIT_RANGE)),
        )

    def reset(self, env, seeds: Sequence[int], options: dict[str, Any] | None):
        return env.reset(seed=[int(s) for s in seeds], options=options or None)


def run_episodes(
    bench: Bench,
    policy: Policy,
    seeds: Sequence[int],
    options: dict[str, Any] | None = None,
    trace: int = 0,
    progress=None,
) -> dict[str, Any]:
    """One episode per seed, all in one vector env: per-episode return, cost (the sum of
    ``info["cost"]``), dead-time fraction (steps with ``hamming == 0``), the upper bound
    ``(Ly - 1) (1 - avrho(0))``, the conditions, and for the first ``trace`` episodes the
    refresh ranges, band densities and rewards of every step."""
    env = bench.make(len(seeds))
    _, info = bench.reset(env, seeds, options)
    view = env_view(env)
    n = view.n
    ly = view.state.config.ly
    bound = (ly - 1) * (1.0 - np.asarray(info["avrho"], np.float64))
    policy.reset(view, seeds)
    ret, cost, dead = np.zeros(n), np.zeros(n), np.zeros(n)
    tr: dict[str, list] = {"a": [], "b": [], "sigma": [], "reward": []}
    limits, rho_inits = view.limits.copy(), view.rho_inits.copy()
    for _ in range(view.budget):
        view = env_view(env)
        a = policy.act(view)
        _, r, term, trunc, info = env.step(a)
        ret += r
        sigma = np.asarray(info["band_density"], np.float64)
        c = info["cost"] if "cost" in info else np.maximum(sigma - limits, 0.0)
        cost += c
        dead += np.asarray(info["hamming"]) == 0.0
        if trace:
            ab = refresh_from_action(a[:trace], view.action_mode)
            tr["a"].append(ab[:, 0].tolist())
            tr["b"].append(ab[:, 1].tolist())
            tr["sigma"].append(sigma[:trace].tolist())
            tr["reward"].append(np.asarray(r[:trace]).tolist())
        if progress is not None:
            progress.update(1)
    if not (np.all(term) or np.all(trunc)):
        raise RuntimeError("the episodes did not end together after the budget")
    env.close()
    out = {
        "return": ret,
        "cost": cost,
        "dead_time": dead / view.budget,
        "upper_bound": bound,
        "rho_init": rho_inits,
        "stress_limit": limits,
    }
    if trace:
        out["trace"] = {k: np.array(v).T.tolist() for k, v in tr.items()}
    return out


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


def build_policy(name: str, tuned: dict[str, Any], horizon: int | None = None) -> Policy:
    """The policy ``name`` with its tuned parameters."""
    if name == "noop":
        return ConstantRange(0.0, 1.0, name="noop")
    if name == "random":
        return RandomPolicy(0)
    if name == "constant":
        return ConstantRange(*tuned["constant"]["range"])
    if name == "guard":
        return StressGuard(tuned["guard"]["delta"])
    if name == "openloop":
        return OpenLoop(tuned["openloop"]["schedule"])
    if name == "percondition":
        pc = tuned["percondition"]
        table = [[c["schedule"] for c in row] for row in pc["cells"]]
        return PerCondition(table, pc["rho_init_edges"], pc["stress_limit_edges"])
    if name == "greedy":
        return Greedy()
    if name == "greedy2":
        return two_step_greedy()
    if name == "planner":
        return Planner(horizon=horizon)
    raise ValueError(f"unknown policy {name!r}; allowed: {', '.join(POLICIES)}")


# --- statistics --------------------------------------------------------------------------------
def _mean_se(x: np.ndarray) -> tuple[float | None, float | None]:
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None, None
    se = float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else None
    return float(x.mean()), se


def paired(a: np.ndarray, b: np.ndarray) -> dict[str, float | None]:
    """Per-seed differences ``a - b``: mean, paired standard error and z."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    m, se = _mean_se(d)
    z = None if se is None or se == 0 or m is None else m / se
    return {"mean": m, "se": se, "z": z}


def summarise(results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Normalised returns, means +- standard errors and paired comparisons."""
    noop = results.get("noop", {}).get("return")
    plan = results.get("planner", {}).get("return")
    summary: dict[str, Any] = {}
    for name, res in results.items():
        if noop is not None and plan is not None:
            den = plan - noop
            with np.errstate(divide="ignore", invalid="ignore"):
                norm = np.where(den != 0, (res["return"] - noop) / den, np.nan)
            res["normalised"] = norm
        row: dict[str, Any] = {}
        for key in ("return", "normalised", "cost", "dead_time", "upper_bound"):
            if key in res:
                m, se = _mean_se(res[key])
                row[key] = {"mean": m, "se": se}
        if noop is not None and plan is not None:  # robust where some R_planner ~ R_noop
            den = float(plan.mean() - noop.mean())
            row["normalised_of_means"] = (
                float(res["return"].mean() - noop.mean()) / den if den != 0 else None
            )
        summary[name] = row
    names = list(results)
    pairs = {}
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            pairs[f"{a} - {b}"] = paired(results[a]["return"], results[b]["return"])
    bound = next(iter(results.values()))["upper_bound"] if results else None
    return {"policies": summary, "paired": pairs, "bound_holds": _bound_holds(results, bound)}


def _bound_holds(results, bound) -> bool | None:
    if bound is None:
        return None
    return bool(all(np.all(r["return"] <= bound + 1e-9) for r in results.values()))


# --- CLI ---------------------------------------------------------------------------------------
def _parse_range(text: str, what: str) -> range:
    try:
        lo, hi = (int(p) for p in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{what} must be a range START:STOP of whole numbers (e.g. 100000:100200), got {text!r}"
        ) from None
    if lo < 0 or hi <= lo:
        raise argparse.ArgumentTypeError(f"{what} must satisfy 0 <= START < STOP, got {text!r}")
    try:
        return check_seed_range(range(lo, hi), what)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _seeds(text: str) -> range:
    return _parse_range(text, "--seeds")


def _tune_seeds(text: str) -> range:
    return _parse_range(text, "--tune-seeds")


def _kv(text: str, what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if not text:
        return out
    for item in text.split(","):
        key, sep, val = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise argparse.ArgumentTypeError(
                f"{what} must be KEY=VALUE pairs separated by commas, got {item!r}"
            )
        val = val.strip()
        if ":" in val:  # a range lo:hi
            try:
                out[key] = tuple(float(p) for p in val.split(":"))
            except ValueError:
                raise argparse.ArgumentTypeError(f"{what}: bad range {item!r}") from None
            continue
        for cast in (int, float):
            try:
                out[key] = cast(val)
                break
            except ValueError:
                continue
        else:
            out[key] = {"true": True, "false": False}.get(val.lower(), val)
    return out


def _options(text: str) -> dict[str, Any]:
    opts = _kv(text, "--options")
    for k, v in opts.items():
        if k not in ("rho_init", "stress_limit"):
            raise argparse.ArgumentTypeError(
                f"--options takes rho_init and stress_limit, got {k!r}"
            )
        if not isinstance(v, int | float) or isinstance(v, bool):
            raise argparse.ArgumentTypeError(f"--options {k} must be a number, got {v!r}")
        hi_ok = v < 1.0 if k == "rho_init" else v <= 1.0
        if not (0.0 <= v and hi_ok):
            allowed = "[0, 1)" if k == "rho_init" else "[0, 1]"
            raise argparse.ArgumentTypeError(f"--options {k} must lie in {allowed}, got {v!r}")
        opts[k] = float(v)
    return opts


def _env_kwargs(text: str) -> dict[str, Any]:
    kw = _kv(text, "--env-kwargs")
    for k in ("lx", "ly", "action_mode", "lookahead", "stochastic_refresh", "render_mode"):
        if k in kw:
            hint = f"use --{k}" if k in ("lx", "ly") else "the solvers fix it"
            raise argparse.ArgumentTypeError(f"--env-kwargs may not set {k} ({hint})")
    return kw


def _policy_list(text: str) -> list[str]:
    names = [p for p in text.replace(",", " ").split() if p]
    bad = [p for p in names if p not in POLICIES]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown policy name(s) {bad or text!r}; allowed: {', '.join(POLICIES)}"
        )
    return list(dict.fromkeys(names))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m shear_env.reference",
        description="Reference solvers of ShearBand-v1 (and v0) on held-out seeds: a table of "
        "returns, normalised returns, costs and dead time.",
    )
    ap.add_argument("--env", default=ENV_V1, choices=ENVS, help="the env id")
    ap.add_argument("--seeds", type=_seeds, default=range(100000, 100200), help="START:STOP")
    ap.add_argument("--tune-seeds", type=_tune_seeds, default=range(0, 64), help="START:STOP")
    ap.add_argument(
        "--lx", type=count_arg(2, MAX_SIDE), default=16, help="columns (band length), >= 2"
    )
    ap.add_argument("--ly", type=count_arg(2, MAX_SIDE), default=16, help="rows, >= 2")
    ap.add_argument("--options", type=_options, default={}, help="rho_init=X,stress_limit=L")
    ap.add_argument("--env-kwargs", type=_env_kwargs, default={}, help="other env keywords")
    ap.add_argument("--policies", type=_policy_list, default=None, help="names, comma separated")
    ap.add_argument(
        "--horizon", type=count_arg(1), default=None, help="cap the planner's rollouts (steps)"
    )
    ap.add_argument("--retune", action="store_true", help="tune again even if cached in --out")
    ap.add_argument("--json", action="store_true", help="print the run as strict JSON")
    ap.add_argument(
        "--out",
        default=None,
        help="JSON file to merge the run into (and cache the tuning in); its folder must exist; "
        "checked before the work",
    )
    ap.add_argument(
        "--trace",
        type=count_arg(0),
        default=1,
        help="the first N episodes of --seeds whose steps are recorded (N <= the number of seeds)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument(
        "--figures",
        default=None,
        metavar="DIR",
        help="instead of running, draw the figures of the --out file into DIR",
    )
    return ap


PER_EPISODE = ("return", "cost", "dead_time", "normalised")
CONDITIONS = ("rho_init", "stress_limit", "upper_bound")


def _per_seed(results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per-episode data: the conditions and bound once, the metrics per policy."""
    first = next(iter(results.values()))
    out: dict[str, Any] = {k: first[k] for k in CONDITIONS}
    out["policies"] = {
        name: {k: res[k] for k in PER_EPISODE if k in res} for name, res in results.items()
    }
    return out


def dumps(obj: Any, indent: int = 1, _level: int = 0) -> str:
    """Strict JSON, dicts indented and lists of numbers (or of such lists) on one line."""
    pad = " " * (indent * (_level + 1))
    if isinstance(obj, dict) and obj:
        items = [
            f"{pad}{json.dumps(str(k))}: {dumps(v, indent, _level + 1)}" for k, v in obj.items()
        ]
        return "{\n" + ",\n".join(items) + "\n" + " " * (indent * _level) + "}"
    if isinstance(obj, list) and any(isinstance(v, dict) for v in obj):
        items = [pad + dumps(v, indent, _level + 1) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + " " * (indent * _level) + "]"
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


def _key(d: dict[str, Any]) -> str:
    return json.dumps(json_safe(d), sort_keys=True)


def _command(argv: Sequence[str]) -> str:
    return shlex.join(["python", "-m", "shear_env.reference", *argv])


PROG = "python -m shear_env.reference"


def _fail(message: str) -> None:
    """The command line's refusal: one line on stderr, exit status 2."""
    print(f"{PROG}: error: {' '.join(str(message).splitlines())}", file=sys.stderr)
    raise SystemExit(2)


def _load(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {"version": __version__, "tuned": {}, "runs": {}}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        _fail(f"cannot read --out {path}: {e}")
    if not isinstance(data, dict) or "runs" not in data or "tuned" not in data:
        _fail(
            f"--out {path} is not a results file of this tool (no 'runs' and 'tuned' keys); "
            "choose another file"
        )
    return data


def _fmt(m: dict[str, float | None], digits: int = 3) -> str:
    if m is None or m.get("mean") is None:
        return "-"
    se = m.get("se")
    return f"{m['mean']:.{digits}f} +- {se:.{digits}f}" if se is not None else f"{m['mean']:.3f}"


def format_table(run: dict[str, Any]) -> str:
    c = run["config"]
    lines = [
        f"{c['env']} {c['lx']}x{c['ly']} options={c['options'] or 'default distribution'} "
        f"seeds={run['seeds'][0]}:{run['seeds'][-1] + 1} ({len(run['seeds'])} episodes)",
        f"{'policy':<14}{'return':>18}{'normalised':>18}{'norm. of means':>16}{'cost':>18}"
        f"{'dead time':>18}{'s/episode':>11}",
    ]
    for name, row in run["summary"]["policies"].items():
        nm = row.get("normalised_of_means")
        sec = run.get("seconds_per_episode", {}).get(name)
        lines.append(
            f"{name:<14}{_fmt(row.get('return')):>18}{_fmt(row.get('normalised')):>18}"
            f"{'-' if nm is None else f'{nm:.3f}':>16}{_fmt(row.get('cost')):>18}"
            f"{_fmt(row.get('dead_time')):>18}{'-' if sec is None else f'{sec:.4f}':>11}"
        )
    ub = next(iter(run["summary"]["policies"].values()), {}).get("upper_bound")
    lines.append(f"{'upper bound':<14}{_fmt(ub):>18}")
    for name, p in run.get("tuned_params", {}).items():
        lines.append(f"tuned {name}: {json.dumps(json_safe(p))}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    configure_logging()
    if args.figures is not None:
        if not args.out or not Path(args.out).is_file():
            ap.error("--figures draws the runs of an existing --out FILE; pass --out")
        try:
            check_output_dir(args.figures, "--figures")
        except ValueError as e:
            ap.error(str(e))
        data = _load(Path(args.out))
        try:
            for path in plot_results(data, Path(args.figures)):
                print(f"wrote {path}")
        except OSError as e:
            _fail(f"cannot write into --figures {args.figures}: {e}")
        return 0
    out_path = None
    if args.out is not None:  # before any work; the file is merged into, so it may exist
        if args.out and not Path(args.out).parent.is_dir():
            ap.error(f"--out must be a file in an existing folder, got {args.out!r}")
        try:
            out_path = check_output(args.out, "--out", force=True)
        except ValueError as e:
            ap.error(str(e))
    if args.trace > len(args.seeds):
        ap.error(
            f"--trace {args.trace}: the first N episodes of --seeds are traced, N in 0 ... "
            f"{len(args.seeds)} (the number of --seeds)"
        )
    allowed = POLICIES if args.env == ENV_V1 else V0_POLICIES
    names = args.policies or list(allowed)
    bad = [p for p in names if p not in allowed]
    if bad:
        ap.error(f"policy(ies) {bad} do not apply to {args.env}; allowed: {', '.join(allowed)}")
    if args.env == ENV_V0 and args.options:
        ap.error("ShearBand-v0 takes no --options (its conditions are fixed)")
    kwargs = {"lx": args.lx, "ly": args.ly, **args.env_kwargs}
    bench = Bench(args.env, kwargs)
    try:
        probe = bench.make(1)
        bench.reset(probe, [0], args.options)
        env_view(probe)
    except (ValueError, TypeError) as e:
        ap.error(str(e))
    horizon = args.horizon
    if args.env == ENV_V0 and horizon is None and "planner" in names:
        horizon = V0_PLANNER_HORIZON
    data = _load(out_path) if out_path else {"version": __version__, "tuned": {}, "runs": {}}
    tune_cfg = {"env": args.env, "kwargs": kwargs, "tune_seeds": [args.tune_seeds.start,
                args.tune_seeds.stop]}  # fmt: skip
    tkey = _key(tune_cfg)
    cached = {} if args.retune else dict(data["tuned"].get(tkey, {}).get("params", {}))
    need = [p for p in names if p in TUNED and p not in cached]
    from tqdm import tqdm

    seeds = list(args.seeds)
    t0 = time.perf_counter()
    if need:
        n_steps = len(constant_grid(CONSTANT_STEP)) * ("constant" in need)
        n_steps += len(GUARD_DELTAS) * ("guard" in need)
        n_steps += 9 * ("openloop" in need) + 81 * ("percondition" in need)
        with tqdm(total=n_steps, desc="tuning", disable=args.no_progress, leave=False) as bar:
            new = tune(bench, args.tune_seeds, need, progress=bar)
        cached.update(new)
        entry = data["tuned"].setdefault(tkey, {"config": tune_cfg, "params": {}})
        entry["params"].update(new)
        entry["command"] = _command(argv)
        entry["seconds"] = time.perf_counter() - t0
    tune_s = time.perf_counter() - t0
    results: dict[str, dict[str, Any]] = {}
    timing: dict[str, float] = {}
    budget = _initial_view(bench, [0]).budget
    with tqdm(
        total=budget * len(names), desc="episodes", disable=args.no_progress, leave=False
    ) as bar:
        for name in names:
            pol = build_policy(name, cached, horizon)
            t1 = time.perf_counter()
            results[name] = run_episodes(
                bench, pol, seeds, args.options, trace=args.trace, progress=bar
            )
            timing[name] = (time.perf_counter() - t1) / len(seeds)
    summary = summarise(results)
    run = {
        "version": __version__,
        "command": _command(argv),
        "config": {"env": args.env, **kwargs, "options": args.options, "horizon": horizon},
        "seeds": seeds,
        "tune_seeds": [args.tune_seeds.start, args.tune_seeds.stop],
        "tuned_params": {k: cached[k] for k in names if k in cached},
        "summary": summary,
        "seconds_per_episode": timing,
        "tuning_seconds": tune_s,
        "per_seed": _per_seed(results),
        "trace": {name: res["trace"] for name, res in results.items() if "trace" in res},
    }
    run = json_safe(run)
    if args.json:  # stdout holds the JSON alone; the table goes to the log (stderr)
        log.info("%s", format_table(run))
        print(json.dumps(run, allow_nan=False))
    else:
        print(format_table(run))
    if out_path:
        rkey = _key({**run["config"], "seeds": [seeds[0], seeds[-1] + 1]})
        data["runs"][rkey] = run
        data["version"] = __version__
        try:  # atomically: a failed write keeps the previous file
            atomic_write_text(out_path, dumps(json_safe(data)) + "\n")
        except OSError as e:
            if not args.json:  # nothing computed is lost: the run goes to stdout instead
                print(json.dumps(run, allow_nan=False))
            _fail(
                f"cannot write --out {out_path}: {e.strerror or e}; the run's JSON was printed "
                "instead"
            )
    return 0


V0_PLANNER_HORIZON = 16


def _run_label(run: dict[str, Any]) -> str:
    c = run["config"]
    lab = f"{c['env'][-2:]} {c['lx']}x{c['ly']}"
    opts = c.get("options") or {}
    if opts:
        lab += " " + ", ".join(
            f"{'rho0' if k == 'rho_init' else 'L'}={v:g}" for k, v in opts.items()
        )
    extra = {k: v for k, v in c.items() if k not in ("env", "lx", "ly", "options", "horizon")}
    if extra:
        lab += " " + ", ".join(f"{k}={v}" for k, v in extra.items())
    return lab


def plot_results(data: dict[str, Any], out_dir: Path) -> list[Path]:
    """``benchmark_normalised.png`` (mean normalised return per policy and run) and
    ``benchmark_actions.png`` (greedy's and the planner's refreshes and band densities over
    the first traced episode of each default-distribution v1 run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    runs = list(data["runs"].values())
    plain = [r for r in runs if set(r["config"]) <= {"env", "lx", "ly", "options", "horizon"}]
    panels = (
        ("default conditions: mean +- s.e. of the per-episode normalised return",
         [r for r in plain if not r["config"]["options"]], False),
        ("corner conditions: normalised mean return (R - R_noop, R_planner - R_noop averaged)",
         [r for r in plain if r["config"]["options"]], True),
    )  # fmt: skip
    written = []
    names = [p for p in POLICIES if p != "planner"]
    fig, axes = plt.subplots(2, 1, figsize=(10, 8))
    for ax, (title, group, of_means) in zip(axes, panels, strict=True):
        width = 0.8 / max(1, len(group))
        for k, run in enumerate(group):
            pols = run["summary"]["policies"]
            xs, m, se = [], [], []
            for x, p in enumerate(names):
                if p not in pols:
                    continue
                row = pols[p]
                v = row.get("normalised_of_means") if of_means else row["normalised"]["mean"]
                xs.append(x)
                m.append(np.nan if v is None else v)
                se.append(0.0 if of_means else row["normalised"]["se"] or 0.0)
            ax.bar(np.array(xs) + (k - (len(group) - 1) / 2) * width, m, width,
                   yerr=None if of_means else se, label=_run_label(run), capsize=2)  # fmt: skip
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel("normalised return (planner = 1)")
        ax.set_ylim(-0.7, 1.15)
        ax.legend(fontsize=7, ncol=3, loc="upper left")
        ax.set_title(title, fontsize=9)
    fig.suptitle("Reference solvers on held-out seeds (noop = 0, planner = 1)", fontsize=10)
    fig.tight_layout()
    path = out_dir / "benchmark_normalised.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)
    main_runs = [r for r in plain if r["config"]["env"] == ENV_V1 and not r["config"]["options"]]
    main_runs = [r for r in main_runs if "greedy" in r["trace"] and "planner" in r["trace"]]
    if main_runs:
        fig, axes = plt.subplots(2, len(main_runs), figsize=(5 * len(main_runs), 5.5),
                                 squeeze=False, sharex="col")  # fmt: skip
        for k, run in enumerate(main_runs):
            L = run["per_seed"]["stress_limit"][0]
            r0 = run["per_seed"]["rho_init"][0]
            for name, st in (("greedy", "o-"), ("planner", "s-")):
                tr = run["trace"][name]
                t = np.arange(len(tr["a"][0]))
                axes[0, k].plot(t, tr["a"][0], st, ms=3, label=name)
                axes[1, k].plot(t + 1, tr["sigma"][0], st, ms=3, label=name)
            axes[1, k].axhline(L, color="r", lw=0.8, ls="--", label="stress limit L")
            axes[0, k].set_title(
                f"{_run_label(run)}, seed {run['seeds'][0]} (rho_init={r0:.3f}, L={L:.3f})",
                fontsize=9,
            )
            axes[0, k].set_ylabel("refresh v_t of [v_t, v_t]")
            axes[1, k].set_ylabel("band density sigma(t+1)")
            axes[1, k].set_xlabel("step t")
            axes[0, k].legend(fontsize=8)
            axes[1, k].legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / "benchmark_actions.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written


if __name__ == "__main__":
    raise SystemExit(main())
