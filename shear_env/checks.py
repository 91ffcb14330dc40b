"""What the command lines of ``shear_env`` and ``agents`` check before they work, and how they
write what they computed.

- Seed ranges ``A:B`` hold at most ``MAX_EPISODES`` seeds (one lattice each, in one vector
  env) and end at ``2**63`` (the seeds are int64 in numpy): ``check_seed_range``.
- An output file is checked before the work (``check_output``): not empty, not a directory,
  not one of the command's inputs (whatever ``--force`` says), not an existing file unless
  ``--force``, and its folder exists (or can be created) and a file can really be created in
  it (a probe file, removed at once: ``os.access`` says yes to root even in ``/proc``).
  ``check_output_dir`` does the same for a folder of figures.
- Results are written atomically with core's writer (``core.ensemble.storage``:
  ``atomic_write_text``, ``atomic_path``): a temporary file in the same folder, flushed to
  disk and renamed over the target, so a failed write keeps the previous file and leaves no
  partial one.

Every refusal is a ``ValueError`` saying what was wrong and what is allowed.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from core.ensemble.plan import MAX_SEED  # the largest seed: seeds are int64 in numpy
from core.ensemble.storage import probe_writable

#: the most seeds (episodes) one range may hold: each is one lattice of one vector env
MAX_EPISODES = 100_000


def check_seed_range(seeds: range, what: str = "seeds") -> range:
    """``seeds`` (a range ``A:B`` with ``0 <= A < B``) if it holds at most ``MAX_EPISODES``
    seeds and ``B - 1 <= MAX_SEED``, else a ValueError naming ``what`` and the caps."""
    text = f"{seeds.start}:{seeds.stop}"
    if seeds.stop - 1 > MAX_SEED:
        raise ValueError(
            f"{what} {text}: seeds must be at most 2**63 - 1 = {MAX_SEED} (they are int64), "
            f"so B <= 2**63"
        )
    if len(seeds) > MAX_EPISODES:
        raise ValueError(
            f"{what} {text} holds {len(seeds)} seeds; a range may hold at most {MAX_EPISODES} "
            "seeds (one episode, one lattice each); split the evaluation"
        )
    return seeds


def _existing_ancestor(p: Path) -> Path:
    for d in p.parents:
        if d.exists() or d.is_symlink():
            return d
    return Path(".")


def _same(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output(
    path: str | os.PathLike | None,
    what: str = "--out",
    *,
    force: bool = False,
    inputs: Iterable[str | os.PathLike] = (),
    create_parent: bool = False,
    force_flag: str = "--force",
) -> Path:
    """The output file ``path`` of a command, checked before the work (ValueError otherwise).

    ``what`` names it in messages (a flag such as ``--out``, or ``""`` for a positional
    argument); ``inputs`` are the files the command reads (the output may never be one of
    them, ``force`` or not); an existing file is refused unless ``force``; ``create_parent``:
    a missing folder is fine if it can be created (the caller creates it when it writes).
    """
    label = f"{what} " if what else ""
    if path is None or str(path) == "":
        raise ValueError(f"{what or 'the output path'} is empty; give a file path")
    p = Path(path)
    where = f"cannot write {label}{p}"
    if p.is_dir():
        raise ValueError(f"{where}: it is a directory; give a file path")
    if p.name in ("", ".", ".."):
        raise ValueError(f"{where}: give a file path, not a folder")
    for inp in inputs:
        if _same(p, Path(inp)):
            raise ValueError(
                f"{label}{p} is the input {inp}: writing it would destroy what the command "
                f"reads ({force_flag} never overwrites an input); choose another path"
            )
    if (p.exists() or p.is_symlink()) and not force:
        raise ValueError(
            f"{label}{p} exists; pass {force_flag} to overwrite it or choose another path"
        )
    parent = p.parent
    if not parent.exists():
        if not create_parent:
            raise ValueError(f"{where}: the directory {parent} does not exist")
        parent = _existing_ancestor(p)
    if not parent.is_dir():
        raise ValueError(f"{where}: {parent} is not a directory")
    try:
        probe_writable(parent)
    except OSError as e:
        raise ValueError(f"{where}: no file can be created in {parent} ({_reason(e)})") from None
    return p


def check_output_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """A folder a command writes files into: not a file, and it exists and takes files or can
    be created (ValueError otherwise; the caller creates it)."""
    if path is None or str(path) == "":
        raise ValueError(f"{what} is empty; give a folder")
    p = Path(path)
    where = f"cannot write into {what} {p}"
    if p.exists() and not p.is_dir():
        raise ValueError(f"{what} {p} exists and is not a directory")
    folder = p if p.is_dir() else _existing_ancestor(p / "x")
    if not folder.is_dir():
        raise ValueError(f"{where}: {folder} is not a directory")
    try:
        probe_writable(folder)
    except OSError as e:
        raise ValueError(f"{where}: no file can be created in {folder} ({_reason(e)})") from None
    return p


def refuse_existing(paths: Iterable[Path], force: bool, force_flag: str = "--force") -> None:
    """A ValueError naming the files of ``paths`` that exist, unless ``force``."""
    there = [str(p) for p in paths if p.exists()]
    if there and not force:
        raise ValueError(
            f"{', '.join(there)} exist{'s' if len(there) == 1 else ''}; pass {force_flag} to "
            "overwrite or choose another folder"
        )


def _reason(e: OSError) -> str:
    return f"{e.strerror or e}" + (f" [errno {e.errno}]" if e.errno else "")
