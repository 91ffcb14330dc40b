"""The localisation length ``ell`` of Sec. IV.D: Fig. 11 (``draw_widescale``: the crude
model on Fig. 10's wide samples, ``L_x = 5``) and the ``ell`` target (``draw_ell``: several
``L_x``), both judged by the tests of ``localisation``: the crude model fitted on one width
and judged on the widths ``2 ell`` and ``4 ell``, the scale-free control, a length planted at
the data's own SEMs, the frozen excess and the all-column visited area (from snapshots)."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.config import ModelConfig
from core.ensemble import EnsemblePlan, EnsembleResult
from core.plotting import pyplot

from . import localisation as loc
from .drawing import finish_loglog, palette, save_png
from .fig_aspect import runs_wide
from .runs import Context, make_plan

#: bootstrap replicates of the figures' tests (the benchmark uses more)
N_BOOT = 20
#: the crude model's acceptance level (``localisation.crude_fit``'s default)
CHI2_OK = 2.0


def widths_of(results: list[EnsembleResult]) -> list[loc.Width]:
    """One ``localisation.Width`` per result: the per-sample ``1 - <rho>`` at ``t >= 1``."""
    out = []
    for r in sorted(results, key=lambda r: r.config.ly):
        t = r.times.astype(float)
        m = t >= 1
        out.append(loc.width_from_samples(r.config.ly, t[m], 1.0 - r.raw("avrho")[:, m]))
    return out


def snapshots_of(results: list[EnsembleResult]) -> dict[int, tuple[np.ndarray, list[int]]]:
    """``{L_y: (snapshots, snapshot_times)}`` of the results that recorded snapshots."""
    return {
        r.config.ly: (r.raw("snapshots"), [int(v) for v in r.meta["snapshot_times"]])
        for r in results
        if "snapshots" in r.data
    }


def tests_of(results: list[EnsembleResult], n_boot: int = N_BOOT) -> dict[str, Any]:
    """``localisation.ell_tests`` on the results of one ``L_x`` (seeded by ``L_x``)."""
    return loc.ell_tests(
        widths_of(results), snapshots_of(results), n_boot=n_boot, seed=results[0].config.lx
    )


def runs_ell(ctx: Context) -> list[EnsemblePlan]:
    """Samples ``L_x x fac L_x`` to ``t = tmax_Ly L_y`` for each ``L_x`` and factor, with the
    whole field of every sample at ``t = a L_y`` (``a`` in ``localisation.AREA_AGES``) and at
    the end, for the visited area."""
    q = ctx.p["ell"]
    out = []
    for lx in q["Lx"]:
        for f in q["fac"]:
            ly = max(2, int(round(f * lx)))
            steps = int(round(q["tmax_Ly"] * ly))
            snaps = tuple(a * ly for a in loc.AREA_AGES if a * ly < steps) + (steps,)
            out.append(
                make_plan(
                    ctx,
                    f"ell_{ly}x{lx}_t{steps}_s{q['samples']}",
                    ModelConfig(lattice="site", lx=lx, ly=ly),
                    steps,
                    q["samples"],
                    ("avrho", "snapshots"),
                    snapshot_times=snaps,
                    snapshot_samples=q["samples"],
                )
            )
    return out


def runs_ell_all(ctx: Context) -> list[EnsemblePlan]:
    """The ``ell`` study plus the L_x = 5 wide samples of Fig. 10."""
    return runs_wide(ctx) + runs_ell(ctx)


def _metrics(tests: dict[str, Any]) -> dict[str, Any]:
    """``tests`` without the curves (they are in the figure)."""
    out = dict(tests)
    out["frozen_excess"] = {
        k: {kk: vv for kk, vv in v.items() if kk != "curve"}
        for k, v in tests["frozen_excess"].items()
    }
    return out


def _excess_panel(ax, tests: dict[str, Any], title: str) -> None:
    ex = tests["frozen_excess"]
    for (pair, v), col in zip(ex.items(), palette(len(ex)), strict=True):
        c = v["curve"]
        t, e, se = (np.array(c[k], dtype=float) for k in ("t", "E", "sem"))
        ok = np.isfinite(e) & (e > 0) & (t >= 10)
        slope = v["late_slope"]
        lab = pair if slope is None else f"{pair}: late slope {slope:.2f}"
        ax.errorbar(t[ok], e[ok], yerr=se[ok], fmt="o-", ms=2.5, lw=1, capsize=1,
                    color=col, label=lab)  # fmt: skip
    finish_loglog(
        ax, "t (steps)", r"$[L_2 g_2 - L_1 g_1]/(L_2 - L_1)$, equal t", title, 8, fontsize=6
    )


def _chi2_panel(ax, tests: dict[str, Any], label: str, col, chi2_ok: float) -> None:
    cands = tests["crude_fit"]["candidates"]
    ell = [c["ell"] for c in cands]
    ax.plot(ell, [c["chi2"] for c in cands], "o-", color=col, ms=4, label=label)
    ax.plot(ell, [c["chi2_no_onset"] for c in cands], "x:", color=col, ms=4, lw=1)
    ax.axhline(chi2_ok, color="k", ls="--", lw=1)


def _candidate_ticks(ax, lys) -> None:
    """Label the log x-axis at the candidate widths only (after ``finish_loglog``)."""
    ax.set_xticks(lys, [str(int(v)) for v in lys])
    ax.minorticks_off()


def _rescaled_panel(ax, ws: list[loc.Width], fit: dict[str, Any]) -> None:
    """Fig. 11's rescaling with the found length, or else the best-fitting candidate."""
    cands = fit["candidates"]
    best = min(cands, key=lambda c: c["chi2"])
    cand = next((c for c in cands if c["ell"] == fit["ell"]), best)
    ell, th = int(cand["ell"]), cand["theta"]
    c0 = None if cand["rho0"] is None else 1.0 - cand["rho0"]
    src = next(w for w in ws if w.ly == ell)
    for w, col in zip(ws, palette(len(ws)), strict=True):
        if w.ly < 2 * ell or c0 is None:
            continue
        F = (w.ly * w.g - c0 * (w.ly - ell)) / ell
        ok = (w.t >= th * w.ly) & (F > 0)
        ax.plot(w.t[ok] / w.ly, F[ok], "o-", ms=3, lw=1, color=col, label=f"Ly = {w.ly}")
    ax.plot(src.t / ell, src.g, "k--", lw=1, label=rf"$f_\ell$ (width {ell})")
    verdict = "a length" if fit["length_found"] else "no length identified"
    title = (
        rf"Fig. 11 rescaled: $\ell$ = {ell}, $\theta$ = {th:.3g}, "
        rf"$\chi^2$ = {cand['chi2']:.3g} ({verdict})"
    )
    ylabel = r"$[L_y(1-\langle\rho\rangle) - (1-\rho_0)(L_y-\ell)]/\ell$"
    finish_loglog(ax, r"$t / L_y$", ylabel, title, 8, fontsize=7)


def draw_widescale(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    res = sorted(res, key=lambda r: r.config.ly)
    lx = res[0].config.lx
    tests = tests_of(res)
    ws = widths_of(res)
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(14, 4.2))
    if "error" not in tests["crude_fit"]:
        _rescaled_panel(a1, ws, tests["crude_fit"])
        # the score of every candidate: the data, and a length planted at the data's SEMs
        _chi2_panel(a2, tests, "data (o: best theta, x: no onset)", "tab:blue", CHI2_OK)
        cands = tests["crude_fit"]["candidates"]
        ell = int(cands[min(1, len(cands) - 1)]["ell"])
        rng = np.random.default_rng(lx)
        planted = loc.crude_fit(loc.plant_length(ws, loc.extended_curve(ws[-1]), ell, 10.0, rng))
        pt = {"crude_fit": {"candidates": planted["candidates"]}}
        _chi2_panel(a2, pt, f"a length {ell} planted (theta = 10)", "tab:orange", CHI2_OK)
        title = f"crude model judged on held-out widths, L_x = {lx} (dashed: fits)"
        finish_loglog(a2, r"candidate $\ell$", r"$\chi^2$ on widths $2\ell, 4\ell$", title, 8,
                      fontsize=7)  # fmt: skip
        _candidate_ticks(a2, [c["ell"] for c in cands])
    _excess_panel(a3, tests, "frozen excess: constant once both widths exceed ell")
    p = save_png(fig, ctx, "fig11_widescale")
    return [p], {"Lx": lx, **_metrics(tests)}


def draw_ell(ctx: Context, res: list[EnsembleResult]):
    plt = pyplot()
    by_lx: dict[int, list[EnsembleResult]] = {}
    for r in res:
        by_lx.setdefault(r.config.lx, []).append(r)
    lxs = [lx for lx in sorted(by_lx) if len(by_lx[lx]) >= 3]
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(14, 4.2))
    out = {}
    for lx, col in zip(lxs, palette(len(lxs)), strict=True):
        rs = sorted(by_lx[lx], key=lambda r: r.config.ly)
        tests = tests_of(rs)
        out[str(lx)] = _metrics(tests)
        # (a) the late slope of the frozen excess of each pair
        ex = tests["frozen_excess"]
        l1 = [int(k.split("/")[0]) for k in ex]
        sl = [np.nan if v["late_slope"] is None else v["late_slope"] for v in ex.values()]
        er = [np.nan if v["late_slope_err"] is None else v["late_slope_err"] for v in ex.values()]
        a1.errorbar(l1, sl, yerr=er, fmt="o-", ms=4, capsize=2, color=col, label=f"Lx = {lx}")
        # (b) the visited area of all columns between theta L_y and the latest common age
        area = tests.get("visited_area", {})
        keys = [k for k in area if k.startswith("theta10_to_")]
        if keys:
            k = max(keys, key=lambda s: int(s.rsplit("s", 1)[1]))
            v = area[k]
            beta = "" if v.get("beta") is None else rf", $\beta$ = {v['beta']:.2f}"
            lab = f"Lx = {lx}, t/Ly = 10 to {k.rsplit('s', 1)[1]}{beta}"
            a2.errorbar(v["Ly"], v["fraction"], yerr=v["fraction_sem"], fmt="o-", ms=4,
                        capsize=2, color=col, label=lab)  # fmt: skip
        # (c) the crude model's score per candidate
        if "error" not in tests["crude_fit"]:
            _chi2_panel(a3, tests, f"Lx = {lx}", col, CHI2_OK)
    a1.axhline(0, color="k", ls="--", lw=1, label="0: arrest (a length)")
    a1.set_xscale("log")
    a1.set_xlabel(r"$L_1$ (pair $L_1$ / next width)")
    a1.set_ylabel(r"late $d \ln E / d \ln t$ of the frozen excess")
    a1.grid(True, which="both", alpha=0.25)
    a1.legend(fontsize=7)
    a1.set_title("frozen excess: does it stop falling?", fontsize=8)
    if lxs:
        ly = np.array(sorted({r.config.ly for r in res}), dtype=float)
        a2.plot(ly, np.minimum(1, 30 / ly), "k:", lw=1, label=r"$\ell$ = 30 rows (saturated)")
    a2.set_xscale("log")
    a2.set_ylim(0, 1.05)
    a2.set_xlabel(r"$L_y$")
    a2.set_ylabel(r"fraction of all elements refreshed in $[10 L_y, s L_y]$")
    a2.grid(True, which="both", alpha=0.25)
    a2.legend(fontsize=6)
    a2.set_title(r"visited area (a length: $\propto 1/L_y$, $\beta$ = 1)", fontsize=8)
    finish_loglog(
        a3, r"candidate $\ell$", r"$\chi^2$ on widths $2\ell, 4\ell$ (x: no onset)",
        "crude model, held-out widths (dashed: fits)", 8, fontsize=7,
    )  # fmt: skip
    cands = {c["ell"] for m in out.values() for c in m["crude_fit"].get("candidates", [])}
    if cands:
        _candidate_ticks(a3, sorted(cands))
    p = save_png(fig, ctx, "ell_vs_lx")
    verdict = {}
    for lx, m in out.items():
        if "error" in m["crude_fit"]:
            verdict[lx] = {"error": m["crude_fit"]["error"]}
            continue
        planted = m["planted_at_data_sems"]
        verdict[lx] = {
            "length_claimed": m["with_control"]["claim_length"],
            "best_chi2": m["crude_fit"]["best_chi2"],
            "planted_lengths_found": sum(
                v["found"] == int(k[3:].split("_")[0]) for k, v in planted.items()
            ),
            "planted_lengths": len(planted),
        }
    return [p], {"verdict": verdict, "by_Lx": out}
