"""The envs' module layout and names: v0 and v1 side by side on shared bases, the old v0 names
kept as aliases, the env ids defined once (``shear_env.ids``)."""

from __future__ import annotations

import ast
import importlib
import inspect
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import shear_env
import shear_env.shear_band as old
from shear_env import _base, _vector, ids, v0, v1

ROOT = Path(__file__).resolve().parents[1]
# the modules that name an env by its id only through shear_env.ids
ID_USERS = ("__init__", "_base", "_vector", "v0", "v1", "shear_band", "params", "sb3", "policies")


def test_the_ids_are_the_registered_ones_and_the_old_name_is_v0s():
    assert (ids.ENV_ID_V0, ids.ENV_ID_V1) == ("ShearBand-v0", "ShearBand-v1")
    assert shear_env.ENV_ID == shear_env.ENV_ID_V0 == old.ENV_ID == v0.ENV_ID == ids.ENV_ID_V0
    assert shear_env.ENV_ID_V1 == v1.ENV_ID_V1 == ids.ENV_ID_V1
    for env_id in (ids.ENV_ID_V0, ids.ENV_ID_V1):
        assert env_id in gym.registry


@pytest.mark.parametrize(
    "old_name, new",
    [
        ("ShearBandEnv", v0.ShearBandV0Env),
        ("ShearBandVectorEnv", v0.ShearBandV0VectorEnv),
        ("EpisodeEndGuard", v0.EpisodeEndGuard),
        ("MAX_EPISODE_STEPS", v0.MAX_EPISODE_STEPS),
        ("LargeEnvWarning", _base.LargeEnvWarning),
    ],
)
def test_the_old_names_are_the_new_objects(old_name, new):
    assert getattr(shear_env, old_name) is new
    assert getattr(old, old_name) is new


def test_every_public_name_imports():
    for mod in (shear_env, old):
        for name in mod.__all__:
            assert getattr(mod, name) is not None, (mod.__name__, name)


@pytest.mark.parametrize(
    "env_id, single, vector",
    [
        (ids.ENV_ID_V0, v0.ShearBandV0Env, v0.ShearBandV0VectorEnv),
        (ids.ENV_ID_V1, v1.ShearBandV1Env, v1.ShearBandV1VectorEnv),
    ],
)
def test_each_id_is_registered_with_its_versions_module(env_id, single, vector):
    spec = gym.spec(env_id)
    assert spec.entry_point == f"{single.__module__}:{single.__name__}"
    assert spec.vector_entry_point == f"{vector.__module__}:{vector.__name__}"
    for target in (spec.entry_point, spec.vector_entry_point):
        module, name = target.split(":")
        assert getattr(importlib.import_module(module), name) is (
            single if target == spec.entry_point else vector
        )
    assert issubclass(single, _base._SingleEnv) and issubclass(vector, _vector._NativeVectorEnv)


@pytest.mark.parametrize(
    "cls",
    [v0.ShearBandV0Env, v0.ShearBandV0VectorEnv, v1.ShearBandV1Env, v1.ShearBandV1VectorEnv],
)
def test_no_version_borrows_a_method_by_assignment(cls):
    """Every function in a version's class body is defined there (shared ones are inherited)."""
    for name, value in vars(cls).items():
        fn = value.fget if isinstance(value, property) else value
        if inspect.isfunction(fn):
            assert fn.__qualname__ == f"{cls.__name__}.{name}", (cls.__name__, name)


def test_the_single_envs_share_their_rendering_and_pickling():
    for name in ("_info", "render", "_render_human", "close", "__getstate__"):
        assert getattr(v0.ShearBandV0Env, name) is getattr(_base._SingleEnv, name)
        assert getattr(v1.ShearBandV1Env, name) is getattr(_base._SingleEnv, name)


def _imports(module: str) -> set[str]:
    tree = ast.parse((ROOT / "shear_env" / f"{module}.py").read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            out.add("." * node.level + (node.module or ""))
    return out


def test_v0_and_v1_import_the_bases_not_each_other():
    assert not {".v1", ".shear_band"} & _imports("v0")
    assert not {".v0", ".shear_band"} & _imports("v1")
    assert {"._base", "._vector"} <= _imports("v0") & _imports("v1")
    assert not {".v0", ".v1", ".shear_band"} & (_imports("_base") | _imports("_vector"))


@pytest.mark.parametrize("module", ID_USERS)
def test_no_module_retypes_an_env_id(module):
    tree = ast.parse((ROOT / "shear_env" / f"{module}.py").read_text())
    retyped = [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and node.value in (ids.ENV_ID_V0, ids.ENV_ID_V1)
    ]
    assert retyped == []


def test_an_env_pickled_under_the_old_name_continues_its_episode():
    env = old.ShearBandEnv(lx=6, ly=5)
    env.reset(seed=3)
    env.step(env.noop_action)
    clone = pickle.loads(pickle.dumps(env))
    assert type(clone) is v0.ShearBandV0Env
    a, b = env.step(np.array([0.3, -0.2])), clone.step(np.array([0.3, -0.2]))
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1] == b[1]


@pytest.mark.parametrize("cls", [v0.ShearBandV0VectorEnv, v1.ShearBandV1VectorEnv])
def test_the_large_env_warning_names_the_callers_line(cls, monkeypatch):
    monkeypatch.setattr(_base, "LARGE_ENV_BYTES", 1)  # so that any env is "large"
    with pytest.warns(_base.LargeEnvWarning) as w:
        cls(2, lx=4, ly=4, parallel=False)
    assert w[0].filename == __file__
