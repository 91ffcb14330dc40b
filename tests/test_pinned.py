"""Pinned outputs: ShearModel trajectories, ensemble results and env rollouts are bit-identical to
the ones recorded in ``tests/data/pinned_digests.json`` (made before the restructure of issue 12).

A failure here means the simulator's numbers changed. If that is intended (a new random stream, a
fixed bug), say so in CHANGELOG.md and record new digests with ``python tests/test_pinned.py``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import shear_env  # noqa: F401  (registers the envs)
from core import ModelConfig, ShearModel, run_ensemble

PINNED = Path(__file__).with_name("data") / "pinned_digests.json"
GOLDEN = json.loads(PINNED.read_text())


def digest(*arrays) -> str:
    m = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        m.update(str(a.dtype).encode())
        m.update(str(a.shape).encode())
        m.update(a.tobytes())
    return m.hexdigest()[:32]


def trajectory(kw: dict) -> str:
    m = ShearModel(ModelConfig(**kw), seed=7)
    recs = [m.step() for _ in range(120)]
    bands = np.array([r.band for r in recs])
    fields = [f for f in recs[0]._fields if np.isscalar(getattr(recs[0], f))]
    scal = np.array([[getattr(r, f) for f in fields] for r in recs], float)
    return digest(m.rho, m.band, scal, bands)


def ensemble(kw: dict, steps: int, n: int, obs: list[str]) -> dict[str, str]:
    r = run_ensemble(ModelConfig(**kw), steps, n, seed=11, observables=tuple(obs), threads=1)
    return {k: digest(v) for k, v in sorted(r.data.items())}


def env_rollout(env_id: str, kw: dict) -> str:
    ve = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    obs, _ = ve.reset(seed=5)
    rng = np.random.default_rng(3)
    parts = []
    for _ in range(40):
        a = rng.uniform(-1, 1, size=ve.action_space.shape).astype(np.float32)
        obs, r, term, trunc, _ = ve.step(a)
        if not isinstance(obs, np.ndarray):
            obs = np.concatenate([np.ravel(obs[k]) for k in sorted(obs)])
        parts += [np.asarray(obs, np.float64).ravel(), np.asarray(r, np.float64), term, trunc]
    ve.close()
    return digest(*[np.asarray(p) for p in parts])


def windowed(kw: dict) -> str:
    m = ShearModel(ModelConfig(**kw), seed=9)
    for _ in range(60):
        m.step()
    return digest(m.rho, m.band)


def _ids(rows):
    return [json.dumps(r[0] if isinstance(r[0], dict) else r[:2], sort_keys=True) for r in rows]


@pytest.mark.parametrize("kw,want", GOLDEN["trajectories"], ids=_ids(GOLDEN["trajectories"]))
def test_shear_model_trajectories_are_pinned(kw, want):
    assert trajectory(kw) == want


@pytest.mark.parametrize("kw,want", GOLDEN["exact_window"], ids=_ids(GOLDEN["exact_window"]))
def test_window_search_trajectories_are_pinned(kw, want):
    assert windowed(kw) == want


@pytest.mark.parametrize("kw,steps,n,obs,want", GOLDEN["ensembles"], ids=_ids(GOLDEN["ensembles"]))
def test_ensemble_results_are_pinned(kw, steps, n, obs, want):
    assert ensemble(kw, steps, n, obs) == want


@pytest.mark.parametrize("env_id,kw,want", GOLDEN["envs"], ids=_ids(GOLDEN["envs"]))
def test_env_rollouts_are_pinned(env_id, kw, want):
    assert env_rollout(env_id, kw) == want


def test_the_digest_sees_a_one_ulp_change():
    a = np.linspace(0, 1, 50)
    b = a.copy()
    b[17] = np.nextafter(b[17], 2)
    assert digest(a) != digest(b)


if __name__ == "__main__":  # record new digests (only for an intended change of the numbers)
    out = dict(GOLDEN)
    out["trajectories"] = [[kw, trajectory(kw)] for kw, _ in GOLDEN["trajectories"]]
    out["exact_window"] = [[kw, windowed(kw)] for kw, _ in GOLDEN["exact_window"]]
    out["ensembles"] = [[*r[:4], ensemble(*r[:4])] for r in GOLDEN["ensembles"]]
    out["envs"] = [[e, kw, env_rollout(e, kw)] for e, kw, _ in GOLDEN["envs"]]
    PINNED.write_text(json.dumps(out, indent=1) + "\n")
    sys.exit(0)
