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
- ``planner_h2`` ... ``planner_h6``: the planner with its rollouts cut to ``h`` steps.
- ``beam16``, ``beam64``, ``rollout_planner``, ``planner_first1..3``, ``shortlist_*``: the
  searches of ``shear_env.search`` (a beam ranked by reward so far plus greedy's exact
  completion; the rollout over the planner; the planner for the first k steps, then greedy;
  hand-made first-step shortlists), re-exported here.

Every policy counts its decision-time compute in band searches (``Policy.dp_count``; greedy:
21 per step); ``run_episodes`` reports it with the wall and CPU time spent deciding, and
``summarise`` as ``compute`` (``x_greedy``: in multiples of greedy's ``21 * budget``).

Tuned parameters come from the tuning seeds (``--tune-seeds``, default ``0:64``, drawn from the
env's default condition distribution whatever ``--options`` say, so one tuned policy is
evaluated on every condition) and are cached in the ``--out`` JSON. See ``docs/benchmark.md``.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.batch import BatchState

from . import _lookahead as LA
from .ids import ENV_ID_V0, ENV_ID_V1
from .params import action_from_refresh, refresh_from_action
from .v1 import LOOKAHEAD_VALUES

log = logging.getLogger("shear_env.reference")  # also when run as __main__

ENV_V0, ENV_V1 = ENV_ID_V0, ENV_ID_V1  # the old names, still imported by other modules
ENVS = (ENV_V0, ENV_V1)
TIE = 1e-12  # g values (or returns) within this of the best count as ties: smallest v wins
CONSTANT_STEP = 0.05
GUARD_DELTAS = np.round(np.arange(0.0, 0.3001, 0.01), 10)
CONDITION_CELLS = 3
DEFAULT_RHO_INIT_RANGE = (0.0, 0.3)
DEFAULT_STRESS_LIMIT_RANGE = (0.45, 0.6)
V0_STEPS = 256
V0_LIMIT = 0.5
MAX_SIM_BYTES = 256 * 2**20  # memory for simulation slots, per planner / tuning call
#: the searches of ``shear_env.search`` (and truncated planners), by name: ``build_policy``
SEARCH_POLICIES = (
    "beam16", "beam64", "planner_first1", "planner_first2", "planner_first3",
    "planner_h2", "planner_h4", "planner_h6",
    "shortlist_all", "shortlist_mid5", "shortlist_limit3", "shortlist_limit1",
    "rollout_planner",
)  # fmt: skip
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
    *SEARCH_POLICIES,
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
    obs: Any = None  # run_episodes: the env's last observation (for ObservationPolicy)
    env: Any = None  # run_episodes: the env itself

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
        if isinstance(u, ShearBandVectorEnv):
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
    for a vector env, ``(2,)`` for a single env. ``params()``: its parameters (JSON-ready).

    Decision-time compute: ``dp_count`` (int64, ``(N,)``) is the number of band searches
    (``shear_env._search.DP_UNITS``; greedy: 21 per step) each lattice's decisions have cost
    since ``reset``; ``run_episodes`` reports it per episode."""

    name = "policy"
    needs_exact = False  # True: simulates deterministic refreshes (no stochastic_refresh)
    dp_count: np.ndarray = np.zeros(0, np.int64)

    def reset(self, view: EnvView, seeds: Sequence[int] | None = None) -> None:
        self.dp_count = np.zeros(view.n, np.int64)

    def counted(self, n: int) -> np.ndarray:
        """``dp_count``, zeroed first if it is not for ``n`` lattices."""
        if self.dp_count.shape != (n,):
            self.dp_count = np.zeros(n, np.int64)
        return self.dp_count

    def _count(self, n: int, dps) -> None:
        self.dp_count = self.counted(n) + np.asarray(dps, np.int64)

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
        super().reset(view, seeds)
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
        self._count(n, self.values.size)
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
        self._count(view.n, self.dps(view))
        return j

    def dps(self, view: EnvView) -> np.ndarray:
        """Band searches of one ``choose`` per lattice: per candidate one simulated step, then
        ``K + 1`` per greedy step and ``K`` for a tail; plus ``K`` for greedy's own choice."""
        nk = self.values.size
        left = np.maximum(view.steps_left, 1).astype(np.int64)
        steps = left if self.horizon is None else np.minimum(left, self.horizon)
        per = 1 + (steps - 1) * (nk + 1) + np.where(self.tail & (left > steps), nk, 0)
        return nk * per + nk

    def act(self, view: EnvView) -> np.ndarray:
        acts, _ = refresh_actions(self.values, view.action_mode)
        return acts[self.choose(view)]


class ObservationPolicy(Policy):
    """The adapter that lets ``run_episodes`` score a policy that reads observations (a learned
    agent): ``act(view)`` returns ``fn(view.obs, view.env)`` (Box actions, ``(N, 2)``).
    ``dps_per_step``: the band searches its observation costs per step (21 where the env's
    observation carries the look-ahead entries, else 0), counted in ``dp_count``."""

    def __init__(self, fn, name: str = "agent", dps_per_step: int = 0) -> None:
        self.fn, self.name, self.dps_per_step = fn, name, int(dps_per_step)

    def act(self, view: EnvView) -> np.ndarray:
        if view.obs is None:
            raise ValueError(f"{self.name} reads observations: run it through run_episodes")
        self._count(view.n, self.dps_per_step)
        return np.asarray(self.fn(view.obs, view.env), np.float32)

    def params(self) -> dict[str, Any]:
        return {"dps_per_step": self.dps_per_step}


def two_step_greedy() -> Planner:
    """``g(v)`` plus greedy's best ``g`` after ``[v, v]``: the planner cut to one step, with a
    one-step greedy tail."""
    return Planner(horizon=1, tail=True, name="greedy2")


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
    refresh ranges, band densities and rewards of every step.

    Decision-time compute: ``dp_count`` (band searches per episode, the policy's count),
    ``greedy_dps`` (greedy's, ``21 * budget``), and ``decision_ms`` / ``decision_cpu_ms`` (wall
    and process CPU time in ``policy.act``, per episode: the run's total over the episodes).
    Every policy, solver or learned (``ObservationPolicy``), is played by this one loop."""
    env = bench.make(len(seeds))
    obs, info = bench.reset(env, seeds, options)
    view = env_view(env)
    n = view.n
    ly = view.state.config.ly
    bound = (ly - 1) * (1.0 - np.asarray(info["avrho"], np.float64))
    policy.reset(view, seeds)
    policy.dp_count = np.zeros(n, np.int64)
    wall = cpu = 0.0
    ret, cost, dead = np.zeros(n), np.zeros(n), np.zeros(n)
    tr: dict[str, list] = {"a": [], "b": [], "sigma": [], "reward": []}
    limits, rho_inits = view.limits.copy(), view.rho_inits.copy()
    for _ in range(view.budget):
        view = env_view(env)
        view.obs, view.env = obs, env
        t0, c0 = time.perf_counter(), time.process_time()
        a = policy.act(view)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        obs, r, term, trunc, info = env.step(a)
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
        "dp_count": policy.counted(n).astype(np.float64),
        "greedy_dps": len(LOOKAHEAD_VALUES) * view.budget,
        "decision_ms": 1e3 * wall / n,
        "decision_cpu_ms": 1e3 * cpu / n,
    }
    if trace:
        out["trace"] = {k: np.array(v).T.tolist() for k, v in tr.items()}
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
        table = np.array([[c["schedule"] for c in row] for row in pc["cells"]], np.int64)
        return PerCondition(table, pc["rho_init_edges"], pc["stress_limit_edges"])
    if name == "greedy":
        return Greedy()
    if name == "greedy2":
        return two_step_greedy()
    if name == "planner":
        return Planner(horizon=horizon)
    if name in SEARCH_POLICIES:
        from . import search

        tail = name.rsplit("_", 1)[-1]
        if name == "rollout_planner":
            return search.RolloutPlanner()
        if name.startswith("beam"):
            return search.Beam(int(name[4:]))
        if name.startswith("planner_first"):
            return search.PlannerFirstK(int(name[13:]))
        if name.startswith("planner_h"):
            return Planner(horizon=int(name[9:]), name=name)
        return search.Shortlist(tail)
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
        for key in ("return", "normalised", "cost", "dead_time", "upper_bound", "dp_count"):
            if key in res:
                m, se = _mean_se(res[key])
                row[key] = {"mean": m, "se": se}
        if "dp_count" in res and res.get("greedy_dps"):
            row["compute"] = {
                "dp_per_episode": float(np.mean(res["dp_count"])),
                "x_greedy": float(np.mean(res["dp_count"])) / res["greedy_dps"],
                "decision_ms_per_episode": res.get("decision_ms"),
                "decision_cpu_ms_per_episode": res.get("decision_cpu_ms"),
            }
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


#: the command line's names (``shear_env.reference_cli``), still importable from here
_CLI_NAMES = ("main", "build_parser", "format_table", "plot_results", "dumps", "run_key")
#: the searches (``shear_env.search``), importable from here
_SEARCH_NAMES = ("Beam", "PlannerFirstK", "RolloutPlanner", "Shortlist", "SHORTLISTS", "dp_beam")
#: the tuning of the open-loop and constant policies (``shear_env.tuning``), importable from here
_TUNING_NAMES = ("ScheduleSim", "tune_schedule", "tune", "_initial_view")


def __getattr__(name: str) -> Any:
    if name in _CLI_NAMES:
        from . import reference_cli

        return getattr(reference_cli, name)
    if name in _SEARCH_NAMES:
        from . import search

        return getattr(search, name)
    if name in _TUNING_NAMES:
        from . import tuning

        return getattr(tuning, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":
    from shear_env.reference_cli import main

    sys.exit(main())
