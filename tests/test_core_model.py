"""Dynamics, invariants, reproducibility, ensembles and their files, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from naive import naive_band, naive_rollout

import core

AVRHO_TOL = 1e-12  # float tolerance of "avrho never decreases" (running sum is compensated)


@pytest.mark.parametrize(
    "lattice,boundary,shape",
    [
        ("site", "periodic", (9, 13)),
        ("site", "open", (7, 8)),
        ("tilted", "periodic", (8, 11)),
        ("tilted", "open", (5, 12)),
    ],
)
def test_model_trajectory_equals_naive_python_rollout(lattice, boundary, shape):
    ly, lx = shape
    cfg = core.ModelConfig(lattice=lattice, lx=lx, ly=ly, boundary=boundary, refresh=(0.1, 0.9))
    model = core.ShearModel(cfg, seed=11)
    rng = np.random.default_rng(11)
    rho0 = 0.0 + 1.0 * rng.random((ly, lx))
    rho, bands = naive_rollout(rho0, 40, rng, lattice, boundary, refresh=(0.1, 0.9))
    for t in range(40):
        rec = model.step()
        assert rec.t == t
        np.testing.assert_array_equal(rec.band, bands[t])
    np.testing.assert_array_equal(model.rho, rho)  # bit for bit: same arithmetic, same stream
    np.testing.assert_array_equal(model.band, naive_band(rho, lattice, boundary)[0])


def test_record_describes_band_before_refresh():
    cfg = core.ModelConfig(lx=10, ly=6)
    m = core.ShearModel(cfg, seed=0)
    rho0, band0 = m.rho.copy(), m.band
    rec = m.step()
    np.testing.assert_array_equal(rec.band, band0)
    assert rec.band_density == pytest.approx(rho0[band0, np.arange(10)].mean(), abs=1e-15)
    off = np.ones_like(rho0, bool)
    off[band0, np.arange(10)] = False
    assert rec.avrho == pytest.approx(rho0[off].mean(), abs=1e-14)
    assert math.isnan(rec.hamming)
    assert m.t == 1


def test_avrho_never_decreases_and_matches_a_fresh_sum():
    for lattice in ("site", "tilted"):
        m = core.ShearModel(core.ModelConfig(lattice=lattice, lx=24, ly=24), seed=5)
        last = -1.0
        for _ in range(3000):
            rec = m.step()
            assert rec.avrho >= last - AVRHO_TOL
            last = rec.avrho
            assert 0.0 <= rec.hamming <= 1.0 or rec.t == 0
        rho, band = m.rho, m.band
        fresh = (rho.sum() - rho[band, np.arange(24)].sum()) / (24 * 24 - 24)
        assert m.avrho == pytest.approx(fresh, abs=1e-13)


def test_same_seed_same_trajectory_and_different_seed_differs():
    cfg = core.ModelConfig(lattice="tilted", lx=16, ly=16)
    a, b, c = (core.ShearModel(cfg, seed=s) for s in (3, 3, 4))
    for _ in range(200):
        ra, rb = a.step(), b.step()
        c.step()
        np.testing.assert_array_equal(ra.band, rb.band)
    np.testing.assert_array_equal(a.rho, b.rho)
    assert not np.array_equal(a.rho, c.rho)


def test_run_equals_repeated_step():
    cfg = core.ModelConfig(lx=20, ly=12)
    a, b = core.ShearModel(cfg, seed=9), core.ShearModel(cfg, seed=9)
    for _ in range(777):
        a.step()
    b.run(777)
    np.testing.assert_array_equal(a.rho, b.rho)
    assert a.t == b.t == 777 and a.hamming == b.hamming


def test_refresh_override_applies_to_one_step_only():
    cfg = core.ModelConfig(lx=12, ly=8)
    m = core.ShearModel(cfg, seed=1)
    band = m.band
    m.step(refresh=(0.75, 0.75))
    np.testing.assert_array_equal(m.rho[band, np.arange(12)], 0.75)
    band = m.band
    m.step()
    assert np.all(m.rho[band, np.arange(12)] != 0.75)


def test_rho_is_a_read_only_view():
    m = core.ShearModel(core.ModelConfig(lx=4, ly=4), seed=0)
    with pytest.raises(ValueError):
        m.rho[0, 0] = 1.0


def test_sigma_cum_top_equals_t_and_hamming_is_normalised():
    cfg = core.ModelConfig(lattice="tilted", lx=16, ly=16)
    r = core.run_ensemble(cfg, 500, 4, seed=2, observables=("sigma_cum", "hamming", "width"))
    np.testing.assert_array_equal(
        r.raw("sigma_cum")[:, :, -1], np.broadcast_to(r.times, (4, r.times.size))
    )
    h = r.raw("hamming")
    assert np.all(np.isnan(h[:, 0]))
    assert np.all((h[:, 1:] >= 0) & (h[:, 1:] <= 1))
    assert np.all(r.raw("width") >= 0)


@pytest.mark.parametrize("lattice", ["site", "tilted"])
def test_ensemble_sample_equals_single_run_with_its_seed(lattice):
    cfg = core.ModelConfig(lattice=lattice, lx=12, ly=10, rho_init=0.2)
    times = [0, 1, 5, 17, 100, 301]
    r = core.run_ensemble(
        cfg,
        301,
        5,
        seed=7,
        observables=("avrho", "band_density", "hamming", "activity", "snapshots"),
        times=times,
        snapshot_times=[3, 301],
        snapshot_samples=5,
    )
    np.testing.assert_array_equal(r.times, times)
    for i in (0, 3):
        m = core.ShearModel(cfg, seed=core.sample_seeds(7, 5)[i])
        recs, snaps = {}, {}
        for t in range(302):
            if t in (3, 301):
                snaps[t] = m.rho.copy()
            if t < 301:
                recs[t] = m.step()
        recs[301] = core.StepRecord(301, m.band, m.band_density, m.avrho, m.hamming)
        for k, t in enumerate(times):
            assert r.raw("avrho")[i, k] == recs[t].avrho
            assert r.raw("band_density")[i, k] == recs[t].band_density
            assert r.raw("hamming")[i, k] == recs[t].hamming or t == 0
        np.testing.assert_array_equal(r.raw("snapshots")[i, 0], snaps[3])
        np.testing.assert_array_equal(r.raw("snapshots")[i, 1], snaps[301])


def test_ensemble_identical_on_one_and_two_threads_and_any_batch_size():
    cfg = core.ModelConfig(lx=16, ly=16)
    kw = dict(observables=("avrho", "hamming", "hamming_hist", "activity"))
    a = core.run_ensemble(cfg, 400, 6, seed=1, threads=1, **kw)
    b = core.run_ensemble(cfg, 400, 6, seed=1, threads=2, batch_size=4, **kw)
    for name in ("avrho", "hamming", "hamming_hist", "activity"):
        np.testing.assert_array_equal(a.raw(name), b.raw(name))


def test_ensemble_records_only_what_was_asked():
    r = core.run_ensemble(core.ModelConfig(lx=8, ly=8), 50, 2, seed=0, observables=("width",))
    assert set(r.data) == {"width"}
    with pytest.raises(KeyError, match="not recorded"):
        r.mean("avrho")


def test_default_times_are_log_spaced_and_explicit_times_are_honoured():
    t = core.log_times(10_000)
    assert t[0] == 0 and t[-1] == 10_000 and np.all(np.diff(t) > 0)
    assert 35 <= t.size <= 45
    r = core.run_ensemble(core.ModelConfig(lx=6, ly=6), 30, 2, seed=0, times=[2, 3, 30])
    np.testing.assert_array_equal(r.times, [2, 3, 30])


def test_hamming_histogram_counts_every_step_in_its_window():
    r = core.run_ensemble(
        core.ModelConfig(lx=8, ly=8),
        200,
        3,
        seed=0,
        observables=("hamming_hist",),
        hamming_windows=[1, 50, 201],
    )
    h = r.raw("hamming_hist")
    assert h.shape == (3, 2, 9)
    np.testing.assert_array_equal(h.sum(axis=-1), [[49, 151]] * 3)
    p = r.hamming_distribution()
    np.testing.assert_allclose(p.sum(axis=-1), 1.0)


def test_result_save_load_round_trip_and_corrupt_file(tmp_path):
    r = core.run_ensemble(
        core.ModelConfig(lattice="tilted", lx=8, ly=8),
        40,
        3,
        seed=4,
        observables=("avrho", "hamming", "snapshots"),
        command="test",
    )
    p = r.save(tmp_path / "res.npz")
    q = core.load_result(p)
    assert q.config == r.config and q.seed == 4 and q.steps == 40 and q.samples == 3
    assert q.meta["command"] == "test" and q.meta["version"] == core.__version__
    for k in r.data:
        np.testing.assert_array_equal(q.raw(k), r.raw(k))
    np.testing.assert_array_equal(q.mean("hamming"), r.mean("hamming"))
    data = p.read_bytes()
    (tmp_path / "bad.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="corrupt or truncated"):
        core.load_result(tmp_path / "bad.npz")


def test_sem_shrinks_like_one_over_root_n():
    cfg = core.ModelConfig(lx=16, ly=16)
    s8 = core.run_ensemble(cfg, 100, 8, seed=0).sem("band_density")[-1]
    s32 = core.run_ensemble(cfg, 100, 32, seed=0).sem("band_density")[-1]
    assert 0.25 < s32 / s8 < 0.9


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(lx=0), "lx must be >= 1"),
        (dict(ly=-3), "ly must be >= 1"),
        (dict(lx=2.5), "lx must be a whole number"),
        (dict(lattice="tilted", ly=7), "ly must be even"),
        (dict(lattice="kagome"), "lattice must be one of"),
        (dict(boundary="mirror"), "boundary must be one of"),
        (dict(dtype="float16"), "dtype must be one of"),
        (dict(refresh=(0.5, 1.5)), "inside \\[0, 1\\]"),
        (dict(refresh=(0.8, 0.2)), "a <= b"),
        (dict(refresh=(float("nan"), 1.0)), "finite"),
        (dict(refresh=0.5), "pair"),
        (dict(rho_init=1.2), "rho_init"),
        (dict(rho_init=float("nan")), "rho_init"),
    ],
)
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        core.ModelConfig(**kwargs)


def test_bad_step_and_run_inputs_keep_the_state():
    m = core.ShearModel(core.ModelConfig(lx=5, ly=5), seed=0)
    m.run(3)
    before = m.rho.copy()
    for bad in [(0.2, 0.1), (-0.1, 0.5), (0.0, float("inf"))]:
        with pytest.raises(ValueError, match="refresh"):
            m.step(refresh=bad)
    with pytest.raises(ValueError, match="nsteps"):
        m.run(-1)
    np.testing.assert_array_equal(m.rho, before)
    assert m.t == 3


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(steps=-1), "steps"),
        (dict(samples=0), "samples"),
        (dict(seed=-2), "seed"),
        (dict(observables=("avrho", "pressure")), "unknown observable"),
        (dict(times=[5, 3]), "strictly increasing"),
        (dict(times=[0, 101]), "lie in"),
        (dict(times=[0.5]), "whole numbers"),
        (dict(x0=99), "x0"),
        (dict(threads=0), "threads"),
    ],
)
def test_run_ensemble_rejects_bad_arguments(kwargs, match):
    args = dict(steps=100, samples=2, seed=0) | kwargs
    with pytest.raises(ValueError, match=match):
        core.run_ensemble(core.ModelConfig(lx=6, ly=6), **args)


def test_run_ensemble_runs_a_plan_and_refuses_plan_arguments_beside_it():
    cfg = core.ModelConfig(lx=6, ly=6)
    plan = core.plan_ensemble(cfg, 50, 3, seed=4, observables=("avrho", "hamming"))
    a = core.run_ensemble(plan, threads=1)
    b = core.run_ensemble(cfg, 50, 3, 4, ("avrho", "hamming"), threads=1)
    assert a.data.keys() == b.data.keys()
    for k in a.data:
        np.testing.assert_array_equal(a.data[k], b.data[k])
    with pytest.raises(ValueError, match="the plan already fixes .*samples"):
        core.run_ensemble(plan, samples=5)
    with pytest.raises(TypeError, match="run_ensemble: .*unexpected keyword.*'sample'"):
        core.run_ensemble(cfg, 50, sample=5)


def test_avrho_undefined_for_a_single_row_is_a_clear_error():
    with pytest.raises(ValueError, match="avrho is undefined"):
        core.run_ensemble(core.ModelConfig(lx=5, ly=1), 10, 1, seed=0)
    m = core.ShearModel(core.ModelConfig(lx=5, ly=1), seed=0)
    assert math.isnan(m.step().avrho)
