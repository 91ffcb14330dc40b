"""``shearband plot DIR``: redraw the figures of a rollout folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from core.ensemble import load_result


def _plot(args: argparse.Namespace) -> int:
    from shearband.plotting import plot_result

    result = load_result(args.dir)
    for p in plot_result(result, args.out or Path(args.dir)):
        print(f"wrote {p}")
    return 0


def add_parser(sub) -> None:
    q = sub.add_parser("plot", help="redraw the figures of a rollout directory")
    q.add_argument("dir", help="a rollout directory (or its result.npz)")
    q.add_argument("--out", default=None, help="where to write the PNGs (default: dir)")
    q.set_defaults(func=_plot)
