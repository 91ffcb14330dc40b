"""The figures of ``docs/rl.md``: learning curves, the agent's refresh ranges, density maps.

    python -m agents.plots agents/models/ppo_16x16.safetensors \\
        agents/models/ppo_32x32.safetensors --out docs/figures --force

Each model ``M.safetensors`` is loaded with ``agents.load_policy`` (no code runs from the file;
an SB3 ``.zip`` only with ``--trust-pickle``, which RUNS ITS PICKLES). Its ``M.json`` gives the
env and, under ``train``, the validation learning curve and seeds; ``M.eval.json``
(``agents.evaluate``'s result on the held-out seeds) the best constant range. Every model and
sidecar is checked before any figure is drawn, and so is ``--out`` (existing figures are kept
unless ``--force``). It replays the first held-out seed with PPO, the
no-op and the schedule, and writes ``rl_learning_curves.png``, ``rl_actions_{Ly}x{Lx}.png`` and
``rl_density_{Ly}x{Lx}.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from agents import _cli
from agents.baselines import noop, rollout, schedule
from agents.evaluate import check_policy
from agents.policy_io import LoadedPolicy, load_policy, loads_strict
from core.ensemble.storage import atomic_path
from core.plotting import density_map, draw_band, pyplot
from shear_env.checks import (
    MAX_EPISODES,
    MAX_SEED,
    check_output_dir,
    refuse_existing,
)
from shear_env.policies import ConstantRange

COLORS = {"ppo": "C0", "noop": "C3", "best_constant": "C2", "schedule": "C1", "random": "C7"}


def _size(cfg: dict[str, Any]) -> str:
    return f"{cfg['env_kwargs']['ly']}x{cfg['env_kwargs']['lx']}"


def load_model(path: Path, trust: bool = False) -> tuple[LoadedPolicy, dict, dict]:
    """The policy, its plotting config (``env_kwargs``, ``max_episode_steps``,
    ``learning_curve``, ``validation_seeds``) and its ``.eval.json``; a ValueError naming
    what is missing."""
    pol = load_policy(path, trust=trust)
    env, train = pol.env, pol.meta.get("train") or {}
    stem = path.with_suffix("")
    ev_path = stem.with_name(stem.name + ".eval.json")
    try:
        ev = loads_strict(ev_path.read_bytes())
    except OSError as e:
        raise ValueError(f"{path}: cannot read {ev_path} (agents.evaluate --out): {e}") from None
    except ValueError as e:
        raise ValueError(f"{ev_path}: {e}") from None
    cfg = {
        "env_kwargs": env.get("kwargs"),
        "max_episode_steps": env.get("max_episode_steps"),
        "learning_curve": train.get("learning_curve"),
        "validation_seeds": train.get("validation_seeds"),
    }
    missing = [k for k, v in cfg.items() if v is None]
    missing += [f"{ev_path.name}: {k}" for k in ("best_constant_search", "seeds") if k not in ev]
    if missing:
        raise ValueError(f"{path}: the figures need {missing} (the model's env and train record)")
    if "ly" not in cfg["env_kwargs"] or "lx" not in cfg["env_kwargs"]:
        raise ValueError(f"{path}: its env kwargs {cfg['env_kwargs']} must record ly and lx")
    _check_record(path, ev_path, cfg, ev)
    check_policy(pol, cfg["env_kwargs"])
    return pol, cfg, ev


def _check_record(path: Path, ev_path: Path, cfg: dict, ev: dict) -> None:
    """The numbers the figures replay with, from the model's ``train`` record and its
    ``.eval.json``: seeds and counts in range (a file cannot make a figure run for ever)."""

    def whole(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_SEED

    vs = cfg["validation_seeds"]
    if not (isinstance(vs, list) and len(vs) == 2 and all(map(whole, vs)) and vs[0] <= vs[1]):
        raise ValueError(f"{path}: train.validation_seeds must be [first, last] seeds, got {vs!r}")
    if vs[1] - vs[0] + 1 > MAX_EPISODES:
        raise ValueError(f"{path}: train.validation_seeds {vs} hold more than {MAX_EPISODES}")
    c = cfg["learning_curve"]
    keys = ("timesteps", "mean_return", "sem")
    if not (isinstance(c, dict) and all(isinstance(c.get(k), list) for k in keys)):
        raise ValueError(f"{path}: train.learning_curve must hold the lists {list(keys)}")
    seeds, bc = ev["seeds"], ev["best_constant_search"]
    if not (isinstance(seeds, list) and seeds and whole(seeds[0])):
        raise ValueError(f"{ev_path}: seeds must be [A, B] with A a seed, got {seeds!r}")
    ab = [bc.get(k) for k in ("a", "b")] if isinstance(bc, dict) else [None]
    if not all(isinstance(v, int | float) and 0 <= v <= 1 for v in ab) or ab[0] > ab[1]:
        raise ValueError(f"{ev_path}: best_constant_search needs 0 <= a <= b <= 1, got {bc!r}")


Loaded = tuple[LoadedPolicy, dict, dict]


def save_figure(fig, path: Path, dpi: int = 110, tight: bool = True) -> Path:
    """Lay ``fig`` out (``tight``: ``tight_layout``), write it to ``path`` (atomically: a
    failed write keeps the previous file) and close it."""
    if tight:
        fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    finally:
        pyplot().close(fig)
    return path


def figure_paths(models: list[Loaded], out: Path) -> list[Path]:
    """The files ``main`` writes into ``out`` for ``models``."""
    sizes = [_size(cfg) for _, cfg, _ in models]
    return [out / "rl_learning_curves.png"] + [
        out / f"rl_{kind}_{size}.png" for size in sizes for kind in ("actions", "density")
    ]


def learning_curves(models: list[Loaded], out: Path) -> Path:
    """Validation return vs env steps, with the baselines on the same validation seeds (a
    baseline far below the curve is named in the legend, off the scale)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(models), figsize=(5.2 * len(models), 3.8), squeeze=False)
    for ax, (_, cfg, ev) in zip(axes[0], models, strict=True):
        c = cfg["learning_curve"]
        t, mu, se = (np.asarray(c[k]) for k in ("timesteps", "mean_return", "sem"))
        ax.plot(t, mu, color=COLORS["ppo"], label="PPO (deterministic)")
        ax.fill_between(t, mu - se, mu + se, color=COLORS["ppo"], alpha=0.25, lw=0)
        lo, hi = cfg["validation_seeds"]
        seeds = range(lo, hi + 1)
        bc = ev["best_constant_search"]
        mode = cfg["env_kwargs"].get("action_mode", "center_width")
        base = {
            "best_constant": ConstantRange(bc["a"], bc["b"], mode),
            "schedule": schedule(cfg["env_kwargs"])[0],
            "noop": noop(cfg["env_kwargs"]),
        }
        res = rollout(base, seeds, cfg["env_kwargs"], cfg["max_episode_steps"])
        labels = {
            "best_constant": f"best constant [{bc['a']:g}, {bc['b']:g}]",
            "schedule": "schedule (StressGuard)",
            "noop": "no-op [0, 1]",
        }
        lo_y = min(mu.min(), res["best_constant"].returns.mean()) - 0.5
        hi_y = max(mu.max(), res["schedule"].returns.mean()) + 0.5
        for name, ro in res.items():
            m = ro.returns.mean()
            if m < lo_y:  # the no-op is far below: name it, off the scale
                ax.plot([], [], color=COLORS[name], ls="--", lw=1, label=f"{labels[name]}: {m:.1f}")
            else:
                ax.axhline(m, color=COLORS[name], ls="--", lw=1, label=labels[name])
        ax.set_ylim(lo_y, hi_y)
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"mean return, validation seeds {lo}:{hi + 1}")
        ax.set_title(f"{_size(cfg)} lattice, task {cfg['env_kwargs'].get('task', 'stress_limit')}")
        ax.legend(fontsize=7, loc="lower right")
    return save_figure(fig, out / "rl_learning_curves.png", dpi=120)


def behaviour(model: Loaded, out: Path, seed: int | None = None) -> list[Path]:
    """PPO's refresh range, stress and bulk density over one held-out episode (whole and the
    first steps), and its density maps against the schedule's and the no-op's (same seed, same
    times)."""
    plt = pyplot()
    policy, cfg, ev = model
    ek, steps = cfg["env_kwargs"], cfg["max_episode_steps"]
    seed = ev["seeds"][0] if seed is None else seed
    times = [0, steps // 32, steps // 16, steps // 8, steps]  # the action is early
    pol = {"ppo": policy, "noop": noop(ek), "schedule": schedule(ek)[0]}
    res = rollout(pol, [seed], ek, steps, trajectories=True, snapshot_times=times)
    size = _size(cfg)
    limit = float(ek.get("stress_limit", 0.5))

    zoom = min(steps, 48)
    fig, grid = plt.subplots(3, 2, figsize=(11, 7.5), sharex="col", width_ratios=[2, 1])
    for col, t_max in enumerate((steps, zoom)):
        axes = grid[:, col]
        t = np.arange(1, t_max + 1)
        for name, ls in (("ppo", "-"), ("schedule", ":")):
            r = res[name].refresh[:t_max, 0]
            lab = "PPO" if name == "ppo" else "schedule"
            if name == "ppo":
                axes[0].fill_between(t, r[:, 0], r[:, 1], step="pre", alpha=0.3, color=COLORS[name])
            axes[0].step(t, r[:, 0], ls=ls, color=COLORS[name], lw=1, label=f"{lab}: a")
            axes[0].step(t, r[:, 1], ls=ls, color=COLORS[name], lw=1.6, label=f"{lab}: b")
        axes[0].set_ylim(-0.03, 1.03)
        tt = np.arange(0, t_max + 1)
        for name in ("ppo", "noop", "schedule"):
            kw = {"color": COLORS[name], "lw": 1, "label": name}
            axes[1].plot(tt, res[name].band_density[: t_max + 1, 0], **kw)
            axes[2].plot(tt, res[name].avrho[: t_max + 1, 0], **kw)
        axes[1].axhline(limit, color="k", lw=0.8, ls="--", label="stress limit")
        axes[2].set_xlabel("t (steps)" if col == 0 else f"t (steps), the first {zoom}")
    grid[0, 0].set_ylabel("refresh range [a, b]")
    grid[1, 0].set_ylabel("band density (stress)")
    grid[2, 0].set_ylabel("avrho (bulk density)")
    grid[0, 0].legend(fontsize=7, ncol=2)
    grid[1, 0].legend(fontsize=7, ncol=4)
    grid[2, 0].legend(fontsize=7)
    fig.suptitle(
        f"{size}, held-out seed {seed}: returns PPO {res['ppo'].returns[0]:.2f}, "
        f"schedule {res['schedule'].returns[0]:.2f}, no-op {res['noop'].returns[0]:.2f}",
        fontsize=10,
    )
    p1 = save_figure(fig, out / f"rl_actions_{size}.png")

    periodic = ek.get("boundary", "periodic") == "periodic"
    rows = {"ppo": "PPO", "schedule": "schedule", "noop": "no-op"}
    fig, axes = plt.subplots(len(rows), len(times), figsize=(2.5 * len(times) + 1, 7.8))
    for row, (name, label) in enumerate(rows.items()):
        for col, tm in enumerate(times):
            ax = axes[row, col]
            im = density_map(ax, res[name].fields[tm][0], periodic=periodic, vmin=0.0)
            # red, not the paper's black: a dilated band has density 0 and is black itself
            draw_band(
                ax,
                res[name].bands[tm][0],
                res[name].fields[tm].shape[1],
                periodic,
                color="red",
                lw=1.0,
            )
            ax.set_title(f"{label}, t = {tm}", fontsize=9)
            ax.set_xlabel("x" if row == len(rows) - 1 else "")
            ax.set_ylabel("y" if col == 0 else "")
    fig.colorbar(im, ax=axes, shrink=0.6, label="density")
    return [p1, save_figure(fig, out / f"rl_density_{size}.png", tight=False)]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog=_cli.prog("agents.plots"), description=__doc__.splitlines()[0]
    )
    ap.add_argument(
        "models", nargs="+", type=Path, help="M.safetensors with M.json and M.eval.json beside"
    )
    ap.add_argument(
        "--out", type=Path, default=Path("docs/figures"), help="the folder of the figures"
    )
    ap.add_argument("--force", action="store_true", help="overwrite existing figures")
    _cli.add_trust_pickle(ap)
    args = ap.parse_args(argv)
    _cli.start_single_threaded()
    try:
        check_output_dir(args.out, "--out")
        models = [load_model(m, args.trust_pickle) for m in args.models]
        refuse_existing(figure_paths(models, args.out), args.force)
    except ValueError as e:
        _cli.usage_error("agents.plots", str(e))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        paths = [learning_curves(models, args.out)]
        for m in models:
            paths += behaviour(m, args.out)
    except OSError as e:
        _cli.usage_error("agents.plots", f"cannot write into --out {args.out}: {e}")
    for p in paths:
        print(p)


if __name__ == "__main__":
    main()
