"""The observables registry (``core.observables``) drives the data layout, the validation,
``to_xarray``, the kernel buffers and the reading of results from them."""

from __future__ import annotations

import numpy as np
import pytest

from core import ModelConfig, plan_ensemble, run_ensemble
from core import kernels as K
from core import observables as OBS
from core.batch import Recording
from core.ensemble import plan as EP
from core.ensemble.checkpoint import Check, check_data
from core.ensemble.runner import BatchRun

ALL = ("hamming", "width", "avrho", "band_density", "activity", "snapshots", "hamming_hist")


@pytest.fixture(scope="module")
def plan():
    cfg = ModelConfig(lx=8, ly=6)
    return plan_ensemble(cfg, 20, 3, seed=4, observables=ALL, snapshot_times=[0, 10, 20],
                         snapshot_samples=2)  # fmt: skip


@pytest.fixture(scope="module")
def result(plan):
    return run_ensemble(plan, threads=1)


def test_names_come_from_the_registry():
    assert EP.OBSERVABLES == OBS.NAMES == tuple(o.name for o in OBS.OBSERVABLES)
    assert EP.SCALARS == OBS.SCALARS == ("avrho", "band_density", "hamming", "width")
    assert set(EP.DEFAULT_OBSERVABLES) <= set(OBS.NAMES)
    cols = (K.REC_AVRHO, K.REC_BAND_DENSITY, K.REC_HAMMING, K.REC_WIDTH)
    assert cols == tuple(OBS.scalar_column(s) for s in OBS.SCALARS) == (0, 1, 2, 3)
    assert K.N_REC_SCALARS == len(OBS.SCALARS)
    assert K.RECORDING == OBS.RecordingBuffers._fields == tuple(b.name for b in OBS.BUFFERS)
    for o in OBS.OBSERVABLES:
        assert set(o.lattices) <= set(OBS.LATTICE_KINDS)
        for a in o.arrays:
            assert set(a.dims) <= set(OBS.DIMENSIONS)
            assert a.dims[0] in ("sample", "snapshot_sample")
            assert a.description and a.unit


def test_data_layout_follows_the_registry(plan):
    layout = plan.data_layout()
    # scalars in the plan's order, then the other arrays in the registry's order
    assert list(layout) == [
        "hamming", "width", "avrho", "band_density", "activity", "snapshots", "snapshot_bands",
        "hamming_hist",
    ]  # fmt: skip
    nt, nw = len(plan.times), len(plan.hamming_windows) - 1
    want = {
        "hamming": (3, nt), "width": (3, nt), "avrho": (3, nt), "band_density": (3, nt),
        "activity": (3, nt, 6), "snapshots": (2, 3, 6, 8), "snapshot_bands": (2, 3, 8),
        "hamming_hist": (3, nw, 9),
    }  # fmt: skip
    assert {k: v[0] for k, v in layout.items()} == want
    for k, (_, dtype) in layout.items():
        assert np.dtype(dtype) == np.dtype(OBS.ARRAYS[k].dtype)
    part = plan.data_layout(1, 3)  # samples 1, 2: one of them keeps snapshots
    assert part["snapshots"][0] == (1, 3, 6, 8) and part["avrho"][0] == (2, nt)
    empty = plan.empty_data(0, 2)
    assert np.all(np.isnan(empty["width"])) and not empty["activity"].any()


def test_derived_and_lattice_rules_come_from_the_registry():
    cfg = ModelConfig(lx=8, ly=6)
    p = plan_ensemble(cfg, 5, 1, observables=("sigma_cum",))
    assert p.observables == ("activity",)  # sigma_cum is computed from activity
    hier = ModelConfig(lattice="hierarchical", generation=2)
    with pytest.raises(ValueError, match=r"\['width'\] are not defined on the hierarchical") as e:
        plan_ensemble(hier, 5, 1, observables=("avrho", "width"))
    assert "allowed there: avrho, band_density, hamming, hamming_hist" in str(e.value)
    assert OBS.defined_on("hierarchical") == ("avrho", "band_density", "hamming", "hamming_hist")


def test_recording_buffers_follow_the_registry(plan):
    run = BatchRun(plan, 0, 3)
    rec = run.rec
    assert isinstance(rec.buffers, OBS.RecordingBuffers)
    nt, ns, ne = len(plan.times), len(plan.snapshot_times), len(plan.hamming_windows)
    sizes = {"n": 3, "T": nt, "S": ns, "W": ne, "Lx": 8, "Ly": 6}
    for b in OBS.BUFFERS:
        a = getattr(rec.buffers, b.name)
        assert a is getattr(rec, b.name)  # the attribute is the kernel's buffer itself
        assert a.dtype == np.dtype(b.dtype)
        assert a.shape == OBS.buffer_shape(b, True, sizes), b.name
    assert rec.rec_scalars.shape == (3, nt, K.N_REC_SCALARS)
    assert rec.snap_ptr.tolist() == [0, 0, ns]  # the third sample keeps no snapshot
    off = Recording(2, plan.config)  # nothing recorded
    for b in OBS.BUFFERS:
        got = getattr(off.buffers, b.name).shape
        assert got == OBS.buffer_shape(b, False, {**sizes, "n": 2, "T": 0, "S": 0, "W": 0})
    # the kernels' own empty recording has the same fields
    none = K.no_recording(2)
    assert isinstance(none, OBS.RecordingBuffers) and none.rec_ptr.shape == (2,)
    with pytest.raises(AttributeError):
        rec.not_a_buffer  # noqa: B018


def test_results_are_read_from_the_buffers_the_registry_names(plan, result):
    run = BatchRun(plan, 0, 3)
    data = run.run()
    rec = run.rec
    for s in OBS.SCALARS:
        np.testing.assert_array_equal(data[s], rec.rec_scalars[:, :, OBS.scalar_column(s)])
    np.testing.assert_array_equal(data["activity"], rec.rec_act)
    np.testing.assert_array_equal(data["hamming_hist"], rec.hist)
    np.testing.assert_array_equal(data["snapshots"], rec.snap_fields[:2].transpose(0, 1, 3, 2))
    np.testing.assert_array_equal(data["snapshot_bands"], rec.snap_bands[:2])
    for k in data:  # and the batch is what the whole run gives
        np.testing.assert_array_equal(data[k], result.data[k])
    # the state the kernel wrote is recorded: activity rows sum to the time
    np.testing.assert_array_equal(
        data["activity"].sum(-1), np.broadcast_to(plan.times, (3, len(plan.times)))
    )


@pytest.mark.parametrize("name", [a for a in OBS.ARRAYS])
def test_every_array_is_validated_by_its_rule(plan, result, name):
    data = {k: v.copy() for k, v in result.data.items()}
    check_data(plan, data, 0, 3, 3, Check("test"), "obs__")  # the real result passes
    a = data[name]
    bad = 1e6 if a.dtype.kind == "f" else 10**6
    a[(0,) * a.ndim] = bad  # a finished sample's entry far out of range
    if name == "hamming":
        a[0, 1] = bad  # (t = 0 is NaN)
    with pytest.raises(ValueError, match=f"test field 'obs__{name}'"):
        check_data(plan, data, 0, 3, 3, Check("test"), "obs__")
    # and an unfinished sample must be untouched
    data = {k: v.copy() for k, v in result.data.items()}
    with pytest.raises(ValueError, match="obs__"):
        check_data(plan, data, 0, 3, 0, Check("test"), "obs__")


def test_to_xarray_follows_the_registry(result):
    pytest.importorskip("xarray")
    ds = result.to_xarray()
    assert set(ds.data_vars) == set(result.data)
    for k in result.data:
        spec = OBS.ARRAYS[k]
        assert ds[k].dims == spec.dims
        assert ds[k].attrs["long_name"] == spec.description
        assert ds[k].attrs["units"] == spec.unit
        assert ds[k].dtype == np.dtype(spec.dtype)
