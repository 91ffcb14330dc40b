"""The ``shearband`` command line: the physics (``rollout``, ``plot``, ``export``,
``reproduce``, ``sweep``, ``bench``) and, through ``shearband.cli.forward``, the command lines of
``shear_env`` and ``agents`` (``reference``, ``train sb3|ppo``, ``evaluate``, ``models``,
``plot-agents v0|v1``), which need the ``[env]`` or ``[agents]`` extra.

Every sub-command reports a bad input as ``shearband <command>: <message>`` on stderr with exit
status 2 (``main``); a traceback means a bug. Counts are checked right after parsing, before
any work starts; a run validates everything else (the model, the plan, the memory it needs,
the output folder) before it writes anything, and holds the output folder's lock
(``core.ensemble.output_lock``) for the whole run.
"""

from __future__ import annotations

import argparse
import logging
import sys

from core import __version__
from core.config import count_arg
from core.ensemble import MAX_WORKERS, WriteError


def path_arg(value: str) -> str:
    """An argparse ``type=`` for a path: an empty or blank one (``--out ''``, which would mean
    the current folder) or one with a NUL byte is argparse's usage error at parse time."""
    if not value.strip():
        raise argparse.ArgumentTypeError(
            f"must be a path, got an empty one ({value!r}, which would mean the current folder)"
        )
    if "\0" in value:
        raise argparse.ArgumentTypeError(f"a path cannot contain a NUL byte, got {value!r}")
    return value


def seconds_arg(maximum: float):
    """An argparse ``type=`` for a number of seconds in ``(0, maximum]`` (not NaN)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = None
        if v is None or not 0 < v <= maximum:
            raise argparse.ArgumentTypeError(
                f"must be a number of seconds in (0, {maximum:g}], got {text!r}"
            )
        return v

    return parse


def add_dask_options(p, cluster_help: str, scheduler_help: str, workers_help: str) -> None:
    """``--cluster local`` | ``--scheduler tcp://HOST:PORT`` (one of them) and ``--workers N``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--cluster", choices=["local"], default=None, help=cluster_help)
    g.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help=scheduler_help)
    p.add_argument("--workers", type=count_arg(1, MAX_WORKERS), default=2, help=workers_help)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="shearband",
        description="The extremal-path model of sheared granular matter (Torok et al.).",
    )
    p.add_argument("--version", action="version", version=f"shearband {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)
    from shearband.cli import bench, export, forward, plot, reproduce, rollout, sweep

    for command in (rollout, plot, export, reproduce, sweep, bench):  # the order of --help
        command.add_parser(sub)
    forward.add_parsers(sub)  # reference, train, evaluate, models, plot-agents
    return p


class CommandError(SystemExit):
    """A bad input of a sub-command: exit status 2; ``str()`` is the message (printed)."""

    def __init__(self, message: str) -> None:
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return self.message


def _os_message(e: OSError) -> str:
    if isinstance(e, WriteError):  # "cannot write FILE: reason", FILE being the user's
        return str(e)
    if e.filename is not None and e.strerror:
        return f"{e.filename}: {e.strerror}"
    return str(e) or type(e).__name__


def _fail(name: str, message: str):
    prefix = f"shearband {name.split()[0]}"
    text = message if message.startswith(prefix) else f"shearband {name}: {message}"
    print(text, file=sys.stderr)
    raise CommandError(text) from None


def main(argv: list[str] | None = None) -> int:
    """Run a sub-command. A bad input (``ValueError``, an ``OSError`` such as an unwritable
    output folder, a sub-command's own ``SystemExit`` message) is printed as ``shearband
    <command>: <message>`` and exits with status 2 (``CommandError``); a bad count is
    argparse's usage error at parse time (``count_arg``), exit status 2 too. Anything else is
    a bug and keeps its traceback."""
    argv = sys.argv[1:] if argv is None else list(argv)
    from shearband.cli import forward

    if argv and argv[0] in forward.BY_NAME:  # the module's own parser reads the rest
        return _forward(argv)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    args.argv = argv
    name = args.cmd + (" --resume" if getattr(args, "resume", None) is not None else "")
    try:
        return args.func(args)
    except CommandError:
        raise
    except SystemExit as e:
        if isinstance(e.code, str):
            _fail(name, e.code)
        raise
    except ValueError as e:
        _fail(name, str(e))
    except OSError as e:
        _fail(name, _os_message(e))
    except KeyboardInterrupt:
        print(f"shearband {name}: interrupted", file=sys.stderr)
        raise SystemExit(130) from None


def _forward(argv: list[str]) -> int:
    """``shearband reference|train|evaluate|models|plot-agents ...`` (``forward.run``): the
    module reports its own usage errors (exit status 2); what escapes it is reported as for the
    other sub-commands."""
    from shearband.cli import forward

    try:
        return forward.run(argv)
    except CommandError:
        raise
    except SystemExit as e:
        if isinstance(e.code, str):
            _fail(argv[0], e.code)
        raise
    except ValueError as e:
        _fail(argv[0], str(e))
    except OSError as e:
        _fail(argv[0], _os_message(e))
    except KeyboardInterrupt:
        print(f"shearband {argv[0]}: interrupted", file=sys.stderr)
        raise SystemExit(130) from None


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
