"""The ``ShearBand-v1`` figures of ``docs/rl.md``: learning curves, and the strategy PPO found.

    python -m agents.plots_v1 agents/models/ShearBand-v1_16x16_greedyprior.safetensors \\
        agents/models/ShearBand-v1_32x32_greedyprior.safetensors --out docs/figures --force

Writes ``rl_v1_learning_curves.png`` (each model's normalised return on its fixed evaluation
seeds against env steps and against training wall time, with greedy's level),
``rl_v1_choices_{Ly}x{Lx}.png`` (how often each refresh value ``v`` is chosen at each step, by
PPO, greedy and the planner, over held-out episodes) and ``rl_v1_episode_{Ly}x{Lx}.png`` (one
held-out episode: the refresh values, the stress against its limit and the bulk density).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import agents
from agents import _cli
from agents.evaluate import parse_seeds
from agents.plots import save_figure
from core.plotting import pyplot
from shear_env import ENV_ID, ENV_ID_V1
from shear_env.checks import check_output_dir, refuse_existing

NAMES = ("ppo", "greedy", "planner")
COLORS = {"ppo": "C0", "greedy": "C1", "planner": "C2"}


def replay(policy: Any, seeds: list[int]) -> dict[str, dict[str, np.ndarray]]:
    """Chosen value indices ``(T, n)``, stress and bulk density ``(T + 1, n)`` and the limits
    of PPO, greedy and the planner on ``seeds`` (default conditions)."""
    from shear_env import reference
    from shear_env.v1 import ShearBandV1VectorEnv

    kw = dict(policy.env["kwargs"])
    out = {}
    for name in NAMES:
        env = ShearBandV1VectorEnv(len(seeds), parallel=False, **kw)
        obs, info = env.reset(seed=seeds)
        ref = None if name == "ppo" else reference.build_policy(name, {})
        acts, _ = reference.refresh_actions(reference.LOOKAHEAD_VALUES, "center_width")
        ks, sig, av = [], [info["band_density"].copy()], [info["avrho"].copy()]
        for _ in range(env.budget):
            if ref is None:
                k = policy.module.choice(obs)
            else:
                k = ref.choose(reference.env_view(env)).copy()
            obs, _, _, _, info = env.step(acts[k])
            ks.append(k)
            sig.append(info["band_density"].copy())
            av.append(info["avrho"].copy())
        out[name] = {"k": np.array(ks), "sigma": np.array(sig), "avrho": np.array(av),
                     "limit": np.asarray(env.stress_limits).copy()}  # fmt: skip
    return out


def run_curve(run: Path) -> tuple[str, list[dict[str, float]]]:
    """A run directory's ``curve.csv`` (``agents.ppo``) and its experiment name."""
    import csv

    with (run / "curve.csv").open() as fh:
        rows = [
            {k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(fh)
        ]
    return run.name.split("__")[1], rows


def _check_record(path: Path, train: Any) -> None:
    """What the figures read from a model's ``train`` record (ValueError naming it)."""

    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    keys = ("env_steps", "train_s", "normalised_return")
    if not isinstance(train, dict):
        raise ValueError(f"{path}: no train record (learning curve, evaluation seeds)")
    c, g, seeds = (train.get(k) for k in ("learning_curve", "eval_greedy_normalised_return",
                                          "eval_seeds"))  # fmt: skip
    if not (isinstance(c, list) and all(isinstance(r, dict) and all(number(r.get(k))
            for k in keys) for r in c)):  # fmt: skip
        raise ValueError(f"{path}: train.learning_curve must be rows of {list(keys)}")
    if not number(g):
        raise ValueError(f"{path}: train.eval_greedy_normalised_return must be a number")
    if not (isinstance(seeds, list) and len(seeds) == 2):
        raise ValueError(f"{path}: train.eval_seeds must be [A, B], got {seeds!r}")


def learning_curves(models: list[Path], out: Path, runs: list[Path] = ()) -> Path:
    """Each model's normalised return on its evaluation seeds against env steps and training
    wall time (one row per model) and, in a last row, the return minus greedy's on the same
    seeds of the ``runs`` (``agents.ppo`` run directories)."""
    plt = pyplot()
    extra = [run_curve(r) for r in runs]
    n_rows = len(models) + (1 if extra else 0)
    fig, axes = plt.subplots(n_rows, 2, figsize=(10, 3.2 * n_rows), squeeze=False)
    xs = (("env_steps", "env steps"), ("train_s", "training wall time (s)"))
    for row, m in zip(axes, models, strict=False):
        pol = agents.load_policy(m)
        tr = pol.meta["train"]
        c = tr["learning_curve"]
        g = tr["eval_greedy_normalised_return"]
        size = f"{pol.env['kwargs']['ly']}x{pol.env['kwargs']['lx']}"
        for ax, (key, label) in zip(row, xs, strict=True):
            ax.plot([r[key] for r in c], [r["normalised_return"] for r in c], color=COLORS["ppo"],
                    lw=2, label="PPO (committed: greedy prior)")  # fmt: skip
            ax.axhline(g, color=COLORS["greedy"], ls="--", label="greedy")
            ax.axhline(1.0, color=COLORS["planner"], ls=":", label="planner")
            ax.set_ylim(g - 0.1, 1.02)
            ax.set_xlabel(label)
            ax.set_ylabel("normalised return")
            ax.set_title(f"{size}, committed model: eval seeds {tr['eval_seeds'][0]}:"
                         f"{tr['eval_seeds'][1]}", fontsize=9)  # fmt: skip
        row[0].legend(fontsize=8, loc="center right")
    if extra:
        for ax, (key, label) in zip(axes[-1], xs, strict=True):
            for j, (name, rc) in enumerate(extra):
                ax.plot([r[key] for r in rc], [r["vs_greedy"] for r in rc], lw=1.2,
                        color=f"C{j + 3}", label=name)  # fmt: skip
            ax.axhline(0.0, color=COLORS["greedy"], ls="--", label="greedy")
            ax.set_ylim(-0.15, 0.05)
            ax.set_xlabel(label)
            ax.set_ylabel("return - greedy's")
            ax.set_title("16x16 tries (see 'What was tried'): same eval seeds", fontsize=9)
        axes[-1][0].legend(fontsize=7, loc="lower right")
    return save_figure(fig, out / "rl_v1_learning_curves.png")


def choices(pol: Any, rep: dict, out: Path) -> Path:
    plt = pyplot()
    from shear_env.reference import LOOKAHEAD_VALUES

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharey=True)
    t_max = rep["ppo"]["k"].shape[0]
    for ax, name in zip(axes, NAMES, strict=True):
        k = rep[name]["k"]
        hist = np.zeros((LOOKAHEAD_VALUES.size, t_max))
        for t in range(t_max):
            hist[:, t] = np.bincount(k[t], minlength=LOOKAHEAD_VALUES.size) / k.shape[1]
        ax.imshow(hist, origin="lower", aspect="auto", cmap="Blues", vmin=0, vmax=1,
                  extent=(0.5, t_max + 0.5, -0.025, 1.025))  # fmt: skip
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("step t")
    axes[0].set_ylabel("refresh value v of [v, v]")
    size = f"{pol.env['kwargs']['ly']}x{pol.env['kwargs']['lx']}"
    fig.suptitle(f"{size}: share of {rep['ppo']['k'].shape[1]} held-out episodes choosing each "
                 "v at each step", fontsize=10)  # fmt: skip
    return save_figure(fig, out / f"rl_v1_choices_{size}.png")


def episode(pol: Any, rep: dict, out: Path, i: int = 0) -> Path:
    plt = pyplot()
    from shear_env.reference import LOOKAHEAD_VALUES

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for name in NAMES:
        r = rep[name]
        t = np.arange(1, r["k"].shape[0] + 1)
        axes[0].step(t, LOOKAHEAD_VALUES[r["k"][:, i]], where="mid", color=COLORS[name],
                     label=name)  # fmt: skip
        axes[1].plot(np.arange(t.size + 1), r["sigma"][:, i], color=COLORS[name], label=name)
        axes[2].plot(np.arange(t.size + 1), r["avrho"][:, i], color=COLORS[name], label=name)
    axes[1].axhline(rep["ppo"]["limit"][i], color="k", ls=":", label="stress limit")
    for ax, lab in zip(axes, ("refresh value v", "stress sigma (band density)", "bulk density"),
                       strict=True):  # fmt: skip
        ax.set_xlabel("step t")
        ax.set_ylabel(lab)
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    size = f"{pol.env['kwargs']['ly']}x{pol.env['kwargs']['lx']}"
    fig.suptitle(f"{size}: one held-out episode", fontsize=10)
    return save_figure(fig, out / f"rl_v1_episode_{size}.png")


def v0_ppo_row(model: Path, reference_runs: dict) -> dict[str, float]:
    """The committed ``ShearBand-v0`` PPO model replayed on the reference's v0 seeds (256
    steps): mean return, normalised return (per episode, by the reference's noop and planner
    returns on the same seeds), cost (sum of ``max(0, sigma - 0.5)``) and dead-time fraction."""
    from shear_env import ShearBandVectorEnv

    run = next(r for r in reference_runs.values() if r["config"]["env"] == ENV_ID)
    seeds = list(run["seeds"])
    pol = agents.load_policy(model)
    env = ShearBandVectorEnv(len(seeds), max_episode_steps=256, **pol.env["kwargs"])
    obs, info = env.reset(seed=seeds)
    ret, cost, dead = np.zeros(len(seeds)), np.zeros(len(seeds)), np.zeros(len(seeds))
    for _ in range(256):
        obs, r, _, _, info = env.step(pol.predict(obs)[0])
        ret += r
        cost += np.maximum(np.asarray(info["band_density"]) - 0.5, 0.0)
        dead += np.asarray(info["hamming"]) == 0.0
    per = run["per_seed"].get("policies", run["per_seed"])
    noop = np.asarray(per["noop"]["return"])
    plan = np.asarray(per["planner"]["return"])
    return {"return": float(ret.mean()), "normalised": float(((ret - noop) / (plan - noop)).mean()),
            "cost": float(cost.mean()), "dead_time": float(dead.mean() / 256)}  # fmt: skip


def table(v0_model: Path, v1_evals: list[Path], reference: Path) -> str:
    """The markdown table of every policy on v0 and v1: return, normalised return, cost and
    dead-time fraction (means over the held-out seeds; v1 from ``agents.evaluate``'s JSON,
    v0's solvers from ``shear_env.reference``'s results, v0's PPO replayed)."""
    import json

    runs = json.loads(reference.read_text())["runs"]
    v0 = next(r for r in runs.values() if r["config"]["env"] == ENV_ID)
    v0_pols = {n: {k: v["mean"] for k, v in row.items() if isinstance(v, dict)}
               for n, row in v0["summary"]["policies"].items()}  # fmt: skip
    cols = [("v0 16x16", {"ppo": v0_ppo_row(v0_model, runs), **v0_pols})]
    for path in v1_evals:
        ev = json.loads(path.read_text())
        kw = ev["env_kwargs"]
        pols = ev["default"]["policies"]
        cols.append((f"v1 {kw['ly']}x{kw['lx']}", {n: {k: v["mean"] for k, v in row.items()
                     if isinstance(v, dict)} for n, row in pols.items()}))  # fmt: skip
    names = list(dict.fromkeys(n for _, c in cols for n in c))
    head = "| policy | " + " | ".join(
        f"{t}: return / normalised / cost / dead time" for t, _ in cols
    )
    lines = [head + " |", "| --- |" + " --- |" * len(cols)]

    def cell(c, n):
        if n not in c:
            return "-"
        r = c[n]
        return " / ".join(f"{r[k]:.3f}" if r.get(k) is not None else "-"
                          for k in ("return", "normalised", "cost", "dead_time"))  # fmt: skip

    for n in names:
        lines.append(f"| {n} | " + " | ".join(cell(c, n) for _, c in cols) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog=_cli.prog("agents.plots_v1"), description=__doc__.splitlines()[0]
    )
    ap.add_argument("models", nargs="+", help="NAME.safetensors of ShearBand-v1 models")
    ap.add_argument("--out", default="docs/figures", help="folder for the PNGs")
    ap.add_argument("--force", action="store_true", help="overwrite existing figures")
    ap.add_argument("--seeds", default="100000:100200", help="held-out seeds A:B")
    ap.add_argument(
        "--runs",
        nargs="*",
        default=[],
        help="agents.ppo run directories (16 x 16, same evaluation seeds) to overlay",
    )
    ap.add_argument(
        "--table",
        metavar="V0_MODEL",
        help="instead, print the markdown table of every policy on v0 (this v0 model) and v1 "
        "(the models' .eval.json)",
    )
    args = ap.parse_args(argv)
    _cli.start_single_threaded()
    if args.table:
        evals = [Path(str(m).replace(".safetensors", ".eval.json")) for m in args.models]
        ref = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "reference_v1.json"
        print(table(Path(args.table), evals, ref))
        return
    out = Path(args.out)
    paths = [Path(m) for m in args.models]
    try:
        seeds = parse_seeds(args.seeds, "--seeds")
        check_output_dir(out, "--out")
        models = [agents.load_policy(m) for m in paths]
        for m, pol in zip(paths, models, strict=True):
            if pol.env.get("id") != ENV_ID_V1 or pol.kind != "cleanrl_ppo":
                raise ValueError(f"{m}: not a {ENV_ID_V1} model of agents.ppo ({pol.kind})")
            if not {"ly", "lx"} <= set(pol.env.get("kwargs", {})):
                raise ValueError(f"{m}: its env kwargs must record ly and lx")
            _check_record(m, pol.meta.get("train"))
        sizes = [f"{p.env['kwargs']['ly']}x{p.env['kwargs']['lx']}" for p in models]
        figures = [out / "rl_v1_learning_curves.png"]
        figures += [out / f"rl_v1_{k}_{s}.png" for s in sizes for k in ("choices", "episode")]
        refuse_existing(figures, args.force)
    except ValueError as e:
        _cli.usage_error("agents.plots_v1", str(e))
    try:
        out.mkdir(parents=True, exist_ok=True)
        print(learning_curves(paths, out, [Path(r) for r in args.runs]))
        for pol in models:
            rep = replay(pol, list(seeds))
            print(choices(pol, rep, out))
            print(episode(pol, rep, out))
    except OSError as e:
        _cli.usage_error("agents.plots_v1", f"cannot write into --out {out}: {e}")


if __name__ == "__main__":
    main()
