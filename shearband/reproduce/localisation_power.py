"""How much the localisation tests of ``localisation`` can tell: power, a control that can
fail, and comparisons at equal age.

``localisation`` plants a length in the crude model's exact form and compares the data with
a perfectly collapsed copy of the widest width. Both say that the code is right, not what the
test would find in data like the real ones. This module builds synthetic data that *look like
the data*, and passes them through the same estimator (``localisation.crude_fit``):

- **The data's own noise and sample structure.** Every synthetic width has the data's times
  and number of samples, and per-sample curves ``mean(t) + e_i r_{p(i)}(t)``, where ``r`` are
  the data's per-sample residuals about their mean (correlated in time as the data are),
  ``p`` a random permutation and ``e_i`` random signs: a fresh draw with the data's
  covariance.
- **The data's own non-collapse** (``noncollapse``). Before any onset, the widths collapse in
  ``t / L_y`` only approximately; the per-doubling departure ``delta`` is measured as
  ``g_{2L}(2 L s) / g_L(L s) - 1`` over windows of the age ``s = t / L_y``. A synthetic mean
  is ``G(t / L_y) (1 + delta)^log2(L_y / L_top)``, with ``G`` the master curve of the data
  (``master_curve``: each age taken from the widest width that reached it, the non-collapse
  divided out, and continued as a power law past the oldest age).
- **Smeared onsets.** With a planted length ``ell``, every sample of a width ``L_y > ell`` has
  its own onset ``theta_i = theta exp(smear z_i)``, after which it follows the crude model
  with ``f_ell`` the synthetic width ``ell``'s curve.

``power`` plants lengths at the size of the measured non-collapse (and a scan of sizes) and
counts how often ``crude_fit`` finds them; ``control`` draws scale-free data (no length) with
the measured non-collapse, and gives the distribution of the estimator's best ``chi2``, its
false lengths, and the literal intercepts at every time where they are quoted. If the data's
``chi2`` lies inside the control's distribution, the ``chi2`` cannot tell a length with
imperfect collapse from no length; if the power at the measured non-collapse is low, the test
cannot answer "no". ``excess_at_equal_age`` compares frozen-excess slopes of all pairs over
the same window of age ``t / L_2``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from . import localisation as loc
from .estimators import interp_loglog, rounded

__all__ = [
    "residuals",
    "noncollapse",
    "master_curve",
    "profile",
    "synthetic",
    "power",
    "control",
    "excess_at_equal_age",
    "excess_control",
    "checks",
    "NONCOLLAPSE_WINDOWS",
    "POWER_DELTAS",
    "EQUAL_AGES",
    "LITERAL_TIMES",
]

#: windows of the age ``t / L_y`` (of the narrower width) where the non-collapse is measured;
#: the first one, before any onset the crude model could use, sizes the planted departures
NONCOLLAPSE_WINDOWS = ((1.0, 10.0), (10.0, 100.0), (100.0, 1000.0))


def _widths(widths: Sequence[loc.Width]) -> list[loc.Width]:
    ws = sorted(widths, key=lambda w: w.ly)
    if len(ws) < 2:
        raise ValueError("need at least 2 widths")
    if any(w.samples is None or w.samples.shape[0] < 2 for w in ws):
        raise ValueError("every width needs its per-sample curves (at least 2 samples)")
    return ws


def residuals(w: loc.Width) -> np.ndarray:
    """The per-sample deviations from the mean curve, shape ``(n, len(t))``."""
    if w.samples is None:
        raise ValueError(f"width {w.ly} has no per-sample curves")
    return w.samples - w.samples.mean(axis=0)


# --------------------------------------------------------------------------------------------
# the non-collapse before any onset
# --------------------------------------------------------------------------------------------


def _pair_departure(w1: loc.Width, w2: loc.Width, lo: float, hi: float) -> float:
    """``mean log[g_2(s L_2) / g_1(s L_1)] / log2(L_2 / L_1)`` over ages ``lo <= s <= hi`` (of
    width 1's times inside width 2's range); NaN with fewer than 3 such ages."""
    s = w1.t / w1.ly
    m = (s >= lo) & (s <= hi)
    t2 = s[m] * w2.ly
    g2 = interp_loglog(w2.t, w2.g, t2)
    ok = np.isfinite(g2) & (w1.g[m] > 0)
    if ok.sum() < 3:
        return float("nan")
    return float(np.mean(np.log(g2[ok] / w1.g[m][ok])) / math.log2(w2.ly / w1.ly))


def noncollapse(
    widths: Sequence[loc.Width],
    windows: Sequence[tuple[float, float]] = NONCOLLAPSE_WINDOWS,
    n_boot: int = 100,
    seed: int = 0,
) -> dict[str, Any]:
    """The per-doubling departure from the ``t / L_y`` collapse, ``delta = g_{2L}(2L s) /
    g_L(L s) - 1``, of every pair of neighbouring widths and age window, with bootstrap errors
    (samples redrawn within each width), and its inverse-variance mean over the pairs.

    Returns ``{"pairs": {"L1/L2": {"a-b": [delta, err]}}, "mean": {"a-b": [delta, err]}}``
    (``None`` where a window has too few ages)."""
    ws = _widths(widths)
    rng = np.random.default_rng(seed)
    keys = [f"{a:g}-{b:g}" for a, b in windows]
    pairs: dict[str, dict[str, Any]] = {}
    per: dict[str, list[tuple[float, float]]] = {k: [] for k in keys}
    for w1, w2 in zip(ws[:-1], ws[1:], strict=True):
        row = {}
        for k, (a, b) in zip(keys, windows, strict=True):
            d = _pair_departure(w1, w2, a, b)
            if not math.isfinite(d):
                row[k] = None
                continue
            boots = []
            for _ in range(n_boot):
                b1, b2 = loc.resample([w1, w2], rng)
                boots.append(_pair_departure(b1, b2, a, b))
            bb = np.array(boots)
            err = float(np.nanstd(bb, ddof=1))
            row[k] = [math.expm1(d), err]
            per[k].append((math.expm1(d), err))
        pairs[f"{w1.ly}/{w2.ly}"] = row
    mean: dict[str, Any] = {}
    for k in keys:
        v = [(d, e) for d, e in per[k] if e > 0]
        if not v:
            mean[k] = None
            continue
        wt = np.array([1 / e**2 for _, e in v])
        d = np.array([d for d, _ in v])
        mean[k] = [float((wt * d).sum() / wt.sum()), float(1 / math.sqrt(wt.sum()))]
    return {"pairs": pairs, "mean": mean}


Curve = Callable[[np.ndarray], np.ndarray]
#: a per-doubling non-collapse: a constant, or a function of the age ``t / L_y``
Departure = float | Curve


def _D(delta: Departure) -> Callable[[np.ndarray], np.ndarray]:
    """The per-doubling non-collapse as a function of the age (a constant, or a profile)."""
    if callable(delta):
        return delta
    d = float(delta)
    if not (math.isfinite(d) and d > -1):
        raise ValueError(f"delta must be a finite number > -1, got {delta!r}")
    return lambda s: np.full(np.shape(s), d)


def profile(nc_mean: dict[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    """The measured non-collapse as a function of the age: ``noncollapse(...)["mean"]``
    interpolated in ``log s`` between the windows' geometric centres (constant beyond)."""
    pts = sorted(
        (math.sqrt(float(a) * float(b)), v[0])
        for k, v in nc_mean.items()
        if v is not None
        for a, b in [k.split("-")]
    )
    if not pts:
        raise ValueError("no window of the non-collapse has a value")
    c = np.log([p[0] for p in pts])
    d = np.array([p[1] for p in pts])
    return lambda s: np.interp(np.log(np.maximum(np.asarray(s, dtype=float), 1e-300)), c, d)


def master_curve(
    widths: Sequence[loc.Width], delta: Departure
) -> Callable[[np.ndarray], np.ndarray]:
    """``G(s)``, the data's curve against the age ``s = t / L_y`` with the non-collapse divided
    out: each age from the widest width that reached it (``g_L(s L) / (1 + delta)^k``,
    ``k = log2(L / L_top)``), continued past the oldest age by the power law of the last decade
    and before the youngest age as a constant."""
    ws = sorted(widths, key=lambda w: w.ly, reverse=True)
    top = ws[0].ly
    D = _D(delta)
    s_all, g_all, s_hi = [], [], 0.0
    for w in ws:
        s = w.t / w.ly
        m = s > s_hi
        if not m.any():
            continue
        fac = (1 + D(s[m])) ** math.log2(w.ly / top)
        s_all.append(s[m])
        g_all.append(w.g[m] / fac)
        s_hi = float(s[-1])
    s = np.concatenate(s_all)
    g = np.concatenate(g_all)
    order = np.argsort(s)
    s, g = s[order], g[order]
    ok = g > 0
    s, g = s[ok], g[ok]
    slope = loc.late_slope(s, g, s[-1] / 10, s[-1])
    if not math.isfinite(slope):
        slope = 0.0

    def G(q):
        q = np.asarray(q, dtype=float)
        inside = np.exp(np.interp(np.log(np.clip(q, s[0], s[-1])), np.log(s), np.log(g)))
        return np.where(q > s[-1], g[-1] * (q / s[-1]) ** slope, inside)

    return G


# --------------------------------------------------------------------------------------------
# synthetic data like the data
# --------------------------------------------------------------------------------------------


def synthetic(
    widths: Sequence[loc.Width],
    G: Callable[[np.ndarray], np.ndarray],
    delta: Departure,
    rng: np.random.Generator,
    ell: int | None = None,
    theta: float | None = None,
    smear: float = 0.0,
) -> list[loc.Width]:
    """Per-sample curves on the data's times and sample counts: the mean
    ``G(t / L_y)(1 + delta(t / L_y))^log2(L_y / L_top)`` (``delta`` a constant or a profile
    of the age; with a length ``ell`` and onset ``theta``: the
    crude model after each sample's onset ``theta exp(smear z_i)`` in the widths ``> ell``)
    plus the data's own residuals, permuted and with random signs."""
    ws = _widths(widths)
    top = ws[-1].ly
    if ell is not None:
        if ell not in [w.ly for w in ws]:
            raise ValueError(f"ell = {ell} must be one of the widths {[w.ly for w in ws]}")
        if theta is None or not theta > 0:
            raise ValueError(f"a planted length needs theta > 0, got {theta!r}")
    if not smear >= 0:
        raise ValueError(f"smear must be >= 0, got {smear!r}")

    D = _D(delta)

    def pre(ly: int, t: np.ndarray) -> np.ndarray:
        return np.asarray(G(t / ly), dtype=float) * (1 + D(t / ly)) ** math.log2(ly / top)

    out = []
    for w in ws:
        r = residuals(w)
        n = r.shape[0]
        base = pre(w.ly, w.t)
        means = np.broadcast_to(base, r.shape).copy()
        if ell is not None and w.ly > ell:
            assert theta is not None
            ths = theta * np.exp(smear * rng.standard_normal(n))
            for i, th in enumerate(ths):
                late = w.t >= th * w.ly
                tau = w.t[late] - th * (w.ly - ell)
                c = pre(ell, np.array([th * ell]))[0]
                means[i, late] = c * (1 - ell / w.ly) + ell / w.ly * pre(ell, tau)
        noise = rng.choice([-1.0, 1.0], size=(n, 1)) * r[rng.permutation(n)]
        out.append(loc.width_from_samples(w.ly, w.t, means + noise))
    return out


def _candidates(ws: list[loc.Width], ratios=(2, 4)) -> list[int]:
    lys = {w.ly for w in ws}
    return [w.ly for w in ws if all(r * w.ly in lys for r in ratios)]


def power(
    widths: Sequence[loc.Width],
    deltas: dict[str, Departure],
    thetas: Sequence[float] = (3.0, 30.0),
    reps: int = 3,
    smear: float = 0.5,
    seed: int = 0,
    G_delta: Departure = 0.0,
    progress: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Plant a length at every candidate width and ``theta``, with pre-onset non-collapse
    ``delta`` (each of ``deltas``), smeared onsets and the data's noise, ``reps`` times each;
    count how often ``crude_fit`` finds exactly the planted length.

    ``deltas`` maps a name to a constant or a profile (``profile``). ``G_delta``: the
    non-collapse divided out of the data to build the master curve (the measured one).
    Returns per name: ``found``, ``planted``, the fraction, how many found
    some other length, and the best ``chi2`` of every replicate."""
    ws = _widths(widths)
    G = master_curve(ws, G_delta)
    rng = np.random.default_rng(seed)
    cands = _candidates(ws)
    out: dict[str, Any] = {}
    for name, delta in deltas.items():
        found = wrong = planted = 0
        chis: list[float] = []
        for ell in cands:
            for theta in thetas:
                for _ in range(reps):
                    f = loc.crude_fit(synthetic(ws, G, delta, rng, ell, theta, smear))
                    planted += 1
                    found += f["ell"] == ell
                    wrong += f["ell"] is not None and f["ell"] != ell
                    chis.append(min(c["chi2"] for c in f["candidates"]))
                    if progress is not None:
                        progress()
        out[name] = {
            "delta": None if callable(delta) else float(delta),
            "found": found,
            "planted": planted,
            "power": found / planted if planted else None,
            "other_length": wrong,
            "best_chi2": [rounded(c) for c in chis],
        }
    return {"candidates": cands, "thetas": list(thetas), "smear": smear, "reps": reps,
            "by_delta": out}  # fmt: skip


def _literal(ws: list[loc.Width], t: float) -> dict[str, Any]:
    """The literal intercept over the widths that reached ``t`` (at least 3)."""
    use = [w for w in ws if w.t[0] <= t <= w.t[-1]]
    if len(use) < 3:
        return {"value": None, "Ly": [w.ly for w in use]}
    return {"value": loc.literal_intercept(use, t), "Ly": [w.ly for w in use]}


#: raw times at which the literal intercept is quoted
LITERAL_TIMES = (1e3, 1e4, 1e5)


def control(
    widths: Sequence[loc.Width],
    delta: Departure,
    reps: int = 24,
    seed: int = 0,
    progress: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Scale-free data without a length, with the measured non-collapse ``delta`` and the
    data's noise, through the same estimator ``reps`` times: the best ``chi2`` of each draw,
    the lengths it claims, and the literal intercepts at ``LITERAL_TIMES`` (over the same widths
    as the data's), beside the data's own values."""
    ws = _widths(widths)
    G = master_curve(ws, delta)
    rng = np.random.default_rng(seed)
    chis, ells = [], []
    lit: dict[str, list[float]] = {f"{t:.0e}": [] for t in LITERAL_TIMES}
    for _ in range(reps):
        syn = synthetic(ws, G, delta, rng)
        f = loc.crude_fit(syn)
        chis.append(min(c["chi2"] for c in f["candidates"]))
        ells.append(f["ell"])
        for t in LITERAL_TIMES:
            v = _literal(syn, t)["value"]
            if v is not None and math.isfinite(v):
                lit[f"{t:.0e}"].append(v)
        if progress is not None:
            progress()
    data_fit = loc.crude_fit(ws)
    data_chi = min(c["chi2"] for c in data_fit["candidates"])
    c = np.array(chis)
    literal = {}
    for t in LITERAL_TIMES:
        k = f"{t:.0e}"
        d = _literal(ws, t)
        v = np.array(lit[k])
        literal[k] = {
            "data": rounded(d["value"]),
            "Ly": d["Ly"],
            "control_mean": rounded(float(v.mean())) if v.size else None,
            "control_sd": rounded(float(v.std(ddof=1))) if v.size > 1 else None,
            "control_q05_q95": rounded(np.quantile(v, [0.05, 0.95]).tolist()) if v.size else None,
        }
    return {
        "delta": None if callable(delta) else float(delta),
        "reps": reps,
        "best_chi2": [rounded(v) for v in chis],
        "best_chi2_q05_q50_q95": rounded(np.quantile(c, [0.05, 0.5, 0.95]).tolist()),
        "false_lengths": int(sum(e is not None for e in ells)),
        "lengths_claimed": [e for e in ells if e is not None],
        "data_best_chi2": rounded(data_chi),
        "data_ell": data_fit["ell"],
        # the share of control draws whose chi2 is at least the data's
        "control_at_or_above_data": rounded(float(np.mean(c >= data_chi))),
        "literal_intercept": literal,
    }


# --------------------------------------------------------------------------------------------
# the frozen excess at equal age
# --------------------------------------------------------------------------------------------

#: ages ``t / L_2`` (of the wider width) at whose end the frozen-excess slope is compared;
#: each slope is fitted over the decade ``[age / 10, age]``
EQUAL_AGES = (1e3, 3e3, 1e4, 2e4, 3e4, 5e4, 1e5)


def excess_at_equal_age(
    widths: Sequence[loc.Width],
    ages: Sequence[float] = EQUAL_AGES,
    n_boot: int = 100,
    seed: int = 0,
) -> dict[str, Any]:
    """The late slope of the frozen excess of every neighbouring pair over the same window of
    age, ``t / L_2`` in ``[age / 10, age]`` (``None`` where the pair did not reach it)."""
    ws = sorted(widths, key=lambda w: w.ly)
    out: dict[str, Any] = {}
    for k, (w1, w2) in enumerate(zip(ws[:-1], ws[1:], strict=True)):
        reach = min(w1.t[-1], w2.t[-1]) / w2.ly
        row = {}
        for a in ages:
            if a > reach * (1 + 1e-9):
                row[f"{a:.0e}"] = None
                continue
            s = loc.excess_slope(w1, w2, a * w2.ly / 10, a * w2.ly, n_boot=n_boot, seed=seed + k)
            row[f"{a:.0e}"] = rounded([s["slope"], s["slope_err"]])
        out[f"{w1.ly}/{w2.ly}"] = {"age_reached": rounded(reach), "slope_[value,err]": row}
    return out


def excess_control(
    widths: Sequence[loc.Width],
    delta: Departure,
    ages: Sequence[float] = EQUAL_AGES,
    reps: int = 8,
    seed: int = 0,
) -> dict[str, Any]:
    """``excess_at_equal_age`` of scale-free synthetic data (no length, the non-collapse
    ``delta``, the data's noise): mean and spread of each pair's slope over ``reps`` draws,
    what the data's slopes are compared with."""
    ws = _widths(widths)
    G = master_curve(ws, delta)
    rng = np.random.default_rng(seed)
    draws: dict[str, dict[str, list[float]]] = {}
    for _ in range(reps):
        syn = synthetic(ws, G, delta, rng)
        for w1, w2 in zip(syn[:-1], syn[1:], strict=True):
            reach = min(w1.t[-1], w2.t[-1]) / w2.ly
            row = draws.setdefault(f"{w1.ly}/{w2.ly}", {})
            for a in ages:
                if a <= reach * (1 + 1e-9):
                    t, e, _ = loc.frozen_excess(w1, w2)
                    v = loc.late_slope(t, e, a * w2.ly / 10, a * w2.ly)
                    row.setdefault(f"{a:.0e}", []).append(v)
    out: dict[str, Any] = {}
    for pair, row in draws.items():
        out[pair] = {
            k: rounded([float(np.nanmean(v)), float(np.nanstd(v, ddof=1))]) if len(v) > 1 else None
            for k, v in row.items()
        }
    return out


#: the sizes of constant pre-onset non-collapse at which the power is measured
POWER_DELTAS = (0.0, 0.01, 0.03, 0.06, 0.1)


def checks(
    widths: Sequence[loc.Width],
    seed: int = 0,
    power_reps: int = 2,
    control_reps: int = 24,
    n_boot: int = 100,
    progress: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Everything above on the widths of one ``L_x`` (JSON-ready): the measured non-collapse;
    the power at constant departures ``POWER_DELTAS`` (signed like the measured one), at the
    measured early departure and at the measured profile; the two controls (constant early
    departure, measured profile) with the data's ``chi2`` and literal intercepts; the frozen
    excess at equal age, beside the profile control's."""
    ws = _widths(widths)
    nc = noncollapse(ws, n_boot=n_boot, seed=seed)
    early = nc["mean"][f"{NONCOLLAPSE_WINDOWS[0][0]:g}-{NONCOLLAPSE_WINDOWS[0][1]:g}"]
    d0 = 0.0 if early is None else float(early[0])
    sign = 1.0 if d0 >= 0 else -1.0
    prof = profile(nc["mean"])
    deltas: dict[str, Departure] = {f"{sign * d:+.2f}": sign * d for d in POWER_DELTAS}
    deltas["measured_early"] = d0
    deltas["measured_profile"] = prof
    pw = power(ws, deltas, reps=power_reps, seed=seed, G_delta=prof, progress=progress)
    ctrl = {
        "measured_early": control(ws, d0, reps=control_reps, seed=seed + 1, progress=progress),
        "measured_profile": control(ws, prof, reps=control_reps, seed=seed + 2, progress=progress),
    }
    return {
        "noncollapse": {
            "pairs": {k: {kk: rounded(vv) for kk, vv in v.items()} for k, v in nc["pairs"].items()},
            "mean": {k: rounded(v) for k, v in nc["mean"].items()},
        },
        "power": pw,
        "control": ctrl,
        "excess_equal_age": excess_at_equal_age(ws, n_boot=n_boot, seed=seed),
        "excess_equal_age_control": excess_control(ws, prof, seed=seed + 3),
    }
