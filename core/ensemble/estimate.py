"""How long a run will take, estimated before it starts, and the horizon past which a run is
refused unless forced (``--force``).

The estimate is the documented rate of the ensemble kernels, not a measurement of this
machine: ``SITE_STEP_SECONDS`` per lattice site per step per core, plus ``STEP_SECONDS`` per
sample-step (the per-step work that does not scale with the lattice: the band's bookkeeping
and the recording). docs/performance.md measured 0.70 ns/site/step for ``run_ensemble`` on
64 x 64 on one core of the 2-core reference machine; 1 ns leaves room for slower machines,
other lattices and observables. A run is refused when its estimate exceeds
``HORIZON_SECONDS`` (30 days on the cores it gets): such a run is far more likely a typo
(``--steps 2**62``: about 10**11 years) than a plan; ``--force`` starts it anyway.
"""

from __future__ import annotations

import math

#: Seconds per lattice site per step on one core (docs/performance.md: 0.70 ns measured).
SITE_STEP_SECONDS = 1e-9

#: Seconds per sample-step that do not scale with the lattice (bookkeeping, recording).
STEP_SECONDS = 50e-9

#: The longest run started without ``--force``: 30 days of wall-clock time.
HORIZON_SECONDS = 30 * 86400.0


def run_seconds(site_steps: int, sample_steps: int, cores: int = 1) -> float:
    """Estimated wall-clock seconds of ``site_steps`` (sites x steps x samples) and
    ``sample_steps`` (steps x samples) on ``cores`` cores."""
    return (site_steps * SITE_STEP_SECONDS + sample_steps * STEP_SECONDS) / max(1, cores)


def plan_seconds(plan, cores: int = 1, done_sample_steps: int = 0) -> float:
    """Estimated seconds of ``plan`` (an ``EnsemblePlan``) on ``cores`` cores, less the
    ``done_sample_steps`` already done."""
    sample_steps = max(0, plan.steps * plan.samples - done_sample_steps)
    return run_seconds(sample_steps * plan.config.n_elements, sample_steps, cores)


def format_duration(seconds: float) -> str:
    """``under 0.1 s``, ``0.4 s``, ``12 min``, ``3.5 h``, ``2.1 days``, ``1.3e+11 years``."""
    if not math.isfinite(seconds):
        return "forever"
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            v = seconds / size
            return f"{v:.3g} {unit}" if v < 1e4 else f"{v:.2g} {unit}"
    if seconds < 0.1:
        return "under 0.1 s"
    return f"{seconds:.2g} s" if seconds < 10 else f"{seconds:.0f} s"


def about(seconds: float) -> str:
    """``about 3.5 h``; ``under 0.1 s`` for a short run."""
    text = format_duration(seconds)
    return text if text.startswith("under") else f"about {text}"


def rate_text() -> str:
    return f"at {SITE_STEP_SECONDS * 1e9:g} ns per site-step per core"


def check_horizon(seconds: float, what: str, force: bool, hint: str) -> None:
    """A ValueError when ``seconds`` exceed ``HORIZON_SECONDS`` and not ``force``: ``what``
    says what would run (``"this run (32 samples x ... )"``), ``hint`` what to reduce."""
    if force or seconds <= HORIZON_SECONDS:
        return
    raise ValueError(
        f"{what} would take {about(seconds)} ({rate_text()}), beyond the "
        f"horizon of {format_duration(HORIZON_SECONDS)} (docs/reliability.md); {hint}, or pass "
        f"--force to start it anyway"
    )
