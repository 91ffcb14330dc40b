"""The constrained-RL split of ShearBand-v1's reward: ``stress_penalty=0`` pays the bare
compaction and ``info["cost"]`` is the constraint, so for every step

    reward(stress_penalty=p) == reward(stress_penalty=0) - p * info["cost"]

bit for bit. Exact, not to rounding: the env computes ``r = c - p * cost`` in float64 from the
same ``c`` and ``cost`` whatever ``p`` (the penalty never touches the dynamics), and with
``p = 0`` it computes ``c - 0.0 == c``; so the right-hand side is the very operation the env
performs. Checked on several seeds and random actions, for the single and the vector env
(across autoresets)."""

from __future__ import annotations

import numpy as np
import pytest

from shear_env import ShearBandV1Env, ShearBandV1VectorEnv

PENALTIES = (10.0, 3.7, 0.5)
KW = {"lx": 8, "ly": 8}


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random Box actions, half of them dense refreshes (so the stress crosses the limit)."""
    a = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
    dense = rng.random(n) < 0.5
    a[dense] = np.array([1.0, -1.0], np.float32)  # center 1, width 0: [1, 1]
    return a


@pytest.mark.parametrize("p", PENALTIES)
def test_single_env_reward_is_compaction_minus_penalty_times_cost(p):
    total_cost = 0.0
    for seed in (0, 1, 2, 3):
        rng = np.random.default_rng(seed)
        pen, bare = ShearBandV1Env(stress_penalty=p, **KW), ShearBandV1Env(stress_penalty=0.0, **KW)
        o1, i1 = pen.reset(seed=1000 + seed)
        o0, i0 = bare.reset(seed=1000 + seed)
        assert i1["cost"] == i0["cost"] == 0.0
        done = False
        while not done:
            a = _actions(rng, 1)[0]
            o1, r1, t1, u1, i1 = pen.step(a)
            o0, r0, t0, u0, i0 = bare.step(a)
            assert i1["cost"] == i0["cost"]  # the dynamics do not see the penalty
            assert r1 == r0 - p * i0["cost"]  # bit for bit
            assert np.isfinite(r0)
            np.testing.assert_array_equal(o1["field"], o0["field"])
            np.testing.assert_array_equal(o1["state"], o0["state"])
            total_cost += i0["cost"]
            done = t1 or u1
            assert (t1, u1) == (t0, u0)
    assert total_cost > 0  # the limit was crossed: the check is not vacuous


@pytest.mark.parametrize("p", PENALTIES)
def test_vector_env_reward_is_compaction_minus_penalty_times_cost(p):
    n = 6
    pen = ShearBandV1VectorEnv(n, stress_penalty=p, **KW)
    bare = ShearBandV1VectorEnv(n, stress_penalty=0.0, **KW)
    seeds = [7, 8, 9, 10, 11, 12]
    pen.reset(seed=seeds)
    bare.reset(seed=seeds)
    rng = np.random.default_rng(5)
    crossed = 0
    for _ in range(3 * pen.budget):  # across the autoresets
        a = _actions(rng, n)
        _, r1, t1, u1, i1 = pen.step(a)
        _, r0, t0, u0, i0 = bare.step(a)
        np.testing.assert_array_equal(i1["cost"], i0["cost"])
        np.testing.assert_array_equal(r1, r0 - p * np.asarray(i0["cost"]))
        np.testing.assert_array_equal(t1, t0)
        crossed += int(np.count_nonzero(np.asarray(i0["cost"]) > 0))
    assert crossed > 0


def test_zero_penalty_reward_telescopes_to_the_compaction():
    """With ``stress_penalty=0`` the return is the bulk's gain, ``(Ly - 1)(avrho(T) -
    avrho(0))``, to float rounding (a sum of 6 differences): the reward is pure compaction."""
    env = ShearBandV1Env(stress_penalty=0.0, **KW)
    _, info = env.reset(seed=3)
    start, total, done = info["avrho"], 0.0, False
    rng = np.random.default_rng(0)
    while not done:
        _, r, t, u, info = env.step(_actions(rng, 1)[0])
        total += r
        done = t or u
    assert total == pytest.approx((KW["ly"] - 1) * (info["avrho"] - start), abs=1e-12)
