"""A learned shortlist for search on ``ShearBand-v1``: the model kind ``shortlist_search``.

At the first steps of an episode (``shortlist[t]`` candidates at step ``t``) a small network
scores the 21 deterministic refreshes ``[v, v]`` from the observation's ``state`` vector
(steps left, stress limit ``L``, band density, ``avrho``, ``rho_init`` and the look-ahead
densities ``f(v)``); greedy's own value and the network's top ``shortlist[t]`` others are each
scored by greedy's exact completion (the refresh, then greedy to the end of the budget,
simulated by ``shear_env._lookahead``'s rollout kernel on a ``core.batch.BatchState`` rebuilt
from the float32 observation: its density field and band channel), and the best simulated
return wins (ties to greedy, then to the smaller ``v``). At every other step, and for every
lattice, it plays greedy on the observation's ``f(v)``.

Decision-time compute, counted in band searches (DPs) as ``shear_env.search`` counts them
(``shear_env._search.DP_UNITS``: one per look-ahead value, one per simulated step): the
observation's look-ahead (21 per step, what greedy pays: ``21 * budget`` per episode) plus,
per completion started at step ``t`` with ``S = budget - t`` steps left, ``21 * (S - 1)``
look-ahead values and ``S`` simulated steps; ``episode_cost`` gives the total,
``ShortlistPolicy.dp_count`` counts what ``predict`` spent on the search (``band_count``: its
simulated steps alone).

No code runs from a model file: ``build_shortlist`` validates ``kwargs`` strictly and builds
the network from them (``agents.policy_format.KINDS``). Training and the benchmark are
``benchmarks/bench_learned.py``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from shear_env.completions import Completions, state_from_obs  # noqa: F401  (public here too)

N_CAND_FEATURES = 10
N_GLOBAL = 5
TIE = 1e-12  # as shear_env.reference.TIE, for simulated (float64) returns
# g from the observation's float32 f(v): values within this of the best are ties (an exact tie
# of the float64 g, such as g = 0 wherever the band stays minimal, differs by up to ~6e-8
# after the rounding; the first value wins, as greedy's rule on the exact state)
OBS_TIE = 1e-6
MAX_HIDDEN = 1024
MAX_LAYERS = 8
KWARG_KEYS = ("hidden", "layers", "shortlist", "env_kwargs")


# ---------------------------------------------------------------------------------------------
# Features (from the observation's state vector alone).


def candidate_features(
    state: torch.Tensor, values: torch.Tensor, penalty: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(features (n, K, F), g (n, K))`` from the state vectors ``(n, 5 + K)``.

    Per candidate: ``v``, ``f(v)``, ``g(v)``, ``g - max g``, ``f - L``, ``f - sigma``,
    ``max(0, f - L)``, the rank of ``g`` (0 best, over ``K - 1``), whether it is greedy's
    choice, and ``v - L``; then the five global entries (steps-left fraction, ``L``,
    ``sigma``, ``avrho``, ``rho_init``) appended to each.
    """
    st = state.to(torch.float64)
    f = st[:, 5:]
    n, k = f.shape
    lim, sigma = st[:, 1:2], st[:, 2:3]
    v = values.to(torch.float64).expand(n, k)
    over = torch.clamp(f - lim, min=0.0)
    g = v - f - penalty * over
    gmax = g.max(dim=1, keepdim=True).values
    rank = torch.argsort(torch.argsort(-g, dim=1, stable=True), dim=1).to(torch.float64)
    tied = (g >= gmax - OBS_TIE).to(torch.float64)
    first = torch.zeros_like(tied)
    first.scatter_(1, tied.argmax(dim=1, keepdim=True), 1.0)
    cand = torch.stack(
        [v, f, g, g - gmax, f - lim, f - sigma, over, rank / max(k - 1, 1), first, v - lim], -1
    )
    glob = st[:, :5].unsqueeze(1).expand(n, k, N_GLOBAL)
    return torch.cat([cand, glob], -1).to(torch.float32), g


def greedy_index(g: torch.Tensor) -> torch.Tensor:
    """Greedy's choice from the observation's ``g`` ``(n, K)``: the first value within
    ``OBS_TIE`` of the best."""
    gmax = g.max(dim=1, keepdim=True).values
    return (g >= gmax - OBS_TIE).to(torch.int64).argmax(dim=1)


class ScoreNet(nn.Module):
    """Scores the ``K`` candidates of each lattice: a per-candidate MLP whose hidden layers
    also see the mean over the candidates of the previous layer (a DeepSets context)."""

    def __init__(self, hidden: int, layers: int) -> None:
        super().__init__()
        n_in = N_CAND_FEATURES + N_GLOBAL
        self.inp = nn.Linear(n_in, hidden)
        self.mix = nn.ModuleList(nn.Linear(2 * hidden, hidden) for _ in range(layers - 1))
        self.out = nn.Linear(hidden, 1)

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.inp(feats))
        for layer in self.mix:
            ctx = h.mean(dim=1, keepdim=True).expand_as(h)
            h = torch.relu(layer(torch.cat([h, ctx], -1)))
        return self.out(h).squeeze(-1)


# ---------------------------------------------------------------------------------------------
# Validation of the kind's kwargs.


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def check_kwargs(kw: Any) -> dict[str, Any]:
    """The ``shortlist_search`` kwargs, strictly: ``hidden`` (1..1024), ``layers`` (1..8),
    ``shortlist`` (a list of at most ``budget`` integers in 0..K-1: the non-greedy candidates
    searched at step ``t``), ``env_kwargs`` (ShearBand-v1's keywords; ``lookahead`` and
    ``band_channel`` true, deterministic refreshes). A ValueError says what is wrong."""
    from shear_env.v1 import LOOKAHEAD_VALUES, EnvParamsV1

    if not isinstance(kw, dict):
        raise ValueError(f"shortlist_search kwargs must be an object, got {type(kw).__name__}")
    missing = [k for k in KWARG_KEYS if k not in kw]
    unknown = sorted(set(kw) - set(KWARG_KEYS), key=str)
    if missing or unknown:
        raise ValueError(
            f"shortlist_search kwargs: missing {missing}, unknown {unknown}; "
            f"required {list(KWARG_KEYS)}"
        )
    if not (_is_int(kw["hidden"]) and 1 <= kw["hidden"] <= MAX_HIDDEN):
        raise ValueError(f"hidden must be an integer in 1..{MAX_HIDDEN}, got {kw['hidden']!r}")
    if not (_is_int(kw["layers"]) and 1 <= kw["layers"] <= MAX_LAYERS):
        raise ValueError(f"layers must be an integer in 1..{MAX_LAYERS}, got {kw['layers']!r}")
    env_kw = kw["env_kwargs"]
    if not isinstance(env_kw, dict):
        raise ValueError("env_kwargs must be an object of ShearBand-v1 keywords")
    if env_kw.get("lookahead") is not True or env_kw.get("band_channel", True) is not True:
        raise ValueError(
            "env_kwargs must set lookahead=True and keep band_channel=True: the search reads "
            f"f(v) from the state and the band from the field, got {env_kw!r}"
        )
    params = EnvParamsV1.from_kwargs(**env_kw)  # the env's own checks (ValueError)
    if params.stochastic_refresh != 0.0:
        raise ValueError("the search simulates deterministic refreshes: stochastic_refresh=0")
    if params.action_mode not in ("center_width", "endpoints"):
        raise ValueError(f"action_mode must be center_width or endpoints, got {params.action_mode}")
    if params.model.lattice == "hierarchical":
        raise ValueError("the search supports site and tilted lattices")
    k = LOOKAHEAD_VALUES.size
    sl = kw["shortlist"]
    if not (
        isinstance(sl, list)
        and len(sl) <= params.budget
        and all(_is_int(m) and 0 <= m <= k - 1 for m in sl)
    ):
        raise ValueError(
            f"shortlist must be a list of at most budget={params.budget} integers in 0..{k - 1} "
            f"(non-greedy candidates searched at step t), got {sl!r}"
        )
    return kw


def episode_cost(shortlist: list[int], budget: int, k: int = 21) -> dict[str, float]:
    """Decision-time compute of one episode, in band searches (``shear_env._search.DP_UNITS``:
    a look-ahead over ``k`` values is ``k``, a simulated step one): ``greedy`` (the
    observation's look-ahead, ``k * budget``, what greedy pays), ``search`` (per completion
    started at step ``t``, ``S = budget - t`` steps left: ``k * (S - 1)`` look-ahead values
    and ``S`` simulated steps, split into ``lookahead`` and ``simulated_steps``; ``m_t + 1``
    completions where ``m_t > 0`` and ``t < budget - 1``), ``total`` and ``x_greedy``."""
    look = steps = 0
    for t, m in enumerate(shortlist[: budget - 1]):  # the last step: g alone decides
        if m > 0:
            look += (m + 1) * k * (budget - t - 1)
            steps += (m + 1) * (budget - t)
    greedy = k * budget
    total = greedy + look + steps
    return {"greedy": greedy, "lookahead": look, "simulated_steps": steps,
            "search": look + steps, "total": total, "x_greedy": total / greedy}  # fmt: skip


# ---------------------------------------------------------------------------------------------
# The policy module.


class ShortlistPolicy(nn.Module):
    """The ``shortlist_search`` policy (see the module docstring); ``predict`` takes a Dict
    observation of ``ShearBand-v1`` with ``env_kwargs`` (one, or a batch) and returns its
    Box actions. ``dp_count`` / ``band_count`` accumulate the search's band searches (look-ahead
    values and simulated steps) and its simulated steps alone; ``last_value`` holds, per
    lattice of the last call, the simulated return of the chosen candidate (NaN where it did
    not search)."""

    def __init__(self, kwargs: dict[str, Any]) -> None:
        super().__init__()
        from shear_env.reference import refresh_actions
        from shear_env.v1 import LOOKAHEAD_VALUES, EnvParamsV1

        kw = check_kwargs(kwargs)
        self.kwargs = kw
        self.params_v1 = EnvParamsV1.from_kwargs(**kw["env_kwargs"])
        self.budget = int(self.params_v1.budget)
        self.penalty = float(self.params_v1.stress_penalty)
        self.shortlist = [int(m) for m in kw["shortlist"]]
        self.net = ScoreNet(int(kw["hidden"]), int(kw["layers"]))
        self.values_np = np.asarray(LOOKAHEAD_VALUES, np.float64)
        self.actions, _ = refresh_actions(self.values_np, self.params_v1.action_mode)
        self._comp: Completions | None = None
        self.dp_count = 0
        self.band_count = 0
        self.last_value = np.zeros(0)

    def scores(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(network scores (n, K), g (n, K))`` of the state vectors."""
        values = torch.as_tensor(self.values_np)
        feats, g = candidate_features(state, values, self.penalty)
        return self.net(feats), g

    def candidates(self, state: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(greedy (n,), shortlist (n, max m) of value indices, -1 padded)``: greedy's choice
        and the network's top ``m[i]`` other values of each lattice."""
        with torch.no_grad():
            sc, g = self.scores(torch.as_tensor(np.asarray(state, np.float32)))
        gi = greedy_index(g).numpy()
        sc = sc.to(torch.float64).numpy().copy()
        sc[np.arange(len(gi)), gi] = -np.inf
        order = np.argsort(-sc, axis=1, kind="stable")
        width = int(m.max()) if m.size else 0
        top = order[:, :width].copy()
        top[np.arange(width)[None, :] >= m[:, None]] = -1
        return gi, top

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs_state = np.asarray(observation["state"], np.float32)
        field = np.asarray(observation["field"], np.float32)
        single = obs_state.ndim == 1
        if single:
            obs_state, field = obs_state[None], field[None]
        n = obs_state.shape[0]
        steps_left = np.rint(obs_state[:, 0].astype(np.float64) * self.budget).astype(np.int64)
        t = self.budget - steps_left
        sl = np.asarray(self.shortlist + [0], np.int64)
        live = (t >= 0) & (t < len(self.shortlist)) & (steps_left > 1)
        m = np.where(live, sl[np.clip(t, 0, len(sl) - 1)], 0)
        gi, top = self.candidates(obs_state, m)
        choice = gi.copy()
        self.last_value = np.full(n, np.nan)
        rows = np.nonzero(m > 0)[0]
        if rows.size:
            choice[rows], self.last_value[rows] = self._search(
                field[rows], obs_state[rows], steps_left[rows], gi[rows], top[rows]
            )
        acts = self.actions[choice]
        return (acts[0] if single else acts), None

    def _search(self, field, obs_state, steps_left, gi, top):
        if self._comp is None:
            self._comp = Completions(self.penalty, self.params_v1.action_mode)
        s = state_from_obs(field, self.params_v1.model)
        limits = obs_state[:, 1].astype(np.float64)
        idx = np.concatenate([gi[:, None], top], axis=1)
        valid = idx >= 0
        safe = np.where(valid, idx, gi[:, None])
        ret = self._comp.returns(s, limits, steps_left, idx)
        k = self.values_np.size
        # each valid pair: (steps_left - 1) look-aheads of K values, steps_left simulated steps
        per = np.repeat(steps_left[:, None], idx.shape[1], axis=1)[valid]
        self.dp_count += int(k * (per - 1).sum() + per.sum())
        self.band_count += int(per.sum())
        ret = np.where(valid, ret, -np.inf)
        best = ret.max(axis=1, keepdims=True)
        tied = ret >= best - TIE
        # ties: greedy (column 0) first, then the smallest value
        key = np.where(tied, safe, np.iinfo(np.int64).max)
        key[:, 0] = np.where(tied[:, 0], -1, key[:, 0])
        j = np.argmin(key, axis=1)
        r = np.arange(len(gi))
        return safe[r, j], ret[r, j]


def build_shortlist(kwargs: dict[str, Any], observation_space: Any, action_space: Any):
    """``KINDS["shortlist_search"]``: the policy from validated kwargs, checked against the
    spaces (a Dict with ``field`` ``(2, Ly, Lx)`` and ``state`` ``(5 + K,)``, a Box(2) action)."""
    import gymnasium as gym

    from shear_env.v1 import LOOKAHEAD_VALUES

    pol = ShortlistPolicy(kwargs)
    cfg = pol.params_v1.model
    want = {"field": (2, cfg.ly, cfg.lx), "state": (5 + LOOKAHEAD_VALUES.size,)}
    if not isinstance(observation_space, gym.spaces.Dict) or set(observation_space.spaces) != set(
        want
    ):
        raise ValueError("the observation space must be a Dict with 'field' and 'state'")
    for key, shape in want.items():
        got = observation_space.spaces[key].shape
        if tuple(got) != shape:
            raise ValueError(f"observation_space['{key}'] has shape {got}, env_kwargs give {shape}")
    if not isinstance(action_space, gym.spaces.Box) or tuple(action_space.shape) != (2,):
        raise ValueError("the action space must be ShearBand-v1's Box of shape (2,)")
    return pol


def n_parameters(hidden: int, layers: int) -> int:
    """The network's parameter count."""
    n_in = N_CAND_FEATURES + N_GLOBAL
    return (n_in + 1) * hidden + (layers - 1) * (2 * hidden + 1) * hidden + hidden + 1
