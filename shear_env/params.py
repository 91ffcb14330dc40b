"""The environment's parameters, the action encoding and the reward: pure functions of arrays.

One frozen ``EnvParams`` holds everything ``ShearBand-v0`` is built from (the model's
``core.ModelConfig`` and the task); it is validated once, at construction (``ShearBand-v1``'s
``EnvParamsV1``, in ``shear_env.v1``, shares its ``_Geometry``). The single env and the native
vector env share these functions, so both compute identical numbers.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Self

import numpy as np

from core import ModelConfig

from . import _kernels as KK
from .ids import ENV_ID_V0

TASKS = ("stress_limit", "shear_work")
ENV_LATTICES = ("site", "tilted")
ACTION_MODES = ("center_width", "endpoints", "paper")


def _check_real(value: Any, name: str, lo: float, hi: float = math.inf) -> float:
    """``value`` as a float in ``[lo, hi]`` (finite), or a ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a real number in [{lo}, {hi}], got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} must be a finite number in [{lo}, {hi}], got {value!r}")
    return v


# The model's defaults the environment overrides: a small lattice, for RL on a laptop.
ENV_MODEL_DEFAULTS: dict[str, Any] = {"lx": 16, "ly": 16}


def _default_model() -> ModelConfig:
    return ModelConfig(**ENV_MODEL_DEFAULTS)


class _Geometry:
    """The lattice, the observation's shape and the no-op action, from the ``model``,
    ``band_channel`` and ``action_mode`` fields of ``EnvParams`` and ``EnvParamsV1`` (the
    dataclass fields of the sub-classes; declared here for the type checker only)."""

    model: ModelConfig
    band_channel: bool
    action_mode: str

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> Self:
        """The parameters from the env's keyword arguments (each sub-class defines it)."""
        raise NotImplementedError

    @property
    def lx(self) -> int:
        return self.model.lx

    @property
    def ly(self) -> int:
        return self.model.ly

    @property
    def n_channels(self) -> int:
        return 2 if self.band_channel else 1

    @property
    def obs_shape(self) -> tuple[int, int, int]:
        return (self.n_channels, self.ly, self.lx)

    @property
    def noop_action(self) -> np.ndarray:
        """The action whose refresh range is exactly the paper's ``(0.0, 1.0)``."""
        mode = "center_width" if self.action_mode == "paper" else self.action_mode
        return action_from_refresh(0.0, 1.0, mode)


def check_keywords(kwargs: dict[str, Any], allowed: list[str], env_id: str) -> None:
    """A ValueError listing the ``allowed`` names when ``kwargs`` holds another."""
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ValueError(
            f"unknown keyword argument(s) {unknown} for {env_id}; allowed: {', '.join(allowed)} "
            "(plus render_mode, render_scale, and for the vector env num_envs, "
            "max_episode_steps, autoreset_mode, parallel)"
        )


@dataclass(frozen=True)
class EnvParams(_Geometry):
    """Parameters of ``ShearBand-v0``: the model and the task.

    Attributes:
        model: the ``core.ModelConfig`` (default 16 x 16, otherwise the core's defaults; its
            ``refresh`` is used only by ``action_mode="paper"``); ``ly >= 2``.
        task: ``"stress_limit"`` (default) or ``"shear_work"``; see the env's Rewards section.
        stress_limit: the shear-stress limit of ``stress_limit``, in [0, 1].
        stress_penalty: reward lost per unit of stress above the limit (``stress_limit``), >= 0.
        work_cost: reward lost per unit of shear work (``shear_work``), >= 0.
        band_channel: add the current band as a second observation channel.
        action_mode: ``"center_width"`` (default), ``"endpoints"`` or ``"paper"`` (the action is
            ignored and every refresh uses ``model.refresh``).
    """

    model: ModelConfig = field(default_factory=_default_model)
    task: str = "stress_limit"
    stress_limit: float = 0.5
    stress_penalty: float = 10.0
    work_cost: float = 0.03
    band_channel: bool = True
    action_mode: str = "center_width"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.model, ModelConfig):
            raise ValueError(f"config must be a core.ModelConfig, got {type(self.model).__name__}")
        if self.model.lattice not in ENV_LATTICES:
            raise ValueError(
                f"lattice must be one of {', '.join(map(repr, ENV_LATTICES))} for the "
                f"environment (its observation is the (Ly, Lx) image; the hierarchical lattice "
                f"has none), got {self.model.lattice!r}"
            )
        if self.model.ly < 2:
            raise ValueError(
                f"ly must be >= 2 for the environment (the mean density off the band, avrho, "
                f"needs elements off the band), got ly={self.model.ly}"
            )
        for name, allowed in (("task", TASKS), ("action_mode", ACTION_MODES)):
            value = getattr(self, name)
            if not isinstance(value, str) or value not in allowed:
                raise ValueError(
                    f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}"
                )
        set_(self, "stress_limit", _check_real(self.stress_limit, "stress_limit", 0.0, 1.0))
        set_(self, "stress_penalty", _check_real(self.stress_penalty, "stress_penalty", 0.0))
        set_(self, "work_cost", _check_real(self.work_cost, "work_cost", 0.0))
        if not isinstance(self.band_channel, bool | np.bool_):
            raise ValueError(f"band_channel must be True or False, got {self.band_channel!r}")
        set_(self, "band_channel", bool(self.band_channel))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvParams:
        """Build from the env's keyword arguments: any ``core.ModelConfig`` field, or
        ``config=ModelConfig(...)`` (not both), and the task's fields.

        An unknown name raises a ValueError listing the allowed ones.
        """
        model_names = [f.name for f in dataclasses.fields(ModelConfig)]
        own = [f.name for f in dataclasses.fields(cls) if f.name != "model"]
        check_keywords(kwargs, [*model_names, *own, "config"], ENV_ID_V0)
        model_kw = {k: kwargs.pop(k) for k in model_names if k in kwargs}
        lattice = model_kw.get("lattice", "site")
        if isinstance(lattice, str) and lattice not in ENV_LATTICES:  # before ModelConfig's
            raise ValueError(  # checks of the lattice's other fields (generation, ...)
                f"lattice must be one of {', '.join(map(repr, ENV_LATTICES))} for the "
                f"environment (its observation is the (Ly, Lx) image; the hierarchical lattice "
                f"has none), got {lattice!r}"
            )
        config = kwargs.pop("config", None)
        if config is not None:
            if model_kw:
                raise ValueError(
                    f"pass either config=ModelConfig(...) or its fields, not both; got config "
                    f"and {sorted(model_kw)}"
                )
            return cls(model=config, **kwargs)
        return cls(model=ModelConfig(**{**ENV_MODEL_DEFAULTS, **model_kw}), **kwargs)


def check_actions(actions: Any, n: int | None) -> np.ndarray:
    """Actions as a float64 ``(n, 2)`` array (``n=None``: one action of shape ``(2,)``).

    Raises ValueError for a wrong shape or a value that is not a real number (strings, bools,
    complex numbers, objects); ``refresh_from_action`` and the envs reject NaN and infinity.
    """
    what = "action" if n is None else "actions"
    want = (2,) if n is None else (n, 2)
    try:
        raw = np.asarray(actions)
    except (TypeError, ValueError):  # ragged nested lists
        raw = None
    if raw is None or raw.dtype.kind not in "iuf":
        kind = "ragged" if raw is None else f"dtype {raw.dtype}"
        raise ValueError(
            f"{what} must be a real numeric array of shape {want} (floats or ints; not "
            f"strings, bools or complex numbers), got {kind}: {actions!r}"
        )
    x = raw.astype(np.float64, copy=False)
    if x.shape != want:
        raise ValueError(f"{what} must have shape {want}, got shape {x.shape}")
    return x.reshape(-1, 2)


def not_finite_error(x: np.ndarray, bad: int, vector: bool) -> ValueError:
    if vector:
        return ValueError(
            f"actions must be finite, got NaN or inf in sub-env(s) "
            f"{np.flatnonzero(~np.isfinite(x).all(axis=1)).tolist()}: {x[bad].tolist()}"
        )
    return ValueError(f"action must be finite, got NaN or inf: {x[0].tolist()}")


def refresh_from_action(x: Any, mode: str, out: np.ndarray | None = None) -> np.ndarray:
    """Map actions ``x`` (``(n, 2)`` or ``(2,)``, finite) to refresh ranges ``(a, b)``, ``(n, 2)``.

    Values outside ``[-1, 1]`` are clipped first. ``center_width``: ``m = (x0 + 1) / 2`` is the
    centre, ``f = (x1 + 1) / 2`` the width as a fraction of the widest range centred on ``m``:
    ``a = m - f * min(m, 1 - m)``, ``b = m + f * min(m, 1 - m)``. ``endpoints``: ``(x0 + 1) / 2``
    and ``(x1 + 1) / 2``, sorted. Both give ``0 <= a <= b <= 1`` in floating point, and the
    paper's ``(0, 1)`` exactly for ``(0, 1)`` resp. ``(-1, 1)``. (The envs use this kernel.)
    """
    codes = {"center_width": KK.CENTER_WIDTH, "endpoints": KK.ENDPOINTS}
    if mode not in codes:
        raise ValueError(f"action_mode must be 'center_width' or 'endpoints', got {mode!r}")
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 2)
    if out is None:
        out = np.empty_like(x)
    bad = KK.map_actions(x, codes[mode], out)
    if bad >= 0:
        raise not_finite_error(x, bad, vector=x.shape[0] > 1)
    return out


def action_from_refresh(a: float, b: float, mode: str) -> np.ndarray:
    """An action (float32, shape ``(2,)``) whose refresh range is ``(a, b)``, up to rounding."""
    a, b = float(a), float(b)
    if not (0.0 <= a <= b <= 1.0):
        raise ValueError(f"the refresh range must satisfy 0 <= a <= b <= 1, got ({a}, {b})")
    if mode == "center_width":
        m = 0.5 * (a + b)
        half = min(m, 1.0 - m)
        f = 0.0 if half == 0.0 else min(1.0, 0.5 * (b - a) / half)
        x = (2.0 * m - 1.0, 2.0 * f - 1.0)
    elif mode == "endpoints":
        x = (2.0 * a - 1.0, 2.0 * b - 1.0)
    else:
        raise ValueError(f"action_mode must be 'center_width' or 'endpoints', got {mode!r}")
    return np.array(x, dtype=np.float32)
