"""Planner guidance for ``agents.ppo`` (DAgger-style expert iteration), kept out of its loop.

With ``--expert-coef c > 0`` each rollout labels ``expert_labels`` of the visited states (the
same number of lattices at every step, a random subsample) with the simulated return of all K
candidates under the one-step rollout planner (``shear_env.reference.Planner``: each refresh
``[v_k, v_k]`` followed by greedy to the end of the budget, simulated exactly on a copy of the
state), and PPO's loss gains ``c`` times the cross-entropy toward the planner's choice (or a
softmax of its returns, ``expert_temperature > 0``). With ``expert_buffer n > 0`` the
cross-entropy is trained on samples of the last ``n`` labelled states (DAgger's aggregated data
set) instead of the rollout's own labels. ``ExpertGuide`` holds that state; ``agents.ppo``
calls it at four places (start of a rollout, each rollout step, end of a rollout, each
minibatch).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np
import torch


def subset_view(env: Any, idx: np.ndarray):
    """``shear_env.reference.EnvView`` of lattices ``idx`` of a v1 vector env (copies)."""
    from core.batch import BatchState
    from shear_env import reference

    view = reference.env_view(env)
    s = view.state
    sub = BatchState(s.config, len(idx))
    for name in ("fields", "bands", "prevs", "costs", "totals", "ts", "hams"):
        getattr(sub, name)[:] = getattr(s, name)[idx]
    return dataclasses.replace(
        view,
        state=sub,
        limits=view.limits[idx],
        rho_inits=view.rho_inits[idx],
        steps_left=view.steps_left[idx],
    )


def planner_values(env: Any, idx: np.ndarray) -> np.ndarray:
    """The planner's simulated return of every candidate, ``(len(idx), K)``, for lattices
    ``idx`` of ``env`` (``agents.ppo.NativeEnv``: its v1 vector env ``env.env`` and candidate
    values ``env.values``) in their current state; the planner is made once per env."""
    from shear_env import reference

    planner = getattr(env, "_planner", None)
    if planner is None:
        planner = env._planner = reference.Planner(values=env.values)
    return planner.values_of(subset_view(env.env, idx))[1]


def expert_target(q: np.ndarray, temperature: float) -> torch.Tensor:
    """Target distributions over the candidates from the planner's returns ``q`` ``(m, K)``:
    one-hot on the planner's choice (``temperature = 0``; ties within
    ``shear_env.reference.TIE`` go to the smallest value, as the planner breaks them), else
    ``softmax(q / temperature)``."""
    from shear_env.reference import TIE

    q = np.asarray(q, np.float64)
    if temperature == 0:
        k = np.argmax(q >= q.max(axis=1, keepdims=True) - TIE, axis=1)
        out = np.zeros(q.shape, np.float32)
        out[np.arange(q.shape[0]), k] = 1.0
        return torch.from_numpy(out)
    z = (q - q.max(axis=1, keepdims=True)) / temperature
    p = np.exp(z)
    return torch.from_numpy((p / p.sum(axis=1, keepdims=True)).astype(np.float32))


class ExpertBuffer:
    """The last ``capacity`` planner-labelled states (state, field, target distribution)."""

    def __init__(self, capacity: int, n_state: int, field_shape: tuple | None, k: int) -> None:
        self.capacity, self.size, self.ptr = capacity, 0, 0
        self.s = torch.zeros((capacity, n_state))
        self.f = torch.zeros((capacity, *field_shape)) if field_shape else None
        self.t = torch.zeros((capacity, k))

    def push(self, s: torch.Tensor, f: torch.Tensor | None, t: torch.Tensor) -> None:
        for i in range(s.shape[0]):
            j = self.ptr
            self.s[j], self.t[j] = s[i], t[i]
            if self.f is not None:
                self.f[j] = f[i]
            self.ptr = (j + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, m: int):
        idx = torch.from_numpy(rng.integers(0, self.size, min(m, self.size)))
        return self.s[idx], (None if self.f is None else self.f[idx]), self.t[idx]


class ExpertGuide:
    """The planner's labels of one rollout and the cross-entropy term of PPO's loss.

    ``args``: ``agents.ppo.Args`` (``expert_coef``, ``expert_labels``, ``expert_temperature``,
    ``expert_buffer``, ``expert_batch``); ``t_roll`` steps of ``n`` lattices per rollout, the
    state's length ``n_state``, the field's shape (None: the policy does not read it) and the
    number ``k`` of candidates. ``active`` is False for plain PPO; then nothing here runs.
    """

    def __init__(
        self, args: Any, t_roll: int, n: int, n_state: int, field_shape: tuple | None, k: int
    ) -> None:
        self.active = args.expert_coef > 0 and args.expert_labels > 0
        self.temperature, self.batch = args.expert_temperature, args.expert_batch
        # the planner labels the same number of lattices at every step of a rollout
        self.n_lab = min(n, -(-args.expert_labels // t_roll)) if self.active else 0
        self.n = n
        self.tgt = torch.zeros((t_roll, n, k) if self.active else (0,))
        self.lab = torch.zeros((t_roll, n), dtype=torch.bool)
        self.regret: list[float] = []  # planner return lost by the policy's argmax on labels
        self.seconds = 0.0  # time spent in the planner
        self.buffer = None
        if self.active and args.expert_buffer > 0:
            self.buffer = ExpertBuffer(args.expert_buffer, n_state, field_shape, k)
        self.b_lab = self.b_tgt = None

    def start_rollout(self) -> None:
        if self.active:
            self.lab.fill_(False)
            self.regret.clear()

    def label(self, t: int, env: Any, logits: torch.Tensor, rng: np.random.Generator) -> None:
        """Label ``n_lab`` random lattices of step ``t`` with the planner's returns (``env``:
        ``agents.ppo.NativeEnv``) and record the policy's regret on them."""
        if not self.active:
            return
        te = time.perf_counter()
        idx = np.sort(rng.choice(self.n, size=self.n_lab, replace=False))
        q = env.expert(idx)
        self.tgt[t, idx] = expert_target(q, self.temperature)
        self.lab[t, idx] = True
        mine = logits[idx].argmax(dim=1).numpy()
        self.regret.append(float((q.max(axis=1) - q[np.arange(idx.size), mine]).mean()))
        self.seconds += time.perf_counter() - te

    def end_rollout(self, b_s: torch.Tensor, b_f: torch.Tensor | None) -> None:
        """Flatten the rollout's labels like its batch ``b_s`` (and push them to the buffer)."""
        if not self.active:
            return
        self.b_lab = self.lab.reshape(-1)
        self.b_tgt = self.tgt.reshape(b_s.shape[0], -1)
        if self.buffer is not None:
            lab = self.b_lab
            self.buffer.push(b_s[lab], None if b_f is None else b_f[lab], self.b_tgt[lab])

    def cross_entropy(
        self, agent: Any, mb: torch.Tensor, logits: torch.Tensor, rng: np.random.Generator
    ) -> torch.Tensor | None:
        """The cross-entropy toward the targets for minibatch ``mb`` (its ``logits``), or on
        ``expert_batch`` samples of the buffer; None where there is no label."""
        if self.buffer is not None:
            e_s, e_f, e_t = self.buffer.sample(rng, self.batch)
            logq = torch.log_softmax(agent(e_s, e_f), dim=1)
            return -(e_t * logq).sum(dim=1).mean()
        if not self.active:
            return None
        have = self.b_lab[mb]
        if not have.any():
            return None
        logq = torch.log_softmax(logits[have], dim=1)
        return -(self.b_tgt[mb][have] * logq).sum(dim=1).mean()

    def mean_regret(self) -> float | None:
        return float(np.mean(self.regret)) if self.regret else None
