"""The Hamming distance ``d`` between consecutive bands: its mean against ``t / L`` (Fig. 6),
its distribution ``P(d)`` in windows of time (Fig. 12) and the scaling of ``P(d, t)``
(Fig. 13). Fig. 6 uses the runs of Fig. 4 (``fig_density.runs_sizes``).

In ``P(d, t) ~ L_x L_y / (t d^3)`` the time ``t`` counts steps (the factor ``L_y`` is exactly
the conversion from the ``t / L`` of Fig. 6); the caption's times (64 at 1e4, 128 at 1e3, 256
at 500) are read in units of ``L``, and also as steps for comparison."""

from __future__ import annotations

import math

import numpy as np

from core.config import ModelConfig
from core.ensemble import EnsemblePlan, EnsembleResult
from core.plotting import pyplot

from .drawing import finish_loglog, palette, save_png
from .estimators import interp_loglog, loglog_slope, rounded, window_mean_d
from .runs import Context, make_plan


def _hist_plan(ctx: Context, name: str, L: int, steps: int, samples: int, windows, per_decade):
    """An ``L x L`` site sample with the histogram of ``d`` over the windows ``windows``."""
    return make_plan(
        ctx,
        name,
        ModelConfig(lattice="site", lx=L, ly=L),
        steps,
        samples,
        ("avrho", "hamming", "hamming_hist"),
        per_decade=per_decade,
        hamming_windows=windows,
    )


def runs_disthist(ctx: Context) -> list[EnsemblePlan]:
    """One size, ``P(d)`` in log-spaced windows of time (Fig. 12)."""
    q = ctx.p["disthist"]
    L, win, s = q["L"], tuple(int(w) for w in q["windows"]), q["samples"]
    steps = win[-1] - 1
    return [_hist_plan(ctx, f"disthist_L{L}_t{steps}_s{s}", L, steps, s, win, 10)]


def pdt_window(t: int) -> tuple[int, int]:
    """The window of steps standing for "time t" in P(d, t): ``[t / sqrt 2, t * sqrt 2)``."""
    return max(1, int(round(t / math.sqrt(2)))), int(round(t * math.sqrt(2)))


def _pdt_plan(ctx: Context, L: int, t: int, s: int, tag: str) -> EnsemblePlan:
    lo, hi = pdt_window(t)
    return _hist_plan(ctx, f"pdt{tag}_L{L}_t{t}_s{s}", L, hi - 1, s, (lo, hi), 5)


def runs_pdt(ctx: Context) -> list[EnsemblePlan]:
    """Two readings of the caption's times: literal steps, and in units of L (t = tau L)."""
    q = ctx.p["pdt"]
    literal = [_pdt_plan(ctx, L, int(t), s, "") for L, t, s in q["cases"]]
    units_L = [_pdt_plan(ctx, L, int(round(tau * L)), s, "tauL") for L, tau, s in q["cases_tau"]]
    return literal + units_L


def draw_hamming(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    res = sorted(res, key=lambda r: r.config.ly)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    sq = [0.1, 0.3, 1, 10, 100, 1000, 10000]
    vals, ratio, slopes = {}, {}, {}
    xs = []
    for r, col in zip(res, palette(len(res)), strict=True):
        L = r.config.ly
        c, d = window_mean_d(r)
        x = c / L
        ok = d > 0
        ax.plot(x[ok], d[ok], "o-", ms=3, lw=1, color=col, label=f"L = {L}")
        xs.append(x[ok])
        v = interp_loglog(x, d, sq)
        vals[L] = rounded(v)
        ratio[L] = rounded(v / (1.0 / (np.asarray(sq) + 1.0)))
        slopes[L] = rounded(loglog_slope(x, d, 10, 1e4)[0])
    xx = np.logspace(math.log10(min(a.min() for a in xs)), math.log10(max(a.max() for a in xs)))
    ax.plot(xx, 1.0 / (xx + 1.0), "k--", lw=1.2, label=r"$1/(t/L + 1)$")
    m = {
        "L": list(vals),
        "t_over_L": sq,
        "mean_d_over_Lx": vals,
        "ratio_to_1_over_t_plus_1": ratio,
        "slope_t_over_L_10_to_1e4": slopes,
    }
    title = "Fig. 6: mean Hamming distance (mean over every step of a window)"
    finish_loglog(ax, "t / L", r"mean Hamming distance $\bar d / L_x$", title, fontsize=8)
    return [save_png(fig, ctx, "fig6_hamming")], m


def draw_disthist(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    r = res[0]
    L = r.config.lx
    edges = np.asarray(r.meta["hamming_windows"])
    P = r.hamming_distribution()
    nw = P.shape[0]
    cols = 2
    rows = int(math.ceil(nw / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(8, 1.9 * rows + 0.6), sharex=True, squeeze=False)
    d = np.arange(L + 1)
    rows_m = []
    for k in range(nw):
        ax = axes.flat[k]
        ok = P[k] > 0
        ax.plot(d[ok], P[k][ok], "k.-", ms=3, lw=0.8)
        mean = float((P[k] * d).sum())
        ax.axvline(mean, color="k", ls="--", lw=1)
        ax.set_yscale("log")
        ax.text(
            0.5,
            0.85,
            f"{edges[k]} <= t < {edges[k + 1]}",
            transform=ax.transAxes,
            fontsize=8,
            ha="center",
        )
        ax.grid(True, alpha=0.25)
        rows_m.append(
            {
                "window": [int(edges[k]), int(edges[k + 1])],
                "mean_d_over_Lx": rounded(mean / L),
                "argmax_d_over_Lx": rounded(float(np.argmax(P[k])) / L),
                "P0": rounded(float(P[k][0])),
            }
        )
    for ax in axes[-1]:
        ax.set_xlabel("d")
    for ax in axes[:, 0]:
        ax.set_ylabel("P(d)")
    for ax in axes.flat[nw:]:
        ax.axis("off")
    fig.suptitle(
        f"Fig. 12: Hamming distance distribution, {L} x {L}, {r.samples} samples", fontsize=10
    )
    p = save_png(fig, ctx, "fig12_disthist")
    return [p], {"L": L, "windows": rows_m}


def pdt_amplitude(P: np.ndarray, L: int) -> float:
    """``A`` of ``P(d) = A d^-3`` fitted with the slope fixed at -3 on ``2 <= d <= L/4`` (the
    geometric mean of ``P(d) d^3``); NaN without such a ``d`` with ``P(d) > 0``."""
    d = np.arange(P.size, dtype=float)
    fit = (d >= 2) & (d <= L / 4) & (P > 0)
    if not fit.any():
        return float("nan")
    return float(np.exp(np.mean(np.log(P[fit]) + 3 * np.log(d[fit]))))


def _half_system_enhancement(P: np.ndarray, L: int) -> float:
    """``P(d)`` summed over ``0.4 L <= d <= 0.6 L`` over the same sum of ``A d^-3``
    (``pdt_amplitude``): 1 means no enhancement."""
    d = np.arange(P.size, dtype=float)
    band = (d >= 0.4 * L) & (d <= 0.6 * L)
    return float(P[band].sum() / (pdt_amplitude(P, L) * (d[band] ** -3.0).sum()))


def _pdt_panel(ax, res, taus, title):
    cases = {}
    cols = palette(len(res))
    allx = []
    for r, tau, col in zip(res, taus, cols, strict=True):
        L = r.config.lx
        lo, hi = (int(v) for v in r.meta["hamming_windows"])
        t = int(round(math.sqrt(lo * hi)))
        P = r.hamming_distribution()[0]
        d = np.arange(P.size)
        scaled = P * t / (r.config.lx * r.config.ly)
        ok = (d > 0) & (P > 0)
        lab = f"L = {L}, t = {t}" + (f" = {tau:g} L" if tau else "")
        ax.plot(d[ok], scaled[ok], "o", ms=3, color=col, label=lab)
        allx.append(d[ok])
        slope, se = loglog_slope(d, P, 2, L / 4)
        cases[f"L{L}_t{t}"] = {
            "t_over_L": rounded(t / L),
            "slope_d_2_to_L/4": rounded(slope),
            "slope_se": rounded(se),
            "P0": rounded(float(P[0])),
            "mean_d_over_Lx": rounded(float((P * d).sum()) / L),
            "events_d_ge_1": int(r.raw("hamming_hist")[:, 0, 1:].sum()),
            "half_system_enhancement_over_d^-3": rounded(_half_system_enhancement(P, L)),
            "scaled_P_at_d2": rounded(float(scaled[2])) if scaled.size > 2 else None,
            # P(d, t) = A d^-3: with t in steps the formula says A t / (L_x L_y) = const
            "A_of_d^-3": rounded(pdt_amplitude(P, L)),
            "A_t_over_LxLy": rounded(pdt_amplitude(P, L) * t / (r.config.lx * r.config.ly)),
        }
    x = np.array([1.0, max(a.max() for a in allx)])
    ref = [v["scaled_P_at_d2"] for v in cases.values() if v["scaled_P_at_d2"]]
    if ref:
        ax.plot(x, float(np.median(ref)) * 8 * x**-3.0, "k--", lw=1.2, label="slope -3")
    finish_loglog(ax, "d", r"$P(d, t)\, t / (L_x L_y)$", title, fontsize=7)
    return cases


def draw_pdt(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    q = ctx.p["pdt"]
    n = len(q["cases"])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.4, 4.2))
    tau = [c[1] for c in q["cases_tau"]]
    title = "Fig. 13: P(d, t) t / (L_x L_y), t in steps; the caption's times in units of L"
    c_tau = _pdt_panel(a1, res[n:], tau, title)
    c_lit = _pdt_panel(a2, res[:n], [None] * n, "the same, the caption's times read as steps")
    p = save_png(fig, ctx, "fig13_pdt")
    return [p], {"window": "[t/sqrt2, t*sqrt2)", "t_in_units_of_L": c_tau, "t_in_steps": c_lit}
