"""The paper's data figures (Figs. 3-15), one target per figure: ``shearband reproduce``.

Run it from the command line (``shearband reproduce [FIG ...] --preset quick|paper|tiny
--out OUT``; ``--list`` shows the targets and their runs) or from Python
(``reproduce(["fig4"], "tiny", "out")``). Every target declares the ensembles it needs (an
``EnsemblePlan`` each, named by its key), runs the missing ones (saved under
``OUT/data/<key>/`` with config, seed, version and command, reused while their spec is
unchanged), draws its PNG in the paper's style and measures the numbers the paper states
(``OUT/metrics.json``, ``OUT/summary.md``). docs/reproduction.md compares them with the paper.

Where things are:

- ``presets/`` -- the presets as TOML (``quick``: every target in minutes on two cores;
  ``paper``: the paper's sizes, for a cluster; ``tiny``: a smoke test, its numbers mean
  nothing), loaded and checked by ``presets.load_preset``;
- ``runs`` -- ``Context``, the plans and seeds of runs, the result cache, ``run_as_sweep``;
- ``estimators`` -- the numerical helpers shared by the figures;
- ``localisation`` -- the tests of the localisation length (the crude model judged on
  held-out widths, the scale-free control, the frozen excess, the all-column visited area),
  pure numpy;
- ``fig_density`` (Figs. 3-5, 15), ``fig_hamming`` (6, 12, 13), ``fig_activity`` (7, 8),
  ``fig_aspect`` (9, 10), ``fig_localisation`` (11 and ``ell``), ``fig_roughness`` (14),
  ``fig_lattices`` (site vs tilted vs hierarchical): each holds the run builders
  (``runs_*``) and drawing functions (``draw_*``) of its figures;
- ``targets`` -- the registry ``TARGETS``, ``resolve`` and ``plan``;
- ``report`` -- ``reproduce()``, which runs, draws and writes the metrics and the summary.

Figure numbers are the paper's, in order of appearance (Fig. 1 is the schematic, Fig. 2 the
lattices; neither holds data).
"""

from __future__ import annotations

from . import targets
from .estimators import interp_loglog, loglog_slope, spread
from .presets import PARAMS, PRESETS, load_preset
from .report import reproduce
from .runs import MAX_BASE_SEED, MAX_SEED, Context, cost, run_as_sweep, time_grid
from .targets import TARGETS, Target, plan, resolve

__all__ = [
    "MAX_BASE_SEED",
    "MAX_SEED",
    "PARAMS",
    "PRESETS",
    "TARGETS",
    "Context",
    "Target",
    "cost",
    "interp_loglog",
    "load_preset",
    "loglog_slope",
    "plan",
    "reproduce",
    "resolve",
    "run_as_sweep",
    "spread",
    "targets",
    "time_grid",
]
