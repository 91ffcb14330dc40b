"""The targets of ``shearband reproduce``: one per data figure of the paper (Figs. 3-15, in
order) and two for claims of its text (``lattices``, ``ell``). A target names its runs (a
``runs_*`` builder of its ``fig_*`` module) and its figure (a ``draw_*`` function)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.ensemble import EnsemblePlan, EnsembleResult

from .fig_activity import draw_age, draw_cumshear, runs_age
from .fig_aspect import draw_long, draw_wide, runs_long, runs_wide
from .fig_density import (
    draw_avrho,
    draw_high,
    draw_maps,
    draw_rhosb,
    runs_high,
    runs_maps,
    runs_sizes,
)
from .fig_hamming import draw_disthist, draw_hamming, draw_pdt, runs_disthist, runs_pdt
from .fig_lattices import draw_lattices, runs_lattices
from .fig_localisation import draw_ell, draw_widescale, runs_ell_all
from .fig_roughness import draw_rough, runs_rough
from .runs import Context

#: A figure: from the context and the results of its runs (in the order of ``Target.runs``)
#: to the PNGs it wrote and the numbers it measured (``metrics.json``).
Draw = Callable[[Context, list[EnsembleResult]], tuple[list[Path], dict[str, Any]]]


@dataclass(frozen=True)
class Target:
    """One figure of the paper (or one claim of its text): its runs and how it is drawn."""

    name: str
    number: int | None  # the paper's figure number (None: a claim of the text)
    alias: str
    label: str  # the paper's \label
    caption: str
    runs: Callable[[Context], list[EnsemblePlan]]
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
        "Fig. 10's data rescaled by the crude localisation model, judged on held-out widths.",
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
        "Tests of a localisation length against L_x (paper: ell ~ 30 for L_x >= 30).",
        runs_ell_all,
        draw_ell,
    ),
)


def resolve(names) -> list[Target]:
    """Targets by name (``fig3`` ...), alias (``maps`` ...) or ``all``, in paper order."""
    if not names or "all" in names:
        return list(TARGETS)
    by_name = {t.name: t for t in TARGETS} | {t.alias: t for t in TARGETS}
    bad = [n for n in names if n not in by_name]
    if bad:
        raise ValueError(
            f"unknown figure(s) {bad}; choose from: all, "
            + ", ".join(f"{t.name} ({t.alias})" for t in TARGETS)
        )
    want = {by_name[n].name for n in names}
    return [t for t in TARGETS if t.name in want]


def plan(targets: list[Target], ctx: Context) -> list[EnsemblePlan]:
    """The distinct runs the targets need, in order (a run's name is run once)."""
    seen: dict[str, EnsemblePlan] = {}
    for t in targets:
        for p in t.runs(ctx):
            if p.name in seen and seen[p.name] != p:
                raise RuntimeError(f"two different runs share the name {p.name!r}")
            seen.setdefault(p.name, p)
    return list(seen.values())
