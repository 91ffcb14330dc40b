"""The CleanRL-style PPO of ``agents.ppo``: training runs, determinism, the policy's features
against naive twins, save/load through ``agents.load_policy``, the committed v1 models, errors.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

import agents  # noqa: E402
from agents import _cli  # noqa: E402
from agents import ppo as P  # noqa: E402
from shear_env import reference as R  # noqa: E402
from shear_env import refresh_from_action  # noqa: E402
from shear_env.v1 import LOOKAHEAD_VALUES, ShearBandV1VectorEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = {size: ROOT / "agents" / "models" / f"ShearBand-v1_{size}_greedyprior.safetensors"
          for size in ("16x16", "32x32")}  # fmt: skip

# A tiny run: 8 x 8 lattices (budget 8), 4 lattices, 4 updates, evaluations on 4 seeds.
TINY = dict(
    lattice="8x8",
    env_kwargs=["budget=8"],
    num_envs=4,
    total_timesteps=128,
    num_minibatches=2,
    update_epochs=2,
    eval_seeds="10000:10004",
    eval_every=2,
    progress_bar=False,
)


def tiny_args(tmp_path: Path, **kw) -> P.Args:
    return P.Args(**({**TINY, "run_root": str(tmp_path)} | kw))


def params_of(run_dir: Path, name: str = "model_final") -> dict[str, torch.Tensor]:
    return agents.load_policy(run_dir / f"{name}.safetensors").module.state_dict()


def test_tiny_training_writes_the_run_directory(tmp_path):
    run = P.train(tiny_args(tmp_path, exp_name="tiny"))
    assert run.parent == tmp_path and run.name.startswith("ShearBand-v1__tiny__0__")
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["batch"] == 32 and cfg["num_updates"] == 4 and cfg["env_steps"] == 128
    assert cfg["budget"] == 8 and cfg["train_env_seeds"] == [0, 4]
    cmd = (run / "command.txt").read_text().strip()
    assert cmd.startswith(
        "python -m agents.ppo --lattice 8x8 --env-kwargs budget=8 --exp-name tiny "
        "--total-timesteps 128"
    )
    assert str(tmp_path) not in cmd  # provenance never records an absolute path
    rows = (run / "curve.csv").read_text().splitlines()
    header = rows[0].split(",")
    for key in ("env_steps", "train_s", "normalised_return", "vs_greedy", "gap_fraction"):
        assert key in header
    assert [int(r.split(",")[1]) for r in rows[1:]] == [0, 64, 128]  # start, every 2, end
    for name in ("model", "model_final"):
        pol = agents.load_policy(run / f"{name}.safetensors")
        assert pol.kind == "cleanrl_ppo" and pol.env["id"] == "ShearBand-v1"
        assert pol.env["kwargs"] == {"budget": 8, "ly": 8, "lx": 8, "lookahead": True}
        assert pol.meta["command"] == cmd
        assert len(pol.meta["train"]["learning_curve"]) == 3


def test_same_seed_same_parameters_other_seed_differs(tmp_path):
    a = params_of(P.train(tiny_args(tmp_path / "a")))
    b = params_of(P.train(tiny_args(tmp_path / "b")))
    c = params_of(P.train(tiny_args(tmp_path / "c", seed=1)))
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_expert_guided_training_is_deterministic_and_labels_with_the_planner(tmp_path):
    kw = dict(expert_coef=1.0, expert_labels=16, expert_temperature=0.05)
    a = params_of(P.train(tiny_args(tmp_path / "a", **kw)))
    b = params_of(P.train(tiny_args(tmp_path / "b", **kw)))
    assert all(torch.equal(a[k], b[k]) for k in a)
    plain = params_of(P.train(tiny_args(tmp_path / "c")))
    assert not all(torch.equal(a[k], plain[k]) for k in a)


def test_expert_values_of_a_subset_are_the_planners_on_the_whole_batch():
    env = P.make_env(6, {"lx": 8, "ly": 8})
    env.reset(list(range(50, 56)))
    env.step(np.array([20, 3, 10, 0, 20, 7]))  # a step in, the states differ
    full = R.Planner(values=env.values).values_of(R.env_view(env.env))[1]
    idx = np.array([1, 4, 5])
    np.testing.assert_array_equal(env.expert(idx), full[idx])


def test_expert_target_one_hot_follows_the_planners_choice_and_soft_sums_to_one():
    q = np.array([[0.1, 0.3, 0.3, 0.2], [0.0, -1.0, 0.0, 0.0 + 1e-13]])
    hot = P.expert_target(q, 0.0).numpy()
    np.testing.assert_array_equal(hot, [[0, 1, 0, 0], [1, 0, 0, 0]])  # ties: smallest v
    soft = P.expert_target(q, 0.1).numpy()
    np.testing.assert_allclose(soft.sum(axis=1), 1.0, rtol=1e-6)
    want = np.exp((q[0] - q[0].max()) / 0.1)
    np.testing.assert_allclose(soft[0], want / want.sum(), rtol=1e-6)


@pytest.fixture(scope="module")
def v1_batch():
    env = ShearBandV1VectorEnv(8, lookahead=True, parallel=False)
    obs, _ = env.reset(seed=123)
    return env, obs


def test_candidate_features_match_a_naive_twin(v1_batch):
    env, obs = v1_batch
    args = P.Args()
    kw = P.policy_kwargs(args, {}, LOOKAHEAD_VALUES)
    agent = P.build_policy(kw, env.single_observation_space, env.single_action_space)
    feats = agent.candidate_features(torch.from_numpy(obs["state"])).numpy()
    st = obs["state"].astype(np.float64)
    for i in range(st.shape[0]):
        lim, sigma, f = st[i, 1], st[i, 2], st[i, 5:]
        for k, v in enumerate(LOOKAHEAD_VALUES):
            over = max(0.0, f[k] - lim)
            want = [v, f[k], v - f[k], over, v - f[k] - 10.0 * over, f[k] - sigma]
            want.append(0.0 if k == 0 else f[k] - f[k - 1])
            np.testing.assert_allclose(feats[i, k], want, rtol=1e-5, atol=1e-6)
    # the one-step reward feature's argmax is the greedy solver's choice on this batch
    g = feats[:, :, 4]
    greedy = R.Greedy().choose(R.env_view(env))
    np.testing.assert_array_equal(g.argmax(axis=1), greedy)


@pytest.mark.parametrize("arch", ["candidates", "mlp"])
@pytest.mark.parametrize("field_encoder", [False, True])
def test_save_load_gives_identical_actions(tmp_path, v1_batch, arch, field_encoder):
    env, obs = v1_batch
    args = P.Args(arch=arch, field_encoder=field_encoder)
    kw = P.policy_kwargs(args, {}, LOOKAHEAD_VALUES)
    torch.manual_seed(5)
    agent = P.build_policy(kw, env.single_observation_space, env.single_action_space)
    with torch.no_grad():  # a non-trivial policy: perturb every parameter
        for p in agent.parameters():
            p.add_(0.3 * torch.randn_like(p))
    meta = {"env": {"id": "ShearBand-v1", "kwargs": {}}, "command": "python -m agents.ppo"}
    stem = tmp_path / "m"
    agents.save_policy(stem, agent.state_dict(), "cleanrl_ppo", kw,
                       env.single_observation_space, env.single_action_space, meta)  # fmt: skip
    loaded = agents.load_policy(f"{stem}.safetensors")
    a, state = loaded.predict(obs, deterministic=True)
    assert state is None and a.dtype == np.float32 and a.shape == (8, 2)
    np.testing.assert_array_equal(a, agent.predict(obs)[0])
    single = {k: v[3] for k, v in obs.items()}
    a1, _ = loaded.predict(single)
    assert a1.shape == (2,)
    np.testing.assert_array_equal(a1, a[3])
    # every action is a deterministic refresh [v_k, v_k] with v_k the chosen candidate's value
    ab = refresh_from_action(a, "center_width")
    k = agent.choice(obs)
    np.testing.assert_array_equal(ab[:, 0], ab[:, 1])
    np.testing.assert_allclose(ab[:, 0], LOOKAHEAD_VALUES[k], atol=1e-7)
    # stochastic actions are sampled refreshes of the same table
    torch.manual_seed(0)
    s, _ = loaded.predict(obs, deterministic=False)
    assert all(any(np.array_equal(x, t) for t in agent.actions.numpy()) for x in s)


def test_predict_and_build_reject_bad_inputs(v1_batch):
    env, obs = v1_batch
    kw = P.policy_kwargs(P.Args(), {}, LOOKAHEAD_VALUES)
    agent = P.build_policy(kw, env.single_observation_space, env.single_action_space)
    with pytest.raises(ValueError, match="Dict observation"):
        agent.predict(obs["state"])
    with pytest.raises(ValueError, match=r"must have shape \(26,\)"):
        agent.predict({"state": obs["state"][:, :5], "field": obs["field"]})
    with pytest.raises(ValueError, match="look-ahead state of 26"):
        plain = ShearBandV1VectorEnv(1, parallel=False).single_observation_space
        P.build_policy(kw, plain, env.single_action_space)
    with pytest.raises(ValueError, match="arch must be one of"):
        P.build_policy(kw | {"arch": "rnn"}, env.single_observation_space, env.single_action_space)
    with pytest.raises(ValueError, match="lack"):
        P.build_policy({"arch": "mlp"}, env.single_observation_space, env.single_action_space)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"env_id": "ShearBand-v0"}, "env_id must be"),
        ({"lattice": "16"}, "lattice must look like"),
        ({"arch": "lstm"}, "arch must be one of"),
        ({"num_envs": 0}, "num_envs must be a whole number >= 1"),
        ({"seed": 990, "num_envs": 16}, "seed must be in 0 ... 984"),
        ({"learning_rate": 0.0}, "learning_rate must be a finite number > 0.0"),
        ({"gamma": 1.5}, "gamma must be a finite number >= 0.0 and <= 1.0"),
        ({"ent_coef": float("nan")}, "ent_coef must be a finite number"),
        ({"eval_seeds": "5"}, "seeds must look like A:B"),
        ({"env_kwargs": ["budget"]}, "env kwargs take key=value"),
        ({"field_channels": "8,x"}, "field_channels must be"),
        ({"num_minibatches": 3}, "must be divisible by num_minibatches"),
        ({"env_kwargs": ["colour=1"]}, "unknown keyword"),
    ],
)
def test_bad_arguments_raise_clear_errors(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        P.train(tiny_args(tmp_path, **kw))
    assert not any(tmp_path.iterdir())  # nothing was written


def test_command_line_reports_bad_arguments_without_a_traceback(capsys):
    with pytest.raises(SystemExit) as e:
        P.main(["--num-envs", "0"])
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert err.startswith("agents.ppo: error: ") and "num_envs must be a whole number >= 1" in err
    assert "Traceback" not in err


def test_the_command_line_reads_every_field_and_its_help(capsys):
    argv = ["--lattice", "32x32", "--anneal-lr", "false", "--env-kwargs", "budget=8"]
    args = _cli.parse_args(P.Args, argv, "prog", "d")
    assert args.lattice == "32x32" and args.anneal_lr is False and args.env_kwargs == ["budget=8"]
    assert P.parse_env_kwargs(args.env_kwargs) == {"budget": 8}
    assert _cli.parse_args(P.Args, _cli.argv_of(args), "prog", "d") == args
    for text, value in (("TRUE", True), ("yes", True), ("0", False), ("Off", False)):
        assert _cli.parse_args(P.Args, ["--norm-adv", text], "prog", "d").norm_adv is value
    with pytest.raises(SystemExit) as e:
        _cli.parse_args(P.Args, ["--help"], "prog", "d")
    assert e.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    for name in P.Args.__dataclass_fields__:  # every field a flag, with its docstring's start
        assert f"--{name.replace('_', '-')} " in out, name
    assert "the experiment's name, part of the run directory's name" in out


@pytest.mark.parametrize(
    "stem", ["ShearBand-v1_16x16_greedyprior", "ShearBand-v1_32x32_greedyprior", "ppo_16x16"]
)
def test_the_committed_models_commands_parse_back_to_their_arguments(stem):
    meta = json.loads((ROOT / "agents" / "models" / f"{stem}.json").read_text())
    if stem.startswith("ppo_"):  # agents.train's (v0): its arguments are recorded in train
        T = pytest.importorskip("agents.train")
        cls, recorded = T.Args, dict(meta["train"]["args"])
        recorded["hyperparams"] = str(T.HYPERPARAMS)  # recorded repo-relative
    else:
        cls, recorded = P.Args, meta["hyperparams"]
    argv = shlex.split(meta["command"])[3:]  # after "python -m agents.X"
    parsed = dataclasses.asdict(_cli.parse_args(cls, argv, "prog", "d"))
    parsed.pop("force")  # how existing outputs are treated, not what the run is: not recorded
    assert parsed == recorded


@pytest.mark.parametrize("size", sorted(MODELS))
def test_committed_model_loads_and_replays_its_recorded_episode(size):
    path = MODELS[size]
    if not path.exists():
        pytest.skip(f"{path.name} is not committed")
    pol = agents.load_policy(path)
    assert pol.kind == "cleanrl_ppo" and pol.env["id"] == "ShearBand-v1"
    ev = json.loads(path.with_name(path.name.replace(".safetensors", ".eval.json")).read_text())
    held = ev["default"]
    seed = held["seeds"][0]
    env = ShearBandV1VectorEnv(1, parallel=False, **pol.env["kwargs"])
    obs, _ = env.reset(seed=seed)
    total = 0.0
    for _ in range(env.budget):
        obs, r, term, _, _ = env.step(pol.predict(obs)[0])
        total += float(r[0])
    assert term.all()
    assert total == pytest.approx(held["returns"]["ppo"][0], abs=1e-9)


def test_play_episodes_scores_like_the_reference_runner():
    from agents.evaluate import play_episodes

    bench = R.Bench("ShearBand-v1", {"lx": 8, "ly": 8, "lookahead": True})
    seeds = list(range(200, 206))
    greedy = R.Greedy()
    mine = play_episodes(lambda obs, env: greedy.act(R.env_view(env)), bench, seeds)
    ref = R.run_episodes(bench, R.Greedy(), seeds)
    for key in ("return", "cost", "dead_time", "upper_bound", "rho_init", "stress_limit"):
        np.testing.assert_array_equal(mine[key], ref[key])


def test_evaluate_v1_compares_a_model_with_every_solver(tmp_path, monkeypatch):
    from agents import evaluate as E

    run = P.train(tiny_args(tmp_path, greedy_prior=50.0))
    tuned = {
        "constant": {"range": [0.0, 1.0]},
        "guard": {"delta": 0.02},
        "openloop": {"schedule": [20] * 4 + [9] * 4},
        "percondition": {
            "rho_init_edges": [0.0, 0.15, 0.3],
            "stress_limit_edges": [0.45, 0.525, 0.6],
            "cells": [[{"schedule": [20] * 3 + [9] * 5}] * 2] * 2,
        },
    }
    monkeypatch.setattr(E, "v1_tuned_params", lambda kw, path: {"params": tuned, "source": "t"})
    seeds = range(100000, 100006)
    res = E.evaluate_v1(run / "model.safetensors", seeds, corners=True, corner_seeds=seeds[:3])
    assert set(res["corners"]) == {
        "rho_init=0,stress_limit=0.45",
        "rho_init=0,stress_limit=0.6",
        "rho_init=0.3,stress_limit=0.45",
        "rho_init=0.3,stress_limit=0.6",
    }
    d = res["default"]
    assert list(d["policies"]) == ["ppo", *E.V1_REFERENCES]
    ppo = np.array(d["returns"]["ppo"])
    for name in E.V1_REFERENCES:
        diff = ppo - np.array(d["returns"][name])
        assert d["ppo_minus"][name]["mean"] == pytest.approx(diff.mean())
    greedy, plan = np.array(d["returns"]["greedy"]), np.array(d["returns"]["planner"])
    assert d["gap_fraction"] == pytest.approx((ppo - greedy).mean() / (plan - greedy).mean())
    assert set(d["checks"]) == {f"beats_{n}_by_3_paired_se" for n in E.V1_MODEL_FREE} | {
        "not_worse_than_greedy_z_gt_-2"
    }
    assert "ppo" in E.format_table_v1(res)


def test_paired_counts_float32_rounding_of_tied_refreshes_as_zero():
    from agents.evaluate import RETURN_TOL, _paired

    b = np.array([1.0, 2.0, 3.0, 4.0])
    tied = _paired(b - 1.49e-8, b)
    assert tied["mean"] == 0.0 and tied["z"] is None
    real = _paired(b + np.array([0.01, 0.02, 0.0, 0.03]), b)
    assert real["mean"] == pytest.approx(0.015) and real["z"] > 0
    assert RETURN_TOL < 1e-3
