"""The ``shortlist_search`` model kind (``agents.shortlist``): file round trip, strict
validation, batched predict, the search replaying the return it predicts, and its DP count.

Tiny lattices (8 x 8, budget 4) and tiny networks, so every test stays fast.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

import agents  # noqa: E402
from agents import shortlist as SL  # noqa: E402
from agents.policy_io import save_policy  # noqa: E402
from shear_env import reference as R  # noqa: E402
from shear_env.v1 import LOOKAHEAD_VALUES, ShearBandV1VectorEnv  # noqa: E402

# quantised fields and a stress limit exact in float32: the observation is the exact state
ENVQ = {
    "lx": 8, "ly": 8, "budget": 4, "lookahead": True, "dtype": "uint16",
    "stress_limit_range": (0.5, 0.5),
}  # fmt: skip
ENV64 = {"lx": 8, "ly": 8, "budget": 4, "lookahead": True}


def _policy(env_kwargs, shortlist, seed=0, hidden=4, layers=2):
    torch.manual_seed(seed)
    kw = {"hidden": hidden, "layers": layers, "shortlist": shortlist, "env_kwargs": env_kwargs}
    pol = SL.ShortlistPolicy(kw)
    for p in pol.parameters():  # weights of both signs, so the scores order the candidates
        torch.nn.init.normal_(p, std=1.0)
    return pol


def _save(tmp_path, pol, name="m"):
    env = ShearBandV1VectorEnv(1, **pol.kwargs["env_kwargs"])
    meta = {"env": {"id": "ShearBand-v1", "kwargs": pol.kwargs["env_kwargs"]}}
    return save_policy(
        tmp_path / name, pol.state_dict(), "shortlist_search", pol.kwargs,
        env.single_observation_space, env.single_action_space, meta,
    )  # fmt: skip


def _reset(env_kwargs, seeds):
    env = ShearBandV1VectorEnv(len(seeds), **env_kwargs)
    obs, _ = env.reset(seed=list(seeds))
    return env, obs


def test_round_trip_is_exact_and_predicts_the_same(tmp_path):
    pol = _policy(ENV64, [3, 2])
    path = _save(tmp_path, pol)
    loaded = agents.load_policy(path)
    assert loaded.kind == "shortlist_search"
    a, b = pol.state_dict(), loaded.module.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    env, obs = _reset(ENV64, range(5))
    act0, _ = pol.predict(obs)
    act1, _ = loaded.predict(obs)
    assert np.array_equal(act0, act1)
    single, _ = loaded.predict({k: v[0] for k, v in obs.items()})
    assert single.shape == (2,) and np.array_equal(single, act1[0])


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda kw: kw.update(shortlist=[25]), "shortlist"),
        (lambda kw: kw.update(shortlist=[1] * 9), "shortlist"),
        (lambda kw: kw.update(hidden=0), "hidden"),
        (lambda kw: kw.update(layers=True), "layers"),
        (lambda kw: kw.pop("env_kwargs"), "missing"),
        (lambda kw: kw.update(extra=1), "unknown"),
        (lambda kw: kw["env_kwargs"].update(lookahead=False), "lookahead"),
        (lambda kw: kw["env_kwargs"].update(stochastic_refresh=0.1), "stochastic_refresh"),
        (lambda kw: kw["env_kwargs"].update(lx="8"), "lx"),
    ],
)
def test_a_malformed_file_is_refused_with_a_clear_error(tmp_path, edit, words):
    """A file written consistently (hashes matching) with bad kwargs: the builder's error."""
    from agents.policy_io import _write_model

    path = _save(tmp_path, _policy(ENV64, [2]))
    doc = json.loads(path.with_suffix(".json").read_text())
    doc.pop("weights_sha256")
    edit(doc["policy"]["kwargs"])
    from safetensors.torch import load_file

    _write_model(tmp_path / "bad", load_file(path), doc)
    with pytest.raises(ValueError, match=words) as e:
        agents.load_policy(tmp_path / "bad.safetensors")
    assert "shortlist_search" in str(e.value)


def test_an_edited_json_is_refused(tmp_path):
    path = _save(tmp_path, _policy(ENV64, [2]))
    jpath = path.with_suffix(".json")
    doc = json.loads(jpath.read_text())
    doc["policy"]["kwargs"]["shortlist"] = [20]
    jpath.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="spec_sha256"):
        agents.load_policy(path)


def test_a_tampered_weight_file_is_refused(tmp_path):
    path = _save(tmp_path, _policy(ENV64, [2]))
    data = bytearray(path.read_bytes())
    data[-1] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="SHA-256"):
        agents.load_policy(path)


def test_predict_on_a_batch_returns_deterministic_refresh_actions():
    pol = _policy(ENV64, [4, 4, 1])
    env, obs = _reset(ENV64, range(7))
    acts, state = pol.predict(obs)
    assert state is None and acts.shape == (7, 2) and acts.dtype == np.float32
    table, _ = R.refresh_actions(LOOKAHEAD_VALUES, "center_width")
    assert all(any(np.array_equal(a, t) for t in table) for a in acts)
    assert env.single_action_space.contains(acts[0])


def test_no_search_is_greedy_on_the_observation():
    pol = _policy(ENV64, [])
    env, obs = _reset(ENV64, range(6))
    for _ in range(env.budget):
        a, _ = pol.predict(obs)
        g = R.Greedy().act(R.env_view(env))
        assert np.array_equal(a, g)
        obs, *_ = env.step(a)
    assert pol.dp_count == 0


def test_the_search_replays_the_return_it_predicts():
    """Quantised (uint16) fields and L = 0.5: the float32 observation recovers the grid
    integers and the limit, so the rebuilt state is the env's and the chosen candidate's
    simulated return is, bit for bit, the planner's value of it and the return the episode
    then earns (search at t = 0, greedy after)."""
    seeds = range(20, 36)
    pol = _policy(ENVQ, [5])
    env, obs = _reset(ENVQ, seeds)
    _, planned = R.Planner(parallel=False).values_of(R.env_view(env))
    a, _ = pol.predict(obs)
    predicted = pol.last_value.copy()
    gi, top = pol.candidates(obs["state"], np.full(len(seeds), 5))
    idx = np.concatenate([gi[:, None], top], axis=1)
    rows = np.arange(len(seeds))[:, None]
    assert np.array_equal(predicted, planned[rows, idx].max(axis=1))
    total = np.zeros(len(seeds))
    for _ in range(env.budget):
        obs, r, *_ = env.step(a)
        total += r
        a, _ = pol.predict(obs)
    assert np.array_equal(total, predicted)


def test_the_search_on_float32_observations_of_float64_fields_is_close():
    """float64 fields, L drawn: the float32 observation rounds the densities and the limit,
    so the search's values and the replayed return agree within float32 rounding (1e-5)."""
    seeds = range(40, 56)
    pol = _policy(ENV64, [20])
    env, obs = _reset(ENV64, seeds)
    _, planned = R.Planner(parallel=False).values_of(R.env_view(env))
    a, _ = pol.predict(obs)
    predicted = pol.last_value.copy()
    assert np.allclose(predicted, planned.max(axis=1), rtol=0, atol=1e-5)
    total = np.zeros(len(seeds))
    for _ in range(env.budget):
        obs, r, *_ = env.step(a)
        total += r
        a, _ = pol.predict(obs)
    assert np.allclose(total, predicted, rtol=0, atol=1e-5)


@pytest.mark.parametrize("shortlist", [[2], [3, 1], [0, 2, 5], [1, 1, 1, 1]])
def test_the_dp_count_is_the_stated_cost(shortlist):
    pol = _policy(ENV64, shortlist)
    env, obs = _reset(ENV64, range(3))
    for _ in range(env.budget):
        a, _ = pol.predict(obs)
        obs, *_ = env.step(a)
    cost = SL.episode_cost(shortlist, env.budget)
    assert pol.dp_count == 3 * cost["search"]
    assert pol.band_count == 3 * cost["simulated_steps"]
    assert cost["greedy"] == 21 * env.budget
    # by hand: (m_t + 1) completions, each 21 look-ahead values per greedy step after the
    # candidate and one band search per simulated step (none at the last step)
    b = env.budget
    hand = sum((m + 1) * (21 * (b - t - 1) + b - t) for t, m in enumerate(shortlist[: b - 1]) if m)
    assert cost["search"] == hand
    assert cost["x_greedy"] == (21 * b + hand) / (21 * b)


def test_a_batch_mixing_steps_acts_as_each_lattice_alone():
    pol = _policy(ENV64, [3, 2, 1])
    env_a, obs_a = _reset(ENV64, range(3))
    env_b, obs_b = _reset(ENV64, range(3, 6))
    a, _ = pol.predict(obs_b)
    obs_b, *_ = env_b.step(a)  # env_b is one step ahead
    both = {k: np.concatenate([obs_a[k], obs_b[k]]) for k in obs_a}
    acts, _ = pol.predict(both)
    alone = np.concatenate([pol.predict(obs_a)[0], pol.predict(obs_b)[0]])
    assert np.array_equal(acts, alone)


def test_candidate_features_match_g_and_greedy():
    env, obs = _reset(ENV64, range(4))
    st = torch.as_tensor(obs["state"])
    feats, g = SL.candidate_features(st, torch.as_tensor(LOOKAHEAD_VALUES), 10.0)
    assert feats.shape == (4, 21, SL.N_CAND_FEATURES + SL.N_GLOBAL)
    idx = SL.greedy_index(g).numpy()
    f = obs["state"][:, 5:].astype(np.float64)
    lim = obs["state"][:, 1:2].astype(np.float64)
    naive = LOOKAHEAD_VALUES - f - 10.0 * np.maximum(f - lim, 0.0)
    assert np.array_equal(g.numpy(), naive)
    assert np.array_equal(idx, np.argmax(naive >= naive.max(1, keepdims=True) - SL.OBS_TIE, 1))
    assert np.array_equal(feats[:, :, 8].argmax(1).numpy(), idx)  # the greedy flag


def test_state_from_obs_refuses_a_field_without_a_band():
    env, obs = _reset(ENV64, range(2))
    bad = obs["field"].copy()
    bad[:, 1] = 0.0
    with pytest.raises(ValueError, match="channel 1"):
        SL.state_from_obs(bad, env.params.model)


def test_completions_of_chosen_pairs_are_the_planners_values_bit_for_bit():
    from shear_env.completions import Completions

    env, obs = _reset(ENV64, range(60, 66))
    a, _ = _policy(ENV64, []).predict(obs)
    obs, *_ = env.step(a)  # one step in: steps_left < budget
    view = R.env_view(env)
    _, planned = R.Planner(parallel=False).values_of(view)
    rng = np.random.default_rng(0)
    idx = rng.integers(-1, 21, size=(view.n, 7))
    got = Completions(view.penalty, view.action_mode).returns(
        view.state, view.limits, view.steps_left, idx
    )
    rows = np.arange(view.n)[:, None]
    want = np.where(idx >= 0, planned[rows, np.maximum(idx, 0)], -np.inf)
    assert np.array_equal(got, want)


def test_state_from_obs_refuses_a_field_of_the_wrong_shape():
    env, obs = _reset(ENV64, range(2))
    with pytest.raises(ValueError, match="shape"):
        SL.state_from_obs(obs["field"][:, :1], env.params.model)
