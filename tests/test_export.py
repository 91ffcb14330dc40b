"""``EnsembleResult.to_xarray`` and ``shearband export``: labelled arrays in netCDF."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from core.config import ModelConfig
from core.ensemble import load_result, run_ensemble
from shearband.cli import main

xr = pytest.importorskip("xarray")

OBS = ["avrho", "band_density", "hamming", "width", "activity", "snapshots", "hamming_hist"]


@pytest.fixture(scope="module")
def result():
    return run_ensemble(
        ModelConfig(lx=8, ly=6),
        40,
        3,
        seed=7,
        observables=OBS,
        snapshot_times=[0, 20, 40],
        snapshot_samples=2,
        command="shearband test",
    )


@pytest.fixture()
def run_dir(tmp_path, result):
    d = tmp_path / "run"
    d.mkdir()
    result.save(d / "result.npz")
    return d


def test_to_xarray_holds_every_observable_exactly(result):
    ds = result.to_xarray()
    assert set(ds.data_vars) == set(result.data)
    for k in result.data:
        np.testing.assert_array_equal(ds[k].values, result.raw(k), strict=True)
    for k in ("avrho", "band_density", "hamming", "width"):
        assert ds[k].dims == ("sample", "time")
    assert ds["activity"].dims == ("sample", "time", "row")
    assert ds["snapshots"].dims == ("snapshot_sample", "snapshot_time", "row", "column")
    assert ds["snapshot_bands"].dims == ("snapshot_sample", "snapshot_time", "column")
    assert ds["hamming_hist"].dims == ("sample", "window", "distance")
    np.testing.assert_array_equal(ds["time"].values, result.times, strict=True)
    np.testing.assert_array_equal(ds["sample"].values, np.arange(3))
    np.testing.assert_array_equal(ds["snapshot_time"].values, [0, 20, 40])
    np.testing.assert_array_equal(ds["snapshot_sample"].values, [0, 1])
    np.testing.assert_array_equal(ds["row"].values, np.arange(6))
    np.testing.assert_array_equal(ds["column"].values, np.arange(8))
    np.testing.assert_array_equal(ds["distance"].values, np.arange(9))
    edges = result.meta["hamming_windows"]
    np.testing.assert_array_equal(ds["window_start"].values, edges[:-1])
    np.testing.assert_array_equal(ds["window_end"].values, edges[1:])
    assert ds["activity"].attrs["column"] == result.meta["x0"]


def test_to_xarray_attrs_are_netcdf_safe_and_round_trip(result):
    ds = result.to_xarray()
    for k, v in ds.attrs.items():
        assert isinstance(v, str | int | float) and not isinstance(v, bool), k
    assert ModelConfig.from_dict(json.loads(ds.attrs["config"])) == result.config
    assert ds.attrs["config_generation"] == "null"  # None as JSON
    assert ds.attrs["config_lx"] == 8
    assert ds.attrs["seed"] == 7
    assert ds.attrs["steps"] == 40 and ds.attrs["samples"] == 3
    assert ds.attrs["version"] == result.meta["version"]
    assert ds.attrs["command"] == "shearband test"
    assert json.loads(ds.attrs["observables"]) == result.meta["observables"]


def test_export_cli_writes_what_to_xarray_gives(run_dir, tmp_path, capsys):
    out = tmp_path / "run.nc"
    assert main(["export", str(run_dir), "--netcdf", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    expected = load_result(run_dir).to_xarray()
    with xr.open_dataset(out) as back:
        xr.testing.assert_identical(back.load(), expected)
        for k in expected.variables:
            assert back[k].dtype == expected[k].dtype, k
    # a result .npz path works too, and --force overwrites
    assert main(["export", str(run_dir / "result.npz"), "--netcdf", str(out), "--force"]) == 0


def test_export_refuses_to_overwrite(run_dir, tmp_path, capsys):
    out = tmp_path / "run.nc"
    out.write_text("keep me")
    with pytest.raises(SystemExit) as e:
        main(["export", str(run_dir), "--netcdf", str(out)])
    assert e.value.code == 2
    assert capsys.readouterr().err.startswith("shearband export: ")
    assert out.read_text() == "keep me"


@pytest.mark.parametrize("what", ["missing", "empty_dir", "bad_npz"])
def test_export_bad_run_is_a_clean_error(tmp_path, capsys, what):
    run = tmp_path / what
    if what == "empty_dir":
        run.mkdir()
    elif what == "bad_npz":
        run = tmp_path / "result.npz"
        run.write_bytes(b"not a zip")
    out = tmp_path / "x.nc"
    with pytest.raises(SystemExit) as e:
        main(["export", str(run), "--netcdf", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("shearband export: ") and "Traceback" not in err
    assert not out.exists()


def test_without_xarray_the_error_names_the_extra(result, run_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "xarray", None)  # import xarray fails
    with pytest.raises(ImportError, match=r"pip install 'shearband\[xarray\]'"):
        result.to_xarray()
    with pytest.raises(SystemExit) as e:
        main(["export", str(run_dir), "--netcdf", str(tmp_path / "x.nc")])
    assert e.value.code == 2
    assert "shearband[xarray]" in capsys.readouterr().err


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(
    run_dir, tmp_path, monkeypatch, capsys
):
    out = tmp_path / "run.nc"
    out.write_text("old")

    def broken(self, path, **kw):
        open(path, "wb").write(b"partial")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(xr.Dataset, "to_netcdf", broken)
    with pytest.raises(SystemExit) as e:
        main(["export", str(run_dir), "--netcdf", str(out), "--force"])
    assert e.value.code == 2
    assert "No space left on device" in capsys.readouterr().err
    assert out.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "run.nc"]
