"""The roughness exponent of the band on the tilted lattice, ``zeta = log2(w_2L / w_L)``
(Fig. 14), and the ground-state band density ``e*`` extrapolated to ``L -> inf``.

The width ``w`` is the standard deviation of the band's rows after unwrapping its periodic
jumps (the ``width`` observable): with periodic rows a band that crosses the seam would
otherwise count a jump of ``L_y`` as roughness, which makes the raw standard deviation about
twice too large and its exponent drift with ``L``."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from core.config import ModelConfig
from core.ensemble import EnsemblePlan, EnsembleResult
from core.plotting import pyplot

from .drawing import errorbars, palette, save_png
from .estimators import interp_loglog, log_binned, rounded
from .runs import Context, make_plan


def _tilted_plan(ctx: Context, L: int, steps: int, samples: int) -> EnsemblePlan:
    """An ``L x L`` tilted lattice to ``steps`` with the band's width (``steps = 0``: the
    ground states)."""
    config = ModelConfig(lattice="tilted", lx=L, ly=L)
    obs = ("avrho", "band_density", "width")
    return make_plan(
        ctx, f"rough_tilted_L{L}_t{steps}_s{samples}", config, steps, samples, obs, per_decade=20
    )


def zeta_pair(w1, w2) -> tuple[float, float]:
    """``log2(<w_2L> / <w_L>)`` from two ensembles of widths (one value per sample) and its
    standard error (independent ensembles)."""
    w1, w2 = np.asarray(w1, dtype=float), np.asarray(w2, dtype=float)
    if w1.size < 2 or w2.size < 2:
        raise ValueError("need at least 2 samples of each size")
    z = math.log2(w2.mean() / w1.mean())
    var = (w1.std(ddof=1) / w1.mean()) ** 2 / w1.size + (w2.std(ddof=1) / w2.mean()) ** 2 / w2.size
    return z, math.sqrt(var) / math.log(2)


def fit_e_inf(Ls, e, se, max_chi2: float = 2.0, lmin_free: float = 128) -> dict[str, Any]:
    """Weighted least-squares fits ``e(L) = e_inf + A L^(-2/3)`` over ``L >= L_min``, for every
    ``L_min`` that leaves at least 3 sizes.

    Returns ``by_L_min`` (``e_inf``, its error, ``A``, ``chi2_per_dof``, ``dof``) and
    ``L_min_where_it_holds``: the smallest ``L_min`` whose fit has ``chi2 / dof <= max_chi2``,
    with its ``e_inf`` and error (``holds`` False, and the fit of the largest ``L_min``, when
    none does). Small sizes need not follow the asymptotic form (``e(L)`` is not monotonic
    for ``L <= 128`` on the tilted lattice). ``free_exponent``: the same form with the
    exponent free, over ``L >= lmin_free`` (None with fewer than 4 such sizes).
    """
    Ls, e, se = (np.asarray(v, dtype=float) for v in (Ls, e, se))
    if Ls.ndim != 1 or not Ls.size == e.size == se.size or Ls.size < 3:
        raise ValueError("Ls, e and se must be 1-D of one length >= 3")
    if np.any(se <= 0) or not np.all(np.isfinite(e)):
        raise ValueError("e must be finite and se > 0")
    fits = {}
    for lmin in Ls[:-2]:
        m = Ls >= lmin
        X = np.vstack([np.ones(m.sum()), Ls[m] ** (-2 / 3)]).T / se[m, None]
        y = e[m] / se[m]
        coef = np.linalg.lstsq(X, y, rcond=None)[0]
        cov = np.linalg.inv(X.T @ X)
        dof = int(m.sum()) - 2
        fits[int(lmin)] = {
            "e_inf": float(coef[0]),
            "e_inf_err": math.sqrt(cov[0, 0]),
            "A": float(coef[1]),
            "chi2_per_dof": float(np.sum((X @ coef - y) ** 2)) / dof,
            "dof": dof,
        }
    ok = [k for k, v in fits.items() if v["chi2_per_dof"] <= max_chi2]
    lmin = ok[0] if ok else max(fits)
    return {
        "by_L_min": fits,
        "L_min_where_it_holds": lmin,
        "holds": bool(ok),
        "e_inf": fits[lmin]["e_inf"],
        "e_inf_err": fits[lmin]["e_inf_err"],
        "free_exponent": _fit_free_exponent(Ls, e, se, lmin_free),
    }


def _fit_free_exponent(Ls, e, se, lmin: float) -> dict[str, Any] | None:
    """``e(L) = e_inf + A L^-omega`` over ``L >= lmin`` with ``omega`` free (profiled on a grid
    from 0.05 to 2): the exponent the data prefer, when at least 4 sizes are there."""
    m = Ls >= lmin
    if m.sum() < 4:
        return None
    best = None
    for om in np.linspace(0.05, 2.0, 391):
        X = np.vstack([np.ones(m.sum()), Ls[m] ** -om]).T / se[m, None]
        y = e[m] / se[m]
        coef = np.linalg.lstsq(X, y, rcond=None)[0]
        chi2 = float(np.sum((X @ coef - y) ** 2))
        if best is None or chi2 < best[0]:
            best = (chi2, om, coef)
    chi2, om, coef = best
    return {
        "L_min": int(lmin),
        "omega": float(om),
        "e_inf": float(coef[0]),
        "A": float(coef[1]),
        "chi2_per_dof": chi2 / (int(m.sum()) - 3),
    }


def runs_rough(ctx: Context) -> list[EnsemblePlan]:
    """Tilted lattices evolved to ``steps``, and big ensembles of ground states (t = 0)."""
    q = ctx.p["rough"]
    steps, s0 = int(q["steps"]), int(q["samples_t0"])
    evolved = [_tilted_plan(ctx, L, steps, s) for L, s in zip(q["L"], q["samples"], strict=True)]
    return evolved + [_tilted_plan(ctx, L, 0, s0) for L in q["L"]]


def draw_rough(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    ground = {r.config.ly: r for r in res if r.steps == 0}
    res = sorted((r for r in res if r.steps > 0), key=lambda r: r.config.ly)
    byL = {r.config.ly: r for r in res}
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.4, 4.2))
    pairs = [(L, 2 * L) for L in byL if 2 * L in byL]
    cols = palette(len(pairs))
    z0, zlate, zlate_tl = {}, {}, {}
    for (L1, L2), col in zip(pairs, cols, strict=True):
        r1, r2 = byL[L1], byL[L2]
        x1, w1, e1 = log_binned(r1, r1.raw("width"), 5)
        x2, w2, e2 = log_binned(r2, r2.raw("width"), 5)
        n = min(x1.size, x2.size)
        z = np.log2(w2[:n] / w1[:n])
        ze = np.sqrt((e1[:n] / w1[:n]) ** 2 + (e2[:n] / w2[:n]) ** 2) / math.log(2)
        errorbars(a1, x1[:n], z, ze, col, f"L = {L1} / {L2}")
        g1, g2 = ground.get(L1, r1), ground.get(L2, r2)
        zz, zze = zeta_pair(g1.raw("width")[:, 0], g2.raw("width")[:, 0])
        a1.errorbar([0.5], [zz], yerr=[zze], fmt="s", color=col, ms=5)
        z0[f"{L1}/{L2}"] = [rounded(zz), rounded(zze)]
        tail = x1[:n] >= x1[n - 1] / 10**0.5
        zlate[f"{L1}/{L2}"] = [
            rounded(float(np.mean(z[tail]))),
            rounded(float(np.sqrt(np.mean(ze[tail] ** 2) / tail.sum()))),
        ]
        # the same pair compared at equal t / L instead of equal t
        y1 = interp_loglog(x1 / L1, w1, x2 / L2)
        zt = np.log2(w2 / y1)
        okt = np.isfinite(zt)
        a2.plot(x2[okt] / L2, zt[okt], "o-", ms=3, lw=1, color=col, label=f"L = {L1} / {L2}")
        late = okt & (x2 / L2 >= (x2[okt] / L2).max() / 10**0.5)
        zlate_tl[f"{L1}/{L2}"] = rounded(float(np.mean(zt[late]))) if late.any() else None
    for a in (a1, a2):
        a.axhline(2 / 3, color="k", ls="--", lw=1, label=r"$\zeta = 2/3$")
        a.axhline(0.8, color="k", ls=":", lw=1, label=r"$\zeta = 0.8$")
        a.set_xscale("log")
        a.set_ylabel(r"$\zeta = \log_2(w_{2L}/w_L)$")
        a.grid(True, which="both", alpha=0.25)
        a.legend(fontsize=7)
    a1.set_xlabel("t  (squares at the left: t = 0)")
    a1.set_title(
        "Fig. 14: roughness exponent, tilted lattice, equal t (the paper's Eq.)", fontsize=9
    )
    a2.set_xlabel("t / (2L)  (the two sizes compared at equal t / L)")
    a2.set_title("the same, at equal t / L", fontsize=9)
    p = save_png(fig, ctx, "fig14_roughness")
    # e* at t = 0 on the tilted lattice, extrapolated as e(L) = e_inf + A L^(-2/3) over the
    # sizes where that form holds
    g = {L: ground.get(L, byL[L]) for L in byL}
    Ls = np.array(sorted(g), float)
    e = np.array([g[int(L)].mean("band_density")[0] for L in Ls])
    ee = np.array([g[int(L)].sem("band_density")[0] for L in Ls])
    fit = fit_e_inf(Ls, e, ee)
    m = {
        "L": [int(L) for L in Ls],
        "zeta_t0_[value,err]": z0,
        "zeta_late_equal_t_[value,err]": zlate,
        "zeta_late_equal_t_over_L": zlate_tl,
        "steps": int(res[0].steps),
        "samples_t0": {str(L): g[L].samples for L in g},
        "e_star_tilted_t0_by_L": {
            str(int(L)): [rounded(a), rounded(b)] for L, a, b in zip(Ls, e, ee, strict=True)
        },
        "e_star_extrapolated_L_to_inf": rounded(fit["e_inf"]),
        "e_star_extrapolated_err": rounded(fit["e_inf_err"]),
        "e_star_fit_L_min": fit["L_min_where_it_holds"],
        "e_star_fit_holds": fit["holds"],
    }
    return [p], m
