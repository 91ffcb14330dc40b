"""``shearband rollout``: a paper-faithful ensemble run with its figures, durable with
``--checkpoint-every`` and continued with ``--resume DIR``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shlex
import time
import typing
from pathlib import Path

import numpy as np

from core import __version__
from core.config import CHOICES, MAX_STEPS, ModelConfig, count_arg
from core.ensemble import (
    MAX_SAMPLES,
    MAX_SEED,
    OBSERVABLES,
    atomic_write_text,
    check_checkpoint_every,
    check_horizon,
    checkpoint_progress,
    load_result,
    open_regular,
    output_lock,
    plan_ensemble,
    plan_seconds,
    prepare_run,
    read_checkpoint_meta,
    read_text_file,
    resume_ensemble,
    run_ensemble,
)
from core.ensemble.estimate import about, rate_text, run_seconds
from shearband.cli import path_arg

ROLLOUT_OBSERVABLES = (
    "avrho",
    "band_density",
    "hamming",
    "hamming_hist",
    "width",
    "activity",
    "snapshots",
)

HIER_OBSERVABLES = ("avrho", "band_density", "hamming", "hamming_hist")

CHECKPOINT = "checkpoint.npz"

#: The entries of config.json (and of a checkpoint's ``info``) that say which run it is.
RUN_KEYS = ("config", "steps", "samples", "seed", "observables")


def _rollout(args: argparse.Namespace) -> int:
    if args.resume is not None:
        return _resume(args)
    # validate everything before anything is written
    config = config_from_args(args)
    steps = args.steps if args.steps is not None else 1000 * config.ly
    default_obs = HIER_OBSERVABLES if config.lattice == "hierarchical" else ROLLOUT_OBSERVABLES
    obs = tuple(args.observables) if args.observables else default_obs
    snap_times = sorted({0, steps // 100, steps // 10, steps}) if "snapshots" in obs else None
    plan = plan_ensemble(config, steps, args.samples, args.seed, obs, snapshot_times=snap_times)
    threads, batch_size = prepare_run(plan, threads=args.threads)
    every = check_checkpoint_every(args.checkpoint_every)
    cores = threads or _max_threads()
    seconds = plan_seconds(plan, cores)
    size = (
        f"{plan.samples} samples x {plan.steps} steps of {config.ly} x {config.lx} = "
        f"{plan.samples * plan.steps * config.n_elements:.3g} site-steps"
    )
    print(
        f"estimate: {size}: {about(seconds)} on {cores} core(s) ({rate_text()})",
        flush=True,
    )
    check_horizon(
        seconds,
        f"this run ({size} on {cores} core(s))",
        args.force,
        "reduce --steps, --samples, --lx or --ly (--force also replaces what --out holds)",
    )
    command = shlex.join(["shearband", *args.argv])
    info = {
        "config": config.to_dict(),
        "steps": steps,
        "samples": args.samples,
        "seed": args.seed,
        "observables": list(obs),
        "version": __version__,
        "command": command,
        "checkpoint_every": every,
        "plots": not args.no_plots,
    }
    out = Path(args.out)
    with output_lock(out, command):
        ckpt = out / CHECKPOINT
        if os.path.lexists(ckpt) and not args.force:
            open_regular(ckpt, "checkpoint").close()  # a FIFO is named, never read
            raise ValueError(
                f"{ckpt} holds an interrupted run ({_progress_text(ckpt)}); "
                f"`shearband rollout --resume {out}` continues it, --force discards it and "
                f"starts this run afresh"
            )
        if (out / "result.npz").exists() and not args.force:
            raise ValueError(
                f"{out}/result.npz exists; pass --force to overwrite or choose another --out"
            )
        # --force: the folder describes this run only, from now on
        ckpt.unlink(missing_ok=True)
        (out / "result.npz").unlink(missing_ok=True)
        atomic_write_text(out / "config.json", json.dumps(info, indent=2) + "\n")
        t0 = time.perf_counter()
        result = run_ensemble(
            config,
            steps,
            args.samples,
            args.seed,
            observables=obs,
            snapshot_times=snap_times,
            threads=threads,
            batch_size=batch_size,
            progress=not args.quiet,
            command=command,
            checkpoint=ckpt if every is not None else None,
            checkpoint_every=every,
            checkpoint_info=info,
        )
        return _finish(out, result, time.perf_counter() - t0, info["plots"])


def _progress_text(ckpt: Path) -> str:
    try:
        done, total = checkpoint_progress(read_checkpoint_meta(ckpt))
    except ValueError as e:
        return f"unreadable: {e}"
    except (KeyError, TypeError):
        return "unreadable"
    pct = 100.0 * done / total if total else 100.0
    return f"{done} of {total} sample-steps done, {pct:.1f} %"


def _identity(meta: dict) -> dict:
    """What says which run a checkpoint holds: its CLI ``info`` (the entries config.json
    holds), else its plan."""
    info = meta["info"] or {}
    if all(k in info for k in RUN_KEYS):
        return {k: info[k] for k in RUN_KEYS}
    plan = meta["plan"]
    return {k: plan.get(k) for k in ("config", "steps", "samples", "seed")}


def _differences(a: dict, b: dict) -> list[tuple[str, object, object]]:
    """``(key, a's value, b's value)`` where ``a`` and ``b`` differ (``config.lx`` for the
    fields of ``config``)."""
    out = []
    for k in b:
        x, y = a.get(k), b[k]
        if k == "config" and isinstance(x, dict) and isinstance(y, dict):
            out += [(f"config.{f}", x.get(f), y.get(f)) for f in y if x.get(f) != y.get(f)]
            out += [(f"config.{f}", x[f], None) for f in x if f not in y]
        elif x != y:
            out.append((k, x, y))
    return out


def _two_runs(first: str, second: str, diff, todo: str) -> ValueError:
    shown = "; ".join(f"{k}: {x!r} in {Path(first).name}, {y!r} in the checkpoint"
                      for k, x, y in diff[:4])  # fmt: skip
    return ValueError(
        f"{first} and {second} describe different runs ({shown}); a folder holds one run, so "
        f"neither is resumed nor changed: {todo}"
    )


def _check_one_run(out: Path, ckpt: Path, meta: dict) -> bool:
    """True when config.json is to be restored from the checkpoint (missing, broken, not a
    regular file, or not a run's record); a ValueError when config.json and the checkpoint
    describe different runs (a checkpoint copied from another run's folder)."""
    record = out / "config.json"
    try:
        cfg = json.loads(read_text_file(record, "run record (config.json)"))
    except (OSError, ValueError):
        return True
    if not isinstance(cfg, dict) or not all(k in cfg for k in ("config", "steps", "samples")):
        return True
    diff = _differences(cfg, _identity(meta))
    if diff:
        raise _two_runs(
            str(record),
            str(ckpt),
            diff,
            f"to resume the checkpoint's run, move {CHECKPOINT} into a folder of its own and "
            f"resume there (config.json is then restored from it); to keep this folder's run, "
            f"move {CHECKPOINT} away",
        )
    return False


def _resume(args: argparse.Namespace) -> int:
    out = Path(args.resume)
    if not out.is_dir():
        raise ValueError(f"--resume {out}: no such folder")
    command = shlex.join(["shearband", *args.argv])
    with output_lock(out, command):
        ckpt = out / CHECKPOINT
        done = out / "result.npz"
        if os.path.lexists(done):
            result = load_result(done)  # a result that cannot be read is an error
            if os.path.lexists(ckpt):  # a crash between writing the result and removing it?
                meta = read_checkpoint_meta(ckpt)
                plan = meta["plan"]
                mine = {"config": result.config.to_dict(), "steps": result.steps,
                        "samples": result.samples, "seed": result.seed,
                        "observables": result.meta.get("observables")}  # fmt: skip
                diff = _differences(mine, {k: plan.get(k) for k in mine})
                if diff:
                    raise _two_runs(
                        str(done),
                        str(ckpt),
                        diff,
                        f"the checkpoint is kept; move {CHECKPOINT} into a folder of its own "
                        f"to resume its run there",
                    )
                ckpt.unlink()  # the same run: the result supersedes it
            print(f"{out}: the run is complete ({done}); nothing to resume")
            return 0
        if not os.path.lexists(ckpt):
            raise ValueError(f"no {CHECKPOINT} in {out}: nothing to resume")
        meta = read_checkpoint_meta(ckpt)  # the checkpoint alone suffices
        info = meta["info"] or {}
        if _check_one_run(out, ckpt, meta) and info:
            atomic_write_text(out / "config.json", json.dumps(info, indent=2) + "\n")
            print(f"{out}/config.json was missing or broken: restored from {ckpt}")
        _resume_estimate(out, meta, args.threads)
        t0 = time.perf_counter()
        result = resume_ensemble(
            ckpt,
            checkpoint_every=meta["checkpoint_every"],
            threads=args.threads,
            progress=not args.quiet,
        )
        return _finish(out, result, time.perf_counter() - t0, info.get("plots", True))


def _resume_estimate(out: Path, meta: dict, threads: int | None) -> None:
    done, total = checkpoint_progress(meta)
    try:
        config = ModelConfig.from_dict(meta["plan"]["config"])
    except (ValueError, TypeError, KeyError):
        return  # resume_ensemble says what is wrong with the plan
    cores = threads or _max_threads()
    left = run_seconds((total - done) * config.n_elements, total - done, cores)
    pct = 100.0 * done / total if total else 100.0
    print(
        f"resuming {out}: {done:,} of {total:,} sample-steps done ({pct:.1f} %); "
        f"{about(left)} left on {cores} core(s) ({rate_text()})",
        flush=True,
    )


def _finish(out: Path, result, elapsed: float, plots: bool) -> int:
    result.meta["elapsed_s"] = round(elapsed, 3)
    path = result.save(out / "result.npz")
    (out / CHECKPOINT).unlink(missing_ok=True)  # the result supersedes it
    print(f"wrote {path} ({result.samples} samples x {result.steps} steps in {elapsed:.1f} s)")
    _summary(result)
    if plots:
        from shearband.plotting import plot_result

        for p in plot_result(result, out):
            print(f"wrote {p}")
    return 0


def _summary(result) -> None:
    t = result.times
    rows = [("t/L", t / result.config.ly)]
    for name in ("avrho", "band_density", "hamming"):
        if name in result.data:
            rows.append((name, result.mean(name)))
    idx = np.unique(np.linspace(0, t.size - 1, min(6, t.size)).astype(int))
    print("  ".join(f"{n:>12}" for n, _ in rows))
    for i in idx:
        print("  ".join(f"{v[i]:12.5g}" for _, v in rows))


def _config_help() -> dict[str, str]:
    """Each ``ModelConfig`` field's entry in its docstring (``name: text``)."""
    doc = ModelConfig.__doc__ or ""
    names = {f.name for f in dataclasses.fields(ModelConfig)}
    out: dict[str, str] = {}
    key = None
    for line in doc.splitlines():
        s = line.strip()
        head = s.split(":", 1)[0]
        if head in names and ":" in s and line.startswith(" " * 8) and not line.startswith(" " * 9):
            key = head
            out[key] = s.split(":", 1)[1].strip()
        elif key and line.startswith(" " * 12) and s:
            out[key] += " " + s
        else:
            key = None
    return {k: v.replace("``", "").replace("%", "%%") for k, v in out.items()}


def add_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per ``ModelConfig`` field (``--rho-init`` for ``rho_init``), its default, type,
    choices and help taken from the dataclass, so that they are written once, in core.config.
    ``--ly`` defaults to ``--lx``."""
    helps = _config_help()
    hints = typing.get_type_hints(ModelConfig)
    for f in dataclasses.fields(ModelConfig):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        kw: dict = {"default": f.default, "help": helps.get(f.name, "")}
        if f.name in CHOICES:
            kw["choices"] = CHOICES[f.name]
        elif typing.get_origin(kind) is tuple:
            kw |= {"type": float, "nargs": 2, "metavar": ("A", "B")}
        else:
            args = [a for a in typing.get_args(kind) if a is not type(None)] or [kind]
            kw["type"] = args[0]
        if f.name == "ly":  # "%(default).0s": the default is written out, not appended
            kw["default"] = None
            kw["help"] += " (default: --lx)%(default).0s"
        p.add_argument(flag, **kw)


def config_from_args(args: argparse.Namespace) -> ModelConfig:
    """The ``ModelConfig`` of the flags ``add_config_flags`` made."""
    kw = {f.name: getattr(args, f.name) for f in dataclasses.fields(ModelConfig)}
    kw["refresh"] = tuple(kw["refresh"])
    if kw["ly"] is None:
        kw["ly"] = kw["lx"]
    return ModelConfig(**kw)


def _max_threads() -> int:
    import numba

    return numba.config.NUMBA_NUM_THREADS


def add_parser(sub) -> None:
    r = sub.add_parser(
        "rollout",
        help="paper-faithful ensemble rollout with figures",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_config_flags(r)
    r.add_argument(
        "--steps", type=count_arg(1, MAX_STEPS), default=None, help="steps (default: 1000 * ly)"
    )
    r.add_argument("--samples", type=count_arg(1, MAX_SAMPLES), default=32)
    r.add_argument("--seed", type=count_arg(0, MAX_SEED), default=0)
    r.add_argument(
        "--observables",
        nargs="+",
        choices=OBSERVABLES,
        default=None,
        help=f"what to record (default: {' '.join(ROLLOUT_OBSERVABLES)})",
    )
    r.add_argument(
        "--threads",
        type=count_arg(1, _max_threads()),
        default=None,
        help="cores to use (default: all)",
    )
    r.add_argument("--out", type=path_arg, default="runs/rollout", help="output directory")
    r.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing result, or discard an interrupted run's checkpoint; start "
        "a run estimated to take longer than the horizon (30 days, docs/reliability.md)",
    )
    r.add_argument("--no-plots", action="store_true", help="skip the figures")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument(
        "--checkpoint-every",
        type=float,
        default=None,
        metavar="SECONDS",
        help="write the whole state atomically to OUT/checkpoint.npz at the start and then "
        "this often (needs free room for two checkpoints)",
    )
    r.add_argument(
        "--resume",
        type=path_arg,
        default=None,
        metavar="DIR",
        help="continue the interrupted rollout in DIR from its checkpoint alone (other model "
        "flags ignored)",
    )
    r.set_defaults(func=_rollout)
