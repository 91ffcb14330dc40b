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
    else:  # figures and tables read the JSON only
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from _localisation_report import cmd_figures, cmd_tables

        if args.stage == "tables":
            print(cmd_tables(args))
        else:
            cmd_figures(args)


if __name__ == "__main__":
    main()
