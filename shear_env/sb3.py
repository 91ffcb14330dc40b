"""A Stable-Baselines3 ``VecEnv`` backed by the native batched env (``ShearBand-v0`` or -v1).

SB3 does not take a Gymnasium ``VectorEnv``; this adapter gives it the native env with SB3's
conventions, exactly as ``DummyVecEnv`` over single envs would: same-step reset, the last
observation of a finished episode in ``info["terminal_observation"]``,
``info["TimeLimit.truncated"]``, float32 rewards, reset infos in ``reset_infos``; a Dict
observation (v1) as a dict of arrays, its terminal observation a dict.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .ids import ENV_ID_V0, ENV_ID_V1
from .v0 import ShearBandV0VectorEnv
from .v1 import ShearBandV1VectorEnv

VECTOR_ENVS: dict[str, type[ShearBandV0VectorEnv] | type[ShearBandV1VectorEnv]] = {
    ENV_ID_V0: ShearBandV0VectorEnv,
    ENV_ID_V1: ShearBandV1VectorEnv,
}
REGISTERED = "registered"  # max_episode_steps: the registered time limit (v0: 256, v1: none)


def _info_dicts(stats: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """Per-sub-env info dicts (Python scalars and band rows, as the single env returns them)."""
    cols = {k: (v.tolist() if v.ndim == 1 else list(v)) for k, v in stats.items()}
    n = len(cols["t"])
    return [{k: c[i] for k, c in cols.items()} for i in range(n)]


class ShearBandSB3VecEnv(VecEnv):
    """``num_envs`` lattices of ``ShearBand-v0`` or ``-v1`` as an SB3 ``VecEnv`` (one numba
    call a step).

    Sub-env ``i`` equals ``DummyVecEnv``'s ``i``-th ``gym.make(env_id, **env_kwargs)`` step
    for step, seeds included (``seed(s)`` then ``reset()`` seeds sub-env ``i`` with ``s + i``);
    for v1, ``set_options`` passes each sub-env its single-env reset options. Attributes read
    by ``get_attr`` and methods called by ``env_method`` are those of the one native env
    ``self.venv``, shared by all sub-envs.
    """

    def __init__(
        self,
        num_envs: int,
        max_episode_steps: int | None | str = REGISTERED,
        render_mode: str | None = None,
        env_id: str = ENV_ID_V0,
        **env_kwargs: Any,
    ) -> None:
        if env_id not in VECTOR_ENVS:
            raise ValueError(f"env_id must be one of {sorted(VECTOR_ENVS)}, got {env_id!r}")
        if isinstance(max_episode_steps, str):
            if max_episode_steps != REGISTERED:
                raise ValueError(
                    f"max_episode_steps must be a whole number >= 1, None or {REGISTERED!r} (the "
                    f"registered limit), got {max_episode_steps!r}"
                )
            max_episode_steps = gym.spec(env_id).max_episode_steps
        self.env_id = env_id
        self.venv = VECTOR_ENVS[env_id](
            num_envs,
            max_episode_steps=max_episode_steps,
            autoreset_mode=AutoresetMode.SAME_STEP,
            render_mode=render_mode,
            **env_kwargs,
        )
        super().__init__(
            self.venv.num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self.actions: np.ndarray | None = None

    def reset(self):
        if isinstance(self.venv, ShearBandV1VectorEnv):
            obs, stats, _ = self.venv._reset_each(list(self._seeds), list(self._options))
        elif any(self._options):
            raise ValueError(f"{ENV_ID_V0} takes no reset options, got {self._options}")
        else:
            obs, stats, _ = self.venv._reset(list(self._seeds), None)
        self.reset_infos = _info_dicts(stats)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self.actions = actions

    def step_wait(self):
        if self.actions is None:
            raise RuntimeError("call step_async(actions) before step_wait()")
        obs, rewards, terminated, truncated, stats, final = self.venv._step(self.actions)
        dones = terminated | truncated
        if final is None:
            infos = _info_dicts(stats)
        else:
            done, final_obs, final_stats = final
            infos = _info_dicts(final_stats)
            reset_infos = _info_dicts(stats)
            for k, i in enumerate(np.flatnonzero(done)):
                if isinstance(final_obs, dict):
                    infos[i]["terminal_observation"] = {key: v[k] for key, v in final_obs.items()}
                else:
                    infos[i]["terminal_observation"] = final_obs[k]
                self.reset_infos[i] = reset_infos[i]
        time_limit = (truncated & ~terminated).tolist()
        for info, tl in zip(infos, time_limit, strict=True):
            info["TimeLimit.truncated"] = tl
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"The render mode is {self.render_mode}, but get_images() needs 'rgb_array'.",
                stacklevel=2,
            )
            return [None] * self.num_envs
        frames = self.venv.render()  # a tuple: the render mode is "rgb_array"
        return [None] * self.num_envs if frames is None else list(frames)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def make_sb3_vec_env(
    num_envs: int, seed: int | None = None, env_id: str = ENV_ID_V0, **env_kwargs: Any
) -> VecEnv:
    """An SB3 ``VecEnv`` of ``num_envs`` ``env_id`` lattices on the native batched env.

    ``env_id``: ``ENV_ID_V0`` (default) or ``ENV_ID_V1`` (a Dict observation: use
    ``MultiInputPolicy``). ``seed``: sub-env ``i`` is seeded ``seed + i`` at the first
    ``reset()`` (None: fresh entropy). ``env_kwargs``: the env's keywords, plus
    ``max_episode_steps`` (default: the registered limit, 256 for v0 and none for v1) and
    ``render_mode``. Wrap it in ``VecMonitor`` for SB3's episode statistics.
    """
    env = ShearBandSB3VecEnv(num_envs, env_id=env_id, **env_kwargs)
    if seed is not None:
        env.seed(seed)
    return env
