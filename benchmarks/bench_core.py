"""Speed of the simulation core against a tuned reference DP, NumPy and networkx.

    python benchmarks/bench_core.py [--quick] [--out benchmarks/results/core.json]

Prints tables, writes a JSON file and PNG figures (``docs/figures/perf_*.png`` for a full run;
next to the JSON for ``--quick``). What is measured and why: ``docs/performance.md``.

Sections:
  1. reference: tuned single-core numba DPs (periodic site lattice), whole steps looped inside
     numba (refresh from pre-drawn uniforms + band search); the fastest formulation at each L
     is the yardstick. Each formulation's trajectory is asserted equal to ``ShearModel``'s.
  2. ours: ``ShearModel.step()`` (one Python call per step), ``ShearModel.run(n)``, the bare
     ``dp_band`` kernel and the one-shot ``minimal_band``; site and tilted lattices.
  3. baselines: NumPy vectorised per column and networkx (graph build and dijkstra search
     timed apart), same fields, same band asserted.
  4. observables: ``BatchState.advance`` with the ``Recording`` ``run_ensemble`` builds, one
     observable at a time, recorded at every step and at log-spaced times; % over bare.
  5. ensembles: ``run_ensemble`` samples per second with 1 and 2 threads.
Times are per step; "best" is the minimum over repeats (the least disturbed), "median" is kept
in the JSON as a noise gauge.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


import _reference as R  # noqa: E402

from core import ModelConfig, ShearModel, minimal_band, run_ensemble  # noqa: E402
from core import kernels as K  # noqa: E402
from core.batch import BatchState, Recording  # noqa: E402
from core.ensemble import log_times  # noqa: E402

# ---------------------------------------------------------------------------------------------
# timing helpers
# ---------------------------------------------------------------------------------------------


class Timer:
    def __init__(self, min_time: float, repeats: int) -> None:
        self.min_time = min_time
        self.repeats = repeats

    def __call__(self, fn, units: int = 1, repeats: int | None = None, min_time=None) -> dict:
        """Time ``fn()`` (which does ``units`` steps); seconds per unit, best and median."""
        min_time = self.min_time if min_time is None else min_time
        repeats = self.repeats if repeats is None else repeats
        t0 = time.perf_counter()
        fn()  # warm (and calibrate)
        one = max(time.perf_counter() - t0, 1e-9)
        n = max(1, int(math.ceil(min_time / one)))
        per = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            per.append((time.perf_counter() - t0) / (n * units))
        return {"best": min(per), "median": statistics.median(per), "calls": n, "repeats": repeats}


def time_group(fns: dict, rounds: int, min_time: float, seed: int = 0) -> dict:
    """Time several ``name -> (fn, units)`` interleaved: each round runs every ``fn`` (in a
    shuffled order) for at least ``min_time`` seconds; per-unit seconds, best and median.

    Interleaving makes a burst of load from other processes hit all candidates alike, and
    the best of many short rounds is the least disturbed measurement of each.
    """
    calls = {}
    for name, (fn, _units) in fns.items():
        t0 = time.perf_counter()
        fn()  # warm and calibrate
        one = max(time.perf_counter() - t0, 1e-9)
        calls[name] = max(1, int(math.ceil(min_time / one)))
    per: dict[str, list[float]] = {name: [] for name in fns}
    names = list(fns)
    order = np.random.default_rng(seed)
    for _ in range(rounds):
        for j in order.permutation(len(names)):
            name = names[j]
            fn, units = fns[name]
            n = calls[name]
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            per[name].append((time.perf_counter() - t0) / (n * units))
    return {
        name: {
            "best": min(v),
            "median": statistics.median(v),
            "calls": calls[name],
            "repeats": rounds,
            "rounds": v,
        }
        for name, v in per.items()
    }


def machine_info() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import llvmlite.binding as llvm

        host = llvm.get_host_cpu_name()
    except Exception:  # pragma: no cover
        host = "unknown"
    try:
        import networkx

        nxv = networkx.__version__
    except ImportError:
        nxv = None
    return {
        "cpu": cpu,
        "llvm_host_cpu": host,
        "cores": os.cpu_count(),
        "numba_threads": numba.config.NUMBA_NUM_THREADS,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "networkx": nxv,
        "platform": platform.platform(),
        "loadavg_start": os.getloadavg(),
    }


def git_commit() -> str | None:
    """The checkout's commit, with ``+dirty`` when ``core/`` has uncommitted changes."""
    try:
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--", "core"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return None


def cpu_busy_seconds() -> float | None:
    """Busy CPU seconds of the whole machine so far (``/proc/stat``), to gauge other load."""
    try:
        with open("/proc/stat") as f:
            vals = [int(v) for v in f.readline().split()[1:]]
        idle = vals[3] + (vals[4] if len(vals) > 4 else 0)
        return (sum(vals[:8]) - idle) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def own_cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def site(L: int, lattice: str = "site") -> ModelConfig:
    return ModelConfig(lattice=lattice, lx=L, ly=L)


# ---------------------------------------------------------------------------------------------
# 1 + 2. the reference and our public path, timed interleaved at each size
# ---------------------------------------------------------------------------------------------


def reference_stepper(name: str, lattice: str, L: int, seed: int = 11):
    """A reference formulation as a ``(fn, units)`` timing entry, its trajectory first
    asserted equal to ``ShearModel``'s (same seed: initial field, then Lx uniforms a step)."""
    refs = R.REFERENCES if lattice == "site" else R.TILTED_REFERENCES
    dp = refs[name]
    steps = R.make_ref_steps(dp)
    rng = np.random.default_rng(seed)
    field = np.ascontiguousarray(rng.random((L, L)).T)  # the model's initial draw
    u = rng.random((20, L))
    bp = np.zeros((L, L), np.int8)
    scratch = np.zeros((2, L + 2))
    band = np.zeros(L, np.int64)
    dp(field, bp, scratch, band)
    model = ShearModel(site(L, lattice), seed=seed)
    assert np.array_equal(band, model.band), (lattice, name, L, "t=0 band")
    steps(field, band, bp, scratch, u)
    model.run(20)
    assert np.array_equal(band, model.band), (lattice, name, L, "band after 20 steps")
    assert np.array_equal(field, model.rho.T), (lattice, name, L, "field after 20 steps")
    # k steps per call, uniforms pre-drawn (their generation is not counted for the reference)
    k = max(1, int(1e6 // (L * L)))
    uk = rng.random((k, L))
    return (lambda: steps(field, band, bp, scratch, uk)), k


def bench_size(L: int, lattice: str, rounds: int, min_time: float) -> tuple[dict, dict]:
    """Reference formulations and our public entry points at one size, interleaved."""
    refs = R.REFERENCES if lattice == "site" else R.TILTED_REFERENCES
    fns = {f"ref:{name}": reference_stepper(name, lattice, L) for name in refs}
    model = ShearModel(site(L, lattice), seed=3)
    model.run(5)
    k = max(1, int(1e6 // (L * L)))
    st = model._state
    field = st.fields[0].copy()
    bp = np.zeros_like(st.bp[0])
    acc = np.zeros_like(st.acc[0])
    band = np.zeros(L, np.int64)
    stencil = K.SITE if lattice == "site" else K.TILTED
    rho = np.ascontiguousarray(field.T)
    fns["step"] = (model.step, 1)
    fns["run"] = ((lambda: model.run(k)), k)
    fns["dp_band"] = ((lambda: K.dp_band(field, stencil, True, bp, acc, band)), 1)
    fns["minimal_band"] = ((lambda: minimal_band(rho, lattice)), 1)
    t = time_group(fns, rounds, min_time, seed=L)
    row = {name: t[f"ref:{name}"] for name in refs}
    fastest = min(row, key=lambda n: row[n]["best"])
    ref = {"formulations": row, "fastest": fastest, "step": row[fastest]}
    ours = {name: t[name] for name in ("step", "run", "dp_band", "minimal_band")}
    return ref, ours


def probe_512(sizes, rounds: int) -> dict:
    """The ghost-cell site reference at the default and at 512-bit vector width, in a child
    process (the LLVM option is process-wide); ``{L: {"default": s, "512bit": s}}``."""
    try:
        cmd = [sys.executable, str(ROOT / "benchmarks" / "_reference.py"), "--probe-512"]
        cmd += [str(L) for L in sizes] + ["--rounds", str(rounds)]
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        return json.loads(res.stdout.strip().splitlines()[-1])
    except Exception as e:  # the probe is informative only
        print(f"(512-bit probe failed: {e})", file=sys.stderr)
        return {}


def step_anatomy(L: int, rounds: int, min_time: float) -> dict:
    """Where one ``ShearModel.step()`` call spends its time (private attributes: may break).

    Measured: the whole call, the ``BatchState.advance(1)`` it makes, its RNG draw, the bare
    call overhead of the kernel that advance uses (0 steps) and ``dp_band`` alone; derived:
    the rest of ``step()`` (its record and Python glue) and the advance kernel's own work
    besides the band search (refresh, band sum, Hamming count).
    """
    model = ShearModel(site(L), seed=5)
    model.run(3)
    st = model._state
    u = model.rng.random((1, 1, L))
    ab = model._ab
    args = (st.fields, st.bands, st.prevs, st.costs, st.totals, st.ts, st.hams, u, ab)
    if hasattr(st, "lattices"):  # the kernels take the state as one tuple
        kname, kernel = "advance_unrecorded", K.advance_unrecorded
        args = (st.lattices, u, ab, st.params)
    elif hasattr(K, "advance_unrecorded"):  # the lean kernel advance uses without a Recording
        kname, kernel = "advance_unrecorded", K.advance_unrecorded
        args += (st.params, st.bp, st.acc)
    elif hasattr(st, "params"):
        kname, kernel = "advance_serial", K.advance_serial
        args += (st.params, st.bp, st.acc, *st._none.args())
    else:
        kname, kernel = "advance_serial", K.advance_serial
        args += (st.stencil, st.periodic, st.bp, st.acc, *st._none.args())
    field = st.fields[0].copy()
    bp = np.zeros_like(st.bp[0])
    acc = np.zeros_like(st.acc[0])
    band = np.zeros(L, np.int64)
    m = model
    fns = {
        "step() total": (model.step, 1),
        "BatchState.advance(1)": (lambda: st.advance(1, u, ab, parallel=False), 1),
        "rng.random((1, 1, Lx))": (lambda: m.rng.random((1, 1, L)), 1),
        f"{kname}(0 steps): call overhead": (lambda: kernel(0, *args), 1),
        "dp_band alone": (lambda: K.dp_band(field, K.SITE, True, bp, acc, band), 1),
    }
    parts = time_group(fns, rounds, min_time)
    best = {k: v["best"] for k, v in parts.items()}
    rest = best["step() total"] - best["BatchState.advance(1)"] - best["rng.random((1, 1, Lx))"]
    own = best["BatchState.advance(1)"] - best["dp_band alone"]
    parts["derived: rest of step() (record, Python)"] = {"best": max(rest, 0.0)}
    parts["derived: advance(1) - dp_band (call, refresh, sums)"] = {"best": max(own, 0.0)}
    return parts


# ---------------------------------------------------------------------------------------------
# 3. baselines
# ---------------------------------------------------------------------------------------------


def bench_baselines(L: int, timer: Timer, quick: bool, nx_max: int) -> dict:
    rng = np.random.default_rng(100 + L)
    rho = rng.random((L, L))
    ys, _ = minimal_band(rho)
    res = {}
    band_np, _ = R.numpy_band(rho)
    assert np.array_equal(band_np, ys), ("numpy", L)
    res["numpy"] = timer(lambda: R.numpy_band(rho), repeats=3 if L >= 256 else None)
    if L <= nx_max:
        try:
            import networkx  # noqa: F401
        except ImportError:
            return res
        g = R.networkx_graph(rho)
        assert np.array_equal(R.networkx_band(g, L), ys), ("networkx", L)
        big = L >= 256
        reps = 1 if big else 3
        # one call per repeat at large L (seconds each)
        res["networkx_build"] = timer(lambda: R.networkx_graph(rho), repeats=reps, min_time=0.0)
        res["networkx_search"] = timer(
            lambda: R.networkx_band(g, L), repeats=(1 if quick else 2) if big else 3, min_time=0.0
        )
    return res


# ---------------------------------------------------------------------------------------------
# 4. observables
# ---------------------------------------------------------------------------------------------

OBS_LIST = (
    "none",
    "default",
    "avrho",
    "band_density",
    "hamming",
    "width",
    "activity",
    "hamming_hist",
    "snapshots",
)


def make_recording(obs: str, cfg: ModelConfig, steps: int, times: np.ndarray) -> Recording:
    """The Recording ``run_ensemble(observables=(obs,), times=times)`` builds for one sample.

    ``none`` records nothing (no times); every other set records the scalars at ``times``,
    as run_ensemble does (the kernel writes avrho, band_density and hamming together).
    """
    if obs == "none":
        return Recording.none(1, cfg)
    kw = {}
    if obs == "width":
        kw["width"] = True
    elif obs == "activity":
        kw.update(activity=True, x0=cfg.lx // 2)
    elif obs == "hamming_hist":
        kw["hamming_windows"] = np.unique(np.concatenate([[1], log_times(steps + 1, 4)[1:]]))
    elif obs == "snapshots":
        kw.update(snapshot_times=times, snapshot_samples=1)
    return Recording(1, cfg, times, **kw)


def bench_observables(L: int, steps: int, repeats: int) -> dict:
    cfg = site(L)
    rng = np.random.default_rng(9)
    rho0 = rng.random((L, L))
    u = rng.random((1, steps, L))
    ab = np.array([[[0.0, 1.0]]])
    modes = {"every": np.arange(steps + 1), "log": log_times(steps)}
    cases = [(o, m) for o in OBS_LIST for m in modes if not (o == "none" and m == "log")]
    times: dict[tuple[str, str], list[float]] = {c: [] for c in cases}

    warm_u = rng.random((1, 20, L))
    warm_ab = np.array([[[0.0, 1.0]]])

    def once(obs: str, mode: str) -> float:
        st = BatchState(cfg, 1)
        st.set_field(0, rho0)
        rec = make_recording(obs, cfg, steps, modes[mode])
        # warm the state's pages and caches with a few unrecorded steps, then restart at t = 0
        st.advance(20, warm_u, warm_ab, None, parallel=False)
        st.set_field(0, rho0)
        t0 = time.perf_counter()
        st.advance(steps, u, ab, rec, parallel=False)
        dt = time.perf_counter() - t0
        if obs != "none":
            assert rec.rec_ptr[0] == modes[mode].size
        return dt

    for c in cases:  # warm every path
        once(*c)
    order = np.random.default_rng(0)
    # interleaved and shuffled, so that bursts of load hit all cases alike; the bare case, the
    # denominator of every ratio, runs twice a round
    per_round = [*cases, ("none", "every")]
    for _ in range(repeats):
        for j in order.permutation(len(per_round)):
            times[per_round[j]].append(once(*per_round[j]))
    bare = min(times[("none", "every")])
    out = {"steps": steps, "bare_step": bare / steps, "cases": {}}
    for o, m in cases:
        best = min(times[(o, m)])
        out["cases"][f"{o}@{m}"] = {
            "best_step": best / steps,
            "median_step": statistics.median(times[(o, m)]) / steps,
            "over_bare_pct": 100.0 * (best / bare - 1.0),
            "records": int(modes[m].size) if o != "none" else 0,
        }
    # noise gauge: the spread of the bare case itself
    out["bare_spread_pct"] = 100.0 * (statistics.median(times[("none", "every")]) / bare - 1.0)
    return out


# ---------------------------------------------------------------------------------------------
# 5. ensembles
# ---------------------------------------------------------------------------------------------


def bench_ensembles(L: int, steps: int, samples: int, repeats: int) -> dict:
    cfg = site(L)
    out = {"L": L, "steps": steps, "samples": samples}
    run_ensemble(cfg, 10, 2, seed=0, threads=1)  # warm both kernels
    run_ensemble(cfg, 10, 2, seed=0)
    counts = [th for th in (1, 2) if th <= numba.config.NUMBA_NUM_THREADS]
    ts: dict[int, list[tuple[float, float | None]]] = {th: [] for th in counts}
    for _ in range(repeats):  # alternate, so that load from other processes hits both
        for threads in counts:
            b0, c0 = cpu_busy_seconds(), own_cpu_seconds()
            t0 = time.perf_counter()
            run_ensemble(cfg, steps, samples, seed=0, threads=threads)
            dt = time.perf_counter() - t0
            b1, c1 = cpu_busy_seconds(), own_cpu_seconds()
            other = None if b0 is None or b1 is None else max(0.0, (b1 - b0) - (c1 - c0)) / dt
            ts[threads].append((dt, other))
    for threads in counts:
        best, other = min(ts[threads])
        out[f"threads{threads}"] = {
            "seconds": best,
            "median_seconds": statistics.median(t for t, _ in ts[threads]),
            "samples_per_s": samples / best,
            "ns_per_site_step": best / (samples * steps * L * L) * 1e9,
            "other_load_cores_in_best": other,
        }
    if "threads2" in out:
        out["speedup"] = out["threads1"]["seconds"] / out["threads2"]["seconds"]
    return out


# ---------------------------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------------------------


def ns_site(sec: float, L: int) -> float:
    return sec / (L * L) * 1e9


def print_tables(res: dict) -> None:
    m = res["machine"]
    print(f"\nmachine: {m['cpu']} (LLVM host {m['llvm_host_cpu']}), {m['cores']} cores")
    print(f"python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, networkx {m['networkx']}")
    print(f"commit measured: {res.get('commit')}")
    print(f"load average at start {m['loadavg_start']}, at end {m.get('loadavg_end')}")
    other = m.get("other_load_cores")
    if other is not None:
        print(f"other processes used {other:.2f} cores on average during the run (noise gauge)")
    print()

    print("1. tuned reference DP, periodic site lattice, whole steps in numba, ns/site/step")
    names = list(R.REFERENCES)
    print(
        f"{'L':>5} "
        + " ".join(f"{n:>9}" for n in names)
        + "  fastest | probe: padded default, 512-bit"
    )
    for L, r in res["reference"].items():
        cells = " ".join(f"{ns_site(r['formulations'][n]['best'], int(L)):9.3f}" for n in names)
        p = r.get("probe_512")
        ps = (
            f"{ns_site(p['default'], int(L)):7.3f} {ns_site(p['512bit'], int(L)):7.3f}"
            if p
            else "-"
        )
        print(f"{L:>5} {cells}  {r['fastest']:>7} | {ps}")
    tnames = list(R.TILTED_REFERENCES)
    print("   tilted lattice: " + ", ".join(tnames))
    for L, r in res["reference_tilted"].items():
        cells = " ".join(f"{ns_site(r['formulations'][n]['best'], int(L)):9.3f}" for n in tnames)
        print(f"{L:>5} {cells}  {r['fastest']}")

    print("\n2. ours vs the reference: ns/site/step (us/step); ratio = ours / reference")
    hdr = ["reference", "dp_band", "run(n)", "step()", "minimal_band"]
    print(f"{'lattice':>7} {'L':>5} " + " ".join(f"{h:>18}" for h in hdr) + "  step/ref run/ref")
    for key, r in res["ours"].items():
        lattice, L = key.split("@")
        L = int(L)
        ref = res["reference" if lattice == "site" else "reference_tilted"].get(str(L))
        vals = [ref["step"]["best"] if ref else None] + [
            r[k]["best"] for k in ("dp_band", "run", "step", "minimal_band")
        ]
        cells = " ".join(
            f"{ns_site(v, L):8.3f} ({v * 1e6:7.2f})" if v is not None else f"{'-':>18}"
            for v in vals
        )
        ratios = f"  {vals[3] / vals[0]:7.2f} {vals[2] / vals[0]:7.2f}" if ref else ""
        print(f"{lattice:>7} {L:>5} {cells}{ratios}")
    bar = res.get("bar")
    if bar:
        print(
            f"\n   the bar: ShearModel.step at 256x256 = {bar['ratio']:.2f} x the reference step "
            f"(limit 1.5): {'PASS' if bar['ratio'] <= 1.5 else 'FAIL'}"
        )
        if "ratio_paired_median" in bar:
            q1, q3 = bar["ratio_paired_quartiles"]
            print(
                f"   round by round (step / reference in the same round): median "
                f"{bar['ratio_paired_median']:.2f}, quartiles {q1:.2f} - {q3:.2f}"
            )

    if res.get("anatomy"):
        print("\n   anatomy of one ShearModel.step() call, us (best)")
        for L, parts in res["anatomy"].items():
            print(f"   L={L}: " + "; ".join(f"{k} {v['best'] * 1e6:.2f}" for k, v in parts.items()))

    print(
        "\n3. baselines (one band search), ns/site (ms per search); x = baseline / ShearModel.step"
    )
    print(f"{'L':>5} {'numpy':>22} {'networkx search':>24} {'networkx build':>24}")
    for L, r in res["baselines"].items():
        L = int(L)
        ours = res["ours"][f"site@{L}"]["step"]["best"]
        cells = []
        for k in ("numpy", "networkx_search", "networkx_build"):
            if k in r:
                v = r[k]["best"]
                cells.append(f"{ns_site(v, L):8.1f} ({v * 1e3:7.2f}) {v / ours:6.0f}x")
            else:
                cells.append(f"{'-':>22}")
        print(f"{L:>5} " + "  ".join(cells))

    print("\n4. observables: % over the bare step (best of repeats), recorded at every step | log")
    for L, r in res["observables"].items():
        print(
            f"   L={L}, {r['steps']} steps, bare {r['bare_step'] * 1e6:.2f} us/step "
            f"(bare median - best: {r['bare_spread_pct']:.1f}%)"
        )
        for o in OBS_LIST:
            c = r["cases"]
            ev = c.get(f"{o}@every")
            lg = c.get(f"{o}@log")
            evs = f"{ev['over_bare_pct']:+7.1f}%" if ev else "       -"
            lgs = f"{lg['over_bare_pct']:+7.1f}%" if lg else "       -"
            print(f"   {o:>14} {evs} | {lgs}")

    e = res.get("ensembles")
    if e:
        print(f"\n5. run_ensemble {e['L']}x{e['L']}, {e['steps']} steps, {e['samples']} samples")
        for th in (1, 2):
            r = e.get(f"threads{th}")
            if r:
                oth = r.get("other_load_cores_in_best")
                print(
                    f"   threads={th}: {r['seconds']:.3f} s, {r['samples_per_s']:.1f} samples/s, "
                    f"{r['ns_per_site_step']:.3f} ns/site/step"
                    + (f" (other processes: {oth:.2f} cores)" if oth is not None else "")
                )
        if "speedup" in e:
            print(f"   speed-up 2 vs 1 thread: {e['speedup']:.2f}x")


def markdown_tables(res: dict) -> str:
    """The result tables as Markdown (for ``docs/performance.md``)."""
    out = []
    m = res["machine"]
    out.append(
        f"Machine: {m['cpu']} (LLVM host `{m['llvm_host_cpu']}`), {m['cores']} cores; "
        f"Python {m['python']}, NumPy {m['numpy']}, numba {m['numba']}, "
        f"networkx {m['networkx']}; core at commit `{res.get('commit')}`. Other processes used "
        f"{m.get('other_load_cores', float('nan')):.2f} cores on average during the run.\n"
    )
    names = list(R.REFERENCES)
    out.append("**Reference formulations** (periodic site lattice, ns/site/step, best of rounds)\n")
    out.append(
        "| L | " + " | ".join(names) + " | fastest | probe: padded, default width "
        "| probe: padded, 512-bit |"
    )
    out.append("|" + "---|" * (len(names) + 4))
    for L, r in res["reference"].items():
        cells = [f"{ns_site(r['formulations'][n]['best'], int(L)):.3f}" for n in names]
        p = r.get("probe_512") or {}
        pd = f"{ns_site(p['default'], int(L)):.3f}" if p else "-"
        pw = f"{ns_site(p['512bit'], int(L)):.3f}" if p else "-"
        out.append(f"| {L} | " + " | ".join(cells) + f" | {r['fastest']} | {pd} | {pw} |")
    tn = list(R.TILTED_REFERENCES)
    out.append("\n| tilted L | " + " | ".join(tn) + " | fastest |")
    out.append("|" + "---|" * (len(tn) + 2))
    for L, r in res["reference_tilted"].items():
        cells = [f"{ns_site(r['formulations'][n]['best'], int(L)):.3f}" for n in tn]
        out.append(f"| {L} | " + " | ".join(cells) + f" | {r['fastest']} |")

    out.append("\n**Ours against the reference**: ns/site/step (us/step)\n")
    out.append(
        "| lattice | L | reference | `dp_band` | `ShearModel.run(n)` | `ShearModel.step()` "
        "| `minimal_band` | step / ref | run / ref | dp_band / ref |"
    )
    out.append("|" + "---|" * 10)
    for key, r in res["ours"].items():
        lattice, L = key.split("@")
        L = int(L)
        ref = res["reference" if lattice == "site" else "reference_tilted"][str(L)]["step"]
        vals = [ref["best"]] + [r[k]["best"] for k in ("dp_band", "run", "step", "minimal_band")]
        cells = [f"{ns_site(v, L):.3f} ({v * 1e6:.2f})" for v in vals]
        rat = [f"{vals[3] / vals[0]:.2f}", f"{vals[2] / vals[0]:.2f}", f"{vals[1] / vals[0]:.2f}"]
        out.append(f"| {lattice} | {L} | " + " | ".join(cells + rat) + " |")

    if res.get("anatomy"):
        keys = list(next(iter(res["anatomy"].values())))
        out.append("\n**Anatomy of one `ShearModel.step()`** (us, best of rounds)\n")
        out.append("| part | " + " | ".join(f"L = {L}" for L in res["anatomy"]) + " |")
        out.append("|" + "---|" * (len(res["anatomy"]) + 1))
        for k in keys:
            cells = [f"{parts[k]['best'] * 1e6:.2f}" for parts in res["anatomy"].values()]
            out.append(f"| {k} | " + " | ".join(cells) + " |")

    out.append(
        "\n**Baselines**, one band search: ns/site (ms per search) and the ratio to "
        "`ShearModel.step()` (to `minimal_band` in brackets)\n"
    )
    out.append("| L | NumPy | networkx dijkstra | networkx graph build |")
    out.append("|---|---|---|---|")
    for L, r in res["baselines"].items():
        L = int(L)
        ours = res["ours"][f"site@{L}"]
        cells = []
        for k in ("numpy", "networkx_search", "networkx_build"):
            if k in r:
                v = r[k]["best"]
                a = v / ours["step"]["best"]
                b = v / ours["minimal_band"]["best"]
                cells.append(f"{ns_site(v, L):.0f} ({v * 1e3:.2f} ms): {a:.0f}x ({b:.0f}x)")
            else:
                cells.append("-")
        out.append(f"| {L} | " + " | ".join(cells) + " |")

    out.append("\n**Observables**: % over the bare step, recorded at every step / at log times\n")
    obs = res["observables"]
    out.append(
        "| observable | "
        + " | ".join(f"{L}x{L} every step | {L}x{L} log times" for L in obs)
        + " |"
    )
    out.append("|" + "---|" * (2 * len(obs) + 1))
    for o in OBS_LIST:
        cells = []
        for r in obs.values():
            for mode in ("every", "log"):
                c = r["cases"].get(f"{o}@{mode}")
                cells.append(f"{c['over_bare_pct']:+.1f}%" if c else "-")
        label = "none (bare)" if o == "none" else o
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    cells = []
    for r in obs.values():
        cells += [f"{r['bare_step'] * 1e6:.2f} us/step ({r['steps']} steps)", ""]
    out.append("| bare step | " + " | ".join(cells) + " |")
    cells = []
    for r in obs.values():
        cells += [f"{r['bare_spread_pct']:.1f}%", ""]
    out.append("| noise: bare median - best | " + " | ".join(cells) + " |")

    e = res.get("ensembles")
    if e:
        out.append(
            f"\n**Ensembles**: `run_ensemble` {e['L']}x{e['L']}, {e['steps']} steps, "
            f"{e['samples']} samples, default observables\n"
        )
        out.append("| threads | seconds | samples/s | ns/site/step | other processes (cores) |")
        out.append("|---|---|---|---|---|")
        for th in (1, 2):
            r = e.get(f"threads{th}")
            if r:
                oth = r.get("other_load_cores_in_best")
                out.append(
                    f"| {th} | {r['seconds']:.3f} | {r['samples_per_s']:.1f} | "
                    f"{r['ns_per_site_step']:.3f} | "
                    + (f"{oth:.2f}" if oth is not None else "-")
                    + " |"
                )
        if "speedup" in e:
            out.append(f"\nSpeed-up on 2 threads: {e['speedup']:.2f}x.")
    return "\n".join(out) + "\n"


def plot(res: dict, figdir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figdir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(10, 5.2))

    def series(getter, sizes):
        xs, ys = [], []
        for L in sizes:
            v = getter(L)
            if v is not None:
                xs.append(L)
                ys.append(ns_site(v, L))
        return xs, ys

    sizes = sorted(int(L) for L in res["reference"])
    ours = res["ours"]
    base = res["baselines"]
    lines = [
        ("tuned reference step (numba)", lambda L: res["reference"][str(L)]["step"]["best"], "k-o"),
        (
            "reference, 512-bit vectors (probe)",
            lambda L: res["reference"][str(L)].get("step_512bit"),
            "k:",
        ),
        ("ours: dp_band (bare kernel)", lambda L: ours[f"site@{L}"]["dp_band"]["best"], "C0-s"),
        ("ours: ShearModel.run(n)", lambda L: ours[f"site@{L}"]["run"]["best"], "C0--^"),
        ("ours: ShearModel.step()", lambda L: ours[f"site@{L}"]["step"]["best"], "C0-.v"),
        (
            "ours: minimal_band (one-shot, validates + transposes)",
            lambda L: ours[f"site@{L}"]["minimal_band"]["best"],
            "C0:o",
        ),
        ("NumPy, vectorised per column", lambda L: base[str(L)]["numpy"]["best"], "C1-D"),
        (
            "networkx dijkstra (search)",
            lambda L: base[str(L)].get("networkx_search", {}).get("best"),
            "C2-P",
        ),
        (
            "networkx graph build",
            lambda L: base[str(L)].get("networkx_build", {}).get("best"),
            "C2:x",
        ),
    ]
    for label, get, style in lines:
        xs, ys = series(get, sizes)
        if xs:
            ax.plot(xs, ys, style, label=label)
    ax.set_xscale("log", base=2)
    ax.set_xticks(sizes, [str(L) for L in sizes])
    ax.set_yscale("log")
    ax.set_xlabel("L (L x L periodic site lattice)")
    ax.set_ylabel("ns per site per step (one band search)")
    ax.set_title("Band search / time step cost, one core")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    p = figdir / "perf_ns_per_site.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(str(p))

    obs = res["observables"]
    fig, axes = plt.subplots(1, len(obs), figsize=(5.5 * len(obs), 4.2), squeeze=False)
    names = [o for o in OBS_LIST if o != "none"]
    top = 30.0
    for ax, (L, r) in zip(axes[0], obs.items(), strict=True):
        x = np.arange(len(names))
        for dx, mode, label in ((-0.2, "every", "recorded every step"), (0.2, "log", "log-spaced")):
            vals = [r["cases"][f"{o}@{mode}"]["over_bare_pct"] for o in names]
            ax.bar(x + dx, np.clip(vals, -top, top), 0.4, label=label)
            for xi, v in zip(x, vals, strict=True):
                if v > top:
                    ax.text(
                        xi + dx,
                        top * 0.97,
                        f"{v:.0f}%",
                        ha="center",
                        va="top",
                        fontsize=7,
                        rotation=90,
                        color="w",
                    )
        noise = r["bare_spread_pct"]
        ax.axhspan(-noise, noise, color="0.85", zorder=0, label="noise (bare median - best)")
        ax.set_xticks(x, names, rotation=35, ha="right")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_ylim(-top / 3, top)
        ax.set_ylabel("% over the bare step")
        ax.set_title(f"{L}x{L}, {r['steps']} steps, bare {r['bare_step'] * 1e6:.1f} us/step")
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    p = figdir / "perf_observables.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(str(p))
    return paths


def report(res: dict, args, figdir: Path | None) -> None:
    """Print the tables; with ``figdir`` redraw the figures; with ``--markdown`` write them."""
    print_tables(res)
    if figdir is not None and not args.no_plots:
        print("figures:", ", ".join(plot(res, figdir)))
    elif res.get("figures"):
        print("figures:", ", ".join(res["figures"]))
    if args.markdown:
        args.markdown.write_text(markdown_tables(res))
        print(f"markdown tables: {args.markdown}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes and few repeats (~1 min)")
    ap.add_argument("--out", type=Path, default=None, help="JSON path")
    ap.add_argument("--figdir", type=Path, default=None, help="where the PNGs go")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--no-probe", action="store_true", help="skip the 512-bit reference probe")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the tables here")
    ap.add_argument(
        "--from-json",
        type=Path,
        default=None,
        help="measure nothing: redo the tables, figures and --markdown from a results file",
    )
    args = ap.parse_args(argv)
    quick = args.quick
    out = args.out or ROOT / "benchmarks" / "results" / (
        "core_quick.json" if quick else "core.json"
    )
    figdir = args.figdir or (out.parent if quick else ROOT / "docs" / "figures")
    if args.from_json:
        res = json.loads(args.from_json.read_text())
        report(res, args, figdir)
        return 0

    sizes = (32, 64, 256) if quick else (32, 64, 256, 512)
    timer = Timer(min_time=0.05 if quick else 0.2, repeats=3 if quick else 9)
    res: dict = {"quick": quick, "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])}
    res["machine"] = machine_info()
    res["commit"] = git_commit()
    t_start = time.perf_counter()
    busy0, own0 = cpu_busy_seconds(), own_cpu_seconds()

    print("warming up (numba compiles or loads its cache)...", flush=True)
    for L in (8, 64):
        ShearModel(site(L), seed=0).run(3).step()
        ShearModel(site(L, "tilted"), seed=0).run(3).step()
        minimal_band(np.random.default_rng(0).random((L, L)))
    run_ensemble(site(16), 5, 2, seed=0, observables=("width", "activity", "hamming_hist"))

    rounds = 5 if quick else 25
    min_time = 0.02
    print("1+2. reference and ours, interleaved...", flush=True)
    res["reference"], res["reference_tilted"], res["ours"] = {}, {}, {}
    for lattice, lsizes in (("site", sizes), ("tilted", (64, 256))):
        for L in lsizes:
            ref, ours = bench_size(L, lattice, rounds, min_time)
            res["reference" if lattice == "site" else "reference_tilted"][str(L)] = ref
            res["ours"][f"{lattice}@{L}"] = ours
    if not args.no_probe:
        for L, v in probe_512(sizes, rounds).items():
            res["reference"][L]["probe_512"] = v
            res["reference"][L]["step_512bit"] = v["512bit"]
    r256 = res["ours"].get("site@256")
    if r256:
        refstep = res["reference"]["256"]["step"]["best"]
        ref_rounds = res["reference"]["256"]["step"]["rounds"]
        paired = [a / b for a, b in zip(r256["step"]["rounds"], ref_rounds, strict=True)]
        res["bar"] = {
            "ratio": r256["step"]["best"] / refstep,
            "ratio_paired_median": statistics.median(paired),
            "ratio_paired_quartiles": [float(q) for q in np.percentile(paired, [25, 75])],
            "ratio_run": r256["run"]["best"] / refstep,
            "ratio_dp_band_vs_ref_step": r256["dp_band"]["best"] / refstep,
            "limit": 1.5,
        }
    res["anatomy"] = {}
    for L in (32, 256):
        try:
            res["anatomy"][str(L)] = step_anatomy(L, rounds, min_time)
        except Exception as e:  # private attributes moved: skip, it is informative only
            print(f"(step anatomy skipped: {e})", file=sys.stderr)

    print("3. baselines...", flush=True)
    res["baselines"] = {}
    for L in sizes:
        res["baselines"][str(L)] = bench_baselines(L, timer, quick, nx_max=64 if quick else 512)

    print("4. observables...", flush=True)
    res["observables"] = {}
    obs_sizes = ((64, 1000), (256, 80)) if quick else ((64, 4000), (256, 300))
    for L, steps in obs_sizes:
        res["observables"][str(L)] = bench_observables(L, steps, repeats=3 if quick else 15)

    print("5. ensembles...", flush=True)
    res["ensembles"] = bench_ensembles(
        64, steps=640 if quick else 6400, samples=16, repeats=2 if quick else 7
    )

    res["machine"]["loadavg_end"] = os.getloadavg()
    res["wall_seconds"] = time.perf_counter() - t_start
    busy1 = cpu_busy_seconds()
    if busy0 is not None and busy1 is not None:
        other = max(0.0, (busy1 - busy0) - (own_cpu_seconds() - own0))
        res["machine"]["other_load_cores"] = other / res["wall_seconds"]
    out.parent.mkdir(parents=True, exist_ok=True)
    if not args.no_plots:
        res["figures"] = [
            str(Path(p).relative_to(ROOT)) if Path(p).is_relative_to(ROOT) else str(p)
            for p in plot(res, figdir)
        ]
    out.write_text(json.dumps(res, indent=1, default=float) + "\n")
    report(res, args, None)
    print(f"results: {out}  ({res['wall_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
