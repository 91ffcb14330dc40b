"""``shearband bench``: speed and accuracy of every precision and search mode
(:mod:`shearband.bench`)."""

from __future__ import annotations

import json
import shlex

from core.config import count_arg
from core.ensemble import atomic_write_text, output_lock
from shearband.bench import MAX_BASE_SEED, PRESETS, pareto, run_bench, table
from shearband.cli import path_arg


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="speed and accuracy of every precision and search mode")
    p.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default="quick",
        help="quick: a few minutes; full: L up to 1024 and 200-sample ensembles",
    )
    p.add_argument("--lattice", choices=("site", "tilted"), default="site")
    p.add_argument(
        "--seed",
        type=count_arg(0, MAX_BASE_SEED),
        default=0,
        help=f"base seed in [0, {MAX_BASE_SEED}] (its runs take seeds up to 2000 above it)",
    )
    p.add_argument("--out", type=path_arg, default="runs/bench", help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cli)


def _cli(args) -> int:
    command = shlex.join(["shearband", *args.argv])
    try:
        with output_lock(args.out, command) as out:  # a bad --out is refused before any work
            report = run_bench(args.preset, args.lattice, args.seed, progress=not args.quiet)
            report["command"] = command
            atomic_write_text(out / "bench.json", json.dumps(report, indent=2) + "\n")
            md = table(report)
            atomic_write_text(out / "modes.md", md)
            print(md)
            try:
                pareto(report, out / "pareto.png")
                print(f"wrote {out / 'pareto.png'}")
            except ImportError:
                print("matplotlib missing: no pareto.png (pip install 'shearband[plots]')")
    except ValueError as e:
        raise SystemExit(f"shearband bench: {e}") from None
    print(f"wrote {out / 'bench.json'} and {out / 'modes.md'}")
    return 0
