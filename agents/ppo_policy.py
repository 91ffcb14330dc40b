"""The network of ``agents.ppo``: a categorical policy over the K deterministic refreshes
with a value head and an optional field CNN (``ActorCritic``), and how a model file's
``cleanrl_ppo`` kwargs are checked and rebuilt (``check_policy_kwargs``, ``build_policy``,
the ``KINDS`` entry of ``agents.policy_format``). The planner-guided (DAgger-style) expert
term, its buffer of labelled states and its targets are ``agents.expert`` (``ExpertBuffer``
and ``expert_target`` stay importable from here).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.expert import ExpertBuffer, expert_target  # noqa: F401 (their old import path)

N_SCALARS = 5  # steps_left / budget, stress_limit, sigma, avrho, rho_init: state[:5]
KIND = "cleanrl_ppo"
ARCHES = ("candidates", "mlp")
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


# ---------------------------------------------------------------------------------------------
# The policy: categorical over the K deterministic refreshes, a value head, optional CNN.


def _layer(n_in: int, n_out: int, std: float = math.sqrt(2.0)) -> nn.Linear:
    """A linear layer with CleanRL's orthogonal initialisation."""
    lin = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(lin.weight, std)
    nn.init.constant_(lin.bias, 0.0)
    return lin


def _mlp(n_in: int, hidden: int, n_out: int, out_std: float) -> nn.Sequential:
    return nn.Sequential(
        _layer(n_in, hidden), nn.Tanh(), _layer(hidden, hidden), nn.Tanh(),
        _layer(hidden, n_out, out_std),
    )  # fmt: skip


class FieldEncoder(nn.Module):
    """3 x 3 convolutions over the ``(C, Ly, Lx)`` field (``agents.features.LatticeConv``:
    circular along periodic rows), pooled by mean, max and mean over the current band."""

    def __init__(self, c_in: int, channels: tuple[int, ...], periodic: bool) -> None:
        super().__init__()
        from agents.features import LatticeConv

        layers: list[nn.Module] = []
        c = c_in
        for c_out in channels:
            layers += [LatticeConv(c, c_out, periodic), nn.ReLU()]
            c = c_out
        self.cnn = nn.Sequential(*layers)
        self.has_band = c_in >= 2
        self.out_dim = (3 if self.has_band else 2) * c

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.cnn(x)
        parts = [h.mean(dim=(2, 3)), h.amax(dim=(2, 3))]
        if self.has_band:
            band = x[:, 1:2]
            parts.append((h * band).sum(dim=(2, 3)) / band.sum(dim=(2, 3)).clamp(min=1.0))
        return torch.cat(parts, dim=1)


class ActorCritic(nn.Module):
    """The PPO agent; ``predict`` is SB3's interface (numpy in, Box actions out).

    ``kwargs`` (saved with the model, ``POLICY_KWARGS``): ``arch``, ``hidden``, ``cand_hidden``,
    ``cand_activation`` (default ``tanh`` when absent; ``agents.ppo`` writes ``relu``),
    ``greedy_prior``, ``values`` (the K refresh values), ``actions`` (their Box actions,
    ``(K, 2)``), ``action_mode``, ``stress_penalty``, ``field_encoder``, ``field_channels`` and
    ``periodic``.
    """

    def __init__(self, kwargs: dict[str, Any], n_state: int, field_shape: tuple | None) -> None:
        super().__init__()
        self.kwargs = dict(kwargs)
        values = np.asarray(kwargs["values"], np.float64)
        self.k = values.size
        if n_state != N_SCALARS + self.k:
            raise ValueError(
                f"the policy needs the look-ahead state of {N_SCALARS + self.k} entries "
                f"(lookahead=True), got {n_state}"
            )
        self.arch = kwargs["arch"]
        if self.arch not in ARCHES:
            raise ValueError(f"arch must be one of {ARCHES}, got {self.arch!r}")
        hidden = int(kwargs["hidden"])
        self.register_buffer("values", torch.tensor(values, dtype=torch.float32))
        actions = np.asarray(kwargs["actions"], np.float32).reshape(self.k, 2)
        self.register_buffer("actions", torch.tensor(actions))
        self.penalty = float(kwargs["stress_penalty"])
        self.encoder = None
        ctx = n_state
        if kwargs.get("field_encoder"):
            if field_shape is None:
                raise ValueError("field_encoder needs the 'field' observation")
            chans = tuple(int(c) for c in kwargs["field_channels"])
            self.encoder = FieldEncoder(field_shape[0], chans, bool(kwargs["periodic"]))
            ctx += self.encoder.out_dim
        self.critic = _mlp(ctx, hidden, 1, 1.0)
        if self.arch == "mlp":
            self.actor = _mlp(ctx, hidden, self.k, 0.01)
        else:
            # score_k = w . act(W2 act(A x_k + B h(s))) with h(s) a summary of the whole state:
            # the first layer splits into a per-candidate part A x_k and a per-state part B h
            ch = int(kwargs.get("cand_hidden", hidden))
            self.context = nn.Sequential(_layer(ctx, hidden), nn.Tanh(), _layer(hidden, ch))
            self.cand_in = _layer(len(self.CANDIDATE_FEATURES), ch)
            act = ACTIVATIONS[kwargs.get("cand_activation", "tanh")]
            # optional residual over greedy: logits + beta * g_k, beta learnable (0: off)
            prior = float(kwargs.get("greedy_prior", 0.0))
            self.beta = nn.Parameter(torch.tensor(prior)) if prior > 0 else None
            self.actor = nn.Sequential(act(), _layer(ch, ch), act(), _layer(ch, 1, 0.01))

    CANDIDATE_FEATURES = ("v", "f", "v - f", "over", "g", "f - sigma", "slope")

    def candidate_features(self, state: torch.Tensor) -> torch.Tensor:
        """Per-candidate inputs ``(B, K, 7)``: ``v_k``, ``f_k = f(v_k)``, the compaction
        ``v_k - f_k``, the excess ``max(0, f_k - L)``, the one-step reward ``g_k``, ``f_k -
        sigma`` and the slope ``f_k - f_{k-1}``."""
        lim, sigma = state[:, 1:2], state[:, 2:3]
        f = state[:, N_SCALARS:]
        v = self.values.expand_as(f)
        over = torch.relu(f - lim)
        g = v - f - self.penalty * over
        slope = torch.cat([torch.zeros_like(f[:, :1]), f[:, 1:] - f[:, :-1]], dim=1)
        return torch.stack([v, f, v - f, over, g, f - sigma, slope], dim=2)

    def _context(self, state: torch.Tensor, fld: torch.Tensor | None) -> torch.Tensor:
        if self.encoder is None:
            return state
        return torch.cat([state, self.encoder(fld)], dim=1)

    def logits_value(
        self, state: torch.Tensor, fld: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x = self._context(state, fld)
        value = self.critic(x).squeeze(1)
        if self.arch == "mlp":
            return self.actor(x), value
        feats = self.candidate_features(state)
        pre = self.cand_in(feats) + self.context(x)[:, None, :]
        logits = self.actor(pre).squeeze(2)
        if self.beta is not None:
            logits = logits + self.beta * feats[:, :, 4]
        return logits, value

    def forward(self, state: torch.Tensor, fld: torch.Tensor | None = None) -> torch.Tensor:
        return self.logits_value(state, fld)[0]

    def _tensors(self, observation: Any) -> tuple[torch.Tensor, torch.Tensor | None, bool]:
        if not isinstance(observation, dict) or "state" not in observation:
            raise ValueError(
                "observation must be the env's Dict observation, a dict with 'state'"
                + (" and 'field'" if self.encoder is not None else "")
                + f"; got {type(observation).__name__}"
            )
        state = np.asarray(observation["state"], np.float32)
        single = state.ndim == 1
        state = state.reshape(1, -1) if single else state
        n = N_SCALARS + self.k
        if state.ndim != 2 or state.shape[1] != n:
            raise ValueError(
                f"observation['state'] must have shape ({n},) or (n, {n}), got "
                f"{np.shape(observation['state'])}"
            )
        fld = None
        if self.encoder is not None:
            if "field" not in observation:
                raise ValueError("this policy reads observation['field'] as well")
            fld = np.asarray(observation["field"], np.float32)
            fld = fld[None] if single else fld
            if fld.ndim != 4 or fld.shape[0] != state.shape[0]:
                raise ValueError(
                    f"observation['field'] must be (C, Ly, Lx) or (n, C, Ly, Lx) like 'state', "
                    f"got {np.shape(observation['field'])}"
                )
            fld = torch.from_numpy(fld)
        return torch.from_numpy(state), fld, single

    @torch.no_grad()
    def predict(
        self, observation: Any, state=None, episode_start=None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """SB3's ``predict``: Box actions ``(2,)`` or ``(n, 2)`` (float32) and ``None``.

        ``deterministic``: the most likely refresh, else a sample (torch's generator).
        ``state`` and ``episode_start`` are accepted for SB3's signature and ignored.
        """
        st, fld, single = self._tensors(observation)
        logits = self.forward(st, fld)
        if deterministic:
            k = logits.argmax(dim=1)
        else:
            k = torch.distributions.Categorical(logits=logits).sample()
        actions = self.actions[k].numpy().copy()
        return (actions[0] if single else actions), None

    @torch.no_grad()
    def choice(self, observation: Any, deterministic: bool = True) -> np.ndarray:
        """The index ``k`` of the chosen refresh ``[v_k, v_k]`` (``(n,)`` int64)."""
        st, fld, _ = self._tensors(observation)
        logits = self.forward(st, fld)
        return logits.argmax(dim=1).numpy()


MAX_WIDTH, MAX_CANDIDATES = 4096, 1024
POLICY_KWARGS = (
    "arch", "hidden", "cand_hidden", "cand_activation", "greedy_prior", "values", "actions",
    "action_mode", "stress_penalty", "field_encoder", "field_channels", "periodic",
)  # fmt: skip


def check_policy_kwargs(kw: Any) -> None:
    """The ``cleanrl_ppo`` kwargs of a model file, every value checked (a ValueError naming
    the key and what is allowed): ``values`` and ``actions`` are what the policy outputs."""

    def real(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    def width(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= MAX_WIDTH

    if not isinstance(kw, dict):
        raise ValueError(f"policy kwargs must be an object, got {type(kw).__name__}")
    missing = {"arch", "hidden", "values", "actions", "stress_penalty"} - set(kw)
    if missing:
        raise ValueError(f"policy kwargs lack {sorted(missing)}")
    unknown = sorted(set(kw) - set(POLICY_KWARGS), key=str)
    if unknown:
        raise ValueError(f"unknown policy kwargs {unknown}; allowed: {list(POLICY_KWARGS)}")
    values, actions = kw["values"], kw["actions"]
    checks = [
        ("arch", kw["arch"] in ARCHES if isinstance(kw["arch"], str) else False,
         f"one of {ARCHES}"),
        ("hidden", width(kw["hidden"]), f"a whole number in 1 ... {MAX_WIDTH}"),
        ("cand_hidden", width(kw.get("cand_hidden", 1)), f"a whole number in 1 ... {MAX_WIDTH}"),
        ("cand_activation", kw.get("cand_activation", "tanh") in ("tanh", "relu"),
         "'tanh' or 'relu'"),
        ("greedy_prior", real(kw.get("greedy_prior", 0.0)) and kw.get("greedy_prior", 0.0) >= 0,
         "a finite number >= 0"),
        ("values", isinstance(values, list) and 1 <= len(values) <= MAX_CANDIDATES
         and all(real(v) and 0 <= v <= 1 for v in values),
         f"a list of 1 to {MAX_CANDIDATES} numbers in [0, 1]"),
        ("actions", isinstance(actions, list) and isinstance(values, list)
         and len(actions) == len(values)
         and all(isinstance(a, list) and len(a) == 2 and all(real(x) and -1 <= x <= 1 for x in a)
                 for a in actions),
         "one pair of numbers in [-1, 1] per value"),
        ("action_mode", kw.get("action_mode", "center_width") in ("center_width", "endpoints"),
         "'center_width' or 'endpoints'"),
        ("stress_penalty", real(kw["stress_penalty"]) and kw["stress_penalty"] >= 0,
         "a finite number >= 0"),
        ("field_encoder", isinstance(kw.get("field_encoder", False), bool), "true or false"),
        ("field_channels", isinstance(kw.get("field_channels", [8]), list)
         and 1 <= len(kw.get("field_channels", [8])) <= 16
         and all(isinstance(c, int) and not isinstance(c, bool) and 1 <= c <= 1024
                 for c in kw.get("field_channels", [8])),
         "a list of 1 to 16 whole numbers in 1 ... 1024"),
        ("periodic", isinstance(kw.get("periodic", True), bool), "true or false"),
    ]  # fmt: skip
    for key, ok, what in checks:
        if not ok:
            raise ValueError(f"policy kwargs {key} must be {what}, got {kw.get(key)!r}")


def build_policy(kwargs: dict[str, Any], observation_space: Any, action_space: Any) -> ActorCritic:
    """The network of a saved ``cleanrl_ppo`` policy (``agents.load_policy`` loads its
    weights): ``kwargs`` from ``policy_kwargs``, the env's Dict observation space and Box
    action space, both checked."""
    from gymnasium import spaces

    if not isinstance(observation_space, spaces.Dict) or "state" not in observation_space.spaces:
        raise ValueError(
            f"observation_space must be ShearBand-v1's Dict space with 'state', got "
            f"{observation_space!r}"
        )
    if not (isinstance(action_space, spaces.Box) and action_space.shape == (2,)):
        raise ValueError(f"action_space must be the env's Box of shape (2,), got {action_space!r}")
    check_policy_kwargs(kwargs)
    n_state = int(np.prod(observation_space["state"].shape))
    fld = observation_space.spaces.get("field")
    policy = ActorCritic(kwargs, n_state, None if fld is None else tuple(fld.shape))
    policy.eval()
    return policy
