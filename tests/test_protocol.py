"""The benchmark protocol (docs/benchmark.md, "The protocol"): fresh seeds, the refusal of
tuning seeds, the scores (shear_env.scoring against rliable itself) and the one evaluation
loop and scoring shared by ``python -m shear_env.reference`` and ``python -m agents.evaluate``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.ensemble.plan import MAX_SEED
from shear_env import ENV_ID_V1, scoring
from shear_env import reference as R
from shear_env.checks import (
    HELD_OUT_SEEDS,
    PUBLISHED_SEEDS,
    TUNING_SEEDS,
    check_not_tuning,
    draw_fresh_seeds,
    is_fresh,
    parse_seeds,
    seeds_record,
)


# --- seeds -------------------------------------------------------------------------------------
def test_parse_seeds_ranges_and_fresh_draws():
    assert parse_seeds("3:9") == range(3, 9) and not is_fresh(parse_seeds("3:9"))
    a, b = parse_seeds("fresh:50"), parse_seeds("fresh:50")
    assert is_fresh(a) and len(a) == len(set(a)) == 50
    assert all(0 <= s <= MAX_SEED for s in a)
    assert not any(s in r for s in a for r in PUBLISHED_SEEDS.values())
    assert set(a).isdisjoint(b)  # OS entropy: two draws of 50 out of 2**63 never meet
    rec = seeds_record(a)
    assert rec["fresh"] is True and rec["source"] == "fresh:50" and rec["n"] == 50
    assert seeds_record(range(5, 9)) == {"fresh": False, "source": "5:9", "n": 4}


@pytest.mark.parametrize(
    "text, words",
    [
        ("fresh:0", "whole number N in 1 ... 100000"),
        ("fresh:x", "whole number N"),
        ("fresh:-3", "whole number N"),
        ("fresh:100001", "whole number N in 1 ... 100000"),
        ("a:b", "START:STOP"),
        ("7", "fresh:N"),
        ("5:5", "0 <= A < B"),
        ("0:1000000000000", "at most 100000"),
        (f"{2**63}:{2**63 + 1}", "2**63"),
    ],
)
def test_parse_seeds_refuses_bad_text(text, words):
    with pytest.raises(ValueError, match="--seeds") as e:
        parse_seeds(text, "--seeds")
    assert words in str(e.value)


def test_tuning_seeds_may_not_be_fresh():
    with pytest.raises(ValueError, match="evaluation only"):
        parse_seeds("fresh:4", "--tune-seeds", fresh=False)


def test_a_fresh_draw_that_hits_a_published_range_or_repeats_is_drawn_again():
    big = 7 * 10**18
    script = iter([5, 100_050, 10_100, big, big, -1, MAX_SEED + 1, 123_456_789, 63, 64])
    got = draw_fresh_seeds(3, draw=lambda: next(script))
    assert list(got) == [big, 123_456_789, 64]  # 64 is just past the tuning seeds 0:64
    with pytest.raises(ValueError, match="without 2 distinct seeds"):
        draw_fresh_seeds(2, draw=lambda: 42)


def test_evaluation_seeds_overlapping_the_tuning_seeds_are_refused():
    with pytest.raises(ValueError, match="--allow-tuning-seeds") as e:
        check_not_tuning(range(60, 70), TUNING_SEEDS)
    assert "60, 61, 62" in str(e.value) and "0:64" in str(e.value)
    with pytest.raises(ValueError, match="e.g. 3"):
        check_not_tuning([10**12, 3], TUNING_SEEDS)
    check_not_tuning(range(64, 70), TUNING_SEEDS)  # disjoint: fine
    check_not_tuning(range(0, 10), TUNING_SEEDS, allow=True)
    check_not_tuning(HELD_OUT_SEEDS, TUNING_SEEDS)


# --- scores ------------------------------------------------------------------------------------
def _returns(n: int, seed: int = 1, tie: bool = False) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    noop = rng.normal(1.5, 0.3, n)
    plan = noop + rng.gamma(2.0, 1.0, n)
    if tie:
        plan[3] = noop[3]  # R_planner == R_noop: the per-episode ratio is undefined
    return {
        "noop": noop,
        "greedy": noop + (plan - noop) * rng.uniform(0.0, 1.1, n),
        "heavy": noop + (plan - noop) * rng.standard_cauchy(n),
        "planner": plan,
    }


def _naive_headline_ci(ret, noop, plan, reps, seed, ci=0.95):
    """The stratified bootstrap written out: one RandomState draw per resample (rliable's)."""
    rs = np.random.RandomState(seed)
    vals = []
    for _ in range(reps):
        i = rs.choice(len(ret), (len(ret), 1))[:, 0]
        vals.append((ret[i].mean() - noop[i].mean()) / (plan[i].mean() - noop[i].mean()))
    return list(np.percentile(vals, [100 * (1 - ci) / 2, 100 * (1 + ci) / 2]))


def test_headline_is_the_normalised_mean_with_a_bootstrap_interval():
    ret = _returns(40)
    s = scoring.score(ret, reps=300)
    p = s["policies"]
    assert p["noop"]["normalised_mean"] == {"value": 0.0, "ci": [0.0, 0.0]}
    assert p["planner"]["normalised_mean"] == {"value": 1.0, "ci": [1.0, 1.0]}
    g, n0, p1 = ret["greedy"], ret["noop"], ret["planner"]
    want = (g.mean() - n0.mean()) / (p1.mean() - n0.mean())
    assert p["greedy"]["normalised_mean"]["value"] == pytest.approx(want, rel=1e-14)
    lo, hi = p["greedy"]["normalised_mean"]["ci"]
    assert [lo, hi] == pytest.approx(_naive_headline_ci(g, n0, p1, 300, 0), rel=1e-12)
    assert lo < want < hi
    norm = (g - n0) / (p1 - n0)
    q = np.sort(norm)[10:30]  # the IQM of 40 values: the middle 20
    assert p["greedy"]["iqm"]["value"] == pytest.approx(q.mean(), rel=1e-14)
    d = g - ret["planner"]
    pd = p["greedy"]["paired"]["planner"]
    assert pd["mean"] == pytest.approx(d.mean()) and pd["se"] == pytest.approx(
        d.std(ddof=1) / np.sqrt(40)
    )
    assert pd["z"] == pytest.approx(pd["mean"] / pd["se"])
    assert p["greedy"]["paired"]["greedy"] == {"mean": 0.0, "se": 0.0, "z": None}
    # the same returns give the same numbers whatever else is scored with them
    alone = scoring.score({k: ret[k] for k in ("noop", "greedy", "planner")}, reps=300)
    assert alone["policies"]["greedy"] == p["greedy"]


@pytest.mark.slow  # rliable / matplotlib / torch imports, several seconds
@pytest.mark.parametrize("layout", ["one stratum", "four strata", "undefined episode"])
def test_numpy_engine_reproduces_rliable(layout):
    ret = _returns(40, tie=layout == "undefined episode")
    strata = [np.arange(10 * i, 10 * i + 10) for i in range(4)] if layout == "four strata" else None
    fast = scoring.score(ret, strata=strata, reps=60)
    slow = scoring.score(ret, strata=strata, reps=60, engine="rliable")
    for name in ret:
        for key in ("normalised_mean", "iqm"):
            a, b = fast["policies"][name][key], slow["policies"][name][key]
            assert a["value"] == pytest.approx(b["value"], rel=1e-12, abs=1e-15)
            assert a["ci"] == pytest.approx(b["ci"], rel=1e-12, abs=1e-15), (name, key)
    if layout == "undefined episode":
        assert fast["policies"]["greedy"]["n_undefined"] == 1


@pytest.mark.slow  # rliable / matplotlib / torch imports, several seconds
def test_profiles_reproduce_rliable():
    ret = _returns(30)
    norm = {k: scoring.normalised(v, ret["noop"], ret["planner"]) for k, v in ret.items()}
    a = scoring.profiles(norm, reps=40)
    b = scoring.profiles(norm, reps=40, engine="rliable")
    for name in norm:
        for key in ("profile", "lo", "hi"):
            np.testing.assert_allclose(a["policies"][name][key], b["policies"][name][key])
    tau = a["taus"].index(0.5)
    assert a["policies"]["greedy"]["profile"][tau] == np.mean(norm["greedy"] > 0.5)


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"returns": {"noop": np.ones(3)}}, "'planner'"),
        ({"returns": {"noop": np.ones(3), "planner": np.ones(4)}}, "same episodes"),
        ({"strata": [np.arange(2), np.arange(2, 5)]}, "equal-sized"),
        ({"reps": 0}, "reps"),
        ({"ci": 1.0}, "ci must"),
        ({"engine": "magic"}, "engine"),
    ],
)
def test_score_refuses_bad_input(kwargs, words):
    args = {"returns": _returns(6), **kwargs}
    with pytest.raises(ValueError, match=words):
        scoring.score(**args)


def test_missing_rliable_names_the_extra(monkeypatch):
    import builtins

    real = builtins.__import__

    def no_rliable(name, *a, **k):
        if name.startswith("rliable"):
            raise ImportError("No module named 'rliable'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rliable)
    with pytest.raises(ImportError, match=r"pip install 'shearband\[agents\]'"):
        scoring.score(_returns(6), reps=5, engine="rliable")
    scoring.score(_returns(6), reps=5)  # the default engine needs no rliable


# --- the command lines -------------------------------------------------------------------------
SOLVERS = "noop,greedy,greedy2,planner"


def test_reference_cli_fresh_seeds_are_recorded_and_scored(tmp_path, capsys):
    out = tmp_path / "ref.json"
    argv = ["--lx", "4", "--ly", "4", "--seeds", "fresh:6", "--policies", SOLVERS,
            "--bootstrap-reps", "50", "--json", "--out", str(out), "--no-progress"]  # fmt: skip
    assert R.main(argv) == 0
    run = json.loads(capsys.readouterr().out)
    assert run["seed_source"]["fresh"] is True and run["seed_source"]["source"] == "fresh:6"
    assert len(run["seeds"]) == len(set(run["seeds"])) == 6
    assert not any(s in r for s in run["seeds"] for r in PUBLISHED_SEEDS.values())
    returns = {k: np.array(v["return"]) for k, v in run["per_seed"]["policies"].items()}
    assert run["scores"]["policies"] == scoring.score(returns, reps=50)["policies"]
    assert "normalised" in run["per_seed"]["policies"]["greedy"]  # kept, not the headline
    # a second fresh run of the same configuration replaces the first in --out
    assert R.main(argv) == 0
    data = json.loads(out.read_text())
    assert len(data["runs"]) == 1
    assert next(iter(data["runs"].values()))["seeds"] != run["seeds"]


def test_reference_cli_refuses_tuning_seeds_for_tuned_policies(monkeypatch, capsys):
    monkeypatch.setattr(R, "tune", lambda *a, **k: pytest.fail("tuned before the check"))
    with pytest.raises(SystemExit) as e:
        R.main(["--lx", "4", "--ly", "4", "--seeds", "60:70", "--policies", "noop,guard,planner"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "overlap the tuning seeds 0:64" in err and "--allow-tuning-seeds" in err
    with pytest.raises(SystemExit) as e:
        R.main(["--tune-seeds", "fresh:8"])
    assert e.value.code == 2 and "evaluation only" in capsys.readouterr().err
    # untuned policies have seen no seeds: no refusal
    argv = ["--lx", "4", "--ly", "4", "--seeds", "0:2", "--policies", "noop,planner",
            "--bootstrap-reps", "5", "--no-progress"]  # fmt: skip
    assert R.main(argv) == 0


@pytest.mark.slow  # rliable / matplotlib / torch imports, several seconds
def test_reference_cli_draws_performance_profiles(tmp_path):
    out, figs = tmp_path / "ref.json", tmp_path / "figs"
    R.main(["--lx", "4", "--ly", "4", "--seeds", "fresh:5", "--policies", SOLVERS,
            "--bootstrap-reps", "20", "--out", str(out), "--no-progress"])  # fmt: skip
    assert R.main(["--out", str(out), "--figures", str(figs)]) == 0
    png = figs / "benchmark_profiles.png"
    assert png.is_file() and png.read_bytes()[:4] == b"\x89PNG"


class _ConstantAgent:
    """A stand-in for a loaded PPO policy: the paper's [0, 1] refresh (center 0.5, width 1)."""

    def predict(self, obs):
        n = obs["state"].shape[0]
        return np.tile(np.array([0.0, 1.0], np.float32), (n, 1)), None


@pytest.mark.slow  # rliable / matplotlib / torch imports, several seconds
def test_agents_evaluate_scores_exactly_as_the_reference_cli(monkeypatch, capsys):
    from agents import evaluate as E

    calls = []
    real = R.run_episodes

    def counting(bench, policy, *a, **k):
        calls.append(policy.name)
        return real(bench, policy, *a, **k)

    monkeypatch.setattr(R, "run_episodes", counting)
    monkeypatch.setattr(E, "V1_REFERENCES", tuple(SOLVERS.split(",")))
    monkeypatch.setattr(E, "V1_MODEL_FREE", ())
    seeds = parse_seeds("fresh:5")
    bench = R.Bench(ENV_ID_V1, {"lx": 4, "ly": 4})
    res = E._v1_condition(_ConstantAgent(), bench, seeds, None, {}, reps=40)
    assert calls[0] == "ppo" and calls[1:] == SOLVERS.split(",")  # one loop for all
    assert res["seed_source"]["fresh"] and res["seeds"] == list(seeds)
    # the agent plays [0, 1] at every step, as the noop: the same returns
    np.testing.assert_array_equal(res["returns"]["ppo"], res["returns"]["noop"])
    assert res["scores"]["policies"]["ppo"]["normalised_mean"]["value"] == 0.0
    # the CLI draws its own fresh seeds: hand it the same ones through its parser
    monkeypatch.setattr(
        "shear_env.reference_cli.parse_seeds", lambda t, w, **k: seeds if w == "--seeds" else
        parse_seeds(t, w, **k)
    )  # fmt: skip
    assert R.main(["--lx", "4", "--ly", "4", "--seeds", "fresh:5", "--policies", SOLVERS,
                   "--bootstrap-reps", "40", "--json", "--no-progress"]) == 0  # fmt: skip
    run = json.loads(capsys.readouterr().out)
    assert run["seeds"] == list(seeds)
    for name in SOLVERS.split(","):
        assert run["scores"]["policies"][name] == res["scores"]["policies"][name], name


def test_agents_evaluate_refuses_mixed_and_tuning_seeds(capsys):
    from agents import evaluate as E

    model = "agents/models/ShearBand-v1_16x16_greedyprior.safetensors"
    for argv, words in (
        ([model, "--seeds", "fresh:3", "--corner-seeds", "200000:200003"], "mix fresh"),
        ([model, "--seeds", "5:9"], "overlap the tuning seeds 0:64"),
        ([model, "--seeds", "fresh:3", "--train-seeds", "fresh:3"], "evaluation only"),
        ([model, "--seeds", "fresh:0"], "whole number N"),
    ):
        with pytest.raises(SystemExit) as e:
            E.main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err, err


def test_the_expensive_searches_run_only_when_named(tmp_path, capsys):
    """The default policy list is every v1 policy but ``reference_cli.EXPENSIVE`` (beams and
    the rollout over the planner: minutes to an hour per table); named, they run."""
    from shear_env import reference, reference_cli

    argv = ["--lx", "4", "--ly", "4", "--seeds", "100:102", "--tune-seeds", "0:2", "--json",
            "--no-progress"]  # fmt: skip
    assert reference_cli.main(argv) == 0
    run = json.loads(capsys.readouterr().out)
    ran = set(run["per_seed"]["policies"])
    assert ran == set(reference.POLICIES) - set(reference_cli.EXPENSIVE)
    assert reference_cli.main([*argv, "--policies", "greedy,beam16"]) == 0
    assert set(json.loads(capsys.readouterr().out)["per_seed"]["policies"]) == {"greedy", "beam16"}
