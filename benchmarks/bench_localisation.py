"""Issue 13's computations: the localisation-length tests and the claims-table numbers.

    python benchmarks/bench_localisation.py run [--only ell,zeta0,estar,pdt,zetat] [--threads 2]
    python benchmarks/bench_localisation.py analyse [--out benchmarks/results/localisation.json]
    python benchmarks/bench_localisation.py figures

``run`` computes every missing ensemble through the public API (``core.run_ensemble``) and
keeps it under ``runs/localisation/<key>.npz`` (reused while its spec is unchanged; ``runs/``
is not committed). ``analyse`` reads them back and writes the JSON (every number quoted in
``docs/reproduction.md``, with each case's config, seed, steps, samples and the version).
``figures`` draws ``docs/figures/repro_ell_excess.png`` and ``docs/figures/repro_ell_area.png``
from the JSON. Every case has its own seed (``crc32`` of its key; asserted distinct).

Cases:
  ell    site lattice, periodic rows, L_x = 10, 20, 40, 80 and L_y = L_x/2 ... 16 L_x (at most
         640); each width runs to t/L_y = 1e5 or a cost cap per sample, whichever is smaller
         (so the largest widths reach t/L_y ~ 1e3); snapshots of every sample at
         t = 1, 10, 100, ... L_y for the visited area.
  zeta0  tilted ground states (t = 0), L = 16 ... 512 (40000 each) and 1024 (8000): zeta(0)
         and e*(L).
  estar  more ground states: tilted L = 2048, 4096, site L = 16 ... 4096: e*(L).
  pdt    site L = 32 ... 256 at t = 500 L: P(d, t) over [t/sqrt2, t sqrt2).
  zetat  tilted L = 64 ... 512 to t = 2**15: zeta(t) of the pairs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import core  # noqa: E402
from core import ModelConfig, ShearModel, load_result, run_ensemble  # noqa: E402
from core.kernels import band_width  # noqa: E402
from shearband.reproduce import localisation as loc  # noqa: E402
from shearband.reproduce import localisation_power as lp  # noqa: E402
from shearband.reproduce.estimators import rounded as _r  # noqa: E402
from shearband.reproduce.fig_hamming import pdt_amplitude, pdt_window  # noqa: E402
from shearband.reproduce.fig_localisation import tests_of, widths_of  # noqa: E402
from shearband.reproduce.fig_roughness import fit_e_inf, zeta_pair  # noqa: E402

CACHE = Path("runs/localisation")
OUT = Path("benchmarks/results/localisation.json")
GROUPS = ("ell", "zeta0", "estar", "pdt", "zetat")

# ---------------------------------------------------------------------------------------------
# the cases
# ---------------------------------------------------------------------------------------------

#: the ell study: L_x -> (cost cap per sample and width in element-steps, samples)
ELL = {10: (5e9, 16), 20: (1e10, 16), 40: (2e10, 16), 80: (2e10, 8)}
ELL_TMAX_LY = 1e5
ELL_MAX_LY = 640
#: the widths that decide (issue 18): L_x -> (t/L_y at least, up to L_y, samples at least);
#: these widths run past the cost cap to that age, with that many samples when the cap's
#: count would cost more (the extension's widths L_y >= 160 have 8 samples at L_x = 40)
ELL_DECIDE = {40: (3e4, 640, 8), 80: (3e4, 320, 8)}
#: snapshot ages t / L_y of the visited-area test, and raw times for the test in raw steps
ELL_SNAP = loc.AREA_AGES
ELL_SNAP_RAW = loc.AREA_RAW_TIMES


@dataclass
class Case:
    group: str
    key: str
    config: ModelConfig
    steps: int
    samples: int
    observables: tuple[str, ...]
    times: tuple[int, ...]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def seed(self) -> int:
        return zlib.crc32(self.key.encode())

    @property
    def cost(self) -> float:
        """Element-steps (a ground state counts as one step)."""
        return float(self.config.lx * self.config.ly * max(self.steps, 1) * self.samples)

    def spec(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "config": self.config.to_dict(),
            "steps": self.steps,
            "samples": self.samples,
            "seed": self.seed,
            "observables": list(self.observables),
            "times": [int(t) for t in self.times],
            **{k: (list(v) if isinstance(v, tuple) else v) for k, v in self.extra.items()},
        }


def _grid(steps: int, per_decade: int = 20) -> set[int]:
    return {int(t) for t in core.log_times(steps, per_decade)}


def ell_widths(lx: int) -> list[int]:
    out, ly = [], max(2, lx // 2)
    while ly <= min(16 * lx, ELL_MAX_LY):
        out.append(ly)
        ly *= 2
    return out


def ell_cases() -> list[Case]:
    out = []
    for lx, (cap, samples_cap) in ELL.items():
        for ly in ell_widths(lx):
            steps = int(min(ELL_TMAX_LY * ly, cap / (lx * ly)))
            samples = samples_cap
            age, ly_max, n_min = ELL_DECIDE.get(lx, (0.0, 0, 0))
            if ly <= ly_max and steps < age * ly:
                steps, samples = int(age * ly), n_min
            raw = {t for t in ELL_SNAP_RAW if t < steps}
            snaps = tuple(sorted({s * ly for s in ELL_SNAP if s * ly < steps} | raw)) + (steps,)
            out.append(
                Case(
                    "ell",
                    f"ell_site_{ly}x{lx}_t{steps}_s{samples}",
                    ModelConfig(lattice="site", lx=lx, ly=ly),
                    steps,
                    samples,
                    ("avrho", "snapshots"),
                    tuple(sorted(_grid(steps) | set(snaps))),
                    {"snapshot_times": snaps, "snapshot_samples": samples},
                )
            )
    return out


def _ground(group: str, lattice: str, L: int, samples: int, obs: tuple[str, ...]) -> Case:
    return Case(
        group,
        f"{group}_{lattice}_L{L}_t0_s{samples}",
        ModelConfig(lattice=lattice, lx=L, ly=L),
        0,
        samples,
        obs,
        (0,),
    )


#: ground states: ``{L: samples}``; 40000 up to L = 512 (zeta(0) to +-0.005 per pair)
ZETA0 = {16: 40_000, 32: 40_000, 64: 40_000, 128: 40_000, 256: 40_000, 512: 40_000, 1024: 8000}
ESTAR = {2048: 900, 4096: 200}
ESTAR_SITE = {16: 10_000, 32: 10_000, 64: 10_000, 128: 10_000, 256: 10_000, 512: 10_000,
              1024: 2500, 2048: 900, 4096: 200}  # fmt: skip
PDT = {32: 64, 64: 32, 128: 32, 256: 16}
PDT_TAU = 500
ZETAT = {64: 128, 128: 64, 256: 48, 512: 16}
ZETAT_STEPS = 2**15


def all_cases() -> list[Case]:
    cases = ell_cases()
    cases += [_ground("zeta0", "tilted", L, s, ("band_density", "width")) for L, s in ZETA0.items()]
    cases += [_ground("estar", "tilted", L, s, ("band_density", "width")) for L, s in ESTAR.items()]
    cases += [_ground("estar", "site", L, s, ("band_density",)) for L, s in ESTAR_SITE.items()]
    for L, s in PDT.items():
        lo, hi = pdt_window(PDT_TAU * L)
        cases.append(
            Case(
                "pdt",
                f"pdt_site_L{L}_t{PDT_TAU}L_s{s}",
                ModelConfig(lattice="site", lx=L, ly=L),
                hi,
                s,
                ("hamming_hist",),
                (0, hi),
                {"hamming_windows": (lo, hi)},
            )
        )
    for L, s in ZETAT.items():
        cases.append(
            Case(
                "zetat",
                f"zetat_tilted_L{L}_t{ZETAT_STEPS}_s{s}",
                ModelConfig(lattice="tilted", lx=L, ly=L),
                ZETAT_STEPS,
                s,
                ("width",),
                tuple(sorted(_grid(ZETAT_STEPS))),
            )
        )
    seeds = [c.seed for c in cases]
    if len(set(seeds)) != len(seeds):
        raise RuntimeError("two cases share a seed; rename one")
    return cases


# ---------------------------------------------------------------------------------------------
# running and caching
# ---------------------------------------------------------------------------------------------


def _path(c: Case) -> Path:
    return ROOT / CACHE / f"{c.key}.npz"


def load_case(c: Case) -> core.EnsembleResult | None:
    p = _path(c)
    if not p.exists():
        return None
    res = load_result(p)
    if res.meta.get("case_spec") != c.spec():
        return None
    return res


def run_case(c: Case, threads: int, command: str) -> core.EnsembleResult:
    kw: dict[str, Any] = {}
    if "snapshot_times" in c.extra:
        kw["snapshot_times"] = c.extra["snapshot_times"]
        kw["snapshot_samples"] = c.extra["snapshot_samples"]
    if "hamming_windows" in c.extra:
        kw["hamming_windows"] = c.extra["hamming_windows"]
    big = c.config.lx * c.config.ly >= 2048**2
    t0 = time.perf_counter()
    _path(c).parent.mkdir(parents=True, exist_ok=True)
    ckpt = _checkpoint(c)
    # a long case checkpoints every CHECKPOINT_EVERY s and resumes from its checkpoint
    # (bit-identical to the uninterrupted run) when one with the same spec is there
    if ckpt.exists() and core.ensemble.read_checkpoint_meta(ckpt).get("info") == {
        "case_spec": c.spec()
    }:
        res = core.resume_ensemble(ckpt, checkpoint_every=CHECKPOINT_EVERY, threads=threads)
    else:
        res = run_ensemble(
            c.config,
            c.steps,
            c.samples,
            seed=c.seed,
            observables=c.observables,
            times=c.times,
            threads=threads,
            batch_size=threads if big else None,
            command=command,
            checkpoint=ckpt,
            checkpoint_every=CHECKPOINT_EVERY,
            checkpoint_info={"case_spec": c.spec()},
            **kw,
        )
    res.meta["case_spec"] = c.spec()
    res.meta["elapsed_s"] = round(time.perf_counter() - t0, 2)
    res.save(_path(c))
    ckpt.unlink(missing_ok=True)
    return res


CHECKPOINT_EVERY = 60.0


def _checkpoint(c: Case) -> Path:
    return ROOT / CACHE / f"{c.key}.checkpoint.npz"


def cmd_run(args: argparse.Namespace, command: str) -> None:
    cases = [c for c in all_cases() if c.group in args.only]
    # cheapest first: an interrupted run leaves the most cases done (the long ones resume
    # from their checkpoints)
    todo = sorted((c for c in cases if load_case(c) is None), key=lambda c: c.cost)
    print(f"{len(cases)} cases, {len(todo)} to run, {sum(c.cost for c in todo):.3g} element-steps")
    with tqdm(total=sum(c.cost for c in todo), unit="el", unit_scale=True) as bar:
        for c in todo:
            bar.set_description(c.key)
            run_case(c, args.threads, command)
            bar.update(c.cost)


# ---------------------------------------------------------------------------------------------
# analysis
# ---------------------------------------------------------------------------------------------

N_BOOT = 50


def analyse_ell_lx(results: list[core.EnsembleResult]) -> dict[str, Any]:
    """Every localisation test on the ensembles of one L_x (seeded by L_x), and the checks of
    what they can tell (``localisation_power.checks``: non-collapse, power, controls that can
    fail, the frozen excess at equal age)."""
    out = tests_of(results, n_boot=N_BOOT)
    lx = results[0].config.lx
    ws = widths_of(results)
    with tqdm(desc=f"checks L_x = {lx}", unit="fit", leave=False) as bar:  # crude fits
        out["checks"] = lp.checks(ws, seed=lx, progress=lambda: bar.update(1))
    return out


def analyse_zeta0(res: dict[str, core.EnsembleResult]) -> dict[str, Any]:
    Ls = sorted(r.config.lx for r in res.values())
    w = {r.config.lx: r.raw("width")[:, 0] for r in res.values()}
    pairs = {}
    for L in Ls:
        if 2 * L in w:
            z, e = zeta_pair(w[L], w[2 * L])
            pairs[f"{L}/{2 * L}"] = [_r(z), _r(e, 2)]
    return {"L": Ls, "samples": [int(w[L].size) for L in Ls], "zeta_eff_[value,err]": pairs}


def width_estimators(samples: int = 2000) -> dict[str, Any]:
    """Raw and unwrapped standard deviations of ground-state bands (tilted, periodic rows)."""
    raw, unw = {}, {}
    for L in (16, 32, 64, 128, 256, 512):
        cfg = ModelConfig(lattice="tilted", lx=L, ly=L)
        base = zlib.crc32(f"width_estimator_tilted_L{L}".encode())
        seeds = core.sample_seeds(base, samples)
        bands = [ShearModel(cfg, seed=s).band for s in seeds]
        raw[L] = np.array([np.std(b) for b in bands])
        unw[L] = np.array([band_width(b, L, True) for b in bands])
    out = {"samples": samples, "mean_raw": {}, "mean_unwrapped": {}, "zeta_raw": {},
           "zeta_unwrapped": {}}  # fmt: skip
    for L in raw:
        out["mean_raw"][str(L)] = _r(raw[L].mean())
        out["mean_unwrapped"][str(L)] = _r(unw[L].mean())
        if 2 * L in raw:
            out["zeta_raw"][f"{L}/{2 * L}"] = _r(zeta_pair(raw[L], raw[2 * L]), 3)
            out["zeta_unwrapped"][f"{L}/{2 * L}"] = _r(zeta_pair(unw[L], unw[2 * L]), 3)
    return out


def analyse_estar(res: dict[str, core.EnsembleResult]) -> dict[str, Any]:
    out = {}
    for lattice in ("site", "tilted"):
        rs = sorted((r for r in res.values() if r.config.lattice == lattice),
                    key=lambda r: r.config.lx)  # fmt: skip
        Ls = [r.config.lx for r in rs]
        e = [float(r.mean("band_density")[0]) for r in rs]
        se = [float(r.sem("band_density")[0]) for r in rs]
        fit = fit_e_inf(Ls, e, se)
        out[lattice] = {
            "L": Ls,
            "samples": [r.samples for r in rs],
            "e_star": [_r(v, 6) for v in e],
            "e_star_sem": [_r(v, 2) for v in se],
            "fit": {
                "by_L_min": {
                    str(k): {kk: (vv if kk == "dof" else _r(vv, 6)) for kk, vv in v.items()}
                    for k, v in fit["by_L_min"].items()
                },
                "L_min_where_it_holds": fit["L_min_where_it_holds"],
                "holds": fit["holds"],
                "e_inf": _r(fit["e_inf"], 6),
                "e_inf_err": _r(fit["e_inf_err"], 2),
                "free_exponent": None
                if fit["free_exponent"] is None
                else {
                    k: (v if k == "L_min" else _r(v, 6)) for k, v in fit["free_exponent"].items()
                },
            },
        }
    return out


#: the sizes from which the e_inf variants are fitted (each leaves at least 4 sizes)
E_INF_LMIN = (128, 256, 512)


def e_inf_variants(Ls, e, se) -> dict[str, Any]:
    """How much ``e_inf`` depends on the form fitted: ``e_inf + A L^-2/3`` (as quoted),
    ``+ B L^-1`` added, and the exponent free, each over ``L >= L_min`` for ``E_INF_LMIN``."""
    Ls, e, se = (np.asarray(v, dtype=float) for v in (Ls, e, se))
    out: dict[str, Any] = {}
    for lmin in E_INF_LMIN:
        m = Ls >= lmin
        if m.sum() < 4:
            continue
        row = {}
        for name, cols in (("L^-2/3", (-2 / 3,)), ("L^-2/3 + L^-1", (-2 / 3, -1.0))):
            X = np.vstack([np.ones(m.sum())] + [Ls[m] ** p for p in cols]).T / se[m, None]
            y = e[m] / se[m]
            coef = np.linalg.lstsq(X, y, rcond=None)[0]
            cov = np.linalg.inv(X.T @ X)
            dof = int(m.sum()) - X.shape[1]
            row[name] = {
                "e_inf": _r(float(coef[0]), 6),
                "e_inf_err": _r(math.sqrt(cov[0, 0]), 2),
                "chi2_per_dof": _r(float(np.sum((X @ coef - y) ** 2)) / dof) if dof else None,
            }
        free = fit_e_inf(Ls, e, se, lmin_free=lmin)["free_exponent"]
        if free is not None:
            row["free exponent"] = {k: _r(v, 6) for k, v in free.items() if k != "L_min"}
        out[str(lmin)] = row
    return out


def _p_2_8(h: np.ndarray) -> float:
    """``P(2 <= d <= 8)`` of summed histograms ``h`` (samples x d)."""
    tot = h.sum()
    return float(h[:, 2:9].sum() / tot) if tot > 0 else float("nan")


def pdt_ratios(res: dict[str, core.EnsembleResult], n_boot: int = 400, seed: int = 0):
    """The fixed-window amplitude ``P(2 <= d <= 8)`` per size and its ratio per doubling of
    ``L``, with bootstrap errors (samples redrawn within each size), and their geometric mean.
    Unlike the amplitude fitted at a fixed slope of -3, it does not move with the slope."""
    rng = np.random.default_rng(seed)
    by = {r.config.lx: r.raw("hamming_hist")[:, 0, :] for r in res.values()}
    Ls = sorted(by)
    boot = {L: np.array([_p_2_8(by[L][rng.integers(0, len(by[L]), len(by[L]))])
                         for _ in range(n_boot)]) for L in Ls}  # fmt: skip
    per = {str(L): [_r(_p_2_8(by[L]), 4), _r(float(boot[L].std(ddof=1)), 2)] for L in Ls}
    ratios, logs = {}, []
    for a, b in zip(Ls[:-1], Ls[1:], strict=True):
        r = _p_2_8(by[b]) / _p_2_8(by[a])
        rb = boot[b] / boot[a]
        ratios[f"{a}->{b}"] = [_r(r, 3), _r(float(rb.std(ddof=1)), 2)]
        logs.append(np.log(rb))
    g = np.exp(np.mean(logs, axis=0))
    gm = math.exp(np.mean([math.log(_p_2_8(by[b]) / _p_2_8(by[a]))
                           for a, b in zip(Ls[:-1], Ls[1:], strict=True)]))  # fmt: skip
    return {
        "P_2_to_8_[value,err]": per,
        "ratio_per_doubling_[value,err]": ratios,
        "geometric_mean_ratio_[value,err]": [_r(gm, 3), _r(float(g.std(ddof=1)), 2)],
    }


def analyse_pdt(res: dict[str, core.EnsembleResult]) -> dict[str, Any]:
    rows = {}
    for r in sorted(res.values(), key=lambda r: r.config.lx):
        L = r.config.lx
        lo, hi = pdt_window(PDT_TAU * L)
        t = math.sqrt(lo * hi)
        P = r.hamming_distribution()[0]
        d = np.arange(P.size, dtype=float)
        fit = (d >= 2) & (d <= L / 4) & (P > 0)
        A = pdt_amplitude(P, L)
        slope = float(np.polyfit(np.log(d[fit]), np.log(P[fit]), 1)[0])
        rows[L] = {
            "t": _r(t),
            "window": [lo, hi],
            "A_slope_-3_d_2_to_L/4": _r(A),
            "P_d_2_to_8": _r(float(P[2:9].sum())),
            "slope_d_2_to_L/4": _r(slope),
            "events_d_ge_1": int(r.raw("hamming_hist")[:, 0, 1:].sum()),
        }
    Ls = sorted(rows)
    ratio_A = {f"{a}->{b}": _r(rows[b]["A_slope_-3_d_2_to_L/4"] / rows[a]["A_slope_-3_d_2_to_L/4"])
               for a, b in zip(Ls[:-1], Ls[1:], strict=True)}  # fmt: skip
    ratio_P = {f"{a}->{b}": _r(rows[b]["P_d_2_to_8"] / rows[a]["P_d_2_to_8"])
               for a, b in zip(Ls[:-1], Ls[1:], strict=True)}  # fmt: skip
    return {
        "t_over_L": PDT_TAU,
        "fixed_window": pdt_ratios(res),
        "by_L": {str(k): v for k, v in rows.items()},
        "amplitude_ratio_per_doubling_A": ratio_A,
        "amplitude_ratio_per_doubling_P_d_2_to_8": ratio_P,
        "expected_for_raw_t": 2.0,
    }


def analyse_zetat(res: dict[str, core.EnsembleResult]) -> dict[str, Any]:
    by = {r.config.lx: r for r in res.values()}
    out = {}
    for L in sorted(by):
        if 2 * L not in by:
            continue
        r1, r2 = by[L], by[2 * L]
        t = r1.times
        w1, w2 = r1.raw("width"), r2.raw("width")
        rows = {}
        for lo, hi in ((1e3, 3e3), (3e3, 1e4), (1e4, 32768)):
            m = (t >= lo) & (t <= hi)
            # per-sample time averages over the window, then the ensemble ratio
            rows[f"t_{lo:.0e}_{hi:.0e}"] = _r(zeta_pair(w1[:, m].mean(1), w2[:, m].mean(1)), 3)
        out[f"{L}/{2 * L}"] = {"zeta_[value,err]": rows, "t_over_2L_at_end": _r(t[-1] / (2 * L))}
    return out


def carry_over(out: dict[str, Any], path: Path) -> None:
    """Keep the sections (and their cases) of the groups that were not recomputed from the
    previous JSON at ``path``, so that one group can be rerun without the others; the JSON
    lists them under ``carried_over``."""
    if not path.exists():
        return
    old = json.loads(path.read_text())
    kept = []
    for g in GROUPS:
        if g in out and out[g]:
            continue
        if g not in old:
            continue
        out[g] = old[g]
        kept.append(g)
        for k, v in old.get("cases", {}).items():
            if k.startswith(g + "_") and k not in out["cases"]:
                out["cases"][k] = v
    out["missing_cases"] = [k for k in out["missing_cases"] if k not in out["cases"]]
    if kept:
        out["carried_over"] = {"groups": kept, "from": str(path.relative_to(ROOT))}


def cmd_analyse(args: argparse.Namespace, command: str) -> dict[str, Any]:
    cases = all_cases()
    res = {}
    missing = []
    for c in tqdm(cases, desc="load"):
        r = load_case(c)
        if r is None:
            missing.append(c.key)
        else:
            res[c.key] = (c, r)
    out: dict[str, Any] = {
        "command": command,
        "version": core.__version__,
        "note": "seed of a case = crc32 of its key; cached ensembles under runs/localisation",
        "missing_cases": missing,
        "stages": {
            "run": "python benchmarks/bench_localisation.py run [--only GROUPS] [--threads N]",
            "analyse": "python benchmarks/bench_localisation.py analyse",
            "figures": "python benchmarks/bench_localisation.py figures",
        },
        "cases": {
            k: c.spec() | {"elapsed_s": r.meta.get("elapsed_s"), "command": r.meta.get("command")}
            for k, (c, r) in res.items()
        },
    }
    for k in out["cases"]:
        out["cases"][k].pop("times")

    def group(name):
        return {k: r for k, (c, r) in res.items() if c.group == name}

    ell = group("ell")
    out["ell"] = {}
    for lx in ELL:
        rs = [r for r in ell.values() if r.config.lx == lx]
        if len(rs) == len(ell_widths(lx)):
            print(f"ell: L_x = {lx}")
            out["ell"][str(lx)] = analyse_ell_lx(rs)
    z0 = group("zeta0")
    if z0:
        out["zeta0"] = analyse_zeta0(z0)
        out["zeta0"]["width_estimators"] = width_estimators()
    es = group("estar") | z0
    if es:
        out["estar"] = analyse_estar(es)
    if group("pdt"):
        out["pdt"] = analyse_pdt(group("pdt"))
    if group("zetat"):
        out["zetat"] = analyse_zetat(group("zetat"))
    path = ROOT / args.out
    carry_over(out, path)
    for v in out.get("estar", {}).values():
        v["e_inf_variants"] = e_inf_variants(v["L"], v["e_star"], v["e_star_sem"])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")
    return out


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


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("run", "analyse", "figures", "tables"))
    ap.add_argument("--only", default=",".join(GROUPS), help="comma-separated groups")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    args.only = [g for g in args.only.split(",") if g]
    bad = sorted(set(args.only) - set(GROUPS))
    if bad:
        ap.error(f"unknown group(s) {bad}; choose from {GROUPS}")
    command = "python benchmarks/bench_localisation.py " + " ".join(
        argv if argv is not None else sys.argv[1:]
    )
    if args.stage == "run":
        cmd_run(args, command)
    elif args.stage == "analyse":
        cmd_analyse(args, command)
    elif args.stage == "tables":
        print(cmd_tables(args))
    else:
        cmd_figures(args)


if __name__ == "__main__":
    main()
