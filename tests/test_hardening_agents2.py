"""Hardening, round two (issue 17), agents and shear_env: no hang, no overwrite, no traceback.

Forged model files cannot make an evaluation run for ever; the commands of ``agents`` and
``shear_env`` refuse to overwrite their outputs without ``--force`` (and their input always),
check every ``--out`` before the work, cap every count, and report a bad input as one line
and exit status 2; the envs bound ``render_scale``, reset many lattices in one kernel call
and refuse a step past the end of an episode; a flipped byte of a committed model is refused
or harmless.
"""

from __future__ import annotations

import json
import os
import random
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytest.importorskip("safetensors")

import gymnasium as gym  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402
from safetensors.torch import load as st_load  # noqa: E402

import agents  # noqa: E402
import shear_env  # noqa: E402
from agents import policy_io as P  # noqa: E402
from shear_env import ShearBandV1VectorEnv, ShearBandVectorEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "agents" / "models"
V0_MODEL = MODELS / "ppo_16x16.safetensors"
V1_MODEL = MODELS / "ShearBand-v1_16x16_greedyprior.safetensors"
# the smallest committed pair (weights + JSON): the bit-flip scan's subject
SMALLEST = min(
    MODELS.glob("*.safetensors"),
    key=lambda p: p.stat().st_size + p.with_suffix(".json").stat().st_size,
)


def forged(tmp_path: Path, src: Path, edit, name: str = "forged") -> Path:
    """A copy of the model ``src`` with its JSON edited by ``edit(doc)`` and both hashes made
    consistent again (what a forger who knows the format writes)."""
    tensors = st_load(src.read_bytes())
    doc = json.loads(src.with_suffix(".json").read_text())
    doc.pop("weights_sha256")
    edit(doc)
    return P._write_model(tmp_path / name, tensors, doc)


def setter(path: str, value):
    def edit(doc):
        *parents, leaf = path.split(".")
        node = doc
        for p in parents:
            node = node[p]
        node[leaf] = value

    return edit


def one_line_exit_2(e: pytest.ExceptionInfo, err: str, prefix: str) -> str:
    """The CLI convention: exit status 2, one line ``prefix...`` on stderr, no traceback."""
    assert e.value.code == 2, e.value.code
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(prefix), err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------------------------------
# 2. Forged counts in a model file: capped, named, refused before any work.

FORGED = [
    ("env.max_episode_steps", V0_MODEL, 10**15, ["'env'.max_episode_steps", "100000"]),
    ("env.kwargs.budget", V1_MODEL, 10**15, ["budget", "100000"]),
    ("hyperparams.n_steps", V0_MODEL, 10**12, ["hyperparams.n_steps", "1048576"]),
    ("hyperparams.gamma", V0_MODEL, "x", ["hyperparams.gamma", "(0, 1]"]),
    ("hyperparams.batch_size", V0_MODEL, 10**12, ["hyperparams.batch_size"]),
    ("hyperparams.n_epochs", V0_MODEL, 10**9, ["hyperparams.n_epochs"]),
    ("hyperparams.target_kl", V0_MODEL, -1.0, ["hyperparams.target_kl"]),
    ("policy.kwargs.hidden", V1_MODEL, 10.5, ["hidden"]),
    ("policy.kwargs.stress_penalty", V1_MODEL, "nan", ["stress_penalty"]),
]


@pytest.mark.parametrize("path,src,value,words", FORGED, ids=[f[0] for f in FORGED])
def test_forged_counts_and_values_in_a_model_file_are_refused_at_load(
    tmp_path, path, src, value, words
):
    model = forged(tmp_path, src, setter(path, value))
    with pytest.raises(ValueError) as e:
        agents.load_policy(model)
    for w in words:
        assert w in str(e.value), str(e.value)
    assert str(model.with_suffix(".json")) in str(e.value) or str(model) in str(e.value)


def test_evaluate_of_a_forged_time_limit_ends_with_a_message_not_a_hang(tmp_path, capsys):
    from inproc import bounded

    from agents.evaluate import main

    model = forged(tmp_path, V0_MODEL, setter("env.max_episode_steps", 10**15))
    argv = [str(model), "--seeds", "100000:100001", "--train-seeds", "0:1", "--grid-step", "1"]
    rc, _ = bounded(main, argv, timeout=90)  # a hang is a failed test
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("agents.evaluate: error: ") and "max_episode_steps" in err
    assert "Traceback" not in err
    # and through the API, with the limit given as an argument
    from agents.evaluate import evaluate

    with pytest.raises(ValueError, match="max_episode_steps must be a positive integer <= 100000"):
        evaluate(V0_MODEL, range(100000, 100001), max_episode_steps=10**15)


def test_policy_io_export_refuses_forged_hyperparams(tmp_path, capsys):
    for value in (10**12, "x"):
        key = "n_steps" if value != "x" else "gamma"
        model = forged(tmp_path, V0_MODEL, setter(f"hyperparams.{key}", value), f"m{key}")
        with pytest.raises(SystemExit) as e:
            P.main(["export", str(model), str(tmp_path / f"{key}.zip")])
        line = one_line_exit_2(e, capsys.readouterr().err, "agents.policy_io export: ")
        assert f"hyperparams.{key}" in line
        assert not (tmp_path / f"{key}.zip").exists()


def test_the_same_hyperparameter_checks_guard_training():
    from agents.train import check_hyperparams

    env_kwargs = {"lx": 8, "ly": 8}
    for key, value in (("n_steps", 10**12), ("batch_size", 10**12), ("n_epochs", 10**9)):
        with pytest.raises(ValueError, match=f"hyperparameter {key} must be"):
            check_hyperparams({key: value}, env_kwargs)


# ---------------------------------------------------------------------------------------------
# 5. Many lattices: one batched reset kernel, a lazy batched space, a word at construction.


def _vector(cls, n, **kw):
    return cls(n, parallel=False, **kw)


RESET_CASES = [
    (ShearBandVectorEnv, {"lx": 16, "ly": 16}),
    (ShearBandVectorEnv, {"lx": 12, "ly": 10, "lattice": "tilted", "dtype": "float32"}),
    (ShearBandVectorEnv, {"lx": 9, "ly": 7, "boundary": "open", "rho_init": 0.4}),
    (ShearBandVectorEnv, {"lx": 100, "ly": 23, "dtype": "uint16"}),  # field > the buffer
    (ShearBandV1VectorEnv, {"lx": 12, "ly": 12, "lookahead": True}),
    (ShearBandV1VectorEnv, {"lx": 1, "ly": 6, "dtype": "uint32"}),  # two rows of conditions
]


@pytest.mark.parametrize("cls,kw", RESET_CASES, ids=[str(k) for _, k in RESET_CASES])
def test_the_batched_reset_equals_the_per_env_reset_bit_for_bit(cls, kw):
    """The batched kernel against the sub-envs reset one by one (the previous code path,
    ``BatchState.reset`` per lattice), across seeds, streams kept, masks and autoresets."""
    n = 7
    a = _vector(cls, n, max_episode_steps=5, **kw)
    b = _vector(cls, n, max_episode_steps=5, **kw)
    b._batched_reset = False  # the one-by-one reference path
    rng = np.random.default_rng(0)

    def same(x, y):
        xo, yo = x[0], y[0]
        if isinstance(xo, dict):
            for k in xo:
                np.testing.assert_array_equal(xo[k], yo[k])
        else:
            np.testing.assert_array_equal(xo, yo)
        sa, sb = a._engine.state, b._engine.state
        for f in ("fields", "bands", "costs", "totals", "ts", "hams"):
            np.testing.assert_array_equal(getattr(sa, f), getattr(sb, f))

    same(a.reset(seed=3), b.reset(seed=3))
    for k in range(23):
        if k == 8:
            same(a.reset(), b.reset())  # streams continue, buffers part-read
        if k == 14:
            seeds = [5, None, 2, None, 9, 1, None]
            same(a.reset(seed=seeds), b.reset(seed=seeds))
        act = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        same(a.step(act), b.step(act))  # autoresets every 5 steps
    mask = np.array([True, False, True, True, False, False, True])
    same(a.reset(options={"reset_mask": mask}), b.reset(options={"reset_mask": mask}))


def test_a_vector_reset_is_one_kernel_call_not_one_python_reset_per_lattice(monkeypatch):
    import core.batch

    env = ShearBandVectorEnv(64, lx=8, ly=8, parallel=False)

    def per_lattice(*a, **k):
        raise AssertionError("BatchState.reset called once per lattice")

    monkeypatch.setattr(core.batch.BatchState, "reset", per_lattice)
    monkeypatch.setattr(core.batch.BatchState, "set_field", per_lattice)
    env.reset(seed=0)
    ended = 0
    for _ in range(300):  # through automatic resets at 256 steps
        _, _, term, trunc, _ = env.step(np.zeros((64, 2), np.float32))
        ended += int(np.sum(term | trunc))
    assert ended >= 64  # every lattice ended an episode: the resets were exercised
    v1 = ShearBandV1VectorEnv(16, lx=8, ly=8, parallel=False)
    v1.reset(seed=0)
    ended = 0
    for _ in range(20):  # budget 6: three automatic resets
        _, _, term, trunc, _ = v1.step(np.zeros((16, 2), np.float32))
        ended += int(np.sum(term | trunc))
    assert ended >= 3 * 16


def test_the_batched_observation_space_holds_no_per_lattice_bounds():
    env = ShearBandVectorEnv(1000, lx=64, ly=64, parallel=False)
    box = env.observation_space
    assert box.shape == (1000, 2, 64, 64)
    assert box.low.nbytes == 1000 * 2 * 64 * 64 * 4  # it reads as the full array
    for a in (box.low, box.high, box.bounded_below, box.bounded_above):
        assert a.base is not None and a.strides[0] == 0  # but is a broadcast view
    assert box == gym.vector.utils.batch_space(env.single_observation_space, 1000)
    assert env.observation_space.contains(env.reset(seed=0)[0])
    v1 = ShearBandV1VectorEnv(500, lx=32, ly=32, lookahead=True, parallel=False)
    assert v1.observation_space["field"].low.strides[0] == 0
    assert v1.observation_space.contains(v1.reset(seed=0)[0])


def test_a_large_vector_env_says_what_it_will_hold_and_how_long_a_reset_takes(monkeypatch):
    import shear_env._base as SB

    monkeypatch.setattr(SB, "LARGE_ENV_BYTES", 1 << 20)  # so that a small one is "large"
    with pytest.warns(SB.LargeEnvWarning) as w:
        ShearBandVectorEnv(200, lx=32, ly=32, parallel=False)
    text = str(w[0].message)
    assert "200 envs of a 32 x 32 lattice" in text and "iB of memory" in text
    assert "reset" in text and " s" in text
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        monkeypatch.setattr(SB, "LARGE_ENV_BYTES", 1 << 40)
        ShearBandVectorEnv(200, lx=32, ly=32, parallel=False)  # silent below the threshold


# ---------------------------------------------------------------------------------------------
# 7, 9. Outputs of policy_io and the agents' commands: never overwritten without --force,
# never the input, checked before the work, one line and exit status 2.


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("exported")
    return P.export_sb3_zip(V0_MODEL, d / "ppo.zip")


def test_export_refuses_an_existing_zip_without_force_and_keeps_it(tmp_path, capsys):
    out = tmp_path / "existing.zip"
    out.write_bytes(b"precious")
    with pytest.raises(SystemExit) as e:
        P.main(["export", str(V0_MODEL), str(out)])
    line = one_line_exit_2(e, capsys.readouterr().err, "agents.policy_io export: ")
    assert "exists" in line and "--force" in line
    assert out.read_bytes() == b"precious"
    P.main(["export", str(V0_MODEL), str(out), "--force"])
    assert out.read_bytes()[:2] == b"PK"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["existing.zip"]  # no temporaries


def test_import_refuses_existing_outputs_without_force(tmp_path, exported, capsys):
    src = tmp_path / "in.zip"
    src.write_bytes(exported.read_bytes())
    (tmp_path / "in.json").write_text(V0_MODEL.with_suffix(".json").read_text())
    (tmp_path / "out.json").write_text("precious")
    with pytest.raises(SystemExit) as e:
        P.main(["import", str(src), str(tmp_path / "out"), "--trust-pickle"])
    line = one_line_exit_2(e, capsys.readouterr().err, "agents.policy_io import: ")
    assert "out.json exists" in line and "--force" in line
    assert (tmp_path / "out.json").read_text() == "precious"
    assert not (tmp_path / "out.safetensors").exists()
    P.main(["import", str(src), str(tmp_path / "out"), "--trust-pickle", "--force"])
    assert agents.load_policy(tmp_path / "out.safetensors").kind == "sb3_actor_critic"


def test_outputs_that_are_the_input_are_refused_even_with_force(tmp_path, exported, capsys):
    # import: NAME.json would replace IN.json, the sidecar it reads
    src = tmp_path / "in.zip"
    src.write_bytes(exported.read_bytes())
    side = tmp_path / "in.json"
    side.write_text(V0_MODEL.with_suffix(".json").read_text())
    before = side.read_bytes()
    with pytest.raises(SystemExit) as e:
        P.main(["import", str(src), str(tmp_path / "in"), "--trust-pickle", "--force"])
    line = one_line_exit_2(e, capsys.readouterr().err, "agents.policy_io import: ")
    assert "is the input" in line
    assert side.read_bytes() == before and not (tmp_path / "in.safetensors").exists()
    # export: OUT.zip a link to the model's weights
    for suffix in (".safetensors", ".json"):
        (tmp_path / f"m{suffix}").write_bytes(V0_MODEL.with_suffix(suffix).read_bytes())
    os.link(tmp_path / "m.safetensors", tmp_path / "same.zip")
    with pytest.raises(SystemExit) as e:
        P.main(["export", str(tmp_path / "m.safetensors"), str(tmp_path / "same.zip"), "--force"])
    assert "is the input" in one_line_exit_2(e, capsys.readouterr().err, "agents.policy_io")
    assert (tmp_path / "m.safetensors").read_bytes() == V0_MODEL.read_bytes()
    # evaluate: --out the model's own JSON
    from agents.evaluate import main as evaluate_main

    with pytest.raises(SystemExit) as e:
        evaluate_main([str(tmp_path / "m.safetensors"), "--out", str(tmp_path / "m.json"),
                       "--force"])  # fmt: skip
    assert "is the input" in one_line_exit_2(e, capsys.readouterr().err, "agents.evaluate: ")


UNWRITABLE = ["/proc/x.zip", "/proc/nope/x.zip", "{file}/x.zip", "{dir}"]


@pytest.mark.parametrize("out", UNWRITABLE)
def test_export_to_where_nothing_can_be_written_is_one_line_before_the_work(
    tmp_path, out, monkeypatch, capsys
):
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir.zip").mkdir()
    out = out.format(file=tmp_path / "file", dir=tmp_path / "dir.zip")
    monkeypatch.setattr(P, "load_policy", lambda *a, **k: pytest.fail("loaded before the check"))
    with pytest.raises(SystemExit) as e:
        P.main(["export", str(V0_MODEL), out])
    line = one_line_exit_2(e, capsys.readouterr().err, "agents.policy_io export: ")
    assert "cannot write" in line and out in line


def test_an_export_that_fails_while_writing_keeps_the_previous_file(tmp_path, monkeypatch, capsys):
    out = tmp_path / "old.zip"
    out.write_bytes(b"previous")
    from stable_baselines3 import PPO

    def full(self, path, *a, **k):
        Path(path).write_bytes(b"half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(PPO, "save", full)
    with pytest.raises(SystemExit) as e:
        P.main(["export", str(V0_MODEL), str(out), "--force"])
    line = one_line_exit_2(e, capsys.readouterr().err, "agents.policy_io export: ")
    assert "cannot write" in line and "No space left" in line
    assert out.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.zip"]


def test_trainers_refuse_an_existing_save_model_before_the_work(tmp_path):
    from agents import ppo, train

    stem = tmp_path / "m"
    (tmp_path / "m.json").write_text("precious")
    with pytest.raises(ValueError, match=r"m.json exists; pass --force true"):
        train.check_args(train.Args(save_model=str(stem)), n_envs=1)
    train.check_args(train.Args(save_model=str(stem), force=True), n_envs=1)
    with pytest.raises(ValueError, match=r"m.json exists; pass --force true"):
        ppo.check_args(ppo.Args(save_model=str(stem)))
    ppo.check_args(ppo.Args(save_model=str(stem), force=True))
    with pytest.raises(ValueError, match="cannot write save_model /proc/m.safetensors"):
        train.check_args(train.Args(save_model="/proc/m"), n_envs=1)
    for check in (lambda: train.check_args(train.Args(run_root="/proc/x"), n_envs=1),
                  lambda: ppo.check_args(ppo.Args(run_root="/proc/x"))):  # fmt: skip
        with pytest.raises(ValueError, match="cannot write into run_root /proc/x"):
            check()
    # --force is how to treat outputs, not what the run is: the recorded command omits it
    from agents import _cli

    assert "--force" not in _cli.argv_of(train.Args(save_model="x", force=True))
    assert (tmp_path / "m.json").read_text() == "precious"


def test_plots_refuse_existing_figures_without_force(tmp_path, monkeypatch, capsys):
    import agents.plots as PL

    for suffix in (".safetensors", ".json", ".eval.json"):
        src = V0_MODEL.with_suffix("").with_name(V0_MODEL.stem + suffix)
        (tmp_path / f"m{suffix}").write_bytes(src.read_bytes())
    figs = tmp_path / "figs"
    figs.mkdir()
    (figs / "rl_actions_16x16.png").write_bytes(b"precious")
    monkeypatch.setattr(PL, "learning_curves", lambda *a: pytest.fail("drew before checking"))
    with pytest.raises(SystemExit) as e:
        PL.main([str(tmp_path / "m.safetensors"), "--out", str(figs)])
    line = one_line_exit_2(e, capsys.readouterr().err, "agents.plots: ")
    assert "rl_actions_16x16.png exists" in line and "--force" in line
    assert (figs / "rl_actions_16x16.png").read_bytes() == b"precious"
    with pytest.raises(SystemExit) as e:  # --out a file
        PL.main([str(tmp_path / "m.safetensors"), "--out", str(tmp_path / "m.json")])
    assert "is not a directory" in one_line_exit_2(e, capsys.readouterr().err, "agents.plots: ")


def test_plots_v1_check_everything_before_drawing(tmp_path, monkeypatch, capsys):
    import agents.plots_v1 as PV

    monkeypatch.setattr(PV, "learning_curves", lambda *a: pytest.fail("drew before checking"))
    for argv, words in (
        ([str(V1_MODEL), "--out", str(tmp_path / "f"), "--seeds", "7"], "A:B"),
        ([str(V1_MODEL), "--out", str(V1_MODEL)], "not a directory"),
        ([str(V0_MODEL), "--out", str(tmp_path / "f")], "not a ShearBand-v1 model"),
    ):
        with pytest.raises(SystemExit) as e:
            PV.main(argv)
        assert words in one_line_exit_2(e, capsys.readouterr().err, "agents.plots_v1: ")
    assert not (tmp_path / "f").exists()


# ---------------------------------------------------------------------------------------------
# 10. --out of agents.evaluate and shear_env.reference: checked before the work.

BAD_OUTS = [
    ("/proc/x.json", "cannot write"),
    ("", "--out is empty"),
    ("{tmp}", "is a directory"),
    ("{tmp}/missing/r.json", "does not exist"),
    ("{tmp}/file/r.json", "not a directory"),
]


@pytest.mark.parametrize("out,words", BAD_OUTS, ids=[b[0] or "empty" for b in BAD_OUTS])
def test_evaluate_checks_out_before_the_work(tmp_path, monkeypatch, capsys, out, words):
    import agents.evaluate as E

    (tmp_path / "file").write_text("x")
    monkeypatch.setattr(E, "load_policy", lambda *a, **k: pytest.fail("loaded the model first"))
    with pytest.raises(SystemExit) as e:
        E.main([str(V0_MODEL), "--out", out.format(tmp=tmp_path)])
    line = one_line_exit_2(e, capsys.readouterr().err, "agents.evaluate: ")
    assert words in line, line


def test_evaluate_refuses_an_existing_out_without_force(tmp_path, monkeypatch, capsys):
    import agents.evaluate as E

    out = tmp_path / "r.json"
    out.write_text("precious")
    monkeypatch.setattr(E, "load_policy", lambda *a, **k: pytest.fail("loaded the model first"))
    with pytest.raises(SystemExit) as e:
        E.main([str(V0_MODEL), "--out", str(out)])
    line = one_line_exit_2(e, capsys.readouterr().err, "agents.evaluate: ")
    assert "exists" in line and "--force" in line
    assert out.read_text() == "precious"


def test_a_result_that_cannot_be_written_is_printed_not_lost(tmp_path, monkeypatch, capsys):
    import agents.evaluate as E

    result = {"model": "m", "policies": {}, "x": 1.5}
    monkeypatch.setattr(E, "load_policy", lambda *a, **k: type("Pol", (), {"env": {}})())
    monkeypatch.setattr(E, "evaluate", lambda *a, **k: result)
    monkeypatch.setattr(E, "format_table", lambda r: "TABLE")

    def broken(path, text):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(E, "atomic_write_text", broken)
    with pytest.raises(SystemExit) as e:
        E.main([str(V0_MODEL), "--out", str(tmp_path / "r.json")])
    captured = capsys.readouterr()
    line = one_line_exit_2(e, captured.err, "agents.evaluate: ")
    assert "cannot write" in line and "printed" in line
    assert json.loads(captured.out.split("TABLE", 1)[1]) == result  # the JSON is on stdout


@pytest.mark.parametrize("out,words", BAD_OUTS, ids=[b[0] or "empty" for b in BAD_OUTS])
def test_reference_checks_out_before_the_work(tmp_path, monkeypatch, capsys, out, words):
    from shear_env import reference as R

    (tmp_path / "file").write_text("x")
    monkeypatch.setattr(R, "tune", lambda *a, **k: pytest.fail("tuned before the check"))
    monkeypatch.setattr(R, "Bench", lambda *a, **k: pytest.fail("built the env first"))
    with pytest.raises(SystemExit) as e:
        R.main(["--lx", "4", "--ly", "4", "--seeds", "0:2", "--out", out.format(tmp=tmp_path)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and (words in err or "existing folder" in err), err


# ---------------------------------------------------------------------------------------------
# 11, 18. Seed ranges and --trace.

SEED_ARGS = [
    ("shear_env.reference", ["--policies", "noop", "--seeds", "0:1000000000000"]),
    ("shear_env.reference", ["--policies", "noop", "--tune-seeds", "0:1000000000000"]),
    ("agents.evaluate", [str(V0_MODEL), "--seeds", "100000:1000000000000"]),
    ("agents.evaluate", [str(V0_MODEL), "--train-seeds", "0:1000000000000"]),
    ("agents.evaluate", [str(V0_MODEL), "--corner-seeds", "0:1000000000000"]),
    ("agents.evaluate", [str(V0_MODEL), "--seeds", f"{2**63}:{2**63 + 1}"]),
    ("agents.plots_v1", [str(V1_MODEL), "--out", "{tmp}", "--seeds", "0:1000000000000"]),
    ("agents.plots_v1", [str(V1_MODEL), "--out", "{tmp}", "--seeds", "7"]),
    ("shear_env.policies", ["--seeds", "1000000000000"]),
]


@pytest.mark.parametrize("module,argv", SEED_ARGS, ids=[" ".join(a[-2:]) for _, a in SEED_ARGS])
def test_seed_ranges_are_capped_with_a_message(tmp_path, monkeypatch, capsys, module, argv):
    import importlib

    mod = importlib.import_module(module)
    t0 = time.perf_counter()
    with pytest.raises(SystemExit) as e:
        mod.main([a.format(tmp=tmp_path / "figs") for a in argv])
    assert time.perf_counter() - t0 < 30
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "MemoryError" not in err
    assert "100000" in err or "A:B" in err or "2**63" in err or "9223372036854775807" in err, err


def test_agents_ppo_caps_its_evaluation_seeds():
    from agents import ppo

    with pytest.raises(ValueError, match="at most 100000 seeds"):
        ppo.parse_seeds("0:1000000000000")


def test_reference_trace_outside_the_seeds_is_refused(capsys):
    from shear_env import reference as R

    with pytest.raises(SystemExit) as e:
        R.main(["--lx", "4", "--ly", "4", "--seeds", "0:2", "--trace", "5", "--policies", "noop"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--trace 5" in err and "0 ... 2" in err, err


# ---------------------------------------------------------------------------------------------
# 12. render_scale: bounded at construction, the message names the allowed range.

RENDER_MAKERS = [
    ("v0", lambda **k: gym.make("ShearBand-v0", **k)),
    ("v1", lambda **k: gym.make("ShearBand-v1", **k)),
    ("v0 vector", lambda **k: ShearBandVectorEnv(4, **k)),
    ("v1 vector", lambda **k: ShearBandV1VectorEnv(4, **k)),
]


@pytest.mark.parametrize("name,make", RENDER_MAKERS, ids=[r[0] for r in RENDER_MAKERS])
def test_render_scale_is_bounded_at_construction(name, make):
    for scale in (10**6, 65, 0):
        with pytest.raises(ValueError, match=r"render_scale must be a whole number in \[1, "):
            make(render_mode="rgb_array", render_scale=scale)
    env = make(render_mode="rgb_array", render_scale=64)
    env.reset(seed=0)
    frame = env.render()
    frame = frame[0] if isinstance(frame, tuple) else frame
    assert frame.shape == (16 * 64, 16 * 64, 3)


def test_render_frames_beyond_the_memory_are_refused_naming_the_largest_scale():
    with pytest.raises(ValueError) as e:
        ShearBandVectorEnv(1024, lx=128, ly=128, render_mode="rgb_array", render_scale=8)
    assert "render_scale must be a whole number in [1, " in str(e.value)
    assert "1024 frames" in str(e.value)
    ShearBandVectorEnv(1024, lx=128, ly=128, render_scale=8)  # no frames: not checked


# ---------------------------------------------------------------------------------------------
# 13, 14. Messages: device, path, observations, strict JSON.


def test_load_policy_refuses_an_unavailable_device_with_a_value_error():
    n = torch.cuda.device_count() if torch.cuda.is_available() else 0
    with pytest.raises(ValueError) as e:
        agents.load_policy(V0_MODEL, device="cuda:99")
    assert "cuda:99" in str(e.value) and "cpu" in str(e.value)
    assert (f"{n} CUDA device" in str(e.value)) or ("no CUDA" in str(e.value))
    for bad in ("nope", 3.5, "cuda:-1", "meta"):
        with pytest.raises(ValueError, match="device"):
            agents.load_policy(V0_MODEL, device=bad)


@pytest.mark.parametrize("path", [None, 3, b"m.safetensors", ""])
def test_load_policy_without_a_path_says_a_path_is_needed(path):
    with pytest.raises(ValueError, match="a model path is needed"):
        agents.load_policy(path)


@pytest.mark.parametrize("model", [V0_MODEL, V1_MODEL], ids=["sb3", "cleanrl"])
def test_predict_refuses_observations_outside_the_space_naming_the_key(model):
    pol = agents.load_policy(model)
    space = pol.observation_space
    good = space.sample()
    spaces = space.spaces if isinstance(space, gym.spaces.Dict) else {None: space}
    for key in spaces:
        for bad_value, words in ((np.nan, "NaN"), (np.inf, "inf"), (7.0, "outside")):
            obs = {k: v.copy() for k, v in good.items()} if key else good.copy()
            arr = obs[key] if key else obs
            arr.reshape(-1)[0] = bad_value
            with pytest.raises(ValueError) as e:
                pol.predict(obs)
            msg = str(e.value)
            assert words in msg and "[0" in msg and "1" in msg, msg
            assert (f"observation[{key!r}]" if key else "observation") in msg, msg
            assert "Expected parameter" not in msg  # not torch's message
        obs = {k: v.copy() for k, v in good.items()} if key else good.copy()
        if key:
            obs[key] = obs[key].astype(str)
        else:
            obs = obs.astype(str)
        with pytest.raises(ValueError, match="real numbers"):
            pol.predict(obs)
    pol.predict(good)  # the space's own samples are fine, single and batched
    if isinstance(good, dict):
        pol.predict({k: np.stack([v, v]) for k, v in good.items()})
    else:
        pol.predict(np.stack([good, good]))


@pytest.mark.parametrize(
    "text,where",
    [
        ('{"a": {"b": [1, 1e400]}}', "a.b[1]"),
        ('{"a": -1e400}', "a"),
        ('[{"x": 1}, {"y": {"z": 2e308}}]', "[1].y.z"),
        ('{"a": [NaN]}', "a[0]"),
        ('{"a": {"b": Infinity}}', "a.b"),
        ('{"a": {"k": 1, "k": 2}}', "a"),
    ],
)
def test_strict_json_refuses_non_finite_numbers_naming_the_field(text, where):
    with pytest.raises(ValueError) as e:
        P.loads_strict(text)
    assert f"at {where}" in str(e.value), str(e.value)
    assert "finite" in str(e.value) or "duplicate" in str(e.value)


def test_a_model_file_with_1e400_names_the_field(tmp_path):
    for suffix in (".safetensors", ".json"):
        (tmp_path / f"m{suffix}").write_bytes(V0_MODEL.with_suffix(suffix).read_bytes())
    text = (
        (tmp_path / "m.json").read_text().replace('"log_std_init": -1.0', '"log_std_init": 1e400')
    )
    (tmp_path / "m.json").write_text(text)
    with pytest.raises(ValueError) as e:
        agents.load_policy(tmp_path / "m.safetensors")
    assert "policy.kwargs.log_std_init" in str(e.value) and "finite" in str(e.value)


# ---------------------------------------------------------------------------------------------
# 19. A step after the end of an episode: a clear error until reset, v0 as v1.


@pytest.mark.parametrize("env_id", ["ShearBand-v0", "ShearBand-v1"])
def test_the_episode_end_guard_refuses_a_step_past_the_time_limit_until_reset(env_id):
    """What v1 does after its budget, v0 and v1 do after gym.make's time limit: the guard sits
    outside Gymnasium's TimeLimit (whose truncation the env never sees)."""
    env = shear_env.EpisodeEndGuard(gym.make(env_id, max_episode_steps=3, lx=8, ly=8))
    for _ in range(2):
        env.reset(seed=0)
        for _ in range(3):
            _, _, term, trunc, _ = env.step(env.unwrapped.noop_action)
        assert trunc and not term
        with pytest.raises(RuntimeError, match=r"truncated after 3 steps.*call reset\(\)"):
            env.step(env.unwrapped.noop_action)
    v0 = shear_env.EpisodeEndGuard(gym.make("ShearBand-v0", lx=4, ly=4))  # registered: 256
    v0.reset(seed=1)
    for _ in range(256):
        v0.step(v0.unwrapped.noop_action)
    with pytest.raises(RuntimeError, match="truncated after 256 steps"):
        v0.step(v0.unwrapped.noop_action)
    free = shear_env.EpisodeEndGuard(gym.make("ShearBand-v0", lx=4, ly=4, max_episode_steps=-1))
    free.reset(seed=1)
    for _ in range(300):  # no time limit: no end
        free.step(free.unwrapped.noop_action)
    v1 = gym.make("ShearBand-v1", lx=8, ly=8)  # v1's own end, its budget (6 steps)
    v1.reset(seed=0)
    for _ in range(6):
        v1.step(v1.unwrapped.noop_action)
    with pytest.raises(RuntimeError, match=r"budget of 6 steps is used up\); call reset\(\)"):
        v1.step(v1.unwrapped.noop_action)


@pytest.mark.parametrize("cls", [ShearBandVectorEnv, ShearBandV1VectorEnv])
def test_a_vector_env_without_autoreset_refuses_truncated_sub_envs(cls):
    env = cls(3, max_episode_steps=2, autoreset_mode=AutoresetMode.DISABLED, lx=6, ly=6)
    env.reset(seed=0)
    a = np.zeros((3, 2), np.float32)
    env.step(a)
    _, _, term, trunc, _ = env.step(a)
    assert trunc.all() and not term.any()
    with pytest.raises(RuntimeError, match=r"sub-env\(s\) \[0, 1, 2\] .*truncated"):
        env.step(a)
    env.reset(options={"reset_mask": np.array([True, False, True])})
    with pytest.raises(RuntimeError, match=r"sub-env\(s\) \[1\]"):
        env.step(a)
    env.reset(options={"reset_mask": np.array([False, True, False])})
    env.step(a)  # all three have steps left again
    for mode in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):  # autoreset: unchanged
        auto = cls(3, max_episode_steps=2, autoreset_mode=mode, lx=6, ly=6)
        auto.reset(seed=0)
        for _ in range(9):
            auto.step(a)


# ---------------------------------------------------------------------------------------------
# Flipped bytes of a committed model: refused with the documented ValueError, or harmless.


def _observations(space, n=32, seed=0):
    rng = np.random.default_rng(seed)

    def one(s):
        return rng.uniform(s.low, s.high, (n, *s.shape)).astype(s.dtype)

    if isinstance(space, gym.spaces.Dict):
        return {k: one(s) for k, s in space.spaces.items()}
    return one(space)


@pytest.fixture(scope="module")
def smallest():
    weights = SMALLEST.read_bytes()
    text = SMALLEST.with_suffix(".json").read_bytes()
    pol = agents.load_policy(SMALLEST)
    obs = _observations(pol.observation_space)
    return weights, text, obs, pol.predict(obs)[0], pol.module.state_dict()


def _check_variant(smallest, weights: bytes, text: bytes) -> bool:
    """True if the pair loads (then exactly the original policy), False if refused with a
    ValueError naming the file; anything else fails."""
    w0, t0, obs, ref, sd = smallest
    st_path, json_path = SMALLEST, SMALLEST.with_suffix(".json")
    try:
        pol = P._load_bytes(weights, text, st_path, json_path, torch.device("cpu"))
    except ValueError as e:
        assert str(st_path) in str(e) or str(json_path) in str(e), str(e)
        return False
    got = pol.module.state_dict()
    assert got.keys() == sd.keys() and all(torch.equal(got[k], sd[k]) for k in sd)
    np.testing.assert_array_equal(pol.predict(obs)[0], ref)
    return True


def _positions(n_weights, n_text, sample):
    both = [("w", i) for i in range(n_weights)] + [("j", i) for i in range(n_text)]
    if sample is None:
        return both
    return random.Random(17).sample(both, sample)


def _scan(smallest, sample, bits=(0, 7)):
    w0, t0 = smallest[0], smallest[1]
    loaded = refused = 0
    for where, i in _positions(len(w0), len(t0), sample):
        for bit in bits:
            src = w0 if where == "w" else t0
            flipped = src[:i] + bytes([src[i] ^ (1 << bit)]) + src[i + 1 :]
            ok = _check_variant(smallest, *((flipped, t0) if where == "w" else (w0, flipped)))
            loaded += ok
            refused += not ok
    return loaded, refused


def test_the_bytes_level_loader_is_the_file_loader(smallest, tmp_path):
    w0, t0, obs, ref, _ = smallest
    (tmp_path / "m.safetensors").write_bytes(w0)
    (tmp_path / "m.json").write_bytes(t0)
    np.testing.assert_array_equal(
        agents.load_policy(tmp_path / "m.safetensors").predict(obs)[0], ref
    )
    assert _check_variant(smallest, w0, t0)


def test_flipped_bits_of_the_smallest_committed_model_sampled(smallest):
    """A sample of the scan below (400 positions, bits 0 and 7), for the default tier."""
    loaded, refused = _scan(smallest, 400)
    assert refused > 0 and loaded + refused == 800


@pytest.mark.slow
def test_every_flipped_bit_0_and_7_of_the_smallest_committed_model_is_refused_or_harmless(
    smallest,
):
    """Every byte of both files (the smallest committed pair) with bit 0 flipped (ASCII stays
    ASCII: digits, letters, quotes change) and with bit 7 flipped (the JSON stops being
    UTF-8): each variant is refused with a ValueError naming the file, or loads to exactly the
    original policy (a flip in the free-form provenance: train, command, version, notes)."""
    loaded, refused = _scan(smallest, None)
    w0, t0 = smallest[0], smallest[1]
    assert loaded + refused == 2 * (len(w0) + len(t0))
    assert refused > len(w0)  # every weight flip is caught by the SHA-256 at least
