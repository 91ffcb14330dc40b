"""Core of the extremal-path model of sheared granular matter (Torok, Krishnamurthy, Kertesz, Roux).

Knows nothing of Gymnasium, torch or plotting; ``shear_env`` and ``agents`` build on it.
"""

from ._version import __version__
from .batch import sample_seeds
from .config import ModelConfig
from .ensemble import (
    OBSERVABLES,
    EnsemblePlan,
    EnsembleResult,
    load_result,
    log_times,
    plan_ensemble,
    resume_ensemble,
    run_ensemble,
)
from .model import ShearModel, StepRecord, minimal_band

__all__ = [
    "OBSERVABLES",
    "EnsemblePlan",
    "EnsembleResult",
    "plan_ensemble",
    "resume_ensemble",
    "load_result",
    "log_times",
    "run_ensemble",
    "ModelConfig",
    "ShearModel",
    "StepRecord",
    "__version__",
    "minimal_band",
    "sample_seeds",
]
