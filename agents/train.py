"""Train PPO (Stable-Baselines3) on ``ShearBand-v0``, CleanRL style: read it top to bottom.

    python -m agents.train --lattice 16x16 --seed 0
    python -m agents.train --lattice 32x32 --hp n_steps=128 learning_rate=lin_3e-4
    python -m agents.train --lattice 16x16 --hp env_kwargs.task=shear_work --exp-name work

Hyperparameters come from ``agents/hyperparams.yml`` (the RL Zoo's layout: keyed by env id,
a ``default:`` entry, then one entry per lattice size ``{Ly}x{Lx}`` that overrides it) and
``--hp key=value`` overrides (dotted keys reach nested entries, e.g.
``policy_kwargs.net_arch.pi=[32]``). Each run writes
``runs/agents/{env}__{exp}__{seed}__{time}/``: ``config.yaml`` (arguments, resolved
hyperparameters, seeds, versions), ``command.txt``, ``model.zip`` (final), ``best_model.zip``
(best on the validation seeds), ``evaluations.npz`` (the EvalCallback's log) and ``tb/``
(TensorBoard). ``--save-model PREFIX`` also copies the best model to ``PREFIX.zip`` with its
config and learning curve in ``PREFIX.json`` (how ``agents/models/`` was made).
"""

from __future__ import annotations

import argparse
import ast
import copy
import dataclasses
import inspect
import json
import platform
import shlex
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np
import stable_baselines3
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.utils import LinearSchedule, set_random_seed
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor
from torch import nn

import shear_env
from agents.baselines import TRAIN_SEEDS, VALIDATION_START
from agents.features import LatticeCNN

HYPERPARAMS = Path(__file__).with_name("hyperparams.yml")


@dataclass
class Args:
    env_id: str = "ShearBand-v0"
    """the Gymnasium id of the environment (the top-level key of the hyperparameter file)"""
    lattice: str = "16x16"
    """the lattice size Ly x Lx: picks the hyperparameter entry and sets the env's ly and lx"""
    exp_name: str = "ppo"
    """the experiment's name, part of the run directory's name"""
    seed: int = 0
    """seed of PPO, torch and numpy; training lattice i starts from env seed `seed + i`"""
    total_timesteps: int | None = None
    """env steps to train for, over all lattices (default: the hyperparameters' n_timesteps)"""
    hp: list[str] = field(default_factory=list)
    """hyperparameter overrides `key=value` (YAML values, dotted keys for nested entries)"""
    hyperparams: str = str(HYPERPARAMS)
    """the YAML hyperparameter file"""
    n_eval_episodes: int = 16
    """validation episodes per evaluation, on env seeds 10000 ... 10000 + n - 1, every time"""
    eval_freq: int = 32768
    """evaluate every this many env steps (over all lattices); 0 disables evaluation"""
    run_root: str = "runs/agents"
    """where run directories are made"""
    save_model: str | None = None
    """copy the best (else the final) model to PREFIX.zip and its config to PREFIX.json"""
    progress_bar: bool = True
    """show a progress bar"""
    tensorboard: bool = True
    """write TensorBoard logs to the run directory's tb/"""
    torch_threads: int = 1
    """torch's CPU threads"""
    numba_threads: int = 1
    """numba's threads for the batched env (more than 1 can starve torch; see train())"""
    device: str = "cpu"
    """torch device"""
    verbose: int = 0
    """SB3's verbosity (0, 1 or 2)"""


# ---------------------------------------------------------------------------------------------
# Command line: argparse built from the dataclass, each field's docstring as its help.


def _field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of a dataclass, read from its source (as tyro does)."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    docs = {}
    for prev, node in zip(body, body[1:], strict=False):
        if (
            isinstance(prev, ast.AnnAssign)
            and isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Constant)
        ):
            docs[prev.target.id] = node.value.value
    return docs


def _bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes", "on"):
        return True
    if s.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {s!r}")


def parse_args(argv: list[str] | None = None) -> Args:
    docs = _field_docs(Args)
    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if f.name == "hp":
            ap.add_argument(
                flag, nargs="*", default=default, metavar="KEY=VALUE", help=docs[f.name]
            )
        elif f.type in ("bool",):
            ap.add_argument(flag, type=_bool, default=default, metavar="BOOL", help=docs[f.name])
        elif f.type in ("int", "int | None"):
            ap.add_argument(flag, type=int, default=default, help=docs[f.name])
        else:
            ap.add_argument(flag, type=str, default=default, help=docs[f.name])
    return Args(**vars(ap.parse_args(argv)))


# ---------------------------------------------------------------------------------------------
# Hyperparameters: YAML keyed by env id and lattice size, plus overrides.


def parse_lattice(lattice: str) -> tuple[int, int]:
    """``"16x16"`` -> ``(ly, lx)``."""
    try:
        ly, lx = (int(v) for v in lattice.lower().split("x"))
    except ValueError:
        raise ValueError(f"lattice must look like '16x16' (Ly x Lx), got {lattice!r}") from None
    return ly, lx


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _value(text: str) -> Any:
    """A YAML value, with ``3e-4`` read as a float (YAML 1.1 needs a dot for that)."""
    try:
        return float(text) if "e" in text.lower() and not text.isalpha() else yaml.safe_load(text)
    except ValueError:
        return yaml.safe_load(text)


def load_hyperparams(
    env_id: str, lattice: str, overrides: list[str] = (), path: str | Path = HYPERPARAMS
) -> dict[str, Any]:
    """``default`` merged with the lattice's entry, then ``key=value`` overrides applied."""
    table = yaml.safe_load(Path(path).read_text())
    if env_id not in table:
        raise ValueError(f"no hyperparameters for {env_id!r} in {path}; have {sorted(table)}")
    entry = table[env_id]
    hp = _merge(entry.get("default", {}), entry.get(lattice, {}))
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"--hp takes key=value, got {item!r}")
        *parents, leaf = key.split(".")
        node = hp
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = _value(text)
    return hp


def _schedule(v: Any) -> Any:
    """RL Zoo's ``lin_X``: linear decay from X to 0 over the run."""
    if isinstance(v, str) and v.startswith("lin_"):
        return LinearSchedule(float(v[4:]), 0.0, 1.0)
    return v


ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
EXTRACTORS = {"lattice_cnn": LatticeCNN}


def ppo_kwargs(hp: dict[str, Any], env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The ``PPO(...)`` keywords from resolved hyperparameters (names resolved to classes)."""
    skip = {"n_envs", "n_timesteps", "env_kwargs", "max_episode_steps"}
    kw = {k: _schedule(v) for k, v in hp.items() if k not in skip}
    pk = copy.deepcopy(kw.pop("policy_kwargs", {}))
    if "activation_fn" in pk:
        pk["activation_fn"] = ACTIVATIONS[pk["activation_fn"]]
    name = pk.pop("features_extractor", None)
    if name is not None:
        pk["features_extractor_class"] = EXTRACTORS[name]
        fk = pk.setdefault("features_extractor_kwargs", {})
        for key in ("channels", "strides"):
            if fk.get(key) is not None:
                fk[key] = tuple(fk[key])
        if name == "lattice_cnn":  # the geometry comes from the env, not from the YAML
            params = shear_env.EnvParams.from_kwargs(**env_kwargs).model
            fk.update(lattice=params.lattice, boundary=params.boundary)
    kw["policy_kwargs"] = pk
    return kw


# ---------------------------------------------------------------------------------------------
# Environments.


class ReseedOnReset(VecEnvWrapper):
    """Reseed every ``reset()`` with the same seeds, so each evaluation plays the same
    validation episodes (an SB3 VecEnv otherwise continues its streams)."""

    def __init__(self, venv: VecEnv, seed: int) -> None:
        super().__init__(venv)
        self._seed = seed

    def reset(self) -> np.ndarray:
        self.venv.seed(self._seed)
        return self.venv.reset()

    def step_wait(self):
        return self.venv.step_wait()


def make_env(n: int, seed: int, env_kwargs: dict[str, Any], max_episode_steps: int) -> VecEnv:
    """The native batched env as an SB3 VecEnv, lattice i seeded ``seed + i``."""
    return shear_env.make_sb3_vec_env(
        n, seed=seed, max_episode_steps=max_episode_steps, **env_kwargs
    )


class TqdmProgress(BaseCallback):
    """A tqdm progress bar (SB3's own ``progress_bar=True`` needs ``rich`` as well)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, unit="step", dynamic_ncols=True)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


def progress_callback(total: int) -> tuple[bool, list[BaseCallback]]:
    """SB3's progress bar if ``rich`` is installed, else a tqdm callback."""
    try:
        import rich  # noqa: F401
        import tqdm.rich  # noqa: F401
    except ImportError:
        return False, [TqdmProgress(total)]
    return True, []


# ---------------------------------------------------------------------------------------------
# The run.


def learning_curve(npz: Path) -> dict[str, list]:
    """EvalCallback's ``evaluations.npz`` as lists: timesteps, mean and sem of the returns."""
    if not npz.exists():
        return {"timesteps": [], "mean_return": [], "sem": []}
    d = np.load(npz)
    res = d["results"]
    sem = res.std(axis=1, ddof=1) / np.sqrt(res.shape[1]) if res.shape[1] > 1 else 0 * res[:, 0]
    return {
        "timesteps": d["timesteps"].tolist(),
        "mean_return": res.mean(axis=1).tolist(),
        "sem": sem.tolist(),
    }


def train(args: Args) -> Path:
    """Train one PPO agent; returns the run directory."""
    hp = load_hyperparams(args.env_id, args.lattice, args.hp, args.hyperparams)
    ly, lx = parse_lattice(args.lattice)
    env_kwargs = {**hp.get("env_kwargs", {}), "ly": ly, "lx": lx}
    n_envs = int(hp.get("n_envs", 16))
    max_steps = int(hp.get("max_episode_steps", shear_env.MAX_EPISODE_STEPS))
    total = int(args.total_timesteps if args.total_timesteps is not None else hp["n_timesteps"])
    if args.seed < 0 or args.seed + n_envs > VALIDATION_START:
        raise ValueError(f"seed must be in 0 ... {VALIDATION_START - n_envs}, got {args.seed}")

    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    run_dir = Path(args.run_root) / run_name
    run_dir.mkdir(parents=True, exist_ok=False)

    # Seeding: Python's, numpy's global and torch's generators (set_random_seed seeds all three;
    # PPO seeds them again, and its action space, from the same seed), deterministic torch
    # kernels, and the envs: training lattice i from seed + i, validation lattice i from
    # VALIDATION_START + i at every evaluation (make_env below).
    set_random_seed(args.seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(args.torch_threads)
    # numba's OpenMP workers spin-wait after each parallel env step; on a busy machine they
    # then steal the cores torch needs (measured: 7x slower training on 2 shared cores).
    numba.set_num_threads(args.numba_threads)

    envs = VecMonitor(make_env(n_envs, args.seed, env_kwargs, max_steps))
    callbacks: list[BaseCallback] = []
    if args.eval_freq > 0:
        eval_env = make_env(args.n_eval_episodes, VALIDATION_START, env_kwargs, max_steps)
        eval_env = VecMonitor(ReseedOnReset(eval_env, VALIDATION_START))
        callbacks.append(
            EvalCallback(
                eval_env,
                n_eval_episodes=args.n_eval_episodes,
                eval_freq=max(args.eval_freq // n_envs, 1),
                log_path=str(run_dir),
                best_model_save_path=str(run_dir),
                deterministic=True,
                verbose=args.verbose,
            )
        )
    use_sb3_bar = False
    if args.progress_bar:
        use_sb3_bar, bar = progress_callback(total)
        callbacks += bar

    model = PPO(
        env=envs,
        seed=args.seed,
        device=args.device,
        verbose=args.verbose,
        tensorboard_log=str(run_dir / "tb") if args.tensorboard else None,
        **ppo_kwargs(hp, env_kwargs),
    )

    config = {
        "args": dataclasses.asdict(args),
        "hyperparams": hp,
        "env_id": args.env_id,
        "env_kwargs": env_kwargs,
        "max_episode_steps": max_steps,
        "n_envs": n_envs,
        "total_timesteps": total,
        "train_env_seeds": [args.seed, args.seed + n_envs - 1],
        "validation_seeds": [VALIDATION_START, VALIDATION_START + args.n_eval_episodes - 1],
        "grid_search_seeds": [TRAIN_SEEDS.start, TRAIN_SEEDS.stop - 1],
        "n_parameters": int(sum(p.numel() for p in model.policy.parameters())),
        "versions": {
            "python": platform.python_version(),
            "torch": str(torch.__version__),
            "stable_baselines3": stable_baselines3.__version__,
            "numpy": np.__version__,
        },
    }
    command = shlex.join([sys.executable, "-m", "agents.train", *sys.argv[1:]])
    (run_dir / "command.txt").write_text(command + "\n")
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))

    t0 = time.perf_counter()
    model.learn(
        total_timesteps=total,
        callback=CallbackList(callbacks),
        tb_log_name="ppo",
        progress_bar=use_sb3_bar,
    )
    train_s = time.perf_counter() - t0
    model.save(run_dir / "model.zip")
    config.update(train_seconds=round(train_s, 1), trained_timesteps=int(model.num_timesteps))
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    envs.close()

    if args.save_model:
        best = run_dir / "best_model.zip"
        src = best if best.exists() else run_dir / "model.zip"
        prefix = Path(args.save_model)
        prefix.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, f"{prefix}.zip")
        curve = learning_curve(run_dir / "evaluations.npz")
        chosen = "final"
        if src == best and curve["mean_return"]:
            at = curve["timesteps"][int(np.argmax(curve["mean_return"]))]
            chosen = f"best on the validation seeds, at {at} steps"
        sidecar = {
            **config,
            "model": chosen,
            "run_dir": str(run_dir),
            "command": command,
            "learning_curve": curve,
        }
        Path(f"{prefix}.json").write_text(json.dumps(sidecar, indent=1) + "\n")
    return run_dir


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    run_dir = train(args)
    print(run_dir)


if __name__ == "__main__":
    main()
