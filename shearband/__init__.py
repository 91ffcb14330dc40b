"""The applications of the project: the ``shearband`` command (rollout, resume, plot, export,
sweep, bench, reproduce; and the front door to the command lines of ``shear_env`` and
``agents``: reference, train, evaluate, models, plot-agents), the paper's reproduction and the
figures of ensemble results.

The model itself is :mod:`core`; the environment :mod:`shear_env`; the baselines :mod:`agents`.
"""

from core import __version__

__all__ = ["__version__"]
