"""Reference policies for ``ShearBand-v0`` and the constant-policy sanity check of the rewards.

A policy maps the vector env's ``(obs, info)`` to actions ``(num_envs, 2)``. Constant refresh
ranges are the trivial baselines; ``StressGuard`` and ``CompactThenDilate`` are one-line feedback
rules that beat every constant range, which shows that the tasks need a state-dependent policy.

    python -m shear_env.policies            # the table of docs/env.md
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from core.config import count_arg

from .checks import MAX_EPISODES
from .logs import configure_logging
from .params import action_from_refresh
from .v0 import MAX_EPISODE_STEPS, ShearBandV0VectorEnv

Policy = Callable[[np.ndarray, dict[str, Any]], np.ndarray]


class ConstantRange:
    """Always refresh from ``U[a, b]``."""

    def __init__(self, a: float, b: float, action_mode: str = "center_width") -> None:
        self.action = action_from_refresh(a, b, action_mode)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return np.broadcast_to(self.action, (obs.shape[0], 2))


class StressGuard:
    """Refresh with ``[1, 1]`` while the band's density is below ``limit - margin``, else with
    ``[limit, limit]`` (a band of exactly the limit, which then stays the weakest path)."""

    def __init__(self, limit: float = 0.5, margin: float = 0.05, action_mode="center_width"):
        self.limit = limit - margin
        self.push = action_from_refresh(1.0, 1.0, action_mode)
        self.hold = action_from_refresh(limit, limit, action_mode)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        low = np.asarray(info["band_density"]) < self.limit
        return np.where(low[:, None], self.push, self.hold)


class CompactThenDilate:
    """Refresh with ``[1, 1]`` until the bulk density ``avrho`` reaches ``target``, then with
    ``[0, 0]``: a fully dilated band, which stays the weakest path and costs no shear work."""

    def __init__(self, target: float = 0.98, action_mode: str = "center_width") -> None:
        self.target = target
        self.push = action_from_refresh(1.0, 1.0, action_mode)
        self.dilate = action_from_refresh(0.0, 0.0, action_mode)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        low = np.asarray(info["avrho"]) < self.target
        return np.where(low[:, None], self.push, self.dilate)


def episode_returns(
    policies: Sequence[Policy],
    seeds: Sequence[int],
    max_episode_steps: int = MAX_EPISODE_STEPS,
    **env_kwargs: Any,
) -> np.ndarray:
    """Undiscounted return of one episode of each policy on each seed, ``(len(policies),
    len(seeds))``; all run in one native vector env (common random numbers across policies)."""
    k = len(seeds)
    env = ShearBandV0VectorEnv(len(policies) * k, max_episode_steps=max_episode_steps, **env_kwargs)
    obs, info = env.reset(seed=[int(s) for s in seeds] * len(policies))
    total = np.zeros(env.num_envs)
    actions = np.empty((env.num_envs, 2), np.float32)
    for _ in range(max_episode_steps):
        for j, policy in enumerate(policies):
            sl = slice(j * k, (j + 1) * k)
            actions[sl] = policy(obs[sl], {key: v[sl] for key, v in info.items()})
        obs, r, _, _, info = env.step(actions)
        total += r
    return total.reshape(len(policies), k)


def constant_grid(step: float = 0.1) -> list[tuple[float, float]]:
    """Every refresh range ``0 <= a <= b <= 1`` on a grid of spacing ``1 / round(1 / step)``
    (``step`` itself when it divides 1); ``step`` must be a number in ``(0, 1]``."""
    ok = isinstance(step, int | float | np.integer | np.floating) and not isinstance(step, bool)
    if not ok or not 0.0 < float(step) <= 1.0:  # also rejects NaN
        raise ValueError(f"grid step must be a number in (0, 1] (e.g. 0.05), got {step!r}")
    m = round(1.0 / step)
    return [(i / m, j / m) for i in range(m + 1) for j in range(i, m + 1)]


def sanity_table(
    task: str, seeds: Sequence[int] = range(8), step: float = 0.1, **env_kwargs: Any
) -> dict[str, Any]:
    """Best constant ranges, the paper's ``[0, 1]`` and the task's feedback rule, mean returns."""
    grid = constant_grid(step)
    rule: Policy = (
        StressGuard(env_kwargs.get("stress_limit", 0.5))
        if task == "stress_limit"
        else CompactThenDilate()
    )
    policies: list[Policy] = [ConstantRange(a, b) for a, b in grid] + [rule]
    ret = episode_returns(policies, seeds, task=task, **env_kwargs)
    # No policy can compact more than everything off the band up to density 1.
    probe = ShearBandV0VectorEnv(len(seeds), **env_kwargs)
    _, info = probe.reset(seed=[int(s) for s in seeds])
    bound = float(((probe.params.ly - 1) * (1.0 - info["avrho"])).mean())
    mean = ret.mean(axis=1)
    order = np.argsort(-mean[:-1])
    paper = grid.index((0.0, 1.0))
    return {
        "task": task,
        "constant": [(grid[i], float(mean[i]), float(ret[i].std())) for i in order],
        "paper": float(mean[paper]),
        "rule": (type(rule).__name__, float(mean[-1]), float(ret[-1].std())),
        "upper_bound": bound,
    }


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--seeds",
        type=count_arg(1, MAX_EPISODES),
        default=8,
        help=f"episodes per policy, 1 ... {MAX_EPISODES}",
    )
    ap.add_argument("--step", type=float, default=0.1, help="grid spacing of a and b")
    args = ap.parse_args(argv)
    configure_logging()
    try:
        constant_grid(args.step)
    except ValueError as e:
        ap.error(f"argument --step: {e}")
    for task in ("stress_limit", "shear_work"):
        t0 = time.perf_counter()
        try:
            tab = sanity_table(task, range(args.seeds), args.step)
        except ValueError as e:  # e.g. more envs than the memory holds
            ap.exit(2, f"{ap.prog}: error: {' '.join(str(e).splitlines())}\n")
        print(f"task={task}  ({args.seeds} seeds, 16x16, {MAX_EPISODE_STEPS} steps)")
        for (a, b), m, s in tab["constant"][:5]:
            print(f"  {f'constant [{a:g}, {b:g}]':<28} return {m:7.2f} +- {s:.2f}")
        print(f"  {'constant [0, 1] (the paper)':<28} return {tab['paper']:7.2f}")
        name, m, s = tab["rule"]
        print(f"  {name:<28} return {m:7.2f} +- {s:.2f}")
        print(f"  {'upper bound, any policy':<28} return {tab['upper_bound']:7.2f}")
        print(f"  ({len(tab['constant'])} constant ranges, {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
