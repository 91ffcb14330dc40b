"""``shearband rollout``: a paper-faithful ensemble run with its figures, durable with
``--checkpoint-every`` and continued with ``--resume DIR``."""

from __future__ import annotations

import argparse
import dataclasses
import json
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
    checkpoint_progress,
    load_result,
    output_lock,
    plan_ensemble,
    prepare_run,
    read_checkpoint_meta,
    resume_ensemble,
    run_ensemble,
)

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
        if ckpt.exists() and not args.force:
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
    except (ValueError, KeyError, TypeError):
        return "unreadable"
    pct = 100.0 * done / total if total else 100.0
    return f"{done} of {total} sample-steps done, {pct:.1f} %"


def _resume(args: argparse.Namespace) -> int:
    out = Path(args.resume)
    if not out.is_dir():
        raise ValueError(f"--resume {out}: no such folder")
    command = shlex.join(["shearband", *args.argv])
    with output_lock(out, command):
        ckpt = out / CHECKPOINT
        done = out / "result.npz"
        if done.exists():
            load_result(done)  # a result that cannot be read is an error, not "complete"
            if ckpt.exists():  # left by a crash between writing the result and removing it
                ckpt.unlink()
            print(f"{out}: the run is complete ({done}); nothing to resume")
            return 0
        if not ckpt.exists():
            raise ValueError(f"no {CHECKPOINT} in {out}: nothing to resume")
        meta = read_checkpoint_meta(ckpt)  # the checkpoint alone suffices
        info = meta["info"] or {}
        try:
            json.loads((out / "config.json").read_text())
        except (OSError, ValueError):
            if info:
                atomic_write_text(out / "config.json", json.dumps(info, indent=2) + "\n")
                print(f"{out}/config.json was missing or broken: restored from {ckpt}")
        t0 = time.perf_counter()
        result = resume_ensemble(
            ckpt,
            checkpoint_every=meta["checkpoint_every"],
            threads=args.threads,
            progress=not args.quiet,
        )
        return _finish(out, result, time.perf_counter() - t0, info.get("plots", True))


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
    r.add_argument("--out", default="runs/rollout", help="output directory")
    r.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing result, or discard an interrupted run's checkpoint",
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
        default=None,
        metavar="DIR",
        help="continue the interrupted rollout in DIR from its checkpoint alone (other model "
        "flags ignored)",
    )
    r.set_defaults(func=_rollout)
