"""The lattice stencils: which rows of column ``x - 1`` lead to the site ``(x, y)``.

This is the one table of the model's geometry (``docs/model.md``). The numba kernels read it
as global arrays (frozen into the compiled code as constants); the look-ahead of
``shear_env._lookahead`` and the torch features of ``agents.features`` are generated from it;
``tests/test_stencil.py`` probes every implementation of the band search (including the
hand-specialised interior loops of ``core.kernels.dp_band``) against it.

A band holds one site per column. The predecessors of site ``(x, y)`` are the sites
``(x - 1, y + d)`` for the offsets ``d`` of ``PRED_OFFSETS[stencil, (x + y) & 1]``:

- ``SITE``: ``d`` in ``{-1, 0, 1}`` for either parity;
- ``TILTED``: ``d`` in ``{-1, 0}`` when ``x + y`` is even, ``{0, 1}`` when it is odd (each site
  has two bonds to the previous column, alternating with the parity of ``x + y``).

Rows outside ``[0, Ly)`` wrap (``mod Ly``) on a periodic lattice and do not exist on an open
one; the offset ``0`` is in every set, so every site has at least one predecessor. The
hierarchical lattice (``HIERARCHICAL``) has no stencil: its bands are chosen by the series and
parallel rule of ``core.kernels.dp_hier``.
"""

from __future__ import annotations

import numpy as np

#: The lattice kinds as the kernels number them (``params[P_STENCIL]``).
SITE = 0
TILTED = 1
HIERARCHICAL = 2

#: ``ModelConfig.lattice`` -> kernel number.
STENCIL_OF = {"site": SITE, "tilted": TILTED, "hierarchical": HIERARCHICAL}

#: The most predecessors a site has (the width of ``PRED_OFFSETS``).
MAX_PRED = 3

#: ``PRED_OFFSETS[stencil, parity, k]``, ``stencil`` in ``(SITE, TILTED)``, ``parity = (x + y)
#: & 1``: the offsets ``d`` (increasing) of the predecessors ``(x - 1, y + d)`` of ``(x, y)``;
#: a set with fewer than ``MAX_PRED`` offsets repeats its last one (a repeat does not change a
#: minimum). The distinct ones are the first ``PRED_COUNT[stencil, parity]``.
PRED_OFFSETS = np.array(
    [
        [[-1, 0, 1], [-1, 0, 1]],  # SITE
        [[-1, 0, 0], [0, 1, 1]],  # TILTED: (x + y) even from {y - 1, y}, odd from {y, y + 1}
    ],
    np.int64,
)
PRED_OFFSETS.flags.writeable = False

#: ``PRED_COUNT[stencil, parity]``: how many offsets of ``PRED_OFFSETS[stencil, parity]`` are
#: distinct.
PRED_COUNT = np.array([[3, 3], [2, 2]], np.int64)
PRED_COUNT.flags.writeable = False

#: ``IS_PRED[stencil, parity, d + 1]``: whether ``(x - 1, y + d)`` is a predecessor of ``(x,
#: y)``, ``d`` in ``{-1, 0, 1}`` (the same table as a mask).
IS_PRED = np.zeros((2, 2, MAX_PRED), np.bool_)
for _s in range(2):
    for _p in range(2):
        IS_PRED[_s, _p, PRED_OFFSETS[_s, _p] + 1] = True
IS_PRED.flags.writeable = False
del _s, _p


def predecessor_offsets(lattice: str, parity: int) -> tuple[int, ...]:
    """The distinct offsets ``d`` of the predecessors ``(x - 1, y + d)`` of a site with ``(x +
    y) & 1 == parity`` on ``lattice`` (``"site"`` or ``"tilted"``), increasing."""
    if lattice not in ("site", "tilted"):
        raise ValueError(f"lattice must be 'site' or 'tilted' (a stencil), got {lattice!r}")
    if parity not in (0, 1):
        raise ValueError(f"parity must be 0 or 1, got {parity!r}")
    s = STENCIL_OF[lattice]
    return tuple(int(d) for d in PRED_OFFSETS[s, parity, : PRED_COUNT[s, parity]])


def missing_offset(lattice: str, parity: int) -> int:
    """The one offset in ``{-1, 0, 1}`` that is not a predecessor's on ``lattice`` (``"tilted"``:
    a site has two predecessors) at ``parity``; a ValueError for a lattice with three."""
    missing = sorted({-1, 0, 1} - set(predecessor_offsets(lattice, parity)))
    if len(missing) != 1:
        raise ValueError(f"the {lattice} stencil lacks {len(missing)} offsets, not one")
    return missing[0]


def predecessors(x: int, y: int, ly: int, lattice: str, periodic: bool) -> list[int]:
    """The rows of column ``x - 1`` that lead to ``(x, y)`` on a lattice of ``ly`` rows,
    increasing (the reference the tests hold every implementation to)."""
    out = set()
    for d in predecessor_offsets(lattice, (x + y) & 1):
        r = y + d
        if 0 <= r < ly:
            out.add(r)
        elif periodic:
            out.add(r % ly)
    return sorted(out)
