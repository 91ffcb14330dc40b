"""Evaluate a trained PPO model and every baseline on held-out seeds.

    python -m agents.evaluate agents/models/ppo_16x16.zip --seeds 100000:100100 --json

Every policy plays one episode on each seed ``A ... B-1`` in one native vector env (the same
initial fields and uniforms for all: common random numbers); PPO acts deterministically (the
mean action). The best constant range is searched on the *training* seeds
(``agents.baselines.TRAIN_SEEDS``), never on the evaluation seeds. The model's env settings
come from ``MODEL.json`` (written by ``agents.train --save-model``) or the ``config.yaml`` of
its run directory.

JSON (``--json``): ``policies`` maps ``ppo``, ``noop``, ``random``, ``best_constant`` and
``schedule`` to ``mean_return``, ``sem`` (standard error of the mean), ``returns`` (per
episode), ``final_avrho`` and ``peak_band_density`` (per episode) with their means
``mean_final_avrho`` and ``mean_peak_band_density``; ``comparison`` gives PPO minus each
baseline with the combined standard error ``sqrt(sem_ppo^2 + sem_base^2)``, the paired one
(per-seed differences), and whether the difference exceeds three combined standard errors.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numba
import numpy as np
import torch
import yaml

from agents.baselines import (
    GRID_STEP,
    HELD_OUT_START,
    TRAIN_SEEDS,
    Policy,
    RandomPolicy,
    noop,
    rollout,
    schedule,
    search_best_constant,
)
from shear_env import MAX_EPISODE_STEPS
from shear_env.policies import ConstantRange

POLICY_ORDER = ("ppo", "noop", "random", "best_constant", "schedule")


def parse_seeds(text: str) -> range:
    """``"A:B"`` -> ``range(A, B)``."""
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"seeds must look like A:B (seeds A ... B-1), got {text!r}") from None
    if not 0 <= a < b:
        raise ValueError(f"seeds A:B need 0 <= A < B, got {text!r}")
    return range(a, b)


def load_config(model_path: str | Path) -> dict[str, Any]:
    """The training config of a model: ``MODEL.json`` beside it, else its run's config.yaml."""
    p = Path(model_path)
    sidecar = p.with_suffix(".json")
    if sidecar.exists():
        return json.loads(sidecar.read_text())
    run_cfg = p.parent / "config.yaml"
    if run_cfg.exists():
        return yaml.safe_load(run_cfg.read_text())
    raise FileNotFoundError(f"no {sidecar.name} or config.yaml beside {p}")


class SB3Policy:
    """A Stable-Baselines3 model as a batch policy (deterministic: the mean action)."""

    def __init__(self, model: Any, deterministic: bool = True) -> None:
        self.model, self.deterministic = model, deterministic

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return self.model.predict(obs, deterministic=self.deterministic)[0]


def load_ppo(model_path: str | Path) -> SB3Policy:
    from stable_baselines3 import PPO

    return SB3Policy(PPO.load(str(model_path), device="cpu"))


def summarize(returns: np.ndarray, final_avrho: np.ndarray, peak: np.ndarray) -> dict[str, Any]:
    n = returns.size
    sem = float(returns.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return {
        "mean_return": float(returns.mean()),
        "sem": sem,
        "returns": returns.tolist(),
        "mean_final_avrho": float(final_avrho.mean()),
        "mean_peak_band_density": float(peak.mean()),
        "final_avrho": final_avrho.tolist(),
        "peak_band_density": peak.tolist(),
    }


def evaluate(
    model_path: str | Path | None,
    seeds: range,
    env_kwargs: dict[str, Any] | None = None,
    max_episode_steps: int | None = None,
    train_seeds: range = TRAIN_SEEDS,
    grid_step: float = GRID_STEP,
) -> dict[str, Any]:
    """The comparison as a JSON-ready dict (see the module docstring). ``env_kwargs`` and
    ``max_episode_steps`` default to the model's training config."""
    cfg = load_config(model_path) if model_path is not None else {}
    env_kwargs = dict(cfg.get("env_kwargs", {}) if env_kwargs is None else env_kwargs)
    if max_episode_steps is None:
        max_episode_steps = int(cfg.get("max_episode_steps", MAX_EPISODE_STEPS))
    search = search_best_constant(env_kwargs, train_seeds, grid_step, max_episode_steps)
    mode = env_kwargs.get("action_mode", "center_width")
    rule, rule_text = schedule(env_kwargs)
    policies: dict[str, Policy] = {}
    descriptions = {}
    if model_path is not None:
        policies["ppo"] = load_ppo(model_path)
        descriptions["ppo"] = f"PPO ({Path(model_path).name}), deterministic actions"
    policies["noop"] = noop(env_kwargs)
    descriptions["noop"] = "the paper's refresh range [0, 1] at every step"
    policies["random"] = RandomPolicy(seeds.start)
    descriptions["random"] = f"uniform actions in [-1, 1]^2 (generator seeded {seeds.start})"
    policies["best_constant"] = ConstantRange(search.a, search.b, mode)
    descriptions["best_constant"] = (
        f"[{search.a:g}, {search.b:g}] at every step: the best of {len(search.ranked)} constant "
        f"ranges (grid {grid_step:g}) on training seeds {train_seeds.start}:{train_seeds.stop}"
    )
    policies["schedule"] = rule
    descriptions["schedule"] = rule_text
    res = rollout(policies, seeds, env_kwargs, max_episode_steps)
    out_pol = {}
    for name, ro in res.items():
        out_pol[name] = {
            "description": descriptions[name],
            **summarize(ro.returns, ro.final_avrho, ro.peak_band_density),
        }
    comparison = {}
    if "ppo" in res:
        for name in res:
            if name == "ppo":
                continue
            diff = res["ppo"].returns - res[name].returns
            combined = float(np.hypot(out_pol["ppo"]["sem"], out_pol[name]["sem"]))
            d = float(diff.mean())
            comparison[name] = {
                "difference": d,
                "combined_sem": combined,
                "paired_sem": float(diff.std(ddof=1) / np.sqrt(diff.size)),
                "z": d / combined if combined > 0 else float("inf") * np.sign(d),
                "ppo_better_by_3_sem": bool(d > 3.0 * combined),
            }
    return {
        "model": None if model_path is None else str(model_path),
        "env_id": cfg.get("env_id", "ShearBand-v0"),
        "env_kwargs": env_kwargs,
        "max_episode_steps": max_episode_steps,
        "seeds": [seeds.start, seeds.stop],
        "n_episodes": len(seeds),
        "best_constant_search": {
            "a": search.a,
            "b": search.b,
            "train_mean_return": search.mean_return,
            "train_seeds": [train_seeds.start, train_seeds.stop],
            "grid_step": grid_step,
            "top5": [list(r) for r in search.ranked[:5]],
        },
        "policies": out_pol,
        "comparison": comparison,
    }


def format_table(result: dict[str, Any]) -> str:
    rows = [
        f"{result['env_kwargs']}  seeds {result['seeds'][0]}:{result['seeds'][1]} "
        f"({result['n_episodes']} episodes, {result['max_episode_steps']} steps)",
        f"{'policy':<15}{'mean return':>12}{'sem':>8}{'final avrho':>13}{'peak sigma':>12}",
    ]
    for name, p in result["policies"].items():
        rows.append(
            f"{name:<15}{p['mean_return']:>12.3f}{p['sem']:>8.3f}"
            f"{p['mean_final_avrho']:>13.4f}{p['mean_peak_band_density']:>12.3f}"
        )
    for name, c in result["comparison"].items():
        rows.append(
            f"ppo - {name:<13} {c['difference']:+9.3f} (combined sem {c['combined_sem']:.3f}, "
            f"z = {c['z']:.1f}){'  beats' if c['ppo_better_by_3_sem'] else ''}"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="a PPO zip (MODEL.json or the run's config.yaml beside it)")
    ap.add_argument(
        "--seeds", default=f"{HELD_OUT_START}:{HELD_OUT_START + 100}", help="held-out seeds A:B"
    )
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    ap.add_argument("--out", help="also write the JSON to this file")
    ap.add_argument(
        "--train-seeds",
        default=f"{TRAIN_SEEDS.start}:{TRAIN_SEEDS.stop}",
        help="seeds of the best-constant grid search (training seeds)",
    )
    ap.add_argument("--grid-step", type=float, default=GRID_STEP, help="constant grid spacing")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    numba.set_num_threads(1)  # see agents.train: spinning numba workers starve torch
    seeds = parse_seeds(args.seeds)
    if seeds.start < HELD_OUT_START:
        print(
            f"warning: seeds below {HELD_OUT_START} may overlap the training or validation "
            "seeds; held-out results need seeds >= that",
            file=sys.stderr,
        )
    result = evaluate(
        args.model, seeds, train_seeds=parse_seeds(args.train_seeds), grid_step=args.grid_step
    )
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text if args.json else format_table(result))


if __name__ == "__main__":
    main()
