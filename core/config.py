"""The model's one configuration object, validated at construction.

Also the checks every entry point shares: whole numbers (``check_whole``, and ``count_arg`` for
command-line flags, checked at parse time), refresh ranges, choices, and the memory a run
needs against the memory this machine has (``check_memory``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from .tuning import MEMORY_CHECK_FROM

LATTICES = ("site", "tilted", "hierarchical")
BOUNDARIES = ("periodic", "open")
DTYPES = ("float64", "float32", "uint16", "uint32")
SEARCHES = ("exact", "window")
#: The ``ModelConfig`` fields that take one of a few names, and those names.
CHOICES = {"lattice": LATTICES, "boundary": BOUNDARIES, "dtype": DTYPES, "search": SEARCHES}

#: Largest ``lx``, ``ly`` and ``window``: rows and columns fit an int32, and a band's integer
#: sum (``lx`` values below ``2**32``) fits the int64 accumulator of every quantised dtype.
MAX_SIDE = 2**31 - 1
#: Largest ``lx * ly``: 2**40 elements (8 TiB of float64), beyond any single machine.
MAX_ELEMENTS = 2**40
#: Largest count of steps (and ``exact_every``): the int64 clock ``t`` has room to spare.
MAX_STEPS = 2**62

_REAL = (int, float, np.integer, np.floating)


def _is_real(value: Any) -> bool:
    """A real number: int, float or a numpy scalar of those; never a bool, string or complex."""
    return isinstance(value, _REAL) and not isinstance(value, bool | np.bool_)


def check_whole(value: Any, name: str, lo: int = 1, hi: int = MAX_SIDE) -> int:
    """``value`` as an ``int`` in ``[lo, hi]``, or a ValueError naming ``name``.

    Accepts ints, numpy integers and integral floats (``16.0``); rejects bools, strings, NaN,
    infinities, fractions and values outside the range, each with what is allowed.
    """
    if not _is_real(value):
        raise ValueError(f"{name} must be a whole number >= {lo}, got {value!r}")
    if isinstance(value, float | np.floating):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be a finite whole number >= {lo}, got {value!r}")
        if value != math.floor(value):
            raise ValueError(f"{name} must be a whole number >= {lo}, got {value!r}")
    v = int(value)
    if v < lo:
        raise ValueError(f"{name} must be >= {lo}, got {value!r}")
    if v > hi:
        raise ValueError(f"{name} must be <= {hi} (a whole number in [{lo}, {hi}]), got {value!r}")
    return v


def check_size(value: Any, name: str, hi: int = MAX_SIDE) -> int:
    """A lattice size or period: a whole number in ``[1, hi]`` (see ``check_whole``)."""
    return check_whole(value, name, 1, hi)


def check_unit(value: Any, name: str) -> float:
    """A real number in ``[0, 1]`` as a float (rejects bools, strings, NaN and infinities)."""
    if not _is_real(value):
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    v = float(value)
    if not (0.0 <= v <= 1.0):  # also rejects NaN
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    return v


def check_refresh(refresh: Any, name: str = "refresh") -> tuple[float, float]:
    """Validate a refresh range ``(a, b)`` with ``0 <= a <= b <= 1``; return it as floats.

    ``refresh`` is a tuple, list or 1-D array of two real numbers (not a string, dict, set or
    bools).
    """
    pair = isinstance(refresh, tuple | list) or (
        isinstance(refresh, np.ndarray) and refresh.ndim == 1
    )
    if not pair or len(refresh) != 2 or not all(_is_real(v) for v in refresh):
        raise ValueError(
            f"{name} must be a pair (a, b) of numbers with 0 <= a <= b <= 1, got {refresh!r}"
        )
    a, b = float(refresh[0]), float(refresh[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{name} must be finite numbers with 0 <= a <= b <= 1, got ({a}, {b})")
    if not (0.0 <= a <= 1.0 and 0.0 <= b <= 1.0):
        raise ValueError(f"{name} must lie inside [0, 1] (0 <= a <= b <= 1), got ({a}, {b})")
    if a > b:
        raise ValueError(f"{name} must have a <= b (0 <= a <= b <= 1), got ({a}, {b})")
    return a, b


def check_choice(value: Any, name: str, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return str(value)


def count_arg(minimum: int = 1, maximum: int = MAX_STEPS):
    """An argparse ``type=`` for a whole-number flag in ``[minimum, maximum]``.

    A bad value is argparse's usage error at parse time (``argument --workers: must be a whole
    number >= 1, got '0'``, exit status 2), before any work starts.
    """

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be a whole number >= {minimum}, got {text!r}"
            ) from None
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(
                f"must be a whole number in [{minimum}, {maximum}], got {text!r}"
            )
        return value

    parse.__name__ = "whole number"
    return parse


# --- memory ---------------------------------------------------------------------------------
def _read_int(path: str) -> int | None:
    try:
        with open(path) as f:
            text = f.read().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def available_memory() -> int | None:
    """Bytes this process can still allocate: ``MemAvailable`` (Linux; free pages elsewhere),
    capped by the cgroup's limit less its usage; None when neither can be read."""
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        avail = None
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    limit = _read_int("/sys/fs/cgroup/memory.max")  # "max" (no limit) reads as None
    if limit is not None:
        used = _read_int("/sys/fs/cgroup/memory.current") or 0
        room = max(0, limit - used)
        avail = room if avail is None else min(avail, room)
    try:  # an address-space limit (ulimit -v) less what this process has mapped
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            with open("/proc/self/statm") as f:
                mapped = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            room = max(0, soft - mapped)
            avail = room if avail is None else min(avail, room)
    except (ImportError, OSError, ValueError, IndexError):
        pass
    return avail


def format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def check_keys(d, allowed, what: str, kind: str = "key") -> None:
    """A ValueError unless ``d`` is a dict whose keys are all in ``allowed``; ``what`` names
    the table (``"ModelConfig"``), ``kind`` its entries (``"field"``)."""
    if not isinstance(d, dict):
        raise ValueError(
            f"a {what} must be a dict (table) of its {kind}s, got {type(d).__name__} {d!r}"
        )
    unknown = set(d) - set(allowed)
    if unknown:
        raise ValueError(
            f"unknown {what} {kind}(s) {sorted(map(str, unknown))}; allowed: {sorted(allowed)}"
        )


def check_memory(nbytes: int, what: str, hint: str, available: int | None = None) -> None:
    """A ValueError when ``what`` (e.g. ``"a 64 x 1000000000 lattice (lx=..., ly=...)"``)
    needs more than the available memory (``available_memory()`` unless given; unknown:
    no check; below 64 MiB: no check either, a failed allocation still says so). ``hint``
    says what to reduce."""
    if available is None and nbytes < MEMORY_CHECK_FROM:
        return
    avail = available_memory() if available is None else available
    if avail is not None and nbytes > avail:
        raise ValueError(
            f"{what} needs {format_bytes(nbytes)} of memory but only {format_bytes(avail)} "
            f"is available; {hint}"
        )


@dataclass(frozen=True)
class ModelConfig:
    """Parameters of the extremal-path model (conventions in docs/model.md).

    Attributes:
        lattice: ``"site"`` (square lattice, densities on sites, 3-neighbour stencil),
            ``"tilted"`` (45-degree lattice, densities on bonds, 2-neighbour stencil) or
            ``"hierarchical"`` (the diamond hierarchical lattice of ``generation`` n).
        lx: columns, the length along the shear band (a band has ``lx`` elements).
        ly: rows, the width across the band. ``lx`` and ``ly`` are whole numbers (ints, numpy
            integers or integral floats) in ``[1, 2**31 - 1]`` with ``lx * ly <= 2**40``;
            whether a lattice fits this machine's memory is checked when it is allocated.
        generation: only for ``"hierarchical"``: ``n >= 0``, ``4**n`` bonds, bands of ``2**n``
            bonds. ``lx`` and ``ly`` are then derived, ``2**n`` each (``lx * ly = 4**n``
            elements, a band of ``lx``); leave them at their defaults or pass exactly that.
        boundary: rows ``"periodic"`` (default; tilted then needs even ``ly``) or ``"open"``.
        rho_init: initial densities are i.i.d. ``U[rho_init, 1]`` (paper: 0).
        refresh: ``(a, b)``; band elements are redrawn from ``U[a, b]`` (paper: ``(0, 1)``).
        dtype: storage and arithmetic precision of the field. ``"float64"`` is the reference;
            ``"float32"`` halves memory and doubles the SIMD width; ``"uint16"``/``"uint32"``
            quantise a density to ``k / (2**bits - 1)`` with integer ``k``, so that band sums
            are exact (int32/int64 accumulators that cannot overflow) and ties are exact.
        search: ``"exact"`` (the full dynamic programme, default) or ``"window"``: search only
            a tube of ``window`` rows on each side of the previous band, with an exact search
            every ``exact_every`` steps (approximate; see docs/performance.md).
        window: half-width of the ``"window"`` tube, in rows. A tube of ``2 * window + 1 > ly``
            rows would hold every row: such a lattice searches exactly at every step (the
            same bands as ``search="exact"``), which is allowed.
        exact_every: period of the exact search in ``"window"`` mode, in steps.

    Every field is checked at construction; a bad value raises a ``ValueError`` naming it and
    saying what is allowed.
    """

    lattice: str = "site"
    lx: int = 64
    ly: int = 64
    boundary: str = "periodic"
    rho_init: float = 0.0
    refresh: tuple[float, float] = (0.0, 1.0)
    dtype: str = "float64"
    search: str = "exact"
    window: int = 8
    exact_every: int = 64
    generation: int | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        check_choice(self.lattice, "lattice", LATTICES)
        check_choice(self.boundary, "boundary", BOUNDARIES)
        check_choice(self.dtype, "dtype", DTYPES)
        check_choice(self.search, "search", SEARCHES)
        set_(self, "window", check_size(self.window, "window"))
        set_(self, "exact_every", check_size(self.exact_every, "exact_every", MAX_STEPS))
        set_(self, "lx", check_size(self.lx, "lx"))
        set_(self, "ly", check_size(self.ly, "ly"))
        if self.lattice == "hierarchical":
            g = self.generation
            if not isinstance(g, int | np.integer) or isinstance(g, bool) or not 0 <= g <= 12:
                raise ValueError(
                    f"generation must be a whole number in [0, 12] for the hierarchical "
                    f"lattice (4**generation bonds), got {g!r}"
                )
            g = int(g)
            set_(self, "generation", g)
            side = 2**g
            if (self.lx, self.ly) not in ((64, 64), (side, side)):
                raise ValueError(
                    f"lx and ly are derived from generation for the hierarchical lattice "
                    f"(2**{g} = {side} each); got lx={self.lx}, ly={self.ly}"
                )
            set_(self, "lx", side)
            set_(self, "ly", side)
            if self.search != "exact":
                raise ValueError("search must be 'exact' for the hierarchical lattice")
        elif self.generation is not None:
            raise ValueError(
                f"generation applies only to lattice='hierarchical', got lattice={self.lattice!r}"
            )
        if self.lx * self.ly > MAX_ELEMENTS:
            raise ValueError(
                f"lx * ly must be <= 2**40 elements, got lx={self.lx}, ly={self.ly} "
                f"({self.lx * self.ly} elements); reduce lx or ly"
            )
        if self.lattice == "tilted" and self.boundary == "periodic" and self.ly % 2:
            raise ValueError(
                f"ly must be even for a periodic tilted lattice (the bond parity must match "
                f"across the wrap), got ly={self.ly}; use an even ly or boundary='open'"
            )
        set_(self, "rho_init", check_unit(self.rho_init, "rho_init"))
        set_(self, "refresh", check_refresh(self.refresh))

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the public density array: ``(ly, lx)``, or ``(4**n,)`` if hierarchical."""
        if self.lattice == "hierarchical":
            return (self.lx * self.ly,)
        return (self.ly, self.lx)

    @property
    def levels(self) -> int:
        """``2**bits - 1`` for the quantised dtypes (a density is ``k / levels``), else 0."""
        return {"uint16": 2**16 - 1, "uint32": 2**32 - 1}.get(self.dtype, 0)

    def accumulator_dtype(self) -> np.dtype:
        """The dtype band sums are accumulated in; integer sums can never overflow."""
        if self.dtype == "uint16":
            return np.dtype(np.int32 if self.lx * self.levels < 2**31 else np.int64)
        if self.dtype == "uint32":
            return np.dtype(np.int64)
        return np.dtype(self.dtype)

    def to_grid(self, a: float, b: float) -> tuple[int, int]:
        """The integer range ``[ka, kb]`` of a refresh range ``[a, b]`` on a quantised grid.

        ``ka = ceil(a * levels)``, ``kb = floor(b * levels)`` (the grid points inside the
        range); a range holding no grid point (``a == b`` off the grid) gives the grid point
        nearest to its middle.
        """
        m = self.levels
        ka, kb = math.ceil(a * m), math.floor(b * m)
        if ka > kb:
            ka = kb = round(0.5 * (a + b) * m)
        return ka, kb

    @property
    def n_elements(self) -> int:
        return self.lx * self.ly

    def state_bytes(self, n: int = 1) -> int:
        """Bytes that ``n`` lattices of this config hold while they are stepped
        (``core.batch.BatchState``: fields, int8 back-pointers, bands, accumulators), plus
        the transient float64 arrays of drawing one initial field."""
        el = self.n_elements
        item = np.dtype(self.dtype).itemsize
        acc = 2 * (max(1, el // 4) if self.lattice == "hierarchical" else self.ly)
        per = el * (item + 1) + 2 * 8 * self.lx + acc * self.accumulator_dtype().itemsize
        return n * per + el * (16 + item)

    def check_memory(self, n: int = 1, extra: int = 0, what: str = "") -> None:
        """A ValueError naming ``lx`` and ``ly`` when ``n`` lattices (and ``extra`` bytes)
        would not fit the available memory; ``what`` names the ``n`` (e.g. ``"8 envs of "``)."""
        check_memory(
            self.state_bytes(n) + extra,
            f"{what}a {self.ly} x {self.lx} lattice (lx={self.lx}, ly={self.ly}, "
            f"dtype={self.dtype})",
            "reduce lx or ly" + (" or the count" if n > 1 else ""),
        )

    def replace(self, **changes: Any) -> ModelConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["refresh"] = list(self.refresh)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """The config of ``to_dict`` (e.g. read back from JSON), validated again."""
        check_keys(d, {f.name for f in dataclasses.fields(cls)}, "ModelConfig", "field")
        d = dict(d)
        if isinstance(d.get("refresh"), list):  # JSON has no tuples
            d["refresh"] = tuple(d["refresh"])
        return cls(**d)
