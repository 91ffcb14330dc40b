"""Parameter sweeps: a grid of ensembles, run in-process or on Dask, never losing a finished batch.

A sweep is a grid of ``ModelConfig`` fields (and seeds) crossed with each other. Every point
is an ensemble (``EnsemblePlan``) cut into chunks of samples; a chunk is one task. Each
finished chunk is written atomically to ``OUT/chunks/<point>/<lo>-<hi>.npz`` by the process
that drives the sweep, and a point's result ``OUT/<point>.npz`` is assembled once all its
chunks are there. Re-running the same sweep skips every chunk already on disk, so a sweep
whose worker (or driver) died re-runs only what was lost. A chunk file that cannot be read is
reported, moved aside (``*.corrupt``) and recomputed: it is never used.

Config file (TOML)::

    steps_per_ly = 100          # or: steps = 6400
    samples = 16
    chunk = 4                   # samples per task (default: samples split over the workers)
    observables = ["avrho", "band_density", "hamming"]

    [grid]                      # lists are crossed; single values are fixed
    lattice = ["site", "tilted"]
    lx = [16, 32]               # ly defaults to lx
    seed = [0, 1]
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
import time
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ._version import __version__
from .config import ModelConfig
from .ensemble import (
    DEFAULT_OBSERVABLES,
    EnsemblePlan,
    _merge,
    _progress,
    _result,
    _run_batch_task,
    atomic_savez,
    plan_ensemble,
    read_npz,
)

CHUNK_FORMAT = "shearband-chunk-1"
_CONFIG_FIELDS = {f.name for f in fields(ModelConfig)}
_SWEEP_KEYS = {"steps", "steps_per_ly", "samples", "chunk", "observables", "grid", "name"}


@dataclass(frozen=True)
class SweepPoint:
    name: str
    plan: EnsemblePlan


@dataclass
class Sweep:
    """The points of a sweep and how they are cut into tasks."""

    points: list[SweepPoint]
    chunk: int | None = None
    source: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Sweep:
        unknown = set(d) - _SWEEP_KEYS
        if unknown:
            raise ValueError(
                f"unknown sweep key(s) {sorted(unknown)}; allowed: {sorted(_SWEEP_KEYS)}"
            )
        grid = dict(d.get("grid", {}))
        bad = set(grid) - _CONFIG_FIELDS - {"seed"}
        if bad:
            raise ValueError(
                f"unknown grid key(s) {sorted(bad)}; allowed: ModelConfig fields "
                f"{sorted(_CONFIG_FIELDS)} and 'seed'"
            )
        if ("steps" in d) == ("steps_per_ly" in d):
            raise ValueError("give exactly one of 'steps' and 'steps_per_ly'")
        samples = d.get("samples", 8)
        chunk = d.get("chunk")
        if chunk is not None and (not isinstance(chunk, int) or chunk < 1):
            raise ValueError(f"chunk must be a whole number >= 1, got {chunk!r}")
        obs = tuple(d.get("observables", DEFAULT_OBSERVABLES))
        keys = sorted(grid)
        values = [v if isinstance(v, list) else [v] for v in (grid[k] for k in keys)]
        points = []
        for combo in itertools.product(*values):
            p = dict(zip(keys, combo, strict=True))
            seed = p.pop("seed", 0)
            if "refresh" in p:
                p["refresh"] = tuple(p["refresh"])
            if "ly" not in p and "lx" in p and p.get("lattice") != "hierarchical":
                p["ly"] = p["lx"]
            config = ModelConfig(**p)
            steps = d["steps"] if "steps" in d else int(d["steps_per_ly"]) * config.ly
            plan = plan_ensemble(config, steps, samples, seed, obs)
            name = "_".join(f"{k}={_fmt(v)}" for k, v in zip(keys, combo, strict=True)) or "point"
            points.append(SweepPoint(name, plan))
        names = [p.name for p in points]
        if len(set(names)) != len(names):
            raise ValueError("the grid gives two points the same name; list each value once")
        return cls(points, chunk, d)

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> Sweep:
        try:
            with open(path, "rb") as f:
                d = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: not valid TOML: {e}") from None
        return cls.from_dict(d)

    def tasks(self, n_workers: int = 1) -> list[tuple[SweepPoint, int, int]]:
        out = []
        for p in self.points:
            s = p.plan.samples
            c = self.chunk or max(1, -(-s // max(1, 2 * n_workers)))
            out += [(p, lo, min(s, lo + c)) for lo in range(0, s, c)]
        return out


def _fmt(v) -> str:
    if isinstance(v, list | tuple):
        return "-".join(map(str, v))
    return str(v)


def _chunk_path(out: Path, point: SweepPoint, lo: int, hi: int) -> Path:
    return out / "chunks" / point.name / f"{lo:06d}-{hi:06d}.npz"


def _read_chunk(path: Path, point: SweepPoint) -> dict[str, np.ndarray] | None:
    """A finished chunk, or None when absent; a corrupt one is reported and moved aside."""
    if not path.exists():
        return None
    try:
        arrays, meta = read_npz(path, CHUNK_FORMAT, "chunk")
        if meta["plan"] != point.plan.to_dict():
            raise ValueError("it belongs to another sweep configuration")
    except ValueError as e:
        bad = path.with_suffix(".corrupt")
        os.replace(path, bad)
        print(
            f"shearband sweep: {path} unusable ({e}); moved to {bad.name}, recomputing",
            file=sys.stderr,
        )
        return None
    return arrays


def run_sweep(
    sweep: Sweep,
    out: str | os.PathLike,
    *,
    client=None,
    threads: int | None = None,
    progress: bool = False,
    command: str | None = None,
) -> dict[str, Any]:
    """Run every point of ``sweep``; returns counts ``{"computed", "reused", "points"}``.

    ``client``: a ``dask.distributed.Client`` (tasks on its workers, ``threads`` cores each,
    default 1); without one the chunks run here on ``threads`` cores (default all).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    command = command if command is not None else " ".join(sys.argv)
    n_workers = 1 if client is None else max(1, len(client.scheduler_info().get("workers", {})))
    tasks = sweep.tasks(n_workers)
    data = {p.name: p.plan.empty_data() for p in sweep.points}
    left: dict[str, int] = {p.name: 0 for p in sweep.points}
    todo = []
    reused = 0
    for point, lo, hi in tasks:
        part = _read_chunk(_chunk_path(out, point, lo, hi), point)
        if part is None:
            todo.append((point, lo, hi))
            left[point.name] += 1
        else:
            _merge(data[point.name], part, lo)
            reused += 1
    total = sum(p.plan.steps * p.plan.samples for p in sweep.points)
    done_steps = total - sum(p.plan.steps * (hi - lo) for p, lo, hi in todo)

    def finish_chunk(point: SweepPoint, lo: int, hi: int, part) -> None:
        meta = {
            "format": CHUNK_FORMAT,
            "plan": point.plan.to_dict(),
            "lo": lo,
            "hi": hi,
            "version": __version__,
        }
        atomic_savez(_chunk_path(out, point, lo, hi), part, meta)
        _merge(data[point.name], part, lo)
        left[point.name] -= 1

    with _progress(total, progress, "sweep") as bar:
        if bar is not None:
            bar.update(done_steps)
        if client is None:
            for point, lo, hi in todo:
                _, _, part = _run_batch_task(point.plan, lo, hi, threads)
                finish_chunk(point, lo, hi, part)
                if bar is not None:
                    bar.update(point.plan.steps * (hi - lo))
        else:
            from dask.distributed import as_completed

            futures = {}
            for point, lo, hi in todo:
                f = client.submit(
                    _run_batch_task, point.plan, lo, hi, threads or 1, pure=False, retries=3
                )
                futures[f] = point
            for f in as_completed(list(futures)):
                lo, hi, part = f.result()
                point = futures.pop(f)
                finish_chunk(point, lo, hi, part)
                f.release()
                if bar is not None:
                    bar.update(point.plan.steps * (hi - lo))
    for point in sweep.points:
        assert left[point.name] == 0
        result = _result(point.plan, data[point.name], command, threads or 1)
        result.meta["sweep_point"] = point.name
        result.save(out / f"{point.name}.npz")
    return {"computed": len(todo), "reused": reused, "points": len(sweep.points)}


@contextlib.contextmanager
def open_client(
    cluster: str | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    dashboard: bool = False,
):
    """A Dask client: ``cluster="local"`` starts a LocalCluster on loopback; ``scheduler``
    connects to a running one (``tcp://HOST:PORT``); neither yields None (in-process)."""
    if cluster is None and scheduler is None:
        yield None
        return
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as client:
            if dashboard:
                print(f"dashboard: {client.dashboard_link}", file=sys.stderr)
            yield client
        return
    if cluster != "local":
        raise ValueError(f"cluster must be 'local' (or pass a scheduler address), got {cluster!r}")
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0" if dashboard else None,
            processes=True,
        ) as lc,
        Client(lc) as client,
    ):
        if dashboard:
            print(f"dashboard: {client.dashboard_link}", file=sys.stderr)
        yield client


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a grid of ensembles (in-process or on Dask)")
    p.add_argument("config", help="the sweep's TOML file (see core/sweep.py)")
    p.add_argument("--out", default="runs/sweep", help="output directory")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--cluster", choices=["local"], default=None, help="start a Dask LocalCluster on loopback"
    )
    g.add_argument(
        "--scheduler", default=None, metavar="tcp://HOST:PORT", help="use a running Dask scheduler"
    )
    p.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    p.add_argument("--threads", type=int, default=None, help="cores per task")
    p.add_argument("--dashboard", action="store_true", help="serve and print the Dask dashboard")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cli)


def _cli(args) -> int:
    import shlex

    try:
        sweep = Sweep.from_file(args.config)
    except (OSError, ValueError) as e:
        raise SystemExit(f"shearband sweep: {e}") from None
    t0 = time.perf_counter()
    with open_client(args.cluster, args.scheduler, args.workers, args.dashboard) as client:
        counts = run_sweep(
            sweep,
            args.out,
            client=client,
            threads=args.threads,
            progress=not args.quiet,
            command=shlex.join(["shearband", *args.argv]),
        )
    print(
        f"sweep: {counts['points']} points, {counts['computed']} chunks computed, "
        f"{counts['reused']} reused, {time.perf_counter() - t0:.1f} s -> {args.out}"
    )
    return 0
