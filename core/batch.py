"""State of N independent lattices, stepped together by one kernel call.

``ShearModel`` (N = 1), ``run_ensemble`` (N = a batch of samples) and the vector environment
(N = ``num_envs``) all hold one of these; there is one way to advance the model.
"""

from __future__ import annotations

import numpy as np

from . import kernels as K
from . import observables as OBS
from .config import ModelConfig
from .stencils import STENCIL_OF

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
        rec_times = np.ascontiguousarray(times, np.int64)
        snap_times = np.ascontiguousarray(snapshot_times, np.int64)
        win_edges = np.ascontiguousarray(hamming_windows, np.int64)
        self.want_width = bool(width)
        self.x0 = int(x0)
        sizes = {
            "n": n,
            "T": rec_times.size,
            "S": snap_times.size,
            "W": win_edges.size,
            "Lx": config.lx,
            "Ly": config.ly,
        }
        given = {"rec_times": rec_times, "snap_times": snap_times, "win_edges": win_edges}
        on = {"act": bool(activity), "rec_act": bool(activity), "hist": win_edges.size > 1}
        arrays: dict[str, np.ndarray] = {}
        for b in OBS.BUFFERS:
            if b.role == "input":
                arrays[b.name] = given[b.name]
                continue
            shape = OBS.buffer_shape(b, on.get(b.name, True), sizes)
            if b.fill == "nan":
                arrays[b.name] = np.full(shape, np.nan, b.dtype)
            elif b.fill == "empty":  # pages of samples that record nothing are never touched
                arrays[b.name] = np.empty(shape, b.dtype)
            else:
                arrays[b.name] = np.zeros(shape, b.dtype)
        arrays["snap_ptr"][snapshot_samples:] = snap_times.size  # these record no snapshot
        # the kernels' argument (updated in place, never replaced); each buffer is also an
        # attribute of the same name
        self.buffers = OBS.RecordingBuffers(**arrays)

    def __getattr__(self, name: str) -> np.ndarray:
        """The buffer ``name`` of ``buffers`` (``rec.rec_scalars``, ``rec.hist``, ...)."""
        if name in OBS.RecordingBuffers._fields and "buffers" in self.__dict__:
            return getattr(self.__dict__["buffers"], name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @classmethod
    def none(cls, n: int, config: ModelConfig) -> Recording:
        return cls(n, config)


class BatchState:
    """Fields, bands and running totals of ``n`` lattices sharing one ``ModelConfig``.

    Quantised dtypes store the integer ``k`` of the density ``k / levels``; every public
    quantity (``avrho``, ``public_field``, the records) is converted back to densities.
    """

    def __init__(self, config: ModelConfig, n: int) -> None:
        self.config = config
        self.n = n
        lx, ly = config.lx, config.ly
        self.dtype = np.dtype(config.dtype)
        self.levels = config.levels
        self.inv = 1.0 / self.levels if self.levels else 1.0  # grid units to densities
        self.fields = np.zeros((n, lx, ly), self.dtype)
        self.bands = np.zeros((n, lx), np.int64)
        self.prevs = np.zeros((n, lx), np.int64)
        self.costs = np.zeros(n, np.float64)  # band sums, in grid units for quantised dtypes
        self.totals = np.zeros((n, 2), np.float64)  # compensated running sum of each field
        self.ts = np.zeros(n, np.int64)
        self.hams = np.full(n, -1, np.int64)  # -1: undefined (t = 0)
        self.bp = np.zeros((n, lx, ly), np.int8)
        self.hier = config.lattice == "hierarchical"
        # the hierarchical search keeps one level of partial sums: 4**(n-1) of them
        self.acc = np.zeros(
            (n, 2, max(1, lx * ly // 4) if self.hier else ly), config.accumulator_dtype()
        )
        self.stencil = STENCIL_OF[config.lattice]
        self.periodic = config.boundary == "periodic"
        self.params = np.zeros(K.N_PARAMS, np.int64)
        self.params[K.P_STENCIL] = self.stencil
        self.params[K.P_PERIODIC] = self.periodic
        self.params[K.P_LEVELS] = self.levels
        self.params[K.P_SEARCH] = K.SEARCH_WINDOW if config.search == "window" else K.SEARCH_EXACT
        self.params[K.P_WINDOW] = config.window
        self.params[K.P_EXACT_EVERY] = config.exact_every
        self._none = Recording.none(n, config)
        # the kernels' argument: the arrays above in ``core.kernels.STATE_ARRAYS`` order (updated
        # in place, never replaced)
        self.lattices = tuple(getattr(self, k) for k in K.STATE_ARRAYS)

    def draw(self, u: np.ndarray, a: float, b: float) -> np.ndarray:
        """Values of ``U[a, b]`` in the field's dtype from uniforms ``u`` in [0, 1).

        The same arithmetic as the kernel's refresh (so a trajectory does not depend on where
        a draw happens): ``a + (b - a) * u`` rounded to the dtype, or on a quantised grid
        ``ka + floor(u * (kb - ka + 1))`` capped at ``kb``.
        """
        if self.levels:
            ka, kb = self.config.to_grid(a, b)
            q = ka + np.floor(u * (kb - ka + 1.0))
            return np.minimum(q, kb).astype(self.dtype)
        return (a + (b - a) * u).astype(self.dtype)

    def reset(self, i: int, rng: np.random.Generator, rho_init: float | None = None) -> None:
        """Draw sample ``i``'s initial field ``U[rho_init, 1]`` (row-major over ``(Ly, Lx)``).

        ``rho_init``: this call's lower bound in [0, 1] instead of ``config.rho_init`` (the
        same draw as a config with that value; the caller validates it).
        """
        c = self.config
        lo = c.rho_init if rho_init is None else float(rho_init)
        self.set_field(i, self.draw(rng.random(c.shape), lo, 1.0))

    def set_field(self, i: int, public: np.ndarray) -> None:
        """Replace sample ``i``'s field by ``public`` (``config.shape``, in the field's own
        units: densities, or grid integers ``k`` for quantised dtypes); restart its time."""
        f = self.fields[i]
        if self.hier:
            f.reshape(-1)[:] = public
            K.dp_hier(f.reshape(-1), self.bp[i].reshape(-1), self.acc[i, 0], self.bands[i])
        else:
            f[:] = public.T
            K.dp_band(f, self.stencil, self.periodic, self.bp[i], self.acc[i], self.bands[i])
        self.totals[i] = K.field_sum(f)
        self.ts[i] = 0
        self.hams[i] = -1
        self.costs[i] = K.band_sum(f.reshape(-1), self.bands[i], self.config.ly, self.hier)

    def ranges(self, ranges) -> np.ndarray:
        """Refresh ranges (one ``(a, b)``, or an ``(n, 2)`` array) as the kernel's
        ``(n, 1, 2)`` array, in grid units for quantised dtypes."""
        ab = np.empty((self.n, 1, 2), np.float64)
        ab[:, 0, :] = ranges
        if self.levels:  # vectorised ModelConfig.to_grid
            m = float(self.levels)
            ka, kb = np.ceil(ab[:, 0, 0] * m), np.floor(ab[:, 0, 1] * m)
            empty = ka > kb
            mid = np.rint(0.5 * (ab[:, 0, 0] + ab[:, 0, 1]) * m)
            ab[:, 0, 0] = np.where(empty, mid, ka)
            ab[:, 0, 1] = np.where(empty, mid, kb)
        return ab

    def advance(
        self,
        nsteps: int,
        u: np.ndarray,
        ab: np.ndarray,
        rec: Recording | None = None,
        parallel: bool = True,
    ) -> None:
        """Advance every sample ``nsteps`` steps.

        ``u``: uniforms in [0, 1), shape ``(n, >= nsteps, Lx)``; ``ab``: refresh ranges from
        ``ranges()``, shape ``(n, 1, 2)`` (one per sample) or ``(n, nsteps, 2)`` (per step).
        """
        par = parallel and self.n > 1
        if rec is None:  # no Recording to unbox: the lean kernels
            unrecorded = K.advance_unrecorded_parallel if par else K.advance_unrecorded
            unrecorded(nsteps, self.lattices, u, ab, self.params)
            return
        kernel = K.advance_parallel if par else K.advance_serial
        params = self.params
        if rec.want_width or rec.act.shape[0]:
            params = params.copy()
            params[K.P_X0] = rec.x0
            params[K.P_WIDTH] = rec.want_width
        kernel(nsteps, self.lattices, u, ab, params, rec.buffers)

    def avrho(self, i: int) -> float:
        """Mean density off the current band (NaN when every element is on it, ``Ly = 1``)."""
        n_free = self.config.n_elements - self.config.lx
        t = self.totals[i]
        return float(K.avrho_of(t[0], t[1], self.costs[i], n_free, self.inv))

    def band_density(self, i: int) -> float:
        """Mean density on the current band."""
        return float(K.band_density_of(self.costs[i], self.config.lx, self.inv))

    def hamming(self, i: int) -> float:
        """Fraction of columns whose row changed in the last step (NaN at t = 0)."""
        return float(K.hamming_of(self.hams[i], self.config.lx))

    def public_field(self, i: int) -> np.ndarray:
        """Sample ``i``'s densities in ``config.shape``: a read-only view for float dtypes, a
        float64 copy ``k / levels`` for quantised ones."""
        v = self.fields[i].reshape(-1) if self.hier else self.fields[i].T
        if self.levels:
            return v / float(self.levels)
        v.flags.writeable = False
        return v
