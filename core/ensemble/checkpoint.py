"""The checkpoint format and the validation of everything read back from disk."""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .. import kernels as K
from .. import observables as OBS
from ..config import ModelConfig
from .plan import EnsemblePlan, plan_ensemble
from .storage import check_path, read_meta


def check_checkpoint_every(checkpoint_every):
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


def read_checkpoint_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The validated metadata of a checkpoint, read without its arrays: ``plan`` (a dict),
    ``batch_size``, ``next_lo``, ``current``, ``command``, ``checkpoint_every`` (None when the
    writer no longer checkpointed) and ``info`` (``run_ensemble``'s ``checkpoint_info``)."""
    path = check_path(path, "checkpoint")
    meta = read_meta(path, CHECKPOINT_FORMAT, "checkpoint")
    chk = Check(f"{path}: checkpoint")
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
        meta["checkpoint_every"] = check_checkpoint_every(meta["checkpoint_every"])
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


# --- validation of what comes back from disk ------------------------------------------------
class Check:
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


def plan_from_dict(d, chk: Check) -> EnsemblePlan:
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


def rng_from_state(st, chk: Check, field: str) -> np.random.Generator:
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


def check_data(plan, data, lo: int, hi: int, finished: int, chk: Check, prefix: str) -> None:
    """Observables of samples ``lo:hi`` in the ``data_layout`` (names, shapes and dtypes
    exactly): samples before ``finished`` are complete (each array's rule of
    ``core.observables``: values in range, counts that sum to the recording times), the
    others untouched (NaN scalars, zero counts)."""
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
    f = min(max(0, finished - lo), hi - lo)
    times = np.asarray(plan.times, np.int64)
    for k in layout:
        a, name, spec = data[k], prefix + k, OBS.ARRAYS[k]
        g = min(f, a.shape[0])  # snapshots are kept for the first samples only
        spec.rule(a[:g], times, OBS.CheckContext(chk, plan, name))
        if spec.scalar:
            if not np.all(np.isnan(a[g:])):
                chk.fail(name, f"samples {lo + g}..{hi - 1} are not finished: must be NaN")
        else:
            chk.equal(a[g:], 0, name, "unfinished samples must be zero")


def check_batch(plan, lo, hi, done, started, A, chk: Check) -> None:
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
        OBS.check_band_path(A[k], c, chk, f"state__{k}")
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
    ctx = OBS.CheckContext(chk, plan, "rec__rec_scalars")
    for name in OBS.SCALARS:  # the kernel computes every scalar but width at every record
        col = OBS.scalar_column(name)
        if name == "width" and "width" not in plan.observables:
            chk.equal(np.isnan(rs[:, :, col]), True, ctx.field, "width not kept")
        elif name != "avrho" or ly > 1:  # avrho is NaN without elements off the band
            OBS.ARRAYS[name].rule(rs[:, :rp, col], times[:rp], ctx)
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
            A["hist"].sum(axis=-1), OBS.window_counts(edges, done), "rec__hist", "bad step counts"
        )
    else:
        chk.equal(A["win_ptr"], 0, "rec__win_ptr", "must be 0 without hamming_hist")
