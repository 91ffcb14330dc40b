"""Core of the extremal-path model of sheared granular matter (Torok, Krishnamurthy, Kertesz, Roux).

Knows nothing of Gymnasium, torch or plotting; ``shear_env`` and ``agents`` build on it.
"""

from ._batch import sample_seeds
from ._version import __version__
from .config import ModelConfig
from .model import ShearModel, StepRecord, minimal_band

__all__ = [
    "ModelConfig",
    "ShearModel",
    "StepRecord",
    "__version__",
    "minimal_band",
    "sample_seeds",
]
