"""Model files never run code: safetensors + JSON models, SB3 zips only behind trust=True.

A crafted SB3 zip whose pickle would write a marker file is refused by every entry point; the
loader validates everything (table-driven errors) and property tests feed it random bytes,
truncations and edits: a ValueError, never a crash, never a silently different policy.
"""

from __future__ import annotations

import base64
import contextlib
import copy
import hashlib
import json
import os
import pickle
import shlex
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytest.importorskip("safetensors")
hypothesis = pytest.importorskip("hypothesis")

import gymnasium as gym  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis_profiles import examples  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402

import agents  # noqa: E402
from agents import policy_io as P  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "agents" / "models" / "ppo_16x16.safetensors"

OBS = gym.spaces.Box(0.0, 1.0, (2, 4, 4), np.float32)
ACT = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
KWARGS = {
    "net_arch": {"pi": [4], "vf": [4]},
    "activation_fn": "tanh",
    "log_std_init": -1.0,
    "features_extractor": "lattice_cnn",
    "features_extractor_kwargs": {
        "features_dim": 8,
        "channels": [2],
        "strides": [1],
        "summary": True,
        "lattice": "site",
        "boundary": "periodic",
    },
}
META = {
    "env": {"id": "ShearBand-v0", "kwargs": {"ly": 4, "lx": 4}, "max_episode_steps": 8},
    "command": "python -m agents.train --lattice 4x4",
    "hyperparams": {"n_steps": 8},
    "train": {"note": "a tiny test model"},
}


def tiny_module(seed: int = 0):
    torch.manual_seed(seed)
    return P.build_sb3_actor_critic(copy.deepcopy(KWARGS), OBS, ACT)


def observations(n: int = 64, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((n, *OBS.shape), dtype=np.float32)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A valid tiny model: its two files' bytes and its reference actions."""
    d = tmp_path_factory.mktemp("pristine")
    module = tiny_module()
    path = P.save_policy(d / "m", module.state_dict(), "sb3_actor_critic", KWARGS, OBS, ACT, META)
    ref = module.predict(observations(), deterministic=True)[0]
    return path.read_bytes(), path.with_suffix(".json").read_bytes(), ref


def write(d: Path, weights: bytes, text: bytes) -> Path:
    (d / "m.safetensors").write_bytes(weights)
    (d / "m.json").write_bytes(text)
    return d / "m.safetensors"


def rehash(text: bytes, weights: bytes) -> bytes:
    doc = json.loads(text)
    doc["weights_sha256"] = hashlib.sha256(weights).hexdigest()
    return json.dumps(doc).encode()


# ---------------------------------------------------------------------------------------------
# A crafted SB3 zip: its pickle would write a marker file.


class Payload:
    """Unpickling this runs ``touch MARKER`` (what a malicious model would do)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(str(self.marker))}",))


@pytest.fixture()
def evil_zip(tmp_path):
    """An exported SB3 zip of the committed model with ``policy_class`` replaced by the
    payload, beside a JSON with its env settings; and the marker path it would write."""
    src = tmp_path / "clean.zip"
    P.export_sb3_zip(COMMITTED, src)
    marker = tmp_path / "PWNED"
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(evil, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "data":
                doc = json.loads(data)
                blob = base64.b64encode(pickle.dumps(Payload(marker))).decode()
                doc["policy_class"][":serialized:"] = blob
                data = json.dumps(doc).encode()
            zout.writestr(item, data)
    (tmp_path / "evil.json").write_text(COMMITTED.with_suffix(".json").read_text())
    return evil, marker


def test_the_crafted_zip_really_runs_its_payload_when_trusted(evil_zip):
    evil, marker = evil_zip
    with contextlib.suppress(Exception):
        agents.load_policy(evil, trust=True)  # what PPO.load did by default
    assert marker.exists()  # so the refusals below are tested against a live payload


def test_load_policy_refuses_a_zip_without_trust(evil_zip):
    evil, marker = evil_zip
    with pytest.raises(ValueError, match="trust=True"):
        agents.load_policy(evil)
    with pytest.raises(ValueError, match="--trust-pickle"):
        P.import_sb3_zip(evil, evil.with_name("converted"))
    assert not marker.exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["agents.evaluate", "{zip}", "--seeds", "100000:100002"],
        ["agents.plots", "{zip}", "--out", "{dir}/figs"],
        ["agents.policy_io", "import", "{zip}", "{dir}/converted"],
        ["agents.policy_io", "export", "{zip}", "{dir}/out.zip"],
        ["agents.policy_io", "check", "{zip}"],
    ],
    ids=["evaluate", "plots", "import", "export", "check"],
)
def test_every_command_line_refuses_the_zip(evil_zip, argv, capsys):
    # ``main(argv)`` of each module in this process: a payload that ran would touch the marker
    # here just as in a child process.
    import importlib

    evil, marker = evil_zip
    module, *args = (a.format(zip=evil, dir=evil.parent) for a in argv)
    with pytest.raises(SystemExit) as e:
        importlib.import_module(module).main(args)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert "--trust-pickle" in err and "runs" in err and "Traceback" not in err
    assert not marker.exists()
    assert not (evil.parent / "figs").exists() and not (evil.parent / "converted.json").exists()


def test_a_zip_disguised_as_a_model_file_is_refused_without_running(evil_zip, pristine):
    evil, marker = evil_zip
    data = evil.read_bytes()
    d = evil.parent / "disguised"
    d.mkdir()
    path = write(d, data, rehash(pristine[1], data))  # even with a matching hash
    with pytest.raises(ValueError, match="not a valid safetensors file"):
        agents.load_policy(path)
    assert not marker.exists()


# ---------------------------------------------------------------------------------------------
# Round trips.


def test_save_and_load_give_the_same_actions_single_and_batched(tmp_path, pristine):
    pol = agents.load_policy(write(tmp_path, pristine[0], pristine[1]))
    obs = observations()
    np.testing.assert_array_equal(pol.predict(obs)[0], pristine[2])
    module = tiny_module()
    single = module.predict(obs[3], deterministic=True)[0]
    np.testing.assert_array_equal(pol.predict(obs[3])[0], single)
    assert pol.observation_space == OBS and pol.action_space == ACT
    assert pol.meta["env"] == META["env"] and pol.meta["train"] == META["train"]
    assert pol.kind == "sb3_actor_critic"
    # the .json path works too, and the shared features extractor is stored once
    assert (
        agents.load_policy(tmp_path / "m.json").predict(obs)[0].tolist()
        == pol.predict(obs)[0].tolist()
    )
    from safetensors.torch import load as st_load

    names = set(st_load(pristine[0]))
    assert not any(n.startswith(("pi_features_extractor", "vf_features_extractor")) for n in names)


def test_dict_observations_and_discrete_actions_round_trip(tmp_path):
    obs = gym.spaces.Dict(
        {
            "field": gym.spaces.Box(-np.inf, np.inf, (3,), np.float32),
            "limit": gym.spaces.Box(0.0, np.array([1.0, 2.0], np.float32), (2,), np.float32),
        }
    )
    act = gym.spaces.Discrete(5)
    torch.manual_seed(1)
    module = P.build_sb3_actor_critic({"net_arch": [8]}, obs, act)
    path = P.save_policy(
        tmp_path / "d", module.state_dict(), "sb3_actor_critic", {"net_arch": [8]}, obs, act, META
    )
    pol = agents.load_policy(path)
    assert pol.observation_space == obs and pol.action_space == act
    batch = {k: np.stack([s.sample() for _ in range(16)]) for k, s in obs.spaces.items()}
    np.testing.assert_array_equal(
        pol.predict(batch)[0], module.predict(batch, deterministic=True)[0]
    )
    with pytest.raises(ValueError, match="keys"):
        pol.predict({"field": batch["field"]})


def test_space_json_round_trips_exactly():
    spaces = [
        gym.spaces.Box(0.0, 1.0, (2, 3), np.float32),
        gym.spaces.Box(np.array([-np.inf, 0.1]), np.array([np.inf, 0.7]), (2,), np.float64),
        gym.spaces.Box(0, 255, (4,), np.uint8),
        gym.spaces.Discrete(7, start=-2),
        gym.spaces.Dict({"a": gym.spaces.Discrete(2), "b": gym.spaces.Box(-1, 1, (1,))}),
    ]
    for s in spaces:
        j = P.space_to_json(s)
        assert P.loads_strict(P.dumps_strict(j)) == j  # strict JSON, infinities as strings
        back = P.space_from_json(j)
        assert back == s and P.space_to_json(back) == j


def test_export_gives_a_native_sb3_zip_with_the_same_actions_and_imports_back(tmp_path):
    pol = agents.load_policy(COMMITTED)
    out = P.export_sb3_zip(COMMITTED, tmp_path / "ppo.zip")
    sb3 = PPO.load(out, device="cpu")  # our own file: trusted
    obs = np.random.default_rng(2).random((300, *pol.observation_space.shape), dtype=np.float32)
    obs[:, 1] = obs[:, 1] > 0.9  # the band channel is 0/1
    np.testing.assert_array_equal(
        sb3.predict(obs, deterministic=True)[0], pol.predict(obs, deterministic=True)[0]
    )
    (tmp_path / "ppo.json").write_text(COMMITTED.with_suffix(".json").read_text())
    back = P.import_sb3_zip(out, tmp_path / "back", trust=True)
    a, b = pol.module.state_dict(), agents.load_policy(back).module.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert agents.load_policy(back).meta["env"] == pol.meta["env"]


# ---------------------------------------------------------------------------------------------
# The loader's checks, table-driven.


def edit_json(fn):
    def apply(weights: bytes, text: bytes) -> tuple[bytes, bytes]:
        doc = json.loads(text)
        fn(doc)
        return weights, json.dumps(doc).encode()

    return apply


def edit_text(old: bytes, new: bytes):
    return lambda w, t: (w, t.replace(old, new, 1))


def consistent(tensors_fn=None, doc_fn=None):
    """Files written with matching hashes (``_write_model``) but wrong content: the checks
    behind the hashes."""

    def apply(weights: bytes, text: bytes) -> tuple[bytes, bytes]:
        from safetensors.torch import load as st_load

        tensors, doc = st_load(weights), json.loads(text)
        doc.pop("weights_sha256")
        if tensors_fn:
            tensors_fn(tensors)
        if doc_fn:
            doc_fn(doc)
        with tempfile.TemporaryDirectory() as d:
            path = P._write_model(Path(d) / "x", tensors, doc)
            return path.read_bytes(), path.with_suffix(".json").read_bytes()

    return apply


def _set(path: str, value):
    def fn(doc):
        *parents, leaf = path.split(".")
        node = doc
        for p in parents:
            node = node[p]
        node[leaf] = value

    return fn


W = "features_extractor.linear.0.weight"
BAD_FILES = [
    ("truncated weights", lambda w, t: (w[:-7], t), ["SHA-256"]),
    ("an edited weight byte", lambda w, t: (w[:-5] + bytes([w[-5] ^ 1]) + w[-4:], t), ["SHA-256"]),
    ("weights of another model", lambda w, t: (w + b" ", t), ["SHA-256", "another model"]),
    (
        "NaN in the JSON",
        edit_text(b'"log_std_init": -1.0', b'"log_std_init": NaN'),
        ["strict JSON"],
    ),
    ("a duplicate key", edit_text(b"{", b'{"format": 1, '), ["duplicate key", "format"]),
    ("JSON that is not an object", lambda w, t: (w, b"[1, 2]"), ["JSON object"]),
    ("not UTF-8", lambda w, t: (w, b"\xff\xfe{}"), ["UTF-8"]),
    ("another format", edit_json(_set("format", "pickle")), ["'format'"]),
    ("another format version", edit_json(_set("format_version", 2)), ["format_version"]),
    ("an unknown kind", edit_json(_set("policy.kind", "os:system")), ["unknown policy kind"]),
    ("an unhashable kind", edit_json(_set("policy.kind", ["x"])), ["unknown policy kind"]),
    ("an unknown top-level key", edit_json(_set("extra", 1)), ["unknown keys", "extra"]),
    ("a missing env", edit_json(lambda d: d.pop("env")), ["missing keys", "env"]),
    ("a bad hash", edit_json(_set("weights_sha256", "xyz")), ["weights_sha256"]),
    ("an edited kwarg", edit_json(_set("policy.kwargs.log_std_init", 0.0)), ["spec_sha256"]),
    ("an edited env", edit_json(_set("env.kwargs.ly", 8)), ["spec_sha256"]),
    ("an edited space", edit_json(_set("observation_space.high", 2.0)), ["spec_sha256"]),
    ("a bad space", edit_json(_set("observation_space.shape", [0])), ["positive integers"]),
    ("a bad dtype", edit_json(_set("action_space.dtype", "object")), ["dtype must be one of"]),
    (
        "a mis-shaped bound",
        edit_json(_set("action_space.low", [[0.0]])),
        ["nested list", "shape"],
    ),
    ("low above high", edit_json(_set("action_space.low", 2.0)), ["low must be <= high"]),
    (
        "a wrong tensor shape",
        consistent(lambda t: t.__setitem__(W, torch.zeros(8, 5))),
        ["tensor features_extractor.linear.0.weight", "needs"],
    ),
    (
        "a wrong tensor dtype",
        consistent(lambda t: t.__setitem__(W, t[W].double())),
        ["float64", "needs", "float32"],
    ),
    ("a missing tensor", consistent(lambda t: t.pop(W)), ["missing", W]),
    (
        "an extra tensor",
        consistent(lambda t: t.__setitem__("evil", torch.zeros(1))),
        ["unexpected", "evil"],
    ),
    (
        "a NaN weight",
        consistent(lambda t: t[W].__setitem__((0, 0), float("nan"))),
        ["non-finite"],
    ),
    (
        "an infinite weight",
        consistent(lambda t: t["log_std"].__setitem__(0, float("inf"))),
        ["non-finite"],
    ),
    (
        "an unknown activation",
        consistent(doc_fn=_set("policy.kwargs.activation_fn", "sigmoid")),
        ["activation_fn must be one of"],
    ),
    (
        "an unhashable activation",
        consistent(doc_fn=_set("policy.kwargs.activation_fn", {"a": 1})),
        ["activation_fn must be one of"],
    ),
    (
        "an unknown kwarg",
        consistent(doc_fn=_set("policy.kwargs.optimizer_class", "os.system")),
        ["unknown keys", "optimizer_class"],
    ),
    (
        "a huge network",
        consistent(doc_fn=_set("policy.kwargs.net_arch", [4096] * 16)),
        ["parameters"],
    ),
    (
        "a too wide layer",
        consistent(doc_fn=_set("policy.kwargs.net_arch", [10**9])),
        ["layer widths"],
    ),
    (
        "an unknown extractor",
        consistent(doc_fn=_set("policy.kwargs.features_extractor", "subprocess:run")),
        ["features_extractor must be one of"],
    ),
    (
        "a kwarg of the wrong type",
        consistent(doc_fn=_set("policy.kwargs.features_extractor_kwargs.channels", "abc")),
        ["channels"],
    ),
    (
        "a lattice the extractor does not know",
        consistent(doc_fn=_set("policy.kwargs.features_extractor_kwargs.lattice", "hex")),
        ["lattice must be one of"],
    ),
    (
        "an empty env id",
        consistent(doc_fn=_set("env.id", "")),
        ["env", "non-empty string"],
    ),
]


@pytest.mark.parametrize("name,edit,words", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_the_loader_refuses_bad_files(tmp_path, pristine, name, edit, words):
    weights, text = edit(pristine[0], pristine[1])
    path = write(tmp_path, weights, text)
    with pytest.raises(ValueError) as e:
        agents.load_policy(path)
    for w in words:
        assert w in str(e.value), (w, str(e.value))
    assert str(tmp_path) in str(e.value)  # names the file


@pytest.mark.parametrize(
    "call,words",
    [
        (lambda d: agents.load_policy(d / "missing.safetensors"), ["no such"]),
        (lambda d: agents.load_policy(d / "m.pt"), ["no such"]),
        (lambda d: agents.load_policy(d / "m.zip"), ["trust=True", "runs"]),
        (lambda d: agents.load_policy(d / "m.safetensors", device="nope"), ["device"]),
        (lambda d: agents.load_policy(d), ["no such"]),
    ],
    ids=["missing", "other suffix", "zip", "device", "a directory"],
)
def test_the_loader_refuses_bad_arguments(tmp_path, pristine, call, words):
    write(tmp_path, pristine[0], pristine[1])
    with pytest.raises(ValueError) as e:
        call(tmp_path)
    assert all(w in str(e.value) for w in words), str(e.value)


def test_predict_checks_the_observation_shape(tmp_path, pristine):
    pol = agents.load_policy(write(tmp_path, pristine[0], pristine[1]))
    for bad in (np.zeros((4, 4)), np.zeros((3, 2, 4, 5)), np.zeros((2, 2, 2, 4, 4))):
        with pytest.raises(ValueError, match=r"shape"):
            pol.predict(bad)


@pytest.mark.parametrize(
    "change,words",
    [
        (dict(state_dict={}), ["missing"]),
        (dict(kind="nope"), ["unknown policy kind"]),
        (
            dict(meta={"env": {"id": "X", "kwargs": {}}, "command": "/usr/bin/python x"}),
            ["python -m"],
        ),
        (
            dict(meta={"env": {"id": "X", "kwargs": {}}, "train": {"run": "/abs/run"}}),
            ["absolute path", "relative"],
        ),
        (dict(meta={"env": {"id": "X", "kwargs": {}}, "other": 1}), ["unknown keys", "other"]),
        (dict(meta={"env": {"id": "X", "kwargs": {}}, "notes": float("nan")}), ["strict JSON"]),
        (dict(observation_space=gym.spaces.MultiBinary(3)), ["Box, Discrete or Dict"]),
    ],
    ids=["state", "kind", "command", "absolute path", "meta key", "nan", "space"],
)
def test_save_policy_refuses_what_it_could_not_load(tmp_path, change, words):
    module = tiny_module()
    kw = dict(
        state_dict=module.state_dict(),
        kind="sb3_actor_critic",
        kwargs=KWARGS,
        observation_space=OBS,
        action_space=ACT,
        meta=META,
    )
    with pytest.raises(ValueError) as e:
        P.save_policy(tmp_path / "m", **(kw | change))
    assert all(w in str(e.value) for w in words), str(e.value)
    assert not list(tmp_path.iterdir())  # nothing written


def test_save_policy_is_atomic_and_leaves_no_temporary_files(tmp_path, pristine):
    module = tiny_module(seed=3)
    for _ in range(2):  # overwrite in place
        P.save_policy(
            tmp_path / "m", module.state_dict(), "sb3_actor_critic", KWARGS, OBS, ACT, META
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "m.safetensors"]


# ---------------------------------------------------------------------------------------------
# Property tests: random bytes, truncations and edits give a ValueError or the same policy.

# MODEL_SAFETY_EXAMPLES=2000 for a longer search.
PROPS = settings(
    max_examples=int(os.environ.get("MODEL_SAFETY_EXAMPLES", examples(60))),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


def loads_or_valueerror(weights: bytes, text: bytes, ref: np.ndarray) -> bool:
    """True if the files load (then with exactly the reference actions), False on ValueError;
    any other exception fails the test."""
    with tempfile.TemporaryDirectory() as d:
        path = write(Path(d), weights, text)
        try:
            pol = agents.load_policy(path)
        except ValueError:
            return False
    np.testing.assert_array_equal(pol.predict(observations())[0], ref)
    return True


@PROPS
@given(data=st.binary(max_size=4096), which=st.sampled_from(["weights", "json", "rehashed"]))
def test_random_bytes_are_a_valueerror(pristine, data, which):
    weights, text, ref = pristine
    if which == "weights":
        files = (data, text)
    elif which == "json":
        files = (weights, data)
    else:  # random weights with a JSON that names their hash
        files = (data, rehash(text, data))
    assert not loads_or_valueerror(*files, ref)


@PROPS
@given(
    cut=st.floats(0, 1, exclude_max=True), which=st.sampled_from(["weights", "json", "rehashed"])
)
def test_truncations_are_a_valueerror(pristine, cut, which):
    weights, text, ref = pristine
    if which == "json":
        files = (weights, text[: int(cut * len(text.rstrip()))])  # into the JSON itself
    else:
        w = weights[: int(cut * len(weights))]
        files = (w, rehash(text, w) if which == "rehashed" else text)
    assert not loads_or_valueerror(*files, ref)


@PROPS
@given(pos=st.floats(0, 1, exclude_max=True), byte=st.integers(0, 255), rehashed=st.booleans())
def test_edited_weight_bytes_are_a_valueerror_or_the_same_policy(pristine, pos, byte, rehashed):
    weights, text, ref = pristine
    header_end = 8 + int.from_bytes(weights[:8], "little")
    # Without the JSON's hash updated any edit is refused; with it, an edit of the header
    # (names, dtypes, shapes, offsets, metadata) must be refused or change nothing.
    i = int(pos * (header_end if rehashed else len(weights)))
    if weights[i] == byte:
        return
    w = weights[:i] + bytes([byte]) + weights[i + 1 :]
    assert not loads_or_valueerror(w, rehash(text, w) if rehashed else text, ref) or rehashed


JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=6,
)


def leaves(obj, path=()):
    if isinstance(obj, dict) and obj:
        for k, v in obj.items():
            yield from leaves(v, (*path, k))
    elif isinstance(obj, list) and obj:
        for i, v in enumerate(obj):
            yield from leaves(v, (*path, i))
    else:
        yield path


@PROPS
@given(data=st.data())
def test_edited_json_values_are_a_valueerror_or_the_same_policy(pristine, data):
    weights, text, ref = pristine
    doc = json.loads(text)
    paths = [p for p in leaves(doc) if p]
    path = data.draw(st.sampled_from(paths))
    value = data.draw(JSON_VALUES)
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    new = json.loads(json.dumps(doc))
    if loads_or_valueerror(weights, json.dumps(doc).encode(), ref):
        # it loaded: the behaviour-defining part is what the weights were saved with
        assert P.spec_sha256(new) == P.spec_sha256(json.loads(text))
        assert new["weights_sha256"] == json.loads(text)["weights_sha256"]


# ---------------------------------------------------------------------------------------------
# The committed models.


def test_committed_models_are_safe_files_with_repo_relative_provenance():
    models = sorted((ROOT / "agents" / "models").glob("ppo_*.safetensors"))
    assert [m.stem for m in models] == ["ppo_16x16", "ppo_32x32"]
    assert not list((ROOT / "agents" / "models").glob("*.zip"))  # export recreates them
    for m in models:
        text = m.with_suffix(".json").read_text()
        doc = P.loads_strict(text)
        assert doc["command"].startswith("python -m agents.train ")
        assert doc["train"]["args"]["hyperparams"] == "agents/hyperparams.yml"
        P.check_meta({k: v for k, v in doc.items() if k in P.META_KEYS})  # no absolute paths
        assert "/work/" not in text and "/home/" not in text and "/tmp/" not in text
        pol = agents.load_policy(m)
        assert pol.kind == "sb3_actor_critic" and pol.env["id"] == "ShearBand-v0"
