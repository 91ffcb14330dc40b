"""The localisation-length tests of ``shearband.reproduce.localisation`` on synthetic data.

Widths 10 ... 320 of a scale-free family ``G(t / L_y)``, with and without a planted length
(the paper's crude model), as per-sample curves with noise: the estimator must find a
planted ``ell`` and must not claim one where there is none; the scale-free control must agree
with the no-length case.
"""

from __future__ import annotations

import numpy as np
import pytest

from shearband.reproduce import localisation as loc

LYS = (10, 20, 40, 80, 160, 320)
THETA = 5.0
SAMPLES = 12
REL_NOISE = 0.02


def G(s):
    return 0.5 * (1.0 + np.asarray(s, dtype=float)) ** -0.3


def _times(ly: int, tmax_ly: float = 1e3) -> np.ndarray:
    # one grid of raw times for all widths (10 per decade), as equal-t comparisons need
    k = np.arange(0, int(10 * np.log10(tmax_ly * ly)) + 1)
    return np.unique(np.rint(10 ** (k / 10)))


def _with_samples(clean: list[loc.Width], seed: int) -> list[loc.Width]:
    """Per-sample curves around each clean curve: a per-sample offset (correlated in time)
    plus independent noise per point."""
    rng = np.random.default_rng(seed)
    out = []
    for w in clean:
        n, m = SAMPLES, w.t.size
        noise = REL_NOISE * (rng.standard_normal((n, 1)) + rng.standard_normal((n, m)))
        out.append(loc.width_from_samples(w.ly, w.t, w.g * (1 + noise)))
    return out


def _skeleton() -> list[loc.Width]:
    return [loc.width_from_means(ly, _times(ly), G(_times(ly) / ly), 0 * _times(ly)) for ly in LYS]


def scale_free(seed: int = 0) -> list[loc.Width]:
    return _with_samples(_skeleton(), seed)


def planted(ell: int, seed: int = 0, theta: float = THETA) -> list[loc.Width]:
    return _with_samples(loc.plant_length(_skeleton(), G, ell, theta), seed)


# --------------------------------------------------------------------------------------------
# the crude-model estimator
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("ell", [20, 40, 80])
def test_crude_fit_finds_a_planted_length(ell):
    fit = loc.crude_fit(planted(ell, seed=ell))
    assert fit["length_found"]
    assert fit["ell"] == ell
    assert fit["theta"] == pytest.approx(THETA, rel=0.1)
    assert fit["rho0"] == pytest.approx(1 - G(THETA), abs=0.01)
    cand = {c["ell"]: c for c in fit["candidates"]}
    # smaller candidates cannot describe it; larger ones fit too (the model is nested)
    assert all(not cand[k]["fits"] or not cand[k]["needs_onset"] for k in cand if k < ell)
    assert all(cand[k]["fits"] for k in cand if k >= ell)


def test_a_length_between_widths_is_bracketed_by_the_width_spacing():
    """Planted 30 with widths 10, 20, 40, ...: the estimate is 40, and 40 / 2 < 30 <= 40."""
    clean = [
        loc.width_from_means(ly, _times(ly), G(_times(ly) / ly), 0 * _times(ly))
        for ly in (10, 20, 30, 40, 80, 160, 320)
    ]
    data = [w for w in _with_samples(loc.plant_length(clean, G, 30, THETA), 3) if w.ly != 30]
    fit = loc.crude_fit(data)
    assert fit["ell"] == 40


def test_crude_fit_finds_no_length_in_scale_free_data():
    fit = loc.crude_fit(scale_free(1))
    assert not fit["length_found"]
    assert fit["ell"] is None
    # every candidate fits as the pure collapse: no onset needed
    assert all(c["fits"] and c["chi2_no_onset"] <= fit["chi2_ok"] for c in fit["candidates"])


def test_theta_grid_runs_beyond_the_data_and_edges_are_flagged():
    data = planted(40, seed=5)
    grid = loc.theta_grid(data)
    assert grid[0] == pytest.approx(0.1)
    assert grid[-1] == pytest.approx(10 * max(w.t[-1] / w.ly for w in data))
    # an onset below the grid's first point sits at its edge
    early = planted(40, seed=6, theta=0.02)
    fit = loc.crude_fit(early)
    assert any(c["theta_at_edge"] for c in fit["candidates"])
    assert not any(c["theta_at_edge"] for c in loc.crude_fit(data)["candidates"] if c["ell"] == 40)


def test_control_agrees_with_the_no_length_case():
    data = scale_free(2)
    ctrl = loc.scale_free_control(data)
    for d, c in zip(data, ctrl, strict=True):
        keep = np.isin(d.t, c.t)
        z = (c.g - d.g[keep]) / np.hypot(d.sem[keep], ctrl[-1].sem.mean())
        assert np.sqrt(np.mean(z**2)) < 3
    assert not loc.crude_fit(ctrl)["length_found"]
    # a control made from planted data has no length either
    assert not loc.crude_fit(loc.scale_free_control(planted(40, seed=2)))["length_found"]


def test_compare_with_control_claims_only_a_real_length():
    yes = loc.compare_with_control(planted(40, seed=7), n_boot=8)
    assert yes["claim_length"]
    assert yes["data"]["bootstrap"]["found_fraction"] >= 0.95
    assert yes["data"]["bootstrap"]["ell_q05_q50_q95"][1] == 40
    assert yes["control"]["bootstrap"]["found_fraction"] <= 0.1
    no = loc.compare_with_control(scale_free(8), n_boot=8)
    assert not no["claim_length"]
    assert no["data"]["bootstrap"]["found_fraction"] <= 0.1


# --------------------------------------------------------------------------------------------
# the frozen excess, the visited area, the literal reading
# --------------------------------------------------------------------------------------------


def test_frozen_excess_is_flat_with_arrest_and_falls_without():
    arrest = planted(20, seed=9)
    free = scale_free(9)
    for w1, w2 in zip(arrest[1:-1], arrest[2:], strict=True):  # both widths >= ell = 20
        t, e, se = loc.frozen_excess(w1, w2)
        late = t >= t[-1] / 10
        assert np.all(np.abs(e[late] - (1 - loc.crude_fit(arrest)["rho0"])) < 4 * se[late] + 0.01)
        s = loc.excess_slope(w1, w2, t[-1] / 10, t[-1], n_boot=20)
        assert abs(s["slope"]) < 0.02 and s["slope_err"] > 0
    for w1, w2 in zip(free[:-1], free[1:], strict=True):
        t, e, _ = loc.frozen_excess(w1, w2)
        assert loc.late_slope(t, e, t[-1] / 10, t[-1]) == pytest.approx(-0.3, abs=0.05)


def test_frozen_excess_of_exact_curves():
    t = np.array([1.0, 10.0, 100.0])
    w1 = loc.width_from_means(10, t, [0.5, 0.4, 0.3], [0.01, 0.01, 0.01])
    w2 = loc.width_from_means(30, t, [0.5, 0.3, 0.2], [0.01, 0.01, 0.01])
    tt, e, se = loc.frozen_excess(w2, w1)  # order does not matter
    np.testing.assert_allclose(tt, t)
    np.testing.assert_allclose(e, [(15 - 5) / 20, (9 - 4) / 20, (6 - 3) / 20])
    np.testing.assert_allclose(se, np.hypot(0.3, 0.1) / 20)
    with pytest.raises(ValueError, match="must differ"):
        loc.frozen_excess(w1, w1)


def test_visited_fraction_on_hand_built_snapshots():
    rng = np.random.default_rng(0)
    s0 = rng.random((2, 4, 3))  # 2 samples, Ly = 4, Lx = 3
    s1, s2 = s0.copy(), s0.copy()
    s1[0, 1, :] = 0.9  # sample 0: row 1 refreshed by t = 10
    s2[0, 1, :] = 0.1  # ... and again by t = 20 (still one row)
    s2[0, 3, 2] = 0.7  # one more element
    s1[1, 0, 0] = 0.2
    s2[1] = s1[1]  # sample 1: one element, nothing after t = 10
    snaps = np.stack([s0, s1, s2], axis=1)
    times = [5, 10, 20]
    np.testing.assert_allclose(loc.visited_fraction(snaps, times, 5, 20), [4 / 12, 1 / 12])
    np.testing.assert_allclose(loc.visited_fraction(snaps, times, 10, 20), [4 / 12, 0])
    with pytest.raises(ValueError, match="not a snapshot time"):
        loc.visited_fraction(snaps, times, 5, 15)
    with pytest.raises(ValueError, match="t1 < t2"):
        loc.visited_fraction(snaps, times, 20, 5)
    with pytest.raises(ValueError, match="shape"):
        loc.visited_fraction(snaps[0], times, 5, 20)


def test_area_exponent_separates_saturation_from_scaling():
    rng = np.random.default_rng(1)
    lys = [20, 40, 80, 160]
    sat = [30 / ly * (1 + 0.05 * rng.standard_normal(8)) for ly in lys]  # 30 rows: saturated
    prop = [0.3 * (1 + 0.05 * rng.standard_normal(8)) for _ in lys]  # a fixed fraction
    a, b = loc.area_exponent(lys, sat), loc.area_exponent(lys, prop)
    assert a["beta"] == pytest.approx(1, abs=0.05) and b["beta"] == pytest.approx(0, abs=0.05)
    assert 0 < a["beta_err"] < 0.05
    with pytest.raises(ValueError, match="one array"):
        loc.area_exponent(lys, sat[:2])


def test_literal_intercept_is_ell_for_exactly_frozen_widths():
    """``L g = c (L - ell)`` exactly (the crude model at t -> inf): the intercept is ell."""
    t = np.array([1.0, 2.0])
    ws = [loc.width_from_means(ly, t, [0.3 * (1 - 25 / ly)] * 2, [0.0, 0.0]) for ly in LYS[2:]]
    assert loc.literal_intercept(ws, 1.5) == pytest.approx(25)
    assert np.isnan(loc.literal_intercept(ws, 5.0))  # outside the recorded times


# --------------------------------------------------------------------------------------------
# bad inputs
# --------------------------------------------------------------------------------------------


def test_bad_inputs_are_refused():
    t = np.array([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="ly must be"):
        loc.width_from_means(0, t, t, t)
    with pytest.raises(ValueError, match="strictly increasing"):
        loc.width_from_means(4, [0.0, 1.0, 2.0], t, t)
    with pytest.raises(ValueError, match="has 2 times"):
        loc.width_from_means(4, t, [1.0, 2.0], t)
    with pytest.raises(ValueError, match="NaN"):
        loc.width_from_means(4, t, [1.0, np.nan, 2.0], t)
    with pytest.raises(ValueError, match="n >= 2"):
        loc.width_from_samples(4, t, [t])
    data = scale_free(0)
    with pytest.raises(ValueError, match="distinct"):
        loc.crude_fit([data[0], data[0]])
    with pytest.raises(ValueError, match="ratios"):
        loc.crude_fit(data, ratios=(1.5,))
    with pytest.raises(ValueError, match="held-out"):
        loc.crude_fit(data[:2])
    with pytest.raises(ValueError, match="one of the widths"):
        loc.plant_length(data, G, 30, 5.0)
    with pytest.raises(ValueError, match="n_boot"):
        loc.bootstrap_ell(data, n_boot=0)
