"""The estimators of the figures: log-log interpolation and slopes, log-binned ensemble means,
window means of the band density and of the Hamming distance, and ``rounded`` for the numbers
written to ``metrics.json`` (numpy only)."""

from __future__ import annotations

import contextlib
import math
import warnings

import numpy as np

from core.ensemble import EnsembleResult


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


def rounded(v, n: int = 4):
    """``v`` (a number or a list of them) to ``n`` significant digits for the metrics file;
    NaN, infinities and None become None."""
    if v is None:
        return None
    if isinstance(v, list | tuple | np.ndarray):
        return [rounded(u, n) for u in v]
    v = float(v)
    if not math.isfinite(v):
        return None
    return float(f"{v:.{n}g}")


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


def rounded_at(x, y, xq):
    """``interp_loglog(x, y, xq)``, each value ``rounded``."""
    return [rounded(v) for v in interp_loglog(x, y, xq)]


def increasing(v) -> bool | None:
    """Whether the values that are not None strictly increase (None with fewer than two)."""
    v = [u for u in v if u is not None]
    if len(v) < 2:
        return None
    return bool(all(b > a for a, b in zip(v, v[1:], strict=False)))
