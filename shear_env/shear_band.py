"""``ShearBand-v0``: the extremal-path model of sheared granular matter as a Gymnasium env.

The single env (``ShearBandEnv``) and the native batched vector env (``ShearBandVectorEnv``)
live here, as Gymnasium's cart-pole does; ``shear_env/__init__.py`` registers both under one id.
"""

from __future__ import annotations

import contextlib
import copy
import math
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import DependencyNotInstalled
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from core.config import format_bytes

from ._engine import _Engine, _UniformStreams
from .params import EnvParams, check_actions

ENV_ID = "ShearBand-v0"
MAX_EPISODE_STEPS = 256
RENDER_FPS = 30
#: ``render_scale``: pixels per lattice cell, at most this many ...
MAX_RENDER_SCALE = 64
#: ... and ``render()`` in ``rgb_array`` mode returns at most this many bytes of frames at once
MAX_FRAME_BYTES = 1 << 30
#: a vector env that would hold more than this many bytes, or whose reset would take more than
#: ``LARGE_RESET_SECONDS``, says so when it is made (``LargeEnvWarning``)
LARGE_ENV_BYTES = 4 << 30
LARGE_RESET_SECONDS = 10.0
# the batched reset's cost, measured on a 2-core machine with both cores busy (100000 envs of
# 64 x 64: 14 s, 26 s for the first reset, which also touches the fields' memory): a generator
# per seeded sub-env and the draw of its field, then the kernel and the observation
RESET_SECONDS_PER_ENV = 35e-6
RESET_SECONDS_PER_ELEMENT = 30e-9


class LargeEnvWarning(UserWarning):
    """A vector env so large that making and resetting it takes noticeable memory and time."""


def _check_render(
    render_mode: Any, modes: list[str], render_scale: Any, params: Any = None, frames: int = 1
) -> int:
    """``render_scale`` as an int in ``[1, MAX_RENDER_SCALE]``; with ``render_mode=
    "rgb_array"`` also small enough that ``frames`` frames of the lattice of ``params`` fit in
    ``MAX_FRAME_BYTES`` (ValueError naming the allowed range)."""
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}")
    allowed = f"render_scale must be a whole number in [1, {MAX_RENDER_SCALE}]"
    if isinstance(render_scale, bool) or not isinstance(render_scale, int | np.integer):
        raise ValueError(f"{allowed} (pixels per lattice cell), got {render_scale!r}")
    if not 1 <= render_scale <= MAX_RENDER_SCALE:
        raise ValueError(f"{allowed} (pixels per lattice cell), got {render_scale!r}")
    scale = int(render_scale)
    if render_mode == "rgb_array" and params is not None:
        per = frames * params.lx * params.ly * 3  # bytes of the frames at scale 1
        top = min(MAX_RENDER_SCALE, math.isqrt(MAX_FRAME_BYTES // per))
        what = f"{frames} frame{'s' if frames != 1 else ''} of a {params.ly} x {params.lx} lattice"
        if top < 1:
            raise ValueError(
                f"render_mode='rgb_array': {what} take {format_bytes(per)} even at "
                f"render_scale=1, more than {format_bytes(MAX_FRAME_BYTES)}; use fewer envs or "
                "no render_mode"
            )
        if scale > top:
            raise ValueError(
                f"render_scale must be a whole number in [1, {top}] for {what} (render() returns "
                f"at most {format_bytes(MAX_FRAME_BYTES)} of frames at once), got {scale}"
            )
    return scale


def _check_no_options(options: dict[str, Any] | None) -> None:
    if options:
        raise ValueError(f"ShearBand-v0 takes no reset options, got {sorted(options)}")


def _check_seed(seed: Any) -> int | None:
    """A reset seed: None or a non-negative int (numpy ints too); the same message for the
    single env, the vector env and each entry of a vector env's seed list."""
    if seed is None or (isinstance(seed, int | np.integer) and not isinstance(seed, bool)):
        if seed is not None and seed < 0:
            raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
        return None if seed is None else int(seed)
    raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")


def _extra_bytes(params: EnvParams, n: int, vector: bool) -> int:
    """Bytes beside the lattices: an observation space holds float32 low and high and two bool
    masks, 10 bytes an element (the vector env's batched space is a view of its single one's);
    observations are float32, two batches of them in the vector env (SAME_STEP)."""
    return params.n_channels * params.model.n_elements * (10 + (8 * n if vector else 4))


def _warn_if_large(params: EnvParams, n: int, extra: int) -> None:
    m = params.model
    held = m.state_bytes(n) + extra
    seconds = n * (RESET_SECONDS_PER_ENV + m.n_elements * RESET_SECONDS_PER_ELEMENT)
    if held < LARGE_ENV_BYTES and seconds < LARGE_RESET_SECONDS:
        return
    warnings.warn(
        f"{n} envs of a {m.ly} x {m.lx} lattice (lx={m.lx}, ly={m.ly}) hold about "
        f"{format_bytes(held)} of memory (about {format_bytes(held // n)} each), and a reset "
        f"of all of them draws {n * m.n_elements:.3g} uniforms: roughly {seconds:.0f} s (as "
        "measured on a busy 2-core machine; a seeded reset makes a generator per env); fewer "
        "or smaller envs make and reset faster",
        LargeEnvWarning,
        stacklevel=5,
    )


@contextlib.contextmanager
def _memory_guard(params: EnvParams, n: int, vector: bool):
    """A ValueError naming lx and ly before N lattices, their spaces and observations are
    allocated, or when an allocation fails all the same (a limit the estimate cannot see)."""
    what = f"{n} envs of " if vector else "an env of "
    extra = _extra_bytes(params, n, vector)
    params.model.check_memory(n, extra=extra, what=what)
    if vector:
        _warn_if_large(params, n, extra)
    try:
        yield
    except MemoryError:
        m = params.model
        raise ValueError(
            f"{what}a {m.ly} x {m.lx} lattice (lx={m.lx}, ly={m.ly}) could not be allocated "
            f"(about {format_bytes(m.state_bytes(n) + extra)}); reduce lx or ly"
        ) from None


class ShearBandEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    The extremal-path model of a sheared loose granular packing (Torok, Krishnamurthy, Kertesz,
    Roux, "Shearing of loose granular materials: a statistical mesoscopic model"; conventions in
    docs/model.md). A density field ``rho[y, x]`` in ``[0, 1]`` fills an ``Ly x Lx``
    lattice. Shear localises on the weakest path across the sample, the band ``P*`` spanning
    ``x = 0 ... Lx-1`` with the smallest total density; each time step the grains on ``P*`` are
    rearranged, i.e. every band element gets a fresh density drawn from ``U[a, b]``, and the band
    is searched again on the new field. The paper fixes ``[a, b] = [0, 1]``; here the agent
    chooses the refresh range each step, i.e. how the shear band re-packs (a vibration or a
    confining-pressure protocol, in laboratory terms), and is paid for compacting the material
    without letting the shear stress (the band's density) run away.

    ## Action Space

    A ``Box(-1, 1, (2,), float32)`` action ``x`` sets the refresh range ``0 <= a <= b <= 1``.
    Values outside ``[-1, 1]`` are clipped to it; NaN or infinity raise ``ValueError``.

    | action_mode              | mapping                                                        |
    |--------------------------|----------------------------------------------------------------|
    | `"center_width"` default | `m = (x0+1)/2`, `f = (x1+1)/2`, `a, b = m -+ f*min(m, 1-m)`    |
    | `"endpoints"`            | `(x0+1)/2` and `(x1+1)/2`, sorted into `a <= b`                |
    | `"paper"`                | the action is ignored; every refresh uses ``refresh``          |

    In ``center_width``, ``x0`` sets the mean density of the re-packed band and ``x1`` its
    spread (``-1``: deterministic, ``+1``: the widest range with that mean). Both mappings are
    exact in float64 at the paper's range: ``env.unwrapped.noop_action`` (``[0, 1]`` resp.
    ``[-1, 1]``) gives ``(a, b) = (0.0, 1.0)`` bit for bit, so no-op steps reproduce
    ``core.ShearModel`` exactly. ``shear_env.refresh_from_action`` and
    ``shear_env.action_from_refresh`` convert between the two.

    ## Observation Space

    ``Box(0, 1, (C, Ly, Lx), float32)``, channel-first. Channel 0 is the density field
    ``rho[y, x]`` (``x`` along the band, ``y`` across it). With ``band_channel=True`` (default)
    channel 1 is 1.0 on the current band ``P*_t`` (where the next refresh will happen) and 0.0
    elsewhere; otherwise ``C = 1``.

    ## Rewards

    With ``S_off = sum(rho) - S(P*)``, the mass off the current band, and ``sigma = S(P*)/Lx``
    the band's mean density after the step (``band_density``; the shear stress up to a constant,
    i.e. the force the machine must supply for the next shear increment), each step's
    compaction is

        c_t = (S_off(t+1) - S_off(t)) / Lx = (Ly - 1) * (avrho(t+1) - avrho(t)),  0 <= c_t <= 1

    (the density gained by the bulk, counted in band-fulls; it is never negative because the
    refreshed old band is itself a candidate path). The ``task`` keyword picks the reward:

    - ``"stress_limit"`` (default), densify under a stress limit:
      ``r_t = c_t - stress_penalty * max(0, sigma(t+1) - stress_limit)``. A shear cell has a
      torque limit: compact the packing as much as possible while the stress needed to keep
      shearing stays below ``stress_limit`` (default 0.5, the paper's steady-state band density).
      Refreshing with ``[1, 1]`` compacts fastest but makes the weakest path strong, so the
      stress soars; refreshing low keeps the stress down but stops the compaction.
    - ``"shear_work"``, compaction against shear work: ``r_t = c_t - work_cost * sigma(t+1)``.
      One step is one unit of shear displacement, so ``sigma`` is the work it costs; the
      return is the total compaction minus ``work_cost`` times the total shear work (the
      difference, not the ratio, so the reward stays finite when the stress vanishes).

    Rewards are finite: ``c_t`` lies in ``[0, 1]``, the penalty in ``[0, stress_penalty]``
    resp. ``[0, work_cost]``; a return is at most ``(Ly - 1) * (1 - avrho(0))`` (about 7.0 on
    16 x 16). No constant action solves either task: one-line feedback rules (``StressGuard``,
    ``CompactThenDilate`` in ``shear_env.policies``) beat every constant range.
    ``python -m shear_env.policies`` measures them; ``docs/env.md`` has the table.

    ## Starting State

    ``rho`` i.i.d. ``U[rho_init, 1]`` (default ``rho_init = 0``), drawn from ``self.np_random``
    (``Ly * Lx`` uniforms, row-major), and its minimal band ``P*_0``. Each step then takes
    ``Lx`` uniforms, one per column: exactly ``core.ShearModel(config, seed=s)``'s stream after
    ``reset(seed=s)``.

    ## Episode End

    No task terminates. Episodes are truncated after ``max_episode_steps`` steps (256 as
    registered, i.e. the field refreshed ``Ly`` times over for 16 x 16). Gymnasium's
    ``TimeLimit`` truncates them, and lets a caller step on afterwards;
    ``shear_env.EpisodeEndGuard(gym.make(...))`` refuses such a step (``RuntimeError`` until
    ``reset()``), as ShearBand-v1 refuses one after its budget. The vector env refuses it
    itself with ``autoreset_mode=DISABLED``, and otherwise resets the sub-env (Gymnasium 1.x).

    ## Arguments

    ``gym.make("shear_env:ShearBand-v0", **kwargs)`` (or ``gym.make("ShearBand-v0")`` after
    ``import shear_env``) with:

    | keyword          | default          | meaning                                              |
    |------------------|------------------|------------------------------------------------------|
    | `lattice`        | `"site"`         | `"site"` or `"tilted"` (see `core.ModelConfig`)      |
    | `lx`, `ly`       | `16`, `16`       | columns (band length) and rows; `ly >= 2`            |
    | `boundary`       | `"periodic"`     | rows `"periodic"` or `"open"`                        |
    | `rho_init`       | `0.0`            | initial densities `U[rho_init, 1]`                   |
    | `refresh`        | `(0.0, 1.0)`     | the fixed range of `action_mode="paper"`             |
    | `dtype`          | `"float64"`      | the field's precision (`core.ModelConfig.dtype`)     |
    | `search`, ...    | core's defaults  | any other `core.ModelConfig` field                   |
    | `config`         | `None`           | a whole `core.ModelConfig` instead of its fields     |
    | `task`           | `"stress_limit"` | `"stress_limit"` or `"shear_work"`                   |
    | `stress_limit`   | `0.5`            | the stress limit of `stress_limit`, in [0, 1]        |
    | `stress_penalty` | `10.0`           | reward per unit of stress over the limit, >= 0       |
    | `work_cost`      | `0.03`           | reward per unit of shear work (`shear_work`), >= 0   |
    | `band_channel`   | `True`           | add the band as observation channel 1                |
    | `action_mode`    | `"center_width"` | `"center_width"`, `"endpoints"` or `"paper"`         |
    | `render_mode`    | `None`           | `"rgb_array"` or `"human"` (matplotlib)              |
    | `render_scale`   | `8`              | pixels per lattice cell in `rgb_array` frames, 1-64  |
    | `max_episode_steps` | `256`         | `gym.make`'s time limit                              |

    Bad values raise ``ValueError`` naming the keyword (the lattice must be ``"site"`` or
    ``"tilted"``: the hierarchical lattice has no ``(Ly, Lx)`` image; actions must be real
    numbers, not strings, bools or complex; ``reset(seed=...)`` takes None or an int >= 0; a
    lattice too large for the memory names ``lx`` and ``ly``; ``render_scale`` is a whole number
    in ``[1, 64]``, and with ``render_mode="rgb_array"`` small enough that the frames
    ``render()`` returns at once fit in 1 GiB: the message names the largest allowed).

    ``info`` (from ``reset`` and ``step``) describes the current state: ``t`` (steps since reset),
    ``band`` (``P*_t``, int64 rows, length ``Lx``), ``band_density`` (``sigma``), ``avrho`` (mean
    density off the band, in [0, 1]) and ``hamming`` (columns where ``P*_t`` and ``P*_{t-1}``
    differ, over ``Lx``; NaN at ``t = 0``). ``render()`` in ``"rgb_array"`` mode returns a uint8
    ``(Ly*s, Lx*s, 3)`` grey density map (white = dense) with the band in red.

    ``gym.make_vec("ShearBand-v0", num_envs=N)`` returns ``ShearBandVectorEnv``, one numba call
    stepping all N lattices; sub-env ``i`` behaves exactly like a single env reset with seed
    ``seed + i``.

    ## Version History

    * v0: Initial version.
    * v1: see ShearBand-v1 (shear_env/v1.py): budgeted compaction under a torque limit with
      conditions drawn per episode; v0 is unchanged.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": RENDER_FPS}
    _ENV_ID = ENV_ID

    def __init__(
        self, render_mode: str | None = None, render_scale: int = 8, **kwargs: Any
    ) -> None:
        self.params = EnvParams.from_kwargs(**kwargs)
        self.render_scale = _check_render(
            render_mode, self.metadata["render_modes"], render_scale, self.params
        )
        self.render_mode = render_mode
        p = self.params
        with _memory_guard(p, 1, vector=False):
            self.observation_space = spaces.Box(0.0, 1.0, shape=p.obs_shape, dtype=np.float32)
            self._engine = _Engine(p, 1, parallel=False)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.noop_action = p.noop_action
        self._started = False
        self._fig = None

    @property
    def config(self):
        """The model's ``core.ModelConfig``."""
        return self.params.model

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=_check_seed(seed))
        _check_no_options(options)
        self._engine.state.reset(0, self.np_random)
        self._started = True
        obs, _, self._stats = self._engine.observe(rewards=False)
        if self.render_mode == "human":
            self.render()
        return obs[0], self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self.params.action_mode != "paper":
            self._engine.set_actions(check_actions(action, None))
        self.np_random.random(out=self._engine.u)
        self._engine.advance()
        obs, r, self._stats = self._engine.observe(rewards=True)
        if self.render_mode == "human":
            self.render()
        return obs[0], float(r[0]), False, False, self._info()

    def _info(self) -> dict[str, Any]:
        """Entry 0 of each stats array: a Python int or float (the band: an int64 array)."""
        return {k: v[0] if v.ndim > 1 else v.item(0) for k, v in self._stats.items()}

    def render(self) -> np.ndarray | None:
        if not _can_render(self):
            return None
        if self.render_mode == "rgb_array":
            return self._engine.rgb(0, self.render_scale)
        self._render_human()
        return None

    def _render_human(self) -> None:
        try:
            import matplotlib.pyplot as plt
        except ImportError as e:
            raise DependencyNotInstalled(
                'render_mode="human" needs matplotlib: pip install matplotlib'
            ) from e
        frame = self._engine.rgb(0, 1)
        s = self._stats
        title = (
            f"t = {int(s['t'][0])}   band density = {s['band_density'][0]:.3f}   "
            f"<rho> = {s['avrho'][0]:.3f}"
        )
        if self._fig is None:
            plt.ion()
            self._fig, self._ax = plt.subplots(figsize=(5, 5 * self.params.ly / self.params.lx))
            self._im = self._ax.imshow(frame, interpolation="nearest")
            self._ax.set_xlabel("x (along the band)")
            self._ax.set_ylabel("y")
        else:
            self._im.set_data(frame)
        self._ax.set_title(title, fontsize=9)
        self._fig.canvas.draw_idle()
        plt.pause(1.0 / self.metadata["render_fps"])

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for k in ("_fig", "_ax", "_im"):  # a live figure does not pickle; a new one is drawn
            state.pop(k, None)
        state["_fig"] = None
        return state


class EpisodeEndGuard(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Refuses a step after the time limit truncated the episode, until ``reset()``
    (``RuntimeError``), as ``ShearBand-v1`` refuses one after its budget: stepping on would
    quietly continue an episode the caller has been told is over.

    Wrap what ``gym.make`` returns: ``EpisodeEndGuard(gym.make("ShearBand-v0"))``. The time
    limit is Gymnasium's ``TimeLimit`` wrapper, whose truncation the env itself never sees,
    and Gymnasium refuses ``make_vec`` with the native vector env for an id registered with an
    additional wrapper, so this one is not registered. The vector envs check their own time
    limit (``_NativeVectorEnv._check_steppable``: with ``autoreset_mode=DISABLED`` a step of a
    truncated sub-env is a ``RuntimeError`` until it is reset)."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self._truncated_at: int | None = None

    def reset(self, **kwargs: Any):
        self._truncated_at = None
        return self.env.reset(**kwargs)

    def step(self, action: Any):
        if self._truncated_at is not None:
            raise RuntimeError(
                f"the episode was truncated after {self._truncated_at} steps (the time limit, "
                "gym.make's max_episode_steps); call reset() before step()"
            )
        obs, reward, terminated, truncated, info = self.env.step(action)
        if truncated:
            self._truncated_at = int(info.get("t", -1))
        return obs, reward, terminated, truncated, info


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


def _take(obs: np.ndarray | dict[str, np.ndarray], idx: Any):
    """``obs[idx]`` of a batched observation, an array (v0) or a dict of arrays (v1)."""
    if isinstance(obs, dict):
        return {k: v[idx] for k, v in obs.items()}
    return obs[idx]


def _can_render(env: Any) -> bool:
    """Whether ``env`` (a single or a vector env, v0 or v1) can render: False, with
    Gymnasium's warning saying how to ask for frames, without a render mode; a RuntimeError
    before the first reset."""
    if env.render_mode is None:
        vector = isinstance(env, VectorEnv)
        modes = "'rgb_array'" if vector else "'rgb_array' or 'human'"
        make = f'make_vec("{env._ENV_ID}", num_envs=4, ' if vector else f'make("{env._ENV_ID}", '
        gym.logger.warn(
            f"render() without a render_mode; pass render_mode={modes}, e.g. "
            f'gym.{make}render_mode="rgb_array")'
        )
        return False
    if not env._started:
        raise RuntimeError("call reset() before render()")
    return True


class _NativeVectorEnv(VectorEnv):
    """What the native vector envs of ``ShearBand-v0`` and ``ShearBand-v1`` share: their own
    arguments, the spaces, one uniform stream per sub-env (seeded ``seed + i``, kept across
    automatic resets), the reset mask, the three autoreset modes, Gymnasium's vector info and
    rendering. The sub-class builds the engine and says how an episode starts, steps, ends
    and is observed (the hooks below); ``_reset`` and ``_step`` return arrays, for the SB3
    adapter (``shear_env.sb3``)."""

    _ENV_ID = ""
    _PARAMS: type = EnvParams  # the parameters, built from the env's keywords
    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": RENDER_FPS,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = MAX_EPISODE_STEPS,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        render_scale: int = 8,
        parallel: bool | str = "auto",
        **kwargs: Any,
    ) -> None:
        """The arguments of ``ShearBandVectorEnv`` (the defaults are v0's): checked, then the
        spaces, the engine (``_make_engine``) and the streams are allocated under the memory
        guard (a ValueError naming lx and ly)."""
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

    # --- the hooks: v0's where it has one ------------------------------------------------
    def _single_observation_space(self, params: Any) -> spaces.Space:
        raise NotImplementedError

    def _make_engine(self, params: Any, parallel: bool | str) -> _Engine:
        raise NotImplementedError

    def _conditions(self, options: dict[str, Any] | None) -> tuple[np.ndarray, ...]:
        """The per-sub-env episode conditions of the reset options (``reset_mask`` aside), one
        ``(num_envs,)`` array each; v0 has none."""
        rest = dict(options or {})
        rest.pop("reset_mask", None)
        _check_no_options(rest)
        return ()

    def _start(self, i: int, rng: Any, *condition: float) -> None:
        """A new episode of lattice ``i`` from ``rng`` (the one-by-one path)."""
        self._engine.state.reset(i, rng)

    def _start_many(self, idx: np.ndarray, conditions: tuple[np.ndarray, ...]) -> None:
        """New episodes of the lattices ``idx`` from their streams, in one kernel call per
        chunk (``conditions``: one array aligned with ``idx`` each; v0 has none)."""
        lo = np.full(len(idx), float(self._params.model.rho_init))
        self._engine.start_many(idx, self._streams, lo)

    def _advance(self) -> None:
        self._engine.advance()

    def _observe(self, rewards: bool):
        return self._engine.observe(rewards=rewards)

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
        """The sub-envs whose episode is over, and why (v0: truncated by the time limit)."""
        if self.max_episode_steps is None:
            return np.zeros(self.num_envs, np.bool_), ""
        ended = self._engine.state.ts >= self.max_episode_steps
        return ended, f"truncated after max_episode_steps={self.max_episode_steps} steps"

    def _terminated(self) -> np.ndarray:
        return np.zeros(self.num_envs, np.bool_)

    def _zero_pending(self, stats: dict[str, np.ndarray], pending: np.ndarray) -> None:
        """Clear the stats of the sub-envs that a NEXT_STEP reset stepped for nothing."""

    def _after_reset(self, fresh: dict, stats: dict, done: np.ndarray) -> dict:
        """The stats after a SAME_STEP reset of ``done`` (``stats``: those of the step)."""
        return fresh

    @property
    def params(self):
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
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Reset every sub-env (or those of ``options["reset_mask"]``): ``seed`` is None, an
        int ``s >= 0`` (sub-env ``i`` gets ``s + i``) or a list of ``num_envs`` such seeds
        (None keeps a sub-env's stream); anything else is a ValueError."""
        obs, stats, mask = self._reset(seed, options)
        return obs, self._vector_info(stats, mask)

    def _seeds(self, seed) -> list[int | None]:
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

    def _reset(self, seed, options) -> tuple[Any, dict[str, np.ndarray], np.ndarray | None]:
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

    def _reset_parsed(self, seeds, conditions, mask):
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
                self._reset_one(i, seed, *(c[k] for c in conditions))
            return
        for k, i in enumerate(idx):
            seed = None if seeds is None else seeds[k]
            if seed is not None or self._streams.gens[i] is None:
                self._streams.seed(i, seeding.np_random(seed)[0])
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

    def _step(self, actions: np.ndarray):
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


class ShearBandVectorEnv(_NativeVectorEnv):
    """``num_envs`` independent ``ShearBand-v0`` lattices stepped by one numba call.

    The spaces, rewards and info are those of ``ShearBandEnv`` (see its docstring), batched:
    observations ``(num_envs, C, Ly, Lx)`` float32, actions ``(num_envs, 2)``, and every info
    key an array over the sub-envs with its ``_key`` mask. ``reset(seed=s)`` seeds sub-env
    ``i`` with ``s + i`` (or ``seed[i]`` from a list); sub-env ``i`` then sees exactly the
    uniforms of ``ShearBandEnv`` reset with that seed, also across automatic resets, so it
    reproduces that env (with its time limit) step for step.

    ``reset()`` draws every sub-env's field and band in one kernel call; batched spaces are
    views of the single ones. A vector env that would hold more than 4 GiB, or whose reset would
    take more than about 10 s, says so when it is made (``LargeEnvWarning``: its memory and an
    estimate of the reset's time).

    Args:
        num_envs: the number of lattices, >= 1.
        max_episode_steps: truncate each sub-env's episode after this many steps (None: never).
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default; a finished sub-env is reset by
            the next ``step``, which ignores its action and returns its reset observation with
            reward 0), ``SAME_STEP`` (reset within the step that ended it; the last observation
            and info are in ``info["final_obs"]``, ``info["final_info"]``) or ``DISABLED`` (reset
            with ``reset(options={"reset_mask": mask})``; stepping a sub-env truncated by
            ``max_episode_steps`` raises ``RuntimeError`` until then).
        render_mode: None or ``"rgb_array"`` (``render()`` returns one frame per sub-env).
        parallel: ``True``: spread the lattices over all cores (numba threads); ``False``: step
            them on the calling thread; ``"auto"`` (default): time both every 1024 steps and
            use the faster. On an idle machine the parallel step wins; on one whose cores are
            busy (other processes, or torch's threads in the same process) a parallel step
            waits for its slowest thread, which can cost a scheduler time slice (milliseconds).
            All three give identical numbers.
        render_scale, **kwargs: as for ``ShearBandEnv``.
    """

    _ENV_ID = ENV_ID

    def _single_observation_space(self, params: EnvParams) -> spaces.Box:
        return spaces.Box(0.0, 1.0, shape=params.obs_shape, dtype=np.float32)

    def _make_engine(self, params: EnvParams, parallel: bool | str) -> _Engine:
        return _Engine(params, self.num_envs, parallel=parallel)
