"""``shearband export RUN --netcdf FILE``: a result as netCDF (labelled arrays, via xarray)."""

from __future__ import annotations

import argparse
import os
import secrets
from pathlib import Path

from core.ensemble import fsync_dir, load_result


def _netcdf_engine() -> str:
    """``h5netcdf`` (netCDF4/HDF5) when it and ``h5py`` are installed, else ``scipy``
    (netCDF3: no int64, so xarray stores the counts as int32 where they fit)."""
    import importlib.util

    if importlib.util.find_spec("h5netcdf") and importlib.util.find_spec("h5py"):
        return "h5netcdf"
    if importlib.util.find_spec("scipy"):
        return "scipy"
    raise ValueError("writing netCDF needs h5netcdf: pip install 'shearband[xarray]'")


def _export(args: argparse.Namespace) -> int:
    """``shearband export RUN --netcdf FILE``: write a result (a run folder's result.npz or a
    result .npz) as netCDF through ``EnsembleResult.to_xarray``, with the ``h5netcdf`` engine
    (netCDF4), or ``scipy`` (netCDF3) where h5netcdf is missing. The file is written to a
    temporary file in its folder and renamed over FILE (``os.replace``), so a reader never
    sees a partial file; an existing FILE is kept unless ``--force``."""
    run = Path(args.run)
    if not run.exists():
        raise ValueError(f"{run}: no such run folder or result file")
    if run.is_dir() and not (run / "result.npz").is_file():
        raise ValueError(f"{run} holds no result.npz (an unfinished or foreign run folder?)")
    out = Path(args.netcdf)
    if out.is_dir():
        raise ValueError(f"--netcdf {out} is a folder; give a file name")
    if out.exists() and not args.force:
        raise ValueError(f"{out} exists; pass --force to overwrite or choose another --netcdf")
    if not out.parent.is_dir():
        raise ValueError(f"--netcdf {out}: the folder {out.parent} does not exist")
    result = load_result(run)
    try:
        ds = result.to_xarray()
    except ImportError as e:
        raise ValueError(str(e)) from None
    engine = _netcdf_engine()
    tmp = out.with_name(f".{out.name}.{secrets.token_hex(8)}.tmp")
    try:
        ds.to_netcdf(tmp, engine=engine)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(out.parent)
    print(f"wrote {out} ({engine}; {', '.join(ds.data_vars)})")
    return 0


def add_parser(sub) -> None:
    x = sub.add_parser(
        "export",
        help="write a result as netCDF (labelled arrays, via xarray)",
        description="Write a result (a run folder's result.npz, or a result .npz) as netCDF: "
        "the labelled arrays of EnsembleResult.to_xarray, with the h5netcdf engine (netCDF4), "
        "or scipy (netCDF3) where h5netcdf is missing. The file is written atomically; an "
        "existing FILE is kept unless --force. Needs: pip install 'shearband[xarray]'.",
    )
    x.add_argument("run", metavar="RUN", help="a run folder (with result.npz) or a result .npz")
    x.add_argument("--netcdf", required=True, metavar="FILE", help="the netCDF file to write")
    x.add_argument("--force", action="store_true", help="overwrite an existing FILE")
    x.set_defaults(func=_export)
