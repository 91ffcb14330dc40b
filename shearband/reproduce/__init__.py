"""``shearband reproduce``: the paper's data figures (Figs. 3-15), one target per figure.

Every target declares the ensembles it needs (``RunSpec``), runs the missing ones with
``run_ensemble`` (saved under ``OUT/data/<key>/result.npz`` with config, seed, version and
command; reused while their spec is unchanged), then draws its PNG in the paper's style and
measures the numbers the paper states (``OUT/metrics.json``, ``OUT/summary.md``).

Figure numbers are the paper's, in order of appearance (Fig. 1 is the schematic, Fig. 2 the
lattices, neither holds data). Presets: ``quick`` (all targets in minutes on two cores),
``paper`` (the paper's sizes, times and sample counts, for a cluster) and ``tiny`` (a smoke
test of the machinery, seconds; its numbers mean nothing).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shlex
import time
import warnings
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core import __version__
from core.config import MAX_SIDE, ModelConfig, check_whole, count_arg
from core.ensemble import EnsembleResult, atomic_write_text, load_result, output_lock, run_ensemble
from core.ensemble.sweep import MAX_WORKERS

PRESETS = ("quick", "paper", "tiny")
#: Largest base seed: ``RunSpec.seed`` puts it above a key's 32-bit checksum, and the sum
#: stays below 2**64 (what ``numpy.random.SeedSequence`` entropy is stored as in results).
MAX_SEED = 2**32 - 1

# --------------------------------------------------------------------------------------------
# presets: every size, time and sample count of every target
# --------------------------------------------------------------------------------------------

_HIGH_RHO = (0.2, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7, 0.8)

PARAMS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {
        # Fig. 3: 256 x 256 at t = 4L ... 4000L, one sample
        "maps": {"L": 256, "mult": (4, 40, 400, 4000)},
        # Figs. 4-6: L = 32 ... 512, "20 to 1000 samples"; t/L up to 1e4 (Fig. 5's range)
        "sizes": {
            "L": (32, 64, 128, 256, 512),
            "tmax_L": (1e4, 1e4, 1e4, 1e4, 1e4),
            "samples": (1000, 500, 200, 50, 20),
        },
        # Figs. 7-8: 128 x 128, n_a and sigma_cum at t = 1000, history to t = 1e5
        "age": {"L": 128, "t_age": 1000, "steps": 100_000, "samples": 20},
        # Fig. 9: L_y = 4, 8 and L_x / L_y = 2.5, 5, 10
        "long": {"Ly": (4, 8), "ratios": (2.5, 5, 10), "tmax_Ly": 1e5, "samples": 1000},
        # Figs. 10-11: L_x = 5, L_y = 5 ... 160
        "wide": {
            "Lx": 5,
            "Ly": (5, 10, 20, 40, 80, 160),
            "tmax_Ly": 1e5,
            "samples": (1000, 1000, 500, 500, 200, 200),
        },
        # Fig. 12: 64 x 64, P(d) in windows of time
        "disthist": {"L": 64, "windows": (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536)},
        "disthist_samples": 1000,
        # Fig. 13: L = 64 at t = 1e4, 128 at 1e3, 256 at 500
        "pdt": {
            "cases": ((64, 10_000, 1000), (128, 1000, 500), (256, 500, 200)),
            "cases_tau": ((64, 1e4, 200), (128, 1e3, 100), (256, 500, 50)),
        },
        # Fig. 14: tilted lattice L = 64 ... 512
        "rough": {
            "L": (64, 128, 256, 512),
            "steps": 2**20,
            "samples": (400, 200, 100, 50),
            "samples_t0": 10_000,
        },
        # Fig. 15: L = 64, rho_init = 0.2 ... 0.8
        "high": {"L": 64, "rho": _HIGH_RHO, "tmax_L": 1e4, "samples": 200},
        # site vs tilted vs hierarchical (Figs. 4-6 quantities), L = 64, 128, 256
        "lattices": {"L": (64, 128, 256)},
        # the localisation length ell against L_x (text of Sec. IV.D)
        "ell": {
            "Lx": (10, 20, 40, 80),
            "fac": (0.5, 1, 2, 4, 8, 16),
            "tmax_Ly": 1e3,
            "samples": 32,
        },
    },
    "quick": {
        "maps": {"L": 256, "mult": (4, 40, 400, 4000)},
        "sizes": {
            "L": (16, 32, 64, 128),
            "tmax_L": (1e4, 1e4, 1e4, 1e3),
            "samples": (64, 32, 16, 16),
        },
        "age": {"L": 128, "t_age": 1000, "steps": 100_000, "samples": 4},
        "long": {"Ly": (4, 8), "ratios": (2.5, 5, 10), "tmax_Ly": 1e4, "samples": 64},
        "wide": {
            "Lx": 5,
            "Ly": (5, 10, 20, 40, 80, 160),
            "tmax_Ly": 1e4,
            "samples": (64, 64, 32, 32, 16, 16),
        },
        "disthist": {"L": 64, "windows": (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536)},
        "disthist_samples": 32,
        "pdt": {
            "cases": ((64, 10_000, 64), (128, 1000, 32), (256, 500, 32)),
            "cases_tau": ((32, 1e4, 32), (64, 1e3, 32), (128, 500, 16)),
        },
        "rough": {
            "L": (16, 32, 64, 128),
            "steps": 32768,
            "samples": (64, 64, 96, 64),
            "samples_t0": 4000,
        },
        "high": {"L": 64, "rho": _HIGH_RHO, "tmax_L": 1e3, "samples": 16},
        "lattices": {"L": (32, 64)},
        "ell": {"Lx": (10, 20, 40), "fac": (0.5, 1, 2, 4, 8), "tmax_Ly": 1e3, "samples": 8},
    },
    "tiny": {
        "maps": {"L": 16, "mult": (1, 4, 16, 64)},
        "sizes": {"L": (8, 16), "tmax_L": (50, 20), "samples": (4, 2)},
        "age": {"L": 16, "t_age": 64, "steps": 256, "samples": 2},
        "long": {"Ly": (4,), "ratios": (2.5, 5), "tmax_Ly": 50, "samples": 4},
        "wide": {"Lx": 5, "Ly": (5, 10, 20, 40), "tmax_Ly": 50, "samples": (4, 4, 4, 4)},
        "disthist": {"L": 16, "windows": (1, 8, 64, 512)},
        "disthist_samples": 4,
        "pdt": {"cases": ((16, 200, 8), (32, 100, 4)), "cases_tau": ((8, 50, 8), (16, 20, 4))},
        "rough": {"L": (8, 16, 32), "steps": 256, "samples": (8, 8, 4), "samples_t0": 64},
        "high": {"L": 16, "rho": (0.2, 0.4, 0.6), "tmax_L": 20, "samples": 4},
        "lattices": {"L": (8, 16)},
        "ell": {"Lx": (10,), "fac": (0.5, 1, 2, 4), "tmax_Ly": 20, "samples": 2},
    },
}


# --------------------------------------------------------------------------------------------
# run specs, caching, execution
# --------------------------------------------------------------------------------------------


def time_grid(steps: int, per_decade: int = 10) -> tuple[int, ...]:
    """``0``, the integers ``round(10**(k/per_decade)) <= steps`` and ``steps`` itself.

    The same points for every ``steps`` (unlike ``core.log_times``), so that runs of different
    lengths can be compared time by time.
    """
    steps = int(steps)
    if steps <= 0:
        return (0,)
    n = int(math.floor(per_decade * math.log10(steps) + 1e-9))
    t = np.unique(np.rint(10.0 ** (np.arange(n + 1) / per_decade)).astype(np.int64))
    t = t[t <= steps]
    return (0, *(int(v) for v in t), *((steps,) if t[-1] != steps else ()))


@dataclass(frozen=True)
class RunSpec:
    """One ensemble: what ``run_ensemble`` is called with (the seed is derived from the key)."""

    key: str
    config: ModelConfig
    steps: int
    samples: int
    observables: tuple[str, ...]
    times: tuple[int, ...] | None = None
    snapshot_times: tuple[int, ...] | None = None
    snapshot_samples: int = 1
    hamming_windows: tuple[int, ...] | None = None
    label: str = ""

    def seed(self, base: int) -> int:
        """A fixed seed per key: ``base * 2**32 + crc32(key)`` (independent runs per key)."""
        return int(base) * 2**32 + zlib.crc32(self.key.encode())

    def to_dict(self, base_seed: int) -> dict[str, Any]:
        return {
            "key": self.key,
            "config": self.config.to_dict(),
            "steps": self.steps,
            "samples": self.samples,
            "seed": self.seed(base_seed),
            "observables": list(self.observables),
            "times": None if self.times is None else list(self.times),
            "snapshot_times": None if self.snapshot_times is None else list(self.snapshot_times),
            "snapshot_samples": self.snapshot_samples,
            "hamming_windows": None if self.hamming_windows is None else list(self.hamming_windows),
        }

    @property
    def cost(self) -> float:
        """Element-steps (a rough measure of the work)."""
        return float(self.steps) * self.samples * self.config.n_elements


@dataclass
class Context:
    preset: str
    out: Path
    seed: int = 0
    threads: int | None = None
    run: bool = True
    force: bool = False
    progress: bool = True
    command: str = ""
    results: dict[str, EnsembleResult] = field(default_factory=dict)
    log: Callable[[str], None] = print

    @property
    def p(self) -> dict[str, Any]:
        return PARAMS[self.preset]

    def data_dir(self, key: str) -> Path:
        return self.out / "data" / key


def _load_cached(ctx: Context, spec: RunSpec) -> EnsembleResult | None:
    d = ctx.data_dir(spec.key)
    try:
        saved = json.loads((d / "spec.json").read_text())
    except (FileNotFoundError, ValueError):
        return None
    if saved.get("spec") != spec.to_dict(ctx.seed):
        return None
    try:
        return load_result(d / "result.npz")
    except (FileNotFoundError, ValueError):
        return None


def _store(ctx: Context, spec: RunSpec, res: EnsembleResult, elapsed: float | None) -> None:
    """Keep a fresh result under ``OUT/data/<key>`` with the spec that made it."""
    if elapsed is not None:
        res.meta["elapsed_s"] = round(elapsed, 3)
    res.meta["preset"] = ctx.preset
    res.meta["run_key"] = spec.key
    d = ctx.data_dir(spec.key)
    res.save(d / "result.npz")
    atomic_write_text(
        d / "spec.json",
        json.dumps(
            {
                "spec": spec.to_dict(ctx.seed),
                "preset": ctx.preset,
                "version": __version__,
                "command": ctx.command,
                "elapsed_s": None if elapsed is None else round(elapsed, 3),
            },
            indent=2,
        )
        + "\n",
    )


def run_as_sweep(ctx: Context, specs: list[RunSpec], client=None) -> int:
    """Run every spec without a saved result as one durable sweep (``core.sweep``): chunks of
    samples are tasks (on ``client``'s Dask workers, or here), each finished chunk is kept under
    ``OUT/sweep/chunks`` so an interrupted reproduction resumes where it stopped. Returns the
    number of specs run."""
    from core.ensemble import plan_ensemble
    from core.ensemble.sweep import Sweep, SweepPoint, run_sweep

    todo = [s for s in specs if ctx.force or _load_cached(ctx, s) is None]
    if not todo or not ctx.run:
        return 0
    points = [
        SweepPoint(
            s.key,
            plan_ensemble(
                s.config,
                s.steps,
                s.samples,
                s.seed(ctx.seed),
                s.observables,
                None if s.times is None else np.asarray(s.times, np.int64),
                snapshot_times=s.snapshot_times,
                snapshot_samples=s.snapshot_samples,
                hamming_windows=s.hamming_windows,
            ),
        )
        for s in todo
    ]
    ctx.log(f"  sweep of {len(points)} run(s) -> {ctx.out / 'sweep'}")
    t0 = time.perf_counter()
    run_sweep(
        Sweep(points),
        ctx.out / "sweep",
        client=client,
        threads=ctx.threads,
        progress=ctx.progress,
        command=ctx.command,
    )
    for s in todo:
        _store(ctx, s, load_result(ctx.out / "sweep" / f"{s.key}.npz"), None)
    ctx.log(f"  sweep done in {time.perf_counter() - t0:.1f} s")
    return len(todo)


def obtain(ctx: Context, spec: RunSpec) -> EnsembleResult:
    """The result of ``spec``: from memory, from ``OUT/data/<key>`` or freshly run."""
    if spec.key in ctx.results:
        return ctx.results[spec.key]
    res = None if ctx.force else _load_cached(ctx, spec)
    if res is None:
        if not ctx.run:
            raise SystemExit(
                f"shearband reproduce: no saved result for {spec.key!r} (preset {ctx.preset}, "
                f"seed {ctx.seed}) under {ctx.data_dir(spec.key)}; run without --no-run first"
            )
        c = spec.config
        ctx.log(
            f"  run {spec.key}: {c.lattice} {c.ly}x{c.lx} rho_init={c.rho_init:g}, "
            f"{spec.samples} samples x {spec.steps} steps"
        )
        t0 = time.perf_counter()
        res = run_ensemble(
            spec.config,
            spec.steps,
            spec.samples,
            spec.seed(ctx.seed),
            observables=spec.observables,
            times=None if spec.times is None else np.asarray(spec.times, np.int64),
            snapshot_times=spec.snapshot_times,
            snapshot_samples=spec.snapshot_samples,
            hamming_windows=spec.hamming_windows,
            threads=ctx.threads,
            progress=ctx.progress,
            command=ctx.command,
        )
        _store(ctx, spec, res, time.perf_counter() - t0)
    ctx.results[spec.key] = res
    return res


# --------------------------------------------------------------------------------------------
# small numerical helpers (numpy only)
# --------------------------------------------------------------------------------------------


def interp_loglog(x, y, xq):
    """``y(xq)`` by linear interpolation of ``log y`` against ``log x`` (NaN outside)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(y)
    x, y = x[ok], y[ok]
    xq = np.atleast_1d(np.asarray(xq, float))
    if x.size < 2:
        return np.full(xq.shape, np.nan)
    v = np.exp(np.interp(np.log(xq), np.log(x), np.log(y)))
    v[(xq < x[0]) | (xq > x[-1])] = np.nan
    return v


def loglog_slope(x, y, lo, hi) -> tuple[float, float]:
    """Least-squares slope of ``log y`` against ``log x`` for ``lo <= x <= hi`` (and its
    standard error); NaN with fewer than three points."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x >= lo) & (x <= hi) & (y > 0) & np.isfinite(y)
    if ok.sum() < 3:
        return float("nan"), float("nan")
    lx, ly = np.log(x[ok]), np.log(y[ok])
    A = np.vstack([lx, np.ones_like(lx)]).T
    coef, res, *_ = np.linalg.lstsq(A, ly, rcond=None)
    n = lx.size
    resid = ly - A @ coef
    s2 = float(resid @ resid) / max(n - 2, 1)
    se = math.sqrt(s2 / float(((lx - lx.mean()) ** 2).sum()))
    return float(coef[0]), se


def local_slope(x, y, xq, half_decade: float = 0.5) -> float:
    """``d log y / d log x`` around ``xq``, fitted over ``xq * 10**(+-half_decade)``."""
    return loglog_slope(x, y, xq * 10**-half_decade, xq * 10**half_decade)[0]


def decade_value(x, y, xq, half_decade: float = 0.5) -> float:
    """``y(xq)`` from a power law fitted over ``xq * 10**(+-half_decade)`` (smooths noise)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x >= xq * 10**-half_decade) & (x <= xq * 10**half_decade) & (y > 0) & np.isfinite(y)
    if ok.sum() < 3 or xq > x[ok].max() * 1.05 or xq < x[ok].min() / 1.05:
        return float("nan")
    lx, ly = np.log(x[ok]), np.log(y[ok])
    a, b = np.polyfit(lx, ly, 1)
    return float(np.exp(a * math.log(xq) + b))


def spread(values) -> float:
    """``max / min`` of the finite positive values (1 = perfect coincidence)."""
    v = [float(u) for u in np.atleast_1d(np.asarray(values, dtype=object)) if u is not None]
    v = np.asarray([u for u in v if math.isfinite(u) and u > 0])
    return float(v.max() / v.min()) if v.size >= 2 else float("nan")


def window_mean_d(res: EnsembleResult) -> tuple[np.ndarray, np.ndarray]:
    """Window centres ``t`` and the mean ``d / Lx`` over every step of each window."""
    edges = np.asarray(res.meta["hamming_windows"], float)
    p = res.hamming_distribution()
    d = (p * np.arange(p.shape[-1])).sum(axis=-1) / res.config.lx
    centre = np.sqrt(edges[:-1] * np.maximum(edges[1:] - 1, edges[:-1]))
    return centre, d


def _r(v, n: int = 4):
    """Round for the metrics file (NaN -> None)."""
    if v is None:
        return None
    if isinstance(v, list | tuple | np.ndarray):
        return [_r(u, n) for u in v]
    v = float(v)
    if not math.isfinite(v):
        return None
    return float(f"{v:.{n}g}")


# --------------------------------------------------------------------------------------------
# plotting
# --------------------------------------------------------------------------------------------


def _plt():
    from shear_env.plotting import pyplot as plt_

    return plt_()


def _colors(n: int):
    plt = _plt()
    cmap = plt.get_cmap("viridis")
    return [cmap(0.85 * k / max(n - 1, 1)) for k in range(n)]


def _loglog_axes(ax, xlabel: str, ylabel: str) -> None:
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.25)


def _save(fig, ctx: Context, name: str) -> Path:
    path = ctx.out / f"repro_{name}.png"
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


# --------------------------------------------------------------------------------------------
# run builders shared by several targets
# --------------------------------------------------------------------------------------------

_SQUARE_OBS = ("avrho", "band_density", "hamming", "hamming_hist")


def _square_run(lattice: str, L: int, tmax_L: float, samples: int) -> RunSpec:
    steps = int(round(tmax_L * L))
    if lattice == "hierarchical":
        n = int(round(math.log2(L)))
        config = ModelConfig(lattice="hierarchical", generation=n)
    else:
        config = ModelConfig(lattice=lattice, lx=L, ly=L)
    return RunSpec(
        key=f"square_{lattice}_L{L}_t{steps}_s{samples}",
        config=config,
        steps=steps,
        samples=samples,
        observables=_SQUARE_OBS,
        times=time_grid(steps, 40),
        hamming_windows=time_grid(steps + 1, 5)[1:],
        label=f"L = {L}",
    )


def runs_sizes(ctx: Context) -> list[RunSpec]:
    q = ctx.p["sizes"]
    return [
        _square_run("site", L, tm, s)
        for L, tm, s in zip(q["L"], q["tmax_L"], q["samples"], strict=True)
    ]


def runs_age(ctx: Context) -> list[RunSpec]:
    q = ctx.p["age"]
    L, steps = q["L"], q["steps"]
    times = sorted(set(time_grid(steps, 20)) | {q["t_age"], L // 2, L, 4 * L})
    return [
        RunSpec(
            key=f"age_L{L}_t{steps}_s{q['samples']}",
            config=ModelConfig(lattice="site", lx=L, ly=L),
            steps=steps,
            samples=q["samples"],
            observables=("avrho", "hamming", "activity"),
            times=tuple(times),
        )
    ]


def _rect_run(prefix: str, lx: int, ly: int, tmax_Ly: float, samples: int, **kw) -> RunSpec:
    steps = int(round(tmax_Ly * ly))
    return RunSpec(
        key=f"{prefix}_{ly}x{lx}_t{steps}_s{samples}",
        config=ModelConfig(lattice="site", lx=lx, ly=ly, **kw),
        steps=steps,
        samples=samples,
        observables=("avrho", "band_density", "hamming", "activity"),
        times=time_grid(steps, 10),
        label=f"Ly = {ly}, Lx = {lx}",
    )


def runs_long(ctx: Context) -> list[RunSpec]:
    q = ctx.p["long"]
    return [
        _rect_run("long", int(round(r * ly)), ly, q["tmax_Ly"], q["samples"])
        for ly in q["Ly"]
        for r in q["ratios"]
    ]


def runs_wide(ctx: Context) -> list[RunSpec]:
    q = ctx.p["wide"]
    return [
        _rect_run("wide", q["Lx"], ly, q["tmax_Ly"], s)
        for ly, s in zip(q["Ly"], q["samples"], strict=True)
    ]


def runs_maps(ctx: Context) -> list[RunSpec]:
    q = ctx.p["maps"]
    L = q["L"]
    snaps = tuple(int(m * L) for m in q["mult"])
    return [
        RunSpec(
            key=f"maps_L{L}_t{snaps[-1]}",
            config=ModelConfig(lattice="site", lx=L, ly=L),
            steps=snaps[-1],
            samples=1,
            observables=("avrho", "band_density", "snapshots"),
            times=tuple(sorted({0, *snaps})),
            snapshot_times=snaps,
            snapshot_samples=1,
        )
    ]


def runs_disthist(ctx: Context) -> list[RunSpec]:
    q = ctx.p["disthist"]
    L, win = q["L"], tuple(int(w) for w in q["windows"])
    steps = win[-1] - 1
    s = ctx.p["disthist_samples"]
    return [
        RunSpec(
            key=f"disthist_L{L}_t{steps}_s{s}",
            config=ModelConfig(lattice="site", lx=L, ly=L),
            steps=steps,
            samples=s,
            observables=("avrho", "hamming", "hamming_hist"),
            times=time_grid(steps, 10),
            hamming_windows=win,
        )
    ]


def _pdt_window(t: int) -> tuple[int, int]:
    """The window of steps standing for "time t" in P(d, t): ``[t / sqrt 2, t * sqrt 2)``."""
    return max(1, int(round(t / math.sqrt(2)))), int(round(t * math.sqrt(2)))


def _pdt_run(L: int, t: int, s: int, tag: str) -> RunSpec:
    lo, hi = _pdt_window(t)
    return RunSpec(
        key=f"pdt{tag}_L{L}_t{t}_s{s}",
        config=ModelConfig(lattice="site", lx=L, ly=L),
        steps=hi - 1,
        samples=s,
        observables=("avrho", "hamming", "hamming_hist"),
        times=time_grid(hi - 1, 5),
        hamming_windows=(lo, hi),
        label=f"L = {L}, t = {t}",
    )


def runs_pdt(ctx: Context) -> list[RunSpec]:
    """Two readings of the caption's times: literal steps, and in units of L (t = tau L)."""
    q = ctx.p["pdt"]
    literal = [_pdt_run(L, int(t), s, "") for L, t, s in q["cases"]]
    units_L = [_pdt_run(L, int(round(tau * L)), s, "tauL") for L, tau, s in q["cases_tau"]]
    return literal + units_L


def runs_rough(ctx: Context) -> list[RunSpec]:
    """Tilted lattices evolved to ``steps``, and big ensembles of ground states (t = 0)."""
    q = ctx.p["rough"]
    steps = int(q["steps"])
    obs = ("avrho", "band_density", "width")
    evolved = [
        RunSpec(
            key=f"rough_tilted_L{L}_t{steps}_s{s}",
            config=ModelConfig(lattice="tilted", lx=L, ly=L),
            steps=steps,
            samples=s,
            observables=obs,
            times=time_grid(steps, 20),
            label=f"L = {L}",
        )
        for L, s in zip(q["L"], q["samples"], strict=True)
    ]
    s0 = int(q["samples_t0"])
    ground = [
        RunSpec(
            key=f"rough_tilted_L{L}_t0_s{s0}",
            config=ModelConfig(lattice="tilted", lx=L, ly=L),
            steps=0,
            samples=s0,
            observables=obs,
            times=(0,),
            label=f"L = {L}, t = 0",
        )
        for L in q["L"]
    ]
    return evolved + ground


def runs_high(ctx: Context) -> list[RunSpec]:
    q = ctx.p["high"]
    L = q["L"]
    steps = int(round(q["tmax_L"] * L))
    return [
        RunSpec(
            key=f"high_L{L}_rho{rho:g}_t{steps}_s{q['samples']}",
            config=ModelConfig(lattice="site", lx=L, ly=L, rho_init=rho),
            steps=steps,
            samples=q["samples"],
            observables=_SQUARE_OBS,
            times=time_grid(steps, 20),
            hamming_windows=time_grid(steps + 1, 5)[1:],
            label=f"rho_init = {rho:g}",
        )
        for rho in q["rho"]
    ]


def _sizes_params(ctx: Context, L: int) -> tuple[float, int]:
    q = ctx.p["sizes"]
    if L in q["L"]:
        k = list(q["L"]).index(L)
        return q["tmax_L"][k], q["samples"][k]
    return q["tmax_L"][-1], q["samples"][-1]


def runs_lattices(ctx: Context) -> list[RunSpec]:
    out = []
    for L in ctx.p["lattices"]["L"]:
        tm, s = _sizes_params(ctx, L)
        out += [_square_run(lat, L, tm, s) for lat in ("site", "tilted", "hierarchical")]
    return out


def runs_ell(ctx: Context) -> list[RunSpec]:
    q = ctx.p["ell"]
    out = []
    for lx in q["Lx"]:
        for f in q["fac"]:
            ly = max(2, int(round(f * lx)))
            out.append(_rect_run("ell", lx, ly, q["tmax_Ly"], q["samples"]))
    return out


def runs_ell_all(ctx: Context) -> list[RunSpec]:
    """The ``ell`` study plus the L_x = 5 wide samples of Fig. 10."""
    return runs_wide(ctx) + runs_ell(ctx)


# --------------------------------------------------------------------------------------------
# analysis shared by several targets
# --------------------------------------------------------------------------------------------


def log_binned(res: EnsembleResult, values: np.ndarray, per_decade: int = 5, scale: float = 1.0):
    """Bin ``values`` (samples x times) in log-spaced bins of ``t / scale`` (``t > 0``).

    Returns bin centres (geometric mean of the member times, over ``scale``), the mean and its
    standard error: each sample is first averaged over the bin's times (times of one sample
    are correlated), then the samples are averaged.
    """
    t = res.times.astype(float) / scale
    keep = t > 0
    t, v = t[keep], np.asarray(values, float)[:, keep]
    if t.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    b = np.floor(np.log10(t) * per_decade + 1e-9).astype(int)
    cs, ms, es = [], [], []
    for k in np.unique(b):
        m = b == k
        with np.errstate(all="ignore"), _quiet():
            x = np.nanmean(v[:, m], axis=1)
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        cs.append(float(np.exp(np.log(t[m]).mean())))
        ms.append(float(x.mean()))
        es.append(float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else float("nan"))
    return np.array(cs), np.array(ms), np.array(es)


@contextlib.contextmanager
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def raw_curve(res: EnsembleResult, values: np.ndarray, scale: float = 1.0):
    """The ensemble mean of ``values`` at every recorded ``t > 0``, against ``t / scale``."""
    t = res.times.astype(float)
    with np.errstate(all="ignore"), _quiet():
        v = np.nanmean(np.asarray(values, float), axis=0)
    keep = t > 0
    return t[keep] / scale, v[keep]


def band_density_windows(res: EnsembleResult, per_decade: int = 5, scale: float = 1.0):
    """``mid - rho_SB`` averaged over every step of log-spaced windows of time.

    The field's total ``T(t) = N_off <rho>(t) + L_x rho_SB(t)`` changes by ``R_s - S_s`` per
    step (fresh sum minus band sum), so ``sum_{t1 <= s < t2} (mid - rho_SB(s)) =
    [T(t2) - T(t1)] / L_x`` up to the zero-mean noise of the fresh draws (standard deviation
    ``(b - a) / sqrt(12 L_x (t2 - t1))`` per sample). Far less noisy than ``rho_SB`` read at a
    few instants. Returns window centres ``sqrt(t1 t2) / scale``, the mean over samples and
    its standard error.
    """
    c = res.config
    lx = c.lx
    n_off = c.n_elements - lx
    T = n_off * res.raw("avrho") + lx * res.raw("band_density")
    t = res.times
    pos = t[t > 0]
    if pos.size < 2:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    k = np.arange(0, int(np.floor(per_decade * np.log10(pos[-1]))) + 1)
    idx = np.unique(np.searchsorted(t, 10.0 ** (k / per_decade)))
    idx = idx[idx < t.size]
    if idx[-1] != t.size - 1:
        idx = np.append(idx, t.size - 1)
    cs, ms, es = [], [], []
    for i, j in zip(idx, idx[1:], strict=False):
        dt = float(t[j] - t[i])
        x = (T[:, j] - T[:, i]) / (lx * dt)
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        cs.append(math.sqrt(float(t[i]) * float(t[j])) / scale)
        ms.append(float(x.mean()))
        es.append(float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else float("nan"))
    return np.array(cs), np.array(ms), np.array(es)


def _at(x, y, xq):
    return [_r(v) for v in interp_loglog(x, y, xq)]


def activity_width(res: EnsembleResult, frac: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """How many rows of column ``x0`` the band passed through during ``[frac t, t]``.

    Averaged over samples, at every recorded ``t``: about ``L_y`` while the band sweeps the
    whole sample, the width of the strip it is confined to once it is localised (the direct
    counterpart of the crude model's ``ell``). Returns the window ends ``t`` and the widths.
    """
    act = res.raw("activity")  # samples x times x Ly, cumulative
    t = res.times
    ts, ws = [], []
    for i, ti in enumerate(t):
        if ti < 4:
            continue
        j = int(np.searchsorted(t, frac * ti))
        if j >= i:
            continue
        n = act[:, i] - act[:, j]
        ts.append(ti)
        ws.append(float(np.mean((n > 0).sum(axis=1))))
    return np.array(ts, float), np.array(ws)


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


# --------------------------------------------------------------------------------------------
# the figures
# --------------------------------------------------------------------------------------------

Draw = Callable[[Context, list[EnsembleResult]], tuple[list[Path], dict[str, Any]]]


def draw_maps(ctx: Context, res: list[EnsembleResult]):
    from core.batch import sample_seeds
    from core.model import ShearModel
    from shear_env.plotting import density_map

    plt = _plt()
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
    p = _save(fig, ctx, "fig3_maps")
    m["mean_density"] = _r(mean_rho)
    m["untouched_fraction"] = _r(untouched)
    m[f"max_untouched_fraction_of_a_{b}x{b}_block"] = _r(max_block)
    m[f"island_fraction_{b}x{b}_blocks_no_denser_than_the_first_map"] = _r(islands)
    return [p], m


def _sizes_results(res):
    return sorted(res, key=lambda r: r.config.ly)


def draw_avrho(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    res = _sizes_results(res)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    m: dict[str, Any] = {"L": [r.config.ly for r in res]}
    sq = [0.1, 1, 10, 100, 1000, 10000]
    vals, slopes = {}, {}
    for r, col in zip(res, _colors(len(res)), strict=True):
        L = r.config.ly
        x, y, e = log_binned(r, 1.0 - r.raw("avrho"), 5, L)
        ax.plot(x, y, "o-", ms=3, lw=1, color=col, label=f"L = {L} ({r.samples})")
        xr, yr = raw_curve(r, 1.0 - r.raw("avrho"), L)
        vals[L] = _at(xr, yr, sq)
        slopes[L] = [_r(local_slope(xr, yr, s)) for s in (10, 100, 1000)]
    _loglog_axes(ax, "t / L", r"$1 - \langle\rho\rangle$")
    ax.legend(fontsize=8, title="size (samples)", title_fontsize=8)
    ax.set_title("Fig. 4: densification", fontsize=10)
    fig.tight_layout()
    p = _save(fig, ctx, "fig4_avrho")
    m["t_over_L"] = sq
    m["one_minus_avrho"] = vals
    m["spread_over_L"] = {str(s): _r(spread([vals[L][k] for L in vals])) for k, s in enumerate(sq)}
    m["local_slope_at_t_over_L_10_100_1000"] = slopes
    m["larger_L_slower_at_t_over_L_100"] = _monotone([vals[L][3] for L in vals])
    m["larger_L_slower_at_t_over_L_1000"] = _monotone([vals[L][4] for L in vals])
    return [p], m


def _monotone(v) -> bool | None:
    v = [u for u in v if u is not None]
    if len(v) < 2:
        return None
    return bool(all(b > a for a, b in zip(v, v[1:], strict=False)))


def draw_rhosb(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    res = _sizes_results(res)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    sq = [0.1, 1, 10, 100, 1000, 10000]
    vals, e0, slopes = {}, {}, {}
    for r, col in zip(res, _colors(len(res)), strict=True):
        L = r.config.ly
        x, y, e = band_density_windows(r, 5, L)
        ok = y > 0
        ax.errorbar(
            x[ok],
            y[ok],
            yerr=np.minimum(e[ok], 0.9 * y[ok]),
            fmt="o-",
            ms=3,
            lw=1,
            capsize=1.5,
            color=col,
            label=f"L = {L}",
        )
        vals[L] = [_r(decade_value(x, y, q)) for q in sq]
        e0[L] = _r(float(r.mean("band_density")[0]))
        slopes[L] = _r(loglog_slope(x, y, 10, 1e4)[0])
    _loglog_axes(ax, "t / L", r"$0.5 - \rho_{SB}$")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 5: density of the shear band (mean over every step of a window)", fontsize=9)
    fig.tight_layout()
    p = _save(fig, ctx, "fig5_rhosb")
    m = {
        "L": list(vals),
        "band_density_t0": e0,
        "t_over_L": sq,
        "half_minus_rhoSB": vals,
        "spread_over_L": {str(s): _r(spread([vals[L][k] for L in vals])) for k, s in enumerate(sq)},
        "slope_t_over_L_10_to_1e4": slopes,
    }
    return [p], m


def draw_hamming(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    res = _sizes_results(res)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    sq = [0.1, 0.3, 1, 10, 100, 1000, 10000]
    vals, ratio, slopes = {}, {}, {}
    xs = []
    for r, col in zip(res, _colors(len(res)), strict=True):
        L = r.config.ly
        c, d = window_mean_d(r)
        x = c / L
        ok = d > 0
        ax.plot(x[ok], d[ok], "o-", ms=3, lw=1, color=col, label=f"L = {L}")
        xs.append(x[ok])
        v = interp_loglog(x, d, sq)
        vals[L] = _r(v)
        ratio[L] = _r(v / (1.0 / (np.asarray(sq) + 1.0)))
        slopes[L] = _r(loglog_slope(x, d, 10, 1e4)[0])
    xx = np.logspace(math.log10(min(a.min() for a in xs)), math.log10(max(a.max() for a in xs)))
    ax.plot(xx, 1.0 / (xx + 1.0), "k--", lw=1.2, label=r"$1/(t/L + 1)$")
    _loglog_axes(ax, "t / L", r"mean Hamming distance $\bar d / L_x$")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 6: mean Hamming distance (mean over every step of a window)", fontsize=9)
    fig.tight_layout()
    p = _save(fig, ctx, "fig6_hamming")
    m = {
        "L": list(vals),
        "t_over_L": sq,
        "mean_d_over_Lx": vals,
        "ratio_to_1_over_t_plus_1": ratio,
        "slope_t_over_L_10_to_1e4": slopes,
    }
    return [p], m


def draw_age(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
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
    fig.tight_layout()
    p = _save(fig, ctx, "fig7_age")
    dev = sig - t_age * (y + 1) / L
    m = {
        "L": L,
        "t": t_age,
        "sum_n_a_equals_t": bool(np.all(sig[:, -1] == t_age)),
        "max_n_a_over_mean": _r(float(np.mean(act.max(axis=1) / (t_age / L)))),
        "fraction_rows_never_visited": _r(float(np.mean(act == 0))),
        "max_abs_dev_over_t": _r(float(np.mean(np.abs(dev).max(axis=1) / t_age))),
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
    plt = _plt()
    r = res[0]
    L = r.config.ly
    t = r.times
    dev = _cum_dev(r)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.4))
    show = [tt for tt in (L // 2, 1000, 2000, 5000, 10_000, 20_000, 50_000, 100_000) if tt <= t[-1]]
    if len(show) < 3:
        show = [int(v) for v in np.unique(np.geomspace(max(1, L // 2), t[-1], 6).astype(int))]
    cols = _colors(len(show))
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
    fig.tight_layout()
    p = _save(fig, ctx, "fig8_cumshear")
    # homogeneity: max |dev| against the binomial scale sqrt(t)/2 of independent positions
    z = {}
    for tt in (L // 2, L, 1000, 10_000, 100_000):
        if tt <= t[-1]:
            k = int(np.searchsorted(t, tt))
            z[str(int(t[k]))] = _r(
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
        where.append([int(t[i]), int(t[j]), int(np.argmax(c)), _r(float(c.max() / n.sum()))])
    m = {
        "L": L,
        "max_abs_dev_over_half_sqrt_t": z,
        "dominant_rows_sample0_[t1,t2,row,share_of_9_rows]": where,
        "samples": r.samples,
    }
    return [p], m


def _by_t_over_ly(res, ax, styles=None, cols=None, label=None):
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
    plt = _plt()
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
    _loglog_axes(ax, r"$t / L_y$", r"$1 - \langle\rho\rangle$")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Fig. 9: long samples", fontsize=10)
    fig.tight_layout()
    p = _save(fig, ctx, "fig9_long")
    sq = [1, 10, 100, 1000, 10_000, 100_000]
    m: dict[str, Any] = {"t_over_Ly": sq}
    for ly in lys:
        vs = {lx: interp_loglog(*curves[(l, lx)], sq) for (l, lx) in curves if l == ly}
        m[f"Ly{ly}_one_minus_avrho"] = {str(lx): _r(v) for lx, v in vs.items()}
        m[f"Ly{ly}_spread_over_Lx"] = [
            _r(spread([v[k] for v in vs.values()])) for k in range(len(sq))
        ]
    if len(lys) >= 2:
        a = np.mean([interp_loglog(*curves[c], sq) for c in curves if c[0] == lys[0]], axis=0)
        b = np.mean([interp_loglog(*curves[c], sq) for c in curves if c[0] == lys[1]], axis=0)
        m[f"ratio_Ly{lys[1]}_over_Ly{lys[0]}"] = _r(b / a)
    return [p], m


def draw_wide(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    res = sorted(res, key=lambda r: r.config.ly)
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    curves = _by_t_over_ly(
        res, ax, ["o-"] * len(res), _colors(len(res)), lambda r: f"Ly = {r.config.ly}"
    )
    _loglog_axes(ax, r"$t / L_y$", r"$1 - \langle\rho\rangle$")
    ax.legend(fontsize=8, title=f"Lx = {res[0].config.lx}", title_fontsize=8)
    ax.set_title("Fig. 10: wide samples", fontsize=10)
    fig.tight_layout()
    p = _save(fig, ctx, "fig10_wide")
    sq = [1, 10, 100, 1000, 10_000, 100_000]
    vals = {str(ly): _r(interp_loglog(*curves[(ly, lx)], sq)) for (ly, lx) in curves}
    m: dict[str, Any] = {
        "Lx": res[0].config.lx,
        "t_over_Ly": sq,
        "one_minus_avrho": vals,
        "spread_over_Ly_all": [
            _r(spread([v[k] for v in vals.values() if v[k]])) for k in range(len(sq))
        ],
        "spread_over_Ly_ge_20": [
            _r(spread([v[k] for ly, v in vals.items() if int(ly) >= 20 and v[k]]))
            for k in range(len(sq))
        ],
        "wider_is_slower_at_1000": _monotone([v[3] for v in vals.values()]),
    }
    return [p], m


def _fit_wide(res: list[EnsembleResult]) -> tuple[WideFit, dict[str, Any]]:
    wf = WideFit(res)
    return wf, wf.fit()


def draw_widescale(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    res = sorted(res, key=lambda r: r.config.ly)
    wf, fit = _fit_wide(res)
    ell, th, rho0 = fit["ell"], fit["theta"], fit["rho0"]
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    a1, a2, a3 = axes
    cols = _colors(len(res))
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
            slopes[str(ly)] = _r(loglog_slope(t[ok] / ly, F[ok], th, 1e9)[0])
        tt = np.logspace(0, 8, 200)
        a1.plot(tt / ell, wf.f(ell, tt), "k--", lw=1, label=rf"$f_\ell$, $\ell$ = {ell:.1f}")
    _loglog_axes(a1, r"$t / L_y$", r"$[L_y(1-\langle\rho\rangle) - (1-\rho_0)(L_y-\ell)]/\ell$")
    a1.legend(fontsize=7)
    a1.set_title(
        rf"Fig. 11: rescaled, $\ell$ = {ell:.1f}, $\rho_0$ = {rho0:.4f}, $\theta$ = {th:.3g}",
        fontsize=9,
    )
    pe, pr = zip(*fit["profile"], strict=True)
    a2.plot(pe, pr, "o-", ms=3)
    a2.axvline(
        fit["ell_best"], color="r", ls=":", lw=1, label=f"least error: {fit['ell_best']:.1f}"
    )
    a2.axvline(
        fit["ell"], color="g", ls="--", lw=1, label=rf"$\ell$ (smallest within 1.5x): {ell:.1f}"
    )
    a2.legend(fontsize=7)
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.set_xlabel(r"$\ell$")
    a2.set_ylabel(r"rms error of $\log(1-\langle\rho\rangle)$, best $\theta$")
    a2.set_title(f"crude-model fit, Lx = {wf.lx}", fontsize=9)
    a2.grid(True, which="both", alpha=0.25)
    widths = {}
    for r, col in zip(res, cols, strict=True):
        if "activity" not in r.data:
            continue
        ly = r.config.ly
        tw, w = activity_width(r)
        a3.plot(tw / ly, w / ly, "-", color=col, lw=1, label=f"Ly = {ly}")
        widths[str(ly)] = _r(float(w[-1]))
    a3.set_xscale("log")
    a3.set_xlabel(r"$t / L_y$")
    a3.set_ylabel(r"rows visited during $[t/2, t]$, over $L_y$")
    a3.set_ylim(0, 1.05)
    a3.grid(True, which="both", alpha=0.25)
    a3.legend(fontsize=7)
    a3.set_title("direct: the width of the active strip (column x0)", fontsize=9)
    fig.tight_layout()
    p = _save(fig, ctx, "fig11_widescale")
    fit = dict(fit)
    fit["profile"] = [[_r(e), _r(v)] for e, v in fit["profile"]]
    m = {
        "Lx": wf.lx,
        "fit": {k: (_r(v) if isinstance(v, float) else v) for k, v in fit.items()},
        "rescaled_slope": slopes,
        "rows_visited_last_window": widths,
    }
    return [p], m


def draw_ell(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    by_lx: dict[int, list[EnsembleResult]] = {}
    for r in res:
        by_lx.setdefault(r.config.lx, []).append(r)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    lxs = sorted(by_lx)
    fits, widths = {}, {}
    cols = _colors(len(lxs))
    for lx, col in zip(lxs, cols, strict=True):
        rs = sorted(by_lx[lx], key=lambda r: r.config.ly)
        if len(rs) >= 3:
            fit = WideFit(rs).fit()
            keys = ("ell", "theta", "rho0", "rms_log_error", "ell_best", "rms_best")
            fits[str(lx)] = {k: _r(fit[k]) for k in keys} | {
                "at_upper_edge": fit["at_upper_edge"],
                "Ly_max": rs[-1].config.ly,
            }
        ws = []
        for r in rs:
            tw, w = activity_width(r)
            # a common age: the window ending at t/Ly = 1e3 (or the run's end)
            s_end = min(1000.0, tw[-1] / r.config.ly)
            ws.append((r.config.ly, float(np.interp(s_end * r.config.ly, tw, w))))
        widths[str(lx)] = [[ly, _r(w)] for ly, w in ws]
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
    a1.set_xscale("log")
    a1.set_yscale("log")
    a1.set_xlabel(r"$L_x$")
    a1.set_ylabel(r"$\ell$")
    a1.legend(fontsize=7)
    a1.grid(True, which="both", alpha=0.25)
    a1.set_title("localisation length from the crude model", fontsize=9)
    lim = max(r.config.ly for r in res)
    a2.plot([1, lim], [1, lim], "k:", lw=1, label=r"$w = L_y$ (homogeneous)")
    a2.axhline(30, color="k", ls="--", lw=1)
    a2.set_xscale("log")
    a2.set_yscale("log")
    a2.set_xlabel(r"$L_y$")
    a2.set_ylabel(r"rows visited during $[t/2, t]$, $t = 10^3 L_y$")
    a2.legend(fontsize=7)
    a2.grid(True, which="both", alpha=0.25)
    a2.set_title("direct: does the active strip saturate as Ly grows?", fontsize=9)
    fig.tight_layout()
    p = _save(fig, ctx, "ell_vs_lx")
    return [p], {"fits": fits, "activity_width_rows": widths}


def draw_disthist(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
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
                "mean_d_over_Lx": _r(mean / L),
                "argmax_d_over_Lx": _r(float(np.argmax(P[k])) / L),
                "P0": _r(float(P[k][0])),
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
    fig.tight_layout()
    p = _save(fig, ctx, "fig12_disthist")
    return [p], {"L": L, "windows": rows_m}


def _half_system_enhancement(P: np.ndarray, L: int) -> float:
    """``P(d)`` summed over ``0.4 L <= d <= 0.6 L`` over the same sum of ``A d^-3``, with ``A``
    fitted (slope fixed at -3) on ``2 <= d <= L/4``: 1 means no enhancement."""
    d = np.arange(P.size, dtype=float)
    fit = (d >= 2) & (d <= L / 4) & (P > 0)
    if not fit.any():
        return float("nan")
    A = float(np.exp(np.mean(np.log(P[fit]) + 3 * np.log(d[fit]))))
    band = (d >= 0.4 * L) & (d <= 0.6 * L)
    return float(P[band].sum() / (A * (d[band] ** -3.0).sum()))


def _pdt_panel(ax, res, taus, title):
    cases = {}
    cols = _colors(len(res))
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
            "t_over_L": _r(t / L),
            "slope_d_2_to_L/4": _r(slope),
            "slope_se": _r(se),
            "P0": _r(float(P[0])),
            "mean_d_over_Lx": _r(float((P * d).sum()) / L),
            "events_d_ge_1": int(r.raw("hamming_hist")[:, 0, 1:].sum()),
            "half_system_enhancement_over_d^-3": _r(_half_system_enhancement(P, L)),
            "scaled_P_at_d2": _r(float(scaled[2])) if scaled.size > 2 else None,
        }
    x = np.array([1.0, max(a.max() for a in allx)])
    ref = [v["scaled_P_at_d2"] for v in cases.values() if v["scaled_P_at_d2"]]
    if ref:
        ax.plot(x, float(np.median(ref)) * 8 * x**-3.0, "k--", lw=1.2, label="slope -3")
    _loglog_axes(ax, "d", r"$P(d, t)\, t / (L_x L_y)$")
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return cases


def draw_pdt(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    q = ctx.p["pdt"]
    n = len(q["cases"])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.4, 4.2))
    tau = [c[1] for c in q["cases_tau"]]
    c_tau = _pdt_panel(a1, res[n:], tau, "Fig. 13: P(d, t), the caption's t in units of L")
    c_lit = _pdt_panel(a2, res[:n], [None] * n, "the caption's t read as steps")
    fig.tight_layout()
    p = _save(fig, ctx, "fig13_pdt")
    return [p], {"window": "[t/sqrt2, t*sqrt2)", "t_in_units_of_L": c_tau, "t_in_steps": c_lit}


def draw_rough(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    ground = {r.config.ly: r for r in res if r.steps == 0}
    res = sorted((r for r in res if r.steps > 0), key=lambda r: r.config.ly)
    byL = {r.config.ly: r for r in res}
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.4, 4.2))
    pairs = [(L, 2 * L) for L in byL if 2 * L in byL]
    cols = _colors(len(pairs))
    z0, zlate, zlate_tl = {}, {}, {}
    for (L1, L2), col in zip(pairs, cols, strict=True):
        r1, r2 = byL[L1], byL[L2]
        x1, w1, e1 = log_binned(r1, r1.raw("width"), 5)
        x2, w2, e2 = log_binned(r2, r2.raw("width"), 5)
        n = min(x1.size, x2.size)
        z = np.log2(w2[:n] / w1[:n])
        ze = np.sqrt((e1[:n] / w1[:n]) ** 2 + (e2[:n] / w2[:n]) ** 2) / math.log(2)
        a1.errorbar(
            x1[:n],
            z,
            yerr=ze,
            fmt="o-",
            ms=3,
            lw=1,
            capsize=1.5,
            color=col,
            label=f"L = {L1} / {L2}",
        )
        g1, g2 = ground.get(L1, r1), ground.get(L2, r2)
        m1, m2 = g1.raw("width")[:, 0], g2.raw("width")[:, 0]
        zz = math.log2(m2.mean() / m1.mean())
        zze = math.sqrt(
            (m1.std(ddof=1) / m1.mean()) ** 2 / m1.size
            + (m2.std(ddof=1) / m2.mean()) ** 2 / m2.size
        ) / math.log(2)
        a1.errorbar([0.5], [zz], yerr=[zze], fmt="s", color=col, ms=5)
        z0[f"{L1}/{L2}"] = [_r(zz), _r(zze)]
        tail = x1[:n] >= x1[n - 1] / 10**0.5
        zlate[f"{L1}/{L2}"] = [
            _r(float(np.mean(z[tail]))),
            _r(float(np.sqrt(np.mean(ze[tail] ** 2) / tail.sum()))),
        ]
        # the same pair compared at equal t / L instead of equal t
        y1 = interp_loglog(x1 / L1, w1, x2 / L2)
        zt = np.log2(w2 / y1)
        okt = np.isfinite(zt)
        a2.plot(x2[okt] / L2, zt[okt], "o-", ms=3, lw=1, color=col, label=f"L = {L1} / {L2}")
        late = okt & (x2 / L2 >= (x2[okt] / L2).max() / 10**0.5)
        zlate_tl[f"{L1}/{L2}"] = _r(float(np.mean(zt[late]))) if late.any() else None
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
    fig.tight_layout()
    p = _save(fig, ctx, "fig14_roughness")
    # e* at t = 0 on the tilted lattice, extrapolated as e(L) = e* + a L^(-2/3)
    g = {L: ground.get(L, byL[L]) for L in byL}
    Ls = np.array(sorted(g), float)
    e = np.array([g[int(L)].mean("band_density")[0] for L in Ls])
    ee = np.array([g[int(L)].sem("band_density")[0] for L in Ls])
    A = np.vstack([np.ones_like(Ls), Ls ** (-2 / 3)]).T
    coef = np.linalg.lstsq(A, e, rcond=None)[0]
    m = {
        "L": [int(L) for L in Ls],
        "zeta_t0_[value,err]": z0,
        "zeta_late_equal_t_[value,err]": zlate,
        "zeta_late_equal_t_over_L": zlate_tl,
        "steps": int(res[0].steps),
        "samples_t0": {str(L): g[L].samples for L in g},
        "e_star_tilted_t0_by_L": {
            str(int(L)): [_r(a), _r(b)] for L, a, b in zip(Ls, e, ee, strict=True)
        },
        "e_star_extrapolated_L_to_inf": _r(float(coef[0])),
    }
    return [p], m


def draw_high(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    res = sorted(res, key=lambda r: r.config.rho_init)
    L = res[0].config.ly
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    cols = _colors(len(res))
    sq = [1, 10, 100, 1000, 10_000]
    vals, dham = {}, {}
    for r, col in zip(res, cols, strict=True):
        x, y, _ = log_binned(r, 1.0 - r.raw("avrho"), 5, L)
        ax.plot(x, y, "-", lw=1.2, color=col, label=rf"$\rho_{{init}}$ = {r.config.rho_init:g}")
        vals[r.config.rho_init] = interp_loglog(*raw_curve(r, 1.0 - r.raw("avrho"), L), sq)
        c, d = window_mean_d(r)
        dham[f"{r.config.rho_init:g}"] = _r(interp_loglog(c / L, d, [1, 10, 100]))
    _loglog_axes(ax, "t / L", r"$1 - \langle\rho\rangle$")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"Fig. 15: initial densities U[rho_init, 1], L = {L}", fontsize=10)
    fig.tight_layout()
    p = _save(fig, ctx, "fig15_high")
    low = [v for rho, v in vals.items() if rho < 0.5]
    lowmean = np.exp(np.mean(np.log(low), axis=0)) if low else np.full(len(sq), np.nan)
    m = {
        "L": L,
        "t_over_L": sq,
        "one_minus_avrho": {f"{k:g}": _r(v) for k, v in vals.items()},
        "spread_rho_init_below_0.5": [_r(spread([v[k] for v in low])) for k in range(len(sq))],
        "ratio_to_mean_of_rho_init_below_0.5": {
            f"{k:g}": _r(v / lowmean) for k, v in vals.items() if k >= 0.5
        },
        "mean_d_over_Lx_at_t_over_L_1_10_100": dham,
    }
    return [p], m


def draw_lattices(ctx: Context, res: list[EnsembleResult]):
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    colors = {"site": "tab:blue", "tilted": "tab:red", "hierarchical": "tab:green"}
    Ls = sorted({r.config.ly for r in res})
    styles = ["^:", "v--", "o-"][-len(Ls) :] if len(Ls) <= 3 else ["-"] * len(Ls)
    sq = [0.1, 1, 10, 100, 1000]
    m: dict[str, Any] = {"t_over_L": sq}
    for r in res:
        lat, L = r.config.lattice, r.config.ly
        st = styles[Ls.index(L)]
        lab = f"{lat} L = {L}" + (f" (n = {r.config.generation})" if lat == "hierarchical" else "")
        x, y, _ = log_binned(r, 1.0 - r.raw("avrho"), 5, L)
        axes[0].plot(x, y, st, ms=3, lw=1, color=colors[lat], label=lab)
        x, y = raw_curve(r, 1.0 - r.raw("avrho"), L)
        x2, y2, _ = band_density_windows(r, 5, L)
        ok = y2 > 0
        axes[1].plot(x2[ok], y2[ok], st, ms=3, lw=1, color=colors[lat], label=lab)
        c, d = window_mean_d(r)
        okd = d > 0
        axes[2].plot(c[okd] / L, d[okd], st, ms=3, lw=1, color=colors[lat], label=lab)
        m[f"{lat}_L{L}"] = {
            "band_density_t0": _r(float(r.mean("band_density")[0])),
            "one_minus_avrho": _at(x, y, sq),
            "half_minus_rhoSB": _at(x2, y2, sq),
            "mean_d_over_Lx": _r(interp_loglog(c / L, d, sq)),
            "d_slope_t_over_L_10_to_end": _r(loglog_slope(c / L, d, 10, 1e9)[0]),
            "samples": r.samples,
        }
    xx = np.logspace(-2, 4)
    axes[2].plot(xx, 1 / (xx + 1), "k--", lw=1, label="1/(t/L+1)")
    for a, yl in zip(
        axes, [r"$1 - \langle\rho\rangle$", r"$0.5 - \rho_{SB}$", r"$\bar d / L_x$"], strict=True
    ):
        _loglog_axes(a, "t / L", yl)
        a.legend(fontsize=6)
    axes[0].set_title("site vs tilted vs hierarchical (L = 2**n)", fontsize=9)
    fig.tight_layout()
    p = _save(fig, ctx, "lattices")
    Lm = Ls[-1]
    for lat in ("tilted", "hierarchical"):
        a, b = m.get(f"{lat}_L{Lm}"), m.get(f"site_L{Lm}")
        if a and b:
            m[f"ratio_{lat}_over_site_L{Lm}_one_minus_avrho"] = [
                _r(u / v) if u and v else None
                for u, v in zip(a["one_minus_avrho"], b["one_minus_avrho"], strict=True)
            ]
    return [p], m


# --------------------------------------------------------------------------------------------
# the targets
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Target:
    name: str
    number: int | None  # the paper's figure number (None: a claim of the text)
    alias: str
    label: str  # the paper's \label
    caption: str
    runs: Callable[[Context], list[RunSpec]]
    draw: Draw


TARGETS: tuple[Target, ...] = (
    Target(
        "fig3",
        3,
        "maps",
        "Fig_maps",
        "Density snapshots of a 256 x 256 square lattice at t = 4L, 40L, 400L, 4000L; "
        "grey scale near 1, current band in black.",
        runs_maps,
        draw_maps,
    ),
    Target(
        "fig4",
        4,
        "avrho",
        "Fig_avrho",
        "1 - <rho> against t/L for L = 32 ... 512, 20 to 1000 samples.",
        runs_sizes,
        draw_avrho,
    ),
    Target(
        "fig5",
        5,
        "rhosb",
        "Fig_rho_SB_t",
        "0.5 - rho_SB against t/L, the sizes of Fig. 4.",
        runs_sizes,
        draw_rhosb,
    ),
    Target(
        "fig6",
        6,
        "hamming",
        "Fig_diff_t",
        "Mean Hamming distance against t/L with the prediction 1/(t+1).",
        runs_sizes,
        draw_hamming,
    ),
    Target(
        "fig7",
        7,
        "age",
        "Fig_sampleage",
        "a) n_a(y) up to t = 1000 on a cross-section of a 128 x 128 sample; b) sigma_cum(y), "
        "dashed: homogeneous.",
        runs_age,
        draw_age,
    ),
    Target(
        "fig8",
        8,
        "cumshear",
        "Fig_cumshear",
        "Cumulative shear minus its mean over time, 128 x 128: the history of the band.",
        runs_age,
        draw_cumshear,
    ),
    Target(
        "fig9",
        9,
        "long",
        "Fig_longdens",
        "Long samples L_y = 4, 8 with L_x / L_y = 2.5, 5, 10, against t/L_y.",
        runs_long,
        draw_long,
    ),
    Target(
        "fig10",
        10,
        "wide",
        "Fig_widedens",
        "Wide samples L_x = 5, L_y = 5 ... 160, 1 - <rho> against t/L_y.",
        runs_wide,
        draw_wide,
    ),
    Target(
        "fig11",
        11,
        "widescale",
        "Fig_widescale",
        "Fig. 10's data with the effective density of the crude localisation model (ell).",
        runs_wide,
        draw_widescale,
    ),
    Target(
        "fig12",
        12,
        "disthist",
        "Fig_disthist",
        "P(d) of the Hamming distance, 64 x 64, at several times; dashed: the mean.",
        runs_disthist,
        draw_disthist,
    ),
    Target(
        "fig13",
        13,
        "pdt",
        "Fig_pdt",
        "P(d, t) scaling: L = 64 at t = 10000, 128 at 1000, 256 at 500; slope -3.",
        runs_pdt,
        draw_pdt,
    ),
    Target(
        "fig14",
        14,
        "roughness",
        "Fig_supr_aff",
        "zeta(t) = log2(w_2L / w_L) on the tilted lattice, L = 64 ... 512.",
        runs_rough,
        draw_rough,
    ),
    Target(
        "fig15",
        15,
        "high",
        "Fig_high",
        "1 - <rho> for initial ranges [rho_init, 1], rho_init = 0.2 ... 0.8, L = 64.",
        runs_high,
        draw_high,
    ),
    Target(
        "lattices",
        None,
        "lattices",
        "Sec. III",
        "Site vs tilted vs hierarchical lattices: 1 - <rho>, 0.5 - rho_SB, mean Hamming.",
        runs_lattices,
        draw_lattices,
    ),
    Target(
        "ell",
        None,
        "ell",
        "Sec. IV.D",
        "The localisation length ell against L_x (ell ~ 30 for L_x >= 30).",
        runs_ell_all,
        draw_ell,
    ),
)
_BY_NAME = {t.name: t for t in TARGETS} | {t.alias: t for t in TARGETS}


def resolve(names) -> list[Target]:
    """Targets by name (``fig3`` ...), alias (``maps`` ...) or ``all``, in paper order."""
    if not names or "all" in names:
        return list(TARGETS)
    bad = [n for n in names if n not in _BY_NAME]
    if bad:
        raise ValueError(
            f"unknown figure(s) {bad}; choose from: all, "
            + ", ".join(f"{t.name} ({t.alias})" for t in TARGETS)
        )
    want = {_BY_NAME[n].name for n in names}
    return [t for t in TARGETS if t.name in want]


def plan(targets: list[Target], ctx: Context) -> list[RunSpec]:
    """The distinct runs the targets need, in order (a key is run once)."""
    seen: dict[str, RunSpec] = {}
    for t in targets:
        for s in t.runs(ctx):
            if s.key in seen and seen[s.key] != s:
                raise RuntimeError(f"two different specs share the key {s.key!r}")
            seen.setdefault(s.key, s)
    return list(seen.values())


def reproduce(
    names=("all",),
    preset: str = "quick",
    out: str | Path | None = None,
    *,
    seed: int = 0,
    threads: int | None = None,
    run: bool = True,
    force: bool = False,
    progress: bool = True,
    command: str | None = None,
    log: Callable[[str], None] = print,
    client=None,
    durable: bool | None = None,
) -> dict[str, Any]:
    """Run (or, ``run=False``, only redraw) the targets; returns the metrics written to
    ``OUT/metrics.json``.

    ``durable`` (default: on for the ``paper`` preset or with a ``client``) runs all missing
    ensembles first as one durable ``core.ensemble.sweep`` (on ``client``'s Dask workers if given).

    Every argument is checked before any work starts (a ``ValueError`` naming it); ``threads``
    is at most the cores numba may use here (on a ``client``'s workers: any count >= 1). The
    output folder's lock (``core.ensemble.output_lock``) is held for the whole call, so a
    second reproduction into the same folder is refused at once.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    seed = check_whole(seed, "seed", 0, MAX_SEED)
    if threads is not None:
        import numba

        cores = numba.config.NUMBA_NUM_THREADS if client is None else MAX_SIDE
        threads = check_whole(threads, "threads", 1, cores)
    if isinstance(names, str):
        names = [names]
    targets = resolve(list(names))
    out = Path(out) if out is not None else Path("runs") / "reproduce" / preset
    if command is None:
        command = shlex.join(["shearband", "reproduce", *names, "--preset", preset])
    with output_lock(out, command):
        return _reproduce(
            targets, preset, out, seed, threads, run, force, progress, command, log, client, durable
        )


def _reproduce(
    targets, preset, out, seed, threads, run, force, progress, command, log, client, durable
) -> dict[str, Any]:
    ctx = Context(preset, out, seed, threads, run, force, progress, command, log=log)
    specs = plan(targets, ctx)
    log(
        f"shearband reproduce: {len(targets)} target(s), {len(specs)} run(s), preset {preset}, "
        f"~{sum(s.cost for s in specs):.3g} element-steps -> {out}"
    )
    t_start = time.perf_counter()
    if durable is None:
        durable = preset == "paper" or client is not None
    if durable:
        run_as_sweep(ctx, specs, client)
    mpath = out / "metrics.json"
    try:
        allm = json.loads(mpath.read_text())
        if allm.get("preset") != preset or allm.get("seed") != seed:
            allm = {}
    except (FileNotFoundError, ValueError):
        allm = {}
    allm.update({"preset": preset, "seed": seed, "version": __version__})
    allm.setdefault("targets", {})
    for t in targets:
        t0 = time.perf_counter()
        log(f"{t.name} ({t.alias}): {t.caption}")
        results = [obtain(ctx, s) for s in t.runs(ctx)]
        t1 = time.perf_counter()
        pngs, m = t.draw(ctx, results)
        entry = {
            "paper_figure": t.number,
            "paper_label": t.label,
            "caption": t.caption,
            "png": [p.name for p in pngs],
            "runs": [s.key for s in t.runs(ctx)],
            "run_seconds_this_call": round(t1 - t0, 2),
            "metrics": m,
        }
        allm["targets"][t.name] = entry
        for p in pngs:
            log(f"  wrote {p}")
    allm["last_call_seconds"] = round(time.perf_counter() - t_start, 1)
    allm["run_seconds_total"] = round(
        sum(
            json.loads((ctx.data_dir(s.key) / "spec.json").read_text()).get("elapsed_s") or 0.0
            for s in plan(list(TARGETS), ctx)
            if (ctx.data_dir(s.key) / "spec.json").exists()
        ),
        1,
    )
    atomic_write_text(mpath, json.dumps(_jsonable(allm), indent=1) + "\n")
    _write_summary(out, allm)
    log(f"wrote {mpath} and {out / 'summary.md'} ({allm['last_call_seconds']} s)")
    return allm


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _write_summary(out: Path, allm: dict[str, Any]) -> None:
    lines = [
        f"# shearband reproduce: preset {allm['preset']}, seed {allm['seed']}, "
        f"version {allm['version']}",
        "",
        f"Simulation time of the saved runs: {allm.get('run_seconds_total')} s.",
        "",
    ]
    for name in [t.name for t in TARGETS if t.name in allm["targets"]]:
        e = allm["targets"][name]
        fig = f"Fig. {e['paper_figure']}" if e["paper_figure"] else e["paper_label"]
        lines += [f"## {name}: {fig}", "", e["caption"], ""]
        lines += [f"![{name}]({p})" for p in e["png"]]
        lines += ["", "```json", json.dumps(e["metrics"], indent=1), "```", ""]
    atomic_write_text(out / "summary.md", "\n".join(lines))


# --------------------------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------------------------


def add_parser(sub) -> argparse.ArgumentParser:
    names = ", ".join(f"{t.name} ({t.alias})" for t in TARGETS)
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's figures (Figs. 3-15)",
        description=(
            "Run the ensembles of the paper's data figures and draw them in the paper's style; "
            f"figures: {names}, or all. Results are kept under OUT/data and reused while their "
            "spec is unchanged; OUT/metrics.json holds the measured numbers."
        ),
    )
    p.add_argument(
        "figures", nargs="*", default=["all"], metavar="FIG", help="figures to make (default: all)"
    )
    p.add_argument(
        "--preset",
        choices=PRESETS,
        default="quick",
        help="quick: minutes on 2 cores; paper: the paper's sizes (a cluster); "
        "tiny: a smoke test (default: quick)",
    )
    p.add_argument("--out", default=None, help="output directory (default: runs/reproduce/PRESET)")
    p.add_argument(
        "--threads", type=count_arg(1), default=None, help="cores to use, >= 1 (default: all)"
    )
    p.add_argument(
        "--seed",
        type=count_arg(0, MAX_SEED),
        default=0,
        help=f"base seed in [0, {MAX_SEED}] (default: 0)",
    )
    p.add_argument("--no-run", action="store_true", help="only redraw from saved results")
    p.add_argument("--force", action="store_true", help="rerun even if a saved result matches")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--list", action="store_true", help="list the figures and runs, run nothing")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--cluster",
        choices=["local"],
        default=None,
        help="run the ensembles as a durable sweep on a Dask LocalCluster",
    )
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run them as a durable sweep on a running Dask scheduler",
    )
    p.add_argument(
        "--workers",
        type=count_arg(1, MAX_WORKERS),
        default=2,
        help=f"LocalCluster worker processes, 1 to {MAX_WORKERS} (default: 2)",
    )
    p.set_defaults(func=_run)
    return p


def _run(args: argparse.Namespace) -> int:
    argv = getattr(args, "argv", None)
    command = shlex.join(["shearband", *argv]) if argv else None
    try:
        if args.list:
            ctx = Context(args.preset, Path(args.out or "."), args.seed)
            for t in resolve(args.figures):
                fig = f"Fig. {t.number}" if t.number else t.label
                print(f"{t.name:9s} {t.alias:10s} {fig:10s} {t.caption}")
                for s in t.runs(ctx):
                    c = s.config
                    print(f"    {s.key}: {c.lattice} {c.ly}x{c.lx}, {s.samples} x {s.steps}")
            return 0
        from core.ensemble.sweep import open_client

        resolve(args.figures)  # a bad figure name is refused before a cluster starts
        with open_client(args.cluster, args.scheduler, args.workers) as client:
            reproduce(
                args.figures,
                args.preset,
                args.out,
                seed=args.seed,
                threads=args.threads,
                run=not args.no_run,
                force=args.force,
                progress=not args.quiet,
                command=command,
                log=lambda s: print(s, flush=True),
                client=client,
            )
    except ValueError as e:
        raise SystemExit(f"shearband reproduce: {e}") from None
    return 0
