"""Env-steps per second of ``ShearBand-v0``/``-v1`` against the bare kernel and CartPole.

    python benchmarks/bench_env.py [--quick] [--out benchmarks/results/env.json]

Rows (16 x 16 site lattice, periodic, default task, band channel on):
  - single env: ``gym.make("ShearBand-v0")`` (with Gymnasium's wrappers) and ``.unwrapped``;
  - native vector env ``gym.make_vec("ShearBand-v0", num_envs=N)`` at N = 16 and 256 (its
    default ``parallel="auto"``), and at N = 256 with ``parallel=True`` and ``False``;
  - ``SyncVectorEnv`` over single envs (``vectorization_mode="sync"``) at N = 16 and 256;
  - the SB3 adapter ``make_sb3_vec_env`` at N = 256 (step_async + step_wait);
  - ``ShearBand-v1``'s native vector env at N = 256 (16-step budgets, so its NEXT_STEP
    autoresets are in the timing), without and with ``lookahead=True`` (21 exact band searches
    per lattice and step on top of the step's own);
  - the bare kernel: ``BatchState.advance(1, u, ab, parallel=True)`` on N lattices with
    pre-drawn uniforms and the refresh ranges of the vector-env rows' actions (what one vector
    step cannot avoid), with 64 steps per call, and on one thread;
  - Gymnasium's CartPole: single env and its native vector env at N = 16 and 256, for scale.
Actions are drawn once, before timing. The rows are timed in turn, several rounds over, and each
keeps its best round (the least disturbed by other processes; the median is in the JSON); an
env-step is one lattice advanced by one step.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import shear_env  # noqa: E402
from core.batch import BatchState  # noqa: E402
from shear_env import ENV_ID, ENV_ID_V1  # noqa: E402


def calibrate(step, min_time: float) -> int:
    """Calls of ``step()`` that take about ``min_time`` seconds."""
    step()
    calls = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(calls):
            step()
        dt = time.perf_counter() - t0
        if dt >= min_time / 4:
            return max(1, int(calls * min_time / max(dt, 1e-9)))
        calls *= 2


def measure(cases: dict, min_time: float, rounds: int) -> dict[str, dict]:
    """Env-steps per second of each case ``name: (step, env_steps_per_call)``.

    The cases are timed in turn, ``rounds`` times over (so that a disturbance by another
    process hits all of them alike); each keeps its best and median round.
    """
    calls = {name: calibrate(step, min_time) for name, (step, _) in cases.items()}
    rates: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(rounds):
        for name, (step, per_call) in cases.items():
            t0 = time.perf_counter()
            for _ in range(calls[name]):
                step()
            rates[name].append(calls[name] * per_call / (time.perf_counter() - t0))
    return {
        name: {"best": max(r), "median": float(np.median(r)), "calls": calls[name]}
        for name, r in rates.items()
    }


def cycled_actions(env, count: int):
    """Reset ``env`` with seed 0 and return a function giving ``count`` sampled actions in
    turn (sampled up front: the timing is the env's, not the sampler's)."""
    env.reset(seed=0)
    env.action_space.seed(0)
    return itertools.cycle([env.action_space.sample() for _ in range(count)]).__next__


def single_env(make):
    env = make()
    action = cycled_actions(env, 1024)

    def step():
        _, _, term, trunc, _ = env.step(action())
        if term or trunc:
            env.reset()

    return step, 1


def vector_env(env, n):
    action = cycled_actions(env, 8)
    return (lambda: env.step(action())), n


def sb3_env(n):
    env = shear_env.make_sb3_vec_env(n, seed=0)
    env.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (8, n, 2)).astype(np.float32)
    k = [0]

    def step():
        k[0] = (k[0] + 1) & 7
        env.step_async(actions[k[0]])
        env.step_wait()

    return step, n


def bare_kernel(n, nsteps, parallel=True):
    """``BatchState.advance`` alone, with the refresh ranges of the vector-env rows' actions."""
    env = shear_env.ShearBandVectorEnv(n)
    env.action_space.seed(0)
    abs_ = [
        shear_env.refresh_from_action(env.action_space.sample(), "center_width")[:, None, :]
        for _ in range(8)
    ]
    state = BatchState(env.config, n)
    rng = np.random.default_rng(0)
    for i in range(n):
        state.reset(i, rng)
    u = rng.random((n, nsteps, env.config.lx))
    k = [0]

    def step():
        k[0] = (k[0] + 1) & 7
        state.advance(nsteps, u, abs_[k[0]], parallel=parallel)

    return step, n * nsteps


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short timings (a smoke run)")
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    args = ap.parse_args(argv)
    min_time, rounds = (0.05, 2) if args.quick else (0.5, 7)

    shear = {
        "single env, gym.make": single_env(lambda: gym.make(ENV_ID)),
        "single env, unwrapped": single_env(lambda: gym.make(ENV_ID).unwrapped),
        "native vector env, N=16": vector_env(gym.make_vec(ENV_ID, 16), 16),
        "native vector env, N=256": vector_env(gym.make_vec(ENV_ID, 256), 256),
        "native vector env, N=256, parallel=True": vector_env(
            gym.make_vec(ENV_ID, 256, parallel=True), 256
        ),
        "native vector env, N=256, parallel=False": vector_env(
            gym.make_vec(ENV_ID, 256, parallel=False), 256
        ),
        "SyncVectorEnv of single envs, N=16": vector_env(
            gym.make_vec(ENV_ID, 16, vectorization_mode="sync"), 16
        ),
        "SyncVectorEnv of single envs, N=256": vector_env(
            gym.make_vec(ENV_ID, 256, vectorization_mode="sync"), 256
        ),
        "SB3 adapter make_sb3_vec_env, N=256": sb3_env(256),
        "ShearBand-v1 native vector env, N=256": vector_env(gym.make_vec(ENV_ID_V1, 256), 256),
        "ShearBand-v1 native vector env, N=256, lookahead": vector_env(
            gym.make_vec(ENV_ID_V1, 256, lookahead=True), 256
        ),
        "bare kernel BatchState.advance, N=16": bare_kernel(16, 1),
        "bare kernel BatchState.advance, N=256": bare_kernel(256, 1),
        "bare kernel, N=256, 64 steps per call": bare_kernel(256, 64),
        "bare kernel, N=256, serial": bare_kernel(256, 1, parallel=False),
    }
    cartpole = {
        "CartPole single env, gym.make": single_env(lambda: gym.make("CartPole-v1")),
        **{
            f"CartPole native vector env, N={n}": vector_env(
                gym.make_vec("CartPole-v1", n, vectorization_mode="vector_entry_point"), n
            )
            for n in (16, 256)
        },
    }
    load_before = os.getloadavg()
    rows = measure(shear, min_time, rounds)
    rows.update(measure(cartpole, min_time, rounds))
    load_after = os.getloadavg()

    print(
        f"ShearBand-v0 (-v1 where named), 16 x 16 site lattice; numba threads: "
        f"{numba.get_num_threads()}"
    )
    for name, result in rows.items():
        if name.startswith("CartPole") and not name.endswith("gym.make"):
            pass
        elif name.startswith("CartPole"):
            print("Gymnasium CartPole-v1, for scale")
        us = 1e6 / result["best"]
        print(f"  {name:<44} {result['best']:>12,.0f} env-steps/s   {us:8.3f} us/env-step")
    print(f"load average before/after: {load_before[0]:.2f} / {load_after[0]:.2f}")

    best = {k: v["best"] for k, v in rows.items()}
    bare_par, bare_ser = (
        best["bare kernel BatchState.advance, N=256"],
        best["bare kernel, N=256, serial"],
    )
    ratios = {
        "native256_cost_over_faster_bare256": max(bare_par, bare_ser)
        / best["native vector env, N=256"],
        "native256_parallel_cost_over_bare_parallel": bare_par
        / best["native vector env, N=256, parallel=True"],
        "native256_serial_cost_over_bare_serial": bare_ser
        / best["native vector env, N=256, parallel=False"],
        "native256_over_sync256": best["native vector env, N=256"]
        / best["SyncVectorEnv of single envs, N=256"],
        "native16_over_sync16": best["native vector env, N=16"]
        / best["SyncVectorEnv of single envs, N=16"],
    }
    r = ratios
    print(
        f"native N=256 (auto): {r['native256_cost_over_faster_bare256']:.2f}x the cost per "
        f"env-step of the faster bare kernel (target <= 2; parallel/parallel "
        f"{r['native256_parallel_cost_over_bare_parallel']:.2f}x, serial/serial "
        f"{r['native256_serial_cost_over_bare_serial']:.2f}x); "
        f"{r['native256_over_sync256']:.1f}x SyncVectorEnv's throughput (target >= 10); "
        f"N=16: {r['native16_over_sync16']:.1f}x Sync"
    )
    result = {
        "rows": rows,
        "ratios": ratios,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "numba_threads": numba.get_num_threads(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "numba": numba.__version__,
            "gymnasium": gym.__version__,
        },
        "command": " ".join(["python", "benchmarks/bench_env.py", *(argv or sys.argv[1:])]),
        "quick": args.quick,
        "load_average_1min": [load_before[0], load_after[0]],
    }
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
