"""State of N independent lattices, stepped together by one kernel call.

``ShearModel`` (N = 1), ``run_ensemble`` (N = a batch of samples) and the vector environment
(N = ``num_envs``) all hold one of these; there is one way to advance the model.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import _kernels as K
from .config import ModelConfig

_EMPTY_I64 = np.zeros(0, np.int64)


def as_generator(seed) -> np.random.Generator:
    """A ``numpy.random.Generator`` from an int, a ``SeedSequence``, a Generator or None."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or isinstance(seed, np.random.SeedSequence):
        return np.random.default_rng(seed)
    if isinstance(seed, int | np.integer) and not isinstance(seed, bool) and seed >= 0:
        return np.random.default_rng(int(seed))
    raise ValueError(
        f"seed must be a non-negative int, a numpy SeedSequence, a numpy Generator or None; "
        f"got {seed!r}"
    )


def sample_seeds(seed: int | np.random.SeedSequence | None, samples: int):
    """The per-sample seeds of an ensemble: ``SeedSequence(seed).spawn(samples)``."""
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return root.spawn(samples)


class Recording:
    """Output buffers and pointers of the in-kernel observables for a batch of N samples."""

    def __init__(
        self,
        n: int,
        config: ModelConfig,
        times: np.ndarray = _EMPTY_I64,
        *,
        width: bool = False,
        activity: bool = False,
        x0: int = 0,
        snapshot_times: np.ndarray = _EMPTY_I64,
        snapshot_samples: int = 0,
        hamming_windows: np.ndarray = _EMPTY_I64,
    ) -> None:
        lx, ly = config.lx, config.ly
        self.rec_times = np.ascontiguousarray(times, np.int64)
        self.rec_ptr = np.zeros(n, np.int64)
        self.want_width = bool(width)
        self.rec_scalars = np.full((n, self.rec_times.size, K.N_REC_SCALARS), np.nan)
        self.x0 = int(x0)
        self.act = np.zeros((n, ly) if activity else (0, 0), np.int64)
        self.rec_act = np.zeros((n, self.rec_times.size, ly) if activity else (0, 0, 0), np.int64)
        self.snap_times = np.ascontiguousarray(snapshot_times, np.int64)
        ns = self.snap_times.size
        # np.empty: pages of samples that record no snapshot are never touched.
        self.snap_fields = np.empty((n if ns else 0, ns, lx, ly), np.float64)
        self.snap_bands = np.zeros((n if ns else 0, ns, lx), np.int64)
        self.snap_ptr = np.zeros(n, np.int64)
        self.snap_ptr[snapshot_samples:] = ns
        self.win_edges = np.ascontiguousarray(hamming_windows, np.int64)
        self.win_ptr = np.zeros(n, np.int64)
        nw = max(self.win_edges.size - 1, 0)
        self.hist = np.zeros((n, nw, lx + 1) if nw else (0, 0, 0), np.int64)

    @classmethod
    def none(cls, n: int, config: ModelConfig) -> Recording:
        return cls(n, config)

    def args(self) -> tuple:
        return (
            self.x0,
            self.act,
            self.rec_times,
            self.rec_ptr,
            self.want_width,
            self.rec_scalars,
            self.rec_act,
            self.snap_times,
            self.snap_ptr,
            self.snap_fields,
            self.snap_bands,
            self.win_edges,
            self.win_ptr,
            self.hist,
        )


class BatchState:
    """Fields, bands and running totals of ``n`` lattices sharing one ``ModelConfig``."""

    def __init__(self, config: ModelConfig, n: int) -> None:
        self.config = config
        self.n = n
        lx, ly = config.lx, config.ly
        self.dtype = np.dtype(config.dtype)
        self.stencil = K.SITE if config.lattice == "site" else K.TILTED
        self.periodic = config.boundary == "periodic"
        self.fields = np.zeros((n, lx, ly), self.dtype)
        self.bands = np.zeros((n, lx), np.int64)
        self.prevs = np.zeros((n, lx), np.int64)
        self.costs = np.zeros(n, np.float64)
        self.totals = np.zeros((n, 2), np.float64)  # compensated running sum of each field
        self.ts = np.zeros(n, np.int64)
        self.hams = np.full(n, -1, np.int64)  # -1: undefined (t = 0)
        self.bp = np.zeros((n, lx, ly), np.int8)
        self.acc = np.zeros((n, 2, ly), np.float64)
        self._none = Recording.none(n, config)

    def reset(self, i: int, rng: np.random.Generator) -> None:
        """Draw sample ``i``'s initial field ``U[rho_init, 1]`` (row-major over ``(Ly, Lx)``)."""
        c = self.config
        r0 = c.rho_init
        public = r0 + (1.0 - r0) * rng.random((c.ly, c.lx))
        self.set_field(i, public)

    def set_field(self, i: int, public: np.ndarray) -> None:
        """Replace sample ``i``'s field by ``public`` (shape ``(Ly, Lx)``) and restart its time."""
        self.fields[i] = public.T
        self.totals[i] = K.field_sum(self.fields[i])
        self.ts[i] = 0
        self.hams[i] = -1
        self.costs[i] = K.dp_band(
            self.fields[i], self.stencil, self.periodic, self.bp[i], self.acc[i], self.bands[i]
        )

    def advance(
        self,
        nsteps: int,
        u: np.ndarray,
        ab: np.ndarray,
        rec: Recording | None = None,
        parallel: bool = True,
    ) -> None:
        """Advance every sample ``nsteps`` steps.

        ``u``: uniforms in [0, 1), shape ``(n, nsteps, Lx)``; ``ab``: refresh ranges, shape
        ``(n, 1, 2)`` (one per sample) or ``(n, nsteps, 2)`` (one per step).
        """
        kernel = K.advance_parallel if parallel and self.n > 1 else K.advance_serial
        rec = self._none if rec is None else rec
        kernel(
            nsteps,
            self.fields,
            self.bands,
            self.prevs,
            self.costs,
            self.totals,
            self.ts,
            self.hams,
            u,
            ab,
            self.stencil,
            self.periodic,
            self.bp,
            self.acc,
            *rec.args(),
        )

    def avrho(self, i: int) -> float:
        """Mean density off the current band (NaN when every element is on it, ``Ly = 1``)."""
        n_free = self.config.n_elements - self.config.lx
        if n_free == 0:
            return float("nan")
        return float((self.totals[i, 0] + self.totals[i, 1] - self.costs[i]) / n_free)

    def public_field(self, i: int) -> np.ndarray:
        """Read-only ``(Ly, Lx)`` view of sample ``i``'s field."""
        v = self.fields[i].T
        v.flags.writeable = False
        return v


def refresh_array(n: int, ranges: Sequence[tuple[float, float]] | tuple[float, float]):
    """Refresh ranges as the kernel's ``(n, 1, 2)`` array."""
    ab = np.empty((n, 1, 2), np.float64)
    ab[:, 0, :] = ranges
    return ab
