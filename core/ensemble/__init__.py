"""Ensembles of independent samples, recorded at chosen times, saved with their provenance."""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import hashlib
import json
import math
import os
import re
import secrets
import sys
import threading
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np

from .. import kernels as K
from .._version import __version__
from ..batch import BatchState, Recording, as_generator, sample_seeds
from ..config import MAX_STEPS, ModelConfig, available_memory, check_memory, format_bytes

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
#: The lock file of an output folder (see ``output_lock``).
LOCK_NAME = ".lock"
_HELD_LOCKS: dict[str, tuple[int, int]] = {}  # folder -> (thread id, depth) held here
_HELD_GUARD = threading.Lock()


def check_output_dir(directory: str | os.PathLike, what: str = "--out") -> Path:
    """Create ``directory`` (and its parents) or say clearly why it cannot be an output folder.

    A ``ValueError`` names the folder when it is an existing file, lies under a file, or
    cannot be created or written (permissions, read-only file system, ...).
    """
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ValueError(f"{what} {d} is an existing file, not a folder; choose another {what}")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ValueError(f"{what} {d}: a part of the path is a file, not a folder") from None
    except OSError as e:
        raise ValueError(f"{what} {d} cannot be created: {e.strerror or e}") from None
    if not os.access(d, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {d} is not writable by this user; choose another {what}")
    return d


@contextlib.contextmanager
def output_lock(directory: str | os.PathLike, command: str = "shearband"):
    """Hold the exclusive lock of the output folder ``directory`` for the ``with`` block.

    The folder is created if needed (``check_output_dir``); the lock is ``fcntl.flock`` on
    ``DIR/.lock``, which records the holder's pid and ``command``. Another process (or another
    thread of this one) gets a ``ValueError`` naming the folder and the holder's pid at once,
    never a wait. The same thread may nest locks of one folder. The kernel drops the lock when
    the holder dies, however it dies, so a crashed run never leaves the folder locked.

    Once the lock is held no writer of this folder can be alive, so the temporary files that a
    killed writer left (``atomic_savez``'s ``.*.tmp``) are removed, in the folder and in its
    sub-folders that are not output folders of their own (no ``.lock`` file).
    """
    d = check_output_dir(directory)
    key = str(d.resolve())
    me = threading.get_ident()
    with _HELD_GUARD:
        held = _HELD_LOCKS.get(key)
        if held is not None and held[0] == me:
            _HELD_LOCKS[key] = (me, held[1] + 1)
            nested = True
        elif held is not None:
            raise ValueError(
                f"{d} is in use by another thread of this process (pid {os.getpid()}); "
                f"one run per output folder"
            )
        else:
            nested = False
    if nested:
        try:
            yield d
        finally:
            with _HELD_GUARD:
                t, depth = _HELD_LOCKS[key]
                _HELD_LOCKS[key] = (t, depth - 1)
        return
    path = d / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as e:
        raise ValueError(f"{d}: cannot create the lock file {path.name}: {e.strerror}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 4096, 0).decode(errors="replace").split("\n")[0].strip()
            pid, _, cmd = holder.partition(" ")
            raise ValueError(
                f"{d} is in use by another shearband process (pid {pid or 'unknown'}"
                + (f": {cmd}" if cmd else "")
                + "); wait for it to finish or choose another output folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {command}\n".encode(), 0)
        with _HELD_GUARD:
            _HELD_LOCKS[key] = (me, 1)
        try:
            remove_stale_tmp(d)
            yield d
        finally:
            with _HELD_GUARD:
                _HELD_LOCKS.pop(key, None)
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
    finally:
        os.close(fd)  # closing drops the flock


def remove_stale_tmp(directory: str | os.PathLike) -> list[Path]:
    """Delete ``atomic_savez``'s temporary files under ``directory`` (call it only while
    holding the folder's ``output_lock``); sub-folders with a ``.lock`` of their own are
    output folders of their own and are left to their holder. Returns the files removed."""
    removed = []
    for root, dirs, files in os.walk(directory):
        if Path(root) != Path(directory) and LOCK_NAME in files:
            dirs[:] = []
            continue
        for f in files:
            if _TMP_RE.match(f):
                p = Path(root) / f
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
                    removed.append(p)
    return removed


def log_times(steps: int, per_decade: int = 10) -> np.ndarray:
    """``0`` and about ``per_decade`` log-spaced integer times per decade in ``[1, steps]``."""
    if steps <= 0:
        return np.zeros(1, np.int64)
    n = max(2, int(math.ceil(per_decade * math.log10(steps))) + 1)
    t = np.unique(np.rint(np.logspace(0.0, math.log10(steps), n)).astype(np.int64))
    return np.concatenate([[0], t])


#: The largest seed the command line and sweep files take: any int64 (seeds feed SeedSequence).
MAX_SEED = 2**63 - 1
#: The largest ensemble: every sample gets its own ``SeedSequence`` child up front.
MAX_SAMPLES = 2**31


def _check_times(times, steps: int, name: str) -> np.ndarray:
    try:
        arr = np.asarray(times)
        f = arr.astype(float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a 1-D sequence of whole numbers in [0, {steps}], got {times!r}"
        ) from None
    if arr.ndim != 1 or (arr.size and not np.all(np.isfinite(f))):
        raise ValueError(f"{name} must be a 1-D sequence of whole numbers in [0, {steps}]")
    if arr.size and not np.all(f == np.rint(f)):
        raise ValueError(f"{name} must hold whole numbers, got {arr.tolist()[:8]}...")
    if arr.size and (f.min() < 0 or f.max() > steps):
        raise ValueError(
            f"{name} must lie in [0, steps={steps}], got min {arr.min()} and max {arr.max()}"
        )
    arr = arr.astype(np.int64)
    if arr.size > 1 and np.any(np.diff(arr) <= 0):
        raise ValueError(f"{name} must be strictly increasing")
    return arr


def _check_count(value, name: str, minimum: int, maximum: int = MAX_STEPS) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be a whole number >= {minimum}, got {value!r}")
    if value > maximum:
        raise ValueError(
            f"{name} must be <= {maximum} (2**{maximum.bit_length() - 1}), got {value}"
        )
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

    def to_xarray(self):
        """The result as a labelled ``xarray.Dataset`` (for netCDF or zarr; npz stays the
        native, checksummed, resumable format). Needs ``pip install 'shearband[xarray]'``.

        Every recorded observable is a variable holding exactly ``raw(name)`` (same values,
        same dtype), on these dimensions:

        - scalars (``avrho``, ``band_density``, ``hamming``, ``width``): ``("sample", "time")``;
        - ``activity``: ``("sample", "time", "row")`` (attribute ``column`` = ``x0``);
        - ``snapshots``: ``("snapshot_sample", "snapshot_time", "row", "column")`` and
          ``snapshot_bands``: ``("snapshot_sample", "snapshot_time", "column")``;
        - ``hamming_hist``: ``("sample", "window", "distance")``; window ``k`` counts
          ``[window_start[k], window_end[k])`` (the ``hamming_windows`` edges).

        Coordinates: ``time`` (the recording times), ``sample`` (0 .. samples - 1),
        ``snapshot_time``, ``snapshot_sample``, ``row``, ``column``, ``window`` (with
        ``window_start`` and ``window_end``) and ``distance`` (0 .. Lx), as far as used.
        ``sigma_cum`` is not stored: it is ``ds.activity.cumsum("row")``.

        Attributes are netCDF-safe (str, int, float only): ``config`` is the JSON of
        ``ModelConfig.to_dict()`` (``ModelConfig.from_dict(json.loads(ds.attrs["config"]))``
        gives the config back) and each field is also flattened as ``config_<field>``;
        ``steps``, ``samples``, ``seed``, ``version``, ``command`` and the rest of ``meta``
        follow. ``None``, bools, lists and dicts are JSON strings (``seed`` is the string
        ``"null"`` for an unseeded run).
        """
        try:
            import xarray as xr
        except ImportError as e:
            raise ImportError(
                "EnsembleResult.to_xarray needs xarray: pip install 'shearband[xarray]'"
            ) from e

        def attr(v):
            if isinstance(v, str) or (
                isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
            ):
                return v
            return json.dumps(v)

        names = {
            "avrho": "mean density off the band",
            "band_density": "mean density on the band",
            "hamming": "normalised Hamming distance d / Lx between consecutive bands",
            "width": "band width (standard deviation of the band's row)",
            "activity": "passes of the band through each row of column x0",
            "snapshots": "density field",
            "snapshot_bands": "band row in each column",
            "hamming_hist": "counts of Hamming distance d per window of time",
        }
        dims = {
            "activity": ("sample", "time", "row"),
            "snapshots": ("snapshot_sample", "snapshot_time", "row", "column"),
            "snapshot_bands": ("snapshot_sample", "snapshot_time", "column"),
            "hamming_hist": ("sample", "window", "distance"),
        }
        coords: dict[str, Any] = {
            "sample": np.arange(self.samples, dtype=np.int64),
            "time": np.asarray(self.times, np.int64),
        }
        data_vars = {}
        for name, arr in self.data.items():
            d = dims.get(name, ("sample", "time"))
            for dim, n in zip(d, arr.shape, strict=True):
                if dim not in coords:
                    coords[dim] = np.arange(n, dtype=np.int64)
            vattrs = {"long_name": names[name]} if name in names else {}
            if name == "activity" and "x0" in self.meta:
                vattrs["column"] = attr(self.meta["x0"])
            data_vars[name] = xr.Variable(d, arr, vattrs)
        if "snapshot_time" in coords and "snapshot_times" in self.meta:
            coords["snapshot_time"] = np.asarray(self.meta["snapshot_times"], np.int64)
        if "window" in coords and "hamming_windows" in self.meta:
            edges = np.asarray(self.meta["hamming_windows"], np.int64)
            coords["window_start"] = ("window", edges[:-1])
            coords["window_end"] = ("window", edges[1:])
        cfg = self.config.to_dict()
        attrs = {
            "format": FORMAT,
            "config": json.dumps(cfg),
            **{f"config_{k}": attr(v) for k, v in cfg.items()},
            "steps": attr(self.steps),
            "samples": attr(self.samples),
            "seed": attr(self.seed),
            **{k: attr(v) for k, v in self.meta.items() if k not in ("format", "config")},
        }
        return xr.Dataset(data_vars, coords=coords, attrs=attrs)


@contextlib.contextmanager
def _quiet_nan_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def load_result(path: str | os.PathLike) -> EnsembleResult:
    """Read an ``EnsembleResult`` written by ``EnsembleResult.save`` (a file or its folder).

    The file is validated before use: its plan through ``plan_ensemble`` (the same code as a
    fresh run) and every array's name, shape, dtype and range (``_check_data``). A corrupt,
    foreign or edited file is a ``ValueError`` naming the file and the field.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "result.npz"
    arrays, meta = read_npz(path, FORMAT, "result")
    chk = _Check(f"{path}: result")
    for k in ("config", "steps", "samples", "seed"):
        if k not in meta:
            chk.fail(k, "is missing")
    if "times" not in arrays:
        chk.fail("times", "is missing")
    times = arrays.pop("times")
    if times.ndim != 1 or times.dtype != np.int64:
        chk.fail("times", f"must be a 1-D int64 array, got {times.dtype} of shape {times.shape}")
    odd = sorted(k for k in arrays if not k.startswith("obs__"))
    if odd:
        chk.fail(odd[0], "is not an array of a result")
    data = {k[len("obs__") :]: v for k, v in arrays.items()}
    obs = meta.get("observables", [k for k in data if k != "snapshot_bands"])
    try:
        if not isinstance(meta["config"], dict):
            raise ValueError("must be a table of ModelConfig fields")
        config = ModelConfig.from_dict(meta["config"])
    except (ValueError, TypeError) as e:
        chk.fail("config", str(e))
    snaps = data.get("snapshots")
    try:
        if not isinstance(obs, list) or not all(isinstance(o, str) for o in obs):
            raise ValueError(f"observables must be a list of names, got {obs!r}")
        plan = plan_ensemble(
            config,
            meta["steps"],
            meta["samples"],
            meta["seed"],
            obs,
            times,
            snapshot_times=meta.get("snapshot_times") if "snapshots" in obs else None,
            snapshot_samples=snaps.shape[0] if snaps is not None and snaps.ndim else 1,
            x0=meta.get("x0"),
            hamming_windows=meta.get("hamming_windows") if "hamming_hist" in obs else None,
        )
    except (ValueError, TypeError, KeyError, OverflowError) as e:
        chk.fail("meta", str(e))
    _check_data(plan, data, 0, plan.samples, plan.samples, chk, "obs__")
    for k in ("config", "steps", "samples", "seed", "format"):
        meta.pop(k)
    return EnsembleResult(config, plan.steps, plan.samples, plan.seed, times, data, meta)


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
    name: str = ""  # a key for caches, sweeps and file names; no effect on the numbers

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

    def data_layout(self, lo: int = 0, hi: int | None = None) -> dict[str, tuple[tuple, type]]:
        """``{name: (shape, dtype)}`` of the output arrays of samples ``lo:hi``."""
        hi = self.samples if hi is None else hi
        n, nt = hi - lo, len(self.times)
        lx, ly = self.config.lx, self.config.ly
        obs = self.observables
        out: dict[str, tuple[tuple, type]] = {o: ((n, nt), np.float64) for o in obs if o in SCALARS}
        if "activity" in obs:
            out["activity"] = ((n, nt, ly), np.int64)
        if "hamming_hist" in obs:
            out["hamming_hist"] = ((n, len(self.hamming_windows) - 1, lx + 1), np.int64)
        if "snapshots" in obs:
            m = max(0, min(hi, self.snapshot_samples) - lo)
            out["snapshots"] = ((m, len(self.snapshot_times), ly, lx), np.float64)
            out["snapshot_bands"] = ((m, len(self.snapshot_times), lx), np.int64)
        return out

    def empty_data(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Output arrays for samples ``lo:hi`` (all samples by default): scalars NaN (not yet
        recorded), counts and snapshots zero."""
        return {
            k: np.full(shape, np.nan) if k in SCALARS else np.zeros(shape, dtype)
            for k, (shape, dtype) in self.data_layout(lo, hi).items()
        }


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
    name: str = "",
) -> EnsemblePlan:
    """Validate the arguments of ``run_ensemble`` (see there) into an ``EnsemblePlan``.

    ``name`` labels the plan (the key of a sweep point or of a cached reproduction run).
    """
    if not isinstance(name, str):
        raise ValueError(f"name must be a str, got {type(name).__name__}")
    if not isinstance(config, ModelConfig):
        raise ValueError(f"config must be a core.ModelConfig, got {type(config).__name__}")
    steps = _check_count(steps, "steps", 0)
    samples = _check_count(samples, "samples", 1, MAX_SAMPLES)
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
    snapshot_samples = min(
        _check_count(snapshot_samples, "snapshot_samples", 0, MAX_SAMPLES), samples
    )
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
        name=name,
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
    def from_arrays(cls, plan: EnsemblePlan, arrays, meta, where: str = "checkpoint") -> BatchRun:
        """The batch that ``to_arrays`` saved. Every array's name, shape, dtype and range and
        every entry of ``meta`` is validated first (``_check_batch``): a ``ValueError`` names
        ``where`` and the field, and no kernel ever sees a value a run cannot produce."""
        chk = _Check(where)
        if not isinstance(meta, dict):
            chk.fail("current", f"must be a table, got {type(meta).__name__}")
        known = {"lo", "hi", "done", "started", "rng_states"}
        if set(meta) != known:
            chk.fail(
                "current", f"must have exactly the entries {sorted(known)}, got {sorted(meta)}"
            )
        lo = chk.whole(meta["lo"], "current.lo", 0, plan.samples - 1)
        hi = chk.whole(meta["hi"], "current.hi", lo + 1, plan.samples)
        done = chk.whole(meta["done"], "current.done", 0, plan.steps)
        started = meta["started"]
        if not isinstance(started, bool) or (done > 0 and not started):
            chk.fail("current.started", f"must be true once steps are done, got {started!r}")
        run = cls.__new__(cls)
        run.plan, run.lo, run.hi = plan, lo, hi
        n = hi - lo
        run.state = BatchState(plan.config, n)
        run.rec = cls._recording(plan, lo, hi)
        got = {}
        for k in cls._STATE:
            got[k] = chk.array(arrays, f"state__{k}", getattr(run.state, k))
        for k in cls._REC:
            got[k] = chk.array(arrays, f"rec__{k}", getattr(run.rec, k))
        _check_batch(plan, lo, hi, done, started, got, chk)
        for k in cls._STATE:
            getattr(run.state, k)[...] = got[k]
        for k in cls._REC:
            setattr(run.rec, k, np.ascontiguousarray(got[k]))
        states = meta["rng_states"]
        if not isinstance(states, list) or len(states) != n:
            chk.fail("current.rng_states", f"must be a list of {n} generator states")
        run.rngs = [
            _rng_from_state(st, chk, f"current.rng_states[{j}]") for j, st in enumerate(states)
        ]
        run.ab = run.state.ranges(plan.config.refresh)
        run.done = done
        run.started = started
        run.block = _block_steps(plan, n)
        return run


def _run_batch_task(plan: EnsemblePlan, lo: int, hi: int, threads: int | None):
    """One batch, as a picklable task for a distributed worker."""
    with _numba_threads(threads):
        return lo, hi, BatchRun(plan, lo, hi).run()


def _default_batch_size(plan: EnsemblePlan, n_threads: int, room: int | None = None) -> int:
    """Samples per batch: about 256 MiB of lattices, at least one per thread, and within half
    of ``room`` bytes (the available memory, when given) even if that means fewer."""
    c = plan.config
    per_sample = c.lx * c.ly * (np.dtype(c.dtype).itemsize + 1) + 64 * c.lx
    bs = min(plan.samples, max(n_threads, (256 << 20) // per_sample))
    if room is not None:
        bs = min(bs, max(1, room // 2 // per_sample))
    return bs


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


def _check_every(checkpoint_every):
    if checkpoint_every is None:
        return None
    if (
        isinstance(checkpoint_every, bool)
        or not isinstance(checkpoint_every, int | float | np.integer | np.floating)
        or not 0 < checkpoint_every < math.inf  # also rejects NaN
    ):
        raise ValueError(
            f"checkpoint_every must be a finite number of seconds > 0, got {checkpoint_every!r}"
        )
    return float(checkpoint_every)


def _nbytes(shape, dtype) -> int:
    return math.prod(shape) * np.dtype(dtype).itemsize


def memory_parts(plan: EnsemblePlan, batch_size: int | None) -> dict[str, int]:
    """The bytes a run of ``plan`` holds at its peak, by part: the whole ensemble's observables
    (kept by the process that assembles the result, plus a batch's recording buffers and
    their copy), and, for ``batch_size`` samples stepped here, their lattices and uniforms."""
    whole = plan.data_layout()
    batch = plan.data_layout(0, batch_size) if batch_size else {}
    parts: dict[str, int] = {}
    for k in whole:
        name = f"observable {'snapshots' if k == 'snapshot_bands' else k!r}"
        size = _nbytes(*whole[k]) + (2 * _nbytes(*batch[k]) if k in batch else 0)
        parts[name] = parts.get(name, 0) + size
    if batch_size:
        c = plan.config
        parts["lattices"] = c.state_bytes(batch_size)
        parts["uniforms"] = 8 * c.lx * batch_size * _block_steps(plan, batch_size)
    return parts


def check_run_memory(
    parts: dict[str, int], plan: EnsemblePlan, batch_size: int | None, what: str = "the run"
) -> None:
    """A ``ValueError`` naming what to reduce (``lx``, ``ly``, ``samples`` or an observable)
    when ``parts`` (``memory_parts``) exceed the available memory."""
    total = sum(parts.values())
    if not parts or total <= 0:
        return
    c = plan.config
    big = max(parts, key=parts.__getitem__)
    size = format_bytes(parts[big])
    nt, lx, ly, samples = len(plan.times), c.lx, c.ly, plan.samples
    if big in ("lattices", "uniforms"):
        hint = (
            f"the largest part is the lattices of {batch_size} sample(s) stepped at once "
            f"(lx={lx}, ly={ly}, dtype={c.dtype}: {size}); reduce lx or ly"
        )
    elif big == "observable 'snapshots'":
        m, ns = min(plan.snapshot_samples, samples), len(plan.snapshot_times)
        hint = (
            f"the largest part is the observable 'snapshots' ({m} sample(s) x {ns} times x "
            f"lx={lx} x ly={ly}: {size}); reduce lx, ly or the snapshot times, or drop it"
        )
    elif big == "observable 'activity'":
        hint = (
            f"the largest part is the observable 'activity' (samples={samples} x {nt} times x "
            f"ly={ly}: {size}); reduce samples or ly, or drop it"
        )
    elif big == "observable 'hamming_hist'":
        nw = len(plan.hamming_windows) - 1
        hint = (
            f"the largest part is the observable 'hamming_hist' (samples={samples} x {nw} "
            f"windows x (lx+1) distances, lx={lx}: {size}); reduce samples or lx, or drop it"
        )
    else:
        hint = (
            f"the largest part is the {big} (samples={samples} x {nt} times: {size}); reduce "
            f"samples or the recording times"
        )
    check_memory(total, what, hint, available_memory())


def prepare_run(
    plan: EnsemblePlan,
    *,
    threads: int | None = None,
    batch_size: int | None = None,
    distributed: bool = False,
) -> tuple[int | None, int]:
    """Validate ``threads`` and ``batch_size`` and check the memory the run needs against the
    memory available, before anything is allocated or written. Returns ``(threads,
    batch_size)`` with the batch size chosen when it was None."""
    threads = _check_threads(threads)
    n_threads = threads or (1 if distributed else numba.get_num_threads())
    if batch_size is not None:
        batch_size = min(_check_count(batch_size, "batch_size", 1), plan.samples)
    else:
        room = None if distributed else available_memory()
        batch_size = _default_batch_size(plan, n_threads, room)
    parts = memory_parts(plan, None if distributed else batch_size)
    check_run_memory(parts, plan, batch_size)
    return threads, batch_size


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
    checkpoint_info: dict[str, Any] | None = None,
) -> EnsembleResult:
    """Run ``samples`` independent samples for ``steps`` steps and record observables.

    Sample ``i`` uses ``SeedSequence(seed).spawn(samples)[i]`` and equals
    ``ShearModel(config, seed=that)`` stepped alone. Samples run in batches stepped by one
    parallel kernel over all cores (``threads`` caps them).

    Everything is validated, and the memory the run needs (lattices, recordings, snapshots)
    is checked against the memory available, before anything is allocated: a ``ValueError``
    names what to reduce.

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
        checkpoint: a file to which the whole state is written atomically at the start and then
            every ``checkpoint_every`` seconds; ``resume_ensemble(checkpoint)`` continues the
            run. A failed write (disk full, I/O error) is a ``CheckpointWarning``: the previous
            checkpoint is kept, the run goes on and the next interval tries again. An atomic
            write needs free room for two checkpoints.
        checkpoint_info: JSON-able entries kept in the checkpoint (``read_checkpoint_meta``
            returns them as ``"info"``); the CLI keeps its settings there.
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
    checkpoint_every = _check_every(checkpoint_every)
    if (checkpoint is None) != (checkpoint_every is None):
        raise ValueError("checkpoint and checkpoint_every go together: give both or neither")
    if client is not None and checkpoint is not None:
        raise ValueError(
            "checkpoint applies to in-process runs; a distributed run is made "
            "durable by `shearband sweep`, which keeps every finished batch"
        )
    if checkpoint_info is not None:
        try:
            json.dumps(checkpoint_info)
        except (TypeError, ValueError) as e:
            raise ValueError(f"checkpoint_info must be JSON-serialisable: {e}") from None
    threads, bs = prepare_run(
        plan, threads=threads, batch_size=batch_size, distributed=client is not None
    )
    command = command if command is not None else " ".join(sys.argv)
    if client is not None:
        data = _run_distributed(
            plan, client, threads or 1, None if batch_size is None else bs, progress
        )
        n_threads = threads or 1
    else:
        n_threads = threads or numba.get_num_threads()
        runner = _Runner(plan, bs, command, checkpoint, checkpoint_every)
        runner.info = checkpoint_info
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
_CHECKPOINT_KEYS = {
    "sha256",
    "format",
    "version",
    "plan",
    "batch_size",
    "next_lo",
    "command",
    "current",
    "checkpoint_every",
    "info",
}


class CheckpointWarning(RuntimeWarning):
    """A checkpoint could not be written; the run went on with the previous checkpoint."""


class _Runner:
    """In-process batches in sample order, with optional periodic atomic checkpoints."""

    def __init__(self, plan, batch_size, command, checkpoint=None, every=None, data=None):
        self.plan, self.batch_size, self.command = plan, batch_size, command
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.every = every
        self.data = plan.empty_data() if data is None else data
        self.next_lo = 0  # first sample of the batch not yet started
        self.current: BatchRun | None = None
        self.info: dict[str, Any] | None = None  # kept in the checkpoint for its writer
        self.resumed = False
        self.failed_writes = 0

    def run(self, threads, progress) -> dict[str, np.ndarray]:
        import time

        plan = self.plan
        cur = self.current  # batches run in sample order: all before cur.lo are done
        done_steps = (
            self.next_lo * plan.steps
            if cur is None
            else (cur.lo * plan.steps + cur.done * (cur.hi - cur.lo))
        )
        if self.checkpoint is not None and not self.resumed:
            self.try_checkpoint()  # the first one at the start: a crash loses no set-up
        last = time.monotonic()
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
                        self.try_checkpoint()
                        last = time.monotonic()
                _merge(self.data, run.data(), run.lo)
                self.current = None
        return self.data

    def try_checkpoint(self) -> bool:
        """``save_checkpoint``; an ``OSError`` (disk full, I/O error, ...) is a warning: the
        previous checkpoint stays as it was and the run goes on (the next interval retries)."""
        try:
            self.save_checkpoint()
        except OSError as e:
            self.failed_writes += 1
            warnings.warn(
                f"checkpoint {self.checkpoint} not written ({e.strerror or e}; failure "
                f"{self.failed_writes}); the previous checkpoint is kept and the run goes on, "
                f"retrying in {self.every:g} s. An atomic checkpoint needs free room for two "
                f"copies of it.",
                CheckpointWarning,
                stacklevel=2,
            )
            return False
        return True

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
            "checkpoint_every": self.every,
            "info": self.info,
        }
        if self.current is not None:
            a, m = self.current.to_arrays()
            arrays |= a
            meta["current"] = m
        return atomic_savez(self.checkpoint, arrays, meta, compress=False)

    @classmethod
    def load(cls, path) -> _Runner:
        """A runner from its checkpoint, validated as a whole before any kernel sees it: the
        plan through ``plan_ensemble`` (the same code as a fresh run), every array's name,
        shape, dtype and range, and the consistency of the sample ranges. A foreign or edited
        file is a ``ValueError`` naming the file and the field."""
        path = Path(path)
        meta = read_checkpoint_meta(path)
        chk = _Check(f"{path}: checkpoint")
        plan = _plan_from_dict(meta["plan"], chk)
        bs = chk.whole(meta["batch_size"], "batch_size", 1, plan.samples)
        check_run_memory(memory_parts(plan, bs), plan, bs, f"resuming {path}")
        arrays, _ = read_npz(path, CHECKPOINT_FORMAT, "checkpoint")
        next_lo = chk.whole(meta["next_lo"], "next_lo", 0, plan.samples)
        cur = meta["current"]
        if cur is None:
            if next_lo % bs and next_lo != plan.samples:
                chk.fail("next_lo", f"must be a multiple of batch_size={bs} or samples")
            finished = next_lo
        else:
            if not isinstance(cur, dict):
                chk.fail("current", "must be a table or null")
            lo = chk.whole(cur.get("lo"), "current.lo", 0, plan.samples - 1)
            if lo % bs or next_lo != min(plan.samples, lo + bs):
                chk.fail(
                    "current.lo",
                    f"{lo} does not start the batch before next_lo={next_lo} "
                    f"(batches of {bs} samples)",
                )
            if cur.get("hi") != next_lo:
                chk.fail("current.hi", f"must be next_lo={next_lo}, got {cur.get('hi')!r}")
            finished = lo
        expect = {f"data__{k}" for k in plan.data_layout()}
        if cur is not None:
            expect |= {f"state__{k}" for k in BatchRun._STATE}
            expect |= {f"rec__{k}" for k in BatchRun._REC}
        extra = sorted(set(arrays) - expect)
        if extra:
            chk.fail(extra[0], "is not an array of this checkpoint")
        data = {}
        for k, (shape, dtype) in plan.data_layout().items():
            data[k] = chk.array(arrays, f"data__{k}", np.empty(0, dtype), shape)
        _check_data(plan, data, 0, plan.samples, finished, chk, "data__")
        r = cls(plan, bs, meta["command"], path, meta["checkpoint_every"], data=data)
        r.next_lo = next_lo
        if cur is not None:
            r.current = BatchRun.from_arrays(plan, arrays, cur, f"{path}: checkpoint")
        r.info = meta["info"]
        r.resumed = True
        return r


def read_checkpoint_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The validated metadata of a checkpoint, read without its arrays: ``plan`` (a dict),
    ``batch_size``, ``next_lo``, ``current``, ``command``, ``checkpoint_every`` (None when the
    writer no longer checkpointed) and ``info`` (``run_ensemble``'s ``checkpoint_info``)."""
    path = Path(path)
    meta = _read_meta(path, CHECKPOINT_FORMAT, "checkpoint")
    chk = _Check(f"{path}: checkpoint")
    unknown = sorted(set(meta) - _CHECKPOINT_KEYS)
    if unknown:
        chk.fail(unknown[0], "is not an entry of a checkpoint")
    missing = sorted({"plan", "batch_size", "next_lo", "command", "current"} - set(meta))
    if missing:
        chk.fail(missing[0], "is missing")
    if not isinstance(meta["command"], str):
        chk.fail("command", "must be a string")
    meta.setdefault("checkpoint_every", None)
    meta.setdefault("info", None)
    try:
        meta["checkpoint_every"] = _check_every(meta["checkpoint_every"])
    except ValueError as e:
        chk.fail("checkpoint_every", str(e))
    if meta["info"] is not None and not isinstance(meta["info"], dict):
        chk.fail("info", "must be a table or null")
    return meta


def checkpoint_progress(meta: dict[str, Any]) -> tuple[int, int]:
    """``(sample-steps done, sample-steps in all)`` of a checkpoint's ``read_checkpoint_meta``."""
    plan = meta["plan"]
    steps, samples = int(plan["steps"]), int(plan["samples"])
    cur = meta["current"]
    if cur is None:
        return int(meta["next_lo"]) * steps, samples * steps
    return int(cur["lo"]) * steps + int(cur["done"]) * (cur["hi"] - cur["lo"]), samples * steps


def resume_ensemble(
    checkpoint: str | os.PathLike,
    *,
    checkpoint_every: float | None = None,
    threads: int | None = None,
    progress: bool = False,
) -> EnsembleResult:
    """Continue a run from its checkpoint; the result equals the uninterrupted run's.

    The checkpoint alone suffices. It is validated before use (``_Runner.load``): a foreign or
    edited file is a ``ValueError`` naming the file and the field. ``checkpoint_every``: go on
    checkpointing into the same file this often (None: no further checkpoints; the CLI passes
    the interval the checkpoint recorded)."""
    checkpoint_every = _check_every(checkpoint_every)
    threads = _check_threads(threads)
    runner = _Runner.load(checkpoint)
    runner.every = checkpoint_every
    if checkpoint_every is None:
        runner.checkpoint = None
    data = runner.run(threads, progress)
    return _result(runner.plan, data, runner.command, threads or numba.get_num_threads())


# --- validation of what comes back from disk ------------------------------------------------
class _Check:
    """``ValueError``s that name the file (``where``) and the field of what was read."""

    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, field: str, msg: str):
        raise ValueError(f"{self.where} field {field!r}: {msg}")

    def whole(self, value, field: str, lo: int, hi: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            self.fail(field, f"must be a whole number in [{lo}, {hi}], got {value!r}")
        if not lo <= value <= hi:
            self.fail(field, f"must lie in [{lo}, {hi}], got {value}")
        return int(value)

    def array(self, arrays, name: str, like: np.ndarray, shape=None) -> np.ndarray:
        """``arrays[name]``, which must have ``like``'s dtype and ``shape`` (default:
        ``like``'s) exactly: nothing is broadcast or cast."""
        shape = like.shape if shape is None else tuple(shape)
        a = arrays.get(name)
        if a is None:
            self.fail(name, "is missing")
        if a.shape != shape or a.dtype != like.dtype:
            self.fail(
                name,
                f"has shape {a.shape} and dtype {a.dtype}, expected {shape} and {like.dtype}",
            )
        return a

    def within(self, a: np.ndarray, name: str, lo, hi, what: str = "values") -> None:
        """Every entry of ``a`` finite and in ``[lo, hi]``."""
        if a.size == 0:
            return
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            self.fail(name, f"{what} must be finite (found NaN or infinity)")
        if a.min() < lo or a.max() > hi:
            self.fail(name, f"{what} must lie in [{lo}, {hi}], got min {a.min()} and max {a.max()}")

    def equal(self, a: np.ndarray, expected, name: str, what: str) -> None:
        if not np.array_equal(a, np.broadcast_to(expected, a.shape)):
            self.fail(name, what)


def _plan_from_dict(d, chk: _Check) -> EnsemblePlan:
    """A stored plan, re-validated through ``plan_ensemble`` (the same code as a fresh run)."""
    names = set(EnsemblePlan.__dataclass_fields__)
    if isinstance(d, dict) and "name" not in d:  # written before plans had names
        d = {**d, "name": ""}
    if not isinstance(d, dict) or set(d) != names:
        got = sorted(d) if isinstance(d, dict) else type(d).__name__
        chk.fail("plan", f"must be a table with exactly the entries {sorted(names)}, got {got}")
    try:
        if not isinstance(d["config"], dict):
            raise ValueError("config must be a table of ModelConfig fields")
        obs = d["observables"]
        if not isinstance(obs, list) or not all(isinstance(o, str) for o in obs):
            raise ValueError(f"observables must be a list of names, got {obs!r}")
        plan = plan_ensemble(
            ModelConfig.from_dict(d["config"]),
            d["steps"],
            d["samples"],
            d["seed"],
            obs,
            d["times"],
            snapshot_times=d["snapshot_times"] if "snapshots" in obs else None,
            snapshot_samples=d["snapshot_samples"],
            x0=d["x0"],
            hamming_windows=d["hamming_windows"] if "hamming_hist" in obs else None,
            name=d["name"],
        )
    except (ValueError, TypeError, KeyError, AttributeError, OverflowError) as e:
        chk.fail("plan", str(e))
    if plan.to_dict() != d:
        chk.fail("plan", "differs from what its own entries validate to (edited?)")
    return plan


def _rng_from_state(st, chk: _Check, field: str) -> np.random.Generator:
    """A ``default_rng`` (PCG64) set to a stored ``bit_generator.state``, checked first."""
    ok = (
        isinstance(st, dict)
        and st.get("bit_generator") == "PCG64"
        and set(st) == {"bit_generator", "state", "has_uint32", "uinteger"}
        and isinstance(st["state"], dict)
        and set(st["state"]) == {"state", "inc"}
        and all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**128
            for v in st["state"].values()
        )
        and st["state"]["inc"] % 2 == 1  # PCG64's increment is always odd
        and st["has_uint32"] in (0, 1)
        and isinstance(st["uinteger"], int)
        and 0 <= st["uinteger"] < 2**32
    )
    if not ok:
        chk.fail(field, "is not the state of a numpy PCG64 generator")
    rng = np.random.default_rng()
    rng.bit_generator.state = st
    return rng


def _band_top(config: ModelConfig) -> int:
    """Bands hold rows in ``[0, ly)``, or flat bond indices in ``[0, lx * ly)`` if hierarchical."""
    return config.lx * config.ly if config.lattice == "hierarchical" else config.ly


def _check_path(bands: np.ndarray, config: ModelConfig, chk: _Check, name: str) -> None:
    """Rows of neighbouring columns of a (non-hierarchical) band differ by at most one."""
    if config.lattice == "hierarchical" or bands.shape[-1] < 2:
        return
    d = np.diff(bands, axis=-1)
    if config.boundary == "periodic":
        d = (d + 1) % config.ly - 1
    if np.any(np.abs(d) > 1):
        chk.fail(name, "is not a band: rows of neighbouring columns differ by more than one")


def _window_counts(edges, done: int) -> np.ndarray:
    """Steps ``s`` in ``[1, done]`` in each window ``[edges[w], edges[w + 1])``."""
    e = np.asarray(edges, np.int64)
    if e.size < 2:
        return np.zeros(0, np.int64)
    return np.maximum(0, np.minimum(done + 1, e[1:]) - np.maximum(1, e[:-1]))


_TOL = 1e-9  # rounding room of derived densities at the edges of [0, 1]


def _check_scalars(name: str, a: np.ndarray, times: np.ndarray, lx: int, ly: int, chk, field):
    """Recorded values of scalar ``name`` (rows: samples; columns: ``times``)."""
    if a.size == 0:
        return
    if name == "hamming":
        at0 = times == 0
        if not np.all(np.isnan(a[:, at0])):
            chk.fail(field, "must be NaN (undefined) at t = 0")
        v = a[:, ~at0]
        chk.within(v, field, 0.0, 1.0)
        if v.size and not np.allclose(v * lx, np.rint(v * lx), rtol=0, atol=1e-6):
            chk.fail(field, f"must be multiples of 1/lx = 1/{lx}")
    elif name == "width":
        chk.within(a, field, 0.0, float(lx + ly))
    else:
        chk.within(a, field, -_TOL, 1.0 + _TOL)


def _check_data(plan, data, lo: int, hi: int, finished: int, chk: _Check, prefix: str) -> None:
    """Observables of samples ``lo:hi`` in the ``data_layout`` (names, shapes and dtypes
    exactly): samples before ``finished`` are complete (every value in range, counts that sum
    to the recording times), the others untouched (NaN scalars, zero counts)."""
    layout = plan.data_layout(lo, hi)
    if set(data) != set(layout):
        odd = sorted(set(data) ^ set(layout))
        chk.fail(prefix + odd[0], f"the observables must be exactly {sorted(layout)}")
    for k, (shape, dtype) in layout.items():
        a = data[k]
        if a.shape != tuple(shape) or a.dtype != np.dtype(dtype):
            chk.fail(
                prefix + k,
                f"has shape {a.shape} and dtype {a.dtype}, expected {tuple(shape)} and "
                f"{np.dtype(dtype)}",
            )
    c = plan.config
    lx, ly = c.lx, c.ly
    f = min(max(0, finished - lo), hi - lo)
    times = np.asarray(plan.times, np.int64)
    for k in layout:
        a, name = data[k], prefix + k
        if k in SCALARS:
            _check_scalars(k, a[:f], times, lx, ly, chk, name)
            if not np.all(np.isnan(a[f:])):
                chk.fail(name, f"samples {lo + f}..{hi - 1} are not finished: must be NaN")
        elif k == "activity":
            chk.within(a[:f], name, 0, plan.steps, "counts")
            chk.equal(a[:f].sum(axis=-1), times, name, "each row must sum to its time")
            chk.equal(a[f:], 0, name, "unfinished samples must be zero")
        elif k == "hamming_hist":
            chk.within(a[:f], name, 0, plan.steps, "counts")
            want = _window_counts(plan.hamming_windows, plan.steps)
            chk.equal(a[:f].sum(axis=-1), want, name, "must count each step once per window")
            chk.equal(a[f:], 0, name, "unfinished samples must be zero")
        elif k in ("snapshots", "snapshot_bands"):
            g = min(f, a.shape[0])
            if k == "snapshots":
                chk.within(a[:g], name, 0.0, 1.0, "densities")
            else:
                chk.within(a[:g], name, 0, ly - 1, "rows")
                _check_path(a[:g], c, chk, name)
            chk.equal(a[g:], 0, name, "unfinished samples must be zero")


def _check_batch(plan, lo, hi, done, started, A, chk: _Check) -> None:
    """The state and recording buffers of the batch ``lo:hi`` after ``done`` steps (``A``:
    short name -> array, shapes and dtypes already checked): every value a run can produce
    and nothing else (the kernels index with bands and pointers: they must be in range)."""
    c = plan.config
    n, lx, ly = hi - lo, c.lx, c.ly
    hier = c.lattice == "hierarchical"
    if not c.levels:  # quantised fields hold k in [0, levels]: every value of the dtype
        chk.within(A["fields"], "state__fields", 0.0, 1.0, "densities")
    top = _band_top(c)
    for k in ("bands", "prevs"):
        chk.within(A[k], f"state__{k}", 0, top - 1, "rows" if not hier else "bond indices")
        _check_path(A[k], c, chk, f"state__{k}")
    chk.equal(A["ts"], done, "state__ts", f"every sample must be at t = done = {done}")
    if done == 0:
        chk.equal(A["hams"], -1, "state__hams", "must be -1 (undefined) at t = 0")
    else:
        chk.within(A["hams"], "state__hams", 0, lx, "Hamming distances")
    fields, bands = A["fields"], A["bands"]
    for j in range(n):
        flat = fields[j].reshape(-1)
        if A["costs"][j] != K.band_sum(flat, bands[j], ly, hier):
            chk.fail("state__costs", f"sample {lo + j}: not the sum of its band")
        s, e = K.field_sum(fields[j])
        tot = A["totals"][j, 0] + A["totals"][j, 1]
        if not (np.isfinite(tot) and abs(tot - (s + e)) <= 1e-8 * (abs(s) + (c.levels or 1))):
            chk.fail("state__totals", f"sample {lo + j}: not the sum of its field")
    times = np.asarray(plan.times, np.int64)
    rp = int(np.searchsorted(times, done, "right")) if started else 0
    chk.equal(A["rec_ptr"], rp, "rec__rec_ptr", f"must be {rp} (recording times <= {done})")
    rs = A["rec_scalars"]
    cols = [("band_density", K.REC_BAND_DENSITY), ("hamming", K.REC_HAMMING)]
    if ly > 1:
        cols.append(("avrho", K.REC_AVRHO))
    if "width" in plan.observables:
        cols.append(("width", K.REC_WIDTH))
    else:
        chk.equal(np.isnan(rs[:, :, K.REC_WIDTH]), True, "rec__rec_scalars", "width not kept")
    for name, col in cols:
        _check_scalars(name, rs[:, :rp, col], times[:rp], lx, ly, chk, "rec__rec_scalars")
    if not np.all(np.isnan(rs[:, rp:])):
        chk.fail("rec__rec_scalars", f"times after t = {done} must not be recorded yet (NaN)")
    if A["act"].size:
        chk.within(A["act"], "rec__act", 0, done, "counts")
        chk.equal(A["act"].sum(axis=-1), done, "rec__act", f"each row must sum to {done}")
    if A["rec_act"].size:
        ra = A["rec_act"]
        chk.within(ra, "rec__rec_act", 0, done, "counts")
        chk.equal(ra[:, :rp].sum(axis=-1), times[:rp], "rec__rec_act", "rows must sum to t")
        chk.equal(ra[:, rp:], 0, "rec__rec_act", "times not recorded yet must be zero")
    st = np.asarray(plan.snapshot_times, np.int64)
    ns = st.size
    m = max(0, min(n, plan.snapshot_samples - lo)) if ns else 0
    sp = int(np.searchsorted(st, done, "right")) if started else 0
    want = np.full(n, ns, np.int64)
    want[:m] = sp
    chk.equal(A["snap_ptr"], want, "rec__snap_ptr", "does not match the snapshot times done")
    if ns:
        chk.within(A["snap_fields"][:m, :sp], "rec__snap_fields", 0.0, 1.0, "densities")
        chk.within(A["snap_bands"][:m, :sp], "rec__snap_bands", 0, top - 1, "rows")
    edges = np.asarray(plan.hamming_windows, np.int64)
    if A["hist"].size:
        wp = int(np.searchsorted(edges[1:], done, "right"))
        chk.equal(A["win_ptr"], wp, "rec__win_ptr", f"must be {wp} after t = {done}")
        chk.within(A["hist"], "rec__hist", 0, done, "counts")
        chk.equal(
            A["hist"].sum(axis=-1), _window_counts(edges, done), "rec__hist", "bad step counts"
        )
    else:
        chk.equal(A["win_ptr"], 0, "rec__win_ptr", "must be 0 without hamming_hist")


_TMP_SUFFIX = ".tmp"
_TMP_RE = re.compile(r"^\..+\.[0-9a-f]{16}\.tmp$")


def _atomic_write(path, write) -> Path:
    """Write a file atomically: ``write(f)`` fills a temporary file in the same folder, which
    is flushed, ``fsync``ed and renamed over ``path``; then the folder is ``fsync``ed so the
    rename itself survives a power cut. A reader sees the old file or the new one, never a
    partial one, whenever the writer dies. Needs room for both copies while it writes.

    The temporary file is created with mode ``0o666`` and the process's umask applied by the
    kernel (as ``open`` does), so the umask is never changed, not even for a moment.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}{_TMP_SUFFIX}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)
    return path


def _fsync_dir(directory: Path) -> None:
    try:
        dfd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:  # pragma: no cover - a platform without directory fds
        return
    try:
        os.fsync(dfd)
    except OSError as e:  # pragma: no cover - some file systems cannot sync a folder
        if e.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(dfd)


def atomic_write_text(path, text: str) -> Path:
    """``_atomic_write`` of a UTF-8 text file (``config.json`` and other small records)."""
    data = text.encode()
    return _atomic_write(path, lambda f: f.write(data))


def _digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over every array's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.reshape(-1).view(np.uint8))
    return h.hexdigest()


def atomic_savez(path, arrays: dict[str, np.ndarray], meta: dict[str, Any], compress=True):
    """Write ``arrays`` and JSON ``meta`` to ``path`` atomically (see ``_atomic_write``).

    ``meta`` gets ``sha256``, a digest of the arrays, which ``read_npz`` checks: an array
    edited after writing (valid zip CRCs or not) is refused."""
    arrays = dict(arrays)
    meta = {**meta, "sha256": _digest(arrays)}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    save = np.savez_compressed if compress else np.savez
    return _atomic_write(path, lambda f: save(f, **arrays))


def _unreadable(path: Path, what: str, e: BaseException) -> ValueError:
    reason = str(e)
    if "pickle" in reason:  # numpy's hint is to load it with allow_pickle: never do that
        reason = "it holds pickled Python objects, which shearband never writes nor loads"
    return ValueError(
        f"{path} is not a readable shearband {what} (corrupt or truncated, or not written by "
        f"shearband): {reason}"
    )


def _read_meta(path: Path, fmt: str, what: str) -> dict[str, Any]:
    """The JSON ``meta`` member alone (CRC-checked), which must be a table of format ``fmt``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise ValueError("it has no 'meta' member")
            raw = z["meta"]
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise ValueError("its 'meta' member is not JSON text")
        meta = json.loads(bytes(raw).decode())
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except Exception as e:  # zipfile.BadZipFile, bad CRC, JSON errors, EOF...
        raise _unreadable(path, what, e) from e
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: not a shearband {what} (its meta is not a table)")
    if meta.get("format") != fmt:
        raise ValueError(
            f"{path}: not a shearband {what} (format {meta.get('format')!r}, expected {fmt!r})"
        )
    return meta


def read_npz(path, fmt: str, what: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a file written by ``atomic_savez``; a truncated or corrupt file is a ValueError
    (zip CRCs are checked on every member), never silently used. Pickled objects are never
    loaded. What the arrays hold is checked by the loader of each format."""
    path = Path(path)
    meta = _read_meta(path, fmt, what)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}  # reads every member: CRC-checked
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except Exception as e:
        raise _unreadable(path, what, e) from e
    arrays.pop("meta")
    digest = meta.pop("sha256", None)  # files written before digests were kept have none
    if digest is not None and digest != _digest(arrays):
        raise ValueError(
            f"{path}: its arrays do not match the digest recorded when this {what} was written "
            f"(edited or damaged after writing); refusing it"
        )
    return arrays, meta


# sweep builds on the names above
from .sweep import MAX_WORKERS, Sweep, SweepPoint, open_client, run_sweep  # noqa: E402, F401
