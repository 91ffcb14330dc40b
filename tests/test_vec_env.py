"""The native vector env: it is what ``make_vec`` returns, and it equals single envs exactly."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from test_env import assert_same

from core import ShearModel
from shear_env import ENV_ID, ShearBandVectorEnv
from shear_env._engine import _ParallelChooser

MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP]


def sync_of_singles(n, autoreset_mode, max_episode_steps, **kwargs):
    fns = [
        lambda: gym.make(ENV_ID, max_episode_steps=max_episode_steps, **kwargs) for _ in range(n)
    ]
    return SyncVectorEnv(fns, autoreset_mode=autoreset_mode)


def random_actions(rng, n):
    return rng.uniform(-1.1, 1.1, (n, 2)).astype(np.float32)


def test_make_vec_returns_the_native_env_with_autoreset_metadata():
    env = gym.make_vec(ENV_ID, num_envs=3, lx=8, ly=6)
    assert type(env) is ShearBandVectorEnv
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert env.max_episode_steps == 256
    assert env.observation_space.shape == (3, 2, 6, 8)
    assert env.action_space.shape == (3, 2)
    assert env.single_observation_space == gym.make(ENV_ID, lx=8, ly=6).observation_space
    same = gym.make_vec(ENV_ID, num_envs=2, autoreset_mode=AutoresetMode.SAME_STEP)
    assert same.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert ShearBandVectorEnv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(
    "kwargs",
    [
        {"lx": 16, "ly": 16},  # 64 rows of uniforms buffered: an episode crosses refills
        {"lx": 12, "ly": 10, "task": "shear_work", "band_channel": False},
        {"lx": 100, "ly": 23, "lattice": "tilted", "boundary": "open"},  # field > buffer
    ],
)
def test_vector_env_equals_single_envs_seeded_seed_plus_i(mode, kwargs):
    n, steps, horizon = 5, 7, 40
    vec = ShearBandVectorEnv(n, max_episode_steps=steps, autoreset_mode=mode, **kwargs)
    ref = sync_of_singles(n, mode, steps, **kwargs)
    assert_same(vec.reset(seed=10), ref.reset(seed=10))
    rng = np.random.default_rng(0)
    for k in range(horizon):
        if k == 17:  # a reset without seed continues every sub-env's stream
            assert_same(vec.reset(), ref.reset())
        actions = random_actions(rng, n)
        assert_same(vec.step(actions), ref.step(actions))
    seeds = [3, None, 8, 1, None]  # a seed list, None keeping the sub-env's stream
    assert_same(vec.reset(seed=seeds), ref.reset(seed=seeds))
    for _ in range(10):
        actions = random_actions(rng, n)
        assert_same(vec.step(actions), ref.step(actions))


def test_disabled_autoreset_with_reset_mask_equals_single_envs():
    n, steps = 4, 5
    mode = AutoresetMode.DISABLED
    vec = ShearBandVectorEnv(n, max_episode_steps=steps, autoreset_mode=mode, lx=8, ly=8)
    ref = sync_of_singles(n, mode, steps, lx=8, ly=8)
    assert_same(vec.reset(seed=0), ref.reset(seed=0))
    rng = np.random.default_rng(1)
    for _ in range(23):
        actions = random_actions(rng, n)
        out = vec.step(actions)
        assert_same(out, ref.step(actions))
        done = out[2] | out[3]
        if done.any():
            assert_same(
                vec.reset(options={"reset_mask": done}), ref.reset(options={"reset_mask": done})
            )


@pytest.mark.parametrize("parallel", [True, False, "auto"])
def test_noop_sub_env_i_reproduces_core_model_seeded_seed_plus_i(parallel):
    n = 6
    env = gym.make_vec(
        ENV_ID, num_envs=n, max_episode_steps=None, lattice="tilted", parallel=parallel
    )
    env.reset(seed=100)
    models = [ShearModel(env.config, seed=100 + i) for i in range(n)]
    noop = np.tile(env.noop_action, (n, 1))
    for _ in range(150):  # crosses the uniform buffer's refills
        env.step(noop)
        for m in models:
            m.step()
    for i, m in enumerate(models):
        np.testing.assert_array_equal(env._engine.state.public_field(i), m.rho)
        np.testing.assert_array_equal(env._engine.state.bands[i], m.band)


def test_a_seeded_reset_mid_run_equals_a_fresh_env():
    a = ShearBandVectorEnv(3, lx=8, ly=8)
    b = ShearBandVectorEnv(3, lx=8, ly=8)
    a.reset(seed=1)
    for _ in range(13):
        a.step(random_actions(np.random.default_rng(2), 3))
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    assert_same(a.reset(seed=5), b.reset(seed=5))
    for _ in range(70):
        assert_same(a.step(random_actions(rng_a, 3)), b.step(random_actions(rng_b, 3)))


def test_pickle_round_trip_of_the_vector_env():
    env = ShearBandVectorEnv(4, max_episode_steps=9, lx=8, ly=8)
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(11):
        env.step(random_actions(rng, 4))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(30):
        actions = random_actions(rng, 4)
        assert_same(env.step(actions), clone.step(actions))


def test_paper_mode_vector_env_ignores_actions():
    env = ShearBandVectorEnv(2, action_mode="paper")
    env.reset(seed=0)
    models = [ShearModel(env.config, seed=i) for i in range(2)]
    for _ in range(20):
        env.step(np.full((2, 2), np.nan))
        for m in models:
            m.step()
    for i, m in enumerate(models):
        np.testing.assert_array_equal(env._engine.state.public_field(i), m.rho)


@pytest.mark.parametrize(
    "actions, match",
    [
        (np.array([[0.0, 1.0], [np.nan, 0.0], [0.0, 0.0]]), r"finite.*sub-env\(s\) \[1\]"),
        (np.zeros((2, 2)), "shape"),
        (np.zeros(6), "shape"),
    ],
)
def test_bad_vector_actions_raise_value_errors(actions, match):
    env = ShearBandVectorEnv(3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(actions)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"autoreset_mode": "sometimes"}, "autoreset_mode"),
        ({"render_mode": "human"}, "render_mode"),
        ({"ly": 1}, "ly"),
        ({"task": "x"}, "task"),
        ({"colour": "red"}, "colour"),
        ({"parallel": "yes"}, "parallel"),
        ({"parallel": None}, "parallel"),
    ],
)
def test_bad_vector_keyword_arguments_raise_value_errors_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ShearBandVectorEnv(**kwargs)


def test_bad_seeds_and_reset_masks_raise():
    env = ShearBandVectorEnv(3)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="num_envs=3"):
        env.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.zeros(3, bool)})
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((3, 2)))


def test_vector_render_returns_one_frame_per_sub_env():
    env = gym.make_vec(ENV_ID, num_envs=3, lx=8, ly=6, render_mode="rgb_array", render_scale=2)
    env.reset(seed=0)
    frames = env.render()
    assert len(frames) == 3 and all(f.shape == (12, 16, 3) and f.dtype == np.uint8 for f in frames)
    single = gym.make(ENV_ID, lx=8, ly=6, render_mode="rgb_array", render_scale=2)
    single.reset(seed=1)
    np.testing.assert_array_equal(frames[1], single.render())


def test_auto_parallel_switches_modes_without_changing_a_number():
    envs = [ShearBandVectorEnv(4, lx=8, ly=8, parallel=p) for p in ("auto", False)]
    envs[0]._engine.chooser = _ParallelChooser(base=8, cap=8, window=4)  # probe often
    rngs = [np.random.default_rng(0), np.random.default_rng(0)]
    assert_same(*(e.reset(seed=9) for e in envs))
    modes = []
    for _ in range(150):
        outs = [e.step(random_actions(r, 4)) for e, r in zip(envs, rngs, strict=True)]
        assert_same(*outs)
        modes.append(envs[0]._engine.parallel)
    assert set(modes) == {True, False}


def run_chooser(chooser, cost, steps):
    """The modes a chooser picks when a step costs ``cost(mode, k)`` seconds."""
    picked = []
    for k in range(steps):
        mode = chooser.pick()
        picked.append(mode)
        chooser.record(mode, cost(mode, k))
    return picked


def test_parallel_chooser_moves_to_the_faster_mode_and_backs_off_probing():
    # serial much faster (busy machine): it switches at the first probe, then probes rarely
    c = _ParallelChooser(base=10, cap=80, probe=3, window=4)
    picked = run_chooser(c, lambda mode, k: 50.0 if mode else 1.0, 400)
    assert all(picked[:4]) and not any(picked[4:7])  # 4 parallel, probe serial, switch
    probes = [k for k in range(7, 400) if picked[k]]
    gaps = np.diff([k for k in probes if not picked[k - 1]])
    assert list(gaps[:4]) == [23, 43, 83, 83]  # 10, 20, 40, 80 serial steps + 3 probe steps
    # parallel faster (idle machine): it stays parallel; the probes lose and back off
    c = _ParallelChooser(base=10, cap=80, probe=3, window=4)
    picked = run_chooser(c, lambda mode, k: 1.0 if mode else 2.0, 400)
    assert sum(not m for m in picked) == 3 * 6 and all(picked[:4])
    # conditions change: a slowdown of the current mode brings the probe forward
    c = _ParallelChooser(base=10, cap=10_000, probe=3, window=4)
    picked = run_chooser(c, lambda mode, k: (1.0 if k < 200 else 50.0) if mode else 2.0, 290)
    trace = "".join("P" if m else "." for m in picked[200:])
    # two slow steps double the median: probe serial (3 steps), switch, then rare probes back
    assert trace == "PP" + "." * 13 + "PPP" + "." * 20 + "PPP" + "." * 40 + "PPP" + "." * 6
