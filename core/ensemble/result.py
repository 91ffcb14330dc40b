"""The result of an ensemble (``EnsembleResult``): statistics, saving, loading, export."""

from __future__ import annotations

import contextlib
import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import observables as OBS
from ..config import ModelConfig
from .checkpoint import Check, check_data
from .plan import plan_ensemble
from .storage import FORMAT, atomic_savez, check_path, read_npz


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
        same dtype), with the attributes ``long_name`` and ``units`` and the dimensions of
        its entry in ``core.observables.OBSERVABLES``:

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

        coords: dict[str, Any] = {
            "sample": np.arange(self.samples, dtype=np.int64),
            "time": np.asarray(self.times, np.int64),
        }
        data_vars = {}
        for name, arr in self.data.items():
            spec = OBS.ARRAYS[name]  # the registry: dimensions, description, unit
            d = spec.dims
            for dim, n in zip(d, arr.shape, strict=True):
                if dim not in coords:
                    coords[dim] = np.arange(n, dtype=np.int64)
            vattrs = {"long_name": spec.description, "units": spec.unit}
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
    foreign or edited file is a ``ValueError`` naming the file and the field; anything but a
    regular file (a FIFO, a device) is refused before it is opened for reading.
    """
    path = check_path(path, "result")
    if path.is_dir():
        path = path / "result.npz"
    arrays, meta = read_npz(path, FORMAT, "result")
    chk = Check(f"{path}: result")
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
    check_data(plan, data, 0, plan.samples, plan.samples, chk, "obs__")
    for k in ("config", "steps", "samples", "seed", "format"):
        meta.pop(k)
    return EnsembleResult(config, plan.steps, plan.samples, plan.seed, times, data, meta)
