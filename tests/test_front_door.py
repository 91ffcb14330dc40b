"""The ``shearband`` command as the one front door: ``reference``, ``train sb3|ppo``,
``evaluate``, ``models`` and ``plot-agents v0|v1`` run the ``python -m`` command lines of
``shear_env`` and ``agents`` with the same arguments and give the same results (both ``main``s
called in this process); a missing extra is one line naming it. Also the seed caps derived
from ``core.ensemble.MAX_SEED``."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from shearband.cli import main
from shearband.cli.forward import BY_NAME

pytest.importorskip("gymnasium")
torch = pytest.importorskip("torch")
pytest.importorskip("tyro")

from agents import evaluate, plots, plots_v1, policy_io, ppo, train  # noqa: E402
from shear_env import reference_cli  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "agents" / "models"
V0_MODEL = MODELS / "ppo_16x16.safetensors"
V1_MODEL = MODELS / "ShearBand-v1_16x16_greedyprior.safetensors"

# shearband argv prefix -> (the module's main, its python -m name)
FORWARDS = {
    ("reference",): (reference_cli.main, "python -m shear_env.reference"),
    ("train", "sb3"): (train.main, "python -m agents.train"),
    ("train", "ppo"): (ppo.main, "python -m agents.ppo"),
    ("evaluate",): (evaluate.main, "python -m agents.evaluate"),
    ("models",): (policy_io.main, "python -m agents.policy_io"),
    ("plot-agents", "v0"): (plots.main, "python -m agents.plots"),
    ("plot-agents", "v1"): (plots_v1.main, "python -m agents.plots_v1"),
}
# the modules whose parser takes the program name it is given (agents._cli.prog); the others
# keep their own (see the report of issue 20)
NAMED = {
    ("train", "sb3"), ("train", "ppo"), ("plot-agents", "v0"), ("plot-agents", "v1"),
    ("evaluate",), ("models",),
}  # fmt: skip
IDS = [" ".join(k) for k in FORWARDS]


def outcome(fn, argv, capsys) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``fn(argv)``."""
    capsys.readouterr()
    try:
        rc = fn(list(argv))
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return (0 if rc is None else rc), out, err


def both(prefix, argv, capsys):
    """The outcomes of ``shearband PREFIX ARGV`` and of ``python -m MODULE ARGV``, with each
    program name replaced by ``PROG`` (and the text's line breaks, which follow its length)."""
    fn, module_prog = FORWARDS[prefix]
    a = outcome(main, [*prefix, *argv], capsys)
    b = outcome(fn, argv, capsys)

    # a usage error of agents names the module ("agents.evaluate: error: ...")
    progs = ("shearband " + " ".join(prefix), module_prog, module_prog.removeprefix("python -m "))

    def norm(text: str) -> str:
        for prog in progs:
            text = text.replace(prog, "PROG")
        return " ".join(text.split())

    return (a[0], norm(a[1]), norm(a[2])), (b[0], norm(b[1]), norm(b[2]))


# --- shearband --help ---------------------------------------------------------------------


def test_help_lists_every_sub_command_on_one_line(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    code, out, _ = outcome(main, ["--help"], capsys)
    assert code == 0
    for name in ("rollout", "plot", "export", "reproduce", "sweep", "bench"):
        assert re.search(rf"^ +{name} +\S", out, re.M), name
    for c in BY_NAME.values():
        assert re.search(rf"^ +{re.escape(c.name)} +{re.escape(c.help)}$", out, re.M), c.name
    assert set(BY_NAME) == {"reference", "train", "evaluate", "models", "plot-agents"}


def test_the_console_script_lists_them_without_gymnasium_or_torch(tmp_path):
    # packages named gymnasium and torch that fail to import, first on the path: the help
    # must not need them (the [plots] install)
    for name in ("gymnasium", "torch"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(f"raise ImportError('no {name} here')\n")
    script = Path(sys.executable).with_name("shearband")
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "COLUMNS": "200"}
    p = subprocess.run(
        [str(script), "--help"], capture_output=True, text=True, env=env, timeout=120
    )
    assert p.returncode == 0, p.stderr
    for name in BY_NAME:
        assert re.search(rf"^ +{re.escape(name)} +\S", p.stdout, re.M), name


# --- each sub-command's help, bad input and a real run, against python -m -----------------


@pytest.mark.parametrize("prefix", FORWARDS, ids=IDS)
def test_help_is_the_modules_own(prefix, capsys):
    a, b = both(prefix, ["--help"], capsys)
    assert a == b and a[0] == 0 and a[1].startswith("usage: ")
    if prefix in NAMED:
        code, out, _ = outcome(main, [*prefix, "--help"], capsys)
        assert out.startswith(f"usage: shearband {' '.join(prefix)} ")


BAD = [
    (("reference",), ["--seeds", "5:2"], "--seeds must satisfy 0 <= START < STOP"),
    (("train", "sb3"), ["--lattice", "16by16"], "lattice must look like '16x16'"),
    (("train", "ppo"), ["--num-envs", "0"], "num_envs must be a whole number >= 1, got 0"),
    (("evaluate",), ["{tmp}/nope.safetensors"], "nope.json: no such model JSON"),
    (("models",), ["check", "{tmp}/nope.safetensors"], "nope.json: no such model JSON"),
    (("plot-agents", "v0"), ["{tmp}/nope.safetensors", "--out", "{tmp}/f"], "no such model"),
    (("plot-agents", "v1"), ["{tmp}/nope.safetensors", "--out", "{tmp}/f"], "no such model"),
]


@pytest.mark.parametrize("prefix, argv, words", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_a_bad_input_is_one_line_and_exit_status_2(prefix, argv, words, tmp_path, capsys):
    argv = [a.format(tmp=tmp_path) for a in argv]
    if prefix[0] == "train":
        argv += ["--run-root", str(tmp_path / "runs")]
    a, b = both(prefix, argv, capsys)
    assert a == b
    code, _, err = outcome(main, [*prefix, *argv], capsys)
    assert code == 2
    last = err.splitlines()[-1]
    assert words in last and ": error: " in last and "Traceback" not in err
    if prefix in NAMED or prefix[0] in ("evaluate", "models"):  # agents' usage_error: one line
        assert err.count("\n") == 1 and err.startswith(f"shearband {' '.join(prefix)}")
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize(
    "argv, words",
    [
        (["train"], "shearband train: choose the trainer: sb3 or ppo (got none)"),
        (["train", "a2c"], "shearband train: choose the trainer: sb3 or ppo (got 'a2c')"),
        (["plot-agents", "--out", "x"], "shearband plot-agents: choose the env: v0 or v1"),
    ],
)
def test_a_missing_or_unknown_choice_is_one_line(argv, words, capsys):
    code, out, err = outcome(main, argv, capsys)
    assert code == 2 and out == "" and err == err.splitlines()[0] + "\n" and words in err


def test_the_help_of_a_choice_lists_its_targets(capsys):
    code, out, _ = outcome(main, ["train", "--help"], capsys)
    assert code == 0 and out.startswith("usage: shearband train {sb3,ppo} [ARGS ...]")
    out = " ".join(out.split())
    assert "sb3 Stable-Baselines3 PPO on ShearBand-v0 or -v1 (python -m agents.train)" in out
    assert "ppo CleanRL-style PPO on ShearBand-v1 (python -m agents.ppo)" in out


@pytest.mark.parametrize(
    "argv, package, extra",
    [
        (["evaluate", "--help"], "gymnasium", "agents"),
        (["train", "ppo", "--help"], "torch", "agents"),
        (["models", "check", str(V0_MODEL)], "torch", "agents"),
        (["plot-agents", "v1", "--help"], "gymnasium", "agents"),
        (["reference", "--help"], "gymnasium", "env"),
    ],
)
def test_a_missing_extra_is_one_line_naming_it(argv, package, extra, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, package, None)  # import of it fails, as if not installed
    code, out, err = outcome(main, argv, capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith(f"shearband {argv[0]}")
    assert f"cannot import {package} " in err and f"pip install 'shearband[{extra}]'" in err


TIMES = re.compile(r"seconds|_ms_|_ms$|^compute$")  # JSON keys of measured times


def _untimed(x):
    """``x`` without the keys that hold measured times."""
    if isinstance(x, dict):
        return {k: _untimed(v) for k, v in x.items() if not TIMES.search(k)}
    if isinstance(x, list):
        return [_untimed(v) for v in x]
    return x


def test_reference_runs_as_python_m_shear_env_reference(capsys):
    argv = ["--env", "ShearBand-v1", "--lx", "8", "--ly", "8", "--seeds", "0:2"]
    argv += ["--policies", "noop,greedy", "--no-progress", "--json"]
    code, out, _ = outcome(main, ["reference", *argv], capsys)
    code_m, out_m, _ = outcome(reference_cli.main, argv, capsys)
    assert code == code_m == 0
    run, run_m = json.loads(out), json.loads(out_m)
    assert run["command"] == "python -m shear_env.reference " + " ".join(argv)
    assert set(run["per_seed"]["policies"]) == {"noop", "greedy"}
    assert _untimed(run) == _untimed(run_m)


def test_models_check_runs_as_python_m_agents_policy_io(capsys):
    a = outcome(main, ["models", "check", str(V0_MODEL)], capsys)
    b = outcome(policy_io.main, ["check", str(V0_MODEL)], capsys)
    assert a == b and a[0] == 0
    assert a[1].startswith(f"{V0_MODEL}: sb3_actor_critic, ") and "ShearBand-v0" in a[1]


def test_evaluate_runs_as_python_m_agents_evaluate(capsys):
    argv = [str(V1_MODEL), "--seeds", "100000:100002", "--json"]
    code, out, _ = outcome(main, ["evaluate", *argv], capsys)
    code_m, out_m, _ = outcome(evaluate.main, argv, capsys)
    assert code == code_m == 0
    assert _untimed(json.loads(out)) == _untimed(json.loads(out_m))


def _figures(out_dir: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out_dir.glob("*.png"))}


@pytest.mark.slow
def test_plot_agents_v1_draws_what_python_m_agents_plots_v1_draws(tmp_path, capsys):
    argv = [str(V1_MODEL), "--seeds", "100000:100002", "--out"]
    a = outcome(main, ["plot-agents", "v1", *argv, str(tmp_path / "a")], capsys)
    b = outcome(plots_v1.main, [*argv, str(tmp_path / "b")], capsys)
    assert a[0] == b[0] == 0
    assert a[1].replace(str(tmp_path / "a"), "OUT") == b[1].replace(str(tmp_path / "b"), "OUT")
    figs = _figures(tmp_path / "a")
    assert set(figs) == {f"rl_v1_{k}.png" for k in ("learning_curves", "choices_16x16",
                                                    "episode_16x16")}  # fmt: skip
    assert figs == _figures(tmp_path / "b")


@pytest.mark.slow
def test_plot_agents_v0_draws_what_python_m_agents_plots_draws(tmp_path, capsys):
    a = outcome(main, ["plot-agents", "v0", str(V0_MODEL), "--out", str(tmp_path / "a")], capsys)
    b = outcome(plots.main, [str(V0_MODEL), "--out", str(tmp_path / "b")], capsys)
    assert a[0] == b[0] == 0
    figs = _figures(tmp_path / "a")
    assert set(figs) == {"rl_learning_curves.png", "rl_actions_16x16.png", "rl_density_16x16.png"}
    assert figs == _figures(tmp_path / "b")


PPO_TINY = ["--lattice", "8x8", "--env-kwargs", "budget=8", "--num-envs", "4"]
PPO_TINY += ["--total-timesteps", "128", "--num-minibatches", "2", "--update-epochs", "2"]
PPO_TINY += ["--eval-seeds", "10000:10004", "--eval-every", "2", "--progress-bar", "false"]


@pytest.mark.slow
def test_train_ppo_trains_what_python_m_agents_ppo_trains(tmp_path, capsys):
    import agents

    root_a, root_b = tmp_path / "a" / "runs", tmp_path / "b" / "runs"  # recorded as "runs"
    a = outcome(main, ["train", "ppo", *PPO_TINY, "--run-root", str(root_a)], capsys)
    b = outcome(ppo.main, [*PPO_TINY, "--run-root", str(root_b)], capsys)
    assert a[0] == b[0] == 0
    (run_a,), (run_b,) = root_a.iterdir(), root_b.iterdir()
    assert (run_a / "command.txt").read_text() == (run_b / "command.txt").read_text()
    pa = agents.load_policy(run_a / "model_final.safetensors").module.state_dict()
    pb = agents.load_policy(run_b / "model_final.safetensors").module.state_dict()
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)


SB3_TINY = ["--lattice", "8x8", "--total-timesteps", "256", "--eval-freq", "0"]
SB3_TINY += ["--tensorboard", "false", "--progress-bar", "false", "--hp", "n_envs=4"]
SB3_TINY += ["n_steps=32", "batch_size=64", "n_epochs=2", "max_episode_steps=32"]
SB3_TINY += ["policy_kwargs.features_extractor_kwargs.channels=[4]"]
SB3_TINY += ["policy_kwargs.features_extractor_kwargs.strides=[1]"]


@pytest.mark.slow
def test_train_sb3_trains_what_python_m_agents_train_trains(tmp_path, capsys):
    # the recorded run, not the weights: in one process, earlier torch kernels can change the
    # rounding of a later SB3 training (tests/test_agents.py compares weights across processes)
    import agents

    def run(fn, prefix, name):
        d = tmp_path / name
        argv = [*SB3_TINY, "--run-root", str(d / "runs"), "--save-model", str(d / "m")]
        assert outcome(fn, [*prefix, *argv], capsys)[0] == 0
        (run_dir,) = (d / "runs").iterdir()
        return agents.load_policy(d / "m.safetensors"), run_dir

    (pa, ra), (pb, rb) = run(main, ["train", "sb3"], "a"), run(train.main, [], "b")
    assert (ra / "command.txt").read_text() == (rb / "command.txt").read_text()
    assert pa.meta["command"] == pb.meta["command"]
    assert pa.meta["command"].startswith("python -m agents.train --lattice 8x8 ")
    assert pa.env == pb.env and pa.kind == pb.kind == "sb3_actor_critic"


# --- seed caps ----------------------------------------------------------------------------


def test_the_reproduce_base_seed_cap_is_the_largest_whose_run_seeds_are_int64(tmp_path):
    from core.ensemble import MAX_SEED
    from shearband import reproduce as R
    from shearband.reproduce.runs import run_seed

    assert R.MAX_SEED == R.MAX_BASE_SEED == 2**31 - 1
    # run NAME of base b has the seed b * 2**32 + crc32(NAME), crc32 in [0, 2**32 - 1]
    for name in ("fig6/L=64", "fig4_rho0.5", ""):
        crc = zlib.crc32(name.encode())
        assert run_seed(name, R.MAX_BASE_SEED) == R.MAX_BASE_SEED * 2**32 + crc
    assert R.MAX_BASE_SEED * 2**32 + 2**32 - 1 <= MAX_SEED  # every name's seed fits
    assert run_seed("", R.MAX_BASE_SEED + 1) > MAX_SEED  # the next base's smallest does not
    with pytest.raises(ValueError, match=f"seed must be <= {R.MAX_BASE_SEED}"):
        R.reproduce(["fig6"], "tiny", tmp_path / "o", seed=R.MAX_BASE_SEED + 1, progress=False)
    assert not (tmp_path / "o").exists()


def test_the_bench_base_seed_cap_keeps_every_bench_seed_int64_and_apart():
    from core.ensemble import MAX_SEED
    from shearband import bench as B

    assert B.MAX_SEED == B.MAX_BASE_SEED
    for preset in B.PRESETS:
        groups = B.bench_seeds(preset, B.MAX_BASE_SEED)
        seeds = [s for g in groups.values() for s in g]
        assert max(seeds) <= MAX_SEED and len(set(seeds)) == len(seeds)  # independent runs
        assert groups["stream"] == [
            B.MAX_BASE_SEED + s for s in range(B.PRESETS[preset]["stream"][2])
        ]
    over = [s for p in B.PRESETS for g in B.bench_seeds(p, B.MAX_BASE_SEED + 1).values() for s in g]
    assert max(over) == MAX_SEED + 1  # one more and a seed overflows
    with pytest.raises(ValueError, match=f"seed must be <= {B.MAX_BASE_SEED}"):
        B.run_bench("smoke", seed=B.MAX_BASE_SEED + 1, progress=False)
