"""Per-call cost of the small entry points: ``ShearModel.step``, a single env's ``step``, a
64-env vector env's ``step`` and a small ``run_ensemble`` (best of 5 rounds; prints us/s).

Run it from two checkouts in turn to compare commits, e.g.
``PYTHONPATH=OTHER_CHECKOUT python benchmarks/bench_calls.py`` then ``python
benchmarks/bench_calls.py`` (docs/performance.md, "Kernel arguments as two tuples").
"""

from __future__ import annotations

import time

import gymnasium as gym

import shear_env  # noqa: F401  (registers the envs)
from core import ModelConfig, ShearModel, run_ensemble


def best(f, rounds: int = 5) -> float:
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    m = ShearModel(ModelConfig(lx=16, ly=16), seed=1)
    m.run(10)

    def steps():
        for _ in range(2000):
            m.step()

    e = gym.make("ShearBand-v0", lx=16, ly=16)
    e.reset(seed=0)
    a = e.action_space.sample()

    def env_steps():
        for _ in range(2000):
            _, _, term, trunc, _ = e.step(a)
            if term or trunc:
                e.reset()

    ve = gym.make_vec(
        "ShearBand-v0", num_envs=64, vectorization_mode="vector_entry_point", lx=16, ly=16
    )
    ve.reset(seed=0)
    va = ve.action_space.sample()

    def vec_steps():
        for _ in range(200):
            ve.step(va)

    cfg = ModelConfig(lx=64, ly=64)
    obs = ("avrho", "band_density", "hamming", "width")

    def ensemble():
        run_ensemble(cfg, 2000, 8, seed=1, observables=obs, threads=1)

    for f in (steps, env_steps, vec_steps, ensemble):  # compile and warm up
        f()
    print(f"ShearModel.step 16x16: {best(steps) / 2000 * 1e6:.2f} us")
    print(f"env.step 16x16: {best(env_steps) / 2000 * 1e6:.2f} us")
    print(f"vector env (64) step 16x16: {best(vec_steps) / 200 * 1e6:.1f} us")
    print(f"run_ensemble 64x64, 2000 steps, 8 samples: {best(ensemble, 3):.3f} s")


if __name__ == "__main__":
    main()
