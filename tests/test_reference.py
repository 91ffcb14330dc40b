"""The reference solvers of ShearBand-v1: the look-ahead kernel, greedy, the rollout planner,
the bound and the CLI, each against a brute-force twin or an exact invariant."""

from __future__ import annotations

import numpy as np
import pytest

from core import ModelConfig, minimal_band
from core.batch import BatchState
from shear_env._lookahead import grid_values, lookahead

VALUES = np.linspace(0.0, 1.0, 21)


def _state(lattice, boundary, dtype, lx, ly, n, seed, steps=3):
    """A BatchState of n lattices a few paper steps after their reset (bands moved)."""
    cfg = ModelConfig(lattice=lattice, boundary=boundary, dtype=dtype, lx=lx, ly=ly)
    s = BatchState(cfg, n)
    rng = np.random.default_rng(seed)
    for i in range(n):
        s.reset(i, rng)
    s.advance(steps, rng.random((n, steps, lx)), s.ranges((0.0, 1.0)), parallel=False)
    return s


def _brute_f(state, i, v, lattice, boundary):
    """f(v) by brute force: copy the field, set the band to v, core.minimal_band."""
    lx = state.config.lx
    band = state.bands[i]
    if state.levels:  # in grid integers, so that the sum is exact
        grid = state.fields[i].T.astype(np.float64)
        ka, kb = state.config.to_grid(v, v)
        assert ka == kb
        grid[band, np.arange(lx)] = ka
        _, cost = minimal_band(grid, lattice, boundary)
        return cost / lx / state.levels
    rho = np.array(state.public_field(i))
    rho[band, np.arange(lx)] = np.asarray(v, state.dtype)
    _, cost = minimal_band(rho, lattice, boundary)
    return cost / lx


@pytest.mark.parametrize("lattice", ["site", "tilted"])
@pytest.mark.parametrize("boundary", ["periodic", "open"])
@pytest.mark.parametrize("dtype", ["float64", "float32", "uint16"])
@pytest.mark.parametrize("shape", [(1, 2), (5, 4), (16, 16), (7, 12), (6, 5)])
def test_lookahead_matches_brute_force(lattice, boundary, dtype, shape):
    lx, ly = shape
    if lattice == "tilted" and boundary == "periodic" and ly % 2:
        pytest.skip("a periodic tilted lattice needs an even Ly")
    n = 3
    state = _state(lattice, boundary, dtype, lx, ly, n, seed=lx * 100 + ly)
    for parallel in (False, True):
        out = np.full((n, VALUES.size), np.nan)
        lookahead(state, VALUES, out, parallel=parallel)
        want = np.array(
            [[_brute_f(state, i, v, lattice, boundary) for v in VALUES] for i in range(n)]
        )
        np.testing.assert_array_equal(out, want)


@pytest.mark.parametrize("dtype", ["float64", "uint16"])
@pytest.mark.parametrize("lattice", ["site", "tilted"])
def test_lookahead_is_the_band_density_after_the_refresh(dtype, lattice):
    """f(v) equals, bit for bit, the band density the core finds after refreshing [v, v]."""
    lx, ly, n = 8, 6, 4
    state = _state(lattice, "periodic", dtype, lx, ly, n, seed=7)
    out = np.empty((n, VALUES.size))
    lookahead(state, VALUES, out)
    for k, v in enumerate(VALUES):
        s = BatchState(state.config, n)
        for name in ("fields", "bands", "costs", "totals"):
            getattr(s, name)[:] = getattr(state, name)
        s.advance(1, np.random.default_rng(k).random((n, 1, lx)), s.ranges((v, v)), parallel=False)
        np.testing.assert_array_equal(out[:, k], [s.band_density(i) for i in range(n)])


def test_lookahead_grid_values_match_batchstate_ranges():
    """Off-grid values map to the grid as BatchState.ranges maps the range (v, v)."""
    state = _state("site", "periodic", "uint16", 4, 4, 1, seed=0)
    v = np.array([0.0, 1.0 / 3.0, 0.5, 0.123456789, 1.0, 1e-9, 1 - 1e-9])
    q = grid_values(state, v)
    for vi, qi in zip(v, q, strict=True):
        ab = state.ranges((vi, vi))
        assert ab[0, 0, 0] == ab[0, 0, 1] == qi
    brute = [_brute_f_grid(state, qi) for qi in q]
    out = np.empty((1, v.size))
    lookahead(state, v, out)
    np.testing.assert_array_equal(out[0], brute)


def _brute_f_grid(state, qi):
    lx = state.config.lx
    grid = state.fields[0].T.astype(np.float64)
    grid[state.bands[0], np.arange(lx)] = qi
    return minimal_band(grid)[1] / lx / state.levels


def test_lookahead_rejects_bad_arguments():
    state = _state("site", "periodic", "float64", 4, 4, 2, seed=0)
    out = np.empty((2, 3))
    with pytest.raises(ValueError, match="values must lie in"):
        lookahead(state, np.array([0.0, 1.5, 0.2]), out)
    with pytest.raises(ValueError, match="values must lie in"):
        lookahead(state, np.array([0.0, np.nan, 0.2]), out)
    with pytest.raises(ValueError, match="1-D"):
        lookahead(state, np.zeros((3, 1)), out)
    with pytest.raises(ValueError, match=r"out must be .* shape \(2, 3\)"):
        lookahead(state, np.zeros(3), np.empty((2, 4)))
    with pytest.raises(ValueError, match="out must be"):
        lookahead(state, np.zeros(3), np.empty((2, 3), np.float32))
    with pytest.raises(ValueError, match="BatchState"):
        lookahead(object(), np.zeros(3), out)
    hier = BatchState(ModelConfig(lattice="hierarchical", generation=2), 1)
    with pytest.raises(ValueError, match="hierarchical"):
        lookahead(hier, np.zeros(3), np.empty((1, 3)))


# --- solvers -----------------------------------------------------------------------------------
import copy  # noqa: E402
import json  # noqa: E402

from shear_env import reference as R  # noqa: E402
from shear_env.params import refresh_from_action  # noqa: E402
from shear_env.v1 import LOOKAHEAD_VALUES, ShearBandV1Env, ShearBandV1VectorEnv  # noqa: E402

TINY = [
    {"lx": 4, "ly": 4},
    {"lx": 5, "ly": 4, "lattice": "tilted"},
    {"lx": 4, "ly": 5, "boundary": "open"},
    {"lx": 6, "ly": 4, "dtype": "uint16"},
]


def _vec(n, seed=0, options=None, **kw):
    env = ShearBandV1VectorEnv(n, parallel=False, **kw)
    env.reset(seed=seed, options=options)
    return env


def _brute_greedy(env):
    """Greedy's choices by brute force: f from core.minimal_band, g, ties to the smallest v."""
    view = R.env_view(env)
    s = view.state
    lat, bnd = s.config.lattice, s.config.boundary
    out = []
    for i in range(s.n):
        f = np.array([_brute_f(s, i, v, lat, bnd) for v in LOOKAHEAD_VALUES])
        g = LOOKAHEAD_VALUES - f - view.penalty * np.maximum(f - view.limits[i], 0.0)
        out.append(int(np.flatnonzero(g >= g.max() - R.TIE)[0]))
    return np.array(out)


@pytest.mark.parametrize("kw", TINY)
def test_greedy_matches_brute_force(kw):
    env = _vec(3, seed=11, **kw)
    greedy = R.Greedy()
    for _ in range(env.budget):
        k = greedy.choose(R.env_view(env))
        np.testing.assert_array_equal(k, _brute_greedy(env))
        env.step(greedy(env))


def test_greedy_one_step_reward_is_g():
    """The env's band density after greedy's [v, v] is f(v') bit for bit (v': the value of
    the float32 action), and its reward is g(v) up to v' - v."""
    env = _vec(4, seed=5, lx=8, ly=8)
    greedy = R.Greedy()
    _, applied = R.refresh_actions(LOOKAHEAD_VALUES, "center_width")
    assert np.abs(applied - LOOKAHEAD_VALUES).max() < 1e-7
    f = np.zeros((4, LOOKAHEAD_VALUES.size))
    for _ in range(env.budget):
        view = R.env_view(env)
        k = greedy.choose(view)
        lookahead(view.state, applied, f)
        fk = f[np.arange(4), k]
        g = LOOKAHEAD_VALUES[k] - fk - view.penalty * np.maximum(fk - view.limits, 0.0)
        _, r, _, _, info = env.step(greedy(env))
        np.testing.assert_array_equal(info["band_density"], fk)
        np.testing.assert_allclose(r, g, rtol=0, atol=1e-6)


def _env_rollout_values(env, i):
    """The planner's candidate returns by brute force: deep copies of the env itself, each
    stepped with [v, v] and then greedy to the end of the budget."""
    acts, _ = R.refresh_actions(LOOKAHEAD_VALUES, "center_width")
    greedy = R.Greedy()
    vals = []
    for a in acts:
        e = copy.deepcopy(env)
        all_a = np.repeat(a[None], e.num_envs, axis=0)
        _, r, term, _, _ = e.step(all_a)
        total = float(r[i])
        while not term[i]:
            _, r, term, _, _ = e.step(greedy(e))
            total += float(r[i])
        vals.append(total)
    return np.array(vals)


@pytest.mark.parametrize("kw", TINY[:3])
def test_planner_values_match_env_rollouts(kw):
    env = _vec(2, seed=3, **kw)
    planner = R.Planner(parallel=False)
    for _ in range(2):
        _, value = planner.values_of(R.env_view(env))
        for i in range(2):
            np.testing.assert_array_equal(value[i], _env_rollout_values(env, i))
        env.step(planner(env))


@pytest.mark.parametrize("kw", [{"lx": 8, "ly": 8}, *TINY])
def test_planner_simulation_is_what_the_env_pays(kw):
    """Each step's simulated reward of the chosen candidate is the env's reward bit for bit,
    so the simulated return is the actual one; the first prediction is a lower bound on it;
    the planner is never worse than greedy; serial and parallel agree."""
    n = 6
    env, genv = _vec(n, seed=100, **kw), _vec(n, seed=100, **kw)
    planner, serial, greedy = R.Planner(), R.Planner(parallel=False), R.Greedy()
    ret, gret, sim = np.zeros(n), np.zeros(n), np.zeros(n)
    first_value = None
    for _ in range(env.budget):
        view = R.env_view(env)
        j = planner.choose(view)
        np.testing.assert_array_equal(serial.choose(view), j)
        np.testing.assert_array_equal(serial.last_value, planner.last_value)
        if first_value is None:
            first_value = planner.last_value.copy()
        sim += planner.last_reward
        _, r, term, _, _ = env.step(planner(env))
        np.testing.assert_array_equal(r, planner.last_reward)
        ret += r
        _, r, _, _, _ = genv.step(greedy(genv))
        gret += r
    assert term.all()
    np.testing.assert_array_equal(sim, ret)
    assert np.all(first_value <= ret + 1e-12)
    assert np.all(ret >= gret - 1e-12)


def test_planner_never_below_greedy_and_bound_above_all():
    bench = R.Bench("ShearBand-v1", {"lx": 8, "ly": 8})
    seeds = list(range(24))
    tuned = {"constant": {"range": [0.0, 0.8]}, "guard": {"delta": 0.02}}
    res = {
        name: R.run_episodes(bench, R.build_policy(name, tuned), seeds)
        for name in ("noop", "random", "constant", "guard", "greedy", "greedy2", "planner")
    }
    assert np.all(res["planner"]["return"] >= res["greedy"]["return"] - 1e-12)
    bound = res["noop"]["upper_bound"]
    for r in res.values():
        np.testing.assert_array_equal(r["upper_bound"], bound)
        assert np.all(r["return"] <= bound)
    summary = R.summarise(res)
    assert summary["bound_holds"]
    np.testing.assert_array_equal(res["planner"]["normalised"], 1.0)
    np.testing.assert_array_equal(res["noop"]["normalised"], 0.0)
    p = summary["paired"]["greedy - planner"]
    d = res["greedy"]["return"] - res["planner"]["return"]
    assert p["mean"] == pytest.approx(d.mean())
    assert p["se"] == pytest.approx(d.std(ddof=1) / np.sqrt(d.size))


def test_planner_on_a_single_env_and_v0():
    env = ShearBandV1Env(lx=6, ly=6)
    env.reset(seed=4)
    planner = R.Planner()
    total = 0.0
    for _ in range(env.budget):
        a = planner(env)
        assert a.shape == (2,)
        _, r, term, trunc, _ = env.step(a)
        assert r == planner.last_reward[0]
        total += r
    assert term and not trunc
    from shear_env.shear_band import ShearBandVectorEnv

    v0 = ShearBandVectorEnv(3, max_episode_steps=12, lx=6, ly=6, parallel=False)
    v0.reset(seed=0)
    capped = R.Planner(horizon=4)
    for _ in range(12):
        _, r, _, _, _ = v0.step(capped(v0))
        np.testing.assert_array_equal(r, capped.last_reward)


def test_schedule_simulation_is_what_the_env_pays():
    bench = R.Bench("ShearBand-v1", {"lx": 6, "ly": 6})
    seeds = list(range(10))
    rng = np.random.default_rng(0)
    sched = rng.integers(0, LOOKAHEAD_VALUES.size, 6)
    sim = R.ScheduleSim(R._initial_view(bench, seeds))
    want = R.run_episodes(bench, R.OpenLoop(sched), seeds)["return"]
    np.testing.assert_array_equal(sim.returns(sched)[0], want)
    # from a prefix state: the suffix returns add up to the whole
    src = sim.advance(sim.src, int(sched[0]))
    first = sim.returns(sched[:1])[0]
    np.testing.assert_allclose(first + sim.returns(sched[1:], src)[0], want, rtol=0, atol=1e-12)
    res = R.tune_schedule(sim, 6, max_sweeps=2)
    assert res["tuning_return"] >= res["two_phase_return"]
    got = R.run_episodes(bench, R.OpenLoop(res["schedule"]), seeds)["return"].mean()
    assert got == pytest.approx(res["tuning_return"], abs=1e-12)


def test_percondition_picks_the_cell_of_the_conditions():
    edges = np.linspace(0.45, 0.6, 4)
    cells = R.PerCondition.cell(np.array([0.45, 0.4999, 0.5, 0.55, 0.6, 0.7, 0.3]), edges)
    np.testing.assert_array_equal(cells, [0, 0, 1, 2, 2, 2, 0])
    table = np.zeros((3, 3, 4), np.int64)
    table[2, 0] = 7
    pol = R.PerCondition(table, np.linspace(0, 0.3, 4), edges)
    env = _vec(2, seed=0, options={"rho_init": np.array([0.29, 0.0]), "stress_limit": 0.45},
               lx=4, ly=4)  # fmt: skip
    ab = refresh_from_action(pol(env), "center_width")
    np.testing.assert_allclose(ab[:, 0], [LOOKAHEAD_VALUES[7], 0.0], atol=1e-7)


def test_stress_guard_and_random():
    env = _vec(3, seed=0, options={"stress_limit": np.array([0.45, 0.5, 0.6])}, lx=4, ly=4)
    view = R.env_view(env)
    guard = R.StressGuard(0.0)
    ab = refresh_from_action(guard(env), "center_width")
    low = view.sigma() < view.limits
    np.testing.assert_allclose(ab[:, 0], np.where(low, 1.0, view.limits), atol=1e-7)
    r1, r2 = R.RandomPolicy(1), R.RandomPolicy(1)
    r1.reset(view, [5, 6, 7])
    r2.reset(view, [5, 6, 7])
    np.testing.assert_array_equal(r1.act(view), r2.act(view))
    r1.reset(view, [5, 6, 7])
    r2.reset(view, [5, 6, 8])
    a1, a2 = r1.act(view), r2.act(view)
    np.testing.assert_array_equal(a1[:2], a2[:2])
    assert not np.array_equal(a1[2], a2[2])


# --- CLI ---------------------------------------------------------------------------------------
def _no_nan(x):
    raise ValueError(f"non-strict JSON constant {x}")


def test_cli_json_is_strict_and_complete(tmp_path, capsys, monkeypatch, caplog):
    caplog.set_level("INFO", logger="shear_env.reference")
    out = tmp_path / "ref.json"
    pols = "noop,openloop,greedy,planner"
    argv = ["--allow-tuning-seeds", "--lx", "4", "--ly", "4", "--seeds", "0:3",
            "--tune-seeds", "0:2", "--policies",
            pols, "--json", "--out", str(out), "--no-progress"]  # fmt: skip
    assert R.main(argv) == 0
    run = json.loads(capsys.readouterr().out, parse_constant=_no_nan)  # stdout: the JSON alone
    assert "upper bound" in caplog.text  # the table goes to the log
    assert run["command"].startswith("python -m shear_env.reference --allow-tuning-seeds --lx 4")
    assert str(tmp_path) not in run["command"].replace(str(out), "")
    assert run["seeds"] == [0, 1, 2] and run["config"]["env"] == "ShearBand-v1"
    assert set(run["per_seed"]["policies"]) == {"noop", "openloop", "greedy", "planner"}
    assert len(run["per_seed"]["policies"]["greedy"]["return"]) == 3
    assert len(run["per_seed"]["stress_limit"]) == 3
    assert run["summary"]["policies"]["planner"]["normalised"]["mean"] == 1.0
    assert "schedule" in run["tuned_params"]["openloop"]
    data = json.loads(out.read_text(), parse_constant=_no_nan)
    assert len(data["runs"]) == 1 and len(data["tuned"]) == 1
    # a rerun on the same config reuses the cached tuning
    monkeypatch.setattr(R, "tune", lambda *a, **k: pytest.fail("retuned"))
    assert R.main([*argv[:-4], "--seeds", "3:5", "--out", str(out), "--no-progress"]) == 0
    data = json.loads(out.read_text(), parse_constant=_no_nan)
    assert len(data["runs"]) == 2
    with pytest.raises(pytest.fail.Exception, match="retuned"):
        R.main([*argv, "--retune"])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seeds", "5:5"], "--seeds must satisfy 0 <= START < STOP"),
        (["--seeds", "a:b"], "--seeds must be a range START:STOP"),
        (["--tune-seeds=-1:3"], "--tune-seeds must satisfy"),
        (["--lx", "1"], "argument --lx: must be a whole number in [2, 2147483647], got '1'"),
        (["--options", "rho_init=1.5"], "rho_init must lie in"),
        (["--options", "foo=1"], "takes rho_init and stress_limit"),
        (["--options", "rho_init"], "KEY=VALUE"),
        (["--policies", "greedy,magic"], "unknown policy"),
        (["--env", "ShearBand-v9"], "invalid choice"),
        (["--env", "ShearBand-v0", "--policies", "openloop"], "do not apply to ShearBand-v0"),
        (["--env", "ShearBand-v0", "--options", "rho_init=0.1"], "takes no --options"),
        (["--env-kwargs", "lattice=hexagonal"], "lattice must be one of"),
        (["--env-kwargs", "action_mode=paper"], "may not set action_mode"),
        (["--horizon", "0"], "argument --horizon: must be a whole number in [1, "),
        (["--trace", "-1"], "argument --trace: must be a whole number in [0, "),
        (["--out", "no/such/folder/x.json"], "--out must be a file in an existing folder"),
        (["--figures", "figs"], "--figures draws the runs of an existing --out FILE"),
    ],
)
def test_cli_rejects_bad_arguments(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        R.main(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_cli_refuses_a_foreign_out_file(tmp_path, capsys):
    bad = tmp_path / "x.json"
    bad.write_text('{"a": 1}')
    with pytest.raises(SystemExit) as e:
        R.main(["--lx", "4", "--ly", "4", "--seeds", "0:2", "--policies", "noop", "--out",
                str(bad)])  # fmt: skip
    assert e.value.code == 2 and "not a results file" in capsys.readouterr().err
