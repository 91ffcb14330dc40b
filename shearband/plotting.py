"""Figures of an ensemble result in the paper's style (matplotlib: ``shearband[plots]``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core import EnsembleResult
from core.plotting import density_map, pyplot


def _loglog(
    result: EnsembleResult, values: np.ndarray, err: np.ndarray, ylabel: str, path, extra=None
):
    plt = pyplot()
    L = result.config.ly
    t = result.times.astype(float)
    keep = (t > 0) & np.isfinite(values) & (values > 0)
    fig, ax = plt.subplots(figsize=(5.2, 4))
    c = result.config
    yerr = None
    if err is not None:  # keep the lower bar above zero on log axes
        e = np.nan_to_num(err[keep])
        yerr = np.vstack([np.minimum(e, 0.9 * values[keep]), e])
    ax.errorbar(
        t[keep] / L,
        values[keep],
        yerr=yerr,
        marker="o",
        ms=3,
        lw=1,
        capsize=2,
        label=f"{c.lattice} {c.ly}x{c.lx}, {result.samples} samples",
    )
    if extra is not None:
        extra(ax, t[keep] / L)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("t / L")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_result(result: EnsembleResult, outdir: str | Path) -> list[Path]:
    """Draw every figure the result's observables allow; returns the PNG paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    d = result.data
    if "avrho" in d:
        paths.append(
            _loglog(
                result,
                1.0 - result.mean("avrho"),
                result.sem("avrho"),
                r"$1 - \langle\rho\rangle$",
                outdir / "avrho.png",
            )
        )
    if "band_density" in d:
        a, b = result.config.refresh
        mid = 0.5 * (a + b)
        paths.append(
            _loglog(
                result,
                mid - result.mean("band_density"),
                result.sem("band_density"),
                rf"${mid:g} - \rho_{{SB}}$",
                outdir / "band_density.png",
            )
        )
    if "hamming" in d:

        def line(ax, tl):
            ax.plot(tl, 1.0 / (tl + 1.0), "k--", lw=1, label=r"$1/(t/L + 1)$")
            if "hamming_hist" in d:  # the mean over each window of steps: far less noisy
                edges = np.asarray(result.meta["hamming_windows"], float)
                p = result.hamming_distribution()
                mean_d = (p * np.arange(p.shape[-1])).sum(axis=-1) / result.config.lx
                centre = np.sqrt(edges[:-1] * np.maximum(edges[1:] - 1, edges[:-1]))
                centre /= result.config.ly
                ok = np.isfinite(mean_d) & (mean_d > 0)
                ax.plot(
                    centre[ok],
                    mean_d[ok],
                    "s-",
                    color="tab:red",
                    ms=4,
                    lw=1,
                    label="window mean over all steps",
                )

        paths.append(
            _loglog(
                result,
                result.mean("hamming"),
                result.sem("hamming"),
                r"mean Hamming distance $d / L_x$",
                outdir / "hamming.png",
                extra=line,
            )
        )
    if "snapshots" in d and d["snapshots"].shape[0] > 0:
        plt = pyplot()
        snaps, bands = d["snapshots"][0], d["snapshot_bands"][0]
        times = result.meta.get("snapshot_times", [])
        n = snaps.shape[0]
        fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.4), squeeze=False)
        L = result.config.ly
        im = None
        for k in range(n):
            t = times[k] if k < len(times) else "?"
            im = density_map(
                axes[0, k],
                snaps[k],
                bands[k],
                periodic=result.config.boundary == "periodic",
                title=f"t = {t} = {t / L:g} L" if t != "?" else None,
            )
        fig.colorbar(
            im,
            ax=axes[0, :].tolist(),
            orientation="horizontal",
            fraction=0.05,
            label=r"density $\rho$",
        )
        fig.savefig(outdir / "density_map.png", dpi=120)
        plt.close(fig)
        paths.append(outdir / "density_map.png")
    return paths
