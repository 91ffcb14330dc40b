"""The ``shearband`` command line."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from ._version import __version__
from .config import BOUNDARIES, DTYPES, LATTICES, SEARCHES, ModelConfig
from .ensemble import OBSERVABLES, load_result, resume_ensemble, run_ensemble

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


def _rollout(args: argparse.Namespace) -> int:
    if args.resume is not None:
        return _resume(args)
    try:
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
    except ValueError as e:
        raise SystemExit(f"shearband rollout: {e}") from None
    steps = args.steps if args.steps is not None else 1000 * config.ly
    out = Path(args.out)
    if (out / "result.npz").exists() and not args.force:
        raise SystemExit(
            f"shearband rollout: {out}/result.npz exists; pass --force to overwrite or choose "
            f"another --out"
        )
    default_obs = HIER_OBSERVABLES if config.lattice == "hierarchical" else ROLLOUT_OBSERVABLES
    obs = tuple(args.observables) if args.observables else default_obs
    snap_times = sorted({0, steps // 100, steps // 10, steps}) if "snapshots" in obs else None
    command = shlex.join(["shearband", *args.argv])
    ckpt = out / CHECKPOINT if args.checkpoint_every is not None else None
    info = {
        "config": config.to_dict(),
        "steps": steps,
        "samples": args.samples,
        "seed": args.seed,
        "observables": list(obs),
        "version": __version__,
        "command": command,
        "checkpoint_every": args.checkpoint_every,
        "plots": not args.no_plots,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(info, indent=2) + "\n")
    t0 = time.perf_counter()
    try:
        result = run_ensemble(
            config,
            steps,
            args.samples,
            args.seed,
            observables=obs,
            snapshot_times=snap_times,
            threads=args.threads,
            progress=not args.quiet,
            command=command,
            checkpoint=ckpt,
            checkpoint_every=args.checkpoint_every,
        )
    except ValueError as e:
        raise SystemExit(f"shearband rollout: {e}") from None
    return _finish(out, result, time.perf_counter() - t0, info["plots"])


CHECKPOINT = "checkpoint.npz"


def _resume(args: argparse.Namespace) -> int:
    out = Path(args.resume)
    ckpt = out / CHECKPOINT
    if not ckpt.exists():
        if (out / "result.npz").exists():
            print(f"{out}: the run is complete ({out}/result.npz); nothing to resume")
            return 0
        raise SystemExit(f"shearband rollout --resume: no {CHECKPOINT} in {out}")
    try:
        info = json.loads((out / "config.json").read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"shearband rollout --resume: unreadable {out}/config.json: {e}") from None
    t0 = time.perf_counter()
    try:
        result = resume_ensemble(
            ckpt,
            checkpoint_every=info.get("checkpoint_every"),
            threads=args.threads,
            progress=not args.quiet,
        )
    except ValueError as e:
        raise SystemExit(f"shearband rollout --resume: {e}") from None
    return _finish(out, result, time.perf_counter() - t0, info.get("plots", True))


def _finish(out: Path, result, elapsed: float, plots: bool) -> int:
    result.meta["elapsed_s"] = round(elapsed, 3)
    path = result.save(out / "result.npz")
    (out / CHECKPOINT).unlink(missing_ok=True)  # the result supersedes it
    print(f"wrote {path} ({result.samples} samples x {result.steps} steps in {elapsed:.1f} s)")
    _summary(result)
    if plots:
        from .plotting import plot_result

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
    from .plotting import plot_result

    try:
        result = load_result(args.dir)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"shearband plot: {e}") from None
    for p in plot_result(result, args.out or Path(args.dir)):
        print(f"wrote {p}")
    return 0


def _refresh_pair(s: str) -> float:
    return float(s)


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
    r.add_argument("--steps", type=int, default=None, help="steps (default: 1000 * ly)")
    r.add_argument("--samples", type=int, default=32)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument(
        "--observables",
        nargs="+",
        choices=OBSERVABLES,
        default=None,
        help=f"what to record (default: {' '.join(ROLLOUT_OBSERVABLES)})",
    )
    r.add_argument("--threads", type=int, default=None, help="cores to use (default: all)")
    r.add_argument("--out", default="runs/rollout", help="output directory")
    r.add_argument("--force", action="store_true", help="overwrite an existing result")
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--checkpoint-every",
        type=float,
        default=None,
        metavar="SECONDS",
        help="write the whole state atomically to OUT/checkpoint.npz this often",
    )
    r.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue the interrupted rollout in DIR (other model flags ignored)",
    )
    r.set_defaults(func=_rollout)

    q = sub.add_parser("plot", help="redraw the figures of a rollout directory")
    q.add_argument("dir", help="a rollout directory (or its result.npz)")
    q.add_argument("--out", default=None, help="where to write the PNGs (default: dir)")
    q.set_defaults(func=_plot)

    from . import bench, reproduce, sweep  # each module registers its own sub-command

    reproduce.add_parser(sub)
    sweep.add_parser(sub)
    bench.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
