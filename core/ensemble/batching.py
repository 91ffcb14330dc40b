"""What the in-process runner, the Dask runner and the sweep share: thread caps, progress bars,
batch sizes, the assembly of batches into one result."""

from __future__ import annotations

import contextlib
import datetime as _dt
import sys

import numba
import numpy as np

from .._version import __version__
from ..tuning import BATCH_BYTES
from .plan import EnsemblePlan, check_count
from .result import EnsembleResult


@contextlib.contextmanager
def numba_threads(threads: int | None):
    """Run the block with numba capped at ``threads`` threads (None: as it is)."""
    if threads is None:
        yield
        return
    old = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        yield
    finally:
        numba.set_num_threads(old)


def progress_bar(total: int, enabled: bool, desc: str):
    """A tqdm bar on stderr counting ``total`` steps, or a context giving None if disabled."""
    if not enabled:
        return contextlib.nullcontext(None)
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="step", unit_scale=True, file=sys.stderr)


def max_threads() -> int:
    """The most threads numba may use (``NUMBA_NUM_THREADS``)."""
    # numba.config sets its NUMBA_* attributes at import, from the environment: no stub has them
    return int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]


def check_threads(threads) -> int | None:
    """``threads`` (None or a whole number in ``[1, max_threads()]``), or a ValueError."""
    if threads is None:
        return None
    threads = check_count(threads, "threads", 1)
    if threads > max_threads():
        raise ValueError(
            f"threads must be <= {max_threads()} (the cores numba may use), got {threads}"
        )
    return threads


def default_batch_size(plan: EnsemblePlan, n_threads: int, room: int | None = None) -> int:
    """Samples per batch: about ``BATCH_BYTES`` of lattices, at least one per thread, and
    within half of ``room`` bytes (the available memory, when given) even if that means fewer."""
    c = plan.config
    per_sample = c.lx * c.ly * (np.dtype(c.dtype).itemsize + 1) + 64 * c.lx
    bs = min(plan.samples, max(n_threads, BATCH_BYTES // per_sample))
    if room is not None:
        bs = min(bs, max(1, room // 2 // per_sample))
    return bs


def merge(data: dict[str, np.ndarray], part: dict[str, np.ndarray], lo: int) -> None:
    """Copy a batch's observables (samples ``lo:...``) into the whole ensemble's ``data``."""
    for k, v in part.items():
        data[k][lo : lo + v.shape[0]] = v


def make_result(plan: EnsemblePlan, data, command: str, n_threads: int) -> EnsembleResult:
    """The ``EnsembleResult`` of ``plan`` from its assembled ``data``, with its provenance."""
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
