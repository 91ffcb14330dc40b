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
    refresh = [0.0, 1.0]        # one pair; [[0, 1], [0.5, 1]] sweeps two

Every value is checked before anything runs; a bad one is a ``ValueError`` naming the file and
the key (``s.toml: grid.lx = inf: lx must be a finite whole number >= 1, got inf``). An empty
``[grid]`` or an empty list is an error. A grid of more than ``MAX_POINTS`` points is refused
at once, before any point is checked (checking takes about 0.1 ms a point), unless the cap is
lifted (``max_points=None``, ``shearband sweep --force``). The output folder is locked for the
whole sweep (``core.ensemble.output_lock``), and every chunk read back is validated against
its plan.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import stat
import sys
import tomllib
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..config import (
    CHOICES,
    MAX_SIDE,
    MAX_STEPS,
    ModelConfig,
    check_choice,
    check_keys,
    check_refresh,
    check_unit,
    check_whole,
)
from .batching import check_threads, make_result, merge, progress_bar
from .checkpoint import Check, check_data
from .estimate import format_duration, plan_seconds
from .plan import (
    DEFAULT_OBSERVABLES,
    MAX_SAMPLES,
    MAX_SEED,
    OBSERVABLES,
    EnsemblePlan,
    check_count,
    plan_ensemble,
)
from .runner import check_run_memory, memory_parts, run_batch_task
from .storage import atomic_savez, check_path, not_regular, output_lock, read_npz

CHUNK_FORMAT = "shearband-chunk-1"


#: The most LocalCluster worker processes (``--workers``).


_CONFIG_FIELDS = {f.name for f in fields(ModelConfig)}

#: The most points a grid may have unless the cap is lifted (``--force``): 10,000 points are
#: checked in about a second; a million took minutes before a word was printed.
MAX_POINTS = 10_000

#: The largest sweep file read (a TOML file of more is not a sweep file).
MAX_SWEEP_FILE_BYTES = 16 << 20

#: Seconds to check one grid point (``plan_ensemble`` and ``ModelConfig``), for the estimate.
_CHECK_SECONDS = 1e-4


_SWEEP_KEYS = {"steps", "steps_per_ly", "samples", "chunk", "observables", "grid", "name"}


_WHOLE = {"lx": 1, "ly": 1, "window": 1, "exact_every": 1, "generation": 0, "seed": 0}


def _whole_key(d: dict, key: str, minimum: int, maximum: int) -> int:
    try:
        return check_whole(d[key], key, minimum, maximum)
    except ValueError as e:
        raise ValueError(f"{key} = {d[key]!r}: {e}") from None


def _grid_values(key: str, value) -> list[tuple[Any, Any]]:
    """``(as written, checked)`` for each value grid ``key`` takes: a list sweeps its entries, a
    single value is fixed. ``refresh`` is a pair: ``[0.1, 0.9]`` is one range,
    ``[[0, 1], [0.5, 1]]`` two. Point names use the values as written."""
    if key == "refresh":
        several = isinstance(value, list) and bool(value) and isinstance(value[0], list | tuple)
        values = value if several else [value]
    else:
        values = value if isinstance(value, list) else [value]
    if not values:
        raise ValueError(
            f"grid.{key} = []: an empty list gives a sweep of no points; give at least one value"
        )
    out = []
    for raw in values:
        v: Any
        try:
            if key in CHOICES:
                v = check_choice(raw, key, CHOICES[key])
            elif key in _WHOLE:
                v = check_whole(raw, key, _WHOLE[key], MAX_SEED if key == "seed" else MAX_SIDE)
            elif key == "rho_init":
                v = check_unit(raw, key)
            elif key == "refresh":
                v = check_refresh(raw, key)
            else:  # pragma: no cover - every ModelConfig field is listed above
                raise ValueError(f"{key} cannot be swept")
        except ValueError as e:
            raise ValueError(f"grid.{key} = {value!r}: {e}") from None
        out.append((raw, v))
    return out


_POINT_NAME = re.compile(r"^[A-Za-z0-9_=+,-][A-Za-z0-9._=+,-]*$")


class ChunkWarning(RuntimeWarning):
    """A stored chunk could not be used (edited, truncated, from another sweep): it is moved
    aside as ``*.corrupt`` and recomputed."""


@dataclass
class Sweep:
    """The points of a sweep (each an ``EnsemblePlan`` whose ``name`` is unique: it names the
    point's result file and chunk folder) and how they are cut into tasks."""

    points: list[EnsemblePlan]
    chunk: int | None = None
    source: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for p in self.points:
            if not isinstance(p, EnsemblePlan):
                raise ValueError(f"a sweep's points are EnsemblePlans, got {type(p).__name__}")
            if not _POINT_NAME.match(p.name):
                raise ValueError(
                    f"sweep point name {p.name!r}: must be a non-empty file name of letters, "
                    f"digits and ._=+,- (not starting with '.')"
                )
        names = [p.name for p in self.points]
        if len(set(names)) != len(names):
            raise ValueError("the grid gives two points the same name; list each value once")

    @classmethod
    def from_dict(
        cls, d: dict[str, Any], *, max_points: int | None | str = "default", announce=None
    ) -> Sweep:
        """A sweep from its TOML table, checked value by value: every message names its key.

        A grid of more than ``max_points`` points (default ``MAX_POINTS``; None: no cap) is a
        ValueError with its count, at once; ``announce(n)`` is called with the count before
        the points are checked."""
        check_keys(d, _SWEEP_KEYS, "sweep")
        if "grid" not in d:
            raise ValueError("grid is missing: add a [grid] table of ModelConfig fields to sweep")
        grid = d["grid"]
        if not isinstance(grid, dict):
            raise ValueError(
                f"grid = {grid!r}: grid must be a table ([grid]) of ModelConfig fields and "
                f"'seed', each a value or a list of values"
            )
        if not grid:
            raise ValueError(
                "grid is empty: give at least one ModelConfig field, e.g. lx = [16, 32]"
            )
        bad = set(grid) - _CONFIG_FIELDS - {"seed"}
        if bad:
            raise ValueError(
                f"unknown grid key(s) {sorted(bad)}; allowed: ModelConfig fields "
                f"{sorted(_CONFIG_FIELDS)} and 'seed'"
            )
        if ("steps" in d) == ("steps_per_ly" in d):
            raise ValueError("give exactly one of 'steps' and 'steps_per_ly'")
        per_ly = "steps_per_ly" in d
        count = _whole_key(d, "steps_per_ly" if per_ly else "steps", 1, MAX_STEPS)
        samples = _whole_key(d, "samples", 1, MAX_SAMPLES) if "samples" in d else 8
        chunk = _whole_key(d, "chunk", 1, MAX_SAMPLES) if "chunk" in d else None
        obs = d.get("observables", list(DEFAULT_OBSERVABLES))
        if isinstance(obs, str):
            obs = [obs]
        if not isinstance(obs, list) or not obs or not all(isinstance(o, str) for o in obs):
            raise ValueError(
                f"observables = {obs!r}: must be a non-empty list of names from "
                f"{', '.join(OBSERVABLES)}"
            )
        if "name" in d and not isinstance(d["name"], str):
            raise ValueError(f"name = {d['name']!r}: must be a string")
        keys = sorted(grid)
        values = [_grid_values(k, grid[k]) for k in keys]
        n = math.prod(len(v) for v in values)
        cap: int | None
        if isinstance(max_points, str):
            if max_points != "default":
                raise ValueError(
                    f"max_points must be a whole number, None or 'default', got {max_points!r}"
                )
            cap = MAX_POINTS
        else:
            cap = max_points
        if cap is not None and n > cap:
            sizes = " x ".join(f"{k}: {len(v)}" for k, v in zip(keys, values, strict=True))
            raise ValueError(
                f"the grid has {n:,} points ({sizes} values), more than the cap of {cap:,} "
                f"points (docs/reliability.md); checking them alone would take about "
                f"{format_duration(n * _CHECK_SECONDS)}: split the sweep or sweep fewer "
                f"values, or pass --force to run it anyway"
            )
        if announce is not None:
            announce(n)
        points = []
        for combo in itertools.product(*values):
            p = {k: v for k, (_, v) in zip(keys, combo, strict=True)}
            name = "_".join(f"{k}={_fmt(raw)}" for k, (raw, _) in zip(keys, combo, strict=True))
            seed = p.pop("seed", 0)
            if "ly" not in p and "lx" in p and p.get("lattice") != "hierarchical":
                p["ly"] = p["lx"]
            try:
                config = ModelConfig(**p)
                steps = count * config.ly if per_ly else count
                if steps > MAX_STEPS:
                    raise ValueError(f"steps_per_ly * ly must be <= {MAX_STEPS}, got {steps}")
                plan = plan_ensemble(config, steps, samples, seed, obs, name=name)
            except ValueError as e:
                raise ValueError(f"grid point {name}: {e}") from None
            points.append(plan)
        return cls(points, chunk, d)

    @classmethod
    def from_file(
        cls, path: str | os.PathLike, *, max_points: int | None | str = "default", announce=None
    ) -> Sweep:
        """``from_dict`` of a TOML file: a regular file or a pipe (``<(...)``) of at most
        ``MAX_SWEEP_FILE_BYTES``; a folder, a device or a socket is refused unread."""
        path = check_path(path, "the sweep file")
        try:
            mode = os.stat(path).st_mode
            if not (stat.S_ISREG(mode) or stat.S_ISFIFO(mode)):
                raise not_regular(path, "sweep file", mode)
            with open(path, "rb") as f:
                raw = f.read(MAX_SWEEP_FILE_BYTES + 1)
            if len(raw) > MAX_SWEEP_FILE_BYTES:
                raise ValueError(
                    f"{path}: larger than {MAX_SWEEP_FILE_BYTES >> 20} MiB; not a sweep file"
                )
            d = tomllib.loads(raw.decode())
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: not valid TOML: {e}") from None
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not valid TOML (not UTF-8 text)") from None
        try:
            return cls.from_dict(d, max_points=max_points, announce=announce)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None

    def seconds(self, cores: int = 1) -> float:
        """Estimated seconds of every point on ``cores`` cores (``core.ensemble.estimate``)."""
        return sum(plan_seconds(p, 1) for p in self.points) / max(1, cores)

    def site_steps(self) -> int:
        """Lattice sites x steps x samples, over every point."""
        return sum(p.steps * p.samples * p.config.n_elements for p in self.points)

    def tasks(self, n_workers: int = 1) -> list[tuple[EnsemblePlan, int, int]]:
        out = []
        for p in self.points:
            s = p.samples
            c = self.chunk or max(1, -(-s // max(1, 2 * n_workers)))
            out += [(p, lo, min(s, lo + c)) for lo in range(0, s, c)]
        return out


def _fmt(v) -> str:
    if isinstance(v, list | tuple):
        return "-".join(map(str, v))
    return str(v)


def _chunk_path(out: Path, point: EnsemblePlan, lo: int, hi: int) -> Path:
    return out / "chunks" / point.name / f"{lo:06d}-{hi:06d}.npz"


def _read_chunk(path: Path, point: EnsemblePlan, lo: int, hi: int) -> dict[str, np.ndarray] | None:
    """A finished chunk, or None when absent; a corrupt, foreign or edited one (its plan, its
    sample range, every array's name, shape, dtype and range are checked) is reported, moved
    aside (``*.corrupt``) and recomputed: never used."""
    if not path.exists():
        return None
    try:
        arrays, meta = read_npz(path, CHUNK_FORMAT, "chunk")
        chk = Check(f"{path}: chunk")
        if meta.get("plan") != point.to_dict():
            chk.fail("plan", "belongs to another sweep configuration")
        if meta.get("lo") != lo or meta.get("hi") != hi:
            chk.fail("lo", f"holds samples {meta.get('lo')}:{meta.get('hi')}, expected {lo}:{hi}")
        check_data(point, arrays, lo, hi, hi, chk, "")
    except ValueError as e:
        bad = path.with_suffix(".corrupt")
        os.replace(path, bad)
        warnings.warn(
            f"sweep chunk {path} unusable ({e}); moved to {bad.name}, recomputing",
            ChunkWarning,
            stacklevel=2,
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
    default 1); without one the chunks run here on ``threads`` cores (default all). ``out`` is
    locked for the whole sweep (``output_lock``: one process per output folder), and the
    memory the sweep holds here is checked before anything is allocated.
    """
    out = check_path(out, "out")
    command = command if command is not None else " ".join(sys.argv)
    if client is None:
        threads = check_threads(threads)
    elif threads is not None:
        threads = check_count(threads, "threads", 1)
    with output_lock(out, command):
        return _run_sweep(sweep, out, client, threads, progress, command)


def _check_sweep_memory(sweep: Sweep, tasks, in_process: bool) -> None:
    parts: dict[str, int] = {}
    for p in sweep.points:  # every point's observables are assembled here
        for k, v in memory_parts(p, None).items():
            parts[k] = parts.get(k, 0) + v
    if in_process and tasks:  # and the largest chunk is stepped here
        point, lo, hi = max(tasks, key=lambda t: t[0].config.n_elements * (t[2] - t[1]))
        for k, v in memory_parts(point, hi - lo).items():
            if not k.startswith("observable"):
                parts[k] = parts.get(k, 0) + v
    plan = max(sweep.points, key=lambda q: sum(memory_parts(q, None).values()))
    check_run_memory(parts, plan, max((hi - lo for _, lo, hi in tasks), default=None), "the sweep")


def _run_sweep(sweep, out, client, threads, progress, command):
    n_workers = 1 if client is None else max(1, len(client.scheduler_info().get("workers", {})))
    tasks = sweep.tasks(n_workers)
    _check_sweep_memory(sweep, tasks, client is None)
    data = {p.name: p.empty_data() for p in sweep.points}
    left: dict[str, int] = {p.name: 0 for p in sweep.points}
    todo = []
    reused = 0
    for point, lo, hi in tasks:
        part = _read_chunk(_chunk_path(out, point, lo, hi), point, lo, hi)
        if part is None:
            todo.append((point, lo, hi))
            left[point.name] += 1
        else:
            merge(data[point.name], part, lo)
            reused += 1
    total = sum(p.steps * p.samples for p in sweep.points)
    done_steps = total - sum(p.steps * (hi - lo) for p, lo, hi in todo)

    def finish_chunk(point: EnsemblePlan, lo: int, hi: int, part) -> None:
        meta = {
            "format": CHUNK_FORMAT,
            "plan": point.to_dict(),
            "lo": lo,
            "hi": hi,
            "version": __version__,
        }
        atomic_savez(_chunk_path(out, point, lo, hi), part, meta)
        merge(data[point.name], part, lo)
        left[point.name] -= 1

    with progress_bar(total, progress, "sweep") as bar:
        if bar is not None:
            bar.update(done_steps)
        if client is None:
            for point, lo, hi in todo:
                _, _, part = run_batch_task(point, lo, hi, threads)
                finish_chunk(point, lo, hi, part)
                if bar is not None:
                    bar.update(point.steps * (hi - lo))
        else:
            from dask.distributed import as_completed

            futures = {}
            for point, lo, hi in todo:
                f = client.submit(
                    run_batch_task, point, lo, hi, threads or 1, pure=False, retries=3
                )
                futures[f] = point
            for f in as_completed(list(futures)):
                lo, hi, part = f.result()
                point = futures.pop(f)
                finish_chunk(point, lo, hi, part)
                f.release()
                if bar is not None:
                    bar.update(point.steps * (hi - lo))
    for point in sweep.points:
        assert left[point.name] == 0
        result = make_result(point, data[point.name], command, threads or 1)
        result.meta["sweep_point"] = point.name
        result.save(out / f"{point.name}.npz")
    return {"computed": len(todo), "reused": reused, "points": len(sweep.points)}
