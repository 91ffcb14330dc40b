"""Model files that never run code: the policy's tensors in safetensors, everything else in JSON.

A model is two files with one stem:

- ``NAME.safetensors``: the policy's ``state_dict`` as tensors (the safetensors format holds
  raw arrays and a JSON header, nothing executable); its header metadata carries
  ``{"format": "shearband-policy", "format_version": "1", "spec_sha256": ...}``.
- ``NAME.json``: strict JSON (no ``NaN``/``Infinity``, no duplicate keys) with ``"format":
  "shearband-policy"``, ``"format_version": 1``, ``"policy": {"kind", "kwargs"}``,
  ``"observation_space"`` and ``"action_space"`` (``Box``: ``shape``, ``dtype``, ``low``,
  ``high``, a number or a nested list, ``"inf"``/``"-inf"`` for infinite bounds; ``Discrete``:
  ``n``, ``start``; ``Dict`` of those), ``"env": {"id", "kwargs", "max_episode_steps"?}``,
  ``"weights_sha256"`` (of ``NAME.safetensors``), and the free-form provenance
  ``"hyperparams"``, ``"command"`` (``python -m agents.train ...``), ``"version"``,
  ``"train"`` and ``"notes"``.

``load_policy`` validates everything before it builds anything: the JSON's schema, the
weights' SHA-256 against the JSON, the JSON's behaviour-defining part (format, policy, spaces,
env) against the hash in the weights' header, the tensor names, shapes and dtypes against the
module rebuilt from ``kind`` + ``kwargs`` + spaces (first on torch's ``meta`` device, so a
file cannot make it allocate more than ``MAX_PARAMETERS`` parameters), and that every value is
finite. Any failure is a ``ValueError`` naming the file and what is wrong. The module is
rebuilt by a function of ``KINDS``, a fixed registry: nothing a file says is imported; its
tensors are then allocated empty and filled from the file (the initialisers never run).

The counts a file sets are capped as its size is, so that no file makes a command run for
ever: ``env.max_episode_steps`` and ShearBand-v1's ``env.kwargs.budget`` at
``MAX_EPISODE_STEPS``; an ``sb3_actor_critic`` model's ``hyperparams`` (what ``export`` gives
PPO) pass ``SB3_HYPERPARAM_CHECKS``, the checks of ``agents.train`` (``n_steps`` up to
``MAX_N_STEPS``, ``gamma`` in (0, 1], ...). Strict JSON (``loads_strict``) refuses ``NaN``,
``Infinity``, numbers beyond a double (``1e400``) and duplicate keys, naming the key path
(``not strict JSON at policy.kwargs.log_std_init: ...``). ``LoadedPolicy.predict`` refuses an
observation of the wrong shape, not real numbers, or outside its Box (``NaN``, ``inf``, out of
bounds), naming the entry (``observation['state']``); ``load_policy`` refuses a device this
machine does not have.

Stable-Baselines3's own ``.zip`` files are pickles: loading one runs whatever code its
``:serialized:`` entries name. ``load_policy(..., trust=True)`` (``--trust-pickle`` on the
command lines) loads them through SB3's ``PPO.load`` for files you trust; the commands

    python -m agents.policy_io export NAME.safetensors OUT.zip     # for SB3 users
    python -m agents.policy_io import IN.zip NAME --trust-pickle   # runs IN.zip's pickles
    python -m agents.policy_io check NAME.safetensors              # validate, print a summary

convert between the two. Their outputs are checked before the work (``shear_env.checks``): an
existing file is kept unless ``--force``, an input (the model, ``IN.json``) never is, and a
folder that takes no file is one line ``agents.policy_io export: error: cannot write OUT.zip:
...`` with exit status 2; the zip is written atomically (a failed write keeps the old file).
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import importlib
import json
import math
import os
import platform
import shlex
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from core.ensemble.storage import atomic_write_bytes
from core.strict_json import dumps_strict, json_safe

FORMAT = "shearband-policy"
FORMAT_VERSION = 1
SUFFIX = ".safetensors"
# The module builders, ``kind -> "module:function"``, resolved lazily; the only code a model
# file can select. Each is ``build(kwargs, observation_space, action_space) -> nn.Module`` with
# SB3's ``predict(observation, state=None, episode_start=None, deterministic=True)``; it
# validates ``kwargs`` (a ValueError for anything it cannot build).
KINDS = {
    "sb3_actor_critic": "agents.policy_io:build_sb3_actor_critic",
    "cleanrl_ppo": "agents.ppo:build_policy",
}
# Names a file may use for classes (SB3's policy_kwargs hold classes).
ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
EXTRACTORS = {"lattice_cnn": "agents.features:LatticeCNN"}

MAX_JSON_BYTES = 16 << 20
MAX_WEIGHTS_BYTES = 512 << 20
MAX_PARAMETERS = 50_000_000
MAX_OBS_ELEMENTS = 1 << 22
# The counts a model file sets are capped as its size is, so that no file can make a command
# that uses them (agents.evaluate, policy_io export) run for ever or allocate without bound:
# steps per episode (env.max_episode_steps, ShearBand-v1's env.kwargs.budget) ...
MAX_EPISODE_STEPS = 100_000
# ... and the counts of the PPO hyperparameters (also agents.train's caps).
MAX_N_STEPS = 1 << 20
MAX_BATCH_SIZE = 1 << 24
MAX_N_EPOCHS = 10_000
MAX_N_ENVS = 4096
MAX_TIMESTEPS = 1 << 40
DTYPES = ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8", "bool")
SPEC_KEYS = ("format", "format_version", "policy", "observation_space", "action_space", "env")
REQUIRED_KEYS = (*SPEC_KEYS, "weights_sha256")
META_KEYS = ("env", "hyperparams", "command", "version", "train", "notes")
ROOT = Path(__file__).resolve().parents[1]

ZIP_REFUSED = (
    "is a Stable-Baselines3 zip: loading it unpickles its ':serialized:' entries, which runs "
    "whatever code they name. Pass trust=True (--trust-pickle on the command line) only for a "
    "file you trust, or convert it once with `python -m agents.policy_io import IN.zip NAME "
    "--trust-pickle` and load NAME.safetensors"
)


# ---------------------------------------------------------------------------------------------
# Strict JSON.


class _Refused:
    """A value strict JSON refuses, left in place by the parser so that ``_first_refused``
    can name the field it was found at."""

    __slots__ = ("why",)

    def __init__(self, why: str) -> None:
        self.why = why


def _reject_constant(name: str) -> _Refused:
    return _Refused(f"{name} (numbers must be finite; use null for a missing number)")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any] | _Refused:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            return _Refused(f"duplicate key {k!r}")
        out[k] = v
    return out


def _big_int(text: str) -> int | _Refused:
    try:
        return int(text)
    except ValueError:  # beyond Python's digit limit for int(str)
        return _Refused(
            f"an integer of {len(text)} digits (at most {sys.get_int_max_str_digits()})"
        )


def key_path(path: tuple) -> str:
    """``("a", "b", 1)`` -> ``"a.b[1]"``: where a value sits in a JSON document."""
    out = ""
    for k in path:
        if isinstance(k, int):
            out += f"[{k}]"
        else:
            out += ("." if out else "") + (k if k.isidentifier() else repr(k))
    return out or "the top level"


def _first_refused(doc: Any) -> tuple[str, str] | None:
    """``(key path, why)`` of the first value strict JSON refuses, in document order: a
    ``_Refused`` marker or a float that overflowed to infinity (``1e400``)."""
    stack: list[tuple[tuple, Any]] = [((), doc)]
    while stack:
        path, v = stack.pop()
        if isinstance(v, _Refused):
            return key_path(path), v.why
        if isinstance(v, float) and not math.isfinite(v):
            return key_path(path), (
                f"a number beyond the range of a double (it reads as {v}); numbers must be finite"
            )
        if isinstance(v, dict):
            stack.extend(((*path, k), x) for k, x in reversed(v.items()))
        elif isinstance(v, list):
            stack.extend(((*path, i), x) for i, x in reversed(list(enumerate(v))))
    return None


def loads_strict(text: str | bytes) -> Any:
    """``json.loads`` of UTF-8 text that refuses ``NaN``/``Infinity``, numbers beyond the
    range of a double (``1e400``) and duplicate keys: a ValueError naming the field's key path
    (``not strict JSON at policy.kwargs.log_std_init: ...``)."""
    try:
        if isinstance(text, bytes | bytearray):
            text = bytes(text).decode("utf-8")
        doc = json.loads(
            text,
            parse_constant=_reject_constant,
            parse_int=_big_int,
            object_pairs_hook=_no_duplicates,
        )
    except RecursionError:
        raise ValueError("JSON nested too deeply") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"not UTF-8 text: {e}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"not valid JSON: {e}") from None
    bad = _first_refused(doc)
    if bad is not None:
        raise ValueError(f"not strict JSON at {bad[0]}: {bad[1]}")
    return doc


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def spec_sha256(doc: Mapping[str, Any]) -> str:
    """The hash of a model JSON's behaviour-defining part (``SPEC_KEYS``)."""
    return _sha256(_canonical({k: doc[k] for k in SPEC_KEYS}))


# ---------------------------------------------------------------------------------------------
# Spaces as JSON.


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _named(v: Any, table: Mapping[str, Any]) -> bool:
    """Whether ``v`` is a name in ``table`` (a file's value may be any JSON, even unhashable)."""
    return isinstance(v, str) and v in table


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _bound_to_json(a: np.ndarray) -> Any:
    def one(x: Any) -> Any:
        if isinstance(x, float) and math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return x

    flat = a.ravel()
    if flat.size and np.all(flat == flat[0]):
        return one(flat[0].item())

    def nest(x: Any) -> Any:
        return [nest(v) for v in x] if isinstance(x, list) else one(x)

    return nest(a.tolist())


def space_to_json(space: gym.Space) -> dict[str, Any]:
    """A ``Box``, ``Discrete`` or ``Dict`` (of those) as JSON; a ValueError for other spaces."""
    if isinstance(space, gym.spaces.Box):
        if space.dtype.name not in DTYPES:
            raise ValueError(f"Box dtype must be one of {DTYPES}, got {space.dtype}")
        return {
            "type": "Box",
            "shape": [int(n) for n in space.shape],
            "dtype": space.dtype.name,
            "low": _bound_to_json(space.low),
            "high": _bound_to_json(space.high),
        }
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Dict):
        out = {}
        for k, v in space.spaces.items():
            if isinstance(v, gym.spaces.Dict):
                raise ValueError("a Dict space's entries must be Box or Discrete, not Dict")
            out[k] = space_to_json(v)
        return {"type": "Dict", "spaces": out}
    raise ValueError(f"spaces must be Box, Discrete or Dict, got {type(space).__name__}")


def _exact_keys(d: Any, required: tuple[str, ...], where: str, optional: tuple = ()) -> None:
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be a JSON object, got {type(d).__name__}")
    missing = [k for k in required if k not in d]
    unknown = sorted(set(d) - set(required) - set(optional), key=str)
    if missing or unknown:
        raise ValueError(
            f"{where}: "
            + "; ".join(
                ([f"missing keys {missing}"] if missing else [])
                + ([f"unknown keys {unknown}"] if unknown else [])
            )
            + (f"; required {list(required)}" if required else "")
            + (f"; optional {list(optional)}" if optional else "")
        )


def _bound_from_json(v: Any, shape: tuple[int, ...], dtype: np.dtype, where: str) -> np.ndarray:
    floating = np.issubdtype(dtype, np.floating)

    def leaf(x: Any) -> float | int:
        if floating and x in ("inf", "-inf"):
            return float(x)
        if floating and _is_number(x) and math.isfinite(x):
            return float(x)
        if not floating and _is_int(x) and dtype != np.bool_:
            info = np.iinfo(dtype)
            if info.min <= x <= info.max:
                return x
        if dtype == np.bool_ and _is_int(x) and x in (0, 1):
            return x
        raise ValueError(
            f"{where}: bounds of a {dtype} Box must be "
            + ("numbers or 'inf'/'-inf'" if floating else f"integers in the range of {dtype}")
            + f", got {x!r}"
        )

    if not isinstance(v, list):
        return np.full(shape, leaf(v), dtype=np.float64 if floating else np.int64)
    flat: list = []

    def walk(x: Any, depth: int) -> None:
        if depth == len(shape):
            flat.append(leaf(x))
            return
        if not isinstance(x, list) or len(x) != shape[depth]:
            raise ValueError(f"{where}: a nested list must have the Box's shape {list(shape)}")
        for y in x:
            walk(y, depth + 1)

    walk(v, 0)
    return np.asarray(flat, dtype=np.float64 if floating else np.int64).reshape(shape)


def space_from_json(d: Any, where: str = "space", nested: bool = False) -> gym.Space:
    """The inverse of ``space_to_json``, validating every field (ValueError)."""
    if not isinstance(d, dict) or "type" not in d:
        raise ValueError(f"{where} must be an object with a 'type' (Box, Discrete or Dict)")
    kind = d["type"]
    if kind == "Box":
        _exact_keys(d, ("type", "shape", "dtype", "low", "high"), where)
        shape = d["shape"]
        if (
            not isinstance(shape, list)
            or not 1 <= len(shape) <= 8
            or not all(_is_int(n) and n >= 1 for n in shape)
            or math.prod(shape) > MAX_OBS_ELEMENTS
        ):
            raise ValueError(
                f"{where}.shape must be a list of 1 to 8 positive integers with at most "
                f"{MAX_OBS_ELEMENTS} elements in all, got {shape!r}"
            )
        if d["dtype"] not in DTYPES:
            raise ValueError(f"{where}.dtype must be one of {DTYPES}, got {d['dtype']!r}")
        dtype = np.dtype(d["dtype"])
        shape = tuple(shape)
        low = _bound_from_json(d["low"], shape, dtype, f"{where}.low")
        high = _bound_from_json(d["high"], shape, dtype, f"{where}.high")
        if not np.all(low <= high):
            raise ValueError(f"{where}: low must be <= high everywhere")
        with np.errstate(over="ignore", invalid="ignore"):
            cast = [b.astype(dtype) for b in (low, high)]
        if any(
            not np.array_equal(np.isfinite(b), np.isfinite(c))
            for b, c in zip((low, high), cast, strict=True)
        ):
            raise ValueError(f"{where}: a finite bound does not fit in {dtype}")
        try:
            return gym.spaces.Box(cast[0], cast[1], shape, dtype)
        except (ValueError, TypeError, OverflowError) as e:
            raise ValueError(f"{where}: not a valid Box: {e}") from None
    if kind == "Discrete":
        _exact_keys(d, ("type", "n", "start"), where)
        n, start = d["n"], d["start"]
        if not (_is_int(n) and 1 <= n <= 2**31 and _is_int(start) and abs(start) <= 2**31):
            raise ValueError(f"{where}: n must be a positive integer and start an integer")
        return gym.spaces.Discrete(n, start=start)
    if kind == "Dict" and not nested:
        _exact_keys(d, ("type", "spaces"), where)
        spaces = d["spaces"]
        if not isinstance(spaces, dict) or not spaces:
            raise ValueError(f"{where}.spaces must be a non-empty object of Box/Discrete spaces")
        return gym.spaces.Dict(
            {k: space_from_json(v, f"{where}.spaces.{k}", nested=True) for k, v in spaces.items()}
        )
    allowed = "Box or Discrete" if nested else "Box, Discrete or Dict"
    raise ValueError(f"{where}.type must be {allowed}, got {kind!r}")


# ---------------------------------------------------------------------------------------------
# The model JSON.


def _check_count(v: Any, where: str, cap: int, what: str = "a positive integer") -> None:
    if not (_is_int(v) and 1 <= v <= cap):
        raise ValueError(f"{where} must be {what} <= {cap}, got {v!r}")


def _check_env(env: Any, where: str) -> None:
    _exact_keys(env, ("id", "kwargs"), where, optional=("max_episode_steps",))
    if not isinstance(env["id"], str) or not env["id"]:
        raise ValueError(f"{where}.id must be a non-empty string (a Gymnasium id)")
    if not isinstance(env["kwargs"], dict):
        raise ValueError(f"{where}.kwargs must be an object of the env's keyword arguments")
    steps = env.get("max_episode_steps")
    if steps is not None:
        _check_count(steps, f"{where}.max_episode_steps", MAX_EPISODE_STEPS)
    budget = env["kwargs"].get("budget")
    if budget is not None:  # ShearBand-v1's steps per episode
        _check_count(budget, f"{where}.kwargs.budget", MAX_EPISODE_STEPS)


def _real(v: Any) -> bool:
    return _is_number(v) and math.isfinite(v)


def _schedule_ok(v: Any, ok: Callable[[float], bool]) -> bool:
    """A value or an RL Zoo schedule ``lin_X`` whose ``X`` passes ``ok``."""
    if isinstance(v, str) and v.startswith("lin_"):
        try:
            x = float(v[4:])
        except ValueError:
            return False
        return math.isfinite(x) and ok(x)
    return _real(v) and ok(v)


def _count(cap: int, low: int = 1) -> tuple[Callable[[Any], bool], str]:
    what = f"a positive integer <= {cap}" if low == 1 else f"an integer >= {low} and <= {cap}"
    return (lambda v: _is_int(v) and low <= v <= cap), what


# Stable-Baselines3's PPO hyperparameters (and agents.train's own counts) as a model records
# them: key -> (check, what is allowed). agents.train checks its hyperparameters with these,
# and a model file's ``hyperparams`` (sb3_actor_critic models: ``policy_io export`` copies them
# into PPO) are checked with them when it is loaded.
SB3_HYPERPARAM_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "n_timesteps": _count(MAX_TIMESTEPS),
    "n_envs": (lambda v: _is_int(v) and 1 <= v <= MAX_N_ENVS, f"an integer in 1 ... {MAX_N_ENVS}"),
    "max_episode_steps": (
        lambda v: v is None or (_is_int(v) and 1 <= v <= MAX_EPISODE_STEPS),
        f"null or an integer in 1 ... {MAX_EPISODE_STEPS}",
    ),
    "learning_rate": (lambda v: _schedule_ok(v, lambda x: x > 0), "a number > 0 or lin_X, X > 0"),
    "n_steps": _count(MAX_N_STEPS),
    "batch_size": _count(MAX_BATCH_SIZE, 2),
    "n_epochs": _count(MAX_N_EPOCHS),
    "gamma": (lambda v: _real(v) and 0 < v <= 1, "a number in (0, 1]"),
    "gae_lambda": (lambda v: _real(v) and 0 <= v <= 1, "a number in [0, 1]"),
    "clip_range": (lambda v: _schedule_ok(v, lambda x: x > 0), "a number > 0 or lin_X, X > 0"),
    "clip_range_vf": (
        lambda v: v is None or _schedule_ok(v, lambda x: x > 0),
        "null, a number > 0 or lin_X with X > 0",
    ),
    "normalize_advantage": (lambda v: isinstance(v, bool), "true or false"),
    "ent_coef": (lambda v: _real(v) and v >= 0, "a number >= 0"),
    "vf_coef": (lambda v: _real(v) and v >= 0, "a number >= 0"),
    "max_grad_norm": (lambda v: _real(v) and v > 0, "a number > 0"),
    "target_kl": (lambda v: v is None or (_real(v) and v > 0), "null or a number > 0"),
}


def check_sb3_hyperparams(hp: Any, where: str = "hyperparams") -> None:
    """The keys of ``hp`` that ``SB3_HYPERPARAM_CHECKS`` knows hold allowed values (a
    ValueError naming the key, the value and what is allowed); other keys are provenance."""
    if not isinstance(hp, dict):
        raise ValueError(f"'{where}' must be an object")
    for key, (ok, what) in SB3_HYPERPARAM_CHECKS.items():
        if key in hp and not ok(hp[key]):
            raise ValueError(f"{where}.{key} must be {what}, got {hp[key]!r}")


def validate_doc(doc: Any) -> dict[str, Any]:
    """Check a model JSON's schema (ValueError); returns it."""
    _exact_keys(doc, REQUIRED_KEYS, "the model JSON", optional=META_KEYS[1:])
    if doc["format"] != FORMAT:
        raise ValueError(f"'format' must be {FORMAT!r}, got {doc['format']!r}")
    if doc["format_version"] != FORMAT_VERSION or not _is_int(doc["format_version"]):
        raise ValueError(
            f"'format_version' must be {FORMAT_VERSION} (the only version this code reads), "
            f"got {doc['format_version']!r}"
        )
    pol = doc["policy"]
    _exact_keys(pol, ("kind", "kwargs"), "'policy'")
    if not _named(pol["kind"], KINDS):
        raise ValueError(f"unknown policy kind {pol['kind']!r}; known kinds: {sorted(KINDS)}")
    if not isinstance(pol["kwargs"], dict):
        raise ValueError("'policy.kwargs' must be an object")
    space_from_json(doc["observation_space"], "'observation_space'")
    space_from_json(doc["action_space"], "'action_space'")
    _check_env(doc["env"], "'env'")
    h = doc["weights_sha256"]
    if not (isinstance(h, str) and len(h) == 64 and all(c in "0123456789abcdef" for c in h)):
        raise ValueError("'weights_sha256' must be 64 lowercase hex digits")
    if "command" in doc and doc["command"] is not None and not isinstance(doc["command"], str):
        raise ValueError("'command' must be a string or null")
    if "hyperparams" in doc and not isinstance(doc["hyperparams"], dict):
        raise ValueError("'hyperparams' must be an object")
    if pol["kind"] == "sb3_actor_critic" and "hyperparams" in doc:
        check_sb3_hyperparams(doc["hyperparams"])
    return doc


def _read_bytes(path: Path, limit: int, what: str) -> bytes:
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise ValueError(f"{path}: no such {what}") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read the {what}: {e}") from None
    if not path.is_file():
        raise ValueError(f"{path}: the {what} is not a regular file")
    if size > limit:
        raise ValueError(f"{path}: the {what} has {size} bytes, more than the limit {limit}")
    return path.read_bytes()


def read_model_json(path: str | Path) -> dict[str, Any]:
    """A model's JSON, parsed strictly and schema-checked (ValueError naming the file)."""
    p = Path(path)
    data = _read_bytes(p, MAX_JSON_BYTES, "model JSON")
    try:
        return validate_doc(loads_strict(data))
    except ValueError as e:
        raise ValueError(f"{p}: {e}") from None


def model_paths(path: str | Path) -> tuple[Path, Path]:
    """``(NAME.safetensors, NAME.json)`` from either file's path, or the bare stem."""
    p = Path(path)
    if p.suffix in (SUFFIX, ".json"):
        p = p.with_suffix("")
    elif p.suffix == ".zip":
        raise ValueError(f"{p} {ZIP_REFUSED}")
    return p.with_name(p.name + SUFFIX), p.with_name(p.name + ".json")


# ---------------------------------------------------------------------------------------------
# Building modules.


def _resolve(spec: str) -> Any:
    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)


def _builder(kind: str) -> Callable[..., nn.Module]:
    if not _named(kind, KINDS):
        raise ValueError(f"unknown policy kind {kind!r}; known kinds: {sorted(KINDS)}")
    try:
        return _resolve(KINDS[kind])
    except (ImportError, AttributeError) as e:
        raise ValueError(f"the builder of kind {kind!r} ({KINDS[kind]}) is unavailable: {e}") from e


def _build(kind: str, kwargs: dict, obs: gym.Space, act: gym.Space, meta: bool) -> nn.Module:
    build = _builder(kind)
    try:
        if meta:
            with torch.device("meta"):
                module = build(copy.deepcopy(kwargs), obs, act)
        else:
            module = build(copy.deepcopy(kwargs), obs, act)
    except NotImplementedError:
        if meta:  # an op torch's meta device lacks: the caller builds on the CPU instead
            raise
        raise ValueError(
            f"cannot build a {kind!r} policy: an operation is not implemented"
        ) from None
    except ValueError as e:
        raise ValueError(f"cannot build a {kind!r} policy: {e}") from None
    except (TypeError, KeyError, IndexError, RuntimeError, AssertionError, OverflowError) as e:
        raise ValueError(f"cannot build a {kind!r} policy from its kwargs: {e!r}") from None
    if not isinstance(module, nn.Module) or not callable(getattr(module, "predict", None)):
        raise ValueError(f"the {kind!r} builder did not return a module with predict()")
    return module


def check_buildable(
    kind: str, kwargs: dict[str, Any], observation_space: gym.Space, action_space: gym.Space
) -> int:
    """Build the policy on torch's meta device (no memory, no weights): a ValueError for
    anything its builder refuses or more than ``MAX_PARAMETERS``; returns its size."""
    try:
        skeleton = _build(kind, kwargs, observation_space, action_space, meta=True)
    except NotImplementedError:
        skeleton = _build(kind, kwargs, observation_space, action_space, meta=False)
    n = sum(math.prod(shape) for shape, _ in _stored_spec(skeleton)[1].values())
    if n > MAX_PARAMETERS:
        raise ValueError(f"the policy would have {n} parameters (> {MAX_PARAMETERS})")
    return n


def canonical_names(module: nn.Module) -> dict[str, str]:
    """``state_dict key -> the key stored in a file``: tensors shared by several entries (SB3's
    policy shares its features extractor under three names) are stored once, under the first."""
    first: dict[int, str] = {}
    out = {}
    for k, v in module.state_dict(keep_vars=True).items():
        out[k] = first.setdefault(id(v), k)
    return out


def _stored_spec(module: nn.Module) -> tuple[dict[str, str], dict[str, tuple]]:
    names = canonical_names(module)
    sd = module.state_dict(keep_vars=True)
    spec = {k: (tuple(sd[k].shape), sd[k].dtype) for k in set(names.values())}
    return names, spec


def _check_tensors(tensors: Mapping[str, torch.Tensor], spec: dict[str, tuple], where: str) -> None:
    missing, unknown = sorted(set(spec) - set(tensors)), sorted(set(tensors) - set(spec))
    if missing or unknown:
        raise ValueError(
            f"{where}: the tensors do not match the rebuilt policy"
            + (f"; missing {missing[:8]}" if missing else "")
            + (f"; unexpected {unknown[:8]}" if unknown else "")
        )
    for k, (shape, dtype) in spec.items():
        t = tensors[k]
        if not isinstance(t, torch.Tensor):
            raise ValueError(f"{where}: {k} is not a tensor")
        if tuple(t.shape) != shape or t.dtype != dtype:
            raise ValueError(
                f"{where}: tensor {k} is {str(t.dtype).removeprefix('torch.')}"
                f"{list(t.shape)}, the rebuilt policy needs "
                f"{str(dtype).removeprefix('torch.')}{list(shape)}"
            )
        if (t.is_floating_point() or t.is_complex()) and not bool(torch.isfinite(t).all()):
            raise ValueError(f"{where}: tensor {k} has non-finite values")


# ---------------------------------------------------------------------------------------------
# The loaded policy.


def _bounds_text(space: gym.spaces.Box) -> str:
    lo, hi = space.low.ravel(), space.high.ravel()
    if lo.size and np.all(lo == lo[0]) and np.all(hi == hi[0]):
        return f"[{lo[0].item()}, {hi[0].item()}]"
    return "[low, high] of the space"


def _check_obs(obs: Any, space: gym.Space, where: str = "observation") -> int | None:
    """The batch size of ``obs`` (``None`` for a single observation), or a ValueError naming
    the observation (``observation['state']`` for a Dict entry) and what is allowed: the
    space's shape (or a batch of it), real numbers, and for a Box finite values within its
    bounds."""
    if isinstance(space, gym.spaces.Dict):
        if not isinstance(obs, Mapping) or set(obs) != set(space.spaces):
            raise ValueError(f"{where} must be a dict with the keys {sorted(space.spaces)}")
        sizes = {_check_obs(obs[k], s, f"{where}[{k!r}]") for k, s in space.spaces.items()}
        if len(sizes) != 1:
            raise ValueError(f"{where}: the entries disagree on the batch size {sorted(sizes)}")
        return sizes.pop()
    shape = np.shape(obs)
    want = space.shape
    if shape == want:
        batch = None
    elif len(shape) == len(want) + 1 and shape[1:] == want:
        batch = shape[0]
    else:
        raise ValueError(
            f"{where} has shape {shape}; the policy needs {want} or a batch (n, *{want})"
        )
    if isinstance(space, gym.spaces.Box):
        try:
            arr = np.asarray(obs)
        except (TypeError, ValueError, RuntimeError):
            arr = np.asarray(None)
        allowed = f"finite numbers in {_bounds_text(space)} ({space})"
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"{where} must be real numbers, {allowed}; got dtype {arr.dtype}")
        if arr.dtype.kind == "f":
            finite = np.isfinite(arr)
            if not finite.all():
                i = np.unravel_index(int(np.argmin(finite)), arr.shape)
                v = "NaN" if math.isnan(arr[i]) else arr[i].item()
                raise ValueError(
                    f"{where} must be {allowed}; found {v} at index {tuple(map(int, i))}"
                )
        inside = (arr >= space.low) & (arr <= space.high)
        if not inside.all():
            i = np.unravel_index(int(np.argmin(inside)), arr.shape)
            raise ValueError(
                f"{where} must be {allowed}; found {arr[i].item()} outside it at index "
                f"{tuple(map(int, i))}"
            )
    return batch


class LoadedPolicy:
    """A policy loaded by ``load_policy``: SB3's ``predict`` plus its spaces and metadata.

    Attributes:
        module: the torch module (for ``sb3_actor_critic``, SB3's ``ActorCriticPolicy``).
        kind: the registry kind it was built by (``"sb3_zip"`` for a trusted SB3 zip).
        observation_space, action_space: the spaces it was built for.
        meta: the model JSON (a dict; for a trusted zip, what could be read beside it).
        path: the file it was loaded from.
    """

    def __init__(
        self,
        module: nn.Module,
        kind: str,
        observation_space: gym.Space,
        action_space: gym.Space,
        meta: dict[str, Any],
        path: Path,
    ) -> None:
        self.module, self.kind, self.meta, self.path = module, kind, meta, path
        self.observation_space, self.action_space = observation_space, action_space

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3's ``predict``: ``(actions, state)`` for one observation or a batch."""
        _check_obs(observation, self.observation_space)
        with torch.no_grad():
            return self.module.predict(observation, state, episode_start, deterministic)

    def __call__(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The batch-policy interface of ``agents.baselines``: deterministic actions."""
        return self.predict(obs, deterministic=True)[0]

    @property
    def env(self) -> dict[str, Any]:
        """``{"id", "kwargs", "max_episode_steps"?}`` it was trained on (``{}`` if unknown)."""
        return self.meta.get("env", {})

    def __repr__(self) -> str:
        return f"LoadedPolicy({self.kind!r}, {str(self.path)!r})"


def check_device(device: Any) -> torch.device:
    """``device`` as a ``torch.device`` this machine has (``cpu``, an existing ``cuda:N``,
    ``mps`` where available), else a ValueError saying what is available."""
    try:
        d = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(
            f"device must be a torch device such as 'cpu' or 'cuda:0', got {device!r}"
        ) from None
    if d.type == "cpu":
        return d
    if d.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0:
            raise ValueError(
                f"device {device!r}: no CUDA device here (this torch "
                f"{'has no CUDA support' if not torch.backends.cuda.is_built() else 'sees none'}"
                "); use device='cpu'"
            )
        if d.index is not None and not 0 <= d.index < n:
            raise ValueError(
                f"device {device!r}: this machine has {n} CUDA device(s), 'cuda:0' ... "
                f"'cuda:{n - 1}'; or use 'cpu'"
            )
        return d
    if d.type == "mps" and torch.backends.mps.is_available():
        return d
    raise ValueError(
        f"device must be 'cpu' or an available accelerator ('cuda', 'cuda:N', 'mps'), "
        f"got {device!r}"
    )


def load_policy(
    path: str | Path, *, device: str | torch.device = "cpu", trust: bool = False
) -> LoadedPolicy:
    """Load a model without running any code from it (see the module docstring).

    Args:
        path: ``NAME.safetensors`` (or ``NAME.json``, or the stem ``NAME``); a ``.zip`` only
            with ``trust=True``.
        device: torch device for the module (``cpu``, or an accelerator this machine has).
        trust: allow an SB3 ``.zip``: it is loaded with SB3's ``PPO.load``, which UNPICKLES
            the file and so RUNS ANY CODE IT CONTAINS. Only for files you made or trust.

    Raises:
        ValueError: no path; the file is missing, malformed, inconsistent or does not match
            the rebuilt policy; a ``.zip`` without ``trust=True``; a device this machine does
            not have.
    """
    if not isinstance(path, str | os.PathLike) or not str(path) or Path(path).name in ("", ".."):
        raise ValueError(
            f"a model path is needed (NAME.safetensors, NAME.json or the stem NAME), got {path!r}"
        )
    p = Path(path)
    device = check_device(device)
    if p.suffix == ".zip":
        if not trust:
            raise ValueError(f"{p} {ZIP_REFUSED}")
        return _load_sb3_zip(p, device)
    st_path, json_path = model_paths(p)
    try:
        return _load_files(st_path, json_path, device)
    except ValueError as e:
        if str(st_path) in str(e) or str(json_path) in str(e):
            raise
        raise ValueError(f"{st_path}: {e}") from None


def _load_files(st_path: Path, json_path: Path, device: torch.device) -> LoadedPolicy:
    text = _read_bytes(json_path, MAX_JSON_BYTES, "model JSON")
    data = _read_bytes(st_path, MAX_WEIGHTS_BYTES, "weights file")
    return _load_bytes(data, text, st_path, json_path, device)


def _load_bytes(
    data: bytes, text: bytes, st_path: Path, json_path: Path, device: torch.device
) -> LoadedPolicy:
    """What ``load_policy`` does with the two files' bytes (``data``: the weights, ``text``:
    the JSON), every ValueError naming one of the two paths."""
    try:
        doc = validate_doc(loads_strict(text))
    except ValueError as e:
        raise ValueError(f"{json_path}: {e}") from None
    if _sha256(data) != doc["weights_sha256"]:
        raise ValueError(
            f"{st_path}: its SHA-256 is not the 'weights_sha256' of {json_path.name}: the "
            "weights were changed, truncated or belong to another model"
        )
    tensors, header = _parse_safetensors(data, st_path)
    if header.get("format") != FORMAT or header.get("spec_sha256") != spec_sha256(doc):
        raise ValueError(
            f"{json_path}: its format, policy, spaces or env differ from what "
            f"{st_path.name} was saved with (the header's spec_sha256)"
        )
    module = _module_from(doc, tensors, str(st_path))
    obs = space_from_json(doc["observation_space"])
    act = space_from_json(doc["action_space"])
    return LoadedPolicy(module.to(device), doc["policy"]["kind"], obs, act, doc, st_path)


def _parse_safetensors(data: bytes, where: Path) -> tuple[dict[str, torch.Tensor], dict]:
    import safetensors
    from safetensors.torch import load as st_load

    try:
        tensors = st_load(data)
        header_len = int.from_bytes(data[:8], "little")
        header = loads_strict(data[8 : 8 + header_len])
    except (safetensors.SafetensorError, ValueError, OverflowError, TypeError) as e:
        raise ValueError(f"{where}: not a valid safetensors file: {e}") from None
    meta = header.get("__metadata__") if isinstance(header, dict) else None
    return tensors, meta if isinstance(meta, dict) else {}


def _module_from(doc: dict[str, Any], tensors: Mapping[str, torch.Tensor], where: str) -> nn.Module:
    kind, kwargs = doc["policy"]["kind"], doc["policy"]["kwargs"]
    obs = space_from_json(doc["observation_space"], "'observation_space'")
    act = space_from_json(doc["action_space"], "'action_space'")
    try:  # first on torch's meta device: shapes without memory
        skeleton = _build(kind, kwargs, obs, act, meta=True)
    except (ValueError, NotImplementedError):  # kwargs, or an op the meta device lacks
        skeleton = None  # the CPU build below raises the real error, if any
    module = None
    if skeleton is not None:
        names, spec = _stored_spec(skeleton)
        n = sum(math.prod(shape) for shape, _ in spec.values())
        if n > MAX_PARAMETERS:
            raise ValueError(f"{where}: the policy would have {n} parameters (> {MAX_PARAMETERS})")
        _check_tensors(tensors, spec, where)
        module = _materialise(skeleton)
    if module is None:  # built on the CPU, its initialisers run (then overwritten)
        module = _build(kind, kwargs, obs, act, meta=False)
    names, spec = _stored_spec(module)
    _check_tensors(tensors, spec, where)
    try:
        module.load_state_dict({k: tensors[c] for k, c in names.items()}, strict=True)
    except RuntimeError as e:
        raise ValueError(f"{where}: the tensors do not load into the policy: {e}") from None
    module.eval()
    return module


def _materialise(skeleton: nn.Module) -> nn.Module | None:
    """The meta-device ``skeleton`` with empty CPU tensors, ready for ``load_state_dict``: the
    file's tensors replace every one, so the initialisers (an orthogonal one is a QR per layer,
    most of a load) need not run. ``None`` when a tensor of the module lies outside its
    ``state_dict`` (a non-persistent buffer, a plain tensor attribute): it would stay empty,
    so such a module is built on the CPU instead. Optimizers the module holds (SB3's policy
    has one) are given the new parameters."""
    for m in skeleton.modules():
        if m._non_persistent_buffers_set or any(
            isinstance(v, torch.Tensor) for v in vars(m).values()
        ):
            return None
    old = {id(p): name for name, p in skeleton.named_parameters(remove_duplicate=False)}
    optimizers = [
        v
        for m in skeleton.modules()
        for v in vars(m).values()
        if isinstance(v, torch.optim.Optimizer)
    ]
    module = skeleton.to_empty(device="cpu")
    new = dict(module.named_parameters(remove_duplicate=False))
    for opt in optimizers:
        if opt.state:
            return None
        for group in opt.param_groups:
            group["params"] = [new[old[id(p)]] for p in group["params"]]
    return module


# ---------------------------------------------------------------------------------------------
# Saving.


def _check_relative_paths(obj: Any, where: str) -> None:
    """Provenance records repo-relative paths: refuse absolute ones (and in commands)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            _check_relative_paths(v, f"{where}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _check_relative_paths(v, f"{where}[{i}]")
    elif isinstance(obj, str) and (os.path.isabs(obj) or obj.startswith("~")):
        raise ValueError(
            f"{where} records the absolute path {obj!r}; record it relative to the repo"
        )


def check_meta(meta: Any) -> dict[str, Any]:
    _exact_keys(meta, ("env",), "meta", optional=META_KEYS[1:])
    _check_env(meta["env"], "meta['env']")
    cmd = meta.get("command")
    if cmd is not None:
        if not isinstance(cmd, str) or not cmd.startswith("python -m "):
            raise ValueError(f"meta['command'] must read 'python -m MODULE ...', got {cmd!r}")
        try:
            tokens = shlex.split(cmd)
        except ValueError as e:
            raise ValueError(f"meta['command'] is not a shell command line: {e}") from None
        _check_relative_paths(tokens, "meta['command']")
    _check_relative_paths({k: v for k, v in meta.items() if k != "command"}, "meta")
    return meta


def versions() -> dict[str, str]:
    """The software versions a model records by default."""
    import safetensors

    out = {"python": platform.python_version(), "torch": str(torch.__version__)}
    out |= {"numpy": np.__version__, "gymnasium": gym.__version__}
    out["safetensors"] = safetensors.__version__
    try:
        import stable_baselines3

        out["stable_baselines3"] = stable_baselines3.__version__
    except ImportError:
        pass
    return out


def _write_model(stem: Path, tensors: dict[str, torch.Tensor], doc: dict[str, Any]) -> Path:
    """Write ``stem.safetensors`` then ``stem.json`` (each atomically, hashes linking them);
    no validation (``save_policy`` validates first)."""
    from safetensors.torch import save as st_save

    st_path, json_path = model_paths(stem)
    header = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "spec_sha256": spec_sha256(doc),
    }
    data = st_save(tensors, metadata=header)
    doc = {**doc, "weights_sha256": _sha256(data)}
    text = dumps_strict(doc) + "\n"
    st_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(st_path, data)
    atomic_write_bytes(json_path, text.encode())
    return st_path


def save_policy(
    stem: str | Path,
    state_dict: Mapping[str, torch.Tensor],
    kind: str,
    kwargs: dict[str, Any],
    observation_space: gym.Space,
    action_space: gym.Space,
    meta: dict[str, Any],
) -> Path:
    """Write a model as ``stem.safetensors`` + ``stem.json``; returns the ``.safetensors`` path.

    ``state_dict`` must be exactly the state of the module that ``KINDS[kind]`` builds from
    ``kwargs`` and the spaces (checked: names, shapes, dtypes, finite values); ``meta`` holds
    ``env`` (``{"id", "kwargs", "max_episode_steps"?}``) and optionally ``hyperparams``,
    ``command`` (``python -m ...``), ``version`` (default: ``versions()``), ``train`` and
    ``notes``, all strict JSON with repo-relative paths. The loaded policy predicts exactly
    like the module the state came from.
    """
    obs_json = space_to_json(observation_space)
    act_json = space_to_json(action_space)
    meta = loads_strict(dumps_strict(check_meta(dict(meta))))
    meta.setdefault("version", versions())
    kwargs = loads_strict(dumps_strict(kwargs))
    if not isinstance(kwargs, dict):
        raise ValueError("kwargs must be a dict")
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "policy": {"kind": kind, "kwargs": kwargs},
        "observation_space": obs_json,
        "action_space": act_json,
        "env": meta.pop("env"),
        **meta,
    }
    validate_doc({**doc, "weights_sha256": "0" * 64})
    module = _build(kind, kwargs, space_from_json(obs_json), space_from_json(act_json), False)
    names, spec = _stored_spec(module)
    sd = dict(state_dict)
    if set(sd) != set(names):
        missing, unknown = sorted(set(names) - set(sd)), sorted(set(sd) - set(names))
        raise ValueError(
            f"state_dict does not match the {kind!r} policy: missing {missing[:8]}, "
            f"unexpected {unknown[:8]}"
        )
    tensors = {}
    for k, c in names.items():
        t = sd[k]
        if not isinstance(t, torch.Tensor):
            raise ValueError(f"state_dict[{k!r}] is not a tensor")
        t = t.detach().to("cpu").contiguous()
        if c in tensors:
            if not torch.equal(tensors[c], t):
                raise ValueError(f"state_dict[{k!r}] must equal {c!r}: the module shares them")
        else:
            tensors[c] = t.clone()
    _check_tensors(tensors, spec, "state_dict")
    return _write_model(Path(stem), tensors, doc)


# ---------------------------------------------------------------------------------------------
# The sb3_actor_critic kind: SB3's ActorCriticPolicy rebuilt from JSON.

SB3_KWARGS = (
    "net_arch",
    "activation_fn",
    "log_std_init",
    "ortho_init",
    "share_features_extractor",
    "normalize_images",
    "features_extractor",
    "features_extractor_kwargs",
)
MAX_WIDTH, MAX_LAYERS = 4096, 16


def _widths(v: Any, where: str) -> list[int]:
    if not (
        isinstance(v, list)
        and len(v) <= MAX_LAYERS
        and all(_is_int(n) and 1 <= n <= MAX_WIDTH for n in v)
    ):
        raise ValueError(
            f"{where} must be a list of at most {MAX_LAYERS} layer widths in 1 ... {MAX_WIDTH}, "
            f"got {v!r}"
        )
    return list(v)


def _lattice_cnn_kwargs(fk: Any) -> dict[str, Any]:
    allowed = ("features_dim", "channels", "strides", "lattice", "boundary", "summary")
    _exact_keys(fk, (), "features_extractor_kwargs", optional=allowed)
    out = dict(fk)
    if "features_dim" in fk and not (
        _is_int(fk["features_dim"]) and 1 <= fk["features_dim"] <= MAX_WIDTH
    ):
        raise ValueError(f"features_dim must be an integer in 1 ... {MAX_WIDTH}")
    if "channels" in fk:
        ch = _widths(fk["channels"], "channels")
        if not ch or max(ch) > 1024:
            raise ValueError("channels must be 1 to 16 integers in 1 ... 1024")
        out["channels"] = tuple(ch)
    if fk.get("strides") is not None:
        out["strides"] = tuple(_widths(fk["strides"], "strides"))
    if "summary" in fk and not isinstance(fk["summary"], bool):
        raise ValueError("summary must be true or false")
    for key in ("lattice", "boundary"):
        if key in fk and not isinstance(fk[key], str):
            raise ValueError(f"{key} must be a string")
    return out


def sb3_policy_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """SB3's ``policy_kwargs`` (classes resolved from the names in ``ACTIVATIONS`` and
    ``EXTRACTORS``) from a model's JSON ``kwargs``; a ValueError for anything else."""
    _exact_keys(kwargs, (), "sb3_actor_critic kwargs", optional=SB3_KWARGS)
    pk: dict[str, Any] = {}
    if "net_arch" in kwargs:
        na = kwargs["net_arch"]
        if isinstance(na, dict):
            _exact_keys(na, ("pi", "vf"), "net_arch")
            pk["net_arch"] = {k: _widths(na[k], f"net_arch.{k}") for k in ("pi", "vf")}
        else:
            pk["net_arch"] = _widths(na, "net_arch")
    if "activation_fn" in kwargs:
        if not _named(kwargs["activation_fn"], ACTIVATIONS):
            raise ValueError(
                f"activation_fn must be one of {sorted(ACTIVATIONS)}, "
                f"got {kwargs['activation_fn']!r}"
            )
        pk["activation_fn"] = ACTIVATIONS[kwargs["activation_fn"]]
    if "log_std_init" in kwargs:
        v = kwargs["log_std_init"]
        if not (_is_number(v) and math.isfinite(v)):
            raise ValueError(f"log_std_init must be a finite number, got {v!r}")
        pk["log_std_init"] = float(v)
    for key in ("ortho_init", "share_features_extractor", "normalize_images"):
        if key in kwargs:
            if not isinstance(kwargs[key], bool):
                raise ValueError(f"{key} must be true or false, got {kwargs[key]!r}")
            pk[key] = kwargs[key]
    name = kwargs.get("features_extractor")
    fk = kwargs.get("features_extractor_kwargs", {})
    if name is None:
        if fk:
            raise ValueError("features_extractor_kwargs need a features_extractor")
    elif not _named(name, EXTRACTORS):
        raise ValueError(
            f"features_extractor must be one of {sorted(EXTRACTORS)} or null, got {name!r}"
        )
    else:
        pk["features_extractor_class"] = _resolve(EXTRACTORS[name])
        pk["features_extractor_kwargs"] = _lattice_cnn_kwargs(fk)
    return pk


def build_sb3_actor_critic(
    kwargs: dict[str, Any], observation_space: gym.Space, action_space: gym.Space
) -> nn.Module:
    """SB3's ``ActorCriticPolicy`` (``MultiInputActorCriticPolicy`` for Dict observations), as
    ``PPO`` builds it, from JSON ``kwargs`` (``SB3_KWARGS``; see ``sb3_policy_kwargs``)."""
    from stable_baselines3.common.policies import ActorCriticPolicy, MultiInputActorCriticPolicy

    if not isinstance(action_space, gym.spaces.Box | gym.spaces.Discrete):
        raise ValueError(
            f"sb3_actor_critic needs a Box or Discrete action space, got {action_space}"
        )
    cls = (
        MultiInputActorCriticPolicy
        if isinstance(observation_space, gym.spaces.Dict)
        else ActorCriticPolicy
    )
    return cls(observation_space, action_space, lambda _: 0.0, **sb3_policy_kwargs(kwargs))


def sb3_kwargs_from_policy_kwargs(policy_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The inverse of ``sb3_policy_kwargs``: JSON kwargs from SB3's ``policy_kwargs`` (with
    classes), a ValueError for anything the format cannot name."""
    inv_act = {v: k for k, v in ACTIVATIONS.items()}
    inv_ext = {_resolve(v): k for k, v in EXTRACTORS.items()}
    out: dict[str, Any] = {}
    for k, v in policy_kwargs.items():
        if k == "activation_fn":
            if v not in inv_act:
                raise ValueError(f"activation_fn {v!r} has no name in ACTIVATIONS")
            out[k] = inv_act[v]
        elif k == "features_extractor_class":
            if v not in inv_ext:
                raise ValueError(f"features extractor {v!r} has no name in EXTRACTORS")
            out["features_extractor"] = inv_ext[v]
        elif k in SB3_KWARGS:
            out[k] = loads_strict(dumps_strict(json_safe(v)))
        else:
            raise ValueError(f"policy_kwargs[{k!r}] cannot be stored (allowed: {SB3_KWARGS})")
    sb3_policy_kwargs(out)  # round-trips
    return out


# ---------------------------------------------------------------------------------------------
# SB3 zips: trusted loading, export and import.


def repo_path(path_text: str) -> str:
    """A path as provenance records it: relative to the repository when inside it, as given
    when relative, and by its last component when absolute outside it (never absolute)."""
    p = Path(path_text)
    if not p.is_absolute():
        return path_text
    try:
        return p.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return p.name


def command_from_argv(module: str, argv: list[str]) -> str:
    """``python -m MODULE ARGS`` with absolute paths in ``ARGS`` as ``repo_path`` records them
    (what a model's ``command`` records)."""
    args = [repo_path(a) if os.path.isabs(a) else a for a in argv]
    return shlex.join(["python", "-m", module, *args])


PATH_ARGS = ("hyperparams", "run_root", "save_model")


def meta_from_train_config(cfg: dict[str, Any], notes: str | None = None) -> dict[str, Any]:
    """A model's ``meta`` from ``agents.train``'s config (a run's ``config.yaml``, or the
    ``PREFIX.json`` of the v0 format, SB3 zip + JSON): ``env``, ``hyperparams``, the command as
    ``python -m agents.train ...``, ``version`` and everything else under ``train``, with
    paths as ``repo_path`` records them."""
    cfg = copy.deepcopy(cfg)
    env = {"id": cfg.pop("env_id", "ShearBand-v0"), "kwargs": cfg.pop("env_kwargs", {})}
    if cfg.get("max_episode_steps") is not None:
        env["max_episode_steps"] = int(cfg.pop("max_episode_steps"))
    command = cfg.pop("command", None)
    if command is not None:
        argv = shlex.split(command)
        i = argv.index("-m") if "-m" in argv else None
        if i is None or i + 1 >= len(argv):
            raise ValueError(f"cannot read the command {command!r} as 'python -m MODULE ...'")
        command = command_from_argv(argv[i + 1], argv[i + 2 :])
    args = cfg.get("args", {})
    for key in PATH_ARGS:
        if isinstance(args.get(key), str):
            args[key] = repo_path(args[key])
    if isinstance(cfg.get("run_dir"), str):
        cfg["run_dir"] = repo_path(cfg["run_dir"])
    meta = {
        "env": env,
        "hyperparams": cfg.pop("hyperparams", {}),
        "command": command,
        "version": cfg.pop("versions", None) or versions(),
        "train": json_safe(cfg),
    }
    if notes is not None:
        meta["notes"] = notes
    return meta


def _meta_beside_zip(zip_path: Path) -> dict[str, Any]:
    """What is known of a zip's training: ``NAME.json`` (v1 or v0) or the run's config.yaml."""
    side = zip_path.with_suffix(".json")
    if side.is_file():
        cfg = loads_strict(side.read_bytes())
        if isinstance(cfg, dict) and cfg.get("format") == FORMAT:
            return cfg
        if isinstance(cfg, dict):
            return meta_from_train_config(cfg)
    run_cfg = zip_path.parent / "config.yaml"
    if run_cfg.is_file():
        import yaml

        return meta_from_train_config(yaml.safe_load(run_cfg.read_text()))
    return {}


def _load_sb3_zip(path: Path, device: torch.device) -> LoadedPolicy:
    """RUNS THE ZIP'S PICKLES: SB3's ``PPO.load``. Only behind ``trust=True``."""
    from stable_baselines3 import PPO

    if not path.is_file():
        raise ValueError(f"{path}: no such model zip")
    model = PPO.load(str(path), device=device)
    meta = _meta_beside_zip(path)
    policy = model.policy
    policy.eval()
    return LoadedPolicy(policy, "sb3_zip", model.observation_space, model.action_space, meta, path)


class _SpacesEnv(gym.Env):
    """An env with the given spaces and no dynamics: what SB3 needs to build a PPO."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


def model_inputs(src: str | Path) -> list[Path]:
    """The files a command reads for the model ``src`` (its two files, or a zip and the
    ``IN.json`` / ``config.yaml`` beside it): outputs may never be one of them."""
    p = Path(src)
    if p.suffix == ".zip":
        return [p, p.with_suffix(".json"), p.parent / "config.yaml"]
    return list(model_paths(p))


def export_sb3_zip(src: str | Path, out: str | Path, *, force: bool = False) -> Path:
    """Write an ``sb3_actor_critic`` model as a native SB3 ``PPO`` zip (``PPO.load`` reads it;
    its PPO hyperparameters come from the model's ``hyperparams`` where PPO takes them).

    ``out`` is checked before the model is loaded: an existing file is kept unless ``force``,
    the model's own files never are, and a folder that cannot take the file is a ValueError.
    The zip is written to a temporary file beside ``out`` and renamed over it: a failed write
    keeps the previous file."""
    import warnings

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from core.ensemble.storage import atomic_path
    from shear_env.checks import check_output

    out = Path(out)
    if out.suffix != ".zip":
        raise ValueError(f"the export must be a .zip path, got {out}")
    check_output(out, "", force=force, inputs=model_inputs(src), create_parent=True)
    pol = load_policy(src)
    if pol.kind != "sb3_actor_critic":
        raise ValueError(f"only sb3_actor_critic models export to SB3 zips, {src} is {pol.kind!r}")
    kwargs = pol.meta["policy"]["kwargs"]
    hp = {k: v for k, v in pol.meta.get("hyperparams", {}).items() if k in _PPO_SCALARS}
    n_steps = hp.pop("n_steps", None)
    env = DummyVecEnv([lambda: _SpacesEnv(pol.observation_space, pol.action_space)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:  # a rollout buffer of 2 steps: SB3 never saves it, the zip records n_steps
            model = PPO(
                "MultiInputPolicy"
                if isinstance(pol.observation_space, gym.spaces.Dict)
                else "MlpPolicy",
                env,
                policy_kwargs=sb3_policy_kwargs(kwargs),
                device="cpu",
                n_steps=2,
                **hp,
            )
        except (TypeError, AssertionError, ValueError) as e:
            raise ValueError(f"{src}: cannot build SB3's PPO from its hyperparams: {e}") from None
    if n_steps is not None:
        model.n_steps = n_steps
    model.policy.load_state_dict(pol.module.state_dict())
    try:
        with atomic_path(out) as tmp:
            model.save(tmp)
    except OSError as e:
        raise ValueError(f"cannot write {out}: {e.strerror or e}") from None
    except RecursionError:  # SB3's save retries a vanished folder by creating it, for ever
        raise ValueError(f"cannot write {out}: its folder {out.parent} vanished") from None
    return out


# PPO's scalar hyperparameters an export copies (schedules like ``lin_3e-4`` are not).
_PPO_SCALARS = (
    "n_steps",
    "batch_size",
    "n_epochs",
    "gamma",
    "gae_lambda",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
    "normalize_advantage",
    "target_kl",
)


def import_sb3_zip(
    src: str | Path, stem: str | Path, *, trust: bool = False, force: bool = False
) -> Path:
    """Convert an SB3 ``PPO`` zip to ``stem.safetensors`` + ``stem.json``. This LOADS THE ZIP
    WITH ``PPO.load``, RUNNING ITS PICKLES: ``trust=True`` is required. Its env and training
    record come from ``IN.json`` (v0 or v1) or the run's ``config.yaml`` beside it. Existing
    outputs are kept unless ``force``; an output that is one of those inputs never is
    (checked before the zip is read)."""
    from shear_env.checks import check_output

    src = Path(src)
    if not trust:
        raise ValueError(f"{src} {ZIP_REFUSED}")
    from stable_baselines3 import PPO

    if not src.is_file():
        raise ValueError(f"{src}: no such model zip")
    for path in model_paths(stem):
        check_output(path, "", force=force, inputs=model_inputs(src), create_parent=True)
    meta = _meta_beside_zip(src)
    if meta.get("format") == FORMAT:
        meta = {k: v for k, v in meta.items() if k in META_KEYS}
    if "env" not in meta:
        raise ValueError(f"{src}: no NAME.json or config.yaml beside it records its env")
    if "notes" not in meta:
        meta["notes"] = (
            f"converted from the Stable-Baselines3 zip {src.name} by "
            f"python -m agents.policy_io import {src.name} NAME --trust-pickle"
        )
    model = PPO.load(str(src), device="cpu")
    kwargs = sb3_kwargs_from_policy_kwargs(model.policy_kwargs)
    try:
        return save_policy(
            stem,
            model.policy.state_dict(),
            "sb3_actor_critic",
            kwargs,
            model.observation_space,
            model.action_space,
            meta,
        )
    except OSError as e:
        raise ValueError(f"cannot write {stem}.safetensors / .json: {e}") from None


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(
        prog="python -m agents.policy_io",
        description="Model files: export to / import from Stable-Baselines3 zips, check.",
        epilog="A NAME.safetensors + NAME.json model never runs code when loaded. An SB3 .zip is "
        "a pickle: reading it (import, --trust-pickle) RUNS ANY CODE IT CONTAINS. Outputs are "
        "checked before the work: an existing file is kept unless --force, an input never is.",
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    ex = sub.add_parser("export", help="write an sb3_actor_critic model as an SB3 PPO zip")
    ex.add_argument("model", help="NAME.safetensors")
    ex.add_argument("out", help="OUT.zip")
    ex.add_argument("--force", action="store_true", help="overwrite an existing OUT.zip")
    im = sub.add_parser("import", help="convert an SB3 PPO zip (RUNS ITS PICKLES)")
    im.add_argument("zip", help="IN.zip, with IN.json or config.yaml beside it")
    im.add_argument("name", help="the stem NAME of NAME.safetensors + NAME.json")
    im.add_argument(
        "--trust-pickle",
        action="store_true",
        help="required: loading the zip unpickles it, which runs any code it contains",
    )
    im.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing NAME.safetensors / NAME.json (never IN.json itself)",
    )
    ck = sub.add_parser("check", help="validate a model and print a summary")
    ck.add_argument("model", help="NAME.safetensors")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "export":
            print(export_sb3_zip(args.model, args.out, force=args.force))
        elif args.cmd == "import":
            print(import_sb3_zip(args.zip, args.name, trust=args.trust_pickle, force=args.force))
        else:
            pol = load_policy(args.model)
            n = sum(p.numel() for p in pol.module.parameters())
            print(
                f"{pol.path}: {pol.kind}, {n} parameters, env {pol.env.get('id')} "
                f"{pol.env.get('kwargs')}, observation {pol.observation_space}, "
                f"action {pol.action_space}"
            )
    except ValueError as e:
        from agents._cli import usage_error

        usage_error(f"agents.policy_io {args.cmd}", str(e))


if __name__ == "__main__":
    main()
