"""The localisation length ``ell``: the paper's crude localisation model (``WideFit``) fitted
to the wide samples of Fig. 10 (Fig. 11, ``draw_widescale``) and to a range of ``L_x`` (the
``ell`` target, ``draw_ell``: the text of Sec. IV.D), with the direct measure, the width of
the active strip (``estimators.activity_width``). Everything about ``ell`` lives here."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from core.ensemble import EnsemblePlan, EnsembleResult
from shear_env.plotting import pyplot

from .drawing import finish_loglog, palette, save_png
from .estimators import activity_width, interp_loglog, loglog_slope, rounded
from .fig_aspect import runs_wide
from .runs import Context, rect_plan


class WideFit:
    """The paper's crude localisation model fitted to wide samples of one ``L_x``.

    After the homogeneous stage (up to ``t = theta L_y``, where every width follows the
    common early curve), the activity is confined to a strip ``L_x x ell`` whose density
    evolves like that of a sample of width ``ell``; the rest stays at ``rho_0``:

        1 - <rho>(t) = [(1 - rho_0)(L_y - ell) + ell f_ell(t - theta (L_y - ell))] / L_y

    with ``f_ell`` = ``1 - <rho>`` of the simulated ``L_x x ell`` sample (log-interpolated
    between the simulated widths) and ``1 - rho_0 = f_ell(theta ell)`` (continuity). Free:
    ``ell`` and ``theta`` (equivalently ``rho_0``), fitted by least squares on
    ``log(1 - <rho>)`` over ``t / L_y >= s_min`` for every simulated ``L_y > 1.25 ell``.
    """

    def __init__(self, results: list[EnsembleResult], s_min: float = 3.0) -> None:
        rs = sorted(results, key=lambda r: r.config.ly)
        self.lx = rs[0].config.lx
        self.lys = np.array([r.config.ly for r in rs], float)
        self.curves = [(r.times.astype(float), 1.0 - r.mean("avrho")) for r in rs]
        self.s_min = s_min

    def f(self, ell: float, t) -> np.ndarray:
        """``1 - <rho>`` of an ``L_x x ell`` sample at times ``t`` (log-interpolated in ell)."""
        t = np.atleast_1d(np.asarray(t, float))
        lys = self.lys
        if ell < lys[0] or ell > lys[-1]:
            return np.full(t.shape, np.nan)
        k = int(np.searchsorted(lys, ell))
        if lys[k] == ell:
            return interp_loglog(*self.curves[k], t)
        lo, hi = k - 1, k
        a, b = interp_loglog(*self.curves[lo], t), interp_loglog(*self.curves[hi], t)
        w = (math.log(ell) - math.log(lys[lo])) / (math.log(lys[hi]) - math.log(lys[lo]))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.exp((1 - w) * np.log(a) + w * np.log(b))

    def predict(self, ly: float, ell: float, theta: float, t) -> np.ndarray:
        t = np.asarray(t, float)
        c = float(self.f(ell, [theta * ell])[0])
        late = c * (1 - ell / ly) + ell / ly * self.f(ell, np.maximum(t - theta * (ly - ell), 1))
        early = self.f(ell, t * ell / ly)
        return np.where(t < theta * ly, early, late)

    def loss(self, ell: float, theta: float) -> tuple[float, int]:
        errs = []
        for ly, (t, g) in zip(self.lys, self.curves, strict=True):
            if ly < 1.25 * ell:
                continue
            m = (t >= self.s_min * ly) & (g > 0)
            p = self.predict(ly, ell, theta, t[m])
            ok = np.isfinite(p) & (p > 0)
            if ok.sum() < 5:
                continue
            errs.append(float(np.mean((np.log(p[ok]) - np.log(g[m][ok])) ** 2)))
        if len(errs) < 2:
            return float("inf"), len(errs)
        return float(np.mean(errs)), len(errs)

    def fit(self, n_ell: int = 33, n_theta: int = 48, tol: float = 1.5) -> dict[str, Any]:
        """Grid search over ``ell`` (log grid over the simulated widths) and ``theta``.

        The model is nested: a strip wider than the true ``ell`` localises into ``ell``
        itself, so every ``ell`` above the true one fits as well. The estimate is therefore
        the *smallest* ``ell`` whose rms error is within ``tol`` times the best one; when the
        error keeps falling up to the largest testable ``ell`` (``at_upper_edge``) the data
        show no finite localisation length in the simulated range and ``ell`` is a lower bound.
        """
        ells = np.exp(np.linspace(math.log(self.lys[0]), math.log(self.lys[-1]), n_ell))
        thetas = np.exp(np.linspace(math.log(0.3), math.log(3000.0), n_theta))
        rows = []  # (ell, rms, theta, widths fitted)
        for ell in ells:
            b = (float("inf"), float("nan"), 0)
            for th in thetas:
                v, n = self.loss(ell, th)
                if v < b[0]:
                    b = (v, th, n)
            if math.isfinite(b[0]):
                rows.append((float(ell), math.sqrt(b[0]), float(b[1]), b[2]))
        if not rows:
            nan = float("nan")
            return {
                "ell": nan,
                "theta": nan,
                "rho0": nan,
                "rms_log_error": nan,
                "ell_best": nan,
                "rms_best": nan,
                "curves_fitted": 0,
                "at_upper_edge": False,
                "ell_range": None,
                "profile": [],
            }
        k_best = int(np.argmin([r[1] for r in rows]))
        rms_best = rows[k_best][1]
        k = next(i for i, r in enumerate(rows) if r[1] <= tol * rms_best)
        ell, rms, th, n = rows[k]
        c = float(self.f(ell, [th * ell])[0])
        return {
            "ell": ell,
            "theta": th,
            "rho0": 1.0 - c,
            "rms_log_error": rms,
            "curves_fitted": n,
            "ell_best": rows[k_best][0],
            "rms_best": rms_best,
            "at_upper_edge": k_best == len(rows) - 1,
            "ell_range": [rows[0][0], rows[-1][0]],
            "profile": [(r[0], r[1]) for r in rows],
        }

    def rescaled(self, ly: float, ell: float, theta: float, t, g):
        """The density of the active strip, ``[L_y (1-<rho>) - (1-rho_0)(L_y-ell)] / ell``."""
        c = float(self.f(ell, [theta * ell])[0])
        return (ly * np.asarray(g) - c * (ly - ell)) / ell


def runs_ell(ctx: Context) -> list[EnsemblePlan]:
    """Samples ``L_x x fac L_x`` for each ``L_x`` and factor (the ``ell`` study)."""
    q = ctx.p["ell"]
    out = []
    for lx in q["Lx"]:
        for f in q["fac"]:
            ly = max(2, int(round(f * lx)))
            out.append(rect_plan(ctx, "ell", lx, ly, q["tmax_Ly"], q["samples"]))
    return out


def runs_ell_all(ctx: Context) -> list[EnsemblePlan]:
    """The ``ell`` study plus the L_x = 5 wide samples of Fig. 10."""
    return runs_wide(ctx) + runs_ell(ctx)


def _fit_wide(res: list[EnsembleResult]) -> tuple[WideFit, dict[str, Any]]:
    """The crude model fitted to ``res`` (one ``L_x``): the fit object and ``WideFit.fit()``."""
    wf = WideFit(res)
    return wf, wf.fit()


def draw_widescale(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    res = sorted(res, key=lambda r: r.config.ly)
    wf, fit = _fit_wide(res)
    ell, th, rho0 = fit["ell"], fit["theta"], fit["rho0"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    a1, a2, a3 = axes
    cols = palette(len(res))
    slopes = {}
    if math.isfinite(ell):
        for r, col in zip(res, cols, strict=True):
            ly = r.config.ly
            if ly < 1.25 * ell:
                continue
            t = r.times.astype(float)
            g = 1.0 - r.mean("avrho")
            F = wf.rescaled(ly, ell, th, t, g)
            ok = (t >= th * ly) & (F > 0)
            a1.plot(t[ok] / ly, F[ok], "o-", ms=3, lw=1, color=col, label=f"Ly = {ly}")
            slopes[str(ly)] = rounded(loglog_slope(t[ok] / ly, F[ok], th, 1e9)[0])
        tt = np.logspace(0, 8, 200)
        a1.plot(tt / ell, wf.f(ell, tt), "k--", lw=1, label=rf"$f_\ell$, $\ell$ = {ell:.1f}")
    finish_loglog(
        a1,
        r"$t / L_y$",
        r"$[L_y(1-\langle\rho\rangle) - (1-\rho_0)(L_y-\ell)]/\ell$",
        rf"Fig. 11: rescaled, $\ell$ = {ell:.1f}, $\rho_0$ = {rho0:.4f}, $\theta$ = {th:.3g}",
        fontsize=7,
    )
    pe, pr = zip(*fit["profile"], strict=True)
    a2.plot(pe, pr, "o-", ms=3)
    a2.axvline(
        fit["ell_best"], color="r", ls=":", lw=1, label=f"least error: {fit['ell_best']:.1f}"
    )
    a2.axvline(
        fit["ell"], color="g", ls="--", lw=1, label=rf"$\ell$ (smallest within 1.5x): {ell:.1f}"
    )
    finish_loglog(
        a2,
        r"$\ell$",
        r"rms error of $\log(1-\langle\rho\rangle)$, best $\theta$",
        f"crude-model fit, Lx = {wf.lx}",
        fontsize=7,
    )
    widths = {}
    for r, col in zip(res, cols, strict=True):
        if "activity" not in r.data:
            continue
        ly = r.config.ly
        tw, w = activity_width(r)
        a3.plot(tw / ly, w / ly, "-", color=col, lw=1, label=f"Ly = {ly}")
        widths[str(ly)] = rounded(float(w[-1]))
    a3.set_xscale("log")
    a3.set_xlabel(r"$t / L_y$")
    a3.set_ylabel(r"rows visited during $[t/2, t]$, over $L_y$")
    a3.set_ylim(0, 1.05)
    a3.grid(True, which="both", alpha=0.25)
    a3.legend(fontsize=7)
    a3.set_title("direct: the width of the active strip (column x0)", fontsize=9)
    p = save_png(fig, ctx, "fig11_widescale")
    fit = dict(fit)
    fit["profile"] = [[rounded(e), rounded(v)] for e, v in fit["profile"]]
    m = {
        "Lx": wf.lx,
        "fit": {k: (rounded(v) if isinstance(v, float) else v) for k, v in fit.items()},
        "rescaled_slope": slopes,
        "rows_visited_last_window": widths,
    }
    return [p], m


def draw_ell(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    by_lx: dict[int, list[EnsembleResult]] = {}
    for r in res:
        by_lx.setdefault(r.config.lx, []).append(r)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    lxs = sorted(by_lx)
    fits, widths = {}, {}
    cols = palette(len(lxs))
    for lx, col in zip(lxs, cols, strict=True):
        rs = sorted(by_lx[lx], key=lambda r: r.config.ly)
        if len(rs) >= 3:
            fit = WideFit(rs).fit()
            keys = ("ell", "theta", "rho0", "rms_log_error", "ell_best", "rms_best")
            fits[str(lx)] = {k: rounded(fit[k]) for k in keys} | {
                "at_upper_edge": fit["at_upper_edge"],
                "Ly_max": rs[-1].config.ly,
            }
        ws = []
        for r in rs:
            tw, w = activity_width(r)
            # a common age: the window ending at t/Ly = 1e3 (or the run's end)
            s_end = min(1000.0, tw[-1] / r.config.ly)
            ws.append((r.config.ly, float(np.interp(s_end * r.config.ly, tw, w))))
        widths[str(lx)] = [[ly, rounded(w)] for ly, w in ws]
        a2.plot(*zip(*ws, strict=True), "o-", color=col, label=f"Lx = {lx}")
    ex = [int(k) for k in fits if fits[k]["ell"] is not None]
    a1.plot(ex, [fits[str(k)]["ell"] for k in ex], "o-", label=r"crude-model fit $\ell$")
    edge = [k for k in ex if fits[str(k)]["at_upper_edge"]]
    if edge:
        a1.plot(
            edge,
            [fits[str(k)]["ell"] for k in edge],
            "rx",
            ms=9,
            label="error still falling at the largest ell: a lower bound",
        )
    a1.axhline(30, color="k", ls="--", lw=1, label=r"paper: $\ell \simeq 30$ for $L_x \geq 30$")
    title = "localisation length from the crude model"
    finish_loglog(a1, r"$L_x$", r"$\ell$", title, fontsize=7)
    lim = max(r.config.ly for r in res)
    a2.plot([1, lim], [1, lim], "k:", lw=1, label=r"$w = L_y$ (homogeneous)")
    a2.axhline(30, color="k", ls="--", lw=1)
    ylabel = r"rows visited during $[t/2, t]$, $t = 10^3 L_y$"
    title = "direct: does the active strip saturate as Ly grows?"
    finish_loglog(a2, r"$L_y$", ylabel, title, fontsize=7)
    p = save_png(fig, ctx, "ell_vs_lx")
    return [p], {"fits": fits, "activity_width_rows": widths}
