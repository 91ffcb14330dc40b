"""The presets of ``shearband reproduce``: every size, time and sample count of every target.

Each preset is a TOML file next to this module (``quick.toml``, ``paper.toml``, ``tiny.toml``;
``paper.toml`` says what each section is for). ``load_preset`` reads one and checks it against
``SCHEMA``: every section and key present, nothing unknown, each value of its kind, and the
lists that are zipped together of one length. Arrays come back as tuples (immutable, like the
rest of a run's description).
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from typing import Any

#: The presets, in the order the command line lists them.
PRESETS = ("quick", "paper", "tiny")

# kinds of values: a whole number >= 1, a finite number > 0, non-empty lists of them, and
# ``cases``: a non-empty list of [L, t, samples] (L and samples whole numbers, t a number)
_KINDS = {
    "count": "a whole number >= 1",
    "number": "a finite number > 0",
    "counts": "a non-empty list of whole numbers >= 1",
    "numbers": "a non-empty list of finite numbers > 0",
    "cases": "a non-empty list of [L, t, samples] (whole L and samples >= 1, t > 0)",
}

#: ``{section: {key: kind}}`` of every preset.
SCHEMA: dict[str, dict[str, str]] = {
    "maps": {"L": "count", "mult": "numbers"},
    "sizes": {"L": "counts", "tmax_L": "numbers", "samples": "counts"},
    "age": {"L": "count", "t_age": "count", "steps": "count", "samples": "count"},
    "long": {"Ly": "counts", "ratios": "numbers", "tmax_Ly": "number", "samples": "count"},
    "wide": {"Lx": "count", "Ly": "counts", "tmax_Ly": "number", "samples": "counts"},
    "disthist": {"L": "count", "windows": "counts", "samples": "count"},
    "pdt": {"cases": "cases", "cases_tau": "cases"},
    "rough": {"L": "counts", "steps": "count", "samples": "counts", "samples_t0": "count"},
    "high": {"L": "count", "rho": "numbers", "tmax_L": "number", "samples": "count"},
    "lattices": {"L": "counts"},
    "ell": {"Lx": "counts", "fac": "numbers", "tmax_Ly": "number", "samples": "count"},
}

#: Lists that are read side by side (one entry per size): they must have one length.
SAME_LENGTH = {
    "sizes": ("L", "tmax_L", "samples"),
    "wide": ("Ly", "samples"),
    "rough": ("L", "samples"),
}


def _is_count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 1


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _is_case(v) -> bool:
    return (
        isinstance(v, list)
        and len(v) == 3
        and _is_count(v[0])
        and _is_number(v[1])
        and _is_count(v[2])
    )


_CHECKS = {
    "count": _is_count,
    "number": _is_number,
    "counts": lambda v: isinstance(v, list) and bool(v) and all(map(_is_count, v)),
    "numbers": lambda v: isinstance(v, list) and bool(v) and all(map(_is_number, v)),
    "cases": lambda v: isinstance(v, list) and bool(v) and all(map(_is_case, v)),
}


def _frozen(v):
    return tuple(_frozen(u) for u in v) if isinstance(v, list) else v


def _exactly(got: dict, want: dict, what: str, item: str) -> None:
    """A ``ValueError`` unless ``got`` has exactly the keys of ``want``."""
    unknown = sorted(set(got) - set(want))
    missing = [k for k in want if k not in got]
    if unknown or missing:
        raise ValueError(
            f"{what} has unknown {item}(s) {unknown}, missing {item}(s) {missing}; "
            f"its {item}s are {list(want)}"
        )


def check_preset(data: dict[str, Any], where: str = "preset") -> dict[str, dict[str, Any]]:
    """``data`` (a parsed preset file) checked against ``SCHEMA``, with lists as tuples.

    A ``ValueError`` starting with ``where`` names the section and key of the first problem.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{where}: a preset must be a table of sections")
    _exactly(data, SCHEMA, f"{where}: the preset", "section")
    out: dict[str, dict[str, Any]] = {}
    for section, keys in SCHEMA.items():
        table = data[section]
        if not isinstance(table, dict):
            raise ValueError(f"{where}: {section} must be a table [{section}], got {table!r}")
        _exactly(table, keys, f"{where}: [{section}]", "key")
        for key, kind in keys.items():
            if not _CHECKS[kind](table[key]):
                raise ValueError(
                    f"{where}: [{section}] {key} = {table[key]!r}: must be {_KINDS[kind]}"
                )
        zipped = SAME_LENGTH.get(section, ())
        if len({len(table[k]) for k in zipped}) > 1:
            sizes = ", ".join(f"{k} has {len(table[k])}" for k in zipped)
            raise ValueError(f"{where}: [{section}] lists of one length needed: {sizes}")
        out[section] = {k: _frozen(table[k]) for k in keys}
    return out


def load_preset(name: str) -> dict[str, dict[str, Any]]:
    """The preset ``name`` (one of ``PRESETS``), read from its TOML file and checked."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {name!r}")
    path = resources.files(__name__) / f"{name}.toml"
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"preset file {name}.toml: not valid TOML: {e}") from None
    return check_preset(data, f"preset file {name}.toml")


#: Every preset, loaded and checked once: ``PARAMS[preset][section][key]``.
PARAMS: dict[str, dict[str, dict[str, Any]]] = {name: load_preset(name) for name in PRESETS}
