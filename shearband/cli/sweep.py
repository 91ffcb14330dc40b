"""``shearband sweep CONFIG.toml``: a grid of ensembles, in-process or on Dask (see
:mod:`core.ensemble.sweep` for the file's keys)."""

from __future__ import annotations

import os
import shlex
import time
from pathlib import Path

from core.config import count_arg
from core.ensemble import (
    MAX_TIMEOUT,
    MAX_WORKERS,
    Sweep,
    check_horizon,
    check_scheduler_address,
    open_client,
    output_lock,
    run_sweep,
)
from core.ensemble import sweep as sweep_module
from core.ensemble.estimate import about, rate_text
from shearband.cli import add_dask_options, path_arg, seconds_arg


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a grid of ensembles (in-process or on Dask)")
    p.add_argument("config", type=path_arg, help="the sweep's TOML file (see docs/cluster.md)")
    p.add_argument("--out", type=path_arg, default="runs/sweep", help="output directory")
    add_dask_options(
        p,
        "start a Dask LocalCluster on loopback",
        "use a running Dask scheduler (trusted: see docs/cluster.md)",
        "LocalCluster worker processes",
    )
    p.add_argument(
        "--threads",
        type=count_arg(1, MAX_WORKERS),
        default=None,
        help=f"cores per task, 1 to {MAX_WORKERS}",
    )
    p.add_argument(
        "--timeout",
        type=seconds_arg(MAX_TIMEOUT),
        default=30.0,
        metavar="SECONDS",
        help=f"how long to wait for --scheduler to answer, at most {MAX_TIMEOUT:g}",
    )
    p.add_argument("--dashboard", action="store_true", help="serve and print the Dask dashboard")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--force",
        action="store_true",
        help=f"run a grid of more than {sweep_module.MAX_POINTS:,} points, or one estimated "
        "to take longer than the horizon (docs/reliability.md)",
    )
    p.set_defaults(func=_cli)


def _announce(n: int) -> None:
    if n > 1000:  # checking takes about 0.1 ms a point: say what is going on
        print(f"sweep: {n:,} points; checking each of them ...", flush=True)


def _check_outputs_are_not_the_input(sweep: Sweep, config: Path, out: Path) -> None:
    """No point's result (``OUT/<point>.npz``) is the sweep file itself."""
    for p in sweep.points:
        target = out / f"{p.name}.npz"
        try:
            same = os.path.samefile(target, config)
        except OSError:
            same = False
        if same:
            raise ValueError(
                f"the result of grid point {p.name}, {target}, would replace the sweep file "
                f"{config} (the same file); choose another --out"
            )


def _cores(client, args) -> int:
    if client is None:
        if args.threads is not None:
            return args.threads
        import numba

        return numba.get_num_threads()
    workers = client.scheduler_info().get("workers", {})
    return max(1, len(workers)) * (args.threads or 1)


def _cli(args) -> int:
    cap = None if args.force else sweep_module.MAX_POINTS
    sweep = Sweep.from_file(args.config, max_points=cap, announce=_announce)  # ValueError: main
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    _check_outputs_are_not_the_input(sweep, Path(args.config), Path(args.out))
    core_s = sweep.seconds(1)
    print(
        f"sweep: {len(sweep.points):,} point{'s' if len(sweep.points) != 1 else ''}, "
        f"{sweep.site_steps():.3g} site-steps: {about(core_s)} of core time ({rate_text()})",
        flush=True,
    )
    what = f"the sweep ({len(sweep.points):,} points, {sweep.site_steps():.3g} site-steps)"
    hint = "sweep fewer points, steps or samples"
    if args.scheduler is None:  # the cores are known before anything starts
        cores = args.workers * (args.threads or 1) if args.cluster else _cores(None, args)
        check_horizon(core_s / cores, f"{what} on {cores} core(s)", args.force, hint)
    command = shlex.join(["shearband", *args.argv])
    t0 = time.perf_counter()
    with (
        output_lock(args.out, command),  # before a cluster starts; run_sweep nests in it
        open_client(
            args.cluster, args.scheduler, args.workers, args.dashboard, args.timeout
        ) as client,
    ):
        if args.scheduler is not None:
            cores = _cores(client, args)
            check_horizon(core_s / cores, f"{what} on {cores} core(s)", args.force, hint)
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
