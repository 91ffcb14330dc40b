"""The stronger ShearBand-v1 searches (shear_env.search, kernels in shear_env._search): exact
identities with brute force, the planner and greedy, replay through the env, and the counted
decision-time compute."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

import shear_env  # noqa: F401  (registers the envs)
from shear_env import _lookahead as LA
from shear_env import _search as S
from shear_env import reference as R
from shear_env import search
from shear_env.tuning import ScheduleSim

NK = len(R.LOOKAHEAD_VALUES)
SMALL = {"lx": 8, "ly": 8, "budget": 4}
SEEDS = [11, 12, 13]


def _view(kwargs, seeds, steps=0, policy=None):
    bench = R.Bench(R.ENV_V1, kwargs)
    env = bench.make(len(seeds))
    bench.reset(env, seeds, None)
    pol = policy or R.Greedy()
    for _ in range(steps):
        env.step(pol(env))
    return env, R.env_view(env)


def _run(name_or_policy, kwargs, seeds):
    pol = name_or_policy
    if isinstance(pol, str):
        pol = R.build_policy(pol, {})
    return R.run_episodes(R.Bench(R.ENV_V1, kwargs), pol, seeds), pol


@pytest.mark.parametrize("steps", [0, 2])
def test_expand_is_the_planners_rollout_bit_for_bit(steps):
    """Every candidate followed by greedy: the expand kernel's first reward and return equal
    the planner's rollout kernel's bit for bit; its band-search counter equals the planner's
    closed form (less greedy's own choice, which the planner adds)."""
    _, view = _view(SMALL, SEEDS, steps)
    plan = R.Planner(parallel=False)
    first, value = plan.values_of(view)
    ex = search._expander(view, plan.values, parallel=False)
    n = view.n
    par, cj = np.repeat(np.arange(n), NK), np.tile(np.arange(NK), n)
    left = view.steps_left[par]
    f2, v2, gnext, dps = ex.run(LA.source(view.state), par, cj, view.limits[par], left - 1,
                                view.penalty, keep=False)  # fmt: skip
    np.testing.assert_array_equal(f2.reshape(n, NK), first)
    np.testing.assert_array_equal(v2.reshape(n, NK), value)
    assert np.all(gnext[left > 1] >= 0) and np.all(gnext[left == 1] == -1)
    np.testing.assert_array_equal(dps.reshape(n, NK).sum(1) + NK, plan.dps(view))


def test_select_ranks_with_the_planners_tie_rule():
    score = np.array([1.0, 2.0, 2.0 - 1e-13, 0.5, 2.0])
    greedy = np.array([False, False, True, False, False])
    out = np.zeros(5, np.int64)
    assert S.select(score, greedy, 5, 1e-12, out) == 5
    assert out.tolist() == [2, 1, 4, 0, 3]  # the tied greedy continuation first
    assert S.select(score, np.zeros(5, bool), 2, 0.0, out) == 2 and out[:2].tolist() == [1, 4]


def test_beam_replays_bit_for_bit_in_the_gym_env():
    """The plan's actions, played in gym.make("ShearBand-v1"), pay exactly the predicted return;
    in the vector env too (run_episodes)."""
    beam = search.Beam(4, parallel=False)  # one policy object: a new plan each episode
    for seed in SEEDS:
        env = gym.make("ShearBand-v1", **SMALL)
        env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(beam(env))
            total += r
            done = term or trunc
        assert total == beam.predicted[0]
        assert beam.plans.shape == (1, SMALL["budget"])
    res, beam = _run(search.Beam(4), SMALL, SEEDS)
    np.testing.assert_array_equal(res["return"], beam.predicted)


@pytest.mark.parametrize("budget", [2, 3])
def test_wide_beam_is_exhaustive(budget):
    """Width >= 21**(budget-1) keeps every sequence: the beam's return is the brute-force best
    over all 21**budget sequences of deterministic refreshes (up to the 1e-12 tie rule)."""
    kw = {"lx": 5, "ly": 4, "budget": budget}
    seeds = [3, 4]
    _, view = _view(kw, seeds)
    sched = np.array(list(itertools.product(range(NK), repeat=budget)), np.int64)
    brute = ScheduleSim(view).returns(sched).max(axis=0)
    res, beam = _run(search.Beam(NK ** (budget - 1)), kw, seeds)
    assert np.all(np.abs(res["return"] - brute) <= R.TIE)
    np.testing.assert_array_equal(res["return"], beam.predicted)
    assert np.all(beam.dp_count == search.dp_beam(budget, NK ** (budget - 1)))
    narrow, _ = _run(search.Beam(2), kw, seeds)
    assert np.all(narrow["return"] <= brute + R.TIE)


def test_beam_of_width_one_is_the_planner():
    res, _ = _run(search.Beam(1), SMALL, SEEDS)
    plan, _ = _run("planner", SMALL, SEEDS)
    np.testing.assert_array_equal(res["return"], plan["return"])


def test_beam_is_never_worse_than_its_ranking_claims():
    """Each depth's top score is a simulated complete trajectory the beam keeps a continuation
    of, so the final return is at least every depth's top score (up to the tie rule), at least
    the planner's first prediction and at least greedy's return."""
    kw = {"lx": 8, "ly": 8, "budget": 6}
    res, beam = _run(search.Beam(3), kw, SEEDS)
    greedy, _ = _run("greedy", kw, SEEDS)
    _, view = _view(kw, SEEDS)
    planner = R.Planner()
    planner.choose(view)
    for i, scores in enumerate(beam.best_scores):
        assert len(scores) == kw["budget"]
        assert res["return"][i] >= max(scores) - kw["budget"] * R.TIE
        assert np.all(np.diff(scores) >= -2 * R.TIE)
    assert np.all(res["return"] >= planner.last_value - kw["budget"] * R.TIE)
    assert np.all(res["return"] >= greedy["return"] - kw["budget"] * R.TIE)


@pytest.mark.parametrize(("budget", "width"), [(4, 1), (4, 3), (5, 16), (3, 500)])
def test_beam_count_matches_its_closed_form(budget, width):
    kw = {"lx": 6, "ly": 6, "budget": budget}
    res, _ = _run(search.Beam(width), kw, SEEDS[:2])
    assert np.all(res["dp_count"] == search.dp_beam(budget, width))
    assert res["greedy_dps"] == NK * budget


def test_planner_first_k_ends():
    """k = 0 is greedy and k = budget the planner (returns and compute); a shortlist of all 21
    values at the first step is the planner for one step, then greedy."""
    g, _ = _run("greedy", SMALL, SEEDS)
    p, _ = _run("planner", SMALL, SEEDS)
    for k, ref in ((0, g), (SMALL["budget"], p)):
        res, _ = _run(search.PlannerFirstK(k), SMALL, SEEDS)
        np.testing.assert_array_equal(res["return"], ref["return"])
        np.testing.assert_array_equal(res["dp_count"], ref["dp_count"])
    one, _ = _run("planner_first1", SMALL, SEEDS)
    every, _ = _run("shortlist_all", SMALL, SEEDS)
    np.testing.assert_array_equal(every["return"], one["return"])
    np.testing.assert_array_equal(every["dp_count"], one["dp_count"])
    assert np.all(g["dp_count"] == NK * SMALL["budget"])
    assert np.all(one["return"] >= g["return"] - R.TIE)


def test_shortlists_candidates_and_compute():
    sl = search.Shortlist("limit3")
    assert sl.candidates(20, 0.52).tolist() == [9, 10, 11, 20]  # L -> 0.50 and its neighbours
    assert search.Shortlist("limit1").candidates(10, 0.52).tolist() == [10]
    assert search.Shortlist("mid5").candidates(3, 0.6).tolist() == [3, 6, 7, 8, 9, 10]
    assert search.Shortlist("all").candidates(3, 0.6).tolist() == list(range(NK))
    T = SMALL["budget"]
    res, pol = _run("shortlist_mid5", SMALL, SEEDS)
    _, view = _view(SMALL, SEEDS)
    g = R.Greedy().choose(view)
    n_cand = np.array([search.Shortlist("mid5").candidates(int(k), 0.5).size for k in g])
    per_rollout = 1 + (T - 1) * (NK + 1)
    np.testing.assert_array_equal(res["dp_count"], NK * T + n_cand * per_rollout)
    greedy, _ = _run("greedy", SMALL, SEEDS)
    assert np.all(res["return"] >= greedy["return"] - T * R.TIE)


def test_observation_policy_runs_through_run_episodes():
    """A policy reading observations (here: greedy's actions computed from the env) scores
    exactly as the solver it copies, with its declared compute."""
    greedy = R.Greedy()
    agent = R.ObservationPolicy(lambda obs, env: greedy(env), "copy", dps_per_step=NK)
    res, _ = _run(agent, SMALL, SEEDS)
    ref, _ = _run("greedy", SMALL, SEEDS)
    np.testing.assert_array_equal(res["return"], ref["return"])
    np.testing.assert_array_equal(res["dp_count"], ref["dp_count"])
    _, view = _view(SMALL, SEEDS)
    with pytest.raises(ValueError, match="reads observations"):
        agent.act(view)


def test_summary_reports_compute():
    out = {name: _run(name, SMALL, SEEDS)[0] for name in ("noop", "greedy", "planner")}
    rows = R.summarise(out)["policies"]
    assert rows["greedy"]["compute"]["x_greedy"] == 1.0
    assert rows["noop"]["compute"]["dp_per_episode"] == 0.0
    T = SMALL["budget"]
    want = sum(NK * (1 + (s - 1) * (NK + 1)) + NK for s in range(1, T + 1))
    assert rows["planner"]["compute"]["dp_per_episode"] == want


def test_every_search_name_builds_and_bad_inputs_are_refused():
    for name in R.SEARCH_POLICIES:
        pol = R.build_policy(name, {})
        assert pol.name == name and pol.needs_exact
    assert isinstance(R.build_policy("beam64", {}), R.Beam)  # re-exported
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="width"):
            search.Beam(bad)
    with pytest.raises(ValueError, match="k must"):
        search.PlannerFirstK(-1)
    with pytest.raises(ValueError, match="allowed: all, mid5"):
        search.Shortlist("nope")
    _, view = _view({**SMALL, "stochastic_refresh": 0.5}, SEEDS[:1])
    with pytest.raises(ValueError, match="stochastic_refresh=0"):
        search.Beam(2).plan(view)


def test_env_ids_come_from_the_envs():
    from shear_env import ENV_ID, ids

    assert (R.ENV_V0, R.ENV_V1) == (ids.ENV_ID_V0, ids.ENV_ID_V1)
    assert (R.ENV_V0, R.ENV_V1) == ("ShearBand-v0", "ShearBand-v1")
    assert R.ENV_V0 == ENV_ID


def test_rollout_over_the_planner_is_never_worse_than_the_planner():
    """Its planner completions are exact (the own-choice candidate's value is the planner's
    return), so its return is at least the planner's and at least its first prediction."""
    kw = {"lx": 8, "ly": 8, "budget": 5}
    res, _ = _run("rollout_planner", kw, SEEDS)
    plan, _ = _run("planner", kw, SEEDS)
    _, view = _view(kw, SEEDS)
    ro = search.RolloutPlanner()
    ro.choose(view)
    T = kw["budget"]
    assert np.all(res["return"] >= plan["return"] - T * R.TIE)
    assert np.all(res["return"] >= ro.last_value - T * R.TIE)
    assert np.all(ro.last_value >= plan["return"] - T * R.TIE)
    # the count: greedy's choice, then per step 21 greedy rollouts and 21 planner completions
    planner_from = [0] + [int(search.dp_beam(r, 1)) - NK for r in range(1, T)]
    want = sum(NK + NK * (1 + (r - 1) * (NK + 1)) + NK * planner_from[r - 1]
               for r in range(1, T + 1))  # fmt: skip
    assert np.all(res["dp_count"] == want)


def test_pareto_script_front_and_normalised_mean():
    """benchmarks/pareto_v1.py: its normalised mean is summarise's ``normalised_of_means``
    and its front keeps exactly the points no cheaper point matches."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "pareto_v1.py"
    spec = importlib.util.spec_from_file_location("pareto_v1", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = {name: _run(name, SMALL, SEEDS)[0] for name in ("noop", "greedy", "planner")}
    rows = R.summarise(out)["policies"]
    m, se = mod.norm_ci(out["greedy"]["return"], out["noop"]["return"], out["planner"]["return"])
    assert m == pytest.approx(rows["greedy"]["normalised_of_means"], abs=1e-12) and se > 0
    pts = [{"name": k, "x": x, "norm": y} for k, x, y in
           [("a", 0, 0.5), ("b", 1, 0.4), ("c", 1, 0.9), ("d", 5, 0.8), ("e", 9, 1.1)]]  # fmt: skip
    assert [p["name"] for p in mod.pareto_front(pts)] == ["a", "c", "e"]
