"""Samples of other shapes: long ones (``L_x > L_y``, Fig. 9) and wide ones (``L_y`` up to
``32 L_x``, Fig. 10), ``1 - <rho>`` against ``t / L_y``. The localisation analysis of the wide
samples (Fig. 11) is in ``fig_localisation``."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.ensemble import EnsemblePlan, EnsembleResult
from core.plotting import pyplot

from .drawing import finish_loglog, palette, save_png
from .estimators import increasing, interp_loglog, log_binned, raw_curve, rounded, spread
from .runs import Context, rect_plan


def runs_long(ctx: Context) -> list[EnsemblePlan]:
    """Long samples: ``L_x = ratio * L_y`` for each ``L_y`` and ratio (Fig. 9)."""
    q = ctx.p["long"]
    return [
        rect_plan(ctx, "long", int(round(r * ly)), ly, q["tmax_Ly"], q["samples"])
        for ly in q["Ly"]
        for r in q["ratios"]
    ]


def runs_wide(ctx: Context) -> list[EnsemblePlan]:
    """Wide samples: one ``L_x``, ``L_y`` growing (Figs. 10-11)."""
    q = ctx.p["wide"]
    return [
        rect_plan(ctx, "wide", q["Lx"], ly, q["tmax_Ly"], s)
        for ly, s in zip(q["Ly"], q["samples"], strict=True)
    ]


def _by_t_over_ly(res, ax, styles=None, cols=None, label=None):
    """Plot ``1 - <rho>`` of each result against ``t / L_y``; the raw curves by ``(ly, lx)``."""
    out = {}
    for k, r in enumerate(res):
        ly = r.config.ly
        x, y, _ = log_binned(r, 1.0 - r.raw("avrho"), 5, ly)
        st = styles[k] if styles else "-"
        col = cols[k] if cols else None
        ax.plot(x, y, st, ms=3, lw=1, color=col, label=label(r) if label else r.config.lx)
        out[(ly, r.config.lx)] = raw_curve(r, 1.0 - r.raw("avrho"), ly)
    return out


def draw_long(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    q = ctx.p["long"]
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    lys = list(q["Ly"])
    base = {ly: c for ly, c in zip(lys, ["tab:blue", "tab:red", "tab:green"], strict=False)}
    marks = ["o-", "s--", "^:"]
    styles = [
        marks[list(q["ratios"]).index(r.config.lx / r.config.ly)]
        if r.config.lx / r.config.ly in q["ratios"]
        else "-"
        for r in res
    ]
    cols = [base[r.config.ly] for r in res]
    curves = _by_t_over_ly(
        res, ax, styles, cols, lambda r: f"Ly = {r.config.ly}, Lx = {r.config.lx}"
    )
    ylabel = r"$1 - \langle\rho\rangle$"
    finish_loglog(ax, r"$t / L_y$", ylabel, "Fig. 9: long samples", 10, fontsize=7, ncol=2)
    p = save_png(fig, ctx, "fig9_long")
    sq = [1, 10, 100, 1000, 10_000, 100_000]
    m: dict[str, Any] = {"t_over_Ly": sq}
    for ly in lys:
        vs = {lx: interp_loglog(*curves[(l, lx)], sq) for (l, lx) in curves if l == ly}
        m[f"Ly{ly}_one_minus_avrho"] = {str(lx): rounded(v) for lx, v in vs.items()}
        m[f"Ly{ly}_spread_over_Lx"] = [
            rounded(spread([v[k] for v in vs.values()])) for k in range(len(sq))
        ]
    if len(lys) >= 2:
        a = np.mean([interp_loglog(*curves[c], sq) for c in curves if c[0] == lys[0]], axis=0)
        b = np.mean([interp_loglog(*curves[c], sq) for c in curves if c[0] == lys[1]], axis=0)
        m[f"ratio_Ly{lys[1]}_over_Ly{lys[0]}"] = rounded(b / a)
    return [p], m


def draw_wide(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    res = sorted(res, key=lambda r: r.config.ly)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    curves = _by_t_over_ly(
        res, ax, ["o-"] * len(res), palette(len(res)), lambda r: f"Ly = {r.config.ly}"
    )
    finish_loglog(
        ax,
        r"$t / L_y$",
        r"$1 - \langle\rho\rangle$",
        "Fig. 10: wide samples",
        10,
        fontsize=8,
        title=f"Lx = {res[0].config.lx}",
        title_fontsize=8,
    )
    p = save_png(fig, ctx, "fig10_wide")
    sq = [1, 10, 100, 1000, 10_000, 100_000]
    vals = {str(ly): rounded(interp_loglog(*curves[(ly, lx)], sq)) for (ly, lx) in curves}
    m: dict[str, Any] = {
        "Lx": res[0].config.lx,
        "t_over_Ly": sq,
        "one_minus_avrho": vals,
        "spread_over_Ly_all": [
            rounded(spread([v[k] for v in vals.values() if v[k]])) for k in range(len(sq))
        ],
        "spread_over_Ly_ge_20": [
            rounded(spread([v[k] for ly, v in vals.items() if int(ly) >= 20 and v[k]]))
            for k in range(len(sq))
        ],
        "wider_is_slower_at_1000": increasing([v[3] for v in vals.values()]),
    }
    return [p], m
