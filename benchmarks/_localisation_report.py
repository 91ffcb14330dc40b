"""The figures and tables of ``bench_localisation.py`` (its ``figures`` and ``tables``
stages), drawn and printed from ``benchmarks/results/localisation.json`` alone."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# ---------------------------------------------------------------------------------------------
# figures (from the JSON)
# ---------------------------------------------------------------------------------------------

FIGURES = Path("docs/figures")
#: the visited-area windows drawn: ages t / L_y, then raw steps
AREA_CASES = ((10, 1000), (1000, 10_000), (10_000, 100_000))
AREA_RAW_CASES = ((10_000, 100_000), (100_000, 1_000_000), (1_000_000, 3_000_000))


def _save(fig, plt, name: str) -> Path:
    p = ROOT / FIGURES / name
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _area_figure(plt, d: dict[str, Any], lxs: list[str]) -> Path:
    """Visited rows per column against L_y: windows of age (top) and of raw steps (bottom)."""
    fig, axes = plt.subplots(2, len(lxs), figsize=(3.6 * len(lxs), 6.8), squeeze=False)
    for col, lx in enumerate(lxs):
        area = d["ell"][lx]["visited_area"]
        for row, (cases, fmt) in enumerate(
            ((AREA_CASES, "theta{}_to_s{}"), (AREA_RAW_CASES, "raw{}_to_{}"))
        ):
            ax = axes[row][col]
            for (a, b), mk in zip(cases, "os^", strict=True):
                v = area.get(fmt.format(a, b))
                if v is None:
                    continue
                unit = "t/L_y" if row == 0 else "t"
                lab = f"{unit} = {a:g} to {b:g}"
                if v.get("beta") is not None:
                    lab += rf": $\beta$ = {v['beta']:.2f} $\pm$ {v['beta_err']:.2f}"
                    lab += f" ({v['widths']} widths)"
                err = [np.nan if e is None else e for e in v["rows_per_column_sem"]]
                ax.errorbar(v["Ly"], v["rows_per_column"], yerr=err, fmt=mk + "-", ms=4, lw=1,
                            capsize=1.5, label=lab)  # fmt: skip
            ly = np.array(d["ell"][lx]["Ly"], dtype=float)
            ax.plot(ly, ly, "k--", lw=0.8, label="every row ($\\beta$ = 0)")
            ax.plot(ly, np.full_like(ly, 30.0), "k:", lw=1, label="30 rows ($\\beta$ = 1)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xticks(ly, [str(int(v)) for v in ly])
            ax.minorticks_off()
            ax.set_xlabel(r"$L_y$")
            window = "age $t/L_y$" if row == 0 else "raw steps $t$"
            ax.set_title(f"L_x = {lx}, windows in {window}", fontsize=9)
            ax.grid(True, which="both", alpha=0.25)
            ax.legend(fontsize=5.5)
        axes[0][col].set_ylabel("rows per column refreshed in the window")
        axes[1][col].set_ylabel("rows per column refreshed in the window")
    fig.suptitle("visited area, all columns: a length saturates it (flat), none scales it with "
                 "L_y", fontsize=9)  # fmt: skip
    return _save(fig, plt, "repro_ell_area.png")


def _excess_age_figure(plt, d: dict[str, Any], lxs: list[str]) -> Path:
    """Frozen-excess slopes of every pair at equal age, beside the scale-free control's."""
    fig, axes = plt.subplots(1, len(lxs), figsize=(3.6 * len(lxs), 3.6), squeeze=False)
    for ax, lx in zip(axes[0], lxs, strict=True):
        ch = d["ell"][lx]["checks"]
        data, ctrl = ch["excess_equal_age"], ch["excess_equal_age_control"]
        cols = plt.cm.viridis(np.linspace(0, 0.9, len(data)))
        for (pair, v), c in zip(data.items(), cols, strict=True):
            pts = [(float(a), sv[0], sv[1]) for a, sv in v["slope_[value,err]"].items() if sv]
            if not pts:
                continue
            a, y, e = (np.array(q, dtype=float) for q in zip(*pts, strict=True))
            ax.errorbar(a, y, yerr=e, fmt="o-", ms=3, lw=1, capsize=1.5, color=c, label=pair)
            cp = [(float(k), m[0]) for k, m in ctrl.get(pair, {}).items() if m]
            if cp:
                ca, cy = (np.array(q, dtype=float) for q in zip(*cp, strict=True))
                ax.plot(ca, cy, ":", color=c, lw=1)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel(r"age $t / L_2$ at the end of the decade fitted")
        ax.set_title(f"L_x = {lx} (dotted: scale-free control)", fontsize=9)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel(r"slope $d \ln E / d \ln t$ of the frozen excess")
    fig.suptitle("frozen excess at equal age: 0 is arrest (a length)", fontsize=9)
    return _save(fig, plt, "repro_ell_excess_age.png")


def _power_figure(plt, d: dict[str, Any], lxs: list[str]) -> Path:
    """Left: the share of planted lengths found against the pre-onset non-collapse. Right: the
    best chi2 of the scale-free controls beside the data's."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    cols = plt.cm.viridis(np.linspace(0, 0.85, len(lxs)))
    for k, (lx, c) in enumerate(zip(lxs, cols, strict=True)):
        ch = d["ell"][lx]["checks"]
        by = ch["power"]["by_delta"]
        const = sorted((abs(v["delta"]), v["power"]) for n, v in by.items() if n[0] in "+-")
        x, y = zip(*const, strict=True)
        a1.plot(100 * np.array(x), y, "o-", color=c, label=f"L_x = {lx}")
        nc = ch["noncollapse"]["mean"]
        for name, mk, win in (("measured_early", "*", "1-10"), ("measured_profile", "X", "10-100")):
            if nc.get(win) is not None:
                a1.plot(100 * abs(nc[win][0]), by[name]["power"], mk, color=c, ms=10, mec="k")
        for j, (name, mk) in enumerate((("measured_early", "."), ("measured_profile", "x"))):
            v = ch["control"][name]["best_chi2"]
            a2.plot(np.full(len(v), k + 0.15 * (2 * j - 1)), v, mk, color=c, alpha=0.6)
        a2.plot([k], [ch["control"]["measured_profile"]["data_best_chi2"]], "*", ms=14,
                color="tab:red", mec="k")  # fmt: skip
    a1.set_xlabel("pre-onset non-collapse per doubling of $L_y$ (%)")
    a1.set_ylabel("planted lengths found (share)")
    a1.set_ylim(-0.03, 1.03)
    a1.grid(True, alpha=0.3)
    a1.legend(fontsize=7, title="* measured at t/L_y 1-10, X the measured profile (at 10-100)",
              title_fontsize=6)  # fmt: skip
    a1.set_title("power of the crude-model test (smeared onsets, the data's noise)", fontsize=9)
    a2.axhline(2.0, color="k", ls="--", lw=1, label="acceptance (2)")
    a2.set_xticks(range(len(lxs)), [f"L_x = {lx}" for lx in lxs])
    a2.set_yscale("log")
    a2.set_ylabel(r"best $\chi^2$ per point")
    a2.set_title("scale-free controls (. early non-collapse, x measured profile) and the data "
                 "(red star)", fontsize=8)  # fmt: skip
    a2.grid(True, which="both", alpha=0.3)
    a2.legend(fontsize=7)
    return _save(fig, plt, "repro_ell_power.png")


def cmd_figures(args: argparse.Namespace) -> list[Path]:
    from core.plotting import pyplot

    plt = pyplot()
    d = json.loads((ROOT / args.out).read_text())
    lxs = sorted(d["ell"], key=int)
    out = []
    fig, axes = plt.subplots(1, len(lxs), figsize=(3.6 * len(lxs), 3.6), squeeze=False)
    for ax, lx in zip(axes[0], lxs, strict=True):
        ex = d["ell"][lx]["frozen_excess"]
        cols = plt.cm.viridis(np.linspace(0, 0.9, len(ex)))
        for (pair, v), col in zip(ex.items(), cols, strict=True):
            t, e, se = (np.array(v["curve"][k], dtype=float) for k in ("t", "E", "sem"))
            ok = (t >= 10) & (e > 0)
            ax.errorbar(t[ok], e[ok], yerr=se[ok], fmt="o-", ms=2.5, lw=1, capsize=1,
                        color=col, label=f"{pair}: slope {v['late_slope']:.2f}")  # fmt: skip
        tt = np.array([1e3, 1e6])
        ax.plot(tt, 0.05 * (tt / 1e4) ** -0.5, "k--", lw=1, label=r"$t^{-1/2}$")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("t (steps)")
        ax.set_title(f"L_x = {lx}", fontsize=9)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=6)
    axes[0][0].set_ylabel(
        r"$[L_2 g_2(t) - L_1 g_1(t)] / (L_2 - L_1)$, $g = 1 - \langle\rho\rangle$"
    )
    fig.suptitle("frozen excess at equal t: constant (= 1 - rho_0) once both widths exceed ell",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    out.append(ROOT / FIGURES / "repro_ell_excess.png")
    fig.savefig(out[-1], dpi=110)
    plt.close(fig)

    out.append(_area_figure(plt, d, lxs))
    out.append(_excess_age_figure(plt, d, lxs))
    out.append(_power_figure(plt, d, lxs))
    for p in out:
        print(f"wrote {p.relative_to(ROOT)}")
    return out


# ---------------------------------------------------------------------------------------------
# tables (from the JSON): the markdown quoted in docs/reproduction.md
# ---------------------------------------------------------------------------------------------


def _pm(v, nd: int = 2) -> str:
    return "-" if v is None else f"{v[0]:.{nd}f} +- {v[1]:.{nd}f}"


def _q(v) -> str:
    return " / ".join(f"{x:.2f}" for x in v)


def _ctl(x: dict[str, Any]) -> str:
    if x["control_mean"] is None:
        return "-"
    return f"{x['control_mean']:.1f} +- {x['control_sd'] or 0:.1f}"


#: the visited-area windows of the table: ages, then raw steps
AREA_TABLE = (
    ("theta1000_to_s10000", "t/L_y 1e3-1e4"),
    ("theta10000_to_s100000", "t/L_y 1e4-1e5"),
    ("raw100000_to_1000000", "t 1e5-1e6"),
    ("raw1000000_to_3000000", "t 1e6-3e6"),
)
EXCESS_TABLE_AGES = ("1e+04", "3e+04", "5e+04")


def _runs_table(d: dict[str, Any]) -> list[str]:
    out = ["| L_x | L_y | t/L_y reached | samples | element-steps | time (s) |",
           "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for k, c in d["cases"].items():
        if k.startswith("ell_"):
            cf = c["config"]
            cost = cf["lx"] * cf["ly"] * c["steps"] * c["samples"]
            out.append(f"| {cf['lx']} | {cf['ly']} | {c['steps'] / cf['ly']:.3g} | "
                       f"{c['samples']} | {cost:.2e} | {c['elapsed_s']} |")  # fmt: skip
    return out


def _power_table(ell: dict[str, Any], lxs: list[str]) -> list[str]:
    names = list(ell[lxs[0]]["checks"]["power"]["by_delta"])
    out = ["| L_x | non-collapse per doubling, t/L_y 1-10 / 10-100 / 100-1000 | "
           + " | ".join(f"power at {n}" for n in names) + " |",
           "| --- | --- | " + " | ".join("---" for _ in names) + " |"]  # fmt: skip
    for lx in lxs:
        ch = ell[lx]["checks"]
        wins = ("1-10", "10-100", "100-1000")
        nc = " / ".join(_pm(ch["noncollapse"]["mean"][w], 3) for w in wins)
        pw = ch["power"]["by_delta"]
        cells = " | ".join(f"{pw[n]['found']}/{pw[n]['planted']}" for n in names)
        out.append(f"| {lx} | {nc} | {cells} |")
    return out


def _control_table(ell: dict[str, Any], lxs: list[str]) -> list[str]:
    out = ["| L_x | data: best chi2 | control, early non-collapse: chi2 5/50/95 %, false "
           "lengths | control, measured profile: chi2 5/50/95 %, false lengths, share >= data |",
           "| --- | --- | --- | --- |"]  # fmt: skip
    for lx in lxs:
        c = ell[lx]["checks"]["control"]
        e, p = c["measured_early"], c["measured_profile"]
        out.append(
            f"| {lx} | {e['data_best_chi2']:.2f} | {_q(e['best_chi2_q05_q50_q95'])}, "
            f"{e['false_lengths']}/{e['reps']} | {_q(p['best_chi2_q05_q50_q95'])}, "
            f"{p['false_lengths']}/{p['reps']}, {p['control_at_or_above_data']:.2f} |"
        )
    return out


def _literal_table(ell: dict[str, Any], lxs: list[str]) -> list[str]:
    out = ["| L_x | t | widths | data | control (early) | control (profile) |",
           "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for lx in lxs:
        c = ell[lx]["checks"]["control"]
        for t, v in c["measured_profile"]["literal_intercept"].items():
            e = c["measured_early"]["literal_intercept"][t]
            data = "-" if v["data"] is None else f"{v['data']:.1f}"
            lys = f"{v['Ly'][0]}-{v['Ly'][-1]}" if v["Ly"] else "-"
            out.append(f"| {lx} | {t} | {lys} | {data} | {_ctl(e)} | {_ctl(v)} |")
    return out


def _excess_table(ell: dict[str, Any], lxs: list[str]) -> list[str]:
    ages = EXCESS_TABLE_AGES
    out = ["| L_x | pair | age reached | "
           + " | ".join(f"slope at t/L_2 = {a} (control)" for a in ages) + " |",
           "| --- | --- | --- | " + " | ".join("---" for _ in ages) + " |"]  # fmt: skip
    for lx in lxs:
        ch = ell[lx]["checks"]
        for pair, v in ch["excess_equal_age"].items():
            ctl = ch["excess_equal_age_control"].get(pair, {})
            cells = []
            for a in ages:
                sv = v["slope_[value,err]"].get(a)
                cells.append("-" if sv is None else f"{_pm(sv)} ({_pm(ctl.get(a))})")
            out.append(f"| {lx} | {pair} | {v['age_reached']:.3g} | " + " | ".join(cells) + " |")
    return out


def _area_table(ell: dict[str, Any], lxs: list[str]) -> list[str]:
    out = ["| L_x | window | L_y | rows per column | beta (widths) |",
           "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for lx in lxs:
        a = ell[lx]["visited_area"]
        for k, lab in AREA_TABLE:
            v = a.get(k)
            if v is None:
                continue
            pairs = zip(v["rows_per_column"], v["rows_per_column_sem"], strict=True)
            rows = ", ".join(f"{r:.1f} +- {e or 0:.1f}" for r, e in pairs)
            beta = "-" if v.get("beta") is None else f"{v['beta']:.2f} +- {v['beta_err']:.2f}"
            ly = ", ".join(str(x) for x in v["Ly"])
            out.append(f"| {lx} | {lab} | {ly} | {rows} | {beta} ({v['widths']}) |")
    return out


def cmd_tables(args: argparse.Namespace) -> str:
    """The ell tables of ``docs/reproduction.md``, printed as markdown from the JSON."""
    d = json.loads((ROOT / args.out).read_text())
    ell = d["ell"]
    lxs = sorted(ell, key=int)
    parts = [_runs_table(d)] + [
        f(ell, lxs) for f in (_power_table, _control_table, _literal_table, _excess_table,
                              _area_table)
    ]  # fmt: skip
    return "\n\n".join("\n".join(p) for p in parts)
