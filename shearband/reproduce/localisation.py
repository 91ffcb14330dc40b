"""Tests that could find the localisation length ``ell`` of Sec. IV.D if it existed.

Pure functions on arrays (NumPy only). The input is a set of wide samples of one ``L_x``:
for every width ``L_y`` the raw times ``t`` (steps), the ensemble mean
``g(t) = 1 - <rho>(t)``, its standard error and, where available, the per-sample curves
(for a bootstrap over samples). Four tests, each run on the data and on a control without any
length:

1. **The crude model, fitted on one width and judged on others** (``crude_fit``). The paper's
   model: up to ``t = theta L_y`` the activity is spread evenly (the widths collapse in
   ``t / L_y``); afterwards it is confined to a strip of ``ell`` rows whose density follows
   ``f_ell``, the rest frozen at ``rho_0``:

       1 - <rho>(t) = [(1 - rho_0)(L_y - ell) + ell f_ell(t - theta (L_y - ell))] / L_y,
       1 - rho_0 = f_ell(theta ell).

   *Why held-out widths rather than a parametric f_ell.* A candidate ``ell`` is a simulated
   width; ``f_ell`` is that width's own curve (what the paper uses), and the candidate is
   judged only on the widths ``2 ell`` and ``4 ell`` (``ratios``), never on the width that
   supplied ``f_ell``. Every candidate is therefore tested at the same ratios ``L_y / ell``,
   and its score cannot improve merely because ``ell`` approaches the widest width (the bias
   of interpolating ``f_ell`` from the data and scoring the widths next to it). A parametric
   ``f_ell`` would need a functional form for a densification that decays slower than any
   power law; any misfit of that form would read as an ``ell``-dependence. ``theta`` is
   profiled over a grid that runs from ``0.1`` to ten times the data's last ``t / L_y``
   (beyond the data's edge: onsets later than the data are "no onset seen"), and a fit at
   either end of its grid is flagged. The score is the mean squared normalised residual
   (``chi2`` per point, with the SEMs of both widths); the model is nested (a strip wider
   than the true ``ell`` localises into it, so every larger candidate fits as well), hence
   ``ell`` is the *smallest* candidate with ``chi2 <= chi2_ok`` and an onset inside the data.
   Resolution: the spacing of the simulated widths (with widths doubling, the true length
   lies in ``(ell / 2, ell]``).
2. **The frozen excess** (``frozen_excess``): ``[L2 g2(t) - L1 g1(t)] / (L2 - L1)`` at equal
   raw ``t``. Once both widths exceed ``ell`` it tends to the constant ``1 - rho_0`` (the
   frozen part scales with ``L_y``, the active strip does not), so its late slope
   ``d ln E / d ln t`` tends to 0; without a length it keeps falling.
3. **The visited area** (``visited_fraction``): the fraction of *all* elements refreshed
   between ``t1`` and ``t2`` (an element whose value changed between two snapshots was
   refreshed; a fresh draw equals the old value with probability zero). With a length the
   visited rows per column saturate at ``ell`` and the fraction falls as ``1 / L_y``
   (``area_exponent`` 1); without one it is a fixed fraction of ``L_y`` (exponent 0).
4. **The literal reading** (``literal_intercept``): at equal raw ``t``, fit
   ``L_y g = a L_y + b`` over the widths; the x-intercept ``-b / a`` tends to ``ell`` from below
   if the crude model holds.

The control (``scale_free_control``) gives every width the widest width's curve in
``t / L_y``: no length at all. A length is claimed (``compare_with_control``) only where the
data's bootstrap interval of ``ell`` is disjoint from the control's. ``plant_length`` makes
synthetic data with a known length at the data's own times and SEMs (what the estimator must
find), and ``ell_tests`` runs everything on one ``L_x`` for the ``ell`` target and the
benchmark.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .estimators import interp_loglog, rounded

__all__ = [
    "Width",
    "width_from_samples",
    "width_from_means",
    "resample",
    "scale_free_control",
    "plant_length",
    "crude_fit",
    "bootstrap_ell",
    "compare_with_control",
    "frozen_excess",
    "late_slope",
    "excess_slope",
    "theta_grid",
    "visited_fraction",
    "area_exponent",
    "literal_intercept",
    "extended_curve",
    "ell_tests",
    "AREA_AGES",
    "AREA_RAW_TIMES",
]


# --------------------------------------------------------------------------------------------
# the data: one curve per width
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Width:
    """``g(t) = 1 - <rho>(t)`` of one width ``ly``: raw times ``t`` (steps, strictly increasing,
    all >= 1), mean ``g``, standard error ``sem`` and optionally the per-sample curves
    ``samples`` of shape ``(n, len(t))`` (for the bootstrap)."""

    ly: int
    t: np.ndarray
    g: np.ndarray
    sem: np.ndarray
    samples: np.ndarray | None = None


def _check_curve(ly, t, arrays: dict[str, np.ndarray]) -> tuple[int, np.ndarray]:
    if isinstance(ly, bool) or not isinstance(ly, int | np.integer) or ly < 1:
        raise ValueError(f"ly must be a whole number >= 1, got {ly!r}")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t must be a 1-D array of at least 2 times, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or t[0] < 1 or np.any(np.diff(t) <= 0):
        raise ValueError("t must be finite, >= 1 and strictly increasing (drop t = 0)")
    for name, a in arrays.items():
        if a.shape[-1] != t.size:
            raise ValueError(f"{name} has {a.shape[-1]} times, t has {t.size} (ly = {ly})")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} of width ly = {ly} holds NaN or inf")
    return int(ly), t


def width_from_samples(ly: int, t, per_sample) -> Width:
    """A ``Width`` from per-sample curves ``g_i(t)`` (shape ``(n, len(t))``, ``n >= 2``)."""
    s = np.asarray(per_sample, dtype=float)
    if s.ndim != 2 or s.shape[0] < 2:
        raise ValueError(f"per_sample must have shape (n >= 2, len(t)), got {s.shape}")
    ly, t = _check_curve(ly, t, {"per_sample": s})
    return Width(ly, t, s.mean(axis=0), s.std(axis=0, ddof=1) / math.sqrt(s.shape[0]), s)


def width_from_means(ly: int, t, g, sem) -> Width:
    """A ``Width`` from a mean curve and its standard errors (bootstrap: Gaussian, per point)."""
    g, sem = np.asarray(g, dtype=float), np.asarray(sem, dtype=float)
    ly, t = _check_curve(ly, t, {"g": g, "sem": sem})
    if g.ndim != 1 or sem.ndim != 1:
        raise ValueError("g and sem must be 1-D")
    if np.any(sem < 0):
        raise ValueError("sem must be >= 0")
    return Width(ly, t, g, sem)


def _sorted(widths: Sequence[Width]) -> list[Width]:
    ws = sorted(widths, key=lambda w: w.ly)
    if not ws:
        raise ValueError("no widths given")
    lys = [w.ly for w in ws]
    if len(set(lys)) != len(lys):
        raise ValueError(f"widths must be distinct, got {lys}")
    return ws


def resample(widths: Sequence[Width], rng: np.random.Generator) -> list[Width]:
    """One bootstrap replicate: samples redrawn with replacement within every width (or, for a
    width without per-sample curves, ``g + sem * N(0, 1)`` independently per point)."""
    out = []
    for w in widths:
        if w.samples is not None:
            s = w.samples[rng.integers(0, w.samples.shape[0], w.samples.shape[0])]
            out.append(width_from_samples(w.ly, w.t, s))
        else:
            out.append(replace(w, g=w.g + w.sem * rng.standard_normal(w.g.size)))
    return out


def _interp(x: np.ndarray, y: np.ndarray, xq) -> np.ndarray:
    """Linear interpolation in ``log x``; NaN outside ``[x[0], x[-1]]``."""
    xq = np.asarray(xq, dtype=float)
    v = np.interp(np.log(np.maximum(xq, 1e-300)), np.log(x), y)
    return np.where((xq >= x[0]) & (xq <= x[-1]), v, np.nan)


def scale_free_control(widths: Sequence[Width]) -> list[Width]:
    """The control without a length: every width follows the widest width's curve in
    ``t / L_y``, ``g_L(t) = g_W(t W / L)``, on its own times (those inside the widest width's
    range of ``t / L_y``), with its own SEMs. The per-sample curves are the widest width's
    samples mapped the same way, so a bootstrap of the control redraws those."""
    ws = _sorted(widths)
    top = ws[-1]
    out = []
    for w in ws:
        tq = w.t * top.ly / w.ly
        keep = (tq >= top.t[0]) & (tq <= top.t[-1])
        if keep.sum() < 2:
            raise ValueError(
                f"width {w.ly} shares fewer than 2 times t/L_y with the widest width {top.ly}"
            )
        t = w.t[keep]
        g = interp_loglog(top.t, top.g, tq[keep])
        sem = w.sem[keep]
        samples = None
        if top.samples is not None:
            samples = np.array([interp_loglog(top.t, s, tq[keep]) for s in top.samples])
            if not np.all(np.isfinite(samples)):
                samples = None
        out.append(Width(w.ly, t, g, sem, samples))
    return out


def plant_length(
    widths: Sequence[Width],
    G: Callable[[np.ndarray], np.ndarray],
    ell: int,
    theta: float,
    rng: np.random.Generator | None = None,
) -> list[Width]:
    """Synthetic data obeying the crude model with a planted length ``ell`` (a width of the
    set), on the times and SEMs of ``widths``: widths ``<= ell`` follow ``G(t / L_y)`` (no
    confinement inside them), wider ones ``G(t / L_y)`` up to ``theta L_y`` and then the model
    with ``f_ell(t) = G(t / ell)``. With ``rng``, Gaussian noise of the SEMs is added."""
    ws = _sorted(widths)
    if ell not in [w.ly for w in ws]:
        raise ValueError(f"ell = {ell} must be one of the widths {[w.ly for w in ws]}")
    if not theta > 0:
        raise ValueError(f"theta must be > 0, got {theta}")
    c = float(G(np.array([theta]))[0])
    out = []
    for w in ws:
        g = np.asarray(G(w.t / w.ly), dtype=float)
        if w.ly > ell:
            late = w.t >= theta * w.ly
            tau = w.t[late] - theta * (w.ly - ell)
            g = g.copy()
            g[late] = c * (1 - ell / w.ly) + ell / w.ly * G(tau / ell)
        if rng is not None:
            g = g + w.sem * rng.standard_normal(g.size)
        out.append(Width(w.ly, w.t, g, w.sem))
    return out


# --------------------------------------------------------------------------------------------
# 1. the crude model, f_ell from one width, judged on the widths 2 ell and 4 ell
# --------------------------------------------------------------------------------------------


def _predict(src: Width, ly: int, theta: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The crude model's ``g`` of width ``ly`` at times ``t`` with ``ell = src.ly``, and the
    variance that the source curve's noise adds to it."""
    ell = src.ly
    early = t < theta * ly
    te = t * ell / ly
    tl = np.maximum(t - theta * (ly - ell), 1e-300)  # masked below where not late
    c = interp_loglog(src.t, src.g, [theta * ell])[0]
    var_c = _interp(src.t, src.sem, [theta * ell])[0] ** 2
    r = ell / ly
    pe = interp_loglog(src.t, src.g, te)
    pl = c * (1 - r) + r * interp_loglog(src.t, src.g, tl)
    ve = _interp(src.t, src.sem, te) ** 2
    vl = r**2 * _interp(src.t, src.sem, tl) ** 2 + (1 - r) ** 2 * var_c
    return np.where(early, pe, pl), np.where(early, ve, vl)


def _chi2(src: Width, targets: list[Width], theta: float, s_min: float) -> tuple[float, int]:
    per, n_all = [], 0
    for w in targets:
        m = w.t >= s_min * w.ly
        p, v = _predict(src, w.ly, theta, w.t[m])
        var = w.sem[m] ** 2 + v
        ok = np.isfinite(p) & np.isfinite(var) & (var > 0)
        if ok.sum() < 5:
            return float("nan"), 0
        per.append(float(np.mean((p[ok] - w.g[m][ok]) ** 2 / var[ok])))
        n_all += int(ok.sum())
    return float(np.mean(per)), n_all


def _golden(f: Callable[[float], float], lo: float, hi: float, iters: int = 24) -> float:
    """The minimiser of ``f`` on ``[lo, hi]`` by golden-section search (``f`` unimodal)."""
    r = (math.sqrt(5) - 1) / 2
    a, b = lo, hi
    c, d = b - r * (b - a), a + r * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iters):
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - r * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + r * (b - a)
            fd = f(d)
    return c if fc <= fd else d


def _fit_candidate(
    src: Width, targets: list[Width], grid: np.ndarray, s_min: float, chi2_ok: float
) -> dict[str, Any] | None:
    """The best ``theta`` for ``ell = src.ly`` (grid, then golden-section refinement between
    the grid's neighbours of the best point) and the verdict on this candidate."""
    chis = np.array([_chi2(src, targets, th, s_min)[0] for th in grid])
    if not np.any(np.isfinite(chis)):
        return None
    k = int(np.nanargmin(chis))
    lo, hi = math.log(grid[max(k - 1, 0)]), math.log(grid[min(k + 1, grid.size - 1)])

    def f(u: float) -> float:
        v = _chi2(src, targets, math.exp(u), s_min)[0]
        return v if math.isfinite(v) else math.inf

    u = _golden(f, lo, hi)
    th, chi = (math.exp(u), f(u)) if f(u) < chis[k] else (float(grid[k]), float(chis[k]))
    # onsets after the last time of every held-out width all give the pure t/L_y collapse
    no_onset = float(chis[-1])
    c = float(interp_loglog(src.t, src.g, [th * src.ly])[0])
    onset = any(th * w.ly < w.t[-1] for w in targets)
    fits = chi <= chi2_ok
    return {
        "ell": src.ly,
        "theta": th,
        "rho0": 1.0 - c,
        "chi2": chi,
        "chi2_no_onset": no_onset,
        "points": _chi2(src, targets, th, s_min)[1],
        "theta_at_edge": k in (0, grid.size - 1),
        "onset_in_data": onset,
        "fits": bool(fits),
        # the length is needed: the model fits with an onset inside the data, the collapse
        # (no onset) does not
        "needs_onset": bool(fits and onset and no_onset > chi2_ok),
    }


def theta_grid(widths: Sequence[Width], per_decade: int = 8) -> np.ndarray:
    """``theta`` from 0.1 to ten times the largest ``t / L_y`` of the data (log-spaced)."""
    top = max(float(w.t[-1] / w.ly) for w in widths)
    hi = 10.0 * top
    n = max(2, int(math.ceil(per_decade * math.log10(hi / 0.1))) + 1)
    return np.exp(np.linspace(math.log(0.1), math.log(hi), n))


def crude_fit(
    widths: Sequence[Width],
    ratios: Sequence[int] = (2, 4),
    s_min: float = 1.0,
    chi2_ok: float = 2.0,
    thetas: np.ndarray | None = None,
) -> dict[str, Any]:
    """Fit the crude model with ``f_ell`` from width ``ell`` and judge it on ``ratios * ell``.

    Parameters
    ----------
    widths : the data, one ``Width`` per ``L_y``.
    ratios : the held-out widths of a candidate ``ell``, as multiples of it (all must exist).
    s_min : only times ``t >= s_min L_y`` of a held-out width are scored.
    chi2_ok : a candidate fits when its mean squared normalised residual is at most this.
    thetas : the grid of ``theta`` (default ``theta_grid(widths)``, beyond the data's edge).

    Returns
    -------
    dict with ``candidates`` (per ``ell``: best ``theta``, ``chi2``, points scored,
    ``chi2_no_onset`` (the pure ``t / L_y`` collapse), ``theta_at_edge``, ``onset_in_data``:
    whether ``theta L_y`` precedes the last time of a held-out width, ``fits``,
    ``needs_onset``: it fits and the collapse does not), ``ell`` (the smallest candidate that
    needs its onset, or ``None``), its ``theta`` and ``rho0``, and ``length_found``.
    """
    ws = _sorted(widths)
    if not ratios or any(int(r) != r or r < 2 for r in ratios):
        raise ValueError(f"ratios must be whole numbers >= 2, got {ratios!r}")
    if not chi2_ok > 0:
        raise ValueError(f"chi2_ok must be > 0, got {chi2_ok}")
    by_ly = {w.ly: w for w in ws}
    grid = theta_grid(ws) if thetas is None else np.asarray(thetas, dtype=float)
    if grid.ndim != 1 or grid.size < 2 or np.any(grid <= 0):
        raise ValueError("thetas must be a 1-D grid of at least 2 positive values")
    cands = []
    for src in ws:
        tl = [by_ly.get(int(r) * src.ly) for r in ratios]
        if any(w is None for w in tl):
            continue
        cands.append(_fit_candidate(src, tl, grid, s_min, chi2_ok))
    if not cands:
        raise ValueError(
            f"no width has all of its held-out widths {list(ratios)} x ell in {sorted(by_ly)}"
        )
    cands = [c for c in cands if c is not None]
    if not cands:
        raise ValueError(
            f"too few times t >= {s_min:g} L_y on the held-out widths to score any candidate"
        )
    hit = next((c for c in cands if c["needs_onset"]), None)
    fits = [c for c in cands if c["fits"]]
    return {
        "candidates": cands,
        "ell": None if hit is None else hit["ell"],
        "theta": None if hit is None else hit["theta"],
        "rho0": None if hit is None else hit["rho0"],
        "length_found": hit is not None,
        "smallest_fitting": fits[0]["ell"] if fits else None,
        "theta_grid": [float(grid[0]), float(grid[-1]), int(grid.size)],
        "ratios": [int(r) for r in ratios],
        "chi2_ok": chi2_ok,
    }


def bootstrap_ell(
    widths: Sequence[Width], n_boot: int = 200, seed: int = 0, **fit_kw
) -> dict[str, Any]:
    """``crude_fit`` on ``n_boot`` bootstrap replicates: the fraction that find a length and the
    5 / 50 / 95 % quantiles of ``ell`` (``inf`` where a replicate finds none).

    A replicate deviates from the data by one more dose of the sampling noise, so the
    expected ``chi2`` of an exact model is 2 in a replicate instead of 1: the replicates are
    judged with ``chi2_ok + 1``.
    """
    if isinstance(n_boot, bool) or not isinstance(n_boot, int) or n_boot < 1:
        raise ValueError(f"n_boot must be a whole number >= 1, got {n_boot!r}")
    kw = dict(fit_kw)
    kw["chi2_ok"] = kw.get("chi2_ok", 2.0) + 1.0
    rng = np.random.default_rng(seed)
    ells = []
    for _ in range(n_boot):
        f = crude_fit(resample(widths, rng), **kw)
        ells.append(math.inf if f["ell"] is None else float(f["ell"]))
    a = np.array(ells)
    q = np.quantile(a, [0.05, 0.5, 0.95], method="inverted_cdf")
    return {
        "n_boot": n_boot,
        "found_fraction": float(np.mean(np.isfinite(a))),
        "ell_q05_q50_q95": [float(v) for v in q],
    }


def compare_with_control(
    widths: Sequence[Width], n_boot: int = 200, seed: int = 0, **fit_kw
) -> dict[str, Any]:
    """The crude fit on the data and on ``scale_free_control(widths)``, restricted to the same
    times, each with its bootstrap. A length is claimed only if the data find one in at least
    95 % of the replicates and their 5-95 % interval of ``ell`` is disjoint from the control's."""
    ctrl = scale_free_control(widths)
    t_of = {w.ly: w.t for w in ctrl}
    data = []
    for w in _sorted(widths):
        keep = np.isin(w.t, t_of[w.ly])
        s = None if w.samples is None else w.samples[:, keep]
        data.append(Width(w.ly, w.t[keep], w.g[keep], w.sem[keep], s))
    out = {}
    for name, ws in (("data", data), ("control", ctrl)):
        out[name] = {
            "fit": crude_fit(ws, **fit_kw),
            "bootstrap": bootstrap_ell(ws, n_boot, seed, **fit_kw),
        }
    d, c = out["data"]["bootstrap"], out["control"]["bootstrap"]
    dq, cq = d["ell_q05_q50_q95"], c["ell_q05_q50_q95"]
    disjoint = dq[2] < cq[0] or dq[0] > cq[2]
    out["claim_length"] = bool(d["found_fraction"] >= 0.95 and disjoint)
    out["t_over_ly_max"] = float(max(w.t[-1] / w.ly for w in ctrl))
    return out


# --------------------------------------------------------------------------------------------
# 2. the frozen excess
# --------------------------------------------------------------------------------------------


def frozen_excess(w1: Width, w2: Width) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``E(t) = [L2 g2(t) - L1 g1(t)] / (L2 - L1)`` at equal raw ``t``.

    Evaluated at the narrower width's times inside the wider one's range (the wider width's
    curve and SEM interpolated in log-log between its recording times).

    Returns ``(t, E, sem)``; ``sem`` combines both widths' standard errors (independent
    ensembles). ``E -> 1 - rho_0`` (constant) once both widths exceed ``ell``.
    """
    if w1.ly == w2.ly:
        raise ValueError(f"the two widths must differ, got {w1.ly} twice")
    if w1.ly > w2.ly:
        w1, w2 = w2, w1
    m = (w1.t >= w2.t[0]) & (w1.t <= w2.t[-1])
    if m.sum() < 2:
        raise ValueError(f"widths {w1.ly} and {w2.ly} share fewer than 2 recording times")
    t = w1.t[m]
    g2, s2 = interp_loglog(w2.t, w2.g, t), _interp(w2.t, w2.sem, t)
    d = w2.ly - w1.ly
    e = (w2.ly * g2 - w1.ly * w1.g[m]) / d
    se = np.hypot(w2.ly * s2, w1.ly * w1.sem[m]) / d
    return t, e, se


def late_slope(t, y, t_lo: float, t_hi: float) -> float:
    """Least-squares slope of ``ln y`` against ``ln t`` over ``t_lo <= t <= t_hi`` (``y > 0``
    only); NaN with fewer than 3 such points."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    m = (t >= t_lo) & (t <= t_hi) & (y > 0) & np.isfinite(y)
    if m.sum() < 3:
        return float("nan")
    return float(np.polyfit(np.log(t[m]), np.log(y[m]), 1)[0])


def excess_slope(
    w1: Width, w2: Width, t_lo: float, t_hi: float, n_boot: int = 200, seed: int = 0
) -> dict[str, Any]:
    """``late_slope`` of the frozen excess of two widths, with its bootstrap error."""
    t, e, _ = frozen_excess(w1, w2)
    rng = np.random.default_rng(seed)
    boots = []
    for _ in range(n_boot):
        b1, b2 = resample([w1, w2], rng)
        boots.append(late_slope(*frozen_excess(b1, b2)[:2], t_lo, t_hi))
    b = np.array(boots)
    b = b[np.isfinite(b)]
    return {
        "slope": late_slope(t, e, t_lo, t_hi),
        "slope_err": float(b.std(ddof=1)) if b.size > 1 else float("nan"),
        "t_range": [float(t_lo), float(t_hi)],
    }


# --------------------------------------------------------------------------------------------
# 3. the visited area, from snapshots
# --------------------------------------------------------------------------------------------


def visited_fraction(snapshots, snapshot_times, t1: int, t2: int) -> np.ndarray:
    """The fraction of all elements refreshed during ``(t1, t2]``, per sample.

    ``snapshots`` has shape ``(samples, len(snapshot_times), Ly, Lx)`` (the ``snapshots``
    observable); ``t1 < t2`` must both be snapshot times. An element counts as refreshed when
    its value differs between the two snapshots (a fresh ``U[a, b]`` draw repeats the old value
    with probability zero), on every column.
    """
    s = np.asarray(snapshots)
    st = [int(v) for v in np.asarray(snapshot_times).ravel()]
    if s.ndim != 4 or s.shape[1] != len(st):
        raise ValueError(
            f"snapshots must have shape (samples, {len(st)} times, Ly, Lx), got {s.shape}"
        )
    if not t1 < t2:
        raise ValueError(f"need t1 < t2, got {t1}, {t2}")
    for v in (t1, t2):
        if v not in st:
            raise ValueError(f"t = {v} is not a snapshot time ({st})")
    a, b = s[:, st.index(t1)], s[:, st.index(t2)]
    return (a != b).mean(axis=(1, 2))


def area_exponent(lys, fractions: Sequence[np.ndarray], n_boot: int = 200, seed: int = 0):
    """``beta`` of ``fraction ~ L_y^-beta`` (least squares in log-log over the widths), with a
    bootstrap over the samples of each width: 0 when the visited area scales with ``L_y``, 1
    when it saturates at a fixed number of rows."""
    lys = np.asarray(lys, dtype=float)
    if lys.size < 2 or lys.size != len(fractions):
        raise ValueError("need one array of fractions per width, and at least 2 widths")
    fr = [np.asarray(f, dtype=float) for f in fractions]
    if any(f.size < 1 or np.any(f <= 0) for f in fr):
        raise ValueError("every width needs at least one sample with a visited fraction > 0")

    def beta(means):
        return -float(np.polyfit(np.log(lys), np.log(means), 1)[0])

    rng = np.random.default_rng(seed)
    boots = [beta([f[rng.integers(0, f.size, f.size)].mean() for f in fr]) for _ in range(n_boot)]
    return {"beta": beta([f.mean() for f in fr]), "beta_err": float(np.std(boots, ddof=1))}


# --------------------------------------------------------------------------------------------
# 4. the literal reading
# --------------------------------------------------------------------------------------------


def literal_intercept(widths: Sequence[Width], t: float) -> float:
    """The x-intercept ``ell_0 = -b / a`` of ``L_y g_L(t) = a L_y + b`` fitted over the widths
    at one raw time ``t`` (log-log interpolated on each width's times); NaN if ``t`` lies
    outside some width's range or ``a <= 0``."""
    ws = _sorted(widths)
    if len(ws) < 2:
        raise ValueError("need at least 2 widths")
    lys = np.array([w.ly for w in ws], dtype=float)
    y = np.array([w.ly * interp_loglog(w.t, w.g, [t])[0] for w in ws])
    if not np.all(np.isfinite(y)):
        return float("nan")
    a, b = np.polyfit(lys, y, 1)
    return float(-b / a) if a > 0 else float("nan")


# --------------------------------------------------------------------------------------------
# all four tests on one L_x
# --------------------------------------------------------------------------------------------

#: the ages ``t / L_y`` at which the visited area is compared between widths
AREA_AGES = (1, 10, 100, 1000, 10_000, 100_000)


def extended_curve(top: Width) -> Callable[[np.ndarray], np.ndarray]:
    """``G(s)``: the curve of ``top`` against ``s = t / L_y``, continued beyond its last time
    by the power law of its last decade (to plant a length at the data's own times)."""
    s = top.t / top.ly
    slope = late_slope(s, top.g, s[-1] / 10, s[-1])
    if not math.isfinite(slope):
        raise ValueError(f"width {top.ly} has no positive g over its last decade")

    def G(q):
        q = np.asarray(q, dtype=float)
        inside = np.exp(np.interp(np.log(np.clip(q, s[0], s[-1])), np.log(s), np.log(top.g)))
        return np.where(q > s[-1], top.g[-1] * (q / s[-1]) ** slope, inside)

    return G


def _summary(fit: dict[str, Any]) -> dict[str, Any]:
    keys = ("ell", "theta", "rho0", "chi2", "chi2_no_onset", "points")
    flags = ("theta_at_edge", "onset_in_data", "fits", "needs_onset")
    return {
        "ell": fit["ell"],
        "theta": rounded(fit["theta"]),
        "length_found": fit["length_found"],
        "best_chi2": rounded(min(c["chi2"] for c in fit["candidates"])),
        "candidates": [
            {k: rounded(c[k]) for k in keys} | {k: c[k] for k in flags} for c in fit["candidates"]
        ],
    }


def _decimated(t: np.ndarray, per_decade: int = 5) -> np.ndarray:
    k = np.unique(np.rint(per_decade * np.log10(t)), return_index=True)[1]
    return np.unique(np.concatenate([k, [t.size - 1]]))


def _area_row(snapshots, scale: int, t1: int, t2: int, n_boot: int, seed: int):
    """The visited fraction between ``t1 L_y^scale`` and ``t2 L_y^scale`` (``scale`` 1: ages,
    0: raw steps) of every width that has both snapshots, and ``beta`` over them (two widths
    or more; ``widths`` says how many); None with fewer than two widths."""
    lys, fr = [], []
    for ly in sorted(snapshots):
        snaps, st = snapshots[ly]
        st = [int(v) for v in st]
        a, b = t1 * ly**scale, t2 * ly**scale
        if a in st and b in st:
            lys.append(ly)
            fr.append(visited_fraction(snaps, st, a, b))
    if len(lys) < 2:
        return None
    row = {
        "Ly": lys,
        "fraction": [rounded(f.mean()) for f in fr],
        "fraction_sem": [
            rounded(f.std(ddof=1) / math.sqrt(f.size)) if f.size > 1 else None for f in fr
        ],
        "rows_per_column": [rounded(f.mean() * ly) for f, ly in zip(fr, lys, strict=True)],
        "rows_per_column_sem": [
            rounded(f.std(ddof=1) / math.sqrt(f.size) * ly) if f.size > 1 else None
            for f, ly in zip(fr, lys, strict=True)
        ],
        "widths": len(lys),
    }
    if all(np.all(f > 0) for f in fr):
        b = area_exponent(lys, fr, n_boot=n_boot, seed=seed)
        row |= {"beta": rounded(b["beta"]), "beta_err": rounded(b["beta_err"])}
    return row


#: raw times (steps) of the visited-area test in raw time: windows from each to the next
#: one and to ten times it, the same for every width
AREA_RAW_TIMES = tuple(int(m * 10**k) for k in range(2, 8) for m in (1, 3))


def _area_tests(
    snapshots: dict[int, tuple[np.ndarray, Sequence[int]]], n_boot: int, seed: int
) -> dict[str, Any]:
    """The visited area between ages ``theta L_y`` and ``s L_y`` (``theta{a}_to_s{b}``), and in
    raw time between ``T1`` and ``T2`` steps (``raw{T1}_to_{T2}``), the same for every width:
    a band that localises and relocates at a fixed rate per raw step visits a number of rows
    independent of ``L_y`` there (``beta`` = 1), which windows in ``t / L_y`` (longer in raw
    time for wider widths) would hide."""
    out: dict[str, Any] = {}
    for th in AREA_AGES:
        for s_end in AREA_AGES:
            if s_end <= th:
                continue
            row = _area_row(snapshots, 1, th, s_end, n_boot, seed)
            if row is not None:
                out[f"theta{th}_to_s{s_end}"] = row
    raw = AREA_RAW_TIMES
    for i, t1 in enumerate(raw):
        for t2 in raw[i + 1 :]:
            if t2 not in (raw[i + 1], 10 * t1):
                continue
            row = _area_row(snapshots, 0, t1, t2, n_boot, seed)
            if row is not None:
                out[f"raw{t1}_to_{t2}"] = row
    return out


def _crude_tests(ws: list[Width], n_boot: int, seed: int) -> dict[str, Any]:
    fit = crude_fit(ws)
    out: dict[str, Any] = {"crude_fit": _summary(fit) | {"theta_grid": rounded(fit["theta_grid"])}}
    windows = {}
    for k in range(3, len(ws) + 1):
        try:
            f = crude_fit(ws[:k])
        except ValueError:  # too few widths for the held-out ratios
            continue
        windows[str(ws[k - 1].ly)] = {
            "ell": f["ell"],
            "best_chi2": rounded(min(c["chi2"] for c in f["candidates"])),
        }
    out["crude_fit_by_window"] = windows
    cmp = compare_with_control(ws, n_boot=n_boot, seed=seed)
    out["with_control"] = {
        "t_over_Ly_max": rounded(cmp["t_over_ly_max"]),
        "claim_length": cmp["claim_length"],
    }
    for name in ("data", "control"):
        b = cmp[name]["bootstrap"]
        # a quantile without a length (inf) is None
        b = b | {"ell_q05_q50_q95": rounded(b["ell_q05_q50_q95"])}
        out["with_control"][name] = _summary(cmp[name]["fit"]) | {"bootstrap": b}
    G = extended_curve(ws[-1])
    rng = np.random.default_rng(seed)
    planted = {}
    for c in fit["candidates"]:
        for theta in (3.0, 30.0):
            f = crude_fit(plant_length(ws, G, c["ell"], theta, rng))
            planted[f"ell{c['ell']}_theta{theta:g}"] = {
                "found": f["ell"],
                "theta": rounded(f["theta"]),
            }
    out["planted_at_data_sems"] = planted
    return out


def _excess_tests(ws: list[Width], n_boot: int, seed: int) -> dict[str, Any]:
    ex = {}
    for k, (w1, w2) in enumerate(zip(ws[:-1], ws[1:], strict=True)):
        t, e, se = frozen_excess(w1, w2)
        sl = excess_slope(w1, w2, t[-1] / 10, t[-1], n_boot=n_boot, seed=seed + k)
        at = {
            f"{tq:.0e}": rounded([np.interp(math.log(tq), np.log(t), v) for v in (e, se)])
            for tq in (1e3, 1e4, 1e5, 1e6)
            if t[0] <= tq <= t[-1]
        }
        i = _decimated(t)
        ex[f"{w1.ly}/{w2.ly}"] = {
            "E_at_t_[value,sem]": at,
            "late_slope": rounded(sl["slope"]),
            "late_slope_err": rounded(sl["slope_err"]),
            "slope_t_range": rounded(sl["t_range"]),
            "curve": {"t": rounded(t[i]), "E": rounded(e[i]), "sem": rounded(se[i])},
        }
    return ex


def ell_tests(
    widths: Sequence[Width],
    snapshots: dict[int, tuple[np.ndarray, Sequence[int]]] | None = None,
    n_boot: int = 50,
    seed: int = 0,
) -> dict[str, Any]:
    """Every test of this module on the widths of one ``L_x`` (JSON-ready, rounded).

    ``snapshots`` maps a width to ``(snapshots, snapshot_times)`` of its ensemble (for the
    visited area at the ages ``AREA_AGES``; omitted: no area test). Returns the crude fit
    (``crude_fit``: all widths; ``crude_fit_by_window``: the widths up to each ``L_y``),
    ``with_control`` (``compare_with_control``), ``planted_at_data_sems`` (a length planted
    at each candidate with ``theta`` = 3 and 30, on the data's times and SEMs: what the
    estimator finds), ``frozen_excess`` of neighbouring widths (values at decades of ``t``,
    late slope over the last decade with its bootstrap error, a decimated curve),
    ``literal_intercept`` (data and control) and ``visited_area``.
    """
    ws = _sorted(widths)
    out: dict[str, Any] = {
        "Ly": [w.ly for w in ws],
        "t_over_Ly_max": [rounded(w.t[-1] / w.ly) for w in ws],
        "samples": [None if w.samples is None else int(w.samples.shape[0]) for w in ws],
    }
    try:
        out |= _crude_tests(ws, n_boot, seed)
    except ValueError as e:  # too few widths or times for the held-out ratios
        out["crude_fit"] = {"error": str(e)}
    out["frozen_excess"] = _excess_tests(ws, n_boot, seed)
    try:
        ctrl = scale_free_control(ws)
        out["literal_intercept"] = {
            f"{tq:.0e}": {
                "data": rounded(literal_intercept(ws, tq)),
                "control": rounded(literal_intercept(ctrl, tq)),
            }
            for tq in (1e3, 1e4, 1e5)
        }
    except ValueError as e:
        out["literal_intercept"] = {"error": str(e)}
    if snapshots:
        out["visited_area"] = _area_tests(snapshots, n_boot, seed)
    return out
