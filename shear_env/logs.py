"""Logging for the command-line entry points of ``shear_env`` and ``agents``.

Library code logs to ``logging.getLogger(__name__)`` and warns with ``warnings.warn``; it
never configures logging. A command (``python -m agents.train``, ``shear_env.reference``,
...) calls ``configure_logging()`` once, which sends INFO and above to stderr.
"""

from __future__ import annotations

import logging
import sys

FORMAT = "%(name)s: %(message)s"


def configure_logging(level: int = logging.INFO) -> None:
    """Send log records of ``level`` and above to stderr (once: a second call, or a root
    logger that already has handlers, changes nothing)."""
    logging.basicConfig(level=level, format=FORMAT, stream=sys.stderr)
