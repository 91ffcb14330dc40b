"""What the command lines of ``shear_env`` and ``agents`` check before they work, and how they
write what they computed.

- Seed ranges ``A:B`` hold at most ``MAX_EPISODES`` seeds (one lattice each, in one vector
  env) and end at ``2**63`` (the seeds are int64 in numpy): ``check_seed_range``.
- The one parser of seed arguments, ``parse_seeds``: ``A:B`` (a range) or ``fresh:N`` (N
  distinct seeds drawn from the operating system's entropy, ``secrets``, in ``[0, MAX_SEED]``,
  none in a published range ``PUBLISHED_SEEDS``: a draw that hits one is drawn again).
  ``check_not_tuning`` refuses evaluation seeds that overlap the tuning seeds.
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
import secrets
from collections.abc import Callable, Iterable, Sequence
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


#: the seed ranges printed in the docs: the reference solvers' tuning seeds (``agents``'
#: training seeds ``0:32`` lie inside), PPO's validation seeds and the old held-out seeds.
#: Anything tuned or reported on them may have been fitted to them; fresh draws avoid them.
TUNING_SEEDS = range(0, 64)
VALIDATION_SEEDS = range(10_000, 10_256)
HELD_OUT_SEEDS = range(100_000, 100_200)
PUBLISHED_SEEDS: dict[str, range] = {
    "tuning": TUNING_SEEDS,
    "validation": VALIDATION_SEEDS,
    "held-out": HELD_OUT_SEEDS,
}
FRESH_PREFIX = "fresh:"


class FreshSeeds(tuple[int, ...]):
    """Seeds drawn from OS entropy by ``parse_seeds("fresh:N")``: a tuple of distinct ints
    (``fresh`` is True; ``text`` is the argument that asked for them)."""

    fresh = True
    text: str

    def __new__(cls, seeds: Iterable[int], text: str = "") -> FreshSeeds:
        self = super().__new__(cls, (int(s) for s in seeds))
        self.text = text or f"{FRESH_PREFIX}{len(self)}"
        return self


def is_fresh(seeds: object) -> bool:
    """Whether ``seeds`` came from a ``fresh:N`` draw."""
    return isinstance(seeds, FreshSeeds)


def _published_hit(seed: int) -> str | None:
    for name, r in PUBLISHED_SEEDS.items():
        if seed in r:
            return name
    return None


def draw_fresh_seeds(
    n: int, what: str = "seeds", draw: Callable[[], int] | None = None
) -> FreshSeeds:
    """``n`` distinct seeds in ``[0, MAX_SEED]`` from the OS's entropy
    (``secrets.randbelow``; ``draw`` replaces it in tests), none in ``PUBLISHED_SEEDS``: a draw
    in a published range, or a repeat, is drawn again (ValueError if ``n`` is not in
    ``1 ... MAX_EPISODES`` or the source keeps repeating itself)."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_EPISODES:
        raise ValueError(
            f"{what} {FRESH_PREFIX}N needs a whole number N in 1 ... {MAX_EPISODES}, got {n!r}"
        )
    source = draw if draw is not None else (lambda: secrets.randbelow(MAX_SEED + 1))
    out: dict[int, None] = {}
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 10 * n + 100:
            raise ValueError(
                f"{what} {FRESH_PREFIX}{n}: the entropy source gave {tries} draws without "
                f"{n} distinct seeds outside the published ranges"
            )
        s = int(source())
        if not 0 <= s <= MAX_SEED or _published_hit(s) is not None or s in out:
            continue
        out[s] = None
    return FreshSeeds(out, f"{FRESH_PREFIX}{n}")


def parse_seeds(
    text: str,
    what: str = "seeds",
    *,
    fresh: bool = True,
    draw: Callable[[], int] | None = None,
) -> range | FreshSeeds:
    """The one parser of seed arguments: ``"A:B"`` -> ``range(A, B)`` (``0 <= A < B``,
    ``check_seed_range``), ``"fresh:N"`` -> ``N`` fresh seeds (``draw_fresh_seeds``; refused
    when ``fresh`` is False, e.g. for tuning seeds, which must be reproducible). A ValueError
    naming ``what`` and what is allowed otherwise."""
    text = str(text).strip()
    if text.lower().startswith(FRESH_PREFIX):
        if not fresh:
            raise ValueError(
                f"{what} must be a range A:B (seeds A ... B-1); {text!r}: fresh seeds are for "
                "evaluation only (these seeds must be reproducible)"
            )
        num = text[len(FRESH_PREFIX) :]
        try:
            n = int(num)
        except ValueError:
            n = None
        if n is None or not num.strip().isdigit():
            raise ValueError(
                f"{what} {FRESH_PREFIX}N needs a whole number N in 1 ... {MAX_EPISODES}, "
                f"got {text!r}"
            )
        return draw_fresh_seeds(n, what, draw)
    allowed = "a range START:STOP of whole numbers (A:B: seeds A ... B-1, e.g. 100000:100200)"
    if fresh:
        allowed += f" or {FRESH_PREFIX}N (N seeds drawn from OS entropy)"
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"{what} must be {allowed}, got {text!r}") from None
    if not 0 <= a < b:
        raise ValueError(
            f"{what} must satisfy 0 <= START < STOP (A:B with 0 <= A < B), got {text!r}"
        )
    return check_seed_range(range(a, b), what)


def seeds_record(seeds: Sequence[int]) -> dict[str, object]:
    """How a JSON result records its seeds: ``{"fresh": bool, "source": "fresh:N" | "A:B",
    "n": N}`` (the seeds themselves are listed next to it)."""
    if is_fresh(seeds):
        assert isinstance(seeds, FreshSeeds)
        return {"fresh": True, "source": seeds.text, "n": len(seeds),
                "drawn_from": "secrets.randbelow(2**63), published ranges redrawn"}  # fmt: skip
    if isinstance(seeds, range):
        return {"fresh": False, "source": f"{seeds.start}:{seeds.stop}", "n": len(seeds)}
    return {"fresh": False, "source": "list", "n": len(seeds)}


def check_not_tuning(
    seeds: Sequence[int],
    tuning: range,
    what: str = "--seeds",
    flag: str = "--allow-tuning-seeds",
    allow: bool = False,
) -> None:
    """Evaluation seeds may not overlap the tuning seeds (a tuned policy has seen them):
    a ValueError naming both and ``flag`` unless ``allow``."""
    if allow:
        return
    if isinstance(seeds, range):
        lo, hi = max(seeds.start, tuning.start), min(seeds.stop, tuning.stop)
        hits = list(range(lo, min(hi, lo + 3))) if lo < hi else []
    else:
        hits = [s for s in seeds if s in tuning][:3]
    if hits:
        raise ValueError(
            f"{what} overlap the tuning seeds {tuning.start}:{tuning.stop} (e.g. "
            f"{', '.join(map(str, hits))}): the tuned policies were fitted on them; evaluate on "
            f"fresh:N or seeds outside {tuning.start}:{tuning.stop}, or pass {flag} to do it "
            "anyway"
        )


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
