"""The sub-commands that run the command lines of ``agents`` and ``shear_env``:
``shearband reference``, ``train sb3|ppo``, ``evaluate``, ``models``, ``plot-agents v0|v1``.

Each passes the rest of its arguments, unchanged, to that module's ``main(argv)``, as
``python -m MODULE ARGV`` does (those forms stay). Their modules are imported only when the
sub-command runs, so ``shearband --help`` and the physics sub-commands work without
Gymnasium and torch; when a package of the extra a sub-command needs is missing, it prints one
line naming the extra to install and exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass

#: The packages of this project: a missing one of these is a broken checkout, not an extra.
_OURS = ("core", "shear_env", "agents", "shearband")


@dataclass(frozen=True)
class Target:
    """One command line: ``module``'s ``main(argv)``, which needs the ``extra``'s packages."""

    module: str
    help: str
    extra: str = "agents"
    needs: tuple[str, ...] = ("gymnasium", "torch")


@dataclass(frozen=True)
class Command:
    """A sub-command of ``shearband``: one target, or a choice of them (``train sb3``)."""

    name: str
    help: str
    targets: dict[str, Target]  # "" for a single target
    choice: str = ""  # what the first argument chooses ("trainer"), for a choice of targets


COMMANDS = (
    Command(
        "reference",
        "run the reference solvers (shear_env.reference)",
        {"": Target("shear_env.reference_cli", "", extra="env", needs=("gymnasium",))},
    ),
    Command(
        "train",
        "train PPO: sb3 (agents.train) or ppo (agents.ppo)",
        {
            "sb3": Target("agents.train", "Stable-Baselines3 PPO on ShearBand-v0 or -v1"),
            "ppo": Target("agents.ppo", "CleanRL-style PPO on ShearBand-v1"),
        },
        choice="trainer",
    ),
    Command(
        "evaluate",
        "score a model against the baselines (agents.evaluate)",
        {"": Target("agents.evaluate", "")},
    ),
    Command(
        "models",
        "check, import or export model files (agents.policy_io)",
        {"": Target("agents.policy_io", "")},
    ),
    Command(
        "plot-agents",
        "RL figures: v0 (agents.plots) or v1 (agents.plots_v1)",
        {
            "v0": Target("agents.plots", "ShearBand-v0 models (agents.train)"),
            "v1": Target("agents.plots_v1", "ShearBand-v1 models (agents.ppo)"),
        },
        choice="env",
    ),
)

BY_NAME = {c.name: c for c in COMMANDS}


def add_parsers(sub) -> None:
    """List the sub-commands in ``shearband --help`` (``run`` parses their arguments)."""
    for c in COMMANDS:
        sub.add_parser(c.name, help=c.help, add_help=False)


def _fail(prog: str, message: str):
    from shearband.cli import CommandError

    text = f"{prog}: {message}"
    print(text, file=sys.stderr)
    raise CommandError(text)


def _choice_help(c: Command) -> str:
    ap = argparse.ArgumentParser(
        prog=f"shearband {c.name}",
        usage=f"shearband {c.name} {{{','.join(c.targets)}}} [ARGS ...]",
        description=c.help,
        epilog=f"shearband {c.name} {next(iter(c.targets))} --help: that one's arguments",
    )
    g = ap.add_argument_group(c.choice)
    for key, t in c.targets.items():
        g.add_argument(key, help=f"{t.help} (python -m {t.module})")
    return ap.format_help()


def _check_extra(prog: str, t: Target) -> None:
    for name in t.needs:
        try:
            importlib.import_module(name)
        except ImportError as e:
            _missing(prog, name, t.extra, e)


def _missing(prog: str, package: str, extra: str, e: ImportError):
    why = " ".join(str(e).split()) or type(e).__name__
    _fail(
        prog, f"cannot import {package} ({why}); install it with pip install 'shearband[{extra}]'"
    )


def run(argv: Sequence[str]) -> int:
    """``shearband NAME [CHOICE] ARGS``: ``argv[0]`` is a name of ``COMMANDS``. Returns the exit
    status; a usage error is the module's ``SystemExit(2)``, a missing extra ``CommandError``."""
    c = BY_NAME[argv[0]]
    rest = list(argv[1:])
    prog = f"shearband {c.name}"
    if c.choice:
        if rest[:1] in (["-h"], ["--help"]):
            print(_choice_help(c), end="")
            return 0
        if not rest or rest[0] not in c.targets:
            got = f"got {rest[0]!r}" if rest else "got none"
            _fail(prog, f"choose the {c.choice}: {' or '.join(c.targets)} ({got}); see --help")
        prog += " " + rest[0]
        t = c.targets[rest.pop(0)]
    else:
        t = c.targets[""]
    _check_extra(prog, t)
    try:
        module = importlib.import_module(t.module)
    except ModuleNotFoundError as e:
        if e.name is None or e.name.split(".")[0] in _OURS:
            raise
        _missing(prog, e.name.split(".")[0], t.extra, e)
    if t.module.startswith("agents."):
        from agents.commands import run as run_agents

        rc = run_agents(t.module, rest, prog)
    else:
        rc = module.main(rest)
    return 0 if rc is None else int(rc)
