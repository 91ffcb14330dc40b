"""``shearband bench``: the speed-for-accuracy trade of the precision and search modes."""

from __future__ import annotations

import argparse


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("bench", help="measure speed and accuracy of every precision/search mode")
    p.set_defaults(func=_run)
    return p


def _run(args: argparse.Namespace) -> int:
    raise SystemExit("shearband bench: not available yet in this version")
