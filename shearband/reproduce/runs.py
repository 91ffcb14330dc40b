"""The runs of a reproduction: their plans, their seeds and the cache of their results.

A run is a ``core.ensemble.EnsemblePlan`` whose ``name`` is its key (``make_plan`` builds it,
with the seed derived from the key). Its result is kept under ``OUT/data/<name>/result.npz``
next to ``spec.json`` (``cache_record``: what was run, with version and command) and reused
while the record is unchanged: another preset, seed or spec reruns it.
"""

from __future__ import annotations

import json
import logging
import math
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core import __version__
from core.config import ModelConfig
from core.ensemble import MAX_SEED as _CORE_MAX_SEED
from core.ensemble import (
    EnsemblePlan,
    EnsembleResult,
    Sweep,
    atomic_write_text,
    load_result,
    plan_ensemble,
    run_ensemble,
    run_sweep,
)

from .presets import PARAMS

_log = logging.getLogger(__name__)

#: A run's seed is ``base * 2**32 + crc32(name)`` (``run_seed``): the checksum is below
#: ``_KEY_SPAN``.
_KEY_SPAN = 2**32

#: The largest base seed: the largest ``base`` whose run seeds, up to
#: ``base * 2**32 + 2**32 - 1``, are all seeds ``core.ensemble.MAX_SEED`` admits (int64):
#: ``2**31 - 1``.
MAX_BASE_SEED = (_CORE_MAX_SEED - (_KEY_SPAN - 1)) // _KEY_SPAN

#: The old name of ``MAX_BASE_SEED`` (``shearband.reproduce.MAX_SEED``): the cap of ``--seed``.
MAX_SEED = MAX_BASE_SEED


def time_grid(steps: int, per_decade: int = 10) -> tuple[int, ...]:
    """``0``, the integers ``round(10**(k/per_decade)) <= steps`` and ``steps`` itself.

    The same points for every ``steps`` (unlike ``core.log_times``), so that runs of different
    lengths can be compared time by time.
    """
    steps = int(steps)
    if steps <= 0:
        return (0,)
    n = int(math.floor(per_decade * math.log10(steps) + 1e-9))
    t = np.unique(np.rint(10.0 ** (np.arange(n + 1) / per_decade)).astype(np.int64))
    t = t[t <= steps]
    return (0, *(int(v) for v in t), *((steps,) if t[-1] != steps else ()))


def run_seed(name: str, base: int) -> int:
    """The seed of the run ``name``: ``base * 2**32 + crc32(name)`` (independent runs per key,
    the same seed for a key whatever else is run)."""
    return int(base) * _KEY_SPAN + zlib.crc32(name.encode())


@dataclass
class Context:
    """One reproduction: its preset, output folder, base seed and how to run."""

    preset: str
    out: Path
    seed: int = 0
    threads: int | None = None
    run: bool = True
    force: bool = False
    progress: bool = True
    command: str = ""
    results: dict[str, EnsembleResult] = field(default_factory=dict)
    log: Callable[[str], None] = _log.info

    @property
    def p(self) -> dict[str, Any]:
        """The preset's parameters (``PARAMS[preset]``)."""
        return PARAMS[self.preset]

    def data_dir(self, key: str) -> Path:
        return self.out / "data" / key


def make_plan(
    ctx: Context,
    name: str,
    config: ModelConfig,
    steps: int,
    samples: int,
    observables: Sequence[str],
    times: Sequence[int] | None = None,
    *,
    per_decade: int = 10,
    snapshot_times: Sequence[int] | None = None,
    snapshot_samples: int = 1,
    hamming_windows: Sequence[int] | None = None,
) -> EnsemblePlan:
    """The validated plan of the run ``name`` with its seed ``run_seed(name, ctx.seed)``,
    recorded at ``times`` (default: ``time_grid(steps, per_decade)``)."""
    return plan_ensemble(
        config,
        steps,
        samples,
        run_seed(name, ctx.seed),
        observables,
        time_grid(steps, per_decade) if times is None else times,
        snapshot_times=snapshot_times,
        snapshot_samples=snapshot_samples,
        hamming_windows=hamming_windows,
        name=name,
    )


#: What the square runs (``square_plan``, Fig. 15's) record.
SQUARE_OBSERVABLES = ("avrho", "band_density", "hamming", "hamming_hist")


def square_plan(ctx: Context, lattice: str, L: int, tmax_L: float, samples: int) -> EnsemblePlan:
    """An ``L x L`` sample of ``lattice`` (the hierarchical one of generation ``log2 L``) to
    ``t = tmax_L * L``: density, band density, Hamming distance and its histogram."""
    steps = int(round(tmax_L * L))
    if lattice == "hierarchical":
        config = ModelConfig(lattice="hierarchical", generation=int(round(math.log2(L))))
    else:
        config = ModelConfig(lattice=lattice, lx=L, ly=L)
    return make_plan(
        ctx,
        f"square_{lattice}_L{L}_t{steps}_s{samples}",
        config,
        steps,
        samples,
        SQUARE_OBSERVABLES,
        per_decade=40,
        hamming_windows=time_grid(steps + 1, 5)[1:],
    )


def rect_plan(
    ctx: Context, prefix: str, lx: int, ly: int, tmax_Ly: float, samples: int
) -> EnsemblePlan:
    """A site-lattice ``ly x lx`` sample to ``t = tmax_Ly * ly``, with the activity."""
    steps = int(round(tmax_Ly * ly))
    return make_plan(
        ctx,
        f"{prefix}_{ly}x{lx}_t{steps}_s{samples}",
        ModelConfig(lattice="site", lx=lx, ly=ly),
        steps,
        samples,
        ("avrho", "band_density", "hamming", "activity"),
    )


def cost(plan: EnsemblePlan) -> float:
    """Element-steps of a run (a rough measure of its work)."""
    return float(plan.steps) * plan.samples * plan.config.n_elements


def cache_record(plan: EnsemblePlan) -> dict[str, Any]:
    """What ``OUT/data/<name>/spec.json`` keeps of a run; a saved result is reused while its
    record equals this. (The layout of the first version, so that older folders stay valid:
    ``None`` for the snapshot times and windows of a run that records none.)"""
    obs = plan.observables
    return {
        "key": plan.name,
        "config": plan.config.to_dict(),
        "steps": plan.steps,
        "samples": plan.samples,
        "seed": plan.seed,
        "observables": list(obs),
        "times": list(plan.times),
        "snapshot_times": list(plan.snapshot_times) if "snapshots" in obs else None,
        "snapshot_samples": plan.snapshot_samples,
        "hamming_windows": list(plan.hamming_windows) if "hamming_hist" in obs else None,
    }


def _load_cached(ctx: Context, plan: EnsemblePlan) -> EnsembleResult | None:
    d = ctx.data_dir(plan.name)
    try:
        saved = json.loads((d / "spec.json").read_text())
    except (FileNotFoundError, ValueError):
        return None
    if saved.get("spec") != cache_record(plan):
        return None
    try:
        return load_result(d / "result.npz")
    except (FileNotFoundError, ValueError):
        return None


def _store(ctx: Context, plan: EnsemblePlan, res: EnsembleResult, elapsed: float | None) -> None:
    """Keep a fresh result under ``OUT/data/<name>`` with the record of the run that made it."""
    if elapsed is not None:
        res.meta["elapsed_s"] = round(elapsed, 3)
    res.meta["preset"] = ctx.preset
    res.meta["run_key"] = plan.name
    d = ctx.data_dir(plan.name)
    res.save(d / "result.npz")
    record = {
        "spec": cache_record(plan),
        "preset": ctx.preset,
        "version": __version__,
        "command": ctx.command,
        "elapsed_s": None if elapsed is None else round(elapsed, 3),
    }
    atomic_write_text(d / "spec.json", json.dumps(record, indent=2) + "\n")


def saved_seconds(ctx: Context, plans: list[EnsemblePlan]) -> float:
    """The simulation time recorded in the saved runs among ``plans`` (seconds)."""
    total = 0.0
    for p in plans:
        path = ctx.data_dir(p.name) / "spec.json"
        if path.exists():
            total += json.loads(path.read_text()).get("elapsed_s") or 0.0
    return total


def run_as_sweep(ctx: Context, plans: list[EnsemblePlan], client=None) -> int:
    """Run every plan without a saved result as one durable sweep (``core.ensemble.sweep``):
    chunks of samples are tasks (on ``client``'s Dask workers, or here), each finished chunk is
    kept under ``OUT/sweep/chunks`` so an interrupted reproduction resumes where it stopped.
    Returns the number of plans run."""
    todo = [p for p in plans if ctx.force or _load_cached(ctx, p) is None]
    if not todo or not ctx.run:
        return 0
    ctx.log(f"  sweep of {len(todo)} run(s) -> {ctx.out / 'sweep'}")
    t0 = time.perf_counter()
    run_sweep(
        Sweep(todo),
        ctx.out / "sweep",
        client=client,
        threads=ctx.threads,
        progress=ctx.progress,
        command=ctx.command,
    )
    for p in todo:
        _store(ctx, p, load_result(ctx.out / "sweep" / f"{p.name}.npz"), None)
    ctx.log(f"  sweep done in {time.perf_counter() - t0:.1f} s")
    return len(todo)


def obtain(ctx: Context, plan: EnsemblePlan) -> EnsembleResult:
    """The result of ``plan``: from memory, from ``OUT/data/<name>`` or freshly run (a
    ``ValueError`` when it must run and ``ctx.run`` is off)."""
    if plan.name in ctx.results:
        return ctx.results[plan.name]
    res = None if ctx.force else _load_cached(ctx, plan)
    if res is None:
        if not ctx.run:
            raise ValueError(
                f"no saved result for {plan.name!r} (preset {ctx.preset}, seed {ctx.seed}) "
                f"under {ctx.data_dir(plan.name)}; run without --no-run first"
            )
        c = plan.config
        ctx.log(
            f"  run {plan.name}: {c.lattice} {c.ly}x{c.lx} rho_init={c.rho_init:g}, "
            f"{plan.samples} samples x {plan.steps} steps"
        )
        t0 = time.perf_counter()
        res = run_ensemble(
            plan.config,
            plan.steps,
            plan.samples,
            plan.seed,
            observables=plan.observables,
            times=np.asarray(plan.times, np.int64),
            snapshot_times=plan.snapshot_times,
            snapshot_samples=plan.snapshot_samples,
            x0=plan.x0,
            hamming_windows=plan.hamming_windows,
            threads=ctx.threads,
            progress=ctx.progress,
            command=ctx.command,
        )
        _store(ctx, plan, res, time.perf_counter() - t0)
    ctx.results[plan.name] = res
    return res
