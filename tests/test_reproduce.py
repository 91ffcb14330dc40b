"""``shearband reproduce``: targets, presets, saved results, redraws, and the ell tests."""

from __future__ import annotations

import json
import logging
import math
import zlib
from pathlib import Path

import numpy as np
import pytest

import core
from shearband import reproduce as R
from shearband.cli import main
from shearband.reproduce import fig_localisation
from shearband.reproduce.presets import check_preset, load_preset
from shearband.reproduce.runs import cache_record, run_seed

PNG = b"\x89PNG\r\n\x1a\n"


def test_time_grid_is_common_to_every_length():
    a, b = R.time_grid(1000), R.time_grid(64000)
    assert a[0] == 0 and a[-1] == 1000 and b[-1] == 64000
    assert set(a[:-1]) <= set(b)  # the same points, whatever the run's length
    assert all(x < y for x, y in zip(b, b[1:], strict=False))
    assert R.time_grid(0) == (0,)


def test_targets_follow_the_papers_numbering():
    numbers = [t.number for t in R.TARGETS if t.number is not None]
    assert numbers == list(range(3, 16))
    assert R.resolve(["all"]) == list(R.TARGETS)
    assert [t.name for t in R.resolve(["pdt", "fig3"])] == ["fig3", "fig13"]
    with pytest.raises(ValueError, match="unknown figure"):
        R.resolve(["fig99"])


def test_presets_build_valid_plans_and_quick_stays_quick():
    for preset in R.PRESETS:
        ctx = R.Context(preset, Path("."))
        plans = R.plan(list(R.TARGETS), ctx)
        assert len({p.name for p in plans}) == len(plans)
        # every case has its own seed: comparisons between cases (z-tests) are independent
        assert len({p.seed for p in plans}) == len(plans)
        for p in plans:
            assert isinstance(p, core.ensemble.EnsemblePlan) and p.steps >= 0 and p.samples >= 1
            assert p.seed == run_seed(p.name, 0) == zlib.crc32(p.name.encode())
    quick = sum(map(R.cost, R.plan(list(R.TARGETS), R.Context("quick", Path(".")))))
    paper = sum(map(R.cost, R.plan(list(R.TARGETS), R.Context("paper", Path(".")))))
    assert quick < 7e11  # about 6 minutes of two cores at ~1.5e9 element-steps/s
    assert paper > 100 * quick
    # the paper's own sizes
    pp = R.PARAMS["paper"]
    assert pp["maps"]["L"] == 256 and pp["sizes"]["L"] == (32, 64, 128, 256, 512)
    assert pp["pdt"]["cases"][0][:2] == (64, 10_000) and pp["rough"]["L"] == (64, 128, 256, 512)
    # Fig. 14's pairs are compared at equal t: the largest size reaches t/L >= 1e3
    assert pp["rough"]["steps"] >= 1000 * max(pp["rough"]["L"])


def _preset_text(name):
    import tomllib

    return tomllib.loads(
        (Path(R.__file__).parent / "presets" / f"{name}.toml").read_text(encoding="utf-8")
    )


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda d: d.pop("maps"), r"missing section\(s\) \['maps'\]"),
        (lambda d: d.update(extra={}), r"unknown section\(s\) \['extra'\]"),
        (lambda d: d["age"].pop("t_age"), r"\[age\] .*missing key\(s\) \['t_age'\]"),
        (lambda d: d["age"].update(tage=3), r"\[age\] has unknown key\(s\) \['tage'\]"),
        (lambda d: d["age"].update(L=0), r"\[age\] L = 0: must be a whole number >= 1"),
        (lambda d: d["age"].update(L=True), r"\[age\] L = True: must be a whole number"),
        (lambda d: d["long"].update(tmax_Ly="1e4"), r"\[long\] tmax_Ly = '1e4': must be a fin"),
        (lambda d: d["high"].update(rho=[]), r"\[high\] rho = \[\]: must be a non-empty list"),
        (lambda d: d["pdt"].update(cases=[[64, 100]]), r"\[pdt\] cases = .*\[L, t, samples\]"),
        (lambda d: d["sizes"]["samples"].pop(), r"\[sizes\] lists of one length.*L has 2"),
        (lambda d: d.update(maps=3), r"maps must be a table \[maps\]"),
    ],
)
def test_a_bad_preset_is_refused_naming_its_section_and_key(edit, words):
    d = _preset_text("tiny")
    assert check_preset(d, "tiny.toml") == R.PARAMS["tiny"]  # the file as shipped is valid
    edit(d)
    with pytest.raises(ValueError, match=words):
        check_preset(d, "tiny.toml")
    with pytest.raises(ValueError, match="preset must be one of quick, paper, tiny"):
        load_preset("huge")


def test_presets_are_immutable_tuples_of_the_files_values():
    tiny = R.PARAMS["tiny"]
    assert tiny["sizes"]["L"] == (8, 16) and tiny["pdt"]["cases"][0] == (16, 200, 8)
    assert isinstance(tiny["long"]["tmax_Ly"], int) and isinstance(tiny["long"]["ratios"][0], float)
    assert load_preset("paper") == R.PARAMS["paper"]


def test_a_runs_seed_is_the_base_seed_above_the_crc_of_its_name():
    ctx = R.Context("tiny", Path("."), seed=3)
    for p in R.plan(list(R.TARGETS), ctx):
        assert p.seed == 3 * 2**32 + zlib.crc32(p.name.encode())
        rec = cache_record(p)
        assert rec["key"] == p.name and rec["seed"] == p.seed
        assert rec["snapshot_times"] is None or "snapshots" in p.observables
    # the same key gets the same seed whatever else is run; other keys get other seeds
    names = [p.name for p in R.plan(list(R.TARGETS), ctx)]
    assert len({run_seed(n, 3) for n in names}) == len(names)


def test_tiny_figures_write_results_pngs_and_sane_numbers(tmp_path):
    m = R.reproduce(["fig6", "fig13"], "tiny", tmp_path, progress=False, log=lambda s: None)
    for name in ("repro_fig6_hamming.png", "repro_fig13_pdt.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG
    keys = m["targets"]["fig6"]["runs"] + m["targets"]["fig13"]["runs"]
    for key in keys:
        r = core.load_result(tmp_path / "data" / key)
        spec = json.loads((tmp_path / "data" / key / "spec.json").read_text())
        assert r.meta["version"] == core.__version__ and r.meta["command"].startswith("shearband")
        assert r.seed == spec["spec"]["seed"] and r.config.to_dict() == spec["spec"]["config"]
    h = m["targets"]["fig6"]["metrics"]["mean_d_over_Lx"]
    for v in h.values():
        vals = [x for x in v if x is not None]
        assert vals and all(0 <= x <= 1 for x in vals)
        assert v[0] is None or v[0] > 0.5  # t/L = 0.1: consecutive bands barely overlap
    pdt = m["targets"]["fig13"]["metrics"]
    for case in [*pdt["t_in_units_of_L"].values(), *pdt["t_in_steps"].values()]:
        assert case["events_d_ge_1"] > 0 and 0 <= case["P0"] <= 1
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert set(saved["targets"]) == {"fig6", "fig13"}


def test_no_run_redraws_from_saved_results_only(tmp_path):
    R.reproduce(["fig4"], "tiny", tmp_path, progress=False, log=lambda s: None)
    png = tmp_path / "repro_fig4_avrho.png"
    spec = next((tmp_path / "data").iterdir()) / "spec.json"
    stamp = spec.stat().st_mtime_ns
    png.unlink()
    assert main(["reproduce", "avrho", "--preset", "tiny", "--out", str(tmp_path), "--no-run"]) == 0
    assert png.read_bytes()[:8] == PNG and spec.stat().st_mtime_ns == stamp
    with pytest.raises(SystemExit, match="no saved result"):
        main(["reproduce", "fig5", "--preset", "tiny", "--out", str(tmp_path / "x"), "--no-run"])


def test_cli_records_the_command_and_rejects_bad_figures(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["reproduce", "fig7", "--preset", "tiny", "--out", str(out), "--seed", "3", "--quiet"]
    assert main(argv) == 0
    key = json.loads((out / "metrics.json").read_text())["targets"]["fig7"]["runs"][0]
    r = core.load_result(out / "data" / key)
    assert r.meta["command"] == "shearband " + " ".join(argv)
    m = json.loads((out / "metrics.json").read_text())["targets"]["fig7"]["metrics"]
    assert m["sum_n_a_equals_t"] is True  # sigma_cum(L_y - 1) = t
    lines = capsys.readouterr().out.splitlines()  # the CLI prints the progress lines
    assert lines[0] == "shearband reproduce: 1 target(s), 1 run(s), preset tiny, ~" + (
        f"{R.cost(R.plan(R.resolve(['fig7']), R.Context('tiny', out, 3))[0]):.3g} "
        f"element-steps -> {out}"
    )
    assert lines[1].startswith("fig7 (age): a) n_a(y) up to t = 1000")
    assert lines[-1].startswith(f"wrote {out / 'metrics.json'} and {out / 'summary.md'} (")
    with pytest.raises(SystemExit, match="unknown figure"):
        main(["reproduce", "fig2", "--preset", "tiny", "--out", str(out)])


def test_the_library_logs_instead_of_printing(tmp_path, capsys, caplog):
    with caplog.at_level(logging.INFO, logger="shearband.reproduce"):
        R.reproduce(["fig7"], "tiny", tmp_path, progress=False)
    assert capsys.readouterr().out == ""
    said = [r.getMessage() for r in caplog.records if r.name.startswith("shearband.reproduce")]
    assert said[0].startswith("shearband reproduce: 1 target(s), 1 run(s), preset tiny")
    assert any(s.startswith("  run age_L16_t256_s2: site 16x16") for s in said)
    with pytest.raises(ValueError, match="no saved result for 'age_L16_t256_s2'"):
        R.reproduce(["fig7"], "tiny", tmp_path, seed=1, run=False, log=lambda s: None)


def _synthetic_wide(ell: int | None, theta: float = 10.0, lys=(5, 10, 20, 40, 80, 160), smax=1e3):
    """Ensembles of 4 noisy samples whose mean obeys the crude localisation model with a
    length ``ell`` (``None``: the scale-free family ``G(t / L_y)``, no length)."""

    def G(s):
        return 0.5 / np.sqrt(1.0 + s)

    rng = np.random.default_rng(0)
    out = []
    c = G(theta)
    for ly in lys:
        t = np.asarray(R.time_grid(int(smax * ly), 10), float)
        g = G(t / ly)
        if ell is not None and ly > ell:
            late = c * (1 - ell / ly) + ell / ly * G(np.maximum(t - theta * (ly - ell), 1) / ell)
            g = np.where(t < theta * ly, g, late)
        g = g * (1 + 0.01 * rng.standard_normal((4, t.size)))
        cfg = core.ModelConfig(lattice="site", lx=5, ly=ly)
        data = {"avrho": 1.0 - g}
        out.append(core.EnsembleResult(cfg, int(t[-1]), 4, 0, t.astype(np.int64), data, {}))
    return out


# 20 and None (a length, and none) in the fast tier; 40 (the same path, a longer length) is slow
@pytest.mark.parametrize("ell", [20, pytest.param(40, marks=pytest.mark.slow), None])
def test_the_ell_tests_find_a_planted_length_and_no_other(ell):
    tests = fig_localisation.tests_of(_synthetic_wide(ell), n_boot=6)
    assert tests["crude_fit"]["ell"] == ell
    assert tests["with_control"]["claim_length"] is (ell is not None)
    slopes = [v["late_slope"] for k, v in tests["frozen_excess"].items()]
    if ell is None:  # no arrest: G ~ s^-1/2, and so is the excess
        assert all(s == pytest.approx(-0.5, abs=0.1) for s in slopes)
    else:  # flat once both widths exceed ell
        above = [
            v["late_slope"]
            for k, v in tests["frozen_excess"].items()
            if int(k.split("/")[0]) >= ell
        ]
        assert above and all(abs(s) < 0.03 for s in above)


def test_numerical_helpers():
    x = np.logspace(0, 3, 30)
    assert R.loglog_slope(x, 5 * x**-3.0, 1, 1e3)[0] == pytest.approx(-3.0)
    assert R.interp_loglog(x, x**2, [10.0])[0] == pytest.approx(100.0)
    assert math.isnan(R.interp_loglog(x, x, [1e4])[0])
    assert R.spread([1.0, 2.0, None, float("nan")]) == 2.0


@pytest.mark.slow
def test_quick_preset_makes_every_figure(tmp_path):
    m = R.reproduce(["all"], "quick", tmp_path, progress=False, log=lambda s: None)
    assert set(m["targets"]) == {t.name for t in R.TARGETS}
    for e in m["targets"].values():
        for p in e["png"]:
            assert (tmp_path / p).read_bytes()[:8] == PNG
    fig14 = m["targets"]["fig14"]["metrics"]
    assert 0.15 < fig14["e_star_extrapolated_L_to_inf"] < 0.3
    pdt = m["targets"]["fig13"]["metrics"]["t_in_units_of_L"]
    assert all(-4.5 < c["slope_d_2_to_L/4"] < -2 for c in pdt.values())
    fig5 = m["targets"]["fig5"]["metrics"]["spread_over_L"]
    assert fig5["1"] < 1.2 and fig5["10"] < 1.5  # t/L collapses 0.5 - rho_SB


def test_durable_sweep_path_equals_the_direct_runs_and_resumes(tmp_path):
    """The paper preset's path (one durable sweep, here on an in-process Dask cluster of two
    one-thread workers: the sweep's path is under test, not the worker processes, which
    tests/test_sweep.py covers) gives the same ensembles as running each spec directly; a
    rerun computes nothing."""
    pytest.importorskip("dask.distributed")
    from dask.distributed import Client, LocalCluster

    direct = tmp_path / "direct"
    R.reproduce(["fig6"], "tiny", direct, progress=False, log=lambda s: None)
    swept = tmp_path / "swept"
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                           dashboard_address=None)  # fmt: skip
    with cluster, Client(cluster) as client:
        R.reproduce(["fig6"], "tiny", swept, progress=False, log=lambda s: None, client=client)
    keys = json.loads((direct / "metrics.json").read_text())["targets"]["fig6"]["runs"]
    for key in keys:
        a, b = core.load_result(direct / "data" / key), core.load_result(swept / "data" / key)
        for name in a.data:
            np.testing.assert_array_equal(a.raw(name), b.raw(name))
    assert list((swept / "sweep" / "chunks").glob("*/*.npz"))
    ctx = R.Context("tiny", swept)
    assert R.run_as_sweep(ctx, R.plan(R.resolve(["fig6"]), ctx)) == 0  # all saved: no work
