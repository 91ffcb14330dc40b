"""The model file's format: its constants and caps, strict JSON, spaces as JSON, and the
validation of ``NAME.json`` (``validate_doc``) and of the hyperparameters it records.

No torch here beyond what the caps name; building and loading are ``agents.policy_io``, SB3's
own formats ``agents.policy_sb3``. See ``agents.policy_io`` for the format as a whole.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from torch import nn

FORMAT = "shearband-policy"
FORMAT_VERSION = 1
SUFFIX = ".safetensors"
# The module builders, ``kind -> "module:function"``, resolved lazily; the only code a model
# file can select. Each is ``build(kwargs, observation_space, action_space) -> nn.Module`` with
# SB3's ``predict(observation, state=None, episode_start=None, deterministic=True)``; it
# validates ``kwargs`` (a ValueError for anything it cannot build).
KINDS = {
    "sb3_actor_critic": "agents.policy_sb3:build_sb3_actor_critic",
    "cleanrl_ppo": "agents.ppo_policy:build_policy",
    "shortlist_search": "agents.shortlist:build_shortlist",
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
