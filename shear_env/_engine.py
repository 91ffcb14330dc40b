"""What the single env (N = 1) and the native vector env (N = num_envs) share.

``_Engine`` holds one ``core._batch.BatchState`` of N lattices and turns actions into refresh
ranges, one kernel call into rewards, and the state into observations and info arrays.
``_UniformStreams`` buffers each sub-env's uniforms so that one generator call feeds many steps
while every sub-env sees exactly the stream a single env would draw.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from core._batch import BatchState

from .params import EnvParams, refresh_from_action, reward

# Each sub-env's generator is asked for this many doubles at a time (whole rows of Lx).
_BUFFER_DOUBLES = 1024

BAND_RGB = (230, 40, 40)


@njit(cache=True)
def _fill_obs(fields, bands, unit, out):
    """``out[i, 0, y, x] = fields[i, x, y] / unit`` as float32; ``out[i, 1]`` marks the band.

    ``unit`` is 1.0, or ``levels`` for quantised fields (the same division as
    ``BatchState.public_field``).
    """
    n, lx, ly = fields.shape
    for i in range(n):
        f = fields[i]
        o = out[i, 0]
        for y in range(ly):
            for x in range(lx):
                o[y, x] = f[x, y] / unit
        if out.shape[1] > 1:
            ob = out[i, 1]
            for y in range(ly):
                for x in range(lx):
                    ob[y, x] = 0.0
            for x in range(lx):
                ob[bands[i, x], x] = 1.0


class _Engine:
    """N lattices of one ``EnvParams``, stepped by one kernel call."""

    def __init__(self, params: EnvParams, n: int, parallel: bool) -> None:
        self.params = params
        self.n = n
        self.parallel = parallel
        self.state = BatchState(params.model, n)
        self.lx, self.ly = params.lx, params.ly
        self.n_free = self.lx * (self.ly - 1)
        # Quantised dtypes keep grid integers: sums and costs are in units of 1 / levels.
        self.levels = self.state.levels
        self.unit = float(self.levels) if self.levels else 1.0
        self.u = np.zeros((n, 1, self.lx), np.float64)  # this step's uniforms, one row per env
        self.ab = self.state.ranges(params.model.refresh)  # (n, 1, 2); fixed in "paper" mode
        self._ranges = np.empty((n, 2), np.float64)

    def set_actions(self, x: np.ndarray) -> None:
        """Store the refresh ranges of checked actions ``x`` (float64, ``(n, 2)``)."""
        if self.params.action_mode != "paper":
            refresh_from_action(x, self.params.action_mode, out=self._ranges)
            self.ab = self.state.ranges(self._ranges)

    def _densities(self, v: np.ndarray) -> np.ndarray:
        """Sums in the field's units as densities (``BatchState.avrho``'s arithmetic)."""
        return v / self.levels if self.levels else v

    def off_band(self) -> np.ndarray:
        """Sum of each field off its current band, ``total - S(P*)``."""
        s = self.state
        return s.totals[:, 0] + s.totals[:, 1] - s.costs

    def advance(self) -> np.ndarray:
        """One step of every lattice with ``self.u`` and the stored ranges; the rewards."""
        before = self.off_band()
        self.state.advance(1, self.u, self.ab, parallel=self.parallel)
        compaction = self._densities((self.off_band() - before) / self.lx)
        stress = self._densities(self.state.costs / self.lx)
        return reward(self.params, compaction, stress)

    def observe(self) -> np.ndarray:
        """A fresh float32 ``(n, C, Ly, Lx)`` observation of every lattice."""
        out = np.empty((self.n, self.params.n_channels, self.ly, self.lx), np.float32)
        _fill_obs(self.state.fields, self.state.bands, self.unit, out)
        return out

    def stats(self) -> dict[str, np.ndarray]:
        """The info quantities of every lattice as fresh arrays (see the env's docstring)."""
        s = self.state
        h = s.hams
        return {
            "t": s.ts.copy(),
            "band": s.bands.copy(),
            "band_density": self._densities(s.costs / self.lx),
            "avrho": self._densities((s.totals[:, 0] + s.totals[:, 1] - s.costs) / self.n_free),
            "hamming": np.where(h >= 0, h / self.lx, np.nan),
        }

    def rgb(self, i: int, scale: int) -> np.ndarray:
        """Lattice ``i`` as a uint8 ``(Ly*scale, Lx*scale, 3)`` image, band in red."""
        rho = self.state.public_field(i)
        grey = np.clip(np.rint(255.0 * rho), 0, 255).astype(np.uint8)
        img = np.repeat(grey[:, :, None], 3, axis=2)
        img[self.state.bands[i], np.arange(self.lx)] = BAND_RGB
        return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)


class _StreamView:
    """Sub-env ``i``'s stream with the ``.random(size)`` that ``BatchState.reset`` calls."""

    def __init__(self, streams: _UniformStreams, i: int) -> None:
        self.streams = streams
        self.i = i

    def random(self, size) -> np.ndarray:
        size = (size,) if np.isscalar(size) else tuple(size)
        total = int(np.prod(size))
        lx = self.streams.lx
        if total % lx:
            raise ValueError(f"uniform streams hand out whole rows of {lx}, asked for {size}")
        return self.streams.take_rows(self.i, total // lx).reshape(size)


class _UniformStreams:
    """Per-sub-env uniform streams, read in rows of ``Lx`` from a buffer of ``rows`` rows.

    Row ``k`` of sub-env ``i``'s stream is what the ``k``-th call ``gen.random(Lx)`` of its
    generator returns (``Generator.random(shape)`` fills row-major from the same doubles), so a
    sub-env here sees exactly the numbers of a single env drawing straight from ``gen``.
    """

    def __init__(self, n: int, lx: int) -> None:
        self.n = n
        self.lx = lx
        self.rows = max(1, _BUFFER_DOUBLES // lx)
        self.buf = np.zeros((n, self.rows, lx), np.float64)
        self.ptr = np.full(n, self.rows, np.int64)  # next unread row; == rows: empty
        self.gens: list[np.random.Generator | None] = [None] * n
        self._ar = np.arange(n)

    def seed(self, i: int, gen: np.random.Generator) -> None:
        """Give sub-env ``i`` a new generator; what was buffered from the old one is dropped."""
        self.gens[i] = gen
        self.ptr[i] = self.rows

    def view(self, i: int) -> _StreamView:
        return _StreamView(self, i)

    def _refill(self, i: int) -> None:
        self.gens[i].random(out=self.buf[i])
        self.ptr[i] = 0

    def take_rows(self, i: int, m: int) -> np.ndarray:
        """The next ``m`` rows of sub-env ``i``'s stream, ``(m, Lx)``."""
        out = np.empty((m, self.lx), np.float64)
        done = 0
        while done < m:
            if self.ptr[i] >= self.rows:
                self._refill(i)
            p = int(self.ptr[i])
            k = min(m - done, self.rows - p)
            out[done : done + k] = self.buf[i, p : p + k]
            self.ptr[i] = p + k
            done += k
        return out

    def next_rows(self, out: np.ndarray, skip: np.ndarray | None = None) -> None:
        """Write every sub-env's next row into ``out[:, 0, :]``; ``skip``: envs that draw none."""
        empty = self.ptr >= self.rows
        if skip is not None:
            empty &= ~skip
        for i in np.flatnonzero(empty):
            self._refill(i)
        if skip is None:
            out[:, 0, :] = self.buf[self._ar, self.ptr]
            self.ptr += 1
        else:
            take = ~skip
            out[take, 0, :] = self.buf[self._ar[take], self.ptr[take]]
            self.ptr[take] += 1
