"""Evaluate a trained policy and every baseline on held-out seeds.

    python -m agents.evaluate agents/models/ppo_16x16.safetensors --seeds 100000:100100 --json

Every policy plays one episode on each seed ``A ... B-1`` in one native vector env (the same
initial fields and uniforms for all: common random numbers); PPO acts deterministically (the
mean action). The best constant range is searched on the *training* seeds
(``agents.baselines.TRAIN_SEEDS``), never on the evaluation seeds. The model is loaded with
``agents.load_policy`` (``NAME.safetensors`` + ``NAME.json``: loading runs no code from the
file); its env settings come from its JSON. A Stable-Baselines3 ``.zip`` is refused unless
``--trust-pickle``, which loads it with SB3's ``PPO.load`` and so RUNS ANY CODE IN THE ZIP.
Everything is checked before the work starts: the model and its spaces against the env, the
seeds (at most ``shear_env.checks.MAX_EPISODES`` per range), ``--grid-step`` and ``--out``
(its folder exists and takes a file; an existing file needs ``--force``; never the model's own
files). A bad input is one line ``agents.evaluate: error: ...`` on stderr and exit status 2;
a result that cannot be written is printed to stdout instead, never lost.

JSON (``--json``, strict: ``null`` where a number is undefined, e.g. the sem of one episode):
``policies`` maps ``ppo``, ``noop``, ``random``, ``best_constant`` and ``schedule`` to
``mean_return``, ``sem`` (standard error of the mean), ``returns`` (per episode),
``final_avrho`` and ``peak_band_density`` (per episode) with their means ``mean_final_avrho``
and ``mean_peak_band_density``; ``comparison`` gives PPO minus each baseline with the combined
standard error ``sqrt(sem_ppo^2 + sem_base^2)``, the paired one (per-seed differences), and
whether the difference exceeds three combined standard errors.

A ``ShearBand-v1`` model (``agents.ppo``) is evaluated by ``evaluate_v1`` against every
reference solver of ``shear_env.reference`` (noop, random, best constant, tuned StressGuard,
open-loop and per-condition schedules, greedy, two-step greedy, the rollout planner), all on
the same seeds (common random numbers; the solvers' tuned parameters are read from
``benchmarks/results/reference_v1.json``, or tuned on seeds 0:64 when missing there), on the
default condition distribution and, with ``--corners``, at the four corner conditions
(``rho_init`` in {0, 0.3} x ``stress_limit`` in {0.45, 0.6}):

    python -m agents.evaluate agents/models/ShearBand-v1_16x16_greedyprior.safetensors \
        --seeds 100000:100200 --corners --force \
        --out agents/models/ShearBand-v1_16x16_greedyprior.eval.json

Its JSON gives per condition set the return, normalised return, cost and dead-time fraction
(mean and standard error) of every policy, the per-episode returns, PPO's paired differences
with each solver (mean, paired standard error, z), the checks (beats every model-free rule by
more than three paired standard errors; not worse than greedy, paired z > -2) and the
fraction of the greedy-to-planner gap that PPO closes.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agents import _cli
from agents.baselines import (
    GRID_STEP,
    HELD_OUT_START,
    TRAIN_SEEDS,
    Policy,
    RandomPolicy,
    env_spaces,
    noop,
    rollout,
    schedule,
    search_best_constant,
)
from agents.policy_io import MAX_EPISODE_STEPS as MAX_STEPS
from agents.policy_io import (
    LoadedPolicy,
    dumps_strict,
    json_safe,
    load_policy,
    model_inputs,
    repo_path,
)
from core.ensemble.storage import atomic_write_text
from shear_env import ENV_ID, MAX_EPISODE_STEPS
from shear_env.checks import MAX_EPISODES, check_output, check_seed_range
from shear_env.policies import ConstantRange

POLICY_ORDER = ("ppo", "noop", "random", "best_constant", "schedule")
ENV_ID_V1 = "ShearBand-v1"
# the reference solvers of ShearBand-v1 and those that never look at the state's evolution
V1_REFERENCES = ("noop", "random", "constant", "guard", "openloop", "percondition", "greedy",
                 "greedy2", "planner")  # fmt: skip
V1_MODEL_FREE = ("constant", "guard", "openloop", "percondition")
V1_CORNERS = tuple({"rho_init": r, "stress_limit": L} for r in (0.0, 0.3) for L in (0.45, 0.6))
V1_TUNED = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "reference_v1.json"
V1_TUNE_SEEDS = range(0, 64)


def parse_seeds(text: str, what: str = "seeds") -> range:
    """``"A:B"`` -> ``range(A, B)``: at most ``shear_env.checks.MAX_EPISODES`` seeds, all
    below ``2**63`` (ValueError otherwise)."""
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"{what} must look like A:B (seeds A ... B-1), got {text!r}") from None
    if not 0 <= a < b:
        raise ValueError(f"{what} A:B need 0 <= A < B, got {text!r}")
    return check_seed_range(range(a, b), what)


MAX_GRID = 100_000  # constant ranges in the grid search


def check_grid_step(step: Any) -> float:
    """The constant grid's spacing, a number in ``(0, 1]`` giving at most ``MAX_GRID``
    ranges, or a ValueError."""
    if isinstance(step, bool) or not isinstance(step, int | float | np.integer | np.floating):
        raise ValueError(f"grid step must be a number in (0, 1] (e.g. 0.05), got {step!r}")
    if not (math.isfinite(step) and 0 < step <= 1):
        raise ValueError(f"grid step must be a number in (0, 1] (e.g. 0.05), got {step!r}")
    m = round(1.0 / step)
    if (m + 1) * (m + 2) // 2 > MAX_GRID:
        m_max = math.isqrt(2 * MAX_GRID)
        while (m_max + 1) * (m_max + 2) // 2 > MAX_GRID:
            m_max -= 1
        raise ValueError(
            f"grid step {step!r} gives {(m + 1) * (m + 2) // 2} constant ranges, more than "
            f"{MAX_GRID}; use a step >= {math.ceil(1e6 / m_max) / 1e6:g}"
        )
    return float(step)


def check_out(path: str | Path, force: bool = False, inputs: tuple[str | Path, ...] = ()) -> Path:
    """A path the JSON can be written to, or a ValueError: checked before the evaluation runs
    (``shear_env.checks.check_output``: not empty, not a folder, its folder exists and takes a
    file, not one of ``inputs``, not an existing file unless ``force``)."""
    return check_output(path, "--out", force=force, inputs=inputs)


def check_policy(policy: LoadedPolicy, env_kwargs: dict[str, Any]) -> None:
    """The policy's spaces must be the env's (ValueError saying both)."""
    obs, act = env_spaces(env_kwargs)
    for what, mine, env in (
        ("observation", policy.observation_space, obs),
        ("action", policy.action_space, act),
    ):
        if mine != env:
            raise ValueError(
                f"{policy.path}: its {what} space {mine} is not the env's {env} "
                f"(env kwargs {env_kwargs}); the model was trained for another env"
            )


def summarize(returns: np.ndarray, final_avrho: np.ndarray, peak: np.ndarray) -> dict[str, Any]:
    n = returns.size
    sem = float(returns.std(ddof=1) / np.sqrt(n)) if n > 1 else None  # undefined for one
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
    model: str | Path | LoadedPolicy | None,
    seeds: range,
    env_kwargs: dict[str, Any] | None = None,
    max_episode_steps: int | None = None,
    train_seeds: range = TRAIN_SEEDS,
    grid_step: float = GRID_STEP,
    trust: bool = False,
) -> dict[str, Any]:
    """The comparison as a strict-JSON-ready dict (see the module docstring).

    ``model`` is a model path (loaded with ``load_policy``; ``trust=True`` allows an SB3
    ``.zip``, which RUNS ITS PICKLES), a loaded policy, or ``None`` (baselines only).
    ``env_kwargs`` and ``max_episode_steps`` default to the model's env. Everything is checked
    (ValueError) before the baseline search starts."""
    for name, r in (("seeds", seeds), ("train seeds", train_seeds)):
        if not isinstance(r, range) or len(r) == 0 or r.step != 1 or r.start < 0:
            raise ValueError(f"{name} must be a non-empty range A:B with 0 <= A < B, got {r!r}")
        check_seed_range(r, name)
    grid_step = check_grid_step(grid_step)
    policy = None
    if model is not None:
        policy = model if isinstance(model, LoadedPolicy) else load_policy(model, trust=trust)
    env = policy.env if policy is not None else {}
    if policy is not None and not env:
        raise ValueError(f"{policy.path}: no env settings are recorded with the model")
    env_id = env.get("id", ENV_ID)
    if env_id == ENV_ID_V1:
        return evaluate_v1(policy, seeds, env_kwargs=env_kwargs)
    if env_id != ENV_ID:
        raise ValueError(
            f"{policy.path}: trained on {env_id!r}; this evaluation runs {ENV_ID} and {ENV_ID_V1}"
        )
    env_kwargs = dict(env.get("kwargs", {}) if env_kwargs is None else env_kwargs)
    if max_episode_steps is None:
        max_episode_steps = env.get("max_episode_steps", MAX_EPISODE_STEPS)
    if isinstance(max_episode_steps, bool) or not (
        isinstance(max_episode_steps, int | np.integer) and 1 <= max_episode_steps <= MAX_STEPS
    ):
        raise ValueError(
            f"max_episode_steps must be a positive integer <= {MAX_STEPS} "
            f"(agents.policy_io.MAX_EPISODE_STEPS), got {max_episode_steps!r}"
        )
    max_episode_steps = int(max_episode_steps)
    if policy is not None:
        check_policy(policy, env_kwargs)
    else:
        env_spaces(env_kwargs)  # validates env_kwargs
    search = search_best_constant(env_kwargs, train_seeds, grid_step, max_episode_steps)
    mode = env_kwargs.get("action_mode", "center_width")
    rule, rule_text = schedule(env_kwargs)
    policies: dict[str, Policy] = {}
    descriptions = {}
    if policy is not None:
        policies["ppo"] = policy
        descriptions["ppo"] = f"PPO ({Path(policy.path).name}), deterministic actions"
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
            d = float(diff.mean())
            combined = paired = None  # undefined for one episode
            if diff.size > 1:
                combined = float(np.hypot(out_pol["ppo"]["sem"], out_pol[name]["sem"]))
                paired = float(diff.std(ddof=1) / np.sqrt(diff.size))
            comparison[name] = {
                "difference": d,
                "combined_sem": combined,
                "paired_sem": paired,
                "z": d / combined if combined else None,
                "ppo_better_by_3_sem": bool(combined is not None and d > 3.0 * combined),
            }
    return {
        "model": None if policy is None else str(policy.path),
        "env_id": env_id,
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


# --- ShearBand-v1 ------------------------------------------------------------------------------


def play_episodes(act, bench, seeds, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One episode per seed of ``act(obs, env) -> actions`` in one ``ShearBand-v1`` vector env,
    with the per-episode statistics of ``shear_env.reference.run_episodes`` (return, cost,
    dead-time fraction, upper bound, conditions), so a policy that reads observations is
    scored exactly as the solvers are."""
    from shear_env import reference

    env = bench.make(len(seeds))
    obs, info = bench.reset(env, seeds, options)
    view = reference.env_view(env)
    ly = view.state.config.ly
    bound = (ly - 1) * (1.0 - np.asarray(info["avrho"], np.float64))
    n = view.n
    ret, cost, dead = np.zeros(n), np.zeros(n), np.zeros(n)
    limits, rho_inits = view.limits.copy(), view.rho_inits.copy()
    for _ in range(view.budget):
        obs, r, term, trunc, info = env.step(act(obs, env))
        ret += r
        cost += info["cost"]
        dead += np.asarray(info["hamming"]) == 0.0
    if not (np.all(term) or np.all(trunc)):
        raise RuntimeError("the episodes did not end together after the budget")
    env.close()
    return {"return": ret, "cost": cost, "dead_time": dead / view.budget,
            "upper_bound": bound, "rho_init": rho_inits, "stress_limit": limits}  # fmt: skip


def v1_tuned_params(env_kwargs: dict[str, Any], path: Path = V1_TUNED) -> dict[str, Any]:
    """The reference solvers' tuned parameters for this env: from ``path`` (what
    ``python -m shear_env.reference --out`` cached for tuning seeds 0:64), else tuned now."""
    from shear_env import reference
    from shear_env.reference_cli import run_key

    kw = {k: v for k, v in env_kwargs.items() if k not in ("lookahead", "band_channel")}
    cfg = {"env": ENV_ID_V1, "kwargs": kw, "tune_seeds": [V1_TUNE_SEEDS.start, V1_TUNE_SEEDS.stop]}
    if path.is_file():
        data = json.loads(path.read_text())
        entry = data.get("tuned", {}).get(run_key(cfg))
        if entry and all(k in entry["params"] for k in reference.TUNED):
            return {"params": entry["params"], "source": repo_path(str(path))}
    bench = reference.Bench(ENV_ID_V1, kw)
    params = reference.tune(bench, V1_TUNE_SEEDS, reference.TUNED)
    return {"params": params, "source": f"tuned now on seeds {V1_TUNE_SEEDS.start}:"
            f"{V1_TUNE_SEEDS.stop}"}  # fmt: skip


# Per-episode return differences below this count as zero: two policies that pick tied
# refreshes (equal in exact arithmetic) differ by the float32 rounding of the Box action's
# refresh value, 2**-26 ~ 1.5e-8 per step; meaningful differences are 1e-3 and up.
RETURN_TOL = 1e-6


def _paired(a: np.ndarray, b: np.ndarray) -> dict[str, float | None]:
    """``shear_env.reference.paired(a, b)`` with per-episode differences within
    ``RETURN_TOL`` counted as zero: the same return reached through tied refreshes differs by
    float32 rounding only, and would otherwise give a huge z for a difference of 1e-8."""
    from shear_env import reference

    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return reference.paired(np.where(np.abs(a - b) <= RETURN_TOL, b, a), b)


def _v1_condition(policy, bench, seeds, options, tuned) -> dict[str, Any]:
    from shear_env import reference

    results = {"ppo": play_episodes(lambda obs, env: policy.predict(obs)[0], bench, seeds,
                                    options)}  # fmt: skip
    for name in V1_REFERENCES:
        pol = reference.build_policy(name, tuned)
        results[name] = reference.run_episodes(bench, pol, seeds, options)
    summary = reference.summarise(results)
    ppo = results["ppo"]["return"]
    paired = {name: _paired(ppo, results[name]["return"]) for name in V1_REFERENCES}
    greedy, plan = results["greedy"]["return"], results["planner"]["return"]
    den = float((plan - greedy).mean())
    checks = {
        f"beats_{name}_by_3_paired_se": bool(
            paired[name]["z"] is not None and paired[name]["z"] > 3.0
        )
        for name in V1_MODEL_FREE
    }
    z = paired["greedy"]["z"]
    checks["not_worse_than_greedy_z_gt_-2"] = bool(z is None or z > -2.0)
    return {
        "seeds": [int(seeds[0]), int(seeds[-1]) + 1],
        "options": options or {},
        "policies": summary["policies"],
        "ppo_minus": paired,
        "gap_fraction": float((ppo - greedy).mean()) / den if den else None,
        "checks": checks,
        "returns": {k: np.asarray(v["return"]).tolist() for k, v in results.items()},
    }


def evaluate_v1(
    model: str | Path | LoadedPolicy,
    seeds: range,
    env_kwargs: dict[str, Any] | None = None,
    corners: bool = False,
    corner_seeds: range | None = None,
    tuned_path: Path = V1_TUNED,
) -> dict[str, Any]:
    """A ``ShearBand-v1`` policy against every reference solver (see the module docstring):
    ``seeds`` on the default condition distribution and, with ``corners``, ``corner_seeds``
    (default: the first 100 of ``seeds``) at each corner condition."""
    from shear_env import reference

    for name, r in (("seeds", seeds), ("corner seeds", corner_seeds)):
        if r is not None and len(r) > MAX_EPISODES:
            raise ValueError(f"{name}: at most {MAX_EPISODES} seeds, got {len(r)}")
    policy = model if isinstance(model, LoadedPolicy) else load_policy(model)
    env = policy.env
    if env.get("id") != ENV_ID_V1:
        raise ValueError(f"{policy.path}: trained on {env.get('id')!r}, not {ENV_ID_V1}")
    kw = dict(env.get("kwargs", {}) if env_kwargs is None else env_kwargs)
    bench = reference.Bench(ENV_ID_V1, kw)
    probe = bench.make(1)
    for what, mine, theirs in (
        ("observation", policy.observation_space, probe.single_observation_space),
        ("action", policy.action_space, probe.single_action_space),
    ):
        if mine != theirs:
            raise ValueError(
                f"{policy.path}: its {what} space {mine} is not the env's {theirs} (env kwargs "
                f"{kw})"
            )
    tuned = v1_tuned_params(kw, tuned_path)
    out = {
        "model": repo_path(str(policy.path)),
        "env_id": ENV_ID_V1,
        "env_kwargs": kw,
        "tuned": tuned,
        "model_free": list(V1_MODEL_FREE),
        "default": _v1_condition(policy, bench, list(seeds), None, tuned["params"]),
    }
    if corners:
        cs = list(corner_seeds if corner_seeds is not None else seeds[:100])
        out["corners"] = {
            f"rho_init={c['rho_init']:g},stress_limit={c['stress_limit']:g}": _v1_condition(
                policy, bench, cs, c, tuned["params"]
            )
            for c in V1_CORNERS
        }
    return out


def format_table_v1(result: dict[str, Any]) -> str:
    def fmt(m):
        if not m or m.get("mean") is None:
            return "-"
        return (
            f"{m['mean']:.3f} +- {m['se']:.3f}" if m.get("se") is not None else f"{m['mean']:.3f}"
        )

    rows = [f"{result['model']}  {result['env_kwargs']}"]
    sets = {"default": result["default"], **result.get("corners", {})}
    for label, res in sets.items():
        rows.append(f"[{label}] seeds {res['seeds'][0]}:{res['seeds'][1]}")
        rows.append(f"  {'policy':<14}{'return':>18}{'normalised':>18}{'cost':>18}"
                    f"{'dead time':>18}{'ppo - it (z)':>22}")  # fmt: skip
        for name, row in res["policies"].items():
            pm = res["ppo_minus"].get(name)
            diff = "" if pm is None else f"{pm['mean']:+.4f} ({_num(pm['z'], '.1f')})"
            cells = [fmt(row.get(k)) for k in ("return", "normalised", "cost", "dead_time")]
            rows.append(f"  {name:<14}" + "".join(f"{c:>18}" for c in cells) + f"{diff:>22}")
        rows.append(f"  gap fraction closed: {_num(res['gap_fraction'], '.3f')};  checks: "
                    + ", ".join(f"{k}={v}" for k, v in res["checks"].items()))  # fmt: skip
    return "\n".join(rows)


def _num(v: float | None, spec: str) -> str:
    return "n/a" if v is None else format(v, spec)


def format_table(result: dict[str, Any]) -> str:
    rows = [
        f"{result['env_kwargs']}  seeds {result['seeds'][0]}:{result['seeds'][1]} "
        f"({result['n_episodes']} episodes, {result['max_episode_steps']} steps)",
        f"{'policy':<15}{'mean return':>12}{'sem':>8}{'final avrho':>13}{'peak sigma':>12}",
    ]
    for name, p in result["policies"].items():
        rows.append(
            f"{name:<15}{p['mean_return']:>12.3f}{_num(p['sem'], '.3f'):>8}"
            f"{p['mean_final_avrho']:>13.4f}{p['mean_peak_band_density']:>12.3f}"
        )
    for name, c in result["comparison"].items():
        rows.append(
            f"ppo - {name:<13} {c['difference']:+9.3f} (combined sem "
            f"{_num(c['combined_sem'], '.3f')}, z = {_num(c['z'], '.1f')})"
            f"{'  beats' if c['ppo_better_by_3_sem'] else ''}"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "model", help="NAME.safetensors (with NAME.json); an SB3 .zip needs --trust-pickle"
    )
    ap.add_argument(
        "--seeds",
        default=f"{HELD_OUT_START}:{HELD_OUT_START + 100}",
        help=f"held-out seeds A:B (at most {MAX_EPISODES})",
    )
    ap.add_argument("--json", action="store_true", help="print the result as (strict) JSON")
    ap.add_argument(
        "--out",
        help="also write the JSON to this file (checked before the work: its folder must exist; "
        "an existing file needs --force; never the model's own files)",
    )
    ap.add_argument("--force", action="store_true", help="overwrite an existing --out")
    ap.add_argument(
        "--train-seeds",
        default=f"{TRAIN_SEEDS.start}:{TRAIN_SEEDS.stop}",
        help="seeds of the best-constant grid search (training seeds)",
    )
    ap.add_argument(
        "--grid-step", type=float, default=GRID_STEP, help="constant grid spacing, in (0, 1]"
    )
    ap.add_argument(
        "--corners",
        action="store_true",
        help="ShearBand-v1: also evaluate at the four corner conditions (on --corner-seeds)",
    )
    ap.add_argument(
        "--corner-seeds",
        default=f"{HELD_OUT_START}:{HELD_OUT_START + 100}",
        help="ShearBand-v1: the seeds A:B of each corner condition",
    )
    _cli.add_trust_pickle(ap)
    args = ap.parse_args(argv)
    _cli.start_single_threaded()
    try:
        seeds = parse_seeds(args.seeds, "--seeds")
        train_seeds = parse_seeds(args.train_seeds, "--train-seeds")
        corner_seeds = parse_seeds(args.corner_seeds, "--corner-seeds")
        grid_step = check_grid_step(args.grid_step)
        out = None
        if args.out is not None:
            inputs = (*model_inputs(args.model), V1_TUNED)
            out = check_out(args.out, args.force, inputs)
        policy = load_policy(args.model, trust=args.trust_pickle)
        if seeds.start < HELD_OUT_START:
            warnings.warn(
                f"seeds below {HELD_OUT_START} may overlap the training or validation seeds; "
                "held-out results need seeds >= that",
                stacklevel=1,
            )
        if policy.env.get("id") == ENV_ID_V1:
            result = evaluate_v1(policy, seeds, corners=args.corners, corner_seeds=corner_seeds)
            table = format_table_v1(result)
        else:
            result = evaluate(policy, seeds, train_seeds=train_seeds, grid_step=grid_step)
            table = format_table(result)
        text = dumps_strict(json_safe(result))
    except ValueError as e:
        _cli.usage_error("agents.evaluate", str(e))
    print(text if args.json else table)
    if out is not None:
        try:
            atomic_write_text(out, text + "\n")
        except OSError as e:
            if not args.json:  # nothing computed is lost: the JSON goes to stdout instead
                print(text)
            _cli.usage_error(
                "agents.evaluate",
                f"cannot write --out {out}: {e.strerror or e}; the result JSON was printed above "
                "instead",
            )


if __name__ == "__main__":
    main()
