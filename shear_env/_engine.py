"""What the single env (N = 1) and the native vector env (N = num_envs) share.

``_Engine`` holds one ``core.batch.BatchState`` of N lattices and turns actions into refresh
ranges, one kernel call into rewards, and the state into observations and info arrays.
``_UniformStreams`` buffers each sub-env's uniforms so that one generator call feeds many steps
while every sub-env sees exactly the stream a single env would draw.
"""

from __future__ import annotations

import math
import time
from typing import Literal, overload

import numpy as np

from core.batch import BatchState
from core.tuning import ENV_BUFFER_DOUBLES, ENV_PARALLEL_OBSERVE

from . import _kernels as KK
from .params import EnvParams, not_finite_error

BAND_RGB = (230, 40, 40)
# a batched reset draws the uniforms of at most this many doubles' worth of lattices (16 MiB)
# before each kernel call
RESET_CHUNK_DOUBLES = 1 << 21


class _ParallelChooser:
    """``parallel="auto"``: step on all cores or on one, whichever is faster right now.

    A parallel step waits for its slowest thread; on a machine whose cores are busy (other
    processes, or torch's threads in the same one) that can cost a scheduler time slice, tens
    of times a serial step, while on an idle machine the parallel step is the faster. Both give
    identical numbers, so the choice is free. The current mode's last ``window`` step times are
    kept; now and then ``probe`` steps run in the other mode, which takes over if its best
    probe step (the first may pay for waking threads) beats the current median. A losing probe
    doubles the gap to the next one (``base`` up to ``cap`` steps), so a much slower mode costs
    next to nothing; when the current median doubles, a probe comes early (at most one per
    ``base`` steps).
    """

    def __init__(self, base: int = 256, cap: int = 32768, probe: int = 3, window: int = 16):
        self.base, self.cap, self.probe, self.window = base, cap, probe, window
        self.mode = True
        self.k = 0
        self.every = base
        self.next_probe = window  # first compare once the parallel mode has a median
        self.last_probe = 0
        self.recent: list[float] = []
        self.probed: list[float] = []
        self.ref = np.inf  # the current mode's median when last compared

    def pick(self) -> bool:
        return self.mode if self.k < self.next_probe else not self.mode

    def record(self, mode: bool, seconds: float) -> None:
        self.k += 1
        if mode == self.mode:
            self.recent = [*self.recent[1 - self.window :], seconds]
            if len(self.recent) == self.window:
                typical = float(np.median(self.recent))
                if self.ref == np.inf:
                    self.ref = typical
                elif typical > 2.0 * self.ref:  # conditions changed: compare again soon
                    soon = max(self.k, self.last_probe + self.base)
                    self.next_probe = min(self.next_probe, soon)
            return
        self.probed.append(seconds)
        if len(self.probed) < self.probe:
            return
        typical = float(np.median(self.recent)) if self.recent else np.inf
        if min(self.probed[1:] or self.probed) < typical:
            self.mode, self.recent, self.every, self.ref = mode, [], self.base, np.inf
        else:
            self.every, self.ref = min(2 * self.every, self.cap), typical
        self.probed = []
        self.last_probe = self.k
        self.next_probe = self.k + self.every


def widen_ranges(ranges: np.ndarray, width: float) -> None:
    """Widen every refresh range ``(a, b)`` (rows of ``ranges``, in place) narrower than
    ``width`` to exactly that width, centred on ``(a + b) / 2`` and shifted inside [0, 1]:
    ``a' = clip((a + b) / 2 - width / 2, 0, 1 - width)``, ``b' = a' + width``."""
    a, b = ranges[:, 0], ranges[:, 1]
    narrow = b - a < width
    lo = np.clip(0.5 * (a + b) - 0.5 * width, 0.0, 1.0 - width)
    ranges[:, 0] = np.where(narrow, lo, a)
    ranges[:, 1] = np.where(narrow, np.minimum(lo + width, 1.0), b)


class _Engine:
    """N lattices of one ``EnvParams``, stepped by one kernel call."""

    def __init__(self, params: EnvParams, n: int, parallel: bool | str) -> None:
        self.params = params
        self.n = n
        auto = isinstance(parallel, str)  # "auto"
        self.chooser = _ParallelChooser() if auto and n > 1 else None
        self.parallel = (auto or bool(parallel)) and n > 1  # the mode of the current step
        self._t0 = 0.0
        self.state = BatchState(params.model, n)
        self.lx, self.ly = params.lx, params.ly
        self.levels = self.state.levels  # quantised dtypes keep grid integers k = rho * levels
        self.u = np.zeros((n, 1, self.lx), np.float64)  # this step's uniforms, one row per env
        self.ab = self.state.ranges(params.model.refresh)  # (n, 1, 2); fixed in "paper" mode
        self._mode = KK.ENDPOINTS if params.action_mode == "endpoints" else KK.CENTER_WIDTH
        if params.task == "stress_limit":
            self._task = (KK.STRESS_LIMIT, float(params.stress_limit), float(params.stress_penalty))
        else:
            self._task = (KK.SHEAR_WORK, 0.0, float(params.work_cost))
        self._off = np.zeros(n, np.float64)  # mass off each band at the last observe()
        self._no_rewards = np.zeros(0, np.float64)
        # ShearBand-v1's stochastic_refresh: narrower action ranges are widened to this width
        self.min_width = 0.0

    def set_actions(self, x: np.ndarray) -> None:
        """Store the refresh ranges of shape-checked actions ``x`` (float64, ``(n, 2)``)."""
        if self.params.action_mode == "paper":
            return
        ranges = self.ab[:, 0, :] if not self.levels else np.empty((self.n, 2))
        bad = KK.map_actions(x, self._mode, ranges)
        if bad >= 0:
            raise not_finite_error(x, bad, vector=self.n > 1 or x.shape[0] > 1)
        if self.min_width > 0.0:
            widen_ranges(ranges, self.min_width)
        if self.levels:  # to grid units, as the kernel wants them
            self.ab = self.state.ranges(ranges)

    def advance(self) -> None:
        """One step of every lattice with ``self.u`` and the stored ranges."""
        if self.chooser is not None:
            self.parallel = self.chooser.pick()
            self._t0 = time.perf_counter()
        self.state.advance(1, self.u, self.ab, parallel=self.parallel)

    @overload
    def observe(
        self, rewards: Literal[True], record: bool = True
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]: ...
    @overload
    def observe(
        self, rewards: bool, record: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, dict[str, np.ndarray]]: ...
    def observe(
        self, rewards: bool, record: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, dict[str, np.ndarray]]:
        """Fresh observations ``(n, C, Ly, Lx)`` float32, the rewards since the last call (if
        ``rewards``) and the info arrays (see the env's docstring). ``record=False``: the
        caller does more parallel work and calls ``record_step()`` after it."""
        s = self.state
        n = self.n
        obs = np.empty((n, self.params.n_channels, self.ly, self.lx), np.float32)
        r = np.empty(n, np.float64) if rewards else self._no_rewards
        bd, av, hm = np.empty(n), np.empty(n), np.empty(n)
        par = self.parallel and n >= ENV_PARALLEL_OBSERVE
        kernel = KK.observe_parallel if par else KK.observe_serial
        kernel(s.lattices, self.levels, self._task, (self._off, r, bd, av, hm, obs))
        if rewards and record:
            self.record_step()
        stats = {"t": s.ts.copy(), "band": s.bands.copy(), "band_density": bd, "avrho": av}
        stats["hamming"] = hm
        return obs, (r if rewards else None), stats

    def record_step(self) -> None:
        """Give ``parallel="auto"`` the time of the step's parallelisable part."""
        if self.chooser is not None:
            self.chooser.record(self.parallel, time.perf_counter() - self._t0)

    def start_many(self, idx: np.ndarray, streams: _UniformStreams, lo: np.ndarray) -> None:
        """New episodes of the lattices ``idx`` (int64), lattice ``idx[k]`` drawn ``U[lo[k],
        1]`` from its stream: what ``BatchState.reset`` does one lattice at a time (the same
        numbers, bit for bit), with the draws in one generator call per lattice and the fields,
        bands and sums of many lattices in one kernel call (``_kernels.reset_fields``)."""
        s = self.state
        cfg = s.config
        ly, lx = cfg.ly, cfg.lx
        per = max(1, RESET_CHUNK_DOUBLES // (ly * lx))  # lattices per kernel call
        for a in range(0, len(idx), per):
            sub = np.ascontiguousarray(idx[a : a + per])
            u = np.empty((sub.size, ly, lx), np.float64)
            for j, i in enumerate(sub):
                streams.fill_rows(int(i), u[j])
            lows = np.ascontiguousarray(lo[a : a + per], np.float64)
            if self.levels:  # config.to_grid(lo, 1.0), lattice by lattice
                grid = np.array([cfg.to_grid(float(x), 1.0) for x in lows], np.float64)
                ka, kb = np.ascontiguousarray(grid[:, 0]), np.ascontiguousarray(grid[:, 1])
            else:
                ka = kb = lows
            par = self.parallel and sub.size >= ENV_PARALLEL_OBSERVE
            kernel = KK.reset_parallel if par else KK.reset_serial
            kernel(s.lattices, s.stencil, s.periodic, self.levels, sub, u, lows, ka, kb)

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
        size = (int(size),) if isinstance(size, int | np.integer) else tuple(size)
        total = math.prod(size)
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
        self.rows = max(1, ENV_BUFFER_DOUBLES // lx)
        self.buf = np.zeros((n, self.rows, lx), np.float64)
        self.ptr = np.full(n, self.rows, np.int64)  # next unread row; == rows: empty
        self.gens: list[np.random.Generator | None] = [None] * n
        self._no_skip = np.zeros(n, np.bool_)

    def seed(self, i: int, gen: np.random.Generator) -> None:
        """Give sub-env ``i`` a new generator; what was buffered from the old one is dropped."""
        self.gens[i] = gen
        self.ptr[i] = self.rows

    def view(self, i: int) -> _StreamView:
        return _StreamView(self, i)

    def _gen(self, i: int) -> np.random.Generator:
        gen = self.gens[i]
        if gen is None:  # the envs seed a sub-env before its first draw
            raise RuntimeError(f"sub-env {i} has no uniform stream; seed it first")
        return gen

    def _refill(self, i: int) -> None:
        self._gen(i).random(out=self.buf[i])
        self.ptr[i] = 0

    def fill_rows(self, i: int, out: np.ndarray) -> None:
        """Write sub-env ``i``'s next ``out.shape[0]`` rows into ``out`` (float64, C order):
        straight from its generator when nothing is buffered, which hands out the numbers
        ``take_rows`` would (a generator's doubles do not depend on how they are asked for)."""
        if self.ptr[i] >= self.rows:
            self._gen(i).random(out=out)
        else:
            out[...] = self.take_rows(i, out.shape[0])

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
        skip = self._no_skip if skip is None else skip
        empty = self.ptr >= self.rows
        if empty.any():
            for i in np.flatnonzero(empty & ~skip):
                self._refill(int(i))
        KK.next_rows(self.buf, self.ptr, skip, out)
