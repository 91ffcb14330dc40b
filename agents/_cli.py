"""The command lines of ``agents``. The trainers' (``agents.train``, ``agents.ppo``): tyro
over the dataclass of arguments, as CleanRL does, each field's docstring its help.

Flags are the field names with dashes (``--total-timesteps``); a boolean takes a value, as the
recorded commands write it (``--progress-bar false``; true/false, yes/no, on/off or 1/0, in any
case). An argument that tyro accepts but the trainer refuses (a ``ValueError`` before the work
starts) is a usage error as well: its message on stderr and exit status 2.

The evaluation commands (``agents.evaluate``, ``agents.plots``, ``agents.plots_v1``) are
argparse's; they share ``add_trust_pickle`` and ``start_single_threaded``.

Each command's program name is ``prog(module)``: ``python -m agents.X``, or the name a front
door gives it for one call (``as_command``; ``agents.commands.run``, as ``shearband train ppo``
runs ``agents.ppo``). ``usage_error`` prefixes its message with that name as well.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
from collections.abc import Callable, Iterator, Sequence
from contextvars import ContextVar
from typing import Any, NoReturn, TypeVar

import tyro
from tyro.constructors import ConstructorRegistry, PrimitiveConstructorSpec, PrimitiveTypeInfo

from shear_env.logs import configure_logging

T = TypeVar("T")

BOOLS = {"true": True, "yes": True, "on": True, "1": True}
BOOLS |= {"false": False, "no": False, "off": False, "0": False}

REGISTRY = ConstructorRegistry()

#: ``(module, program name)`` while a front door runs ``module``'s command (``as_command``).
_PROG: ContextVar[tuple[str, str] | None] = ContextVar("agents_cli_prog", default=None)


def prog(module: str) -> str:
    """The program name of ``module``'s command line (``"agents.evaluate"``): the one
    ``as_command`` set for it, else ``python -m module``."""
    given = _PROG.get()
    return given[1] if given is not None and given[0] == module else f"python -m {module}"


@contextlib.contextmanager
def as_command(module: str, name: str) -> Iterator[None]:
    """While inside, ``module``'s command line calls itself ``name`` (``"shearband evaluate"``):
    in its usage, its help and its usage errors."""
    token = _PROG.set((module, name))
    try:
        yield
    finally:
        _PROG.reset(token)


def _bool(text: str) -> bool:
    try:
        return BOOLS[text.lower()]
    except KeyError:
        raise ValueError(f"expected true or false, got {text!r}") from None


@REGISTRY.primitive_rule
def _bool_rule(type_info: PrimitiveTypeInfo) -> PrimitiveConstructorSpec | None:
    """Booleans as ``--flag VALUE`` with a forgiving value (tyro's own: ``True``/``False``)."""
    if type_info.type is not bool:
        return None
    return PrimitiveConstructorSpec(
        nargs=1,
        metavar="BOOL",
        instance_from_str=lambda args: _bool(args[0]),
        is_instance=lambda x: isinstance(x, bool),
        str_from_instance=lambda b: [str(b)],
    )


def parse_args(cls: type[T], argv: Sequence[str] | None, prog: str, description: str) -> T:
    """``cls`` from the command line ``argv`` (None: ``sys.argv[1:]``); tyro's usage errors
    exit with status 2."""
    return tyro.cli(
        cls,
        args=argv,
        prog=prog,
        description=description,
        config=(tyro.conf.FlagConversionOff,),
        registry=REGISTRY,
    )


def argv_of(args: Any) -> list[str]:
    """The command-line arguments that give the dataclass ``args`` (the fields that differ
    from their defaults, ``force`` aside): what a run records as its command, however it was
    called."""
    out: list[str] = []
    for f in dataclasses.fields(args):
        if f.name == "force":  # how to treat existing outputs, not what the run is
            continue
        value = getattr(args, f.name)
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if value != default:
            out.append("--" + f.name.replace("_", "-"))
            out += [str(v) for v in value] if isinstance(value, list) else [str(value)]
    return out


def usage_error(prog: str, message: str) -> NoReturn:
    """``prog: error: message`` on one line of stderr and exit status 2, as argparse reports a
    bad flag (the convention of every command of ``agents`` and ``shear_env``). ``prog`` is the
    module, then any sub-command (``"agents.policy_io check"``); under ``as_command`` the module
    is replaced by the name given (``"shearband models check"``)."""
    module, sep, rest = prog.partition(" ")
    given = _PROG.get()
    if given is not None and given[0] == module:
        prog = given[1] + sep + rest
    one_line = " ".join(str(message).splitlines())
    print(f"{prog}: error: {one_line}", file=sys.stderr)
    raise SystemExit(2)


def main(
    cls: type[T], work: Callable[[T], Any], argv: Sequence[str] | None, module: str, doc: str
) -> None:
    """``python -m module``: parse ``argv`` into ``cls`` (the first line of the module's
    docstring ``doc`` describes it), configure logging, run ``work`` and print what it returns
    (the run directory); a ``ValueError`` is a usage error ``module: error: ...``. The program
    name is ``prog(module)``."""
    args = parse_args(cls, argv, prog(module), doc.strip().splitlines()[0])
    configure_logging()
    try:
        result = work(args)
    except ValueError as e:
        usage_error(module, str(e))
    print(result)


def add_trust_pickle(ap: argparse.ArgumentParser) -> None:
    """The ``--trust-pickle`` flag of the commands that load models."""
    ap.add_argument(
        "--trust-pickle",
        action="store_true",
        help="allow Stable-Baselines3 .zip models: they are unpickled, which RUNS ANY CODE IN "
        "THEM; only for files you trust (convert once with python -m agents.policy_io import)",
    )


def start_single_threaded() -> None:
    """Configure logging, and run torch and numba on one thread each: an evaluation steps
    small batches, where numba's spinning workers would starve torch (see ``agents.train``)."""
    import numba
    import torch

    configure_logging()
    torch.set_num_threads(1)
    numba.set_num_threads(1)
