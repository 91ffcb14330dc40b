"""``shearband reproduce [FIG ...]``: the paper's figures (see :mod:`shearband.reproduce` and
docs/reproduction.md). Progress lines go to stdout; ``--list`` prints the targets and their
runs without running anything."""

from __future__ import annotations

import argparse
import contextlib
import logging
import shlex
import sys
from pathlib import Path

from core.config import count_arg
from core.ensemble import MAX_WORKERS, open_client
from shearband.cli import add_dask_options, path_arg
from shearband.reproduce import MAX_BASE_SEED, PRESETS, TARGETS, Context, reproduce, resolve


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``reproduce`` to the sub-commands ``sub`` of the ``shearband`` parser."""
    names = ", ".join(f"{t.name} ({t.alias})" for t in TARGETS)
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's figures (Figs. 3-15)",
        description=(
            "Run the ensembles of the paper's data figures and draw them in the paper's style; "
            f"figures: {names}, or all. Results are kept under OUT/data and reused while their "
            "spec is unchanged; OUT/metrics.json holds the measured numbers."
        ),
    )
    p.add_argument(
        "figures", nargs="*", default=["all"], metavar="FIG", help="figures to make (default: all)"
    )
    p.add_argument(
        "--preset",
        choices=PRESETS,
        default="quick",
        help="quick: minutes on 2 cores; paper: the paper's sizes (a cluster); "
        "tiny: a smoke test (default: quick)",
    )
    p.add_argument(
        "--out",
        type=path_arg,
        default=None,
        help="output directory (default: runs/reproduce/PRESET)",
    )
    p.add_argument(
        "--threads",
        type=count_arg(1, MAX_WORKERS),
        default=None,
        help=f"cores to use, 1 to {MAX_WORKERS} (default: all)",
    )
    p.add_argument(
        "--seed",
        type=count_arg(0, MAX_BASE_SEED),
        default=0,
        help=f"base seed in [0, {MAX_BASE_SEED}]: run NAME gets base * 2**32 + crc32(NAME) "
        "(default: 0)",
    )
    p.add_argument("--no-run", action="store_true", help="only redraw from saved results")
    p.add_argument("--force", action="store_true", help="rerun even if a saved result matches")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--list", action="store_true", help="list the figures and runs, run nothing")
    add_dask_options(
        p,
        "run the ensembles as a durable sweep on a Dask LocalCluster",
        "run them as a durable sweep on a running Dask scheduler",
        f"LocalCluster worker processes, 1 to {MAX_WORKERS} (default: 2)",
    )
    p.set_defaults(func=_run)
    return p


def _run(args: argparse.Namespace) -> int:
    argv = getattr(args, "argv", None)
    command = shlex.join(["shearband", *argv]) if argv else None
    try:
        if args.list:
            _list(args)
            return 0
        resolve(args.figures)  # a bad figure name is refused before a cluster starts
        with _log_to_stdout(), open_client(args.cluster, args.scheduler, args.workers) as client:
            reproduce(
                args.figures,
                args.preset,
                args.out,
                seed=args.seed,
                threads=args.threads,
                run=not args.no_run,
                force=args.force,
                progress=not args.quiet,
                command=command,
                client=client,
            )
    except ValueError as e:
        raise SystemExit(f"shearband reproduce: {e}") from None
    return 0


def _list(args: argparse.Namespace) -> None:
    """Print the chosen targets and their runs."""
    ctx = Context(args.preset, Path(args.out or "."), args.seed)
    for t in resolve(args.figures):
        fig = f"Fig. {t.number}" if t.number else t.label
        print(f"{t.name:9s} {t.alias:10s} {fig:10s} {t.caption}")
        for p in t.runs(ctx):
            c = p.config
            print(f"    {p.name}: {c.lattice} {c.ly}x{c.lx}, {p.samples} x {p.steps}")


@contextlib.contextmanager
def _log_to_stdout():
    """The progress lines of ``shearband.reproduce`` (INFO) on stdout, for the call."""
    logger = logging.getLogger("shearband.reproduce")
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("%(message)s"))
    level, propagate = logger.level, logger.propagate
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        logger.propagate = propagate
