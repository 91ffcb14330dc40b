"""The learning curve of an ``agents.ppo`` model and its time to quality, as JSON and a figure.

    python -m agents.ppo_curve agents/models/ShearBand-v1_16x16_ppo.safetensors \\
        --json agents/models/ShearBand-v1_16x16_ppo.curve.json \\
        --figure docs/figures/rl_ppo_scratch_curve.png --force

Reads the learning curve the trainer recorded in the model's JSON (``train.learning_curve``:
one row per evaluation on the fixed evaluation seeds, with env steps and the training time
``train_s``, wall time ``wall_s`` and CPU time ``cpu_s`` since the first update, the last two
with the evaluations, when recorded) and writes it with the time to quality: the first
evaluation whose mean return reaches greedy's on the same seeds (``gap_fraction >= 0``) and
the first that closes a quarter of the greedy-to-planner gap (``gap_fraction >= 0.25``), in
env steps and minutes, or ``reached: false`` with the best fraction reached.
``gap_fraction`` is ``(R - R_greedy) / (R_planner - R_greedy)`` of the mean returns.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

TARGETS = {"greedy": 0.0, "greedy_plus_quarter_gap": 0.25}  # fractions of the gap to reach


def time_to_quality(curve: list[dict[str, Any]], fraction: float) -> dict[str, Any] | None:
    """The first row (after the start) with ``gap_fraction >= fraction``: its update, env
    steps and minutes of training and wall time; None if no row reaches it."""
    for row in curve:
        if row["update"] > 0 and row["gap_fraction"] >= fraction:
            return {
                "update": row["update"],
                "env_steps": row["env_steps"],
                "train_min": round(row["train_s"] / 60, 2),
                "wall_min": round(row["wall_s"] / 60, 2) if "wall_s" in row else None,
                "cpu_min": round(row["cpu_s"] / 60, 2) if "cpu_s" in row else None,
                "gap_fraction": row["gap_fraction"],
            }
    return None


def summary(meta: dict[str, Any]) -> dict[str, Any]:
    """The curve (the keys the figure and the report use), the greedy reference, the time to
    each quality target and the best and last evaluation, from a model's metadata."""
    tr = meta["train"]
    keep = ("update", "env_steps", "train_s", "wall_s", "cpu_s", "mean_return", "normalised_return",
            "vs_greedy", "gap_fraction", "entropy")  # fmt: skip
    curve = [{k: r[k] for k in keep if k in r} for r in tr["learning_curve"]]
    if not curve or any("gap_fraction" not in r for r in curve):
        raise ValueError("the model's train.learning_curve has no gap_fraction rows")
    last = curve[-1]
    best = max(curve[1:] or curve, key=lambda r: r["gap_fraction"])
    minutes = last.get("wall_s", last["train_s"]) / 60
    ttq = {}
    for name, frac in TARGETS.items():
        hit = time_to_quality(curve, frac)
        ttq[name] = hit or {"reached": False, "within_wall_min": round(minutes, 2),
                            "best_gap_fraction": best["gap_fraction"]}  # fmt: skip
    return {
        "command": meta["command"],
        "eval_seeds": tr["eval_seeds"],
        "eval_greedy_normalised_return": tr["eval_greedy_normalised_return"],
        "env_steps": tr["env_steps"],
        "train_s": tr["train_s"],
        "wall_s": tr["wall_s"],
        "cpu_s": tr.get("cpu_s"),
        "selected": tr.get("selected"),
        "time_to_quality": ttq,
        "best": best,
        "last": last,
        "curve": curve,
    }


def figure(s: dict[str, Any], path: Path) -> Path:
    """Normalised return and gap fraction against env steps and wall minutes."""
    from agents.plots import save_figure
    from core.plotting import pyplot

    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.4), squeeze=False)
    c = s["curve"][1:]
    g = s["eval_greedy_normalised_return"]
    xs = [("env_steps", 1.0, "env steps"), ("wall_s", 1 / 60, "wall-clock minutes")]
    for col, (key, scale, label) in enumerate(xs):
        x = [r.get(key, r["train_s"]) * scale for r in c]
        top, bot = axes[0][col], axes[1][col]
        top.plot(x, [r["normalised_return"] for r in c], color="C0", lw=1.5, label="PPO")
        top.axhline(g, color="C1", ls="--", label="greedy")
        top.axhline(1.0, color="C2", ls=":", label="planner")
        top.set_ylabel("normalised return")
        bot.plot(x, [r["gap_fraction"] for r in c], color="C0", lw=1.5)
        bot.axhline(0.0, color="C1", ls="--")
        bot.axhline(0.25, color="C3", ls=":", label="+25 % of the gap")
        bot.set_ylabel("fraction of the greedy-to-planner gap")
        bot.set_xlabel(label)
        for ax in (top, bot):
            ax.grid(alpha=0.3)
    a, b = s["eval_seeds"]
    axes[0][0].set_title(f"PPO from scratch, 16x16: eval seeds {a}:{b}", fontsize=9)
    axes[0][1].legend(fontsize=8, loc="lower right")
    axes[1][1].legend(fontsize=8, loc="lower right")
    return save_figure(fig, path)


def main(argv: list[str] | None = None) -> None:
    from agents import _cli
    from shear_env.checks import refuse_existing

    ap = argparse.ArgumentParser(prog="python -m agents.ppo_curve", description=__doc__)
    ap.add_argument("model", type=Path, help="an agents.ppo model (.safetensors)")
    ap.add_argument("--json", type=Path, required=True, help="where the curve JSON goes")
    ap.add_argument("--figure", type=Path, help="where the figure goes (.png)")
    ap.add_argument("--force", action="store_true", help="overwrite existing outputs")
    args = ap.parse_args(argv)
    _cli.start_single_threaded()
    try:
        import agents

        pol = agents.load_policy(args.model)
        if pol.kind != "cleanrl_ppo":
            raise ValueError(f"{args.model}: not an agents.ppo model (kind {pol.kind!r})")
        s = summary(pol.meta)
        refuse_existing([p for p in (args.json, args.figure) if p is not None], args.force)
    except (ValueError, KeyError) as e:
        _cli.usage_error("agents.ppo_curve", str(e))
    args.json.write_text(json.dumps(s, indent=1) + "\n")
    if args.figure is not None:
        figure(s, args.figure)
    print(json.dumps(s["time_to_quality"], indent=1))


if __name__ == "__main__":
    main()
