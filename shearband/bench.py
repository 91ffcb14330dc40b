"""``shearband bench``: what each precision and search mode costs and what it buys.

For every mode (``dtype`` x ``search``) against the reference (float64, exact):

- speed: ns per site per step of ``ShearModel.run`` (the public path, one core) at several L;
- (a) the same random stream: the step at which the mode's band first differs from the
  reference band, and the fraction of identical bands in windows of ``t/L``;
- (b) ensembles (independent seeds): the difference of ``avrho``, ``band_density`` and
  ``hamming`` at log-spaced ``t/L``, in units of the combined standard error.

Writes ``bench.json`` (config, seeds, version, command), ``modes.md`` (the table) and
``pareto.png`` (speed against error) into ``--out``.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core import __version__
from core.config import ModelConfig, check_choice, check_whole
from core.ensemble import MAX_SEED as _ENSEMBLE_MAX_SEED
from core.ensemble import run_ensemble
from core.model import ShearModel

#: The seeds of a bench, as offsets from its base seed: the same-stream runs take
#: ``seed + s`` for ``s`` below the preset's stream count (at most ``REFERENCE_OFFSET``), the
#: reference ensemble ``seed + REFERENCE_OFFSET``, every mode's ensemble ``seed + MODE_OFFSET``.
REFERENCE_OFFSET = 1000
MODE_OFFSET = 2000


@dataclass(frozen=True)
class Mode:
    dtype: str
    search: str = "exact"
    window: int = 8
    exact_every: int = 64

    @property
    def name(self) -> str:
        if self.search == "exact":
            return f"{self.dtype}/exact"
        return f"{self.dtype}/window(w={self.window},K={self.exact_every})"

    def config(self, lattice: str, L: int) -> ModelConfig:
        return ModelConfig(
            lattice=lattice,
            lx=L,
            ly=L,
            dtype=self.dtype,
            search=self.search,
            window=self.window,
            exact_every=self.exact_every,
        )


REFERENCE = Mode("float64")
MODES = (
    REFERENCE,
    Mode("float32"),
    Mode("uint16"),
    Mode("uint32"),
    Mode("float64", "window"),
    Mode("float32", "window"),
    Mode("uint16", "window"),
    Mode("float64", "window", window=4, exact_every=16),
)
PRESETS = {
    # sizes for speed; (L, steps/L, seeds) for the same-stream test; (L, t/L, samples) ensembles
    "quick": {"speed_L": (64, 256), "stream": (32, 200, 4), "ensemble": (24, 300, 48)},
    "smoke": {"speed_L": (16,), "stream": (8, 20, 2), "ensemble": (8, 20, 4)},
    "full": {"speed_L": (64, 256, 1024), "stream": (64, 1000, 8), "ensemble": (32, 1000, 200)},
}


def bench_seeds(preset: str, seed: int) -> dict[str, list[int]]:
    """The seeds a bench of ``preset`` from the base ``seed`` runs with (``run_bench``)."""
    return {
        "stream": [seed + s for s in range(PRESETS[preset]["stream"][2])],
        "reference": [seed + REFERENCE_OFFSET],
        "modes": [seed + MODE_OFFSET],
    }


#: The largest base seed: the largest ``seed`` whose bench seeds (``bench_seeds``, of every
#: preset) are all seeds ``core.ensemble.MAX_SEED`` admits (int64).
MAX_BASE_SEED = _ENSEMBLE_MAX_SEED - max(
    s for p in PRESETS for group in bench_seeds(p, 0).values() for s in group
)

#: The old name of ``MAX_BASE_SEED`` (``shearband.bench.MAX_SEED``): the cap of ``--seed``.
MAX_SEED = MAX_BASE_SEED


def speed(mode: Mode, lattice: str, L: int, budget_s: float = 0.5) -> float:
    """ns per site per step of ``ShearModel.run`` from t = 0 (best of three timed runs)."""
    m = ShearModel(mode.config(lattice, L), seed=0)
    m.run(2)  # compile or load the cache
    n = 4
    while True:  # size the run to the budget
        t0 = time.perf_counter()
        m.run(n)
        dt = time.perf_counter() - t0
        if dt > budget_s / 4 or n > 1 << 22:
            break
        n *= 4
    best = dt
    for _ in range(2):
        t0 = time.perf_counter()
        m.run(n)
        best = min(best, time.perf_counter() - t0)
    return best / n / (L * L) * 1e9


def same_stream(mode: Mode, lattice: str, L: int, steps: int, seed: int):
    """(first step whose band differs from the reference's or None, equal-band flags)."""
    ref = ShearModel(REFERENCE.config(lattice, L), seed=seed)
    alt = ShearModel(mode.config(lattice, L), seed=seed)
    equal = np.zeros(steps, bool)
    for t in range(steps):
        equal[t] = np.array_equal(ref.step().band, alt.step().band)
    first = int(np.argmin(equal)) if not equal.all() else None
    return first, equal


def ensemble_z(mode: Mode, ref, lattice: str, L: int, steps: int, samples: int, seed: int):
    """max |z| per observable: (mode - reference) / combined SEM over the recording times."""
    obs = ("avrho", "band_density", "hamming")
    res = run_ensemble(mode.config(lattice, L), steps, samples, seed, obs, times=ref.times)
    out = {}
    for o in obs:
        d = res.mean(o) - ref.mean(o)
        s = np.sqrt(res.sem(o) ** 2 + ref.sem(o) ** 2)
        ok = np.isfinite(d) & (s > 0)
        z = np.abs(d[ok] / s[ok])
        out[o] = {
            "max_abs_z": float(z.max()) if z.size else 0.0,
            "mean_abs_z": float(z.mean()) if z.size else 0.0,
        }
    return out, res


def run_bench(
    preset: str = "quick", lattice: str = "site", seed: int = 0, progress: bool = True, modes=MODES
) -> dict:
    """Measure every mode; the arguments are checked before the first measurement."""
    check_choice(preset, "preset", tuple(PRESETS))
    check_choice(lattice, "lattice", ("site", "tilted"))
    seed = check_whole(seed, "seed", 0, MAX_BASE_SEED)
    p = PRESETS[preset]
    seeds = bench_seeds(preset, seed)
    from tqdm.auto import tqdm

    rows = []
    Ls, Le = p["stream"][0], p["ensemble"][0]
    ref_ens = run_ensemble(
        REFERENCE.config(lattice, Le),
        p["ensemble"][1] * Le,
        p["ensemble"][2],
        seeds["reference"][0],
        ("avrho", "band_density", "hamming"),
    )
    edges = np.array([0, 1, 3, 10, 30, 100, 300, 1000, 3000, 10000]) * Ls
    for mode in tqdm(modes, desc="modes", disable=not progress):
        row = {
            "mode": mode.name,
            "dtype": mode.dtype,
            "search": mode.search,
            "window": mode.window,
            "exact_every": mode.exact_every,
        }
        row["ns_per_site"] = {str(L): speed(mode, lattice, L) for L in p["speed_L"]}
        firsts, fracs = [], []
        for s in seeds["stream"]:
            first, equal = same_stream(mode, lattice, Ls, p["stream"][1] * Ls, s)
            firsts.append(first)
            fracs.append(
                [
                    float(equal[a:b].mean()) if b <= equal.size else float("nan")
                    for a, b in zip(edges[:-1], edges[1:], strict=True)
                ]
            )
        got = [f for f in firsts if f is not None]
        row["first_difference_t_over_L"] = {
            "median": float(np.median(got)) / Ls if got else None,
            "min": float(min(got)) / Ls if got else None,
            "never_in": len(firsts) - len(got),
        }
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            frac = np.nanmean(np.asarray(fracs, float), axis=0)
        row["identical_fraction"] = {
            f"{a // Ls}-{b // Ls}": v
            for a, b, v in zip(edges[:-1], edges[1:], frac, strict=True)
            if np.isfinite(v)
        }
        # the reference against itself with other seeds: the scale of pure noise
        z, _ = ensemble_z(
            mode, ref_ens, lattice, Le, p["ensemble"][1] * Le, p["ensemble"][2], seeds["modes"][0]
        )
        row["ensemble"] = z
        rows.append(row)
    # statistical error per sample: sigma of one sample, so that sem = sigma / sqrt(S)
    sigma = {}
    for o in ("avrho", "band_density", "hamming"):
        sd = ref_ens.sem(o) * np.sqrt(ref_ens.samples)
        sigma[o] = {
            f"{t / Le:g}": float(v)
            for t, v in zip(ref_ens.times, sd, strict=True)
            if t > 0 and np.isfinite(v)
        }
    return {
        "preset": preset,
        "lattice": lattice,
        "seed": seed,
        "sizes": p,
        "modes": rows,
        "sigma_per_sample": sigma,
        "version": __version__,
    }


def table(report: dict) -> str:
    Ls = list(report["modes"][0]["ns_per_site"])
    head = [
        "mode",
        *[f"ns/site L={L}" for L in Ls],
        "first diff (t/L, median)",
        "max|z| avrho",
        "max|z| rho_SB",
        "max|z| hamming",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in report["modes"]:
        fd = r["first_difference_t_over_L"]
        first = "never" if fd["median"] is None else f"{fd['median']:.3g}"
        e = r["ensemble"]
        cells = [
            r["mode"],
            *[f"{r['ns_per_site'][L]:.3f}" for L in Ls],
            first,
            *[f"{e[o]['max_abs_z']:.2f}" for o in ("avrho", "band_density", "hamming")],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def pareto(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    L = list(report["modes"][0]["ns_per_site"])[-1]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for r in report["modes"]:
        x = r["ns_per_site"][L]
        y = max(r["ensemble"][o]["max_abs_z"] for o in r["ensemble"])
        ax.scatter(x, y, s=40, marker="o" if r["search"] == "exact" else "s")
        ax.annotate(r["mode"], (x, y), fontsize=7, xytext=(4, 3), textcoords="offset points")
    ax.axhline(3, color="k", ls="--", lw=0.8)
    ax.text(ax.get_xlim()[0], 3.05, " 3 standard errors", fontsize=7, va="bottom")
    ax.set_xscale("log")
    ax.set_xlabel(f"ns per site per step at L = {L} (one core, ShearModel.run)")
    ax.set_ylabel("max |z| over avrho, rho_SB, hamming and t/L")
    ax.set_title("speed against error of the precision and search modes")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
