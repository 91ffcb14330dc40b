"""The native batched vector env that ``ShearBand-v0`` and ``ShearBand-v1`` share.

``_NativeVectorEnv`` holds what does not depend on the task: its own arguments, the batched
spaces (``batch_space_view``), one uniform stream per sub-env (seeded ``seed + i``, kept
across automatic resets), the reset mask, the three autoreset modes, Gymnasium's vector info
and frames. A version (``shear_env.v0``, ``shear_env.v1``) subclasses it and fills in the
hooks: how its engine is built, how an episode starts, steps, ends and is observed.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, Generic, TypeVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._base import RENDER_FPS, _can_render, _check_render, _check_seed, _memory_guard
from ._engine import _Engine, _UniformStreams
from .params import _Geometry, check_actions

ParamsT = TypeVar("ParamsT", bound=_Geometry)


def batch_space_view(space: spaces.Space, n: int) -> spaces.Space:
    """``gymnasium.vector.utils.batch_space(space, n)`` for a ``Box`` (or a ``Dict`` of them)
    whose bounds are read-only broadcast views of the single space's: equal to Gymnasium's
    batched space, but it holds no ``n`` copies of the bounds (10 bytes per element and env:
    8 GiB for 100000 envs of 64 x 64) and takes no time to make."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict(
            {k: batch_space_view(s, n) for k, s in space.spaces.items()},
            seed=copy.deepcopy(space.np_random),
        )
    if not isinstance(space, spaces.Box):
        return batch_space(space, n)
    box = spaces.Box(
        space.low[None].copy(),
        space.high[None].copy(),
        dtype=space.dtype,
        seed=copy.deepcopy(space.np_random),
    )
    shape = (int(n), *space.shape)
    box._shape = shape
    for name in ("low", "high", "bounded_below", "bounded_above"):
        setattr(box, name, np.broadcast_to(getattr(box, name), shape))
    return box


def _take(obs: np.ndarray | dict[str, np.ndarray], idx: Any) -> Any:
    """``obs[idx]`` of a batched observation, an array (v0) or a dict of arrays (v1)."""
    if isinstance(obs, dict):
        return {k: v[idx] for k, v in obs.items()}
    return obs[idx]


class _NativeVectorEnv(VectorEnv, Generic[ParamsT]):
    """What the native vector envs of ``ShearBand-v0`` and ``ShearBand-v1`` share: their own
    arguments, the spaces, one uniform stream per sub-env (seeded ``seed + i``, kept across
    automatic resets), the reset mask, the three autoreset modes, Gymnasium's vector info and
    rendering. The sub-class builds the engine and says how an episode starts, steps, ends
    and is observed (the hooks below); ``_reset`` and ``_step`` return arrays, for the SB3
    adapter (``shear_env.sb3``)."""

    _ENV_ID = ""
    _PARAMS: type[ParamsT]  # the parameters, built from the env's keywords (``from_kwargs``)
    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": RENDER_FPS,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        render_scale: int = 8,
        parallel: bool | str = "auto",
        **kwargs: Any,
    ) -> None:
        """The arguments of ``ShearBandV0VectorEnv``: checked, then the spaces, the engine
        (``_make_engine``) and the streams are allocated under the memory guard (a ValueError
        naming lx and ly)."""
        params = self._PARAMS.from_kwargs(**kwargs)
        self._params = params
        if not (isinstance(parallel, bool | np.bool_) or parallel == "auto"):
            raise ValueError(f"parallel must be True, False or 'auto', got {parallel!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a whole number >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, int | np.integer)
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be a whole number >= 1 or None, got {max_episode_steps!r}"
            )
        try:
            autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]} or an "
                f"AutoresetMode, got {autoreset_mode!r}"
            ) from None
        modes = type(self).metadata["render_modes"]
        self.render_scale = _check_render(render_mode, modes, render_scale, params, int(num_envs))
        self.render_mode = render_mode
        self.num_envs = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.autoreset_mode = autoreset_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": autoreset_mode}
        with _memory_guard(params, self.num_envs, vector=True):
            self.single_observation_space = self._single_observation_space(params)
            self.observation_space = batch_space_view(self.single_observation_space, self.num_envs)
            self._engine = self._make_engine(params, parallel)
            self._streams = _UniformStreams(self.num_envs, params.lx)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = batch_space_view(self.single_action_space, self.num_envs)
        self.noop_action = params.noop_action
        self._autoreset = np.zeros(self.num_envs, np.bool_)
        self._started = False

    # --- the hooks: each version fills in the first seven ----------------------------------
    def _single_observation_space(self, params: ParamsT) -> spaces.Space:
        raise NotImplementedError

    def _make_engine(self, params: ParamsT, parallel: bool | str) -> _Engine:
        """The engine of the ``num_envs`` lattices (the frames are drawn from it)."""
        raise NotImplementedError

    def _conditions(self, options: dict[str, Any] | None) -> tuple[np.ndarray, ...]:
        """The per-sub-env episode conditions of the reset options (``reset_mask`` aside), one
        ``(num_envs,)`` array each (a ValueError for an option the version does not take)."""
        raise NotImplementedError

    def _start(self, i: int, rng: Any, *condition: float) -> None:
        """A new episode of lattice ``i`` from ``rng`` (the one-by-one path; ``condition``:
        the values of ``_conditions`` for it, or none: drawn)."""
        raise NotImplementedError

    def _start_many(self, idx: np.ndarray, conditions: tuple[np.ndarray, ...]) -> None:
        """New episodes of the lattices ``idx`` from their streams, in one kernel call per
        chunk (``conditions``: one array aligned with ``idx`` each, or none: drawn)."""
        raise NotImplementedError

    def _advance(self) -> None:
        """One step of every lattice with the uniforms in ``self._engine.u``."""
        raise NotImplementedError

    def _observe(self, rewards: bool) -> tuple[Any, np.ndarray | None, dict[str, np.ndarray]]:
        """The observations, the rewards since the last call (None unless ``rewards``) and
        the stats arrays."""
        raise NotImplementedError

    def _check_steppable(self) -> None:
        """Refuse a step of a sub-env whose episode ended and was not reset (``DISABLED``
        autoreset; the other modes reset ended sub-envs themselves)."""
        ended, why = self._ended()
        if ended.any():
            raise RuntimeError(
                f"sub-env(s) {np.flatnonzero(ended).tolist()} ended ({why}); reset them first, "
                "e.g. reset(options={'reset_mask': mask})"
            )

    def _ended(self) -> tuple[np.ndarray, str]:
        """The sub-envs whose episode is over, and why (here: truncated by the time limit)."""
        if self.max_episode_steps is None:
            return np.zeros(self.num_envs, np.bool_), ""
        ended = self._engine.state.ts >= self.max_episode_steps
        return ended, f"truncated after max_episode_steps={self.max_episode_steps} steps"

    def _terminated(self) -> np.ndarray:
        """The sub-envs whose episode the last step terminated (here: none)."""
        return np.zeros(self.num_envs, np.bool_)

    def _zero_pending(self, stats: dict[str, np.ndarray], pending: np.ndarray) -> None:
        """Clear the stats of the sub-envs that a NEXT_STEP reset stepped for nothing."""

    def _after_reset(
        self, fresh: dict[str, np.ndarray], stats: dict[str, np.ndarray], done: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The stats after a SAME_STEP reset of ``done`` (``stats``: those of the step)."""
        return fresh

    @property
    def params(self) -> ParamsT:
        """The env's parameters (``EnvParams``; v1: ``EnvParamsV1``)."""
        return self._params

    @property
    def config(self):
        """The model's ``core.ModelConfig``."""
        return self.params.model

    # --- reset -----------------------------------------------------------------------------
    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | np.ndarray | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Reset every sub-env (or those of ``options["reset_mask"]``): ``seed`` is None, an
        int ``s >= 0`` (sub-env ``i`` gets ``s + i``) or a list of ``num_envs`` such seeds
        (None keeps a sub-env's stream); anything else is a ValueError."""
        obs, stats, mask = self._reset(seed, options)
        return obs, self._vector_info(stats, mask)

    def _seeds(self, seed: Any) -> list[int | None]:
        """Per-sub-env seeds: None, an int ``s >= 0`` (``s + i``) or a list of ``num_envs``
        seeds (None keeps a sub-env's stream); anything else is a ValueError."""
        n = self.num_envs
        if isinstance(seed, list | tuple | np.ndarray) and np.ndim(seed) == 1:
            seeds = [_check_seed(s) for s in seed]
            if len(seeds) != n:
                raise ValueError(f"a seed list needs num_envs={n} entries, got {len(seeds)}")
            return seeds
        first = _check_seed(seed)  # one seed (anything else gets the single env's message)
        if first is not None:
            VectorEnv.reset(self, seed=first)
        return [None if first is None else first + i for i in range(n)]

    def _reset(
        self, seed: Any, options: dict[str, Any] | None
    ) -> tuple[Any, dict[str, np.ndarray], np.ndarray | None]:
        """The reset as arrays: obs, stats, and the reset mask (None: all)."""
        n = self.num_envs
        conditions = self._conditions(options)
        mask = dict(options or {}).get("reset_mask")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(
                    f"options['reset_mask'] must be a bool array of shape ({n},) with at least "
                    f"one True entry, got {mask!r}"
                )
        return self._reset_parsed(self._seeds(seed), conditions, mask)

    def _reset_parsed(
        self,
        seeds: list[int | None],
        conditions: tuple[np.ndarray, ...],
        mask: np.ndarray | None,
    ) -> tuple[Any, dict[str, np.ndarray], np.ndarray | None]:
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        self._reset_many(idx, [seeds[i] for i in idx], tuple(c[idx] for c in conditions))
        self._autoreset[idx] = False
        self._started = True
        obs, _, stats = self._observe(rewards=False)
        return obs, stats, mask

    #: reset many sub-envs with one kernel call (False: one by one, ``_reset_one``; the
    #: reference the tests compare the batched reset with, bit for bit)
    _batched_reset = True

    def _reset_many(
        self,
        idx: np.ndarray,
        seeds: list[int | None] | None = None,
        conditions: tuple[np.ndarray, ...] = (),
    ) -> None:
        """New episodes of the sub-envs ``idx``: ``seeds[k]`` (None keeps a stream) and
        ``conditions`` aligned with ``idx``."""
        if not self._batched_reset:
            for k, i in enumerate(idx):
                seed = None if seeds is None else seeds[k]
                self._reset_one(int(i), seed, *(c[k] for c in conditions))
            return
        for k, i in enumerate(idx):
            seed = None if seeds is None else seeds[k]
            if seed is not None or self._streams.gens[i] is None:
                self._streams.seed(int(i), seeding.np_random(seed)[0])
        self._start_many(np.asarray(idx, np.int64), conditions)

    def _reset_one(self, i: int, seed: int | None = None, *condition: float) -> None:
        if seed is not None or self._streams.gens[i] is None:
            self._streams.seed(i, seeding.np_random(seed)[0])
        self._start(i, self._streams.view(i), *condition)

    # --- step ------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        obs, rewards, term, trunc, stats, final = self._step(actions)
        infos = self._vector_info(stats)
        if final is not None:
            done, final_obs, final_stats = final
            fo = np.full(self.num_envs, None, dtype=object)
            for k, i in enumerate(np.flatnonzero(done)):
                fo[i] = _take(final_obs, k)
            infos["final_obs"], infos["_final_obs"] = fo, done.copy()
            infos["final_info"], infos["_final_info"] = self._vector_info(final_stats, done), done
        return obs, rewards, term, trunc, infos

    def _step(
        self, actions: np.ndarray
    ) -> tuple[
        Any,
        np.ndarray,
        np.ndarray,
        np.ndarray,
        dict[str, np.ndarray],
        tuple[np.ndarray, Any, dict[str, np.ndarray]] | None,
    ]:
        """The step as arrays: obs, rewards, terminated, truncated, stats, final.

        ``final`` is None, or for ``SAME_STEP`` when some sub-envs ended, ``(done, obs[done],
        stats)``: their last observations and their last stats (full arrays) before the reset.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        eng = self._engine
        pending = None
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._autoreset.any():
            pending = self._autoreset.copy()
        if self.autoreset_mode == AutoresetMode.DISABLED:  # otherwise ended sub-envs reset
            self._check_steppable()
        if self.params.action_mode != "paper":
            eng.set_actions(check_actions(actions, self.num_envs))
        self._streams.next_rows(eng.u, skip=pending)
        self._advance()
        terminated = self._terminated()
        if self.max_episode_steps is None:
            truncated = np.zeros(self.num_envs, np.bool_)
        else:
            truncated = eng.state.ts >= self.max_episode_steps
        if pending is not None:  # these were stepped for nothing; their reset replaces it
            self._reset_many(np.flatnonzero(pending))
            terminated[pending] = False
            truncated[pending] = False
        obs, rewards, stats = self._observe(rewards=True)
        assert rewards is not None  # _observe(rewards=True) returns them
        if pending is not None:
            rewards[pending] = 0.0
            self._zero_pending(stats, pending)
        final = None
        done = terminated | truncated
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            final = (done, _take(obs, done), stats)
            self._reset_many(np.flatnonzero(done))
            obs, _, fresh = self._observe(rewards=False)
            stats = self._after_reset(fresh, stats, done)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = done
        return obs, rewards, terminated, truncated, stats, final

    def _vector_info(
        self, stats: dict[str, np.ndarray], mask: np.ndarray | None = None
    ) -> dict[str, Any]:
        """Gymnasium's vector info: each key an array (0 where ``mask`` is False) and ``_key``."""
        infos: dict[str, Any] = {}
        if mask is None:
            ones = np.ones(self.num_envs, np.bool_)
            for k, v in stats.items():
                infos[k] = v
                infos["_" + k] = ones.copy()
            return infos
        for k, v in stats.items():
            w = np.zeros_like(v)
            w[mask] = v[mask]
            infos[k] = w
            infos["_" + k] = mask.copy()
        return infos

    # --- the rest --------------------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, ...] | None:
        if not _can_render(self):
            return None
        return tuple(self._engine.rgb(i, self.render_scale) for i in range(self.num_envs))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_envs={self.num_envs}, {self.params!r})"
