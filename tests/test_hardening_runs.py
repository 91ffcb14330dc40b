"""Hardening of runs, the CLI and sweeps: no run is lost, nothing hangs, every bad input gets
a clear message, and nothing read back from disk is trusted before it is validated.

Each test drives a public entry point (``shearband`` through ``shearband.cli.main`` or a
subprocess, ``run_ensemble``, ``resume_ensemble``, ``run_sweep``, ``load_result``) and checks
the exact outcome: the error type and the words the message must contain, that nothing on disk
changed, or that the result equals the uninterrupted run's bit for bit. Cases whose failure
mode is a crash of the interpreter (segfault) or a hang run in a subprocess with a timeout.
"""

from __future__ import annotations

import ast
import errno
import functools
import json
import os
import re
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis_profiles import examples

import core
import core.ensemble as E
from core.ensemble import Sweep, run_sweep
from core.ensemble import checkpoint as EC
from core.ensemble import runner as ER
from core.ensemble import storage as ES
from shearband.cli import main

LX, LY, STEPS, SAMPLES, SEED = 8, 6, 60, 4, 7
OBS = ("avrho", "hamming")
ALL_OBS = ("avrho", "band_density", "hamming", "width", "activity", "hamming_hist", "snapshots")
GIB = 1 << 30


class Crash(BaseException):
    """Stands for the process dying: nothing in the code under test catches it."""


def _argv(out, *extra):
    return ["rollout", "--lx", str(LX), "--ly", str(LY), "--steps", str(STEPS), "--samples",
            str(SAMPLES), "--seed", str(SEED), "--observables", *OBS, "--quiet", "--no-plots",
            "--out", str(out), *extra]  # fmt: skip


def _reference():
    cfg = core.ModelConfig(lx=LX, ly=LY)
    return core.run_ensemble(cfg, STEPS, SAMPLES, SEED, observables=OBS)


def _same(a, b):
    assert set(a.data) == set(b.data)
    for k in a.data:
        np.testing.assert_array_equal(a.raw(k), b.raw(k), err_msg=k)


def _crash_after(monkeypatch, blocks):
    """Blocks of 7 steps; the ``blocks``-th kernel call dies."""
    monkeypatch.setattr(ER, "_block_steps", lambda plan, n: 7)
    real = ER.BatchRun.advance
    calls = {"n": 0}

    def advance(self, max_steps=None):
        calls["n"] += 1
        if calls["n"] >= blocks:
            raise Crash
        return real(self, max_steps)

    monkeypatch.setattr(ER.BatchRun, "advance", advance)
    return lambda: monkeypatch.setattr(ER.BatchRun, "advance", real)


@pytest.fixture
def crashed(tmp_path, monkeypatch):
    """A rollout folder whose run died after a few checkpointed blocks."""
    out = tmp_path / "run"
    undo = _crash_after(monkeypatch, 4)
    with pytest.raises(Crash):
        main(_argv(out, "--checkpoint-every", "1e-9"))
    undo()
    assert (out / "checkpoint.npz").exists() and not (out / "result.npz").exists()
    return out


def _run(argv, capsys):
    """``main(argv)``: (exit status, stderr). A traceback fails the test."""
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


def _cli_proc(args, timeout=300, mem=8 * GIB):
    """``shearband ARGS`` in a subprocess (address space capped): (exit status, stderr)."""
    import resource

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (mem, mem))

    try:
        p = subprocess.run([sys.executable, "-m", "shearband", *args], capture_output=True,
                           text=True, timeout=timeout, preexec_fn=cap)  # fmt: skip
    except subprocess.TimeoutExpired:
        return "timeout", ""
    return p.returncode, p.stderr


def _assert_clean_error(rc, err, command, *words):
    assert rc == 2, (rc, err)
    assert "Traceback" not in err, err
    # ours: the first line; argparse's usage errors: after the usage lines
    assert any(line.startswith(f"shearband {command}") for line in err.splitlines()), err
    for w in words:
        assert w in err, (w, err)


# --- 2. A run is never lost ----------------------------------------------------------------
@pytest.mark.parametrize(
    "extra",
    [
        [],  # the same command again
        ["--steps", "10"],  # an unrelated 10-step run into the same folder
    ],
    ids=["same-command", "unrelated-10-step-run"],
)
def test_rerun_into_a_crashed_runs_folder_refuses_and_keeps_its_checkpoint(crashed, capsys, extra):
    before = (crashed / "checkpoint.npz").read_bytes()
    config = (crashed / "config.json").read_bytes()
    rc, err = _run(_argv(crashed) + extra, capsys)
    _assert_clean_error(rc, err, "rollout", "interrupted run", f"--resume {crashed}", "--force")
    assert (crashed / "checkpoint.npz").read_bytes() == before
    assert (crashed / "config.json").read_bytes() == config
    assert main(["rollout", "--resume", str(crashed), "--quiet"]) == 0
    _same(core.load_result(crashed), _reference())


def test_force_discards_the_checkpoint_and_the_folder_then_describes_the_new_run(crashed):
    assert main(_argv(crashed, "--force", "--steps", "10")) == 0
    assert not (crashed / "checkpoint.npz").exists()
    r = core.load_result(crashed)
    assert r.steps == 10 and json.loads((crashed / "config.json").read_text())["steps"] == 10


@pytest.mark.parametrize(
    "extra,words",
    [
        (["--lattice", "tilted", "--ly", "7"], "ly must be even"),
        (["--refresh", "0.9", "0.1"], "refresh"),
        (["--lx", "1000000", "--ly", "1000000"], "memory"),
        (["--observables", "avrho", "--ly", "1"], "avrho"),
        (["--force", "--refresh", "0.9", "0.1"], "refresh"),  # --force discards nothing then
    ],
    ids=["odd-tilted-ly", "refresh", "too-big", "avrho-ly1", "force-with-bad-input"],
)
def test_a_failed_invocation_writes_nothing(crashed, capsys, extra, words):
    files = {p.name: p.read_bytes() for p in crashed.iterdir() if p.name != ".lock"}
    rc, err = _run(_argv(crashed) + extra, capsys)
    _assert_clean_error(rc, err, "rollout", words)
    assert {p.name: p.read_bytes() for p in crashed.iterdir() if p.name != ".lock"} == files


@pytest.mark.parametrize("damage", ["missing", "broken"])
def test_resume_works_from_the_checkpoint_alone(crashed, damage, monkeypatch):
    if damage == "missing":
        (crashed / "config.json").unlink()
    else:
        (crashed / "config.json").write_text("{ not json")
    # the checkpoint's own metadata keeps checkpoint_every: a resumed run checkpoints again
    before = (crashed / "checkpoint.npz").read_bytes()
    undo = _crash_after(monkeypatch, 3)
    with pytest.raises(Crash):
        main(["rollout", "--resume", str(crashed), "--quiet"])
    undo()
    assert (crashed / "checkpoint.npz").read_bytes() != before
    assert main(["rollout", "--resume", str(crashed), "--quiet"]) == 0
    _same(core.load_result(crashed), _reference())
    assert not list(crashed.glob("*.png"))  # --no-plots was kept in the checkpoint too
    assert json.loads((crashed / "config.json").read_text())["steps"] == STEPS  # restored


def test_the_first_checkpoint_is_written_at_the_start(tmp_path, monkeypatch):
    out = tmp_path / "run"
    undo = _crash_after(monkeypatch, 1)  # dies in the very first block
    with pytest.raises(Crash):
        main(_argv(out, "--checkpoint-every", "3600"))
    undo()
    assert (out / "checkpoint.npz").exists()
    assert main(["rollout", "--resume", str(out), "--quiet"]) == 0
    _same(core.load_result(out), _reference())


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EIO])
def test_a_failed_checkpoint_write_warns_keeps_the_previous_one_and_retries(
    tmp_path, monkeypatch, err
):
    monkeypatch.setattr(ER, "_block_steps", lambda plan, n: 7)
    ck = tmp_path / "ck.npz"
    real, calls, seen = np.savez, {"n": 0}, []

    def flaky(f, **arrays):
        calls["n"] += 1
        if calls["n"] in (2, 3):  # the second and third checkpoints fail half-way
            f.write(b"half a checkpoint")
            seen.append(E.read_npz(ck, EC.CHECKPOINT_FORMAT, "checkpoint")[1]["next_lo"])
            raise OSError(err, os.strerror(err))
        return real(f, **arrays)

    monkeypatch.setattr(np, "savez", flaky)
    cfg = core.ModelConfig(lx=LX, ly=LY)
    with pytest.warns(RuntimeWarning, match="checkpoint") as w:
        got = core.run_ensemble(cfg, STEPS, SAMPLES, SEED, observables=OBS, batch_size=2,
                                checkpoint=ck, checkpoint_every=1e-9)  # fmt: skip
    _same(got, _reference())
    assert len(seen) == 2  # the previous checkpoint was intact while the writes failed
    assert calls["n"] > 3  # later intervals tried again
    msgs = [str(x.message) for x in w if "not written" in str(x.message)]
    assert len(msgs) == 2 and all(os.strerror(err) in m and "two copies" in m for m in msgs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.npz"]  # no temporary left


def test_a_result_that_cannot_be_written_keeps_the_checkpoint(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    real = np.savez_compressed

    def full(f, **arrays):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez_compressed", full)
    rc, err = _run(_argv(out, "--checkpoint-every", "3600"), capsys)
    _assert_clean_error(rc, err, "rollout", "No space left")
    monkeypatch.setattr(np, "savez_compressed", real)
    assert (out / "checkpoint.npz").exists()
    assert main(["rollout", "--resume", str(out), "--quiet"]) == 0
    _same(core.load_result(out), _reference())


def _stale(d: Path, name: str) -> Path:
    p = d / f".{name}.0123456789abcdef.tmp"
    p.write_bytes(b"left by a killed writer")
    return p


def test_stale_temporaries_are_removed_when_a_run_starts_or_resumes(crashed, monkeypatch):
    keep = crashed / "notes.tmp"
    keep.write_text("not ours")
    stale = [_stale(crashed, "checkpoint.npz"), _stale(crashed, "result.npz")]
    undo = _crash_after(monkeypatch, 2)
    with pytest.raises(Crash):
        main(["rollout", "--resume", str(crashed), "--quiet"])  # on resume
    undo()
    assert not any(p.exists() for p in stale) and keep.exists()
    fresh = crashed.parent / "fresh"
    fresh.mkdir()
    stale = _stale(fresh, "checkpoint.npz")
    assert main(_argv(fresh)) == 0  # on start
    assert not stale.exists()


def test_stale_chunk_temporaries_are_removed_when_a_sweep_starts(tmp_path):
    sweep = Sweep.from_dict({"steps": 20, "samples": 2, "chunk": 1, "grid": {"lx": 6}})
    run_sweep(sweep, tmp_path)
    d = tmp_path / "chunks" / sweep.points[0].name
    stale = _stale(d, "000000-000001.npz")
    assert run_sweep(sweep, tmp_path)["reused"] == 2
    assert not stale.exists()


def test_the_folder_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    real, kinds = os.fsync, []

    def spy(fd):
        kinds.append(stat.S_ISDIR(os.fstat(fd).st_mode))
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    E.atomic_savez(tmp_path / "x.npz", {"a": np.arange(3)}, {"format": "t"})
    assert kinds == [False, True]  # the file, then its folder (after the rename)


def test_atomic_writes_never_change_the_umask(tmp_path, monkeypatch):
    def no_umask(mask):
        raise AssertionError(f"os.umask({mask:#o}) called: other threads' files would change")

    monkeypatch.setattr(os, "umask", no_umask)
    p = E.atomic_savez(tmp_path / "x.npz", {"a": np.arange(3)}, {"format": "t"})
    with np.load(p) as z:  # the write itself happened, without the umask
        np.testing.assert_array_equal(z["a"], np.arange(3))


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_atomic_files_get_the_mode_that_open_gives(tmp_path, mask):
    old = os.umask(mask)
    try:
        p = E.atomic_savez(tmp_path / "x.npz", {"a": np.arange(3)}, {"format": "t"})
        with open(tmp_path / "plain", "w"):
            pass
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert stat.S_IMODE(p.stat().st_mode) == stat.S_IMODE((tmp_path / "plain").stat().st_mode)


def test_files_of_other_threads_are_never_world_writable_during_atomic_writes(tmp_path):
    old = os.umask(0o022)
    stop, made = threading.Event(), []

    def other_thread():
        i = 0
        while not stop.is_set():
            p = tmp_path / f"o{i}"
            with open(p, "w"):
                pass
            made.append(p)
            i += 1

    th = threading.Thread(target=other_thread)
    th.start()
    try:
        for i in range(examples(300)):  # 300 writes under HYPOTHESIS_PROFILE=ci, 60 in dev
            E.atomic_savez(tmp_path / f"x{i % 3}.npz", {"a": np.arange(3)}, {"format": "t"})
    finally:
        stop.set()
        th.join()
        os.umask(old)
    assert made
    bad = [p for p in made if p.stat().st_mode & stat.S_IWOTH]
    assert not bad, f"{len(bad)} of {len(made)} files world-writable"


# --- one process per output folder ---------------------------------------------------------
@pytest.fixture
def holder(tmp_path):
    """Another process holding the lock of ``tmp_path / "held"``; yields (folder, pid)."""
    d = tmp_path / "held"
    code = ("import sys, time\nfrom core.ensemble import output_lock\n"
            "with output_lock(sys.argv[1], 'shearband holder'):\n"
            "    print('locked', flush=True)\n    time.sleep(600)\n")  # fmt: skip
    p = subprocess.Popen([sys.executable, "-c", code, str(d)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "locked"
        yield d, p
    finally:
        p.kill()
        p.wait(timeout=30)


def _sweep_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("steps = 20\nsamples = 2\n[grid]\nlx = 6\n")
    return f


@pytest.mark.parametrize("command", ["rollout", "rollout --resume", "sweep"])
def test_a_second_process_gets_a_clear_error_naming_the_folder_and_the_pid(
    holder, capsys, command, tmp_path
):
    d, proc = holder
    argv = {
        "rollout": _argv(d),
        "rollout --resume": ["rollout", "--resume", str(d), "--quiet"],
        "sweep": ["sweep", str(_sweep_file(tmp_path)), "--out", str(d), "--quiet"],
    }[command]
    rc, err = _run(argv, capsys)
    _assert_clean_error(rc, err, command, str(d), f"pid {proc.pid}", "in use")
    assert sorted(p.name for p in d.iterdir()) == [".lock"]  # nothing written


def test_run_sweep_takes_the_lock_too(holder, tmp_path):
    d, proc = holder
    sweep = Sweep.from_dict({"steps": 20, "samples": 2, "grid": {"lx": 6}})
    with pytest.raises(ValueError, match=f"pid {proc.pid}"):
        run_sweep(sweep, d)


def test_the_lock_dies_with_its_holder(holder):
    d, proc = holder
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert main(_argv(d)) == 0


def test_another_thread_of_the_same_process_is_refused_and_nesting_is_allowed(tmp_path):
    box = {}
    with E.output_lock(tmp_path, "outer"), E.output_lock(tmp_path, "nested"):

        def other():
            try:
                with E.output_lock(tmp_path):
                    box["got"] = True
            except ValueError as e:
                box["err"] = str(e)

        th = threading.Thread(target=other)
        th.start()
        th.join()
    assert "got" not in box and f"pid {os.getpid()}" in box["err"]
    with E.output_lock(tmp_path):  # released
        pass


def test_two_real_rollouts_into_one_folder(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["--lx", "32", "--steps", "100000000", "--samples", "2", "--quiet", "--no-plots",
            "--out", str(out), "--checkpoint-every", "0.5"]  # fmt: skip
    p = subprocess.Popen([sys.executable, "-m", "shearband", "rollout", *args])
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoint.npz").exists():
            assert time.monotonic() < deadline and p.poll() is None
            time.sleep(0.05)
        config = (out / "config.json").read_bytes()
        rc, err = _run(_argv(out, "--force"), capsys)
        _assert_clean_error(rc, err, "rollout", f"pid {p.pid}")
        assert (out / "config.json").read_bytes() == config
        assert not (out / "result.npz").exists()
    finally:
        p.kill()
        p.wait(timeout=30)


# --- 3. What comes back from disk is validated ---------------------------------------------
def _mid_checkpoint(path: Path) -> tuple[E.EnsemblePlan, object]:
    """A checkpoint of every observable: samples 0-1 finished, 2-3 at t = 13; and the
    uninterrupted run's result."""
    cfg = core.ModelConfig(lx=LX, ly=LY)
    kw = dict(observables=ALL_OBS, snapshot_times=[0, 10, STEPS], snapshot_samples=3)
    plan = core.plan_ensemble(cfg, STEPS, SAMPLES, SEED, **kw)
    r = ER._Runner(plan, 2, "test", path, 1.0)
    first = ER.BatchRun(plan, 0, 2)
    first.run()
    ER._merge(r.data, first.data(), 0)
    r.current = ER.BatchRun(plan, 2, 4)
    r.next_lo = 4
    r.current.advance(13)
    r.save_checkpoint()
    return plan, core.run_ensemble(cfg, STEPS, SAMPLES, SEED, **kw)


def _edit(path: Path, arrays=None, meta=None, digest=True) -> None:
    """Edit a file as a foreign writer would: a valid zip, and (``digest``) a digest that
    matches the edited arrays, so that only the validation of the contents can catch it."""
    with np.load(path) as z:
        a = {k: z[k] for k in z.files}
    m = json.loads(bytes(a.pop("meta")).decode())
    old = m.pop("sha256", None)
    if arrays is not None:
        arrays(a)
    if meta is not None:
        meta(m)
    if digest:
        E.atomic_savez(path, a, m, compress=False)
    else:  # keep the digest of the arrays as they were written
        a["meta"] = np.frombuffer(json.dumps({**m, "sha256": old}).encode(), np.uint8)
        np.savez(path, **a)


def _set(name, index, value):
    def f(a):
        a[name][index] = value

    return f


def _replace(name, fn):
    def f(a):
        a[name] = fn(a[name])

    return f


def _add(name, index, delta):
    def f(a):
        a[name][index] += delta

    return f


CHECKPOINT_EDITS = {
    # name: (array edit, meta edit, words of the message)
    "nan-field": (_set("state__fields", (0, 0, 0), np.nan), None, "state__fields"),
    "field-above-1": (_set("state__fields", (1, 2, 3), 1.5), None, "state__fields"),
    "negative-t": (_set("state__ts", slice(None), -5), None, "state__ts"),
    "done-below-0": (None, lambda m: m["current"].update(done=-3), "current.done"),
    "done-above-steps": (None, lambda m: m["current"].update(done=10**6), "current.done"),
    "broadcasting-field": (_replace("state__fields", lambda v: v[:1]), None, "state__fields"),
    "float32-field": (_replace("state__fields", lambda v: v.astype(np.float32)), None, "dtype"),
    "cost-not-band-sum": (_set("state__costs", 0, 0.25), None, "state__costs"),
    "total-not-field-sum": (_set("state__totals", (1, 0), 3.0), None, "state__totals"),
    "hamming-above-lx": (_set("state__hams", 0, LX + 3), None, "state__hams"),
    "band-not-a-path": (_set("state__bands", (0, slice(0, 2)), [0, 3]), None, "state__bands"),
    "result-avrho-7": (_set("data__avrho", (0, 5), 7.0), None, "data__avrho"),
    "unfinished-row-filled": (_set("data__avrho", (3, 5), 0.5), None, "data__avrho"),
    "activity-sum": (_set("data__activity", (0, 3, 0), 10**6), None, "data__activity"),
    "negative-hist": (_set("data__hamming_hist", (1, 0, 0), -1), None, "data__hamming_hist"),
    "nan-snapshot": (_set("data__snapshots", (0, 1, 0, 0), np.nan), None, "data__snapshots"),
    "recorded-nan": (_set("rec__rec_scalars", (0, 1, 1), np.nan), None, "rec__rec_scalars"),
    "extra-array": (lambda a: a.update(zzz=np.zeros(3)), None, "zzz"),
    "missing-array": (lambda a: a.pop("rec__hist"), None, "rec__hist"),
    "next-lo": (None, lambda m: m.update(next_lo=3), "current.lo"),
    "sample-range": (None, lambda m: m["current"].update(hi=3), "current"),
    "plan-steps": (None, lambda m: m["plan"].update(steps=-1), "plan"),
    "plan-observable": (None, lambda m: m["plan"].update(observables=["avrho", "x"]), "plan"),
    "plan-lx": (None, lambda m: m["plan"]["config"].update(lx=10), "shape"),
    "plan-edited": (None, lambda m: m["plan"].update(snapshot_samples=99), "plan"),
    "rng-even-increment": (
        None,
        lambda m: m["current"]["rng_states"][0]["state"].update(inc=2),
        "rng_states",
    ),
    "rng-missing": (None, lambda m: m["current"]["rng_states"].pop(), "rng_states"),
    "unknown-meta": (None, lambda m: m.update(colour="red"), "colour"),
    "started-false": (None, lambda m: m["current"].update(started=False), "started"),
    "command-not-str": (None, lambda m: m.update(command=5), "command"),
}


@pytest.mark.parametrize("case", sorted(CHECKPOINT_EDITS))
def test_an_edited_checkpoint_is_a_value_error_naming_the_file_and_the_field(tmp_path, case):
    arrays, meta, words = CHECKPOINT_EDITS[case]
    ck = tmp_path / "ck.npz"
    _mid_checkpoint(ck)
    _edit(ck, arrays, meta)
    with pytest.raises(ValueError) as e:
        core.resume_ensemble(ck)
    assert str(ck) in str(e.value) and words in str(e.value), str(e.value)


@pytest.mark.parametrize("kind", ["checkpoint", "result", "chunk"])
def test_an_array_edited_after_writing_fails_its_digest(tmp_path, kind):
    p = tmp_path / "x.npz"
    if kind == "checkpoint":
        _mid_checkpoint(p)
        name, fmt = "data__avrho", EC.CHECKPOINT_FORMAT
    elif kind == "result":
        _result_file(p)
        name, fmt = "obs__avrho", ES.FORMAT
    else:
        run_sweep(_small_sweep(), tmp_path)
        p = sorted((tmp_path / "chunks").glob("*/*.npz"))[0]
        name, fmt = "avrho", "shearband-chunk-1"
    _edit(p, _add(name, (0, 2), 1e-3), digest=False)  # in range: only the digest can tell
    with pytest.raises(ValueError, match="digest"):
        E.read_npz(p, fmt, kind)


def test_an_unedited_mid_run_checkpoint_resumes_to_the_same_result(tmp_path):
    ck = tmp_path / "ck.npz"
    _, ref = _mid_checkpoint(ck)
    _edit(ck)  # rewritten unchanged: still valid
    _same(core.resume_ensemble(ck), ref)


# Edits that crashed the interpreter (the kernels index with them) or ran silently: resumed
# through the CLI in a child process (``child_outcomes``), so that a segfault is a failed
# test, not a dead test run.
KERNEL_EDITS = {
    "band-rows-out-of-range": (_set("state__bands", (0, 3), LY + 5), None, "state__bands"),
    "prev-rows-out-of-range": (_set("state__prevs", (1, 0), -4), None, "state__prevs"),
    "rec-pointer-negative": (_set("rec__rec_ptr", 0, -3), None, "rec__rec_ptr"),
    "snapshot-pointer-negative": (_set("rec__snap_ptr", 1, -1), None, "rec__snap_ptr"),
    "window-pointer-too-big": (_set("rec__win_ptr", 0, 99), None, "rec__win_ptr"),
    "x0-out-of-range": (None, lambda m: m["plan"].update(x0=1000), "x0"),
}


@pytest.mark.parametrize("case", sorted(KERNEL_EDITS))
def test_edits_that_the_kernels_would_index_with_never_reach_them(child_outcomes, case):
    rc, err = child_outcomes[f"edit:{case}"]
    _assert_clean_error(rc, err, "rollout --resume", "checkpoint.npz", KERNEL_EDITS[case][2])


def _small_sweep():
    spec = {"steps": 30, "samples": 4, "chunk": 2,
            "observables": ["avrho", "hamming", "hamming_hist", "activity"],
            "grid": {"lx": 6, "seed": 3}}  # fmt: skip
    return Sweep.from_dict(spec)


CHUNK_EDITS = {
    "avrho-2": (_set("avrho", (0, 3), 2.0), None),
    "nan-hamming": (_set("hamming", (1, 4), np.nan), None),
    "hist-count": (_add("hamming_hist", (0, 1, 2), 5), None),
    "activity-negative": (_set("activity", (0, 2, 0), -1), None),
    "float32": (_replace("avrho", lambda v: v.astype(np.float32)), None),
    "extra-array": (lambda a: a.update(zzz=np.zeros(2)), None),
    "sample-range": (None, lambda m: m.update(lo=1)),
    "broadcasting": (_replace("avrho", lambda v: v[:1]), None),
}


@pytest.mark.parametrize("case", sorted(CHUNK_EDITS))
def test_an_edited_sweep_chunk_is_moved_aside_and_recomputed(tmp_path, capsys, case):
    sweep = _small_sweep()
    run_sweep(sweep, tmp_path)
    p = sweep.points[0]
    chunk = sorted((tmp_path / "chunks" / p.name).glob("*.npz"))[1]
    _edit(chunk, *CHUNK_EDITS[case])
    with pytest.warns(core.ensemble.ChunkWarning, match="unusable"):
        counts = run_sweep(sweep, tmp_path)
    assert counts["computed"] == 1 and counts["reused"] == 1
    assert chunk.with_suffix(".corrupt").exists()
    c = p
    ref = core.run_ensemble(c.config, c.steps, c.samples, c.seed, c.observables)
    _same(core.load_result(tmp_path / f"{p.name}.npz"), ref)


def _result_file(path: Path):
    r = core.run_ensemble(core.ModelConfig(lx=LX, ly=LY), 40, 3, 2, observables=ALL_OBS,
                          snapshot_times=[0, 40], snapshot_samples=2)  # fmt: skip
    r.save(path)
    return r


RESULT_EDITS = {
    "avrho-2": (_set("obs__avrho", (0, 3), 2.0), None, "obs__avrho"),
    "negative-activity": (_set("obs__activity", (1, 2, 0), -3), None, "obs__activity"),
    "snapshot-band-rows": (_set("obs__snapshot_bands", (0, 0, 0), LY), None, "snapshot_bands"),
    "times-decreasing": (_replace("times", lambda t: t[::-1].copy()), None, "times"),
    "times-float": (_replace("times", lambda t: t.astype(float)), None, "times"),
    "config-lx": (None, lambda m: m["config"].update(lx=10), "shape"),
    "samples": (None, lambda m: m.update(samples=5), "shape"),
    "steps-negative": (None, lambda m: m.update(steps=-1), "steps"),
    "extra-array": (lambda a: a.update(zzz=np.zeros(2)), None, "zzz"),
    "missing-config": (None, lambda m: m.pop("config"), "config"),
    "hist-counts": (_add("obs__hamming_hist", (0, 0, 0), 1), None, "obs__hamming_hist"),
}


@pytest.mark.parametrize("case", sorted(RESULT_EDITS))
def test_an_edited_result_is_a_value_error_naming_the_file_and_the_field(tmp_path, case):
    arrays, meta, words = RESULT_EDITS[case]
    p = tmp_path / "result.npz"
    _result_file(p)
    _edit(p, arrays, meta)
    with pytest.raises(ValueError) as e:
        core.load_result(p)
    assert str(p) in str(e.value) and words in str(e.value), str(e.value)


def _add_pickled_member(path: Path) -> None:
    with np.load(path) as z:
        a = {k: z[k] for k in z.files}
    np.savez(path, **a, evil=np.array([{"a": 1}], dtype=object))  # pickled by numpy


@pytest.mark.parametrize("kind", ["result", "checkpoint", "chunk"])
def test_a_pickled_member_is_refused_without_relaying_numpys_allow_pickle_hint(tmp_path, kind):
    p = tmp_path / "x.npz"
    if kind == "result":
        _result_file(p)
    elif kind == "checkpoint":
        _mid_checkpoint(p)
    else:
        sweep = _small_sweep()
        run_sweep(sweep, tmp_path)
        p = sorted((tmp_path / "chunks").glob("*/*.npz"))[0]
    _add_pickled_member(p)
    with pytest.raises(ValueError) as e:
        if kind == "result":
            core.load_result(p)
        elif kind == "checkpoint":
            core.resume_ensemble(p)
        else:
            E.read_npz(p, "shearband-chunk-1", "chunk")
    assert "pickled" in str(e.value) and "allow_pickle" not in str(e.value), str(e.value)


# --- 4. Nothing hangs, nothing explodes ----------------------------------------------------
HUNG_COUNTS = {
    "workers-0": (["sweep", "S", "--cluster", "local", "--workers", "0"], "--workers"),
    "workers-minus-1": (["sweep", "S", "--cluster", "local", "--workers", "-1"], "--workers"),
    "steps-1e19": (["rollout", "--steps", str(10**19), "--out", "O"], "--steps"),
}


@pytest.mark.parametrize("case", list(HUNG_COUNTS))
def test_counts_that_hung_are_refused_at_parse_time(child_outcomes, case):
    args, words = HUNG_COUNTS[case]
    rc, err = child_outcomes[f"count:{case}"]
    _assert_clean_error(rc, err, args[0], words)


@pytest.mark.parametrize(
    "kw,words",
    [
        (dict(lx=4096, ly=4096, samples=1, observables=("avrho",)), ["lx=4096", "ly=4096"]),
        (dict(lx=8, ly=64, samples=2000, observables=("activity",)), ["samples", "activity"]),
        (dict(lx=512, ly=512, samples=2, observables=("snapshots",)), ["snapshots", "lx=512"]),
        (dict(lx=4096, ly=2, samples=4000, observables=("hamming_hist",)), ["hamming_hist"]),
        (dict(lx=8, ly=8, samples=2**20, observables=("avrho", "hamming")), ["samples"]),
    ],
    ids=["lattice", "activity", "snapshots", "hamming_hist", "samples"],
)
def test_a_run_that_does_not_fit_the_memory_is_refused_before_it_allocates(monkeypatch, kw, words):
    monkeypatch.setattr(ER, "available_memory", lambda: 100 << 20)
    cfg = core.ModelConfig(lx=kw.pop("lx"), ly=kw.pop("ly"))
    steps = 50
    times = np.arange(steps + 1)
    with pytest.raises(ValueError) as e:
        core.run_ensemble(cfg, steps, kw.pop("samples"), 0, times=times,
                          snapshot_times=list(range(0, steps + 1, 5)), snapshot_samples=2,
                          **kw)  # fmt: skip
    msg = str(e.value)
    assert "memory" in msg and "available" in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_the_default_batch_shrinks_to_fit_before_a_run_is_refused(monkeypatch):
    monkeypatch.setattr(ER, "available_memory", lambda: 300 << 20)
    plan = core.plan_ensemble(core.ModelConfig(lx=2048, ly=2048), 1, 8, 0, ("band_density",))
    threads, bs = E.prepare_run(plan)
    # 7 lattices of 36 MiB would be the default (256 MiB): only what fits half the room is taken
    assert 1 <= bs < 7 and plan.config.state_bytes(bs) <= 300 << 20


HUGE_LATTICES = {
    "1e6-square": (10**6, 10**6, "lx=1000000"),
    "lx-1e9": (10**9, 2, "lx=1000000000"),
    "16384-square": (16384, 16384, "lx=16384"),
}


def _fits_16384_square() -> bool:
    """16384 x 16384 fits some machines; elsewhere it must be refused."""
    need = 16384 * 16384 * 9 * 2 + 8 * 16384 * 16384 * 4 * 3
    avail = ER.available_memory()
    return avail is None or avail > need


@pytest.mark.parametrize("case", list(HUGE_LATTICES))
def test_huge_lattices_get_a_message_not_an_oom_kill(child_outcomes, case):
    if case == "16384-square" and _fits_16384_square():
        pytest.skip("this machine has the memory for a 16384 x 16384 rollout")
    rc, err = child_outcomes[f"huge:{case}"]
    _assert_clean_error(rc, err, "rollout", "memory", HUGE_LATTICES[case][2])
    assert not (child_outcomes.root / f"huge-{case}" / "config.json").exists()


class _Outcomes(dict):
    root: Path


@pytest.fixture(scope="module")
def child_outcomes(tmp_path_factory):
    """``{case: (exit status, stderr)}`` of the cases of the three tests above, whose failure
    modes (a segmentation fault in a kernel, a hang, an OOM kill) need a process of their own:
    all of them in ONE child interpreter, its address space capped at 4 GiB
    (``inproc.cli_batch``), so that they share its start-up and imports."""
    from inproc import cli_batch

    root = tmp_path_factory.mktemp("child")
    cases = {}
    for case, (arrays, meta, _) in KERNEL_EDITS.items():
        d = root / f"edit-{case}"
        d.mkdir()
        _mid_checkpoint(d / "checkpoint.npz")
        _edit(d / "checkpoint.npz", arrays, meta)
        cases[f"edit:{case}"] = ["rollout", "--resume", str(d), "--quiet"]
    f = _sweep_file(root)
    for case, (args, _) in HUNG_COUNTS.items():
        out = str(root / f"count-{case}")
        cases[f"count:{case}"] = [str(f) if a == "S" else out if a == "O" else a for a in args]
    for case, (lx, ly, _) in HUGE_LATTICES.items():
        if case == "16384-square" and _fits_16384_square():
            continue  # it would run
        out = str(root / f"huge-{case}")
        cases[f"huge:{case}"] = ["rollout", "--lx", str(lx), "--ly", str(ly), "--out", out,
                                 "--quiet"]  # fmt: skip
    outcomes = _Outcomes(cli_batch(cases, timeout=300, mem=4 * GIB))
    outcomes.root = root
    return outcomes


@pytest.mark.parametrize(
    "steps,words", [(10**19, "steps must be <="), (2**62 + 1, "steps must be <="), (-1, ">= 0")]
)
def test_absurd_step_counts_are_refused(steps, words):
    with pytest.raises(ValueError, match=words):
        core.plan_ensemble(core.ModelConfig(lx=8, ly=8), steps, 1, 0)


def test_times_beyond_int64_are_refused():
    with pytest.raises(ValueError, match="times must lie in"):
        core.plan_ensemble(core.ModelConfig(lx=8, ly=8), 100, 1, 0, times=[0, 1e300])


# --- 5. Every bad input gets a clear message -----------------------------------------------
def _cli_cases():
    """(id, argv with placeholders, command, words). F: an existing file; D: a fresh path;
    R: a folder holding a result; K: a folder with a corrupt checkpoint; S: a good sweep file;
    B: a bad TOML file; G: a garbage result; N: a result with a NaN value."""
    return [
        ("out-is-a-file", ["rollout", "--out", "F"], "rollout", "existing file"),
        ("out-under-a-file", ["rollout", "--out", "F/x"], "rollout", "cannot be created"),
        ("out-unwritable", ["rollout", "--out", "/proc/shearband-x"], "rollout", "cannot be"),
        ("threads-0", ["rollout", "--threads", "0", "--out", "D"], "rollout", "--threads"),
        ("threads-minus", ["rollout", "--threads", "-1", "--out", "D"], "rollout", "--threads"),
        ("threads-many", ["rollout", "--threads", "100000", "--out", "D"], "rollout", "--threads"),
        ("steps-0", ["rollout", "--steps", "0", "--out", "D"], "rollout", "--steps"),
        ("steps-negative", ["rollout", "--steps", "-5", "--out", "D"], "rollout", "--steps"),
        ("samples-0", ["rollout", "--samples", "0", "--out", "D"], "rollout", "--samples"),
        ("seed-negative", ["rollout", "--seed", "-1", "--out", "D"], "rollout", "--seed"),
        ("ckpt-every-0", ["rollout", "--checkpoint-every", "0", "--out", "D"], "rollout",
         "checkpoint_every"),
        ("ckpt-every-nan", ["rollout", "--checkpoint-every", "nan", "--out", "D"], "rollout",
         "checkpoint_every"),
        ("ckpt-every-inf", ["rollout", "--checkpoint-every", "inf", "--out", "D"], "rollout",
         "checkpoint_every"),
        ("lx-0", ["rollout", "--lx", "0", "--out", "D"], "rollout", "lx"),
        ("odd-tilted", ["rollout", "--lattice", "tilted", "--ly", "7", "--out", "D"], "rollout",
         "ly must be even"),
        ("refresh", ["rollout", "--refresh", "0.9", "0.1", "--out", "D"], "rollout", "refresh"),
        ("hier-width", ["rollout", "--lattice", "hierarchical", "--generation", "3",
                        "--observables", "width", "--out", "D"], "rollout", "hierarchical"),
        ("result-exists", ["rollout", "--out", "R"], "rollout", "exists"),
        ("resume-missing", ["rollout", "--resume", "D"], "rollout --resume", "no such folder"),
        ("resume-nothing", ["rollout", "--resume", "T"], "rollout --resume", "nothing"),
        ("resume-corrupt", ["rollout", "--resume", "K"], "rollout --resume", "corrupt"),
        ("plot-missing", ["plot", "D"], "plot", "No such file"),
        ("plot-garbage", ["plot", "G"], "plot", "not a readable"),
        ("plot-nan", ["plot", "N"], "plot", "obs__avrho"),
        ("sweep-missing", ["sweep", "D"], "sweep", "No such file"),
        ("sweep-bad-toml", ["sweep", "B"], "sweep", "not valid TOML"),
        ("sweep-threads-0", ["sweep", "S", "--threads", "0", "--out", "D"], "sweep", "--threads"),
        ("sweep-out-file", ["sweep", "S", "--out", "F"], "sweep", "existing file"),
        ("scheduler-not-url", ["sweep", "S", "--scheduler", "login-node", "--out", "D"],
         "sweep", "tcp://HOST:8786"),
        ("scheduler-no-port", ["sweep", "S", "--scheduler", "tcp://host", "--out", "D"],
         "sweep", "port"),
        ("scheduler-silent", ["sweep", "S", "--scheduler", "tcp://127.0.0.1:9", "--timeout",
                              "2", "--out", "D"], "sweep", "no Dask scheduler answered"),
        ("bench-seed", ["bench", "--preset", "smoke", "--seed", "-1", "--out", "D"], "bench",
         "--seed"),
        ("reproduce-workers", ["reproduce", "--list", "--workers", "0"], "reproduce",
         "--workers"),
    ]  # fmt: skip


@pytest.fixture
def places(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = tmp_path / "res"
    main(["rollout", "--lx", "6", "--steps", "5", "--samples", "2", "--out", str(r), "--quiet",
          "--no-plots"])  # fmt: skip
    k = tmp_path / "ck"
    k.mkdir()
    (k / "checkpoint.npz").write_bytes(b"PK\x03\x04 not a checkpoint")
    g = tmp_path / "garbage"
    g.mkdir()
    (g / "result.npz").write_bytes(b"garbage")
    n = tmp_path / "nan"
    n.mkdir()
    (n / "result.npz").write_bytes((r / "result.npz").read_bytes())
    _edit(n / "result.npz", _set("obs__avrho", (0, 1), np.nan))
    b = tmp_path / "bad.toml"
    b.write_text("steps = [")
    return {"T": str(tmp_path), "F": str(f), "R": str(r), "K": str(k), "G": str(g), "N": str(n),
            "S": str(_sweep_file(tmp_path)), "B": str(b), "D": str(tmp_path / "fresh")}  # fmt: skip


SMALL = ["--lx", "8", "--steps", "10", "--samples", "2", "--quiet", "--no-plots"]


@pytest.mark.parametrize("case", _cli_cases(), ids=[c[0] for c in _cli_cases()])
def test_every_bad_cli_input_is_a_message_and_exit_status_2(places, capsys, case):
    _, argv, command, words = case
    if argv[0] == "rollout":  # a small run, should the bad input not be caught
        argv = ["rollout", *SMALL, *argv[1:]]
    argv = [_fill(a, places) for a in argv]
    rc, err = _run(argv, capsys)
    _assert_clean_error(rc, err, command, words)


def _fill(a: str, places) -> str:
    head, sep, tail = a.partition("/")
    return places[head] + sep + tail if head in places else a


SWEEP_CASES = [
    # (id, change to a valid sweep, words)
    ("steps_per_ly-half", {"steps_per_ly": 0.5}, "steps_per_ly"),
    ("steps_per_ly-0", {"steps_per_ly": 0}, "steps_per_ly"),
    ("steps_per_ly-huge", {"steps_per_ly": 2**62}, "steps_per_ly * ly"),
    ("steps-0", {"steps": 0, "steps_per_ly": None}, "steps"),
    ("steps-string", {"steps": "100", "steps_per_ly": None}, "steps"),
    ("steps-bool", {"steps": True, "steps_per_ly": None}, "steps"),
    ("steps-fraction", {"steps": 10.5, "steps_per_ly": None}, "steps"),
    ("samples-0", {"samples": 0}, "samples"),
    ("samples-fraction", {"samples": 2.5}, "samples"),
    ("samples-bool", {"samples": True}, "samples"),
    ("chunk-fraction", {"chunk": 1.5}, "chunk"),
    ("refresh-one-pair-wrong-order", {"grid": {"lx": 8, "refresh": [0.9, 0.1]}}, "grid.refresh"),
    ("refresh-not-a-pair", {"grid": {"lx": 8, "refresh": [0.1, 0.5, 0.9]}}, "grid.refresh"),
    ("grid-5", {"grid": 5}, "grid"),
    ("grid-empty", {"grid": {}}, "grid is empty"),
    ("grid-missing", {"grid": None}, "grid is missing"),
    ("lx-inf", {"grid": {"lx": float("inf")}}, "grid.lx"),
    ("lx-nan", {"grid": {"lx": float("nan")}}, "grid.lx"),
    ("lx-empty-list", {"grid": {"lx": []}}, "grid.lx"),
    ("lx-string", {"grid": {"lx": "16"}}, "grid.lx"),
    ("lx-bool", {"grid": {"lx": [8, True]}}, "grid.lx"),
    ("lx-table", {"grid": {"lx": {"a": 1}}}, "grid.lx"),
    ("lattice", {"grid": {"lattice": "hex"}}, "grid.lattice"),
    ("rho_init", {"grid": {"lx": 8, "rho_init": 2}}, "grid.rho_init"),
    ("seed", {"grid": {"lx": 8, "seed": -1}}, "grid.seed"),
    ("observables-empty", {"observables": []}, "observables"),
    ("observables-unknown", {"observables": ["avrho", "colour"]}, "colour"),
    ("name", {"name": 5}, "name"),
    ("point", {"grid": {"lattice": "tilted", "lx": 8, "ly": 7}}, "grid point"),
    ("not-a-table", None, "table"),
]
BASE = {"steps_per_ly": 10, "samples": 2, "grid": {"lx": [6, 8]}}


@pytest.mark.parametrize("case", SWEEP_CASES, ids=[c[0] for c in SWEEP_CASES])
def test_sweep_files_are_validated_value_by_value(case):
    _, change, words = case
    if change is None:
        d = [1, 2]
    else:
        d = {k: v for k, v in (BASE | change).items() if v is not None}
    with pytest.raises(ValueError) as e:
        Sweep.from_dict(d)
    assert words in str(e.value), str(e.value)


def test_sweep_file_messages_name_the_file_and_the_key(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("steps_per_ly = 10\n[grid]\nlx = inf\n")
    with pytest.raises(ValueError, match=r"s\.toml: grid\.lx = inf"):
        Sweep.from_file(f)


@pytest.mark.parametrize(
    "grid,names",
    [
        ({"lx": 6, "refresh": [0.1, 0.9]}, ["lx=6_refresh=0.1-0.9"]),
        ({"lx": 6, "refresh": [[0, 1], [0.5, 1]]}, ["lx=6_refresh=0-1", "lx=6_refresh=0.5-1"]),
        ({"lx": [6, 8.0]}, ["lx=6", "lx=8.0"]),
    ],
)
def test_natural_sweep_spellings_give_the_points_they_say(grid, names):
    sweep = Sweep.from_dict({"steps": 5, "samples": 1, "observables": "avrho", "grid": grid})
    assert [p.name for p in sweep.points] == names
    assert all(p.observables == ("avrho",) for p in sweep.points)
    if "refresh" in grid and len(names) == 1:
        assert sweep.points[0].config.refresh == (0.1, 0.9)


# --- 6. The trust model of distributed runs (docs/cluster.md) -------------------------------
def test_a_security_object_reaches_the_dask_client():
    """docs/cluster.md: ``open_client(scheduler=..., security=sec)`` connects with ``sec``. A
    ``Security`` that requires encryption must refuse the plain ``tcp://`` scheduler that the
    same call without it reaches."""
    pytest.importorskip("dask.distributed")
    from dask.distributed import LocalCluster, Security

    with LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=None) as lc:  # fmt: skip
        with E.open_client(scheduler=lc.scheduler_address, timeout=10) as client:
            assert client.scheduler_info()["address"] == lc.scheduler_address
        sec = Security(require_encryption=True)
        with pytest.raises(ValueError, match="encryption required.*needs a tls:// scheduler"):
            with E.open_client(scheduler=lc.scheduler_address, timeout=10, security=sec):
                pass


def _doc_test_references(docs: dict[str, str]) -> list[tuple[str, str, str]]:
    """``(doc, test file or "", test name or "")`` of each test that the texts ``docs`` (name:
    text) name: ``tests/test_x.py::test_y``, ``tests/test_x.py`` or a bare ``test_y``."""
    out = []
    for doc, text in docs.items():
        for m in re.finditer(r"\btests/(test_[a-z0-9_]+\.py)(?:::(test_[a-z0-9_]+))?", text):
            out.append((doc, m.group(1), m.group(2) or ""))
        for m in re.finditer(r"(?<![/:\w])(test_[a-z0-9_]+)\b(?!\.py)", text):
            out.append((doc, "", m.group(1)))
    return out


@functools.cache
def _test_functions(tests: Path) -> dict[str, set[str]]:
    """``{test function name: the files of ``tests`` that define it}``."""
    defined: dict[str, set[str]] = {}
    for f in tests.glob("test_*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.FunctionDef) and node.name.startswith("test_"):
                defined.setdefault(node.name, set()).add(f.name)
    return defined


def _missing_tests(refs, tests: Path) -> list[str]:
    """The references of ``refs`` to a file or a test function that ``tests`` does not have."""
    defined = _test_functions(tests)
    missing = []
    for doc, file, name in refs:
        if file and not (tests / file).is_file():
            missing.append(f"{doc}: tests/{file}")
        elif name and not (file in defined.get(name, ()) if file else name in defined):
            missing.append(f"{doc}: {file + '::' if file else ''}{name}")
    return missing


def test_every_test_the_docs_name_exists():
    """The tables of docs/reliability.md (and the other docs) say where each guarantee is
    tested: every file and test they name must exist, so that a renamed or removed test
    cannot leave a guarantee that nothing checks."""
    root = Path(__file__).resolve().parents[1]
    docs = sorted([*(root / "docs").glob("*.md"), root / "README.md"])
    refs = _doc_test_references({d.name: d.read_text() for d in docs})
    assert len(refs) > 100  # the tables are there to be checked
    assert _missing_tests(refs, root / "tests") == []


def test_the_docs_reference_check_finds_a_missing_test():
    text = (
        "| locks | `tests/test_cli.py::test_nothing_such`, `test_nor_this[a]`, tests/test_none.py,"
        " `tests/test_cli.py::test_rollout_writes_result_config_and_figures`, `test_bench.py` |"
    )
    refs = _doc_test_references({"x.md": text})
    assert sorted(refs) == [
        ("x.md", "", "test_nor_this"),
        ("x.md", "test_cli.py", "test_nothing_such"),
        ("x.md", "test_cli.py", "test_rollout_writes_result_config_and_figures"),
        ("x.md", "test_none.py", ""),
    ]
    got = _missing_tests(refs, Path(__file__).resolve().parent)
    assert got == ["x.md: test_cli.py::test_nothing_such", "x.md: tests/test_none.py",
                   "x.md: test_nor_this"]  # fmt: skip


# --- Property tests of the loaders ---------------------------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

PROP = settings(
    max_examples=examples(40),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A mid-run checkpoint, a result and a sweep's chunk, as bytes, with their references."""
    d = tmp_path_factory.mktemp("files")
    _, ref = _mid_checkpoint(d / "ck.npz")
    result = _result_file(d / "result.npz")
    sweep = _small_sweep()
    run_sweep(sweep, d / "sweep")
    chunk = sorted((d / "sweep" / "chunks").glob("*/*.npz"))[1]
    return {
        "checkpoint": ((d / "ck.npz").read_bytes(), ref),
        "result": ((d / "result.npz").read_bytes(), result),
        "chunk": (chunk.read_bytes(), (sweep, d / "sweep", chunk)),
    }


def _outcome(kind, data: bytes, files, where: Path):
    """Load ``data`` as a file of ``kind``: must be a ValueError or exactly the right result."""
    if kind == "checkpoint":
        p = where / "ck.npz"
        p.write_bytes(data)
        try:
            got = core.resume_ensemble(p)
        except ValueError:
            return "refused"
        _same(got, files["checkpoint"][1])
    elif kind == "result":
        p = where / "result.npz"
        p.write_bytes(data)
        try:
            got = core.load_result(p)
        except ValueError:
            return "refused"
        _same(got, files["result"][1])
    else:  # a chunk is never an error: it is used only if valid, else moved aside
        sweep, out, chunk = files["chunk"][1]
        chunk.write_bytes(data)
        counts = run_sweep(sweep, out)
        point = sweep.points[0]
        c = point
        ref = core.run_ensemble(c.config, c.steps, c.samples, c.seed, c.observables)
        _same(core.load_result(out / f"{point.name}.npz"), ref)
        return "refused" if counts["computed"] else "used"
    return "used"


KINDS = st.sampled_from(["checkpoint", "result", "chunk"])


@pytest.mark.filterwarnings("ignore::core.ensemble.ChunkWarning")  # chunks: recomputed
@PROP
@given(kind=KINDS, cut=st.floats(0.0, 0.9999))
def test_a_truncated_file_is_always_refused(files, tmp_path, kind, cut):
    data = files[kind][0]
    assert _outcome(kind, data[: int(cut * len(data))], files, tmp_path) == "refused"


@pytest.mark.filterwarnings("ignore::core.ensemble.ChunkWarning")  # chunks: recomputed
@PROP
@given(kind=KINDS, data=st.binary(max_size=2000))
def test_random_bytes_are_always_refused(files, tmp_path, kind, data):
    assert _outcome(kind, data, files, tmp_path) == "refused"


@pytest.mark.filterwarnings("ignore::core.ensemble.ChunkWarning")  # chunks: recomputed
@PROP
@given(kind=KINDS, where=st.floats(0.0, 0.9999), value=st.integers(0, 255))
def test_a_damaged_byte_is_refused_or_harmless(files, tmp_path, kind, where, value, capsys):
    data = bytearray(files[kind][0])
    data[int(where * len(data))] = value
    _outcome(kind, bytes(data), files, tmp_path)  # refused, or the exact right result


BAD_FLOATS = st.sampled_from([np.nan, np.inf, -np.inf, -7.0, 2.0**40])
BAD_INTS = st.sampled_from([-7, -1, 2**40])


@pytest.mark.filterwarnings("ignore::core.ensemble.ChunkWarning")  # chunks: recomputed
@PROP
@given(kind=KINDS, pick=st.floats(0.0, 0.9999), at=st.floats(0.0, 0.9999), data=st.data())
def test_an_impossible_value_written_by_a_foreign_writer_is_refused_or_harmless(
    files, tmp_path, kind, pick, at, data
):
    """Any array, any element, a value no run produces, and a digest that matches the edit:
    only the validation of the contents stands between it and the kernels."""
    p = tmp_path / "edit.npz"
    p.write_bytes(files[kind][0])
    with np.load(p) as z:
        names = sorted(k for k in z.files if k != "meta" and z[k].size)
    name = names[int(pick * len(names))]

    def edit(a):
        v = a[name].reshape(-1).copy()
        bad = BAD_FLOATS if v.dtype.kind == "f" else BAD_INTS
        v[int(at * v.size)] = data.draw(bad)
        a[name] = v.reshape(a[name].shape)

    _edit(p, edit)
    _outcome(kind, p.read_bytes(), files, tmp_path)  # refused, or the exact right result
