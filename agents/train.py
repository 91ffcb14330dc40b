"""Train PPO (Stable-Baselines3) on ``ShearBand-v0`` or ``-v1``, CleanRL style: read it in order.

    python -m agents.train --lattice 16x16 --seed 0
    python -m agents.train --env-id ShearBand-v1 --lattice 16x16 --save-model runs/sb3_v1
    python -m agents.train --lattice 32x32 --hp n_steps=128 learning_rate=lin_3e-4
    python -m agents.train --lattice 16x16 --hp env_kwargs.task=shear_work --exp-name work

Hyperparameters come from ``agents/hyperparams.yml`` (the RL Zoo's layout: keyed by env id,
a ``default: &anchor`` entry, then one entry per lattice size ``{Ly}x{Lx}`` that merges it
with ``<<: *anchor``) and ``--hp key=value`` overrides (YAML values, dotted keys reach nested
entries, e.g. ``policy_kwargs.net_arch.pi=[32]``; ``learning_rate='!!float 3e-4'``). Each run writes
``runs/agents/{env}__{exp}__{seed}__{time}/``: ``config.yaml`` (arguments, resolved
hyperparameters, seeds, versions), ``command.txt``, ``model.zip`` (final), ``best_model.zip``
(best on the validation seeds), ``evaluations.npz`` (the EvalCallback's log) and ``tb/``
(TensorBoard). ``ShearBand-v1`` (Dict observations, episodes of ``budget`` steps, by default
``ceil(3 Ly / 4)``, no time limit) trains
SB3's ``MultiInputPolicy``; ``python -m agents.evaluate PREFIX.safetensors`` scores its model
against v1's reference solvers. ``--save-model PREFIX`` also saves the best model (else the
final one) with ``agents.save_policy`` as ``PREFIX.safetensors`` + ``PREFIX.json`` (the
weights as tensors, the spaces, env, hyperparameters, command and learning curve as JSON:
loading it runs no code; how ``agents/models/ppo_{16x16,32x32}`` (v0) were made; the v1
models there come from ``agents.ppo``). The run directory's ``*.zip`` are
SB3's own pickles, for this machine: ``python -m agents.policy_io import`` converts one,
``export`` makes one from a model.

Everything is checked before the work starts (a ValueError, or on the command line the
message and exit status 2, as for a bad flag): the hyperparameter keys against PPO's signature
and their values, the env's keywords, ``--total-timesteps``, ``--exp-name`` (a plain name: it
names a directory), the seeds, threads, device and paths.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import inspect
import logging
import math
import platform
import re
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

import shear_env
from agents import _cli
from agents.baselines import HELD_OUT_START, TRAIN_SEEDS, VALIDATION_START, env_spaces
from agents.policy_io import (
    MAX_EPISODE_STEPS,
    PATH_ARGS,
    SB3_HYPERPARAM_CHECKS,
    check_buildable,
    check_meta,
    command_from_argv,
    meta_from_train_config,
    model_paths,
    repo_path,
    save_policy,
)
from agents.policy_sb3 import sb3_policy_kwargs
from shear_env import ENV_ID, ENV_ID_V1
from shear_env.checks import check_output, check_output_dir

HYPERPARAMS = Path(__file__).with_name("hyperparams.yml")
log = logging.getLogger("agents.train")  # also when run as __main__
ENV_ID_V0 = ENV_ID  # ShearBand-v0
# The SB3 policy each env's observation takes, and the default time limit of its episodes
# (v1's budget terminates them: no limit).
POLICIES = {
    ENV_ID_V0: ("MlpPolicy", "ActorCriticPolicy"),
    ENV_ID_V1: ("MultiInputPolicy", "MultiInputActorCriticPolicy, for the Dict observation"),
}
DEFAULT_MAX_EPISODE_STEPS = {ENV_ID_V0: shear_env.MAX_EPISODE_STEPS, ENV_ID_V1: None}


@dataclass
class Args:
    env_id: str = ENV_ID_V0
    """the Gymnasium id of the environment, ShearBand-v0 or ShearBand-v1 (the top-level key
    of the hyperparameter file)"""
    lattice: str = "16x16"
    """the lattice size Ly x Lx: picks the hyperparameter entry and sets the env's ly and lx"""
    exp_name: str = "ppo"
    """the experiment's name, part of the run directory's name"""
    seed: int = 0
    """seed of PPO, torch and numpy; training lattice i starts from env seed `seed + i`"""
    total_timesteps: int | None = None
    """env steps to train for, over all lattices; None: the hyperparameters' n_timesteps"""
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
    """save the best (else the final) model as PREFIX.safetensors + PREFIX.json (checked before
    the work: existing files need --force true)"""
    force: bool = False
    """overwrite an existing --save-model PREFIX.safetensors / PREFIX.json"""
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
# Hyperparameters: YAML keyed by env id and lattice size, plus overrides.


def parse_lattice(lattice: str) -> tuple[int, int]:
    """``"16x16"`` -> ``(ly, lx)``."""
    try:
        ly, lx = (int(v) for v in lattice.lower().split("x"))
    except ValueError:
        raise ValueError(f"lattice must look like '16x16' (Ly x Lx), got {lattice!r}") from None
    return ly, lx


def load_hyperparams(
    env_id: str, lattice: str, overrides: list[str] = (), path: str | Path = HYPERPARAMS
) -> dict[str, Any]:
    """The lattice's entry (``default`` for a size without one), then ``key=value`` overrides
    applied, each value read as YAML (``!!float 3e-4``: YAML 1.1 reads ``3e-4`` as a string)."""
    try:
        table = yaml.safe_load(Path(path).read_text())
    except OSError as e:
        raise ValueError(f"cannot read the hyperparameter file {path}: {e}") from None
    except yaml.YAMLError as e:
        raise ValueError(f"the hyperparameter file {path} is not valid YAML: {e}") from None
    if not isinstance(table, dict) or not all(isinstance(v, dict) for v in table.values()):
        raise ValueError(f"{path} must map env ids to entries (default:, 16x16:, ...)")
    if env_id not in table:
        raise ValueError(f"no hyperparameters for {env_id!r} in {path}; have {sorted(table)}")
    entry = table[env_id].get(lattice, table[env_id].get("default", {}))
    if not isinstance(entry, dict):
        raise ValueError(f"{path}: {env_id}'s entry for {lattice} must be a mapping")
    # a deep copy: YAML aliases share their mappings, and the overrides below write into them
    hp = copy.deepcopy(entry)
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"--hp takes key=value, got {item!r}")
        *parents, leaf = key.split(".")
        if not all(key.split(".")):
            raise ValueError(f"--hp key {key!r} has an empty part")
        node = hp
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"--hp {item!r}: {p!r} is not a mapping, it has no entries")
        try:
            node[leaf] = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ValueError(f"--hp {item!r}: the value is not valid YAML: {e}") from None
    return hp


def _schedule(v: Any) -> Any:
    """RL Zoo's ``lin_X``: linear decay from X to 0 over the run."""
    if isinstance(v, str) and v.startswith("lin_"):
        return LinearSchedule(float(v[4:]), 0.0, 1.0)
    return v


def model_kwargs(
    hp: dict[str, Any], env_kwargs: dict[str, Any], env_id: str = ENV_ID_V0
) -> dict[str, Any]:
    """The policy's JSON kwargs (``agents.policy_io``'s ``sb3_actor_critic`` kind): the
    hyperparameters' ``policy_kwargs``, with the ``lattice_cnn`` geometry from the env."""
    pk = copy.deepcopy(hp.get("policy_kwargs") or {})
    if not isinstance(pk, dict):
        raise ValueError(f"policy_kwargs must be a mapping, got {pk!r}")
    if pk.get("features_extractor") == "lattice_cnn" and env_id != ENV_ID_V0:
        raise ValueError(
            f"features_extractor lattice_cnn reads {ENV_ID_V0}'s (C, Ly, Lx) Box; {env_id}'s "
            "Dict observation takes SB3's CombinedExtractor (leave features_extractor unset)"
        )
    if pk.get("features_extractor") == "lattice_cnn":  # the geometry comes from the env
        params = shear_env.EnvParams.from_kwargs(**env_kwargs).model
        fk = pk.get("features_extractor_kwargs") or {}
        if not isinstance(fk, dict):
            raise ValueError(f"features_extractor_kwargs must be a mapping, got {fk!r}")
        pk["features_extractor_kwargs"] = {
            **fk,
            "lattice": params.lattice,
            "boundary": params.boundary,
        }
    return pk


def ppo_kwargs(
    hp: dict[str, Any], env_kwargs: dict[str, Any], env_id: str = ENV_ID_V0
) -> dict[str, Any]:
    """The ``PPO(...)`` keywords from resolved hyperparameters (names resolved to classes)."""
    kw = {k: _schedule(v) for k, v in hp.items() if k not in SCRIPT_KEYS}
    kw["policy_kwargs"] = sb3_policy_kwargs(model_kwargs(hp, env_kwargs, env_id))
    return kw


# ---------------------------------------------------------------------------------------------
# Checks: everything before the work starts.

# The hyperparameters this script reads itself; every other key is a keyword of SB3's PPO.
SCRIPT_KEYS = ("n_timesteps", "n_envs", "env_kwargs", "max_episode_steps")
# PPO keywords the script sets (from the arguments) or that no YAML value can give.
NOT_HYPERPARAMS = (
    "self",
    "env",
    "seed",
    "device",
    "verbose",
    "tensorboard_log",
    "_init_setup_model",
)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


# key -> (check, what is allowed); the keys are checked against PPO's signature in tests. The
# counts and PPO's scalars are the checks a model file's hyperparams get when it is loaded
# (agents.policy_io.SB3_HYPERPARAM_CHECKS, with its caps: MAX_N_STEPS, ...).
HP_CHECKS: dict[str, tuple[Any, str]] = {
    **SB3_HYPERPARAM_CHECKS,
    "max_episode_steps": (
        lambda v: _is_int(v) and 1 <= v <= MAX_EPISODE_STEPS,
        f"a positive integer <= {MAX_EPISODE_STEPS}",
    ),
    "env_kwargs": (lambda v: isinstance(v, dict), "a mapping of the env's keywords"),
    "policy": (lambda v: v == "MlpPolicy", "'MlpPolicy' (ActorCriticPolicy)"),
    "use_sde": (lambda v: v is False, "false (the model files rebuild policies without gSDE)"),
    "sde_sample_freq": (lambda v: _is_int(v) and v >= -1, "an integer >= -1"),
    "stats_window_size": (lambda v: _is_int(v) and v >= 1, "a positive integer"),
    "policy_kwargs": (lambda v: isinstance(v, dict), "a mapping (see agents.policy_io)"),
}


def ppo_parameters() -> list[str]:
    """The keywords of SB3's ``PPO`` a hyperparameter may set."""
    return [p for p in inspect.signature(PPO.__init__).parameters if p not in NOT_HYPERPARAMS]


def env_spaces_of(env_id: str, env_kwargs: dict[str, Any]) -> tuple[Any, Any]:
    """The single observation and action spaces of ``env_id`` with ``env_kwargs`` (a
    ValueError for an env this script cannot train or invalid keywords)."""
    if env_id not in POLICIES:
        raise ValueError(f"env_id must be one of {sorted(POLICIES)}, got {env_id!r}")
    if env_id == ENV_ID_V0:
        try:
            return env_spaces(env_kwargs)
        except TypeError as e:
            raise ValueError(f"env_kwargs {env_kwargs}: {e}") from None
    try:
        env = shear_env.ShearBandV1VectorEnv(1, **env_kwargs)
    except (TypeError, ValueError) as e:
        raise ValueError(f"env_kwargs {env_kwargs}: {e}") from None
    try:
        return env.single_observation_space, env.single_action_space
    finally:
        env.close()


def _env_check(env_id: str, key: str) -> tuple[Any, str] | None:
    """The env-specific check of ``key`` (the policy class, v1's optional time limit)."""
    if key == "policy" and env_id in POLICIES:
        name, cls = POLICIES[env_id]
        return (lambda v: v == name, f"{name!r} ({cls}) for {env_id}")
    if key == "max_episode_steps" and DEFAULT_MAX_EPISODE_STEPS.get(env_id, 0) is None:
        return (
            lambda v: v is None or (_is_int(v) and 1 <= v <= MAX_EPISODE_STEPS),
            f"null (no time limit: the budget ends {env_id}'s episodes) or a positive integer "
            f"<= {MAX_EPISODE_STEPS}",
        )
    return None


def check_hyperparams(
    hp: dict[str, Any], env_kwargs: dict[str, Any], env_id: str = ENV_ID_V0
) -> None:
    """Every key a keyword of PPO (or the script's own), every value allowed (ValueError
    naming the key, the value and what is allowed); the policy buildable from its kwargs."""
    allowed = [*SCRIPT_KEYS, *ppo_parameters()]
    for key, value in hp.items():
        if key not in allowed:
            raise ValueError(
                f"unknown hyperparameter {key!r}; allowed: {', '.join(sorted(allowed))}"
            )
        if key not in HP_CHECKS:
            raise ValueError(
                f"hyperparameter {key!r} cannot be set from YAML or --hp (it needs a Python "
                f"object); settable: {', '.join(sorted(HP_CHECKS))}"
            )
        ok, what = _env_check(env_id, key) or HP_CHECKS[key]
        if not ok(value):
            hint = ""
            with contextlib.suppress(ValueError, TypeError):
                if isinstance(value, str) and math.isfinite(float(value)):
                    hint = f" (YAML 1.1 reads {value} as a string: write !!float {value})"
            raise ValueError(f"hyperparameter {key} must be {what}, got {value!r}{hint}")
    obs_space, act_space = env_spaces_of(env_id, env_kwargs)
    pk = model_kwargs(hp, env_kwargs, env_id)
    check_buildable("sb3_actor_critic", pk, obs_space, act_space)
    n_envs, n_steps = int(hp.get("n_envs", 16)), int(hp.get("n_steps", 2048))
    if n_envs * n_steps < 2:
        raise ValueError(f"n_steps * n_envs must be >= 2 (PPO's rollout), got {n_envs * n_steps}")


EXP_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


def check_args(args: Args, n_envs: int) -> None:
    """The arguments, before any work (ValueError saying what is allowed)."""
    if not EXP_NAME.fullmatch(args.exp_name) or ".." in args.exp_name:
        raise ValueError(
            f"exp_name must be a plain name of 1 to 64 letters, digits, '.', '_' or '-' (no "
            f"'..', it names a directory under the run root), got {args.exp_name!r}"
        )
    if args.total_timesteps is not None and args.total_timesteps < 1:
        raise ValueError(f"total_timesteps must be >= 1, got {args.total_timesteps}")
    if args.seed < 0 or args.seed + n_envs > VALIDATION_START:
        raise ValueError(f"seed must be in 0 ... {VALIDATION_START - n_envs}, got {args.seed}")
    if not 1 <= args.n_eval_episodes <= HELD_OUT_START - VALIDATION_START:
        raise ValueError(
            f"n_eval_episodes must be in 1 ... {HELD_OUT_START - VALIDATION_START} (validation "
            f"seeds stay below the held-out ones), got {args.n_eval_episodes}"
        )
    if args.eval_freq < 0:
        raise ValueError(f"eval_freq must be >= 0 (0 disables evaluation), got {args.eval_freq}")
    if args.torch_threads < 1:
        raise ValueError(f"torch_threads must be >= 1, got {args.torch_threads}")
    if not 1 <= args.numba_threads <= numba.config.NUMBA_NUM_THREADS:
        raise ValueError(
            f"numba_threads must be in 1 ... {numba.config.NUMBA_NUM_THREADS}, "
            f"got {args.numba_threads}"
        )
    if args.verbose not in (0, 1, 2):
        raise ValueError(f"verbose must be 0, 1 or 2, got {args.verbose}")
    try:
        device = torch.device(args.device)
    except (RuntimeError, TypeError):
        raise ValueError(
            f"device must be a torch device such as 'cpu', got {args.device!r}"
        ) from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {args.device!r}: CUDA is not available here")
    root = Path(args.run_root)
    if root.exists() and not root.is_dir():
        raise ValueError(f"run_root {root} exists and is not a directory")
    check_output_dir(root, "run_root")  # a run directory can be made in it
    if args.save_model is not None:
        prefix = Path(args.save_model)
        if not prefix.name or prefix.name in (".", "..") or Path(args.save_model).suffix == ".zip":
            raise ValueError(f"save_model must be a path prefix PREFIX (no .zip), got {prefix}")
        for path in model_paths(prefix):  # before the work: never after hours of training
            check_output(
                path,
                "save_model",
                force=args.force,
                inputs=(args.hyperparams,),
                create_parent=True,
                force_flag="--force true",
            )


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


def make_env(
    n: int,
    seed: int,
    env_kwargs: dict[str, Any],
    max_episode_steps: int | None,
    env_id: str = ENV_ID_V0,
) -> VecEnv:
    """The native batched env of ``env_id`` as an SB3 VecEnv, lattice i seeded ``seed + i``
    (``max_episode_steps`` None: no time limit)."""
    return shear_env.make_sb3_vec_env(
        n, seed=seed, env_id=env_id, max_episode_steps=max_episode_steps, **env_kwargs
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


class BestSnapshot(BaseCallback):
    """Called by ``EvalCallback`` on a new best validation return: keeps a copy of the
    policy's state (what ``--save-model`` saves) and the step it was reached at."""

    def __init__(self) -> None:
        super().__init__()
        self.state: dict[str, torch.Tensor] | None = None
        self.at = 0

    def _on_step(self) -> bool:
        self.state = {k: v.detach().clone() for k, v in self.model.policy.state_dict().items()}
        self.at = int(self.model.num_timesteps)
        return True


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
    env_kwargs = {**(hp.get("env_kwargs") or {}), "ly": ly, "lx": lx}
    check_hyperparams(hp, env_kwargs, args.env_id)
    n_envs = int(hp.get("n_envs", 16))
    max_steps = hp.get("max_episode_steps", DEFAULT_MAX_EPISODE_STEPS[args.env_id])
    max_steps = None if max_steps is None else int(max_steps)
    if args.total_timesteps is None and "n_timesteps" not in hp:
        raise ValueError("give --total-timesteps or n_timesteps in the hyperparameters")
    total = int(args.total_timesteps if args.total_timesteps is not None else hp["n_timesteps"])
    check_args(args, n_envs)
    args_record = dataclasses.asdict(args)
    args_record.pop("force")  # how existing outputs are treated, not what the run is
    for key in PATH_ARGS:
        if args_record[key] is not None:
            args_record[key] = repo_path(args_record[key])
    command = command_from_argv("agents.train", _cli.argv_of(args))
    if args.save_model:  # the model's record must be storable before the work starts
        check_meta(meta_from_train_config({"args": args_record, "command": command}))

    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    run_dir = Path(args.run_root) / run_name
    run_dir.mkdir(parents=True, exist_ok=False)
    log.info("run directory %s", run_dir)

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

    envs = VecMonitor(make_env(n_envs, args.seed, env_kwargs, max_steps, args.env_id))
    callbacks: list[BaseCallback] = []
    best = BestSnapshot()
    if args.eval_freq > 0:
        eval_env = make_env(
            args.n_eval_episodes, VALIDATION_START, env_kwargs, max_steps, args.env_id
        )
        eval_env = VecMonitor(ReseedOnReset(eval_env, VALIDATION_START))
        callbacks.append(
            EvalCallback(
                eval_env,
                n_eval_episodes=args.n_eval_episodes,
                eval_freq=max(args.eval_freq // n_envs, 1),
                log_path=str(run_dir),
                best_model_save_path=str(run_dir),
                callback_on_new_best=best,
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
        **ppo_kwargs(hp, env_kwargs, args.env_id),
    )

    config = {
        "args": args_record,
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
        curve = learning_curve(run_dir / "evaluations.npz")
        state, chosen = model.policy.state_dict(), "final"
        if best.state is not None:
            state, chosen = best.state, f"best on the validation seeds, at {best.at} steps"
        record = {**config, "model": chosen, "run_dir": str(run_dir), "command": command}
        meta = meta_from_train_config({**record, "learning_curve": curve})
        save_policy(
            args.save_model,
            state,
            "sb3_actor_critic",
            model_kwargs(hp, env_kwargs, args.env_id),
            model.observation_space,
            model.action_space,
            meta,
        )
        log.info("saved %s.safetensors + .json (model: %s)", args.save_model, chosen)
    return run_dir


def main(argv: list[str] | None = None) -> None:
    _cli.main(Args, train, argv, "agents.train", __doc__)


if __name__ == "__main__":
    main()
