"""Gymnasium environment ``ShearBand-v0`` for the extremal-path model of sheared granular matter.

``import shear_env`` registers ``ShearBand-v0`` (single env, native vector env, time limit);
``gym.make("shear_env:ShearBand-v0")`` imports it on the way. The spec is the docstring of
``ShearBandEnv``; ``make_sb3_vec_env`` gives Stable-Baselines3 the native vector env.
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import register, registry

from .params import ACTION_MODES, TASKS, EnvParams, action_from_refresh, refresh_from_action
from .shear_band import ENV_ID, MAX_EPISODE_STEPS, ShearBandEnv, ShearBandVectorEnv

__all__ = [
    "ACTION_MODES",
    "ENV_ID",
    "MAX_EPISODE_STEPS",
    "TASKS",
    "EnvParams",
    "ShearBandEnv",
    "ShearBandVectorEnv",
    "action_from_refresh",
    "make_sb3_vec_env",
    "refresh_from_action",
]

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="shear_env.shear_band:ShearBandEnv",
        vector_entry_point="shear_env.shear_band:ShearBandVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )


def make_sb3_vec_env(num_envs: int, seed: int | None = None, **env_kwargs: Any):
    """An SB3 ``VecEnv`` of ``num_envs`` lattices backed by the native batched env.

    See ``shear_env.sb3.make_sb3_vec_env`` (imported lazily: Stable-Baselines3 is optional).
    """
    from .sb3 import make_sb3_vec_env as make

    return make(num_envs, seed, **env_kwargs)
