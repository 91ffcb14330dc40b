"""The single env ``ShearBand-v0``: registration, API conformance, determinism, the paper."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis_profiles import examples

import shear_env
from core import ModelConfig, ShearModel
from shear_env import ENV_ID, ShearBandEnv, action_from_refresh, refresh_from_action
from shear_env.policies import CompactThenDilate, ConstantRange, StressGuard, episode_returns


def rollout(env, seed, nsteps, action_seed=0):
    """Observations, rewards and infos of ``nsteps`` random-action steps after reset(seed)."""
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for _ in range(nsteps):
        a = rng.uniform(-1.2, 1.2, 2).astype(np.float32)  # some out of range: clipped
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, 0.0, info))
    return out


def assert_same(a, b):
    """Exact equality of nested observations / infos (NaN equals NaN, dtypes must match)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
        if a.dtype == object:
            for x, y in zip(a, b, strict=True):
                assert_same(x, y)
        else:
            np.testing.assert_array_equal(a, b)
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b)
    else:
        assert type(a) is type(b) and a == b


# --- registration and construction ---------------------------------------------------------
def test_registered_with_entry_points_and_time_limit():
    spec = gym.spec(ENV_ID)
    assert spec.entry_point == "shear_env.v0:ShearBandV0Env"
    assert spec.vector_entry_point == "shear_env.v0:ShearBandV0VectorEnv"
    assert spec.max_episode_steps == shear_env.MAX_EPISODE_STEPS == 256


def test_make_with_module_prefix_works_without_prior_import():
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'shear_env' not in sys.modules\n"
        "env = gym.make('shear_env:ShearBand-v0', lx=8, ly=8)\n"
        "obs, info = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.shape)\n"
    )
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root
    )
    assert out.stdout.split() == ["ShearBandV0Env", "(2,", "8,", "8)"]


def test_defaults_are_a_small_lattice_with_documented_spaces():
    env = gym.make(ENV_ID)
    u = env.unwrapped
    assert (u.config.lx, u.config.ly) == (16, 16)
    assert u.params.task == "stress_limit" and u.params.action_mode == "center_width"
    assert env.observation_space == gym.spaces.Box(0.0, 1.0, (2, 16, 16), np.float32)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert gym.make(ENV_ID, band_channel=False).observation_space.shape == (1, 16, 16)


def test_config_keyword_takes_a_model_config():
    cfg = ModelConfig(lattice="tilted", lx=10, ly=6, boundary="open")
    env = ShearBandEnv(config=cfg)
    assert env.config == cfg and env.observation_space.shape == (2, 6, 10)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"lx": 0}, "lx"),
        ({"ly": 1}, "ly"),
        ({"ly": 2.5}, "ly"),
        ({"lattice": "hex"}, "lattice"),
        ({"lattice": "hierarchical", "generation": 2}, "lattice"),
        ({"boundary": "wrap"}, "boundary"),
        ({"rho_init": 1.5}, "rho_init"),
        ({"refresh": (0.8, 0.2)}, "refresh"),
        ({"dtype": "int8"}, "dtype"),
        ({"task": "speed"}, "task"),
        ({"stress_limit": 1.5}, "stress_limit"),
        ({"stress_limit": "high"}, "stress_limit"),
        ({"stress_penalty": -1.0}, "stress_penalty"),
        ({"work_cost": float("nan")}, "work_cost"),
        ({"band_channel": "yes"}, "band_channel"),
        ({"action_mode": "discrete"}, "action_mode"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"render_scale": 0}, "render_scale"),
        ({"levels": 3}, "levels"),
        ({"config": ModelConfig(), "lx": 8}, "config"),
        ({"config": {"lx": 8}}, "config"),
    ],
)
@pytest.mark.filterwarnings("ignore:.*render_mode='ansi'")
def test_bad_keyword_arguments_raise_value_errors_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ShearBandEnv(**kwargs)
    with pytest.raises(ValueError, match=name):
        gym.make(ENV_ID, **kwargs)


# --- API conformance -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"band_channel": False, "task": "shear_work", "action_mode": "endpoints"},
        {"lattice": "tilted", "lx": 12, "ly": 8, "boundary": "open", "rho_init": 0.3},
        {"action_mode": "paper", "render_mode": "rgb_array"},
    ],
)
def test_gymnasium_check_env_passes(kwargs):
    check_env(gym.make(ENV_ID, **kwargs).unwrapped, skip_render_check=False)


def test_observation_is_the_field_and_the_band_and_info_describes_the_state():
    env = gym.make(ENV_ID, lx=12, ly=10)
    obs, info = env.reset(seed=4)
    for _ in range(3):
        state = env.unwrapped._engine.state
        rho = state.public_field(0)
        np.testing.assert_array_equal(obs[0], rho.astype(np.float32))
        assert obs.dtype == np.float32 and 0.0 <= obs.min() and obs.max() <= 1.0
        mask = np.zeros((10, 12), np.float32)
        mask[info["band"], np.arange(12)] = 1.0
        np.testing.assert_array_equal(obs[1], mask)
        np.testing.assert_array_equal(info["band"], state.bands[0])
        assert info["band_density"] == pytest.approx(rho[info["band"], np.arange(12)].mean())
        off = rho.sum() - rho[info["band"], np.arange(12)].sum()
        assert info["avrho"] == pytest.approx(off / (12 * 9), rel=1e-12)
        obs, _, _, _, info = env.step(env.action_space.sample())
    assert 0.0 <= info["hamming"] <= 1.0 and info["t"] == 3


# --- determinism and the paper -------------------------------------------------------------
def test_same_seed_rollouts_are_identical_and_other_seeds_differ():
    make = lambda: gym.make(ENV_ID, lx=10, ly=8, max_episode_steps=20)  # noqa: E731
    a, b = rollout(make(), 3, 45), rollout(make(), 3, 45)
    assert_same(a, b)
    c = rollout(make(), 4, 45)
    assert not np.array_equal(a[-1][0], c[-1][0])


def test_reset_with_a_seed_restarts_the_stream():
    env = gym.make(ENV_ID)
    first = rollout(env, 11, 5)
    rollout(env, 12, 7)
    assert_same(first, rollout(env, 11, 5))


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"lattice": "tilted", "lx": 12, "ly": 8},
        {"boundary": "open", "rho_init": 0.4, "lx": 9, "ly": 7},
        {"dtype": "float32"},
        {"dtype": "uint16", "lattice": "tilted"},
        {"action_mode": "endpoints", "band_channel": False},
    ],
)
def test_noop_env_reproduces_core_rollout_bit_for_bit(kwargs):
    env = gym.make(ENV_ID, max_episode_steps=None, **kwargs)
    obs, info = env.reset(seed=7)
    model = ShearModel(env.unwrapped.config, seed=7)
    noop = env.unwrapped.noop_action
    for _ in range(300):
        rec = model.step()
        np.testing.assert_array_equal(info["band"], rec.band)
        assert info["band_density"] == rec.band_density and info["avrho"] == rec.avrho
        assert info["t"] == rec.t
        assert (math.isnan(rec.hamming) and math.isnan(info["hamming"])) or (
            info["hamming"] == rec.hamming
        )
        obs, *_, info = env.step(noop)
    np.testing.assert_array_equal(env.unwrapped._engine.state.public_field(0), model.rho)
    np.testing.assert_array_equal(obs[0], np.asarray(model.rho, np.float32))


def test_paper_mode_ignores_the_action_and_uses_the_configured_refresh():
    env = gym.make(ENV_ID, action_mode="paper", refresh=(0.2, 0.9))
    env.reset(seed=2)
    model = ShearModel(env.unwrapped.config, seed=2)
    for k in range(50):
        junk = [np.nan, np.inf] if k % 2 else [1.0, -1.0]
        env.unwrapped.step(junk)
        model.step()
    np.testing.assert_array_equal(env.unwrapped._engine.state.public_field(0), model.rho)


@pytest.mark.parametrize("mode, noop", [("center_width", (0.0, 1.0)), ("endpoints", (-1.0, 1.0))])
def test_noop_action_maps_exactly_to_the_papers_range_in_float64(mode, noop):
    env = ShearBandEnv(action_mode=mode)
    assert env.noop_action.dtype == np.float32
    np.testing.assert_array_equal(env.noop_action, noop)
    ab = refresh_from_action(env.noop_action.astype(np.float64)[None], mode)
    assert ab[0, 0] == 0.0 and ab[0, 1] == 1.0  # exact, not approximate


def test_pickle_round_trip_continues_the_same_episode():
    for env in (ShearBandEnv(lx=10, ly=8), gym.make(ENV_ID, lx=10, ly=8)):
        env.reset(seed=5)
        for _ in range(9):
            env.step(env.action_space.sample())
        clone = pickle.loads(pickle.dumps(env))
        for k in range(20):
            a = np.array([np.sin(k), np.cos(3 * k)], np.float32)
            assert_same(env.step(a), clone.step(a))


# --- actions -------------------------------------------------------------------------------
finite = st.floats(-3.0, 3.0, allow_nan=False, width=32)
ACTION_MAPPINGS = ["center_width", "endpoints"]


@settings(max_examples=examples(300), deadline=None)
@given(x0=finite, x1=finite, mode=st.sampled_from(ACTION_MAPPINGS))
def test_every_finite_action_maps_to_a_valid_range_and_out_of_range_is_clipped(x0, x1, mode):
    x = np.array([[x0, x1]], np.float64)
    (a, b) = refresh_from_action(x, mode)[0]
    assert 0.0 <= a <= b <= 1.0
    np.testing.assert_array_equal(
        refresh_from_action(np.clip(x, -1, 1), mode), refresh_from_action(x, mode)
    )


@settings(max_examples=examples(200), deadline=None)
@given(a=st.floats(0.0, 1.0), w=st.floats(0.0, 1.0), mode=st.sampled_from(ACTION_MAPPINGS))
def test_action_from_refresh_inverts_the_mapping(a, w, mode):
    b = a + w * (1.0 - a)
    x = action_from_refresh(a, b, mode).astype(np.float64)[None]
    np.testing.assert_allclose(refresh_from_action(x, mode)[0], [a, b], atol=1e-6)


@pytest.mark.parametrize(
    "action, match",
    [
        ([np.nan, 0.0], "finite"),
        ([0.0, np.inf], "finite"),
        ([0.0, -np.inf], "finite"),
        ([0.5], "shape"),
        ([[0.1, 0.2]], "shape"),
        (["a", "b"], "numeric"),
        (None, "shape"),
    ],
)
def test_bad_actions_raise_value_errors(action, match):
    env = ShearBandEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_refresh_from_action_rejects_non_finite_actions_and_unknown_modes():
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\]"):
        refresh_from_action([[0.0, 0.0], [np.nan, 0.0]], "endpoints")
    with pytest.raises(ValueError, match="action_mode"):
        refresh_from_action([0.0, 0.0], "paper")


def test_step_before_reset_and_unknown_reset_options_raise():
    env = ShearBandEnv()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.noop_action)
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"rho_init": 0.5})


# --- rewards -------------------------------------------------------------------------------
@pytest.mark.parametrize("task", ["stress_limit", "shear_work"])
def test_rewards_are_finite_and_follow_the_documented_formula(task):
    env = gym.make(ENV_ID, task=task, lx=12, ly=10, max_episode_steps=None)
    p = env.unwrapped.params
    rng = np.random.default_rng(1)
    _, info = env.reset(seed=1)
    for k in range(200):
        # extremes and random ranges: [1, 1] drives the stress to 1, [0, 0] to 0
        a = rng.uniform(-1, 1, 2) if k % 3 else rng.choice([-1.0, 1.0], 2)
        _, r, term, trunc, new = env.step(a.astype(np.float32))
        assert math.isfinite(r) and not term and not trunc
        compaction = (p.ly - 1) * (new["avrho"] - info["avrho"])
        assert compaction >= -1e-12 and compaction <= 1.0 + 1e-12
        sigma = new["band_density"]
        if task == "stress_limit":
            want = compaction - p.stress_penalty * max(0.0, sigma - p.stress_limit)
        else:
            want = compaction - p.work_cost * sigma
        assert r == pytest.approx(want, abs=1e-9)
        info = new


@pytest.mark.parametrize(
    "task, rule", [("stress_limit", StressGuard()), ("shear_work", CompactThenDilate())]
)
def test_no_constant_refresh_range_solves_the_task(task, rule):
    """A feedback rule beats every constant range on a coarse grid (4 seeds, common numbers)."""
    grid = [(i / 5, j / 5) for i in range(6) for j in range(i, 6)]
    policies = [ConstantRange(a, b) for a, b in grid] + [rule]
    ret = episode_returns(policies, seeds=range(4), task=task).mean(axis=1)
    assert ret[-1] > ret[:-1].max() + 1.0, (task, dict(zip(grid, ret.round(2), strict=False)))


# --- rendering -----------------------------------------------------------------------------
def test_rgb_array_render_is_the_density_map_with_the_band_in_red():
    env = gym.make(ENV_ID, lx=12, ly=10, render_mode="rgb_array", render_scale=3)
    _, info = env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (30, 36, 3)
    cells = frame[::3, ::3]
    band = np.zeros((10, 12), bool)
    band[info["band"], np.arange(12)] = True
    assert (cells[band] == shear_env._engine.BAND_RGB).all()
    rho = env.unwrapped._engine.state.public_field(0)
    np.testing.assert_array_equal(cells[~band][:, 0], np.rint(255 * rho[~band]).astype(np.uint8))


def test_human_render_draws_with_matplotlib_and_closes(monkeypatch):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.setattr(plt, "pause", lambda _: None)
    env = gym.make(ENV_ID, render_mode="human")
    env.reset(seed=0)
    env.step(env.unwrapped.noop_action)
    fig = env.unwrapped._fig
    assert fig is not None and plt.fignum_exists(fig.number)
    clone = pickle.loads(pickle.dumps(env))  # the figure is dropped, not pickled
    assert clone.unwrapped._fig is None
    env.close()
    assert not plt.fignum_exists(fig.number)
