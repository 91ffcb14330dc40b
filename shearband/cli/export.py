"""``shearband export RUN --netcdf FILE``: a result as netCDF (labelled arrays, via xarray)."""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
from pathlib import Path

from core.config import format_bytes
from core.ensemble import WriteError, atomic_write_bytes_from, load_result
from core.ensemble.storage import atomic_path
from shearband.cli import path_arg

#: The files of a run folder that an export never replaces (``--force`` or not).
RUN_FILES = ("result.npz", "checkpoint.npz", "config.json", ".lock")

#: A RAM-backed folder for the netCDF before it is copied to FILE (see ``_write_netcdf``).
SCRATCH = "/dev/shm"


def _netcdf_engine() -> str:
    """``h5netcdf`` (netCDF4/HDF5) when it and ``h5py`` are installed, else ``scipy``
    (netCDF3: no int64, so xarray stores the counts as int32 where they fit)."""
    import importlib.util

    if importlib.util.find_spec("h5netcdf") and importlib.util.find_spec("h5py"):
        return "h5netcdf"
    if importlib.util.find_spec("scipy"):
        return "scipy"
    raise ValueError("writing netCDF needs h5netcdf: pip install 'shearband[xarray]'")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _check_not_an_input(run: Path, source: Path, out: Path) -> None:
    """FILE is never the result it is made from (the same path, a symbolic or a hard link:
    the same device and inode), nor another file of the run folder."""
    if _same_file(out, source):
        how = "" if out.absolute() == source.absolute() else " (the same file through a link)"
        raise ValueError(
            f"--netcdf {out} is the input {source}{how}; writing it would destroy the result it "
            f"is made from, whatever --force says: choose another --netcdf"
        )
    folder = run if run.is_dir() else source.parent
    if out.name in RUN_FILES and _same_file(out.parent, folder):
        raise ValueError(
            f"--netcdf {out} is a file of the run folder {folder} ({', '.join(RUN_FILES)} "
            f"describe the run), whatever --force says: choose another --netcdf"
        )


def _free(folder: Path) -> int | None:
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def _write_netcdf(ds, engine: str, out: Path) -> None:
    """Write ``ds`` to ``out`` atomically, never letting HDF5 hit a full disk: HDF5 crashes
    the interpreter (a segmentation fault, after its internal error dump) when a write fails
    for want of room. The file is written to a private folder under ``SCRATCH`` (RAM) when
    there is room for it there, then copied to ``out`` by ``atomic_write_bytes_from``, whose
    failures are one clean ``WriteError`` (``cannot write FILE: No space left on device``)
    that leaves no partial file. Without such room it is written beside ``out`` when the
    free space there is at least twice its size; otherwise it is refused before a byte is
    written."""
    need = 2 * int(ds.nbytes) + (1 << 20)  # the data, HDF5's metadata, and room to spare
    scratch = Path(SCRATCH)
    free = _free(scratch) if scratch.is_dir() and os.access(scratch, os.W_OK | os.X_OK) else None
    if free is not None and free >= need:
        tmpdir = Path(tempfile.mkdtemp(prefix="shearband-export-", dir=scratch))  # mode 0700
        try:
            tmp = tmpdir / "x.nc"
            try:
                ds.to_netcdf(tmp, engine=engine)
            except OSError as e:
                raise WriteError(e.errno, e.strerror or str(e), str(out)) from e
            with open(tmp, "rb") as src:
                atomic_write_bytes_from(out, src)
        finally:
            shutil.rmtree(tmpdir, ignore_errors=True)
        return
    free = _free(out.parent)
    if free is not None and free < need:
        raise WriteError(
            28,
            f"No space left on device (about {format_bytes(need)} needed, "
            f"{format_bytes(free)} free)",
            str(out),
        )
    with atomic_path(out) as tmp:
        ds.to_netcdf(tmp, engine=engine)


def _export(args: argparse.Namespace) -> int:
    """``shearband export RUN --netcdf FILE``: write a result (a run folder's result.npz or a
    result .npz) as netCDF through ``EnsembleResult.to_xarray``, with the ``h5netcdf`` engine
    (netCDF4), or ``scipy`` (netCDF3) where h5netcdf is missing. FILE is written atomically (a
    reader never sees a partial file; see ``_write_netcdf``); an existing FILE is kept unless
    ``--force``, and FILE is never the input nor a file of the run folder, ``--force`` or
    not."""
    run = Path(args.run)
    if not run.exists():
        raise ValueError(f"{run}: no such run folder or result file")
    source = run / "result.npz" if run.is_dir() else run
    if run.is_dir() and not os.path.lexists(source):
        raise ValueError(f"{run} holds no result.npz (an unfinished or foreign run folder?)")
    out = Path(args.netcdf)
    if out.is_dir():
        raise ValueError(f"--netcdf {out} is a folder; give a file name")
    _check_not_an_input(run, source, out)
    if os.path.lexists(out) and not args.force:
        raise ValueError(f"{out} exists; pass --force to overwrite or choose another --netcdf")
    if not out.parent.is_dir():
        raise ValueError(f"--netcdf {out}: the folder {out.parent} does not exist")
    result = load_result(source)
    try:
        ds = result.to_xarray()
    except ImportError as e:
        raise ValueError(str(e)) from None
    engine = _netcdf_engine()
    _write_netcdf(ds, engine, out)
    print(f"wrote {out} ({engine}; {', '.join(ds.data_vars)})")
    return 0


def add_parser(sub) -> None:
    x = sub.add_parser(
        "export",
        help="write a result as netCDF (labelled arrays, via xarray)",
        description="Write a result (a run folder's result.npz, or a result .npz) as netCDF: "
        "the labelled arrays of EnsembleResult.to_xarray, with the h5netcdf engine (netCDF4), "
        "or scipy (netCDF3) where h5netcdf is missing. The file is written atomically; an "
        "existing FILE is kept unless --force; FILE is never the input. Needs: pip install "
        "'shearband[xarray]'.",
    )
    x.add_argument(
        "run", metavar="RUN", type=path_arg, help="a run folder (with result.npz) or a result .npz"
    )
    x.add_argument(
        "--netcdf", required=True, metavar="FILE", type=path_arg, help="the netCDF file to write"
    )
    x.add_argument("--force", action="store_true", help="overwrite an existing FILE")
    x.set_defaults(func=_export)
