"""The scores of ``ShearBand-v1`` policies on the same episodes (``docs/benchmark.md``, "The
protocol"): one module, used by ``python -m shear_env.reference`` and ``python -m
agents.evaluate`` alike, so the same returns give the same numbers.

For policies run on the same seeds (hence the same conditions and initial fields), with
``noop`` (the paper's ``[0, 1]``) as 0 and ``planner`` (the rollout planner, not the optimum)
as 1:

- the headline, the **normalised mean** ``(mean R - mean R_noop) / (mean R_planner -
  mean R_noop)``, with a 95 % stratified bootstrap percentile interval: rliable's
  ``StratifiedBootstrap`` resamples the episodes within each stratum, the same indices for
  ``R``, ``R_noop`` and ``R_planner`` (paired), ``REPS`` times;
- the **IQM** (25 % trimmed mean, ``rliable.metrics.aggregate_iqm``) of the per-episode
  normalised returns ``(R - R_noop) / (R_planner - R_noop)``, with rliable's
  ``get_interval_estimates`` (stratified bootstrap, percentile);
- **paired differences** in return against ``greedy`` and ``planner``: the mean per-episode
  difference, its standard error and z (differences within ``RETURN_TOL`` count as zero:
  tied refreshes differ by the float32 rounding of the action only);
- **performance profiles** (``profiles``: rliable's ``create_performance_profile``, the
  fraction of episodes whose normalised return exceeds ``tau``, with pointwise intervals).

Strata: a run on one condition set (the default distribution, whose conditions are drawn
i.i.d. per episode, or one corner) is one stratum; ``strata`` (equal-sized groups of episode
indices, e.g. the four corner runs on the same seeds) scores several together. The per-episode
normalised return is heavy-tailed where ``R_planner`` is close to ``R_noop``; it is reported
(IQM, profiles) but is not the headline.

Two engines give the same numbers. ``engine="rliable"`` calls rliable itself
(``StratifiedBootstrap(...).conf_int``, ``get_interval_estimates``,
``create_performance_profile``; a Python call per resample, about 0.5 s per policy and
metric at 2000 resamples). The default ``"numpy"`` draws rliable's resamples at once: rliable
takes its indices from numpy's global legacy generator, ``np.random.choice(n, (n, k))`` per
resample; here ``np.random.RandomState(seed).choice(n, (reps, n, k))`` gives the same
indices, and the statistics and the percentile interval (``np.percentile``, linear, as arch's)
are computed on all of them at once. ``tests/test_protocol.py`` checks the two agree to
1e-12. The rliable engine seeds the global generator with ``seed`` for the call and restores
it afterwards. Either way a score is reproducible and does not depend on which other
policies are scored with it. rliable is imported lazily, for its engine only (the env works
without it): ``pip install 'shearband[agents]'`` provides it.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

NOOP, PLANNER = "noop", "planner"
#: the policies every policy is paired with
AGAINST = ("greedy", "planner")
REPS = 2000  # bootstrap resamples
CI = 0.95
SEED = 0  # of the bootstrap
#: per-episode return differences below this count as zero: two policies picking tied
#: refreshes (equal in exact arithmetic) differ by the float32 rounding of the Box action's
#: value, 2**-26 ~ 1.5e-8 per step; meaningful differences are 1e-3 and up.
RETURN_TOL = 1e-6
#: the thresholds of the performance profiles (normalised return)
PROFILE_TAUS = np.round(np.linspace(-0.5, 1.25, 36), 10)
METHOD = {
    "headline": "normalised mean (mean R - mean R_noop) / (mean R_planner - mean R_noop); "
    "percentile interval of rliable's StratifiedBootstrap(R, R_noop, R_planner) (episodes "
    "resampled within each stratum, the same indices for the three)",
    "iqm": "rliable.metrics.aggregate_iqm (25% trimmed mean) of the per-episode normalised "
    "returns; percentile interval as rliable.library.get_interval_estimates",
    "engines": "numpy: rliable's resamples (RandomState(seed).choice) drawn at once; "
    "rliable: rliable itself; the same numbers to float rounding",
    "paired": f"per-episode return differences (|d| <= {RETURN_TOL:g} counted as 0): mean, "
    "standard error (ddof=1), z = mean / se",
    "reps": REPS,
    "seed": SEED,
}


def _rliable() -> tuple[Any, Any]:
    try:
        from rliable import library, metrics

        logging.getLogger("absl").setLevel(logging.WARNING)  # its per-policy INFO lines
    except ImportError as e:  # optional: the env itself does not need it
        raise ImportError(
            f"the benchmark scores need rliable ({e}); install it with "
            "pip install 'shearband[agents]'"
        ) from e
    return library, metrics


@contextlib.contextmanager
def _seeded(seed: int) -> Iterator[None]:
    """numpy's global generator seeded with ``seed`` inside, restored after."""
    state = np.random.get_state()  # noqa: NPY002 (rliable draws from the global generator)
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def normalised(ret: np.ndarray, noop: np.ndarray, planner: np.ndarray) -> np.ndarray:
    """Per-episode ``(R - R_noop) / (R_planner - R_noop)``; NaN where the denominator is 0."""
    ret, noop, planner = (np.asarray(x, np.float64) for x in (ret, noop, planner))
    den = planner - noop
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den != 0, (ret - noop) / np.where(den != 0, den, 1.0), np.nan)


def normalised_mean(ret: np.ndarray, noop: np.ndarray, planner: np.ndarray) -> float | None:
    """``(mean R - mean R_noop) / (mean R_planner - mean R_noop)`` (None if that is 0/0)."""
    n = float(np.mean(noop))
    den = float(np.mean(planner)) - n
    return (float(np.mean(ret)) - n) / den if den != 0 else None


def paired(a: np.ndarray, b: np.ndarray, tol: float = RETURN_TOL) -> dict[str, float | None]:
    """Per-episode differences ``a - b`` (those within ``tol`` counted as 0): mean, paired
    standard error (None for one episode) and z (None where the error is 0 or undefined)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    d = a - b
    d = np.where(np.abs(d) <= tol, 0.0, d)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return {"mean": None, "se": None, "z": None}
    m = float(d.mean())
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else None
    z = m / se if se else None
    return {"mean": m, "se": se, "z": z}


def _matrix(x: np.ndarray, strata: Sequence[np.ndarray] | None) -> np.ndarray:
    """``(episodes per stratum, strata)``, rliable's ``(runs, tasks)`` layout."""
    x = np.asarray(x, np.float64)
    if strata is None:
        return x[:, None]
    return np.stack([x[np.asarray(s, np.int64)] for s in strata], axis=1)


def _check(returns: Mapping[str, np.ndarray], strata: Sequence[np.ndarray] | None) -> int:
    for need in (NOOP, PLANNER):
        if need not in returns:
            raise ValueError(
                f"the scores need the {need!r} returns (noop is 0, the planner 1); got "
                f"{', '.join(returns) or 'none'}"
            )
    sizes = {k: np.asarray(v).shape for k, v in returns.items()}
    n = np.asarray(returns[NOOP]).shape
    if len(n) != 1 or n[0] < 1 or any(s != n for s in sizes.values()):
        raise ValueError(f"returns must be 1-d arrays over the same episodes, got shapes {sizes}")
    if strata is not None:
        lens = {len(s) for s in strata}
        flat: list[int] = [int(i) for s in strata for i in np.asarray(s, np.int64)]
        if len(lens) != 1 or 0 in lens or len(flat) != n[0] or set(flat) != set(range(n[0])):
            raise ValueError(
                "strata must be equal-sized groups of episode indices covering every episode "
                f"once (rliable's runs x tasks matrix); got sizes {sorted(lens)} for {n[0]} "
                "episodes"
            )
    return int(n[0])


def _interval(ci: np.ndarray) -> list[float | None]:
    lo, hi = (float(v) for v in np.asarray(ci, np.float64).reshape(2, -1)[:, 0])
    return [lo if math.isfinite(lo) else None, hi if math.isfinite(hi) else None]


def _resample_indices(n: int, k: int, reps: int, seed: int) -> np.ndarray:
    """``(reps, n, k)`` episode indices: exactly the draws rliable's ``StratifiedBootstrap``
    makes (``np.random.choice(n, (n, k))`` once per resample from numpy's legacy generator,
    here seeded with ``seed``; tested)."""
    return np.random.RandomState(seed).choice(n, (reps, n, k))


def _percentile(values: np.ndarray, ci: float) -> list[float | None]:
    """arch's percentile interval: ``np.percentile`` at ``(1 -+ ci) / 2`` (linear)."""
    lo, hi = np.percentile(values, [100 * (1 - ci) / 2, 100 * (1 + ci) / 2])
    return [float(lo) if math.isfinite(lo) else None, float(hi) if math.isfinite(hi) else None]


def _trim_mean(x: np.ndarray) -> np.ndarray:
    """The 25 % trimmed mean along the last axis: ``scipy.stats.trim_mean(x, 0.25)``, which
    is rliable's ``aggregate_iqm`` (``int(0.25 n)`` values cut at each end)."""
    x = np.sort(np.asarray(x, np.float64), axis=-1)
    cut = int(0.25 * x.shape[-1])
    return x[..., cut : x.shape[-1] - cut].mean(axis=-1)


def _head_numpy(
    ret: np.ndarray, noop: np.ndarray, plan: np.ndarray, idx: np.ndarray, ci: float
) -> list[float | None]:
    """The headline's interval over the resampled indices ``idx`` (``(reps, n, k)``)."""
    cols = np.arange(ret.shape[1])
    m = [np.asarray(x, np.float64)[idx, cols].mean(axis=(1, 2)) for x in (ret, noop, plan)]
    with np.errstate(divide="ignore", invalid="ignore"):
        head = np.where(m[2] != m[1], (m[0] - m[1]) / (m[2] - m[1]), np.nan)
    return _percentile(head, ci)


def _iqm_numpy(norm: np.ndarray, idx: np.ndarray, ci: float) -> list[float | None]:
    """The IQM's interval over the resampled indices ``idx``."""
    res = norm[idx, np.arange(norm.shape[1])].reshape(idx.shape[0], -1)
    return _percentile(_trim_mean(res), ci)


def _boot_rliable(
    ret: np.ndarray, noop: np.ndarray, plan: np.ndarray, norm: np.ndarray | None,
    reps: int, seed: int, ci: float,
) -> tuple[list[float | None], list[float | None] | None]:  # fmt: skip
    """The same intervals computed by rliable itself (slow: a Python loop per resample)."""
    library, metrics = _rliable()

    def headline(x: np.ndarray, n0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        den = p1.mean() - n0.mean()
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.array([(x.mean() - n0.mean()) / den if den != 0 else np.nan])

    def iqm(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x)])

    with _seeded(seed):
        bs = library.StratifiedBootstrap(ret, noop, plan)
        head = bs.conf_int(headline, reps=reps, size=ci, method="percentile")
    iq = None
    if norm is not None:
        with _seeded(seed):
            _, interval = library.get_interval_estimates(
                {"x": norm}, iqm, reps=reps, confidence_interval_size=ci
            )
        iq = _interval(interval["x"])
    return _interval(head), iq


ENGINES = ("numpy", "rliable")


def score(
    returns: Mapping[str, np.ndarray],
    strata: Sequence[np.ndarray] | None = None,
    reps: int = REPS,
    seed: int = SEED,
    ci: float = CI,
    against: Sequence[str] = AGAINST,
    engine: str = "numpy",
) -> dict[str, Any]:
    """The scores of every policy in ``returns`` (name -> per-episode returns, the same
    episodes for all; ``noop`` and ``planner`` among them): per policy ``normalised_mean``
    and ``iqm`` (``{"value", "ci": [lo, hi]}``), ``paired`` (against each policy of
    ``against`` that was run: ``{"mean", "se", "z"}``), and ``n_undefined`` (episodes with
    ``R_planner == R_noop``, left out of the IQM). ``engine="rliable"`` runs rliable's own
    bootstrap; the default ``"numpy"`` draws the same resamples at once (the same numbers to
    float rounding, far faster; tested). See the module docstring."""
    n = _check(returns, strata)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise ValueError(f"reps must be a whole number >= 1, got {reps!r}")
    if not 0 < ci < 1:
        raise ValueError(f"ci must lie in (0, 1), got {ci!r}")
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    noop = np.asarray(returns[NOOP], np.float64)
    plan = np.asarray(returns[PLANNER], np.float64)
    mn, mp = _matrix(noop, strata), _matrix(plan, strata)
    k = 1 if strata is None else len(strata)
    idx_all = _resample_indices(n // k, k, reps, seed) if engine == "numpy" else None
    out: dict[str, Any] = {}
    for name, r in returns.items():
        r = np.asarray(r, np.float64)
        row: dict[str, Any] = {}
        norm = normalised(r, noop, plan)
        finite = np.isfinite(norm)
        row["n_undefined"] = int(n - finite.sum())
        if strata is None:
            m = norm[finite][:, None]
        elif finite.all():
            m = _matrix(norm, strata)
        else:
            raise ValueError(
                f"{name}: {int(n - finite.sum())} episodes have R_planner == R_noop; with strata "
                "the IQM needs every per-episode normalised return"
            )
        iqm_value = float(_trim_mean(m.reshape(-1))) if m.size else None
        value = normalised_mean(r, noop, plan)
        head_ci: list[float | None] = [value, value]
        iqm_ci: list[float | None] | None = [iqm_value, iqm_value]
        if name in (NOOP, PLANNER) or value is None:  # exactly 0 / 1 on every resample
            pass
        elif engine == "rliable":
            head_ci, iqm_ci = _boot_rliable(
                _matrix(r, strata), mn, mp, m if m.size else None, reps, seed, ci
            )
        else:
            assert idx_all is not None
            head_ci = _head_numpy(_matrix(r, strata), mn, mp, idx_all, ci)
            if m.size:  # episodes left out of the IQM: its own resamples, as rliable's
                same = m.shape[0] * m.shape[1] == n
                idx = idx_all if same else _resample_indices(m.shape[0], 1, reps, seed)
                iqm_ci = _iqm_numpy(m, idx, ci)
        row["normalised_mean"] = {"value": value, "ci": head_ci}
        row["iqm"] = {"value": iqm_value, "ci": iqm_ci}
        row["paired"] = {other: paired(r, returns[other]) for other in against if other in returns}
        out[name] = row
    return {
        "policies": out,
        "n_episodes": n,
        "strata": k,
        "method": {**METHOD, "reps": reps, "seed": seed, "ci": ci, "engine": engine},
    }


def profiles(
    normalised_returns: Mapping[str, np.ndarray],
    taus: np.ndarray = PROFILE_TAUS,
    reps: int = REPS,
    seed: int = SEED,
    ci: float = CI,
    engine: str = "numpy",
) -> dict[str, Any]:
    """Performance profiles (rliable's ``create_performance_profile``, score distributions):
    per policy the fraction of episodes with normalised return ``> tau`` for each ``tau`` and
    its pointwise percentile interval, ``{"taus", "policies": {name: {"profile", "lo",
    "hi"}}}``. Episodes whose normalised return is undefined (NaN) are left out.
    ``engine="rliable"`` calls rliable; ``"numpy"`` (default) the same resamples at once."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    taus = np.asarray(taus, np.float64)
    out: dict[str, Any] = {}
    for name, x in normalised_returns.items():
        x = np.asarray(x, np.float64)
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        if engine == "rliable":
            library, _ = _rliable()
            with _seeded(seed):
                prof, cis = library.create_performance_profile(
                    {name: x[:, None]}, taus, reps=reps, confidence_interval_size=ci
                )
            point = np.asarray(prof[name], np.float64)
            lo, hi = np.asarray(cis[name], np.float64)
        else:
            point = (x[:, None] > taus).mean(axis=0)
            res = x[_resample_indices(x.size, 1, reps, seed)[:, :, 0]]  # (reps, n)
            frac = (res[:, :, None] > taus).mean(axis=1)  # (reps, taus)
            lo, hi = np.percentile(frac, [100 * (1 - ci) / 2, 100 * (1 + ci) / 2], axis=0)
        out[name] = {"profile": point.tolist(), "lo": lo.tolist(), "hi": hi.tolist()}
    return {"taus": taus.tolist(), "policies": out}


def plot_profiles(panels: Mapping[str, dict[str, Any]], path: Any) -> None:
    """Draw ``profiles`` outputs, one panel each (title -> profiles), into the PNG ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = max(1, len(panels))
    cols = min(3, k)
    rows = math.ceil(k / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.6 * rows + 1), squeeze=False)
    colours = plt.get_cmap("tab20")
    names = list(dict.fromkeys(n for prof in panels.values() for n in prof["policies"]))
    style = {n: (colours(j % 20), "-" if j < 10 else "--") for j, n in enumerate(names)}
    for ax, (title, prof) in zip(axes.flat, panels.items(), strict=False):
        taus = np.asarray(prof["taus"])
        for name, p in prof["policies"].items():
            c, ls = style[name]
            ax.plot(taus, p["profile"], lw=1.1, color=c, ls=ls, label=name)
            ax.fill_between(taus, p["lo"], p["hi"], color=c, alpha=0.15, lw=0)
        ax.axvline(1.0, color="k", lw=0.6, ls="--")
        ax.axvline(0.0, color="k", lw=0.6)
        ax.set_xlabel("normalised return tau (noop = 0, planner = 1)")
        ax.set_ylabel("fraction of episodes > tau")
        ax.set_title(title, fontsize=9)
        ax.set_ylim(-0.02, 1.02)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    handles = [
        plt.Line2D([], [], color=style[n][0], ls=style[n][1], lw=1.5, label=n) for n in names
    ]
    fig.legend(handles=handles, loc="lower center", ncol=min(8, max(1, len(names))), fontsize=8)
    fig.suptitle("Performance profiles (rliable; 95% pointwise bootstrap intervals)", fontsize=10)
    fig.tight_layout(rect=(0, 0.04 + 0.03 * math.ceil(len(names) / 8), 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
