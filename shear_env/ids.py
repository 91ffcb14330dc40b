"""The ids under which ``import shear_env`` registers the environments with Gymnasium.

Every module that names an env by its id imports it from here (re-exported as
``shear_env.ENV_ID_V0`` and ``shear_env.ENV_ID_V1``; ``shear_env.ENV_ID`` is v0's, the old name).
"""

from __future__ import annotations

#: ``ShearBand-v0``: the extremal-path model with a refresh-range action (``shear_env.v0``)
ENV_ID_V0 = "ShearBand-v0"
#: ``ShearBand-v1``: budgeted compaction under a torque limit (``shear_env.v1``)
ENV_ID_V1 = "ShearBand-v1"

__all__ = ["ENV_ID_V0", "ENV_ID_V1"]
