"""Ensembles of independent samples, recorded at chosen times, saved with their provenance.

One module per concern:

- :mod:`~core.ensemble.plan`: ``EnsemblePlan``, the one specification of an ensemble to run
  (built and validated by ``plan_ensemble``), and the observables;
- :mod:`~core.ensemble.result`: ``EnsembleResult`` (statistics, ``save``, ``load_result``,
  ``to_xarray``);
- :mod:`~core.ensemble.storage`: atomic writes, the checksummed npz format, ``output_lock``;
- :mod:`~core.ensemble.checkpoint`: the checkpoint format and the validation of files read back;
- :mod:`~core.ensemble.runner`: ``run_ensemble`` and ``resume_ensemble`` in this process;
- :mod:`~core.ensemble.distributed`: the same batches as tasks on a Dask cluster;
- :mod:`~core.ensemble.estimate`: how long a run takes, and the horizon past which it is
  refused unless forced;
- :mod:`~core.ensemble.sweep`: a grid of ensembles, durable chunk by chunk.
"""

from .checkpoint import (
    CheckpointWarning,
    check_checkpoint_every,
    checkpoint_progress,
    read_checkpoint_meta,
)
from .distributed import (
    MAX_TIMEOUT,
    MAX_WORKERS,
    check_local_workers,
    check_scheduler_address,
    check_timeout,
    open_client,
)
from .estimate import HORIZON_SECONDS, check_horizon, format_duration, plan_seconds
from .plan import (
    DEFAULT_OBSERVABLES,
    MAX_SAMPLES,
    MAX_SEED,
    OBSERVABLES,
    SCALARS,
    EnsemblePlan,
    log_times,
    plan_ensemble,
)
from .result import EnsembleResult, load_result
from .runner import check_run_memory, memory_parts, prepare_run, resume_ensemble, run_ensemble
from .storage import (
    WriteError,
    atomic_savez,
    atomic_write_bytes_from,
    atomic_write_text,
    check_path,
    fsync_dir,
    open_regular,
    output_lock,
    read_npz,
    read_text_file,
    remove_stale_tmp,
)
from .sweep import ChunkWarning, Sweep, run_sweep

__all__ = [
    "DEFAULT_OBSERVABLES",
    "HORIZON_SECONDS",
    "MAX_SAMPLES",
    "MAX_SEED",
    "MAX_TIMEOUT",
    "MAX_WORKERS",
    "OBSERVABLES",
    "SCALARS",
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
    "check_local_workers",
    "check_path",
    "check_run_memory",
    "check_scheduler_address",
    "check_timeout",
    "checkpoint_progress",
    "format_duration",
    "fsync_dir",
    "load_result",
    "log_times",
    "memory_parts",
    "open_client",
    "open_regular",
    "output_lock",
    "plan_ensemble",
    "plan_seconds",
    "prepare_run",
    "read_checkpoint_meta",
    "read_npz",
    "read_text_file",
    "remove_stale_tmp",
    "resume_ensemble",
    "run_ensemble",
    "run_sweep",
]
