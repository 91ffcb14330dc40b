"""Single-file CleanRL-style PPO on the native ``ShearBand-v1`` vector env: read it top to bottom.

    python -m agents.ppo --lattice 16x16 --seed 0 --total-timesteps 2000000
    python -m agents.ppo --lattice 32x32 --expert-coef 1 --expert-buffer 20000
    python -m agents.ppo --lattice 16x16 --greedy-prior 50 --save-model STEM
    python -m agents.ppo --help

No wrappers between the trainer and the env: ``shear_env.v1.ShearBandV1VectorEnv`` with
``lookahead=True`` steps ``num_envs`` lattices in one numba call, and the policy reads its
``"state"`` vector (``shear_env.v1.STATE_FIELDS``: steps left, stress limit, stress, bulk
density, ``rho_init`` and the 21 look-ahead densities ``f(v_k)``), optionally with the field
through a small CNN. The action head is categorical over the 21 deterministic refreshes
``[v_k, v_k]``, ``v_k = k / 20``, mapped to the env's Box action by
``shear_env.action_from_refresh``; ``predict`` returns that Box action.

Two actors are offered (``--arch``): ``mlp``, an MLP over the state to 21 logits, and
``candidates`` (default), one small MLP shared by the 21 candidates that scores each from its
own look-ahead (``v_k``, ``f(v_k)``, its one-step reward, its slope) and a learned summary of
the whole state, so that the same weights judge every candidate; ``--greedy-prior B`` adds
``beta * g(v_k)`` (the one-step reward, ``beta`` learnable from ``B``) so that the untrained
policy plays greedy. ``--expert-coef c`` adds planner-guided training (DAgger-style expert
iteration): each rollout labels ``expert_labels`` of the visited states with the simulated
returns of all 21 candidates under the one-step rollout planner (``shear_env.reference``) and
adds ``c`` times the cross-entropy toward the planner's choice (or a softmax of its returns,
``--expert-temperature``) to PPO's loss, PPO's objective kept; ``--expert-buffer n`` trains it
on the last ``n`` labelled states (the aggregated data set) instead of the rollout's own.
``docs/rl.md`` gives what each of these measured.

Each run writes ``runs/agents/{env}__{exp}__{seed}__{time}/``: ``config.json`` (arguments,
versions, seeds), ``command.txt``, ``curve.csv`` (the learning curve on the fixed evaluation
seeds against env steps and wall time) and ``model.*`` (``agents.save_policy``; the best
evaluation after at least one update, and ``model_final.*``). ``--save-model STEM`` also writes
the best model to ``STEM.*`` (how ``agents/models/ShearBand-v1_*_greedyprior`` were made).
The network, its model-file kwargs and the expert term are ``agents.ppo_policy``;
``agents.load_policy`` calls its ``build_policy`` to rebuild a saved policy.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import json
import logging
import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.ppo_policy import (
    ACTIVATIONS,
    ARCHES,
    KIND,
    ActorCritic,
    ExpertBuffer,
    build_policy,
    expert_target,
)

ENV_ID_V1 = "ShearBand-v1"
TRAIN_SEED_STOP = 1000  # training lattices use env seeds 0 ... 999 (the standard tuning set)
log = logging.getLogger("agents.ppo")  # also when run as __main__


@dataclass
class Args:
    env_id: str = ENV_ID_V1
    """the Gymnasium id of the environment (only ShearBand-v1 has the look-ahead state)"""
    lattice: str = "16x16"
    """the lattice size Ly x Lx (sets the env's ly and lx; the budget is Ly steps)"""
    env_kwargs: list[str] = field(default_factory=list)
    """extra env keywords `key=value` (Python literals), e.g. `stochastic_refresh=0.1`"""
    exp_name: str = "ppo"
    """the experiment's name, part of the run directory's name"""
    seed: int = 0
    """seed of torch and numpy; training lattice i starts from env seed `seed + i`"""
    total_timesteps: int = 2_000_000
    """env steps to train for, over all lattices"""
    max_seconds: float = 0.0
    """stop after this much training wall time (evaluations excluded); 0: no limit"""
    num_envs: int = 256
    """lattices stepped together by the native vector env"""
    num_steps: int = 0
    """steps per lattice per rollout; 0: the budget (one whole episode per lattice)"""
    learning_rate: float = 1e-3
    """Adam's learning rate"""
    anneal_lr: bool = True
    """decay the learning rate linearly to 0 over total_timesteps"""
    gamma: float = 1.0
    """discount; 1: the objective is the undiscounted finite-horizon return"""
    gae_lambda: float = 0.95
    """lambda of generalised advantage estimation"""
    num_minibatches: int = 4
    """minibatches per epoch"""
    update_epochs: int = 2
    """epochs over each rollout"""
    norm_adv: bool = True
    """normalise advantages per minibatch"""
    clip_coef: float = 0.2
    """PPO's surrogate clipping coefficient"""
    clip_vloss: bool = False
    """clip the value loss as well"""
    ent_coef: float = 0.003
    """entropy bonus"""
    vf_coef: float = 0.5
    """value-loss coefficient"""
    max_grad_norm: float = 0.5
    """gradient clipping norm"""
    target_kl: float = 0.0
    """stop an update's epochs once the approximate KL exceeds this; 0: never"""
    arch: str = "candidates"
    """the actor: `candidates` (one MLP scores each refresh) or `mlp` (state -> 21 logits)"""
    hidden: int = 64
    """hidden units of the critic's and the state summary's layers (and of the mlp actor)"""
    cand_hidden: int = 32
    """hidden units of the candidates actor's per-candidate layers"""
    cand_activation: str = "relu"
    """their activation, `relu` or `tanh`"""
    greedy_prior: float = 0.0
    """> 0: the candidates actor adds beta * g(v_k) (the one-step reward) to its scores, beta
    learnable and starting here, so that the untrained policy's argmax is greedy's; 0: off"""
    field_encoder: bool = False
    """also read the field through a small CNN (mean, max and on-band pooling)"""
    field_channels: str = "8,16"
    """output channels of the field encoder's 3 x 3 convolutions, comma-separated"""
    expert_coef: float = 0.0
    """weight of the cross-entropy toward the planner's choice (0: plain PPO)"""
    expert_labels: int = 64
    """visited states labelled by the planner per rollout (a random subsample, spread evenly
    over the rollout's steps)"""
    expert_temperature: float = 0.0
    """the target: 0: the planner's choice (one-hot); > 0: softmax of the planner's simulated
    returns of all candidates over this temperature (ties share the probability)"""
    expert_buffer: int = 0
    """keep the last this many labelled states (DAgger's aggregated data set) and train the
    cross-entropy on samples of it; 0: on the current rollout's labels only"""
    expert_batch: int = 256
    """labelled states drawn from the buffer per minibatch (with expert_buffer > 0)"""
    eval_seeds: str = "10000:10064"
    """the fixed evaluation seeds A:B of the learning curve (default conditions)"""
    eval_every: int = 10
    """evaluate every this many updates (and at the start and the end); 0: only at the end"""
    torch_threads: int = 1
    """torch's CPU threads"""
    numba_threads: int = 1
    """numba's threads (the env's parallel steps and the planner)"""
    env_parallel: bool = False
    """step the lattices on numba's threads (False: serial env steps)"""
    run_root: str = "runs/agents"
    """where run directories are made"""
    save_model: str = ""
    """write the best model (on the evaluation seeds) to STEM.* via agents.save_policy (checked
    before the work: existing files need --force true)"""
    force: bool = False
    """overwrite an existing --save-model STEM.safetensors / STEM.json"""
    progress_bar: bool = True
    """show a progress bar"""


# ---------------------------------------------------------------------------------------------
# Argument checks (the command line is agents._cli's: tyro over Args, see main()).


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


def check_args(args: Args) -> None:
    """A ValueError naming the first bad argument and what is allowed."""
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
    _channels(args.field_channels)
    from shear_env.checks import check_output, check_output_dir

    check_output_dir(args.run_root, "run_root")  # a run directory can be made in it
    if args.save_model:
        from agents.policy_io import model_paths

        for path in model_paths(args.save_model):  # before the work, not after the training
            check_output(
                path, "save_model", force=args.force, create_parent=True, force_flag="--force true"
            )


def _channels(text: str) -> tuple[int, ...]:
    try:
        ch = tuple(int(c) for c in str(text).split(","))
    except ValueError:
        ch = ()
    if not ch or min(ch) < 1:
        raise ValueError(f"field_channels must be comma-separated whole numbers >= 1, got {text!r}")
    return ch


def policy_kwargs(args: Args, env_kwargs: dict[str, Any], values: np.ndarray) -> dict[str, Any]:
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
        "field_channels": list(_channels(args.field_channels)),
        "periodic": env_kwargs.get("boundary", "periodic") == "periodic",
    }


# ---------------------------------------------------------------------------------------------
# The environment as the trainer sees it: indices of refreshes in, arrays out.


class NativeEnv:
    """``ShearBandV1VectorEnv`` (look-ahead state) stepped with refresh indices ``k``."""

    def __init__(self, num_envs: int, env_kwargs: dict[str, Any], parallel: bool) -> None:
        from gymnasium.vector import AutoresetMode

        from shear_env import v1

        self.env = v1.ShearBandV1VectorEnv(
            num_envs,
            autoreset_mode=AutoresetMode.SAME_STEP,
            parallel=parallel,
            **{**env_kwargs, "lookahead": True},
        )
        self.num_envs = num_envs
        self.values = np.asarray(v1.LOOKAHEAD_VALUES, np.float64)
        mode = env_kwargs.get("action_mode", "center_width")
        import shear_env

        self.table = np.stack([shear_env.action_from_refresh(v, v, mode) for v in self.values])
        self.budget = int(self.env.budget)
        self.observation_space = self.env.single_observation_space
        self.action_space = self.env.single_action_space
        self._planner = None

    def reset(self, seeds: list[int], options: dict | None = None) -> dict[str, np.ndarray]:
        obs, _ = self.env.reset(seed=list(seeds), options=options)
        return obs

    def step(self, k: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        obs, r, term, trunc, _ = self.env.step(self.table[k])
        return obs, np.asarray(r, np.float64), np.asarray(term | trunc)

    def expert(self, idx: np.ndarray) -> np.ndarray:
        """The planner's simulated return of every candidate, ``(len(idx), K)``
        (``shear_env.reference.Planner``: each refresh ``[v_k, v_k]`` followed by greedy to
        the end of the budget, simulated exactly), for lattices ``idx`` in their current
        state."""
        from shear_env import reference

        if self._planner is None:
            self._planner = reference.Planner(values=self.values)
        return self._planner.values_of(subset_view(self.env, idx))[1]


def subset_view(env: Any, idx: np.ndarray):
    """``shear_env.reference.EnvView`` of lattices ``idx`` of a v1 vector env (copies)."""
    from core.batch import BatchState
    from shear_env import reference

    view = reference.env_view(env)
    s = view.state
    sub = BatchState(s.config, len(idx))
    for name in ("fields", "bands", "prevs", "costs", "totals", "ts", "hams"):
        getattr(sub, name)[:] = getattr(s, name)[idx]
    return dataclasses.replace(
        view,
        state=sub,
        limits=view.limits[idx],
        rho_inits=view.rho_inits[idx],
        steps_left=view.steps_left[idx],
    )


def make_env(num_envs: int, env_kwargs: dict[str, Any], parallel: bool = False) -> NativeEnv:
    return NativeEnv(num_envs, env_kwargs, parallel)


# ---------------------------------------------------------------------------------------------
# Evaluation on fixed seeds (the learning curve): deterministic episodes, normalised return.


class Evaluator:
    """Plays the deterministic policy on fixed seeds (default conditions) and scores it with
    ``shear_env.reference.summarise`` against the noop, greedy and planner returns on the same
    seeds (computed once by ``shear_env.reference.run_episodes``)."""

    def __init__(self, seeds: range, env_kwargs: dict[str, Any]) -> None:
        from shear_env import reference

        self.seeds = list(seeds)
        self.env = make_env(len(self.seeds), env_kwargs)
        bench = reference.Bench(ENV_ID_V1, dict(env_kwargs))
        self.refs = {
            name: reference.run_episodes(bench, reference.build_policy(name, {}), self.seeds)
            for name in ("noop", "greedy", "planner")
        }
        self.greedy_norm = self.summary(self.refs["greedy"])["normalised"]

    def summary(self, res: dict[str, np.ndarray]) -> dict[str, float]:
        from shear_env import reference

        s = reference.summarise({**self.refs, "agent": res})["policies"]["agent"]
        return {k: (v["mean"] if isinstance(v, dict) else v) for k, v in s.items()}

    @torch.no_grad()
    def __call__(self, agent: ActorCritic) -> dict[str, float]:
        obs = self.env.reset(self.seeds)
        total = np.zeros(len(self.seeds))
        for _ in range(self.env.budget):
            logits = agent(*_obs_tensors(obs, agent.encoder is not None))
            obs, r, _ = self.env.step(logits.argmax(dim=1).numpy())
            total += r
        s = self.summary({"return": total, "upper_bound": self.refs["noop"]["upper_bound"]})
        greedy, plan = self.refs["greedy"]["return"], self.refs["planner"]["return"]
        return {
            "mean_return": float(total.mean()),
            "normalised_return": s["normalised"],
            "vs_greedy": float((total - greedy).mean()),
            "gap_fraction": float((total - greedy).mean() / (plan - greedy).mean()),
        }


def _obs_tensors(obs: dict[str, np.ndarray], with_field: bool):
    st = torch.from_numpy(np.ascontiguousarray(obs["state"], np.float32))
    fld = torch.from_numpy(np.ascontiguousarray(obs["field"], np.float32)) if with_field else None
    return st, fld


# ---------------------------------------------------------------------------------------------
# The run.


def _versions() -> dict[str, str]:
    import gymnasium
    import numba

    return {
        "python": platform.python_version(),
        "torch": str(torch.__version__),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "gymnasium": gymnasium.__version__,
    }


def _save(stem: Path, agent: ActorCritic, env: NativeEnv, meta: dict[str, Any]) -> None:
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


def train(args: Args) -> Path:
    """Train one agent; returns the run directory."""
    import numba

    check_args(args)
    ly, lx = parse_lattice(args.lattice)
    env_kwargs = {**parse_env_kwargs(args.env_kwargs), "ly": ly, "lx": lx, "lookahead": True}

    # Seeding: torch's generator (sampling, initialisation), numpy's (minibatches, which states
    # the planner labels), deterministic torch kernels; training lattice i from env seed
    # seed + i (its stream continues across episodes), the evaluation seeds every time.
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(args.torch_threads)
    numba.set_num_threads(args.numba_threads)

    env = make_env(args.num_envs, env_kwargs, args.env_parallel)
    n, t_roll = args.num_envs, args.num_steps or env.budget
    batch = n * t_roll
    if batch % args.num_minibatches:
        raise ValueError(
            f"num_envs * num_steps = {batch} must be divisible by num_minibatches "
            f"({args.num_minibatches})"
        )
    minibatch = batch // args.num_minibatches
    num_updates = max(1, args.total_timesteps // batch)
    want_field = args.field_encoder
    kwargs = policy_kwargs(args, env_kwargs, env.values)
    fshape = env.observation_space["field"].shape
    agent = build_policy(kwargs, env.observation_space, env.action_space)
    agent.train()
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5, foreach=True)
    evaluator = Evaluator(parse_seeds(args.eval_seeds), env_kwargs)

    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    run_dir = Path(args.run_root) / run_name
    run_dir.mkdir(parents=True, exist_ok=False)
    log.info("run directory %s", run_dir)
    command = command_line(args)
    config = {
        "args": _hyperparams(args),
        "env_id": args.env_id,
        "env_kwargs": env_kwargs,
        "policy_kwargs": kwargs,
        "budget": env.budget,
        "batch": batch,
        "minibatch": minibatch,
        "num_updates": num_updates,
        "train_env_seeds": [args.seed, args.seed + n],
        "eval_seeds": [evaluator.seeds[0], evaluator.seeds[-1] + 1],
        "eval_greedy_normalised_return": evaluator.greedy_norm,
        "n_parameters": int(sum(p.numel() for p in agent.parameters())),
        "versions": _versions(),
    }
    (run_dir / "command.txt").write_text(command + "\n")
    (run_dir / "config.json").write_text(json.dumps(config, indent=1) + "\n")

    s_buf = torch.zeros((t_roll, n, env.observation_space["state"].shape[0]))
    f_buf = torch.zeros((t_roll, n, *fshape)) if want_field else None
    a_buf = torch.zeros((t_roll, n), dtype=torch.long)
    logp_buf = torch.zeros((t_roll, n))
    r_buf = torch.zeros((t_roll, n))
    d_buf = torch.zeros((t_roll, n))
    v_buf = torch.zeros((t_roll, n))
    use_expert = args.expert_coef > 0 and args.expert_labels > 0
    # the planner labels the same number of lattices at every step of a rollout
    n_lab = min(n, -(-args.expert_labels // t_roll)) if use_expert else 0
    tgt_buf = torch.zeros((t_roll, n, env.values.size) if use_expert else (0,))
    lab_buf = torch.zeros((t_roll, n), dtype=torch.bool)
    regret: list[float] = []  # planner return lost by the policy's argmax on labelled states
    buffer = None
    if use_expert and args.expert_buffer > 0:
        fs = tuple(fshape) if want_field else None
        buffer = ExpertBuffer(args.expert_buffer, s_buf.shape[2], fs, env.values.size)

    curve: list[dict[str, float]] = []
    best = {"normalised_return": -math.inf}
    train_s = expert_s = 0.0
    steps = 0
    ep_returns: list[float] = []
    ep_acc = np.zeros(n)

    def evaluate(update: int) -> None:
        agent.eval()
        row = {"update": update, "env_steps": steps, "train_s": round(train_s, 3)}
        row |= {"expert_s": round(expert_s, 3)} | evaluator(agent)
        row["train_mean_return"] = float(np.mean(ep_returns[-n:])) if ep_returns else None
        curve.append(row)
        log.info(
            "update %d (%d env steps, %.1f s): normalised return %.4f on the eval seeds",
            update, steps, train_s, row["normalised_return"],
        )  # fmt: skip
        agent.train()
        if update > 0 and row["normalised_return"] > best["normalised_return"]:
            best.update(row, state={k: v.clone() for k, v in agent.state_dict().items()})

    bar = None
    if args.progress_bar:
        from tqdm.auto import tqdm

        bar = tqdm(total=num_updates * batch, unit="step", dynamic_ncols=True)
    evaluate(0)
    obs = env.reset([args.seed + i for i in range(n)])
    t_start = time.perf_counter()
    for update in range(1, num_updates + 1):
        t0 = time.perf_counter()
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = args.learning_rate * (
                1.0 - (update - 1) / num_updates
            )
        if use_expert:
            lab_buf.fill_(False)
            regret.clear()
        agent.eval()
        for t in range(t_roll):
            st, fld = _obs_tensors(obs, want_field)
            s_buf[t] = st
            if want_field:
                f_buf[t] = fld
            with torch.no_grad():
                logits, value = agent.logits_value(st, fld)
            if use_expert:
                te = time.perf_counter()
                idx = np.sort(rng.choice(n, size=n_lab, replace=False))
                q = env.expert(idx)
                tgt_buf[t, idx] = expert_target(q, args.expert_temperature)
                lab_buf[t, idx] = True
                mine = logits[idx].argmax(dim=1).numpy()
                regret.append(float((q.max(axis=1) - q[np.arange(idx.size), mine]).mean()))
                expert_s += time.perf_counter() - te
            with torch.no_grad():
                logp_all = torch.log_softmax(logits, dim=1)
                action = torch.multinomial(logp_all.exp(), 1).squeeze(1)
            a_buf[t], v_buf[t] = action, value
            logp_buf[t] = logp_all.gather(1, action[:, None]).squeeze(1)
            obs, r, done = env.step(action.numpy())
            r_buf[t] = torch.from_numpy(r.astype(np.float32))
            d_buf[t] = torch.from_numpy(done.astype(np.float32))
            ep_acc += r
            if done.any():
                ep_returns.extend(ep_acc[done].tolist())
                ep_acc[done] = 0.0
        steps += batch

        # Generalised advantage estimation (a done step does not bootstrap: finite horizon).
        with torch.no_grad():
            next_value = agent.logits_value(*_obs_tensors(obs, want_field))[1]
            adv = torch.zeros_like(r_buf)
            last = torch.zeros(n)
            for t in reversed(range(t_roll)):
                nxt = next_value if t == t_roll - 1 else v_buf[t + 1]
                live = 1.0 - d_buf[t]
                delta = r_buf[t] + args.gamma * nxt * live - v_buf[t]
                last = delta + args.gamma * args.gae_lambda * live * last
                adv[t] = last
            ret = adv + v_buf

        agent.train()
        b_s = s_buf.reshape(batch, -1)
        b_f = f_buf.reshape(batch, *fshape) if want_field else None
        b_a, b_logp = a_buf.reshape(-1), logp_buf.reshape(-1)
        b_adv, b_ret, b_v = adv.reshape(-1), ret.reshape(-1), v_buf.reshape(-1)
        b_lab = lab_buf.reshape(-1)
        b_tgt = tgt_buf.reshape(batch, -1) if use_expert else None
        if buffer is not None:
            buffer.push(b_s[b_lab], None if b_f is None else b_f[b_lab], b_tgt[b_lab])
        stats: dict[str, float] = {}
        for _epoch in range(args.update_epochs):
            perm = torch.from_numpy(rng.permutation(batch))
            kl_stop = False
            for start in range(0, batch, minibatch):
                mb = perm[start : start + minibatch]
                logits, value = agent.logits_value(b_s[mb], None if b_f is None else b_f[mb])
                logp_all = torch.log_softmax(logits, dim=1)
                logp = logp_all.gather(1, b_a[mb][:, None]).squeeze(1)
                ratio = (logp - b_logp[mb]).exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1.0) - (logp - b_logp[mb])).mean()
                mb_adv = b_adv[mb]
                if args.norm_adv and mb_adv.numel() > 1:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                pg = torch.max(
                    -mb_adv * ratio,
                    -mb_adv * ratio.clamp(1.0 - args.clip_coef, 1.0 + args.clip_coef),
                ).mean()
                if args.clip_vloss:
                    v_clip = b_v[mb] + (value - b_v[mb]).clamp(-args.clip_coef, args.clip_coef)
                    v_loss = (
                        0.5 * torch.max((value - b_ret[mb]) ** 2, (v_clip - b_ret[mb]) ** 2).mean()
                    )
                else:
                    v_loss = 0.5 * ((value - b_ret[mb]) ** 2).mean()
                entropy = -(logp_all.exp() * logp_all).sum(dim=1).mean()
                loss = pg + args.vf_coef * v_loss - args.ent_coef * entropy
                ce = torch.zeros(())
                if buffer is not None:
                    e_s, e_f, e_t = buffer.sample(rng, args.expert_batch)
                    logq = torch.log_softmax(agent(e_s, e_f), dim=1)
                    ce = -(e_t * logq).sum(dim=1).mean()
                    loss = loss + args.expert_coef * ce
                elif use_expert:
                    have = b_lab[mb]
                    if have.any():
                        logq = torch.log_softmax(logits[have], dim=1)
                        ce = -(b_tgt[mb][have] * logq).sum(dim=1).mean()
                        loss = loss + args.expert_coef * ce
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
                stats = {
                    "pg_loss": float(pg.detach()),
                    "v_loss": float(v_loss.detach()),
                    "entropy": float(entropy.detach()),
                    "approx_kl": float(approx_kl),
                    "expert_ce": float(ce.detach()),
                    "planner_regret": float(np.mean(regret)) if regret else None,
                }
                if args.target_kl > 0 and approx_kl > args.target_kl:
                    kl_stop = True
                    break
            if kl_stop:
                break
        train_s += time.perf_counter() - t0
        if bar is not None:
            bar.update(batch)
            if ep_returns:
                bar.set_postfix(
                    ret=f"{np.mean(ep_returns[-n:]):.3f}", ent=f"{stats['entropy']:.2f}"
                )
        last_update = update == num_updates or (args.max_seconds and train_s >= args.max_seconds)
        if last_update or (args.eval_every and update % args.eval_every == 0):
            evaluate(update)
            curve[-1] |= stats
            _write_curve(run_dir / "curve.csv", curve)
        if last_update:
            break
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t_start

    meta = {
        "env": {"id": args.env_id, "kwargs": env_kwargs},
        "hyperparams": _hyperparams(args),
        "command": command,
        "train": {
            "run": run_dir.name,
            "env_steps": steps,
            "train_s": round(train_s, 1),
            "expert_s": round(expert_s, 1),
            "wall_s": round(wall, 1),
            "train_env_seeds": config["train_env_seeds"],
            "eval_seeds": config["eval_seeds"],
            "eval_greedy_normalised_return": evaluator.greedy_norm,
            "learning_curve": curve,
        },
    }
    meta["train"]["selected"] = "final"
    _save(run_dir / "model_final", agent, env, meta)
    agent.load_state_dict(best.pop("state"))
    chosen = {k: best[k] for k in ("update", "env_steps", "normalised_return", "mean_return")}
    meta["train"]["selected"] = {"rule": "best normalised return on the eval seeds"} | chosen
    _save(run_dir / "model", agent, env, meta)
    if args.save_model:
        stem = Path(args.save_model)
        stem.parent.mkdir(parents=True, exist_ok=True)
        _save(stem, agent, env, meta)
        log.info("saved %s.safetensors + .json (model: the best on the eval seeds)", stem)
    config.update(env_steps=steps, train_s=round(train_s, 3), wall_s=round(wall, 1), best=chosen)
    (run_dir / "config.json").write_text(json.dumps(config, indent=1) + "\n")
    return run_dir


def command_line(args: Args) -> str:
    """``python -m agents.ppo ...`` (paths as ``agents.policy_io.repo_path`` records them)."""
    from agents import _cli  # tyro: not needed to load a saved policy
    from agents.policy_io import command_from_argv

    return command_from_argv("agents.ppo", _cli.argv_of(args))


def _hyperparams(args: Args) -> dict[str, Any]:
    from agents.policy_io import repo_path

    hp = dataclasses.asdict(args)
    hp.pop("force")  # how existing outputs are treated, not what the run is
    for key in ("run_root", "save_model"):
        hp[key] = repo_path(hp[key]) if hp[key] else hp[key]
    return hp


def _write_curve(path: Path, curve: list[dict[str, Any]]) -> None:
    keys = list(dict.fromkeys(k for row in curve for k in row))
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(curve)


def main(argv: list[str] | None = None) -> None:
    from agents import _cli

    _cli.main(Args, train, argv, "agents.ppo", __doc__)


if __name__ == "__main__":
    main()
