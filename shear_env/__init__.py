"""Gymnasium environments ``ShearBand-v0`` and ``ShearBand-v1`` for the extremal-path model of
sheared granular matter.

``import shear_env`` registers ``ShearBand-v0`` (single env, native vector env, time limit) and
``ShearBand-v1`` (budgeted compaction under a torque limit, conditions drawn per episode; single
env and native vector env); ``gym.make("shear_env:ShearBand-v1")`` imports them on the way. The
specs are the docstrings of ``ShearBandV0Env`` (``shear_env.v0``) and ``ShearBandV1Env``
(``shear_env.v1``); ``make_sb3_vec_env`` gives Stable-Baselines3 either native vector env.
``ShearBandEnv``, ``ShearBandVectorEnv`` and ``ENV_ID`` are the old names of ``ShearBandV0Env``,
``ShearBandV0VectorEnv`` and ``ENV_ID_V0``.
"""

from __future__ import annotations

import warnings
from typing import Any

from gymnasium.envs.registration import register, registry

from ._base import LargeEnvWarning
from .ids import ENV_ID_V0, ENV_ID_V1
from .params import ACTION_MODES, TASKS, EnvParams, action_from_refresh, refresh_from_action
from .v0 import (
    ENV_ID,
    MAX_EPISODE_STEPS,
    EpisodeEndGuard,
    ShearBandEnv,
    ShearBandV0Env,
    ShearBandV0VectorEnv,
    ShearBandVectorEnv,
)
from .v1 import ShearBandV1Env, ShearBandV1VectorEnv

__all__ = [
    "ACTION_MODES",
    "ENV_ID",
    "ENV_ID_V0",
    "ENV_ID_V1",
    "MAX_EPISODE_STEPS",
    "TASKS",
    "EnvParams",
    "EpisodeEndGuard",
    "LargeEnvWarning",
    "ShearBandEnv",
    "ShearBandV0Env",
    "ShearBandV0VectorEnv",
    "ShearBandV1Env",
    "ShearBandV1VectorEnv",
    "ShearBandVectorEnv",
    "action_from_refresh",
    "make_sb3_vec_env",
    "refresh_from_action",
]

if ENV_ID_V0 not in registry:
    register(
        id=ENV_ID_V0,
        entry_point="shear_env.v0:ShearBandV0Env",
        vector_entry_point="shear_env.v0:ShearBandV0VectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
if ENV_ID_V1 not in registry:  # finite horizon: the budget terminates, no time limit
    register(
        id=ENV_ID_V1,
        entry_point="shear_env.v1:ShearBandV1Env",
        vector_entry_point="shear_env.v1:ShearBandV1VectorEnv",
    )
# Gymnasium warns that an id is "out of date" once a higher version is registered. v0 and v1 are
# two tasks, both current (v0's numbers and models stay valid), so that notice would mislead.
warnings.filterwarnings(
    "ignore", message=rf".*{ENV_ID_V0} is out of date", category=DeprecationWarning
)


def make_sb3_vec_env(
    num_envs: int, seed: int | None = None, env_id: str = ENV_ID_V0, **env_kwargs: Any
) -> Any:
    """An SB3 ``VecEnv`` of ``num_envs`` lattices backed by the native batched env of
    ``env_id`` (``ENV_ID_V0`` or ``ENV_ID_V1``).

    See ``shear_env.sb3.make_sb3_vec_env`` (imported lazily: Stable-Baselines3 is optional).
    """
    from .sb3 import make_sb3_vec_env as make

    return make(num_envs, seed, env_id=env_id, **env_kwargs)
