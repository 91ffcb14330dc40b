"""Evaluate a trained policy and every baseline on held-out seeds.

    python -m agents.evaluate agents/models/ppo_16x16.safetensors --seeds 100000:100100 --json

Every policy plays one episode on each seed ``A ... B-1`` (or each of ``fresh:N``, N seeds
drawn from OS entropy: ``shear_env.checks.parse_seeds``) in one native vector env (the same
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
reference solver of ``V1_REFERENCES`` (noop, random, best constant, tuned StressGuard,
open-loop and per-condition schedules, greedy, two-step greedy, the rollout planner), all on
the same seeds (common random numbers; the solvers' tuned parameters are read from
``benchmarks/results/reference_v1.json``, or tuned on seeds 0:64 when missing there), on the
default condition distribution and, with ``--corners``, at the four corner conditions
(``rho_init`` in {0, 0.3} x ``stress_limit`` in {0.45, 0.6}). PPO plays through the solvers'
own loop (``shear_env.reference.run_episodes`` with ``reference.ObservationPolicy``), so it is
scored exactly as they are. The protocol (``docs/benchmark.md``) uses fresh seeds:

    python -m agents.evaluate agents/models/ShearBand-v1_16x16_greedyprior.safetensors \
        --seeds fresh:200 --corners --force \
        --out agents/models/ShearBand-v1_16x16_greedyprior.eval.json

(the corners then use the same fresh seeds; ``--corner-seeds`` may not mix published seeds
with fresh ones). Evaluation seeds that overlap the tuning seeds 0:64 (v1) or the training
seeds ``--train-seeds`` (v0) are refused unless ``--allow-tuning-seeds``.

Its JSON gives per condition set the return, normalised return, cost and dead-time fraction
(mean and standard error) of every policy, ``scores`` (``shear_env.scoring.score``: the
normalised mean with its stratified-bootstrap 95 % interval, the IQM of the per-episode
normalised returns with its interval, paired differences against greedy and the planner;
the same numbers ``python -m shear_env.reference`` gives for the same returns), the
per-episode returns, PPO's paired differences with each solver (mean, paired standard error,
z), the checks (beats every model-free rule by more than three paired standard errors; not
worse than greedy, paired z > -2) and the fraction of the greedy-to-planner gap that PPO
closes; with ``--corners`` also ``corners_aggregate``, the scores over the four corners with
the corners as strata. ``seed_source`` / ``corner_seed_source`` say whether the seeds were
fresh.
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from collections.abc import Sequence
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
from shear_env import ENV_ID, ENV_ID_V1, MAX_EPISODE_STEPS, scoring
from shear_env.checks import (
    MAX_EPISODES,
    TUNING_SEEDS,
    check_not_tuning,
    check_output,
    check_seed_range,
    is_fresh,
    seeds_record,
)
from shear_env.checks import parse_seeds as _parse_seeds
from shear_env.policies import ConstantRange

POLICY_ORDER = ("ppo", "noop", "random", "best_constant", "schedule")
# the reference solvers of ShearBand-v1 and those that never look at the state's evolution
V1_REFERENCES = ("noop", "random", "constant", "guard", "openloop", "percondition", "greedy",
                 "greedy2", "planner")  # fmt: skip
V1_MODEL_FREE = ("constant", "guard", "openloop", "percondition")
V1_CORNERS = tuple({"rho_init": r, "stress_limit": L} for r in (0.0, 0.3) for L in (0.45, 0.6))
V1_TUNED = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "reference_v1.json"
V1_TUNE_SEEDS = TUNING_SEEDS


def parse_seeds(text: str, what: str = "seeds", fresh: bool = True) -> Sequence[int]:
    """``shear_env.checks.parse_seeds``: ``"A:B"`` -> ``range(A, B)`` (at most
    ``MAX_EPISODES`` seeds, all below ``2**63``), ``"fresh:N"`` -> N seeds from OS entropy
    (unless ``fresh`` is False); ValueError otherwise."""
    return _parse_seeds(text, what, fresh=fresh)


def _check_seeds(seeds: Any, what: str) -> None:
    """A non-empty range ``A:B`` with ``0 <= A < B``, or a ``fresh:N`` draw (ValueError)."""
    if is_fresh(seeds):
        return
    if not isinstance(seeds, range) or len(seeds) == 0 or seeds.step != 1 or seeds.start < 0:
        raise ValueError(
            f"{what} must be a non-empty range A:B with 0 <= A < B, or fresh:N, got {seeds!r}"
        )
    check_seed_range(seeds, what)


def _span(seeds: Sequence[int]) -> list[int]:
    """How a result lists its seeds: ``[A, B]`` for a range, every seed for a fresh draw."""
    if isinstance(seeds, range):
        return [seeds.start, seeds.stop]
    return [int(s) for s in seeds]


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
    _check_seeds(seeds, "seeds")
    if not isinstance(train_seeds, range) or is_fresh(train_seeds):
        raise ValueError(f"train seeds must be a non-empty range A:B, got {train_seeds!r}")
    _check_seeds(train_seeds, "train seeds")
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
    policies["random"] = RandomPolicy(seeds[0])
    descriptions["random"] = f"uniform actions in [-1, 1]^2 (generator seeded {seeds[0]})"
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
        "seeds": _span(seeds),
        "seed_source": seeds_record(seeds),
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


def play_episodes(
    act, bench, seeds, options: dict[str, Any] | None = None, name: str = "ppo"
) -> dict[str, Any]:
    """One episode per seed of ``act(obs, env) -> actions`` in one ``ShearBand-v1`` vector env,
    played by the solvers' own loop (``shear_env.reference.run_episodes`` with
    ``reference.ObservationPolicy``): the same per-episode statistics (return, cost, dead-time
    fraction, upper bound, conditions), so a policy that reads observations is scored exactly
    as the solvers are."""
    from shear_env import reference

    look = int(len(reference.LOOKAHEAD_VALUES)) if bench.kwargs.get("lookahead") else 0
    policy = reference.ObservationPolicy(act, name=name, dps_per_step=look)
    return reference.run_episodes(bench, policy, seeds, options)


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


# Per-episode return differences below this count as zero (``shear_env.scoring.RETURN_TOL``):
# two policies that pick tied refreshes (equal in exact arithmetic) differ by the float32
# rounding of the Box action's refresh value, 2**-26 ~ 1.5e-8 per step.
RETURN_TOL = scoring.RETURN_TOL


def _paired(a: np.ndarray, b: np.ndarray) -> dict[str, float | None]:
    """``shear_env.scoring.paired(a, b)``: per-episode differences within ``RETURN_TOL``
    counted as zero (the same return reached through tied refreshes differs by float32
    rounding only, and would otherwise give a huge z for a difference of 1e-8)."""
    return scoring.paired(a, b, RETURN_TOL)


def _v1_condition(policy, bench, seeds, options, tuned, reps=scoring.REPS) -> dict[str, Any]:
    from shear_env import reference

    # a searching agent (``shortlist_search``) counts its own band searches in its module's
    # ``dp_count`` (a total over the batch): add its mean per episode to the observation's
    module = getattr(policy, "module", None)
    before = int(getattr(module, "dp_count", 0) or 0)
    results = {"ppo": play_episodes(lambda obs, env: policy.predict(obs)[0], bench, seeds,
                                    options)}  # fmt: skip
    searched = int(getattr(module, "dp_count", 0) or 0) - before
    if searched:
        agent = results["ppo"]
        agent["dp_count"] = agent["dp_count"] + searched / len(agent["dp_count"])
    for name in V1_REFERENCES:
        pol = reference.build_policy(name, tuned)
        results[name] = reference.run_episodes(bench, pol, seeds, options)
    summary = reference.summarise(results)
    scores = scoring.score({k: v["return"] for k, v in results.items()}, reps=reps)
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
        "agent_kind": getattr(policy, "kind", None),  # the row "ppo" is the agent, whatever kind
        "seeds": _span(seeds),
        "seed_source": seeds_record(seeds),
        "options": options or {},
        "policies": summary["policies"],
        "scores": scores,
        "ppo_minus": paired,
        "gap_fraction": float((ppo - greedy).mean()) / den if den else None,
        "checks": checks,
        "returns": {k: np.asarray(v["return"]).tolist() for k, v in results.items()},
    }


def evaluate_v1(
    model: str | Path | LoadedPolicy,
    seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    corners: bool = False,
    corner_seeds: Sequence[int] | None = None,
    tuned_path: Path = V1_TUNED,
    reps: int = scoring.REPS,
) -> dict[str, Any]:
    """A ``ShearBand-v1`` policy against every reference solver (see the module docstring):
    ``seeds`` on the default condition distribution and, with ``corners``, ``corner_seeds``
    (default: the first 100 of ``seeds``, or all of them if they are fresh) at each corner
    condition; ``reps``: bootstrap resamples of the scores' intervals."""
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
        "default": _v1_condition(policy, bench, seeds, None, tuned["params"], reps),
    }
    if corners:
        if corner_seeds is not None:
            cs = corner_seeds
        else:
            cs = seeds if is_fresh(seeds) else list(seeds)[:100]
        out["corners"] = {
            f"rho_init={c['rho_init']:g},stress_limit={c['stress_limit']:g}": _v1_condition(
                policy, bench, cs, c, tuned["params"], reps
            )
            for c in V1_CORNERS
        }
        out["corners_aggregate"] = corners_aggregate(out["corners"], reps)
    return out


def corners_aggregate(corners: dict[str, dict[str, Any]], reps: int = scoring.REPS) -> Any:
    """``shear_env.scoring.score`` over the episodes of every corner, the corners as strata
    (rliable's runs x tasks; they hold the same number of episodes)."""
    runs = list(corners.values())
    k = len(runs[0]["returns"]["noop"])
    names = list(runs[0]["returns"])
    returns = {n: np.concatenate([np.asarray(r["returns"][n], np.float64) for r in runs])
               for n in names}  # fmt: skip
    strata = [np.arange(i * k, (i + 1) * k) for i in range(len(runs))]
    res = scoring.score(returns, strata=strata, reps=reps)
    res["corners"] = list(corners)
    return res


def format_table_v1(result: dict[str, Any]) -> str:
    def fmt(m):
        if not m or m.get("mean") is None:
            return "-"
        return (
            f"{m['mean']:.3f} +- {m['se']:.3f}" if m.get("se") is not None else f"{m['mean']:.3f}"
        )

    def ci(m):
        if not m or m.get("value") is None:
            return "-"
        lo, hi = m["ci"]
        if lo is None or hi is None or lo == hi:
            return f"{m['value']:.3f}"
        return f"{m['value']:.3f} [{lo:.3f}, {hi:.3f}]"

    rows = [f"{result['model']}  {result['env_kwargs']}"]
    sets = {"default": result["default"], **result.get("corners", {})}
    for label, res in sets.items():
        src = res.get("seed_source") or {}
        where = (f"{src['source']} (fresh)" if src.get("fresh")
                 else f"{res['seeds'][0]}:{res['seeds'][1]}")  # fmt: skip
        rows.append(f"[{label}] seeds {where}")
        rows.append(f"  {'policy':<14}{'return':>18}{'normalised mean [95% CI]':>27}"
                    f"{'IQM [95% CI]':>27}{'cost':>18}{'dead time':>18}"
                    f"{'ppo - it (z)':>22}")  # fmt: skip
        scores = (res.get("scores") or {}).get("policies", {})
        for name, row in res["policies"].items():
            pm = res["ppo_minus"].get(name)
            diff = "" if pm is None else f"{pm['mean']:+.4f} ({_num(pm['z'], '.1f')})"
            sc = scores.get(name, {})
            cells = [ci(sc.get("normalised_mean")), ci(sc.get("iqm"))]
            rest = [fmt(row.get(k)) for k in ("cost", "dead_time")]
            rows.append(f"  {name:<14}{fmt(row.get('return')):>18}"
                        + "".join(f"{c:>27}" for c in cells)
                        + "".join(f"{c:>18}" for c in rest) + f"{diff:>22}")  # fmt: skip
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
    ap = argparse.ArgumentParser(
        prog=_cli.prog("agents.evaluate"), description=__doc__.splitlines()[0]
    )
    ap.add_argument(
        "model", help="NAME.safetensors (with NAME.json); an SB3 .zip needs --trust-pickle"
    )
    ap.add_argument(
        "--seeds",
        default=f"{HELD_OUT_START}:{HELD_OUT_START + 100}",
        help=f"evaluation seeds A:B, or fresh:N (N seeds from OS entropy, the protocol's "
        f"choice; at most {MAX_EPISODES})",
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
        default=None,
        help="ShearBand-v1: the seeds A:B (or fresh:N) of each corner condition (default: "
        f"the --seeds if they are fresh, else {HELD_OUT_START}:{HELD_OUT_START + 100}); fresh "
        "and non-fresh seeds are not mixed",
    )
    ap.add_argument(
        "--allow-tuning-seeds",
        action="store_true",
        help="evaluate on seeds that overlap the tuning seeds (v1: 0:64) or --train-seeds (v0); "
        "refused otherwise",
    )
    ap.add_argument(
        "--bootstrap-reps",
        type=int,
        default=scoring.REPS,
        help=f"ShearBand-v1: bootstrap resamples of the scores' intervals (default {scoring.REPS})",
    )
    _cli.add_trust_pickle(ap)
    args = ap.parse_args(argv)
    _cli.start_single_threaded()
    try:
        seeds = parse_seeds(args.seeds, "--seeds")
        train_seeds = parse_seeds(args.train_seeds, "--train-seeds", fresh=False)
        assert isinstance(train_seeds, range)
        corner_seeds = None
        if args.corner_seeds is not None:
            corner_seeds = parse_seeds(args.corner_seeds, "--corner-seeds")
            if is_fresh(corner_seeds) != is_fresh(seeds):
                raise ValueError(
                    f"--seeds {args.seeds} and --corner-seeds {args.corner_seeds} mix fresh "
                    "seeds with fixed ones; give both as fresh:N, or leave --corner-seeds out "
                    "(the corners then use the --seeds)"
                )
        elif not is_fresh(seeds):
            corner_seeds = range(HELD_OUT_START, HELD_OUT_START + 100)
        if isinstance(args.bootstrap_reps, bool) or args.bootstrap_reps < 1:
            raise ValueError(f"--bootstrap-reps must be >= 1, got {args.bootstrap_reps}")
        grid_step = check_grid_step(args.grid_step)
        out = None
        if args.out is not None:
            inputs = (*model_inputs(args.model), V1_TUNED)
            out = check_out(args.out, args.force, inputs)
        policy = load_policy(args.model, trust=args.trust_pickle)
        if isinstance(seeds, range) and seeds.start < HELD_OUT_START:
            warnings.warn(
                f"seeds below {HELD_OUT_START} may overlap the training or validation seeds; "
                "held-out results need seeds >= that",
                stacklevel=1,
            )
        v1 = policy.env.get("id") == ENV_ID_V1
        tuning = V1_TUNE_SEEDS if v1 else train_seeds
        check_not_tuning(seeds, tuning, "--seeds", allow=args.allow_tuning_seeds)
        if v1 and args.corners and corner_seeds is not None:
            check_not_tuning(corner_seeds, tuning, "--corner-seeds", allow=args.allow_tuning_seeds)
        if v1:
            result = evaluate_v1(policy, seeds, corners=args.corners, corner_seeds=corner_seeds,
                                 reps=args.bootstrap_reps)  # fmt: skip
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
