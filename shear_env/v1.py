"""``ShearBand-v1``: budgeted compaction under a torque limit, conditions drawn per episode.

The single env (``ShearBandV1Env``) and the native batched vector env
(``ShearBandV1VectorEnv``) live here, on the same ``shear_env._engine._Engine`` /
``core.batch.BatchState`` as ``ShearBand-v0`` and on the bases shared with it
(``shear_env._base``, ``shear_env._vector``); ``shear_env/__init__.py`` registers both under
one id. The spec is the docstring of ``ShearBandV1Env``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal, overload

import numpy as np
from gymnasium import spaces

from core import ModelConfig

from ._base import RENDER_FPS, _check_seed, _SingleEnv
from ._engine import _Engine, _UniformStreams
from ._lookahead import lookahead
from ._vector import _NativeVectorEnv
from .ids import ENV_ID_V1
from .params import (
    EnvParams,
    _check_real,
    _default_model,
    _Geometry,
    check_actions,
    check_keywords,
)

# The look-ahead's refresh values v_k = k / 20 (k = 0..20) and the names of the state entries.
LOOKAHEAD_VALUES = np.linspace(0.0, 1.0, 21)
BASE_STATE_FIELDS = ("steps_left_fraction", "stress_limit", "sigma", "avrho", "rho_init")
STATE_FIELDS = BASE_STATE_FIELDS + tuple(f"f({v:.2f})" for v in LOOKAHEAD_VALUES)

# The per-episode conditions: reset options, each drawn from its range unless fixed.
CONDITIONS = ("rho_init", "stress_limit")
_CONDITION_RULES = {"rho_init": "in [0, 1)", "stress_limit": "in [0, 1]"}

Obs = dict[str, np.ndarray]  # an observation batch: "field" and "state"
Stats = dict[str, np.ndarray]  # the info arrays

# From this many lattices on, the look-ahead runs on all cores (when the step does).
_PARALLEL_LOOKAHEAD = 8

_V1_OWN = (
    "budget",
    "rho_init_range",
    "stress_limit_range",
    "stress_penalty",
    "band_channel",
    "action_mode",
    "lookahead",
    "stochastic_refresh",
)


def _check_range(value: Any, name: str, open_top: bool) -> tuple[float, float]:
    """A range ``(lo, hi)`` with ``0 <= lo <= hi <= 1`` (``< 1`` if ``open_top``)."""
    top = "< 1" if open_top else "<= 1"
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a pair (lo, hi) of numbers with 0 <= lo <= hi {top}, got {value!r}"
        ) from None
    lo, hi = _check_real(lo, name, 0.0, 1.0), _check_real(hi, name, 0.0, 1.0)
    if lo > hi or (open_top and hi >= 1.0):
        raise ValueError(f"{name} must satisfy 0 <= lo <= hi {top}, got ({lo}, {hi})")
    return lo, hi


def _check_bool(value: Any, name: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def default_budget(ly: int) -> int:
    """The default step budget of an ``Ly``-row lattice: ``ceil(3 Ly / 4)`` (12 on 16 x 16).

    Measured on the reference solvers (``docs/benchmark.md``): with ``budget = Ly`` the rollout
    planner's band stands still on 24 % (16 x 16) and 17 % (32 x 32) of the steps, because
    the bulk is as dense as the limit allows before the budget ends; with ``3 Ly / 4`` that
    dead time falls to 8 % / 4 % while the planner keeps 99.5-99.7 % of its return and the
    gaps between the open-loop, greedy and planner solvers stay wide. With ``Ly / 2`` the
    budget binds so hard that greedy comes within 5 % of the planner.
    """
    return (3 * int(ly) + 3) // 4


@dataclass(frozen=True)
class EnvParamsV1(_Geometry):
    """Parameters of ``ShearBand-v1`` (see ``ShearBandV1Env``'s Arguments).

    Attributes:
        model: the ``core.ModelConfig`` (default 16 x 16; ``rho_init`` must be 0, it is drawn).
        budget: steps per episode (None: ``default_budget(Ly)`` = ``ceil(3 Ly / 4)``), >= 1.
        rho_init_range: ``(lo, hi)``, ``0 <= lo <= hi < 1``: the initial-looseness draw.
        stress_limit_range: ``(lo, hi)``, ``0 <= lo <= hi <= 1``: the torque-limit draw.
        stress_penalty: reward lost per unit of stress above the limit, >= 0.
        band_channel: add the current band as observation channel 1 of ``field``.
        action_mode: ``"center_width"`` (default), ``"endpoints"`` or ``"paper"``, as v0.
        lookahead: append the 21 look-ahead densities to ``state``.
        stochastic_refresh: minimum width of the refresh range, in [0, 1] (0: off).
        base: the ``EnvParams`` the engine runs (the model, ``band_channel``,
            ``action_mode``; its reward is the bare compaction, the penalty is v1's).
    """

    model: ModelConfig = field(default_factory=_default_model)
    budget: int | None = None
    rho_init_range: tuple[float, float] = (0.0, 0.3)
    stress_limit_range: tuple[float, float] = (0.45, 0.6)
    stress_penalty: float = 10.0
    band_channel: bool = True
    action_mode: str = "center_width"
    lookahead: bool = False
    stochastic_refresh: float = 0.0
    base: EnvParams = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        # EnvParams validates the model (site/tilted, ly >= 2), band_channel and action_mode;
        # task "shear_work" with work_cost 0 makes the engine's reward the compaction c_t.
        base = EnvParams(
            model=self.model,
            task="shear_work",
            work_cost=0.0,
            stress_penalty=self.stress_penalty,
            band_channel=self.band_channel,
            action_mode=self.action_mode,
        )
        set_(self, "base", base)
        if self.model.rho_init != 0.0:
            raise ValueError(
                f"config.rho_init must be 0.0 for {ENV_ID_V1}: rho_init is drawn per episode "
                f"from rho_init_range (or fixed by reset(options={{'rho_init': x}})), got "
                f"rho_init={self.model.rho_init}"
            )
        budget = default_budget(self.model.ly) if self.budget is None else self.budget
        if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 1:
            raise ValueError(
                f"budget must be a whole number >= 1 (or None: ceil(3 Ly / 4)), got {budget!r}"
            )
        set_(self, "budget", int(budget))
        set_(self, "rho_init_range", _check_range(self.rho_init_range, "rho_init_range", True))
        set_(
            self,
            "stress_limit_range",
            _check_range(self.stress_limit_range, "stress_limit_range", False),
        )
        set_(self, "stress_penalty", base.stress_penalty)
        set_(self, "band_channel", base.band_channel)
        set_(self, "lookahead", _check_bool(self.lookahead, "lookahead"))
        w = _check_real(self.stochastic_refresh, "stochastic_refresh", 0.0, 1.0)
        if w > 0.0 and self.action_mode == "paper":
            raise ValueError(
                "stochastic_refresh widens the action's refresh range; action_mode='paper' "
                f"ignores the action, so it needs stochastic_refresh=0, got {w}"
            )
        set_(self, "stochastic_refresh", w)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvParamsV1:
        """Build from the env's keywords: any ``core.ModelConfig`` field except ``rho_init``,
        or ``config=ModelConfig(...)`` (not both), and v1's own; bad names raise ValueError."""
        model_names = [f.name for f in dataclasses.fields(ModelConfig) if f.name != "rho_init"]
        for name in CONDITIONS:
            if name in kwargs:
                raise ValueError(
                    f"{name} is not a keyword of {ENV_ID_V1}: it is drawn per episode from "
                    f"{name}_range (lo == hi fixes it) or set by reset(options={{'{name}': x}})"
                )
        for name in ("task", "work_cost"):
            if name in kwargs:
                raise ValueError(
                    f"{name} is not a keyword of {ENV_ID_V1}: v1 has one task, v0's "
                    f"'stress_limit' reward (task and work_cost are ShearBand-v0's)"
                )
        check_keywords(kwargs, [*model_names, *_V1_OWN, "config"], ENV_ID_V1)
        model_kw = {k: kwargs.pop(k) for k in [*model_names, "config"] if k in kwargs}
        model = EnvParams.from_kwargs(**model_kw).model  # v0's defaults and checks
        return cls(model=model, **kwargs)

    @property
    def state_fields(self) -> tuple[str, ...]:
        return STATE_FIELDS if self.lookahead else BASE_STATE_FIELDS

    def observation_space(self) -> spaces.Dict:
        return spaces.Dict(
            {
                "field": spaces.Box(0.0, 1.0, shape=self.obs_shape, dtype=np.float32),
                "state": spaces.Box(0.0, 1.0, shape=(len(self.state_fields),), dtype=np.float32),
            }
        )


def _condition_values(value: Any, name: str, n: int | None) -> np.ndarray:
    """A reset option as a float64 array (``n=None``: a scalar, else a scalar or ``(n,)``)."""
    rule = _CONDITION_RULES[name]
    want = "a number" if n is None else f"a number or an array of shape ({n},)"
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"options['{name}'] must be {want} {rule}, got {value!r}")
    if arr.ndim and (n is None or arr.shape != (n,)):
        raise ValueError(f"options['{name}'] must be {want} {rule}, got shape {arr.shape}")
    v = np.broadcast_to(arr.astype(np.float64), (n or 1,)).copy()
    ok = (v >= 0.0) & ((v < 1.0) if name == "rho_init" else (v <= 1.0))  # NaN fails
    if not ok.all():
        bad = v[~ok].tolist() if arr.ndim else float(v[0])
        raise ValueError(f"options['{name}'] must be {rule}, got {bad}")
    return v


def _parse_conditions(
    options: dict[str, Any] | None, n: int | None, extra: tuple[str, ...] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """``rho_init`` and ``stress_limit`` from reset options, ``(n or 1,)`` float64 each; NaN
    where the option is absent (the condition is drawn). ``extra``: keys handled elsewhere."""
    options = {} if options is None else options
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict or None, got {options!r}")
    unknown = sorted(set(options) - set(CONDITIONS) - set(extra), key=str)
    if unknown:
        raise ValueError(
            f"unknown reset option(s) {unknown} for {ENV_ID_V1}; allowed: "
            f"{', '.join(CONDITIONS + extra)}"
        )
    out = []
    for name in CONDITIONS:
        if name in options:
            out.append(_condition_values(options[name], name, n))
        else:
            out.append(np.full(n or 1, np.nan))
    return out[0], out[1]


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class _CoreV1:
    """What the v1 single env (N = 1) and vector env share: the engine, the per-episode
    conditions and step budgets, and the Dict observation, reward, cost and info arrays."""

    def __init__(self, params: EnvParamsV1, n: int, parallel: bool | str) -> None:
        self.params = params
        self.n = n
        self.engine = _Engine(params.base, n, parallel=parallel)
        self.engine.min_width = params.stochastic_refresh
        self.limits = np.zeros(n, np.float64)
        self.rho_inits = np.zeros(n, np.float64)
        self.steps_left = np.zeros(n, np.int64)
        self.rows = math.ceil(2 / params.lx)  # rows of Lx uniforms of the condition draw
        self.look = np.zeros((n, LOOKAHEAD_VALUES.size)) if params.lookahead else None
        self.n_state = len(params.state_fields)

    @property
    def budget(self) -> int:
        """Steps per episode (``EnvParamsV1`` resolves ``budget=None`` to an int)."""
        assert self.params.budget is not None
        return self.params.budget

    def start(self, i: int, rng: Any, rho_init: float, stress_limit: float) -> None:
        """A new episode of lattice ``i`` from ``rng`` (``.random(size)``); NaN: draw it."""
        p = self.params
        if math.isnan(rho_init) or math.isnan(stress_limit):
            u = rng.random(self.rows * p.lx)
            (rlo, rhi), (slo, shi) = p.rho_init_range, p.stress_limit_range
            drawn_rho = rlo + (rhi - rlo) * float(u[0])
            drawn_limit = slo + (shi - slo) * float(u[1])
            rho_init = drawn_rho if math.isnan(rho_init) else rho_init
            stress_limit = drawn_limit if math.isnan(stress_limit) else stress_limit
        self.rho_inits[i] = rho_init
        self.limits[i] = stress_limit
        self.steps_left[i] = self.budget
        self.engine.state.reset(i, rng, rho_init=float(rho_init))

    def start_many(
        self, idx: np.ndarray, streams: _UniformStreams, rho: np.ndarray, limit: np.ndarray
    ) -> None:
        """``start`` for the lattices ``idx`` (``rho``, ``limit`` aligned with them; NaN:
        drawn), the fields in one kernel call (``_Engine.start_many``): the same numbers."""
        p = self.params
        (rlo, rhi), (slo, shi) = p.rho_init_range, p.stress_limit_range
        cond = np.empty((self.rows, p.lx), np.float64)
        for k, i in enumerate(idx):
            r, s = float(rho[k]), float(limit[k])
            if math.isnan(r) or math.isnan(s):
                streams.fill_rows(int(i), cond)
                u = cond.reshape(-1)
                drawn_rho = rlo + (rhi - rlo) * float(u[0])
                drawn_limit = slo + (shi - slo) * float(u[1])
                r = drawn_rho if math.isnan(r) else r
                s = drawn_limit if math.isnan(s) else s
            self.rho_inits[i] = r
            self.limits[i] = s
            self.steps_left[i] = self.budget
        self.engine.start_many(idx, streams, self.rho_inits[idx])

    def advance(self) -> None:
        self.engine.advance()
        self.steps_left -= 1

    @overload
    def observe(self, rewards: Literal[True]) -> tuple[Obs, np.ndarray, Stats]: ...
    @overload
    def observe(self, rewards: bool) -> tuple[Obs, np.ndarray | None, Stats]: ...
    def observe(self, rewards: bool) -> tuple[Obs, np.ndarray | None, Stats]:
        """Observations (a dict of ``(n, ...)`` float32 arrays), the rewards since the last
        call (if ``rewards``, else None) and the info arrays (cost 0 when not ``rewards``)."""
        fields, c, stats = self.engine.observe(rewards, record=self.look is None)
        bd = stats["band_density"]
        if rewards:
            cost = np.maximum(bd - self.limits, 0.0)
            r = c - self.params.stress_penalty * cost
        else:
            cost, r = np.zeros(self.n), None
        state = np.empty((self.n, self.n_state), np.float64)
        state[:, 0] = self.steps_left / self.budget
        state[:, 1] = self.limits
        state[:, 2] = bd
        state[:, 3] = stats["avrho"]
        state[:, 4] = self.rho_inits
        if self.look is not None:
            par = self.engine.parallel and self.n >= _PARALLEL_LOOKAHEAD
            lookahead(self.engine.state, LOOKAHEAD_VALUES, self.look, parallel=par)
            if rewards:  # "auto" times the step with its look-ahead
                self.engine.record_step()
            state[:, 5:] = self.look
        stats["stress_limit"] = self.limits.copy()
        stats["rho_init"] = self.rho_inits.copy()
        stats["steps_left"] = self.steps_left.copy()
        stats["cost"] = cost
        return {"field": fields, "state": state.astype(np.float32)}, r, stats


class _Accessors:
    """The read-only accessors solvers use (the exact float64 state, not the observation)."""

    _core: _CoreV1

    @property
    def state(self):
        """The ``core.batch.BatchState`` of the lattices (N = 1 for the single env)."""
        return self._core.engine.state

    @property
    def stress_limits(self) -> np.ndarray:
        """The current episodes' stress limits, float64 ``(N,)`` (read-only)."""
        return _read_only(self._core.limits)

    @property
    def rho_inits(self) -> np.ndarray:
        """The current episodes' ``rho_init``, float64 ``(N,)`` (read-only)."""
        return _read_only(self._core.rho_inits)

    @property
    def steps_left(self) -> np.ndarray:
        """Steps left in the current episodes, int64 ``(N,)`` (read-only)."""
        return _read_only(self._core.steps_left)

    @property
    def budget(self) -> int:
        """Steps per episode."""
        return self._core.budget

    @property
    def params(self) -> EnvParamsV1:
        return self._core.params

    @property
    def config(self) -> ModelConfig:
        """The model's ``core.ModelConfig`` (``rho_init`` 0: each episode draws its own)."""
        return self._core.params.model


class ShearBandV1Env(_Accessors, _SingleEnv[dict]):
    """
    ## Description

    Budgeted compaction of a sheared granular packing under a torque limit, with the
    conditions drawn per episode. The dynamics are ``ShearBand-v0``'s: the extremal-path model
    of Torok, Krishnamurthy, Kertesz and Roux (a density field ``rho[y, x]`` in ``[0, 1]`` on
    an ``Ly x Lx`` lattice; shear localises on the weakest path ``P*`` across the sample, the
    band, whose elements are re-packed each step with fresh densities from ``U[a, b]``; the
    agent chooses ``[a, b]``). Each episode is one shear test: a packing of random initial
    looseness ``rho_init``, a shear cell with a random torque limit ``stress_limit``, and a
    budget of ``budget`` shear steps (default ``ceil(3 Ly / 4)``, see ``default_budget``) in
    which to compact the packing as much as possible while the stress needed to keep shearing
    (the band density ``sigma``) stays below the limit.

    Why v1: on ``ShearBand-v0`` the bulk density is a ratchet and a deterministic refresh
    ``[v, v]`` is exactly predictable, so its 256-step episodes are decided in their first ~10
    steps, 93-97 % of steps change nothing, and one fixed schedule fits every episode. v1
    makes every step count (a short budget), makes the episodes differ (drawn conditions,
    shown in the observation) and makes the trade-off explicit (the look-ahead option shows
    what each deterministic refresh would do).

    ## Action Space

    As v0: a ``Box(-1, 1, (2,), float32)`` action ``x`` sets the refresh range
    ``0 <= a <= b <= 1``; values outside ``[-1, 1]`` are clipped, NaN or infinity raise
    ``ValueError``.

    | action_mode              | mapping                                                        |
    |--------------------------|----------------------------------------------------------------|
    | `"center_width"` default | `m = (x0+1)/2`, `f = (x1+1)/2`, `a, b = m -+ f*min(m, 1-m)`    |
    | `"endpoints"`            | `(x0+1)/2` and `(x1+1)/2`, sorted into `a <= b`                |
    | `"paper"`                | the action is ignored; every refresh uses ``refresh``          |

    ``env.unwrapped.noop_action`` maps to the paper's ``(0.0, 1.0)`` exactly in float64.
    With ``stochastic_refresh = w > 0`` (a harder variant) a range narrower than ``w`` is
    widened to width ``w`` about its centre, shifted inside ``[0, 1]``:
    ``a' = clip((a + b)/2 - w/2, 0, 1 - w)``, ``b' = a' + w``; no refresh is then exactly
    predictable.

    ## Observation Space

    ``Dict({"field": Box(0, 1, (C, Ly, Lx), float32), "state": Box(0, 1, (S,), float32)})``.
    ``field`` is exactly v0's observation: channel 0 the density ``rho[y, x]``, channel 1
    (``band_channel=True``, default; else ``C = 1``) 1.0 on the current band ``P*_t``, where
    the next refresh happens. ``state`` (names in ``shear_env.v1.STATE_FIELDS``):

    | index | name                  | value                                                  |
    |-------|-----------------------|--------------------------------------------------------|
    | 0     | `steps_left_fraction` | `steps_left / budget` (1 at reset, 0 at the end)       |
    | 1     | `stress_limit`        | this episode's stress limit `L`                        |
    | 2     | `sigma`               | the current band density `S(P*_t) / Lx` (the stress)   |
    | 3     | `avrho`               | the mean density off the current band                  |
    | 4     | `rho_init`            | this episode's initial looseness                       |
    | 5..25 | `f(0.00)`..`f(1.00)`  | only with `lookahead=True`: `f(v_k)`, `v_k = k / 20`   |

    so ``S = 5``, or ``S = 26`` with the look-ahead. ``f(v)`` is the minimal-path density
    (band sum / ``Lx``, an exact band search) of the field obtained by setting every element
    of the current band to ``v`` (on a quantised dtype's grid as the refresh ``[v, v]`` maps
    it): the band density the deterministic refresh ``[v, v]`` leads to
    (``shear_env.v1.LOOKAHEAD_VALUES`` holds the ``v_k``). The observation is float32; solvers
    read the exact float64 state through ``env.unwrapped.state`` (the
    ``core.batch.BatchState``), ``.stress_limits``, ``.rho_inits``, ``.steps_left``,
    ``.budget`` and ``.params``.

    ## Rewards

    With v0's compaction ``c_t = (Ly - 1) * (avrho(t+1) - avrho(t))`` (in ``[0, 1]``: the
    density the bulk gained, in band-fulls) and ``sigma(t+1)`` the new band density,

        r_t = c_t - stress_penalty * max(0, sigma(t+1) - stress_limit).

    For a deterministic refresh ``[v, v]``, ``c_t = v - f(v)`` exactly, so its one-step reward
    is ``g(v) = v - f(v) - stress_penalty * max(0, f(v) - stress_limit)``: with
    ``lookahead=True`` the observation holds every term of ``g`` on the grid ``v_k``.
    ``info["cost"] = max(0, sigma(t+1) - stress_limit)`` (0 at reset) is the constraint
    violation alone, for constrained RL (Safety-Gymnasium style: maximise the return of
    ``c_t`` with the summed cost kept at 0). The return is at most
    ``(Ly - 1) * (1 - avrho(0))``.

    The headline score of an episode is its **normalised return**
    ``(R - R_noop) / (R_planner - R_noop)`` on the same seed and conditions, where ``noop`` is
    the paper's ``[0, 1]`` every step (0) and ``planner`` the one-step rollout planner over
    the greedy policy (1); see ``docs/benchmark.md`` for the reference solvers, the seed sets
    and the table.

    ## Starting State

    At each reset the conditions are drawn from the episode's stream (``self.np_random``),
    before the field: if at least one of them is not fixed by ``options``, the env takes
    ``k = ceil(2 / Lx)`` rows of ``Lx`` uniforms ``u`` (``np_random.random(k * Lx)``) and sets

        rho_init     = lo + (hi - lo) * u[0]    (lo, hi) = rho_init_range      (0.0, 0.3)
        stress_limit = lo + (hi - lo) * u[1]    (lo, hi) = stress_limit_range  (0.45, 0.6)

    (both always computed; a range with ``lo == hi`` fixes its value).
    ``reset(seed=s, options={"rho_init": x, "stress_limit": L})`` fixes either or both
    (``rho_init`` in ``[0, 1)``, ``stress_limit`` in ``[0, 1]``; other keys or values raise
    ``ValueError``); with both fixed nothing extra is drawn. Then ``rho`` is i.i.d.
    ``U[rho_init, 1]`` (``Ly * Lx`` uniforms, row-major, exactly as v0) with its minimal band
    ``P*_0``, and each step takes ``Lx`` uniforms. So with both conditions fixed the stream is
    exactly v0's, and no-op steps reproduce ``core.ShearModel(ModelConfig(...,
    rho_init=x), seed=s)`` bit for bit.

    ## Episode End

    The step that uses up the budget (the ``budget``-th) returns ``terminated=True``,
    ``truncated=False``: a finite horizon, part of the task (``steps_left`` is observed). No
    time limit is registered; stepping a finished episode raises ``RuntimeError``.

    ## Arguments

    ``gym.make("ShearBand-v1", **kwargs)`` (after ``import shear_env``, or
    ``"shear_env:ShearBand-v1"``) with:

    | keyword              | default          | meaning                                          |
    |----------------------|------------------|--------------------------------------------------|
    | `lattice`            | `"site"`         | `"site"` or `"tilted"` (see `core.ModelConfig`)  |
    | `lx`, `ly`           | `16`, `16`       | columns (band length) and rows; `ly >= 2`        |
    | `boundary`           | `"periodic"`     | rows `"periodic"` or `"open"`                    |
    | `dtype`              | `"float64"`      | the field's precision (`core.ModelConfig.dtype`) |
    | `refresh`            | `(0.0, 1.0)`     | the fixed range of `action_mode="paper"`         |
    | `search`, ...        | core's defaults  | any other `core.ModelConfig` field but `rho_init`|
    | `config`             | `None`           | a whole `core.ModelConfig` (`rho_init = 0`)      |
    | `budget`             | `None`           | steps per episode, >= 1; None: `ceil(3 Ly / 4)`  |
    | `rho_init_range`     | `(0.0, 0.3)`     | `rho_init` drawn from it, `0 <= lo <= hi < 1`    |
    | `stress_limit_range` | `(0.45, 0.6)`    | `stress_limit` drawn from it, within `[0, 1]`    |
    | `stress_penalty`     | `10.0`           | reward per unit of stress over the limit, >= 0   |
    | `band_channel`       | `True`           | add the band as `field` channel 1                |
    | `action_mode`        | `"center_width"` | `"center_width"`, `"endpoints"` or `"paper"`     |
    | `lookahead`          | `False`          | append the 21 look-ahead densities to `state`    |
    | `stochastic_refresh` | `0.0`            | minimum refresh width in `[0, 1]` (0: off)       |
    | `render_mode`        | `None`           | `"rgb_array"` or `"human"` (matplotlib)          |
    | `render_scale`       | `8`              | pixels per lattice cell of frames, 1-64 (v0's)   |

    ``rho_init`` and ``stress_limit`` are not keywords (they are drawn; use the ranges or the
    reset options). Bad values raise ``ValueError`` naming the keyword. ``info`` (from
    ``reset`` and ``step``) holds v0's ``t``, ``band``, ``band_density`` (``sigma``),
    ``avrho``, ``hamming``, plus ``stress_limit``, ``rho_init``, ``steps_left`` and ``cost``.
    ``render()`` is v0's.

    ``gym.make_vec("ShearBand-v1", num_envs=N)`` returns ``ShearBandV1VectorEnv``, one numba
    call stepping all N lattices; sub-env ``i`` behaves exactly like a single env reset with
    seed ``seed + i``, each drawing its own conditions.

    ## Version History

    * v1: budgeted episodes (``terminated`` at ``budget``), conditions ``rho_init`` and
      ``stress_limit`` drawn per episode, Dict observation with the ``state`` vector and the
      optional look-ahead, ``info["cost"]``, ``stochastic_refresh``; the ``stress_limit``
      task only.
    * v0: Initial version (``ShearBand-v0``, ``shear_env.ShearBandV0Env``).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": RENDER_FPS}
    _ENV_ID = ENV_ID_V1

    def __init__(
        self, render_mode: str | None = None, render_scale: int = 8, **kwargs: Any
    ) -> None:
        super().__init__(EnvParamsV1.from_kwargs(**kwargs), render_mode, render_scale)

    def _single_observation_space(self, params: EnvParamsV1) -> spaces.Dict:
        return params.observation_space()

    def _make_engine(self, params: EnvParamsV1) -> _Engine:
        self._core = _CoreV1(params, 1, parallel=False)
        return self._core.engine  # the frames are drawn from it

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        rho, limit = _parse_conditions(options, None)
        super().reset(seed=_check_seed(seed))
        self._core.start(0, self.np_random, rho[0], limit[0])
        self._started = True
        obs, _, self._stats = self._core.observe(rewards=False)
        if self.render_mode == "human":
            self.render()
        return {k: v[0] for k, v in obs.items()}, self._info()

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        core = self._core
        if core.steps_left[0] <= 0:
            raise RuntimeError(
                f"the episode ended (its budget of {core.params.budget} steps is used up); "
                "call reset()"
            )
        if core.params.action_mode != "paper":
            core.engine.set_actions(check_actions(action, None))
        self.np_random.random(out=core.engine.u)
        core.advance()
        obs, r, self._stats = core.observe(rewards=True)
        if self.render_mode == "human":
            self.render()
        terminated = bool(core.steps_left[0] == 0)
        return {k: v[0] for k, v in obs.items()}, float(r[0]), terminated, False, self._info()


class ShearBandV1VectorEnv(_Accessors, _NativeVectorEnv[EnvParamsV1]):
    """``num_envs`` independent ``ShearBand-v1`` lattices stepped by one numba call.

    The spaces, rewards and info are those of ``ShearBandV1Env`` (see its docstring), batched
    as Gymnasium batches them: observations a dict of ``field`` ``(num_envs, C, Ly, Lx)`` and
    ``state`` ``(num_envs, S)`` float32 arrays, actions ``(num_envs, 2)``, every info key an
    array over the sub-envs with its ``_key`` mask. ``reset(seed=s)`` seeds sub-env ``i`` with
    ``s + i`` (or ``seed[i]`` from a list); sub-env ``i`` then sees exactly the uniforms of
    ``ShearBandV1Env`` reset with that seed, conditions included, also across automatic resets
    (each draws its own conditions), so it reproduces that env step for step.
    ``reset(options=...)`` takes ``rho_init`` and ``stress_limit`` as a scalar (every reset
    sub-env) or a ``(num_envs,)`` array (one value each, all checked), and ``reset_mask``.
    ``.state``, ``.stress_limits``, ``.rho_inits``, ``.steps_left``, ``.budget`` and
    ``.params`` are the exact state, as for the single env.

    Args:
        num_envs: the number of lattices, >= 1.
        max_episode_steps: also truncate an episode after this many steps, as ``gym.make``'s
            ``TimeLimit`` would (None, default: only the budget ends it).
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default; a finished sub-env is reset by
            the next ``step``, which ignores its action and returns its reset observation with
            reward 0 and cost 0), ``SAME_STEP`` (reset within the step that ended it; the last
            observation and info are in ``info["final_obs"]``, ``info["final_info"]``) or
            ``DISABLED`` (reset with ``reset(options={"reset_mask": mask})``; stepping a
            sub-env whose budget is used up, or that ``max_episode_steps`` truncated, raises
            ``RuntimeError``).
        render_mode: None or ``"rgb_array"`` (``render()`` returns one frame per sub-env).
        parallel: ``True``, ``False`` or ``"auto"`` (default), as ``ShearBandV0VectorEnv``'s;
            identical numbers in every mode.
        render_scale, **kwargs: as for ``ShearBandV1Env``.
    """

    _ENV_ID = ENV_ID_V1
    _PARAMS = EnvParamsV1

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any):
        """``autoreset_mode``, ``render_mode``, ``render_scale``, ``parallel`` and the env's
        keywords as for ``ShearBandV0VectorEnv`` (see the class docstring)."""
        super().__init__(num_envs, max_episode_steps, **kwargs)

    # --- the hooks of the native vector env (shear_env._vector._NativeVectorEnv) -------------
    def _single_observation_space(self, params: EnvParamsV1) -> spaces.Dict:
        return params.observation_space()

    def _make_engine(self, params: EnvParamsV1, parallel: bool | str) -> _Engine:
        self._core = _CoreV1(params, self.num_envs, parallel=parallel)
        return self._core.engine

    def _conditions(self, options: dict[str, Any] | None) -> tuple[np.ndarray, np.ndarray]:
        return _parse_conditions(options, self.num_envs, extra=("reset_mask",))

    def _start(self, i: int, rng: Any, *condition: float) -> None:
        """``condition``: ``rho_init`` and ``stress_limit`` (NaN: drawn), or none: both drawn."""
        rho, limit = condition if condition else (math.nan, math.nan)
        self._core.start(i, rng, rho, limit)

    def _start_many(self, idx: np.ndarray, conditions: tuple[np.ndarray, ...]) -> None:
        rho, limit = conditions if conditions else (np.full(idx.size, np.nan),) * 2
        self._core.start_many(idx, self._streams, rho, limit)

    def _advance(self) -> None:
        self._core.advance()

    def _observe(self, rewards: bool) -> tuple[Obs, np.ndarray | None, Stats]:
        return self._core.observe(rewards)

    def _ended(self) -> tuple[np.ndarray, str]:
        """The budget used up, or (with ``max_episode_steps``) truncated by the time limit."""
        truncated, why = super()._ended()
        spent = self._core.steps_left <= 0
        if spent.any() and truncated.any():
            why = f"budget used up, or {why}"
        elif spent.any():
            why = "budget used up"
        return spent | truncated, why

    def _terminated(self) -> np.ndarray:
        return self._core.steps_left == 0

    def _zero_pending(self, stats: dict[str, np.ndarray], pending: np.ndarray) -> None:
        stats["cost"][pending] = 0.0

    def _after_reset(self, fresh: dict, stats: dict, done: np.ndarray) -> dict:
        fresh["cost"] = np.where(done, 0.0, stats["cost"])
        return fresh

    def _reset_each(self, seeds: list[int | None], options: list[dict | None]):
        """Reset every sub-env, sub-env ``i`` with ``seeds[i]`` and its own single-env reset
        options ``options[i]`` (the SB3 adapter's ``set_options``)."""
        if len(options) != self.num_envs:
            raise ValueError(f"options need num_envs={self.num_envs} entries, got {len(options)}")
        parsed = [_parse_conditions(o or None, None) for o in options]
        rho = np.array([r[0] for r, _ in parsed])
        limit = np.array([s[0] for _, s in parsed])
        return self._reset_parsed(self._seeds(seeds), (rho, limit), None)
