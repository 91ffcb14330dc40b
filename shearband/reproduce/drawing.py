"""What every figure shares: a colour ramp, log-log axes and where its PNG goes. Figures are
drawn with ``core.plotting.pyplot()`` (matplotlib without a display)."""

from __future__ import annotations

from pathlib import Path

from core.plotting import pyplot

from .runs import Context


def palette(n: int) -> list:
    """``n`` colours along viridis (dark to light-green, never the pale yellow end)."""
    cmap = pyplot().get_cmap("viridis")
    return [cmap(0.85 * k / max(n - 1, 1)) for k in range(n)]


def loglog_axes(ax, xlabel: str, ylabel: str) -> None:
    """Log scales on both axes, their labels and a light grid."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.25)


def finish_loglog(ax, xlabel: str, ylabel: str, title: str, title_size: int = 9, /, **legend):
    """``loglog_axes``, a legend (``legend``: its keywords, ``title`` included) and a title of
    ``title_size``."""
    loglog_axes(ax, xlabel, ylabel)
    ax.legend(**legend)
    ax.set_title(title, fontsize=title_size)


def errorbars(ax, x, y, err, color, label: str) -> None:
    """Points joined by a line, with error bars (the style of every such curve)."""
    ax.errorbar(x, y, yerr=err, fmt="o-", ms=3, lw=1, capsize=1.5, color=color, label=label)


def save_png(fig, ctx: Context, name: str, tight: bool = True) -> Path:
    """Write ``fig`` to ``OUT/repro_<name>.png`` (after ``tight_layout`` unless ``tight`` is
    False) and close it."""
    if tight:
        fig.tight_layout()
    path = ctx.out / f"repro_{name}.png"
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path
