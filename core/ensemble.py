"""Ensembles of independent samples, recorded at chosen times, saved with their provenance."""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np

from . import _kernels as K
from ._batch import BatchState, Recording, as_generator, sample_seeds
from ._version import __version__
from .config import ModelConfig

#: Observables ``run_ensemble`` can record. Scalars are per recording time; ``activity`` is the
#: count n_a(y) on column ``x0`` (``sigma_cum`` is its cumulative sum); ``snapshots`` are whole
#: fields; ``hamming_hist`` counts Hamming distances d over windows of time.
SCALARS = ("avrho", "band_density", "hamming", "width")
OBSERVABLES = (*SCALARS, "activity", "sigma_cum", "snapshots", "hamming_hist")
DEFAULT_OBSERVABLES = ("avrho", "band_density", "hamming")
_REC_COLUMN = {
    "avrho": K.REC_AVRHO,
    "band_density": K.REC_BAND_DENSITY,
    "hamming": K.REC_HAMMING,
    "width": K.REC_WIDTH,
}
FORMAT = "shearband-ensemble-1"


def log_times(steps: int, per_decade: int = 10) -> np.ndarray:
    """``0`` and about ``per_decade`` log-spaced integer times per decade in ``[1, steps]``."""
    if steps <= 0:
        return np.zeros(1, np.int64)
    n = max(2, int(math.ceil(per_decade * math.log10(steps))) + 1)
    t = np.unique(np.rint(np.logspace(0.0, math.log10(steps), n)).astype(np.int64))
    return np.concatenate([[0], t])


def _check_times(times, steps: int, name: str) -> np.ndarray:
    arr = np.asarray(times)
    if arr.ndim != 1 or (arr.size and not np.all(np.isfinite(arr.astype(float)))):
        raise ValueError(f"{name} must be a 1-D sequence of whole numbers in [0, {steps}]")
    if arr.size and not np.all(arr == np.rint(arr.astype(float))):
        raise ValueError(f"{name} must hold whole numbers, got {arr.tolist()[:8]}...")
    arr = arr.astype(np.int64)
    if arr.size and (arr.min() < 0 or arr.max() > steps):
        raise ValueError(
            f"{name} must lie in [0, steps={steps}], got min {arr.min()} and max {arr.max()}"
        )
    if arr.size > 1 and np.any(np.diff(arr) <= 0):
        raise ValueError(f"{name} must be strictly increasing")
    return arr


def _check_count(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be a whole number >= {minimum}, got {value!r}")
    return int(value)


@dataclass
class EnsembleResult:
    """Observables of an ensemble. ``data[name]`` has the sample axis first.

    Shapes: scalars ``(samples, len(times))``; ``activity`` ``(samples, len(times), Ly)``;
    ``snapshots`` ``(snapshot_samples, len(snapshot_times), Ly, Lx)`` with ``snapshot_bands``;
    ``hamming_hist`` ``(samples, windows, Lx + 1)``, counts of d over ``[edges[k], edges[k+1])``.
    """

    config: ModelConfig
    steps: int
    samples: int
    seed: int | None
    times: np.ndarray
    data: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    def raw(self, name: str) -> np.ndarray:
        if name == "sigma_cum":
            return np.cumsum(self.raw("activity"), axis=-1)
        if name not in self.data:
            raise KeyError(f"observable {name!r} was not recorded; recorded: {sorted(self.data)}")
        return self.data[name]

    def mean(self, name: str) -> np.ndarray:
        """Ensemble mean over samples (NaN entries, e.g. ``hamming`` at t = 0, are skipped)."""
        x = self.raw(name).astype(np.float64)
        with np.errstate(all="ignore"), _quiet_nan_warnings():
            return np.nanmean(x, axis=0)

    def sem(self, name: str) -> np.ndarray:
        """Standard error of the ensemble mean (NaN with fewer than two samples)."""
        x = self.raw(name).astype(np.float64)
        n = np.sum(np.isfinite(x), axis=0)
        with np.errstate(all="ignore"), _quiet_nan_warnings():
            sd = np.nanstd(x, axis=0, ddof=1)
            return np.where(n > 1, sd / np.sqrt(np.maximum(n, 1)), np.nan)

    def hamming_distribution(self) -> np.ndarray:
        """``P(d)`` per window: ``hamming_hist`` summed over samples and normalised."""
        h = self.raw("hamming_hist").sum(axis=0).astype(np.float64)
        tot = h.sum(axis=-1, keepdims=True)
        with np.errstate(all="ignore"):
            return np.where(tot > 0, h / np.maximum(tot, 1), np.nan)

    def save(self, path: str | os.PathLike) -> Path:
        """Write an ``.npz`` atomically (temp file + rename); returns the path."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        meta = {
            "format": FORMAT,
            "config": self.config.to_dict(),
            "steps": self.steps,
            "samples": self.samples,
            "seed": self.seed,
            **self.meta,
        }
        arrays = {f"obs__{k}": v for k, v in self.data.items()}
        arrays["times"] = self.times
        return atomic_savez(path, arrays, meta)


@contextlib.contextmanager
def _quiet_nan_warnings():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def load_result(path: str | os.PathLike) -> EnsembleResult:
    """Read an ``EnsembleResult`` written by ``EnsembleResult.save`` (a file or its folder)."""
    path = Path(path)
    if path.is_dir():
        path = path / "result.npz"
    arrays, meta = read_npz(path, FORMAT, "result")
    times = arrays.pop("times")
    data = {k[len("obs__") :]: v for k, v in arrays.items() if k.startswith("obs__")}
    config = ModelConfig.from_dict(meta.pop("config"))
    steps, samples, seed = meta.pop("steps"), meta.pop("samples"), meta.pop("seed")
    meta.pop("format")
    return EnsembleResult(config, steps, samples, seed, times, data, meta)


@contextlib.contextmanager
def _numba_threads(threads: int | None):
    if threads is None:
        yield
        return
    old = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        yield
    finally:
        numba.set_num_threads(old)


def _progress(total: int, enabled: bool, desc: str):
    if not enabled:
        return contextlib.nullcontext(None)
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="step", unit_scale=True, file=sys.stderr)


@dataclass(frozen=True)
class EnsemblePlan:
    """A validated ensemble specification: everything a batch of samples needs (picklable,
    JSON-serialisable through ``to_dict``), so batches can run anywhere and be resumed."""

    config: ModelConfig
    steps: int
    samples: int
    seed: int | None
    observables: tuple[str, ...]
    times: tuple[int, ...]
    snapshot_times: tuple[int, ...]
    snapshot_samples: int
    x0: int
    hamming_windows: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["config"] = self.config.to_dict()
        d["observables"] = list(self.observables)
        for k in ("times", "snapshot_times", "hamming_windows"):
            d[k] = list(d[k])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EnsemblePlan:
        d = dict(d)
        d["config"] = ModelConfig.from_dict(d["config"])
        for k in ("observables", "times", "snapshot_times", "hamming_windows"):
            d[k] = tuple(d[k])
        return cls(**d)

    def empty_data(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Zeroed output arrays for samples ``lo:hi`` (all samples by default)."""
        hi = self.samples if hi is None else hi
        n, nt = hi - lo, len(self.times)
        lx, ly = self.config.lx, self.config.ly
        obs = self.observables
        data: dict[str, np.ndarray] = {o: np.full((n, nt), np.nan) for o in obs if o in SCALARS}
        if "activity" in obs:
            data["activity"] = np.zeros((n, nt, ly), np.int64)
        if "hamming_hist" in obs:
            data["hamming_hist"] = np.zeros((n, len(self.hamming_windows) - 1, lx + 1), np.int64)
        if "snapshots" in obs:
            m = max(0, min(hi, self.snapshot_samples) - lo)
            data["snapshots"] = np.zeros((m, len(self.snapshot_times), ly, lx), np.float64)
            data["snapshot_bands"] = np.zeros((m, len(self.snapshot_times), lx), np.int64)
        return data


def plan_ensemble(
    config: ModelConfig,
    steps: int,
    samples: int,
    seed: int | None = 0,
    observables: Iterable[str] = DEFAULT_OBSERVABLES,
    times: Sequence[int] | np.ndarray | None = None,
    *,
    snapshot_times: Sequence[int] | None = None,
    snapshot_samples: int = 1,
    x0: int | None = None,
    hamming_windows: Sequence[int] | None = None,
) -> EnsemblePlan:
    """Validate the arguments of ``run_ensemble`` (see there) into an ``EnsemblePlan``."""
    if not isinstance(config, ModelConfig):
        raise ValueError(f"config must be a core.ModelConfig, got {type(config).__name__}")
    steps = _check_count(steps, "steps", 0)
    samples = _check_count(samples, "samples", 1)
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
    ):
        raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
    if isinstance(observables, str):
        observables = (observables,)
    obs = tuple(dict.fromkeys(observables))
    bad = [o for o in obs if o not in OBSERVABLES]
    if bad:
        raise ValueError(f"unknown observable(s) {bad}; allowed: {', '.join(OBSERVABLES)}")
    if "sigma_cum" in obs and "activity" not in obs:
        obs = (*obs, "activity")
    obs = tuple(o for o in obs if o != "sigma_cum")
    lx, ly = config.lx, config.ly
    if config.lattice == "hierarchical":
        bad = [o for o in obs if o in ("width", "activity", "snapshots")]
        if bad:
            raise ValueError(
                f"observable(s) {bad} are not defined on the hierarchical lattice; "
                f"allowed there: avrho, band_density, hamming, hamming_hist"
            )
    if "avrho" in obs and ly == 1:
        raise ValueError(
            "avrho is undefined for ly=1: every element is on the band (no element off it)"
        )
    times_arr = log_times(steps) if times is None else _check_times(times, steps, "times")
    snap_arr = (
        _check_times([steps] if snapshot_times is None else snapshot_times, steps, "snapshot_times")
        if "snapshots" in obs
        else np.zeros(0, np.int64)
    )
    snapshot_samples = min(_check_count(snapshot_samples, "snapshot_samples", 0), samples)
    if x0 is None:
        x0 = lx // 2
    if isinstance(x0, bool) or not isinstance(x0, int | np.integer) or not 0 <= x0 < lx:
        raise ValueError(f"x0 must be a column index in [0, lx={lx}), got {x0!r}")
    if "hamming_hist" in obs:
        if hamming_windows is None:
            win = np.unique(np.concatenate([[1], log_times(steps + 1, 4)[1:]]))
        else:
            win = _check_times(hamming_windows, steps + 1, "hamming_windows")
        if win.size < 2:
            raise ValueError("hamming_windows needs at least two edges")
    else:
        win = np.zeros(0, np.int64)
    return EnsemblePlan(
        config=config,
        steps=steps,
        samples=samples,
        seed=None if seed is None else int(seed),
        observables=obs,
        times=tuple(int(t) for t in times_arr),
        snapshot_times=tuple(int(t) for t in snap_arr),
        snapshot_samples=snapshot_samples,
        x0=int(x0),
        hamming_windows=tuple(int(t) for t in win),
    )


def _block_steps(plan: EnsemblePlan, n: int) -> int:
    """Steps per kernel call: the uniforms of a block stay below 16 MiB."""
    return max(1, min(plan.steps, (16 << 20) // (8 * plan.config.lx * n))) if plan.steps else 1


class BatchRun:
    """Samples ``lo:hi`` of a plan, advanced block by block; resumable from ``state()``."""

    _STATE = ("fields", "bands", "prevs", "costs", "totals", "ts", "hams")
    _REC = (
        "rec_ptr",
        "rec_scalars",
        "act",
        "rec_act",
        "snap_ptr",
        "snap_fields",
        "snap_bands",
        "win_ptr",
        "hist",
    )

    def __init__(self, plan: EnsemblePlan, lo: int, hi: int) -> None:
        self.plan, self.lo, self.hi = plan, lo, hi
        n = hi - lo
        c = plan.config
        self.state = BatchState(c, n)
        self.rngs = [as_generator(s) for s in sample_seeds(plan.seed, plan.samples)[lo:hi]]
        for j, rng in enumerate(self.rngs):
            self.state.reset(j, rng)
        self.rec = self._recording(plan, lo, hi)
        self.ab = self.state.ranges(c.refresh)
        self.done = 0
        self.started = False
        self.block = _block_steps(plan, n)

    @staticmethod
    def _recording(plan: EnsemblePlan, lo: int, hi: int) -> Recording:
        obs = plan.observables
        return Recording(
            hi - lo,
            plan.config,
            np.asarray(plan.times, np.int64),
            width="width" in obs,
            activity="activity" in obs,
            x0=plan.x0,
            snapshot_times=np.asarray(plan.snapshot_times, np.int64),
            snapshot_samples=max(0, plan.snapshot_samples - lo),
            hamming_windows=np.asarray(plan.hamming_windows, np.int64),
        )

    @property
    def finished(self) -> bool:
        # at least one kernel call, so that steps = 0 still records t = 0
        return self.started and self.done >= self.plan.steps

    def advance(self, max_steps: int | None = None) -> int:
        """Run one block (at most ``max_steps`` steps); returns the steps taken."""
        k = min(self.block, self.plan.steps - self.done)
        if max_steps is not None:
            k = min(k, max_steps)
        n, lx = self.hi - self.lo, self.plan.config.lx
        u = np.empty((n, max(k, 1), lx))
        for j, rng in enumerate(self.rngs):
            rng.random(out=u[j, :k])  # the same stream as k draws of rng.random(lx)
        self.state.advance(k, u, self.ab, self.rec, parallel=True)
        self.done += k
        self.started = True
        return k

    def run(self, on_block=None) -> dict[str, np.ndarray]:
        """Run to the end; ``on_block(batch_run, steps)`` is called after every block."""
        while not self.finished:
            k = self.advance()
            if on_block is not None:
                on_block(self, k)
        return self.data()

    def data(self) -> dict[str, np.ndarray]:
        """This batch's observables (the plan's ``empty_data(lo, hi)`` layout)."""
        plan, rec = self.plan, self.rec
        out = plan.empty_data(self.lo, self.hi)
        for o in plan.observables:
            if o in SCALARS:
                out[o][:] = rec.rec_scalars[:, :, _REC_COLUMN[o]]
        if "activity" in out:
            out["activity"][:] = rec.rec_act
        if "hamming_hist" in out:
            out["hamming_hist"][:] = rec.hist
        if "snapshots" in out:
            m = out["snapshots"].shape[0]
            out["snapshots"][:] = rec.snap_fields[:m].transpose(0, 1, 3, 2)
            out["snapshot_bands"][:] = rec.snap_bands[:m]
        return out

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Everything needed to resume: arrays, and JSON-able meta (RNG states included)."""
        arrays = {f"state__{k}": getattr(self.state, k) for k in self._STATE}
        arrays |= {f"rec__{k}": getattr(self.rec, k) for k in self._REC}
        meta = {
            "lo": self.lo,
            "hi": self.hi,
            "done": self.done,
            "started": self.started,
            "rng_states": [r.bit_generator.state for r in self.rngs],
        }
        return arrays, meta

    @classmethod
    def from_arrays(cls, plan: EnsemblePlan, arrays, meta) -> BatchRun:
        run = cls.__new__(cls)
        run.plan, run.lo, run.hi = plan, meta["lo"], meta["hi"]
        n = run.hi - run.lo
        c = plan.config
        run.state = BatchState(c, n)
        for k in cls._STATE:
            getattr(run.state, k)[...] = arrays[f"state__{k}"]
        run.rec = cls._recording(plan, run.lo, run.hi)
        for k in cls._REC:
            setattr(run.rec, k, np.ascontiguousarray(arrays[f"rec__{k}"]))
        run.rngs = []
        for st in meta["rng_states"]:
            rng = np.random.default_rng()
            rng.bit_generator.state = st
            run.rngs.append(rng)
        run.ab = run.state.ranges(c.refresh)
        run.done = meta["done"]
        run.started = meta["started"]
        run.block = _block_steps(plan, n)
        return run


def _run_batch_task(plan: EnsemblePlan, lo: int, hi: int, threads: int | None):
    """One batch, as a picklable task for a distributed worker."""
    with _numba_threads(threads):
        return lo, hi, BatchRun(plan, lo, hi).run()


def _default_batch_size(plan: EnsemblePlan, n_threads: int) -> int:
    c = plan.config
    per_sample = c.lx * c.ly * (np.dtype(c.dtype).itemsize + 1) + 64 * c.lx
    return min(plan.samples, max(n_threads, (256 << 20) // per_sample))


def _check_threads(threads):
    if threads is None:
        return None
    threads = _check_count(threads, "threads", 1)
    if threads > numba.config.NUMBA_NUM_THREADS:
        raise ValueError(
            f"threads must be <= {numba.config.NUMBA_NUM_THREADS} (the cores numba may use), "
            f"got {threads}"
        )
    return threads


def run_ensemble(
    config: ModelConfig,
    steps: int,
    samples: int,
    seed: int | None = 0,
    observables: Iterable[str] = DEFAULT_OBSERVABLES,
    times: Sequence[int] | np.ndarray | None = None,
    *,
    snapshot_times: Sequence[int] | None = None,
    snapshot_samples: int = 1,
    x0: int | None = None,
    hamming_windows: Sequence[int] | None = None,
    threads: int | None = None,
    batch_size: int | None = None,
    progress: bool = False,
    command: str | None = None,
    client=None,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: float | None = None,
) -> EnsembleResult:
    """Run ``samples`` independent samples for ``steps`` steps and record observables.

    Sample ``i`` uses ``SeedSequence(seed).spawn(samples)[i]`` and equals
    ``ShearModel(config, seed=that)`` stepped alone. Samples run in batches stepped by one
    parallel kernel over all cores (``threads`` caps them).

    Args:
        observables: any of ``OBSERVABLES``; only these are computed and kept.
        times: recording times in ``[0, steps]`` (strictly increasing); ``None``: ``0`` and 10
            log-spaced times per decade up to ``steps``.
        snapshot_times: times of the ``snapshots`` observable (default ``[steps]``), kept for
            the first ``snapshot_samples`` samples.
        x0: column of ``activity``/``sigma_cum`` (default ``Lx // 2``).
        hamming_windows: edges of the time windows of ``hamming_hist`` (default: 4 per decade
            from 1 to ``steps + 1``).
        client: a ``dask.distributed.Client``: batches become tasks on its workers (each task
            on ``threads`` cores, default 1); the result is identical to the in-process run.
        checkpoint: a file to which the whole state is written atomically every
            ``checkpoint_every`` seconds; ``resume_ensemble(checkpoint)`` continues the run.
    """
    plan = plan_ensemble(
        config,
        steps,
        samples,
        seed,
        observables,
        times,
        snapshot_times=snapshot_times,
        snapshot_samples=snapshot_samples,
        x0=x0,
        hamming_windows=hamming_windows,
    )
    threads = _check_threads(threads)
    if batch_size is not None:
        batch_size = min(_check_count(batch_size, "batch_size", 1), plan.samples)
    if checkpoint_every is not None and not (
        isinstance(checkpoint_every, int | float) and checkpoint_every > 0
    ):
        raise ValueError(
            f"checkpoint_every must be a number of seconds > 0, got {checkpoint_every!r}"
        )
    if (checkpoint is None) != (checkpoint_every is None):
        raise ValueError("checkpoint and checkpoint_every go together: give both or neither")
    if client is not None and checkpoint is not None:
        raise ValueError(
            "checkpoint applies to in-process runs; a distributed run is made "
            "durable by `shearband sweep`, which keeps every finished batch"
        )
    command = command if command is not None else " ".join(sys.argv)
    if client is not None:
        data = _run_distributed(plan, client, threads or 1, batch_size, progress)
        n_threads = threads or 1
    else:
        n_threads = threads or numba.get_num_threads()
        bs = batch_size or _default_batch_size(plan, n_threads)
        runner = _Runner(plan, bs, command, checkpoint, checkpoint_every)
        data = runner.run(threads, progress)
    return _result(plan, data, command, n_threads)


def _result(plan: EnsemblePlan, data, command: str, n_threads: int) -> EnsembleResult:
    meta = {
        "version": __version__,
        "command": command,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "observables": list(plan.observables),
        "x0": plan.x0,
        "snapshot_times": list(plan.snapshot_times),
        "hamming_windows": list(plan.hamming_windows),
        "threads": n_threads,
    }
    return EnsembleResult(
        plan.config,
        plan.steps,
        plan.samples,
        plan.seed,
        np.asarray(plan.times, np.int64),
        data,
        meta,
    )


def _merge(data: dict[str, np.ndarray], part: dict[str, np.ndarray], lo: int) -> None:
    for k, v in part.items():
        data[k][lo : lo + v.shape[0]] = v


def _run_distributed(plan, client, threads, batch_size, progress):
    from dask.distributed import as_completed

    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    bs = batch_size or max(
        1, min(_default_batch_size(plan, 1), -(-plan.samples // (2 * n_workers)))
    )
    futures = [
        client.submit(_run_batch_task, plan, lo, min(plan.samples, lo + bs), threads, pure=False)
        for lo in range(0, plan.samples, bs)
    ]
    data = plan.empty_data()
    with _progress(plan.steps * plan.samples, progress, "ensemble") as bar:
        for fut in as_completed(futures):
            lo, hi, part = fut.result()
            _merge(data, part, lo)
            if bar is not None:
                bar.update(plan.steps * (hi - lo))
    return data


CHECKPOINT_FORMAT = "shearband-checkpoint-1"


class _Runner:
    """In-process batches in sample order, with optional periodic atomic checkpoints."""

    def __init__(self, plan, batch_size, command, checkpoint=None, every=None):
        self.plan, self.batch_size, self.command = plan, batch_size, command
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.every = every
        self.data = plan.empty_data()
        self.next_lo = 0  # first sample of the batch not yet started
        self.current: BatchRun | None = None
        self.extra_meta: dict[str, Any] = {}

    def run(self, threads, progress) -> dict[str, np.ndarray]:
        import time

        plan = self.plan
        last = time.monotonic()
        cur = self.current  # batches run in sample order: all before cur.lo are done
        done_steps = (
            self.next_lo * plan.steps
            if cur is None
            else (cur.lo * plan.steps + cur.done * (cur.hi - cur.lo))
        )
        with (
            _numba_threads(threads),
            _progress(plan.steps * plan.samples, progress, "ensemble") as bar,
        ):
            if bar is not None:
                bar.update(done_steps)
            while True:
                if self.current is None:
                    if self.next_lo >= plan.samples:
                        break
                    hi = min(plan.samples, self.next_lo + self.batch_size)
                    self.current = BatchRun(plan, self.next_lo, hi)
                    self.next_lo = hi
                run = self.current
                while not run.finished:
                    k = run.advance()
                    if bar is not None:
                        bar.update(k * (run.hi - run.lo))
                    if self.checkpoint is not None and time.monotonic() - last >= self.every:
                        self.save_checkpoint()
                        last = time.monotonic()
                _merge(self.data, run.data(), run.lo)
                self.current = None
        return self.data

    def save_checkpoint(self) -> Path:
        arrays = {f"data__{k}": v for k, v in self.data.items()}
        meta = {
            "format": CHECKPOINT_FORMAT,
            "version": __version__,
            "plan": self.plan.to_dict(),
            "batch_size": self.batch_size,
            "next_lo": self.next_lo,
            "command": self.command,
            "current": None,
            **self.extra_meta,
        }
        if self.current is not None:
            a, m = self.current.to_arrays()
            arrays |= a
            meta["current"] = m
        return atomic_savez(self.checkpoint, arrays, meta, compress=False)

    @classmethod
    def load(cls, path) -> _Runner:
        arrays, meta = read_npz(path, CHECKPOINT_FORMAT, "checkpoint")
        plan = EnsemblePlan.from_dict(meta["plan"])
        r = cls(plan, meta["batch_size"], meta["command"], path, None)
        for k in r.data:
            r.data[k][...] = arrays[f"data__{k}"]
        r.next_lo = meta["next_lo"]
        if meta["current"] is not None:
            r.current = BatchRun.from_arrays(plan, arrays, meta["current"])
        known = {"format", "version", "plan", "batch_size", "next_lo", "command", "current"}
        r.extra_meta = {k: v for k, v in meta.items() if k not in known}
        return r


def resume_ensemble(
    checkpoint: str | os.PathLike,
    *,
    checkpoint_every: float | None = None,
    threads: int | None = None,
    progress: bool = False,
) -> EnsembleResult:
    """Continue a run from its checkpoint; the result equals the uninterrupted run's."""
    runner = _Runner.load(checkpoint)
    runner.every = checkpoint_every
    if checkpoint_every is None:
        runner.checkpoint = None
    threads = _check_threads(threads)
    data = runner.run(threads, progress)
    return _result(runner.plan, data, runner.command, threads or numba.get_num_threads())


def atomic_savez(path, arrays: dict[str, np.ndarray], meta: dict[str, Any], compress=True):
    """Write ``arrays`` and JSON ``meta`` to ``path`` atomically (temp file, fsync, rename).

    A reader sees the old file or the new one, never a partial one, whenever the writer dies.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = dict(arrays)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.fchmod(fd, 0o666 & ~umask)  # mkstemp's 0600 would hide results from other users
        with os.fdopen(fd, "wb") as f:
            (np.savez_compressed if compress else np.savez)(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def read_npz(path, fmt: str, what: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a file written by ``atomic_savez``; a truncated or corrupt file is a ValueError
    (zip CRCs are checked on every member), never silently used."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}  # reads every member: CRC-checked
        meta = json.loads(bytes(arrays.pop("meta")).decode())
    except FileNotFoundError:
        raise
    except Exception as e:  # zipfile.BadZipFile, bad CRC, KeyError, JSON errors, EOF...
        raise ValueError(
            f"{path} is not a readable shearband {what} (corrupt or truncated): {e}"
        ) from e
    if meta.get("format") != fmt:
        raise ValueError(
            f"{path}: not a shearband {what} (format {meta.get('format')!r}, expected {fmt!r})"
        )
    return arrays, meta
