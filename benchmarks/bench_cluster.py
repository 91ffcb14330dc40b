"""Scaling of ensembles over cores and Dask workers, and the overhead of checkpointing.

    python benchmarks/bench_cluster.py [--quick] [--out benchmarks/results/cluster.json]

Prints samples per second for: in-process on 1 and 2 threads, a loopback Dask LocalCluster
with 1 and 2 worker processes; and the wall time of a run with and without checkpoints
(every second and every 0.2 s), with the size and write time of one checkpoint.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import core
from core.ensemble import open_client
from core.ensemble.runner import BatchRun, _Runner


def _cpu() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="benchmarks/results/cluster.json")
    args = ap.parse_args()
    L, steps, samples = (64, 6400, 16) if not args.quick else (32, 3200, 8)
    cfg = core.ModelConfig(lx=L, ly=L)
    rep = 1 if args.quick else 3
    core.run_ensemble(cfg, 10, 2, 0)  # compile / load the cache
    rows = {}
    for th in (1, 2):
        dt = _best(lambda th=th: core.run_ensemble(cfg, steps, samples, 0, threads=th), rep)
        rows[f"in-process, {th} thread(s)"] = samples / dt
    for w in (1, 2):
        with open_client("local", workers=w) as client:
            core.run_ensemble(cfg, 10, 2, 0, client=client)  # warm the workers
            dt = _best(lambda c=client: core.run_ensemble(cfg, steps, samples, 0, client=c), rep)
        rows[f"LocalCluster, {w} worker(s)"] = samples / dt
    print(f"ensembles: {L}x{L} site, {steps} steps, {samples} samples ({_cpu()})")
    for k, v in rows.items():
        print(f"  {k:28s} {v:8.2f} samples/s")

    # checkpoint overhead on a larger lattice, where a checkpoint is bigger
    Lc, steps_c, samples_c = (128, 20000, 8) if not args.quick else (64, 4000, 4)
    cfg_c = core.ModelConfig(lx=Lc, ly=Lc)
    ck = {}
    with tempfile.TemporaryDirectory() as d:
        base = _best(lambda: core.run_ensemble(cfg_c, steps_c, samples_c, 0), rep)
        ck["none"] = base
        for every in (1.0, 0.2):
            ck[f"every {every} s"] = _best(
                lambda e=every: core.run_ensemble(
                    cfg_c, steps_c, samples_c, 0, checkpoint=Path(d) / "c.npz", checkpoint_every=e
                ),
                rep,
            )
        plan = core.plan_ensemble(cfg_c, steps_c, samples_c, 0)
        r = _Runner(plan, samples_c, "bench", Path(d) / "one.npz", 1.0)
        r.current = BatchRun(plan, 0, samples_c)
        write = _best(r.save_checkpoint, 5)
        size = (Path(d) / "one.npz").stat().st_size
    print(f"checkpoints: {Lc}x{Lc} site, {steps_c} steps, {samples_c} samples")
    for k, v in ck.items():
        print(f"  {k:12s} {v:7.2f} s  ({100 * (v / base - 1):+5.1f} %)")
    print(f"  one checkpoint: {size / 2**20:.1f} MiB written in {1e3 * write:.1f} ms")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(
        json.dumps(
            {
                "ensemble": {"L": L, "steps": steps, "samples": samples, "samples_per_s": rows},
                "checkpoint": {
                    "L": Lc,
                    "steps": steps_c,
                    "samples": samples_c,
                    "wall_s": ck,
                    "one_write_ms": 1e3 * write,
                    "one_size_bytes": size,
                },
                "version": core.__version__,
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
