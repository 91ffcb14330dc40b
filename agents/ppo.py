"""Single-file CleanRL-style PPO on the native ``ShearBand-v1`` vector env: read it top to bottom.

    python -m agents.ppo --lattice 16x16 --seed 0 --total-timesteps 2000000
    python -m agents.ppo --lattice 32x32 --expert-coef 1 --expert-buffer 20000
    python -m agents.ppo --lattice 16x16 --greedy-prior 50 --save-model STEM
    python -m agents.ppo --resume runs/agents/RUN_DIR   # continue an interrupted run
    python -m agents.ppo --help

The file has four parts: the arguments (``Args``), the env as the trainer sees it
(``NativeEnv``), the evaluator of the learning curve (``Evaluator``) and the training loop
(``train``). No wrappers between the trainer and the env: ``shear_env.v1.ShearBandV1VectorEnv``
with ``lookahead=True`` steps ``num_envs`` lattices in one numba call, and the policy reads its
``"state"`` vector (``shear_env.v1.STATE_FIELDS``: steps left, stress limit, stress, bulk
density, ``rho_init`` and the 21 look-ahead densities ``f(v_k)``), optionally with the field
through a small CNN. The action head is categorical over the 21 deterministic refreshes
``[v_k, v_k]``, ``v_k = k / 20``, mapped to the env's Box action by
``shear_env.action_from_refresh``; ``predict`` returns that Box action. An episode lasts the
env's budget (``shear_env.v1.default_budget``: ``ceil(3 Ly / 4)`` steps, 12 on 16 x 16), and
one rollout is one episode per lattice unless ``--num-steps`` says otherwise.

Two actors are offered (``--arch``): ``mlp``, an MLP over the state to 21 logits, and
``candidates`` (default), one small MLP shared by the 21 candidates that scores each from its
own look-ahead (``v_k``, ``f(v_k)``, its one-step reward, its slope) and a learned summary of
the whole state, so that the same weights judge every candidate; ``--greedy-prior B`` adds
``beta * g(v_k)`` (the one-step reward, ``beta`` learnable from ``B``) so that the untrained
policy plays greedy. ``--expert-coef c`` adds planner-guided training (DAgger-style expert
iteration, ``agents.expert``): the planner's labels of visited states and ``c`` times a
cross-entropy toward its choice added to PPO's loss. ``docs/rl.md`` gives what each of these
measured.

Each run writes ``runs/agents/{env}__{exp}__{seed}__{time}/``: ``config.json`` (arguments,
versions, seeds), ``command.txt``, ``curve.csv`` (the learning curve on the fixed evaluation
seeds against env steps, training, wall and CPU time), ``checkpoint.pkl`` (after every
evaluation: what ``--resume RUN_DIR`` continues from, bit for bit; a pickle, for this machine
only) and ``model.*`` (``agents.save_policy``; the best evaluation after at least one update,
and ``model_final.*``). ``--save-model STEM`` also writes the best model to ``STEM.*`` (how
``agents/models/ShearBand-v1_*`` were made). The network and its model-file kwargs are
``agents.ppo_policy`` (``agents.load_policy`` calls its ``build_policy`` to rebuild a saved
policy); the argument checks, provenance and checkpoints are ``agents.ppo_run``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pickle
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

# re-exported here (agents.ppo.expert_target, agents.ppo.check_args, ...): the expert term's
# and the run's helpers, and the network
from agents.expert import (  # noqa: F401
    ExpertBuffer,
    ExpertGuide,
    expert_target,
    planner_values,
    subset_view,
)
from agents.ppo_policy import ActorCritic, build_policy
from agents.ppo_run import (  # noqa: F401
    TRAIN_SEED_STOP,
    channels,
    check_args,
    command_line,
    finish_run,
    hyperparams,
    parse_env_kwargs,
    parse_lattice,
    parse_seeds,
    policy_kwargs,
    read_checkpoint,
    run_config,
    save,
    start_run,
    write_checkpoint,
    write_curve,
)
from shear_env import ENV_ID_V1

_channels, _save, _hyperparams, _write_curve = channels, save, hyperparams, write_curve  # old
log = logging.getLogger("agents.ppo")  # also when run as __main__


@dataclass
class Args:
    env_id: str = ENV_ID_V1
    """the Gymnasium id of the environment (only ShearBand-v1 has the look-ahead state)"""
    lattice: str = "16x16"
    """the lattice size Ly x Lx (sets the env's ly and lx; the budget is ceil(3 Ly / 4) steps)"""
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
# The environment as the trainer sees it: indices of refreshes in, arrays out.


class NativeEnv:
    """``ShearBandV1VectorEnv`` (look-ahead state) stepped with refresh indices ``k``."""

    def __init__(self, num_envs: int, env_kwargs: dict[str, Any], parallel: bool) -> None:
        from gymnasium.vector import AutoresetMode

        import shear_env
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
        self.table = np.stack([shear_env.action_from_refresh(v, v, mode) for v in self.values])
        self.budget = int(self.env.budget)
        self.observation_space = self.env.single_observation_space
        self.action_space = self.env.single_action_space

    def reset(self, seeds: list[int], options: dict | None = None) -> dict[str, np.ndarray]:
        obs, _ = self.env.reset(seed=list(seeds), options=options)
        return obs

    def step(self, k: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        obs, r, term, trunc, _ = self.env.step(self.table[k])
        return obs, np.asarray(r, np.float64), np.asarray(term | trunc)

    def expert(self, idx: np.ndarray) -> np.ndarray:
        """The planner's simulated return of every candidate for lattices ``idx``,
        ``(len(idx), K)`` (``agents.expert.planner_values``)."""
        return planner_values(self, idx)


def make_env(num_envs: int, env_kwargs: dict[str, Any], parallel: bool = False) -> NativeEnv:
    return NativeEnv(num_envs, env_kwargs, parallel)


def _obs_tensors(obs: dict[str, np.ndarray], with_field: bool):
    st = torch.from_numpy(np.ascontiguousarray(obs["state"], np.float32))
    fld = torch.from_numpy(np.ascontiguousarray(obs["field"], np.float32)) if with_field else None
    return st, fld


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
        # the per-episode statistics' means (a dict without "mean", such as "compute", is not one)
        return {k: v["mean"] if isinstance(v, dict) else v for k, v in s.items()
                if not isinstance(v, dict) or "mean" in v}  # fmt: skip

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


# ---------------------------------------------------------------------------------------------
# The run.


def train(args: Args, checkpoint: dict[str, Any] | None = None) -> Path:
    """Train one agent; returns the run directory. ``checkpoint`` (``resume``'s): continue
    that run from the state it saved."""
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

    command = command_line(args)
    n_par = int(sum(p.numel() for p in agent.parameters()))
    config = run_config(args, env_kwargs, kwargs, env.budget, batch, num_updates, evaluator, n_par)
    if checkpoint is None:
        run_dir = start_run(args, command, config)
    else:
        run_dir = Path(checkpoint["run_dir"])
    log.info("run directory %s", run_dir)

    s_buf = torch.zeros((t_roll, n, env.observation_space["state"].shape[0]))
    f_buf = torch.zeros((t_roll, n, *fshape)) if want_field else None
    a_buf = torch.zeros((t_roll, n), dtype=torch.long)
    logp_buf = torch.zeros((t_roll, n))
    r_buf = torch.zeros((t_roll, n))
    d_buf = torch.zeros((t_roll, n))
    v_buf = torch.zeros((t_roll, n))
    fs = tuple(fshape) if want_field else None
    guide = ExpertGuide(args, t_roll, n, s_buf.shape[2], fs, env.values.size)

    curve: list[dict[str, float]] = []
    best: dict[str, Any] = {"normalised_return": -math.inf}
    train_s = wall_before = cpu_before = 0.0  # wall and CPU time of earlier sessions (resume)
    steps = first = 0
    ep_returns: list[float] = []
    ep_acc = np.zeros(n)

    def evaluate(update: int) -> None:
        agent.eval()
        row = {"update": update, "env_steps": steps, "train_s": round(train_s, 3)}
        row["wall_s"] = round(wall_before + (time.perf_counter() - t_start if update else 0), 3)
        row["cpu_s"] = round(cpu_before + (time.process_time() - c_start if update else 0), 3)
        row |= {"expert_s": round(guide.seconds, 3)} | evaluator(agent)
        row["train_mean_return"] = float(np.mean(ep_returns[-n:])) if ep_returns else None
        curve.append(row)
        log.info(
            "update %d (%d env steps, %.1f s): normalised return %.4f on the eval seeds",
            update, steps, train_s, row["normalised_return"],
        )  # fmt: skip
        agent.train()
        if update > 0 and row["normalised_return"] > best["normalised_return"]:
            best.update(row, state={k: v.clone() for k, v in agent.state_dict().items()})

    if checkpoint is None:
        evaluate(0)
        obs = env.reset([args.seed + i for i in range(n)])
    else:  # everything the loop carries across updates, as write_checkpoint saved it
        c = checkpoint
        agent.load_state_dict(c["agent"])
        optimizer.load_state_dict(c["optimizer"])
        torch.set_rng_state(c["torch_rng"])
        rng.bit_generator.state = c["numpy_rng"]
        env.env, obs, guide = pickle.loads(c["env"]), c["obs"], c["guide"]
        curve, best, ep_returns, ep_acc = c["curve"], c["best"], c["ep_returns"], c["ep_acc"]
        steps, train_s, wall_before, first = c["steps"], c["train_s"], c["wall_s"], c["update"]
        cpu_before = c.get("cpu_s", 0.0)
        log.info("resumed after update %d (%d env steps)", first, steps)

    def save_checkpoint(update: int) -> None:
        write_checkpoint(run_dir, {
            "run_dir": str(run_dir), "args": dataclasses.asdict(args),
            "update": update, "steps": steps, "train_s": train_s,
            "wall_s": wall_before + time.perf_counter() - t_start,
            "cpu_s": cpu_before + time.process_time() - c_start, "curve": curve, "best": best,
            "ep_returns": ep_returns[-n:], "ep_acc": ep_acc, "obs": obs,
            "env": pickle.dumps(env.env), "guide": guide, "agent": agent.state_dict(),
            "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
            "numpy_rng": rng.bit_generator.state,
        })  # fmt: skip

    bar = None
    if args.progress_bar:
        from tqdm.auto import tqdm

        bar = tqdm(total=num_updates * batch, initial=steps, unit="step", dynamic_ncols=True)
    t_start, c_start = time.perf_counter(), time.process_time()
    for update in range(first + 1, num_updates + 1):
        t0 = time.perf_counter()
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = args.learning_rate * (
                1.0 - (update - 1) / num_updates
            )
        guide.start_rollout()
        agent.eval()
        for t in range(t_roll):
            st, fld = _obs_tensors(obs, want_field)
            s_buf[t] = st
            if want_field:
                f_buf[t] = fld
            with torch.no_grad():
                logits, value = agent.logits_value(st, fld)
            guide.label(t, env, logits, rng)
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

        # The PPO update: clipped surrogate, value loss, entropy bonus (and the expert term).
        agent.train()
        b_s = s_buf.reshape(batch, -1)
        b_f = f_buf.reshape(batch, *fshape) if want_field else None
        b_a, b_logp = a_buf.reshape(-1), logp_buf.reshape(-1)
        b_adv, b_ret, b_v = adv.reshape(-1), ret.reshape(-1), v_buf.reshape(-1)
        guide.end_rollout(b_s, b_f)
        stats: dict[str, float | None] = {}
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
                ce = guide.cross_entropy(agent, mb, logits, rng)
                if ce is not None:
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
                    "expert_ce": 0.0 if ce is None else float(ce.detach()),
                    "planner_regret": guide.mean_regret(),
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
            write_curve(run_dir / "curve.csv", curve)
            save_checkpoint(update)
        if last_update:
            break
    if bar is not None:
        bar.close()
    wall = wall_before + time.perf_counter() - t_start
    cpu = cpu_before + time.process_time() - c_start

    totals = {"env_steps": steps, "train_s": train_s, "expert_s": guide.seconds, "wall_s": wall}
    totals["cpu_s"] = cpu
    finish_run(run_dir, args, command, config, agent, env, evaluator, curve, best, totals)
    return run_dir


def resume(run_dir: str | Path) -> Path:
    """Continue an interrupted run from its last checkpoint (its arguments as recorded), to
    the same parameters as the uninterrupted run; returns the run directory."""
    ckpt = read_checkpoint(run_dir)
    ckpt["run_dir"] = str(run_dir)
    return train(Args(**ckpt["args"]), ckpt)


def main(argv: list[str] | None = None) -> None:
    from agents import _cli

    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--resume"]:
        from shear_env.logs import configure_logging

        if len(argv) != 2:
            _cli.usage_error("agents.ppo", "--resume takes one run directory and nothing else")
        configure_logging()
        try:
            print(resume(argv[1]))
        except ValueError as e:
            _cli.usage_error("agents.ppo", str(e))
        return
    doc = __doc__.strip().splitlines()[0] + " (--resume RUN_DIR: continue an interrupted run)"
    _cli.main(Args, train, argv, "agents.ppo", doc)


if __name__ == "__main__":
    main()
