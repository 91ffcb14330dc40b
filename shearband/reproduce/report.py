"""``reproduce()``: a reproduction from end to end. Checks its arguments, takes the output
folder's lock, runs what is missing (directly, or as one durable sweep), draws every target
and writes ``OUT/metrics.json`` and ``OUT/summary.md``."""

from __future__ import annotations

import json
import logging
import shlex
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba

from core import __version__
from core.config import MAX_SIDE, check_whole
from core.ensemble import atomic_write_text, output_lock
from core.strict_json import dumps_strict, json_safe

from .presets import PRESETS
from .runs import MAX_SEED, Context, cost, obtain, run_as_sweep, saved_seconds
from .targets import TARGETS, Target, plan, resolve

_log = logging.getLogger(__name__)


def reproduce(
    names=("all",),
    preset: str = "quick",
    out: str | Path | None = None,
    *,
    seed: int = 0,
    threads: int | None = None,
    run: bool = True,
    force: bool = False,
    progress: bool = True,
    command: str | None = None,
    log: Callable[[str], None] | None = None,
    client=None,
    durable: bool | None = None,
) -> dict[str, Any]:
    """Run (or, ``run=False``, only redraw) the targets; returns the metrics written to
    ``OUT/metrics.json``.

    ``names``: target names, aliases or ``"all"`` (``resolve``); ``out`` defaults to
    ``runs/reproduce/PRESET``. Progress lines go to ``log`` (default: this module's logger,
    at INFO level).

    ``durable`` (default: on for the ``paper`` preset or with a ``client``) runs all missing
    ensembles first as one durable ``core.ensemble.sweep`` (on ``client``'s Dask workers if given).

    Every argument is checked before any work starts (a ``ValueError`` naming it); ``threads``
    is at most the cores numba may use here (on a ``client``'s workers: any count >= 1). The
    output folder's lock (``core.ensemble.output_lock``) is held for the whole call, so a
    second reproduction into the same folder is refused at once.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    seed = check_whole(seed, "seed", 0, MAX_SEED)
    if threads is not None:
        cores = numba.config.NUMBA_NUM_THREADS if client is None else MAX_SIDE
        threads = check_whole(threads, "threads", 1, cores)
    if isinstance(names, str):
        names = [names]
    targets = resolve(list(names))
    out = Path(out) if out is not None else Path("runs") / "reproduce" / preset
    if command is None:
        command = shlex.join(["shearband", "reproduce", *names, "--preset", preset])
    ctx = Context(preset, out, seed, threads, run, force, progress, command, log=log or _log.info)
    if durable is None:
        durable = preset == "paper" or client is not None
    with output_lock(out, command):
        return _reproduce(ctx, targets, client, durable)


def _reproduce(ctx: Context, targets: list[Target], client, durable: bool) -> dict[str, Any]:
    preset, seed, out, log = ctx.preset, ctx.seed, ctx.out, ctx.log
    plans = plan(targets, ctx)
    log(
        f"shearband reproduce: {len(targets)} target(s), {len(plans)} run(s), preset {preset}, "
        f"~{sum(cost(p) for p in plans):.3g} element-steps -> {out}"
    )
    t_start = time.perf_counter()
    if durable:
        run_as_sweep(ctx, plans, client)
    mpath = out / "metrics.json"
    try:
        allm = json.loads(mpath.read_text())
        if allm.get("preset") != preset or allm.get("seed") != seed:
            allm = {}
    except (FileNotFoundError, ValueError):
        allm = {}
    allm.update({"preset": preset, "seed": seed, "version": __version__})
    allm.setdefault("targets", {})
    for t in targets:
        t0 = time.perf_counter()
        log(f"{t.name} ({t.alias}): {t.caption}")
        runs = t.runs(ctx)
        results = [obtain(ctx, p) for p in runs]
        t1 = time.perf_counter()
        pngs, m = t.draw(ctx, results)
        entry = {
            "paper_figure": t.number,
            "paper_label": t.label,
            "caption": t.caption,
            "png": [p.name for p in pngs],
            "runs": [p.name for p in runs],
            "run_seconds_this_call": round(t1 - t0, 2),
            "metrics": json_safe(m),
        }
        allm["targets"][t.name] = entry
        for p in pngs:
            log(f"  wrote {p}")
    allm["last_call_seconds"] = round(time.perf_counter() - t_start, 1)
    allm["run_seconds_total"] = round(saved_seconds(ctx, plan(list(TARGETS), ctx)), 1)
    atomic_write_text(mpath, dumps_strict(json_safe(allm), indent=1) + "\n")
    _write_summary(out, allm)
    log(f"wrote {mpath} and {out / 'summary.md'} ({allm['last_call_seconds']} s)")
    return allm


def _write_summary(out: Path, allm: dict[str, Any]) -> None:
    """``OUT/summary.md``: each target's caption, PNGs and metrics, in paper order."""
    lines = [
        f"# shearband reproduce: preset {allm['preset']}, seed {allm['seed']}, "
        f"version {allm['version']}",
        "",
        f"Simulation time of the saved runs: {allm.get('run_seconds_total')} s.",
        "",
    ]
    for name in [t.name for t in TARGETS if t.name in allm["targets"]]:
        e = allm["targets"][name]
        fig = f"Fig. {e['paper_figure']}" if e["paper_figure"] else e["paper_label"]
        lines += [f"## {name}: {fig}", "", e["caption"], ""]
        lines += [f"![{name}]({p})" for p in e["png"]]
        lines += ["", "```json", json.dumps(e["metrics"], indent=1), "```", ""]
    atomic_write_text(out / "summary.md", "\n".join(lines))
