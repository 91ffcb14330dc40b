"""``shearband reproduce``: the paper's figures, one command per figure (being built)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("reproduce", help="reproduce the paper's figures (Figs. 3-15)")
    p.set_defaults(func=_run)
    return p


def _run(args: argparse.Namespace) -> int:
    raise SystemExit("shearband reproduce: not available yet in this version")
