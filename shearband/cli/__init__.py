"""The ``shearband`` command line.

Every sub-command reports a bad input as ``shearband <command>: <message>`` on stderr with exit
status 2 (``main``); a traceback means a bug. Counts are checked right after parsing, before
any work starts; a run validates everything else (the model, the plan, the memory it needs,
the output folder) before it writes anything, and holds the output folder's lock
(``core.ensemble.output_lock``) for the whole run.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from core import __version__
from core.config import BOUNDARIES, DTYPES, LATTICES, MAX_STEPS, SEARCHES, ModelConfig, count_arg
from core.ensemble import (
    MAX_SAMPLES,
    MAX_SEED,
    OBSERVABLES,
    _check_every,
    _fsync_dir,
    atomic_write_text,
    checkpoint_progress,
    load_result,
    output_lock,
    plan_ensemble,
    prepare_run,
    read_checkpoint_meta,
    resume_ensemble,
    run_ensemble,
)

ROLLOUT_OBSERVABLES = (
    "avrho",
    "band_density",
    "hamming",
    "hamming_hist",
    "width",
    "activity",
    "snapshots",
)


HIER_OBSERVABLES = ("avrho", "band_density", "hamming", "hamming_hist")
CHECKPOINT = "checkpoint.npz"


def _rollout(args: argparse.Namespace) -> int:
    if args.resume is not None:
        return _resume(args)
    # validate everything before anything is written
    config = ModelConfig(
        lattice=args.lattice,
        lx=args.lx,
        ly=args.ly if args.ly is not None else args.lx,
        boundary=args.boundary,
        rho_init=args.rho_init,
        refresh=tuple(args.refresh),
        dtype=args.dtype,
        search=args.search,
        window=args.window,
        exact_every=args.exact_every,
        generation=args.generation,
    )
    steps = args.steps if args.steps is not None else 1000 * config.ly
    default_obs = HIER_OBSERVABLES if config.lattice == "hierarchical" else ROLLOUT_OBSERVABLES
    obs = tuple(args.observables) if args.observables else default_obs
    snap_times = sorted({0, steps // 100, steps // 10, steps}) if "snapshots" in obs else None
    plan = plan_ensemble(config, steps, args.samples, args.seed, obs, snapshot_times=snap_times)
    threads, batch_size = prepare_run(plan, threads=args.threads)
    every = _check_every(args.checkpoint_every)
    command = shlex.join(["shearband", *args.argv])
    info = {
        "config": config.to_dict(),
        "steps": steps,
        "samples": args.samples,
        "seed": args.seed,
        "observables": list(obs),
        "version": __version__,
        "command": command,
        "checkpoint_every": every,
        "plots": not args.no_plots,
    }
    out = Path(args.out)
    with output_lock(out, command):
        ckpt = out / CHECKPOINT
        if ckpt.exists() and not args.force:
            raise ValueError(
                f"{ckpt} holds an interrupted run ({_progress_text(ckpt)}); "
                f"`shearband rollout --resume {out}` continues it, --force discards it and "
                f"starts this run afresh"
            )
        if (out / "result.npz").exists() and not args.force:
            raise ValueError(
                f"{out}/result.npz exists; pass --force to overwrite or choose another --out"
            )
        # --force: the folder describes this run only, from now on
        ckpt.unlink(missing_ok=True)
        (out / "result.npz").unlink(missing_ok=True)
        atomic_write_text(out / "config.json", json.dumps(info, indent=2) + "\n")
        t0 = time.perf_counter()
        result = run_ensemble(
            config,
            steps,
            args.samples,
            args.seed,
            observables=obs,
            snapshot_times=snap_times,
            threads=threads,
            batch_size=batch_size,
            progress=not args.quiet,
            command=command,
            checkpoint=ckpt if every is not None else None,
            checkpoint_every=every,
            checkpoint_info=info,
        )
        return _finish(out, result, time.perf_counter() - t0, info["plots"])


def _progress_text(ckpt: Path) -> str:
    try:
        done, total = checkpoint_progress(read_checkpoint_meta(ckpt))
    except (ValueError, KeyError, TypeError):
        return "unreadable"
    pct = 100.0 * done / total if total else 100.0
    return f"{done} of {total} sample-steps done, {pct:.1f} %"


def _resume(args: argparse.Namespace) -> int:
    out = Path(args.resume)
    if not out.is_dir():
        raise ValueError(f"--resume {out}: no such folder")
    command = shlex.join(["shearband", *args.argv])
    with output_lock(out, command):
        ckpt = out / CHECKPOINT
        done = out / "result.npz"
        if done.exists():
            load_result(done)  # a result that cannot be read is an error, not "complete"
            if ckpt.exists():  # left by a crash between writing the result and removing it
                ckpt.unlink()
            print(f"{out}: the run is complete ({done}); nothing to resume")
            return 0
        if not ckpt.exists():
            raise ValueError(f"no {CHECKPOINT} in {out}: nothing to resume")
        meta = read_checkpoint_meta(ckpt)  # the checkpoint alone suffices
        info = meta["info"] or {}
        try:
            json.loads((out / "config.json").read_text())
        except (OSError, ValueError):
            if info:
                atomic_write_text(out / "config.json", json.dumps(info, indent=2) + "\n")
                print(f"{out}/config.json was missing or broken: restored from {ckpt}")
        t0 = time.perf_counter()
        result = resume_ensemble(
            ckpt,
            checkpoint_every=meta["checkpoint_every"],
            threads=args.threads,
            progress=not args.quiet,
        )
        return _finish(out, result, time.perf_counter() - t0, info.get("plots", True))


def _finish(out: Path, result, elapsed: float, plots: bool) -> int:
    result.meta["elapsed_s"] = round(elapsed, 3)
    path = result.save(out / "result.npz")
    (out / CHECKPOINT).unlink(missing_ok=True)  # the result supersedes it
    print(f"wrote {path} ({result.samples} samples x {result.steps} steps in {elapsed:.1f} s)")
    _summary(result)
    if plots:
        from shearband.plotting import plot_result

        for p in plot_result(result, out):
            print(f"wrote {p}")
    return 0


def _summary(result) -> None:
    t = result.times
    rows = [("t/L", t / result.config.ly)]
    for name in ("avrho", "band_density", "hamming"):
        if name in result.data:
            rows.append((name, result.mean(name)))
    idx = np.unique(np.linspace(0, t.size - 1, min(6, t.size)).astype(int))
    print("  ".join(f"{n:>12}" for n, _ in rows))
    for i in idx:
        print("  ".join(f"{v[i]:12.5g}" for _, v in rows))


def _plot(args: argparse.Namespace) -> int:
    from shearband.plotting import plot_result

    result = load_result(args.dir)
    for p in plot_result(result, args.out or Path(args.dir)):
        print(f"wrote {p}")
    return 0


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
    _fsync_dir(out.parent)
    print(f"wrote {out} ({engine}; {', '.join(ds.data_vars)})")
    return 0


def _refresh_pair(s: str) -> float:
    return float(s)


def _max_threads() -> int:
    import numba

    return numba.config.NUMBA_NUM_THREADS


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="shearband",
        description="The extremal-path model of sheared granular matter (Torok et al.).",
    )
    p.add_argument("--version", action="version", version=f"shearband {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser(
        "rollout",
        help="paper-faithful ensemble rollout with figures",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    r.add_argument("--lattice", choices=LATTICES, default="site")
    r.add_argument("--lx", type=int, default=64, help="columns (along the band)")
    r.add_argument("--ly", type=int, default=None, help="rows (default: --lx)")
    r.add_argument("--boundary", choices=BOUNDARIES, default="periodic")
    r.add_argument("--rho-init", type=float, default=0.0, help="initial field U[rho_init, 1]")
    r.add_argument(
        "--refresh",
        type=_refresh_pair,
        nargs=2,
        default=(0.0, 1.0),
        metavar=("A", "B"),
        help="refresh densities from U[A, B]",
    )
    r.add_argument(
        "--generation",
        type=int,
        default=None,
        help="hierarchical lattice only: generation n (4**n bonds)",
    )
    r.add_argument("--dtype", choices=DTYPES, default="float64", help="precision mode")
    r.add_argument("--search", choices=SEARCHES, default="exact", help="band search mode")
    r.add_argument("--window", type=int, default=8, help="window search: half-width in rows")
    r.add_argument(
        "--exact-every",
        type=int,
        default=64,
        help="window search: an exact search every this many steps",
    )
    r.add_argument(
        "--steps", type=count_arg(1, MAX_STEPS), default=None, help="steps (default: 1000 * ly)"
    )
    r.add_argument("--samples", type=count_arg(1, MAX_SAMPLES), default=32)
    r.add_argument("--seed", type=count_arg(0, MAX_SEED), default=0)
    r.add_argument(
        "--observables",
        nargs="+",
        choices=OBSERVABLES,
        default=None,
        help=f"what to record (default: {' '.join(ROLLOUT_OBSERVABLES)})",
    )
    r.add_argument(
        "--threads",
        type=count_arg(1, _max_threads()),
        default=None,
        help="cores to use (default: all)",
    )
    r.add_argument("--out", default="runs/rollout", help="output directory")
    r.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing result, or discard an interrupted run's checkpoint",
    )
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--checkpoint-every",
        type=float,
        default=None,
        metavar="SECONDS",
        help="write the whole state atomically to OUT/checkpoint.npz at the start and then "
        "this often (needs free room for two checkpoints)",
    )
    r.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue the interrupted rollout in DIR from its checkpoint alone (other model "
        "flags ignored)",
    )
    r.set_defaults(func=_rollout)

    q = sub.add_parser("plot", help="redraw the figures of a rollout directory")
    q.add_argument("dir", help="a rollout directory (or its result.npz)")
    q.add_argument("--out", default=None, help="where to write the PNGs (default: dir)")
    q.set_defaults(func=_plot)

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

    from shearband import bench, reproduce
    from shearband.cli import sweep  # each module registers its own sub-command

    reproduce.add_parser(sub)
    sweep.add_parser(sub)
    bench.add_parser(sub)
    return p


class CommandError(SystemExit):
    """A bad input of a sub-command: exit status 2; ``str()`` is the message (printed)."""

    def __init__(self, message: str) -> None:
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return self.message


def _os_message(e: OSError) -> str:
    if e.filename is not None and e.strerror:
        return f"{e.filename}: {e.strerror}"
    return str(e) or type(e).__name__


def _fail(name: str, message: str):
    prefix = f"shearband {name.split()[0]}"
    text = message if message.startswith(prefix) else f"shearband {name}: {message}"
    print(text, file=sys.stderr)
    raise CommandError(text) from None


def main(argv: list[str] | None = None) -> int:
    """Run a sub-command. A bad input (``ValueError``, an ``OSError`` such as an unwritable
    output folder, a sub-command's own ``SystemExit`` message) is printed as ``shearband
    <command>: <message>`` and exits with status 2 (``CommandError``); a bad count is
    argparse's usage error at parse time (``count_arg``), exit status 2 too. Anything else is
    a bug and keeps its traceback."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    name = args.cmd + (" --resume" if getattr(args, "resume", None) is not None else "")
    try:
        return args.func(args)
    except CommandError:
        raise
    except SystemExit as e:
        if isinstance(e.code, str):
            _fail(name, e.code)
        raise
    except ValueError as e:
        _fail(name, str(e))
    except OSError as e:
        _fail(name, _os_message(e))
    except KeyboardInterrupt:
        print(f"shearband {name}: interrupted", file=sys.stderr)
        raise SystemExit(130) from None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
