"""The observables a run records: one registry, from which everything else is generated.

``OBSERVABLES`` lists what ``plan_ensemble(observables=...)`` takes, each with its output
arrays (``Array``: name, dtype, dimensions, description, unit, validation rule, and how it is
read from the kernel's buffers). From it come:

- ``core.ensemble.plan``: the names (``OBSERVABLES``, ``SCALARS``), the lattices an observable
  is defined on, ``EnsemblePlan.data_layout`` / ``empty_data`` (shapes from the dimensions);
- ``core.ensemble.checkpoint``: the validation of stored arrays (``Array.rule``);
- ``core.ensemble.result``: ``EnsembleResult.to_xarray`` (dimensions, ``long_name``,
  ``units``);
- ``core.batch.Recording``: the kernel's buffers, allocated from ``BUFFERS`` and passed to the
  kernels as one ``RecordingBuffers`` (a NamedTuple, which numba takes as one argument), and
  ``BatchRun.data``, which reads each output array back (``Array.source``);
- ``core.kernels``: the column of each scalar in ``rec_scalars`` (``scalar_column``).

Adding an observable:

1. an entry in ``OBSERVABLES`` (below); a scalar of one value per recording time and sample
   gets its column of ``rec_scalars`` from its place among the scalars, anything else names
   its buffer in ``Array.source``;
2. its numba formula in ``core.kernels.advance_one``, where the other observables of time
   ``t`` are recorded (a scalar: ``rec.rec_scalars[i, rp, REC_<NAME>] = ...``);
3. only if it needs a buffer of its own: a field of ``RecordingBuffers`` and the matching
   entry of ``BUFFERS`` (same order; checked at import).

Nothing else lists observables; ``tests/test_observables.py`` checks that the layout, the
validation, ``to_xarray`` and the kernel buffers follow this registry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

LATTICE_KINDS = ("site", "tilted", "hierarchical")
_PLANE = ("site", "tilted")  # the two-dimensional lattices

#: The sizes an array dimension may have: ``sample`` (samples of the batch), ``time``
#: (recording times), ``row`` (``Ly``), ``column`` (``Lx``), ``snapshot_sample``,
#: ``snapshot_time``, ``window`` (``len(hamming_windows) - 1``), ``distance`` (``Lx + 1``).
DIMENSIONS = (
    "sample",
    "time",
    "row",
    "column",
    "snapshot_sample",
    "snapshot_time",
    "window",
    "distance",
)


class RecordingBuffers(NamedTuple):
    """The recording buffers every advance kernel takes (``core.kernels.advance_one``), for
    ``n`` samples; a disabled observable's buffers are empty. Allocated by
    ``core.batch.Recording`` from ``BUFFERS``."""

    act: np.ndarray  # (n, Ly) int64: passes of the band through each row of column x0
    rec_times: np.ndarray  # (T,) int64: the recording times
    rec_ptr: np.ndarray  # (n,) int64: the next recording time of each sample
    rec_scalars: np.ndarray  # (n, T, N_REC_SCALARS) float64: the scalars, NaN until recorded
    rec_act: np.ndarray  # (n, T, Ly) int64: ``act`` at the recording times
    snap_times: np.ndarray  # (S,) int64: the snapshot times
    snap_ptr: np.ndarray  # (n,) int64: the next snapshot time (S: no snapshots)
    snap_fields: np.ndarray  # (n, S, Lx, Ly) float64: the densities at the snapshot times
    snap_bands: np.ndarray  # (n, S, Lx) int64: the bands at the snapshot times
    win_edges: np.ndarray  # (W,) int64: the edges of the Hamming windows
    win_ptr: np.ndarray  # (n,) int64: the current window
    hist: np.ndarray  # (n, W - 1, Lx + 1) int64: counts of the Hamming distance per window


@dataclass(frozen=True)
class Buffer:
    """One field of ``RecordingBuffers``: its dtype, its dimensions when its observable is
    recorded (``on``) and when not (``off``), and its role: ``"input"`` (times given by the
    plan, not saved in a checkpoint) or ``"state"`` (written by the kernel, saved)."""

    name: str
    dtype: type
    on: tuple[str, ...]
    off: tuple[str, ...]
    role: str
    fill: str = "zeros"  # "zeros", "nan", or "empty" (pages never touched stay unallocated)


# Buffer dimensions: n (samples), T, S, W (the numbers of recording times, snapshot times and
# window edges), Lx, Ly, Lx+1, K (N_REC_SCALARS), 0 (empty); ``nS``: n if S else 0, ``W-1``.
BUFFERS = (
    Buffer("act", np.int64, ("n", "Ly"), ("0", "0"), "state"),
    Buffer("rec_times", np.int64, ("T",), ("T",), "input"),
    Buffer("rec_ptr", np.int64, ("n",), ("n",), "state"),
    Buffer("rec_scalars", np.float64, ("n", "T", "K"), ("n", "T", "K"), "state", "nan"),
    Buffer("rec_act", np.int64, ("n", "T", "Ly"), ("0", "0", "0"), "state"),
    Buffer("snap_times", np.int64, ("S",), ("S",), "input"),
    Buffer("snap_ptr", np.int64, ("n",), ("n",), "state"),
    Buffer(
        "snap_fields",
        np.float64,
        ("nS", "S", "Lx", "Ly"),
        ("0", "0", "Lx", "Ly"),
        "state",
        fill="empty",
    ),
    Buffer("snap_bands", np.int64, ("nS", "S", "Lx"), ("0", "0", "Lx"), "state"),
    Buffer("win_edges", np.int64, ("W",), ("W",), "input"),
    Buffer("win_ptr", np.int64, ("n",), ("n",), "state"),
    Buffer("hist", np.int64, ("n", "W-1", "Lx+1"), ("0", "0", "0"), "state"),
)
if tuple(b.name for b in BUFFERS) != RecordingBuffers._fields:
    raise ImportError("core.observables: BUFFERS and RecordingBuffers list different fields")


# --- validation rules -----------------------------------------------------------------------
_TOL = 1e-9  # rounding room of derived densities at the edges of [0, 1]


@dataclass(frozen=True)
class CheckContext:
    """What a validation rule needs: ``chk`` (raises a ``ValueError`` naming the file and
    field, ``core.ensemble.checkpoint.Check``), the plan and the array's field name."""

    chk: Any
    plan: Any
    field: str


def window_counts(edges, done: int) -> np.ndarray:
    """Steps ``s`` in ``[1, done]`` in each window ``[edges[w], edges[w + 1])``."""
    e = np.asarray(edges, np.int64)
    if e.size < 2:
        return np.zeros(0, np.int64)
    return np.maximum(0, np.minimum(done + 1, e[1:]) - np.maximum(1, e[:-1]))


def check_density(a: np.ndarray, times: np.ndarray, ctx: CheckContext) -> None:
    """Mean densities: in ``[0, 1]`` up to rounding."""
    ctx.chk.within(a, ctx.field, -_TOL, 1.0 + _TOL)


def check_hamming(a: np.ndarray, times: np.ndarray, ctx: CheckContext) -> None:
    """``d / Lx``: NaN at t = 0, else a multiple of ``1 / Lx`` in ``[0, 1]``."""
    if a.size == 0:
        return
    lx = ctx.plan.config.lx
    at0 = times == 0
    if not np.all(np.isnan(a[:, at0])):
        ctx.chk.fail(ctx.field, "must be NaN (undefined) at t = 0")
    v = a[:, ~at0]
    ctx.chk.within(v, ctx.field, 0.0, 1.0)
    if v.size and not np.allclose(v * lx, np.rint(v * lx), rtol=0, atol=1e-6):
        ctx.chk.fail(ctx.field, f"must be multiples of 1/lx = 1/{lx}")


def check_width(a: np.ndarray, times: np.ndarray, ctx: CheckContext) -> None:
    """A standard deviation of rows: in ``[0, Lx + Ly]``."""
    c = ctx.plan.config
    ctx.chk.within(a, ctx.field, 0.0, float(c.lx + c.ly))


def check_activity(a: np.ndarray, times: np.ndarray, ctx: CheckContext) -> None:
    """Counts of passes: each sample's row at time ``t`` sums to ``t``."""
    ctx.chk.within(a, ctx.field, 0, ctx.plan.steps, "counts")
    ctx.chk.equal(a.sum(axis=-1), times, ctx.field, "each row must sum to its time")


def check_hamming_hist(a: np.ndarray, times: np.ndarray, ctx: CheckContext) -> None:
    """Counts of Hamming distances: each window counts each of its steps once."""
    plan = ctx.plan
    ctx.chk.within(a, ctx.field, 0, plan.steps, "counts")
    want = window_counts(plan.hamming_windows, plan.steps)
    ctx.chk.equal(a.sum(axis=-1), want, ctx.field, "must count each step once per window")


def check_snapshot(a: np.ndarray, times: np.ndarray, ctx: CheckContext) -> None:
    """Densities in ``[0, 1]``."""
    ctx.chk.within(a, ctx.field, 0.0, 1.0, "densities")


def check_band_rows(a: np.ndarray, times: np.ndarray, ctx: CheckContext) -> None:
    """Rows in ``[0, Ly)`` whose neighbouring columns differ by at most one."""
    c = ctx.plan.config
    ctx.chk.within(a, ctx.field, 0, c.ly - 1, "rows")
    check_band_path(a, c, ctx.chk, ctx.field)


def check_band_path(bands: np.ndarray, config, chk, name: str) -> None:
    """Rows of neighbouring columns of a (non-hierarchical) band differ by at most one."""
    if config.lattice == "hierarchical" or bands.shape[-1] < 2:
        return
    d = np.diff(bands, axis=-1)
    if config.boundary == "periodic":
        d = (d + 1) % config.ly - 1
    if np.any(np.abs(d) > 1):
        chk.fail(name, "is not a band: rows of neighbouring columns differ by more than one")


Rule = Callable[[np.ndarray, np.ndarray, CheckContext], None]
Source = Callable[[RecordingBuffers, int], np.ndarray]


@dataclass(frozen=True)
class Array:
    """An output array of a run, ``data[name]`` of an ``EnsembleResult``.

    ``dims``: its dimensions (``DIMENSIONS``; the sample axis first), which give both its shape
    and its ``to_xarray`` dimensions; ``fill``: the value of samples not yet run (NaN for
    scalars, else 0); ``rule(finished_rows, times, ctx)``: the validation of the rows of
    finished samples; ``source(buffers, m)``: its first ``m`` sample rows read from the
    kernel's ``RecordingBuffers`` (in ``Array`` layout).
    """

    name: str
    dtype: type
    dims: tuple[str, ...]
    description: str
    unit: str
    rule: Rule
    source: Source

    @property
    def scalar(self) -> bool:
        """One float64 value per sample and recording time (a column of ``rec_scalars``)."""
        return self.dims == ("sample", "time")

    @property
    def fill(self) -> float:
        return float("nan") if self.scalar else 0


@dataclass(frozen=True)
class Observable:
    """A name ``plan_ensemble(observables=...)`` takes: the ``arrays`` a run stores for it
    (none for a derived one), the ``lattices`` it is defined on, and for a derived observable
    the one it is computed from (``requires``)."""

    name: str
    description: str
    arrays: tuple[Array, ...]
    lattices: tuple[str, ...] = LATTICE_KINDS
    requires: str | None = None


def _scalar(name: str, description: str, unit: str, rule: Rule, **kw) -> Observable:
    def source(rec: RecordingBuffers, m: int) -> np.ndarray:
        return rec.rec_scalars[:m, :, scalar_column(name)]

    arr = Array(name, np.float64, ("sample", "time"), description, unit, rule, source)
    return Observable(name, description, (arr,), **kw)


OBSERVABLES: tuple[Observable, ...] = (
    _scalar("avrho", "mean density off the band", "1", check_density),
    _scalar("band_density", "mean density on the band", "1", check_density),
    _scalar(
        "hamming",
        "normalised Hamming distance d / Lx between consecutive bands",
        "1",
        check_hamming,
    ),
    _scalar(
        "width",
        "band width (standard deviation of the band's row)",
        "rows",
        check_width,
        lattices=_PLANE,
    ),
    Observable(
        "activity",
        "passes of the band through each row of column x0",
        (
            Array(
                "activity",
                np.int64,
                ("sample", "time", "row"),
                "passes of the band through each row of column x0",
                "count",
                check_activity,
                lambda rec, m: rec.rec_act[:m],
            ),
        ),
        lattices=_PLANE,
    ),
    Observable(
        "sigma_cum",
        "cumulative activity over the rows of column x0 (computed from activity)",
        (),
        lattices=_PLANE,
        requires="activity",
    ),
    Observable(
        "snapshots",
        "density field and band at the snapshot times",
        (
            Array(
                "snapshots",
                np.float64,
                ("snapshot_sample", "snapshot_time", "row", "column"),
                "density field",
                "1",
                check_snapshot,
                lambda rec, m: rec.snap_fields[:m].transpose(0, 1, 3, 2),
            ),
            Array(
                "snapshot_bands",
                np.int64,
                ("snapshot_sample", "snapshot_time", "column"),
                "band row in each column",
                "row",
                check_band_rows,
                lambda rec, m: rec.snap_bands[:m],
            ),
        ),
        lattices=_PLANE,
    ),
    Observable(
        "hamming_hist",
        "counts of Hamming distance d per window of time",
        (
            Array(
                "hamming_hist",
                np.int64,
                ("sample", "window", "distance"),
                "counts of Hamming distance d per window of time",
                "count",
                check_hamming_hist,
                lambda rec, m: rec.hist[:m],
            ),
        ),
    ),
)

OBSERVABLE = {o.name: o for o in OBSERVABLES}
#: Every output array, by name, in registry order.
ARRAYS = {a.name: a for o in OBSERVABLES for a in o.arrays}
#: The scalar observables, in the order of their columns of ``rec_scalars``.
SCALARS = tuple(a.name for a in ARRAYS.values() if a.scalar)
N_REC_SCALARS = len(SCALARS)
#: The names ``plan_ensemble`` takes.
NAMES = tuple(o.name for o in OBSERVABLES)
#: What a run records unless told otherwise.
DEFAULT_OBSERVABLES = ("avrho", "band_density", "hamming")


def scalar_column(name: str) -> int:
    """The column of scalar ``name`` in ``rec_scalars``."""
    return SCALARS.index(name)


def defined_on(lattice: str) -> tuple[str, ...]:
    """The observables defined on ``lattice``, in registry order."""
    return tuple(o.name for o in OBSERVABLES if lattice in o.lattices)


def array_shape(arr: Array, sizes: dict[str, int]) -> tuple[int, ...]:
    """The shape of ``arr`` for the dimension sizes ``sizes`` (``DIMENSIONS`` -> int)."""
    return tuple(sizes[d] for d in arr.dims)


def buffer_shape(buf: Buffer, on: bool, sizes: dict[str, int]) -> tuple[int, ...]:
    """The shape of kernel buffer ``buf`` for the sizes ``sizes`` (``n``, ``T``, ``S``,
    ``W``, ``Lx``, ``Ly``), recorded (``on``) or not."""
    s = dict(sizes)
    s.update({"K": N_REC_SCALARS, "0": 0, "Lx+1": s["Lx"] + 1, "W-1": max(s["W"] - 1, 0)})
    s["nS"] = s["n"] if s["S"] else 0
    return tuple(s[d] for d in (buf.on if on else buf.off))
