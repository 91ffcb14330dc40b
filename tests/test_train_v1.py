"""agents.train (Stable-Baselines3) on ShearBand-v1: a tiny run, its safe model, its checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")
yaml = pytest.importorskip("yaml")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.policies import MultiInputActorCriticPolicy  # noqa: E402

import shear_env  # noqa: E402
from agents import load_policy  # noqa: E402
from agents.evaluate import evaluate_v1  # noqa: E402
from agents.policy_io import loads_strict  # noqa: E402
from agents.train import (  # noqa: E402
    Args,
    check_hyperparams,
    load_hyperparams,
    parse_lattice,
    train,
)

ROOT = Path(__file__).resolve().parents[1]
V1 = "ShearBand-v1"
# A tiny run: 8 x 8 lattices (a budget of 6 steps), 8 lattices x 12 steps a rollout, 192 steps
# (two rollouts, two updates), evaluated at 96 and 192 steps.
TINY_HP = ["n_envs=8", "n_steps=12", "batch_size=32", "n_epochs=2"]


def tiny_args(tmp_path: Path, **kw) -> Args:
    base = dict(
        env_id=V1,
        lattice="8x8",
        total_timesteps=192,
        hp=list(TINY_HP),
        n_eval_episodes=2,
        eval_freq=96,
        run_root=str(tmp_path / "runs"),
        progress_bar=False,
        tensorboard=False,
    )
    return Args(**(base | kw))


def test_committed_v1_hyperparameters_pass_the_checks():
    for lattice in ("16x16", "32x32"):
        hp = load_hyperparams(V1, lattice)
        assert hp["policy"] == "MultiInputPolicy" and "max_episode_steps" not in hp
        assert hp["env_kwargs"] == {"lookahead": True}
        ly, lx = parse_lattice(lattice)
        budget = shear_env.v1.default_budget(ly)
        assert hp["n_steps"] == budget  # one episode per lattice per rollout
        check_hyperparams(hp, {**hp["env_kwargs"], "ly": ly, "lx": lx}, V1)


def test_tiny_v1_training_saves_a_safe_model_that_acts_as_the_sb3_policy(tmp_path):
    prefix = tmp_path / "m" / "sb3_v1_tiny"
    run_dir = train(tiny_args(tmp_path, save_model=str(prefix), exp_name="tiny"))
    assert run_dir.name.startswith(f"{V1}__tiny__0__")
    for name in ("config.yaml", "command.txt", "model.zip", "best_model.zip", "evaluations.npz"):
        assert (run_dir / name).is_file(), name
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert cfg["env_id"] == V1 and cfg["max_episode_steps"] is None
    assert cfg["env_kwargs"] == {"lookahead": True, "ly": 8, "lx": 8}
    assert cfg["trained_timesteps"] >= 192
    side = loads_strict((tmp_path / "m" / "sb3_v1_tiny.json").read_text())
    assert side["env"] == {"id": V1, "kwargs": {"lookahead": True, "ly": 8, "lx": 8}}
    assert side["policy"]["kind"] == "sb3_actor_critic"
    assert len(side["train"]["learning_curve"]["timesteps"]) == 2

    pol = load_policy(prefix.with_suffix(".safetensors"))
    assert isinstance(pol.module, MultiInputActorCriticPolicy)
    # the saved model is the best on the validation seeds, the one SB3 wrote as best_model.zip
    assert side["train"]["model"].startswith("best")
    sb3 = PPO.load(run_dir / "best_model.zip", device="cpu")  # our own file: trusted
    env = shear_env.make_sb3_vec_env(4, seed=100_000, env_id=V1, **side["env"]["kwargs"])
    assert pol.observation_space == env.observation_space
    obs, steps = env.reset(), 0
    while True:
        a = sb3.predict(obs, deterministic=True)[0]
        np.testing.assert_array_equal(pol.predict(obs)[0], a)
        obs, _, dones, infos = env.step(a)
        steps += 1
        if dones.all():
            break
    env.close()
    assert steps == shear_env.v1.default_budget(8)  # the budget ended the episode
    assert not any(info["TimeLimit.truncated"] for info in infos)

    result = evaluate_v1(pol, range(100_000, 100_004))  # what `python -m agents.evaluate` runs
    assert result["env_id"] == V1 and len(result["default"]["returns"]["ppo"]) == 4


BAD_V1 = [
    (["policy=MlpPolicy"], "policy must be 'MultiInputPolicy'"),
    (["n_steps=0"], "n_steps must be a positive integer"),
    (["env_kwargs.task=shear_work"], "task is not a keyword of ShearBand-v1"),
    (["env_kwargs.budgett=3"], "unknown keyword argument(s) ['budgett']"),
    (["max_episode_steps=0"], "max_episode_steps must be null"),
    (["policy_kwargs.features_extractor=lattice_cnn"], "takes SB3's CombinedExtractor"),
]


@pytest.mark.parametrize("hp,words", BAD_V1, ids=[h[0] for h, _ in BAD_V1])
def test_a_bad_v1_hyperparameter_is_refused_before_the_work(tmp_path, hp, words):
    with pytest.raises(ValueError) as e:
        train(tiny_args(tmp_path, hp=TINY_HP + hp))
    assert words in str(e.value), str(e.value)
    assert not (tmp_path / "runs").exists()


def test_v1_cli_reports_a_bad_hp_and_exits(tmp_path, capsys):
    from agents.train import main

    argv = ["--env-id", V1, "--lattice", "8x8", "--run-root", str(tmp_path / "runs")]
    with pytest.raises(SystemExit) as e:
        main([*argv, "--hp", "gamma=2"])
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert "agents.train: error: hyperparameter gamma must be a number in (0, 1], got 2\n" in err
    assert "Traceback" not in err
    assert not (tmp_path / "runs").exists()
