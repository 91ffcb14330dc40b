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
from core.ensemble import _Runner

ARGS = ["--lx", "48", "--steps", "250000", "--samples", "6", "--seed", "3", "--quiet",
        "--no-plots"]  # fmt: skip


def _cli(*args):
    return [sys.executable, "-m", "core.cli", "rollout", *args]


@pytest.fixture(scope="module")
def reference():
    cfg = core.ModelConfig(lx=48, ly=48)
    from core.cli import ROLLOUT_OBSERVABLES

    return core.run_ensemble(cfg, 250000, 6, 3, observables=ROLLOUT_OBSERVABLES,
                             snapshot_times=[0, 2500, 25000, 250000])  # fmt: skip


@pytest.mark.parametrize("delay", [0.1, 2.0])
def test_rollout_resumes_identically_after_sigkill_of_its_process_group(tmp_path, delay, reference):
    out = tmp_path / "run"
    proc = subprocess.Popen(_cli(*ARGS, "--out", str(out), "--checkpoint-every", "0.2"),
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while not (out / "checkpoint.npz").exists():
        assert time.monotonic() < deadline and proc.poll() is None, "no checkpoint appeared"
        time.sleep(0.02)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert not (out / "result.npz").exists()
    subprocess.run(_cli("--resume", str(out), "--quiet"), check=True, timeout=120)
    assert not (out / "checkpoint.npz").exists()
    got, ref = core.load_result(out), reference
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
                r.current = core.ensemble.BatchRun(plan, r.next_lo, min(5, r.next_lo + 2))
                r.current.block = 37
                r.next_lo = r.current.hi
            r.current.advance()
            blocks += 1
            if r.current.finished:
                core.ensemble._merge(r.data, r.current.data(), r.current.lo)
                r.current = None
        r.save_checkpoint()
        got = core.resume_ensemble(tmp_path / "ck.npz")
        for k in ref.data:
            np.testing.assert_array_equal(got.raw(k), ref.raw(k), err_msg=f"{k} {stop_after}")


def test_truncated_or_corrupt_checkpoint_is_a_clear_error(tmp_path):
    cfg = core.ModelConfig(lx=8, ly=8)
    plan = core.plan_ensemble(cfg, 100, 2, 0)
    r = _Runner(plan, 2, "test", tmp_path / "ck.npz", 1.0)
    r.current = core.ensemble.BatchRun(plan, 0, 2)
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
