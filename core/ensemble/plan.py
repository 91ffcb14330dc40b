"""The ensemble plan: one validated specification of an ensemble to run (``EnsemblePlan``)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import observables as OBS
from ..config import MAX_STEPS, ModelConfig

# The names of the registry ``core.observables``: the scalars (one value per sample and
# recording time), everything ``plan_ensemble`` takes, and what it records by default.
SCALARS = OBS.SCALARS
OBSERVABLES = OBS.NAMES
DEFAULT_OBSERVABLES = OBS.DEFAULT_OBSERVABLES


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


def check_count(value, name: str, minimum: int, maximum: int = MAX_STEPS) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be a whole number >= {minimum}, got {value!r}")
    if value > maximum:
        raise ValueError(
            f"{name} must be <= {maximum} (2**{maximum.bit_length() - 1}), got {value}"
        )
    return int(value)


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
        sizes = {
            "sample": hi - lo,
            "time": len(self.times),
            "row": self.config.ly,
            "column": self.config.lx,
            "snapshot_sample": max(0, min(hi, self.snapshot_samples) - lo),
            "snapshot_time": len(self.snapshot_times),
            "window": len(self.hamming_windows) - 1,
            "distance": self.config.lx + 1,
        }
        # the scalars in the plan's order, then the other arrays in the registry's
        scalars = [OBS.ARRAYS[o] for o in self.observables if o in OBS.SCALARS]
        rest = [
            a for o in OBS.OBSERVABLES if o.name in self.observables and o.name not in OBS.SCALARS
            for a in o.arrays
        ]  # fmt: skip
        return {a.name: (OBS.array_shape(a, sizes), a.dtype) for a in scalars + rest}

    def empty_data(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Output arrays for samples ``lo:hi`` (all samples by default): scalars NaN (not yet
        recorded), counts and snapshots zero."""
        return {
            k: np.full(shape, OBS.ARRAYS[k].fill, dtype)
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
    """The validated ``EnsemblePlan`` of ``samples`` samples of ``config`` run for ``steps``.

    Sample ``i`` uses ``SeedSequence(seed).spawn(samples)[i]``; ``seed=None`` draws fresh
    entropy.

    Args:
        observables: any of ``OBSERVABLES``; only these are computed and kept.
        times: recording times in ``[0, steps]`` (strictly increasing); ``None``: ``0`` and 10
            log-spaced times per decade up to ``steps``.
        snapshot_times: times of the ``snapshots`` observable (default ``[steps]``), kept for
            the first ``snapshot_samples`` samples.
        x0: column of ``activity``/``sigma_cum`` (default ``Lx // 2``).
        hamming_windows: edges of the time windows of ``hamming_hist`` (default: 4 per decade
            from 1 to ``steps + 1``).
        name: a label of the plan (the key of a sweep point or of a cached reproduction run);
            no effect on the numbers.
    """
    if not isinstance(name, str):
        raise ValueError(f"name must be a str, got {type(name).__name__}")
    if not isinstance(config, ModelConfig):
        raise ValueError(f"config must be a core.ModelConfig, got {type(config).__name__}")
    steps = check_count(steps, "steps", 0)
    samples = check_count(samples, "samples", 1, MAX_SAMPLES)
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
    for o in obs:  # a derived observable records what it is computed from instead
        need = OBS.OBSERVABLE[o].requires
        if need is not None and need not in obs:
            obs = (*obs, need)
    obs = tuple(o for o in obs if OBS.OBSERVABLE[o].arrays)
    lx, ly = config.lx, config.ly
    bad = [o for o in obs if config.lattice not in OBS.OBSERVABLE[o].lattices]
    if bad:
        allowed = [o for o in OBS.defined_on(config.lattice) if OBS.OBSERVABLE[o].arrays]
        raise ValueError(
            f"observable(s) {bad} are not defined on the {config.lattice} lattice; "
            f"allowed there: {', '.join(allowed)}"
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
        check_count(snapshot_samples, "snapshot_samples", 0, MAX_SAMPLES), samples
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
