"""The model's one configuration object, validated at construction."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

LATTICES = ("site", "tilted", "hierarchical")
BOUNDARIES = ("periodic", "open")
DTYPES = ("float64", "float32", "uint16", "uint32")
SEARCHES = ("exact", "window")


def check_refresh(refresh: Any, name: str = "refresh") -> tuple[float, float]:
    """Validate a refresh range ``(a, b)`` with ``0 <= a <= b <= 1``; return it as floats."""
    try:
        a, b = (float(v) for v in refresh)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a pair (a, b) of numbers with 0 <= a <= b <= 1, got {refresh!r}"
        ) from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{name} must be finite numbers with 0 <= a <= b <= 1, got ({a}, {b})")
    if not (0.0 <= a <= 1.0 and 0.0 <= b <= 1.0):
        raise ValueError(f"{name} must lie inside [0, 1] (0 <= a <= b <= 1), got ({a}, {b})")
    if a > b:
        raise ValueError(f"{name} must have a <= b (0 <= a <= b <= 1), got ({a}, {b})")
    return a, b


def check_choice(value: Any, name: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


def check_size(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
        raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
    if int(value) < 1:
        raise ValueError(f"{name} must be >= 1, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class ModelConfig:
    """Parameters of the extremal-path model (see ``shared/MODEL.md``).

    Attributes:
        lattice: ``"site"`` (square lattice, densities on sites, 3-neighbour stencil),
            ``"tilted"`` (45-degree lattice, densities on bonds, 2-neighbour stencil) or
            ``"hierarchical"`` (the diamond hierarchical lattice of ``generation`` n).
        lx: columns, the length along the shear band (a band has ``lx`` elements).
        ly: rows, the width across the band.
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
        window: half-width of the ``"window"`` tube, in rows.
        exact_every: period of the exact search in ``"window"`` mode, in steps.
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
        set_(self, "exact_every", check_size(self.exact_every, "exact_every"))
        set_(self, "lx", check_size(self.lx, "lx"))
        set_(self, "ly", check_size(self.ly, "ly"))
        if self.lattice == "hierarchical":
            g = self.generation
            if isinstance(g, bool) or not isinstance(g, int) or not 0 <= g <= 12:
                raise ValueError(
                    f"generation must be a whole number in [0, 12] for the hierarchical "
                    f"lattice (4**generation bonds), got {g!r}"
                )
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
        if self.lattice == "tilted" and self.boundary == "periodic" and self.ly % 2:
            raise ValueError(
                f"ly must be even for a periodic tilted lattice (the bond parity must match "
                f"across the wrap), got ly={self.ly}; use an even ly or boundary='open'"
            )
        try:
            rho_init = float(self.rho_init)
        except (TypeError, ValueError):
            raise ValueError(
                f"rho_init must be a number in [0, 1], got {self.rho_init!r}"
            ) from None
        if not (0.0 <= rho_init <= 1.0):  # also rejects NaN
            raise ValueError(f"rho_init must be a number in [0, 1], got {self.rho_init!r}")
        set_(self, "rho_init", rho_init)
        set_(self, "refresh", check_refresh(self.refresh))

    @property
    def shape(self) -> tuple[int, int]:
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

    def replace(self, **changes: Any) -> ModelConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["refresh"] = list(self.refresh)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields
        if unknown:
            raise ValueError(
                f"unknown ModelConfig field(s) {sorted(unknown)}; allowed: {sorted(fields)}"
            )
        d = dict(d)
        if "refresh" in d:
            d["refresh"] = tuple(d["refresh"])
        return cls(**d)
