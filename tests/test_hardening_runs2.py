"""Hardening of runs, sweeps, Dask and the CLI, round two (tracker issue 17): no hang, no
overwrite, no traceback.

Like ``test_hardening_runs.py``, each test drives a public entry point and checks the exact
outcome. A case whose failure mode is a hang (a silent Dask scheduler, a FIFO in place of a
file, a grid of a million points, a run of 10**11 years) or a crash (a full disk under HDF5)
runs in a subprocess with a timeout, so that the old behaviour is a failed test, not a dead
test run.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from inproc import bounded
from test_hardening_runs import (
    SMALL,
    Crash,
    _argv,
    _assert_clean_error,
    _crash_after,
    _reference,
    _run,
    _same,
    _sweep_file,
    crashed,  # noqa: F401  (a fixture)
)

import core
import core.ensemble as E
from core.ensemble import Sweep, run_sweep
from core.ensemble import runner as ER
from core.ensemble import sweep as ESW
from shearband.cli import main

ROOT = os.geteuid() == 0


@pytest.fixture
def crashed_run(request):
    """``test_hardening_runs.crashed``: a rollout folder whose run died after a few
    checkpointed blocks (8 x 6, 60 steps, 4 samples)."""
    return request.getfixturevalue("crashed")


# --- helpers -------------------------------------------------------------------------------
class Peer:
    """A TCP listener on 127.0.0.1 that is not a (working) Dask scheduler: ``kind`` says what
    it does with every connection it accepts."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.port = self.sock.getsockname()[1]
        self.conns: list[socket.socket] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        self.sock.settimeout(0.2)
        while not self.stop.is_set():
            try:
                c, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(c)
            with contextlib.suppress(OSError):
                if self.kind == "http":  # like any HTTP server: answer what the client sends
                    c.settimeout(5)
                    if c.recv(4096):
                        c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
                elif self.kind == "ssh":
                    c.sendall(b"SSH-2.0-OpenSSH_9.6\r\n")
                elif self.kind == "huge-length":  # a length prefix of 2**64 - 1, then nothing
                    c.sendall(b"\xff" * 8)
                elif self.kind == "closes":
                    c.close()
                elif self.kind == "dask-then-silent":  # a valid handshake, then nothing
                    c.sendall(_dask_handshake())

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        for c in [*self.conns, self.sock]:
            with contextlib.suppress(OSError):
                c.close()


def _dask_handshake() -> bytes:
    import msgpack

    msg = msgpack.dumps({"compression": None, "python": [3, 11, 7], "pickle-protocol": 5})
    body = struct.pack("<QQ", 1, len(msg)) + msg
    return struct.pack("<Q", len(body)) + body


@pytest.fixture
def peer(request):
    p = Peer(request.param)
    yield p
    p.close()


def _timed_cli(args, timeout=60):
    """``shearband ARGS`` in this process, in a thread that the test waits for at most
    ``timeout`` seconds (``inproc.bounded``: a hang is a failed test, not a dead test run):
    (exit status or "timeout", stderr, wall seconds)."""
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf):
        rc, wall = bounded(main, args, timeout)
    return rc, buf.getvalue(), wall


def _tree(d: Path) -> dict[str, bytes | None]:
    """Every entry under ``d`` (but ``.lock``) with its bytes (None: not a regular file)."""
    out = {}
    for p in sorted(d.rglob("*")):
        if p.name == ".lock":
            continue
        out[str(p.relative_to(d))] = p.read_bytes() if p.is_file() and not p.is_symlink() else None
    return out


@contextlib.contextmanager
def _tmpfs(where: Path, size: str, options: str = ""):
    """A tmpfs of ``size`` mounted on ``where`` for the block (root only: skips otherwise)."""
    if not ROOT:
        pytest.skip("needs root to mount a tmpfs (CI runs as root)")
    where.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (f",{options}" if options else "")
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)],
                       capture_output=True, text=True)  # fmt: skip
    if p.returncode != 0:
        pytest.skip(f"mount -t tmpfs failed here: {p.stderr.strip() or p.returncode}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


# --- 1 and 8. Dask schedulers that do not answer, and peers that are not Dask ---------------
def test_a_silent_scheduler_is_an_error_within_the_users_timeout(tmp_path):
    """A listener that accepts and never answers: the sweep ran > 90 s; now it ends within
    --timeout (1 s) and a grace of a few seconds."""
    p = Peer("silent")
    try:
        args = ["sweep", str(_sweep_file(tmp_path)), "--scheduler", f"tcp://127.0.0.1:{p.port}",
                "--timeout", "1", "--out", str(tmp_path / "o"), "--quiet"]  # fmt: skip
        rc, err, wall = _timed_cli(args, timeout=60)
    finally:
        p.close()
    _assert_clean_error(rc, err, "sweep", "no Dask scheduler answered", "within 1 s")
    assert 1 <= wall < 1 + 6, wall


@pytest.mark.parametrize(
    "peer,words",
    [
        ("http", "'HTTP/1.1 400 Bad Request'"),
        ("ssh", "'SSH-2.0-OpenSSH_9.6'"),
        ("huge-length", "length"),
        ("closes", "closed the connection"),
    ],
    indirect=["peer"],
)
def test_a_peer_that_is_not_dask_is_called_so_and_nothing_is_allocated_from_its_bytes(
    tmp_path, peer, words
):
    """An HTTP server made the driver allocate 3.07 EiB (a traceback); the bytes a peer sends
    are judged before anything is sized from them."""
    args = ["sweep", str(_sweep_file(tmp_path)), "--scheduler", f"tcp://127.0.0.1:{peer.port}",
            "--timeout", "1", "--out", str(tmp_path / "o"), "--quiet"]  # fmt: skip
    rc, err, wall = _timed_cli(args, timeout=60)  # in this process: an allocation of 3 EiB
    _assert_clean_error(rc, err, "sweep", "not a Dask scheduler", words)  # is a MemoryError
    assert "EiB" not in err and "MemoryError" not in err
    assert wall < 1 + 6, wall
    assert not (tmp_path / "o" / "lx=6.npz").exists()


@pytest.mark.parametrize("peer", ["dask-then-silent"], indirect=True)
def test_a_scheduler_that_greets_and_then_stalls_is_an_error_within_the_timeout(tmp_path, peer):
    args = ["sweep", str(_sweep_file(tmp_path)), "--scheduler", f"tcp://127.0.0.1:{peer.port}",
            "--timeout", "1", "--out", str(tmp_path / "o"), "--quiet"]  # fmt: skip
    rc, err, wall = _timed_cli(args, timeout=60)
    _assert_clean_error(rc, err, "sweep", "no Dask scheduler answered")
    assert wall < 1 + 8, wall


def test_a_real_scheduler_passes_the_probe():
    pytest.importorskip("dask.distributed")
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=None) as lc:  # fmt: skip
        with E.open_client(scheduler=lc.scheduler_address, timeout=10) as client:
            assert client.scheduler_info()["address"] == lc.scheduler_address


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "1e300", "x"])
def test_a_bad_timeout_is_refused_at_parse_time(tmp_path, capsys, value):
    argv = ["sweep", str(_sweep_file(tmp_path)), "--timeout", value, "--out", str(tmp_path / "o")]
    rc, err = _run(argv, capsys)
    _assert_clean_error(rc, err, "sweep", "--timeout")
    assert not (tmp_path / "o").exists()


def test_local_workers_beyond_the_memory_are_refused_with_an_estimate(monkeypatch):
    from core.ensemble import distributed as ED

    monkeypatch.setattr(ED, "available_memory", lambda: 4 << 30)
    with pytest.raises(ValueError, match=r"1024 .*worker processes need about .* 4\.0 GiB"):
        with E.open_client("local", workers=1024):
            pass


def test_sweep_threads_per_task_are_capped_at_parse_time(tmp_path, capsys):
    argv = ["sweep", str(_sweep_file(tmp_path)), "--threads", str(2**40), "--out",
            str(tmp_path / "o")]  # fmt: skip
    rc, err = _run(argv, capsys)
    _assert_clean_error(rc, err, "sweep", "--threads")


# --- 3. Nothing but a regular file is read as a checkpoint, chunk, result or lock ----------
def _fifo(p: Path) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    os.mkfifo(p)
    return p


@pytest.mark.parametrize(
    "case",
    ["resume-checkpoint-fifo", "rerun-over-a-fifo-checkpoint", "resume-result-fifo",
     "plot-result-fifo", "export-result-fifo", "checkpoint-is-dev-zero", "lock-fifo"],
)  # fmt: skip
def test_a_fifo_or_device_in_place_of_a_file_is_refused_not_read(tmp_path, case):
    d = tmp_path / "run"
    d.mkdir()
    if case in ("resume-checkpoint-fifo", "rerun-over-a-fifo-checkpoint"):
        _fifo(d / "checkpoint.npz")
    elif case == "checkpoint-is-dev-zero":
        (d / "checkpoint.npz").symlink_to("/dev/zero")
    elif case == "lock-fifo":
        _fifo(d / ".lock")
    else:
        _fifo(d / "result.npz")
        (d / "checkpoint.npz").write_bytes(b"not read")
    args, command, words = {
        "resume-checkpoint-fifo": (["rollout", "--resume", str(d), "--quiet"],
                                   "rollout --resume", "named pipe"),
        "rerun-over-a-fifo-checkpoint": (["rollout", *SMALL, "--out", str(d)], "rollout",
                                         "named pipe"),
        "resume-result-fifo": (["rollout", "--resume", str(d), "--quiet"], "rollout --resume",
                               "named pipe"),
        "plot-result-fifo": (["plot", str(d)], "plot", "named pipe"),
        "export-result-fifo": (["export", str(d), "--netcdf", str(tmp_path / "x.nc")], "export",
                               "named pipe"),
        "checkpoint-is-dev-zero": (["rollout", "--resume", str(d), "--quiet"],
                                   "rollout --resume", "character device"),
        "lock-fifo": (["rollout", *SMALL, "--out", str(d)], "rollout", "named pipe"),
    }[case]  # fmt: skip
    before = _tree(d)
    rc, err, wall = _timed_cli(args, timeout=60)
    _assert_clean_error(rc, err, command, "not a regular file", words)
    assert _tree(d) == before


def test_a_fifo_chunk_is_moved_aside_and_recomputed_without_blocking(tmp_path):
    sweep_file = _sweep_file(tmp_path)
    out = tmp_path / "o"
    assert main(["sweep", str(sweep_file), "--out", str(out), "--quiet"]) == 0
    ref = core.load_result(out / "lx=6.npz")
    chunk = sorted((out / "chunks").glob("*/*.npz"))[0]
    chunk.unlink()
    _fifo(chunk)
    with pytest.warns(E.ChunkWarning) as seen:  # a blocked read is a timeout, not a hang
        rc, err, _ = _timed_cli(["sweep", str(sweep_file), "--out", str(out), "--quiet"], 120)
    assert rc == 0, err
    words = [str(w.message) for w in seen]
    assert any("not a regular file" in w and "named pipe" in w for w in words), words
    assert chunk.is_file() and chunk.with_suffix(".corrupt").exists()
    _same(core.load_result(out / "lx=6.npz"), ref)


def test_a_fifo_config_json_is_replaced_from_the_checkpoint_not_read(crashed_run):
    a_run = crashed_run
    (a_run / "config.json").unlink()
    _fifo(a_run / "config.json")
    rc, err, _ = _timed_cli(["rollout", "--resume", str(a_run), "--quiet"], timeout=120)
    assert rc == 0, err
    assert json.loads((a_run / "config.json").read_text())["steps"] == 60
    _same(core.load_result(a_run), _reference())


def test_a_symlinked_lock_file_is_refused_and_its_target_untouched(tmp_path, capsys):
    d = tmp_path / "run"
    d.mkdir()
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    (d / ".lock").symlink_to(target)
    rc, err = _run(["rollout", *SMALL, "--out", str(d)], capsys)
    _assert_clean_error(rc, err, "rollout", ".lock", "symbolic link")
    assert target.read_text() == "keep me"


@contextlib.contextmanager
def _unblocked(fifo: Path, after: float = 3.0):
    """Should a reader block on ``fifo`` (the bug), a writer comes after ``after`` seconds,
    sends a byte and leaves: the test then fails instead of hanging."""
    stop = threading.Event()

    def writer():
        if stop.wait(after):
            return
        while not stop.is_set():
            try:
                fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:  # no reader yet
                time.sleep(0.05)
                continue
            with contextlib.suppress(OSError):
                os.write(fd, b"x")
            os.close(fd)

    th = threading.Thread(target=writer, daemon=True)
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join(timeout=5)


def test_every_loader_refuses_a_fifo_at_the_api_too(tmp_path):
    f = _fifo(tmp_path / "x.npz")
    for load in (core.load_result, E.read_checkpoint_meta, core.resume_ensemble):
        with _unblocked(f), pytest.raises(ValueError, match="not a regular file"):
            load(f)


# --- 4. A grid too large to check is refused at once, with its count and estimate ---------
def test_a_million_point_grid_is_refused_at_once_with_its_count(tmp_path):
    f = tmp_path / "big.toml"
    lx, seed = ", ".join(map(str, range(2, 1002))), ", ".join(map(str, range(1000)))
    f.write_text(f"steps = 10\nsamples = 1\n[grid]\nlx = [{lx}]\nseed = [{seed}]\n")
    rc, err, wall = _timed_cli(["sweep", str(f), "--out", str(tmp_path / "o")], timeout=60)
    _assert_clean_error(rc, err, "sweep", "1,000,000 points", "lx: 1000", "seed: 1000",
                        f"{ESW.MAX_POINTS:,}", "--force")  # fmt: skip
    assert wall < 15, wall
    assert not (tmp_path / "o").exists()


def test_a_sweep_reports_its_points_and_cost_before_it_runs(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text("steps = 20\nsamples = 2\n[grid]\nlx = [6, 8]\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "2 points" in first and "site-steps" in first and "core time" in first, first
    assert " about " in first or " under 0.1 s " in first, first


def test_force_lifts_the_point_cap(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(ESW, "MAX_POINTS", 1)
    f = tmp_path / "s.toml"
    f.write_text("steps = 5\nsamples = 1\n[grid]\nlx = [6, 8]\n")
    rc, err = _run(["sweep", str(f), "--out", str(tmp_path / "o"), "--quiet"], capsys)
    _assert_clean_error(rc, err, "sweep", "2 points", "--force")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--quiet", "--force"]) == 0
    assert (tmp_path / "o" / "lx=8.npz").exists()


def test_a_sweep_beyond_the_horizon_is_refused_unless_forced(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(f"steps = {2**62}\nsamples = 1000\n[grid]\nlx = [64, 128]\n")
    rc, err, _ = _timed_cli(["sweep", str(f), "--out", str(tmp_path / "o")], timeout=60)
    _assert_clean_error(rc, err, "sweep", "years", "horizon", "--force")
    assert not (tmp_path / "o").exists()


# --- 6. An output is never one of the inputs ------------------------------------------------
@pytest.fixture
def result_dir(tmp_path):
    r = tmp_path / "res"
    main(["rollout", *SMALL, "--lx", "6", "--out", str(r)])
    return r


@pytest.mark.parametrize("how", ["same-path", "symlink", "hard-link", "file-run", "config-json"])
def test_export_never_replaces_its_input_whatever_force_says(result_dir, capsys, how):
    pytest.importorskip("xarray")
    res = result_dir / "result.npz"
    run, out = str(result_dir), res
    if how == "symlink":
        out = result_dir.parent / "link.nc"
        out.symlink_to(res)
    elif how == "hard-link":
        out = result_dir.parent / "hard.nc"
        os.link(res, out)
    elif how == "file-run":
        run = str(res)
    elif how == "config-json":
        out = result_dir / "config.json"
    before = _tree(result_dir)
    rc, err = _run(["export", run, "--netcdf", str(out), "--force"], capsys)
    _assert_clean_error(rc, err, "export", str(out))
    assert ("is the input" in err) or ("file of the run folder" in err), err
    assert _tree(result_dir) == before
    core.load_result(result_dir)


def test_plot_never_replaces_its_input(tmp_path, result_dir, capsys):
    fake = tmp_path / "pngs"
    fake.mkdir()
    shutil.copy(result_dir / "result.npz", fake / "avrho.png")  # a result under a PNG's name
    before = (fake / "avrho.png").read_bytes()
    rc, err = _run(["plot", str(fake / "avrho.png"), "--out", str(fake)], capsys)
    _assert_clean_error(rc, err, "plot", "is the input")
    assert (fake / "avrho.png").read_bytes() == before


# --- 13. Messages say what is wrong, in the user's terms -----------------------------------
@pytest.mark.parametrize("content,words", [(b"x", "not a zip"), (b"", "empty"),
                                           (b"\x93NUMPY\x01\x00", "not a zip")])  # fmt: skip
@pytest.mark.parametrize("command", ["plot", "export", "rollout --resume"])
def test_a_file_that_is_not_an_npz_is_called_what_it_is(tmp_path, capsys, content, words, command):
    d = tmp_path / "run"
    d.mkdir()
    name = "checkpoint.npz" if command == "rollout --resume" else "result.npz"
    (d / name).write_bytes(content)
    argv = {
        "plot": ["plot", str(d / name)],
        "export": ["export", str(d / name), "--netcdf", str(tmp_path / "x.nc")],
        "rollout --resume": ["rollout", "--resume", str(d), "--quiet"],
    }[command]
    rc, err = _run(argv, capsys)
    _assert_clean_error(rc, err, command, str(d / name), words)
    assert "pickle" not in err


# slow (~2.3 s): a tmpfs filled to the brim; the fast tier keeps the other export errors
@pytest.mark.slow
def test_a_full_disk_during_export_is_one_clean_line_and_leaves_no_partial_file(tmp_path):
    """A full tmpfs: the export was a segmentation fault after HDF5's internal dump, and left
    its temporary file behind."""
    pytest.importorskip("xarray")
    big = tmp_path / "big"
    main(["rollout", "--lx", "32", "--steps", "200", "--samples", "4", "--observables", "avrho",
          "hamming", "activity", "--quiet", "--no-plots", "--out", str(big)])  # fmt: skip
    with _tmpfs(tmp_path / "full", "8k") as full:
        out = full / "x.nc"
        p = subprocess.run([sys.executable, "-m", "shearband", "export", str(big), "--netcdf",
                            str(out)], capture_output=True, text=True, timeout=120)  # fmt: skip
        assert p.returncode == 2, (p.returncode, p.stderr)
        assert p.stderr.strip().splitlines() == [
            f"shearband export: cannot write {out}: No space left on device"
        ], p.stderr
        assert list(full.iterdir()) == []


def test_an_unwritable_folder_is_named_not_the_hidden_temporary(tmp_path, result_dir, capsys):
    pytest.importorskip("xarray")
    if ROOT:
        ctx = _tmpfs(tmp_path / "ro", "64k", "ro")
    else:
        (tmp_path / "ro").mkdir()
        (tmp_path / "ro").chmod(0o555)
        ctx = contextlib.nullcontext(tmp_path / "ro")
    with ctx as ro:
        out = ro / "x.nc"
        rc, err = _run(["export", str(result_dir), "--netcdf", str(out)], capsys)
        _assert_clean_error(rc, err, "export", f"cannot write {out}")
        assert ".tmp" not in err and ".x.nc." not in err, err


def test_an_atomic_write_that_fails_names_the_file_not_the_temporary(tmp_path, monkeypatch):
    real = os.open

    def denied(path, flags, *a, **k):
        if str(path).endswith(".tmp"):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", denied)
    with pytest.raises(OSError) as e:
        E.atomic_write_text(tmp_path / "config.json", "{}")
    assert str(e.value) == f"cannot write {tmp_path / 'config.json'}: Permission denied"
    assert e.value.errno == errno.EACCES


# --- 15. A folder describes one run --------------------------------------------------------
def test_a_checkpoint_copied_from_another_run_is_refused_not_resumed(
    crashed_run, tmp_path, monkeypatch, capsys
):
    a_run = crashed_run
    other = tmp_path / "other"
    undo = _crash_after(monkeypatch, 2)
    with pytest.raises(Crash):
        main(_argv(other, "--checkpoint-every", "1e-9", "--steps", "40"))
    undo()
    shutil.copy(a_run / "checkpoint.npz", other / "checkpoint.npz")  # A's checkpoint in B
    before = _tree(other)
    rc, err = _run(["rollout", "--resume", str(other), "--quiet"], capsys)
    _assert_clean_error(rc, err, "rollout --resume", "config.json", "checkpoint.npz",
                        "describe different runs", "steps")  # fmt: skip
    assert _tree(other) == before


def test_a_complete_folder_never_deletes_a_checkpoint_of_another_run(
    crashed_run, result_dir, capsys
):
    a_run = crashed_run
    shutil.copy(a_run / "checkpoint.npz", result_dir / "checkpoint.npz")
    before = _tree(result_dir)
    rc, err = _run(["rollout", "--resume", str(result_dir), "--quiet"], capsys)
    _assert_clean_error(rc, err, "rollout --resume", "describe different runs")
    assert _tree(result_dir) == before


# --- 16. An empty path is refused everywhere a path is taken ------------------------------
@pytest.mark.parametrize(
    "argv",
    [
        ["rollout", *SMALL, "--out", ""],
        ["rollout", "--resume", ""],
        ["sweep", ""],
        ["sweep", "S", "--out", ""],
        ["export", "", "--netcdf", "x.nc"],
        ["export", "R", "--netcdf", ""],
        ["plot", ""],
        ["plot", "R", "--out", ""],
        ["bench", "--preset", "smoke", "--out", ""],
        ["reproduce", "--no-run", "--out", ""],
        ["rollout", *SMALL, "--out", "  "],
    ],
    ids=["rollout-out", "resume", "sweep-config", "sweep-out", "export-run", "export-netcdf",
         "plot-dir", "plot-out", "bench-out", "reproduce-out", "rollout-out-blank"],
)  # fmt: skip
def test_an_empty_path_is_refused_everywhere(tmp_path, result_dir, capsys, monkeypatch, argv):
    s = _sweep_file(tmp_path)
    argv = [{"S": str(s), "R": str(result_dir)}.get(a, a) for a in argv]
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    rc, err = _run(argv, capsys)
    _assert_clean_error(rc, err, argv[0], "empty")
    assert list(cwd.iterdir()) == []


@pytest.mark.parametrize("call", ["output_lock", "run_sweep", "load_result"])
def test_an_empty_path_is_refused_by_the_api(tmp_path, monkeypatch, call):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="empty"):
        if call == "output_lock":
            with E.output_lock(""):
                pass
        elif call == "run_sweep":
            run_sweep(Sweep.from_dict({"steps": 5, "samples": 1, "grid": {"lx": 6}}), "")
        else:
            core.load_result("")
    assert list(tmp_path.iterdir()) == []


# --- 17. A run beyond the horizon is refused with its estimate -----------------------------
def test_a_run_of_ten_to_the_eleven_years_is_refused_with_its_estimate(tmp_path):
    out = tmp_path / "o"
    args = ["rollout", "--lx", "8", "--samples", "2", "--steps", str(2**62), "--quiet",
            "--no-plots", "--out", str(out)]  # fmt: skip
    rc, err, wall = _timed_cli(args, timeout=60)
    _assert_clean_error(rc, err, "rollout", "years", "horizon", "--force")
    assert wall < 30
    assert not (out / "config.json").exists()


def test_a_run_prints_its_estimate_before_it_starts(tmp_path, capsys):
    assert main(["rollout", *SMALL, "--out", str(tmp_path / "o")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("estimate:") and "site-steps" in first and "core(s)" in first, first
    assert " about " in first or " under 0.1 s " in first, first


def test_force_starts_a_run_beyond_the_horizon(tmp_path, capsys, monkeypatch):
    from core.ensemble import estimate

    monkeypatch.setattr(estimate, "HORIZON_SECONDS", 1e-12)
    rc, err = _run(["rollout", *SMALL, "--out", str(tmp_path / "o")], capsys)
    _assert_clean_error(rc, err, "rollout", "horizon", "--force")
    assert main(["rollout", *SMALL, "--out", str(tmp_path / "o"), "--force"]) == 0
    assert (tmp_path / "o" / "result.npz").exists()


def test_a_resume_reports_what_is_left(crashed_run, capsys):
    a_run = crashed_run
    assert main(["rollout", "--resume", str(a_run), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "sample-steps done" in out and "left" in out, out


# --- Not covered before: a worker killed mid-chunk, a disk that fills, every bit flipped ---
@pytest.mark.slow
def test_a_worker_sigkilled_mid_chunk_loses_nothing_and_changes_nothing(tmp_path):
    """The kill is proven to land mid-chunk: a worker plugin logs every task's start and end,
    the killed worker's last entry is a start without an end, and chunks were still pending
    (fewer on disk than the sweep has). The result equals the uninterrupted sweep's."""
    pytest.importorskip("dask.distributed")
    import signal

    from distributed.diagnostics.plugin import WorkerPlugin

    log = tmp_path / "tasks.log"

    class Spy(WorkerPlugin):  # defined here: cloudpickle ships it by value
        def __init__(self, path):
            self.path = path

        def transition(self, key, start, finish, **kw):
            if "executing" in (start, finish):
                with open(self.path, "a") as f:
                    f.write(f"{os.getpid()} {start} {finish} {key}\n")

    spec = {"steps_per_ly": 5000, "samples": 8, "chunk": 1, "observables": ["avrho", "hamming"],
            "grid": {"lattice": "site", "lx": [24, 32], "seed": 1}}  # fmt: skip
    sweep = Sweep.from_dict(spec)
    total = len(sweep.tasks())
    out = tmp_path / "o"
    with E.open_client("local", workers=2) as client:
        client.register_plugin(Spy(str(log)))
        pids = set(client.run(os.getpid).values())
        box = {}
        th = threading.Thread(target=lambda: box.update(r=run_sweep(sweep, out, client=client)))
        th.start()
        deadline = time.monotonic() + 240
        victim = None
        while victim is None:
            assert time.monotonic() < deadline and th.is_alive()
            done = list((out / "chunks").glob("*/*.npz")) if (out / "chunks").exists() else []
            if done and log.exists():
                last = {}
                for line in log.read_text().splitlines():
                    pid, start, finish, _ = line.split(" ", 3)
                    last[int(pid)] = finish
                busy = [p for p, f in last.items() if f == "executing" and p in pids]
                if busy:
                    victim = busy[0]
                    on_disk = len(done)
                    os.kill(victim, signal.SIGKILL)
                    break
            time.sleep(0.02)
        th.join(timeout=300)
        assert not th.is_alive()
    entries = [ln.split(" ") for ln in log.read_text().splitlines()]
    mine = [e for e in entries if int(e[0]) == victim]
    assert mine[-1][2] == "executing", "the victim was not mid-chunk when it died"
    assert on_disk < total, "every chunk was done before the kill"
    assert box["r"]["computed"] == total
    ref_out = tmp_path / "ref"
    run_sweep(sweep, ref_out)  # the uninterrupted sweep, in-process
    for p in sweep.points:
        _same(core.load_result(out / f"{p.name}.npz"), core.load_result(ref_out / f"{p.name}.npz"))


def test_a_disk_that_fills_between_two_checkpoints(tmp_path, monkeypatch, capsys):
    """A tmpfs with room for one checkpoint and not two: the first one (at the start) is
    written, every later one fails with a CheckpointWarning and keeps it, the run goes on, and
    the result is either written or a clean error that keeps the checkpoint."""
    args = ["--lx", "48", "--ly", "48", "--steps", "120", "--samples", "2", "--seed", "3",
            "--observables", "avrho", "hamming", "--quiet", "--no-plots"]  # fmt: skip
    probe = tmp_path / "probe"
    undo = _crash_after(monkeypatch, 1)
    with pytest.raises(Crash):
        main(["rollout", *args, "--out", str(probe), "--checkpoint-every", "3600"])
    undo()
    size = (probe / "checkpoint.npz").stat().st_size
    page = 4096
    room = (-(-size // page) + 3) * page + (size // 2 // page) * page  # one, not two
    ref = core.run_ensemble(core.ModelConfig(lx=48, ly=48), 120, 2, 3, ("avrho", "hamming"))
    monkeypatch.setattr(ER, "_block_steps", lambda plan, n: 10)
    with _tmpfs(tmp_path / "small", str(room)) as small:
        out = small / "run"
        with pytest.warns(E.CheckpointWarning, match="No space left on device") as w:
            rc, err = _run(["rollout", *args, "--out", str(out), "--checkpoint-every", "1e-9"],
                           capsys)  # fmt: skip
        assert len([x for x in w if "not written" in str(x.message)]) >= 2
        assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
        if rc == 0:
            _same(core.load_result(out), ref)
            assert not (out / "checkpoint.npz").exists()
        else:
            _assert_clean_error(rc, err, "rollout", "cannot write", "No space left on device")
            keep = tmp_path / "keep"
            shutil.copytree(out, keep)
            assert main(["rollout", "--resume", str(keep), "--quiet"]) == 0
            _same(core.load_result(keep), ref)


def _tiny_checkpoint(path: Path):
    """The smallest mid-run checkpoint (4 x 2 lattice, 2 samples, one finished, the other at
    t = 2 of 6) and the uninterrupted run's result."""
    cfg = core.ModelConfig(lx=4, ly=2)
    kw = dict(observables=("band_density",), times=[0, 3, 6])
    plan = core.plan_ensemble(cfg, 6, 2, 3, **kw)
    r = ER._Runner(plan, 1, "t", path, 1.0)
    first = ER.BatchRun(plan, 0, 1)
    first.run()
    ER._merge(r.data, first.data(), 0)
    r.current = ER.BatchRun(plan, 1, 2)
    r.next_lo = 2
    r.current.advance(2)
    r.save_checkpoint()
    return core.run_ensemble(cfg, 6, 2, 3, **kw)


def _runner_state(r: ER._Runner):
    cur = r.current
    arrays, meta = cur.to_arrays()
    return (r.plan, r.batch_size, r.next_lo, r.every, r.command, r.info, meta,
            {k: v.tobytes() for k, v in r.data.items()},
            {k: (v.dtype.str, v.shape, v.tobytes()) for k, v in arrays.items()})  # fmt: skip


def _scan(path: Path, ref, variants) -> dict[str, int]:
    """Load every variant of the checkpoint at ``path``: each must be refused with a
    ValueError or load to exactly the original state (a deterministic run from the same state
    is the same run; a variant whose state differs is resumed and must give ``ref``)."""
    good = path.read_bytes()
    want = _runner_state(ER._Runner.load(path))
    q = path.with_name("variant.npz")
    counts = {"refused": 0, "same-state": 0, "resumed": 0}
    for data in variants(good):
        q.write_bytes(data)
        try:
            r = ER._Runner.load(q)
        except ValueError:
            counts["refused"] += 1
            continue
        if _runner_state(r) == want:
            counts["same-state"] += 1
            continue
        _same(core.resume_ensemble(q), ref)
        counts["resumed"] += 1
    return counts


def _inverted(good: bytes, stride: int = 1):
    for i in range(0, len(good), stride):
        b = bytearray(good)
        b[i] ^= 0xFF
        yield bytes(b)


def test_every_eleventh_byte_of_a_checkpoint_inverted_is_refused_or_harmless(tmp_path):
    """The fast tier: bytes 0, 11, 22, ... XOR 0xFF (about 530 variants, a few seconds); the
    slow tier below inverts every byte, then flips every bit."""
    ck = tmp_path / "ck.npz"
    ref = _tiny_checkpoint(ck)
    counts = _scan(ck, ref, lambda good: _inverted(good, 11))
    assert sum(counts.values()) == -(-ck.stat().st_size // 11)
    assert counts["refused"] > 0.5 * sum(counts.values()), counts


@pytest.mark.slow
def test_every_byte_of_a_checkpoint_inverted_is_refused_or_harmless(tmp_path):
    """Each of the ~5,800 bytes XOR 0xFF, one at a time (about 30 s)."""
    ck = tmp_path / "ck.npz"
    ref = _tiny_checkpoint(ck)
    counts = _scan(ck, ref, _inverted)
    assert sum(counts.values()) == ck.stat().st_size
    assert counts["refused"] > 0.5 * ck.stat().st_size, counts


@pytest.mark.slow
def test_every_bit_of_a_checkpoint_flipped_is_refused_or_harmless(tmp_path):
    """The exhaustive scan: every one of the ~47,000 bits of the smallest checkpoint."""
    ck = tmp_path / "ck.npz"
    ref = _tiny_checkpoint(ck)

    def variants(good):
        for i in range(len(good)):
            for bit in range(8):
                b = bytearray(good)
                b[i] ^= 1 << bit
                yield bytes(b)

    counts = _scan(ck, ref, variants)
    assert sum(counts.values()) == 8 * ck.stat().st_size


# --------------------------------------------------------------------------------------------
# one atomic writer, and output folders judged by a probe (root passes os.access anywhere)
# --------------------------------------------------------------------------------------------


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux's /proc")
def test_an_output_folder_where_no_file_can_be_created_is_refused_even_for_root():
    from core.ensemble.storage import check_output_dir

    with pytest.raises(ValueError, match="/proc is not writable"):
        check_output_dir("/proc")


def test_atomic_path_keeps_the_suffix_and_the_old_file_and_names_the_target(tmp_path):
    from core.ensemble.storage import WriteError, atomic_path

    target = tmp_path / "fig.png"
    target.write_text("old")
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png" and tmp.name.startswith(".fig")
        tmp.write_text("new")
    assert target.read_text() == "new"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("the writer failed")
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]  # no temporary left
    with pytest.raises(WriteError, match=r"cannot write .*fig\.png") as e, atomic_path(target):
        pass  # nothing written: the rename of a missing temporary fails
    assert ".tmp" not in str(e.value)
