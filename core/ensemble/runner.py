"""The in-process runner: batches stepped by one parallel kernel, checkpoints, resume."""

from __future__ import annotations

import json
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numba
import numpy as np

from .. import observables as OBS
from .._version import __version__
from ..batch import BatchState, Recording, as_generator, sample_seeds
from ..config import ModelConfig, available_memory, check_memory, format_bytes
from ..tuning import UNIFORM_BLOCK_BYTES
from .batching import (
    check_threads,
    default_batch_size,
    make_result,
    merge,
    numba_threads,
    progress_bar,
)
from .checkpoint import (
    CHECKPOINT_FORMAT,
    Check,
    CheckpointWarning,
    check_batch,
    check_checkpoint_every,
    check_data,
    plan_from_dict,
    read_checkpoint_meta,
    rng_from_state,
)
from .distributed import run_distributed
from .plan import EnsemblePlan, check_count, plan_ensemble
from .result import EnsembleResult
from .storage import atomic_savez, read_npz

_merge = merge  # the old private name (tests merge a batch by hand)


def _block_steps(plan: EnsemblePlan, n: int) -> int:
    """Steps per kernel call: the uniforms of a block stay below ``UNIFORM_BLOCK_BYTES``."""
    return (
        max(1, min(plan.steps, UNIFORM_BLOCK_BYTES // (8 * plan.config.lx * n)))
        if plan.steps
        else 1
    )


class BatchRun:
    """Samples ``lo:hi`` of a plan, advanced block by block; resumable from ``state()``."""

    _STATE = ("fields", "bands", "prevs", "costs", "totals", "ts", "hams")
    # the recording buffers the kernel writes (``core.observables.BUFFERS``, not the times)
    _REC = tuple(b.name for b in OBS.BUFFERS if b.role == "state")

    def __init__(self, plan: EnsemblePlan, lo: int, hi: int) -> None:
        self.plan, self.lo, self.hi = plan, lo, hi
        n = hi - lo
        c = plan.config
        self.state = BatchState(c, n)
        self.rngs = [as_generator(s) for s in sample_seeds(plan.seed, plan.samples)[lo:hi]]
        for j, rng in enumerate(self.rngs):
            self.state.reset(j, rng)
        self.rec = self._recording(plan, lo, hi)
        self.ab = self.state.ranges(c.refresh)
        self.done = 0
        self.started = False
        self.block = _block_steps(plan, n)

    @staticmethod
    def _recording(plan: EnsemblePlan, lo: int, hi: int) -> Recording:
        obs = plan.observables
        return Recording(
            hi - lo,
            plan.config,
            np.asarray(plan.times, np.int64),
            width="width" in obs,
            activity="activity" in obs,
            x0=plan.x0,
            snapshot_times=np.asarray(plan.snapshot_times, np.int64),
            snapshot_samples=max(0, plan.snapshot_samples - lo),
            hamming_windows=np.asarray(plan.hamming_windows, np.int64),
        )

    @property
    def finished(self) -> bool:
        # at least one kernel call, so that steps = 0 still records t = 0
        return self.started and self.done >= self.plan.steps

    def advance(self, max_steps: int | None = None) -> int:
        """Run one block (at most ``max_steps`` steps); returns the steps taken."""
        k = min(self.block, self.plan.steps - self.done)
        if max_steps is not None:
            k = min(k, max_steps)
        n, lx = self.hi - self.lo, self.plan.config.lx
        u = np.empty((n, max(k, 1), lx))
        for j, rng in enumerate(self.rngs):
            rng.random(out=u[j, :k])  # the same stream as k draws of rng.random(lx)
        self.state.advance(k, u, self.ab, self.rec, parallel=True)
        self.done += k
        self.started = True
        return k

    def run(self, on_block=None) -> dict[str, np.ndarray]:
        """Run to the end; ``on_block(batch_run, steps)`` is called after every block."""
        while not self.finished:
            k = self.advance()
            if on_block is not None:
                on_block(self, k)
        return self.data()

    def data(self) -> dict[str, np.ndarray]:
        """This batch's observables (the plan's ``empty_data(lo, hi)`` layout)."""
        plan, rec = self.plan, self.rec
        out = plan.empty_data(self.lo, self.hi)
        for k, a in out.items():  # every array from its kernel buffer (core.observables)
            a[:] = OBS.ARRAYS[k].source(rec.buffers, a.shape[0])
        return out

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Everything needed to resume: arrays, and JSON-able meta (RNG states included)."""
        arrays = {f"state__{k}": getattr(self.state, k) for k in self._STATE}
        arrays |= {f"rec__{k}": getattr(self.rec, k) for k in self._REC}
        meta = {
            "lo": self.lo,
            "hi": self.hi,
            "done": self.done,
            "started": self.started,
            "rng_states": [r.bit_generator.state for r in self.rngs],
        }
        return arrays, meta

    @classmethod
    def from_arrays(cls, plan: EnsemblePlan, arrays, meta, where: str = "checkpoint") -> BatchRun:
        """The batch that ``to_arrays`` saved. Every array's name, shape, dtype and range and
        every entry of ``meta`` is validated first (``_check_batch``): a ``ValueError`` names
        ``where`` and the field, and no kernel ever sees a value a run cannot produce."""
        chk = Check(where)
        if not isinstance(meta, dict):
            chk.fail("current", f"must be a table, got {type(meta).__name__}")
        known = {"lo", "hi", "done", "started", "rng_states"}
        if set(meta) != known:
            chk.fail(
                "current", f"must have exactly the entries {sorted(known)}, got {sorted(meta)}"
            )
        lo = chk.whole(meta["lo"], "current.lo", 0, plan.samples - 1)
        hi = chk.whole(meta["hi"], "current.hi", lo + 1, plan.samples)
        done = chk.whole(meta["done"], "current.done", 0, plan.steps)
        started = meta["started"]
        if not isinstance(started, bool) or (done > 0 and not started):
            chk.fail("current.started", f"must be true once steps are done, got {started!r}")
        run = cls.__new__(cls)
        run.plan, run.lo, run.hi = plan, lo, hi
        n = hi - lo
        run.state = BatchState(plan.config, n)
        run.rec = cls._recording(plan, lo, hi)
        got = {}
        for k in cls._STATE:
            got[k] = chk.array(arrays, f"state__{k}", getattr(run.state, k))
        for k in cls._REC:
            got[k] = chk.array(arrays, f"rec__{k}", getattr(run.rec, k))
        check_batch(plan, lo, hi, done, started, got, chk)
        for k in cls._STATE:
            getattr(run.state, k)[...] = got[k]
        for k in cls._REC:
            getattr(run.rec, k)[...] = got[k]
        states = meta["rng_states"]
        if not isinstance(states, list) or len(states) != n:
            chk.fail("current.rng_states", f"must be a list of {n} generator states")
        run.rngs = [
            rng_from_state(st, chk, f"current.rng_states[{j}]") for j, st in enumerate(states)
        ]
        run.ab = run.state.ranges(plan.config.refresh)
        run.done = done
        run.started = started
        run.block = _block_steps(plan, n)
        return run


def run_batch_task(plan: EnsemblePlan, lo: int, hi: int, threads: int | None):
    """One batch, as a picklable task for a distributed worker: ``(lo, hi, data)``."""
    with numba_threads(threads):
        return lo, hi, BatchRun(plan, lo, hi).run()


def _nbytes(shape, dtype) -> int:
    return math.prod(shape) * np.dtype(dtype).itemsize


def memory_parts(plan: EnsemblePlan, batch_size: int | None) -> dict[str, int]:
    """The bytes a run of ``plan`` holds at its peak, by part: the whole ensemble's observables
    (kept by the process that assembles the result, plus a batch's recording buffers and
    their copy), and, for ``batch_size`` samples stepped here, their lattices and uniforms."""
    whole = plan.data_layout()
    batch = plan.data_layout(0, batch_size) if batch_size else {}
    parts: dict[str, int] = {}
    for k in whole:
        name = f"observable {'snapshots' if k == 'snapshot_bands' else k!r}"
        size = _nbytes(*whole[k]) + (2 * _nbytes(*batch[k]) if k in batch else 0)
        parts[name] = parts.get(name, 0) + size
    if batch_size:
        c = plan.config
        parts["lattices"] = c.state_bytes(batch_size)
        parts["uniforms"] = 8 * c.lx * batch_size * _block_steps(plan, batch_size)
    return parts


def check_run_memory(
    parts: dict[str, int], plan: EnsemblePlan, batch_size: int | None, what: str = "the run"
) -> None:
    """A ``ValueError`` naming what to reduce (``lx``, ``ly``, ``samples`` or an observable)
    when ``parts`` (``memory_parts``) exceed the available memory."""
    total = sum(parts.values())
    if not parts or total <= 0:
        return
    c = plan.config
    big = max(parts, key=parts.__getitem__)
    size = format_bytes(parts[big])
    nt, lx, ly, samples = len(plan.times), c.lx, c.ly, plan.samples
    if big in ("lattices", "uniforms"):
        hint = (
            f"the largest part is the lattices of {batch_size} sample(s) stepped at once "
            f"(lx={lx}, ly={ly}, dtype={c.dtype}: {size}); reduce lx or ly"
        )
    elif big == "observable 'snapshots'":
        m, ns = min(plan.snapshot_samples, samples), len(plan.snapshot_times)
        hint = (
            f"the largest part is the observable 'snapshots' ({m} sample(s) x {ns} times x "
            f"lx={lx} x ly={ly}: {size}); reduce lx, ly or the snapshot times, or drop it"
        )
    elif big == "observable 'activity'":
        hint = (
            f"the largest part is the observable 'activity' (samples={samples} x {nt} times x "
            f"ly={ly}: {size}); reduce samples or ly, or drop it"
        )
    elif big == "observable 'hamming_hist'":
        nw = len(plan.hamming_windows) - 1
        hint = (
            f"the largest part is the observable 'hamming_hist' (samples={samples} x {nw} "
            f"windows x (lx+1) distances, lx={lx}: {size}); reduce samples or lx, or drop it"
        )
    else:
        hint = (
            f"the largest part is the {big} (samples={samples} x {nt} times: {size}); reduce "
            f"samples or the recording times"
        )
    check_memory(total, what, hint, available_memory())


def prepare_run(
    plan: EnsemblePlan,
    *,
    threads: int | None = None,
    batch_size: int | None = None,
    distributed: bool = False,
) -> tuple[int | None, int]:
    """Validate ``threads`` and ``batch_size`` and check the memory the run needs against the
    memory available, before anything is allocated or written. Returns ``(threads,
    batch_size)`` with the batch size chosen when it was None."""
    threads = check_threads(threads)
    n_threads = threads or (1 if distributed else numba.get_num_threads())
    if batch_size is not None:
        batch_size = min(check_count(batch_size, "batch_size", 1), plan.samples)
    else:
        room = None if distributed else available_memory()
        batch_size = default_batch_size(plan, n_threads, room)
    parts = memory_parts(plan, None if distributed else batch_size)
    check_run_memory(parts, plan, batch_size)
    return threads, batch_size


def run_ensemble(
    plan: EnsemblePlan | ModelConfig,
    /,
    *plan_args,
    threads: int | None = None,
    batch_size: int | None = None,
    progress: bool = False,
    command: str | None = None,
    client=None,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: float | None = None,
    checkpoint_info: dict[str, Any] | None = None,
    **plan_kwargs,
) -> EnsembleResult:
    """Run ``samples`` independent samples for ``steps`` steps and record observables.

    Sample ``i`` uses ``SeedSequence(seed).spawn(samples)[i]`` and equals
    ``ShearModel(config, seed=that)`` stepped alone. Samples run in batches stepped by one
    parallel kernel over all cores (``threads`` caps them).

    Everything is validated, and the memory the run needs (lattices, recordings, snapshots)
    is checked against the memory available, before anything is allocated: a ``ValueError``
    names what to reduce.

    ``run_ensemble(plan)`` runs an ``EnsemblePlan``; ``run_ensemble(config, steps, samples,
    seed, observables, times, **more)`` builds it first with ``plan_ensemble`` (see there for
    those arguments: ``snapshot_times``, ``snapshot_samples``, ``x0``, ``hamming_windows``,
    ``name``). The other keywords say how to run it:

    Args:
        client: a ``dask.distributed.Client``: batches become tasks on its workers (each task
            on ``threads`` cores, default 1); the result is identical to the in-process run.
        checkpoint: a file to which the whole state is written atomically at the start and then
            every ``checkpoint_every`` seconds; ``resume_ensemble(checkpoint)`` continues the
            run. A failed write (disk full, I/O error) is a ``CheckpointWarning``: the previous
            checkpoint is kept, the run goes on and the next interval tries again. An atomic
            write needs free room for two checkpoints.
        checkpoint_info: JSON-able entries kept in the checkpoint (``read_checkpoint_meta``
            returns them as ``"info"``); the CLI keeps its settings there.
    """
    if isinstance(plan, EnsemblePlan):
        if plan_args or plan_kwargs:
            extra = [*map(repr, plan_args), *plan_kwargs]
            raise ValueError(
                f"run_ensemble(plan, ...) takes only how to run it (threads, batch_size, progress, "
                f"command, client, checkpoint...); the plan already fixes {', '.join(extra)}"
            )
    else:
        try:
            plan = plan_ensemble(plan, *plan_args, **plan_kwargs)
        except TypeError as e:  # an unknown keyword: say which function the user called
            raise TypeError(f"run_ensemble: {e}".replace("plan_ensemble() ", "")) from None
    checkpoint_every = check_checkpoint_every(checkpoint_every)
    if (checkpoint is None) != (checkpoint_every is None):
        raise ValueError("checkpoint and checkpoint_every go together: give both or neither")
    if client is not None and checkpoint is not None:
        raise ValueError(
            "checkpoint applies to in-process runs; a distributed run is made "
            "durable by `shearband sweep`, which keeps every finished batch"
        )
    if checkpoint_info is not None:
        try:
            json.dumps(checkpoint_info)
        except (TypeError, ValueError) as e:
            raise ValueError(f"checkpoint_info must be JSON-serialisable: {e}") from None
    threads, bs = prepare_run(
        plan, threads=threads, batch_size=batch_size, distributed=client is not None
    )
    command = command if command is not None else " ".join(sys.argv)
    if client is not None:
        data = run_distributed(
            plan, client, run_batch_task, threads or 1, None if batch_size is None else bs,
            progress,
        )  # fmt: skip
        n_threads = threads or 1
    else:
        n_threads = threads or numba.get_num_threads()
        runner = _Runner(plan, bs, command, checkpoint, checkpoint_every)
        runner.info = checkpoint_info
        data = runner.run(threads, progress)
    return make_result(plan, data, command, n_threads)


class _Runner:
    """In-process batches in sample order, with optional periodic atomic checkpoints."""

    def __init__(self, plan, batch_size, command, checkpoint=None, every=None, data=None):
        self.plan, self.batch_size, self.command = plan, batch_size, command
        self.checkpoint = None if checkpoint is None else Path(checkpoint)
        self.every = every
        self.data = plan.empty_data() if data is None else data
        self.next_lo = 0  # first sample of the batch not yet started
        self.current: BatchRun | None = None
        self.info: dict[str, Any] | None = None  # kept in the checkpoint for its writer
        self.resumed = False
        self.failed_writes = 0

    def run(self, threads, progress) -> dict[str, np.ndarray]:
        import time

        plan = self.plan
        cur = self.current  # batches run in sample order: all before cur.lo are done
        done_steps = (
            self.next_lo * plan.steps
            if cur is None
            else (cur.lo * plan.steps + cur.done * (cur.hi - cur.lo))
        )
        if self.checkpoint is not None and not self.resumed:
            self.try_checkpoint()  # the first one at the start: a crash loses no set-up
        last = time.monotonic()
        with (
            numba_threads(threads),
            progress_bar(plan.steps * plan.samples, progress, "ensemble") as bar,
        ):
            if bar is not None:
                bar.update(done_steps)
            while True:
                if self.current is None:
                    if self.next_lo >= plan.samples:
                        break
                    hi = min(plan.samples, self.next_lo + self.batch_size)
                    self.current = BatchRun(plan, self.next_lo, hi)
                    self.next_lo = hi
                run = self.current
                while not run.finished:
                    k = run.advance()
                    if bar is not None:
                        bar.update(k * (run.hi - run.lo))
                    if self.checkpoint is not None and time.monotonic() - last >= self.every:
                        self.try_checkpoint()
                        last = time.monotonic()
                merge(self.data, run.data(), run.lo)
                self.current = None
        return self.data

    def try_checkpoint(self) -> bool:
        """``save_checkpoint``; an ``OSError`` (disk full, I/O error, ...) is a warning: the
        previous checkpoint stays as it was and the run goes on (the next interval retries)."""
        try:
            self.save_checkpoint()
        except OSError as e:
            self.failed_writes += 1
            warnings.warn(
                f"checkpoint {self.checkpoint} not written ({e.strerror or e}; failure "
                f"{self.failed_writes}); the previous checkpoint is kept and the run goes on, "
                f"retrying in {self.every:g} s. An atomic checkpoint needs free room for two "
                f"copies of it.",
                CheckpointWarning,
                stacklevel=2,
            )
            return False
        return True

    def save_checkpoint(self) -> Path:
        arrays = {f"data__{k}": v for k, v in self.data.items()}
        meta = {
            "format": CHECKPOINT_FORMAT,
            "version": __version__,
            "plan": self.plan.to_dict(),
            "batch_size": self.batch_size,
            "next_lo": self.next_lo,
            "command": self.command,
            "current": None,
            "checkpoint_every": self.every,
            "info": self.info,
        }
        if self.current is not None:
            a, m = self.current.to_arrays()
            arrays |= a
            meta["current"] = m
        return atomic_savez(self.checkpoint, arrays, meta, compress=False)

    @classmethod
    def load(cls, path) -> _Runner:
        """A runner from its checkpoint, validated as a whole before any kernel sees it: the
        plan through ``plan_ensemble`` (the same code as a fresh run), every array's name,
        shape, dtype and range, and the consistency of the sample ranges. A foreign or edited
        file is a ``ValueError`` naming the file and the field."""
        path = Path(path)
        meta = read_checkpoint_meta(path)
        chk = Check(f"{path}: checkpoint")
        plan = plan_from_dict(meta["plan"], chk)
        bs = chk.whole(meta["batch_size"], "batch_size", 1, plan.samples)
        check_run_memory(memory_parts(plan, bs), plan, bs, f"resuming {path}")
        arrays, _ = read_npz(path, CHECKPOINT_FORMAT, "checkpoint")
        next_lo = chk.whole(meta["next_lo"], "next_lo", 0, plan.samples)
        cur = meta["current"]
        if cur is None:
            if next_lo % bs and next_lo != plan.samples:
                chk.fail("next_lo", f"must be a multiple of batch_size={bs} or samples")
            finished = next_lo
        else:
            if not isinstance(cur, dict):
                chk.fail("current", "must be a table or null")
            lo = chk.whole(cur.get("lo"), "current.lo", 0, plan.samples - 1)
            if lo % bs or next_lo != min(plan.samples, lo + bs):
                chk.fail(
                    "current.lo",
                    f"{lo} does not start the batch before next_lo={next_lo} "
                    f"(batches of {bs} samples)",
                )
            if cur.get("hi") != next_lo:
                chk.fail("current.hi", f"must be next_lo={next_lo}, got {cur.get('hi')!r}")
            finished = lo
        expect = {f"data__{k}" for k in plan.data_layout()}
        if cur is not None:
            expect |= {f"state__{k}" for k in BatchRun._STATE}
            expect |= {f"rec__{k}" for k in BatchRun._REC}
        extra = sorted(set(arrays) - expect)
        if extra:
            chk.fail(extra[0], "is not an array of this checkpoint")
        data = {}
        for k, (shape, dtype) in plan.data_layout().items():
            data[k] = chk.array(arrays, f"data__{k}", np.empty(0, dtype), shape)
        check_data(plan, data, 0, plan.samples, finished, chk, "data__")
        r = cls(plan, bs, meta["command"], path, meta["checkpoint_every"], data=data)
        r.next_lo = next_lo
        if cur is not None:
            r.current = BatchRun.from_arrays(plan, arrays, cur, f"{path}: checkpoint")
        r.info = meta["info"]
        r.resumed = True
        return r


def resume_ensemble(
    checkpoint: str | os.PathLike,
    *,
    checkpoint_every: float | None = None,
    threads: int | None = None,
    progress: bool = False,
) -> EnsembleResult:
    """Continue a run from its checkpoint; the result equals the uninterrupted run's.

    The checkpoint alone suffices. It is validated before use (``_Runner.load``): a foreign or
    edited file is a ``ValueError`` naming the file and the field. ``checkpoint_every``: go on
    checkpointing into the same file this often (None: no further checkpoints; the CLI passes
    the interval the checkpoint recorded)."""
    checkpoint_every = check_checkpoint_every(checkpoint_every)
    threads = check_threads(threads)
    runner = _Runner.load(checkpoint)
    runner.every = checkpoint_every
    if checkpoint_every is None:
        runner.checkpoint = None
    data = runner.run(threads, progress)
    return make_result(runner.plan, data, runner.command, threads or numba.get_num_threads())
