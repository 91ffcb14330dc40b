"""Stable-Baselines3's side of the model files: the ``sb3_actor_critic`` kind (SB3's
``ActorCriticPolicy`` rebuilt from JSON kwargs), trusted loading of SB3 zips, and the
``export`` / ``import`` commands of ``python -m agents.policy_io``. An SB3 zip is a pickle:
reading one runs whatever code it names, so only ``trust=True`` reads it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from torch import nn

from agents import policy_io as _io
from agents.policy_format import (
    ACTIVATIONS,
    EXTRACTORS,
    FORMAT,
    META_KEYS,
    ZIP_REFUSED,
    _exact_keys,
    _is_int,
    _is_number,
    _named,
    loads_strict,
    model_paths,
)
from agents.policy_io import LoadedPolicy, _resolve, meta_from_train_config, save_policy
from core.strict_json import dumps_strict, json_safe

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
    pol = _io.load_policy(src)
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
