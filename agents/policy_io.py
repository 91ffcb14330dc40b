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

convert between the two (``agents.policy_sb3``). The file format itself (constants, strict
JSON, spaces, validation) is ``agents.policy_format``. Their outputs are checked before the
work (``shear_env.checks``): an existing file is kept unless ``--force``, an input (the
model, ``IN.json``) never is, and a folder that takes no file is one line
``agents.policy_io export: error: cannot write OUT.zip: ...`` with exit status 2; the zip is
written atomically (a failed write keeps the old file).
"""

from __future__ import annotations

import argparse
import copy
import importlib
import math
import os
import platform
import shlex
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from agents.policy_format import (  # noqa: F401  (the format's public names, importable here)
    FORMAT,
    FORMAT_VERSION,
    KINDS,
    MAX_EPISODE_STEPS,
    MAX_JSON_BYTES,
    MAX_PARAMETERS,
    MAX_WEIGHTS_BYTES,
    META_KEYS,
    ROOT,
    SB3_HYPERPARAM_CHECKS,
    SUFFIX,
    ZIP_REFUSED,
    _check_env,
    _exact_keys,
    _named,
    _read_bytes,
    _sha256,
    loads_strict,
    model_paths,
    space_from_json,
    space_to_json,
    spec_sha256,
    validate_doc,
)
from core.ensemble.storage import atomic_write_bytes
from core.strict_json import dumps_strict, json_safe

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
        from agents.policy_sb3 import _load_sb3_zip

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
# Provenance: paths and commands as the records hold them.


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
    from shear_env import ENV_ID  # lazily: importing the env package compiles its kernels

    env = {"id": cfg.pop("env_id", ENV_ID), "kwargs": cfg.pop("env_kwargs", {})}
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


#: names that live in ``agents.policy_sb3`` (SB3's formats), still importable from here
_SB3_NAMES = (
    "SB3_KWARGS",
    "build_sb3_actor_critic",
    "export_sb3_zip",
    "import_sb3_zip",
    "model_inputs",
    "sb3_kwargs_from_policy_kwargs",
    "sb3_policy_kwargs",
)


def __getattr__(name: str) -> Any:
    if name in _SB3_NAMES:
        from agents import policy_sb3

        return getattr(policy_sb3, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main(argv: list[str] | None = None) -> None:
    from agents import _cli  # the program name: `shearband models` when run through it

    ap = argparse.ArgumentParser(
        prog=_cli.prog("agents.policy_io"),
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
    from agents.policy_sb3 import export_sb3_zip, import_sb3_zip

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
