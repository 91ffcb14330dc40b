"""PPO baselines: training runs, determinism, the feature extractor, committed models, evaluate."""

from __future__ import annotations

import dataclasses
import json
import logging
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
from agents import load_policy  # noqa: E402
from agents.evaluate import POLICY_ORDER, evaluate  # noqa: E402
from agents.features import LatticeCNN, min_path_density  # noqa: E402
from agents.policy_io import loads_strict  # noqa: E402
from agents.train import Args, load_hyperparams, parse_lattice, train  # noqa: E402
from core import minimal_band  # noqa: E402
from shear_env import ShearBandVectorEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted((ROOT / "agents" / "models").glob("ppo_*.safetensors"))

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


# slow (~3 s): an SB3 training through the command line; the fast tier trains SB3 once
# in tests/test_train_v1.py
@pytest.mark.slow
def test_smoke_training_command_line_writes_the_run_directory(tmp_path, capsys, caplog):
    # ``main(argv)`` in this process: the same parsing, checks, logging and output as
    # ``python -m agents.train`` (the console script itself: tests/test_cli.py).
    from agents.train import main

    # one rollout of 4 x 32 steps (one update), evaluated at 64 and 128 steps
    argv = ["--lattice", "8x8", "--total-timesteps", "128", "--n-eval-episodes", "2"]
    argv += ["--eval-freq", "64", "--run-root", str(tmp_path), "--exp-name", "smoke"]
    argv += ["--save-model", str(tmp_path / "m" / "ppo_tiny"), "--progress-bar", "false"]
    caplog.set_level(logging.INFO, logger="agents.train")
    main([*argv, "--hp", *TINY_HP])
    run_dir = Path(capsys.readouterr().out.strip().splitlines()[-1])
    assert run_dir.parent == tmp_path and run_dir.name.startswith("ShearBand-v0__smoke__0__")
    for name in ("config.yaml", "command.txt", "model.zip", "best_model.zip", "evaluations.npz"):
        assert (run_dir / name).is_file(), name
    assert any((run_dir / "tb").rglob("events.out.tfevents.*"))
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    assert cfg["env_kwargs"] == {"ly": 8, "lx": 8}
    assert cfg["hyperparams"]["n_steps"] == 32 and cfg["trained_timesteps"] >= 128
    assert "agents.train" in (run_dir / "command.txt").read_text()
    logged = [r.getMessage() for r in caplog.records if r.name == "agents.train"]
    assert f"run directory {run_dir}" in logged  # to stderr under configure_logging
    assert any("(model: best on the validation seeds, at " in m for m in logged)
    text = (tmp_path / "m" / "ppo_tiny.json").read_text()
    side = loads_strict(text)
    assert len(side["train"]["learning_curve"]["timesteps"]) == 2
    assert side["env"] == {
        "id": "ShearBand-v0",
        "kwargs": {"ly": 8, "lx": 8},
        "max_episode_steps": 32,
    }
    assert side["command"].startswith("python -m agents.train --lattice 8x8 ")
    assert str(tmp_path) not in text and str(ROOT) not in text  # repo-relative provenance
    assert not list((tmp_path / "m").glob("*.zip"))
    # The saved model is the best one on the validation seeds, the same as SB3's best_model.zip.
    saved = load_policy(tmp_path / "m" / "ppo_tiny.safetensors").module.state_dict()
    best = PPO.load(run_dir / "best_model.zip", device="cpu").policy.state_dict()  # our own
    assert saved.keys() == best.keys() and all(torch.equal(saved[k], best[k]) for k in saved)
    assert side["train"]["model"].startswith("best on the validation seeds, at ")


@pytest.mark.slow  # two fresh interpreters (torch, SB3) and three trainings: ~15 s
def test_two_trainings_with_the_same_seed_give_identical_parameters(tmp_path):
    # Fresh processes, as a user reruns a command: in one process, some earlier torch CPU
    # kernels (a convolution, a QR) change the float rounding of the first training after them.
    def run(name: str, seed: int) -> dict:
        cmd = [sys.executable, "-m", "agents.train", "--lattice", "8x8", "--total-timesteps"]
        cmd += ["256", "--eval-freq", "0", "--tensorboard", "false", "--progress-bar", "false"]
        cmd += ["--seed", str(seed), "--run-root", str(tmp_path / name)]
        cmd += ["--save-model", str(tmp_path / name / "m"), "--hp", *TINY_HP]
        subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, check=True)
        return load_policy(tmp_path / name / "m.safetensors").module.state_dict()

    pa, pb = run("a", 0), run("b", 0)
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k
    pc = PPO.load(train(tiny_args(tmp_path / "c", eval_freq=0, seed=1)) / "model.zip").policy
    pc = pc.state_dict()
    assert any(not torch.equal(pa[k], pc[k]) for k in pa)


# What the loader gave for the committed hyperparams.yml before it used YAML anchors (a custom
# deep merge of `default` into each entry and a float hack): the file must still load to these.
_V0 = {
    "n_timesteps": 2000000, "n_envs": 16, "max_episode_steps": 256, "env_kwargs": {},
    "policy": "MlpPolicy", "n_steps": 256, "batch_size": 1024, "n_epochs": 4,
    "learning_rate": 0.0003, "gamma": 0.995, "gae_lambda": 0.95, "clip_range": 0.2,
    "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5,
    "policy_kwargs": {
        "features_extractor": "lattice_cnn",
        "features_extractor_kwargs": {
            "features_dim": 128, "channels": [8, 16], "strides": [1, 1], "summary": True,
        },
        "net_arch": {"pi": [64], "vf": [64]}, "activation_fn": "tanh", "log_std_init": -1.0,
    },
}  # fmt: skip
_V1 = {
    "n_timesteps": 2000000, "n_envs": 64, "env_kwargs": {"lookahead": True},
    "policy": "MultiInputPolicy", "n_steps": 12, "batch_size": 256, "n_epochs": 4,
    "learning_rate": 0.0003, "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2,
    "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5,
    "policy_kwargs": {
        "net_arch": {"pi": [64, 64], "vf": [64, 64]}, "activation_fn": "tanh",
        "log_std_init": -1.0,
    },
}  # fmt: skip
_V0_32 = json.loads(json.dumps(_V0))
_V0_32["policy_kwargs"]["features_extractor_kwargs"]["strides"] = [2, 1]
BEFORE_ANCHORS = {
    ("ShearBand-v0", "16x16"): _V0,
    ("ShearBand-v0", "32x32"): _V0_32,
    ("ShearBand-v0", "8x8"): _V0,  # a size without an entry: the default
    ("ShearBand-v1", "16x16"): _V1,
    ("ShearBand-v1", "32x32"): {**_V1, "n_steps": 24, "batch_size": 512},
    ("ShearBand-v1", "8x8"): _V1,
}


@pytest.mark.parametrize("key", sorted(BEFORE_ANCHORS), ids=" ".join)
def test_the_anchored_hyperparameter_file_loads_as_before(key):
    hp = load_hyperparams(*key)
    # the same keys, order, values and types (3e-4 a float, 0.0 not 0) as before the anchors
    assert json.dumps(hp) == json.dumps(BEFORE_ANCHORS[key])
    hp["policy_kwargs"]["net_arch"]["pi"].append(1)  # aliases are copied, not shared
    assert load_hyperparams(*key) == BEFORE_ANCHORS[key]


def test_hyperparameters_merge_default_lattice_entry_and_overrides():
    hp = load_hyperparams(
        "ShearBand-v0", "32x32", ["learning_rate=!!float 1e-4", "env_kwargs.task=x"]
    )
    assert hp["learning_rate"] == 1e-4 and isinstance(hp["learning_rate"], float)
    assert hp["env_kwargs"]["task"] == "x"
    fk = hp["policy_kwargs"]["features_extractor_kwargs"]
    assert fk["strides"] == [2, 1] and fk["channels"] == [8, 16]  # 32x32 entry over default
    assert load_hyperparams("ShearBand-v0", "16x16")["policy_kwargs"]["net_arch"]["pi"] == [64]
    assert parse_lattice("16x32") == (16, 32)
    with pytest.raises(ValueError, match="key=value"):
        load_hyperparams("ShearBand-v0", "16x16", ["n_steps"])
    # YAML 1.1 reads 1e-4 as a string: the check says so and how to write it
    from agents.train import check_hyperparams

    hp = load_hyperparams("ShearBand-v0", "8x8", ["learning_rate=1e-4"])
    assert hp["learning_rate"] == "1e-4"
    with pytest.raises(ValueError, match=r"learning_rate must be .*, got '1e-4' \(YAML"):
        check_hyperparams(hp, {"ly": 8, "lx": 8})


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
    ppo = load_policy(model)
    ev = json.loads(Path(str(model.with_suffix("")) + ".eval.json").read_text())
    assert ev["model"] == model.relative_to(ROOT).as_posix()
    seed = ev["seeds"][0]
    steps, env_kwargs = ppo.env["max_episode_steps"], ppo.env["kwargs"]
    env = gym.make("ShearBand-v0", max_episode_steps=steps, **env_kwargs)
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


@pytest.mark.slow  # the default run replays each model's first episode (the test above)
@pytest.mark.skipif(not MODELS, reason="no committed models")
@pytest.mark.parametrize("model", MODELS, ids=[m.stem for m in MODELS])
def test_committed_model_reproduces_all_the_committed_ppo_returns(model):
    # The committed evaluation was made with the SB3 zips before their conversion; the converted
    # model replays all of its held-out episodes in the same vector env (the same batch). On the
    # CPU that made it the returns are equal; on another CPU the network's float32 rounding
    # (other BLAS kernels) moves them by up to ~1e-6 relative (measured: 7e-7 on this project's
    # 2-core machine, 63 of 100 episodes). A different policy would move them by far more.
    ev = json.loads(Path(str(model.with_suffix("")) + ".eval.json").read_text())
    pol = load_policy(model)
    res = B.rollout({"ppo": pol}, range(*ev["seeds"]), pol.env["kwargs"], ev["max_episode_steps"])
    np.testing.assert_allclose(res["ppo"].returns, ev["policies"]["ppo"]["returns"], rtol=1e-5)


@pytest.mark.skipif(not MODELS, reason="no committed models")
def test_evaluate_json_parses_with_all_policies(capsys):
    from agents.evaluate import main

    argv = [str(MODELS[0]), "--seeds", "100000:100003", "--train-seeds", "0:2"]
    main([*argv, "--grid-step", "0.5", "--json"])
    res = json.loads(capsys.readouterr().out)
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


# ---------------------------------------------------------------------------------------------
# Checks before the work starts: agents.evaluate.

EVAL_ERRORS = [
    (dict(grid_step=0), "(0, 1]"),
    (dict(grid_step=-0.1), "(0, 1]"),
    (dict(grid_step=1.5), "(0, 1]"),
    (dict(grid_step=float("nan")), "(0, 1]"),
    (dict(grid_step=True), "(0, 1]"),
    (dict(grid_step=1e-9), "constant ranges, more than"),
    (dict(seeds=range(100000, 100000)), "non-empty range"),
    (dict(train_seeds=range(-2, 3)), "0 <= A < B"),
    (dict(env_kwargs={"lx": 8, "ly": 8}), "observation space"),
    (dict(env_kwargs={"band_channel": False}), "observation space"),
    (dict(env_kwargs={"no_such": 1}), "unknown keyword"),
    (dict(max_episode_steps=0), "positive integer"),
    (dict(model="agents/models/nothing.safetensors"), "no such"),
    (dict(model="agents/models/ppo_16x16.zip"), "--trust-pickle"),
]


@pytest.mark.skipif(not MODELS, reason="no committed models")
@pytest.mark.parametrize("change,words", EVAL_ERRORS, ids=[str(e[0]) for e in EVAL_ERRORS])
def test_evaluate_checks_everything_before_the_search(monkeypatch, change, words):
    import agents.evaluate as E

    def no_work(*a, **k):
        raise AssertionError("the baseline search started before the checks")

    monkeypatch.setattr(E, "search_best_constant", no_work)
    kw = dict(model=MODELS[0], seeds=range(100000, 100002), train_seeds=range(2), grid_step=0.5)
    with pytest.raises(ValueError) as e:
        E.evaluate(**(kw | change))
    assert words in str(e.value), str(e.value)


@pytest.mark.skipif(not MODELS, reason="no committed models")
@pytest.mark.parametrize(
    "argv,words",
    [
        (["--grid-step", "0"], "(0, 1]"),
        (["--seeds", "5"], "A:B"),
        (["--seeds", "7:3"], "0 <= A < B"),
        (["--train-seeds", "x:y"], "A:B"),
        (["--out", "{tmp}"], "is a directory"),
        (["--out", "{tmp}/missing/r.json"], "does not exist"),
    ],
)
def test_evaluate_cli_refuses_bad_arguments_before_any_work(
    tmp_path, monkeypatch, capsys, argv, words
):
    import agents.evaluate as E

    monkeypatch.setattr(E, "load_policy", lambda *a, **k: pytest.fail("loaded the model first"))
    with pytest.raises(SystemExit) as e:
        E.main([str(MODELS[0]), *(a.format(tmp=tmp_path) for a in argv)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith("agents.evaluate: ") and words in err


@pytest.mark.skipif(not MODELS, reason="no committed models")
def test_evaluate_json_is_strict_with_one_episode(tmp_path, capsys):
    from agents.evaluate import main

    out = tmp_path / "r.json"
    argv = [str(MODELS[0]), "--seeds", "100000:100001", "--train-seeds", "0:2"]
    main([*argv, "--grid-step", "0.5", "--json", "--out", str(out)])
    text = capsys.readouterr().out
    res = loads_strict(text)  # refuses NaN and Infinity
    assert res == loads_strict(out.read_text())
    assert res["policies"]["ppo"]["sem"] is None and res["comparison"]["noop"]["z"] is None
    assert not res["comparison"]["noop"]["ppo_better_by_3_sem"]  # undefined, not "better"
    assert np.isfinite(res["policies"]["ppo"]["mean_return"])


def test_plots_check_the_models_before_drawing(tmp_path, capsys):
    from agents.plots import main

    if not MODELS:
        pytest.skip("no committed models")
    for suffix in (".safetensors", ".json"):  # no .eval.json beside
        (tmp_path / f"m{suffix}").write_bytes(MODELS[0].with_suffix(suffix).read_bytes())
    with pytest.raises(SystemExit) as e:
        main([str(tmp_path / "m.safetensors"), "--out", str(tmp_path / "figs")])
    assert e.value.code == 2 and "m.eval.json" in capsys.readouterr().err
    assert not (tmp_path / "figs").exists()


# ---------------------------------------------------------------------------------------------
# Checks before the work starts: agents.train.

TRAIN_ERRORS = [
    (dict(total_timesteps=-5), "total_timesteps must be >= 1"),
    (dict(total_timesteps=0), "total_timesteps must be >= 1"),
    (dict(exp_name="../../x"), "exp_name must be a plain name"),
    (dict(exp_name="a/b"), "exp_name must be a plain name"),
    (dict(exp_name=".."), "exp_name must be a plain name"),
    (dict(exp_name=""), "exp_name must be a plain name"),
    (dict(seed=-1), "seed must be in"),
    (dict(seed=9999), "seed must be in"),
    (dict(n_eval_episodes=0), "n_eval_episodes must be in"),
    (dict(eval_freq=-1), "eval_freq must be >= 0"),
    (dict(torch_threads=0), "torch_threads must be >= 1"),
    (dict(numba_threads=0), "numba_threads must be in"),
    (dict(verbose=5), "verbose must be 0, 1 or 2"),
    (dict(device="nope"), "device must be a torch device"),
    (dict(save_model="m.zip"), "no .zip"),
    (dict(lattice="axb"), "lattice must look like"),
    (dict(lattice="1x16"), "ly must be >= 2"),
    (dict(env_id="ShearBand-v9"), "no hyperparameters for 'ShearBand-v9'"),
    (dict(hyperparams="no/such.yml"), "cannot read the hyperparameter file"),
    (dict(hp=["n_steps"]), "key=value"),
    (dict(hp=["n_stepz=5"]), "unknown hyperparameter 'n_stepz'"),
    (dict(hp=["n_steps=-1"]), "n_steps must be a positive integer"),
    (dict(hp=["n_steps=abc"]), "n_steps must be a positive integer"),
    (dict(hp=["n_steps=2.5"]), "n_steps must be a positive integer"),
    (dict(hp=["batch_size=1"]), "batch_size must be an integer >= 2"),
    (dict(hp=["gamma=1.5"]), "gamma must be a number in (0, 1]"),
    (dict(hp=["gae_lambda=nan"]), "gae_lambda must be a number in [0, 1]"),
    (dict(hp=["learning_rate=lin_-1"]), "learning_rate must be a number > 0"),
    (dict(hp=["learning_rate=0"]), "learning_rate must be a number > 0"),
    (dict(hp=["clip_range=lin_x"]), "clip_range must be"),
    (dict(hp=["ent_coef=-1"]), "ent_coef must be a number >= 0"),
    (dict(hp=["normalize_advantage=3"]), "normalize_advantage must be true or false"),
    (dict(hp=["use_sde=true"]), "use_sde must be false"),
    (dict(hp=["policy=CnnPolicy"]), "policy must be 'MlpPolicy'"),
    (dict(hp=["n_envs=0"]), "n_envs must be an integer in 1"),
    (dict(hp=["rollout_buffer_class=x"]), "cannot be set from YAML"),
    (dict(hp=["n_steps.x=1"]), "not a mapping"),
    (dict(hp=["env_kwargs.task=x"]), "task"),
    (dict(hp=["env_kwargs.ly=3"]), None),  # lattice wins over env_kwargs (ly, lx): allowed
    (dict(hp=["policy_kwargs.activation_fn=sigmoid"]), "activation_fn must be one of"),
    (dict(hp=["policy_kwargs.net_arch.pi=[-1]"]), "layer widths"),
    (dict(hp=["policy_kwargs.optimizer_class=x"]), "unknown keys ['optimizer_class']"),
    (dict(hp=["policy_kwargs.features_extractor=resnet"]), "features_extractor must be one of"),
    (dict(hp=["policy_kwargs.features_extractor_kwargs.strides=[3]"]), "strides must be 1 or 2"),
]


@pytest.mark.parametrize("change,words", TRAIN_ERRORS, ids=[str(e[0]) for e in TRAIN_ERRORS])
def test_train_checks_everything_before_the_work_starts(tmp_path, monkeypatch, change, words):
    import agents.train as T

    class NoWork(Exception):
        pass

    def no_work(*a, **k):
        raise NoWork

    monkeypatch.setattr(T, "make_env", no_work)  # the first step of the work
    base = tiny_args(tmp_path / "runs")
    args = dataclasses.replace(base, **(change | {"hp": base.hp + change.get("hp", [])}))
    if words is None:
        with pytest.raises(NoWork):
            T.train(args)
        return
    with pytest.raises(ValueError) as e:
        T.train(args)
    assert words in str(e.value), str(e.value)
    assert not (tmp_path / "runs").exists()  # no run directory was made


def test_train_cli_reports_a_bad_argument_and_exits(tmp_path, capsys):
    from agents.train import main

    with pytest.raises(SystemExit) as e:
        main(["--total-timesteps", "-5", "--run-root", str(tmp_path / "runs")])
    assert e.value.code == 2  # a usage error, as argparse's and tyro's
    err = capsys.readouterr().err
    assert err == "agents.train: error: total_timesteps must be >= 1, got -5\n"
    assert not (tmp_path / "runs").exists()
    with pytest.raises(SystemExit) as e:  # tyro's own parse error: the same status
        main(["--progress-bar", "maybe", "--run-root", str(tmp_path / "runs")])
    assert e.value.code == 2 and "expected true or false, got 'maybe'" in capsys.readouterr().err


def test_hyperparameter_checks_follow_ppos_signature():
    from agents.train import HP_CHECKS, SCRIPT_KEYS, check_hyperparams, ppo_parameters

    params = set(ppo_parameters())
    assert set(HP_CHECKS) - set(SCRIPT_KEYS) <= params  # no check for a keyword PPO lacks
    # every keyword of PPO is checked, except those that take Python classes
    assert params - set(HP_CHECKS) == {"rollout_buffer_class", "rollout_buffer_kwargs"}
    for lattice in ("16x16", "32x32"):  # the committed hyperparameters pass
        ly, lx = parse_lattice(lattice)
        check_hyperparams(load_hyperparams("ShearBand-v0", lattice), {"ly": ly, "lx": lx})
