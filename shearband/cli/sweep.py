"""``shearband sweep CONFIG.toml``: a grid of ensembles, in-process or on Dask (see
:mod:`core.ensemble.sweep` for the file's keys)."""

from __future__ import annotations

import shlex
import time

from core.config import MAX_STEPS, count_arg
from core.ensemble import (
    Sweep,
    check_scheduler_address,
    open_client,
    output_lock,
    run_sweep,
)
from shearband.cli import add_dask_options


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a grid of ensembles (in-process or on Dask)")
    p.add_argument("config", help="the sweep's TOML file (see docs/cluster.md)")
    p.add_argument("--out", default="runs/sweep", help="output directory")
    add_dask_options(
        p,
        "start a Dask LocalCluster on loopback",
        "use a running Dask scheduler (trusted: see docs/cluster.md)",
        "LocalCluster worker processes",
    )
    p.add_argument("--threads", type=count_arg(1, MAX_STEPS), default=None, help="cores per task")
    p.add_argument(
        "--timeout",
        type=float,
        default=30.0,
        metavar="SECONDS",
        help="how long to wait for --scheduler to answer",
    )
    p.add_argument("--dashboard", action="store_true", help="serve and print the Dask dashboard")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cli)


def _cli(args) -> int:
    sweep = Sweep.from_file(args.config)  # a bad file is a ValueError: `main` reports it
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    command = shlex.join(["shearband", *args.argv])
    t0 = time.perf_counter()
    with (
        output_lock(args.out, command),  # before a cluster starts; run_sweep nests in it
        open_client(
            args.cluster, args.scheduler, args.workers, args.dashboard, args.timeout
        ) as client,
    ):
        counts = run_sweep(
            sweep,
            args.out,
            client=client,
            threads=args.threads,
            progress=not args.quiet,
            command=command,
        )
    print(
        f"sweep: {counts['points']} points, {counts['computed']} chunks computed, "
        f"{counts['reused']} reused, {time.perf_counter() - t0:.1f} s -> {args.out}"
    )
    return 0
