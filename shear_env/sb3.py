"""A Stable-Baselines3 ``VecEnv`` backed by the native batched env.

SB3 does not take a Gymnasium ``VectorEnv``; this adapter gives it the native env with SB3's
conventions, exactly as ``DummyVecEnv`` over single envs would: same-step reset, the last
observation of a finished episode in ``info["terminal_observation"]``,
``info["TimeLimit.truncated"]``, float32 rewards, reset infos in ``reset_infos``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .shear_band import MAX_EPISODE_STEPS, ShearBandVectorEnv


def _info_dicts(stats: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """Per-sub-env info dicts (Python scalars, as the single env returns them)."""
    t, bd = stats["t"].tolist(), stats["band_density"].tolist()
    av, hm = stats["avrho"].tolist(), stats["hamming"].tolist()
    bands = list(stats["band"])
    return [
        {"t": t[i], "band": bands[i], "band_density": bd[i], "avrho": av[i], "hamming": hm[i]}
        for i in range(len(t))
    ]


class ShearBandSB3VecEnv(VecEnv):
    """``num_envs`` lattices of ``ShearBand-v0`` as an SB3 ``VecEnv`` (one numba call a step).

    Sub-env ``i`` equals ``DummyVecEnv``'s ``i``-th ``gym.make("ShearBand-v0", **env_kwargs)``
    step for step, seeds included (``seed(s)`` then ``reset()`` seeds sub-env ``i`` with
    ``s + i``). Attributes read by ``get_attr`` and methods called by ``env_method`` are those
    of the one native env ``self.venv``, shared by all sub-envs.
    """

    def __init__(
        self,
        num_envs: int,
        max_episode_steps: int | None = MAX_EPISODE_STEPS,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        self.venv = ShearBandVectorEnv(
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

    def reset(self) -> np.ndarray:
        if any(self._options):
            raise ValueError(f"ShearBand-v0 takes no reset options, got {self._options}")
        obs, stats, _ = self.venv._reset(list(self._seeds), None)
        self.reset_infos = _info_dicts(stats)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self.actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, stats, final = self.venv._step(self.actions)
        dones = terminated | truncated
        if final is None:
            infos = _info_dicts(stats)
        else:
            done, final_obs, final_stats = final
            infos = _info_dicts(final_stats)
            reset_infos = _info_dicts(stats)
            for k, i in enumerate(np.flatnonzero(done)):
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
        return list(self.venv.render())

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


def make_sb3_vec_env(num_envs: int, seed: int | None = None, **env_kwargs: Any) -> VecEnv:
    """An SB3 ``VecEnv`` of ``num_envs`` ``ShearBand-v0`` lattices on the native batched env.

    ``seed``: sub-env ``i`` is seeded ``seed + i`` at the first ``reset()`` (None: fresh
    entropy). ``env_kwargs``: the env's keywords, plus ``max_episode_steps`` (default 256) and
    ``render_mode``. Wrap it in ``VecMonitor`` for SB3's episode statistics.
    """
    env = ShearBandSB3VecEnv(num_envs, **env_kwargs)
    if seed is not None:
        env.seed(seed)
    return env
