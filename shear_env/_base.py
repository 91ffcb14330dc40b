"""What ``ShearBand-v0`` (``shear_env.v0``) and ``ShearBand-v1`` (``shear_env.v1``) share,
their single envs in particular.

- the checks of the arguments: ``_check_render``, ``_check_seed`` and ``_memory_guard`` (with
  ``LargeEnvWarning``), for the single and the vector envs;
- ``_SingleEnv``: the single env's construction (render arguments, memory guard, spaces),
  its info, rendering (frames and a matplotlib window), ``close`` and pickling.

The native vector env's base is ``shear_env._vector._NativeVectorEnv``. A version subclasses
both bases and fills in their hooks: how its engine is built, how an episode starts, steps,
ends and is observed.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import warnings
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, TypeVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import DependencyNotInstalled
from gymnasium.vector import VectorEnv

from core.config import format_bytes

from ._engine import _Engine
from .params import _Geometry

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.image import AxesImage

    from ._vector import _NativeVectorEnv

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

ObsT = TypeVar("ObsT")


class LargeEnvWarning(UserWarning):
    """A vector env so large that making and resetting it takes noticeable memory and time."""


# --- the checks ----------------------------------------------------------------------------
def _check_render(
    render_mode: Any,
    modes: list[str],
    render_scale: Any,
    params: _Geometry | None = None,
    frames: int = 1,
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


def _check_seed(seed: Any) -> int | None:
    """A reset seed: None or a non-negative int (numpy ints too); the same message for the
    single env, the vector env and each entry of a vector env's seed list."""
    if seed is None or (isinstance(seed, int | np.integer) and not isinstance(seed, bool)):
        if seed is not None and seed < 0:
            raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
        return None if seed is None else int(seed)
    raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")


def _extra_bytes(params: _Geometry, n: int, vector: bool) -> int:
    """Bytes beside the lattices: an observation space holds float32 low and high and two bool
    masks, 10 bytes an element (the vector env's batched space is a view of its single one's);
    observations are float32, two batches of them in the vector env (SAME_STEP)."""
    return params.n_channels * params.model.n_elements * (10 + (8 * n if vector else 4))


_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


def _outside_stacklevel() -> int:
    """The ``stacklevel`` with which a ``warnings.warn`` in the caller of this function names
    the first frame outside ``shear_env`` (and ``contextlib``): the call that made the env,
    however many of the envs' own ``__init__`` lie between."""
    level, frame = 1, sys._getframe(1)
    while frame.f_back is not None and (
        frame.f_code.co_filename.startswith(_PACKAGE_DIR)
        or frame.f_code.co_filename == contextlib.__file__
    ):
        level, frame = level + 1, frame.f_back
    return level


def _warn_if_large(params: _Geometry, n: int, extra: int) -> None:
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
        stacklevel=_outside_stacklevel(),
    )


@contextlib.contextmanager
def _memory_guard(params: _Geometry, n: int, vector: bool) -> Iterator[None]:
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


def _can_render(env: _SingleEnv | _NativeVectorEnv) -> bool:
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


# --- the single env ------------------------------------------------------------------------
class _SingleEnv(gym.Env[ObsT, np.ndarray]):
    """What the single envs of ``ShearBand-v0`` and ``ShearBand-v1`` share: the render
    arguments, the spaces and the engine (N = 1) allocated under the memory guard, the info
    (entry 0 of the engine's stats arrays), frames and a matplotlib window, and pickling.

    The sub-class parses its keywords into its parameters, passes them to ``__init__`` and
    builds its observation space and engine (the hooks below)."""

    _ENV_ID = ""
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": RENDER_FPS}
    _engine: _Engine
    _stats: dict[str, np.ndarray]  # the engine's stats arrays of the last reset or step
    _ax: Axes  # the window of render_mode="human", made by the first render()
    _im: AxesImage

    def __init__(self, params: _Geometry, render_mode: str | None, render_scale: int) -> None:
        self.render_scale = _check_render(
            render_mode, self.metadata["render_modes"], render_scale, params
        )
        self.render_mode = render_mode
        with _memory_guard(params, 1, vector=False):  # a ValueError naming lx and ly
            self.observation_space = self._single_observation_space(params)
            self._engine = self._make_engine(params)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.noop_action = params.noop_action
        self._started = False
        self._fig: Figure | None = None

    # --- the hooks -------------------------------------------------------------------------
    def _single_observation_space(self, params: Any) -> spaces.Space[ObsT]:
        raise NotImplementedError

    def _make_engine(self, params: Any) -> _Engine:
        """The engine of one lattice (the frames are drawn from it)."""
        raise NotImplementedError

    # --- the shared behaviour --------------------------------------------------------------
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
            eng = self._engine
            self._fig, self._ax = plt.subplots(figsize=(5, 5 * eng.ly / eng.lx))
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
