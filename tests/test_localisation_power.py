"""What the localisation tests can tell: ``shearband.reproduce.localisation_power`` on
synthetic data with known non-collapse, noise and lengths, and the benchmark's fits of e_inf
and the fixed-window P(d, t) amplitude.

Every check here could fail: the measured non-collapse must be the planted one, the
synthetic data must carry exactly the data's residuals, the power must fall when the
departure grows, a control with the wrong departure must be told apart from the data, and
the equal-age slopes must be 0 under exact arrest and negative without it.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from test_localisation import LYS, THETA, G, _times, _with_samples, scale_free

from shearband.reproduce import localisation as loc
from shearband.reproduce import localisation_power as lp


def _departed(delta: float, seed: int) -> list[loc.Width]:
    """Scale-free widths whose collapse is off by ``delta`` per doubling of L_y."""
    top = max(LYS)
    clean = []
    for ly in LYS:
        t = _times(ly)
        g = G(t / ly) * (1 + delta) ** math.log2(ly / top)
        clean.append(loc.width_from_means(ly, t, g, 0 * t))
    return _with_samples(clean, seed)


# --------------------------------------------------------------------------------------------
# the non-collapse and the synthetic data
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("delta", [0.0, 0.05, -0.04])
def test_noncollapse_measures_the_planted_departure(delta):
    nc = lp.noncollapse(_departed(delta, seed=11), n_boot=30, seed=1)
    for k in ("1-10", "10-100"):
        d, err = nc["mean"][k]
        assert abs(d - delta) < max(4 * err, 0.004), (k, d, err)
    for row in nc["pairs"].values():
        assert set(row) == {"1-10", "10-100", "100-1000"}


def test_profile_interpolates_the_windows_in_log_age():
    P = lp.profile({"1-10": [0.01, 0.0], "10-100": [0.05, 0.0], "100-1000": None})
    assert P(np.array([1.0]))[0] == pytest.approx(0.01)  # before the first centre: constant
    assert P(np.array([math.sqrt(1000)]))[0] == pytest.approx(0.05)
    assert P(np.array([10.0]))[0] == pytest.approx(0.03)  # halfway between the centres in log
    with pytest.raises(ValueError, match="no window"):
        lp.profile({"1-10": None})


def test_synthetic_widths_carry_exactly_the_data_residuals():
    data = scale_free(12)
    Gm = lp.master_curve(data, 0.0)
    syn = lp.synthetic(data, Gm, 0.0, np.random.default_rng(0))
    top = max(w.ly for w in data)
    for d, s in zip(data, syn, strict=True):
        assert s.ly == d.ly and np.array_equal(s.t, d.t)
        assert s.samples.shape == d.samples.shape
        mean = Gm(d.t / d.ly) * (1.0) ** math.log2(d.ly / top)
        dev = s.samples - mean
        r = lp.residuals(d)
        # each synthetic sample is the model plus one of the data's residuals, signed, once
        used = []
        for row in dev:
            hits = [i for i in range(r.shape[0]) if np.allclose(np.abs(row), np.abs(r[i]))]
            assert len(hits) == 1
            used.append(hits[0])
        assert sorted(used) == list(range(r.shape[0]))


def test_synthetic_plants_a_length_the_estimator_finds_and_smears_onsets():
    data = scale_free(13)
    Gm = lp.master_curve(data, 0.0)
    rng = np.random.default_rng(1)
    syn = lp.synthetic(data, Gm, 0.0, rng, ell=40, theta=THETA)
    assert loc.crude_fit(syn)["ell"] == 40
    smeared = lp.synthetic(data, Gm, 0.0, np.random.default_rng(1), ell=40, theta=THETA, smear=1)
    wide = smeared[-1]
    # with smeared onsets the samples of a width depart from one another beyond the noise
    assert np.std(wide.samples - wide.samples.mean(0)) > np.std(lp.residuals(data[-1]))
    with pytest.raises(ValueError, match="one of the widths"):
        lp.synthetic(data, Gm, 0.0, rng, ell=30, theta=THETA)
    with pytest.raises(ValueError, match="theta"):
        lp.synthetic(data, Gm, 0.0, rng, ell=40)


# --------------------------------------------------------------------------------------------
# power and controls
# --------------------------------------------------------------------------------------------


def test_power_is_high_without_departure_and_falls_with_it():
    data = scale_free(14)
    out = lp.power(data, {"0": 0.0, "0.15": 0.15}, thetas=(THETA,), reps=2, smear=0.3, seed=2)
    assert out["candidates"] == [10, 20, 40, 80]
    by = out["by_delta"]
    assert by["0"]["planted"] == by["0.15"]["planted"] == 8
    assert by["0"]["power"] >= 0.75
    assert by["0.15"]["power"] < by["0"]["power"]


def test_the_control_covers_scale_free_data_and_tells_a_wrong_departure_apart():
    fair = lp.control(scale_free(15), 0.0, reps=10, seed=3)
    assert fair["false_lengths"] == 0
    assert fair["data_ell"] is None
    assert 0.05 <= fair["control_at_or_above_data"] <= 1.0
    assert set(fair["literal_intercept"]) == {"1e+03", "1e+04", "1e+05"}
    # data whose collapse is 8 % off per doubling, against a control that assumes 0: the data's
    # chi2 lies above every draw of the control (it could have failed, and here it does)
    off = lp.control(_departed(0.08, seed=16), 0.0, reps=10, seed=4)
    assert off["control_at_or_above_data"] == 0.0
    # the same data against a control with the right departure: inside its distribution
    right = lp.control(_departed(0.08, seed=16), 0.08, reps=10, seed=4)
    assert right["control_at_or_above_data"] > 0.05


# --------------------------------------------------------------------------------------------
# the frozen excess at equal age
# --------------------------------------------------------------------------------------------


def _arrested(ell: int, c: float = 0.2) -> list[loc.Width]:
    """Widths wider than ``ell`` whose excess over the strip is frozen exactly at ``c``."""
    out = []
    for ly in (2 * ell, 4 * ell, 8 * ell):
        t = _times(ly, 1e4)
        g = c * (1 - ell / ly) + ell / ly * G(t / ell)
        out.append(loc.width_from_means(ly, t, g, 1e-4 * g))
    return out


def test_excess_at_equal_age_is_zero_under_arrest_and_negative_without():
    arrest = lp.excess_at_equal_age(_arrested(10), ages=(1e2, 1e3, 1e5), n_boot=5)
    assert set(arrest) == {"20/40", "40/80"}
    for v in arrest.values():
        vals = v["slope_[value,err]"]
        assert vals["1e+05"] is None  # beyond the age the pair reached
        for a in ("1e+02", "1e+03"):
            assert abs(vals[a][0]) < 1e-6
    free = lp.excess_at_equal_age(scale_free(17), ages=(1e2,), n_boot=5)
    assert all(v["slope_[value,err]"]["1e+02"][0] < -0.05 for v in free.values())


def test_equal_age_windows_are_the_same_age_for_every_pair():
    ws = scale_free(18)
    out = lp.excess_at_equal_age(ws, ages=(1e2,), n_boot=3)
    for w1, w2 in zip(ws[:-1], ws[1:], strict=True):
        ref = loc.excess_slope(w1, w2, 1e2 * w2.ly / 10, 1e2 * w2.ly, n_boot=3)
        assert out[f"{w1.ly}/{w2.ly}"]["slope_[value,err]"]["1e+02"][0] == pytest.approx(
            ref["slope"], rel=1e-3
        )


# --------------------------------------------------------------------------------------------
# the visited area: two-width windows and raw time
# --------------------------------------------------------------------------------------------


def test_visited_area_keeps_two_width_windows_and_adds_raw_windows():
    """Hand-built snapshots: between raw t = 1000 and 3000 exactly 3 rows of every column
    change whatever L_y (a relocating strip: beta = 1 in raw time); between ages 1 and 10
    every row changes (beta = 0 in t / L_y)."""
    rng = np.random.default_rng(0)
    snaps = {}
    for ly in (20, 40):
        st = sorted({1000, 3000, ly, 10 * ly})
        a = rng.random((3, len(st), ly, 4))
        a[:, st.index(3000)] = a[:, st.index(1000)]
        a[:, st.index(3000), :3] += 1.0  # three rows change
        a[:, st.index(10 * ly)] = a[:, st.index(ly)] + 1.0  # every row changes
        snaps[ly] = (a, st)
    area = loc._area_tests(snaps, n_boot=10, seed=0)
    raw = area["raw1000_to_3000"]
    assert raw["widths"] == 2 and raw["rows_per_column"] == [3.0, 3.0]
    assert raw["beta"] == pytest.approx(1.0)
    age = area["theta1_to_s10"]
    assert age["widths"] == 2 and age["beta"] == pytest.approx(0.0, abs=1e-9)


# --------------------------------------------------------------------------------------------
# the benchmark's e_inf variants and fixed-window P(d, t) ratios
# --------------------------------------------------------------------------------------------


def _bench():
    if "bench_localisation" in sys.modules:
        return sys.modules["bench_localisation"]
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_localisation.py"
    spec = importlib.util.spec_from_file_location("bench_localisation", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_localisation"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_e_inf_variants_recover_a_planted_correction():
    b = _bench()
    Ls = np.array([128, 256, 512, 1024, 2048, 4096], dtype=float)
    e = 0.23 - 0.05 * Ls ** (-2 / 3) + 0.4 / Ls
    v = b.e_inf_variants(Ls, e, np.full(Ls.size, 1e-6))
    assert v["128"]["L^-2/3 + L^-1"]["e_inf"] == pytest.approx(0.23, abs=1e-6)
    # without the L^-1 term the fit is biased and says so by its chi2
    assert abs(v["128"]["L^-2/3"]["e_inf"] - 0.23) > 1e-4
    assert v["128"]["L^-2/3"]["chi2_per_dof"] > 10


def test_pdt_ratios_are_the_fixed_window_amplitudes_with_errors():
    b = _bench()

    class R:  # the two members of an EnsembleResult that pdt_ratios reads
        def __init__(self, L, hist):
            self.config = type("C", (), {"lx": L})()
            self._h = hist

        def raw(self, name):
            assert name == "hamming_hist"
            return self._h

    rng = np.random.default_rng(0)
    res = {}
    for L, p in ((32, 0.1), (64, 0.2)):
        probs = np.zeros(20)
        probs[1], probs[2:9] = 1 - p, p / 7
        res[L] = R(L, rng.multinomial(4000, probs, size=(16, 1)))
    out = b.pdt_ratios(res, n_boot=200)
    r, err = out["ratio_per_doubling_[value,err]"]["32->64"]
    assert r == pytest.approx(2.0, abs=4 * err)
    assert 0 < err < 0.1
