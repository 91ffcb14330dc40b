"""``ShearBand-v0``: the extremal-path model of sheared granular matter as a Gymnasium env.

The single env (``ShearBandV0Env``) and the native batched vector env
(``ShearBandV0VectorEnv``) live here, on the bases shared with ``ShearBand-v1``
(``shear_env._base``, ``shear_env._vector``) and the same ``shear_env._engine._Engine``;
``shear_env/__init__.py`` registers both under one id. The spec is the docstring of
``ShearBandV0Env``.

``ShearBandEnv``, ``ShearBandVectorEnv`` and ``ENV_ID`` are the old names of
``ShearBandV0Env``, ``ShearBandV0VectorEnv`` and ``ENV_ID_V0`` (also importable from
``shear_env`` and ``shear_env.shear_band``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from ._base import RENDER_FPS, _check_seed, _SingleEnv
from ._engine import _Engine
from ._vector import _NativeVectorEnv
from .ids import ENV_ID_V0
from .params import EnvParams, check_actions

#: the time limit ``ShearBand-v0`` is registered with (``gym.make``'s ``TimeLimit``), and the
#: vector env's default ``max_episode_steps``
MAX_EPISODE_STEPS = 256


def _check_no_options(options: dict[str, Any] | None) -> None:
    if options:
        raise ValueError(f"{ENV_ID_V0} takes no reset options, got {sorted(options)}")


class ShearBandV0Env(_SingleEnv[np.ndarray]):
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

    ``gym.make_vec("ShearBand-v0", num_envs=N)`` returns ``ShearBandV0VectorEnv``, one numba
    call stepping all N lattices; sub-env ``i`` behaves exactly like a single env reset with seed
    ``seed + i``.

    ## Version History

    * v0: Initial version.
    * v1: see ShearBand-v1 (shear_env/v1.py): budgeted compaction under a torque limit with
      conditions drawn per episode; v0 is unchanged.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": RENDER_FPS}
    _ENV_ID = ENV_ID_V0

    def __init__(
        self, render_mode: str | None = None, render_scale: int = 8, **kwargs: Any
    ) -> None:
        self.params = EnvParams.from_kwargs(**kwargs)
        super().__init__(self.params, render_mode, render_scale)

    def _single_observation_space(self, params: EnvParams) -> spaces.Box:
        return spaces.Box(0.0, 1.0, shape=params.obs_shape, dtype=np.float32)

    def _make_engine(self, params: EnvParams) -> _Engine:
        return _Engine(params, 1, parallel=False)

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


class ShearBandV0VectorEnv(_NativeVectorEnv[EnvParams]):
    """``num_envs`` independent ``ShearBand-v0`` lattices stepped by one numba call.

    The spaces, rewards and info are those of ``ShearBandV0Env`` (see its docstring), batched:
    observations ``(num_envs, C, Ly, Lx)`` float32, actions ``(num_envs, 2)``, and every info
    key an array over the sub-envs with its ``_key`` mask. ``reset(seed=s)`` seeds sub-env
    ``i`` with ``s + i`` (or ``seed[i]`` from a list); sub-env ``i`` then sees exactly the
    uniforms of ``ShearBandV0Env`` reset with that seed, also across automatic resets, so it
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
        render_scale, **kwargs: as for ``ShearBandV0Env``.
    """

    _ENV_ID = ENV_ID_V0
    _PARAMS = EnvParams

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
        """See the class docstring; the env's keywords are ``ShearBandV0Env``'s."""
        super().__init__(
            num_envs,
            max_episode_steps,
            autoreset_mode,
            render_mode,
            render_scale,
            parallel,
            **kwargs,
        )

    # --- the hooks of the native vector env (shear_env._vector._NativeVectorEnv) -------------
    def _single_observation_space(self, params: EnvParams) -> spaces.Box:
        return spaces.Box(0.0, 1.0, shape=params.obs_shape, dtype=np.float32)

    def _make_engine(self, params: EnvParams, parallel: bool | str) -> _Engine:
        return _Engine(params, self.num_envs, parallel=parallel)

    def _conditions(self, options: dict[str, Any] | None) -> tuple[np.ndarray, ...]:
        """v0 has no episode conditions: no reset options but ``reset_mask``."""
        rest = dict(options or {})
        rest.pop("reset_mask", None)
        _check_no_options(rest)
        return ()

    def _start(self, i: int, rng: Any, *condition: float) -> None:
        self._engine.state.reset(i, rng)

    def _start_many(self, idx: np.ndarray, conditions: tuple[np.ndarray, ...]) -> None:
        lo = np.full(len(idx), float(self.params.model.rho_init))
        self._engine.start_many(idx, self._streams, lo)

    def _advance(self) -> None:
        self._engine.advance()

    def _observe(
        self, rewards: bool
    ) -> tuple[np.ndarray, np.ndarray | None, dict[str, np.ndarray]]:
        return self._engine.observe(rewards=rewards)


# The old names (``shear_env.ShearBandEnv`` and ``shear_env.shear_band.*`` import these).
ENV_ID = ENV_ID_V0
ShearBandEnv = ShearBandV0Env
ShearBandVectorEnv = ShearBandV0VectorEnv
