"""Where the band has been: the activity ``n_a(y)`` of one column and the cumulative shear
``sigma_cum(y)`` at one age (Fig. 7), and the history of ``sigma_cum`` minus its mean
(Fig. 8). Both figures use the same runs."""

from __future__ import annotations

import math

import numpy as np

from core.config import ModelConfig
from core.ensemble import EnsemblePlan, EnsembleResult
from core.plotting import pyplot

from .drawing import palette, save_png
from .estimators import rounded
from .runs import Context, make_plan, time_grid


def runs_age(ctx: Context) -> list[EnsemblePlan]:
    """One size with the activity ``n_a(y)`` of column ``x0``, recorded over a long history."""
    q = ctx.p["age"]
    L, steps = q["L"], q["steps"]
    times = sorted(set(time_grid(steps, 20)) | {q["t_age"], L // 2, L, 4 * L})
    return [
        make_plan(
            ctx,
            f"age_L{L}_t{steps}_s{q['samples']}",
            ModelConfig(lattice="site", lx=L, ly=L),
            steps,
            q["samples"],
            ("avrho", "hamming", "activity"),
            tuple(times),
        )
    ]


def draw_age(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    r = res[0]
    q = ctx.p["age"]
    t_age, L = q["t_age"], r.config.ly
    k = int(np.searchsorted(r.times, t_age))
    act = r.raw("activity")[:, k].astype(float)  # samples x Ly
    sig = np.cumsum(act, axis=1)
    y = np.arange(L)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(5.2, 6.4), sharex=True)
    a1.step(y, act[0], where="mid", color="k", lw=1)
    a1.set_ylabel(r"$n_a(y)$")
    a1.set_title(f"Fig. 7a: activity on column x0 = {r.meta['x0']} up to t = {t_age}", fontsize=9)
    a2.plot(y, sig[0], "k-", lw=1.2, label=r"$\sigma_{cum}(y)$")
    a2.plot(y, t_age * (y + 1) / L, "k--", lw=1, label="homogeneous")
    a2.set_xlabel("y")
    a2.set_ylabel(r"$\sigma_{cum}(y) = \sum_{j \leq y} n_a(j)$")
    a2.legend(fontsize=8)
    a2.set_title(f"Fig. 7b: cumulative shear, {L} x {L} sample", fontsize=9)
    for a in (a1, a2):
        a.grid(True, alpha=0.25)
    p = save_png(fig, ctx, "fig7_age")
    dev = sig - t_age * (y + 1) / L
    m = {
        "L": L,
        "t": t_age,
        "sum_n_a_equals_t": bool(np.all(sig[:, -1] == t_age)),
        "max_n_a_over_mean": rounded(float(np.mean(act.max(axis=1) / (t_age / L)))),
        "fraction_rows_never_visited": rounded(float(np.mean(act == 0))),
        "max_abs_dev_over_t": rounded(float(np.mean(np.abs(dev).max(axis=1) / t_age))),
        "samples": r.samples,
    }
    return [p], m


def _cum_dev(r: EnsembleResult):
    act = r.raw("activity").astype(float)
    L = r.config.ly
    t = r.times.astype(float)
    y = np.arange(L)
    sig = np.cumsum(act, axis=2)
    return sig - t[None, :, None] * (y[None, None, :] + 1) / L


def draw_cumshear(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    r = res[0]
    L = r.config.ly
    t = r.times
    dev = _cum_dev(r)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.4))
    show = [tt for tt in (L // 2, 1000, 2000, 5000, 10_000, 20_000, 50_000, 100_000) if tt <= t[-1]]
    if len(show) < 3:
        show = [int(v) for v in np.unique(np.geomspace(max(1, L // 2), t[-1], 6).astype(int))]
    cols = palette(len(show))
    y = np.arange(L)
    for tt, col in zip(show, cols, strict=True):
        k = int(np.searchsorted(t, tt))
        a1.plot(y, dev[0, k], color=col, lw=1.1, label=f"t = {int(t[k])}")
    a1.axhline(0, color="k", lw=0.5)
    a1.set_xlabel("y")
    a1.set_ylabel(r"$\sigma_{cum}(y) - t\,(y+1)/L_y$")
    a1.legend(fontsize=7, ncol=2)
    a1.set_title(f"Fig. 8: cumulative shear minus its mean, one {L} x {L} sample", fontsize=9)
    a1.grid(True, alpha=0.25)
    ok = t >= max(1, L // 4)
    img = dev[0, ok] / t[ok, None]
    lim = float(np.nanmax(np.abs(img))) if img.size else 1.0
    mesh = a2.pcolormesh(y, t[ok], img, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="nearest")
    a2.set_yscale("log")
    a2.set_xlabel("y")
    a2.set_ylabel("t")
    a2.set_title(r"the same history as an image: $(\sigma_{cum} - $mean$) / t$", fontsize=9)
    fig.colorbar(mesh, ax=a2)
    p = save_png(fig, ctx, "fig8_cumshear")
    # homogeneity: max |dev| against the binomial scale sqrt(t)/2 of independent positions
    z = {}
    for tt in (L // 2, L, 1000, 10_000, 100_000):
        if tt <= t[-1]:
            k = int(np.searchsorted(t, tt))
            z[str(int(t[k]))] = rounded(
                float(np.mean(np.abs(dev[:, k]).max(axis=1) / (0.5 * math.sqrt(t[k]))))
            )
    # where the activity sits, decade by decade (sample 0): the row holding most passes
    act = r.raw("activity")[0].astype(float)
    where = []
    edges = [e for e in (L, 1000, 5000, 20_000, 50_000, 100_000) if e <= t[-1]]
    for lo, hi in zip(edges, edges[1:], strict=False):
        i, j = int(np.searchsorted(t, lo)), int(np.searchsorted(t, hi))
        n = act[j] - act[i]
        c = np.convolve(np.concatenate([n[-4:], n, n[:4]]), np.ones(9), "valid")
        where.append([int(t[i]), int(t[j]), int(np.argmax(c)), rounded(float(c.max() / n.sum()))])
    m = {
        "L": L,
        "max_abs_dev_over_half_sqrt_t": z,
        "dominant_rows_sample0_[t1,t2,row,share_of_9_rows]": where,
        "samples": r.samples,
    }
    return [p], m
