"""``shearband plot DIR``: redraw the figures of a rollout folder."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from core.ensemble import load_result
from core.ensemble.storage import check_output_dir
from shearband.cli import path_arg


def _plot(args: argparse.Namespace) -> int:
    from shearband.plotting import plot_result

    source = Path(args.dir)
    if source.is_dir():
        source = source / "result.npz"
    out = Path(args.out) if args.out is not None else source.parent
    result = load_result(source)
    check_output_dir(out)
    # the figures are PNGs with fixed names: never over the result they are drawn from
    try:
        inside = os.path.samefile(source.parent, out)
    except OSError:
        inside = False
    if inside and source.suffix.lower() == ".png":
        raise ValueError(
            f"{source} is the input, and the figures written to {out} are PNGs that could "
            f"replace it; choose another --out (or give the result a .npz name)"
        )
    for p in plot_result(result, out):
        print(f"wrote {p}")
    return 0


def add_parser(sub) -> None:
    q = sub.add_parser("plot", help="redraw the figures of a rollout directory")
    q.add_argument("dir", type=path_arg, help="a rollout directory (or its result.npz)")
    q.add_argument(
        "--out", type=path_arg, default=None, help="where to write the PNGs (default: dir)"
    )
    q.set_defaults(func=_plot)
