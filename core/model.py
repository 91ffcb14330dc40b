"""The public model: ``minimal_band`` and the evolving ``ShearModel``."""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

from . import kernels as K
from .batch import BatchState, as_generator
from .config import (
    BOUNDARIES,
    LATTICES,
    MAX_STEPS,
    ModelConfig,
    check_choice,
    check_refresh,
    check_whole,
    format_bytes,
)
from .stencils import STENCIL_OF
from .tuning import UNIFORMS_PER_RUN_BLOCK


def check_density_array(rho, name: str = "rho", ndim: int = 2) -> np.ndarray:
    """Validate a public density array (``(Ly, Lx)``, or flat): finite and non-negative.

    A masked array is refused: the band search has no notion of a missing density, and
    ``np.asarray`` would silently drop the mask.
    """
    if isinstance(rho, np.ma.MaskedArray):
        raise ValueError(
            f"{name} must be a plain array, got a masked array (its mask would be ignored); "
            f"pass {name}.filled(value) with the density the masked elements should have"
        )
    arr = np.asarray(rho)
    if arr.ndim != ndim:
        want = "a 2-D array of shape (Ly, Lx)" if ndim == 2 else "a flat array of 4**n bonds"
        raise ValueError(f"{name} must be {want}, got {arr.ndim} dimensions")
    if arr.size == 0:
        raise ValueError(f"{name} must have Ly >= 1 and Lx >= 1, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    if np.any(arr < 0):
        raise ValueError(f"{name} must be non-negative (densities lie in [0, 1])")
    return arr


def minimal_band(
    rho, lattice: str = "site", boundary: str = "periodic"
) -> tuple[np.ndarray, float]:
    """The exact minimal spanning band of a density array.

    Args:
        rho: densities, shape ``(Ly, Lx)``, finite and non-negative.
        lattice: ``"site"`` (rows ``y-1, y, y+1`` in the next column) or ``"tilted"``
            (bond lattice; ``(x + y)`` even rises to ``{y, y+1}``, odd falls to ``{y-1, y}``).
        boundary: ``"periodic"`` (rows wrap) or ``"open"``.
            ``"hierarchical"``: ``rho`` is the flat array of ``4**n`` bonds of the diamond
            lattice of generation ``n`` (``boundary`` is then ignored).

    Returns:
        ``(ys, cost)``: ``ys[x]`` is the band's row in column ``x`` (int64, length ``Lx``) and
        ``cost = sum_x rho[ys[x], x]`` summed left to right in float64. Ties go to the band with
        the lexicographically smallest ``(ys[Lx-1], ..., ys[0])``. Hierarchical: ``ys`` holds
        the ``2**n`` bond indices of the band in increasing order (their order in series);
        ties go to branch one (the blocks ``A, B``).

    Densities above 1 are allowed; when every band's sum overflows float64 (``cost`` is
    ``inf``) a ``RuntimeWarning`` says so: the bands cannot be ranked and ``ys`` is the tie
    rule's choice. A masked array is a ``ValueError``.
    """
    check_choice(lattice, "lattice", LATTICES)
    check_choice(boundary, "boundary", BOUNDARIES)
    if lattice == "hierarchical":
        return _minimal_hier_band(rho)
    arr = check_density_array(rho)
    ly, lx = arr.shape
    if lattice == "tilted" and boundary == "periodic" and ly % 2:
        raise ValueError(f"a periodic tilted lattice needs an even number of rows Ly, got Ly={ly}")
    buf = np.ascontiguousarray(arr.T, dtype=np.float64)
    band = np.zeros(lx, np.int64)
    bp = np.zeros((lx, ly), np.int8)
    acc = np.zeros((2, ly), np.float64)
    stencil = STENCIL_OF[lattice]  # site or tilted (checked above)
    cost = float(K.dp_band(buf, stencil, boundary == "periodic", bp, acc, band))
    return band, _warn_if_overflow(cost)


def _warn_if_overflow(cost: float) -> float:
    if not np.isfinite(cost):
        warnings.warn(
            "every band's density sum overflows float64 to inf, so the bands cannot be ranked; "
            "the band returned is the tie rule's choice (rescale rho, e.g. divide it by its "
            "maximum)",
            RuntimeWarning,
            stacklevel=3,
        )
    return cost


def _minimal_hier_band(rho) -> tuple[np.ndarray, float]:
    arr = check_density_array(rho, ndim=1)
    n = int(round(np.log(arr.size) / np.log(4)))
    if 4**n != arr.size:
        raise ValueError(
            f"a hierarchical lattice has 4**n bonds (1, 4, 16, 64, ...), got {arr.size}"
        )
    flat = np.ascontiguousarray(arr, dtype=np.float64)
    band = np.zeros(2**n, np.int64)
    K.dp_hier(flat, np.zeros(arr.size, np.int8), np.zeros(max(1, arr.size // 4)), band)
    return band, _warn_if_overflow(K.band_sum(flat, band, 1, True))


class StepRecord(NamedTuple):
    """Observables of one step, describing the band *before* its refresh."""

    t: int
    band: np.ndarray
    band_density: float
    avrho: float
    hamming: float  # normalised d / Lx; NaN at t = 0


class ShearModel:
    """The evolving density field of one lattice.

    ``rho`` is the field after ``t`` refreshes (a read-only ``(Ly, Lx)`` view; flat ``(4**n,)``
    for the hierarchical lattice) and ``band`` the minimal band ``P*_t`` on it. ``step()``
    records the observables of time ``t``, redraws the band's densities from ``U[a, b]`` and
    finds ``P*_{t+1}``.

    Randomness: one ``numpy.random.Generator`` (from ``seed``): the initial field takes
    ``Ly * Lx`` uniforms in row-major ``(Ly, Lx)`` order (hierarchical: ``4**n`` in bond order),
    then each step takes ``Lx`` uniforms, one per band element in order. ``seed`` may be an
    int, a ``SeedSequence``, a ``Generator`` or None.

    A lattice that does not fit the available memory is a ``ValueError`` naming ``lx`` and
    ``ly``, raised before anything is allocated.
    """

    def __init__(self, config: ModelConfig | None = None, seed=None) -> None:
        if config is None:
            config = ModelConfig()
        if not isinstance(config, ModelConfig):
            raise ValueError(f"config must be a core.ModelConfig, got {type(config).__name__}")
        self.config = config
        self.rng = as_generator(seed)
        config.check_memory(1)
        try:
            self._state = BatchState(config, 1)
            self._state.reset(0, self.rng)
        except MemoryError:  # a limit the estimate cannot see (ulimit -v, overcommit)
            raise ValueError(
                f"a {config.ly} x {config.lx} lattice (lx={config.lx}, ly={config.ly}, "
                f"dtype={config.dtype}) needs about {format_bytes(config.state_bytes(1))} of "
                f"memory, which could not be allocated; reduce lx or ly"
            ) from None
        self._ab = self._state.ranges(config.refresh)

    # --- state -------------------------------------------------------------------------------
    @property
    def rho(self) -> np.ndarray:
        """The density field, a read-only ``(Ly, Lx)`` view (copy it to keep it)."""
        return self._state.public_field(0)

    @property
    def band(self) -> np.ndarray:
        """The current minimal band ``P*_t`` (a copy)."""
        return self._state.bands[0].copy()

    @property
    def t(self) -> int:
        return int(self._state.ts[0])

    @property
    def band_density(self) -> float:
        """The mean density on the current band."""
        return self._state.band_density(0)

    @property
    def avrho(self) -> float:
        """The mean density off the band (``core.kernels.avrho_of``: clamped to [0, 1], as the
        compensated sum's last rounding reads 1.0000000000000002 on a field of ones)."""
        return self._state.avrho(0)

    @property
    def hamming(self) -> float:
        """The fraction of columns whose band row changed in the last step (NaN at t = 0)."""
        return self._state.hamming(0)

    # --- dynamics ----------------------------------------------------------------------------
    def _ranges(self, refresh) -> np.ndarray:
        if refresh is None:
            return self._ab
        return self._state.ranges(check_refresh(refresh))

    def step(self, refresh: tuple[float, float] | None = None) -> StepRecord:
        """One time step; ``refresh=(a, b)`` overrides the config's range for this step only."""
        ab = self._ranges(refresh)
        s = self._state
        record = StepRecord(
            int(s.ts[0]), s.bands[0].copy(), s.band_density(0), s.avrho(0), s.hamming(0)
        )
        u = self.rng.random((1, 1, self.config.lx))
        self._state.advance(1, u, ab, parallel=False)
        return record

    def run(self, nsteps: int, refresh: tuple[float, float] | None = None) -> ShearModel:
        """Advance ``nsteps`` steps without per-step records (the same trajectory as ``step``).

        ``nsteps`` is a whole number >= 0 with ``t + nsteps <= 2**62`` (the int64 clock).
        """
        left = check_whole(nsteps, "nsteps", 0, MAX_STEPS)
        if self.t + left > MAX_STEPS:
            raise ValueError(
                f"t + nsteps must be <= 2**62 (the int64 clock), got t={self.t}, nsteps={left}"
            )
        ab = self._ranges(refresh)
        block = max(1, UNIFORMS_PER_RUN_BLOCK // self.config.lx)
        while left:
            k = min(left, block)
            self._state.advance(k, self.rng.random((1, k, self.config.lx)), ab, parallel=False)
            left -= k
        return self

    def __repr__(self) -> str:
        return f"ShearModel({self.config!r}, t={self.t})"
