"""The command line of the reference solvers: ``python -m shear_env.reference``.

Parses the seeds (``shear_env.checks.parse_seeds``: ``A:B`` or ``fresh:N``), options and env
kwargs, tunes what is missing from the ``--out`` cache, runs every policy on the same episodes,
scores them (``shear_env.scoring``), prints the table and writes the JSON (and figures).
The solvers themselves are ``shear_env.reference``; ``tune`` and ``Bench`` are looked up
there at call time (tests replace them to show that arguments are checked first).
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from core import __version__
from core.config import MAX_SIDE, count_arg
from core.ensemble.storage import atomic_write_text
from core.strict_json import json_safe

from . import reference as R
from . import scoring
from .checks import (
    TUNING_SEEDS,
    check_not_tuning,
    check_output,
    check_output_dir,
    is_fresh,
    parse_seeds,
    seeds_record,
)
from .logs import configure_logging
from .policies import constant_grid
from .reference import (
    CONSTANT_STEP,
    ENV_V0,
    ENV_V1,
    ENVS,
    GUARD_DELTAS,
    POLICIES,
    TUNED,
    V0_POLICIES,
    build_policy,
    env_view,
    run_episodes,
    summarise,
)

log = logging.getLogger("shear_env.reference")  # also when run as __main__
#: the solvers' module, its names looked up at call time (tests replace ``tune`` and ``Bench``;
#: ``tune`` and ``_initial_view`` come through its lazy ``__getattr__``)
_R: Any = R


# --- CLI ---------------------------------------------------------------------------------------
def _seeds(text: str) -> Sequence[int]:
    """``--seeds``: ``A:B`` or ``fresh:N`` (``shear_env.checks.parse_seeds``)."""
    try:
        return parse_seeds(text, "--seeds")
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _tune_seeds(text: str) -> range:
    """``--tune-seeds``: ``A:B`` only (the tuning is cached and must be reproducible)."""
    try:
        r = parse_seeds(text, "--tune-seeds", fresh=False)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    assert isinstance(r, range)
    return r


def _kv(text: str, what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if not text:
        return out
    for item in text.split(","):
        key, sep, val = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise argparse.ArgumentTypeError(
                f"{what} must be KEY=VALUE pairs separated by commas, got {item!r}"
            )
        val = val.strip()
        if ":" in val:  # a range lo:hi
            try:
                out[key] = tuple(float(p) for p in val.split(":"))
            except ValueError:
                raise argparse.ArgumentTypeError(f"{what}: bad range {item!r}") from None
            continue
        for cast in (int, float):
            try:
                out[key] = cast(val)
                break
            except ValueError:
                continue
        else:
            out[key] = {"true": True, "false": False}.get(val.lower(), val)
    return out


def _options(text: str) -> dict[str, Any]:
    opts = _kv(text, "--options")
    for k, v in opts.items():
        if k not in ("rho_init", "stress_limit"):
            raise argparse.ArgumentTypeError(
                f"--options takes rho_init and stress_limit, got {k!r}"
            )
        if not isinstance(v, int | float) or isinstance(v, bool):
            raise argparse.ArgumentTypeError(f"--options {k} must be a number, got {v!r}")
        hi_ok = v < 1.0 if k == "rho_init" else v <= 1.0
        if not (0.0 <= v and hi_ok):
            allowed = "[0, 1)" if k == "rho_init" else "[0, 1]"
            raise argparse.ArgumentTypeError(f"--options {k} must lie in {allowed}, got {v!r}")
        opts[k] = float(v)
    return opts


def _env_kwargs(text: str) -> dict[str, Any]:
    kw = _kv(text, "--env-kwargs")
    for k in ("lx", "ly", "action_mode", "lookahead", "stochastic_refresh", "render_mode"):
        if k in kw:
            hint = f"use --{k}" if k in ("lx", "ly") else "the solvers fix it"
            raise argparse.ArgumentTypeError(f"--env-kwargs may not set {k} ({hint})")
    return kw


#: searches that cost 1,000-70,000 times greedy's compute per episode: run only when named
EXPENSIVE = ("beam16", "beam64", "rollout_planner")


def _policy_list(text: str) -> list[str]:
    names = [p for p in text.replace(",", " ").split() if p]
    bad = [p for p in names if p not in POLICIES]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown policy name(s) {bad or text!r}; allowed: {', '.join(POLICIES)}"
        )
    return list(dict.fromkeys(names))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m shear_env.reference",
        description="Reference solvers of ShearBand-v1 (and v0), every policy on the same seeds: "
        "a table of the scores (shear_env.scoring: normalised mean and IQM with bootstrap "
        "intervals, paired differences to greedy and the planner), returns, costs and dead time.",
    )
    ap.add_argument("--env", default=ENV_V1, choices=ENVS, help="the env id")
    ap.add_argument(
        "--seeds",
        type=_seeds,
        default=range(100000, 100200),
        help="evaluation seeds: START:STOP, or fresh:N (N seeds drawn from OS entropy, none in a "
        "published range; the protocol's choice, see docs/benchmark.md); default 100000:100200",
    )
    ap.add_argument(
        "--tune-seeds",
        type=_tune_seeds,
        default=TUNING_SEEDS,
        help=f"tuning seeds START:STOP (default {TUNING_SEEDS.start}:{TUNING_SEEDS.stop})",
    )
    ap.add_argument(
        "--allow-tuning-seeds",
        action="store_true",
        help="evaluate the tuned policies on seeds that overlap --tune-seeds (refused otherwise)",
    )
    ap.add_argument(
        "--bootstrap-reps",
        type=count_arg(1),
        default=scoring.REPS,
        help=f"bootstrap resamples of the confidence intervals (default {scoring.REPS})",
    )
    ap.add_argument(
        "--lx", type=count_arg(2, MAX_SIDE), default=16, help="columns (band length), >= 2"
    )
    ap.add_argument("--ly", type=count_arg(2, MAX_SIDE), default=16, help="rows, >= 2")
    ap.add_argument("--options", type=_options, default={}, help="rho_init=X,stress_limit=L")
    ap.add_argument("--env-kwargs", type=_env_kwargs, default={}, help="other env keywords")
    ap.add_argument(
        "--policies",
        type=_policy_list,
        default=None,
        help="names, comma separated (default: all but the expensive searches "
        f"{', '.join(EXPENSIVE)}, which run only when named: minutes per 200 episodes on "
        "16 x 16, up to an hour on 32 x 32)",
    )
    ap.add_argument(
        "--horizon", type=count_arg(1), default=None, help="cap the planner's rollouts (steps)"
    )
    ap.add_argument("--retune", action="store_true", help="tune again even if cached in --out")
    ap.add_argument("--json", action="store_true", help="print the run as strict JSON")
    ap.add_argument(
        "--out",
        default=None,
        help="JSON file to merge the run into (and cache the tuning in); its folder must exist; "
        "checked before the work; a fresh-seed run replaces the previous fresh run of the same "
        "configuration",
    )
    ap.add_argument(
        "--trace",
        type=count_arg(0),
        default=1,
        help="the first N episodes of --seeds whose steps are recorded (N <= the number of seeds)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument(
        "--figures",
        default=None,
        metavar="DIR",
        help="instead of running, draw the figures of the --out file into DIR (normalised "
        "returns, actions, performance profiles)",
    )
    return ap


PER_EPISODE = ("return", "cost", "dead_time", "normalised", "dp_count")
CONDITIONS = ("rho_init", "stress_limit", "upper_bound")


def _per_seed(results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per-episode data: the conditions and bound once, the metrics per policy."""
    first = next(iter(results.values()))
    out: dict[str, Any] = {k: first[k] for k in CONDITIONS}
    out["policies"] = {
        name: {k: res[k] for k in PER_EPISODE if k in res} for name, res in results.items()
    }
    return out


def dumps(obj: Any, indent: int = 1, _level: int = 0) -> str:
    """Strict JSON, dicts indented and lists of numbers (or of such lists) on one line."""
    pad = " " * (indent * (_level + 1))
    if isinstance(obj, dict) and obj:
        items = [
            f"{pad}{json.dumps(str(k))}: {dumps(v, indent, _level + 1)}" for k, v in obj.items()
        ]
        return "{\n" + ",\n".join(items) + "\n" + " " * (indent * _level) + "}"
    if isinstance(obj, list) and any(isinstance(v, dict) for v in obj):
        items = [pad + dumps(v, indent, _level + 1) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + " " * (indent * _level) + "]"
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


def run_key(d: dict[str, Any]) -> str:
    return json.dumps(json_safe(d), sort_keys=True)


def _command(argv: Sequence[str]) -> str:
    return shlex.join(["python", "-m", "shear_env.reference", *argv])


PROG = "python -m shear_env.reference"


def _fail(message: str) -> None:
    """The command line's refusal: one line on stderr, exit status 2."""
    print(f"{PROG}: error: {' '.join(str(message).splitlines())}", file=sys.stderr)
    raise SystemExit(2)


def _load(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {"version": __version__, "tuned": {}, "runs": {}}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        _fail(f"cannot read --out {path}: {e}")
    if not isinstance(data, dict) or "runs" not in data or "tuned" not in data:
        _fail(
            f"--out {path} is not a results file of this tool (no 'runs' and 'tuned' keys); "
            "choose another file"
        )
    return data


def _fmt(m: dict[str, float | None] | None, digits: int = 3) -> str:
    if m is None or m.get("mean") is None:
        return "-"
    se = m.get("se")
    return f"{m['mean']:.{digits}f} +- {se:.{digits}f}" if se is not None else f"{m['mean']:.3f}"


def _ci(m: dict[str, Any] | None) -> str:
    """``value [lo, hi]`` of a score, ``-`` if undefined."""
    if not m or m.get("value") is None:
        return "-"
    lo, hi = m.get("ci") or (None, None)
    if lo is None or hi is None or (lo == hi == m["value"]):
        return f"{m['value']:.3f}"
    return f"{m['value']:.3f} [{lo:.3f}, {hi:.3f}]"


def _pd(m: dict[str, Any] | None) -> str:
    """A paired difference ``mean +- se (z)``."""
    if not m or m.get("mean") is None:
        return "-"
    if m.get("se") is None:
        return f"{m['mean']:+.3f}"
    z = "" if m.get("z") is None else f" ({m['z']:.1f})"
    return f"{m['mean']:+.3f} +- {m['se']:.3f}{z}"


def _seed_text(run: dict[str, Any]) -> str:
    src = run.get("seed_source") or {}
    seeds = run["seeds"]
    if src.get("fresh"):
        return f"seeds={src['source']} (fresh, {len(seeds)} episodes)"
    return f"seeds={seeds[0]}:{seeds[-1] + 1} ({len(seeds)} episodes)"


def format_table(run: dict[str, Any]) -> str:
    c = run["config"]
    scores = (run.get("scores") or {}).get("policies", {})
    lines = [
        f"{c['env']} {c['lx']}x{c['ly']} options={c['options'] or 'default distribution'} "
        f"{_seed_text(run)}",
        f"{'policy':<17}{'return':>17}{'normalised mean [95% CI]':>27}{'IQM [95% CI]':>27}"
        f"{'- greedy (z)':>23}{'- planner (z)':>23}{'cost':>16}{'dead time':>16}"
        f"{'s/episode':>10}",
    ]
    for name, row in run["summary"]["policies"].items():
        sc = scores.get(name, {})
        pd = sc.get("paired", {})
        sec = run.get("seconds_per_episode", {}).get(name)
        nm = sc.get("normalised_mean")
        if nm is None and row.get("normalised_of_means") is not None:
            nm = {"value": row["normalised_of_means"], "ci": None}
        lines.append(
            f"{name:<17}{_fmt(row.get('return')):>17}{_ci(nm):>27}{_ci(sc.get('iqm')):>27}"
            f"{_pd(pd.get('greedy') if name != 'greedy' else None):>23}"
            f"{_pd(pd.get('planner') if name != 'planner' else None):>23}"
            f"{_fmt(row.get('cost')):>16}{_fmt(row.get('dead_time')):>16}"
            f"{'-' if sec is None else f'{sec:.4f}':>10}"
        )
    first: dict[str, Any] = next(iter(run["summary"]["policies"].values()), {})
    lines.append(f"{'upper bound':<17}{_fmt(first.get('upper_bound')):>17}")
    for name, p in run.get("tuned_params", {}).items():
        lines.append(f"tuned {name}: {json.dumps(json_safe(p))}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    configure_logging()
    if args.figures is not None:
        if not args.out or not Path(args.out).is_file():
            ap.error("--figures draws the runs of an existing --out FILE; pass --out")
        try:
            check_output_dir(args.figures, "--figures")
        except ValueError as e:
            ap.error(str(e))
        data = _load(Path(args.out))
        try:
            for path in plot_results(data, Path(args.figures)):
                print(f"wrote {path}")
        except OSError as e:
            _fail(f"cannot write into --figures {args.figures}: {e}")
        return 0
    out_path = None
    if args.out is not None:  # before any work; the file is merged into, so it may exist
        if args.out and not Path(args.out).parent.is_dir():
            ap.error(f"--out must be a file in an existing folder, got {args.out!r}")
        try:
            out_path = check_output(args.out, "--out", force=True)
        except ValueError as e:
            ap.error(str(e))
    if args.trace > len(args.seeds):
        ap.error(
            f"--trace {args.trace}: the first N episodes of --seeds are traced, N in 0 ... "
            f"{len(args.seeds)} (the number of --seeds)"
        )
    allowed = POLICIES if args.env == ENV_V1 else V0_POLICIES
    names = args.policies or [p for p in allowed if p not in EXPENSIVE]
    bad = [p for p in names if p not in allowed]
    if bad:
        ap.error(f"policy(ies) {bad} do not apply to {args.env}; allowed: {', '.join(allowed)}")
    if any(p in TUNED for p in names):  # only the tuned policies have seen the tuning seeds
        try:
            check_not_tuning(args.seeds, args.tune_seeds, allow=args.allow_tuning_seeds)
        except ValueError as e:
            ap.error(str(e))
    if args.env == ENV_V0 and args.options:
        ap.error("ShearBand-v0 takes no --options (its conditions are fixed)")
    kwargs = {"lx": args.lx, "ly": args.ly, **args.env_kwargs}
    bench = R.Bench(args.env, kwargs)
    try:
        probe = bench.make(1)
        bench.reset(probe, [0], args.options)
        env_view(probe)
    except (ValueError, TypeError) as e:
        ap.error(str(e))
    horizon = args.horizon
    if args.env == ENV_V0 and horizon is None and "planner" in names:
        horizon = V0_PLANNER_HORIZON
    data = _load(out_path) if out_path else {"version": __version__, "tuned": {}, "runs": {}}
    tune_cfg = {"env": args.env, "kwargs": kwargs, "tune_seeds": [args.tune_seeds.start,
                args.tune_seeds.stop]}  # fmt: skip
    tkey = run_key(tune_cfg)
    cached = {} if args.retune else dict(data["tuned"].get(tkey, {}).get("params", {}))
    need = [p for p in names if p in TUNED and p not in cached]
    from tqdm import tqdm

    seeds = list(args.seeds)
    t0 = time.perf_counter()
    if need:
        n_steps = len(constant_grid(CONSTANT_STEP)) * ("constant" in need)
        n_steps += len(GUARD_DELTAS) * ("guard" in need)
        n_steps += 9 * ("openloop" in need) + 81 * ("percondition" in need)
        with tqdm(total=n_steps, desc="tuning", disable=args.no_progress, leave=False) as bar:
            new = _R.tune(bench, args.tune_seeds, need, progress=bar)
        cached.update(new)
        entry = data["tuned"].setdefault(tkey, {"config": tune_cfg, "params": {}})
        entry["params"].update(new)
        entry["command"] = _command(argv)
        entry["seconds"] = time.perf_counter() - t0
    tune_s = time.perf_counter() - t0
    results: dict[str, dict[str, Any]] = {}
    timing: dict[str, float] = {}
    budget = _R._initial_view(bench, [0]).budget
    with tqdm(
        total=budget * len(names), desc="episodes", disable=args.no_progress, leave=False
    ) as bar:
        for name in names:
            pol = build_policy(name, cached, horizon)
            t1 = time.perf_counter()
            results[name] = run_episodes(
                bench, pol, seeds, args.options, trace=args.trace, progress=bar
            )
            timing[name] = (time.perf_counter() - t1) / len(seeds)
    summary = summarise(results)
    scores = None
    if scoring.NOOP in results and scoring.PLANNER in results:
        t2 = time.perf_counter()
        scores = scoring.score(
            {k: v["return"] for k, v in results.items()}, reps=args.bootstrap_reps
        )
        scores["seconds"] = time.perf_counter() - t2
    run = {
        "version": __version__,
        "command": _command(argv),
        "config": {"env": args.env, **kwargs, "options": args.options, "horizon": horizon},
        "seeds": seeds,
        "seed_source": seeds_record(args.seeds),
        "tune_seeds": [args.tune_seeds.start, args.tune_seeds.stop],
        "allow_tuning_seeds": bool(args.allow_tuning_seeds),
        "scores": scores,
        "tuned_params": {k: cached[k] for k in names if k in cached},
        "summary": summary,
        "seconds_per_episode": timing,
        "tuning_seconds": tune_s,
        "per_seed": _per_seed(results),
        "trace": {name: res["trace"] for name, res in results.items() if "trace" in res},
    }
    run = json_safe(run)
    if args.json:  # stdout holds the JSON alone; the table goes to the log (stderr)
        log.info("%s", format_table(run))
        print(json.dumps(run, allow_nan=False))
    else:
        print(format_table(run))
    if out_path:
        # a fresh run replaces the previous fresh run of the same configuration
        span: Any = "fresh" if is_fresh(args.seeds) else [seeds[0], seeds[-1] + 1]
        rkey = run_key({**run["config"], "seeds": span})
        data["runs"][rkey] = run
        data["version"] = __version__
        try:  # atomically: a failed write keeps the previous file
            atomic_write_text(out_path, dumps(json_safe(data)) + "\n")
        except OSError as e:
            if not args.json:  # nothing computed is lost: the run goes to stdout instead
                print(json.dumps(run, allow_nan=False))
            _fail(
                f"cannot write --out {out_path}: {e.strerror or e}; the run's JSON was printed "
                "instead"
            )
    return 0


V0_PLANNER_HORIZON = 16


def _run_label(run: dict[str, Any]) -> str:
    c = run["config"]
    lab = f"{c['env'][-2:]} {c['lx']}x{c['ly']}"
    opts = c.get("options") or {}
    if opts:
        lab += " " + ", ".join(
            f"{'rho0' if k == 'rho_init' else 'L'}={v:g}" for k, v in opts.items()
        )
    extra = {k: v for k, v in c.items() if k not in ("env", "lx", "ly", "options", "horizon")}
    if extra:
        lab += " " + ", ".join(f"{k}={v}" for k, v in extra.items())
    return lab


def plot_results(data: dict[str, Any], out_dir: Path) -> list[Path]:
    """``benchmark_normalised.png`` (mean normalised return per policy and run) and
    ``benchmark_actions.png`` (greedy's and the planner's refreshes and band densities over
    the first traced episode of each default-distribution v1 run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    runs = list(data["runs"].values())
    plain = [r for r in runs if set(r["config"]) <= {"env", "lx", "ly", "options", "horizon"}]
    panels = (
        ("default conditions: mean +- s.e. of the per-episode normalised return",
         [r for r in plain if not r["config"]["options"]], False),
        ("corner conditions: normalised mean return (R - R_noop, R_planner - R_noop averaged)",
         [r for r in plain if r["config"]["options"]], True),
    )  # fmt: skip
    written = []
    names = [p for p in POLICIES if p != "planner"]
    fig, axes = plt.subplots(2, 1, figsize=(10, 8))
    for ax, (title, group, of_means) in zip(axes, panels, strict=True):
        width = 0.8 / max(1, len(group))
        for k, run in enumerate(group):
            pols = run["summary"]["policies"]
            xs, m, se = [], [], []
            for x, p in enumerate(names):
                if p not in pols:
                    continue
                row = pols[p]
                v = row.get("normalised_of_means") if of_means else row["normalised"]["mean"]
                xs.append(x)
                m.append(np.nan if v is None else v)
                se.append(0.0 if of_means else row["normalised"]["se"] or 0.0)
            ax.bar(np.array(xs) + (k - (len(group) - 1) / 2) * width, m, width,
                   yerr=None if of_means else se, label=_run_label(run), capsize=2)  # fmt: skip
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xticks(range(len(names)), names)
        ax.set_ylabel("normalised return (planner = 1)")
        ax.set_ylim(-0.7, 1.15)
        ax.legend(fontsize=7, ncol=3, loc="upper left")
        ax.set_title(title, fontsize=9)
    fig.suptitle("Reference solvers on held-out seeds (noop = 0, planner = 1)", fontsize=10)
    fig.tight_layout()
    path = out_dir / "benchmark_normalised.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)
    prof = plot_profiles(plain, out_dir / "benchmark_profiles.png")
    if prof is not None:
        written.append(prof)
    main_runs = [r for r in plain if r["config"]["env"] == ENV_V1 and not r["config"]["options"]]
    main_runs = [r for r in main_runs if "greedy" in r["trace"] and "planner" in r["trace"]]
    if main_runs:
        fig, axes = plt.subplots(2, len(main_runs), figsize=(5 * len(main_runs), 5.5),
                                 squeeze=False, sharex="col")  # fmt: skip
        for k, run in enumerate(main_runs):
            L = run["per_seed"]["stress_limit"][0]
            r0 = run["per_seed"]["rho_init"][0]
            for name, st in (("greedy", "o-"), ("planner", "s-")):
                tr = run["trace"][name]
                t = np.arange(len(tr["a"][0]))
                axes[0, k].plot(t, tr["a"][0], st, ms=3, label=name)
                axes[1, k].plot(t + 1, tr["sigma"][0], st, ms=3, label=name)
            axes[1, k].axhline(L, color="r", lw=0.8, ls="--", label="stress limit L")
            axes[0, k].set_title(
                f"{_run_label(run)}, seed {run['seeds'][0]} (rho_init={r0:.3f}, L={L:.3f})",
                fontsize=9,
            )
            axes[0, k].set_ylabel("refresh v_t of [v_t, v_t]")
            axes[1, k].set_ylabel("band density sigma(t+1)")
            axes[1, k].set_xlabel("step t")
            axes[0, k].legend(fontsize=8)
            axes[1, k].legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / "benchmark_actions.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written


def plot_profiles(runs: list[dict[str, Any]], path: Path) -> Path | None:
    """``benchmark_profiles.png``: the performance profiles (``shear_env.scoring.profiles``)
    of the per-episode normalised returns of every fresh-seed ``ShearBand-v1`` run (of every v1
    run if none is fresh), one panel per run; None if there is none."""
    v1 = [r for r in runs if r["config"]["env"] == ENV_V1 and "normalised" in
          next(iter(r["per_seed"]["policies"].values()), {})]  # fmt: skip
    fresh = [r for r in v1 if (r.get("seed_source") or {}).get("fresh")]
    chosen = fresh or v1
    if not chosen:
        return None
    panels = {}
    for run in chosen:
        norm = {
            k: np.asarray(v["normalised"], np.float64)
            for k, v in run["per_seed"]["policies"].items()
            if k not in (scoring.NOOP, scoring.PLANNER)
        }
        label = f"{_run_label(run)}, {len(run['seeds'])} episodes"
        if run.get("note"):
            label += " (supplementary)"
        panels[label] = scoring.profiles(norm, reps=1000)
    scoring.plot_profiles(panels, path)
    return path


if __name__ == "__main__":
    raise SystemExit(main())
