"""The density figures: maps of the field (Fig. 3), the densification ``1 - <rho>``
(Fig. 4), the density of the shear band (Fig. 5) and other initial densities (Fig. 15)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from core.batch import sample_seeds
from core.config import ModelConfig
from core.ensemble import EnsemblePlan, EnsembleResult
from core.model import ShearModel
from core.plotting import density_map, pyplot

from .drawing import errorbars, finish_loglog, palette, save_png
from .estimators import (
    band_density_windows,
    decade_value,
    increasing,
    interp_loglog,
    local_slope,
    log_binned,
    loglog_slope,
    raw_curve,
    rounded,
    rounded_at,
    spread,
    window_mean_d,
)
from .runs import SQUARE_OBSERVABLES, Context, make_plan, square_plan, time_grid


def runs_sizes(ctx: Context) -> list[EnsemblePlan]:
    """Square site lattices of the sizes of Figs. 4-6 (also Fig. 6's runs)."""
    q = ctx.p["sizes"]
    return [
        square_plan(ctx, "site", L, tm, s)
        for L, tm, s in zip(q["L"], q["tmax_L"], q["samples"], strict=True)
    ]


def runs_maps(ctx: Context) -> list[EnsemblePlan]:
    """One sample with its density field at ``t = mult * L``."""
    q = ctx.p["maps"]
    L = q["L"]
    snaps = tuple(int(m * L) for m in q["mult"])
    return [
        make_plan(
            ctx,
            f"maps_L{L}_t{snaps[-1]}",
            ModelConfig(lattice="site", lx=L, ly=L),
            snaps[-1],
            1,
            ("avrho", "band_density", "snapshots"),
            tuple(sorted({0, *snaps})),
            snapshot_times=snaps,
        )
    ]


def runs_high(ctx: Context) -> list[EnsemblePlan]:
    """Initial densities uniform in ``[rho_init, 1]``."""
    q = ctx.p["high"]
    L = q["L"]
    steps = int(round(q["tmax_L"] * L))
    return [
        make_plan(
            ctx,
            f"high_L{L}_rho{rho:g}_t{steps}_s{q['samples']}",
            ModelConfig(lattice="site", lx=L, ly=L, rho_init=rho),
            steps,
            q["samples"],
            SQUARE_OBSERVABLES,
            per_decade=20,
            hamming_windows=time_grid(steps + 1, 5)[1:],
        )
        for rho in q["rho"]
    ]


def draw_maps(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    r = res[0]
    L = r.config.ly
    snaps, bands = r.raw("snapshots")[0], r.raw("snapshot_bands")[0]
    times = [int(t) for t in r.meta["snapshot_times"]]
    init = ShearModel(r.config, seed=sample_seeds(r.seed, r.samples)[0]).rho.copy()
    n = len(times)
    cols = 2 if n == 4 else n
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.5 * rows + 0.8), squeeze=False)
    im = None
    m: dict[str, Any] = {"L": L, "t": times, "t_over_L": [t / L for t in times]}
    mean_rho, untouched, islands, max_block = [], [], [], []
    b = max(4, L // 16)
    young = float(snaps[0].mean())  # the map's mean density at the first (earliest) time
    for k, t in enumerate(times):
        ax = axes.flat[k]
        im = density_map(
            ax,
            snaps[k],
            bands[k],
            periodic=r.config.boundary == "periodic",
            title=f"{'abcdefgh'[k]}) t = {t} = {t / L:g} L",
        )
        ax.set_xlabel("")
        ax.set_ylabel("")
        mean_rho.append(float(snaps[k].mean()))
        # never refreshed: the initial value is still there (a redraw equal to it has
        # probability zero)
        untouched.append(float(np.mean(snaps[k] == init)))
        blocks = snaps[k][: L // b * b, : L // b * b].reshape(L // b, b, L // b, b).mean((1, 3))
        islands.append(float(np.mean(blocks <= young)))
        fresh = (snaps[k] == init)[: L // b * b, : L // b * b]
        max_block.append(float(fresh.reshape(L // b, b, L // b, b).mean((1, 3)).max()))
    for ax in axes.flat[n:]:
        ax.axis("off")
    fig.colorbar(im, ax=axes.ravel().tolist(), orientation="horizontal", fraction=0.04, pad=0.06)
    fig.suptitle(f"Fig. 3: density maps, site lattice {L} x {L} (black: the current band)")
    p = save_png(fig, ctx, "fig3_maps", tight=False)
    m["mean_density"] = rounded(mean_rho)
    m["untouched_fraction"] = rounded(untouched)
    m[f"max_untouched_fraction_of_a_{b}x{b}_block"] = rounded(max_block)
    m[f"island_fraction_{b}x{b}_blocks_no_denser_than_the_first_map"] = rounded(islands)
    return [p], m


def draw_avrho(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    res = sorted(res, key=lambda r: r.config.ly)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    m: dict[str, Any] = {"L": [r.config.ly for r in res]}
    sq = [0.1, 1, 10, 100, 1000, 10000]
    vals, slopes = {}, {}
    for r, col in zip(res, palette(len(res)), strict=True):
        L = r.config.ly
        x, y, e = log_binned(r, 1.0 - r.raw("avrho"), 5, L)
        ax.plot(x, y, "o-", ms=3, lw=1, color=col, label=f"L = {L} ({r.samples})")
        xr, yr = raw_curve(r, 1.0 - r.raw("avrho"), L)
        vals[L] = rounded_at(xr, yr, sq)
        slopes[L] = [rounded(local_slope(xr, yr, s)) for s in (10, 100, 1000)]
    finish_loglog(
        ax,
        "t / L",
        r"$1 - \langle\rho\rangle$",
        "Fig. 4: densification",
        10,
        fontsize=8,
        title="size (samples)",
        title_fontsize=8,
    )
    p = save_png(fig, ctx, "fig4_avrho")
    m["t_over_L"] = sq
    m["one_minus_avrho"] = vals
    m["spread_over_L"] = {
        str(s): rounded(spread([vals[L][k] for L in vals])) for k, s in enumerate(sq)
    }
    m["local_slope_at_t_over_L_10_100_1000"] = slopes
    m["larger_L_slower_at_t_over_L_100"] = increasing([vals[L][3] for L in vals])
    m["larger_L_slower_at_t_over_L_1000"] = increasing([vals[L][4] for L in vals])
    return [p], m


def draw_rhosb(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    res = sorted(res, key=lambda r: r.config.ly)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    sq = [0.1, 1, 10, 100, 1000, 10000]
    vals, e0, slopes = {}, {}, {}
    for r, col in zip(res, palette(len(res)), strict=True):
        L = r.config.ly
        x, y, e = band_density_windows(r, 5, L)
        ok = y > 0
        errorbars(ax, x[ok], y[ok], np.minimum(e[ok], 0.9 * y[ok]), col, f"L = {L}")
        vals[L] = [rounded(decade_value(x, y, q)) for q in sq]
        e0[L] = rounded(float(r.mean("band_density")[0]))
        slopes[L] = rounded(loglog_slope(x, y, 10, 1e4)[0])
    finish_loglog(
        ax,
        "t / L",
        r"$0.5 - \rho_{SB}$",
        "Fig. 5: density of the shear band (mean over every step of a window)",
        fontsize=8,
    )
    p = save_png(fig, ctx, "fig5_rhosb")
    m = {
        "L": list(vals),
        "band_density_t0": e0,
        "t_over_L": sq,
        "half_minus_rhoSB": vals,
        "spread_over_L": {
            str(s): rounded(spread([vals[L][k] for L in vals])) for k, s in enumerate(sq)
        },
        "slope_t_over_L_10_to_1e4": slopes,
    }
    return [p], m


def draw_high(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    res = sorted(res, key=lambda r: r.config.rho_init)
    L = res[0].config.ly
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    cols = palette(len(res))
    sq = [1, 10, 100, 1000, 10_000]
    vals, dham = {}, {}
    for r, col in zip(res, cols, strict=True):
        x, y, _ = log_binned(r, 1.0 - r.raw("avrho"), 5, L)
        ax.plot(x, y, "-", lw=1.2, color=col, label=rf"$\rho_{{init}}$ = {r.config.rho_init:g}")
        vals[r.config.rho_init] = interp_loglog(*raw_curve(r, 1.0 - r.raw("avrho"), L), sq)
        c, d = window_mean_d(r)
        dham[f"{r.config.rho_init:g}"] = rounded(interp_loglog(c / L, d, [1, 10, 100]))
    title = f"Fig. 15: initial densities U[rho_init, 1], L = {L}"
    finish_loglog(ax, "t / L", r"$1 - \langle\rho\rangle$", title, 10, fontsize=7, ncol=2)
    p = save_png(fig, ctx, "fig15_high")
    low = [v for rho, v in vals.items() if rho < 0.5]
    lowmean = np.exp(np.mean(np.log(low), axis=0)) if low else np.full(len(sq), np.nan)
    m = {
        "L": L,
        "t_over_L": sq,
        "one_minus_avrho": {f"{k:g}": rounded(v) for k, v in vals.items()},
        "spread_rho_init_below_0.5": [rounded(spread([v[k] for v in low])) for k in range(len(sq))],
        "ratio_to_mean_of_rho_init_below_0.5": {
            f"{k:g}": rounded(v / lowmean) for k, v in vals.items() if k >= 0.5
        },
        "mean_d_over_Lx_at_t_over_L_1_10_100": dham,
    }
    return [p], m
