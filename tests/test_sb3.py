"""Stable-Baselines3: SB3's checker passes, the native adapter equals DummyVecEnv, PPO runs."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from test_env import assert_same

pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor  # noqa: E402

from shear_env import ENV_ID, ShearBandEnv, make_sb3_vec_env  # noqa: E402

# SB3's checker advises on float "images" (its CnnPolicy wants uint8, >= 36 x 36); the env's
# observation is float32 in [0, 1] by design (use MlpPolicy or a custom feature extractor).
IMAGE_ADVICE = ("is an image but", "minimal resolution for an image")


@pytest.mark.parametrize("kwargs", [{}, {"band_channel": False, "task": "shear_work"}])
def test_sb3_check_env_passes(kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(ShearBandEnv(**kwargs), warn=True)
    other = [str(w.message) for w in caught if not any(s in str(w.message) for s in IMAGE_ADVICE)]
    assert other == []


def dummy_of_singles(n, seed, **kwargs):
    env = DummyVecEnv([lambda: gym.make(ENV_ID, **kwargs) for _ in range(n)])
    env.seed(seed)
    return env


@pytest.mark.parametrize("kwargs", [{"lx": 12, "ly": 10}, {"task": "shear_work"}])
def test_sb3_adapter_equals_dummy_vec_env_of_single_envs(kwargs):
    n, steps = 4, 9
    ours = make_sb3_vec_env(n, seed=3, max_episode_steps=steps, **kwargs)
    ref = dummy_of_singles(n, 3, max_episode_steps=steps, **kwargs)
    assert isinstance(ours, VecEnv) and ours.num_envs == n
    assert ours.observation_space == ref.observation_space
    assert ours.action_space == ref.action_space
    assert_same(ours.reset(), ref.reset())
    assert_same(ours.reset_infos, ref.reset_infos)
    rng = np.random.default_rng(0)
    for k in range(1, 41):
        actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        a, b = ours.step(actions), ref.step(actions)
        assert_same(a, b)
        assert_same(ours.reset_infos, ref.reset_infos)
        obs, rewards, dones, infos = a
        assert rewards.dtype == np.float32 and dones.all() == (k % steps == 0)
        for info, o in zip(infos, obs, strict=True):
            assert info["TimeLimit.truncated"] == (k % steps == 0)
            if k % steps == 0:  # the episode's last obs; obs is already the next episode's
                assert info["terminal_observation"].shape == o.shape
                assert not np.array_equal(info["terminal_observation"], o)


def test_sb3_adapter_attributes_and_render():
    env = make_sb3_vec_env(2, seed=0, render_mode="rgb_array", lx=8, ly=8)
    assert env.get_attr("render_mode") == ["rgb_array", "rgb_array"]
    np.testing.assert_array_equal(env.get_attr("noop_action")[0], [0.0, 1.0])
    assert env.env_is_wrapped(gym.Wrapper) == [False, False]
    env.reset()
    images = env.get_images()
    assert len(images) == 2 and images[0].shape == (64, 64, 3)
    env.close()


def test_ppo_smoke_run_on_the_adapter():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    env = VecMonitor(make_sb3_vec_env(4, seed=0, max_episode_steps=32, lx=8, ly=8))
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    assert len(model.ep_info_buffer) == 8  # VecMonitor saw 2 episodes of each sub-env
    obs = env.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (4, 2) and np.all(np.abs(actions) <= 1.0)
