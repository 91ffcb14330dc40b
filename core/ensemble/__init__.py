"""Ensembles of independent samples, recorded at chosen times, saved with their provenance.

One module per concern:

- :mod:`~core.ensemble.plan`: ``EnsemblePlan``, the one specification of an ensemble to run
  (built and validated by ``plan_ensemble``), its observables (from the registry
  :mod:`core.observables`) and their layout;
- :mod:`~core.ensemble.result`: ``EnsembleResult`` (statistics, ``save``, ``load_result``,
  ``to_xarray``);
- :mod:`~core.ensemble.storage`: atomic writes, the checksummed npz format, ``output_lock``;
- :mod:`~core.ensemble.checkpoint`: the checkpoint format and the validation of files read back;
- :mod:`~core.ensemble.batching`: what the runners share (thread caps, progress, batch sizes,
  assembling a result);
- :mod:`~core.ensemble.distributed`: opening a Dask client, and batches as tasks on it;
- :mod:`~core.ensemble.runner`: ``run_ensemble`` and ``resume_ensemble`` (in this process or
  on a Dask client), the batches and their checkpoints;
- :mod:`~core.ensemble.estimate`: how long a run takes, and the horizon past which it is
  refused unless forced;
- :mod:`~core.ensemble.sweep`: a grid of ensembles, durable chunk by chunk.

The package exports what the other packages use; everything else is imported from its module.
"""

from .checkpoint import (
    CheckpointWarning,
    check_checkpoint_every,
    checkpoint_progress,
    read_checkpoint_meta,
)
from .distributed import MAX_TIMEOUT, MAX_WORKERS, check_scheduler_address, open_client
from .estimate import check_horizon, plan_seconds
from .plan import MAX_SAMPLES, MAX_SEED, OBSERVABLES, EnsemblePlan, log_times, plan_ensemble
from .result import EnsembleResult, load_result
from .runner import prepare_run, resume_ensemble, run_ensemble
from .storage import (
    WriteError,
    atomic_savez,
    atomic_write_bytes_from,
    atomic_write_text,
    open_regular,
    output_lock,
    read_npz,
    read_text_file,
)
from .sweep import ChunkWarning, Sweep, run_sweep

__all__ = [
    "MAX_SAMPLES",
    "MAX_SEED",
    "MAX_TIMEOUT",
    "MAX_WORKERS",
    "OBSERVABLES",
    "CheckpointWarning",
    "ChunkWarning",
    "EnsemblePlan",
    "EnsembleResult",
    "Sweep",
    "WriteError",
    "atomic_savez",
    "atomic_write_bytes_from",
    "atomic_write_text",
    "check_checkpoint_every",
    "check_horizon",
    "check_scheduler_address",
    "checkpoint_progress",
    "load_result",
    "log_times",
    "open_client",
    "open_regular",
    "output_lock",
    "plan_ensemble",
    "plan_seconds",
    "prepare_run",
    "read_checkpoint_meta",
    "read_npz",
    "read_text_file",
    "resume_ensemble",
    "run_ensemble",
    "run_sweep",
]
