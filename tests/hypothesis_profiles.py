"""The example counts of the property tests under the Hypothesis profile that
``HYPOTHESIS_PROFILE`` names: ``dev`` (the default: few examples, for ``make test``) or ``ci``
(the full search, for CI). tests/conftest.py registers and loads the profiles.

A property test states its full (CI) example count ``n`` as ``examples(n)``: ``n`` under
``ci``, a fifth of it (at least 10) under ``dev``."""

from __future__ import annotations

import os

PROFILES = ("dev", "ci")
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "dev")
if PROFILE not in PROFILES:
    raise ValueError(f"HYPOTHESIS_PROFILE must be one of {PROFILES}, got {PROFILE!r}")


def examples(ci: int) -> int:
    """The example count of a property test whose full (``ci``) search is ``ci`` examples."""
    return ci if PROFILE == "ci" else max(10, ci // 5)
