"""The bookkeeping of ``agents.ppo`` around its training loop: the argument checks, the model
file's policy kwargs, the run directory's provenance (command, hyperparameters, versions,
learning curve), saving a policy and the checkpoints that let an interrupted run resume.

Every name here is re-exported by ``agents.ppo``; the loop itself stays there.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import json
import logging
import math
import os
import pickle
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.ppo_policy import ACTIVATIONS, ARCHES, KIND
from shear_env import ENV_ID_V1

TRAIN_SEED_STOP = 1000  # training lattices use env seeds 0 ... 999 (the standard tuning set)
log = logging.getLogger("agents.ppo")
CHECKPOINT = "checkpoint.pkl"  # in the run directory; written after every evaluation


# ---------------------------------------------------------------------------------------------
# Argument checks (the command line is agents._cli's: tyro over agents.ppo.Args).


def parse_lattice(lattice: str) -> tuple[int, int]:
    """``"16x32"`` -> ``(ly, lx) = (16, 32)``."""
    try:
        ly, lx = (int(v) for v in str(lattice).lower().split("x"))
    except ValueError:
        raise ValueError(f"lattice must look like '16x16' (Ly x Lx), got {lattice!r}") from None
    if ly < 2 or lx < 1:
        raise ValueError(f"lattice needs Ly >= 2 and Lx >= 1, got {lattice!r}")
    return ly, lx


def parse_seeds(text: str) -> range:
    """``"A:B"`` -> ``range(A, B)`` (at most ``shear_env.checks.MAX_EPISODES`` seeds)."""
    from shear_env.checks import check_seed_range

    try:
        a, b = (int(v) for v in str(text).split(":"))
    except ValueError:
        raise ValueError(f"seeds must look like A:B (seeds A ... B-1), got {text!r}") from None
    if not 0 <= a < b:
        raise ValueError(f"seeds A:B need 0 <= A < B, got {text!r}")
    return check_seed_range(range(a, b), "eval_seeds")


def parse_env_kwargs(items: list[str]) -> dict[str, Any]:
    """``["key=value", ...]`` -> a dict, each value a Python literal (else the string)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = str(item).partition("=")
        if not sep or not key.isidentifier():
            raise ValueError(f"env kwargs take key=value, got {item!r}")
        try:
            out[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            out[key] = text
    return out


def check_args(args: Any) -> None:
    """A ValueError naming the first bad field of ``agents.ppo.Args`` and what is allowed."""
    if args.env_id != ENV_ID_V1:
        raise ValueError(
            f"env_id must be {ENV_ID_V1!r} (the look-ahead state), got {args.env_id!r}"
        )
    parse_lattice(args.lattice)
    parse_seeds(args.eval_seeds)
    kw = parse_env_kwargs(args.env_kwargs)
    for key in ("lx", "ly", "lookahead"):
        if key in kw:
            raise ValueError(
                f"env kwargs may not set {key} (the lattice sets lx and ly; the policy needs "
                "lookahead=True)"
            )
    if args.arch not in ARCHES:
        raise ValueError(f"arch must be one of {ARCHES}, got {args.arch!r}")
    if args.greedy_prior > 0 and args.arch != "candidates":
        raise ValueError("greedy_prior needs arch='candidates'")
    if args.cand_activation not in ACTIVATIONS:
        raise ValueError(
            f"cand_activation must be one of {tuple(ACTIVATIONS)}, got {args.cand_activation!r}"
        )
    positive = (
        "total_timesteps",
        "num_envs",
        "num_minibatches",
        "update_epochs",
        "hidden",
        "cand_hidden",
    )
    for name in positive:
        v = getattr(args, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be a whole number >= 1, got {v!r}")
    counts = ("num_steps", "eval_every", "expert_labels", "expert_buffer", "expert_batch")
    for name in (*counts, "torch_threads", "numba_threads"):
        v = getattr(args, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name} must be a whole number >= 0, got {v!r}")
    if args.torch_threads < 1 or args.numba_threads < 1:
        raise ValueError("torch_threads and numba_threads must be >= 1")
    if not 0 <= args.seed or args.seed + args.num_envs > TRAIN_SEED_STOP:
        raise ValueError(
            f"seed must be in 0 ... {TRAIN_SEED_STOP - args.num_envs} with {args.num_envs} "
            f"lattices (training env seeds stay in 0:{TRAIN_SEED_STOP}), got {args.seed!r}"
        )
    ranges = {
        "learning_rate": (0.0, math.inf, False),
        "gamma": (0.0, 1.0, True),
        "gae_lambda": (0.0, 1.0, True),
        "clip_coef": (0.0, math.inf, False),
        "ent_coef": (0.0, math.inf, True),
        "vf_coef": (0.0, math.inf, True),
        "max_grad_norm": (0.0, math.inf, False),
        "target_kl": (0.0, math.inf, True),
        "expert_coef": (0.0, math.inf, True),
        "expert_temperature": (0.0, math.inf, True),
        "greedy_prior": (0.0, math.inf, True),
        "max_seconds": (0.0, math.inf, True),
    }
    for name, (lo, hi, closed) in ranges.items():
        v = getattr(args, name)
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        ok = ok and (lo <= v if closed else lo < v) and v <= hi
        if not ok:
            low = f">= {lo}" if closed else f"> {lo}"
            raise ValueError(f"{name} must be a finite number {low} and <= {hi}, got {v!r}")
    channels(args.field_channels)
    from shear_env.checks import check_output, check_output_dir

    check_output_dir(args.run_root, "run_root")  # a run directory can be made in it
    if args.save_model:
        from agents.policy_io import model_paths

        for path in model_paths(args.save_model):  # before the work, not after the training
            check_output(
                path, "save_model", force=args.force, create_parent=True, force_flag="--force true"
            )


def channels(text: str) -> tuple[int, ...]:
    """``"8,16"`` -> ``(8, 16)``, the field encoder's channels (each >= 1)."""
    try:
        ch = tuple(int(c) for c in str(text).split(","))
    except ValueError:
        ch = ()
    if not ch or min(ch) < 1:
        raise ValueError(f"field_channels must be comma-separated whole numbers >= 1, got {text!r}")
    return ch


def policy_kwargs(args: Any, env_kwargs: dict[str, Any], values: np.ndarray) -> dict[str, Any]:
    """The JSON-ready keywords ``build_policy`` rebuilds the network from."""
    import shear_env

    mode = env_kwargs.get("action_mode", "center_width")
    if mode not in ("center_width", "endpoints"):
        raise ValueError(f"action_mode must be 'center_width' or 'endpoints', got {mode!r}")
    actions = np.stack([shear_env.action_from_refresh(v, v, mode) for v in values])
    return {
        "arch": args.arch,
        "hidden": int(args.hidden),
        "cand_hidden": int(args.cand_hidden),
        "cand_activation": args.cand_activation,
        "greedy_prior": float(args.greedy_prior),
        "values": [float(v) for v in values],
        "actions": actions.astype(np.float32).tolist(),
        "action_mode": mode,
        "stress_penalty": float(env_kwargs.get("stress_penalty", 10.0)),
        "field_encoder": bool(args.field_encoder),
        "field_channels": list(channels(args.field_channels)),
        "periodic": env_kwargs.get("boundary", "periodic") == "periodic",
    }


# ---------------------------------------------------------------------------------------------
# Provenance and outputs.


def versions() -> dict[str, str]:
    """The versions of the packages a run depends on."""
    import gymnasium
    import numba
    import torch

    return {
        "python": platform.python_version(),
        "torch": str(torch.__version__),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "gymnasium": gymnasium.__version__,
    }


def save(stem: Path, agent: Any, env: Any, meta: dict[str, Any]) -> None:
    """``agents.save_policy`` of the agent's current parameters to ``stem.*``."""
    import agents

    agents.save_policy(
        str(stem),
        {k: v.detach().clone() for k, v in agent.state_dict().items()},
        KIND,
        agent.kwargs,
        env.observation_space,
        env.action_space,
        meta,
    )


def command_line(args: Any) -> str:
    """``python -m agents.ppo ...`` (paths as ``agents.policy_io.repo_path`` records them)."""
    from agents import _cli  # tyro: not needed to load a saved policy
    from agents.policy_io import command_from_argv

    return command_from_argv("agents.ppo", _cli.argv_of(args))


def hyperparams(args: Any) -> dict[str, Any]:
    """The arguments as recorded (``force`` left out, paths repo-relative)."""
    from agents.policy_io import repo_path

    hp = dataclasses.asdict(args)
    hp.pop("force")  # how existing outputs are treated, not what the run is
    for key in ("run_root", "save_model"):
        hp[key] = repo_path(hp[key]) if hp[key] else hp[key]
    return hp


def write_curve(path: Path, curve: list[dict[str, Any]]) -> None:
    """The learning curve as CSV (one row per evaluation, the union of the rows' keys)."""
    keys = list(dict.fromkeys(k for row in curve for k in row))
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(curve)


def run_config(
    args: Any,
    env_kwargs: dict[str, Any],
    kwargs: dict[str, Any],
    budget: int,
    batch: int,
    num_updates: int,
    evaluator: Any,
    n_parameters: int,
) -> dict[str, Any]:
    """The run's ``config.json`` as it starts (``finish_run`` adds the totals)."""
    return {
        "args": hyperparams(args),
        "env_id": args.env_id,
        "env_kwargs": env_kwargs,
        "policy_kwargs": kwargs,
        "budget": budget,
        "batch": batch,
        "minibatch": batch // args.num_minibatches,
        "num_updates": num_updates,
        "train_env_seeds": [args.seed, args.seed + args.num_envs],
        "eval_seeds": [evaluator.seeds[0], evaluator.seeds[-1] + 1],
        "eval_greedy_normalised_return": evaluator.greedy_norm,
        "n_parameters": n_parameters,
        "versions": versions(),
    }


def start_run(args: Any, command: str, config: dict[str, Any]) -> Path:
    """Make the run directory ``run_root/{env}__{exp}__{seed}__{time}`` and write its
    ``command.txt`` and ``config.json``."""
    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    run_dir = Path(args.run_root) / run_name
    run_dir.mkdir(parents=True, exist_ok=False)
    (run_dir / "command.txt").write_text(command + "\n")
    (run_dir / "config.json").write_text(json.dumps(config, indent=1) + "\n")
    return run_dir


def finish_run(
    run_dir: Path,
    args: Any,
    command: str,
    config: dict[str, Any],
    agent: Any,
    env: Any,
    evaluator: Any,
    curve: list[dict[str, Any]],
    best: dict[str, Any],
    totals: dict[str, float],
) -> None:
    """Save the final agent (``model_final.*``), then the best evaluated one (``model.*``, and
    ``args.save_model`` if set; ``best["state"]`` its parameters), and complete
    ``config.json``. ``totals``: ``env_steps``, ``train_s``, ``expert_s``, ``wall_s`` and
    ``cpu_s`` (the process's CPU time from the first update on, evaluations included)."""
    meta = {
        "env": {"id": args.env_id, "kwargs": config["env_kwargs"]},
        "hyperparams": hyperparams(args),
        "command": command,
        "train": {
            "run": run_dir.name,
            "env_steps": totals["env_steps"],
            "train_s": round(totals["train_s"], 1),
            "expert_s": round(totals["expert_s"], 1),
            "wall_s": round(totals["wall_s"], 1),
            "cpu_s": round(totals["cpu_s"], 1),
            "train_env_seeds": config["train_env_seeds"],
            "eval_seeds": config["eval_seeds"],
            "eval_greedy_normalised_return": evaluator.greedy_norm,
            "learning_curve": curve,
        },
    }
    meta["train"]["selected"] = "final"
    save(run_dir / "model_final", agent, env, meta)
    agent.load_state_dict(best.pop("state"))
    chosen = {k: best[k] for k in ("update", "env_steps", "normalised_return", "mean_return")}
    meta["train"]["selected"] = {"rule": "best normalised return on the eval seeds"} | chosen
    save(run_dir / "model", agent, env, meta)
    if args.save_model:
        stem = Path(args.save_model)
        stem.parent.mkdir(parents=True, exist_ok=True)
        save(stem, agent, env, meta)
        log.info("saved %s.safetensors + .json (model: the best on the eval seeds)", stem)
    config.update(
        env_steps=totals["env_steps"],
        train_s=round(totals["train_s"], 3),
        wall_s=round(totals["wall_s"], 1),
        cpu_s=round(totals["cpu_s"], 1),
        best=chosen,
    )
    (run_dir / "config.json").write_text(json.dumps(config, indent=1) + "\n")


# ---------------------------------------------------------------------------------------------
# Checkpoints: everything the loop carries from one update to the next, so that a resumed run
# continues bit for bit (the env is pickled with its lattices and its random streams).


def write_checkpoint(run_dir: Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``run_dir/checkpoint.pkl`` (atomically: a temporary file replaced)."""
    path = Path(run_dir) / CHECKPOINT
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as fh:
        pickle.dump(state, fh, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


def read_checkpoint(run_dir: str | Path) -> dict[str, Any]:
    """The checkpoint of an ``agents.ppo`` run directory. It is a pickle: only for run
    directories this machine wrote (a ValueError if there is none)."""
    path = Path(run_dir) / CHECKPOINT
    if not path.is_file():
        raise ValueError(f"resume needs an agents.ppo run directory with {CHECKPOINT}: {run_dir}")
    with path.open("rb") as fh:
        return pickle.load(fh)
