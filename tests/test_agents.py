"""PPO baselines: training runs, determinism, the feature extractor, committed models, evaluate."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")
yaml = pytest.importorskip("yaml")

import gymnasium as gym  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402

from agents import baselines as B  # noqa: E402
from agents.evaluate import POLICY_ORDER, evaluate, load_config  # noqa: E402
from agents.features import LatticeCNN, min_path_density  # noqa: E402
from agents.train import Args, load_hyperparams, parse_lattice, train  # noqa: E402
from core import minimal_band  # noqa: E402
from shear_env import ShearBandVectorEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted((ROOT / "agents" / "models").glob("ppo_*.zip"))

# A tiny run: 8 x 8 lattices, 32-step episodes, 256 env steps, two evaluations.
TINY_HP = [
    "n_envs=4",
    "n_steps=32",
    "batch_size=64",
    "n_epochs=2",
    "max_episode_steps=32",
    "policy_kwargs.features_extractor_kwargs.channels=[4]",
    "policy_kwargs.features_extractor_kwargs.strides=[1]",
]


def tiny_args(tmp_path: Path, **kw) -> Args:
    base = dict(
        lattice="8x8",
        total_timesteps=256,
        hp=list(TINY_HP),
        n_eval_episodes=2,
        eval_freq=128,
        run_root=str(tmp_path),
        progress_bar=False,
    )
    return Args(**(base | kw))


def test_smoke_training_subprocess_writes_the_run_directory(tmp_path):
    cmd = [sys.executable, "-m", "agents.train", "--lattice", "8x8", "--total-timesteps", "256"]
    cmd += ["--n-eval-episodes", "2", "--eval-freq", "128", "--run-root", str(tmp_path)]
    cmd += ["--exp-name", "smoke", "--save-model", str(tmp_path / "m" / "ppo_tiny"), "--hp"]
    cmd += TINY_HP
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, check=True)
    run_dir = Path(out.stdout.strip().splitlines()[-1])
    assert run_dir.parent == tmp_path and run_dir.name.startswith("ShearBand-v0__smoke__0__")
    for name in ("config.yaml", "command.txt", "model.zip", "best_model.zip", "evaluations.npz"):
        assert (run_dir / name).is_file(), name
    assert any((run_dir / "tb").rglob("events.out.tfevents.*"))
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert cfg["env_kwargs"] == {"ly": 8, "lx": 8}
    assert cfg["hyperparams"]["n_steps"] == 32 and cfg["trained_timesteps"] >= 256
    assert "agents.train" in (run_dir / "command.txt").read_text()
    side = json.loads((tmp_path / "m" / "ppo_tiny.json").read_text())
    assert len(side["learning_curve"]["timesteps"]) == 2
    assert (tmp_path / "m" / "ppo_tiny.zip").is_file()


def test_two_trainings_with_the_same_seed_give_identical_parameters(tmp_path):
    a = train(tiny_args(tmp_path / "a", eval_freq=0, tensorboard=False))
    b = train(tiny_args(tmp_path / "b", eval_freq=0, tensorboard=False))
    c = train(tiny_args(tmp_path / "c", eval_freq=0, tensorboard=False, seed=1))
    pa = PPO.load(a / "model.zip", device="cpu").policy.state_dict()
    pb = PPO.load(b / "model.zip", device="cpu").policy.state_dict()
    pc = PPO.load(c / "model.zip", device="cpu").policy.state_dict()
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k
    assert any(not torch.equal(pa[k], pc[k]) for k in pa)


def test_hyperparameters_merge_default_lattice_entry_and_overrides():
    hp = load_hyperparams("ShearBand-v0", "32x32", ["learning_rate=1e-4", "env_kwargs.task=x"])
    assert hp["learning_rate"] == pytest.approx(1e-4) and isinstance(hp["learning_rate"], float)
    assert hp["env_kwargs"]["task"] == "x"
    fk = hp["policy_kwargs"]["features_extractor_kwargs"]
    assert fk["strides"] == [2, 1] and fk["channels"] == [8, 16]  # 32x32 entry over default
    assert load_hyperparams("ShearBand-v0", "16x16")["policy_kwargs"]["net_arch"]["pi"] == [64]
    assert parse_lattice("16x32") == (16, 32)
    with pytest.raises(ValueError, match="key=value"):
        load_hyperparams("ShearBand-v0", "16x16", ["n_steps"])


@pytest.mark.parametrize("lattice", ["site", "tilted"])
@pytest.mark.parametrize("boundary", ["periodic", "open"])
def test_min_path_density_equals_the_core_band_search(lattice, boundary):
    rng = np.random.default_rng(1)
    fields = rng.random((6, 10, 7))
    got = min_path_density(torch.tensor(fields), lattice, boundary).numpy()
    ref = [minimal_band(f, lattice, boundary)[1] / 7 for f in fields]
    np.testing.assert_allclose(got, ref, rtol=1e-12)


def test_lattice_cnn_respects_periodic_rows_and_is_exact_on_the_stress():
    env = ShearBandVectorEnv(3)
    obs, info = env.reset(seed=5)
    space = env.single_observation_space
    torch.manual_seed(0)
    periodic = LatticeCNN(space, 32, (4, 8), (1, 2), boundary="periodic")
    t = torch.as_tensor(obs)
    rolled = torch.roll(t, 6, dims=2)  # shift the rows: the same physical state on a torus
    with torch.no_grad():
        torch.testing.assert_close(periodic(rolled), periodic(t), rtol=1e-5, atol=1e-6)
        s = periodic.summary_features(t).numpy()
    np.testing.assert_allclose(s[:, 0], info["band_density"], rtol=1e-6)  # sigma
    np.testing.assert_allclose(s[:, 1], info["avrho"], rtol=1e-5)
    assert (s[:, 2] >= s[:, 0]).all()  # a [1, 1] refresh can only raise the weakest path
    walls = LatticeCNN(space, 32, (4, 8), boundary="open")
    with torch.no_grad():
        assert not torch.allclose(walls(rolled), walls(t))
    with pytest.raises(ValueError, match="lattice"):
        LatticeCNN(space, lattice="hierarchical")


def test_best_constant_is_searched_on_training_seeds_only():
    assert set(B.TRAIN_SEEDS).isdisjoint(range(B.HELD_OUT_START, B.HELD_OUT_START + 10**6))
    assert max(B.TRAIN_SEEDS) < B.VALIDATION_START < B.HELD_OUT_START
    s = B.search_best_constant({"lx": 8, "ly": 8}, seeds=range(3), step=0.5, max_episode_steps=16)
    assert s.seeds == (0, 1, 2) and len(s.ranked) == 6
    assert s.mean_return == max(r[2] for r in s.ranked) and (s.a, s.b) == s.ranked[0][:2]


def test_rollout_uses_common_random_numbers():
    env_kwargs = {"lx": 8, "ly": 6}
    res = B.rollout({"x": B.noop(env_kwargs), "y": B.noop(env_kwargs)}, [3, 4], env_kwargs, 20)
    np.testing.assert_array_equal(res["x"].returns, res["y"].returns)
    env = gym.make("ShearBand-v0", max_episode_steps=20, **env_kwargs)
    env.reset(seed=4)
    total = sum(env.step(env.unwrapped.noop_action)[1] for _ in range(20))
    assert res["x"].returns[1] == pytest.approx(total, rel=1e-12)


@pytest.mark.skipif(not MODELS, reason="no committed models")
@pytest.mark.parametrize("model", MODELS, ids=[m.stem for m in MODELS])
def test_committed_model_loads_and_replays_its_evaluation(model):
    cfg = load_config(model)
    ev = json.loads(Path(str(model.with_suffix("")) + ".eval.json").read_text())
    seed = ev["seeds"][0]
    env = gym.make("ShearBand-v0", max_episode_steps=cfg["max_episode_steps"], **cfg["env_kwargs"])
    ppo = PPO.load(model, device="cpu")
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        action, _ = ppo.predict(obs, deterministic=True)
        obs, r, term, trunc, _ = env.step(action)
        total, done = total + r, term or trunc
    # The single env equals the vector env's sub-env, so the committed evaluation replays (the
    # tolerance allows another CPU's float rounding in the network, not another policy).
    assert total == pytest.approx(ev["policies"]["ppo"]["returns"][0], rel=1e-3, abs=1e-3)
    assert ev["comparison"]["noop"]["ppo_better_by_3_sem"]
    assert ev["comparison"]["random"]["ppo_better_by_3_sem"]


@pytest.mark.skipif(not MODELS, reason="no committed models")
def test_evaluate_json_parses_with_all_policies():
    cmd = [sys.executable, "-m", "agents.evaluate", str(MODELS[0]), "--seeds", "100000:100003"]
    cmd += ["--train-seeds", "0:2", "--grid-step", "0.5", "--json"]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, check=True)
    res = json.loads(out.stdout)
    assert list(res["policies"]) == list(POLICY_ORDER)
    for p in res["policies"].values():
        assert len(p["returns"]) == 3 and np.isfinite(p["mean_return"]) and p["sem"] >= 0
        assert len(p["final_avrho"]) == 3 and len(p["peak_band_density"]) == 3
    assert res["best_constant_search"]["train_seeds"] == [0, 2]
    assert set(res["comparison"]) == set(POLICY_ORDER) - {"ppo"}


def test_evaluate_without_a_model_compares_the_baselines():
    res = evaluate(None, range(100000, 100002), {"lx": 8, "ly": 8}, 16, range(2), 0.5)
    assert list(res["policies"]) == list(POLICY_ORDER[1:]) and res["comparison"] == {}
    assert res["policies"]["noop"]["returns"] != res["policies"]["random"]["returns"]
