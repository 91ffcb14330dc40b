"""Bad input to the model, the band search, the envs and the reproduce/bench CLIs: every case
gets a ValueError (or argparse's usage error) that names what was wrong, before any work."""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis_profiles import examples

import core
import core.config as C
import shear_env  # noqa: F401  (registers the envs)
import shear_env.v0 as SB
from core import ModelConfig, ShearModel, minimal_band
from core.batch import BatchState
from core.ensemble import output_lock
from shear_env import ENV_ID, ShearBandVectorEnv
from shear_env.params import check_actions
from shearband import reproduce as R
from shearband.cli import main

NAN, INF = float("nan"), float("inf")

# --------------------------------------------------------------------------------------------
# ModelConfig: absurd, non-finite and wrongly typed values name the field
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(lx=1e300), "lx must be <= 2147483647"),
        (dict(lx=10**19), "lx must be <= 2147483647"),
        (dict(ly=2**31), "ly must be <= 2147483647"),
        (dict(lx=NAN), "lx must be a finite whole number"),
        (dict(lx=INF), "lx must be a finite whole number"),
        (dict(ly=-INF), "ly must be a finite whole number"),
        (dict(ly=np.float64(NAN)), "ly must be a finite whole number"),
        (dict(lx="16"), "lx must be a whole number"),
        (dict(lx=True), "lx must be a whole number"),
        (dict(lx=np.bool_(True)), "lx must be a whole number"),
        (dict(lx=16.5), "lx must be a whole number"),
        (dict(lx=None), "lx must be a whole number"),
        (dict(lx=2**21, ly=2**20), r"lx \* ly must be <= 2\*\*40"),
        (dict(window=1e300), "window must be <="),
        (dict(window=NAN), "window must be a finite"),
        (dict(exact_every=2**63), "exact_every must be <="),
        (dict(refresh="01"), "refresh must be a pair"),
        (dict(refresh={0: 0.0, 1: 1.0}), "refresh must be a pair"),
        (dict(refresh={0.0, 1.0}), "refresh must be a pair"),
        (dict(refresh=(True, True)), "refresh must be a pair"),
        (dict(refresh=(0.0, "1")), "refresh must be a pair"),
        (dict(refresh=(0j, 1.0)), "refresh must be a pair"),
        (dict(refresh=(0.0, 0.5, 1.0)), "refresh must be a pair"),
        (dict(refresh=np.zeros((2, 1))), "refresh must be a pair"),
        (dict(refresh=None), "refresh must be a pair"),
        (dict(refresh=(0.0, INF)), "refresh must be finite"),
        (dict(rho_init="0.5"), r"rho_init must be a number in \[0, 1\]"),
        (dict(rho_init=True), r"rho_init must be a number in \[0, 1\]"),
        (dict(rho_init={}), r"rho_init must be a number in \[0, 1\]"),
        (dict(rho_init=[0.5]), r"rho_init must be a number in \[0, 1\]"),
        (dict(rho_init=None), r"rho_init must be a number in \[0, 1\]"),
        (dict(rho_init=1j), r"rho_init must be a number in \[0, 1\]"),
        (dict(rho_init=INF), r"rho_init must be a number in \[0, 1\]"),
        (dict(lattice="hierarchical", generation=True), "generation must be a whole number"),
        (dict(lattice="hierarchical", generation="3"), "generation must be a whole number"),
        (dict(lattice="hierarchical", generation=2.0), "generation must be a whole number"),
        (dict(lattice="hierarchical", generation=13), "generation must be a whole number"),
        (dict(lattice=None), "lattice must be one of"),
        (dict(lattice=["site"]), "lattice must be one of"),
        (dict(dtype=np.float64), "dtype must be one of"),
    ],
)
def test_config_rejects_absurd_and_mistyped_values_naming_the_field(kwargs, words):
    with pytest.raises(ValueError, match=words):
        ModelConfig(**kwargs)


@pytest.mark.parametrize(
    "value", [16, np.int64(16), np.int32(16), np.uint8(16), 16.0, np.float64(16.0)]
)
def test_whole_numbers_of_any_numeric_type_are_accepted_as_ints(value):
    cfg = ModelConfig(lx=value, ly=value, window=value, exact_every=value)
    assert (cfg.lx, cfg.ly, cfg.window, cfg.exact_every) == (16, 16, 16, 16)
    assert all(type(v) is int for v in (cfg.lx, cfg.ly, cfg.window, cfg.exact_every))
    assert cfg == ModelConfig(lx=16, ly=16, window=16, exact_every=16)
    assert json.loads(json.dumps(cfg.to_dict())) == cfg.to_dict()  # plain JSON types


def test_numpy_scalars_give_the_same_trajectory_as_python_numbers():
    a = ShearModel(ModelConfig(lx=np.int64(12), ly=np.int32(8), rho_init=np.float32(0.25)), 3)
    b = ShearModel(ModelConfig(lx=12, ly=8, rho_init=float(np.float32(0.25))), 3)
    a.run(np.int64(200))
    b.run(200)
    np.testing.assert_array_equal(a.rho, b.rho)
    cfg = ModelConfig(lattice="hierarchical", generation=np.int64(3), refresh=np.array([0, 1]))
    assert cfg.generation == 3 and type(cfg.generation) is int and cfg.refresh == (0.0, 1.0)


@pytest.mark.parametrize(
    "d, words",
    [
        ({"lx": 8, "refresh": {"a": 0, "b": 1}}, "refresh must be a pair"),
        ({"lx": 8, "refresh": "01"}, "refresh must be a pair"),
        ({"lx": "8"}, "lx must be a whole number"),
        ({"lx": 8, "colour": "red"}, "unknown ModelConfig field"),
        ([["lx", 8]], "must be a dict"),
        (None, "must be a dict"),
    ],
)
def test_config_from_dict_rejects_what_json_could_hold(d, words):
    with pytest.raises(ValueError, match=words):
        ModelConfig.from_dict(d)


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner),
    max_leaves=6,
)
_FIELDS = [f for f in ModelConfig.__dataclass_fields__]


@settings(max_examples=examples(300), deadline=None)
@given(st.dictionaries(st.sampled_from([*_FIELDS, "junk"]), _json, max_size=5))
@example({})  # the defaults: the valid branch is always reached
@example({"lx": 8, "ly": 6, "rho_init": 0.25})
def test_config_from_any_json_is_a_valid_config_or_a_value_error(d):
    try:
        cfg = ModelConfig.from_dict(d)
    except ValueError:
        assert d not in ({}, {"lx": 8, "ly": 6, "rho_init": 0.25}), "a valid config refused"
        return
    assert ModelConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert 1 <= cfg.lx <= C.MAX_SIDE and 1 <= cfg.ly <= C.MAX_SIDE
    assert 0.0 <= cfg.rho_init <= 1.0 and 0.0 <= cfg.refresh[0] <= cfg.refresh[1] <= 1.0


def test_a_window_wider_than_the_lattice_searches_exactly_every_step():
    """Documented in ModelConfig: 2 * window + 1 > ly means every search is exact."""
    for window in (4, 8, 1000):  # 2w + 1 = 9 > 8 already
        wide = ModelConfig(lx=10, ly=8, search="window", window=window, exact_every=10**6)
        a, b = ShearModel(wide, seed=5), ShearModel(wide.replace(search="exact"), seed=5)
        for _ in range(300):
            np.testing.assert_array_equal(a.step().band, b.step().band)
    narrow = ModelConfig(lx=16, ly=16, search="window", window=1, exact_every=10**6)
    a, b = ShearModel(narrow, seed=1), ShearModel(narrow.replace(search="exact"), seed=1)
    assert any(not np.array_equal(a.step().band, b.step().band) for _ in range(300))


# --------------------------------------------------------------------------------------------
# memory: refused before allocating, naming lx and ly
# --------------------------------------------------------------------------------------------


def _fake_memory(monkeypatch, nbytes):
    monkeypatch.setattr(C, "available_memory", lambda: nbytes)


@pytest.mark.parametrize(
    "cfg",
    [
        ModelConfig(lx=1, ly=1),
        ModelConfig(lx=37, ly=5, dtype="float32"),
        ModelConfig(lattice="tilted", lx=12, ly=10, dtype="uint16"),
        ModelConfig(lx=9, ly=3, dtype="uint32"),
        ModelConfig(lattice="hierarchical", generation=4),
    ],
)
@pytest.mark.parametrize("n", [1, 3])
def test_state_bytes_is_exactly_what_a_batch_state_holds_plus_one_draw(cfg, n):
    s = BatchState(cfg, n)
    held = sum(a.nbytes for a in (s.fields, s.bp, s.bands, s.prevs, s.acc))
    draw = cfg.n_elements * (16 + np.dtype(cfg.dtype).itemsize)  # u, U[a, b], astype
    assert cfg.state_bytes(n) == held + draw


def test_a_lattice_beyond_the_memory_is_refused_before_allocation(monkeypatch):
    _fake_memory(monkeypatch, 8 << 30)
    allocated = []
    monkeypatch.setattr(core.model, "BatchState", lambda *a: allocated.append(a))
    for kw in (dict(lx=10**9, ly=1), dict(lx=16384, ly=16384), dict(lx=10**9)):
        cfg = ModelConfig(**kw)
        with pytest.raises(
            ValueError, match=rf"lx={cfg.lx}, ly={cfg.ly}.*needs .* of memory but only 8.0 GiB"
        ):
            ShearModel(cfg)
    assert not allocated
    cfg = ModelConfig(lx=16384, ly=16384, dtype="uint16")  # 2 + 1 bytes an element fit
    assert cfg.state_bytes() < 8 << 30


def test_a_failed_allocation_is_a_value_error_naming_lx_and_ly(monkeypatch):
    _fake_memory(monkeypatch, None)  # unknown: no estimate, the allocation fails instead

    def fail(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(core.model, "BatchState", fail)
    with pytest.raises(ValueError, match="lx=4096, ly=4096.*could not be allocated"):
        ShearModel(ModelConfig(lx=4096, ly=4096))
    monkeypatch.setattr(SB, "_Engine", fail)
    with pytest.raises(ValueError, match="lx=64, ly=32.*could not be allocated"):
        gym.make(ENV_ID, lx=64, ly=32)


def test_envs_too_large_for_the_memory_name_lx_ly_and_the_count(monkeypatch):
    _fake_memory(monkeypatch, 1 << 30)
    with pytest.raises(ValueError, match="an env of a 16384 x 16384 lattice.*lx=16384"):
        gym.make(ENV_ID, lx=16384, ly=16384)
    with pytest.raises(ValueError, match="1000 envs of a 256 x 256 lattice.*or the count"):
        ShearBandVectorEnv(1000, lx=256, ly=256)
    ShearBandVectorEnv(4, lx=64, ly=64)  # small ones are not affected


def test_available_memory_is_a_positive_number_of_bytes_here():
    avail = C.available_memory()
    assert avail is None or (isinstance(avail, int) and avail > 0)
    with pytest.raises(ValueError, match="needs 2.0 GiB of memory but only 1.0 GiB"):
        C.check_memory(2 << 30, "x", "reduce it", available=1 << 30)
    C.check_memory(1 << 30, "x", "reduce it", available=1 << 30)


@pytest.mark.parametrize(
    "nsteps, words",
    [
        (10**19, "nsteps must be <= 4611686018427387904"),
        (2**62 + 1, "nsteps must be <="),
        (2**62 - 1, r"t \+ nsteps must be <= 2\*\*62 \(the int64 clock\), got t=3"),
        (None, "nsteps must be a whole number >= 0"),
        ("3", "nsteps must be a whole number >= 0"),
        (True, "nsteps must be a whole number >= 0"),
        (NAN, "nsteps must be a finite whole number"),
        (-1, "nsteps must be >= 0"),
        (2.5, "nsteps must be a whole number"),
    ],
)
def test_run_refuses_absurd_step_counts_and_keeps_the_state(nsteps, words):
    m = ShearModel(ModelConfig(lx=5, ly=5), seed=0).run(3)
    before = m.rho.copy()
    with pytest.raises(ValueError, match=words):
        m.run(nsteps)
    np.testing.assert_array_equal(m.rho, before)
    assert m.t == 3
    assert m.run(np.int64(2)).run(4.0).t == 9


@pytest.mark.parametrize("refresh", ["ab", (True, True), {0: 0.1, 1: 0.2}, (0.1, "0.2"), 0.5])
def test_step_refresh_override_rejects_non_numeric_pairs(refresh):
    m = ShearModel(ModelConfig(lx=5, ly=5), seed=0)
    with pytest.raises(ValueError, match="refresh must be a pair"):
        m.step(refresh=refresh)
    assert m.t == 0


# --------------------------------------------------------------------------------------------
# minimal_band
# --------------------------------------------------------------------------------------------


def test_minimal_band_refuses_masked_arrays():
    rho = np.ma.masked_array(np.ones((3, 3)), mask=np.eye(3, dtype=bool))
    with pytest.raises(ValueError, match="masked array.*filled"):
        minimal_band(rho)
    with pytest.raises(ValueError, match="masked array"):
        minimal_band(np.ma.masked_array(np.ones(16)), lattice="hierarchical")
    band, cost = minimal_band(rho.filled(0.0))  # the documented way out
    assert cost == 0.0 and list(band) == [0, 1, 2]


@pytest.mark.parametrize(
    "rho, lattice",
    [(np.full((3, 4), 1e308), "site"), (np.full((4, 5), 1e308), "tilted")],
)
def test_minimal_band_warns_when_every_path_sum_overflows(rho, lattice):
    with pytest.warns(RuntimeWarning, match="overflows float64 to inf"):
        band, cost = minimal_band(rho, lattice)
    assert cost == INF and band.shape == (rho.shape[1],)
    with pytest.warns(RuntimeWarning, match="overflows"):
        minimal_band(np.full(16, 1e308), lattice="hierarchical")


def test_minimal_band_is_silent_when_one_path_stays_finite():
    rho = np.full((5, 6), 1e308)
    rho[3] = 0.5
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        band, cost = minimal_band(rho)
    assert list(band) == [3] * 6 and cost == 3.0


# --------------------------------------------------------------------------------------------
# avrho: clamped to [0, 1] where it is formed, bit for bit the plain formula otherwise
# --------------------------------------------------------------------------------------------


def _unclamped_avrho_trace(cfg, seed, steps):
    m = ShearModel(cfg, seed=seed)
    s, n_free = m._state, cfg.n_elements - cfg.lx
    trace = [(s.totals[0, 0] + s.totals[0, 1] - s.costs[0]) / n_free]
    for _ in range(steps):
        m.run(1)
        trace.append((s.totals[0, 0] + s.totals[0, 1] - s.costs[0]) / n_free)
    return np.array(trace), m


def test_recorded_avrho_is_the_plain_formula_clamped_at_one():
    cfg = ModelConfig(lx=6, ly=6, refresh=(1.0, 1.0))
    steps = 360
    overshoots = 0
    for k in (2, 20, 38):  # ensemble seeds whose plain sum passes 1 once (found by a search)
        seed = core.sample_seeds(k, 1)[0]
        raw, m = _unclamped_avrho_trace(cfg, seed, steps)
        overshoots += int((raw > 1.0).sum())
        r = core.run_ensemble(cfg, steps, 1, seed=k, times=np.arange(steps + 1))
        rec = r.raw("avrho")[0]
        np.testing.assert_array_equal(rec, np.minimum(raw, 1.0))  # identical below 1
        assert rec.max() <= 1.0 and m.avrho <= 1.0
    assert overshoots > 0  # the case the clamp is for did occur


def test_model_and_env_report_avrho_at_most_one_on_a_field_of_ones():
    cfg = ModelConfig(lx=4, ly=4, refresh=(1.0, 1.0))
    overshoots = 0
    for k in range(12):  # seed 1 passes 1 once
        raw, _ = _unclamped_avrho_trace(cfg, k, 240)
        overshoots += int((raw > 1.0).sum())
        m = ShearModel(cfg, seed=k)
        recs = [m.step().avrho for _ in range(240)]
        assert max(recs) <= 1.0 and m.avrho <= 1.0
        np.testing.assert_array_equal(recs, np.minimum(raw[:240], 1.0))
    assert overshoots > 0
    env = gym.make(ENV_ID, lx=4, ly=4, action_mode="paper", refresh=(1.0, 1.0))
    for k in range(12):
        env.reset(seed=k)
        raw, _ = _unclamped_avrho_trace(cfg, k, 240)
        got = [env.step(env.unwrapped.noop_action)[4]["avrho"] for _ in range(240)]
        np.testing.assert_array_equal(got, np.minimum(raw[1:], 1.0))


# --------------------------------------------------------------------------------------------
# envs: actions, seeds, the lattice, and the model's fields
# --------------------------------------------------------------------------------------------

BAD_ACTIONS = [
    "ab",
    ["0", "1"],
    np.array([True, False]),
    np.array([1j, 0.0]),
    np.array([0.0 + 0j, 0.0]),
    np.array([0.1, None], dtype=object),
    np.array([0.1, 0.2], dtype=object),
    [[0.1], [0.2, 0.3]],
    None,
]


@pytest.mark.parametrize("action", BAD_ACTIONS, ids=range(len(BAD_ACTIONS)))
def test_single_env_rejects_non_real_actions(action):
    env = gym.make(ENV_ID, lx=6, ly=6)
    env.reset(seed=0)
    before = env.unwrapped._engine.state.fields.copy()
    with pytest.raises(ValueError, match="action must be a real numeric array of shape"):
        env.step(action)
    np.testing.assert_array_equal(env.unwrapped._engine.state.fields, before)


@pytest.mark.parametrize(
    "actions",
    [
        np.array([["a", "b"], ["c", "d"]]),
        np.ones((2, 2), bool),
        np.ones((2, 2), complex),
        np.ones((2, 2), object),
    ],
)
def test_vector_env_rejects_non_real_actions(actions):
    env = ShearBandVectorEnv(2, lx=6, ly=6)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be a real numeric array of shape \(2, 2\)"):
        env.step(actions)


@settings(max_examples=examples(200), deadline=None)
@given(
    st.one_of(
        st.none(),
        st.booleans(),
        st.text(max_size=3),
        st.complex_numbers(),
        st.lists(st.one_of(st.floats(), st.integers(-5, 5), st.text(max_size=2)), max_size=3),
    )
)
@example([0.5, -0.25])  # a valid pair: the valid branch is always reached
def test_check_actions_gives_a_float_pair_or_a_value_error(action):
    try:
        x = check_actions(action, None)
    except ValueError:
        assert action != [0.5, -0.25], "a valid action refused"
        return
    assert x.dtype == np.float64 and x.shape == (1, 2)
    if action == [0.5, -0.25]:
        np.testing.assert_array_equal(x, [[0.5, -0.25]])


@pytest.mark.parametrize("seed", [1.5, "ab", True, -1, {1: 2}, np.float64(1.0), 1 + 0j, b"1"])
def test_single_and_vector_env_give_the_same_message_for_a_bad_seed(seed):
    single = gym.make(ENV_ID, lx=6, ly=6)
    vec = gym.make_vec(ENV_ID, num_envs=2, lx=6, ly=6)
    with pytest.raises(ValueError, match="seed must be a non-negative int or None") as a:
        single.reset(seed=seed)
    with pytest.raises(ValueError, match="seed must be a non-negative int or None") as b:
        vec.reset(seed=seed)
    assert str(a.value) == str(b.value)


def test_bad_entries_of_a_seed_list_get_the_same_message_and_numpy_ints_work():
    vec = ShearBandVectorEnv(2, lx=6, ly=6)
    with pytest.raises(ValueError, match=r"seed must be a non-negative int or None, got 1\.5"):
        vec.reset(seed=[1.5, 2])
    with pytest.raises(ValueError, match="a seed list needs num_envs=2 entries"):
        vec.reset(seed=[1, 2, 3])
    single = gym.make(ENV_ID, lx=6, ly=6)
    a, _ = single.reset(seed=np.int64(7))
    b, _ = single.reset(seed=7)
    np.testing.assert_array_equal(a, b)
    c, _ = vec.reset(seed=np.array([7, 8]))
    np.testing.assert_array_equal(c[0], a)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(lattice="hierarchical", generation=2),
        dict(lattice="hierarchical"),
        dict(config=ModelConfig(lattice="hierarchical", generation=2)),
    ],
)
def test_envs_say_they_support_site_and_tilted_only(kwargs):
    for make in (lambda: gym.make(ENV_ID, **kwargs), lambda: ShearBandVectorEnv(2, **kwargs)):
        with pytest.raises(ValueError, match="lattice must be one of 'site', 'tilted'.*hierarch"):
            make()


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(refresh="ab"), "refresh must be a pair"),
        (dict(refresh=(True, False)), "refresh must be a pair"),
        (dict(refresh={0: 0.0, 1: 1.0}), "refresh must be a pair"),
        (dict(rho_init="0.2"), "rho_init must be a number"),
        (dict(rho_init=False), "rho_init must be a number"),
        (dict(lx=NAN), "lx must be a finite whole number"),
        (dict(ly=INF), "ly must be a finite whole number"),
        (dict(lx=1e300), "lx must be <="),
    ],
)
def test_env_model_fields_are_checked_like_model_config(kwargs, words):
    with pytest.raises(ValueError, match=words):
        gym.make(ENV_ID, **kwargs)
    with pytest.raises(ValueError, match=words):
        ShearBandVectorEnv(2, **kwargs)


def test_envs_accept_numpy_whole_numbers():
    env = gym.make(ENV_ID, lx=np.int64(8), ly=np.int32(6))
    assert env.observation_space.shape == (2, 6, 8)
    assert ShearBandVectorEnv(np.int64(2), lx=np.int64(8)).num_envs == 2


# --------------------------------------------------------------------------------------------
# reproduce and bench: every count at parse time, arguments before work, the output lock
# --------------------------------------------------------------------------------------------

PARSE_ERRORS = [
    (["reproduce", "--workers", "0"], "argument --workers: must be a whole number in [1, 1024]"),
    (["reproduce", "--workers", "-1"], "argument --workers: must be a whole number in [1, 1024]"),
    (["reproduce", "--workers", "two"], "argument --workers: must be a whole number >= 1"),
    (["reproduce", "--workers", "1e9"], "argument --workers: must be a whole number >= 1"),
    (["reproduce", "--cluster", "local", "--workers", "0"], "argument --workers"),
    (["reproduce", "--threads", "0"], "argument --threads: must be a whole number in [1,"),
    (["reproduce", "--threads", "-1"], "argument --threads: must be a whole number in [1,"),
    (["reproduce", "--threads", "1.5"], "argument --threads: must be a whole number >= 1"),
    (["reproduce", "--seed", "-1"], "argument --seed: must be a whole number in [0, 2147483647]"),
    (["reproduce", "--seed", "4294967296"], "argument --seed: must be a whole number in [0,"),
    (["bench", "--seed", "-1"], "argument --seed: must be a whole number in [0, 92233720368547"),
    (["bench", "--seed", "x"], "argument --seed: must be a whole number >= 0"),
]


@pytest.mark.parametrize("argv, words", PARSE_ERRORS, ids=[" ".join(a) for a, _ in PARSE_ERRORS])
def test_counts_are_refused_at_parse_time(argv, words, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main([*argv, "--out", str(tmp_path / "out")])
    assert e.value.code == 2  # argparse's usage error, before anything ran
    assert words in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(threads=0), "threads must be >= 1"),
        (dict(threads=10**6), "threads must be <="),
        (dict(threads=1.5), "threads must be a whole number"),
        (dict(seed=-1), "seed must be >= 0"),
        (dict(seed=2**31), "seed must be <= 2147483647"),
        (dict(seed="0"), "seed must be a whole number"),
        (dict(preset="huge"), "preset must be one of"),
        (dict(names=["fig99"]), "unknown figure"),
    ],
)
def test_reproduce_checks_its_arguments_before_any_work(kwargs, words, tmp_path):
    args = dict(names=["fig6"], preset="tiny", out=tmp_path / "o", progress=False) | kwargs
    with pytest.raises(ValueError, match=words):
        R.reproduce(log=lambda s: None, **args)
    assert not (tmp_path / "o").exists()


def test_reproduce_cli_refuses_a_bad_figure_before_starting_a_cluster(tmp_path, monkeypatch):
    import core.ensemble

    started = []
    monkeypatch.setattr(core.ensemble, "open_client", lambda *a, **k: started.append(a))
    with pytest.raises(SystemExit, match="unknown figure"):
        main(["reproduce", "fig99", "--cluster", "local", "--out", str(tmp_path / "o")])
    assert not started


def _hold_lock_in_another_thread(folder):
    held, release = threading.Event(), threading.Event()

    def hold():
        with output_lock(folder, "test holder"):
            held.set()
            release.wait(60)

    th = threading.Thread(target=hold)
    th.start()
    assert held.wait(60)
    return th, release


def test_reproduce_holds_the_output_lock_for_its_whole_run(tmp_path, monkeypatch):
    out = tmp_path / "o"
    th, release = _hold_lock_in_another_thread(out)
    try:
        with pytest.raises(ValueError, match="in use"):
            R.reproduce(["fig6"], "tiny", out, progress=False, log=lambda s: None)
        with pytest.raises(SystemExit, match="shearband reproduce: .*in use"):
            main(["reproduce", "fig6", "--preset", "tiny", "--out", str(out), "--quiet"])
    finally:
        release.set()
        th.join(60)
    assert not (out / "metrics.json").exists()
    # while it runs, the folder is locked: a draw that tries to take the lock from another
    # thread is refused
    seen = []

    def probe(ctx, results):
        err = []
        t = threading.Thread(target=lambda: _try_lock(out, err))
        t.start()
        t.join(60)
        seen.extend(err)
        return [], {}

    targets = tuple(
        dataclasses.replace(t, draw=probe) if t.name == "fig6" else t for t in R.TARGETS
    )
    monkeypatch.setattr(R.targets, "TARGETS", targets)
    R.reproduce(["fig6"], "tiny", out, progress=False, log=lambda s: None)
    assert seen and "in use" in seen[0]
    with output_lock(out):  # released at the end
        pass


def _try_lock(folder, err):
    try:
        with output_lock(folder):
            err.append("acquired")
    except ValueError as e:
        err.append(str(e))


def test_bench_refuses_bad_arguments_and_out_before_measuring(tmp_path, monkeypatch):
    from shearband import bench

    monkeypatch.setattr(bench, "run_ensemble", lambda *a, **k: pytest.fail("measured"))
    for kwargs, words in [
        (dict(seed=-1), "seed must be >= 0"),
        (dict(seed=1.5), "seed must be a whole number"),
        (dict(preset="huge"), "preset must be one of"),
        (dict(lattice="hierarchical"), "lattice must be one of"),
    ]:
        with pytest.raises(ValueError, match=words):
            bench.run_bench(**({"preset": "smoke"} | kwargs), progress=False)
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(SystemExit, match="shearband bench: .*existing file"):
        main(["bench", "--preset", "smoke", "--out", str(afile), "--quiet"])


# --------------------------------------------------------------------------------------------
# the shared checks themselves
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "value, lo, hi, expected",
    [
        (3, 1, 10, 3),
        (np.int64(3), 1, 10, 3),
        (3.0, 1, 10, 3),
        (0, 0, 10, 0),
        (10, 1, 10, 10),
        (11, 1, 10, "must be <= 10"),
        (0, 1, 10, "must be >= 1"),
        (True, 0, 10, "whole number"),
        (NAN, 0, 10, "finite"),
        (-INF, 0, 10, "finite"),
        (2.5, 0, 10, "whole number"),
        ("3", 0, 10, "whole number"),
        (3 + 0j, 0, 10, "whole number"),
        (np.float32(2.0), 0, 10, 2),
    ],
)
def test_check_whole(value, lo, hi, expected):
    if isinstance(expected, str):
        with pytest.raises(ValueError, match=expected):
            C.check_whole(value, "k", lo, hi)
    else:
        got = C.check_whole(value, "k", lo, hi)
        assert got == expected and type(got) is int


def test_count_arg_parses_whole_numbers_only():
    import argparse

    parse = C.count_arg(1, 8)
    assert parse("8") == 8 and parse("1") == 1
    for text in ("0", "9", "-1", "1.0", "", "one", "0x3"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)
    assert math.isfinite(C.MAX_STEPS) and C.MAX_STEPS < 2**63


@pytest.mark.parametrize("step", [0, 0.0, -0.1, 1.5, NAN, INF, True, "0.1", None])
def test_constant_grid_needs_a_step_in_zero_one(step):
    from shear_env.policies import constant_grid

    with pytest.raises(ValueError, match=r"grid step must be a number in \(0, 1\]"):
        constant_grid(step)


def test_constant_grid_and_the_policies_command_line():
    from shear_env import policies

    assert policies.constant_grid(1) == [(0.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
    assert (
        len(policies.constant_grid(0.1)) == 66 and len(policies.constant_grid(np.float32(0.5))) == 6
    )
    for argv in (["--seeds", "0"], ["--seeds", "-2"], ["--step", "0"], ["--step", "2"]):
        with pytest.raises(SystemExit) as e:
            policies.main(argv)
        assert e.value.code == 2
