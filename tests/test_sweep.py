"""Sweeps and distributed ensembles on loopback Dask clusters: identical results, no lost work."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

import core
from core.ensemble import Sweep, open_client, run_sweep

pytest.importorskip("dask.distributed")

SWEEP = {
    "steps_per_ly": 40,
    "samples": 6,
    "chunk": 2,
    "observables": ["avrho", "band_density", "hamming", "hamming_hist"],
    "grid": {"lattice": ["site", "tilted"], "lx": [8, 12], "seed": 4},
}


def _assert_same(a, b):
    assert set(a.data) == set(b.data)
    for k in a.data:
        np.testing.assert_array_equal(a.raw(k), b.raw(k), err_msg=k)


def test_sweep_points_equal_direct_ensembles_and_rerun_reuses_everything(tmp_path):
    sweep = Sweep.from_dict(SWEEP)
    assert len(sweep.points) == 4
    counts = run_sweep(sweep, tmp_path)
    assert counts == {"computed": 12, "reused": 0, "points": 4}
    for p in sweep.points:
        got = core.load_result(tmp_path / f"{p.name}.npz")
        c = p
        ref = core.run_ensemble(c.config, c.steps, c.samples, c.seed, c.observables)
        _assert_same(got, ref)
    assert run_sweep(sweep, tmp_path) == {"computed": 0, "reused": 12, "points": 4}


def test_sweep_recomputes_only_missing_and_corrupt_chunks(tmp_path, capsys):
    sweep = Sweep.from_dict(SWEEP)
    run_sweep(sweep, tmp_path)
    p = sweep.points[1]
    ref = core.load_result(tmp_path / f"{p.name}.npz")
    chunks = sorted((tmp_path / "chunks" / p.name).glob("*.npz"))
    chunks[0].unlink()  # lost
    data = chunks[1].read_bytes()
    chunks[1].write_bytes(data[: len(data) // 2])  # truncated by a crash of the disk
    keep = chunks[2].stat().st_mtime_ns
    with pytest.warns(core.ensemble.ChunkWarning, match="unusable"):
        counts = run_sweep(sweep, tmp_path)
    assert counts["computed"] == 2 and counts["reused"] == 10
    assert chunks[1].with_suffix(".corrupt").exists()
    assert chunks[2].stat().st_mtime_ns == keep  # finished work is never redone
    _assert_same(core.load_result(tmp_path / f"{p.name}.npz"), ref)


def test_run_ensemble_on_a_local_cluster_is_bit_identical():
    cfg = core.ModelConfig(lattice="tilted", lx=12, ly=12)
    kw = dict(observables=("avrho", "hamming", "activity", "snapshots"), snapshot_samples=3)
    ref = core.run_ensemble(cfg, 500, 7, 2, **kw)
    with open_client("local", workers=2) as client:
        # docs/cluster.md: the local cluster listens on loopback only, nothing on the network
        info = client.scheduler_info()
        addresses = [info["address"], *info["workers"]]
        assert len(addresses) == 3 and all(a.startswith("tcp://127.0.0.1:") for a in addresses)
        got = core.run_ensemble(cfg, 500, 7, 2, client=client, **kw)
    _assert_same(got, ref)


@pytest.mark.slow  # 16 chunks long enough to kill a worker mid-run (~6 s quiet, 55 s loaded)
def test_sweep_survives_a_worker_killed_mid_run_and_keeps_finished_chunks(tmp_path):
    spec = dict(
        SWEEP,
        steps_per_ly=4000,
        samples=8,
        chunk=1,
        grid={"lattice": "site", "lx": [24, 32], "seed": 1},
    )
    sweep = Sweep.from_dict(spec)
    with open_client("local", workers=2) as client:
        pids = client.run(os.getpid)
        box = {}
        th = threading.Thread(
            target=lambda: box.update(r=run_sweep(sweep, tmp_path, client=client))
        )
        th.start()
        deadline = time.monotonic() + 120
        while not list((tmp_path / "chunks").glob("*/*.npz")):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        before = {f: f.stat().st_mtime_ns for f in (tmp_path / "chunks").glob("*/*.npz")}
        assert len(before) < 16, "every chunk finished before the kill: nothing was tested"
        os.kill(next(iter(pids.values())), signal.SIGKILL)  # one worker dies mid-task
        th.join(timeout=240)
        assert not th.is_alive()
    assert box["r"]["computed"] == 16
    for f, m in before.items():
        assert f.stat().st_mtime_ns == m
    for p in sweep.points:
        c = p
        ref = core.run_ensemble(c.config, c.steps, c.samples, c.seed, c.observables)
        _assert_same(core.load_result(tmp_path / f"{p.name}.npz"), ref)


@pytest.mark.parametrize(
    "change,match",
    [
        ({"grid": {"lx": [8], "colour": ["red"]}}, "unknown grid key"),
        ({"steps": 10}, "exactly one of"),
        ({"chunk": 0}, "chunk must be"),
        ({"speed": 1}, "unknown sweep key"),
        ({"grid": {"lattice": "tilted", "lx": 8, "ly": 7}}, "ly must be even"),
    ],
)
def test_bad_sweep_configs_are_clear_errors(change, match):
    with pytest.raises(ValueError, match=match):
        Sweep.from_dict(SWEEP | change)


def test_sweep_cli_reads_toml(tmp_path, capsys):
    from shearband.cli import main

    cfg = tmp_path / "s.toml"
    cfg.write_text("steps = 30\nsamples = 2\n[grid]\nlx = [6, 8]\nrho_init = 0.3\n")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert "2 points, 4 chunks computed" in capsys.readouterr().out  # 1 sample per chunk
    r = core.load_result(tmp_path / "o" / "lx=6_rho_init=0.3.npz")
    assert r.config.rho_init == 0.3 and r.meta["command"].startswith("shearband sweep")
    (tmp_path / "bad.toml").write_text("steps = [")
    with pytest.raises(SystemExit, match="not valid TOML"):
        main(["sweep", str(tmp_path / "bad.toml")])
