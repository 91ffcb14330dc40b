"""Checkpoints and resume: identical results after SIGKILL; corrupt files are detected."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import core
from core.ensemble.runner import BatchRun, _merge, _Runner

LX, SAMPLES, SEED = 48, 6, 3
# How long the interrupted rollout lasts at the measured speed, and its least step count, by
# the number of checkpoints (0.2 s apart) to wait for before the kill: 1 s is 5 checkpoint
# intervals, time enough for the first one; four need the longer run (the slow tier).
RUN_SECONDS = {1: 1.0, 4: 6.0}
MIN_STEPS = {1: 20000, 4: 250000}


def _cli(*args):
    return [sys.executable, "-m", "shearband", "rollout", *args]


def _snapshot_times(steps):
    return sorted({0, steps // 100, steps // 10, steps})  # as `shearband rollout` records them


@pytest.fixture(scope="module")
def sized_reference():
    """``size(checkpoints)``: the interrupted run's step count, sized from this machine's
    measured speed, and its reference (each computed once).

    A fixed step count would make the kill race the run: on a quiet machine the whole rollout
    could finish before it is killed. Measuring first keeps the run ~RUN_SECONDS long anywhere.
    """
    from shearband.cli.rollout import ROLLOUT_OBSERVABLES

    cfg = core.ModelConfig(lx=LX, ly=LX)
    kw = dict(observables=ROLLOUT_OBSERVABLES)
    core.run_ensemble(cfg, 1000, SAMPLES, SEED, **kw)  # compile outside the measurement
    probe, best = 5000, float("inf")
    for _ in range(3):  # the fastest probe: a probe slowed by a busy moment would under-size
        t0 = time.perf_counter()
        core.run_ensemble(cfg, probe, SAMPLES, SEED, **kw)
        best = min(best, time.perf_counter() - t0)
    rate, made = probe / best, {}

    def size(checkpoints):
        if checkpoints not in made:
            steps = max(MIN_STEPS[checkpoints], rate * RUN_SECONDS[checkpoints])
            steps = int(steps // 1000 * 1000)
            times = _snapshot_times(steps)
            ref = core.run_ensemble(cfg, steps, SAMPLES, SEED, snapshot_times=times, **kw)
            made[checkpoints] = steps, ref
        return made[checkpoints]

    return size


def _wait_for_checkpoints(proc, path, count, timeout=60.0):
    """Block until ``path`` has been (re)written ``count`` times; each write is a new inode."""
    seen, inode = 0, None
    deadline = time.monotonic() + timeout
    while seen < count:
        assert time.monotonic() < deadline, f"only {seen} of {count} checkpoints appeared"
        assert proc.poll() is None, f"the run ended after {seen} of {count} checkpoints"
        try:
            ino = os.stat(path).st_ino
        except FileNotFoundError:
            ino = None
        if ino is not None and ino != inode:
            seen, inode = seen + 1, ino
        time.sleep(0.005)


@pytest.mark.parametrize("checkpoints", [1, pytest.param(4, marks=pytest.mark.slow)])
def test_rollout_resumes_identically_after_sigkill_of_its_process_group(
    tmp_path, checkpoints, sized_reference
):
    steps, ref = sized_reference(checkpoints)
    out = tmp_path / "run"
    args = ["--lx", str(LX), "--steps", str(steps), "--samples", str(SAMPLES), "--seed",
            str(SEED), "--quiet", "--no-plots"]  # fmt: skip
    proc = subprocess.Popen(_cli(*args, "--out", str(out), "--checkpoint-every", "0.2"),
                            start_new_session=True)  # fmt: skip
    try:
        _wait_for_checkpoints(proc, out / "checkpoint.npz", checkpoints)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert not (out / "result.npz").exists()
    subprocess.run(_cli("--resume", str(out), "--quiet"), check=True, timeout=300)
    assert not (out / "checkpoint.npz").exists()
    got = core.load_result(out)
    assert set(got.data) == set(ref.data)
    for k in ref.data:
        np.testing.assert_array_equal(got.raw(k), ref.raw(k), err_msg=k)
    assert "--checkpoint-every" in got.meta["command"]


def test_resume_from_an_in_process_checkpoint_at_every_block(tmp_path):
    """Stop after each block in turn (batches of 2 samples, small blocks) and resume."""
    cfg = core.ModelConfig(lattice="tilted", lx=10, ly=8)
    kw = dict(observables=("avrho", "hamming", "hamming_hist", "activity", "snapshots"),
              snapshot_times=[0, 77, 300], snapshot_samples=3)  # fmt: skip
    ref = core.run_ensemble(cfg, 300, 5, 1, **kw)
    plan = core.plan_ensemble(cfg, 300, 5, 1, **kw)
    for stop_after in (0, 1, 3, 7):
        r = _Runner(plan, 2, "test", tmp_path / "ck.npz", 1.0)
        blocks = 0
        while blocks < stop_after:  # run a few blocks by hand, then checkpoint
            if r.current is None:
                if r.next_lo >= plan.samples:
                    break
                r.current = BatchRun(plan, r.next_lo, min(5, r.next_lo + 2))
                r.current.block = 37
                r.next_lo = r.current.hi
            r.current.advance()
            blocks += 1
            if r.current.finished:
                _merge(r.data, r.current.data(), r.current.lo)
                r.current = None
        r.save_checkpoint()
        got = core.resume_ensemble(tmp_path / "ck.npz")
        for k in ref.data:
            np.testing.assert_array_equal(got.raw(k), ref.raw(k), err_msg=f"{k} {stop_after}")


def test_truncated_or_corrupt_checkpoint_is_a_clear_error(tmp_path):
    cfg = core.ModelConfig(lx=8, ly=8)
    plan = core.plan_ensemble(cfg, 100, 2, 0)
    r = _Runner(plan, 2, "test", tmp_path / "ck.npz", 1.0)
    r.current = BatchRun(plan, 0, 2)
    r.current.advance(10)
    p = r.save_checkpoint()
    data = bytearray(p.read_bytes())
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 3])
    with pytest.raises(ValueError, match="corrupt or truncated"):
        core.resume_ensemble(tmp_path / "trunc.npz")
    i = data.find(b"state__fields")  # flip bytes inside a stored member: its CRC fails
    data[i + 200 : i + 210] = bytes(10)
    (tmp_path / "flip.npz").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupt or truncated"):
        core.resume_ensemble(tmp_path / "flip.npz")
    core.run_ensemble(cfg, 5, 1, 0).save(tmp_path / "result.npz")
    with pytest.raises(ValueError, match="not a shearband checkpoint"):
        core.resume_ensemble(tmp_path / "result.npz")


def test_checkpoint_arguments_are_validated(tmp_path):
    cfg = core.ModelConfig(lx=8, ly=8)
    with pytest.raises(ValueError, match="go together"):
        core.run_ensemble(cfg, 5, 1, 0, checkpoint=tmp_path / "c.npz")
    with pytest.raises(ValueError, match="checkpoint_every must be"):
        core.run_ensemble(cfg, 5, 1, 0, checkpoint=tmp_path / "c.npz", checkpoint_every=-1)
