"""Site vs tilted vs hierarchical lattices (Sec. III): the quantities of Figs. 4-6 side by
side."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.ensemble import EnsemblePlan, EnsembleResult
from core.plotting import pyplot

from .drawing import loglog_axes, save_png
from .estimators import (
    band_density_windows,
    interp_loglog,
    log_binned,
    loglog_slope,
    raw_curve,
    rounded,
    rounded_at,
    window_mean_d,
)
from .runs import Context, square_plan


def _sizes_params(ctx: Context, L: int) -> tuple[float, int]:
    """``(tmax_L, samples)`` of size ``L`` in the preset's sizes (the largest's if absent)."""
    q = ctx.p["sizes"]
    if L in q["L"]:
        k = list(q["L"]).index(L)
        return q["tmax_L"][k], q["samples"][k]
    return q["tmax_L"][-1], q["samples"][-1]


def runs_lattices(ctx: Context) -> list[EnsemblePlan]:
    """Site, tilted and hierarchical (``L = 2**n``) lattices of each size, as in Fig. 4."""
    out = []
    for L in ctx.p["lattices"]["L"]:
        tm, s = _sizes_params(ctx, L)
        out += [square_plan(ctx, lat, L, tm, s) for lat in ("site", "tilted", "hierarchical")]
    return out


def draw_lattices(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    colors = {"site": "tab:blue", "tilted": "tab:red", "hierarchical": "tab:green"}
    Ls = sorted({r.config.ly for r in res})
    styles = ["^:", "v--", "o-"][-len(Ls) :] if len(Ls) <= 3 else ["-"] * len(Ls)
    sq = [0.1, 1, 10, 100, 1000]
    m: dict[str, Any] = {"t_over_L": sq}
    for r in res:
        lat, L = r.config.lattice, r.config.ly
        st = styles[Ls.index(L)]
        lab = f"{lat} L = {L}" + (f" (n = {r.config.generation})" if lat == "hierarchical" else "")
        x, y, _ = log_binned(r, 1.0 - r.raw("avrho"), 5, L)
        axes[0].plot(x, y, st, ms=3, lw=1, color=colors[lat], label=lab)
        x, y = raw_curve(r, 1.0 - r.raw("avrho"), L)
        x2, y2, _ = band_density_windows(r, 5, L)
        ok = y2 > 0
        axes[1].plot(x2[ok], y2[ok], st, ms=3, lw=1, color=colors[lat], label=lab)
        c, d = window_mean_d(r)
        okd = d > 0
        axes[2].plot(c[okd] / L, d[okd], st, ms=3, lw=1, color=colors[lat], label=lab)
        m[f"{lat}_L{L}"] = {
            "band_density_t0": rounded(float(r.mean("band_density")[0])),
            "one_minus_avrho": rounded_at(x, y, sq),
            "half_minus_rhoSB": rounded_at(x2, y2, sq),
            "mean_d_over_Lx": rounded(interp_loglog(c / L, d, sq)),
            "d_slope_t_over_L_10_to_end": rounded(loglog_slope(c / L, d, 10, 1e9)[0]),
            "samples": r.samples,
        }
    xx = np.logspace(-2, 4)
    axes[2].plot(xx, 1 / (xx + 1), "k--", lw=1, label="1/(t/L+1)")
    for a, yl in zip(
        axes, [r"$1 - \langle\rho\rangle$", r"$0.5 - \rho_{SB}$", r"$\bar d / L_x$"], strict=True
    ):
        loglog_axes(a, "t / L", yl)
        a.legend(fontsize=6)
    axes[0].set_title("site vs tilted vs hierarchical (L = 2**n)", fontsize=9)
    p = save_png(fig, ctx, "lattices")
    Lm = Ls[-1]
    for lat in ("tilted", "hierarchical"):
        a, b = m.get(f"{lat}_L{Lm}"), m.get(f"site_L{Lm}")
        if a and b:
            m[f"ratio_{lat}_over_site_L{Lm}_one_minus_avrho"] = [
                rounded(u / v) if u and v else None
                for u, v in zip(a["one_minus_avrho"], b["one_minus_avrho"], strict=True)
            ]
    return [p], m
