"""Drawing a density field and its band (matplotlib, imported lazily: ``shearband[plots]``).

Shared by the figures of ``shearband``, ``agents`` and the reference solvers; it lives in
``core`` so that a physicist's install (``shearband[plots]``: no Gymnasium, no torch) draws them.
"""

from __future__ import annotations

import numpy as np


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend, with a clear error when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ImportError(
            "plots need matplotlib: pip install 'shearband[plots]' (or use --no-plots)"
        ) from e
    return plt


def draw_band(ax, band: np.ndarray, ly: int, periodic: bool = True, **kw) -> None:
    """Draw a band ``ys[x]`` over an ``imshow`` of a ``(Ly, Lx)`` field, split at wrap-arounds."""
    x = np.arange(band.size)
    y = band.astype(float)
    if periodic and band.size > 1:
        jumps = np.nonzero(np.abs(np.diff(band)) > ly / 2)[0]
        x = np.insert(x.astype(float), jumps + 1, np.nan)
        y = np.insert(y, jumps + 1, np.nan)
    kw = {"color": "black", "lw": 1.2} | kw
    ax.plot(x, y, **kw)


def density_map(
    ax,
    field: np.ndarray,
    band: np.ndarray | None = None,
    *,
    periodic=True,
    vmin: float = 0.6,
    title: str | None = None,
):
    """The paper's Fig. 3 style: grey scale focused near 1, the current band in black."""
    im = ax.imshow(
        field,
        cmap="gray",
        vmin=vmin,
        vmax=1.0,
        origin="lower",
        interpolation="nearest",
        aspect="equal",
    )
    if band is not None:
        draw_band(ax, band, field.shape[0], periodic)
    ax.set_xlabel("x (along the band)")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title)
    return im
