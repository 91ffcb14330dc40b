"""The command lines of ``agents``, for a front door: ``run("agents.evaluate", argv,
"shearband evaluate")`` is ``python -m agents.evaluate ARGV`` under the program name
``shearband evaluate`` (its usage, help and usage errors; see ``agents._cli.as_command``).

Importing this module imports neither torch nor Gymnasium; ``run`` imports the command's module.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence

#: The modules whose ``main(argv)`` is a command line.
COMMANDS = (
    "agents.train",
    "agents.ppo",
    "agents.evaluate",
    "agents.policy_io",
    "agents.plots",
    "agents.plots_v1",
)


def run(module: str, argv: Sequence[str], prog: str) -> int | None:
    """``module.main(list(argv))`` with the program name ``prog``; its return value (None: it
    ran to the end). A usage error is its ``SystemExit(2)``, as under ``python -m``."""
    if module not in COMMANDS:
        raise ValueError(f"{module!r} is not a command of agents; have {', '.join(COMMANDS)}")
    main = importlib.import_module(module).main
    from agents import _cli

    with _cli.as_command(module, prog):
        return main(list(argv))
