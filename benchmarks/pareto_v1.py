"""Score against decision-time compute for the ``ShearBand-v1`` reference solvers and agents.

    python benchmarks/pareto_v1.py measure --lx 16 --ly 16 --episodes 200
    python benchmarks/pareto_v1.py measure --lx 32 --ly 32 --episodes 100 --policies beam16,...
    python benchmarks/pareto_v1.py figure

``measure`` plays every named policy (default: all of ``shear_env.reference.POLICIES``) on
fresh seeds drawn from the OS's entropy (``shear_env.checks.draw_fresh_seeds``), one thread,
through ``shear_env.reference.run_episodes``, and merges the run into
``benchmarks/results/search_v1.json`` (the layout of ``python -m shear_env.reference --out``:
``runs[key]`` with the config, seeds, version, summary and per-seed data), saving after each
policy. The tuned policies take their parameters from ``benchmarks/results/reference_v1.json``
(tuning seeds 0:64). Each policy is first played on two warm-up seeds (numba compilation), then
timed: ``decision_ms`` is wall time inside ``policy.act`` per episode, ``decision_cpu_ms`` its
process CPU time.

``figure`` draws ``docs/figures/v1_pareto.png``: per lattice, the normalised mean (planner = 1,
noop = 0; 95 % stratified bootstrap interval, the tables' ``shear_env.scoring.score``) against
the decision-time compute per episode in multiples of greedy's (``21 * budget`` band searches;
log axis; policies with no band search at the left edge), the Pareto front marked. It reads
``benchmarks/results/reference_v1_fresh.json`` (``python -m shear_env.reference``) and
``benchmarks/results/search_v1.json``, whichever exist (the fresh reference file first for a
policy in both), and the learned agents' ``agents/models/*.eval.json`` (their compute: the
``compute`` their evaluation reports, else 21 band searches per step when their observation
carries the look-ahead entries, else 0).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

RESULTS = ROOT / "benchmarks" / "results"
SEARCH_JSON = RESULTS / "search_v1.json"
FRESH_JSON = RESULTS / "reference_v1_fresh.json"
TUNED_JSON = RESULTS / "reference_v1.json"
FIGURE = ROOT / "docs" / "figures" / "v1_pareto.png"
ZERO_X = 0.01  # where policies without band searches sit on the log axis
Y_MIN = 0.7  # policies below this normalised mean are listed, not drawn
NK_GREEDY = 21  # greedy's band searches per step


def _budget(bench) -> int:
    from shear_env.reference import env_view

    env = bench.make(1)
    bench.reset(env, [0], None)
    return env_view(env).budget


def _rel(p: Path) -> str:
    try:
        return str(p.resolve().relative_to(ROOT))
    except ValueError:
        return p.name


def _key(d: dict) -> str:
    return json.dumps(d, sort_keys=True)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


# --- measure -----------------------------------------------------------------------------------
def measure(args) -> int:
    from core import __version__
    from shear_env import reference as R
    from shear_env.checks import draw_fresh_seeds

    names = args.policies.split(",") if args.policies else list(R.POLICIES)
    bad = [p for p in names if p not in R.POLICIES]
    if bad:
        raise SystemExit(f"unknown policies {bad}; allowed: {', '.join(R.POLICIES)}")
    for need in ("noop", "planner"):  # the normalisation
        if need not in names:
            names.insert(0, need)
    kwargs = {"lx": args.lx, "ly": args.ly}
    bench = R.Bench(R.ENV_V1, kwargs)
    tuned: dict = {}
    if TUNED_JSON.is_file():
        tkey = _key({"env": R.ENV_V1, "kwargs": kwargs, "tune_seeds": [0, 64]})
        tuned = json.loads(TUNED_JSON.read_text()).get("tuned", {}).get(tkey, {}).get("params", {})
    missing = [p for p in names if p in R.TUNED and p not in tuned]
    if missing:
        tuned.update(R.tune(bench, range(0, 64), missing))
    data = json.loads(SEARCH_JSON.read_text()) if SEARCH_JSON.is_file() else {"runs": {}}
    command = "python benchmarks/pareto_v1.py " + " ".join(sys.argv[1:] or ["measure"])
    results: dict = {}
    old = [k for k, r in data["runs"].items() if (r["config"]["lx"], r["config"]["ly"]) ==
           (args.lx, args.ly)] if args.append else []  # fmt: skip
    if old:  # the latest run of this lattice: its seeds, and its policies' per-seed data
        key = old[-1]
        run = data["runs"][key]
        seeds = run["seeds"]
        run.setdefault("commands", [run.pop("command", "")]).append(command)
        rows = run["summary"]["policies"]
        for name, per in run["per_seed"]["policies"].items():
            comp = rows[name].get("compute", {})
            results[name] = {
                **{k: np.asarray(v, np.float64) for k, v in per.items()},
                "greedy_dps": NK_GREEDY * _budget(bench),
                "decision_ms": comp.get("decision_ms_per_episode"),
                "decision_cpu_ms": comp.get("decision_cpu_ms_per_episode"),
            }
        ref = R.run_episodes(bench, R.build_policy("noop", tuned), seeds)
        for res in results.values():
            for k in ("upper_bound", "rho_init", "stress_limit"):
                res[k] = ref[k]
        names = [p for p in names if p not in results or p in args.policies.split(",")]
    else:
        seeds = [int(s) for s in draw_fresh_seeds(args.episodes)]
        config = {"env": R.ENV_V1, **kwargs, "options": {}, "draw": f"fresh:{args.episodes}",
                  "threads": os.environ.get("NUMBA_NUM_THREADS")}  # fmt: skip
        key = _key({**config, "t": time.strftime("%Y-%m-%dT%H:%M:%S")})
        run = {"version": __version__, "commands": [command], "config": config, "seeds": seeds}
    run["tuned_params"] = {k: tuned[k] for k in R.TUNED if k in tuned}
    run["dp_units"] = "band searches (one per look-ahead value, one per simulated step)"
    for name in names:
        t0 = time.perf_counter()
        R.run_episodes(bench, R.build_policy(name, tuned), seeds[:2])  # compile, warm caches
        pol = R.build_policy(name, tuned)
        res = results[name] = R.run_episodes(bench, pol, seeds)
        if hasattr(pol, "predicted"):  # the beam: its plan's predicted return, replayed
            res["replay_exact"] = bool(np.array_equal(pol.predicted, res["return"]))
        print(f"{name}: mean return {res['return'].mean():.4f}, "
              f"{res['dp_count'].mean():.0f} band searches/episode, "
              f"{res['decision_cpu_ms']:.1f} ms CPU/episode ({time.perf_counter() - t0:.0f} s)",
              flush=True)  # fmt: skip
        summary = R.summarise({k: dict(v) for k, v in results.items()})
        run["summary"] = summary
        run["per_seed"] = {
            "rho_init": results[name]["rho_init"],
            "stress_limit": results[name]["stress_limit"],
            "upper_bound": results[name]["upper_bound"],
            "policies": {
                k: {m: v[m] for m in ("return", "cost", "dead_time", "dp_count") if m in v}
                for k, v in results.items()
            },
        }
        run["replay_exact"] = {
            **run.get("replay_exact", {}),
            **{k: v["replay_exact"] for k, v in results.items() if "replay_exact" in v},
        }
        data["runs"][key] = run
        data["version"] = __version__
        tmp = SEARCH_JSON.with_suffix(".tmp")
        tmp.write_text(R.dumps(_jsonable(data)) + "\n")  # lists of numbers on one line
        tmp.replace(SEARCH_JSON)
    print(f"wrote {_rel(SEARCH_JSON)}")
    return 0


# --- figure ------------------------------------------------------------------------------------
def norm_ci(ret, noop, plan) -> tuple[float, float]:
    """Normalised mean ``(mean R - mean R_noop) / (mean R_planner - mean R_noop)`` and its
    standard error by the delta method over the per-seed (paired) returns."""
    ret, noop, plan = (np.asarray(x, np.float64) for x in (ret, noop, plan))
    den = float((plan - noop).mean())
    r = float((ret - noop).mean()) / den
    d = ((ret - noop) - r * (plan - noop)) / den
    return r, float(d.std(ddof=1) / math.sqrt(d.size))


def boot_ci(returns: dict[str, list]) -> dict[str, list]:
    """Each policy's 95 % interval of the normalised mean, the stratified bootstrap of the
    benchmark's tables (``shear_env.scoring.score``), so the figure and the tables agree."""
    from shear_env import scoring

    scores = scoring.score({k: np.asarray(v, np.float64) for k, v in returns.items()})
    return {k: v["normalised_mean"]["ci"] for k, v in scores["policies"].items()}


def _points_from_run(run: dict, source: str) -> tuple[str, list[dict]]:
    cfg = run["config"]
    lattice = f"{cfg.get('lx', 16)}x{cfg.get('ly', 16)}"
    if cfg.get("options") or cfg.get("budget") is not None:
        return lattice, []  # corner conditions or another budget: not the headline
    per = run.get("per_seed", {}).get("policies", {})
    pol = run["summary"]["policies"]
    out = []
    if "noop" not in per or "planner" not in per:
        return lattice, out
    ci = boot_ci({k: v["return"] for k, v in per.items()})
    for name, row in pol.items():
        comp = row.get("compute")
        if name not in per:
            continue
        m, se = norm_ci(per[name]["return"], per["noop"]["return"], per["planner"]["return"])
        out.append({"name": name, "norm": m, "se": se, "ci": ci.get(name),
                    "n": len(per[name]["return"]),
                    "x": None if comp is None else comp["x_greedy"], "source": source,
                    "cpu_ms": None if comp is None else comp.get("decision_cpu_ms_per_episode"),
                    "learned": False})  # fmt: skip
    return lattice, out


def _agent_points() -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for path in sorted((ROOT / "agents" / "models").glob("*.eval.json")):
        d = json.loads(path.read_text())
        if d.get("env_id") != "ShearBand-v1" or "default" not in d:
            continue
        kw = d.get("env_kwargs", {})
        ret = d["default"].get("returns", {})
        if not all(k in ret for k in ("ppo", "noop", "planner")):
            continue
        m, se = norm_ci(ret["ppo"], ret["noop"], ret["planner"])
        ci = boot_ci({k: ret[k] for k in ("ppo", "noop", "planner")})["ppo"]
        comp = d["default"].get("policies", {}).get("ppo", {}).get("compute")
        x = comp["x_greedy"] if comp else (1.0 if kw.get("lookahead") else 0.0)
        lattice = f"{kw.get('lx', 16)}x{kw.get('ly', 16)}"
        name = path.name.removesuffix(".eval.json")
        out.setdefault(lattice, []).append({"name": name, "norm": m, "se": se, "ci": ci, "x": x,
                                            "n": len(ret["ppo"]), "source": _rel(path),
                                            "learned": True})  # fmt: skip
    return out


def collect() -> dict[str, list[dict]]:
    """Per lattice, one point per policy: from the fresh reference file first, then the
    search file (its latest run per lattice), then the agents."""
    panels: dict[str, dict[str, dict]] = {}
    for path in (FRESH_JSON, SEARCH_JSON):
        if not path.is_file():
            continue
        runs = json.loads(path.read_text()).get("runs", {})
        for run in runs.values():  # later runs of the same file replace earlier ones
            lattice, pts = _points_from_run(run, _rel(path))
            for p in pts:
                have = panels.setdefault(lattice, {}).get(p["name"])
                if have is None or have["source"] == p["source"]:
                    panels[lattice][p["name"]] = p
                elif have["x"] is None and p["x"] is not None:
                    have["x"] = p["x"]  # the compute of a policy the fresh file lacks
    for lattice, pts in _agent_points().items():
        for p in pts:
            panels.setdefault(lattice, {})[p["name"]] = p
    return {k: _merge([p for p in v.values() if p["x"] is not None])
            for k, v in sorted(panels.items())}  # fmt: skip


def _merge(points: list[dict]) -> list[dict]:
    """One point for policies with the same score and compute (e.g. ``planner_first1`` and
    ``shortlist_all``, the same policy), named ``a = b``."""
    out: list[dict] = []
    for p in points:
        same = next((q for q in out if q["source"] == p["source"] and q["x"] == p["x"]
                     and abs(q["norm"] - p["norm"]) < 1e-9), None)  # fmt: skip
        if same is None:
            out.append(dict(p))
        else:
            same["name"] += f" = {p['name']}"
    return out


def pareto_front(points: list[dict]) -> list[dict]:
    """The points no other point beats on both axes (higher score at no more compute)."""
    pts = sorted(points, key=lambda p: (p["x"], -p["norm"]))
    front, best = [], -math.inf
    for p in pts:
        if p["norm"] > best:
            front.append(p)
            best = p["norm"]
    return front


def _spread(points: list[dict], gap: float) -> dict[int, float]:
    """Label heights: each point's score, moved apart so that labels of points within 0.6
    decades of compute are at least ``gap`` apart (top to bottom, in score order)."""
    out: dict[int, float] = {}
    placed: list[tuple[float, float]] = []  # (log10 x, label y)
    for p in sorted(points, key=lambda p: -p["norm"]):
        lx = math.log10(max(p["x"], ZERO_X))
        y = p["norm"]
        for qx, qy in sorted(placed, key=lambda q: -q[1]):
            if abs(qx - lx) < 0.6 and y > qy - gap:
                y = qy - gap
        placed.append((lx, y))
        out[id(p)] = y
    return out


def figure(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = collect()
    if not panels:
        raise SystemExit(f"no results: run `measure` first ({_rel(SEARCH_JSON)})")
    fig, axes = plt.subplots(1, len(panels), figsize=(8 * len(panels), 6.5), squeeze=False)
    for ax, (lattice, pts) in zip(axes[0], panels.items(), strict=True):
        front = pareto_front(pts)
        on = {p["name"] for p in front}
        shown = [p for p in pts if p["norm"] >= Y_MIN]
        top = max(p["norm"] + 2 * p["se"] for p in pts) + 0.02
        labels = _spread(shown, 0.022 * (top - Y_MIN) / 0.35)
        for p in shown:
            x = max(p["x"], ZERO_X)
            color = "tab:red" if p["learned"] else ("tab:blue" if p["name"] in on else "0.45")
            lo, hi = p.get("ci") or (p["norm"] - 1.96 * p["se"], p["norm"] + 1.96 * p["se"])
            yerr = [[max(p["norm"] - lo, 0.0)], [max(hi - p["norm"], 0.0)]]
            ax.errorbar(x, p["norm"], yerr=yerr, fmt="s" if p["learned"] else "o",
                        color=color, ms=5, capsize=2, lw=1)  # fmt: skip
            ax.annotate(p["name"].removeprefix("ShearBand-v1_"), (x, p["norm"]), fontsize=7,
                        xytext=(x * 1.25, labels[id(p)]), color=color, va="center",
                        arrowprops={"arrowstyle": "-", "color": color, "lw": 0.4,
                                    "shrinkA": 0, "shrinkB": 3})  # fmt: skip
        fx = [max(p["x"], ZERO_X) for p in front]
        fy = [p["norm"] for p in front]
        ax.step(fx + [fx[-1] * 3], fy + [fy[-1]], where="post", color="tab:blue", lw=0.8,
                alpha=0.6, label="Pareto front (blue: on it)")  # fmt: skip
        ax.axhline(1.0, color="0.7", lw=0.6, ls="--")
        ax.set_xscale("log")
        ax.set_xlim(ZERO_X / 2, None)
        ticks = [ZERO_X] + [t for t in (1, 10, 100, 1e3, 1e4, 1e5) if t <= 2 * max(fx)]
        ax.set_xticks(ticks, ["0"] + [f"{t:g}" for t in ticks[1:]])
        ax.set_xlabel("decision-time compute per episode, in multiples of greedy's "
                      "(21 band searches per step)")  # fmt: skip
        ax.set_ylabel("normalised mean (noop 0, planner 1), 95 % CI")
        n = max(p["n"] for p in pts)
        ax.set_title(f"ShearBand-v1 {lattice}, default conditions (up to {n} episodes)")
        ax.set_ylim(Y_MIN, top)
        low = [p for p in pts if p["norm"] < Y_MIN]
        if low:
            text = "below the axis: " + ", ".join(f"{p['name']} {p['norm']:.2f}" for p in low)
            ax.text(0.01, 0.01, text, transform=ax.transAxes, fontsize=7, color="0.35")
        srcs = sorted({p["source"] for p in pts})
        ax.text(0.01, 0.99, "\n".join(srcs), transform=ax.transAxes, fontsize=6, va="top",
                color="0.35")  # fmt: skip
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=130)
    print(f"wrote {_rel(FIGURE)}")
    for lattice, pts in panels.items():
        print(lattice)
        for p in sorted(pts, key=lambda p: p["x"]):
            print(f"  {p['name']:18s} {p['norm']:.3f} +- {p['se']:.3f}  x{p['x']:.4g}  "
                  f"{p['source']}")  # fmt: skip
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("measure", help="play the policies on fresh seeds")
    m.add_argument("--lx", type=int, default=16)
    m.add_argument("--ly", type=int, default=16)
    m.add_argument("--episodes", type=int, default=200)
    m.add_argument("--policies", default="", help="comma-separated names (default: all)")
    m.add_argument(
        "--append",
        action="store_true",
        help="add (or redo) the policies in the latest run of this lattice, same seeds",
    )
    sub.add_parser("figure", help="draw docs/figures/v1_pareto.png")
    args = ap.parse_args(argv)
    if args.cmd == "measure":
        os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported
        return measure(args)
    return figure(args)


if __name__ == "__main__":
    sys.exit(main())
