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
            path = (
                path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
            )
        path.parent.mkdir(parents=True, exist_ok=True)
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
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(f, **arrays)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
        return path


@contextlib.contextmanager
def _quiet_nan_warnings():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def load_result(path: str | os.PathLike) -> EnsembleResult:
    """Read an ``EnsembleResult`` written by ``EnsembleResult.save``."""
    path = Path(path)
    if path.is_dir():
        path = path / "result.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            times = z["times"]
            data = {k[len("obs__") :]: z[k] for k in z.files if k.startswith("obs__")}
    except FileNotFoundError:
        raise
    except Exception as e:  # zipfile.BadZipFile, KeyError, JSON errors, truncated members...
        raise ValueError(
            f"{path} is not a readable shearband result (corrupt or truncated): {e}"
        ) from e
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: unknown result format {meta.get('format')!r}, expected {FORMAT}")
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
    """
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
    snaps = "snapshots" in obs
    snap_arr = (
        _check_times([steps] if snapshot_times is None else snapshot_times, steps, "snapshot_times")
        if snaps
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
    if threads is not None:
        threads = _check_count(threads, "threads", 1)
        if threads > numba.config.NUMBA_NUM_THREADS:
            raise ValueError(
                f"threads must be <= {numba.config.NUMBA_NUM_THREADS} (the cores numba may use), "
                f"got {threads}"
            )
    n_threads = threads or numba.get_num_threads()
    per_sample = lx * ly * (np.dtype(config.dtype).itemsize + 1) + 64 * lx
    if batch_size is None:
        batch_size = max(n_threads, min(samples, (256 << 20) // per_sample))
    batch_size = min(_check_count(batch_size, "batch_size", 1), samples)

    seeds = sample_seeds(seed, samples)
    nt = times_arr.size
    data: dict[str, np.ndarray] = {o: np.full((samples, nt), np.nan) for o in obs if o in SCALARS}
    if "activity" in obs:
        data["activity"] = np.zeros((samples, nt, ly), np.int64)
    if "hamming_hist" in obs:
        data["hamming_hist"] = np.zeros((samples, win.size - 1, lx + 1), np.int64)
    if snaps:
        data["snapshots"] = np.zeros((snapshot_samples, snap_arr.size, ly, lx), np.float64)
        data["snapshot_bands"] = np.zeros((snapshot_samples, snap_arr.size, lx), np.int64)
    block = max(1, min(steps, (16 << 20) // (8 * lx * batch_size))) if steps else 1

    with _numba_threads(threads), _progress(steps * samples, progress, "ensemble") as bar:
        for lo in range(0, samples, batch_size):
            hi = min(samples, lo + batch_size)
            n = hi - lo
            state = BatchState(config, n)
            rngs = [as_generator(s) for s in seeds[lo:hi]]
            for j, rng in enumerate(rngs):
                state.reset(j, rng)
            rec = Recording(
                n,
                config,
                times_arr,
                width="width" in obs,
                activity="activity" in obs,
                x0=x0,
                snapshot_times=snap_arr,
                snapshot_samples=max(0, snapshot_samples - lo),
                hamming_windows=win,
            )
            ab = state.ranges(config.refresh)
            u = np.empty((n, block, lx))
            done = 0
            while True:  # at least once, so that steps=0 still records t=0
                k = min(block, steps - done)
                for j, rng in enumerate(rngs):
                    rng.random(out=u[j, :k])  # the same stream as k draws of rng.random(lx)
                state.advance(k, u, ab, rec, parallel=True)
                done += k
                if bar is not None:
                    bar.update(k * n)
                if done >= steps:
                    break
            for o in obs:
                if o in SCALARS:
                    data[o][lo:hi] = rec.rec_scalars[:, :, _REC_COLUMN[o]]
            if "activity" in obs:
                data["activity"][lo:hi] = rec.rec_act
            if "hamming_hist" in obs:
                data["hamming_hist"][lo:hi] = rec.hist
            if snaps and lo < snapshot_samples:
                m = min(hi, snapshot_samples) - lo
                data["snapshots"][lo : lo + m] = rec.snap_fields[:m].transpose(0, 1, 3, 2)
                data["snapshot_bands"][lo : lo + m] = rec.snap_bands[:m]
    meta = {
        "version": __version__,
        "command": command if command is not None else " ".join(sys.argv),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "observables": list(obs),
        "x0": int(x0),
        "snapshot_times": snap_arr.tolist(),
        "hamming_windows": win.tolist(),
        "threads": n_threads,
    }
    return EnsembleResult(config, steps, samples, seed, times_arr, data, meta)
