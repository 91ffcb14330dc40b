"""The old home of ``ShearBand-v0``, kept so that its import paths keep working.

``ShearBand-v0`` now lives in ``shear_env.v0`` (``ShearBandV0Env``, ``ShearBandV0VectorEnv``),
and what it shares with ``ShearBand-v1`` in ``shear_env._base`` and ``shear_env._vector``; this
module re-exports the names it used to define: ``ENV_ID``, ``MAX_EPISODE_STEPS``, ``ShearBandEnv``,
``ShearBandVectorEnv``, ``EpisodeEndGuard``, ``LargeEnvWarning``, ``batch_space_view`` and the
render and memory limits. New code imports from ``shear_env`` or ``shear_env.v0``.
"""

from __future__ import annotations

from ._base import (
    LARGE_ENV_BYTES,
    LARGE_RESET_SECONDS,
    MAX_FRAME_BYTES,
    MAX_RENDER_SCALE,
    RENDER_FPS,
    RESET_SECONDS_PER_ELEMENT,
    RESET_SECONDS_PER_ENV,
    LargeEnvWarning,
    _check_render,
    _check_seed,
    _memory_guard,
)
from ._vector import _NativeVectorEnv, batch_space_view
from .ids import ENV_ID_V0
from .v0 import (
    ENV_ID,
    MAX_EPISODE_STEPS,
    EpisodeEndGuard,
    ShearBandEnv,
    ShearBandV0Env,
    ShearBandV0VectorEnv,
    ShearBandVectorEnv,
)

__all__ = [
    "ENV_ID",
    "ENV_ID_V0",
    "LARGE_ENV_BYTES",
    "LARGE_RESET_SECONDS",
    "MAX_EPISODE_STEPS",
    "MAX_FRAME_BYTES",
    "MAX_RENDER_SCALE",
    "RENDER_FPS",
    "RESET_SECONDS_PER_ELEMENT",
    "RESET_SECONDS_PER_ENV",
    "EpisodeEndGuard",
    "LargeEnvWarning",
    "ShearBandEnv",
    "ShearBandV0Env",
    "ShearBandV0VectorEnv",
    "ShearBandVectorEnv",
    "_NativeVectorEnv",
    "_check_render",
    "_check_seed",
    "_memory_guard",
    "batch_space_view",
]
